//! Simulation speed: env steps per second beside the bare `mj_step` rate ([`env_benchmarks`]).

use super::{BenchError, Measurement};
use crate::envs::{self, Env};
use crate::mujoco::Data;
use crate::policy::{Policy, RandomPolicy};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::sync::Arc;
use std::time::Instant;

/// Settings of [`env_benchmarks`].
#[derive(Debug, Clone, PartialEq)]
pub struct EnvBenchConfig {
    /// Environment names (anything `envs::make` accepts).
    pub envs: Vec<String>,
    /// Env steps timed per environment (the bare loop replays them: `steps × frame_skip`
    /// mj_steps).
    pub steps: usize,
    /// Seed of resets and random actions.
    pub seed: u64,
    /// Timed repetitions per measurement; the best (highest) rate is reported.
    pub repeats: usize,
}

impl Default for EnvBenchConfig {
    fn default() -> Self {
        EnvBenchConfig {
            envs: ["hopper", "walker2d", "halfcheetah", "ant"]
                .map(String::from)
                .to_vec(),
            steps: 10_000,
            seed: 0,
            repeats: 3,
        }
    }
}

/// For each env: `env_step` (env steps/s, random policy), `mj_step` (bare physics steps/s
/// on the same model replaying the same trajectory), `mj_step_per_frame_skip` (`mj_step`
/// rate / frame_skip, the env-step rate the physics alone would allow). Each is the best
/// of `repeats` timed runs.
pub fn env_benchmarks(config: &EnvBenchConfig) -> Result<Vec<Measurement>, BenchError> {
    if config.steps == 0 {
        return Err(BenchError::Config("--steps must be at least 1".into()));
    }
    let mut out = Vec::new();
    for name in &config.envs {
        let mut env = envs::make(name)?;
        let spec = env.spec().clone();
        let model = Arc::clone(env.physics().data.model());
        let (mut env_rate, mut mj_rate, mut mj_steps) = (0.0_f64, 0.0_f64, 0);
        // Each repetition replays the same seeded episodes; the best rate is the one least
        // disturbed by other work on the machine.
        for _ in 0..config.repeats.max(1) {
            let (rate, recording) = env_step_rate(env.as_mut(), config.steps, config.seed)?;
            env_rate = env_rate.max(rate);
            mj_rate = mj_rate.max(mj_step_rate(Data::new(Arc::clone(&model))?, &recording)?);
            mj_steps = recording.mj_steps();
        }
        let config_with = |key: &'static str, value: usize| {
            [
                ("env", spec.name.clone()),
                ("frame_skip", spec.frame_skip.to_string()),
                (key, value.to_string()),
                ("repeats", config.repeats.max(1).to_string()),
            ]
        };
        out.push(Measurement::new(
            "env_step",
            &config_with("steps", config.steps),
            env_rate,
            "steps/s",
        ));
        out.push(Measurement::new(
            "mj_step",
            &config_with("mj_steps", mj_steps),
            mj_rate,
            "steps/s",
        ));
        out.push(Measurement::new(
            "mj_step_per_frame_skip",
            &config_with("mj_steps", mj_steps),
            mj_rate / spec.frame_skip as f64,
            "env steps/s",
        ));
    }
    Ok(out)
}

/// What an env run did, so the bare-physics loop can replay the same states: the episode
/// starts (step index, qpos, qvel) and the control applied at every env step.
#[derive(Debug, Clone, PartialEq)]
pub struct Recording {
    /// Physics steps per env step.
    pub frame_skip: usize,
    /// `(env step index, qpos, qvel)` where an episode (re)started.
    pub starts: Vec<(usize, Vec<f64>, Vec<f64>)>,
    /// The control (`NormalizedBoxEnv`-scaled action) of each env step.
    pub ctrl: Vec<Vec<f64>>,
}

impl Recording {
    /// Physics steps the recording holds.
    pub fn mj_steps(&self) -> usize {
        self.ctrl.len() * self.frame_skip
    }
}

/// Env steps per second under uniform random actions, resetting at every episode end (the
/// reset is timed too), after a short untimed warm-up. Also returns what the timed steps did.
pub fn env_step_rate(
    env: &mut dyn Env,
    steps: usize,
    seed: u64,
) -> Result<(f64, Recording), BenchError> {
    let policy = RandomPolicy::new(env.obs_dim(), env.act_dim());
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut obs = env.reset(Some(seed))?;
    let warmup = (steps / 20).max(1);
    let mut actions = Vec::with_capacity(steps);
    let mut resets = Vec::new();
    let mut start = Instant::now();
    for i in 0..warmup + steps {
        if i == warmup {
            resets.push((0, env.qpos().to_vec(), env.qvel().to_vec()));
            start = Instant::now();
        }
        let action = policy.sample(&obs, &mut rng).action;
        let step = env.step(&action)?;
        if i >= warmup {
            actions.push(action);
        }
        obs = if step.terminated || step.truncated {
            let obs = env.reset(None)?;
            if i >= warmup && i + 1 < warmup + steps {
                resets.push((i + 1 - warmup, env.qpos().to_vec(), env.qvel().to_vec()));
            }
            obs
        } else {
            step.obs
        };
    }
    let rate = steps as f64 / start.elapsed().as_secs_f64();
    let ranges = env.physics().model().actuator_ctrlrange();
    let ctrl = actions
        .iter()
        .map(|a| {
            let mut c = vec![0.0; ranges.len()];
            envs::scale_action(a, &ranges, &mut c);
            c
        })
        .collect();
    let recording = Recording {
        frame_skip: env.spec().frame_skip,
        starts: resets,
        ctrl,
    };
    Ok((rate, recording))
}

/// Bare `mj_step` calls per second on `data`'s model, replaying a [`Recording`]: at each
/// episode start `mj_resetData`, qpos/qvel written, `mj_forward` (timed, as the env's reset
/// is); then per env step the control is written and `frame_skip` × `mj_step` run. No
/// reward, observation or termination logic and no allocation.
pub fn mj_step_rate(mut data: Data, recording: &Recording) -> Result<f64, BenchError> {
    let mut starts = recording.starts.iter().peekable();
    let start = Instant::now();
    for (i, ctrl) in recording.ctrl.iter().enumerate() {
        if let Some((_, qpos, qvel)) = starts.next_if(|(at, _, _)| *at == i) {
            data.reset();
            data.set_qpos_qvel(qpos, qvel)?;
            data.forward()?;
        }
        data.set_ctrl(ctrl)?;
        for _ in 0..recording.frame_skip {
            data.step()?;
        }
    }
    Ok(recording.mj_steps() as f64 / start.elapsed().as_secs_f64())
}
