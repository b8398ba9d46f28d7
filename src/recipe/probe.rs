//! Probe-based checkpoint selection ([`super::Selection::D4rl`]): each candidate checkpoint
//! collects a short probe with the dataset's settings, and the one whose episodes' mean
//! normalized return is closest to D4RL's own file of the same name
//! ([`crate::data::d4rl`]) is taken. Probes are cached in the run's [`PROBES_FILE`], and so
//! is the mean of every file collected from a pick (`record_file`): a candidate whose file
//! was made competes by that mean from then on, so a file refused once is not collected
//! again while its probe still looks best, and a file accepted once stays the pick.

use super::config::RecipeConfig;
use super::error::{run_err, RecipeError};
use super::sac_run::{Chosen, EvalPoint, FileCheck, ProbePick, SacRun};
use crate::data::collect::CollectConfig;
use crate::envs::EnvKind;
pub use crate::run::PROBES_FILE;

/// The probe of one candidate checkpoint: a short collection with the dataset's settings.
#[derive(Debug, Clone, PartialEq)]
pub struct Probe {
    /// The candidate.
    pub eval: EvalPoint,
    /// Mean D4RL normalized return of the probe's finished episodes.
    pub score: f64,
    /// Finished episodes.
    pub episodes: usize,
    /// The file of the dataset's length collected from it, when one was.
    pub file: Option<FileCheck>,
}

impl Probe {
    /// What the candidate is ranked by: its file's mean once a file was collected (the
    /// calibration's own criterion), else its probe's.
    pub fn ranked_score(&self) -> f64 {
        self.file.as_ref().map_or(self.score, |f| f.score)
    }

    /// `probe 102.6 over 20 episodes`, or with the file's mean first when there is one.
    pub fn describe(&self) -> String {
        let probe = format!("probe {:.2} over {} episodes", self.score, self.episodes);
        match &self.file {
            Some(f) => format!(
                "its {}-row file {:.2} over {} episodes ({probe})",
                f.rows, f.score, f.episodes
            ),
            None => probe,
        }
    }
}

/// One line of [`PROBES_FILE`]: a probe and the settings it was made with; a line with
/// `file` records a file collected with those settings (and repeats the probe).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
struct ProbeLine {
    step: usize,
    probe_steps: usize,
    seed: u64,
    deterministic: bool,
    score: f64,
    episodes: usize,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    file: Option<FileCheck>,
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
/// target, or fails naming the closest one when none is within the tolerance. A candidate
/// whose file was accepted before (its recorded mean within the tolerance) is kept: the
/// closest of those, when there are any.
pub(super) fn probe_pick(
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
    let off = |p: &Probe| (p.ranked_score() - target).abs();
    // A file already accepted fixes the pick: making it again, or medium-expert's half, must
    // give that same file, whatever the probes of checkpoints added since say.
    let accepted: Vec<&Probe> = probes
        .iter()
        .filter(|p| p.file.is_some() && off(p) <= config.tolerance)
        .collect();
    let pool: Vec<&Probe> = if accepted.is_empty() {
        probes.iter().collect()
    } else {
        accepted
    };
    // The closest; ties go to the earlier step.
    let mut best = pool[0];
    for &p in &pool[1..] {
        if off(p) < off(best) {
            best = p;
        }
    }
    let distance = off(best);
    if !best.eval.checkpoint.is_file() {
        return Err(run_err(
            &best.eval.checkpoint,
            format!(
                "the closest {role} candidate (step {}; cached: {}; target {target:.1}) has no checkpoint file any more; restore it, or delete its lines from {PROBES_FILE} to choose among the others",
                best.eval.step,
                best.describe()
            ),
        ));
    }
    if distance > config.tolerance {
        return Err(run_err(
            &run.dir,
            format!(
                "no {role} checkpoint within {} normalized points of the target {target:.1} ({source}): the closest of {} probed is {} (step {}) with {}, {distance:.1} away; pass --tolerance {:.0} to accept it",
                config.tolerance,
                probes.len(),
                best.eval.checkpoint.display(),
                best.eval.step,
                best.describe(),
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
        file: best.file.clone(),
    });
    Ok(chosen)
}

/// The probe of every candidate of `run`, in step order: `probe_steps` rows collected as the
/// dataset will be (same seed, sampled actions unless deterministic), scored by the mean
/// normalized return of the finished episodes. Probes are cached in the run's
/// [`PROBES_FILE`] under their settings: a cached candidate is not probed again, and one whose
/// checkpoint file is gone (a run resumed on another machine keeps only some) still
/// competes by its cached score. New probes run in parallel and are appended to the cache.
/// A candidate carries the latest file recorded for it with `config.steps` rows.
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
    let file_of = |step: usize| {
        cached
            .iter()
            .rev()
            .filter(|l| l.step == step)
            .find_map(|l| l.file.clone().filter(|f| f.rows == config.steps))
    };
    let fresh: Vec<&EvalPoint> = run
        .evals
        .iter()
        .filter(|e| lookup(e.step).is_none())
        .collect();
    let probed: Vec<Probe> = fresh
        .par_iter()
        .map(|eval| probe(config, env, eval))
        .collect::<Result<_, _>>()?;
    let lines: Vec<ProbeLine> = probed
        .iter()
        .filter(|p| p.score.is_finite())
        .map(|p| probe_line(config, p.eval.step, (p.score, p.episodes), None))
        .collect();
    append_lines(&cache_path, &lines)?;
    let mut all = probed;
    for eval in run.evals.iter().chain(&run.gone) {
        if let Some(l) = lookup(eval.step) {
            all.push(Probe {
                eval: eval.clone(),
                score: l.score,
                episodes: l.episodes,
                file: file_of(eval.step),
            });
        }
    }
    all.sort_by_key(|p| p.eval.step);
    Ok(all)
}

/// Records in `run`'s [`PROBES_FILE`] the mean of a file collected from the candidate at
/// `step` with `config`'s settings (`score` over `episodes`, `config.steps` rows), beside the
/// probe that picked it (`probe_score` over `probe_episodes`).
pub(super) fn record_file(
    config: &RecipeConfig,
    run: &std::path::Path,
    step: usize,
    (probe_score, probe_episodes): (f64, usize),
    file: FileCheck,
) -> Result<(), RecipeError> {
    let line = probe_line(config, step, (probe_score, probe_episodes), Some(file));
    append_lines(&run.join(PROBES_FILE), &[line])
}

/// The cache line of the probe at `step` (`score` over `episodes`) made with `config`'s
/// settings, and of the file collected from it, if any.
fn probe_line(
    config: &RecipeConfig,
    step: usize,
    (score, episodes): (f64, usize),
    file: Option<FileCheck>,
) -> ProbeLine {
    ProbeLine {
        step,
        probe_steps: config.probe_steps,
        seed: config.seed,
        deterministic: config.deterministic,
        score,
        episodes,
        file,
    }
}

/// Appends `lines` to the cache at `path` (nothing when empty).
fn append_lines(path: &std::path::Path, lines: &[ProbeLine]) -> Result<(), RecipeError> {
    use std::io::Write;
    if lines.is_empty() {
        return Ok(());
    }
    let text: String = lines
        .iter()
        .map(|l| serde_json::to_string(l).unwrap_or_default() + "\n")
        .collect();
    std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(path)
        .and_then(|mut f| f.write_all(text.as_bytes()))
        .map_err(|e| run_err(path, format!("cannot write it: {e}")))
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
        file: None,
    })
}
