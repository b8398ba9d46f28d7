//! The learning side of a SAC run: networks, optimizers, temperature, RNG and step
//! ([`SacLearner`], everything a checkpoint holds), and the log interval's running sums.

use super::config::SacConfig;
use super::replay::{f32s, ReplayBuffer};
use super::update::{self as sac, SacNets, SacOptimizers, SacStats};
use crate::algo::checkpoint::{self, json, CheckpointFile};
use crate::algo::policy::{sample_tanh_gaussian, TanhGaussianPolicy};
use crate::algo::AlgoError;
use crate::policy::ActionSample;
use candle_core::{Device, Tensor};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::path::Path;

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

/// One `"kind":"train"` line of `reg sac`: the means over a log interval (`None`, written
/// `null`, while no update happened in it).
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "kind", rename = "train")]
pub struct SacTrainRecord {
    /// Env step.
    pub step: u64,
    /// Critic loss.
    pub critic_loss: Option<f64>,
    /// Actor loss.
    pub actor_loss: Option<f64>,
    /// Temperature α.
    pub alpha: Option<f64>,
    /// Policy entropy estimate.
    pub entropy: Option<f64>,
    /// Temperature loss.
    pub alpha_loss: Option<f64>,
    /// Env steps per second.
    pub steps_per_s: f64,
    /// Updates averaged into this line.
    pub updates: u64,
}

/// The log line of one interval (`steps_per_s`: env steps per second).
pub fn train_record(step: usize, acc: &SacAccumulator, steps_per_s: f64) -> SacTrainRecord {
    SacTrainRecord {
        step: step as u64,
        critic_loss: acc.mean(0),
        actor_loss: acc.mean(1),
        alpha: acc.mean(2),
        entropy: acc.mean(3),
        alpha_loss: acc.mean(4),
        steps_per_s,
        updates: acc.count as u64,
    }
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
        let rng = crate::algo::training_rng(config.seed);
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
        let batch = crate::algo::batch::Batch::sample(
            &replay.data,
            self.config.batch_size,
            &mut self.rng,
            &self.device,
        )?;
        let (nets, opt, config, rng) = (&self.nets, &mut self.opt, &self.config, &mut self.rng);
        // On a thread of the rayon pool, so that the update's parallel parts and candle's
        // matmuls split their work there directly (as the offline `Learner::update` does).
        Ok(rayon::scope(|_| {
            sac::update(nets, opt, config, &batch, rng)
        })?)
    }

    /// Selects the fused CPU kernels (`true`, the default) or candle's plain ops for every
    /// network, optimizer and Polyak step (`false`); both give identical results.
    pub fn set_fused_kernels(&mut self, fused: bool) {
        self.nets.set_fused(fused);
        self.opt.set_fused(fused);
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
        meta.insert("algo".into(), super::ALGO.into());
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
        if header.algo != super::ALGO {
            return Err(err(format!(
                "written by `reg train` (algo {}), not by `reg sac`",
                header.algo
            )));
        }
        let config: SacConfig = file.parse("hyperparameters")?;
        config.validate().map_err(|e| err(e.to_string()))?;
        let (obs, act) = (header.obs_dim, header.act_dim);
        file.check_dim("obs_dim", obs, "actor.l0.weight", 1)?;
        file.check_dim(
            "obs_dim + act_dim",
            obs.saturating_add(act),
            "q1.l0.weight",
            1,
        )?;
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
