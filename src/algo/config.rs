//! Every training hyperparameter in one place, with the defaults of docs/ALGORITHM.md and the
//! paper's per-dataset presets (Table 2).

use super::AlgoError;
use crate::data::RewardScale;
use serde::{Deserialize, Serialize};

/// Which algorithm the trainer runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Algo {
    /// REG: one-sided value regression + WBC policy with orthogonal policy gradients.
    Reg,
    /// IQL: expectile value regression + AWR policy.
    Iql,
    /// Behaviour cloning: maximum likelihood of the dataset actions.
    Bc,
}

impl Algo {
    /// Lower-case name (`reg`, `iql`, `bc`).
    pub fn name(self) -> &'static str {
        match self {
            Algo::Reg => "reg",
            Algo::Iql => "iql",
            Algo::Bc => "bc",
        }
    }
}

/// What the REG policy-gradient term subtracts from `min(Q1', Q2')(s, a~)`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum PgBaseline {
    /// Subtract `V(s)`: same expectation as the paper's `g_pg`, much lower variance.
    Value,
    /// The paper's formula taken literally (`Q · ∇log π`).
    None,
}

/// Hidden-layer nonlinearity.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Activation {
    /// max(0, x) (MuJoCo locomotion).
    Relu,
    /// x · sigmoid(x) (AntMaze).
    Swish,
}

/// Which family of D4RL tasks a run belongs to; picks the network shape and IQL's
/// expectile and temperature.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Domain {
    /// Gym-MuJoCo locomotion (hopper, walker2d, halfcheetah, ant) and small project tasks.
    Locomotion,
    /// AntMaze navigation.
    AntMaze,
}

impl Domain {
    /// The domain an env name belongs to.
    pub fn of_env(env: &str) -> Domain {
        if env.starts_with("antmaze") {
            Domain::AntMaze
        } else {
            Domain::Locomotion
        }
    }
}

/// Which reset seeds an evaluation's episodes use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum EvalSeeds {
    /// The evaluation at step `s` resets episode `i` with `eval_seed + s·episodes + i`: each
    /// evaluation sees new start states (disjoint seed sets for distinct steps), so averaging
    /// the last evaluations averages over starts too, and a run stays reproducible.
    PerStep,
    /// Every evaluation resets episode `i` with `eval_seed + i` (runs made before
    /// `per-step` existed; their config.json has no `eval_seeds` key).
    Fixed,
}

fn fixed_eval_seeds() -> EvalSeeds {
    EvalSeeds::Fixed
}

/// Largest accepted minibatch (2^20 rows: a 256-wide layer's activations are already 1 GiB).
pub const MAX_BATCH: usize = 1 << 20;
/// Largest accepted hidden-layer width.
pub const MAX_WIDTH: usize = 1 << 16;
/// Most weights accepted between a network's hidden layers, Σ h_i · h_(i+1) (2^26 = 67M:
/// 256 MiB of f32 per network before its copies and Adam's moments; 256×256 is 65,536).
pub const MAX_HIDDEN_WEIGHTS: usize = 1 << 26;
/// Largest accepted number of episodes per evaluation.
pub const MAX_EVAL_EPISODES: usize = crate::eval::MAX_EPISODES;

/// Refuses a size flag beyond `max`, naming it (huge values would otherwise overflow an
/// allocation, abort on memory, or run for days).
pub fn check_size(flag: &str, value: usize, max: usize) -> Result<(), AlgoError> {
    if value > max {
        return Err(AlgoError::Config(format!(
            "{flag} {value} is more than the largest accepted, {max}"
        )));
    }
    Ok(())
}

/// Refuses a learning rate that is negative or not finite, naming its key.
pub fn check_learning_rates(rates: &[(&str, f64)]) -> Result<(), AlgoError> {
    match rates.iter().find(|(_, lr)| !(lr.is_finite() && *lr >= 0.0)) {
        Some((name, _)) => Err(AlgoError::Config(format!("{name} must be finite and >= 0"))),
        None => Ok(()),
    }
}

/// Refuses hidden widths that are empty, zero, wider than [`MAX_WIDTH`] or together hold more
/// than [`MAX_HIDDEN_WEIGHTS`] weights (a network that size aborts on memory rather than
/// failing with an error).
pub fn check_hidden(hidden: &[usize]) -> Result<(), AlgoError> {
    if hidden.is_empty() || hidden.contains(&0) {
        return Err(AlgoError::Config(
            "hidden layer widths must be non-empty and positive".into(),
        ));
    }
    for &w in hidden {
        check_size("hidden layer width", w, MAX_WIDTH)?;
    }
    let weights = hidden
        .windows(2)
        .try_fold(0usize, |n, w| n.checked_add(w[0] * w[1]));
    if weights.is_none_or(|n| n > MAX_HIDDEN_WEIGHTS) {
        return Err(AlgoError::Config(format!(
            "hidden layers {hidden:?} hold more than the {MAX_HIDDEN_WEIGHTS} weights accepted \
             between them"
        )));
    }
    Ok(())
}

/// The complete, resolved configuration of a training run (saved as `config.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainConfig {
    /// Algorithm.
    pub algo: Algo,
    /// Canonical env name used for evaluation (`hopper`, `antmaze-umaze`, `pointmass`).
    pub env: String,
    /// Dataset name (file stem, e.g. `hopper-medium-v2`).
    pub dataset: String,
    /// REG value-regularisation weight α (eq. 10).
    pub alpha: f64,
    /// OPG strength λ (eq. 12); 0 is plain WBC.
    pub lambda: f64,
    /// Baseline of the REG policy-gradient term.
    pub pg_baseline: PgBaseline,
    /// IQL expectile τ.
    pub expectile: f64,
    /// IQL inverse temperature β.
    pub beta: f64,
    /// Clip of the WBC / AWR weights.
    pub max_weight: f64,
    /// Discount γ.
    pub gamma: f64,
    /// Polyak rate τ of the target critics.
    pub tau: f64,
    /// Adam learning rate of the policy (cosine-decayed to 0 over `steps`).
    pub lr_policy: f64,
    /// Adam learning rate of V (constant).
    pub lr_value: f64,
    /// Adam learning rate of Q1, Q2 (constant).
    pub lr_critic: f64,
    /// Whether the policy learning rate follows a cosine decay.
    pub cosine_decay: bool,
    /// Adam β1.
    pub adam_beta1: f64,
    /// Adam β2.
    pub adam_beta2: f64,
    /// Adam ε.
    pub adam_eps: f64,
    /// Hidden layer widths of every network.
    pub hidden: Vec<usize>,
    /// Hidden nonlinearity.
    pub activation: Activation,
    /// Lower clip of the policy's log standard deviation.
    pub log_std_min: f64,
    /// Upper clip of the policy's log standard deviation.
    pub log_std_max: f64,
    /// Gradient steps in total.
    pub steps: usize,
    /// Minibatch size.
    pub batch_size: usize,
    /// Seed of the network initialisation, minibatch sampling and policy noise.
    pub seed: u64,
    /// Evaluate every this many steps (0: only at the end).
    pub eval_every: usize,
    /// Episodes per evaluation.
    pub eval_episodes: usize,
    /// Base of the evaluation episodes' reset seeds (see [`EvalSeeds`]).
    pub eval_seed: u64,
    /// How the reset seeds move from one evaluation to the next.
    #[serde(default = "fixed_eval_seeds")]
    pub eval_seeds: EvalSeeds,
    /// Write a `train` log line every this many steps.
    pub log_every: usize,
    /// Write `ckpt_<step>.safetensors` every this many steps (0: only `final`).
    pub checkpoint_every: usize,
    /// The returns that normalize the evaluation scores to 0 and 100, when the dataset
    /// carries its own (Minari's `ref_min_score`, `ref_max_score`); absent: D4RL's for the
    /// env.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub score_reference: Option<[f64; 2]>,
    /// The factor locomotion rewards are scaled by: the file's own rule (the default, and
    /// what a config.json without the key means), D4RL's file's, or a number.
    #[serde(default)]
    pub reward_scale: RewardScale,
}

/// The D4RL name of a dataset file or name: normalised as the env registry reads names
/// (`data/hopper_medium-v2.hdf5` → `hopper-medium-v2`), D4RL's AntMaze file names mapped
/// to their ids (`Ant_maze_u-maze_noisy_multistart_False_multigoal_False_sparse.hdf5` →
/// `antmaze-umaze-v0`).
pub fn dataset_name(file_or_name: &str) -> String {
    let n = crate::envs::registry::normalize_name(file_or_name);
    crate::envs::antmaze::d4rl_name_from_file(&n).unwrap_or(n)
}

/// Alpha and lambda of the paper's Table 2 for a D4RL dataset name, with or without a
/// version suffix (`hopper-medium-v2` → `hopper-medium`).
pub fn preset(dataset: &str) -> Option<(f64, f64)> {
    let name = dataset_name(dataset);
    let name = crate::envs::registry::strip_d4rl_version(&name);
    let table: [(&str, f64, f64); 15] = [
        ("halfcheetah-medium", 0.2, 0.3),
        ("hopper-medium", 0.8, 0.4),
        ("walker2d-medium", 0.8, 0.5),
        ("halfcheetah-medium-replay", 0.2, 0.6),
        ("hopper-medium-replay", 0.8, 0.1),
        ("walker2d-medium-replay", 0.8, 0.4),
        ("halfcheetah-medium-expert", 0.2, 0.0),
        ("hopper-medium-expert", 0.8, 0.0),
        ("walker2d-medium-expert", 0.8, 0.6),
        ("antmaze-umaze", 0.2, 0.4),
        ("antmaze-umaze-diverse", 0.5, 0.1),
        ("antmaze-medium-play", 0.2, 0.4),
        ("antmaze-medium-diverse", 0.2, 0.4),
        ("antmaze-large-play", 0.2, 0.4),
        ("antmaze-large-diverse", 0.2, 0.4),
    ];
    table
        .iter()
        .find(|(n, _, _)| *n == name)
        .map(|&(_, a, l)| (a, l))
}

impl TrainConfig {
    /// The defaults of docs/ALGORITHM.md for `env` (network shape, IQL's τ and β by domain),
    /// with alpha/lambda from the dataset's preset where there is one (else 0, to be set).
    /// IQL runs at the official implementation's own settings (learning rate 3e-4 for all
    /// three networks, batch 256; on AntMaze a 256×256 ReLU network), REG and BC at the
    /// paper's (2e-4, batch 512; AntMaze 256-256-128-64 swish).
    pub fn defaults(algo: Algo, env: &str, dataset: &str) -> TrainConfig {
        let domain = Domain::of_env(env);
        let (alpha, lambda) = preset(dataset).unwrap_or((0.0, 0.0));
        let (hidden, activation, expectile, beta, eval_every, eval_episodes) = match domain {
            Domain::Locomotion => (vec![256, 256], Activation::Relu, 0.7, 3.0, 10_000, 10),
            Domain::AntMaze if algo == Algo::Iql => {
                (vec![256, 256], Activation::Relu, 0.9, 10.0, 20_000, 50)
            }
            Domain::AntMaze => (
                vec![256, 256, 128, 64],
                Activation::Swish,
                0.9,
                10.0,
                20_000,
                50,
            ),
        };
        let (lr, batch_size) = match algo {
            Algo::Iql => (3e-4, 256),
            Algo::Reg | Algo::Bc => (2e-4, 512),
        };
        TrainConfig {
            algo,
            env: env.to_string(),
            dataset: dataset.to_string(),
            alpha,
            lambda,
            pg_baseline: PgBaseline::Value,
            expectile,
            beta,
            max_weight: 100.0,
            gamma: 0.99,
            tau: 0.005,
            lr_policy: lr,
            lr_value: lr,
            lr_critic: lr,
            cosine_decay: true,
            adam_beta1: 0.9,
            adam_beta2: 0.999,
            adam_eps: 1e-8,
            hidden,
            activation,
            log_std_min: -5.0,
            log_std_max: 2.0,
            steps: 1_000_000,
            batch_size,
            seed: 0,
            eval_every,
            eval_episodes,
            eval_seed: 0,
            eval_seeds: EvalSeeds::PerStep,
            log_every: 1000,
            checkpoint_every: 100_000,
            score_reference: None,
            reward_scale: RewardScale::default(),
        }
    }

    /// Like [`TrainConfig::defaults`], then applies explicit `alpha`/`lambda`; for REG a
    /// dataset without a preset needs both, else [`AlgoError::NoPreset`].
    pub fn resolve(
        algo: Algo,
        env: &str,
        dataset: &str,
        alpha: Option<f64>,
        lambda: Option<f64>,
    ) -> Result<TrainConfig, AlgoError> {
        let mut config = TrainConfig::defaults(algo, env, dataset);
        if algo == Algo::Reg && preset(dataset).is_none() && (alpha.is_none() || lambda.is_none()) {
            return Err(AlgoError::NoPreset {
                dataset: dataset.to_string(),
            });
        }
        if let Some(a) = alpha {
            config.alpha = a;
        }
        if let Some(l) = lambda {
            config.lambda = l;
        }
        Ok(config)
    }

    /// Checks ranges that would otherwise give a silent wrong run.
    pub fn validate(&self) -> Result<(), AlgoError> {
        let bad = |what: &str| Err(AlgoError::Config(what.to_string()));
        if self.steps == 0 {
            return bad("steps must be at least 1");
        }
        if self.batch_size == 0 {
            return bad("batch size must be at least 1");
        }
        check_size("--batch-size", self.batch_size, MAX_BATCH)?;
        check_size("--eval-episodes", self.eval_episodes, MAX_EVAL_EPISODES)?;
        check_hidden(&self.hidden)?;
        if !(self.alpha.is_finite() && self.alpha >= 0.0) {
            return bad("alpha must be a finite number >= 0");
        }
        if !(self.lambda.is_finite() && self.lambda >= 0.0) {
            return bad("lambda must be a finite number >= 0");
        }
        if !(0.0..1.0).contains(&self.expectile) || self.expectile <= 0.0 {
            return bad("expectile must lie in (0, 1)");
        }
        if !(0.0..=1.0).contains(&self.gamma) || !(0.0..=1.0).contains(&self.tau) {
            return bad("gamma and tau must lie in [0, 1]");
        }
        check_learning_rates(&[
            ("lr_policy", self.lr_policy),
            ("lr_value", self.lr_value),
            ("lr_critic", self.lr_critic),
        ])?;
        if !((0.0..1.0).contains(&self.adam_beta1) && (0.0..1.0).contains(&self.adam_beta2)) {
            return bad("adam_beta1 and adam_beta2 must lie in [0, 1)");
        }
        if !(self.adam_eps.is_finite() && self.adam_eps > 0.0) {
            return bad("adam_eps must be finite and > 0");
        }
        if !(self.beta.is_finite() && self.beta >= 0.0) {
            return bad("beta must be a finite number >= 0");
        }
        if !(self.max_weight.is_finite() && self.max_weight > 0.0) {
            return bad("max_weight must be finite and > 0");
        }
        if !(self.log_std_min.is_finite() && self.log_std_max.is_finite()) {
            return bad("log_std_min and log_std_max must be finite");
        }
        if self.log_std_min > self.log_std_max {
            return bad("log_std_min must not exceed log_std_max");
        }
        if self.log_every == 0 {
            return bad("log interval must be at least 1");
        }
        self.reward_scale.check().map_err(AlgoError::Config)?;
        Ok(())
    }

    /// The evaluation interval for a run of `steps` updates when none is given: locomotion
    /// every 10k steps, or every 5k in runs shorter than 1M (the paper evaluates every 5k);
    /// AntMaze every 20k.
    pub fn default_eval_every(&self) -> usize {
        match Domain::of_env(&self.env) {
            Domain::Locomotion if self.steps < 1_000_000 => 5_000,
            Domain::Locomotion => 10_000,
            Domain::AntMaze => 20_000,
        }
    }

    /// The reset seed of the first episode of the evaluation at `step` (episode `i` adds
    /// `i`; see [`EvalSeeds`]).
    pub fn eval_seed_at(&self, step: usize) -> u64 {
        match self.eval_seeds {
            EvalSeeds::Fixed => self.eval_seed,
            EvalSeeds::PerStep => self
                .eval_seed
                .wrapping_add((step as u64).wrapping_mul(self.eval_episodes as u64)),
        }
    }

    /// The policy learning rate for the update made at `step` (0-based): cosine decay from
    /// `lr_policy` to 0 over `steps`, as optax's `cosine_decay_schedule` in IQL.
    pub fn policy_lr_at(&self, step: usize) -> f64 {
        if !self.cosine_decay {
            return self.lr_policy;
        }
        let progress = (step as f64 / self.steps as f64).min(1.0);
        self.lr_policy * 0.5 * (1.0 + (std::f64::consts::PI * progress).cos())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn iql_takes_its_own_settings_and_reg_the_papers() {
        let iql = TrainConfig::defaults(Algo::Iql, "hopper", "hopper-medium-v2");
        assert_eq!(
            (iql.lr_policy, iql.lr_value, iql.lr_critic),
            (3e-4, 3e-4, 3e-4)
        );
        assert_eq!((iql.batch_size, iql.expectile, iql.beta), (256, 0.7, 3.0));
        let maze = TrainConfig::defaults(Algo::Iql, "antmaze-umaze", "antmaze-umaze-v2");
        assert_eq!((maze.expectile, maze.beta), (0.9, 10.0));
        assert_eq!(
            (maze.hidden.clone(), maze.activation),
            (vec![256, 256], Activation::Relu)
        );
        let reg = TrainConfig::defaults(Algo::Reg, "antmaze-umaze", "antmaze-umaze-v2");
        assert_eq!((reg.lr_policy, reg.batch_size), (2e-4, 512));
        assert_eq!(
            (reg.hidden, reg.activation),
            (vec![256, 256, 128, 64], Activation::Swish)
        );
    }

    #[test]
    fn evaluation_interval_and_seeds() {
        let mut c = TrainConfig::defaults(Algo::Reg, "hopper", "hopper-medium-v2");
        assert_eq!(c.default_eval_every(), 10_000);
        c.steps = 200_000;
        assert_eq!(c.default_eval_every(), 5_000);
        // Distinct evaluation steps get disjoint seed ranges.
        let range = |step| c.eval_seed_at(step)..c.eval_seed_at(step) + c.eval_episodes as u64;
        let (a, b) = (range(5_000), range(10_000));
        assert!(a.end <= b.start, "{a:?} {b:?}");
        // A config.json from before the schedule existed keeps its fixed seeds.
        let mut v = serde_json::to_value(&c).unwrap();
        v.as_object_mut().unwrap().remove("eval_seeds");
        let old: TrainConfig = serde_json::from_value(v).unwrap();
        assert_eq!(old.eval_seeds, EvalSeeds::Fixed);
        assert_eq!(old.eval_seed_at(10_000), old.eval_seed);
    }
}
