//! Grids of training runs (dataset × algo × seed) from a small TOML spec, behind `reg sweep`.
//!
//! - [`Spec`]: the spec file, parsed and checked (errors name the file and the key);
//!   [`Spec::runs`] expands it into [`SweepRun`]s, each one `reg train` command and run dir
//!   `<out>/<dataset>/<label>/seed<S>/`.
//! - [`SweepRun::state`]: what a run dir holds ([`RunState`]): finished, resumable, or fresh.
//!   This makes a sweep idempotent and chunkable: rerunning it skips finished runs and
//!   continues interrupted ones from their newest checkpoint.
//! - [`run_sweep`]: runs the pending runs as subprocesses, N at a time, and writes each
//!   finished run's `summary.json` ([`RunSummary`]).
//! - [`ResultsTable`]: the paper's Table-1 layout (rows datasets, columns algo labels, mean ±
//!   std over seeds of the final normalized score) from the summaries; markdown and JSON.
//! - [`Speeds`]: the training speed each label's runs logged, and [`steps_left`]: what a
//!   `--dry-run` plans the rest of the grid with.
//! - [`slurm_script`]: the same grid as a Slurm job array; [`plot_datasets`]: learning curves.
//!
//! The spec format (every key below; unknown keys are errors):
//!
//! ```toml
//! out = "results"                 # output root; relative paths are relative to the cwd
//! steps = 100000                  # gradient steps of every run
//! seeds = [0, 1, 2]
//! datasets = ["data/generated/hopper-medium-v2.hdf5"]
//! eval_every = 10000              # optional, as `reg train --eval-every`
//! eval_episodes = 10              # optional
//! checkpoint_every = 10000        # optional
//!
//! [[algos]]
//! label = "reg"                   # column of the table and run-dir name
//! algo = "reg"                    # reg | iql | bc
//!
//! [[algos]]
//! label = "reg-lambda0"
//! algo = "reg"
//! overrides = { lambda = 0 }      # alpha, lambda, pg_baseline, batch, eval_every,
//!                                 # eval_episodes, log_every, checkpoint_every, env, and
//!                                 # any other config.json key (expectile = 0.9, ...)
//! ```

mod execute;
mod plan;
mod slurm;
mod spec;
mod summary;
mod table;

pub use execute::*;
pub use plan::*;
pub use slurm::*;
pub use spec::*;
pub use summary::*;
pub use table::*;

use crate::algo::AlgoError;
use crate::run::RunError;
use std::path::{Path, PathBuf};

/// The markers around the results table in a markdown file (`--report --markdown FILE`),
/// for a table of final scores; a table averaged over the last K evaluations has its own,
/// `<!-- results:last-K:begin -->` ([`ResultsTable::markers`]).
pub const BEGIN_MARKER: &str = "<!-- results:begin -->";
/// See [`BEGIN_MARKER`].
pub const END_MARKER: &str = "<!-- results:end -->";

/// A sweep error.
#[derive(Debug, thiserror::Error)]
pub enum SweepError {
    /// The spec file is malformed (the message names the key).
    #[error("{path}: {message}")]
    Spec {
        /// The spec file.
        path: PathBuf,
        /// What is wrong, naming the key.
        message: String,
    },
    /// A file could not be read or written (the OS error is the `source`).
    #[error("cannot access {path}")]
    Io {
        /// The file or directory.
        path: PathBuf,
        /// What went wrong.
        source: std::io::Error,
    },
    /// A run directory or markdown file does not hold what it should.
    #[error("{path}: {message}")]
    Content {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// Reading checkpoints or writing files through the trainer's helpers.
    #[error(transparent)]
    Algo(#[from] AlgoError),
    /// A run directory's files.
    #[error(transparent)]
    Run(#[from] RunError),
    /// Drawing the learning curves.
    #[error(transparent)]
    Plot(#[from] crate::plot::PlotError),
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> SweepError + '_ {
    move |source| SweepError::Io {
        path: path.to_path_buf(),
        source,
    }
}
