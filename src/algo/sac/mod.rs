//! Online Soft Actor-Critic behind `reg sac`, the policy-making half of D4RL's recipe:
//!
//! - [`config`]: every setting of a run ([`SacConfig`]);
//! - [`mod@update`]: one gradient step (the plain one beside the fast one, same bits);
//! - [`learner`]: networks, optimizers, temperature and RNG, saved in checkpoints;
//! - [`env_loop`]: the env side, an episode stepped and recorded, one loop iteration;
//! - [`replay`]: the replay buffer and its file in D4RL's layout;
//! - [`record`]: the action record a replay buffer is rebuilt from;
//! - [`mod@run`]: the loop over a run directory, `--resume`, the replay rebuild.
//!
//! It shares the offline trainer's networks, optimizers and checkpoint format ([`crate::algo`]).

pub mod config;
pub mod env_loop;
pub mod learner;
pub mod record;
pub mod replay;
pub mod run;
pub mod update;

pub use config::{SacConfig, ALGO};
pub use env_loop::{Episode, EpisodeEnd, LoopStep, SacLoop};
pub use learner::{SacAccumulator, SacLearner};
pub use run::{rebuild_replay, rebuild_replay_file, run, SacOptions, SacSummary};
pub use update::{
    forward_frozen, log_one_minus_tanh_sq, rescale_log_std, soft_target, squashed_log_prob, update,
    update_plain, SacActor, SacNets, SacOptimizers, SacStats,
};
