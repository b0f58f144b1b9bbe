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

/// A PNG line chart (log y) of several series on shared axes, each a colour; the legend and
/// titles live in the report that shows it.
pub fn png_log_curves(series: &[(&[f32], [u8; 3])], size: [usize; 2]) -> sp_data::Image {
    let [h, w] = size;
    let mut rgb = vec![255u8; w * h * 3];
    let (left, bottom, top, right) = (8usize, 8usize, 6usize, 6usize);
    let (pw, ph) = (w - left - right, h - top - bottom);
    let smooth = |v: &[f32]| -> Vec<f32> {
        // mean of `pw` bins, positive values only
        let v: Vec<f32> = v.iter().copied().filter(|x| x.is_finite() && *x > 0.0).collect();
        let bins = pw.min(v.len()).max(1);
        (0..bins)
            .map(|i| {
                let (a, b) = (
                    i * v.len() / bins,
                    ((i + 1) * v.len() / bins).max(i * v.len() / bins + 1),
                );
                v[a..b.min(v.len())].iter().sum::<f32>() / (b.min(v.len()) - a).max(1) as f32
            })
            .collect()
    };
    let curves: Vec<(Vec<f32>, [u8; 3])> = series.iter().map(|(v, c)| (smooth(v), *c)).collect();
    let all = curves.iter().flat_map(|(v, _)| v.iter().copied());
    let (lo, hi) = all.fold((f32::INFINITY, 0f32), |(lo, hi), v| (lo.min(v), hi.max(v)));
    if !lo.is_finite() {
        return sp_data::Image {
            width: w,
            height: h,
            rgb,
        };
    }
    let (llo, lhi) = (lo.log10(), hi.log10().max(lo.log10() + 1e-6));
    let mut put = |x: usize, y: usize, c: [u8; 3]| {
        if x < w && y < h {
            rgb[(y * w + x) * 3..][..3].copy_from_slice(&c);
        }
    };
    // axes and decade grid lines
    for x in left..w - right {
        put(x, h - bottom, [0, 0, 0]);
    }
    for y in top..=h - bottom {
        put(left, y, [0, 0, 0]);
    }
    let y_of = |v: f32| top + (((lhi - v.log10()) / (lhi - llo)) * ph as f32).round() as usize;
    let mut decade = llo.ceil();
    while decade <= lhi {
        let y = y_of(10f32.powf(decade));
        for x in (left..w - right).step_by(3) {
            put(x, y, [190, 190, 190]);
        }
        decade += 1.0;
    }
    for (values, colour) in &curves {
        let n = values.len().max(2);
        let mut prev: Option<(usize, usize)> = None;
        for (i, &v) in values.iter().enumerate() {
            let x = left + 1 + i * (pw - 1) / (n - 1);
            let y = y_of(v);
            if let Some((px, py)) = prev {
                let steps = px.abs_diff(x).max(py.abs_diff(y)).max(1);
                for s in 0..=steps {
                    let t = s as f32 / steps as f32;
                    let (xx, yy) = (
                        px as f32 + t * (x as f32 - px as f32),
                        py as f32 + t * (y as f32 - py as f32),
                    );
                    put(xx.round() as usize, yy.round() as usize, *colour);
                    put(xx.round() as usize, yy.round() as usize + 1, *colour);
                }
            }
            prev = Some((x, y));
        }
    }
    sp_data::Image {
        width: w,
        height: h,
        rgb,
    }
}

/// A PNG bar chart of rates in [0, 1] with error bars (one colour per bar).
pub fn png_bars(bars: &[(f64, f64, [u8; 3])], size: [usize; 2]) -> sp_data::Image {
    let [h, w] = size;
    let mut rgb = vec![255u8; w * h * 3];
    let (bottom, top) = (8usize, 8usize);
    let ph = h - top - bottom;
    let slot = w / bars.len().max(1);
    let mut put = |x: usize, y: usize, c: [u8; 3]| {
        if x < w && y < h {
            rgb[(y * w + x) * 3..][..3].copy_from_slice(&c);
        }
    };
    let y_of = |v: f64| top + ((1.0 - v.clamp(0.0, 1.0)) * ph as f64).round() as usize;
    for x in 0..w {
        put(x, h - bottom, [0, 0, 0]);
        for q in [0.25, 0.5, 0.75, 1.0] {
            if x % 3 == 0 {
                put(x, y_of(q), [200, 200, 200]);
            }
        }
    }
    for (i, &(rate, err, colour)) in bars.iter().enumerate() {
        let (x0, x1) = (i * slot + slot / 5, (i + 1) * slot - slot / 5);
        for x in x0..x1 {
            for y in y_of(rate)..h - bottom {
                put(x, y, colour);
            }
        }
        let xm = (x0 + x1) / 2;
        for y in y_of(rate + err)..=y_of(rate - err) {
            put(xm, y, [0, 0, 0]);
        }
        for x in xm.saturating_sub(4)..=xm + 4 {
            put(x, y_of(rate + err), [0, 0, 0]);
            put(x, y_of(rate - err), [0, 0, 0]);
        }
    }
    sp_data::Image {
        width: w,
        height: h,
        rgb,
    }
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
