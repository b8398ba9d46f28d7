//! D4RL's locomotion dataset recipe, reproduced from an online SAC run (`reg sac`).
//!
//! Which checkpoints: by default ([`Selection::D4rl`]) each candidate checkpoint collects a
//! short probe and the one whose episodes' mean normalized return is closest to D4RL's own
//! file of the same name ([`crate::data::d4rl`]) is taken; probes are cached in the run's
//! [`PROBES_FILE`]. [`Selection::ThirdOfExpert`] is the rule of D4RL's paper, below.
//!
//! D4RL trained SAC online and recorded (Fu et al. 2020, section 5 and appendix):
//!
//! - `random`: uniform random actions.
//! - `medium`: `steps` rows from a policy early-stopped at about a third of expert return.
//!   With [`Selection::ThirdOfExpert`]: the run's checkpoint whose eval `return_mean` is closest to
//!   `target = expert_return / 3` (ties: the earlier step). `expert_return` is the best eval
//!   return of an expert run when one is given, else D4RL's reference expert return of the
//!   env (`envs::score`, the return that scores 100: hopper 3234.3, walker2d 4592.3,
//!   halfcheetah 12135.0, ant 3879.7), so a medium dataset normalizes to about 33 even when
//!   our own SAC run is weaker or stronger than D4RL's. An explicit target overrides both.
//!   Envs without reference returns (AntMaze, pointmass) need an expert run or a target.
//! - `medium-replay`: the SAC replay buffer up to that checkpoint: the first `step` rows of
//!   `replay.hdf5` (rows are in insertion order, `step` counts env steps). The episode the
//!   cut interrupts gets `timeouts = true` on its last kept row (unless that row is already
//!   a terminal), so `qlearning_dataset` does not join it to nothing.
//! - `expert`: `steps` rows from the run's best-eval checkpoint (highest `return_mean`;
//!   ties: the earlier step), not the final one: SAC's return fluctuates and D4RL's expert
//!   is the fully trained policy at its best. The run is the expert run when given, else
//!   the SAC run.
//! - `medium-expert`: D4RL's `stitch_dataset.py`, [`Dataset::concat`] of the medium and
//!   the expert dataset, each collected exactly as its own kind would be (same seed), so it
//!   equals `reg dataset concat` of the two files.
//!
//! Actions are sampled from the stochastic policy (D4RL's generation did) unless
//! `deterministic` is set. Every file records its provenance under `metadata/recipe/`
//! (see [`Plan::metadata`]).
//!
//! The SAC run directory contract: `config.json` (at least `env`; `seed` when known),
//! `log.jsonl` with `{"kind":"eval","step":..,"return_mean":..,"score_mean":..}` lines,
//! `ckpt_<step>.safetensors` (or `final.safetensors` for the last eval step), and
//! `replay.hdf5` (rows in insertion order), and `probes.jsonl` (read and appended to). Only
//! evals with a checkpoint, or with a cached probe, are candidates.

use crate::data::collect::{collect_with_metadata, CollectConfig};
use crate::data::{hdf5io, DataError, Dataset, MetaValue, ReadOptions};
use crate::envs::{EnvError, EnvKind};
use std::fmt;
use std::path::{Path, PathBuf};
use std::str::FromStr;

/// Rows D4RL's medium and expert datasets have (and the default `--steps`).
pub const D4RL_STEPS: usize = 1_000_000;

/// Which D4RL dataset to reproduce.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// Uniform random actions.
    Random,
    /// The checkpoint closest to a third of expert return.
    Medium,
    /// The replay buffer up to the medium checkpoint.
    MediumReplay,
    /// The best-eval checkpoint.
    Expert,
    /// Medium then expert, stitched.
    MediumExpert,
}

impl Kind {
    /// Every kind, in D4RL's order.
    pub const ALL: [Kind; 5] = [
        Kind::Random,
        Kind::Medium,
        Kind::MediumReplay,
        Kind::Expert,
        Kind::MediumExpert,
    ];

    /// D4RL's name of the kind (`medium-replay`).
    pub fn name(self) -> &'static str {
        match self {
            Kind::Random => "random",
            Kind::Medium => "medium",
            Kind::MediumReplay => "medium-replay",
            Kind::Expert => "expert",
            Kind::MediumExpert => "medium-expert",
        }
    }
}

impl fmt::Display for Kind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Kind {
    type Err = String;

    fn from_str(s: &str) -> Result<Kind, String> {
        Kind::ALL
            .into_iter()
            .find(|k| k.name() == s)
            .ok_or_else(|| {
                let names: Vec<&str> = Kind::ALL.iter().map(|k| k.name()).collect();
                format!(
                    "unknown dataset kind {s:?}: expected one of {}",
                    names.join(", ")
                )
            })
    }
}

/// A recipe error. Each names the flag, file or directory involved.
#[derive(Debug, thiserror::Error)]
pub enum RecipeError {
    /// A flag the kind needs was not given.
    #[error("--kind {kind} needs {flag}")]
    MissingFlag {
        /// The kind.
        kind: Kind,
        /// The missing flag.
        flag: &'static str,
    },
    /// A run directory lacks something, or holds it malformed.
    #[error("{}: {detail}", path.display())]
    Run {
        /// The file or directory.
        path: PathBuf,
        /// What is missing or wrong.
        detail: String,
    },
    /// The run trained another env than the one asked for.
    #[error("{}: the run trained env {run_env:?}, but --env is {env:?}", config.display())]
    EnvMismatch {
        /// The run's `config.json`.
        config: PathBuf,
        /// Its `env`.
        run_env: String,
        /// `--env`.
        env: String,
    },
    /// No expert return to take a third of.
    #[error(
        "{env} has no D4RL reference expert return: pass --expert-run DIR or --target-return R"
    )]
    NoReference {
        /// The env.
        env: String,
    },
    /// A checkpoint that does not load as a policy.
    #[error("{}: loading the policy: {cause}", path.display())]
    Policy {
        /// The checkpoint.
        path: PathBuf,
        /// Why it did not load.
        cause: crate::algo::AlgoError,
    },
    /// The env could not be built.
    #[error("--env {env}: {cause}")]
    Env {
        /// The name given.
        env: String,
        /// Why.
        cause: EnvError,
    },
    /// Reading, collecting or writing a dataset failed.
    #[error(transparent)]
    Data(#[from] DataError),
    /// A value out of range (`--steps 0`, a non-finite target).
    #[error("{0}")]
    Invalid(String),
}

/// What to make.
#[derive(Debug, Clone)]
pub struct RecipeConfig {
    /// The env (`hopper`, or a D4RL dataset name such as `hopper-medium-v2`).
    pub env: String,
    /// Which dataset.
    pub kind: Kind,
    /// The output file.
    pub out: PathBuf,
    /// The SAC run (medium, medium-replay, medium-expert; expert unless `expert_run`).
    pub sac_run: Option<PathBuf>,
    /// An expert SAC run: its best eval return sets the target, and it supplies the expert
    /// policy.
    pub expert_run: Option<PathBuf>,
    /// Rows per collected policy (D4RL: [`D4RL_STEPS`]).
    pub steps: usize,
    /// Seeds the env resets and the action sampling.
    pub seed: u64,
    /// Overrides `expert_return / 3` ([`Selection::ThirdOfExpert`]).
    pub target_return: Option<f64>,
    /// Act with the deterministic action instead of sampling.
    pub deterministic: bool,
    /// How the medium and expert checkpoints are chosen.
    pub selection: Selection,
    /// Rows each candidate's probe collects ([`Selection::D4rl`]).
    pub probe_steps: usize,
    /// Overrides D4RL's mean normalized return as the target of every probed role
    /// ([`Selection::D4rl`]; for envs without D4RL statistics).
    pub target_score: Option<f64>,
    /// Largest accepted distance (normalized points) between the chosen checkpoint's probe
    /// score and its target ([`Selection::D4rl`]).
    pub tolerance: f64,
}

/// Default of [`RecipeConfig::probe_steps`]: 20 episodes of 1,000 steps, and more of
/// shorter ones.
pub const PROBE_STEPS: usize = 20_000;

/// Default of [`RecipeConfig::tolerance`]: the calibration's ±5 normalized points.
pub const TOLERANCE: f64 = 5.0;

/// How the recipe picks a run's medium and expert checkpoints.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Selection {
    /// Calibrated to D4RL's own files: each candidate checkpoint collects a short probe
    /// ([`RecipeConfig::probe_steps`] rows, sampled actions as the dataset will have), and
    /// the one whose episodes' mean normalized return is closest to that of D4RL's file of
    /// the same name (`<env>-medium-v2`, `<env>-expert-v2`; [`crate::data::d4rl`]) is taken,
    /// if it lies within [`RecipeConfig::tolerance`] of it.
    D4rl,
    /// D4RL's recipe as its paper words it: medium is the eval return closest to a third of
    /// the expert return, expert the best eval.
    ThirdOfExpert,
}

impl Selection {
    /// The flag value (`d4rl`, `third-of-expert`).
    pub fn name(self) -> &'static str {
        match self {
            Selection::D4rl => "d4rl",
            Selection::ThirdOfExpert => "third-of-expert",
        }
    }
}

impl FromStr for Selection {
    type Err = String;

    fn from_str(s: &str) -> Result<Selection, String> {
        [Selection::D4rl, Selection::ThirdOfExpert]
            .into_iter()
            .find(|k| k.name() == s)
            .ok_or_else(|| format!("unknown selection {s:?}: expected d4rl or third-of-expert"))
    }
}

/// One evaluation of a run (a `"kind":"eval"` line of `log.jsonl`) and the checkpoint
/// written at its step.
#[derive(Debug, Clone, PartialEq)]
pub struct EvalPoint {
    /// Env steps when evaluated.
    pub step: usize,
    /// Mean undiscounted return.
    pub return_mean: f64,
    /// Mean D4RL normalized score, for envs that have one.
    pub score_mean: Option<f64>,
    /// `ckpt_<step>.safetensors`, or `final.safetensors` for the run's last eval step when
    /// that has no numbered file.
    pub checkpoint: PathBuf,
}

/// A SAC run directory, as far as the recipe reads it.
#[derive(Debug, Clone)]
pub struct SacRun {
    /// The directory.
    pub dir: PathBuf,
    /// `config.json`'s `env`.
    pub env: String,
    /// `config.json`'s `seed`, when present.
    pub seed: Option<u64>,
    /// The evaluations that have a checkpoint (the only ones a dataset can come from), by
    /// step; never empty.
    pub evals: Vec<EvalPoint>,
    /// The evaluations whose checkpoint file is gone (`checkpoint` is where it was): they
    /// still compete by their cached probes (`probes.jsonl`), if any.
    pub gone: Vec<EvalPoint>,
}

use crate::run::RunDir;
pub use crate::run::PROBES_FILE;

/// One line of [`PROBES_FILE`]: a probe and the settings it was made with.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
struct ProbeLine {
    step: usize,
    probe_steps: usize,
    seed: u64,
    deterministic: bool,
    score: f64,
    episodes: usize,
}

fn run_err(path: &Path, detail: impl Into<String>) -> RecipeError {
    RecipeError::Run {
        path: path.to_path_buf(),
        detail: detail.into(),
    }
}

fn read_text(path: &Path, what: &str) -> Result<String, RecipeError> {
    std::fs::read_to_string(path).map_err(|e| run_err(path, format!("cannot read {what}: {e}")))
}

/// `(step, return_mean, score_mean)` of every eval line of a `log.jsonl`, by step.
fn read_evals(log_path: &Path) -> Result<Vec<(usize, f64, Option<f64>)>, RecipeError> {
    let log = crate::run::log::read(log_path).map_err(|e| run_err(log_path, e.detail()))?;
    let mut evals = Vec::new();
    for e in &log.eval {
        let return_mean = e.return_mean.filter(|r| r.is_finite()).ok_or_else(|| {
            run_err(
                log_path,
                format!(
                    "line {}: eval record without a finite \"return_mean\"",
                    e.line
                ),
            )
        })?;
        evals.push((e.step as usize, return_mean, e.score_mean));
    }
    if evals.is_empty() {
        return Err(run_err(log_path, "has no \"kind\":\"eval\" records"));
    }
    evals.sort_by_key(|e| e.0);
    Ok(evals)
}

impl SacRun {
    /// Reads `dir/config.json` and the eval lines of `dir/log.jsonl`, and pairs each eval
    /// with its checkpoint (evals without one, e.g. between checkpoints, are left out).
    pub fn open(dir: &Path) -> Result<SacRun, RecipeError> {
        if !dir.is_dir() {
            return Err(run_err(dir, "not a run directory (does not exist)"));
        }
        let files = RunDir::new(dir);
        let config_path = files.config();
        let config: serde_json::Value =
            serde_json::from_str(&read_text(&config_path, "the run's config")?)
                .map_err(|e| run_err(&config_path, format!("not valid JSON: {e}")))?;
        let env = config
            .get("env")
            .and_then(|v| v.as_str())
            .ok_or_else(|| run_err(&config_path, "has no \"env\" string"))?
            .to_string();
        let seed = config.get("seed").and_then(|v| v.as_u64());

        let log_path = files.log();
        let all = read_evals(&log_path)?;
        let last_step = all.last().map(|e| e.0);
        let fin = files.final_checkpoint();
        let (mut evals, mut gone) = (Vec::new(), Vec::new());
        for (step, return_mean, score_mean) in all {
            let numbered = files.checkpoint(step);
            let (checkpoint, exists) = if numbered.is_file() {
                (numbered, true)
            } else if Some(step) == last_step && fin.is_file() {
                (fin.clone(), true)
            } else {
                (numbered, false)
            };
            let point = EvalPoint {
                step,
                return_mean,
                score_mean,
                checkpoint,
            };
            if exists {
                evals.push(point);
            } else {
                gone.push(point);
            }
        }
        if evals.is_empty() {
            return Err(run_err(
                dir,
                format!(
                    "no eval step of {} has a checkpoint (ckpt_<step>.safetensors)",
                    log_path.display()
                ),
            ));
        }
        Ok(SacRun {
            dir: dir.to_path_buf(),
            env,
            seed,
            evals,
            gone,
        })
    }

    /// The eval whose return is closest to `target` (ties: the earlier step).
    pub fn closest_to(&self, target: f64) -> &EvalPoint {
        let mut best = &self.evals[0];
        for e in &self.evals[1..] {
            if (e.return_mean - target).abs() < (best.return_mean - target).abs() {
                best = e;
            }
        }
        best
    }

    /// The eval with the highest return (ties: the earlier step).
    pub fn best(&self) -> &EvalPoint {
        let mut best = &self.evals[0];
        for e in &self.evals[1..] {
            if e.return_mean > best.return_mean {
                best = e;
            }
        }
        best
    }

    /// `eval` with the run it came from, as the metadata records it.
    fn choose(&self, eval: &EvalPoint) -> Chosen {
        Chosen {
            run: self.dir.clone(),
            sac_seed: self.seed,
            eval: eval.clone(),
            probe: None,
        }
    }
}

/// The medium target and where it came from.
#[derive(Debug, Clone, PartialEq)]
pub struct Target {
    /// The expert return it is a third of (`None` when given explicitly).
    pub expert_return: Option<f64>,
    /// `"--target-return"`, `"expert run DIR"` or `"D4RL reference"`.
    pub source: String,
    /// The return the medium checkpoint should have.
    pub target_return: f64,
}

/// The target of a medium checkpoint: `target_return` if given, else a third of the expert
/// run's best eval return, else a third of D4RL's reference expert return for `env`
/// (locomotion only).
pub fn medium_target(
    env: EnvKind,
    expert_run: Option<&SacRun>,
    target_return: Option<f64>,
) -> Result<Target, RecipeError> {
    if let Some(t) = target_return {
        if !t.is_finite() {
            return Err(RecipeError::Invalid(format!(
                "--target-return {t} is not a finite number"
            )));
        }
        return Ok(Target {
            expert_return: None,
            source: "--target-return".into(),
            target_return: t,
        });
    }
    let (expert_return, source) = match expert_run {
        Some(run) => (
            run.best().return_mean,
            format!("expert run {}", run.dir.display()),
        ),
        None => {
            let reference = match env {
                EnvKind::Locomotion(_) => crate::envs::score::reference_returns(env.name()).ok(),
                _ => None,
            };
            let r = reference.ok_or_else(|| RecipeError::NoReference {
                env: env.name().into(),
            })?;
            (r.max, "D4RL reference".into())
        }
    };
    Ok(Target {
        expert_return: Some(expert_return),
        source,
        target_return: expert_return / 3.0,
    })
}

/// A checkpoint the recipe picked.
#[derive(Debug, Clone, PartialEq)]
pub struct Chosen {
    /// The run directory.
    pub run: PathBuf,
    /// The run's seed (`config.json`).
    pub sac_seed: Option<u64>,
    /// Its evaluation and checkpoint file.
    pub eval: EvalPoint,
    /// Its probe and the target it was chosen for ([`Selection::D4rl`]).
    pub probe: Option<ProbePick>,
}

/// The probe of one candidate checkpoint: a short collection with the dataset's settings.
#[derive(Debug, Clone, PartialEq)]
pub struct Probe {
    /// The candidate.
    pub eval: EvalPoint,
    /// Mean D4RL normalized return of the probe's finished episodes.
    pub score: f64,
    /// Finished episodes.
    pub episodes: usize,
}

/// Why a checkpoint was chosen by its probe.
#[derive(Debug, Clone, PartialEq)]
pub struct ProbePick {
    /// The chosen candidate's probe score.
    pub score: f64,
    /// Its finished episodes.
    pub episodes: usize,
    /// The normalized return it was to match.
    pub target: f64,
    /// `D4RL <name>` or `--target-score`.
    pub source: String,
    /// Candidates probed.
    pub candidates: usize,
}

/// What [`plan`] decided: everything is checked and chosen; [`Plan::execute`] writes it.
#[derive(Debug, Clone)]
pub struct Plan {
    /// The request.
    pub config: RecipeConfig,
    /// The canonical env.
    pub env: EnvKind,
    /// The medium target (medium, medium-replay, medium-expert).
    pub target: Option<Target>,
    /// The medium checkpoint.
    pub medium: Option<Chosen>,
    /// The expert checkpoint.
    pub expert: Option<Chosen>,
    /// The replay buffer file (medium-replay).
    pub replay: Option<PathBuf>,
}

/// Opens a run and checks it trained `env`.
fn open_run(dir: &Path, env: EnvKind, env_arg: &str) -> Result<SacRun, RecipeError> {
    let run = SacRun::open(dir)?;
    let config = RunDir::new(dir).config();
    let run_kind = crate::envs::registry::resolve(&run.env)
        .map_err(|e| run_err(&config, format!("env {:?}: {e}", run.env)))?;
    if run_kind != env {
        return Err(RecipeError::EnvMismatch {
            config,
            run_env: run.env.clone(),
            env: env_arg.into(),
        });
    }
    Ok(run)
}

/// Reads the runs, picks the checkpoints and checks that everything the kind needs exists,
/// without collecting anything.
pub fn plan(config: &RecipeConfig) -> Result<Plan, RecipeError> {
    let env = crate::envs::registry::resolve(&config.env).map_err(|cause| RecipeError::Env {
        env: config.env.clone(),
        cause,
    })?;
    if config.steps == 0 && config.kind != Kind::MediumReplay {
        return Err(RecipeError::Invalid("--steps must be at least 1".into()));
    }
    let kind = config.kind;
    let sac_run = match &config.sac_run {
        Some(dir) => Some(open_run(dir, env, &config.env)?),
        None => None,
    };
    let expert_run = match &config.expert_run {
        Some(dir) => Some(open_run(dir, env, &config.env)?),
        None => None,
    };
    let needs_sac = |kind: Kind| {
        sac_run.as_ref().ok_or(RecipeError::MissingFlag {
            kind,
            flag: "--sac-run DIR",
        })
    };
    let mut p = Plan {
        config: config.clone(),
        env,
        target: None,
        medium: None,
        expert: None,
        replay: None,
    };
    if config.selection == Selection::D4rl && config.target_return.is_some() {
        return Err(RecipeError::Invalid(
            "--target-return sets an eval return for --select third-of-expert; with --select d4rl give --target-score".into(),
        ));
    }
    if config.selection == Selection::D4rl
        && (config.probe_steps == 0 || config.tolerance.is_nan() || config.tolerance < 0.0)
    {
        return Err(RecipeError::Invalid(
            "--probe-steps must be at least 1 and --tolerance a number >= 0".into(),
        ));
    }
    if matches!(kind, Kind::Medium | Kind::MediumReplay | Kind::MediumExpert) {
        let run = needs_sac(kind)?;
        p.medium = Some(match config.selection {
            Selection::D4rl => probe_pick(config, env, run, "medium")?,
            Selection::ThirdOfExpert => {
                let target = medium_target(env, expert_run.as_ref(), config.target_return)?;
                let chosen = run.choose(run.closest_to(target.target_return));
                p.target = Some(target);
                chosen
            }
        });
    }
    if kind == Kind::MediumReplay {
        let replay = needs_sac(kind)?.dir.join("replay.hdf5");
        if !replay.is_file() {
            return Err(run_err(
                &replay,
                "no replay buffer (the file does not exist; a run with its action record, record/, remakes it with `reg sac --rebuild-replay --out DIR`)",
            ));
        }
        p.replay = Some(replay);
    }
    if matches!(kind, Kind::Expert | Kind::MediumExpert) {
        let run = match &expert_run {
            Some(run) => run,
            None => sac_run.as_ref().ok_or(RecipeError::MissingFlag {
                kind,
                flag: "--sac-run DIR (or --expert-run DIR)",
            })?,
        };
        p.expert = Some(match config.selection {
            Selection::D4rl => probe_pick(config, env, run, "expert")?,
            Selection::ThirdOfExpert => run.choose(run.best()),
        });
    }
    Ok(p)
}

/// The normalized return the `role` (`medium`, `expert`) checkpoint of `env` is to match:
/// `--target-score`, else the mean of D4RL's `<env>-<role>-v2` file.
fn score_target(
    config: &RecipeConfig,
    env: EnvKind,
    role: &str,
) -> Result<(f64, String), RecipeError> {
    if let Some(t) = config.target_score {
        if !t.is_finite() {
            return Err(RecipeError::Invalid(format!(
                "--target-score {t} is not a finite number"
            )));
        }
        return Ok((t, "--target-score".into()));
    }
    let name = format!("{}-{role}-v2", env.name());
    match crate::data::d4rl::stats(&name) {
        Some(s) => Ok((s.score_mean, format!("D4RL {name}"))),
        None => Err(RecipeError::Invalid(format!(
            "D4RL has no {name} statistics to calibrate to: pass --target-score S, or --select third-of-expert"
        ))),
    }
}

/// Probes every candidate checkpoint of `run` and picks the one closest to the `role`'s
/// target, or fails naming the closest one when none is within the tolerance.
fn probe_pick(
    config: &RecipeConfig,
    env: EnvKind,
    run: &SacRun,
    role: &str,
) -> Result<Chosen, RecipeError> {
    if crate::envs::score::reference_returns(env.name()).is_err() {
        return Err(RecipeError::Invalid(format!(
            "{} has no D4RL normalized score to compare probes by: use --select third-of-expert",
            env.name()
        )));
    }
    let (target, source) = score_target(config, env, role)?;
    let probes = probe_candidates(config, env, run)?;
    let mut best = &probes[0];
    for p in &probes[1..] {
        if (p.score - target).abs() < (best.score - target).abs() {
            best = p;
        }
    }
    let distance = (best.score - target).abs();
    if !best.eval.checkpoint.is_file() {
        return Err(run_err(
            &best.eval.checkpoint,
            format!(
                "the closest {role} candidate (step {}, cached probe {:.1}, target {target:.1}) has no checkpoint file any more; restore it, or delete its line from {PROBES_FILE} to choose among the others",
                best.eval.step, best.score
            ),
        ));
    }
    if distance > config.tolerance {
        return Err(run_err(
            &run.dir,
            format!(
                "no {role} checkpoint within {} normalized points of the target {target:.1} ({source}): the closest of {} probed is {} (step {}) with {:.1}, {distance:.1} away; pass --tolerance {:.0} to accept it",
                config.tolerance,
                probes.len(),
                best.eval.checkpoint.display(),
                best.eval.step,
                best.score,
                distance.ceil()
            ),
        ));
    }
    let mut chosen = run.choose(&best.eval);
    chosen.probe = Some(ProbePick {
        score: best.score,
        episodes: best.episodes,
        target,
        source,
        candidates: probes.len(),
    });
    Ok(chosen)
}

/// The probe of every candidate of `run`, in step order: `probe_steps` rows collected as the
/// dataset will be (same seed, sampled actions unless deterministic), scored by the mean
/// normalized return of the finished episodes. Probes are cached in the run's
/// [`PROBES_FILE`] under their settings: a cached candidate is not probed again, and one whose
/// checkpoint file is gone (a run resumed on another machine keeps only some) still
/// competes by its cached score. New probes run in parallel and are appended to the cache.
pub fn probe_candidates(
    config: &RecipeConfig,
    env: EnvKind,
    run: &SacRun,
) -> Result<Vec<Probe>, RecipeError> {
    use rayon::prelude::*;
    if crate::envs::score::reference_returns(env.name()).is_err() {
        return Err(RecipeError::Invalid(format!(
            "{} has no D4RL normalized score to compare probes by: use --select third-of-expert",
            env.name()
        )));
    }
    let cache_path = run.dir.join(PROBES_FILE);
    let same = |l: &ProbeLine| {
        (l.probe_steps, l.seed, l.deterministic)
            == (config.probe_steps, config.seed, config.deterministic)
    };
    let cached: Vec<ProbeLine> = match std::fs::read_to_string(&cache_path) {
        Ok(text) => text
            .lines()
            .enumerate()
            .map(|(i, l)| {
                serde_json::from_str::<ProbeLine>(l)
                    .map_err(|e| run_err(&cache_path, format!("line {}: {e}", i + 1)))
            })
            .collect::<Result<Vec<_>, _>>()?
            .into_iter()
            .filter(same)
            .collect(),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Vec::new(),
        Err(e) => return Err(run_err(&cache_path, format!("cannot read it: {e}"))),
    };
    let lookup = |step: usize| cached.iter().find(|l| l.step == step);
    let fresh: Vec<&EvalPoint> = run
        .evals
        .iter()
        .filter(|e| lookup(e.step).is_none())
        .collect();
    let probed: Vec<Probe> = fresh
        .par_iter()
        .map(|eval| probe(config, env, eval))
        .collect::<Result<_, _>>()?;
    if !probed.is_empty() {
        use std::io::Write;
        let mut f = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&cache_path)
            .map_err(|e| run_err(&cache_path, format!("cannot write it: {e}")))?;
        for p in probed.iter().filter(|p| p.score.is_finite()) {
            let line = ProbeLine {
                step: p.eval.step,
                probe_steps: config.probe_steps,
                seed: config.seed,
                deterministic: config.deterministic,
                score: p.score,
                episodes: p.episodes,
            };
            let text = serde_json::to_string(&line).unwrap_or_default() + "\n";
            f.write_all(text.as_bytes())
                .map_err(|e| run_err(&cache_path, format!("cannot write it: {e}")))?;
        }
    }
    let mut all = probed;
    for eval in run.evals.iter().chain(&run.gone) {
        if let Some(l) = lookup(eval.step) {
            all.push(Probe {
                eval: eval.clone(),
                score: l.score,
                episodes: l.episodes,
            });
        }
    }
    all.sort_by_key(|p| p.eval.step);
    Ok(all)
}

/// One candidate's probe.
fn probe(config: &RecipeConfig, env: EnvKind, eval: &EvalPoint) -> Result<Probe, RecipeError> {
    let policy =
        crate::algo::load_policy(&eval.checkpoint).map_err(|cause| RecipeError::Policy {
            path: eval.checkpoint.clone(),
            cause,
        })?;
    let mut e = crate::envs::make(env.name()).map_err(|cause| RecipeError::Env {
        env: config.env.clone(),
        cause,
    })?;
    let cfg = CollectConfig {
        steps: Some(config.probe_steps),
        episodes: None,
        seed: config.seed,
        noise: 0.0,
        algorithm: "probe".into(),
        deterministic: config.deterministic,
    };
    let returns = crate::data::collect::rollout_returns(e.as_mut(), policy.as_ref(), &cfg)?;
    if returns.is_empty() {
        return Err(run_err(
            &eval.checkpoint,
            format!(
                "its probe of {} rows finished no episode: raise --probe-steps",
                config.probe_steps
            ),
        ));
    }
    let scores: Vec<f64> = returns
        .iter()
        .map(|&r| crate::envs::score::normalized_score(env.name(), r).unwrap_or(f64::NAN))
        .collect();
    Ok(Probe {
        eval: eval.clone(),
        score: scores.iter().sum::<f64>() / scores.len() as f64,
        episodes: scores.len(),
    })
}

impl Plan {
    /// Rows the plan collects by rolling policies (for a progress bar; 0 for medium-replay).
    pub fn rows_to_collect(&self) -> usize {
        match self.config.kind {
            Kind::MediumReplay => 0,
            Kind::MediumExpert => 2 * self.config.steps,
            _ => self.config.steps,
        }
    }

    /// The provenance written under `metadata/recipe/`: `kind`, `env`, `steps`, `seed` and
    /// `deterministic` (collected kinds), `replay` (medium-replay), `target_return`,
    /// `expert_return` and `target_source` (medium kinds), and per policy role (`medium`,
    /// `expert`): `<role>/sac_run`, `<role>/sac_seed`, `<role>/checkpoint`, `<role>/step`,
    /// `<role>/eval_return`, `<role>/eval_score`.
    pub fn metadata(&self) -> Vec<(String, MetaValue)> {
        let c = &self.config;
        let mut m: Vec<(String, MetaValue)> = Vec::new();
        let mut put = |k: &str, v: MetaValue| m.push((format!("metadata/recipe/{k}"), v));
        put("kind", MetaValue::Str(c.kind.name().into()));
        put("env", MetaValue::Str(self.env.name().into()));
        match &self.replay {
            Some(replay) => {
                let rows = self.medium.as_ref().map_or(0, |m| m.eval.step);
                put("steps", MetaValue::Int(rows as i64));
                put("replay", MetaValue::Str(replay.display().to_string()));
            }
            None => {
                put("steps", MetaValue::Int(c.steps as i64));
                put("seed", MetaValue::Int(c.seed as i64));
                put("deterministic", MetaValue::Int(i64::from(c.deterministic)));
            }
        }
        if let Some(t) = &self.target {
            put("target_return", MetaValue::Float(t.target_return));
            if let Some(e) = t.expert_return {
                put("expert_return", MetaValue::Float(e));
            }
            put("target_source", MetaValue::Str(t.source.clone()));
        }
        for (role, chosen) in [("medium", &self.medium), ("expert", &self.expert)] {
            let Some(ch) = chosen else { continue };
            let mut put_role = |k: &str, v| put(&format!("{role}/{k}"), v);
            put_role("sac_run", MetaValue::Str(ch.run.display().to_string()));
            if let Some(s) = ch.sac_seed {
                put_role("sac_seed", MetaValue::Int(s as i64));
            }
            put_role(
                "checkpoint",
                MetaValue::Str(ch.eval.checkpoint.display().to_string()),
            );
            put_role("step", MetaValue::Int(ch.eval.step as i64));
            put_role("eval_return", MetaValue::Float(ch.eval.return_mean));
            if let Some(s) = ch.eval.score_mean {
                put_role("eval_score", MetaValue::Float(s));
            }
            if let Some(pr) = &ch.probe {
                put_role("probe_score", MetaValue::Float(pr.score));
                put_role("probe_episodes", MetaValue::Int(pr.episodes as i64));
                put_role("probe_candidates", MetaValue::Int(pr.candidates as i64));
                put_role("target_score", MetaValue::Float(pr.target));
                put_role("target_source", MetaValue::Str(pr.source.clone()));
            }
        }
        put("selection", MetaValue::Str(c.selection.name().into()));
        if c.selection == Selection::D4rl && c.kind != Kind::Random {
            put("probe_steps", MetaValue::Int(c.probe_steps as i64));
        }
        m
    }

    /// Writes the dataset to `config.out` and returns its row count. `progress` gets the
    /// rows collected so far (out of [`rows_to_collect`](Self::rows_to_collect)).
    pub fn execute(&self, progress: &mut dyn FnMut(usize)) -> Result<usize, RecipeError> {
        let out = &self.config.out;
        let meta = self.metadata();
        match self.config.kind {
            Kind::Random => self.collect(None, out, &meta, progress),
            Kind::Medium => self.collect(self.medium.as_ref(), out, &meta, progress),
            Kind::Expert => self.collect(self.expert.as_ref(), out, &meta, progress),
            Kind::MediumReplay => self.cut_replay(&meta),
            Kind::MediumExpert => self.medium_expert(&meta, progress),
        }
    }

    /// Rolls `chosen`'s policy (uniform random for `None`) for `steps` rows into `out`.
    fn collect(
        &self,
        chosen: Option<&Chosen>,
        out: &Path,
        meta: &[(String, MetaValue)],
        progress: &mut dyn FnMut(usize),
    ) -> Result<usize, RecipeError> {
        let name = self.env.name();
        let mut env = crate::envs::make(name).map_err(|cause| RecipeError::Env {
            env: self.config.env.clone(),
            cause,
        })?;
        let policy: Box<dyn crate::policy::Policy> = match chosen {
            None => Box::new(crate::policy::RandomPolicy::new(
                env.obs_dim(),
                env.act_dim(),
            )),
            Some(ch) => crate::algo::load_policy(&ch.eval.checkpoint).map_err(|cause| {
                RecipeError::Policy {
                    path: ch.eval.checkpoint.clone(),
                    cause,
                }
            })?,
        };
        let describe = policy.describe();
        let cfg = CollectConfig {
            steps: Some(self.config.steps),
            episodes: None,
            seed: self.config.seed,
            noise: 0.0,
            // As `reg collect` does: the first word of the policy's description.
            algorithm: describe
                .split_whitespace()
                .next()
                .unwrap_or("policy")
                .into(),
            deterministic: self.config.deterministic,
        };
        let stats =
            collect_with_metadata(env.as_mut(), policy.as_ref(), &cfg, meta, out, progress)?;
        Ok(stats.steps)
    }

    /// The first `step` rows of the replay buffer, the cut episode marked as timed out.
    fn cut_replay(&self, meta: &[(String, MetaValue)]) -> Result<usize, RecipeError> {
        let (Some(replay), Some(medium)) = (&self.replay, &self.medium) else {
            return Err(RecipeError::Invalid(
                "medium-replay plan without a replay".into(),
            ));
        };
        let d = Dataset::read(replay, ReadOptions { infos: true })?;
        let spec = self.env.spec();
        d.validate(Some((self.env.name(), spec.obs_dim, spec.act_dim)))?;
        let rows = medium.eval.step;
        // `reg sac` records the env steps the buffer saw; more than its rows means it wrapped
        // and its first row is no longer env step 0.
        let seen = d
            .metadata
            .get("metadata/steps")
            .and_then(|v| v.parse::<usize>().ok());
        if let Some(seen) = seen.filter(|&n| n > d.len()) {
            return Err(run_err(
                replay,
                format!(
                    "the buffer wrapped (it holds the last {} of {seen} env steps), so its first rows are not the start of the run; rerun reg sac with --replay-size >= {seen}",
                    d.len()
                ),
            ));
        }
        if rows == 0 || rows > d.len() {
            return Err(run_err(
                replay,
                format!(
                    "has {} rows, but the medium checkpoint is at step {rows} (medium-replay takes its first {rows} rows)",
                    d.len()
                ),
            ));
        }
        let cut = first_rows(d, rows);
        let mut meta = meta.to_vec();
        meta.push((
            "metadata/env".into(),
            MetaValue::Str(self.env.name().into()),
        ));
        meta.push((
            "metadata/algorithm".into(),
            MetaValue::Str("SAC replay".into()),
        ));
        Ok(hdf5io::write(&self.config.out, &cut, &meta)?)
    }

    /// Medium and expert collected into temporary files next to the output, stitched.
    fn medium_expert(
        &self,
        meta: &[(String, MetaValue)],
        progress: &mut dyn FnMut(usize),
    ) -> Result<usize, RecipeError> {
        let out = &self.config.out;
        let part = |role: &str| {
            let mut name = out.file_name().unwrap_or_default().to_os_string();
            name.push(format!(".{role}.tmp"));
            out.with_file_name(name)
        };
        let parts = TempFiles(vec![part("medium"), part("expert")]);
        let steps = self.config.steps;
        self.collect(self.medium.as_ref(), &parts.0[0], &[], progress)?;
        self.collect(self.expert.as_ref(), &parts.0[1], &[], &mut |n| {
            progress(steps + n)
        })?;
        let opts = ReadOptions { infos: true };
        let medium = Dataset::read(&parts.0[0], opts)?;
        let expert = Dataset::read(&parts.0[1], opts)?;
        let stitched = Dataset::concat(&medium, &expert)?;
        let mut meta = meta.to_vec();
        for key in [
            "metadata/env",
            "metadata/algorithm",
            "metadata/max_episode_steps",
        ] {
            if let Some(v) = expert.metadata.get(key) {
                let value = match v.parse::<i64>() {
                    Ok(i) => MetaValue::Int(i),
                    Err(_) => MetaValue::Str(v.clone()),
                };
                meta.push((key.into(), value));
            }
        }
        meta.push((
            "metadata/deterministic".into(),
            MetaValue::Int(i64::from(self.config.deterministic)),
        ));
        Ok(hdf5io::write(out, &stitched, &meta)?)
    }
}

/// Removes its files when dropped (the medium-expert halves, on success or error).
struct TempFiles(Vec<PathBuf>);

impl Drop for TempFiles {
    fn drop(&mut self) {
        for f in &self.0 {
            let _ = std::fs::remove_file(f);
        }
    }
}

/// The first `rows` rows of `d`, with a timeout on the last row unless it ends an episode
/// already.
fn first_rows(mut d: Dataset, rows: usize) -> Dataset {
    d.observations.truncate(rows * d.obs_dim);
    d.actions.truncate(rows * d.act_dim);
    d.rewards.truncate(rows);
    d.terminals.truncate(rows);
    if let Some(next) = &mut d.next_observations {
        next.truncate(rows * d.obs_dim);
    }
    for t in d.infos.values_mut() {
        t.data.truncate(rows * t.width);
    }
    let mut timeouts = d.timeouts.take().unwrap_or_else(|| vec![false; rows]);
    timeouts.truncate(rows);
    if let Some(last) = rows.checked_sub(1) {
        timeouts[last] = timeouts[last] || !d.terminals[last];
    }
    d.timeouts = Some(timeouts);
    d
}
