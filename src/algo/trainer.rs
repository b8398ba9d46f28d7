//! The training loop behind `reg train`: updates, the JSONL log, periodic evaluation,
//! checkpoints, and `--resume`.
//!
//! Run directory layout: `config.json` (the resolved [`TrainConfig`]), `log.jsonl` (one JSON
//! object per line: `{"kind":"train",...}` every log interval, `{"kind":"eval",...}` every
//! evaluation), `dataset.json` (the file trained on, when given), `ckpt_<step>.safetensors`,
//! `final.safetensors`.

use super::checkpoint::{self, load_checkpoint};
use super::{AlgoError, Learner, StatsAccumulator, TrainConfig};
use crate::data::Transitions;
use crate::eval::{self, EvalOptions, EvalReport};
use crate::run::log::{EvalRecord, JsonlLog, TrainRecord};
use crate::run::progress::{fmt_mean, progress_bar, Interval};
use crate::run::{config_diff, DataOrigin, DatasetNote, RunDir};
use candle_core::Device;
use sha2::{Digest, Sha256};
use std::path::PathBuf;

/// How to run the loop (everything that is not a hyperparameter).
#[derive(Debug, Clone, PartialEq)]
pub struct TrainOptions {
    /// Run directory.
    pub out: PathBuf,
    /// Continue from the newest checkpoint in `out`.
    pub resume: bool,
    /// Draw a progress bar on stderr.
    pub progress: bool,
    /// The dataset file trained on, noted in the run's `dataset.json` (none when the
    /// transitions came from elsewhere).
    pub origin: Option<DataOrigin>,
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

/// The log line of one interval (`steps_per_s`: updates per second).
pub fn train_record(
    step: usize,
    acc: &StatsAccumulator,
    last: &super::StepStats,
    steps_per_s: f64,
) -> TrainRecord {
    TrainRecord {
        step: step as u64,
        interval_steps: Some(acc.count as u64),
        value_loss: acc.mean(0),
        policy_loss: acc.mean(1),
        critic_loss: acc.mean(2),
        pg_loss: acc.mean(3),
        g_wbc_norm: acc.mean(4),
        g_pg_norm: acc.mean(5),
        cos_wbc_pg: acc.mean(6),
        pos_weight_frac: acc.mean(7),
        lr_policy: Some(last.lr_policy),
        lr_value: Some(last.lr_value),
        lr_critic: Some(last.lr_critic),
        steps_per_s: Some(steps_per_s),
    }
}

/// The log line of one evaluation.
pub fn eval_record(step: usize, r: &EvalReport) -> EvalRecord {
    EvalRecord {
        line: 0,
        step: step as u64,
        score_mean: r.score_mean,
        score_std: r.score_std,
        return_mean: Some(r.return_mean),
        return_std: Some(r.return_std),
        episodes: Some(r.episodes.len() as u64),
        scores: r
            .episodes
            .iter()
            .map(|e| e.score.unwrap_or(f64::NAN))
            .collect(),
        returns: r.episodes.iter().map(|e| e.ret).collect(),
        lengths: r.episodes.iter().map(|e| e.length as u64).collect(),
        upside_down: r.upside_down.map(|n| n as u64),
    }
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
    train_on(config, data, opts, &Device::Cpu)
}

/// [`train`] with the networks on `device` (`reg train --device`, see
/// [`super::parse_device`]); the run directory and its checkpoints look the same.
pub fn train_on(
    config: TrainConfig,
    data: &Transitions,
    opts: &TrainOptions,
    device: &Device,
) -> Result<TrainSummary, AlgoError> {
    config.validate()?;
    let data_err = |message: String| AlgoError::Data {
        dataset: config.dataset.clone(),
        message,
    };
    if data.is_empty() {
        return Err(data_err("no transitions to train on".into()));
    }
    if config.batch_size > data.len() {
        return Err(data_err(format!(
            "--batch-size {} is larger than its {} transitions",
            config.batch_size,
            data.len()
        )));
    }
    let env = crate::envs::registry::resolve(&config.env)?.spec();
    if (env.obs_dim, env.act_dim) != (data.obs_dim, data.act_dim) {
        return Err(data_err(format!(
            "observations/actions are {}/{} wide, env {} has {}/{}",
            data.obs_dim, data.act_dim, config.env, env.obs_dim, env.act_dim
        )));
    }
    let sha = transitions_sha256(data);
    let out = &opts.out;
    let run = RunDir::new(out);
    let device = device.clone();

    let (start, _lock) = run.start(opts.resume)?;
    let (mut learner, mut acc, resumed_from) = match start {
        Some(path) => {
            let ck = load_checkpoint(&path, &device)?;
            let diff = config_diff(&ck.info.config, &config, &[]);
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
            run.truncate_log(ck.learner.step)?;
            let from = ck.learner.step;
            (ck.learner, ck.log_acc, Some(from))
        }
        None => {
            let learner = Learner::new(config.clone(), data.obs_dim, data.act_dim, device)?;
            (learner, StatsAccumulator::default(), None)
        }
    };
    run.write_config(&config)?;
    if let Some(origin) = &opts.origin {
        run.write_dataset_note(&DatasetNote {
            origin: origin.clone(),
            transitions: data.len(),
            transitions_sha256: sha.clone(),
        })?;
    }
    let mut log = JsonlLog::open(out)?;
    let bar = progress_bar(opts.progress, config.steps, learner.step);

    let steps = config.steps;
    let evaluate = |learner: &Learner| -> Result<EvalReport, AlgoError> {
        let policy = learner.policy()?;
        let eval_opts = EvalOptions {
            episodes: config.eval_episodes,
            seed: config.eval_seed_at(learner.step),
            goal: None,
            reference: config.score_reference,
        };
        Ok(eval::evaluate(&config.env, &policy, &eval_opts)?)
    };
    let mut final_eval = None;
    let mut last_eval_msg = String::new();
    // The untrained policy too, so that a learning curve starts at step 0 (a fresh run only:
    // a resumed one has it in its log already).
    if resumed_from.is_none() && config.eval_every > 0 && config.eval_episodes > 0 {
        log.record(&eval_record(0, &evaluate(&learner)?))?;
    }
    let mut interval = Interval::new();
    while learner.step < steps {
        let stats = learner.update(data)?;
        if let Some((what, value)) = stats.non_finite_loss() {
            return Err(AlgoError::Diverged {
                step: learner.step,
                what,
                value,
            });
        }
        acc.add(&stats);
        interval.tick();
        bar.inc(1);
        let step = learner.step;
        if step % config.log_every == 0 || step == steps {
            log.record(&train_record(step, &acc, &stats, interval.rate()))?;
            bar.set_message(format!(
                "V {} π {} Q {}{}",
                fmt_mean(acc.mean(0)),
                fmt_mean(acc.mean(1)),
                fmt_mean(acc.mean(2)),
                last_eval_msg
            ));
            acc = StatsAccumulator::default();
            interval.reset();
        }
        let eval_due = (config.eval_every > 0 && step % config.eval_every == 0) || step == steps;
        if eval_due && config.eval_episodes > 0 {
            let report = evaluate(&learner)?;
            log.record(&eval_record(step, &report))?;
            last_eval_msg = match report.score_mean {
                Some(s) => format!(" | score {s:.1}"),
                None => format!(" | return {:.1}", report.return_mean),
            };
            final_eval = Some(report);
        }
        if config.checkpoint_every > 0 && step % config.checkpoint_every == 0 && step < steps {
            checkpoint::save(&learner, &sha, &acc, &run.checkpoint(step))?;
        }
    }
    bar.finish();
    let final_checkpoint = run.final_checkpoint();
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
