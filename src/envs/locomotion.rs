//! Hopper, Walker2d, HalfCheetah and Ant with D4RL's `-v2` semantics (gym's v2 classes under
//! `NormalizedBoxEnv`, mujoco-py, MuJoCo ≥ 2.0). Spec: `environments.md` sections 0-2.

use super::{EnvError, EnvSpec, Physics, Task, TaskEnv};
use crate::mujoco::Model;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use std::sync::Arc;

/// The four Gym-MuJoCo robots D4RL's locomotion datasets use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Robot {
    /// One-legged hopper: obs 11, action 3.
    Hopper,
    /// Planar biped: obs 17, action 6.
    Walker2d,
    /// Planar cheetah: obs 17, action 6, never terminates.
    HalfCheetah,
    /// Quadruped: obs 111 (84 always-zero contact entries), action 8.
    Ant,
}

impl Robot {
    /// Canonical name (`hopper`, `walker2d`, `halfcheetah`, `ant`).
    pub fn name(self) -> &'static str {
        match self {
            Robot::Hopper => "hopper",
            Robot::Walker2d => "walker2d",
            Robot::HalfCheetah => "halfcheetah",
            Robot::Ant => "ant",
        }
    }

    /// The project's MJCF for this robot (`assets/NAME.xml`), compiled into the binary.
    pub fn xml(self) -> &'static str {
        match self {
            Robot::Hopper => include_str!("../../assets/hopper.xml"),
            Robot::Walker2d => include_str!("../../assets/walker2d.xml"),
            Robot::HalfCheetah => include_str!("../../assets/halfcheetah.xml"),
            Robot::Ant => include_str!("../../assets/ant.xml"),
        }
    }

    fn frame_skip(self) -> usize {
        match self {
            Robot::Hopper | Robot::Walker2d => 4,
            Robot::HalfCheetah | Robot::Ant => 5,
        }
    }

    fn dims(self) -> (usize, usize) {
        match self {
            Robot::Hopper => (11, 3),
            Robot::Walker2d => (17, 6),
            Robot::HalfCheetah => (17, 6),
            Robot::Ant => (111, 8),
        }
    }

    /// Compiles this robot's model.
    pub fn model(self) -> Result<Model, EnvError> {
        Ok(Model::from_xml_str(
            &format!("assets/{}.xml", self.name()),
            self.xml(),
        )?)
    }
}

/// The reward, termination, reset and observation rules of one robot.
pub struct Locomotion {
    robot: Robot,
    spec: EnvSpec,
    torso: usize,
}

/// Builds the environment for `robot`.
pub fn make(robot: Robot) -> Result<TaskEnv<Locomotion>, EnvError> {
    let model = Arc::new(robot.model()?);
    let (obs_dim, act_dim) = robot.dims();
    let torso = model
        .body_id("torso")
        .ok_or_else(|| EnvError::Invalid(format!("{} model has no torso body", robot.name())))?;
    let physics = Physics::new(model, robot.frame_skip())?;
    let task = Locomotion {
        robot,
        spec: EnvSpec {
            name: robot.name().to_string(),
            obs_dim,
            act_dim,
            frame_skip: robot.frame_skip(),
            max_steps: 1000,
        },
        torso,
    };
    Ok(TaskEnv::new(physics, task))
}

fn uniform(rng: &mut ChaCha8Rng, base: &[f64], scale: f64) -> Vec<f64> {
    base.iter()
        .map(|b| b + rng.random_range(-scale..scale))
        .collect()
}

fn normal(rng: &mut ChaCha8Rng, n: usize, scale: f64) -> Vec<f64> {
    (0..n)
        .map(|_| {
            let z: f64 = StandardNormal.sample(&mut *rng);
            scale * z
        })
        .collect()
}

fn squared_norm(v: &[f64]) -> f64 {
    v.iter().map(|x| x * x).sum()
}

impl Locomotion {
    /// Forward position the reward differentiates: `qpos[0]`, or for Ant the torso's `xpos`
    /// x, which after `mj_step` lags qpos by one substep (gym reads `get_body_com`).
    fn x_position(&self, physics: &Physics) -> f64 {
        match self.robot {
            Robot::Ant => physics.data.xpos()[3 * self.torso],
            _ => physics.data.qpos()[0],
        }
    }
}

impl Task for Locomotion {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn initial_state(&mut self, physics: &Physics, rng: &mut ChaCha8Rng) -> (Vec<f64>, Vec<f64>) {
        let model = physics.model();
        let qpos0 = model.qpos0();
        let nv = model.nv();
        match self.robot {
            Robot::Hopper | Robot::Walker2d => {
                let qpos = uniform(rng, qpos0, 5e-3);
                let qvel = uniform(rng, &vec![0.0; nv], 5e-3);
                (qpos, qvel)
            }
            Robot::HalfCheetah | Robot::Ant => {
                let qpos = uniform(rng, qpos0, 0.1);
                let qvel = normal(rng, nv, 0.1);
                (qpos, qvel)
            }
        }
    }

    fn before_step(&self, physics: &Physics) -> f64 {
        self.x_position(physics)
    }

    fn reward_and_termination(&self, physics: &Physics, ctrl: &[f64], before: f64) -> (f64, bool) {
        let velocity = (self.x_position(physics) - before) / physics.dt();
        let qpos = physics.data.qpos();
        let qvel = physics.data.qvel();
        let finite = qpos.iter().chain(qvel).all(|v| v.is_finite());
        match self.robot {
            Robot::Hopper => {
                let reward = velocity + 1.0 - 1e-3 * squared_norm(ctrl);
                let (height, angle) = (qpos[1], qpos[2]);
                let in_range = qpos[2..].iter().chain(qvel).all(|v| v.abs() < 100.0);
                let healthy = finite && in_range && height > 0.7 && angle.abs() < 0.2;
                (reward, !healthy)
            }
            Robot::Walker2d => {
                let reward = velocity + 1.0 - 1e-3 * squared_norm(ctrl);
                let (height, angle) = (qpos[1], qpos[2]);
                let healthy = height > 0.8 && height < 2.0 && angle > -1.0 && angle < 1.0;
                (reward, !healthy)
            }
            Robot::HalfCheetah => (velocity - 0.1 * squared_norm(ctrl), false),
            Robot::Ant => {
                let contact: f64 = physics
                    .data
                    .cfrc_ext()
                    .iter()
                    .map(|f| f.clamp(-1.0, 1.0).powi(2))
                    .sum();
                let reward = velocity - 0.5 * squared_norm(ctrl) - 0.5e-3 * contact + 1.0;
                let z = qpos[2];
                let healthy = finite && (0.2..=1.0).contains(&z);
                (reward, !healthy)
            }
        }
    }

    fn observe(&self, physics: &Physics, obs: &mut Vec<f64>) {
        let qpos = physics.data.qpos();
        let qvel = physics.data.qvel();
        match self.robot {
            Robot::Hopper | Robot::Walker2d => {
                obs.extend_from_slice(&qpos[1..]);
                obs.extend(qvel.iter().map(|v| v.clamp(-10.0, 10.0)));
            }
            Robot::HalfCheetah => {
                obs.extend_from_slice(&qpos[1..]);
                obs.extend_from_slice(qvel);
            }
            Robot::Ant => {
                obs.extend_from_slice(&qpos[2..]);
                obs.extend_from_slice(qvel);
                // Never filled without mj_rnePostConstraint, so zeros, as in D4RL's data.
                obs.extend(physics.data.cfrc_ext().iter().map(|f| f.clamp(-1.0, 1.0)));
            }
        }
    }
}
