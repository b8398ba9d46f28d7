//! Policy evaluation in the native environments (paper appendix C): deterministic actions,
//! one env per episode, episodes in parallel on the available cores (rayon), episode `i`
//! seeded with `seed + i`; per-episode return and length, D4RL normalized score mean ± std.
//!
//! `reg-eval` and the trainer's periodic evaluation both call [`evaluate`].

use crate::envs::{self, Env, EnvError};
use crate::policy::Policy;
use rayon::prelude::*;
use serde::Serialize;

/// An evaluation error.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// The env could not be built or failed during a rollout.
    #[error("env {env}: {cause}")]
    Env {
        /// Env name.
        env: String,
        /// The failure (in the message, not as `source`, so that it prints once).
        cause: EnvError,
    },
    /// The policy's action width is not the env's.
    #[error("policy gives {policy} action entries, env {env} takes {env_dim}")]
    ActDim {
        /// Env name.
        env: String,
        /// The policy's width.
        policy: usize,
        /// The env's width.
        env_dim: usize,
    },
    /// The policy reads observations of another width than the env's.
    #[error("policy reads {policy}-dimensional observations, env {env} gives {env_dim}")]
    ObsDim {
        /// Env name.
        env: String,
        /// The policy's width.
        policy: usize,
        /// The env's width.
        env_dim: usize,
    },
    /// Zero episodes requested.
    #[error("at least one evaluation episode is needed")]
    NoEpisodes,
    /// More episodes than any evaluation needs (a typo such as `--episodes 1e18`).
    #[error("--episodes {0} is more than the largest accepted, {MAX_EPISODES}")]
    TooManyEpisodes(usize),
}

/// Largest accepted episode count of one evaluation.
pub const MAX_EPISODES: usize = 100_000;

/// How to evaluate.
#[derive(Debug, Clone, PartialEq)]
pub struct EvalOptions {
    /// Episodes to run.
    pub episodes: usize,
    /// Episode `i` resets the env with seed `seed + i`.
    pub seed: u64,
    /// A fixed goal for goal-reaching envs (AntMaze `--goal x,y`).
    pub goal: Option<[f64; 2]>,
    /// Returns that normalize scores to 0 and 100 instead of D4RL's for the env (a Minari
    /// dataset's `ref_min_score`, `ref_max_score`).
    pub reference: Option<[f64; 2]>,
}

/// One finished episode.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Episode {
    /// Its reset seed.
    pub seed: u64,
    /// Undiscounted return (`return` in JSON, as in the logs' `returns` and `return_mean`).
    #[serde(rename = "return")]
    pub ret: f64,
    /// Steps taken.
    pub length: usize,
    /// True if it ended by termination (not the time limit).
    pub terminated: bool,
    /// D4RL normalized score ×100 (None for envs without reference returns).
    pub score: Option<f64>,
    /// For an ant ([`envs::EnvKind::is_ant`]): whether its torso lay upside down at some
    /// step, where it can no longer walk (AntMaze has no termination for it).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub upside_down: Option<bool>,
    /// What the episode went through, for plots (`reg-eval --plot`).
    #[serde(skip)]
    pub trace: Trace,
}

/// An episode's path for plotting: `qpos[0..2]` after the reset and after every step (x and y
/// for AntMaze and Ant; x and height for the planar robots), the reward of every step, and
/// the goal of goal-reaching tasks.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Trace {
    /// `qpos[0..2]`, `length + 1` points.
    pub positions: Vec<[f64; 2]>,
    /// Reward per step, `length` values.
    pub rewards: Vec<f64>,
    /// The episode's goal (AntMaze).
    pub goal: Option<[f64; 2]>,
    /// For an ant: the z component of its torso's up axis ([`envs::up_axis_z`]) at every
    /// point; empty for the other robots.
    pub up_z: Vec<f64>,
}

impl Trace {
    fn record(&mut self, env: &dyn Env, ant: bool) {
        let q = env.qpos();
        self.positions
            .push([q[0], q.get(1).copied().unwrap_or(0.0)]);
        if ant {
            self.up_z.push(envs::up_axis_z([q[3], q[4], q[5], q[6]]));
        }
    }

    /// For an ant, whether it lay upside down at some point.
    pub fn upside_down(&self) -> Option<bool> {
        (!self.up_z.is_empty()).then(|| self.up_z.iter().any(|&z| z < 0.0))
    }
}

/// The outcome of an evaluation.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EvalReport {
    /// Env name.
    pub env: String,
    /// Every episode, in seed order.
    pub episodes: Vec<Episode>,
    /// Mean return.
    pub return_mean: f64,
    /// Standard deviation of the returns (population, as numpy's `std`).
    pub return_std: f64,
    /// Mean normalized score.
    pub score_mean: Option<f64>,
    /// Standard deviation of the normalized scores.
    pub score_std: Option<f64>,
    /// For an ant: the episodes in which it lay upside down at some step.
    pub upside_down: Option<usize>,
}

/// Mean and population standard deviation.
pub fn mean_std(values: &[f64]) -> (f64, f64) {
    let n = values.len().max(1) as f64;
    let mean = values.iter().sum::<f64>() / n;
    let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
    (mean, var.sqrt())
}

/// Evaluates `policy` on the env `env` (a registry name).
pub fn evaluate(
    env: &str,
    policy: &dyn Policy,
    opts: &EvalOptions,
) -> Result<EvalReport, EvalError> {
    let make = || envs::make(env);
    evaluate_with(env, &make, policy, opts)
}

/// Evaluates `policy` on envs built by `make_env` (named `env` in the report; the normalized
/// score is looked up under that name).
pub fn evaluate_with(
    env: &str,
    make_env: &(dyn Fn() -> Result<Box<dyn Env>, EnvError> + Sync),
    policy: &dyn Policy,
    opts: &EvalOptions,
) -> Result<EvalReport, EvalError> {
    if opts.episodes == 0 {
        return Err(EvalError::NoEpisodes);
    }
    if opts.episodes > MAX_EPISODES {
        return Err(EvalError::TooManyEpisodes(opts.episodes));
    }
    let env_err = |cause| EvalError::Env {
        env: env.to_string(),
        cause,
    };
    // Fail early, on this thread, for an unknown env or a width mismatch.
    let probe = make_env().map_err(env_err)?;
    if probe.obs_dim() != policy.obs_dim() {
        return Err(EvalError::ObsDim {
            env: env.to_string(),
            policy: policy.obs_dim(),
            env_dim: probe.obs_dim(),
        });
    }
    if probe.act_dim() != policy.act_dim() {
        return Err(EvalError::ActDim {
            env: env.to_string(),
            policy: policy.act_dim(),
            env_dim: probe.act_dim(),
        });
    }
    drop(probe);
    let episodes = (0..opts.episodes as u64)
        .into_par_iter()
        .map(|i| {
            let seed = opts.seed + i;
            let mut e = make_env().map_err(env_err)?;
            if let Some(goal) = opts.goal {
                e.set_fixed_goal(goal).map_err(env_err)?;
            }
            let (ret, length, terminated, trace) =
                rollout(e.as_mut(), policy, seed).map_err(env_err)?;
            let score = match opts.reference {
                Some([lo, hi]) => Some(100.0 * (ret - lo) / (hi - lo)),
                None => envs::score::normalized_score(env, ret).ok(),
            };
            Ok(Episode {
                seed,
                ret,
                length,
                terminated,
                score,
                upside_down: trace.upside_down(),
                trace,
            })
        })
        .collect::<Result<Vec<_>, EvalError>>()?;
    let returns: Vec<f64> = episodes.iter().map(|e| e.ret).collect();
    let (return_mean, return_std) = mean_std(&returns);
    let scores: Option<Vec<f64>> = episodes.iter().map(|e| e.score).collect();
    let (score_mean, score_std) = match scores {
        Some(s) => {
            let (m, sd) = mean_std(&s);
            (Some(m), Some(sd))
        }
        None => (None, None),
    };
    Ok(EvalReport {
        env: env.to_string(),
        return_mean,
        return_std,
        score_mean,
        score_std,
        upside_down: episodes
            .iter()
            .map(|e| e.upside_down.map(usize::from))
            .sum(),
        episodes,
    })
}

/// One episode with deterministic actions: `(return, length, terminated, trace)`.
pub fn rollout(
    env: &mut dyn Env,
    policy: &dyn Policy,
    seed: u64,
) -> Result<(f64, usize, bool, Trace), EnvError> {
    let mut obs = env.reset(Some(seed))?;
    let ant = envs::registry::resolve(&env.spec().name).is_ok_and(|k| k.is_ant());
    let mut trace = Trace {
        goal: env.goal(),
        ..Trace::default()
    };
    trace.record(env, ant);
    let mut ret = 0.0;
    let mut length = 0;
    loop {
        let action = policy
            .act_deterministic(&obs)
            .into_iter()
            .next()
            .unwrap_or_default();
        let step = env.step(&action)?;
        ret += step.reward;
        length += 1;
        trace.record(env, ant);
        trace.rewards.push(step.reward);
        if step.terminated || step.truncated {
            return Ok((ret, length, step.terminated, trace));
        }
        obs = step.obs;
    }
}

/// The canonical env name of a user-given env or dataset name (`hopper-medium-v2` → `hopper`).
pub fn canonical_env(name: &str) -> Result<String, EnvError> {
    Ok(envs::registry::resolve(name)?.name().to_string())
}

/// Whether a policy trained on canonical env `trained_on` may act in canonical env `env`:
/// the same env, up to AntMaze's goal schedule (the `-v0` names).
pub fn same_env(trained_on: &str, env: &str) -> bool {
    let family = |s: &str| s.strip_suffix("-v0").unwrap_or(s).to_string();
    family(trained_on) == family(env)
}
