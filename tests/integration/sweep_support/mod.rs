//! What the `reg sweep` tests share: the `reg` child run in a scratch directory, its output,
//! small random hopper datasets and specs of tiny runs.
//!
//! Datasets are written by a `reg collect` child (never in the test process), so no HDF5 file
//! is open there while `reg` children are spawned (data_malformed's `write` on HDF5 locks).

use std::path::Path;
use std::process::{Command, Output};

pub fn reg(dir: &Path, args: &[&str]) -> Output {
    crate::train_support::output(
        Command::new(env!("CARGO_BIN_EXE_reg"))
            .args(args)
            .current_dir(dir),
    )
}

pub fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).to_string()
}

pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).to_string()
}

/// A random-policy hopper dataset of 2000 steps at `dir/name`, by `reg collect`.
pub fn collect(dir: &Path, name: &str, seed: u64) {
    let o = reg(
        dir,
        &[
            "collect",
            "--env",
            "hopper",
            "--policy",
            "random",
            "--steps",
            "2000",
            "--seed",
            &seed.to_string(),
            "--out",
            name,
            "--quiet",
        ],
    );
    assert!(o.status.success(), "reg collect: {}", stderr(&o));
}

/// A spec of 200-step runs (checkpoint at 100) over `datasets` with `algos` (TOML
/// `[[algos]]` entries) and `seeds`.
pub fn tiny_spec(datasets: &[&str], seeds: &[u64], algos: &str) -> String {
    format!(
        "out = \"results\"\nsteps = 200\nseeds = {seeds:?}\ndatasets = {datasets:?}\n\
         eval_every = 100\neval_episodes = 2\ncheckpoint_every = 100\n\n{algos}"
    )
}
