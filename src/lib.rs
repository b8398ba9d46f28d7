//! reg: offline reinforcement learning (REG, IQL, BC) on natively simulated MuJoCo.
//!
//! - [`mujoco`]: bindgen FFI to MuJoCo 2.2.2 and the safe wrapper (the only `unsafe` code).
//! - [`envs`]: D4RL's locomotion environments and AntMaze, the name registry.
//! - [`data`]: D4RL's HDF5 datasets, read, validated, preprocessed and collected.
//! - [`policy`]: the policy interface collection and evaluation share.

pub mod data;
pub mod envs;
pub mod mujoco;
pub mod policy;
