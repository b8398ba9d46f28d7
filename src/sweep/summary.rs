//! A finished run's `summary.json` ([`RunSummary`]), built from its `config.json` and
//! `log.jsonl`.

use super::spec::SweepRun;
use super::{io_err, SweepError};
use crate::algo::overrides::Overrides;
use crate::algo::Algo;
use crate::algo::TrainConfig;
use crate::run::log::{EvalRecord, RunLog};
use crate::run::write_atomic;
use serde::{Deserialize, Serialize};
use serde_json::Value;
use std::path::{Path, PathBuf};

/// `summary.json` of a finished run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunSummary {
    /// Dataset name.
    pub dataset: String,
    /// Dataset file.
    pub dataset_path: PathBuf,
    /// Algo label.
    pub label: String,
    /// Algorithm.
    pub algo: Algo,
    /// Training seed.
    pub seed: u64,
    /// Gradient steps.
    pub steps: usize,
    /// Mean D4RL normalized score of the final evaluation (None: no evaluation at the last
    /// step, or an env without reference returns).
    pub score_mean: Option<f64>,
    /// Its standard deviation over the episodes.
    pub score_std: Option<f64>,
    /// Mean undiscounted return of the final evaluation.
    pub return_mean: Option<f64>,
    /// Its standard deviation over the episodes.
    pub return_std: Option<f64>,
    /// Episodes of the final evaluation.
    pub eval_episodes: Option<usize>,
    /// The resolved hyperparameters (`config.json`).
    pub hyperparameters: Value,
    /// Wall time of the `reg train` invocation that finished the run (None: not timed by
    /// `reg sweep`, e.g. a Slurm run summarised by `--report`).
    pub wall_seconds: Option<f64>,
    /// Mean training speed over the run's `log.jsonl` (steps / time of the train intervals).
    pub steps_per_s: Option<f64>,
    /// Version of reg that wrote the summary.
    pub reg_version: String,
    /// The command that finished the run (for a run summarised without being run, e.g. by
    /// `--report` after Slurm: the grid's command, without `--resume`).
    pub command: Vec<String>,
}

impl RunSummary {
    /// Reads a `summary.json`.
    pub fn read(path: &Path) -> Result<RunSummary, SweepError> {
        let text = std::fs::read_to_string(path).map_err(io_err(path))?;
        serde_json::from_str(&text).map_err(|e| SweepError::Content {
            path: path.to_path_buf(),
            message: format!("not a reg sweep run summary: {e}"),
        })
    }
}

/// Builds the summary of the finished run in `run.dir` from its `config.json` and
/// `log.jsonl`, and writes it to `summary.json`.
pub fn write_summary(
    run: &SweepRun,
    command: Vec<String>,
    wall_seconds: Option<f64>,
) -> Result<RunSummary, SweepError> {
    let config_path = run.files().config();
    let text = std::fs::read_to_string(&config_path).map_err(io_err(&config_path))?;
    let hyperparameters: Value = serde_json::from_str(&text).map_err(|e| SweepError::Content {
        path: config_path.clone(),
        message: format!("not JSON: {e}"),
    })?;
    let config_steps = hyperparameters.get("steps").and_then(Value::as_u64);
    if config_steps != Some(run.steps as u64) {
        return Err(SweepError::Content {
            path: config_path,
            message: format!(
                "the run was configured for {} steps, the spec asks for {} (use another out directory to change steps)",
                config_steps.map_or("?".into(), |s| s.to_string()),
                run.steps
            ),
        });
    }
    let log = read_log(run)?;
    let final_eval = log.eval.iter().rev().find(|e| e.step == run.steps as u64);
    let eval = |f: fn(&EvalRecord) -> Option<f64>| final_eval.and_then(f);
    let summary = RunSummary {
        dataset: run.dataset.clone(),
        dataset_path: run.dataset_path.clone(),
        label: run.label.clone(),
        algo: run.algo,
        seed: run.seed,
        steps: run.steps,
        score_mean: eval(|e| e.score_mean),
        score_std: eval(|e| e.score_std),
        return_mean: eval(|e| e.return_mean),
        return_std: eval(|e| e.return_std),
        eval_episodes: final_eval.and_then(|e| e.episodes).map(|n| n as usize),
        hyperparameters,
        wall_seconds,
        steps_per_s: log.steps_per_s(),
        reg_version: env!("CARGO_PKG_VERSION").to_string(),
        command,
    };
    let json = serde_json::to_string_pretty(&summary).map_err(|e| SweepError::Content {
        path: run.summary_path(),
        message: e.to_string(),
    })?;
    write_atomic(&run.summary_path(), format!("{json}\n").as_bytes())?;
    Ok(summary)
}

/// The run's `log.jsonl`.
pub(super) fn read_log(run: &SweepRun) -> Result<RunLog, SweepError> {
    crate::run::log::read(&run.records_path()).map_err(|e| SweepError::Content {
        path: e.path.clone(),
        message: e.detail(),
    })
}

/// Refuses finished runs whose `summary.json` records other settings than the spec now asks
/// of them (a value it sets, the algorithm, steps or seed): their scores would enter its
/// table under settings they were not trained with. A summary whose settings this reg cannot
/// read (an older version's) is not compared, nor is one that is no summary at all (the
/// table names it when it reads it).
pub fn check_finished(spec: &Path, runs: &[SweepRun]) -> Result<(), SweepError> {
    let mut changed = Vec::new();
    for run in runs {
        if run.state()? != super::spec::RunState::Done {
            continue;
        }
        let differences = recorded_differences(run);
        if !differences.is_empty() {
            changed.push(format!("{}: {}", run.dir.display(), differences.join(", ")));
        }
    }
    if changed.is_empty() {
        return Ok(());
    }
    let more = changed.len().saturating_sub(5);
    changed.truncate(5);
    Err(SweepError::Spec {
        path: spec.to_path_buf(),
        message: format!(
            "finished runs were trained with other settings than the spec asks now (recorded → asked):\n  {}{}\nrestore the spec, or move those runs out of its out folder to train them again",
            changed.join("\n  "),
            if more > 0 { format!("\n  and {more} more") } else { String::new() }
        ),
    })
}

/// `key recorded → asked` for each setting of [`SweepRun::settings`] that `run`'s summary
/// records otherwise.
fn recorded_differences(run: &SweepRun) -> Vec<String> {
    let Ok(summary) = RunSummary::read(&run.summary_path()) else {
        return Vec::new();
    };
    let Ok(recorded) = serde_json::from_value::<TrainConfig>(summary.hyperparameters) else {
        return Vec::new();
    };
    let mut settings = Overrides::new();
    let applied = settings
        .extend_table(&run.settings, "spec")
        .and_then(|()| settings.apply(&recorded));
    let asked = match applied {
        Ok(asked) => asked,
        Err(e) => return vec![e],
    };
    let (Ok(Value::Object(recorded)), Ok(Value::Object(asked))) =
        (serde_json::to_value(recorded), serde_json::to_value(asked))
    else {
        return Vec::new();
    };
    recorded
        .iter()
        .filter_map(|(key, was)| {
            let now = asked.get(key).unwrap_or(&Value::Null);
            (now != was).then(|| format!("{key} {was} → {now}"))
        })
        .collect()
}

/// The mean normalized score of the last `k` evaluations (up to the run's final step) in a
/// finished run's log, and their steps.
pub(super) fn last_evals_score(run: &SweepRun, k: usize) -> Result<(f64, Vec<u64>), SweepError> {
    let log = read_log(run)?;
    let scored: Vec<(u64, f64)> = log
        .eval
        .iter()
        .filter(|e| e.step <= run.steps as u64)
        .filter_map(|e| e.score_mean.map(|s| (e.step, s)))
        .collect();
    if scored.len() < k {
        return Err(SweepError::Content {
            path: run.records_path(),
            message: format!(
                "score_evals = {k} averages a run's last {k} evaluations, this run has {} with a normalized score (evaluate more often with eval_every, or lower score_evals)",
                scored.len()
            ),
        });
    }
    let (steps, scores): (Vec<u64>, Vec<f64>) = scored[scored.len() - k..].iter().copied().unzip();
    Ok((crate::eval::mean_std(&scores).0, steps))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_run_is_scored_by_its_last_evaluations_up_to_its_final_step() {
        let tmp = tempfile::tempdir().unwrap();
        let line = |step: u64, score: f64| {
            format!("{{\"kind\":\"eval\",\"step\":{step},\"score_mean\":{score}}}\n")
        };
        let log = [
            line(100, 1.0),
            line(200, 2.0),
            line(300, 4.0),
            line(400, 8.0),
        ]
        .concat();
        let train = "{\"kind\":\"train\",\"step\":300}\n";
        std::fs::write(tmp.path().join("log.jsonl"), format!("{train}{log}")).unwrap();
        let run = SweepRun {
            index: 0,
            dataset: "hopper-medium-v2".into(),
            dataset_path: "hopper-medium-v2.hdf5".into(),
            label: "bc".into(),
            algo: Algo::Bc,
            seed: 0,
            steps: 300,
            dir: tmp.path().to_path_buf(),
            train_args: Vec::new(),
            settings: toml::Table::new(),
        };
        assert_eq!(last_evals_score(&run, 1).unwrap(), (4.0, vec![300]));
        assert_eq!(last_evals_score(&run, 2).unwrap(), (3.0, vec![200, 300]));
        let all = last_evals_score(&run, 3).unwrap();
        assert!((all.0 - 7.0 / 3.0).abs() < 1e-12 && all.1 == [100, 200, 300]);
        let err = last_evals_score(&run, 4).unwrap_err().to_string();
        assert!(err.contains("log.jsonl") && err.contains("has 3"), "{err}");
    }
}
