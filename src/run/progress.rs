//! What the training loops show while they run: the progress bar, its loss readout, and the
//! steps per second of a log interval (the log's `steps_per_s`).

use indicatif::ProgressBar;
use std::time::Instant;

/// A progress bar over `total` steps starting at `position` on stderr, or a hidden one.
pub fn progress_bar(show: bool, total: usize, position: usize) -> ProgressBar {
    if !show {
        return ProgressBar::hidden();
    }
    let b = ProgressBar::new(total as u64);
    b.set_style(crate::cli::progress_style(
        "{elapsed_precise} [{wide_bar}] {pos}/{len} {rate} ETA {eta} {msg}",
    ));
    b.set_position(position as u64);
    b.reset_eta();
    b
}

/// `Some(mean)` as three decimals, `None` as `-` (the progress bar's loss readout).
pub fn fmt_mean(v: Option<f64>) -> String {
    v.map_or("-".to_string(), |v| format!("{v:.3}"))
}

/// The clock and step count of the current log interval (its `steps_per_s`).
pub struct Interval {
    start: Instant,
    steps: usize,
}

impl Default for Interval {
    fn default() -> Self {
        Interval::new()
    }
}

impl Interval {
    /// An interval starting now.
    pub fn new() -> Interval {
        Interval {
            start: Instant::now(),
            steps: 0,
        }
    }

    /// Counts one step.
    pub fn tick(&mut self) {
        self.steps += 1;
    }

    /// Steps per second so far (0 when no time has passed).
    pub fn rate(&self) -> f64 {
        let secs = self.start.elapsed().as_secs_f64();
        if secs > 0.0 {
            self.steps as f64 / secs
        } else {
            0.0
        }
    }

    /// Starts the next interval.
    pub fn reset(&mut self) {
        *self = Interval::new();
    }

    /// Restarts the clock but keeps the steps counted (time spent outside the steps).
    pub fn restart_clock(&mut self) {
        self.start = Instant::now();
    }
}
