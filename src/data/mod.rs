//! D4RL datasets: the HDF5 layout read and written, validation, `qlearning_dataset`
//! transitions, IQL's preprocessing, and native collection.

/// Transitions ready for training, as d4rl's `qlearning_dataset` makes them (row-major).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Transitions {
    /// Observation width.
    pub obs_dim: usize,
    /// Action width.
    pub act_dim: usize,
    /// `len × obs_dim`.
    pub observations: Vec<f32>,
    /// `len × act_dim`.
    pub actions: Vec<f32>,
    /// `len`.
    pub rewards: Vec<f32>,
    /// `len × obs_dim`: `observations[i + 1]` of the raw rows.
    pub next_observations: Vec<f32>,
    /// `len`: 1.0 where the transition ends in a true termination.
    pub dones: Vec<f32>,
}

impl Transitions {
    /// Number of transitions.
    pub fn len(&self) -> usize {
        self.rewards.len()
    }

    /// True when there are no transitions.
    pub fn is_empty(&self) -> bool {
        self.rewards.is_empty()
    }
}
