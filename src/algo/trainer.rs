//! The training loop behind `reg train`: updates, the JSONL log, periodic evaluation,
//! checkpoints, and `--resume`.
//!
//! Run directory layout: `config.json` (the resolved [`TrainConfig`]), `log.jsonl` (one JSON
//! object per line: `{"kind":"train",...}` every log interval, `{"kind":"eval",...}` every
//! evaluation), `ckpt_<step>.safetensors`, `final.safetensors`.

use super::checkpoint::{self, load_checkpoint};
use super::{AlgoError, Learner, StatsAccumulator, TrainConfig};
use crate::data::Transitions;
use crate::eval::{self, EvalOptions, EvalReport};
use candle_core::Device;
use indicatif::{ProgressBar, ProgressStyle};
use serde_json::{json, Value};
use sha2::{Digest, Sha256};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// How to run the loop (everything that is not a hyperparameter).
#[derive(Debug, Clone, PartialEq)]
pub struct TrainOptions {
    /// Run directory.
    pub out: PathBuf,
    /// Continue from the newest checkpoint in `out`.
    pub resume: bool,
    /// Draw a progress bar on stderr.
    pub progress: bool,
}

/// What a finished run reports.
#[derive(Debug, Clone)]
pub struct TrainSummary {
    /// Steps done in total.
    pub steps: usize,
    /// The step the run resumed from, if it did.
    pub resumed_from: Option<usize>,
    /// The last evaluation (None when the run evaluated nothing in this invocation).
    pub final_eval: Option<EvalReport>,
    /// Path of `final.safetensors`.
    pub final_checkpoint: PathBuf,
}

/// SHA-256 (hex) of the training transitions: dims as u64 LE, then observations, actions,
/// rewards, next observations and dones as f32 LE. Identifies "the same data" for resume.
pub fn transitions_sha256(data: &Transitions) -> String {
    let mut h = Sha256::new();
    h.update((data.obs_dim as u64).to_le_bytes());
    h.update((data.act_dim as u64).to_le_bytes());
    for part in [
        &data.observations,
        &data.actions,
        &data.rewards,
        &data.next_observations,
        &data.dones,
    ] {
        h.update((part.len() as u64).to_le_bytes());
        for v in part.iter() {
            h.update(v.to_le_bytes());
        }
    }
    h.finalize().iter().map(|b| format!("{b:02x}")).collect()
}

/// Path of the checkpoint written after `step` updates.
pub fn checkpoint_path(out: &Path, step: usize) -> PathBuf {
    out.join(format!("ckpt_{step}.safetensors"))
}

/// The newest checkpoint in `out` (`final.safetensors` first, else the highest
/// `ckpt_<step>.safetensors`), if any.
pub fn latest_checkpoint(out: &Path) -> Result<Option<PathBuf>, AlgoError> {
    let fin = out.join("final.safetensors");
    if fin.is_file() {
        return Ok(Some(fin));
    }
    let entries = match std::fs::read_dir(out) {
        Ok(e) => e,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(source) => {
            return Err(AlgoError::Io {
                path: out.to_path_buf(),
                source,
            })
        }
    };
    let mut best: Option<(usize, PathBuf)> = None;
    for entry in entries.flatten() {
        let name = entry.file_name().to_string_lossy().into_owned();
        let step = name
            .strip_prefix("ckpt_")
            .and_then(|s| s.strip_suffix(".safetensors"))
            .and_then(|s| s.parse::<usize>().ok());
        if let Some(step) = step {
            if best.as_ref().is_none_or(|(b, _)| step > *b) {
                best = Some((step, entry.path()));
            }
        }
    }
    Ok(best.map(|(_, p)| p))
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> AlgoError + '_ {
    move |source| AlgoError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// The `config.json` keys in which `a` and `b` differ.
fn config_diff(a: &TrainConfig, b: &TrainConfig) -> Vec<String> {
    let (Ok(Value::Object(a)), Ok(Value::Object(b))) =
        (serde_json::to_value(a), serde_json::to_value(b))
    else {
        return vec!["<unserializable>".into()];
    };
    a.iter()
        .filter(|(k, v)| b.get(*k) != Some(v))
        .map(|(k, v)| {
            format!(
                "{k} (checkpoint {}, now {})",
                v,
                b.get(k).unwrap_or(&Value::Null)
            )
        })
        .collect()
}

/// Keeps the log lines of steps `<= step` (a resumed run rewrites what follows).
fn truncate_log(log: &Path, step: usize) -> Result<(), AlgoError> {
    let text = match std::fs::read_to_string(log) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        Err(e) => return Err(io_err(log)(e)),
    };
    let mut kept = String::new();
    for line in text.lines() {
        let line_step = serde_json::from_str::<Value>(line)
            .ok()
            .and_then(|v| v.get("step").and_then(Value::as_u64));
        if matches!(line_step, Some(s) if s as usize <= step) {
            kept.push_str(line);
            kept.push('\n');
        }
    }
    checkpoint::write_atomic(log, kept.as_bytes())
}

/// The JSON line of one log interval.
pub fn train_record(
    step: usize,
    acc: &StatsAccumulator,
    last: &super::StepStats,
    steps_per_s: f64,
) -> Value {
    json!({
        "kind": "train",
        "step": step,
        "value_loss": acc.mean(0),
        "policy_loss": acc.mean(1),
        "critic_loss": acc.mean(2),
        "pg_loss": acc.mean(3),
        "g_wbc_norm": acc.mean(4),
        "g_pg_norm": acc.mean(5),
        "cos_wbc_pg": acc.mean(6),
        "pos_weight_frac": acc.mean(7),
        "lr_policy": last.lr_policy,
        "lr_value": last.lr_value,
        "lr_critic": last.lr_critic,
        "steps_per_s": steps_per_s,
        "interval_steps": acc.count,
    })
}

/// The JSON line of one evaluation.
pub fn eval_record(step: usize, r: &EvalReport) -> Value {
    json!({
        "kind": "eval",
        "step": step,
        "score_mean": r.score_mean,
        "score_std": r.score_std,
        "return_mean": r.return_mean,
        "return_std": r.return_std,
        "episodes": r.episodes.len(),
        "scores": r.episodes.iter().map(|e| e.score).collect::<Vec<_>>(),
        "returns": r.episodes.iter().map(|e| e.ret).collect::<Vec<_>>(),
        "lengths": r.episodes.iter().map(|e| e.length).collect::<Vec<_>>(),
    })
}

/// Trains `config.algo` on `data` (already preprocessed) into `opts.out`.
///
/// A fresh run refuses a directory that already holds a run. With `opts.resume` the newest
/// checkpoint is restored (it must have the same hyperparameters and the same data hash) and
/// the run continues exactly as an uninterrupted one would.
pub fn train(
    config: TrainConfig,
    data: &Transitions,
    opts: &TrainOptions,
) -> Result<TrainSummary, AlgoError> {
    config.validate()?;
    let data_err = |message: String| AlgoError::Data {
        dataset: config.dataset.clone(),
        message,
    };
    if data.is_empty() {
        return Err(data_err("no transitions to train on".into()));
    }
    let env = crate::envs::make(&config.env)?;
    if (env.obs_dim(), env.act_dim()) != (data.obs_dim, data.act_dim) {
        return Err(data_err(format!(
            "observations/actions are {}/{} wide, env {} has {}/{}",
            data.obs_dim,
            data.act_dim,
            config.env,
            env.obs_dim(),
            env.act_dim()
        )));
    }
    drop(env);
    let sha = transitions_sha256(data);
    let out = &opts.out;
    std::fs::create_dir_all(out).map_err(io_err(out))?;
    let log_path = out.join("log.jsonl");
    let device = Device::Cpu;

    let (mut learner, mut acc, resumed_from) = match latest_checkpoint(out)? {
        Some(path) if opts.resume => {
            let ck = load_checkpoint(&path, &device)?;
            let diff = config_diff(&ck.info.config, &config);
            if !diff.is_empty() {
                return Err(AlgoError::RunDir {
                    path: path.clone(),
                    message: format!(
                        "--resume with other hyperparameters than the checkpoint: {}",
                        diff.join(", ")
                    ),
                });
            }
            if ck.info.dataset_sha256 != sha {
                return Err(AlgoError::RunDir {
                    path,
                    message: format!(
                        "--resume with other data: the checkpoint was trained on transitions with SHA-256 {}, these have {sha}",
                        ck.info.dataset_sha256
                    ),
                });
            }
            truncate_log(&log_path, ck.learner.step)?;
            let from = ck.learner.step;
            (ck.learner, ck.log_acc, Some(from))
        }
        Some(path) => {
            return Err(AlgoError::RunDir {
                path: out.clone(),
                message: format!(
                "already holds a run ({}); pass --resume to continue it or choose another --out",
                path.display()
            ),
            })
        }
        None => {
            if !opts.resume && log_path.exists() {
                return Err(AlgoError::RunDir {
                    path: out.clone(),
                    message: "already holds a log.jsonl; pass --resume to continue the run or choose another --out".into(),
                });
            }
            std::fs::remove_file(&log_path).ok();
            let learner = Learner::new(config.clone(), data.obs_dim, data.act_dim, device)?;
            (learner, StatsAccumulator::default(), None)
        }
    };
    let cfg_json =
        serde_json::to_string_pretty(&config).map_err(|e| AlgoError::Config(e.to_string()))?;
    checkpoint::write_atomic(&out.join("config.json"), cfg_json.as_bytes())?;

    let mut log = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&log_path)
        .map_err(io_err(&log_path))?;
    let mut write_line =
        |v: &Value| -> Result<(), AlgoError> { writeln!(log, "{v}").map_err(io_err(&log_path)) };

    let bar = if opts.progress {
        let b = ProgressBar::new(config.steps as u64);
        b.set_style(
            ProgressStyle::with_template(
                "{elapsed_precise} [{wide_bar}] {pos}/{len} {per_sec} ETA {eta} {msg}",
            )
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
        );
        b.set_position(learner.step as u64);
        b.reset_eta();
        b
    } else {
        ProgressBar::hidden()
    };

    let steps = config.steps;
    let eval_opts = EvalOptions {
        episodes: config.eval_episodes,
        seed: config.eval_seed,
        goal: None,
    };
    let evaluate = |learner: &Learner| -> Result<EvalReport, AlgoError> {
        let policy = learner.policy()?;
        Ok(eval::evaluate(&config.env, &policy, &eval_opts)?)
    };
    let mut final_eval = None;
    let mut interval_start = Instant::now();
    let mut interval_steps = 0usize;
    let mut last_eval_msg = String::new();
    while learner.step < steps {
        let stats = learner.update(data)?;
        acc.add(&stats);
        interval_steps += 1;
        bar.inc(1);
        let step = learner.step;
        if step % config.log_every == 0 || step == steps {
            let secs = interval_start.elapsed().as_secs_f64();
            let rate = if secs > 0.0 {
                interval_steps as f64 / secs
            } else {
                0.0
            };
            write_line(&train_record(step, &acc, &stats, rate))?;
            let fmt = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.3}"));
            bar.set_message(format!(
                "V {} π {} Q {}{}",
                fmt(acc.mean(0)),
                fmt(acc.mean(1)),
                fmt(acc.mean(2)),
                last_eval_msg
            ));
            acc = StatsAccumulator::default();
            interval_start = Instant::now();
            interval_steps = 0;
        }
        let eval_due = (config.eval_every > 0 && step % config.eval_every == 0) || step == steps;
        if eval_due && config.eval_episodes > 0 {
            let report = evaluate(&learner)?;
            write_line(&eval_record(step, &report))?;
            last_eval_msg = match report.score_mean {
                Some(s) => format!(" | score {s:.1}"),
                None => format!(" | return {:.1}", report.return_mean),
            };
            final_eval = Some(report);
        }
        if config.checkpoint_every > 0 && step % config.checkpoint_every == 0 && step < steps {
            checkpoint::save(&learner, &sha, &acc, &checkpoint_path(out, step))?;
        }
    }
    bar.finish();
    let final_checkpoint = out.join("final.safetensors");
    if !(resumed_from == Some(steps) && final_checkpoint.is_file()) {
        checkpoint::save(&learner, &sha, &acc, &final_checkpoint)?;
    }
    Ok(TrainSummary {
        steps: learner.step,
        resumed_from,
        final_eval,
        final_checkpoint,
    })
}
