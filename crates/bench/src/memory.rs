//! Peak resident memory of this process over a span of work, from Linux's /proc: writing `5` to
//! /proc/self/clear_refs resets the high-water mark (VmHWM) to the current RSS (Linux 4.0+), and
//! /proc/self/status reports it. The PyTorch peer measures its steps the same way.

/// A measurement span started by [`PeakRss::reset`].
pub struct PeakRss(());

impl PeakRss {
    /// Resets the high-water mark; None where /proc does not allow it (not Linux).
    pub fn reset() -> Option<Self> {
        std::fs::write("/proc/self/clear_refs", "5")
            .ok()
            .map(|_| Self(()))
    }

    /// The highest RSS since the reset, in MiB.
    pub fn peak_mib(&self) -> Option<f64> {
        let status = std::fs::read_to_string("/proc/self/status").ok()?;
        let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
        let kib: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
        Some(kib / 1024.0)
    }
}
