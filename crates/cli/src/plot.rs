//! Terminal plots: a loss curve readable in a log or a CI transcript.

/// A log-scale line chart of `values`, `width` x `height` characters, with axis labels.
pub fn ascii_log_curve(values: &[f32], width: usize, height: usize) -> String {
    let finite: Vec<f32> = values
        .iter()
        .copied()
        .filter(|v| v.is_finite() && *v > 0.0)
        .collect();
    if finite.is_empty() || width == 0 || height < 2 {
        return String::from("(no data)\n");
    }
    // Mean of each of `width` bins.
    let bins: Vec<f32> = (0..width.min(finite.len()))
        .map(|i| {
            let n = finite.len();
            let (a, b) = (
                i * n / width.min(n),
                ((i + 1) * n / width.min(n)).max(i * n / width.min(n) + 1),
            );
            finite[a..b].iter().sum::<f32>() / (b - a) as f32
        })
        .collect();
    let (lo, hi) = bins
        .iter()
        .fold((f32::INFINITY, 0f32), |(lo, hi), &v| (lo.min(v), hi.max(v)));
    let (llo, lhi) = (lo.log10(), hi.log10().max(lo.log10() + 1e-6));
    let row_of = |v: f32| (((lhi - v.log10()) / (lhi - llo)) * (height - 1) as f32).round() as usize;
    let mut out = String::new();
    for row in 0..height {
        let label = 10f32.powf(lhi - (lhi - llo) * row as f32 / (height - 1) as f32);
        out.push_str(&format!("{label:>9.4} |"));
        for &v in &bins {
            out.push(if row_of(v) == row { '*' } else { ' ' });
        }
        out.push('\n');
    }
    out.push_str(&format!("{:>9} +{}\n", "", "-".repeat(bins.len())));
    out.push_str(&format!(
        "{:>11}step 0{:>w$}\n",
        "",
        values.len(),
        w = bins.len().saturating_sub(6)
    ));
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn falling_curve_starts_top_left_and_ends_bottom_right() {
        let values: Vec<f32> = (0..100).map(|i| 1.0 / (1.0 + i as f32)).collect();
        let plot = ascii_log_curve(&values, 20, 5);
        let lines: Vec<&str> = plot.lines().collect();
        assert_eq!(lines[0].chars().nth(11), Some('*'));
        assert_eq!(lines[4].chars().last(), Some('*'));
    }
}
