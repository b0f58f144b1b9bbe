//! The machine a measurement ran on, as reports and bench JSONs state it: CPU model, cores,
//! and the load average when asked.

/// `<CPU model>, <N> cores` (the model from /proc/cpuinfo on Linux, "unknown CPU" elsewhere).
pub fn describe() -> String {
    let model = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|text| {
            text.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split_once(':'))
                .map(|(_, v)| v.trim().to_string())
        })
        .unwrap_or_else(|| "unknown CPU".into());
    let cores = std::thread::available_parallelism().map_or(1, usize::from);
    format!("{model}, {cores} cores")
}

/// The 1-minute load average (Linux), for telling a busy machine from a quiet one.
pub fn load_average() -> Option<f64> {
    std::fs::read_to_string("/proc/loadavg")
        .ok()?
        .split_whitespace()
        .next()?
        .parse()
        .ok()
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_description_names_the_cores() {
        let text = super::describe();
        assert!(text.ends_with(" cores") && !text.starts_with(','), "{text}");
    }
}
