//! The progress of a run: a bar with loss, rate and ETA on a terminal, a line every 10% of the
//! run where no bar is drawn (logs, CI transcripts).

use std::time::Instant;

use indicatif::{ProgressBar, ProgressStyle};

pub(super) struct Progress<'a> {
    bar: Option<&'a ProgressBar>,
    total_steps: usize,
    first_step: usize,
}

impl<'a> Progress<'a> {
    pub(super) fn new(bar: Option<&'a ProgressBar>, total_steps: usize, first_step: usize) -> Self {
        if let Some(bar) = bar {
            bar.set_length(total_steps as u64);
            bar.set_position(first_step as u64);
            bar.set_style(
                ProgressStyle::with_template("{msg} [{bar:30}] {pos}/{len} steps {per_sec} eta {eta}")
                    .unwrap_or_else(|_| ProgressStyle::default_bar()),
            );
        }
        Self {
            bar,
            total_steps,
            first_step,
        }
    }

    /// `done` steps of the schedule are done, the last with loss `loss`; this process started
    /// at `start`.
    pub(super) fn step_done(&self, done: usize, loss: f32, start: Instant) {
        let Some(bar) = self.bar else { return };
        bar.set_message(format!("loss {loss:.4}"));
        bar.inc(1);
        if bar.is_hidden() && done.is_multiple_of((self.total_steps / 10).max(1)) {
            let rate = (done - self.first_step) as f64 / start.elapsed().as_secs_f64().max(1e-9);
            eprintln!(
                "step {done}/{}: loss {loss:.4}, {rate:.2} steps/s, eta {:.0} s",
                self.total_steps,
                (self.total_steps - done) as f64 / rate
            );
        }
    }
}
