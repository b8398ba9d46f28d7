//! D4RL score normalization: the reference table, name resolution, and `reg score`.

use reg::envs::score::{self, ScoreError, REFERENCE_RETURNS};
use std::process::Command;

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-9 * b.abs().max(1.0)
}

#[test]
fn reference_min_is_zero_and_max_is_hundred_for_every_name() {
    let mut total = 0;
    for row in &REFERENCE_RETURNS {
        for name in score::covered_names(row) {
            let refs = score::reference_returns(&name).unwrap();
            assert_eq!(refs, *row, "{name}");
            assert!(
                close(score::normalized_score(&name, row.min).unwrap(), 0.0),
                "{name}"
            );
            assert!(
                close(score::normalized_score(&name, row.max).unwrap(), 100.0),
                "{name}"
            );
            total += 1;
        }
    }
    // 4 envs × (1 + 6 datasets × 4 spellings) + 32 AntMaze names.
    assert_eq!(total, 4 * 25 + 32);
}

#[test]
fn d4rl_reference_values() {
    let cases = [
        ("hopper-medium-v2", -20.272305, 3234.3),
        ("halfcheetah-medium-expert-v2", -280.178953, 12135.0),
        ("walker2d-full-replay-v2", 1.629008, 4592.3),
        ("ant-random-v0", -325.6, 3879.7),
        ("antmaze-large-diverse-v2", 0.0, 1.0),
        ("antmaze-umaze-v0", 0.0, 1.0),
    ];
    for (name, min, max) in cases {
        let refs = score::reference_returns(name).unwrap();
        assert_eq!((refs.min, refs.max), (min, max), "{name}");
    }
    // Known pairs: return → normalized score (100·(R − min)/(max − min) evaluated independently in Python).
    let pairs = [
        ("hopper-medium-v2", 1600.0, 49.784492),
        ("hopper", 3234.3, 100.0),
        ("halfcheetah-medium-v2", 5000.0, 42.530027),
        ("walker2d-medium-replay-v2", 3000.0, 65.314439),
        ("ant-expert-v2", 4000.0, 102.860676),
        ("antmaze-umaze-v2", 0.7, 70.0),
        ("antmaze-medium-play-v2", 1.0, 100.0),
    ];
    for (name, ret, want) in pairs {
        let got = score::normalized_score(name, ret).unwrap();
        assert!(
            (got - want).abs() < 1e-4,
            "{name}: {ret} -> {got}, want {want}"
        );
        let refs = score::reference_returns(name).unwrap();
        assert!(close(refs.unnormalize(got), ret), "{name} inverse");
    }
}

#[test]
fn names_are_read_like_the_registry() {
    for (name, env) in [
        ("Hopper-Medium-v2", "hopper"),
        ("hopper_medium-v2.hdf5", "hopper"),
        ("/data/d4rl/walker2d_medium_replay-v2.hdf5", "walker2d"),
        ("halfcheetah-expert", "halfcheetah"),
        ("ant", "ant"),
        ("antmaze-medium", "antmaze"),
        (
            "Ant_maze_hardest-maze_noisy_multistart_True_multigoal_False_sparse_fixed.hdf5",
            "antmaze",
        ),
        (
            "Ant_maze_u-maze_noisy_multistart_False_multigoal_False_sparse.hdf5",
            "antmaze",
        ),
    ] {
        assert_eq!(score::reference_returns(name).unwrap().env, env, "{name}");
    }
}

#[test]
fn unknown_names_and_bad_returns_are_rejected() {
    match score::reference_returns("hoper-medium-v2") {
        Err(ScoreError::Unknown { close, .. }) => {
            assert!(close.contains(&"hopper-medium-v2".to_string()), "{close:?}")
        }
        other => panic!("{other:?}"),
    }
    for name in [
        "maze2d-umaze-v1",
        "hopper-medium-v3",
        "humanoid",
        "antmaze-umaze-play-v2",
        "",
    ] {
        assert!(score::reference_returns(name).is_err(), "{name}");
    }
    assert!(matches!(
        score::normalized_score("hopper", f64::NAN),
        Err(ScoreError::NonFinite(_))
    ));
}

fn reg(args: &[&str]) -> std::process::Output {
    crate::train_support::output(
        Command::new(env!("CARGO_BIN_EXE_reg"))
            .arg("score")
            .args(args),
    )
}

#[test]
fn reg_score_prints_the_normalized_score() {
    let out = reg(&["--env", "hopper-medium-v2", "--return", "1600"]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains("hopper-medium-v2: return 1600 -> normalized score 49.784"),
        "{stdout}"
    );
    // Negative returns are numbers, not flags; several returns give a mean.
    let out = reg(&["--env", "walker2d", "--return", "-20", "1.629008", "4592.3"]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains("return -20 -> normalized score -0.471"),
        "{stdout}"
    );
    assert!(stdout.contains("mean normalized score 33.176"), "{stdout}");
}

#[test]
fn reg_score_json() {
    let out = reg(&[
        "--env",
        "antmaze-large-play-v2",
        "--return",
        "1",
        "0",
        "--return",
        "1",
        "--json",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["env"], "antmaze-large-play-v2");
    assert_eq!(v["ref_min_score"], 0.0);
    assert_eq!(v["ref_max_score"], 1.0);
    assert_eq!(
        v["normalized_scores"],
        serde_json::json!([100.0, 0.0, 100.0])
    );
    let mean = v["normalized_score"].as_f64().unwrap();
    assert!((mean - 200.0 / 3.0).abs() < 1e-9);
}

#[test]
fn reg_score_unknown_env_fails_with_suggestions() {
    let out = reg(&["--env", "antmaze-larg-play-v2", "--return", "1"]);
    assert!(!out.status.success());
    assert_eq!(out.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("antmaze-large-play-v2"), "{stderr}");
    assert!(out.stdout.is_empty());
    // A missing or non-numeric return is a usage error.
    assert!(!reg(&["--env", "hopper"]).status.success());
    assert!(!reg(&["--env", "hopper", "--return", "abc"])
        .status
        .success());
    assert!(!reg(&["--env", "hopper", "--return", "nan"])
        .status
        .success());
}
