//! reg's integration tests, one crate (one link of candle, hdf5 and MuJoCo) with a module
//! per subject. A module's name says what it exercises: `<room>_<topic>`, the room being the
//! library module (`envs`, `data`, `recipe`, `algo`, `train`, `eval`, `plot`, `sweep`) or the
//! command it drives. Run one module with `cargo test --release --test integration envs_`.

mod common;
mod recipe_support;
mod sac_support;
mod sweep_support;
mod train_support;

mod algo_determinism;
mod algo_fused;
mod algo_inspect;
mod algo_losses;
mod algo_parallel;
mod algo_sac;
mod algo_sac_run;
mod data_cli;
mod data_files;
mod data_hostile;
mod data_malformed;
mod data_minari;
mod envs_antmaze;
mod envs_gymnasium;
mod envs_locomotion;
mod envs_models;
mod envs_score;
mod eval_cli;
mod inspect_cli;
mod plot_figures;
mod recipe_antmaze;
mod recipe_d4rl_selection;
mod recipe_locomotion;
mod sweep_cli;
mod sweep_keep_checkpoints;
mod sweep_spec;
mod train_checkpoint;
mod train_cli;
mod train_device;
mod train_learning;
