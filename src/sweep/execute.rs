//! Running a sweep's pending runs as `reg train` subprocesses, N at a time ([`run_sweep`]).

use super::slurm::shell_line;
use super::spec::{RunState, SweepRun};
use super::summary::{write_summary, RunSummary};
use super::SweepError;
use crate::run::{CONFIG_FILE, LOG_FILE};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::Instant;

/// How to run a sweep.
#[derive(Debug, Clone, PartialEq)]
pub struct SweepOptions {
    /// The `reg` binary.
    pub program: PathBuf,
    /// Runs in parallel.
    pub workers: usize,
}

impl SweepOptions {
    /// `RAYON_NUM_THREADS` of each run: the cores shared among the workers.
    pub fn threads_per_run(&self) -> usize {
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        (cores / self.workers.max(1)).max(1)
    }
}

/// A run that did not finish.
#[derive(Debug, Clone, PartialEq)]
pub struct RunFailure {
    /// Position in the grid.
    pub index: usize,
    /// `dataset/label/seedS`.
    pub name: String,
    /// Exit code (None: killed by a signal, or it never started).
    pub exit_code: Option<i32>,
    /// What happened.
    pub message: String,
    /// The last lines of its `train.log`.
    pub log_tail: String,
}

/// What [`run_sweep`] reports as it goes.
#[derive(Debug)]
pub enum Event<'a> {
    /// A finished run (summary present) was left alone.
    Skipped(&'a SweepRun),
    /// A run started (`position` of `pending` this invocation runs).
    Started {
        /// The run.
        run: &'a SweepRun,
        /// Fresh, resumed, or summary only.
        state: &'a RunState,
        /// 1-based position among this invocation's runs.
        position: usize,
        /// Runs this invocation starts.
        pending: usize,
    },
    /// A run finished and its summary is written.
    Finished {
        /// The run.
        run: &'a SweepRun,
        /// Its summary.
        summary: &'a RunSummary,
    },
    /// A run another `reg sweep` holds (its `train.log` is locked) was left to it.
    Busy(&'a SweepRun),
    /// A run failed.
    Failed(&'a RunFailure),
}

/// What a sweep did.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SweepOutcome {
    /// Runs already finished before (skipped).
    pub skipped: usize,
    /// Runs finished now.
    pub finished: usize,
    /// Runs left to the other `reg sweep` that is running them (`dataset/label/seedS`).
    pub busy: Vec<String>,
    /// Runs that failed.
    pub failed: Vec<RunFailure>,
}

/// The last `n` lines of `path` (empty if unreadable).
fn tail(path: &Path, n: usize) -> String {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let lines: Vec<&str> = text.lines().collect();
    lines[lines.len().saturating_sub(n)..].join("\n")
}

/// Why [`execute`] did not bring a run to its summary.
enum NotDone {
    /// Another `reg sweep` is running it: not a failure of this one.
    Busy,
    /// It failed.
    Failed(RunFailure),
}

impl From<RunFailure> for NotDone {
    fn from(f: RunFailure) -> Self {
        NotDone::Failed(f)
    }
}

/// Brings one run to its summary: runs `reg train` (fresh or `--resume`) unless only the
/// summary is missing. `announce` gets the state found once the run is locked.
fn execute(
    run: &SweepRun,
    opts: &SweepOptions,
    announce: impl FnOnce(&RunState),
) -> Result<RunSummary, NotDone> {
    let fail = |exit_code, message: String| RunFailure {
        index: run.index,
        name: run.name(),
        exit_code,
        message,
        log_tail: tail(&run.train_log_path(), 20),
    };
    let io_fail = |e: std::io::Error| fail(None, format!("{}: {e}", run.dir.display()));
    std::fs::create_dir_all(&run.dir).map_err(io_fail)?;
    let mut log = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(run.train_log_path())
        .map_err(io_fail)?;
    // Keeps a second `reg sweep` off a run in progress. The child holds the lock too (its
    // stdout is this file), so it lasts as long as `reg train` runs.
    match log.try_lock() {
        Ok(()) => {}
        Err(std::fs::TryLockError::WouldBlock) => return Err(NotDone::Busy),
        Err(std::fs::TryLockError::Error(e)) => return Err(io_fail(e).into()),
    }
    // Found again under the lock: another sweep may have finished it meanwhile.
    let state = run.state().map_err(|e| fail(None, format!("{e:#}")))?;
    announce(&state);
    let mut command = run.command(&opts.program);
    match &state {
        RunState::Done => {
            return RunSummary::read(&run.summary_path())
                .map_err(|e| fail(None, format!("{e:#}")).into())
        }
        RunState::Finished => {
            return write_summary(run, command, None)
                .map_err(|e| fail(None, format!("{e:#}")).into())
        }
        RunState::Resume { .. } => command.push("--resume".into()),
        RunState::Fresh => {
            // What a run that never reached its first checkpoint left behind.
            for stale in [LOG_FILE, CONFIG_FILE] {
                match std::fs::remove_file(run.dir.join(stale)) {
                    Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
                        return Err(io_fail(e).into())
                    }
                    _ => {}
                }
            }
            log.set_len(0).map_err(io_fail)?;
        }
    }
    let header = format!("# reg sweep: {}\n", shell_line(&command));
    let stderr = log
        .write_all(header.as_bytes())
        .and_then(|_| log.try_clone())
        .map_err(io_fail)?;
    let start = Instant::now();
    let status = std::process::Command::new(&command[0])
        .args(&command[1..])
        .env("RAYON_NUM_THREADS", opts.threads_per_run().to_string())
        .stdin(std::process::Stdio::null())
        .stdout(log)
        .stderr(stderr)
        .status()
        .map_err(|e| fail(None, format!("cannot start {}: {e}", command[0])))?;
    let wall = start.elapsed().as_secs_f64();
    if !status.success() {
        let message = match status.code() {
            Some(_) => "reg train failed".to_string(),
            None => format!("reg train was stopped ({status})"),
        };
        return Err(fail(status.code(), message).into());
    }
    write_summary(run, command, Some(wall)).map_err(|e| fail(None, format!("{e:#}")).into())
}

/// Runs every run of `runs` that is not finished, `opts.workers` at a time, each as a
/// `reg train` subprocess with its output in `train.log`, and writes their summaries. A
/// failed run, or one another `reg sweep` is running, is reported through `on_event` and in
/// the outcome; the others go on.
pub fn run_sweep(
    runs: &[SweepRun],
    opts: &SweepOptions,
    on_event: &(dyn Fn(Event) + Sync),
) -> Result<SweepOutcome, SweepError> {
    let mut outcome = SweepOutcome::default();
    let mut pending = Vec::new();
    for run in runs {
        if run.state()? == RunState::Done {
            outcome.skipped += 1;
            on_event(Event::Skipped(run));
        } else {
            pending.push(run);
        }
    }
    let next = AtomicUsize::new(0);
    let results = Mutex::new(Vec::new());
    std::thread::scope(|scope| {
        for _ in 0..opts.workers.clamp(1, pending.len().max(1)) {
            scope.spawn(|| loop {
                let i = next.fetch_add(1, Ordering::SeqCst);
                let Some(&run) = pending.get(i) else {
                    break;
                };
                let result = execute(run, opts, |state| {
                    on_event(Event::Started {
                        run,
                        state,
                        position: i + 1,
                        pending: pending.len(),
                    })
                });
                match &result {
                    Ok(summary) => on_event(Event::Finished { run, summary }),
                    Err(NotDone::Busy) => on_event(Event::Busy(run)),
                    Err(NotDone::Failed(failure)) => on_event(Event::Failed(failure)),
                }
                results
                    .lock()
                    .unwrap_or_else(|e| e.into_inner())
                    .push((run, result));
            });
        }
    });
    let mut results = results.into_inner().unwrap_or_else(|e| e.into_inner());
    results.sort_by_key(|(run, _)| run.index);
    for (run, result) in results {
        match result {
            Ok(_) => outcome.finished += 1,
            Err(NotDone::Busy) => outcome.busy.push(run.name()),
            Err(NotDone::Failed(f)) => outcome.failed.push(f),
        }
    }
    Ok(outcome)
}

/// Writes the summary of every run that finished without one (e.g. under Slurm); returns
/// how many it wrote. Runs nothing.
pub fn summarize_finished(runs: &[SweepRun], program: &Path) -> Result<usize, SweepError> {
    let mut written = 0;
    for run in runs {
        if run.state()? == RunState::Finished {
            write_summary(run, run.command(program), None)?;
            written += 1;
        }
    }
    Ok(written)
}
