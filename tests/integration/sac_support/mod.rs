//! Shared by the SAC test modules (`algo_sac`, `algo_sac_run`): a small configuration, run
//! options, and readers for a run's log, replay file and learner state.

use reg::algo::sac::{SacConfig, SacLearner, SacOptions};
use reg::data::{Dataset, ReadOptions};
use serde_json::Value;
use std::path::Path;

/// Small networks and batches so that a few thousand updates take seconds.
pub fn small_config(env: &str, steps: usize) -> SacConfig {
    SacConfig {
        steps,
        warmup: 300,
        batch_size: 64,
        hidden: vec![64, 64],
        lr_actor: 1e-3,
        lr_critic: 1e-3,
        lr_alpha: 1e-3,
        eval_every: 0,
        eval_episodes: 5,
        checkpoint_every: 0,
        log_every: 100,
        ..SacConfig::defaults(env)
    }
}

pub fn opts(out: &Path, resume: bool) -> SacOptions {
    SacOptions {
        out: out.to_path_buf(),
        resume,
        progress: false,
        dump_replay: None,
    }
}

pub fn log_lines(dir: &Path) -> Vec<Value> {
    std::fs::read_to_string(dir.join("log.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

pub fn steps_of(lines: &[Value], kind: &str) -> Vec<u64> {
    lines
        .iter()
        .filter(|v| v["kind"] == kind)
        .map(|v| v["step"].as_u64().unwrap())
        .collect()
}

pub fn read_replay(path: &Path) -> Dataset {
    Dataset::read(path, ReadOptions { infos: true }).unwrap()
}

/// Every parameter and Adam moment of a SAC learner, by name, as raw f32 bits.
pub fn state_bits(l: &SacLearner) -> Vec<(String, Vec<u32>)> {
    let moments = [
        l.opt.actor.state_tensors("actor"),
        l.opt.critic.state_tensors("critic"),
        l.opt.alpha.state_tensors("alpha"),
    ];
    crate::train_support::learner_state_bits(l.nets.named_vars(), moments.into_iter().flatten())
}
