//! A trained checkpoint rolled out in its env (`reg eval`, `reg-eval`): the policy loaded
//! once, checked against the env, and evaluated.

use super::checkpoint::load_policy_with_header;
use super::AlgoError;
use crate::envs::EnvError;
use crate::eval::{canonical_env, evaluate, same_env, EvalError, EvalOptions, EvalReport};
use std::path::Path;

/// Why a checkpoint could not be evaluated.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointEvalError {
    /// The checkpoint is missing, unreadable or malformed (the message names the file).
    #[error(transparent)]
    Checkpoint(#[from] AlgoError),
    /// The env name does not resolve.
    #[error(transparent)]
    Env(#[from] EnvError),
    /// The checkpoint was trained for another env or other dims.
    #[error("checkpoint {path}: {message}")]
    Mismatch {
        /// The checkpoint.
        path: std::path::PathBuf,
        /// What does not fit.
        message: String,
    },
    /// The rollouts failed.
    #[error("checkpoint {}: {cause}", path.display())]
    Eval {
        /// The checkpoint.
        path: std::path::PathBuf,
        /// What failed (in the message, not as `source`, so that it prints once).
        cause: EvalError,
    },
}

/// Loads the policy in `ckpt` (one read of the file) and evaluates it in `env`, by default
/// the env it was trained on. A given `env` must be the checkpoint's (same canonical env up
/// to AntMaze's goal schedule) with the same observation and action widths.
pub fn evaluate_checkpoint(
    env: Option<&str>,
    ckpt: &Path,
    opts: &EvalOptions,
) -> Result<EvalReport, CheckpointEvalError> {
    let (info, policy) = load_policy_with_header(ckpt)?;
    let env = env.unwrap_or(&info.env);
    let canonical = canonical_env(env)?;
    let mismatch = |message: String| CheckpointEvalError::Mismatch {
        path: ckpt.to_path_buf(),
        message,
    };
    if !same_env(&info.env, &canonical) {
        return Err(mismatch(format!(
            "trained on env {} (dataset {}), cannot be evaluated on {canonical}",
            info.env, info.dataset
        )));
    }
    let spec = crate::envs::registry::resolve(env)?.spec();
    if (spec.obs_dim, spec.act_dim) != (info.obs_dim, info.act_dim) {
        return Err(mismatch(format!(
            "policy takes {}-wide observations and gives {}-wide actions, env {canonical} has {} and {}",
            info.obs_dim,
            info.act_dim,
            spec.obs_dim,
            spec.act_dim
        )));
    }
    // Scores as the run's own evaluations normalized them (a Minari dataset's references).
    let opts = EvalOptions {
        reference: opts.reference.or(info.score_reference),
        ..opts.clone()
    };
    evaluate(env, policy.as_ref(), &opts).map_err(|cause| CheckpointEvalError::Eval {
        path: ckpt.to_path_buf(),
        cause,
    })
}
