//! `reg sac`: online Soft Actor-Critic in a native env (the agent D4RL's datasets came from).

use anyhow::{bail, Context};
use reg::algo::overrides::Overrides;
use reg::algo::sac::SacConfig;
use reg::algo::sac::{self as online, SacOptions};
use std::path::PathBuf;

/// Arguments of `reg sac`. Flags left out take the defaults shown, or on `--resume` the
/// run's stored `config.json`.
#[derive(clap::Args)]
pub struct Args {
    /// Environment (hopper, walker2d, halfcheetah, ant, pointmass, or a D4RL dataset name).
    #[arg(long, required_unless_present = "rebuild_replay")]
    env: Option<String>,
    /// Env steps in total, warm-up included [default: 1000000].
    #[arg(long)]
    steps: Option<usize>,
    /// Seed of the networks, the training env and every random draw [default: 0].
    #[arg(long, allow_negative_numbers = true, value_parser = reg::cli::parse_seed)]
    seed: Option<u64>,
    /// Uniform-random env steps before learning starts [default: 10000].
    #[arg(long)]
    warmup: Option<usize>,
    /// Minibatch size [default: 256].
    #[arg(long)]
    batch_size: Option<usize>,
    /// Replay buffer capacity in rows [default: 1000000].
    #[arg(long)]
    replay_size: Option<usize>,
    /// Evaluate every K env steps (and at every checkpoint and the end) [default: 10000].
    #[arg(long)]
    eval_every: Option<usize>,
    /// Episodes per evaluation; 0 = no evaluation [default: 10].
    #[arg(long)]
    eval_episodes: Option<usize>,
    /// Write ckpt_<step>.safetensors and replay.hdf5 every K env steps; 0 = only at the end
    /// [default: 10000].
    #[arg(long)]
    checkpoint_every: Option<usize>,
    /// A train line in log.jsonl every K env steps [default: 1000].
    #[arg(long)]
    log_every: Option<usize>,
    /// Also write the final replay buffer (D4RL layout) to this file.
    #[arg(long, value_name = "FILE")]
    dump_replay: Option<PathBuf>,
    /// Replace the --dump-replay file if it exists.
    #[arg(long)]
    force: bool,
    /// Continue the run in --out from its newest checkpoint and replay.hdf5 (the episode
    /// running at the checkpoint is discarded; --steps may be raised).
    #[arg(long)]
    resume: bool,
    /// Write replay.hdf5 of the run in --out from its action record (record/), up to its
    /// newest checkpoint, and exit (no training). The record is committed where the replay
    /// is too large to be; --resume rebuilds a missing replay.hdf5 by itself.
    #[arg(long, conflicts_with = "resume")]
    rebuild_replay: bool,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
    /// Run directory (config.json, log.jsonl, checkpoints, replay.hdf5).
    #[arg(long)]
    out: PathBuf,
    /// Any config.json keys, from a TOML file (or a run's own config.json); the flags above
    /// override it.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// One config.json key (repeatable): `--set hidden=[256,256,256] --set gamma=0.98`.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
}

impl Args {
    /// Applies every flag given explicitly.
    fn apply(&self, c: &mut SacConfig) {
        let set = |dst: &mut usize, v: Option<usize>| {
            if let Some(v) = v {
                *dst = v;
            }
        };
        set(&mut c.steps, self.steps);
        set(&mut c.warmup, self.warmup);
        set(&mut c.batch_size, self.batch_size);
        set(&mut c.replay_size, self.replay_size);
        set(&mut c.eval_every, self.eval_every);
        set(&mut c.eval_episodes, self.eval_episodes);
        set(&mut c.checkpoint_every, self.checkpoint_every);
        set(&mut c.log_every, self.log_every);
        if let Some(v) = self.seed {
            c.seed = v;
        }
    }
}

/// Runs `reg sac`.
pub fn run(args: Args) -> anyhow::Result<()> {
    if args.rebuild_replay {
        let (path, rows) = online::rebuild_replay_file(&args.out)?;
        println!(
            "{rows} replay rows rebuilt from the action record: {}",
            path.display()
        );
        return Ok(());
    }
    let name = args.env.as_deref().unwrap_or_default();
    let env = reg::eval::canonical_env(name).with_context(|| format!("--env {name}"))?;
    let mut overrides = match &args.config {
        Some(path) => Overrides::from_file(path).map_err(anyhow::Error::msg)?,
        None => Overrides::new(),
    };
    for a in &args.set {
        overrides.push_assignment(a).map_err(anyhow::Error::msg)?;
    }
    let config = super::train::stored_config::<SacConfig>(&args.out, args.resume, "reg sac")?
        .unwrap_or_else(|| SacConfig::defaults(&env));
    let mut config = overrides.apply(&config).map_err(anyhow::Error::msg)?;
    args.apply(&mut config);
    if config.env != env {
        bail!(
            "--env {name}: the run in {} trains on env {}",
            args.out.display(),
            config.env
        );
    }
    config.validate()?;
    if let Some(dump) = &args.dump_replay {
        reg::data::prepare_output(dump, args.force, &[]).context("--dump-replay")?;
    }
    if !args.quiet {
        eprintln!(
            "reg sac: {} for {} env steps ({} warm-up), batch {}, replay {}, seed {} -> {}",
            config.env,
            config.steps,
            config.warmup,
            config.batch_size,
            config.replay_size,
            config.seed,
            args.out.display()
        );
    }
    let opts = SacOptions {
        out: args.out.clone(),
        resume: args.resume,
        progress: !args.quiet,
        dump_replay: args.dump_replay.clone(),
    };
    let summary = online::run(config, &opts)?;
    if let Some(from) = summary.resumed_from {
        eprintln!("resumed from env step {from}");
    }
    if let Some(r) = &summary.final_eval {
        super::train::print_final_eval(r);
    }
    println!(
        "{} env steps, {} replay rows; checkpoint: {}",
        summary.steps,
        summary.replay_rows,
        summary.final_checkpoint.display()
    );
    Ok(())
}
