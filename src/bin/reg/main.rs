//! `reg`: offline RL on natively simulated MuJoCo. Each subcommand lives in its own module
//! and calls into the library.

mod bench;
mod collect;
mod dataset;
mod eval;
mod figure;
mod inspect;
mod make_dataset;
mod maze_check;
mod plot;
mod rollout;
mod sac;
mod score;
mod sweep;
mod train;

use clap::{Parser, Subcommand};
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "reg",
    version,
    propagate_version = true,
    about = "Offline RL (REG, IQL, BC) on native MuJoCo D4RL environments"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Train a policy offline (REG, IQL or BC) on a D4RL-layout HDF5 dataset.
    Train(train::Args),
    /// Evaluate a checkpoint in its native env (the same as the `reg-eval` binary).
    Eval(eval::Args),
    /// Roll a policy out in a native env and write a D4RL-layout dataset.
    Collect(collect::Args),
    /// Inspect or combine datasets.
    Dataset(dataset::Args),
    /// D4RL's dataset recipe (random, medium, medium-replay, expert, medium-expert) from a
    /// `reg sac` run.
    MakeDataset(make_dataset::Args),
    /// How well a goal-reaching ant (`reg sac --env antgoal`) gets through the AntMaze mazes.
    MazeCheck(maze_check::Args),
    /// Train SAC online in a native env (run directory with checkpoints and replay.hdf5).
    Sac(sac::Args),
    /// D4RL normalized score of an undiscounted return.
    Score(score::Args),
    /// Roll out a random policy and print the returns (a quick check of an env).
    Rollout(rollout::Args),
    /// Measure training and simulation speed.
    Bench(bench::Args),
    /// Figures of the paper that need no training run (`reg figure regression`).
    Figure(figure::Args),
    /// Learning curves of training runs: normalized score and OPG diagnostics.
    Plot(plot::Args),
    /// Where a REG or IQL checkpoint's critic puts the policy's weights in a dataset.
    Inspect(inspect::Args),
    /// Run a grid of training runs (dataset × algo × seed) from a TOML spec; results table.
    Sweep(sweep::Args),
}

/// Multiply-adds below which a matmul runs on one thread.
const GEMM_THREADING_THRESHOLD: usize = 8_000_000;

fn main() -> ExitCode {
    reg::cli::quiet_on_broken_pipe();
    // Candle's pool for large elementwise ops spin-waits on its worker at every op, which
    // costs more than the op on a busy or SMT-shared 2-core machine (docs/BENCHMARKS.md);
    // results do not depend on it. Set before the first candle op: candle reads it once.
    if std::env::var_os("CANDLE_NUM_THREADS").is_none() {
        std::env::set_var("CANDLE_NUM_THREADS", "1");
    }
    // Without RAYON_NUM_THREADS candle re-reads /proc/cpuinfo at every matmul to count the
    // cores (a few percent of a training step); pin it to the pool size rayon picks anyway.
    if std::env::var_os("RAYON_NUM_THREADS").is_none() {
        let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
        std::env::set_var("RAYON_NUM_THREADS", threads.to_string());
    }
    // gemm splits a product over the threads from 0.6M multiply-adds on; below ~10M the
    // split costs more than it saves here (a first layer, 512×14·14×256: 122 µs on one thread,
    // 246 µs on two; docs/BENCHMARKS.md). Same results either way: gemm never splits a sum.
    gemm::set_threading_threshold(GEMM_THREADING_THRESHOLD);
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Train(a) => train::run(a),
        Command::Eval(a) => eval::run(a),
        Command::Collect(a) => collect::run(a),
        Command::Dataset(a) => dataset::run(a),
        Command::MakeDataset(a) => make_dataset::run(a),
        Command::MazeCheck(a) => maze_check::run(a),
        Command::Sac(a) => sac::run(a),
        Command::Score(a) => score::run(a),
        Command::Rollout(a) => rollout::run(a),
        Command::Bench(a) => bench::run(a),
        Command::Figure(a) => figure::run(a),
        Command::Plot(a) => plot::run(a),
        Command::Inspect(a) => inspect::run(a),
        Command::Sweep(a) => sweep::run(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
