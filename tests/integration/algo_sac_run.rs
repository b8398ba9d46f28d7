//! `reg sac`'s run directory (replay file, checkpoints, resume, the action record that
//! rebuilds the replay) and its CLI.

use crate::sac_support::{log_lines, opts, read_replay, small_config, state_bits, steps_of};
use candle_core::{Device, Tensor};
use reg::algo::checkpoint::{read_header, read_info};
use reg::algo::policy::TanhGaussianPolicy;
use reg::algo::sac as online;
use reg::algo::sac::{SacConfig, SacLearner};
use reg::data::Dataset;
use serde_json::Value;
use std::path::Path;
use std::process::{Command, Output};

#[test]
fn replay_file_checkpoints_and_policy_loading() {
    let dir = tempfile::tempdir().unwrap();
    // Hopper with random actions falls within a few dozen steps: terminals, no timeouts.
    let mut config = small_config("hopper", 400);
    config.warmup = 350;
    config.checkpoint_every = 200;
    config.eval_episodes = 2;
    let dump = dir.path().join("dump.hdf5");
    let run_dir = dir.path().join("run");
    let mut o = opts(&run_dir, false);
    o.dump_replay = Some(dump.clone());
    online::run(config.clone(), &o).unwrap();

    let d = read_replay(&run_dir.join("replay.hdf5"));
    assert_eq!(d.len(), 400);
    assert_eq!(d.metadata["metadata/algorithm"], "sac");
    let timeouts = d.timeouts.clone().unwrap();
    assert!(timeouts.iter().all(|&t| !t));
    let terminals = d.terminals.iter().filter(|&&t| t).count();
    let lines = log_lines(&run_dir);
    assert!(terminals > 3);
    assert_eq!(terminals, steps_of(&lines, "episode").len());
    // Row t is env step t: within an episode the next row starts where this one ended.
    let next = d.next_observations.as_ref().unwrap();
    for t in 0..d.len() - 1 {
        if !d.terminals[t] {
            assert_eq!(
                next[t * 11..(t + 1) * 11],
                d.observations[(t + 1) * 11..(t + 2) * 11]
            );
        }
    }
    // Warm-up rows carry the uniform density, learned-policy rows their own.
    let logp = &d.infos["action_log_probs"].data;
    assert!((logp[0] as f64 + 3.0 * std::f64::consts::LN_2).abs() < 1e-6);
    assert!(logp[399] as f64 != logp[0] as f64);
    assert_eq!(d.infos["qpos"].width, 6);
    let dumped = read_replay(&dump);
    assert_eq!(dumped.observations, d.observations);
    assert_eq!(dumped.terminals, d.terminals);

    // Checkpoints: every one kept, SAC metadata, loadable as a policy.
    for step in [200, 400] {
        assert!(run_dir.join(format!("ckpt_{step}.safetensors")).is_file());
    }
    let fin = run_dir.join("final.safetensors");
    let h = read_header(&fin).unwrap();
    assert_eq!(
        (
            h.env.as_str(),
            h.obs_dim,
            h.act_dim,
            h.algo.as_str(),
            h.step
        ),
        ("hopper", 11, 3, "sac", 400)
    );
    let err = read_info(&fin).unwrap_err().to_string();
    assert!(err.contains("SAC checkpoint"), "{err}");
    let policy = reg::algo::load_policy(&fin).unwrap();
    assert_eq!((policy.obs_dim(), policy.act_dim()), (11, 3));
    assert!(policy.describe().starts_with("sac"));
    // The loaded policy is the trained actor: deterministic action = tanh(mean).
    let (learner, _) = SacLearner::load(&fin, &Device::Cpu).unwrap();
    let obs: Vec<f64> = d.observations[..11].iter().map(|&x| x as f64).collect();
    let x = Tensor::from_vec(d.observations[..11].to_vec(), (1, 11), &Device::Cpu).unwrap();
    let (mean, log_std) = learner.nets.actor.forward(&x).unwrap();
    let mean = mean.flatten_all().unwrap().to_vec1::<f32>().unwrap();
    let log_std = log_std.flatten_all().unwrap().to_vec1::<f32>().unwrap();
    let act = policy.act_deterministic(&obs).pop().unwrap();
    let plain = TanhGaussianPolicy::from_actor(&learner.nets.actor, 11, String::new()).unwrap();
    let (pm, pls) = plain.mean_log_std(&obs);
    for i in 0..3 {
        assert!(
            (act[i] - (mean[i] as f64).tanh()).abs() < 1e-5,
            "{act:?} vs {mean:?}"
        );
        assert!((pm[i] - mean[i]).abs() < 1e-5 && (pls[i] - log_std[i]).abs() < 1e-5);
        assert!(log_std[i] >= -5.0 && log_std[i] <= 2.0);
    }
    // reg-eval runs on it.
    let out = crate::train_support::output(
        Command::new(env!("CARGO_BIN_EXE_reg-eval"))
            .args(["--env", "hopper", "--episodes", "2", "--json", "--ckpt"])
            .arg(&fin),
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(v["score_mean"].is_number(), "{v}");
}

#[test]
fn resume_continues_after_an_interruption() {
    let dir = tempfile::tempdir().unwrap();
    let mut config = small_config("pointmass", 600);
    config.checkpoint_every = 250;
    config.eval_episodes = 2;
    online::run(config.clone(), &opts(dir.path(), false)).unwrap();
    let before = read_replay(&dir.path().join("replay.hdf5"));
    // A fresh run refuses the directory.
    let err = online::run(config.clone(), &opts(dir.path(), false))
        .unwrap_err()
        .to_string();
    assert!(err.contains("already holds a run"), "{err}");

    // Interrupted after step 250's checkpoint, mid-episode (replay.hdf5 is newer).
    for f in ["final.safetensors", "ckpt_500.safetensors"] {
        std::fs::remove_file(dir.path().join(f)).unwrap();
    }
    let summary = online::run(config.clone(), &opts(dir.path(), true)).unwrap();
    assert_eq!((summary.resumed_from, summary.steps), (Some(250), 600));

    let after = read_replay(&dir.path().join("replay.hdf5"));
    assert_eq!(after.len(), 600);
    assert_eq!(
        after.observations[..250 * 4],
        before.observations[..250 * 4]
    );
    assert_eq!(after.actions[..250 * 2], before.actions[..250 * 2]);
    // The interrupted episode ends unmarked at row 249; D4RL's split still finds it.
    assert!(!after.terminals[249] && !after.timeout(249));
    // (Episode ranges index the kept transitions: the timeout rows 99 and 199 are dropped.)
    let episodes = after.episodes();
    assert!(episodes.iter().any(|r| r.end == 250 - 2), "{episodes:?}");

    let lines = log_lines(dir.path());
    let train = steps_of(&lines, "train");
    assert_eq!(train, (1..=6).map(|k| k * 100).collect::<Vec<u64>>());
    assert_eq!(steps_of(&lines, "eval"), [250, 500, 600]);
    // Episodes of 100 steps: 100 and 200 before; after the reset at 250: 350, 450, 550.
    assert_eq!(steps_of(&lines, "episode"), [100, 200, 350, 450, 550]);
    let h = read_header(&dir.path().join("final.safetensors")).unwrap();
    assert_eq!(h.step, 600);
    // Raising --steps continues from final.safetensors.
    let mut more = config.clone();
    more.steps = 700;
    let s = online::run(more, &opts(dir.path(), true)).unwrap();
    assert_eq!((s.resumed_from, s.steps), (Some(600), 700));
    // Other hyperparameters are refused.
    let mut other = config;
    other.steps = 800;
    other.gamma = 0.9;
    let err = online::run(other, &opts(dir.path(), true))
        .unwrap_err()
        .to_string();
    assert!(err.contains("gamma"), "{err}");
}

fn reg(args: &[&str]) -> Output {
    crate::train_support::reg_output(args)
}

#[test]
fn cli_runs_and_rejects_bad_flags() {
    let dir = tempfile::tempdir().unwrap();
    let out_dir = dir.path().join("run");
    let out = out_dir.to_str().unwrap();
    let bad = |args: &[&str], expect: &str| {
        let o = reg(args);
        let err = String::from_utf8_lossy(&o.stderr).to_string();
        assert!(!o.status.success(), "{args:?} succeeded");
        assert!(err.contains(expect), "{args:?}: {err}");
    };
    bad(
        &["sac", "--env", "pointmass", "--steps", "0", "--out", out],
        "--steps must be at least 1",
    );
    bad(
        &["sac", "--env", "hoper", "--steps", "10", "--out", out],
        "unknown environment",
    );
    bad(
        &[
            "sac",
            "--env",
            "pointmass",
            "--batch-size",
            "0",
            "--out",
            out,
        ],
        "--batch-size",
    );
    bad(
        &["sac", "--env", "pointmass", "--steps", "x", "--out", out],
        "invalid value",
    );
    bad(
        &[
            "sac",
            "--env",
            "pointmass",
            "--batch-size",
            "18446744073709551615",
            "--out",
            out,
        ],
        "--batch-size 18446744073709551615 is more than the largest accepted",
    );
    bad(
        &[
            "sac",
            "--env",
            "pointmass",
            "--replay-size",
            "100",
            "--out",
            out,
        ],
        "--batch-size 256 is larger than --replay-size 100",
    );
    bad(
        &[
            "sac",
            "--env",
            "pointmass",
            "--eval-episodes",
            "1000000000",
            "--out",
            out,
        ],
        "--eval-episodes 1000000000 is more than",
    );
    let args = [
        "sac",
        "--env",
        "hopper",
        "--steps",
        "150",
        "--warmup",
        "100",
        "--batch-size",
        "16",
        "--eval-episodes",
        "1",
        "--log-every",
        "50",
        "--quiet",
        "--out",
        out,
    ];
    let o = reg(&args);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let cfg: SacConfig =
        serde_json::from_str(&std::fs::read_to_string(out_dir.join("config.json")).unwrap())
            .unwrap();
    assert_eq!((cfg.steps, cfg.warmup, cfg.batch_size), (150, 100, 16));
    assert_eq!(cfg.hidden, [256, 256]);
    // `reg plot` draws the run like an offline one (it plots normalized scores: hopper).
    let png = dir.path().join("curves.png");
    let o = reg(&["plot", "--out", png.to_str().unwrap(), out]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(png.is_file());
    bad(&args, "already holds a run");
    bad(
        &["sac", "--env", "pointmass", "--resume", "--out", out],
        "trains on env hopper",
    );
}

/// Every array of a replay file, for comparisons.
fn replay_arrays(d: &Dataset) -> Vec<Vec<u32>> {
    let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<u32>>();
    let flags = |v: &[bool]| v.iter().map(|&x| x as u32).collect::<Vec<u32>>();
    vec![
        bits(&d.observations),
        bits(d.next_observations.as_ref().unwrap()),
        bits(&d.actions),
        bits(&d.rewards),
        flags(&d.terminals),
        flags(d.timeouts.as_ref().unwrap()),
        bits(&d.infos["qpos"].data),
        bits(&d.infos["qvel"].data),
        bits(&d.infos["action_log_probs"].data),
    ]
}

/// The action record rebuilds the replay exactly: `reg sac --rebuild-replay` remakes
/// replay.hdf5 array for array, and a resume without replay.hdf5 (a fresh clone of a
/// committed run) continues exactly as one with it. A tampered or incomplete record is
/// refused with the chunk's name.
#[test]
fn the_action_record_rebuilds_the_replay_and_resumes_without_it() {
    let dir = tempfile::tempdir().unwrap();
    // Hopper: terminations, resets from the env's generator, a resume restart.
    let mut config = small_config("hopper", 500);
    config.warmup = 150;
    config.batch_size = 16;
    config.hidden = vec![16, 16];
    config.checkpoint_every = 200;
    config.eval_episodes = 1;
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    online::run(config.clone(), &opts(&a, false)).unwrap();
    // Interrupted after the checkpoint at 400 and resumed (a restart chunk from 400).
    std::fs::remove_file(a.join("final.safetensors")).unwrap();
    online::run(config.clone(), &opts(&a, true)).unwrap();
    let record: Vec<String> = std::fs::read_dir(a.join("record"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect::<std::collections::BTreeSet<_>>()
        .into_iter()
        .collect();
    assert_eq!(
        record,
        [
            "actions_00000000_00000200.safetensors",
            "actions_00000200_00000400.safetensors",
            "actions_00000400_00000500.safetensors"
        ]
    );
    let original = read_replay(&a.join("replay.hdf5"));

    // Rebuilt from the record, up to the newest checkpoint (final, 500).
    std::fs::rename(a.join("replay.hdf5"), dir.path().join("kept.hdf5")).unwrap();
    let o = reg(&["sac", "--rebuild-replay", "--out", a.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stdout).contains("500 replay rows"));
    let rebuilt = read_replay(&a.join("replay.hdf5"));
    assert_eq!(replay_arrays(&rebuilt), replay_arrays(&original));

    // Two copies of the run stopped at step 200: one keeps replay.hdf5, one has only the
    // record. Resumed, they give the same bits and the same log.
    for run in [&a, &b] {
        if run == &b {
            copy_dir(&a, &b);
            std::fs::remove_file(b.join("replay.hdf5")).unwrap();
        }
        for f in ["final.safetensors", "ckpt_400.safetensors"] {
            std::fs::remove_file(run.join(f)).ok();
        }
    }
    // Probes of checkpoints past the resume point are forgotten with them.
    let probe = |step| {
        format!("{{\"step\":{step},\"probe_steps\":10,\"seed\":0,\"deterministic\":false,\"score\":1.0,\"episodes\":1}}\n")
    };
    std::fs::write(a.join("probes.jsonl"), probe(200) + &probe(400)).unwrap();
    for run in [&a, &b] {
        online::run(config.clone(), &opts(run, true)).unwrap();
    }
    assert_eq!(
        std::fs::read_to_string(a.join("probes.jsonl")).unwrap(),
        probe(200)
    );
    let strip = |dir: &Path| -> Vec<Value> {
        log_lines(dir)
            .into_iter()
            .map(|mut v| {
                v.as_object_mut().unwrap().remove("steps_per_s");
                v.as_object_mut().unwrap().remove("unix_time");
                v.as_object_mut().unwrap().remove("unix_time");
                v
            })
            .collect()
    };
    assert_eq!(strip(&a), strip(&b));
    let (la, _) = SacLearner::load(&a.join("final.safetensors"), &Device::Cpu).unwrap();
    let (lb, _) = SacLearner::load(&b.join("final.safetensors"), &Device::Cpu).unwrap();
    assert!(state_bits(&la) == state_bits(&lb));
    assert_eq!(
        replay_arrays(&read_replay(&a.join("replay.hdf5"))),
        replay_arrays(&read_replay(&b.join("replay.hdf5")))
    );

    // A record whose actions were changed no longer reproduces its digest.
    let chunk = b.join("record/actions_00000200_00000400.safetensors");
    let bytes = std::fs::read(&chunk).unwrap();
    let mut tampered = bytes.clone();
    let at = tampered.len() - 8; // inside the tensor data (the last actions)
    tampered[at] ^= 0x40;
    std::fs::write(&chunk, &tampered).unwrap();
    std::fs::remove_file(b.join("replay.hdf5")).unwrap();
    let o = reg(&["sac", "--rebuild-replay", "--out", b.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(
        err.contains("actions_00000200_00000400") && err.contains("did not reproduce"),
        "{err}"
    );
    // A missing chunk is named as a gap.
    std::fs::remove_file(&chunk).unwrap();
    let o = reg(&["sac", "--rebuild-replay", "--out", b.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(err.contains("no actions for env steps 200..400"), "{err}");
    // And --resume says why it cannot go on.
    let err = online::run(config, &opts(&b, true))
        .unwrap_err()
        .to_string();
    assert!(err.contains("replay.hdf5 is missing"), "{err}");
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        let target = to.join(e.file_name());
        if e.file_type().unwrap().is_dir() {
            copy_dir(&e.path(), &target);
        } else {
            std::fs::copy(e.path(), target).unwrap();
        }
    }
}
