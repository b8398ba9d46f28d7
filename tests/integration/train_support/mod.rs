//! Shared by the training tests: a small generated dataset on the `pointmass` task.
//!
//! The behaviour mixes three policies, one per episode: 30% noisy goal-seeking (toward the
//! rewarded goal), 60% noisy decoy-seeking (toward (-0.8, -0.8), far from the goal), 10%
//! uniform random. Behaviour cloning imitates the average, which the decoy dominates; an
//! offline RL method must pick the goal-seeking actions out by their value.

#![allow(dead_code)]

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use reg::data::{Preprocessing, Transitions};
use reg::envs::{pointmass, Env};
use std::ops::Range;

/// Where the decoy behaviour drives.
pub const DECOY: [f64; 2] = [-0.8, -0.8];

/// A proportional controller toward `target` plus Gaussian noise, clipped to [-1, 1].
fn seek(obs: &[f64], target: [f64; 2], noise: &Normal<f64>, rng: &mut ChaCha8Rng) -> Vec<f64> {
    (0..2)
        .map(|i| {
            (3.0 * (target[i] - obs[i]) - 0.5 * obs[2 + i] + noise.sample(rng)).clamp(-1.0, 1.0)
        })
        .collect()
}

/// `episodes` episodes of 100 steps, preprocessed as IQL does for locomotion (reward scaled
/// by 1000 / (max − min episode return), actions clipped to ±(1 − 1e-5)).
pub fn pointmass_transitions(episodes: usize, seed: u64) -> Transitions {
    let mut env = pointmass::make().unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let noise = Normal::new(0.0, 0.3).unwrap();
    let mut t = Transitions {
        obs_dim: 4,
        act_dim: 2,
        ..Transitions::default()
    };
    let mut ranges: Vec<Range<usize>> = Vec::new();
    for ep in 0..episodes {
        let behaviour: f64 = rng.random();
        let mut obs = env.reset(Some(seed * 100_000 + ep as u64)).unwrap();
        let start = t.len();
        loop {
            let action = if behaviour < 0.3 {
                seek(&obs, pointmass::GOAL, &noise, &mut rng)
            } else if behaviour < 0.9 {
                seek(&obs, DECOY, &noise, &mut rng)
            } else {
                (0..2).map(|_| rng.random_range(-1.0..1.0)).collect()
            };
            let step = env.step(&action).unwrap();
            t.observations.extend(obs.iter().map(|&x| x as f32));
            t.actions.extend(action.iter().map(|&x| x as f32));
            t.rewards.push(step.reward as f32);
            t.next_observations
                .extend(step.obs.iter().map(|&x| x as f32));
            t.dones.push(if step.terminated { 1.0 } else { 0.0 });
            obs = step.obs;
            if step.terminated || step.truncated {
                break;
            }
        }
        ranges.push(start..t.len());
    }
    Preprocessing::Locomotion.apply(&mut t, &ranges).unwrap();
    t
}

/// The mean return of uniformly random actions on `pointmass` over `episodes` episodes
/// (episode i seeded with i, like the evaluation).
pub fn random_policy_return(episodes: usize) -> f64 {
    let mut env = pointmass::make().unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(12345);
    let mut total = 0.0;
    for ep in 0..episodes {
        env.reset(Some(ep as u64)).unwrap();
        loop {
            let a: Vec<f64> = (0..2).map(|_| rng.random_range(-1.0..1.0)).collect();
            let s = env.step(&a).unwrap();
            total += s.reward;
            if s.terminated || s.truncated {
                break;
            }
        }
    }
    total / episodes as f64
}

/// `n` transitions of uniform random values (observations in ±2, actions and rewards in ±1)
/// with a termination every `done_every` rows: for tests where the values do not matter.
pub fn random_transitions(
    n: usize,
    obs_dim: usize,
    act_dim: usize,
    seed: u64,
    done_every: usize,
) -> Transitions {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut v =
        |k: usize, s: f32| -> Vec<f32> { (0..k).map(|_| rng.random_range(-s..s)).collect() };
    Transitions {
        obs_dim,
        act_dim,
        observations: v(n * obs_dim, 2.0),
        actions: v(n * act_dim, 1.0),
        rewards: v(n, 1.0),
        next_observations: v(n * obs_dim, 2.0),
        dones: (0..n)
            .map(|i| if i % done_every == 0 { 1.0 } else { 0.0 })
            .collect(),
    }
}

/// A learner's parameters (`named_vars`) and then its optimisers' moments
/// (`state_tensors`), by name, as raw f32 bits, for bit-for-bit comparisons of learners.
pub fn learner_state_bits(
    vars: Vec<(String, candle_core::Var)>,
    moments: impl IntoIterator<Item = (String, candle_core::Tensor)>,
) -> Vec<(String, Vec<u32>)> {
    let tensors = vars.into_iter().map(|(n, v)| (n, v.as_tensor().clone()));
    tensors
        .chain(moments)
        .map(|(n, t)| {
            let v = t.flatten_all().unwrap().to_vec1::<f32>().unwrap();
            (n, v.iter().map(|x| x.to_bits()).collect())
        })
        .collect()
}

/// Every parameter and Adam moment of an offline learner, by name, as raw bits.
pub fn learner_bits(l: &reg::algo::Learner) -> Vec<(String, Vec<u32>)> {
    let moments = [
        l.opt.actor.state_tensors("actor"),
        l.opt.value.state_tensors("value"),
        l.opt.critic.state_tensors("critic"),
    ];
    learner_state_bits(l.nets.named_vars(), moments.into_iter().flatten())
}

/// libhdf5 opens files inheritable and locks them; reg marks each descriptor close-on-exec
/// right after the open (tests/integration/data_files.rs checks it), and the tests' own HDF5
/// edits hold this guard from open to close. Every child of the test process is spawned under
/// it too ([`reg_output`], [`output`], [`spawn`]), so that no child inherits a descriptor, and
/// with it a lock another test will need (the tests run in parallel in one process).
static HDF5_FDS: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Held while this process opens an HDF5 file.
pub fn hdf5_guard() -> std::sync::MutexGuard<'static, ()> {
    HDF5_FDS.lock().unwrap_or_else(|e| e.into_inner())
}

/// Runs the `reg` binary with `args` (two rayon threads), spawned under [`hdf5_guard`].
pub fn reg_output(args: &[&str]) -> std::process::Output {
    use std::process::{Command, Stdio};
    let child = {
        let _g = hdf5_guard();
        Command::new(env!("CARGO_BIN_EXE_reg"))
            .args(args)
            .env("RAYON_NUM_THREADS", "2")
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap()
    };
    child.wait_with_output().unwrap()
}

/// Runs `command` to its end with stdout and stderr captured, spawned under [`hdf5_guard`]:
/// every child of this test process starts through here or [`spawn`], so that none inherits
/// a descriptor of an HDF5 file another test holds open at that moment.
pub fn output(command: &mut std::process::Command) -> std::process::Output {
    use std::process::Stdio;
    let child = {
        let _g = hdf5_guard();
        command
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap()
    };
    child.wait_with_output().unwrap()
}

/// Starts `command` under [`hdf5_guard`] (its streams as the caller set them).
pub fn spawn(command: &mut std::process::Command) -> std::process::Child {
    let _g = hdf5_guard();
    command.spawn().unwrap()
}
