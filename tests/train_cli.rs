//! `reg train` end to end on a D4RL-layout file written by the project's own collector:
//! preset errors, a short BC and REG run, resume, and `reg-eval` on the result.

use reg::data::collect::{collect, CollectConfig};
use reg::policy::RandomPolicy;
use std::path::Path;
use std::process::{Command, Output};

fn reg(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_reg"))
        .args(args)
        .env("RAYON_NUM_THREADS", "2")
        .output()
        .unwrap()
}

fn text(o: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

fn hopper_random(dir: &Path) -> std::path::PathBuf {
    let path = dir.join("hopper-random-v2.hdf5");
    let mut env = reg::envs::make("hopper").unwrap();
    let cfg = CollectConfig {
        steps: Some(1500),
        episodes: None,
        seed: 0,
        noise: 0.0,
        algorithm: "random".into(),
        deterministic: false,
    };
    collect(
        env.as_mut(),
        &RandomPolicy::new(11, 3),
        &cfg,
        &path,
        &mut |_| {},
    )
    .unwrap();
    path
}

#[test]
fn reg_train_runs_resumes_and_evaluates() {
    let dir = tempfile::tempdir().unwrap();
    let data = hopper_random(dir.path());
    let data = data.to_str().unwrap();
    let run = dir.path().join("run");
    let run_s = run.to_str().unwrap();
    let common = [
        "train",
        "--dataset",
        data,
        "--steps",
        "20",
        "--batch",
        "32",
        "--log-every",
        "5",
        "--eval-every",
        "10",
        "--eval-episodes",
        "2",
        "--checkpoint-every",
        "10",
        "--quiet",
    ];

    // hopper-random has no Table-2 preset: REG needs --alpha/--lambda.
    let out = reg(&[&common[..], &["--out", run_s]].concat());
    assert!(!out.status.success());
    assert!(text(&out).contains("--alpha"), "{}", text(&out));

    let out = reg(&[
        &common[..],
        &["--alpha", "0.5", "--lambda", "0.2", "--out", run_s],
    ]
    .concat());
    assert!(out.status.success(), "{}", text(&out));
    assert!(text(&out).contains("normalized score"), "{}", text(&out));
    let ckpt = run.join("final.safetensors");
    assert!(ckpt.is_file() && run.join("ckpt_10.safetensors").is_file());
    let log = std::fs::read_to_string(run.join("log.jsonl")).unwrap();
    assert_eq!(
        log.lines()
            .filter(|l| l.contains("\"kind\":\"train\""))
            .count(),
        4
    );
    assert_eq!(
        log.lines()
            .filter(|l| l.contains("\"kind\":\"eval\""))
            .count(),
        2
    );

    // Starting again into the same directory is refused; --resume of a finished run is a no-op.
    let out = reg(&[
        &common[..],
        &["--alpha", "0.5", "--lambda", "0.2", "--out", run_s],
    ]
    .concat());
    assert!(!out.status.success());
    assert!(text(&out).contains("--resume"), "{}", text(&out));
    let out = reg(&[
        "train",
        "--dataset",
        data,
        "--resume",
        "--quiet",
        "--out",
        run_s,
    ]);
    assert!(out.status.success(), "{}", text(&out));
    // Different hyperparameters on resume are refused, naming the field.
    std::fs::remove_file(&ckpt).unwrap();
    let out = reg(&[
        "train",
        "--dataset",
        data,
        "--resume",
        "--quiet",
        "--lambda",
        "0.3",
        "--out",
        run_s,
    ]);
    assert!(!out.status.success());
    assert!(text(&out).contains("lambda"), "{}", text(&out));
    let out = reg(&[
        "train",
        "--dataset",
        data,
        "--resume",
        "--quiet",
        "--out",
        run_s,
    ]);
    assert!(out.status.success(), "{}", text(&out));
    assert!(
        text(&out).contains("resumed from step 10"),
        "{}",
        text(&out)
    );

    let out = Command::new(env!("CARGO_BIN_EXE_reg-eval"))
        .args([
            "--env",
            "hopper-random-v2",
            "--ckpt",
            ckpt.to_str().unwrap(),
            "--episodes",
            "2",
            "--json",
        ])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(v["score_mean"].as_f64().is_some());

    // BC needs no preset.
    let bc = dir.path().join("bc");
    let out = reg(&[
        &common[..],
        &["--algo", "bc", "--out", bc.to_str().unwrap()],
    ]
    .concat());
    assert!(out.status.success(), "{}", text(&out));
    let cfg = std::fs::read_to_string(bc.join("config.json")).unwrap();
    assert!(cfg.contains("\"algo\": \"bc\""), "{cfg}");
}
