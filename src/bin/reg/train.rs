//! `reg train`: offline training (REG, IQL or BC) on a D4RL-layout HDF5 dataset.

use anyhow::{bail, Context};
use reg::algo::overrides::Overrides;
use reg::algo::{self, Algo, PgBaseline, TrainConfig, TrainOptions};
use reg::data::Preprocessing;
use std::path::{Path, PathBuf};

/// Arguments of `reg train`.
#[derive(clap::Args)]
pub struct Args {
    /// D4RL-layout HDF5 file (e.g. hopper-medium-v2.hdf5).
    #[arg(long)]
    dataset: PathBuf,
    /// Environment (default: from the dataset name or its metadata/env; given, it must agree
    /// with them).
    #[arg(long)]
    env: Option<String>,
    /// Take --env over a file name or metadata/env that names another environment.
    #[arg(long, requires = "env")]
    trust_env: bool,
    /// Algorithm.
    #[arg(long, value_enum)]
    algo: Option<Algo>,
    /// REG value regularisation α (default: the dataset's Table-2 preset).
    #[arg(long, allow_negative_numbers = true)]
    alpha: Option<f64>,
    /// REG orthogonal policy-gradient strength λ (default: the preset; 0 = WBC only).
    #[arg(long, allow_negative_numbers = true)]
    lambda: Option<f64>,
    /// Baseline of REG's policy-gradient term.
    #[arg(long, value_enum)]
    pg_baseline: Option<PgBaseline>,
    /// Gradient steps [default: 1000000].
    #[arg(long)]
    steps: Option<usize>,
    /// Minibatch size [default: 512; IQL 256] (`--batch` is accepted too).
    #[arg(long = "batch-size", visible_alias = "batch")]
    batch: Option<usize>,
    /// Seed of initialisation, sampling and policy noise [default: 0].
    #[arg(long, allow_negative_numbers = true, value_parser = reg::cli::parse_seed)]
    seed: Option<u64>,
    /// Evaluate every K steps [default: 10000, or 5000 in runs shorter than 1M steps;
    /// AntMaze 20000]; 0 = only at the end.
    #[arg(long)]
    eval_every: Option<usize>,
    /// Episodes per evaluation [default: 10; AntMaze 50]; 0 = no evaluation.
    #[arg(long)]
    eval_episodes: Option<usize>,
    /// Write a train line to log.jsonl every K steps [default: 1000].
    #[arg(long)]
    log_every: Option<usize>,
    /// Write ckpt_<step>.safetensors every K steps [default: 100000]; 0 = only final.
    #[arg(long)]
    checkpoint_every: Option<usize>,
    /// Locomotion reward scale: `file` (1000 / the file's episode-return range, IQL's rule),
    /// `d4rl` (the factor D4RL's file of the same name gets, which Table 2's alpha assumes)
    /// or a positive number [default: file].
    #[arg(long, value_name = "file|d4rl|FACTOR", allow_negative_numbers = true)]
    reward_scale: Option<reg::data::RewardScale>,
    /// Continue the run in --out from its newest checkpoint.
    #[arg(long)]
    resume: bool,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
    /// Run directory (config.json, log.jsonl, checkpoints).
    #[arg(long)]
    out: PathBuf,
    /// Where the networks train: cpu, cuda (= cuda:0) or cuda:N (needs a build with
    /// `--features cuda`).
    #[arg(long, default_value = "cpu")]
    device: String,
    /// Any config.json keys, from a TOML file (or a run's own config.json); the flags above
    /// override it.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// One config.json key (repeatable): `--set expectile=0.9 --set hidden=[512,512]`.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
}

impl Args {
    /// Applies every flag given explicitly.
    fn apply(&self, c: &mut TrainConfig) {
        if let Some(v) = self.alpha {
            c.alpha = v;
        }
        if let Some(v) = self.lambda {
            c.lambda = v;
        }
        if let Some(v) = self.pg_baseline {
            c.pg_baseline = v;
        }
        if let Some(v) = self.steps {
            c.steps = v;
        }
        if let Some(v) = self.batch {
            c.batch_size = v;
        }
        if let Some(v) = self.seed {
            c.seed = v;
        }
        if let Some(v) = self.eval_every {
            c.eval_every = v;
        }
        if let Some(v) = self.eval_episodes {
            c.eval_episodes = v;
        }
        if let Some(v) = self.log_every {
            c.log_every = v;
        }
        if let Some(v) = self.checkpoint_every {
            c.checkpoint_every = v;
        }
        if let Some(v) = self.algo {
            c.algo = v;
        }
        if let Some(v) = self.reward_scale {
            c.reward_scale = v;
        }
    }
}

/// Runs `reg train`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let device = algo::parse_device(&args.device).context("--device")?;
    if let Some(a) = args.algo.filter(|a| *a != Algo::Reg) {
        for (flag, given) in [
            ("--alpha", args.alpha.is_some()),
            ("--lambda", args.lambda.is_some()),
            ("--pg-baseline", args.pg_baseline.is_some()),
        ] {
            if given {
                bail!("{flag} is REG's; --algo {} does not use it", a.name());
            }
        }
    }
    let mut overrides = match &args.config {
        Some(path) => Overrides::from_file(path).map_err(anyhow::Error::msg)?,
        None => Overrides::new(),
    };
    for a in &args.set {
        overrides.push_assignment(a).map_err(anyhow::Error::msg)?;
    }
    let given = |key: &str| overrides.get(key).and_then(|v| v.as_f64());
    let mut data =
        reg::data::load_training_data_trusting(&args.dataset, args.env.as_deref(), args.trust_env)
            .with_context(|| format!("loading dataset {}", args.dataset.display()))?;
    let env = data.env.name().to_string();
    // A Minari dataset goes by its own id (`mujoco/hopper/medium-v0`), not its file's name.
    let dataset = data
        .minari_id
        .clone()
        .unwrap_or_else(|| algo::config::dataset_name(&args.dataset.to_string_lossy()));
    let stored = stored_config::<TrainConfig>(&args.out, args.resume, "reg training")?;
    let fresh = stored.is_none();
    let config = match stored {
        Some(c) => c,
        None => TrainConfig::resolve(
            // --algo, else the --config file's (a run's config.json fed back), else REG.
            args.algo
                .or_else(|| {
                    overrides
                        .get("algo")
                        .and_then(|v| serde_json::from_value(v.clone()).ok())
                })
                .unwrap_or(Algo::Reg),
            &env,
            &dataset,
            args.alpha.or(given("alpha")),
            args.lambda.or(given("lambda")),
        )?,
    };
    let mut config = overrides.apply(&config).map_err(anyhow::Error::msg)?;
    args.apply(&mut config);
    if fresh && args.eval_every.is_none() && overrides.get("eval_every").is_none() {
        config.eval_every = config.default_eval_every();
    }
    if fresh && overrides.get("score_reference").is_none() {
        config.score_reference = data.score_reference;
    }
    if config.env != env {
        bail!(
            "{}: the run in {} was trained on env {}, this dataset is for {env}",
            args.dataset.display(),
            args.out.display(),
            config.env
        );
    }
    data.apply_reward_scale(&args.dataset, config.reward_scale)
        .context("--reward-scale (config.json's reward_scale)")?;
    // What each algorithm's own settings are: REG's α and λ, IQL's expectile and β.
    let settings = match config.algo {
        Algo::Reg => format!("alpha {} lambda {}, ", config.alpha, config.lambda),
        Algo::Iql => format!("expectile {} beta {}, ", config.expectile, config.beta),
        Algo::Bc => String::new(),
    };
    // AntMaze's terminals mark every row at the goal, so its "episodes" are mostly one-row
    // pieces; say what they are rather than show a count that looks like a broken file.
    let episodes = match data.preprocessing {
        Preprocessing::AntMaze => format!(
            "{} pieces cut at the goal's terminals and at timeouts",
            data.report.episodes
        ),
        Preprocessing::Locomotion => format!("{} episodes", data.report.episodes),
    };
    eprintln!(
        "reg train: {} on {} (env {}, {} transitions, {episodes}), {settings}{} steps, batch {} -> {}",
        config.algo.name(),
        dataset,
        env,
        data.transitions.len(),
        config.steps,
        config.batch_size,
        args.out.display()
    );
    if !config.reward_scale.is_file() {
        eprintln!(
            "reg train: rewards scaled x {:.6} (--reward-scale {}) instead of the file's own rule",
            data.report.reward_scale, config.reward_scale
        );
    } else if config.algo != Algo::Bc {
        scale_note(&args.dataset, &data);
    }
    if config.algo == Algo::Reg {
        below_alpha_note(&data, config.alpha);
    }
    let opts = TrainOptions {
        out: args.out.clone(),
        resume: args.resume,
        progress: !args.quiet,
        origin: Some(reg::run::DataOrigin {
            path: args.dataset.display().to_string(),
            generated_by: data.generated_by.clone(),
        }),
    };
    let summary = algo::trainer::train_on(config, &data.transitions, &opts, &device)?;
    if let Some(from) = summary.resumed_from {
        eprintln!("resumed from step {from}");
    }
    if let Some(r) = &summary.final_eval {
        print_final_eval(r);
    }
    println!("checkpoint: {}", summary.final_checkpoint.display());
    Ok(())
}

/// With `resume`, the run's stored `out/config.json` (`what` names the config in errors),
/// if there is one.
pub(crate) fn stored_config<T: serde::de::DeserializeOwned>(
    out: &Path,
    resume: bool,
    what: &str,
) -> anyhow::Result<Option<T>> {
    let stored = reg::run::RunDir::new(out).config();
    if !(resume && stored.is_file()) {
        return Ok(None);
    }
    let text = std::fs::read_to_string(&stored)
        .with_context(|| format!("reading {}", stored.display()))?;
    let config = serde_json::from_str(&text)
        .with_context(|| format!("{}: not a {what} config", stored.display()))?;
    Ok(Some(config))
}

/// Prints a run's last evaluation (the normalized score where the env has one).
pub(crate) fn print_final_eval(r: &reg::eval::EvalReport) {
    match (r.score_mean, r.score_std) {
        (Some(m), Some(s)) => println!(
            "final evaluation ({} episodes): normalized score {m:.1} ± {s:.1}, return {:.1} ± {:.1}",
            r.episodes.len(),
            r.return_mean,
            r.return_std
        ),
        _ => println!(
            "final evaluation ({} episodes): return {:.1} ± {:.1}",
            r.episodes.len(),
            r.return_mean,
            r.return_std
        ),
    }
}

/// The share of the scaled rewards below α above which `reg train` warns, on a locomotion
/// file with terminals: REG collapsed on the calibrated walker2d-medium-replay-v2 at 49 %
/// (falls after 7-11 steps) and walked on it at α 0.4 with 20 %, and held on the files at
/// 14-24 % (docs/RESULTS.md, "Rewards below α").
const BELOW_ALPHA_NOTE: f64 = 0.4;

/// Says so when so many of a locomotion file's scaled rewards lie below REG's α that its
/// critic can value ending an episode above going on (`TrainingData::fraction_of_rewards_below`).
/// AntMaze's rewards (r − 1) all lie below α by design, its terminals being the goal.
fn below_alpha_note(data: &reg::data::TrainingData, alpha: f64) {
    if data.preprocessing != Preprocessing::Locomotion || !data.has_terminals() {
        return;
    }
    let below = data.fraction_of_rewards_below(alpha);
    if below < BELOW_ALPHA_NOTE {
        return;
    }
    eprintln!(
        "reg train: note: {:.1} % of the scaled rewards lie below alpha {alpha} and episodes end in falls: REG's critic can then value a fall above going on (the calibrated walker2d-medium-replay-v2 fell at 49 % and walked at alpha 0.4, 20 %; docs/RESULTS.md, \"Rewards below α\"); `reg dataset info --preprocess --alpha A` gives the share at another alpha",
        100.0 * below
    );
}

/// Says so when the file's rewards are scaled far from how D4RL's file of the same name is:
/// the presets' α (and IQL's β) were set against D4RL's scaling, and act on this file as if
/// divided by the ratio (seen: the calibrated halfcheetah-medium-v2, 11.08, docs/RESULTS.md).
fn scale_note(file: &std::path::Path, data: &reg::data::TrainingData) {
    let Some(s) = data.scale_against_d4rl(file) else {
        return;
    };
    let ratio = s.ratio;
    if (1.0 / 1.5..=1.5).contains(&ratio) {
        return;
    }
    let r = &data.report;
    let (lo, hi) = s.d4rl.return_range.unwrap_or_default();
    eprintln!(
        "reg train: note: rewards scaled x {:.4}, {ratio:.2} times what D4RL's {} gets (its episode returns span {lo:.1}..{hi:.1}, this file's {:.1}..{:.1}): a preset's alpha acts here as alpha / {ratio:.2} would on D4RL's file (--reward-scale d4rl trains on D4RL's scale)",
        r.reward_scale, s.d4rl.name, r.return_min, r.return_max
    );
}
