//! D4RL's locomotion dataset recipe, reproduced from an online SAC run (`reg sac`).
//!
//! Which checkpoints: by default ([`Selection::D4rl`]) the one whose probe is closest to
//! D4RL's own file of the same name ([`super::probe`]); [`Selection::ThirdOfExpert`] is the
//! rule of D4RL's paper, below.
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
//! The run directory it reads: [`super::sac_run`].

use super::config::{Kind, RecipeConfig, Selection};
use super::error::{run_err, RecipeError};
use super::probe::{probe_pick, record_file};
use super::sac_run::{open_run, Chosen, FileCheck, SacRun};
use crate::data::collect::{collect_with_metadata, CollectConfig};
use crate::data::{hdf5io, Dataset, MetaValue, ReadOptions};
use crate::envs::EnvKind;
use std::path::{Path, PathBuf};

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
        if let Some(ch) = chosen.filter(|c| c.probe.is_some()) {
            self.check_collected(out, ch)?;
        }
        Ok(stats.steps)
    }

    /// The probe picks a checkpoint by a short collection, but the calibration's criterion is
    /// the file's own mean: a file whose episodes miss the target by more than the tolerance
    /// is removed, not kept as calibrated. The mean is recorded in the run's probes, so the
    /// next pick ranks the checkpoint by it rather than collecting the same file again.
    fn check_collected(&self, out: &Path, chosen: &Chosen) -> Result<(), RecipeError> {
        let Some(pick) = &chosen.probe else {
            return Ok(());
        };
        let summary = Dataset::read(out, ReadOptions::default())?.summary();
        let Some(mean) = summary.normalized.map(|n| n.mean) else {
            return Ok(());
        };
        let file = FileCheck {
            rows: self.config.steps,
            score: mean,
            episodes: summary.episodes,
        };
        record_file(
            &self.config,
            &chosen.run,
            chosen.eval.step,
            (pick.score, pick.episodes),
            file,
        )?;
        let distance = (mean - pick.target).abs();
        if distance <= self.config.tolerance {
            return Ok(());
        }
        let _ = std::fs::remove_file(out);
        Err(run_err(
            out,
            format!(
                "removed: its {} episodes average {mean:.2} normalized, {distance:.2} from the target {:.1} ({}), outside the tolerance {}, although the checkpoint's probe gave {:.2} over {} episodes; make it from another checkpoint, or pass --tolerance {:.0} to accept it",
                summary.episodes,
                pick.target,
                pick.source,
                self.config.tolerance,
                pick.score,
                pick.episodes,
                distance.ceil()
            ),
        ))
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
