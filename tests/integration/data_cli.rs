//! `reg dataset info|concat` and `reg collect` through the binary on good files: their
//! statistics, D4RL's beside them, and outputs that never overwrite an input or an existing
//! file. Malformed files are data_malformed's.

use ndarray::Array2;
use std::path::{Path, PathBuf};
use std::process::Output;

use crate::train_support::hdf5_guard;

fn reg(args: &[&str]) -> Output {
    crate::train_support::reg_output(args)
}

fn fixture(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name)
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).to_string()
}

#[test]
fn info_prints_fixture_statistics_text_and_json() {
    let file = fixture("hopper_medium-v2.hdf5");
    let o = reg(&["dataset", "info", file.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = String::from_utf8_lossy(&o.stdout);
    for line in [
        "rows          300",
        "transitions   298",
        "episodes      3",
        "env           hopper",
        "normalized",
        "per row       81.561 (normalized 3.13)",
        // Named as D4RL's file: its published statistics beside the file's own.
        "D4RL's file   hopper-medium-v2: 2187 episodes (999906 rows in complete ones), normalized min 10.3  mean 44.3  max 99.6",
    ] {
        assert!(out.contains(line), "{line:?} missing in:\n{out}");
    }
    let o = reg(&[
        "dataset",
        "info",
        file.to_str().unwrap(),
        "--json",
        "--preprocess",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["rows"], 300);
    assert_eq!(v["transitions"], 298);
    assert_eq!(v["episodes"], 3);
    assert_eq!(v["timeouts"], 1);
    assert_eq!(v["metadata"]["metadata/algorithm"], "SAC");
    assert_eq!(v["d4rl"]["name"], "hopper-medium-v2");
    assert_eq!(v["d4rl"]["episodes"], 2187);
    assert_eq!(v["d4rl"]["score_mean"], 44.32);
    assert_eq!(v["preprocessing"]["kind"], "Locomotion");
    let (lo, hi) = (
        v["return_min"].as_f64().unwrap(),
        v["return_max"].as_f64().unwrap(),
    );
    let scale = v["preprocessing"]["report"]["reward_scale"]
        .as_f64()
        .unwrap();
    assert!((scale - 1000.0 / (hi - lo)).abs() < 1e-9);
    // Beside it, the scale D4RL's own hopper-medium-v2 gets (returns 315.9..3222.4, S1), and
    // how many times that this file's is: what Table 2's α means against these rewards.
    let d4rl = &v["preprocessing"]["d4rl_reward_scale"];
    assert_eq!(d4rl["dataset"], "hopper-medium-v2");
    let d4rl_scale = d4rl["reward_scale"].as_f64().unwrap();
    assert!((d4rl_scale - 1000.0 / (3222.4 - 315.9)).abs() < 1e-12);
    assert!((d4rl["ratio"].as_f64().unwrap() - scale / d4rl_scale).abs() < 1e-12);
    let text = String::from_utf8_lossy(
        &reg(&["dataset", "info", file.to_str().unwrap(), "--preprocess"]).stdout,
    )
    .into_owned();
    assert!(
        text.contains(&format!(
            "D4RL's scale  hopper-medium-v2: rewards x 0.344056 (returns 315.9..3222.4); this file's is {:.2} times that",
            scale / d4rl_scale
        )),
        "{text}"
    );
    // Between the episode mean and the best episode: the longest episode is the best here.
    let per_row = v["return_per_transition_mean"].as_f64().unwrap();
    let mean = v["return_mean"].as_f64().unwrap();
    assert!(mean < per_row && per_row < hi, "{mean} {per_row} {hi}");
    assert!(v["normalized"]["per_transition_mean"].as_f64().unwrap() > 0.0);
    // The scaled rewards below Table 2's α for hopper-medium (0.8), counted over the
    // training transitions the library builds; `--alpha` overrides the preset.
    let raw = {
        let _g = crate::train_support::hdf5_guard();
        reg::data::load_training_data(&file, None).unwrap()
    };
    let count = |a: f64| {
        let r = &raw.transitions.rewards;
        r.iter().filter(|&&x| (x as f64) < a).count() as f64 / r.len() as f64
    };
    let below = &v["preprocessing"]["rewards_below_alpha"];
    assert_eq!(below["alpha"], 0.8);
    assert!((below["fraction"].as_f64().unwrap() - count(0.8)).abs() < 1e-12);
    assert!(
        count(0.8) > 0.0 && count(0.8) < 1.0,
        "the fixture tells the two apart"
    );
    // `dataset info FILE --preprocess EXTRA...`.
    let preprocess = |extra: &[&str]| {
        let mut args = vec!["dataset", "info", file.to_str().unwrap(), "--preprocess"];
        args.extend_from_slice(extra);
        reg(&args)
    };
    let o = preprocess(&["--json", "--alpha", "2.5"]);
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let below = &v["preprocessing"]["rewards_below_alpha"];
    assert_eq!(below["alpha"], 2.5);
    assert!((below["fraction"].as_f64().unwrap() - count(2.5)).abs() < 1e-12);
    // `--reward-scale d4rl`, as `reg train` takes it: the rewards at D4RL's factor, compared
    // with α there (the ratio to D4RL's then 1).
    let o = preprocess(&["--json", "--reward-scale", "d4rl"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let p = &v["preprocessing"];
    assert_eq!(p["report"]["reward_scale"].as_f64().unwrap(), d4rl_scale);
    assert!((p["d4rl_reward_scale"]["ratio"].as_f64().unwrap() - 1.0).abs() < 1e-12);
    let at_d4rl = raw
        .transitions
        .rewards
        .iter()
        .filter(|&&x| (x as f64) * d4rl_scale / scale < 0.8)
        .count() as f64
        / raw.transitions.rewards.len() as f64;
    let fraction = p["rewards_below_alpha"]["fraction"].as_f64().unwrap();
    assert!((fraction - at_d4rl).abs() < 0.01, "{fraction} {at_d4rl}");
    assert_ne!(
        fraction,
        count(0.8),
        "the fixture tells the two scales apart"
    );
    let o = preprocess(&["--reward-scale", "-3"]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("--reward-scale"), "{}", stderr(&o));
}

#[test]
fn concat_stitches_medium_and_replay_fixtures() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("hopper-medium-expert-v2.hdf5");
    let (a, b) = (
        fixture("hopper_medium-v2.hdf5"),
        fixture("hopper_medium_replay-v2.hdf5"),
    );
    let o = reg(&[
        "dataset",
        "concat",
        a.to_str().unwrap(),
        b.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = reg(&["dataset", "info", out.to_str().unwrap(), "--json"]);
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    // A's last episode end is the timeout at row 219: 220 rows of A, then B's 250.
    assert_eq!(v["rows"], 470);
    assert_eq!(v["terminals"], 2);
    assert_eq!(v["timeouts"], 2);
    assert_eq!(v["has_next_observations"], true);
}

#[test]
fn collect_then_info() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("walker2d-random.hdf5");
    let o = reg(&[
        "collect",
        "--env",
        "walker2d",
        "--steps",
        "500",
        "--seed",
        "2",
        "--noise",
        "0.1",
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(String::from_utf8_lossy(&o.stdout).contains("500 steps"));
    let names: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(
        names,
        vec![std::ffi::OsString::from("walker2d-random.hdf5")],
        "no .partial left"
    );
    let o = reg(&["dataset", "info", out.to_str().unwrap(), "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["rows"], 500);
    assert_eq!(v["env"], "walker2d");
    assert_eq!(v["metadata"]["metadata/noise"], "0.1");

    let o = reg(&[
        "collect",
        "--env",
        "walker2d",
        "--steps",
        "5",
        "--policy",
        "nope.safetensors",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("nope.safetensors"), "{}", stderr(&o));
    let o = reg(&[
        "collect",
        "--env",
        "hoper",
        "--steps",
        "5",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(
        stderr(&o).contains("hopper"),
        "suggests the close name: {}",
        stderr(&o)
    );
}

#[test]
fn collect_with_a_trained_checkpoint() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    let fixture = fixture("hopper_medium-v2.hdf5");
    let o = reg(&[
        "train",
        "--dataset",
        fixture.to_str().unwrap(),
        "--out",
        run.to_str().unwrap(),
        "--algo",
        "bc",
        "--steps",
        "5",
        "--batch",
        "16",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let ckpt = run.join("final.safetensors");
    let out = dir.path().join("hopper-bc.hdf5");
    let o = reg(&[
        "collect",
        "--env",
        "hopper",
        "--policy",
        ckpt.to_str().unwrap(),
        "--steps",
        "200",
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = reg(&["dataset", "info", out.to_str().unwrap(), "--json"]);
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["rows"], 200);
    assert_eq!(v["metadata"]["metadata/algorithm"], "bc");
    // A checkpoint for another env is refused naming both envs.
    let o = reg(&[
        "collect",
        "--env",
        "walker2d",
        "--policy",
        ckpt.to_str().unwrap(),
        "--steps",
        "5",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(
        stderr(&o).contains("was trained for env hopper, not walker2d"),
        "{}",
        stderr(&o)
    );
    // So is one for another env of the same widths (Gymnasium's hopper-v5), as reg-eval does.
    let o = reg(&[
        "collect",
        "--env",
        "hopper-v5",
        "--policy",
        ckpt.to_str().unwrap(),
        "--steps",
        "5",
        "--out",
        dir.path().join("v5.hdf5").to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("was trained for env hopper, not hopper-v5"),
        "{}",
        stderr(&o)
    );
    assert!(!dir.path().join("v5.hdf5").exists());
}

/// No command replaces an existing file unless told to (`--force`), and none ever writes
/// onto its own input; a missing output folder is created.
#[test]
fn outputs_are_never_overwritten_silently() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("new/folder/hopper-random.hdf5");
    let out_s = out.to_str().unwrap();
    let collect = |extra: &[&str]| {
        let args = [
            &[
                "collect", "--env", "hopper", "--steps", "60", "--out", out_s, "--quiet",
            ][..],
            extra,
        ]
        .concat();
        reg(&args)
    };
    let o = collect(&[]);
    assert!(o.status.success(), "{}", stderr(&o));
    let before = std::fs::read(&out).unwrap();
    let o = collect(&["--seed", "5"]);
    assert!(!o.status.success());
    assert!(
        stderr(&o).contains("exists; pass --force"),
        "{}",
        stderr(&o)
    );
    assert_eq!(
        std::fs::read(&out).unwrap(),
        before,
        "the file was left alone"
    );
    let o = collect(&["--seed", "5", "--force"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_ne!(std::fs::read(&out).unwrap(), before);

    // concat onto one of its inputs: refused even with --force (under another spelling too).
    let fixture_copy = dir.path().join("medium.hdf5");
    std::fs::copy(fixture("hopper_medium-v2.hdf5"), &fixture_copy).unwrap();
    let via_dots = dir.path().join("new/../medium.hdf5");
    for target in [fixture_copy.clone(), via_dots] {
        let o = reg(&[
            "dataset",
            "concat",
            fixture_copy.to_str().unwrap(),
            out_s,
            "--out",
            target.to_str().unwrap(),
            "--force",
        ]);
        assert!(!o.status.success());
        assert!(stderr(&o).contains("is also an input"), "{}", stderr(&o));
    }
    // ...and onto another existing file only with --force.
    let other = dir.path().join("other.hdf5");
    std::fs::write(&other, b"keep me").unwrap();
    let concat = |extra: &[&str]| {
        let args = [
            &[
                "dataset",
                "concat",
                fixture_copy.to_str().unwrap(),
                out_s,
                "--out",
                other.to_str().unwrap(),
            ][..],
            extra,
        ]
        .concat();
        reg(&args)
    };
    let o = concat(&[]);
    assert!(
        !o.status.success() && stderr(&o).contains("--force"),
        "{}",
        stderr(&o)
    );
    assert_eq!(std::fs::read(&other).unwrap(), b"keep me");
    assert!(concat(&["--force"]).status.success());

    // make-dataset checks before its work.
    let make = |out: &Path| {
        reg(&[
            "make-dataset",
            "--env",
            "hopper",
            "--kind",
            "random",
            "--steps",
            "10",
            "--quiet",
            "--out",
            out.to_str().unwrap(),
        ])
    };
    let o = make(&other);
    assert!(
        !o.status.success() && stderr(&o).contains("exists; pass --force"),
        "{}",
        stderr(&o)
    );
    // ...and refuses an --out named as another D4RL dataset (reg train would take that
    // name's Table 2 preset), where a name of the user's own is theirs to choose.
    let misnamed = dir.path().join("hopper-medium-v2.hdf5");
    let o = make(&misnamed);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("named as D4RL's hopper-medium, but this makes hopper-random"),
        "{}",
        stderr(&o)
    );
    assert!(!misnamed.exists());
    let own = dir.path().join("my-hopper-data.hdf5");
    let o = make(&own);
    assert!(o.status.success(), "{}", stderr(&o));
}

/// The flip count reads infos/qpos after a read that left the infos on disk: an ant turned
/// over (quaternion (0, 1, 0, 0)) at row 10 of the fixture, before its first reward at row
/// 50, is counted.
#[test]
fn info_counts_an_antmaze_episode_whose_ant_turned_over() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("antmaze-umaze-v2.hdf5");
    std::fs::copy(fixture("antmaze_umaze-v2.hdf5"), &path).unwrap();
    {
        let _g = hdf5_guard();
        let f = hdf5::File::open_rw(&path).unwrap();
        let ds = f.dataset("infos/qpos").unwrap();
        let mut qpos: Array2<f64> = ds.read_2d().unwrap();
        for (j, q) in [0.0, 1.0, 0.0, 0.0].into_iter().enumerate() {
            qpos[[10, 3 + j]] = q;
        }
        ds.write(&qpos).unwrap();
        f.close().unwrap();
    }
    let o = reg(&["dataset", "info", path.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = String::from_utf8_lossy(&o.stdout);
    let line = "1 (50.0 %) with the ant upside down at some step (infos/qpos), 1 of them before reaching the goal";
    assert!(out.contains(line), "{line:?} missing in:\n{out}");
}

/// `reg collect` and `reg dataset info` count a file's episodes the same way: the ended ones
/// and the one the end of the file cuts.
#[test]
fn collect_and_info_agree_on_the_episode_count() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("hopper-random-v2.hdf5");
    let o = reg(&[
        "collect",
        "--env",
        "hopper",
        "--policy",
        "random",
        "--steps",
        "1000",
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let said = String::from_utf8_lossy(&o.stdout).to_string();
    let o = reg(&["dataset", "info", out.to_str().unwrap(), "--json"]);
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let episodes = v["episodes"].as_u64().unwrap();
    assert!(
        said.contains(&format!("1000 steps, {episodes} episodes (")),
        "{said} vs {episodes}"
    );
    assert!(said.contains("1 cut at the end after"), "{said}");
}

/// Same widths are not the same robot: walker2d and halfcheetah data (both 17/6) are not
/// stitched; a stitched file records its env.
#[test]
fn concat_refuses_data_of_different_envs() {
    let dir = tempfile::tempdir().unwrap();
    let path = |n: &str| dir.path().join(n).to_str().unwrap().to_string();
    for env in ["walker2d", "halfcheetah"] {
        let out = path(&format!("{env}-random-v2.hdf5"));
        let o = reg(&[
            "collect", "--env", env, "--policy", "random", "--steps", "300", "--out", &out,
            "--quiet",
        ]);
        assert!(o.status.success(), "{}", stderr(&o));
    }
    let (w, h, out) = (
        path("walker2d-random-v2.hdf5"),
        path("halfcheetah-random-v2.hdf5"),
        path("mixed.hdf5"),
    );
    let o = reg(&["dataset", "concat", &w, &h, "--out", &out]);
    assert!(!o.status.success());
    let e = stderr(&o);
    assert!(
        e.contains("the first is walker2d data, the second halfcheetah"),
        "{e}"
    );
    assert!(!Path::new(&out).exists());
    let both = path("stitched.hdf5");
    let o = reg(&["dataset", "concat", &w, &w, "--out", &both]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = reg(&["dataset", "info", &both, "--json"]);
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["metadata"]["metadata/env"], "walker2d");
    assert_eq!(v["env"], "walker2d");
}

/// Output into a closed pipe (`reg dataset info F | head`) ends `reg` quietly with 141, as
/// Unix tools end, not with Rust's "failed printing to stdout" panic.
#[test]
fn a_closed_stdout_ends_the_command_quietly() {
    let (reader, writer) = std::io::pipe().unwrap();
    drop(reader);
    let o = crate::train_support::output(
        std::process::Command::new(env!("CARGO_BIN_EXE_reg"))
            .args(["dataset", "info"])
            .arg(fixture("hopper_medium-v2.hdf5")),
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let mut child = crate::train_support::spawn(
        std::process::Command::new(env!("CARGO_BIN_EXE_reg"))
            .args(["dataset", "info"])
            .arg(fixture("hopper_medium-v2.hdf5"))
            .stdout(writer)
            .stderr(std::process::Stdio::piped()),
    );
    let status = child.wait().unwrap();
    let mut err = String::new();
    std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut err).unwrap();
    assert_eq!(status.code(), Some(reg::cli::BROKEN_PIPE_EXIT), "{err}");
    assert!(!err.contains("panicked"), "{err}");
}
