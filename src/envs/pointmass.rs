//! `pointmass`: a point mass on a plane pushed by two bounded forces toward a fixed goal.
//! Not a D4RL task: a small, fast environment on which the trainer's learning tests run.
//!
//! - qpos = qvel = (x, y); ctrl ∈ [-1, 1]², damping 2, so top speed 0.5 per second.
//! - Reset: (x, y) uniform in [-1, 1]², at rest.
//! - Reward `−‖(x, y) − goal‖` per step, goal (0.8, 0.8); no termination; 100 steps of 0.1 s.
//! - Observation `(x, y, vx, vy)`.

use super::{EnvError, EnvSpec, Physics, Task, TaskEnv};
use crate::mujoco::Model;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use std::sync::Arc;

/// The goal the reward measures the distance to.
pub const GOAL: [f64; 2] = [0.8, 0.8];

/// The point-mass task.
pub struct PointMass {
    spec: EnvSpec,
}

/// The project's MJCF (`assets/pointmass.xml`).
pub const XML: &str = include_str!("../../assets/pointmass.xml");

/// Builds the environment.
pub fn make() -> Result<TaskEnv<PointMass>, EnvError> {
    let model = Arc::new(Model::from_xml_str("assets/pointmass.xml", XML)?);
    let physics = Physics::new(model, 5)?;
    let spec = EnvSpec {
        name: "pointmass".into(),
        obs_dim: 4,
        act_dim: 2,
        frame_skip: 5,
        max_steps: 100,
    };
    Ok(TaskEnv::new(physics, PointMass { spec }))
}

impl Task for PointMass {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn initial_state(&mut self, _physics: &Physics, rng: &mut ChaCha8Rng) -> (Vec<f64>, Vec<f64>) {
        let qpos = vec![rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)];
        (qpos, vec![0.0, 0.0])
    }

    fn reward_and_termination(
        &self,
        physics: &Physics,
        _ctrl: &[f64],
        _before: f64,
    ) -> (f64, bool) {
        let q = physics.data.qpos();
        let d = ((q[0] - GOAL[0]).powi(2) + (q[1] - GOAL[1]).powi(2)).sqrt();
        (-d, false)
    }

    fn observe(&self, physics: &Physics, obs: &mut Vec<f64>) {
        obs.extend_from_slice(physics.data.qpos());
        obs.extend_from_slice(physics.data.qvel());
    }

    fn goal(&self) -> Option<[f64; 2]> {
        Some(GOAL)
    }
}
