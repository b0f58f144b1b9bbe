//! The progress of long commands (collect, eval): a bar with rate and ETA on a terminal; where
//! no bar is drawn (a log file, a CI transcript) a line for every tenth of the work, as `train`
//! prints its steps.

use std::time::Duration;

use indicatif::{ProgressBar, ProgressStyle};

/// A bar over `len` items labelled `what`; in a log, a watcher thread prints a line at each
/// tenth done and stops when the bar is finished or dropped.
pub fn progress_bar(len: u64, what: &str) -> ProgressBar {
    let bar = ProgressBar::new(len);
    bar.set_style(
        ProgressStyle::with_template(&format!(
            "{what} {{bar:30}} {{pos}}/{{len}} [{{elapsed_precise}} < {{eta_precise}}, {{per_sec}}] {{msg}}"
        ))
        .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    if bar.is_hidden() && len > 0 {
        let weak = bar.downgrade();
        let what = what.to_string();
        std::thread::spawn(move || {
            let tenth = len.div_ceil(10).max(1);
            let mut printed = 0;
            while let Some(bar) = weak.upgrade() {
                let done = bar.position();
                if done / tenth > printed / tenth || (done == len && printed < len) {
                    let rate = done as f64 / bar.elapsed().as_secs_f64().max(1e-9);
                    eprintln!(
                        "{what}: {done}/{len}, {rate:.1}/s, eta {:.0} s",
                        (len - done.min(len)) as f64 / rate.max(1e-9)
                    );
                    printed = done;
                }
                if bar.is_finished() || done >= len {
                    break;
                }
                drop(bar);
                std::thread::sleep(Duration::from_millis(500));
            }
        });
    }
    bar
}
