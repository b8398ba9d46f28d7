//! reg: offline reinforcement learning (REG, IQL, BC) on natively simulated MuJoCo.
//!
//! - [`mujoco`]: bindgen FFI to MuJoCo 2.2.2 and the safe wrapper (the only `unsafe` code,
//!   beside one libhdf5 call in `data`).
//! - [`envs`]: D4RL's locomotion environments and AntMaze, the name registry.
//! - [`data`]: D4RL's HDF5 datasets, read, validated, preprocessed and collected.
//! - [`policy`]: the policy interface collection and evaluation share.
//! - [`algo`]: REG, IQL and BC training, checkpoints, the trained policy.
//! - [`eval`]: policy evaluation in the native envs (normalized scores).
//! - [`run`]: a run directory: its files, lock, JSONL log and progress readout.
//! - [`recipe`]: datasets made as D4RL made its own, from `reg sac` runs (`reg make-dataset`).
//! - [`mod@bench`]: named speed measurements behind `reg bench`.
//! - [`plot`]: figures (the paper's Appendix B, learning curves, maze trajectories) as PNG.
//! - [`cli`]: flag parsers and the progress-bar style the binaries share.
//! - [`sweep`]: grids of training runs from a TOML spec (`reg sweep`) and their results table.

pub mod algo;
pub mod bench;
pub mod cli;
pub mod data;
pub mod envs;
pub mod eval;
pub mod mujoco;
pub mod plot;
pub mod policy;
pub mod recipe;
pub mod run;
pub mod sweep;
