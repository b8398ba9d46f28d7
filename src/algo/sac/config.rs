//! Every setting of a SAC run ([`SacConfig`], saved as `config.json`), its defaults
//! (SAC v2's hyperparameters) and its validation.

use crate::algo::AlgoError;
use serde::{Deserialize, Serialize};

/// Value of a SAC checkpoint's `algo` metadata key.
pub const ALGO: &str = "sac";

/// Every hyperparameter and loop setting of a SAC run (saved as `config.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SacConfig {
    /// Always `sac`: names the algorithm in `config.json` as the offline `TrainConfig`'s
    /// `algo` does (`reg plot` reads it). Absent in the first runs' files, hence the default.
    #[serde(default = "sac_algo")]
    pub algo: String,
    /// Canonical env name (`hopper`, `pointmass`, ...).
    pub env: String,
    /// Seeds the network initialisation, the training env and every random draw.
    pub seed: u64,
    /// Env steps in total (warm-up included).
    pub steps: usize,
    /// Env steps with uniform random actions before learning starts.
    pub warmup: usize,
    /// Minibatch size.
    pub batch_size: usize,
    /// Replay capacity (a ring buffer: the oldest rows are overwritten).
    pub replay_size: usize,
    /// Discount γ.
    pub gamma: f64,
    /// Polyak rate τ of the target critics.
    pub tau: f64,
    /// Adam learning rate of the actor.
    pub lr_actor: f64,
    /// Adam learning rate of both critics.
    pub lr_critic: f64,
    /// Adam learning rate of `log_alpha`.
    pub lr_alpha: f64,
    /// Adam β1.
    pub adam_beta1: f64,
    /// Adam β2.
    pub adam_beta2: f64,
    /// Adam ε.
    pub adam_eps: f64,
    /// Hidden widths of the actor and of each critic (ReLU).
    pub hidden: Vec<usize>,
    /// Lower end of the tanh-rescaled `log_std` range.
    pub log_std_min: f64,
    /// Upper end of the tanh-rescaled `log_std` range.
    pub log_std_max: f64,
    /// Initial temperature α (`log_alpha = ln(init_alpha)`).
    pub init_alpha: f64,
    /// Target entropy; `None` is `−act_dim`.
    pub target_entropy: Option<f64>,
    /// Evaluate every K env steps (also at every checkpoint and at the end); 0 = not
    /// periodically.
    pub eval_every: usize,
    /// Episodes per evaluation; 0 = no evaluation.
    pub eval_episodes: usize,
    /// Evaluation episode i is reset with seed `eval_seed + i`.
    pub eval_seed: u64,
    /// Write `ckpt_<step>.safetensors` and `replay.hdf5` every K env steps; 0 = only at the end.
    pub checkpoint_every: usize,
    /// A `train` line in `log.jsonl` every K env steps.
    pub log_every: usize,
}

fn sac_algo() -> String {
    ALGO.to_string()
}

impl SacConfig {
    /// The defaults of `reg sac` for `env` (SAC v2's hyperparameters).
    pub fn defaults(env: &str) -> SacConfig {
        SacConfig {
            algo: ALGO.to_string(),
            env: env.to_string(),
            seed: 0,
            steps: 1_000_000,
            warmup: 10_000,
            batch_size: 256,
            replay_size: 1_000_000,
            gamma: 0.99,
            tau: 0.005,
            lr_actor: 3e-4,
            lr_critic: 3e-4,
            lr_alpha: 3e-4,
            adam_beta1: 0.9,
            adam_beta2: 0.999,
            adam_eps: 1e-8,
            hidden: vec![256, 256],
            log_std_min: -5.0,
            log_std_max: 2.0,
            init_alpha: 1.0,
            target_entropy: None,
            eval_every: 10_000,
            eval_episodes: 10,
            eval_seed: 0,
            checkpoint_every: 10_000,
            log_every: 1000,
        }
    }

    /// Checks ranges that would otherwise give a silent wrong run (messages name the flag).
    pub fn validate(&self) -> std::result::Result<(), AlgoError> {
        let bad = |what: &str| Err(AlgoError::Config(what.to_string()));
        if self.algo != ALGO {
            return Err(AlgoError::Config(format!(
                "algo {:?}: a SAC configuration has algo \"{ALGO}\"",
                self.algo
            )));
        }
        if self.steps == 0 {
            return bad("--steps must be at least 1");
        }
        if self.batch_size == 0 {
            return bad("--batch-size must be at least 1");
        }
        if self.replay_size == 0 {
            return bad("--replay-size must be at least 1");
        }
        use crate::algo::config::{
            check_hidden, check_learning_rates, check_size, MAX_BATCH, MAX_EVAL_EPISODES,
        };
        check_size("--batch-size", self.batch_size, MAX_BATCH)?;
        check_size("--eval-episodes", self.eval_episodes, MAX_EVAL_EPISODES)?;
        // The replay ring is allocated up front: 100M rows of a 111-wide ant is ~100 GB.
        check_size("--replay-size", self.replay_size, 100_000_000)?;
        if self.batch_size > self.replay_size {
            return Err(AlgoError::Config(format!(
                "--batch-size {} is larger than --replay-size {}",
                self.batch_size, self.replay_size
            )));
        }
        if self.log_every == 0 {
            return bad("--log-every must be at least 1");
        }
        check_hidden(&self.hidden)?;
        if !(0.0..=1.0).contains(&self.gamma) || !(0.0..=1.0).contains(&self.tau) {
            return bad("gamma and tau must lie in [0, 1]");
        }
        check_learning_rates(&[
            ("lr_actor", self.lr_actor),
            ("lr_critic", self.lr_critic),
            ("lr_alpha", self.lr_alpha),
        ])?;
        if !(self.init_alpha.is_finite() && self.init_alpha > 0.0) {
            return bad("init_alpha must be finite and > 0");
        }
        if !(self.log_std_min.is_finite()
            && self.log_std_max.is_finite()
            && self.log_std_min < self.log_std_max)
        {
            return bad("log_std_min must be finite and below log_std_max");
        }
        if self.target_entropy.is_some_and(|h| !h.is_finite()) {
            return bad("target_entropy must be finite");
        }
        Ok(())
    }

    /// The entropy α is tuned toward: `target_entropy`, else `−act_dim`.
    pub fn target_entropy_for(&self, act_dim: usize) -> f64 {
        self.target_entropy.unwrap_or(-(act_dim as f64))
    }
}
