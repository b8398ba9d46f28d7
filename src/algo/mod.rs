//! Offline RL training: REG (the paper's algorithm), IQL and BC on shared networks, data
//! sampling and optimizers; checkpoints; the trained Gaussian policy.
//!
//! - [`config`]: every hyperparameter ([`TrainConfig`]) and the Table-2 presets.
//! - [`networks`]: MLPs, V, twin Q with targets, the Gaussian actor.
//! - [`reg`], [`iql`], [`bc`]: one update step each, readable top to bottom.
//! - [`Learner`]: networks + optimizers + step + RNG, i.e. everything a checkpoint holds.
//! - [`checkpoint`]: safetensors save/load with metadata; [`trainer`]: the training loop.
//! - [`policy`]: the trained actors as plain-Rust [`crate::policy::Policy`]s (loaded by
//!   [`load_policy`]); [`evaluate_checkpoint`]: a checkpoint rolled out in its env.
//! - [`sac`]: online SAC (`reg sac`): its update, learner, env loop, replay and run loop.
//!
//! The run directory these loops write (file names, lock, log) is [`crate::run`]'s.

pub mod adam;
pub mod batch;
pub mod bc;
pub mod checkpoint;
pub mod common;
pub mod config;
pub mod evaluate;
pub mod fused;
pub mod inspect;
pub mod iql;
pub mod networks;
pub mod overrides;
pub mod policy;
pub mod reg;
pub mod sac;
pub mod trainer;

pub use checkpoint::{load_checkpoint, Checkpoint};
pub use checkpoint::{load_policy, load_policy_with_header};
pub use config::{Algo, PgBaseline, TrainConfig};
pub use evaluate::{evaluate_checkpoint, CheckpointEvalError};
pub use policy::GaussianPolicy;
pub use trainer::{train, TrainOptions, TrainSummary};

use crate::data::Transitions;
use adam::Adam;
use batch::Batch;
use candle_core::Device;
use networks::Networks;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// A training or checkpoint error.
#[derive(Debug, thiserror::Error)]
pub enum AlgoError {
    /// A tensor operation failed.
    #[error("tensor error: {0}")]
    Candle(#[from] candle_core::Error),
    /// A file could not be read or written (the OS error is the `source`).
    #[error("cannot access {path}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        source: std::io::Error,
    },
    /// A checkpoint is missing a piece, malformed, or does not fit.
    #[error("checkpoint {path}: {message}")]
    Checkpoint {
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        message: String,
    },
    /// REG on a dataset without a Table-2 preset and without explicit `--alpha/--lambda`.
    #[error(
        "dataset {dataset:?} has no REG preset (paper Table 2 covers the D4RL locomotion \
         medium/medium-replay/medium-expert and AntMaze datasets); pass --alpha and --lambda"
    )]
    NoPreset {
        /// The dataset name.
        dataset: String,
    },
    /// An invalid hyperparameter.
    #[error("invalid configuration: {0}")]
    Config(String),
    /// The data do not fit the run (dims, emptiness).
    #[error("dataset {dataset}: {message}")]
    Data {
        /// Dataset name.
        dataset: String,
        /// What is wrong.
        message: String,
    },
    /// The training directory is not in the expected state.
    #[error("{path}: {message}")]
    RunDir {
        /// The directory.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// A loss became NaN or infinite: training stops rather than go on with broken weights
    /// (none are saved from this point).
    #[error("training diverged at step {step}: {what} is {value} (nothing saved from this step on; the last checkpoint is intact)")]
    Diverged {
        /// The update that produced it (1-based).
        step: usize,
        /// Which loss.
        what: &'static str,
        /// Its value.
        value: f64,
    },
    /// The run directory cannot be used as asked, or a file in it cannot be accessed.
    #[error(transparent)]
    Run(#[from] crate::run::RunError),
    /// An environment error.
    #[error(transparent)]
    Env(#[from] crate::envs::EnvError),
    /// An evaluation failed (its message is whole: printed once, not again as a source).
    #[error(transparent)]
    Eval(#[from] crate::eval::EvalError),
}

/// The device named by a `--device` flag: `cpu`, `cuda` (= `cuda:0`) or `cuda:N`. A CUDA
/// device needs a build with the `cuda` cargo feature (candle's CUDA backend) and a GPU;
/// otherwise the error says which of the two is missing.
pub fn parse_device(name: &str) -> Result<Device, AlgoError> {
    let name = name.trim();
    if name == "cpu" {
        return Ok(Device::Cpu);
    }
    let ordinal = match name.strip_prefix("cuda") {
        Some("") => 0,
        Some(rest) => rest
            .strip_prefix(':')
            .and_then(|n| n.parse::<usize>().ok())
            .ok_or_else(|| {
                AlgoError::Config(format!(
                    "device {name:?}: expected cpu, cuda or cuda:N with N a GPU index"
                ))
            })?,
        None => {
            return Err(AlgoError::Config(format!(
                "device {name:?}: expected cpu, cuda or cuda:N"
            )))
        }
    };
    if !cfg!(feature = "cuda") {
        return Err(AlgoError::Config(format!(
            "device {name:?}: this build has no CUDA support (rebuild with `--features cuda`)"
        )));
    }
    Device::new_cuda(ordinal)
        .map_err(|e| AlgoError::Config(format!("device {name:?}: cannot open the GPU: {e}")))
}

/// What one update step measured (`None`: the algorithm has no such quantity).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StepStats {
    /// Value loss (REG eq. 10 or IQL's expectile loss).
    pub value_loss: Option<f64>,
    /// Policy loss: WBC (REG), AWR (IQL) or negative log-likelihood (BC).
    pub policy_loss: f64,
    /// Critic loss (eq. 11).
    pub critic_loss: Option<f64>,
    /// REG's policy-gradient surrogate loss (λ > 0 only).
    pub pg_loss: Option<f64>,
    /// Norm of the WBC (REG) / AWR (IQL) / BC policy gradient.
    pub g_wbc_norm: Option<f64>,
    /// Norm of the policy gradient `g_pg` (REG, λ > 0).
    pub g_pg_norm: Option<f64>,
    /// `cos(g_wbc, g_pg)` (REG, λ > 0).
    pub cos_wbc_pg: Option<f64>,
    /// Fraction of positive WBC weights (REG).
    pub pos_weight_frac: Option<f64>,
    /// Policy learning rate used.
    pub lr_policy: f64,
    /// Value learning rate used.
    pub lr_value: f64,
    /// Critic learning rate used.
    pub lr_critic: f64,
}

/// The three optimizers: policy, value, both critics.
#[derive(Debug)]
pub struct Optimizers {
    /// Policy (cosine-decayed learning rate).
    pub actor: Adam,
    /// V.
    pub value: Adam,
    /// Q1 and Q2 together.
    pub critic: Adam,
    /// Use the fused CPU kernels for Adam and Polyak averaging (default; bit-identical to
    /// the candle formulation, which `false` selects).
    pub fused: bool,
}

impl Optimizers {
    /// Fresh Adam state for `nets`.
    pub fn new(nets: &Networks, config: &TrainConfig) -> candle_core::Result<Optimizers> {
        let make = |vars, lr| {
            Adam::new(
                vars,
                lr,
                config.adam_beta1,
                config.adam_beta2,
                config.adam_eps,
            )
        };
        Ok(Optimizers {
            actor: make(nets.actor.named_vars(), config.lr_policy)?,
            value: make(nets.value.named_vars("value"), config.lr_value)?,
            critic: make(nets.critic_vars(), config.lr_critic)?,
            fused: true,
        })
    }
}

/// Everything that evolves during training: a checkpoint restores exactly this.
#[derive(Debug)]
pub struct Learner {
    /// Hyperparameters.
    pub config: TrainConfig,
    /// Observation width.
    pub obs_dim: usize,
    /// Action width.
    pub act_dim: usize,
    /// Networks.
    pub nets: Networks,
    /// Optimizers.
    pub opt: Optimizers,
    /// Updates done so far.
    pub step: usize,
    /// Minibatch sampling and policy noise.
    pub rng: ChaCha8Rng,
    /// Where the tensors live.
    pub device: Device,
}

/// Running sums of [`StepStats`] over a log interval (part of a checkpoint, so a resumed
/// run writes the same averages).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct StatsAccumulator {
    /// Steps summed.
    pub count: usize,
    /// Sums (index: value, policy, critic, pg, g_wbc, g_pg, cos, pos_frac); stored as bit
    /// patterns because JSON float parsing need not round-trip every last bit.
    #[serde(with = "f64_bits")]
    pub sums: [f64; 8],
    /// How many steps had each quantity.
    pub counts: [usize; 8],
}

mod f64_bits {
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(v: &[f64; 8], s: S) -> Result<S::Ok, S::Error> {
        s.collect_seq(v.iter().map(|x| x.to_bits()))
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<[f64; 8], D::Error> {
        let bits = <[u64; 8]>::deserialize(d)?;
        Ok(bits.map(f64::from_bits))
    }
}

impl StatsAccumulator {
    /// Adds one step.
    pub fn add(&mut self, s: &StepStats) {
        self.count += 1;
        let vals = [
            s.value_loss,
            Some(s.policy_loss),
            s.critic_loss,
            s.pg_loss,
            s.g_wbc_norm,
            s.g_pg_norm,
            s.cos_wbc_pg,
            s.pos_weight_frac,
        ];
        for (i, v) in vals.iter().enumerate() {
            if let Some(v) = v {
                self.sums[i] += v;
                self.counts[i] += 1;
            }
        }
    }

    /// The mean of quantity `i` (None if no step had it).
    pub fn mean(&self, i: usize) -> Option<f64> {
        (self.counts[i] > 0).then(|| self.sums[i] / self.counts[i] as f64)
    }
}

/// The RNG of a run's random draws (minibatches, policy noise): `seed`'s stream 1, apart
/// from the network initialisation's stream 0 of the same seed.
pub(crate) fn training_rng(seed: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(1);
    rng
}

impl StepStats {
    /// The first non-finite loss of the step, by name.
    pub fn non_finite_loss(&self) -> Option<(&'static str, f64)> {
        [
            ("the value loss", self.value_loss),
            ("the policy loss", Some(self.policy_loss)),
            ("the critic loss", self.critic_loss),
            ("the policy-gradient loss", self.pg_loss),
        ]
        .into_iter()
        .find_map(|(what, v)| v.filter(|v| !v.is_finite()).map(|v| (what, v)))
    }
}

impl Learner {
    /// A fresh learner: networks initialised from `config.seed`, zero Adam state, step 0.
    pub fn new(
        config: TrainConfig,
        obs_dim: usize,
        act_dim: usize,
        device: Device,
    ) -> Result<Learner, AlgoError> {
        config.validate()?;
        let nets = Networks::new(&config, obs_dim, act_dim, &device)?;
        let opt = Optimizers::new(&nets, &config)?;
        let rng = training_rng(config.seed);
        Ok(Learner {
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

    /// One gradient step of the configured algorithm on a fresh minibatch of `data`.
    pub fn update(&mut self, data: &Transitions) -> Result<StepStats, AlgoError> {
        if data.is_empty() || (data.obs_dim, data.act_dim) != (self.obs_dim, self.act_dim) {
            return Err(AlgoError::Data {
                dataset: self.config.dataset.clone(),
                message: format!(
                    "{} transitions of widths {}/{}; the learner needs at least one of widths {}/{}",
                    data.len(),
                    data.obs_dim,
                    data.act_dim,
                    self.obs_dim,
                    self.act_dim
                ),
            });
        }
        let batch = Batch::sample(data, self.config.batch_size, &mut self.rng, &self.device)?;
        let c = &self.config;
        let (nets, opt, rng, step) = (&self.nets, &mut self.opt, &mut self.rng, self.step);
        // The step runs on a thread of the rayon pool, so that the update's parallel parts
        // and candle's matmuls split their work there directly instead of each handing it
        // over from this thread and waiting to be woken (same ops, same results).
        let stats = rayon::scope(|_| match c.algo {
            Algo::Reg => reg::update(nets, opt, c, &batch, rng, step),
            Algo::Iql => iql::update(nets, opt, c, &batch, step),
            Algo::Bc => bc::update(nets, opt, c, &batch, step),
        })?;
        self.step += 1;
        Ok(stats)
    }

    /// Selects the fused CPU kernels (`true`, the default) or the straightforward candle
    /// formulation of the optimizer and Polyak steps (`false`); both give identical results.
    pub fn set_fused_kernels(&mut self, fused: bool) {
        self.nets.set_fused(fused);
        self.opt.fused = fused;
        for adam in [
            &mut self.opt.actor,
            &mut self.opt.value,
            &mut self.opt.critic,
        ] {
            adam.fused = fused;
        }
    }

    /// The current policy as a plain-Rust [`GaussianPolicy`] (for evaluation).
    pub fn policy(&self) -> Result<GaussianPolicy, AlgoError> {
        GaussianPolicy::from_actor(&self.nets.actor, &self.config, self.obs_dim, self.act_dim)
    }
}
