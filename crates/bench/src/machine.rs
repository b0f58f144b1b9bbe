//! The machine a measurement ran on, as reports and bench JSONs state it: CPU model, cores,
//! the vector extensions that decide kernel speed, memory, the load average when asked, and
//! the memory read bandwidth (measured), which bounds a batch-1 denoising step from below.

use std::time::Instant;

use rayon::prelude::*;

/// The CPU flags (from /proc/cpuinfo) that matter to f32 / bf16 / int8 kernels.
const KERNEL_FLAGS: &[&str] = &[
    "avx2",
    "fma",
    "avx512f",
    "avx512bw",
    "avx512vl",
    "avx512_vnni",
    "avx512_bf16",
    "amx_tile",
    "amx_bf16",
    "amx_int8",
];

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

/// Which of [`KERNEL_FLAGS`] this CPU has (empty where /proc/cpuinfo is not readable).
pub fn kernel_flags() -> Vec<&'static str> {
    let flags = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|text| {
            text.lines()
                .find(|l| l.starts_with("flags"))
                .and_then(|l| l.split_once(':'))
                .map(|(_, v)| v.split_whitespace().map(str::to_string).collect::<Vec<_>>())
        })
        .unwrap_or_default();
    KERNEL_FLAGS
        .iter()
        .copied()
        .filter(|f| flags.iter().any(|g| g == f))
        .collect()
}

/// Total memory in GiB (Linux).
pub fn memory_gib() -> Option<f64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let kib: f64 = text
        .lines()
        .find(|l| l.starts_with("MemTotal:"))?
        .split_whitespace()
        .nth(1)?
        .parse()
        .ok()?;
    Some(kib / (1024.0 * 1024.0))
}

/// Memory read bandwidth in GB/s on rayon's threads (those our kernels run on): the best of
/// `repeats` parallel passes summing a 512 MiB buffer, far larger than any cache.
pub fn read_bandwidth_gbs(repeats: usize) -> f64 {
    const WORDS: usize = 64 << 20; // 64 Mi u64 = 512 MiB
    let buffer: Vec<u64> = (0..WORDS as u64).collect();
    let bytes = (WORDS * std::mem::size_of::<u64>()) as f64;
    (0..repeats.max(1))
        .map(|_| {
            let start = Instant::now();
            let sum = buffer
                .par_chunks(1 << 16)
                .map(|chunk| chunk.iter().fold(0u64, |a, &b| a.wrapping_add(b)))
                .reduce(|| 0, u64::wrapping_add);
            std::hint::black_box(sum);
            bytes / start.elapsed().as_secs_f64() / 1e9
        })
        .fold(0.0, f64::max)
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_description_names_the_cores() {
        let text = super::describe();
        assert!(text.ends_with(" cores") && !text.starts_with(','), "{text}");
    }

    #[test]
    fn the_bandwidth_is_a_positive_rate() {
        let gbs = super::read_bandwidth_gbs(1);
        assert!(gbs.is_finite() && gbs > 0.0, "{gbs}");
    }
}
