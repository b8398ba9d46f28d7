//! `reg make-dataset` (D4RL's dataset recipe) and `reg collect --deterministic` through the
//! binary. Run directories follow the `reg sac` contract: `config.json`, `log.jsonl` eval
//! lines, `ckpt_<step>.safetensors`, `replay.hdf5`. Here the checkpoints come from short
//! offline-trainer runs and the log is written by the test, so which checkpoint is "closest
//! to the target" is known; the replay buffer is written by `reg collect`.

use reg::algo::{train, Algo, TrainConfig, TrainOptions};
use reg::data::{Dataset, ReadOptions};
use reg::recipe::{self, Kind, RecipeConfig, Selection};
use std::path::Path;
use std::process::Output;

use crate::train_support::hdf5_guard;

/// Runs `reg`. Most tests here are of the `third-of-expert` selection, so a `make-dataset`
/// call that names no `--select` gets that one; the `d4rl` tests name theirs.
fn reg(args: &[&str]) -> Output {
    let mut args = args.to_vec();
    if args.first() == Some(&"make-dataset") && !args.contains(&"--select") {
        args.extend(["--select", "third-of-expert"]);
    }
    crate::train_support::reg_output(&args)
}

fn text(o: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

#[track_caller]
fn ok(o: Output) -> String {
    assert!(o.status.success(), "{}", text(&o));
    text(&o)
}

/// Asserts a clean failure (exit 1, no panic) whose message has every needle.
#[track_caller]
fn fails(o: Output, needles: &[&str]) {
    let t = text(&o);
    assert_eq!(o.status.code(), Some(1), "expected a clean error: {t}");
    assert!(!t.contains("panicked"), "{t}");
    for n in needles {
        assert!(t.contains(n), "message should contain {n:?}: {t}");
    }
}

fn read(path: &Path) -> Dataset {
    let _g = hdf5_guard();
    Dataset::read(path, ReadOptions { infos: true })
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn meta<'a>(d: &'a Dataset, key: &str) -> &'a str {
    d.metadata
        .get(&format!("metadata/{key}"))
        .unwrap_or_else(|| {
            panic!(
                "{} has no metadata/{key}: {:?}",
                d.path.display(),
                d.metadata
            )
        })
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// A short BC run on `env` (pointmass data, or random transitions of hopper's widths) with a
/// checkpoint every 5 updates: `ckpt_5`, `ckpt_10`, `ckpt_15` hold different policies.
fn offline_run(dir: &Path, env: &str) {
    let data = match env {
        "pointmass" => crate::train_support::pointmass_transitions(4, 3),
        _ => crate::train_support::random_transitions(256, 11, 3, 5, 50),
    };
    let mut c = TrainConfig::defaults(Algo::Bc, env, "tiny");
    c.hidden = vec![16, 16];
    c.batch_size = 32;
    c.steps = 15;
    c.eval_episodes = 0;
    c.log_every = 5;
    c.checkpoint_every = 5;
    let opts = TrainOptions {
        out: dir.to_path_buf(),
        resume: false,
        progress: false,
        origin: None,
    };
    train(c, &data, &opts).unwrap();
    // The trainer names its last checkpoint final.safetensors; a SAC run keeps both.
    std::fs::copy(
        dir.join("final.safetensors"),
        dir.join("ckpt_15.safetensors"),
    )
    .unwrap();
}

/// Replaces the run's log with eval lines `(step, return_mean)` (and a train line between,
/// which the recipe must skip).
fn write_log(dir: &Path, evals: &[(usize, f64)]) {
    let mut log = String::new();
    for &(step, ret) in evals {
        log.push_str(&format!(
            "{{\"kind\":\"train\",\"step\":{step},\"critic_loss\":1.0}}\n\
             {{\"kind\":\"eval\",\"step\":{step},\"score_mean\":null,\"score_std\":null,\"return_mean\":{ret},\"return_std\":1.0}}\n"
        ));
    }
    std::fs::write(dir.join("log.jsonl"), log).unwrap();
}

/// A pointmass "SAC run": checkpoints at steps 5, 10, 15 with the given eval returns, and a
/// 300-row replay buffer (random actions) when `replay`.
fn pointmass_run(dir: &Path, returns: [f64; 3], replay: bool) {
    offline_run(dir, "pointmass");
    write_log(dir, &[(5, returns[0]), (10, returns[1]), (15, returns[2])]);
    if replay {
        let r = dir.join("replay.hdf5");
        ok(reg(&[
            "collect",
            "--env",
            "pointmass",
            "--steps",
            "300",
            "--seed",
            "4",
            "--out",
            s(&r),
            "--quiet",
        ]));
    }
}

fn config(env: &str, kind: Kind, out: &Path, sac_run: Option<&Path>) -> RecipeConfig {
    RecipeConfig {
        env: env.into(),
        kind,
        out: out.to_path_buf(),
        sac_run: sac_run.map(Path::to_path_buf),
        expert_run: None,
        steps: 100,
        seed: 0,
        target_return: None,
        deterministic: false,
        selection: Selection::ThirdOfExpert,
        probe_steps: recipe::PROBE_STEPS,
        target_score: None,
        tolerance: recipe::TOLERANCE,
    }
}

#[test]
fn medium_is_the_checkpoint_closest_to_a_third_of_expert_return() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("hopper-sac");
    offline_run(&run, "hopper");
    let out = dir.path().join("hopper-medium-v2.hdf5");
    // D4RL's hopper expert return is 3234.3: the target is 1078.1, closest to 1100 (step 10),
    // not to the best (3000) nor the earlier 900.
    write_log(&run, &[(5, 900.0), (10, 1100.0), (15, 3000.0)]);
    let p = recipe::plan(&config("hopper", Kind::Medium, &out, Some(&run))).unwrap();
    let t = p.target.clone().unwrap();
    assert!((t.target_return - 3234.3 / 3.0).abs() < 1e-9, "{t:?}");
    assert_eq!(t.source, "D4RL reference");
    let m = p.medium.unwrap();
    assert_eq!((m.eval.step, m.eval.return_mean), (10, 1100.0));
    assert_eq!(m.eval.checkpoint, run.join("ckpt_10.safetensors"));

    // Moving the returns moves the choice: now step 5 is closest.
    write_log(&run, &[(5, 1000.0), (10, 1200.0), (15, 3000.0)]);
    let p = recipe::plan(&config("hopper", Kind::Medium, &out, Some(&run))).unwrap();
    assert_eq!(p.medium.unwrap().eval.step, 5);

    // --target-return overrides; an expert run's best return / 3 replaces the reference.
    let mut c = config("hopper", Kind::Medium, &out, Some(&run));
    c.target_return = Some(2900.0);
    let m = recipe::plan(&c).unwrap().medium.unwrap();
    assert_eq!(m.eval.checkpoint, run.join("ckpt_15.safetensors"));
    // The last eval step falls back to final.safetensors when it has no numbered file.
    std::fs::remove_file(run.join("ckpt_15.safetensors")).unwrap();
    let m = recipe::plan(&c).unwrap().medium.unwrap();
    assert_eq!(
        (m.eval.step, m.eval.checkpoint),
        (15, run.join("final.safetensors"))
    );
    let expert = dir.path().join("hopper-expert");
    offline_run(&expert, "hopper");
    write_log(&expert, &[(5, 1500.0), (10, 3600.0), (15, 3300.0)]);
    let mut c = config("hopper", Kind::Medium, &out, Some(&run));
    c.expert_run = Some(expert.clone());
    let p = recipe::plan(&c).unwrap();
    assert_eq!(p.target.unwrap().target_return, 1200.0);
    assert_eq!(p.medium.unwrap().eval.step, 10);
    // The expert is the expert run's best eval (3600 at step 10), not its last.
    let mut c = config("hopper", Kind::Expert, &out, None);
    c.expert_run = Some(expert.clone());
    let e = recipe::plan(&c).unwrap().expert.unwrap();
    assert_eq!(e.eval.checkpoint, expert.join("ckpt_10.safetensors"));

    // Through the binary: what was chosen is printed and recorded.
    let stdout = ok(reg(&[
        "make-dataset",
        "--env",
        "hopper",
        "--kind",
        "medium",
        "--sac-run",
        s(&run),
        "--steps",
        "300",
        "--seed",
        "3",
        "--out",
        s(&out),
        "--quiet",
    ]));
    assert!(
        stdout.contains("ckpt_5.safetensors") && stdout.contains("1078.1"),
        "{stdout}"
    );
    assert!(
        stdout.contains("300 rows") && stdout.contains("normalized"),
        "{stdout}"
    );
    let d = read(&out);
    assert_eq!(d.len(), 300);
    assert_eq!(meta(&d, "recipe/kind"), "medium");
    assert_eq!(meta(&d, "recipe/medium/sac_run"), s(&run));
    assert_eq!(
        meta(&d, "recipe/medium/checkpoint"),
        s(&run.join("ckpt_5.safetensors"))
    );
    assert_eq!(meta(&d, "recipe/medium/step"), "5");
    assert_eq!(meta(&d, "recipe/medium/eval_return"), "1000");
    let target: f64 = meta(&d, "recipe/target_return").parse().unwrap();
    assert!((target - 1078.1).abs() < 1e-9);
    assert_eq!(meta(&d, "recipe/seed"), "3");
    assert_eq!(meta(&d, "recipe/steps"), "300");
    assert_eq!(meta(&d, "deterministic"), "0");
    assert_eq!(meta(&d, "env"), "hopper");
}

#[test]
fn medium_replay_is_the_replay_buffer_up_to_the_medium_step() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    // Target 20: step 15 (return 21) is closest; pointmass episodes are 100 steps, so the
    // cut after row 15 interrupts the first episode.
    pointmass_run(&run, [2.0, 9.0, 21.0], true);
    let out = dir.path().join("pointmass-medium-replay.hdf5");
    let stdout = ok(reg(&[
        "make-dataset",
        "--env",
        "pointmass",
        "--kind",
        "medium-replay",
        "--sac-run",
        s(&run),
        "--target-return",
        "20",
        "--out",
        s(&out),
    ]));
    assert!(stdout.contains("first 15 rows"), "{stdout}");
    let replay = read(&run.join("replay.hdf5"));
    let d = read(&out);
    let k = 15;
    assert_eq!(d.len(), k);
    let (o, a) = (replay.obs_dim, replay.act_dim);
    assert_eq!(d.observations, replay.observations[..k * o]);
    assert_eq!(d.actions, replay.actions[..k * a]);
    assert_eq!(d.rewards, replay.rewards[..k]);
    assert_eq!(d.terminals, replay.terminals[..k]);
    assert_eq!(
        d.next_observations.as_deref(),
        replay.next_observations.as_ref().map(|n| &n[..k * o])
    );
    assert_eq!(d.infos["qpos"].data, replay.infos["qpos"].data[..k * 2]);
    let mut timeouts = replay.timeouts.clone().unwrap()[..k].to_vec();
    timeouts[k - 1] |= !replay.terminals[k - 1];
    assert_eq!(d.timeouts.as_deref(), Some(&timeouts[..]));
    assert!(d.timeout(k - 1), "the cut episode ends in a timeout");
    assert_eq!(meta(&d, "recipe/kind"), "medium-replay");
    assert_eq!(meta(&d, "recipe/replay"), s(&run.join("replay.hdf5")));
    assert_eq!(meta(&d, "recipe/medium/step"), "15");
    assert_eq!(meta(&d, "recipe/target_return"), "20");
    assert_eq!(meta(&d, "recipe/target_source"), "--target-return");

    // A replay that saw more env steps than it holds has wrapped: refused.
    {
        let _g = hdf5_guard();
        let f = hdf5::File::open_rw(run.join("replay.hdf5")).unwrap();
        f.new_dataset::<i64>()
            .create("metadata/steps")
            .and_then(|d| d.write_scalar(&500i64))
            .unwrap();
        f.close().unwrap();
    }
    fails(
        reg(&[
            "make-dataset",
            "--env",
            "pointmass",
            "--kind",
            "medium-replay",
            "--sac-run",
            s(&run),
            "--target-return",
            "20",
            "--out",
            s(&out),
            "--force",
        ]),
        &["replay.hdf5", "wrapped", "--replay-size"],
    );
    {
        let _g = hdf5_guard();
        let f = hdf5::File::open_rw(run.join("replay.hdf5")).unwrap();
        f.unlink("metadata/steps").unwrap();
        f.close().unwrap();
    }
    // A medium step past the end of the replay buffer is refused, naming it.
    write_log(&run, &[(5, 2.0), (10, 9.0), (400, 21.0)]);
    std::fs::copy(
        run.join("ckpt_15.safetensors"),
        run.join("ckpt_400.safetensors"),
    )
    .unwrap();
    fails(
        reg(&[
            "make-dataset",
            "--env",
            "pointmass",
            "--kind",
            "medium-replay",
            "--sac-run",
            s(&run),
            "--target-return",
            "20",
            "--out",
            s(&out),
            "--force",
        ]),
        &["replay.hdf5", "300 rows", "step 400"],
    );
}

#[test]
fn medium_expert_is_medium_cut_then_expert() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    // Target 10 picks step 10 (return 9); the expert is the best eval, step 5 (return 30).
    pointmass_run(&run, [30.0, 9.0, 21.0], false);
    let file = |n: &str| dir.path().join(format!("pointmass-{n}.hdf5"));
    let make = |kind: &str| {
        ok(reg(&[
            "make-dataset",
            "--env",
            "pointmass",
            "--kind",
            kind,
            "--sac-run",
            s(&run),
            "--target-return",
            "10",
            "--steps",
            "250",
            "--seed",
            "7",
            "--out",
            s(&file(kind)),
            "--quiet",
        ]))
    };
    make("medium");
    make("expert");
    make("medium-expert");
    let (m, e, me) = (
        read(&file("medium")),
        read(&file("expert")),
        read(&file("medium-expert")),
    );
    // The medium half is cut after its last episode end, as stitch_dataset.py does.
    let cut = (0..m.len())
        .rev()
        .find(|&i| m.terminals[i] || m.timeout(i))
        .unwrap()
        + 1;
    assert!(
        cut < m.len(),
        "250 rows of 100-step episodes end mid-episode"
    );
    assert_eq!(me.len(), cut + e.len());
    assert_eq!(me.observations[..cut * 4], m.observations[..cut * 4]);
    assert_eq!(me.actions[cut * 2..], e.actions[..]);
    assert_eq!(meta(&m, "recipe/medium/step"), "10");
    assert_eq!(meta(&e, "recipe/expert/step"), "5");
    for (k, v) in [
        ("recipe/kind", "medium-expert"),
        (
            "recipe/medium/checkpoint",
            s(&run.join("ckpt_10.safetensors")),
        ),
        ("recipe/medium/eval_return", "9"),
        (
            "recipe/expert/checkpoint",
            s(&run.join("ckpt_5.safetensors")),
        ),
        ("recipe/expert/eval_return", "30"),
        ("recipe/seed", "7"),
        ("recipe/steps", "250"),
        ("env", "pointmass"),
    ] {
        assert_eq!(meta(&me, k), v, "{k}");
    }
    // The two medium-expert halves were temporary: only the outputs and the run remain.
    let mut names: Vec<String> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    assert_eq!(
        names,
        [
            "pointmass-expert.hdf5",
            "pointmass-medium-expert.hdf5",
            "pointmass-medium.hdf5",
            "run"
        ]
    );
}

#[test]
fn random_needs_no_run() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("generated/hopper-random-v2.hdf5");
    let stdout = ok(reg(&[
        "make-dataset",
        "--env",
        "hopper",
        "--kind",
        "random",
        "--steps",
        "400",
        "--out",
        s(&out),
        "--quiet",
    ]));
    assert!(stdout.contains("400 rows"), "{stdout}");
    let d = read(&out);
    assert_eq!(d.len(), 400);
    assert_eq!(meta(&d, "recipe/kind"), "random");
    assert_eq!(meta(&d, "algorithm"), "random");
    assert!(!d.metadata.contains_key("metadata/recipe/target_return"));
}

#[test]
fn collect_deterministic_acts_with_the_policy_mean() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    offline_run(&run, "pointmass");
    let ckpt = run.join("final.safetensors");
    let policy = reg::algo::load_policy(&ckpt).unwrap();
    let collect = |name: &str, extra: &[&str]| {
        let out = dir.path().join(name);
        let args = [
            &[
                "collect",
                "--env",
                "pointmass",
                "--policy",
                s(&ckpt),
                "--steps",
                "150",
            ][..],
            &["--seed", "1", "--quiet", "--out", s(&out)],
            extra,
        ]
        .concat();
        ok(reg(&args));
        read(&out)
    };
    let det = collect("det.hdf5", &["--deterministic"]);
    let sto = collect("sto.hdf5", &[]);
    assert_eq!(meta(&det, "deterministic"), "1");
    assert_eq!(meta(&sto, "deterministic"), "0");
    let gap = |d: &Dataset| {
        let obs: Vec<f64> = d.observations.iter().map(|&x| x as f64).collect();
        let mean = policy.act_deterministic(&obs);
        assert_eq!(mean.len(), d.len());
        mean.iter()
            .flatten()
            .zip(&d.actions)
            .map(|(m, &a)| (m - a as f64).abs())
            .fold(0.0, f64::max)
    };
    assert!(
        gap(&det) < 1e-6,
        "deterministic actions are the mean: {}",
        gap(&det)
    );
    assert!(
        gap(&sto) > 1e-2,
        "the default samples around it: {}",
        gap(&sto)
    );
    let logp = &sto.infos["action_log_probs"].data;
    assert!(logp.iter().all(|l| l.is_finite()));
    assert!(det.infos["action_log_probs"]
        .data
        .iter()
        .all(|l| l.is_nan()));

    // make-dataset passes --deterministic through and records it.
    write_log(&run, &[(5, 1.0), (10, 2.0), (15, 3.0)]);
    let out = dir.path().join("pointmass-expert.hdf5");
    ok(reg(&[
        "make-dataset",
        "--env",
        "pointmass",
        "--kind",
        "expert",
        "--sac-run",
        s(&run),
        "--steps",
        "120",
        "--deterministic",
        "--out",
        s(&out),
        "--quiet",
    ]));
    let d = read(&out);
    assert_eq!(meta(&d, "recipe/deterministic"), "1");
    assert_eq!(meta(&d, "recipe/expert/step"), "15");
    let best = reg::algo::load_policy(&run.join("ckpt_15.safetensors")).unwrap();
    let obs: Vec<f64> = d.observations.iter().map(|&x| x as f64).collect();
    let want: Vec<f64> = best.act_deterministic(&obs).concat();
    let worst = want
        .iter()
        .zip(&d.actions)
        .map(|(w, &a)| (w - a as f64).abs())
        .fold(0.0, f64::max);
    assert!(worst < 1e-6, "{worst}");
}

#[test]
fn bad_flags_and_run_directories_are_named() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out.hdf5");
    let o = s(&out);
    let make = |env: &str, kind: &str, run: &Path, extra: &[&str]| {
        let args = [
            &[
                "make-dataset",
                "--env",
                env,
                "--kind",
                kind,
                "--out",
                o,
                "--sac-run",
                s(run),
            ][..],
            extra,
        ]
        .concat();
        reg(&args)
    };
    fails(
        reg(&[
            "make-dataset",
            "--env",
            "hopper",
            "--kind",
            "medium",
            "--out",
            o,
        ]),
        &["--sac-run"],
    );
    fails(
        reg(&[
            "make-dataset",
            "--env",
            "hopper",
            "--kind",
            "expert",
            "--out",
            o,
        ]),
        &["--sac-run", "--expert-run"],
    );
    let missing = dir.path().join("no-such-run");
    fails(make("hopper", "medium", &missing, &[]), &[s(&missing)]);

    let run = dir.path().join("run");
    pointmass_run(&run, [1.0, 2.0, 3.0], false);
    // No reference return for pointmass: the message says what to pass.
    fails(
        make("pointmass", "medium", &run, &[]),
        &["pointmass", "--target-return"],
    );
    // The run trained pointmass.
    fails(
        make("hopper", "medium", &run, &[]),
        &[s(&run.join("config.json")), "pointmass", "hopper"],
    );
    // No replay buffer.
    fails(
        make(
            "pointmass",
            "medium-replay",
            &run,
            &["--target-return", "2"],
        ),
        &[s(&run.join("replay.hdf5"))],
    );
    // An eval without its checkpoint is no candidate: the tie 1 vs 3 goes to the earlier.
    std::fs::remove_file(run.join("ckpt_10.safetensors")).unwrap();
    let mut c = config("pointmass", Kind::Medium, &out, Some(&run));
    c.target_return = Some(2.0);
    let m = recipe::plan(&c).unwrap().medium.unwrap();
    assert_eq!(m.eval.checkpoint, run.join("ckpt_5.safetensors"));
    for f in ["ckpt_5", "ckpt_15", "final"] {
        std::fs::remove_file(run.join(format!("{f}.safetensors"))).unwrap();
    }
    fails(
        make("pointmass", "medium", &run, &["--target-return", "2"]),
        &[s(&run), "checkpoint"],
    );
    // A log without evals, with a malformed line, and no log at all.
    let log = run.join("log.jsonl");
    std::fs::write(&log, "{\"kind\":\"train\",\"step\":5}\n").unwrap();
    fails(
        make("pointmass", "medium", &run, &["--target-return", "2"]),
        &[s(&log), "eval"],
    );
    std::fs::write(
        &log,
        "{\"kind\":\"eval\",\"step\":5,\"return_mean\":1}\n{\"kind\":",
    )
    .unwrap();
    fails(
        make("pointmass", "medium", &run, &["--target-return", "2"]),
        &[s(&log), "line 2"],
    );
    std::fs::remove_file(&log).unwrap();
    fails(
        make("pointmass", "medium", &run, &["--target-return", "2"]),
        &[s(&log)],
    );
    std::fs::write(run.join("config.json"), "{\"seed\": 1}").unwrap();
    fails(
        make("pointmass", "medium", &run, &[]),
        &[s(&run.join("config.json")), "env"],
    );
    // An unknown kind is a usage error (clap exits 2), listing the kinds.
    let bad = reg(&[
        "make-dataset",
        "--env",
        "hopper",
        "--kind",
        "mediocre",
        "--out",
        o,
    ]);
    assert!(!bad.status.success());
    assert!(
        text(&bad).contains("mediocre") && text(&bad).contains("medium-replay"),
        "{}",
        text(&bad)
    );
    assert!(!out.exists(), "nothing written by a failed run");
}

/// `(step, return_mean)` of the eval lines of a run's log.
fn evals(run: &Path) -> Vec<(usize, f64)> {
    std::fs::read_to_string(run.join("log.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap())
        .filter(|v| v["kind"] == "eval")
        .map(|v| {
            (
                v["step"].as_u64().unwrap() as usize,
                v["return_mean"].as_f64().unwrap(),
            )
        })
        .collect()
}

#[test]
fn end_to_end_from_a_short_sac_run() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("sac");
    // Checkpoints (and evals) at env steps 150, 300, 450 of 100-step episodes.
    ok(reg(&[
        "sac",
        "--env",
        "pointmass",
        "--steps",
        "450",
        "--warmup",
        "200",
        "--batch-size",
        "32",
        "--eval-every",
        "150",
        "--checkpoint-every",
        "150",
        "--eval-episodes",
        "1",
        "--log-every",
        "150",
        "--out",
        s(&run),
        "--quiet",
    ]));
    let log = evals(&run);
    assert_eq!(log.iter().map(|e| e.0).collect::<Vec<_>>(), [150, 300, 450]);

    // The expert run's best return / 3 is the target; the pick is the closest eval.
    let mut c = config(
        "pointmass",
        Kind::MediumExpert,
        &dir.path().join("x"),
        Some(&run),
    );
    c.expert_run = Some(run.clone());
    let p = recipe::plan(&c).unwrap();
    let best = log
        .iter()
        .cloned()
        .fold((0, f64::NEG_INFINITY), |a, e| if e.1 > a.1 { e } else { a });
    let target = best.1 / 3.0;
    let closest = log.iter().cloned().fold(log[0], |a, e| {
        if (e.1 - target).abs() < (a.1 - target).abs() {
            e
        } else {
            a
        }
    });
    assert_eq!(p.target.unwrap().target_return, target);
    assert_eq!(p.medium.unwrap().eval.step, closest.0);
    assert_eq!(p.expert.unwrap().eval.step, best.0);

    // medium-replay at step 150: the replay's first 150 rows, the cut episode timed out.
    let target150 = log[0].1.to_string();
    let mr = dir.path().join("pointmass-medium-replay.hdf5");
    ok(reg(&[
        "make-dataset",
        "--env",
        "pointmass",
        "--kind",
        "medium-replay",
        "--sac-run",
        s(&run),
        "--target-return",
        &target150,
        "--out",
        s(&mr),
    ]));
    let (d, replay) = (read(&mr), read(&run.join("replay.hdf5")));
    assert_eq!((d.len(), replay.len()), (150, 450));
    assert_eq!(d.observations, replay.observations[..150 * 4]);
    assert_eq!(d.actions, replay.actions[..150 * 2]);
    assert!(d.timeout(149) && !replay.timeout(149));
    assert_eq!(
        meta(&d, "recipe/medium/checkpoint"),
        s(&run.join("ckpt_150.safetensors"))
    );

    // The expert, deterministic: its actions are the best checkpoint's mean actions.
    let ex = dir.path().join("pointmass-expert.hdf5");
    ok(reg(&[
        "make-dataset",
        "--env",
        "pointmass",
        "--kind",
        "expert",
        "--sac-run",
        s(&run),
        "--steps",
        "150",
        "--deterministic",
        "--out",
        s(&ex),
        "--quiet",
    ]));
    let d = read(&ex);
    let ckpt = Path::new(meta(&d, "recipe/expert/checkpoint")).to_path_buf();
    assert_eq!(meta(&d, "recipe/expert/step"), best.0.to_string());
    let policy = reg::algo::load_policy(&ckpt).unwrap();
    let obs: Vec<f64> = d.observations.iter().map(|&x| x as f64).collect();
    let worst = policy
        .act_deterministic(&obs)
        .concat()
        .iter()
        .zip(&d.actions)
        .map(|(w, &a)| (w - a as f64).abs())
        .fold(0.0, f64::max);
    assert!(worst < 1e-6, "{worst}");
}

/// The returns of the episodes of a file that end with a terminal or a timeout.
fn complete_episode_returns(d: &Dataset) -> Vec<f64> {
    let timeouts = d.timeouts.clone().unwrap_or_default();
    let (mut out, mut ret) = (Vec::new(), 0.0);
    for i in 0..d.len() {
        ret += d.rewards[i] as f64;
        if d.terminals[i] || timeouts.get(i).copied().unwrap_or(false) {
            out.push(ret);
            ret = 0.0;
        }
    }
    out
}

#[test]
fn d4rl_selection_probes_every_candidate_and_takes_the_closest() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("hopper-sac");
    offline_run(&run, "hopper");
    // The eval returns say nothing here: the probes decide.
    write_log(&run, &[(5, 3000.0), (10, 20.0), (15, 1000.0)]);
    let out = dir.path().join("hopper-medium-v2.hdf5");
    let mut c = config("hopper", Kind::Medium, &out, Some(&run));
    c.selection = Selection::D4rl;
    c.probe_steps = 400;
    c.seed = 2;
    let env = reg::envs::registry::resolve("hopper").unwrap();
    let sac_run = recipe::SacRun::open(&run).unwrap();
    let probes = recipe::probe_candidates(&c, env, &sac_run).unwrap();
    let scores: Vec<f64> = probes.iter().map(|p| p.score).collect();
    assert_eq!(probes.len(), 3);
    assert!(
        scores[0] != scores[1] && scores[1] != scores[2],
        "{scores:?}"
    );

    // Each candidate is chosen when the target is its own probe score.
    for (k, p) in probes.iter().enumerate() {
        c.target_score = Some(p.score);
        let m = recipe::plan(&c).unwrap().medium.unwrap();
        assert_eq!(m.eval.step, 5 * (k + 1), "target {} of {scores:?}", p.score);
        let pick = m.probe.unwrap();
        assert_eq!((pick.score, pick.candidates), (p.score, 3));
        assert_eq!(pick.source, "--target-score");
    }

    // The probe is the start of the dataset itself: same seed, same draws.
    c.target_score = Some(scores[1]);
    let stdout = ok(reg(&[
        "make-dataset",
        "--env",
        "hopper",
        "--kind",
        "medium",
        "--select",
        "d4rl",
        "--target-score",
        &scores[1].to_string(),
        "--probe-steps",
        "400",
        "--seed",
        "2",
        "--steps",
        "1200",
        "--sac-run",
        s(&run),
        "--out",
        s(&out),
        "--quiet",
    ]));
    assert!(
        stdout.contains("ckpt_10.safetensors") && stdout.contains("probe"),
        "{stdout}"
    );
    let d = read(&out);
    // The episodes the probe finished are those that end within the file's first 400 rows.
    let mut first = d.clone();
    first.rewards.truncate(400);
    first.terminals.truncate(400);
    first.timeouts.as_mut().unwrap().truncate(400);
    let returns = complete_episode_returns(&first);
    let normalized: Vec<f64> = returns
        .iter()
        .map(|&r| reg::envs::score::normalized_score("hopper", r).unwrap())
        .collect();
    let mean = normalized.iter().sum::<f64>() / normalized.len() as f64;
    assert!(
        (mean - scores[1]).abs() < 1e-3,
        "file {mean} vs probe {}",
        scores[1]
    );
    assert!(complete_episode_returns(&d).len() > returns.len());
    assert_eq!(meta(&d, "recipe/selection"), "d4rl");
    assert_eq!(meta(&d, "recipe/probe_steps"), "400");
    assert_eq!(meta(&d, "recipe/medium/probe_candidates"), "3");
    assert_eq!(meta(&d, "recipe/medium/target_source"), "--target-score");

    // D4RL's own file is the default target (hopper-medium-v2: 44.3); these tiny policies
    // are far below it, so the closest is named with its distance.
    let far = reg(&[
        "make-dataset",
        "--env",
        "hopper",
        "--kind",
        "medium",
        "--select",
        "d4rl",
        "--probe-steps",
        "400",
        "--sac-run",
        s(&run),
        "--out",
        s(&dir.path().join("never.hdf5")),
    ]);
    fails(
        far,
        &[
            "44.3",
            "D4RL hopper-medium-v2",
            "closest of 3",
            "--tolerance",
        ],
    );
    assert!(!dir.path().join("never.hdf5").exists());
    // A wider tolerance accepts it; the expert is calibrated to hopper-expert-v2 likewise.
    c.target_score = None;
    c.tolerance = 200.0;
    let m = recipe::plan(&c).unwrap().medium.unwrap();
    let best = scores.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
    assert_eq!(m.probe.as_ref().unwrap().score, best);
    assert_eq!(m.probe.unwrap().source, "D4RL hopper-medium-v2");
    c.kind = Kind::Expert;
    let e = recipe::plan(&c).unwrap().expert.unwrap();
    assert_eq!(e.probe.unwrap().target, 108.51);
    // --target-return belongs to the other rule; envs without scores are refused.
    c.target_return = Some(1000.0);
    let err = recipe::plan(&c).unwrap_err().to_string();
    assert!(
        err.contains("--target-return") && err.contains("--target-score"),
        "{err}"
    );

    // Probes are cached in the run's probes.jsonl under their settings: one line per
    // checkpoint, not probed again; a checkpoint whose file is gone competes by its cache.
    let cache = std::fs::read_to_string(run.join(recipe::PROBES_FILE)).unwrap();
    let with = |text: &str, settings: &str| text.lines().filter(|l| l.contains(settings)).count();
    // Seed 2 here, seed 0 for the command-line run above: three lines each, and one more
    // for the file collected above (its mean beside its probe).
    assert_eq!(
        with(&cache, "\"probe_steps\":400,\"seed\":2,"),
        4,
        "{cache}"
    );
    assert_eq!(with(&cache, "\"file\":{\"rows\":1200,"), 1, "{cache}");
    assert_eq!(cache.lines().count(), 7, "{cache}");
    std::fs::remove_file(run.join("ckpt_10.safetensors")).unwrap();
    let mut c = config("hopper", Kind::Medium, &out, Some(&run));
    c.selection = Selection::D4rl;
    c.probe_steps = 400;
    c.seed = 2;
    c.target_score = Some(scores[0]);
    assert_eq!(recipe::plan(&c).unwrap().medium.unwrap().eval.step, 5);
    c.target_score = Some(scores[1]);
    let err = recipe::plan(&c).unwrap_err().to_string();
    assert!(
        err.contains("no checkpoint file any more") && err.contains("step 10"),
        "{err}"
    );
    let listing = ok(reg(&[
        "make-dataset",
        "--env",
        "hopper",
        "--kind",
        "medium",
        "--select",
        "d4rl",
        "--probe-only",
        "--probe-steps",
        "400",
        "--steps",
        "1200",
        "--seed",
        "2",
        "--target-score",
        &scores[2].to_string(),
        "--sac-run",
        s(&run),
    ]));
    assert!(
        listing.contains("(gone; cached probe)") && listing.contains("ckpt_15"),
        "{listing}"
    );
    // The listing shows the file's mean beside the probe where a file of that length was
    // made (step 10's 1200 rows), '-' elsewhere.
    let row = |step: &str| {
        listing
            .lines()
            .find(|l| l.split_whitespace().next() == Some(step))
            .unwrap_or_else(|| panic!("no row for step {step}: {listing}"))
            .to_string()
    };
    assert!(
        !row("10").contains(" - ") && row("5").contains(" - "),
        "{listing}"
    );
    assert_eq!(
        std::fs::read_to_string(run.join(recipe::PROBES_FILE)).unwrap(),
        cache,
        "nothing probed twice"
    );
    // Other settings are other probes.
    c.probe_steps = 300;
    c.target_score = Some(scores[0]);
    recipe::plan(&c).unwrap();
    let cache = std::fs::read_to_string(run.join(recipe::PROBES_FILE)).unwrap();
    // ckpt_10 is gone: only the two checkpoints on disk are probed at 300 rows.
    assert_eq!(with(&cache, "\"probe_steps\":300,"), 2, "{cache}");

    let pm = dir.path().join("pm");
    pointmass_run(&pm, [1.0, 2.0, 3.0], false);
    let mut c = config("pointmass", Kind::Medium, &out, Some(&pm));
    c.selection = Selection::D4rl;
    let err = recipe::plan(&c).unwrap_err().to_string();
    assert!(
        err.contains("pointmass") && err.contains("third-of-expert"),
        "{err}"
    );
}

/// A tiny hopper SAC run (steps 5, 10, 15) whose probes are cached as promising normalized
/// scores 50, 52 and 47 (400 probe steps, seed 2), far above what its policies collect (about
/// 1): the cache's text.
fn probed_run(run: &Path) -> String {
    offline_run(run, "hopper");
    write_log(run, &[(5, 10.0), (10, 20.0), (15, 30.0)]);
    let cache: String = [(5, 50.0), (10, 52.0), (15, 47.0)]
        .iter()
        .map(|(step, score)| {
            format!(
                "{{\"step\":{step},\"probe_steps\":400,\"seed\":2,\"deterministic\":false,\"score\":{score},\"episodes\":20}}\n"
            )
        })
        .collect();
    std::fs::write(run.join(recipe::PROBES_FILE), &cache).unwrap();
    cache
}

/// `make-dataset --select d4rl` of a 600-row `kind` file from [`probed_run`]'s run, aiming at
/// a normalized 50 with the probes' settings.
fn make_d4rl(run: &Path, kind: &str, out: &Path, tolerance: &str) -> Output {
    reg(&[
        "make-dataset",
        "--env",
        "hopper",
        "--kind",
        kind,
        "--select",
        "d4rl",
        "--target-score",
        "50",
        "--probe-steps",
        "400",
        "--seed",
        "2",
        "--steps",
        "600",
        "--tolerance",
        tolerance,
        "--sac-run",
        s(run),
        "--out",
        s(out),
        "--quiet",
    ])
}

#[test]
fn a_file_outside_the_tolerance_is_removed_whatever_its_probe_said() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("hopper-sac");
    // Cached probes that promise far more than these tiny policies collect (about 1
    // normalized): the pick trusts them, the file's own mean does not.
    let cache = probed_run(&run);
    let make = |kind: &str, out: &Path, tolerance: &str| make_d4rl(&run, kind, out, tolerance);
    // Both halves of medium-expert are held to it; nothing is left behind. The medium half
    // comes from step 5 (its probe is the closest).
    let me = dir.path().join("hopper-medium-expert-v2.hdf5");
    fails(
        make("medium-expert", &me, "5"),
        &["removed", "probe gave 50.00"],
    );
    let left: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(
        left,
        vec![std::ffi::OsString::from("hopper-sac")],
        "{left:?}"
    );
    // Each refused file's mean is recorded beside its probe, and the candidate is ranked by
    // it from then on: the next pick is the next-closest probe (step 10, then step 15), not
    // the same file again.
    let out = dir.path().join("hopper-medium-v2.hdf5");
    fails(
        make("medium", &out, "5"),
        &[
            "hopper-medium-v2.hdf5",
            "removed",
            "from the target 50.0",
            "probe gave 52.00 over 20 episodes",
            "--tolerance",
        ],
    );
    assert!(!out.exists());
    fails(make("medium", &out, "5"), &["removed", "probe gave 47.00"]);
    let lines = std::fs::read_to_string(run.join(recipe::PROBES_FILE)).unwrap();
    assert!(lines.starts_with(&cache), "the probes were kept: {lines}");
    let files: Vec<(u64, f64)> = lines[cache.len()..]
        .lines()
        .map(|l| {
            let v: serde_json::Value = serde_json::from_str(l).unwrap();
            assert_eq!(v["file"]["rows"], 600, "{l}");
            assert_eq!(v["probe_steps"], 400, "{l}");
            (
                v["step"].as_u64().unwrap(),
                v["file"]["score"].as_f64().unwrap(),
            )
        })
        .collect();
    assert_eq!(
        files.iter().map(|f| f.0).collect::<Vec<_>>(),
        vec![5, 10, 15],
        "{lines}"
    );
    // With every candidate's file known, the pick fails before collecting anything, naming
    // the closest file's mean.
    let (closest_step, closest) = files
        .iter()
        .copied()
        .min_by(|a, b| (a.1 - 50.0).abs().total_cmp(&(b.1 - 50.0).abs()))
        .unwrap();
    fails(
        make("medium", &out, "5"),
        &[
            "no medium checkpoint within 5",
            &format!("(step {closest_step})"),
            &format!("600-row file {closest:.2}"),
        ],
    );
    assert_eq!(
        std::fs::read_to_string(run.join(recipe::PROBES_FILE)).unwrap(),
        lines,
        "nothing was collected"
    );
    // A tolerance that covers the file's mean keeps it: the same file as that checkpoint's
    // refused one (the collection is seeded), recorded again.
    ok(make("medium", &out, "60"));
    let mean = read(&out).summary().normalized.unwrap().mean;
    assert_eq!(mean, closest, "{lines}");
    assert!((mean - 50.0).abs() > 5.0, "{mean}");
}

/// Once a file is accepted, its checkpoint stays the pick, although a probe made since (or
/// known before) lies closer to the target than the file's own mean: the expert file made
/// again, or medium-expert's halves, are the files already made.
#[test]
fn an_accepted_file_fixes_the_pick() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("hopper-sac");
    // Step 5's probe is the closest to 50; its file (about 1 normalized) is accepted under a
    // tolerance of 60, and is then further from 50 than step 10's probe.
    probed_run(&run);
    let make = |kind: &str, out: &Path| ok(make_d4rl(&run, kind, out, "60"));
    let medium = dir.path().join("hopper-medium-v2.hdf5");
    make("medium", &medium);
    let m = read(&medium);
    assert_eq!(meta(&m, "recipe/medium/step"), "5");
    let mean = m.summary().normalized.unwrap().mean;
    assert!((mean - 50.0).abs() > (52.0 - 50.0), "{mean}");
    // Both halves of medium-expert come from step 5 again: it starts with the medium file
    // (up to that file's last episode end, where the stitching cuts it).
    let me = dir.path().join("hopper-medium-expert-v2.hdf5");
    make("medium-expert", &me);
    let both = read(&me);
    assert_eq!(meta(&both, "recipe/medium/step"), "5");
    assert_eq!(meta(&both, "recipe/expert/step"), "5");
    let w = m.obs_dim;
    let cut = (0..m.terminals.len())
        .rev()
        .find(|&i| m.terminals[i] || m.timeouts.as_ref().is_some_and(|t| t[i]))
        .unwrap()
        + 1;
    assert!(cut > 100, "{cut}");
    assert!(
        both.observations[..cut * w] == m.observations[..cut * w],
        "medium-expert starts with the medium file"
    );
}
