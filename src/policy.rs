//! The policy interface shared by data collection (`reg collect`) and evaluation (`reg-eval`).

use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// An action drawn from a policy, with its log-probability (D4RL's `infos/action_log_probs`).
#[derive(Debug, Clone, PartialEq)]
pub struct ActionSample {
    /// The action, in [-1, 1].
    pub action: Vec<f64>,
    /// log π(action | obs) under the policy's own distribution.
    pub log_prob: f64,
}

/// Something that maps observations to actions in [-1, 1].
pub trait Policy: Send + Sync {
    /// Observation width the policy reads.
    fn obs_dim(&self) -> usize;
    /// Action width.
    fn act_dim(&self) -> usize;
    /// The deterministic (evaluation) action for each of the `obs.len() / obs_dim` rows.
    fn act_deterministic(&self, obs: &[f64]) -> Vec<Vec<f64>>;
    /// A stochastic action for one observation, drawn with `rng`.
    fn sample(&self, obs: &[f64], rng: &mut ChaCha8Rng) -> ActionSample;
    /// A short description stored in dataset metadata (`metadata/policy`).
    fn describe(&self) -> String;
}

/// Uniform random actions in [-1, 1]^act_dim (D4RL's `random` datasets).
#[derive(Debug, Clone)]
pub struct RandomPolicy {
    act_dim: usize,
    obs_dim: usize,
}

impl RandomPolicy {
    /// A uniform policy for an env with these dims.
    pub fn new(obs_dim: usize, act_dim: usize) -> RandomPolicy {
        RandomPolicy { act_dim, obs_dim }
    }
}

impl Policy for RandomPolicy {
    fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    fn act_dim(&self) -> usize {
        self.act_dim
    }

    /// Random has no deterministic action; the box centre (zeros) is returned.
    fn act_deterministic(&self, obs: &[f64]) -> Vec<Vec<f64>> {
        vec![vec![0.0; self.act_dim]; obs.len() / self.obs_dim.max(1)]
    }

    fn sample(&self, _obs: &[f64], rng: &mut ChaCha8Rng) -> ActionSample {
        ActionSample {
            action: (0..self.act_dim)
                .map(|_| rng.random_range(-1.0..=1.0))
                .collect(),
            // Density of the uniform distribution on [-1, 1]^d.
            log_prob: -(self.act_dim as f64) * std::f64::consts::LN_2,
        }
    }

    fn describe(&self) -> String {
        "random".into()
    }
}
