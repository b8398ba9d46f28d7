//! `reg collect`: roll a policy in a native env and write a D4RL-layout dataset.

use anyhow::Context;
use indicatif::ProgressBar;
use reg::data::collect::{collect, CollectConfig};
use reg::policy::{Policy, RandomPolicy};
use std::path::PathBuf;

/// Arguments of `reg collect`.
#[derive(clap::Args)]
pub struct Args {
    /// Environment (`hopper`, `antmaze-umaze`, a D4RL dataset name, ...).
    #[arg(long)]
    env: String,
    /// `random`, or a checkpoint file to roll out.
    #[arg(long, default_value = "random")]
    policy: String,
    /// Steps (rows) to collect.
    #[arg(long)]
    steps: Option<usize>,
    /// Stop after this many finished episodes (whichever of --steps/--episodes comes first).
    #[arg(long)]
    episodes: Option<usize>,
    /// Seed of the env resets and the policy/noise RNG.
    #[arg(long, allow_negative_numbers = true, value_parser = reg::cli::parse_seed, default_value_t = 0)]
    seed: u64,
    /// Output HDF5 file (written as FILE.partial, renamed when complete).
    #[arg(long)]
    out: PathBuf,
    /// Standard deviation of Gaussian noise added to each action (then clipped to [-1, 1]).
    #[arg(long, default_value_t = 0.0)]
    noise: f64,
    /// Act with the policy's deterministic (mean) action. The default samples from the
    /// stochastic policy, as D4RL's generation did. Recorded as `metadata/deterministic`.
    #[arg(long)]
    deterministic: bool,
    /// Replace --out if it exists.
    #[arg(long)]
    force: bool,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
}

fn load_policy(
    spec: &str,
    env: &str,
    obs_dim: usize,
    act_dim: usize,
) -> anyhow::Result<(Box<dyn Policy>, String)> {
    if spec == "random" {
        return Ok((
            Box::new(RandomPolicy::new(obs_dim, act_dim)),
            "random".into(),
        ));
    }
    let (header, policy) = reg::algo::load_policy_with_header(std::path::Path::new(spec))
        .with_context(|| format!("--policy {spec}: loading the checkpoint"))?;
    // As `reg eval`: a policy acts only in the env it was trained for (hopper's widths are
    // also hopper-v5's).
    let canonical = reg::eval::canonical_env(env).with_context(|| format!("--env {env}"))?;
    if !reg::eval::same_env(&header.env, &canonical) {
        anyhow::bail!(
            "--policy {spec}: the checkpoint was trained for env {}, not {canonical}",
            header.env
        );
    }
    if policy.obs_dim() != obs_dim || policy.act_dim() != act_dim {
        anyhow::bail!(
            "--policy {spec}: the checkpoint (trained for env {}) has observation/action widths {}/{}, this env needs {obs_dim}/{act_dim}",
            header.env,
            policy.obs_dim(),
            policy.act_dim()
        );
    }
    // `metadata/algorithm`: the trainer's algorithm, the first word of the policy's description.
    let describe = policy.describe();
    let algorithm = describe
        .split_whitespace()
        .next()
        .unwrap_or("checkpoint")
        .to_string();
    Ok((policy, algorithm))
}

/// Runs `reg collect`.
pub fn run(args: Args) -> anyhow::Result<()> {
    if args.steps.is_none() && args.episodes.is_none() {
        anyhow::bail!("give --steps N and/or --episodes K");
    }
    if args.steps == Some(0) || args.episodes == Some(0) {
        anyhow::bail!("--steps/--episodes must be at least 1");
    }
    let mut env = reg::envs::make(&args.env).with_context(|| format!("--env {}", args.env))?;
    let (policy, algorithm) = load_policy(&args.policy, &args.env, env.obs_dim(), env.act_dim())?;
    let policy_file = std::path::Path::new(&args.policy);
    reg::data::prepare_output(&args.out, args.force, &[policy_file]).context("--out")?;
    let cfg = CollectConfig {
        steps: args.steps,
        episodes: args.episodes,
        seed: args.seed,
        noise: args.noise,
        algorithm,
        deterministic: args.deterministic,
    };
    let bar = if args.quiet {
        ProgressBar::hidden()
    } else if let Some(n) = args.steps {
        ProgressBar::new(n as u64)
    } else {
        ProgressBar::new_spinner()
    };
    bar.set_style(
        reg::cli::progress_style("{elapsed_precise} [{bar:40}] {pos}/{len} steps {rate} eta {eta}")
            .progress_chars("=> "),
    );
    let started = std::time::Instant::now();
    let stats = collect(env.as_mut(), policy.as_ref(), &cfg, &args.out, &mut |n| {
        bar.set_position(n as u64)
    })
    .with_context(|| format!("collecting {} into {}", args.env, args.out.display()))?;
    bar.finish_and_clear();
    let secs = started.elapsed().as_secs_f64();
    let mean = if stats.returns.is_empty() {
        "-".to_string()
    } else {
        format!(
            "{:.2}",
            stats.returns.iter().sum::<f64>() / stats.returns.len() as f64
        )
    };
    // Episodes as `reg dataset info` counts them: the ended ones and a cut last one.
    let cut = usize::from(stats.unfinished_rows > 0);
    let cut_note = if cut > 0 {
        format!(", 1 cut at the end after {} steps", stats.unfinished_rows)
    } else {
        String::new()
    };
    println!(
        "wrote {}: {} steps, {} episodes ({} terminals, {} timeouts{cut_note}), mean return {mean} (ended episodes), {:.0} steps/s",
        args.out.display(),
        stats.steps,
        stats.episodes + cut,
        stats.terminals,
        stats.timeouts,
        stats.steps as f64 / secs.max(1e-9)
    );
    Ok(())
}
