//! Environments: D4RL's Gym-MuJoCo locomotion tasks and AntMaze, simulated natively.
//!
//! As in dm_control, the physics ([`Physics`]: model, data, frame skip) is kept apart from
//! the task ([`Task`]: reset distribution, reward, termination, observation). [`TaskEnv`]
//! joins the two behind the [`Env`] interface with D4RL's `NormalizedBoxEnv` action mapping
//! and gym's `TimeLimit`.

pub mod antgoal;
pub mod antmaze;
pub mod locomotion;
pub mod maze_nav;
pub mod pointmass;
pub mod registry;
pub mod score;

pub use registry::{make, EnvKind};

use crate::mujoco::{Data, Model, MujocoError};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::sync::Arc;

/// An environment error.
#[derive(Debug, thiserror::Error)]
pub enum EnvError {
    /// MuJoCo failed (model load or a simulation warning during the step).
    #[error(transparent)]
    Mujoco(#[from] MujocoError),
    /// The action has the wrong number of entries.
    #[error("action has {got} entries, env {env} expects {expected}")]
    ActionLength {
        /// Environment name.
        env: String,
        /// Entries given.
        got: usize,
        /// Entries expected.
        expected: usize,
    },
    /// The action holds NaN or infinity.
    #[error("action entry {index} is {value}, env {env} needs finite actions")]
    NonFiniteAction {
        /// Environment name.
        env: String,
        /// Offending entry.
        index: usize,
        /// Its value.
        value: f64,
    },
    /// An environment name that does not resolve.
    #[error("unknown environment {name:?}{}", suggestions(.close))]
    Unknown {
        /// The name given.
        name: String,
        /// Known names close to it.
        close: Vec<String>,
    },
    /// `step` was called before the first `reset`.
    #[error("env {0}: step called before reset")]
    NotReset(String),
    /// Any other invalid argument.
    #[error("{0}")]
    Invalid(String),
}

fn suggestions(close: &[String]) -> String {
    if close.is_empty() {
        String::new()
    } else {
        format!("; did you mean {}?", close.join(", "))
    }
}

/// The outcome of one environment step.
#[derive(Debug, Clone, PartialEq)]
pub struct Step {
    /// Observation after the step.
    pub obs: Vec<f64>,
    /// Reward for the step.
    pub reward: f64,
    /// A true MDP termination (the robot fell, the goal was reached).
    pub terminated: bool,
    /// The time limit was hit (may coincide with `terminated`).
    pub truncated: bool,
}

/// Static facts about an environment.
#[derive(Debug, Clone, PartialEq)]
pub struct EnvSpec {
    /// Canonical name (`hopper`, `antmaze-umaze`, ...).
    pub name: String,
    /// Observation width.
    pub obs_dim: usize,
    /// Action width (actions live in [-1, 1]).
    pub act_dim: usize,
    /// Steps per physics step call (`frame_skip`).
    pub frame_skip: usize,
    /// Episode cap (gym `TimeLimit`).
    pub max_steps: usize,
}

/// The interface every environment offers.
pub trait Env: Send {
    /// Static facts (dims, frame skip, step cap).
    fn spec(&self) -> &EnvSpec;
    /// Starts an episode. `Some(seed)` reseeds the env's RNG first; `None` continues it, as
    /// successive gym resets do after one `seed()`.
    fn reset(&mut self, seed: Option<u64>) -> Result<Vec<f64>, EnvError>;
    /// Applies an action in [-1, 1] (clipped to the control range like `NormalizedBoxEnv`).
    fn step(&mut self, action: &[f64]) -> Result<Step, EnvError>;
    /// Sets qpos/qvel (then `mj_forward`) and returns the observation there.
    fn set_state(&mut self, qpos: &[f64], qvel: &[f64]) -> Result<Vec<f64>, EnvError>;
    /// Current generalized positions.
    fn qpos(&self) -> &[f64];
    /// Current generalized velocities.
    fn qvel(&self) -> &[f64];
    /// Seconds of simulated time per env step.
    fn dt(&self) -> f64;
    /// Steps taken in the current episode.
    fn elapsed_steps(&self) -> usize;
    /// The physics, for read-only inspection (body positions, contacts).
    fn physics(&self) -> &Physics;
    /// The current goal, for goal-reaching tasks.
    fn goal(&self) -> Option<[f64; 2]> {
        None
    }
    /// Fixes the goal for every later episode (AntMaze `--goal x,y`); other envs refuse it.
    fn set_fixed_goal(&mut self, _goal: [f64; 2]) -> Result<(), EnvError> {
        Err(EnvError::Invalid(format!(
            "env {} has no goal to set",
            self.spec().name
        )))
    }

    /// Observation width.
    fn obs_dim(&self) -> usize {
        self.spec().obs_dim
    }
    /// Action width.
    fn act_dim(&self) -> usize {
        self.spec().act_dim
    }
    /// Episode cap.
    fn max_steps(&self) -> usize {
        self.spec().max_steps
    }
}

/// The simulated robot: a compiled model, its state, and how many physics steps make one
/// env step.
pub struct Physics {
    /// The simulation state (its model is `data.model()`).
    pub data: Data,
    /// Physics steps per env step.
    pub frame_skip: usize,
    /// Call `mj_rnePostConstraint` after each env step, filling `cfrc_ext` (Gymnasium's
    /// `MujocoEnv` does; gym's mujoco-py envs, and so D4RL's, do not).
    pub post_constraint: bool,
}

impl Physics {
    /// A fresh state for `model`, stepped as D4RL's envs step.
    pub fn new(model: Arc<Model>, frame_skip: usize) -> Result<Physics, EnvError> {
        Ok(Physics {
            data: Data::new(model)?,
            frame_skip,
            post_constraint: false,
        })
    }

    /// The compiled model.
    pub fn model(&self) -> &Model {
        self.data.model()
    }

    /// Seconds per env step: `timestep · frame_skip`.
    pub fn dt(&self) -> f64 {
        self.model().timestep() * self.frame_skip as f64
    }

    /// gym's `set_state`: write qpos and qvel, then `mj_forward`.
    pub fn set_state(&mut self, qpos: &[f64], qvel: &[f64]) -> Result<(), EnvError> {
        self.data.set_qpos_qvel(qpos, qvel)?;
        self.data.forward()?;
        Ok(())
    }

    /// gym's `do_simulation`: write ctrl, then `frame_skip` × `mj_step`. Nothing else: no
    /// extra `mj_forward`, and `mj_rnePostConstraint` only with [`post_constraint`]
    /// (Gymnasium's semantics; D4RL's have none).
    ///
    /// [`post_constraint`]: Physics::post_constraint
    pub fn simulate(&mut self, ctrl: &[f64]) -> Result<(), EnvError> {
        self.data.set_ctrl(ctrl)?;
        for _ in 0..self.frame_skip {
            self.data.step()?;
        }
        if self.post_constraint {
            self.data.rne_post_constraint()?;
        }
        Ok(())
    }
}

/// The task half of an environment: everything that is not physics.
pub trait Task: Send {
    /// Static facts about the resulting env.
    fn spec(&self) -> &EnvSpec;
    /// Draws the initial (qpos, qvel) for a new episode; called after `mj_resetData`.
    fn initial_state(&mut self, physics: &Physics, rng: &mut ChaCha8Rng) -> (Vec<f64>, Vec<f64>);
    /// Measures what the reward compares before and after the step (e.g. torso x). Tasks
    /// whose reward depends on the post-step state alone keep the default.
    fn before_step(&self, _physics: &Physics) -> f64 {
        0.0
    }
    /// Reward and termination for the step just simulated. `ctrl` is the applied control
    /// (after `NormalizedBoxEnv` scaling and clipping), `before` what `before_step` measured.
    fn reward_and_termination(&self, physics: &Physics, ctrl: &[f64], before: f64) -> (f64, bool);
    /// Changes the task after a step's reward is computed and before the observation is
    /// taken (a goal-reaching task draws its next goal here). Most tasks keep the default.
    fn after_step(&mut self, _physics: &Physics, _rng: &mut ChaCha8Rng) {}
    /// Writes the observation of the current state into `obs`.
    fn observe(&self, physics: &Physics, obs: &mut Vec<f64>);
    /// The goal, for goal-reaching tasks.
    fn goal(&self) -> Option<[f64; 2]> {
        None
    }
    /// Fixes the goal (goal-reaching tasks only).
    fn set_fixed_goal(&mut self, _goal: [f64; 2]) -> bool {
        false
    }
}

/// A [`Task`] on its [`Physics`], with D4RL's action mapping and time limit.
pub struct TaskEnv<T: Task> {
    physics: Physics,
    task: T,
    rng: ChaCha8Rng,
    ctrl_range: Vec<[f64; 2]>,
    ctrl: Vec<f64>,
    elapsed: usize,
    started: bool,
}

impl<T: Task> TaskEnv<T> {
    /// Joins a task to its physics. The RNG starts from seed 0 until `reset(Some(seed))`.
    pub fn new(physics: Physics, task: T) -> TaskEnv<T> {
        let ctrl_range = physics.model().actuator_ctrlrange();
        let nu = ctrl_range.len();
        TaskEnv {
            physics,
            task,
            rng: ChaCha8Rng::seed_from_u64(0),
            ctrl_range,
            ctrl: vec![0.0; nu],
            elapsed: 0,
            started: false,
        }
    }

    /// The task.
    pub fn task(&self) -> &T {
        &self.task
    }

    fn observation(&self) -> Vec<f64> {
        let mut obs = Vec::with_capacity(self.task.spec().obs_dim);
        self.task.observe(&self.physics, &mut obs);
        obs
    }
}

/// The z component of the up axis of a body oriented by the unit quaternion `(w, x, y, z)`;
/// below zero the body is upside down. An ant's torso: `qpos[3..7]`, its free joint's
/// orientation ([`EnvKind::is_ant`]).
pub fn up_axis_z([_, x, y, _]: [f64; 4]) -> f64 {
    1.0 - 2.0 * (x * x + y * y)
}

/// `NormalizedBoxEnv`: maps an action in [-1, 1] onto `[lb, ub]` and clips it there, as
/// `lb + (a + 1) · 0.5 · (ub − lb)` evaluated literally.
pub fn scale_action(action: &[f64], ctrl_range: &[[f64; 2]], ctrl: &mut [f64]) {
    for ((c, &a), &[lb, ub]) in ctrl.iter_mut().zip(action).zip(ctrl_range) {
        *c = (lb + (a + 1.0) * 0.5 * (ub - lb)).clamp(lb, ub);
    }
}

impl<T: Task> Env for TaskEnv<T> {
    fn spec(&self) -> &EnvSpec {
        self.task.spec()
    }

    fn reset(&mut self, seed: Option<u64>) -> Result<Vec<f64>, EnvError> {
        if let Some(seed) = seed {
            self.rng = ChaCha8Rng::seed_from_u64(seed);
        }
        self.physics.data.reset();
        let (qpos, qvel) = self.task.initial_state(&self.physics, &mut self.rng);
        self.physics.set_state(&qpos, &qvel)?;
        self.elapsed = 0;
        self.started = true;
        Ok(self.observation())
    }

    fn step(&mut self, action: &[f64]) -> Result<Step, EnvError> {
        let spec = self.task.spec();
        if !self.started {
            return Err(EnvError::NotReset(spec.name.clone()));
        }
        if action.len() != spec.act_dim {
            return Err(EnvError::ActionLength {
                env: spec.name.clone(),
                got: action.len(),
                expected: spec.act_dim,
            });
        }
        if let Some((index, &value)) = action.iter().enumerate().find(|(_, a)| !a.is_finite()) {
            return Err(EnvError::NonFiniteAction {
                env: spec.name.clone(),
                index,
                value,
            });
        }
        scale_action(action, &self.ctrl_range, &mut self.ctrl);
        let before = self.task.before_step(&self.physics);
        self.physics.simulate(&self.ctrl)?;
        let (reward, terminated) =
            self.task
                .reward_and_termination(&self.physics, &self.ctrl, before);
        self.task.after_step(&self.physics, &mut self.rng);
        self.elapsed += 1;
        Ok(Step {
            obs: self.observation(),
            reward,
            terminated,
            truncated: self.elapsed >= self.task.spec().max_steps,
        })
    }

    fn set_state(&mut self, qpos: &[f64], qvel: &[f64]) -> Result<Vec<f64>, EnvError> {
        self.physics.set_state(qpos, qvel)?;
        self.started = true;
        Ok(self.observation())
    }

    fn qpos(&self) -> &[f64] {
        self.physics.data.qpos()
    }

    fn qvel(&self) -> &[f64] {
        self.physics.data.qvel()
    }

    fn dt(&self) -> f64 {
        self.physics.dt()
    }

    fn elapsed_steps(&self) -> usize {
        self.elapsed
    }

    fn physics(&self) -> &Physics {
        &self.physics
    }

    fn goal(&self) -> Option<[f64; 2]> {
        self.task.goal()
    }

    fn set_fixed_goal(&mut self, goal: [f64; 2]) -> Result<(), EnvError> {
        if goal.iter().any(|g| !g.is_finite()) {
            return Err(EnvError::Invalid(format!(
                "goal {goal:?} for env {} must be finite",
                self.task.spec().name
            )));
        }
        if self.task.set_fixed_goal(goal) {
            Ok(())
        } else {
            Err(EnvError::Invalid(format!(
                "env {} has no goal to set",
                self.task.spec().name
            )))
        }
    }
}
