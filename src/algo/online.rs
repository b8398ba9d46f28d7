//! Online training behind `reg sac`: the env-interaction loop, the replay buffer, periodic
//! evaluation, checkpoints, the replay file in D4RL's layout, and `--resume`.
//!
//! Each env step: an action (uniform random for the first `warmup` steps, then a sample
//! of the current policy), one env step, one row into the replay buffer; after the warm-up,
//! one [`sac::update`] per env step. Episodes end at a termination or at the time limit; the
//! env is then reset.
//!
//! Run directory (`--out`):
//! - `config.json`: the [`SacConfig`];
//! - `log.jsonl`: `{"kind":"train","step",...}` every `log_every` env steps (losses are
//!   `null` while no update happened in the interval), `{"kind":"episode","step","return",
//!   "length"}` per finished training episode, `{"kind":"eval",...}` (the offline trainer's
//!   [`eval_record`]) every `eval_every` steps, at every checkpoint and at the end;
//! - `ckpt_<step>.safetensors` every `checkpoint_every` env steps, all kept, and
//!   `final.safetensors`;
//! - `replay.hdf5`: the replay buffer in D4RL's layout (as [`crate::data::collect`] writes
//!   it), oldest row first, rewritten at every checkpoint. Until the buffer wraps, row `t` is
//!   env step `t`, warm-up included. `terminals[t]` is a true termination, `timeouts[t]` is
//!   `t + 1 == max_steps` within the episode (never both, as in D4RL).
//!
//! Bootstrapping: a row's `done` is its `terminals` flag, so time-limit truncations
//! bootstrap. (An episode that terminates exactly on its last allowed step is recorded as a
//! timeout, as `collect` does, and so bootstraps too; this keeps the buffer identical to the
//! file it is resumed from.)
//!
//! `--resume` restores the newest checkpoint (networks, Adam moments and steps, `log_alpha`
//! and its Adam state, the RNG, the env-step count) and the first `step` rows of
//! `replay.hdf5`, and truncates `log.jsonl` to the lines of steps `<= step`. The episode that
//! was running at the checkpoint is not continued: the env is reset (with seed
//! `seed + step`), so the replay's row before the resume point ends an episode that its
//! flags do not mark (its `next_observations` differs from the next row's `observations`,
//! which is how D4RL's episode split finds it). A resumed run is therefore a valid
//! continuation, not a bit-identical replay of an uninterrupted one.

use super::checkpoint::{self, json, CheckpointFile};
use super::policy::{sample_tanh_gaussian, TanhGaussianPolicy};
use super::run_dir::{self, checkpoint_path, config_diff, fmt_mean, Interval, JsonlLog};
use super::sac::{self, SacConfig, SacNets, SacOptimizers, SacStats};
use super::trainer::eval_record;
use super::AlgoError;
use crate::data::{DataError, Dataset, DatasetWriter, MetaValue, ReadOptions, Transitions};
use crate::envs::Env;
use crate::eval::{self, EvalOptions, EvalReport};
use crate::policy::ActionSample;
use candle_core::{Device, Tensor};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use serde_json::{json, Value};
use std::collections::HashMap;
use std::ops::Range;
use std::path::{Path, PathBuf};

/// Name of the replay file in the run directory.
pub const REPLAY_FILE: &str = "replay.hdf5";

/// How to run the loop (everything that is not a hyperparameter).
#[derive(Debug, Clone, PartialEq)]
pub struct SacOptions {
    /// Run directory.
    pub out: PathBuf,
    /// Continue from the newest checkpoint in `out`.
    pub resume: bool,
    /// Draw a progress bar on stderr.
    pub progress: bool,
    /// Also write the final replay buffer to this file.
    pub dump_replay: Option<PathBuf>,
}

/// What a finished run reports.
#[derive(Debug, Clone)]
pub struct SacSummary {
    /// Env steps done in total.
    pub steps: usize,
    /// The step the run resumed from, if it did.
    pub resumed_from: Option<usize>,
    /// Training episodes finished in this invocation.
    pub episodes: usize,
    /// The last evaluation of this invocation.
    pub final_eval: Option<EvalReport>,
    /// `final.safetensors`.
    pub final_checkpoint: PathBuf,
    /// Rows in the replay buffer at the end.
    pub replay_rows: usize,
}

/// One env step as the replay buffer stores it.
#[derive(Debug, Clone, Copy)]
pub struct ReplayRow<'a> {
    /// Observation before the step.
    pub obs: &'a [f64],
    /// The action taken.
    pub action: &'a [f64],
    /// Its reward.
    pub reward: f64,
    /// Observation after the step.
    pub next_obs: &'a [f64],
    /// A true termination (not at the time limit).
    pub terminal: bool,
    /// The step hit the time limit.
    pub timeout: bool,
    /// `qpos` before the step.
    pub qpos: &'a [f64],
    /// `qvel` before the step.
    pub qvel: &'a [f64],
    /// Log-probability of the action under the policy that chose it.
    pub log_prob: f64,
}

/// A ring buffer of transitions with D4RL's per-row extras. The learning columns are a
/// [`Transitions`] (so [`super::batch::Batch::gather`] samples it directly; `dones` is the
/// `terminals` flag); rows are stored in slots `0..capacity`, the oldest overwritten first.
#[derive(Debug, Clone)]
pub struct ReplayBuffer {
    /// Maximum rows held.
    pub capacity: usize,
    /// Observations, actions, rewards, next observations, dones (by slot).
    pub data: Transitions,
    /// `timeouts` (by slot).
    pub timeouts: Vec<bool>,
    /// `infos/qpos` (by slot), `nq` wide.
    pub qpos: Vec<f32>,
    /// `infos/qvel` (by slot), `nv` wide.
    pub qvel: Vec<f32>,
    /// `infos/action_log_probs` (by slot).
    pub log_probs: Vec<f32>,
    /// Width of `qpos`.
    pub nq: usize,
    /// Width of `qvel`.
    pub nv: usize,
    /// The slot the next row goes to.
    next: usize,
    /// Rows pushed since the run began (the env-step count).
    pub inserted: usize,
}

fn put(dst: &mut Vec<f32>, slot: usize, src: impl ExactSizeIterator<Item = f32>) {
    let w = src.len();
    if dst.len() == slot * w {
        dst.extend(src);
    } else {
        for (d, s) in dst[slot * w..(slot + 1) * w].iter_mut().zip(src) {
            *d = s;
        }
    }
}

fn f32s(x: &[f64]) -> impl ExactSizeIterator<Item = f32> + '_ {
    x.iter().map(|&v| v as f32)
}

impl ReplayBuffer {
    /// An empty buffer for these widths.
    pub fn new(
        capacity: usize,
        obs_dim: usize,
        act_dim: usize,
        nq: usize,
        nv: usize,
    ) -> ReplayBuffer {
        ReplayBuffer {
            capacity,
            data: Transitions {
                obs_dim,
                act_dim,
                ..Transitions::default()
            },
            timeouts: Vec::new(),
            qpos: Vec::new(),
            qvel: Vec::new(),
            log_probs: Vec::new(),
            nq,
            nv,
            next: 0,
            inserted: 0,
        }
    }

    /// Rows held.
    pub fn len(&self) -> usize {
        self.data.len()
    }

    /// True when empty.
    pub fn is_empty(&self) -> bool {
        self.data.is_empty()
    }

    /// Adds a row, overwriting the oldest one when full.
    pub fn push(&mut self, row: &ReplayRow<'_>) {
        let slot = self.next;
        let d = &mut self.data;
        put(&mut d.observations, slot, f32s(row.obs));
        put(&mut d.actions, slot, f32s(row.action));
        put(&mut d.rewards, slot, std::iter::once(row.reward as f32));
        put(&mut d.next_observations, slot, f32s(row.next_obs));
        let done = if row.terminal { 1.0 } else { 0.0 };
        put(&mut d.dones, slot, std::iter::once(done));
        put(&mut self.qpos, slot, f32s(row.qpos));
        put(&mut self.qvel, slot, f32s(row.qvel));
        put(
            &mut self.log_probs,
            slot,
            std::iter::once(row.log_prob as f32),
        );
        if self.timeouts.len() == slot {
            self.timeouts.push(row.timeout);
        } else {
            self.timeouts[slot] = row.timeout;
        }
        self.next = (slot + 1) % self.capacity;
        self.inserted += 1;
    }

    /// The slot ranges in insertion order (oldest first).
    fn segments(&self) -> [Range<usize>; 2] {
        if self.len() < self.capacity {
            [0..self.len(), 0..0]
        } else {
            [self.next..self.capacity, 0..self.next]
        }
    }

    /// Writes the buffer to `path` in D4RL's layout, oldest row first, through a temporary
    /// file renamed when complete. `metadata/steps` records [`ReplayBuffer::inserted`].
    pub fn write_hdf5(&self, path: &Path, meta: &[(&str, MetaValue)]) -> Result<(), DataError> {
        let (od, ad) = (self.data.obs_dim, self.data.act_dim);
        let mut w = DatasetWriter::create(path)?;
        crate::data::collect::add_rollout_columns(&mut w, od, ad, self.nq, self.nv)?;
        let d = &self.data;
        for r in self.segments() {
            if r.is_empty() {
                continue;
            }
            let rows = |v: &[f32], width: usize| v[r.start * width..r.end * width].to_vec();
            w.append_f32("observations", &rows(&d.observations, od))?;
            w.append_f32("next_observations", &rows(&d.next_observations, od))?;
            w.append_f32("actions", &rows(&d.actions, ad))?;
            w.append_f32("rewards", &rows(&d.rewards, 1))?;
            let terminals: Vec<bool> = d.dones[r.clone()].iter().map(|&x| x != 0.0).collect();
            w.append_bool("terminals", &terminals)?;
            w.append_bool("timeouts", &self.timeouts[r.clone()])?;
            w.append_f32("infos/qpos", &rows(&self.qpos, self.nq))?;
            w.append_f32("infos/qvel", &rows(&self.qvel, self.nv))?;
            w.append_f32("infos/action_log_probs", &rows(&self.log_probs, 1))?;
        }
        w.set_meta("metadata/steps", &MetaValue::Int(self.inserted as i64))?;
        for (k, v) in meta {
            w.set_meta(k, v)?;
        }
        w.finish()?;
        Ok(())
    }

    /// Reads a replay file written by [`ReplayBuffer::write_hdf5`] back, keeping the rows of
    /// env steps `< keep_steps` (a file written after the checkpoint holds a few more).
    pub fn read_hdf5(
        path: &Path,
        capacity: usize,
        keep_steps: usize,
        widths: (usize, usize, usize, usize),
    ) -> Result<ReplayBuffer, DataError> {
        let (obs_dim, act_dim, nq, nv) = widths;
        let d = Dataset::read(path, ReadOptions { infos: true })?;
        let invalid = |m: String| DataError::Invalid(format!("{}: {m}", path.display()));
        if (d.obs_dim, d.act_dim) != (obs_dim, act_dim) {
            return Err(invalid(format!(
                "observations/actions are {}/{} wide, the run needs {obs_dim}/{act_dim}",
                d.obs_dim, d.act_dim
            )));
        }
        let steps: usize = d
            .metadata
            .get("metadata/steps")
            .and_then(|s| s.trim().parse().ok())
            .ok_or_else(|| invalid("metadata/steps is missing: not a reg sac replay".into()))?;
        if steps < keep_steps {
            return Err(invalid(format!(
                "holds the replay of {steps} env steps, the checkpoint is at step {keep_steps}"
            )));
        }
        let table = |name: &str, width: usize| -> Result<&[f32], DataError> {
            match d.infos.get(name) {
                Some(t) if t.width == width => Ok(&t.data),
                _ => Err(invalid(format!(
                    "infos/{name} is missing or not {width} wide"
                ))),
            }
        };
        let (qpos, qvel, logp) = (
            table("qpos", nq)?,
            table("qvel", nv)?,
            table("action_log_probs", 1)?,
        );
        let next = d
            .next_observations
            .as_ref()
            .ok_or_else(|| invalid("next_observations is missing".into()))?;
        let timeouts = d
            .timeouts
            .as_ref()
            .ok_or_else(|| invalid("timeouts is missing".into()))?;
        // Rows of steps >= keep_steps are at the end; keep at most `capacity` before them.
        let extra = steps - keep_steps;
        if extra > d.len() {
            return Err(invalid(format!(
                "holds {} rows up to env step {steps}, fewer than the {extra} written after the checkpoint at step {keep_steps}",
                d.len()
            )));
        }
        let rows = (d.len() - extra).min(capacity);
        let start = d.len() - extra - rows;
        let mut buf = ReplayBuffer::new(capacity, obs_dim, act_dim, nq, nv);
        let f64s = |v: &[f32], i: usize, w: usize| -> Vec<f64> {
            v[i * w..(i + 1) * w].iter().map(|&x| x as f64).collect()
        };
        for i in start..start + rows {
            buf.push(&ReplayRow {
                obs: &f64s(&d.observations, i, obs_dim),
                action: &f64s(&d.actions, i, act_dim),
                reward: d.rewards[i] as f64,
                next_obs: &f64s(next, i, obs_dim),
                terminal: d.terminals[i],
                timeout: timeouts[i],
                qpos: &f64s(qpos, i, nq),
                qvel: &f64s(qvel, i, nv),
                log_prob: logp[i] as f64,
            });
        }
        buf.inserted = keep_steps;
        Ok(buf)
    }
}

/// Running sums of [`SacStats`] over a log interval (saved in checkpoints).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct SacAccumulator {
    /// Updates summed.
    pub count: usize,
    /// Sums of critic loss, actor loss, alpha, entropy, alpha loss.
    pub sums: [f64; 5],
}

impl SacAccumulator {
    /// Adds one update.
    pub fn add(&mut self, s: &SacStats) {
        self.count += 1;
        let v = [
            s.critic_loss,
            s.actor_loss,
            s.alpha,
            s.entropy,
            s.alpha_loss,
        ];
        for (sum, x) in self.sums.iter_mut().zip(v) {
            *sum += x;
        }
    }

    /// The mean of quantity `i` (None without updates).
    pub fn mean(&self, i: usize) -> Option<f64> {
        (self.count > 0).then(|| self.sums[i] / self.count as f64)
    }
}

/// The JSON line of one log interval (`steps_per_s`: env steps per second).
pub fn train_record(step: usize, acc: &SacAccumulator, steps_per_s: f64) -> Value {
    json!({
        "kind": "train",
        "step": step,
        "critic_loss": acc.mean(0),
        "actor_loss": acc.mean(1),
        "alpha": acc.mean(2),
        "entropy": acc.mean(3),
        "alpha_loss": acc.mean(4),
        "steps_per_s": steps_per_s,
        "updates": acc.count,
    })
}

/// Everything that evolves during a SAC run except the replay buffer and the env.
#[derive(Debug)]
pub struct SacLearner {
    /// Hyperparameters.
    pub config: SacConfig,
    /// Observation width.
    pub obs_dim: usize,
    /// Action width.
    pub act_dim: usize,
    /// Networks and temperature.
    pub nets: SacNets,
    /// Optimizers.
    pub opt: SacOptimizers,
    /// Env steps done.
    pub step: usize,
    /// Every random draw of the run (warm-up actions, policy samples, minibatches).
    pub rng: ChaCha8Rng,
    /// Where the tensors live.
    pub device: Device,
}

impl SacLearner {
    /// Fresh networks (from `config.seed`), zero Adam state, step 0.
    pub fn new(
        config: SacConfig,
        obs_dim: usize,
        act_dim: usize,
        device: Device,
    ) -> Result<SacLearner, AlgoError> {
        config.validate()?;
        let nets = SacNets::new(&config, obs_dim, act_dim, &device)?;
        let opt = SacOptimizers::new(&nets, &config)?;
        let rng = super::training_rng(config.seed);
        Ok(SacLearner {
            config,
            obs_dim,
            act_dim,
            nets,
            opt,
            step: 0,
            rng,
            device,
        })
    }

    /// The action for env step `self.step`: uniform in [-1, 1] during the warm-up
    /// (log-probability `−act_dim · ln 2`), else a sample of the current policy.
    pub fn act(&mut self, obs: &[f64]) -> Result<ActionSample, AlgoError> {
        if self.step < self.config.warmup {
            return Ok(ActionSample {
                action: (0..self.act_dim)
                    .map(|_| self.rng.random_range(-1.0..=1.0))
                    .collect(),
                log_prob: -(self.act_dim as f64) * std::f64::consts::LN_2,
            });
        }
        let x = Tensor::from_vec(f32s(obs).collect(), (1, self.obs_dim), &self.device)?;
        let (mean, log_std) = self.nets.actor.forward(&x)?;
        let mean = mean.flatten_all()?.to_vec1::<f32>()?;
        let log_std = log_std.flatten_all()?.to_vec1::<f32>()?;
        Ok(sample_tanh_gaussian(&mean, &log_std, &mut self.rng))
    }

    /// One SAC update on a minibatch of `replay`.
    pub fn update(&mut self, replay: &ReplayBuffer) -> Result<SacStats, AlgoError> {
        let batch = super::batch::Batch::sample(
            &replay.data,
            self.config.batch_size,
            &mut self.rng,
            &self.device,
        )?;
        Ok(sac::update(
            &self.nets,
            &mut self.opt,
            &self.config,
            &batch,
            &mut self.rng,
        )?)
    }

    /// The current policy as a plain-Rust [`TanhGaussianPolicy`].
    pub fn policy(&self) -> Result<TanhGaussianPolicy, AlgoError> {
        TanhGaussianPolicy::from_actor(
            &self.nets.actor,
            self.obs_dim,
            format!(
                "sac tanh-gaussian policy, hidden {:?} Relu, trained online on {} ({} env steps)",
                self.config.hidden, self.config.env, self.step
            ),
        )
    }

    /// Writes a checkpoint (every network, `log_alpha`, the three Adam states, RNG, step,
    /// the partial log sums) to `path` atomically.
    pub fn save(&self, acc: &SacAccumulator, path: &Path) -> Result<(), AlgoError> {
        let tensors = checkpoint::state_tensors(
            &self.nets.named_vars(),
            &[
                ("actor", &self.opt.actor),
                ("critic", &self.opt.critic),
                ("alpha", &self.opt.alpha),
            ],
        );
        let mut meta = HashMap::new();
        meta.insert("reg_version".into(), env!("CARGO_PKG_VERSION").into());
        meta.insert("env".into(), self.config.env.clone());
        meta.insert("obs_dim".into(), self.obs_dim.to_string());
        meta.insert("act_dim".into(), self.act_dim.to_string());
        meta.insert("algo".into(), sac::ALGO.into());
        meta.insert("dataset".into(), "online".into());
        meta.insert("hyperparameters".into(), json(&self.config));
        meta.insert("step".into(), self.step.to_string());
        let adam_steps = [
            self.opt.actor.step,
            self.opt.critic.step,
            self.opt.alpha.step,
        ];
        meta.insert("adam_steps".into(), json(&adam_steps));
        meta.insert("rng".into(), json(&self.rng));
        meta.insert("log_acc".into(), json(acc));
        checkpoint::write_tensors(path, &tensors, meta)
    }

    /// Restores a checkpoint written by [`SacLearner::save`].
    pub fn load(path: &Path, device: &Device) -> Result<(SacLearner, SacAccumulator), AlgoError> {
        let file = CheckpointFile::open(path)?;
        let header = file.header()?;
        let err = |message: String| AlgoError::Checkpoint {
            path: path.to_path_buf(),
            message,
        };
        if header.algo != sac::ALGO {
            return Err(err(format!(
                "written by `reg train` (algo {}), not by `reg sac`",
                header.algo
            )));
        }
        let config: SacConfig = file.parse("hyperparameters")?;
        config.validate().map_err(|e| err(e.to_string()))?;
        let mut learner = SacLearner::new(config, header.obs_dim, header.act_dim, device.clone())?;
        file.restore(
            &learner.nets.named_vars(),
            &[
                ("actor", &learner.opt.actor),
                ("critic", &learner.opt.critic),
                ("alpha", &learner.opt.alpha),
            ],
            device,
        )?;
        let [a, c, al]: [usize; 3] = file.parse("adam_steps")?;
        learner.opt.actor.step = a;
        learner.opt.critic.step = c;
        learner.opt.alpha.step = al;
        learner.rng = file.parse("rng")?;
        learner.step = header.step;
        let acc = file.parse("log_acc")?;
        Ok((learner, acc))
    }
}

fn run_dir_err(path: &Path, message: String) -> AlgoError {
    AlgoError::RunDir {
        path: path.to_path_buf(),
        message,
    }
}

fn data_err(path: &Path) -> impl FnOnce(DataError) -> AlgoError + '_ {
    move |e| run_dir_err(path, e.to_string())
}

/// The replay file's metadata (D4RL's `metadata/*` keys, as `collect` writes them).
fn replay_meta(
    config: &SacConfig,
    max_steps: usize,
    step: usize,
) -> Vec<(&'static str, MetaValue)> {
    vec![
        ("metadata/algorithm", MetaValue::Str(sac::ALGO.into())),
        (
            "metadata/policy",
            MetaValue::Str(format!(
                "sac replay buffer: {} uniform warm-up steps, then the learning policy's samples (env steps 0..{step})",
                config.warmup.min(step)
            )),
        ),
        ("metadata/env", MetaValue::Str(config.env.clone())),
        ("metadata/seed", MetaValue::Int(config.seed as i64)),
        ("metadata/noise", MetaValue::Float(0.0)),
        ("metadata/warmup", MetaValue::Int(config.warmup as i64)),
        (
            "metadata/max_episode_steps",
            MetaValue::Int(max_steps as i64),
        ),
        (
            "metadata/reg_version",
            MetaValue::Str(env!("CARGO_PKG_VERSION").into()),
        ),
    ]
}

/// Trains SAC online on `config.env` into `opts.out` (see the module docs for the run
/// directory and `--resume`). A fresh run refuses a directory that already holds a run.
pub fn run(config: SacConfig, opts: &SacOptions) -> Result<SacSummary, AlgoError> {
    config.validate()?;
    let mut env: Box<dyn Env> = crate::envs::make(&config.env)?;
    env.reset(Some(config.seed))?;
    let (obs_dim, act_dim) = (env.obs_dim(), env.act_dim());
    let (nq, nv) = (env.qpos().len(), env.qvel().len());
    let max_steps = env.max_steps();
    let out = &opts.out;
    let replay_path = out.join(REPLAY_FILE);
    let device = Device::Cpu;

    let (mut learner, mut acc, mut replay, resumed_from) = match run_dir::start(out, opts.resume)? {
        Some(path) => {
            let (learner, acc) = SacLearner::load(&path, &device)?;
            let diff = config_diff(&learner.config, &config, &["steps"]);
            if !diff.is_empty() {
                return Err(run_dir_err(
                    &path,
                    format!(
                        "--resume with other settings than the checkpoint: {}",
                        diff.join(", ")
                    ),
                ));
            }
            if config.steps < learner.step {
                return Err(run_dir_err(
                    &path,
                    format!(
                        "--steps {} is below the checkpoint's step {}",
                        config.steps, learner.step
                    ),
                ));
            }
            if (learner.obs_dim, learner.act_dim) != (obs_dim, act_dim) {
                return Err(run_dir_err(
                    &path,
                    format!(
                        "dims {}/{} do not fit env {} ({obs_dim}/{act_dim})",
                        learner.obs_dim, learner.act_dim, config.env
                    ),
                ));
            }
            let replay = ReplayBuffer::read_hdf5(
                &replay_path,
                config.replay_size,
                learner.step,
                (obs_dim, act_dim, nq, nv),
            )
            .map_err(data_err(&replay_path))?;
            run_dir::truncate_log(out, learner.step)?;
            let mut learner = learner;
            // Only `steps` may differ from the checkpoint's config.
            learner.config = config.clone();
            let from = learner.step;
            (learner, acc, replay, Some(from))
        }
        None => {
            let learner = SacLearner::new(config.clone(), obs_dim, act_dim, device.clone())?;
            let replay = ReplayBuffer::new(config.replay_size, obs_dim, act_dim, nq, nv);
            (learner, SacAccumulator::default(), replay, None)
        }
    };
    run_dir::write_config(out, &config)?;
    let mut log = JsonlLog::open(out)?;
    let bar = run_dir::progress_bar(opts.progress, config.steps, learner.step);

    let eval_opts = EvalOptions {
        episodes: config.eval_episodes,
        seed: config.eval_seed,
        goal: None,
    };
    let evaluate = |learner: &SacLearner| -> Result<EvalReport, AlgoError> {
        Ok(eval::evaluate(&config.env, &learner.policy()?, &eval_opts)?)
    };
    let save_replay = |replay: &ReplayBuffer, path: &Path, step: usize| {
        replay
            .write_hdf5(path, &replay_meta(&config, max_steps, step))
            .map_err(data_err(path))
    };
    let final_checkpoint = out.join("final.safetensors");
    if resumed_from == Some(config.steps) && final_checkpoint.is_file() {
        // Nothing left to train.
        bar.finish_and_clear();
        if let Some(path) = &opts.dump_replay {
            save_replay(&replay, path, learner.step)?;
        }
        return Ok(SacSummary {
            steps: learner.step,
            resumed_from,
            episodes: 0,
            final_eval: None,
            final_checkpoint,
            replay_rows: replay.len(),
        });
    }

    // A fresh run seeds the env with `seed`; a resumed one with `seed + step`.
    let mut obs = env.reset(Some(config.seed.wrapping_add(learner.step as u64)))?;
    let mut episode_return = 0.0;
    let mut t = 0usize;
    let mut episodes = 0usize;
    let mut final_eval = None;
    let mut interval = Interval::new();
    let (mut last_return, mut last_eval) = (String::new(), String::new());
    while learner.step < config.steps {
        // Act and record.
        let sample = learner.act(&obs)?;
        let (qpos, qvel) = (env.qpos().to_vec(), env.qvel().to_vec());
        let s = env.step(&sample.action)?;
        t += 1;
        let timeout = t == max_steps;
        let terminal = !timeout && s.terminated;
        replay.push(&ReplayRow {
            obs: &obs,
            action: &sample.action,
            reward: s.reward,
            next_obs: &s.obs,
            terminal,
            timeout,
            qpos: &qpos,
            qvel: &qvel,
            log_prob: sample.log_prob,
        });
        learner.step += 1;
        let step = learner.step;
        episode_return += s.reward;
        if terminal || timeout {
            log.write(
                &json!({"kind": "episode", "step": step, "return": episode_return, "length": t}),
            )?;
            last_return = format!(" | ep return {episode_return:.1}");
            episodes += 1;
            episode_return = 0.0;
            t = 0;
            obs = env.reset(None)?;
        } else {
            obs = s.obs;
        }

        // Learn.
        if step > config.warmup {
            let stats = learner.update(&replay)?;
            acc.add(&stats);
        }
        interval.tick();
        bar.inc(1);

        if step % config.log_every == 0 || step == config.steps {
            log.write(&train_record(step, &acc, interval.rate()))?;
            bar.set_message(format!(
                "Q {} α {}{last_return}{last_eval}",
                fmt_mean(acc.mean(0)),
                fmt_mean(acc.mean(2))
            ));
            acc = SacAccumulator::default();
            interval.reset();
        }
        let checkpoint_due = config.checkpoint_every > 0 && step % config.checkpoint_every == 0;
        let eval_due = (config.eval_every > 0 && step % config.eval_every == 0)
            || checkpoint_due
            || step == config.steps;
        if eval_due && config.eval_episodes > 0 {
            let report = evaluate(&learner)?;
            log.write(&eval_record(step, &report))?;
            last_eval = match report.score_mean {
                Some(s) => format!(" | score {s:.1}"),
                None => format!(" | eval return {:.1}", report.return_mean),
            };
            final_eval = Some(report);
        }
        if checkpoint_due || step == config.steps {
            // The replay first: a checkpoint never points past the replay on disk.
            save_replay(&replay, &replay_path, step)?;
            if checkpoint_due {
                learner.save(&acc, &checkpoint_path(out, step))?;
            }
        }
        if eval_due || checkpoint_due {
            // Keep evaluation and file writing out of the next interval's steps/s.
            interval.restart_clock();
        }
    }
    bar.finish();
    learner.save(&acc, &final_checkpoint)?;
    if let Some(path) = &opts.dump_replay {
        save_replay(&replay, path, learner.step)?;
    }
    Ok(SacSummary {
        steps: learner.step,
        resumed_from,
        episodes,
        final_eval,
        final_checkpoint,
        replay_rows: replay.len(),
    })
}
