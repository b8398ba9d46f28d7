//! `reg bench`: speed of training, evaluation and the native simulation, plus peak memory
//! (library code in `reg::bench`).

use anyhow::Context;
use reg::bench::{
    env_benchmarks, eval_benchmarks, peak_memory, train_benchmarks, EnvBenchConfig,
    EvalBenchConfig, Report, TrainBenchConfig, SAC_ROWS,
};
use std::path::PathBuf;

/// A group of measurements.
#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum Suite {
    /// Env steps/s and bare mj_step/s per environment.
    Env,
    /// Gradient steps/s of REG (λ = 0.4 and 0), IQL, BC and SAC (update alone and whole loop),
    /// and the matmul GFLOP/s bounding them.
    Train,
    /// Env steps/s of a deterministic policy evaluation, and the policy forward alone.
    Eval,
}

/// Arguments of `reg bench`.
#[derive(clap::Args)]
pub struct Args {
    /// Measurement groups to run (repeatable or comma-separated). Default: all three, except
    /// that `--env` alone selects the simulation group only.
    #[arg(long, value_enum, value_delimiter = ',')]
    only: Vec<Suite>,
    /// Env steps timed per environment (the bare-physics loop times steps × frame_skip
    /// mj_steps on the same model).
    #[arg(long, default_value_t = 10_000)]
    steps: usize,
    /// Timed repetitions of each measurement; the best rate is reported (the least
    /// disturbed by other work on the machine).
    #[arg(long, default_value_t = 3)]
    repeats: usize,
    /// Environments of the simulation group (repeatable); default: hopper, walker2d,
    /// halfcheetah, ant.
    #[arg(long = "env")]
    envs: Vec<String>,
    /// Seed of the resets and the random actions (and of the synthetic training data).
    #[arg(long, allow_negative_numbers = true, value_parser = reg::cli::parse_seed, default_value_t = 0)]
    seed: u64,
    /// Timed gradient steps per algorithm and repetition (after 5 untimed ones).
    #[arg(long, default_value_t = 50)]
    train_steps: usize,
    /// Rows of the training group to run (repeatable): reg, reg_lambda0, iql, bc, sac (the SAC
    /// update alone), sac_loop (the whole `reg sac` iteration on hopper), sac_plain (the plain
    /// sequential SAC update, only when named); default all but sac_plain.
    #[arg(long = "train-algo")]
    train_algos: Vec<String>,
    /// Train with the straightforward candle formulation instead of the fused CPU kernels
    /// (identical results; for before/after comparisons).
    #[arg(long)]
    reference_kernels: bool,
    /// Env of the training group's REG, IQL and BC rows: the synthetic data has its widths and
    /// each row trains the networks `reg train` gives that algorithm there (antmaze-umaze:
    /// REG and BC [256, 256, 128, 64] swish, IQL 256×256 ReLU; locomotion 256×256 ReLU).
    #[arg(long, default_value = "hopper")]
    train_env: String,
    /// Minibatch size of the training group's REG, IQL and BC rows; default each algorithm's
    /// own `reg train` default (REG and BC 512, IQL 256).
    #[arg(long)]
    batch_size: Option<usize>,
    /// Minibatch size of the training group's SAC rows.
    #[arg(long, default_value_t = 256)]
    sac_batch_size: usize,
    /// Episodes of the evaluation group (hopper).
    #[arg(long, default_value_t = 10)]
    eval_episodes: usize,
    /// Evaluate this checkpoint's policy (trained on hopper) instead of a freshly
    /// initialised 256×256 one, whose episodes end early.
    #[arg(long)]
    eval_ckpt: Option<PathBuf>,
    /// Print the report as JSON instead of a table.
    #[arg(long)]
    json: bool,
}

/// Runs `reg bench`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let suites = if !args.only.is_empty() {
        args.only.clone()
    } else if !args.envs.is_empty() {
        vec![Suite::Env]
    } else {
        vec![Suite::Env, Suite::Train, Suite::Eval]
    };
    let mut report = Report::new();
    if report.machine.build != "release" {
        eprintln!("warning: this is a debug build; benchmark numbers are only meaningful from `cargo build --release`");
    }
    if suites.contains(&Suite::Env) {
        let mut config = EnvBenchConfig {
            steps: args.steps,
            seed: args.seed,
            repeats: args.repeats,
            ..EnvBenchConfig::default()
        };
        if !args.envs.is_empty() {
            config.envs = args.envs.clone();
        }
        report.extend(env_benchmarks(&config).context("simulation benchmark failed")?);
    }
    if suites.contains(&Suite::Train) {
        let mut config = TrainBenchConfig {
            steps: args.train_steps,
            batch_size: args.batch_size,
            repeats: args.repeats,
            seed: args.seed,
            fused: !args.reference_kernels,
            sac_batch_size: args.sac_batch_size,
            env: args.train_env.clone(),
            ..TrainBenchConfig::default()
        };
        if !args.train_algos.is_empty() {
            for name in &args.train_algos {
                let offline = config.algos.iter().any(|(label, _, _)| label == name);
                if !offline && !SAC_ROWS.contains(&name.as_str()) {
                    anyhow::bail!(
                        "--train-algo {name:?}: expected one of reg, reg_lambda0, iql, bc, sac, sac_loop, sac_plain"
                    );
                }
            }
            config
                .algos
                .retain(|(label, _, _)| args.train_algos.contains(label));
            config.sac_rows = SAC_ROWS
                .iter()
                .filter(|row| args.train_algos.iter().any(|a| a == *row))
                .map(|row| row.to_string())
                .collect();
        }
        report.extend(train_benchmarks(&config).context("training benchmark failed")?);
    }
    if suites.contains(&Suite::Eval) {
        let config = EvalBenchConfig {
            episodes: args.eval_episodes,
            ckpt: args.eval_ckpt.clone(),
            repeats: args.repeats,
            seed: args.seed,
            ..EvalBenchConfig::default()
        };
        report.extend(eval_benchmarks(&config).context("evaluation benchmark failed")?);
    }
    // Peak memory is that of training and evaluation (the simulation group alone allocates
    // next to nothing, and its rows stay one per env).
    if suites.contains(&Suite::Train) || suites.contains(&Suite::Eval) {
        report.extend(peak_memory());
    }
    if args.json {
        println!("{}", report.to_json());
    } else {
        print!("{}", report.to_table());
    }
    Ok(())
}
