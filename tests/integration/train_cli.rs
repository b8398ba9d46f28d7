//! `reg train` end to end on a D4RL-layout file written by the project's own collector:
//! preset errors, a short BC and REG run, resume, and `reg-eval` on the result.

use reg::data::collect::{collect, CollectConfig};
use reg::policy::RandomPolicy;
use std::path::Path;
use std::process::{Command, Output};

fn reg(args: &[&str]) -> Output {
    crate::train_support::reg_output(args)
}

fn text(o: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

/// `reg train --dataset DATASET --quiet --out OUT ARGS...`.
fn train_quietly(dataset: &Path, out: &Path, args: &[&str]) -> Output {
    let head = [
        "train",
        "--dataset",
        dataset.to_str().unwrap(),
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ];
    reg(&[&head[..], args].concat())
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
    let _g = crate::train_support::hdf5_guard();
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
    // dataset.json notes the file, that reg's collector made it, and the transitions' hash
    // that the checkpoints carry.
    let note = reg::run::RunDir::new(&run)
        .read_dataset_note()
        .unwrap()
        .expect("dataset.json");
    assert_eq!(note.origin.path, data);
    assert_eq!(
        note.origin.generated_by.as_deref(),
        Some(concat!("reg ", env!("CARGO_PKG_VERSION"), " collect"))
    );
    assert_eq!(note.transitions, 1499);
    let ck = reg::algo::checkpoint::load_checkpoint(&ckpt, &candle_core::Device::Cpu).unwrap();
    assert_eq!(ck.info.dataset_sha256, note.transitions_sha256);
    let log = std::fs::read_to_string(run.join("log.jsonl")).unwrap();
    assert_eq!(
        log.lines()
            .filter(|l| l.contains("\"kind\":\"train\""))
            .count(),
        4
    );
    // The untrained policy at step 0, then every --eval-every steps and at the end.
    let eval_steps: Vec<u64> = log
        .lines()
        .filter(|l| l.contains("\"kind\":\"eval\""))
        .map(|l| {
            serde_json::from_str::<serde_json::Value>(l).unwrap()["step"]
                .as_u64()
                .unwrap()
        })
        .collect();
    assert_eq!(eval_steps.len(), 3, "{eval_steps:?}");
    assert_eq!(eval_steps[0], 0);
    // Every line carries the wall-clock time it was written, in order.
    let times: Vec<f64> = log
        .lines()
        .map(|l| {
            serde_json::from_str::<serde_json::Value>(l).unwrap()["unix_time"]
                .as_f64()
                .unwrap()
        })
        .collect();
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_secs_f64();
    assert!(
        times.windows(2).all(|w| w[0] <= w[1]) && now - times[0] < 600.0,
        "{times:?}"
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

    let out = crate::train_support::output(Command::new(env!("CARGO_BIN_EXE_reg-eval")).args([
        "--env",
        "hopper-random-v2",
        "--ckpt",
        ckpt.to_str().unwrap(),
        "--episodes",
        "2",
        "--json",
    ]));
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

/// IQL trains at the official implementation's settings, REG at the paper's; a run shorter
/// than 1M steps evaluates every 5k steps unless told otherwise, each evaluation from its own
/// start states. All of it lands in config.json.
#[test]
fn defaults_by_algorithm_and_run_length_land_in_config_json() {
    let dir = tempfile::tempdir().unwrap();
    let data = hopper_random(dir.path());
    let config_of = |algo: &str, extra: &[&str]| -> serde_json::Value {
        let out = dir.path().join(algo);
        let args = [
            &["--algo", algo, "--steps", "4", "--eval-episodes", "1"][..],
            extra,
        ]
        .concat();
        let o = train_quietly(&data, &out, &args);
        assert!(o.status.success(), "{}", text(&o));
        serde_json::from_str(&std::fs::read_to_string(out.join("config.json")).unwrap()).unwrap()
    };
    let iql = config_of("iql", &[]);
    for key in ["lr_policy", "lr_value", "lr_critic"] {
        assert_eq!(iql[key], 3e-4, "{key}");
    }
    assert_eq!(
        (&iql["batch_size"], &iql["expectile"], &iql["beta"]),
        (&256.into(), &0.7.into(), &3.0.into())
    );
    assert_eq!(iql["eval_every"], 5000);
    assert_eq!(iql["eval_seeds"], "per-step");
    let reg_run = config_of("reg", &["--alpha", "0.5", "--lambda", "0.1"]);
    assert_eq!(
        (&reg_run["lr_policy"], &reg_run["batch_size"]),
        (&2e-4.into(), &512.into())
    );
    // An explicit interval wins.
    let bc = config_of("bc", &["--eval-every", "2"]);
    assert_eq!(bc["eval_every"], 2);
}

/// A file named as one of D4RL's whose rewards are scaled far from how D4RL's own file is
/// gets a note from the value-based algorithms (their α and β were set against D4RL's
/// scaling), none from BC. Random hopper episodes span a few dozen return where D4RL's
/// hopper-medium-v2 spans 315.9..3222.4.
#[test]
fn a_reward_scale_far_from_d4rls_is_noted() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("hopper-medium-v2.hdf5");
    std::fs::rename(hopper_random(dir.path()), &data).unwrap();
    let run = |algo: &str| {
        let out = dir.path().join(algo);
        let o = train_quietly(
            &data,
            &out,
            &["--algo", algo, "--steps", "2", "--eval-episodes", "0"],
        );
        assert!(o.status.success(), "{}", text(&o));
        String::from_utf8_lossy(&o.stderr).into_owned()
    };
    let note = "times what D4RL's hopper-medium-v2 gets (its episode returns span 315.9..3222.4";
    for algo in ["reg", "iql"] {
        let err = run(algo);
        assert!(
            err.contains(note) && err.contains("alpha /"),
            "{algo}: {err}"
        );
    }
    assert!(!run("bc").contains("note:"));
}

/// REG gets a note when so many of a locomotion file's scaled rewards lie below its α that
/// its critic can value a fall above going on (40 % or more, on a file with terminals): all
/// of random hopper's rewards lie below α 1000 and none below 0.5. AntMaze's rewards (r − 1)
/// all lie below α by design, with the goal as the terminal: no note there.
#[test]
fn a_large_share_of_rewards_below_alpha_is_noted_for_reg() {
    let dir = tempfile::tempdir().unwrap();
    let data = hopper_random(dir.path());
    let run = |data: &Path, out: &str, extra: &[&str]| {
        let args = [
            &["--steps", "2", "--batch-size", "64", "--eval-episodes", "0"][..],
            extra,
        ]
        .concat();
        let o = train_quietly(data, &dir.path().join(out), &args);
        assert!(o.status.success(), "{}", text(&o));
        String::from_utf8_lossy(&o.stderr).into_owned()
    };
    let note = "of the scaled rewards lie below alpha";
    let err = run(&data, "high", &["--alpha", "1000", "--lambda", "0.1"]);
    assert!(
        err.contains(&format!(
            "note: 100.0 % {note} 1000 and episodes end in falls"
        )),
        "{err}"
    );
    let err = run(&data, "low", &["--alpha", "0.5", "--lambda", "0.1"]);
    assert!(!err.contains(note), "{err}");
    let antmaze = crate::common::fixture_path("antmaze_umaze-v2.hdf5");
    let err = run(&antmaze, "antmaze", &[]);
    assert!(!err.contains(note), "{err}");
}

/// `--reward-scale d4rl` trains on the factor D4RL's file of the same name gets: the same
/// run as that factor given as a number, another one than the file's own rule; it is kept in
/// config.json, a resume may not change it, and a name D4RL's statistics do not know is
/// refused, naming the flag and the file.
#[test]
fn the_reward_scale_can_be_d4rls_or_a_number() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("hopper-medium-v2.hdf5");
    std::fs::rename(hopper_random(dir.path()), &data).unwrap();
    let train = |dataset: &Path, out: &str, extra: &[&str]| {
        let out = dir.path().join(out);
        let head = ["--steps", "3", "--log-every", "1", "--eval-episodes", "0"];
        (
            train_quietly(dataset, &out, &[&head[..], extra].concat()),
            out,
        )
    };
    let losses = |run: &Path| -> Vec<(f64, f64)> {
        std::fs::read_to_string(run.join("log.jsonl"))
            .unwrap()
            .lines()
            .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap())
            .filter(|v| v["kind"] == "train")
            .map(|v| {
                let f = |k: &str| v[k].as_f64().unwrap();
                (f("critic_loss"), f("value_loss"))
            })
            .collect()
    };
    let d4rl = reg::data::d4rl::stats("hopper-medium-v2")
        .and_then(|s| s.reward_scale())
        .unwrap()
        .to_string();
    let (o, file_run) = train(&data, "file", &[]);
    assert!(o.status.success(), "{}", text(&o));
    let (o, d4rl_run) = train(&data, "d4rl", &["--reward-scale", "d4rl"]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(text(&o).contains("--reward-scale d4rl"), "{}", text(&o));
    let (o, number_run) = train(&data, "number", &["--reward-scale", &d4rl]);
    assert!(o.status.success(), "{}", text(&o));
    assert_eq!(losses(&d4rl_run).len(), 3);
    assert_eq!(losses(&d4rl_run), losses(&number_run));
    assert_ne!(losses(&d4rl_run), losses(&file_run));
    assert_eq!(config_json(&d4rl_run)["reward_scale"], "d4rl");
    assert_eq!(config_json(&file_run)["reward_scale"], "file");

    let (o, _) = train(&data, "d4rl", &["--resume", "--reward-scale", "2"]);
    assert!(!o.status.success());
    assert!(text(&o).contains("reward_scale"), "{}", text(&o));
    let mine = dir.path().join("mine.hdf5");
    std::fs::copy(&data, &mine).unwrap();
    let (o, out) = train(
        &mine,
        "mine",
        &["--env", "hopper", "--algo", "bc", "--reward-scale", "d4rl"],
    );
    assert!(!o.status.success());
    for needle in ["--reward-scale", "mine.hdf5", "give the factor as a number"] {
        assert!(text(&o).contains(needle), "{needle}: {}", text(&o));
    }
    assert!(!out.join("config.json").exists());
    for bad in ["0", "-2", "D4RL"] {
        let (o, _) = train(&data, "bad", &["--reward-scale", bad]);
        assert!(!o.status.success(), "{bad}");
        assert!(text(&o).contains("--reward-scale"), "{bad}: {}", text(&o));
    }
    let (o, _) = train(&data, "bad", &["--set", "reward_scale=-1"]);
    assert!(!o.status.success());
    assert!(text(&o).contains("reward_scale -1"), "{}", text(&o));
}

/// The env of a run comes from `--env`, the file name and `metadata/env`; where they disagree
/// the run does not start (it would get another env's preset or evaluation), unless
/// `--trust-env` says to take `--env`. Flags the algorithm does not use are refused.
#[test]
fn a_dataset_whose_env_is_in_doubt_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let hopper = hopper_random(dir.path());
    // Hopper data under walker2d's name: metadata/env still says hopper.
    let misnamed = dir.path().join("walker2d-medium-v2.hdf5");
    std::fs::copy(&hopper, &misnamed).unwrap();
    let train = |dataset: &Path, extra: &[&str], out: &str| {
        let out = dir.path().join(out);
        let head = ["--steps", "2", "--eval-episodes", "0"];
        train_quietly(dataset, &out, &[&head[..], extra].concat())
    };
    let o = train(&misnamed, &[], "a");
    assert!(!o.status.success());
    assert!(
        text(&o).contains("the file name says walker2d, metadata/env says hopper"),
        "{}",
        text(&o)
    );
    let o = train(&hopper, &["--env", "walker2d", "--algo", "bc"], "b");
    assert!(text(&o).contains("--env says walker2d"), "{}", text(&o));
    let o = train(
        &misnamed,
        &["--env", "hopper", "--trust-env", "--algo", "bc"],
        "c",
    );
    assert!(o.status.success(), "{}", text(&o));
    // REG's flags on another algorithm, and a negative α, are named.
    let o = train(&hopper, &["--algo", "iql", "--alpha", "0.5"], "d");
    assert!(
        text(&o).contains("--alpha is REG's; --algo iql does not use it"),
        "{}",
        text(&o)
    );
    let o = train(&hopper, &["--alpha", "-1", "--lambda", "0.1"], "e");
    assert!(
        text(&o).contains("alpha must be a finite number >= 0"),
        "{}",
        text(&o)
    );
}

/// A fresh run refuses a directory holding files that are not a run's: its config.json
/// and dataset.json would replace another tool's, and its start clears `.partial` files (a
/// `reg collect` writing there). Nothing in it is touched; a directory with only a sweep's
/// `train.log` starts.
#[test]
fn a_fresh_run_leaves_a_directory_of_other_files_alone() {
    let dir = tempfile::tempdir().unwrap();
    let data = hopper_random(dir.path());
    let out = dir.path().join("project");
    std::fs::create_dir_all(&out).unwrap();
    for (name, text) in [
        ("config.json", "{\"mine\": true}"),
        ("notes.txt", "keep"),
        ("data.hdf5.partial", "being written"),
    ] {
        std::fs::write(out.join(name), text).unwrap();
    }
    let before = std::fs::read_dir(&out).unwrap().count();
    let o = train_quietly(&data, &out, &["--algo", "bc", "--steps", "2"]);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    assert!(
        text(&o).contains("holds files that are not a run's (data.hdf5.partial, notes.txt)"),
        "{}",
        text(&o)
    );
    assert_eq!(
        std::fs::read_to_string(out.join("config.json")).unwrap(),
        "{\"mine\": true}"
    );
    assert_eq!(
        std::fs::read_to_string(out.join("data.hdf5.partial")).unwrap(),
        "being written"
    );
    assert_eq!(std::fs::read_dir(&out).unwrap().count(), before);
    let swept = dir.path().join("swept");
    std::fs::create_dir_all(&swept).unwrap();
    std::fs::write(swept.join("train.log"), "# reg sweep: ...\n").unwrap();
    let o = train_quietly(
        &data,
        &swept,
        &["--algo", "bc", "--steps", "2", "--eval-episodes", "1"],
    );
    assert!(o.status.success(), "{}", text(&o));
}

/// Settings that would train on silently wrong numbers (a negative learning rate, an Adam β
/// of 2, a negative β or clip) or abort on memory (64k × 64k hidden layers, 16 GB each) are
/// refused naming the key, before any training.
#[test]
fn settings_out_of_range_are_refused_naming_the_key() {
    let dir = tempfile::tempdir().unwrap();
    let data = hopper_random(dir.path());
    let cases: [(&str, &str); 8] = [
        ("lr_policy=-1", "lr_policy must be finite and >= 0"),
        ("lr_critic=-1e-4", "lr_critic must be finite and >= 0"),
        (
            "adam_beta2=2",
            "adam_beta1 and adam_beta2 must lie in [0, 1)",
        ),
        (
            "adam_beta1=1",
            "adam_beta1 and adam_beta2 must lie in [0, 1)",
        ),
        ("adam_eps=0", "adam_eps must be finite and > 0"),
        ("beta=-5", "beta must be a finite number >= 0"),
        ("max_weight=-1", "max_weight must be finite and > 0"),
        (
            "hidden=[65536, 65536, 65536]",
            "hold more than the 67108864 weights accepted",
        ),
    ];
    for (i, (set, expect)) in cases.iter().enumerate() {
        let out = dir.path().join(format!("run{i}"));
        let o = train_quietly(
            &data,
            &out,
            &["--algo", "iql", "--steps", "2", "--set", set],
        );
        assert!(!o.status.success(), "{set} accepted");
        assert!(text(&o).contains(expect), "{set}: {}", text(&o));
        assert!(!text(&o).contains("panicked"), "{}", text(&o));
    }
}

/// Size flags are bounded by what makes sense: a huge batch or episode count is a clear error
/// naming the flag (not a capacity-overflow panic, an 8 GB abort or a run that never ends),
/// and a batch larger than the dataset names both numbers.
#[test]
fn size_flags_beyond_sense_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let data = hopper_random(dir.path());
    let data = data.to_str().unwrap();
    let cases: [(&[&str], &str); 6] = [
        (
            &["--seed", "-1"],
            "seeds are whole numbers from 0 to 18446744073709551615",
        ),
        (
            &["--batch-size", "18446744073709551615"],
            "--batch-size 18446744073709551615 is more than the largest accepted, 1048576",
        ),
        (
            &["--batch", "4611686018427387904"],
            "--batch-size 4611686018427387904 is more than",
        ),
        (
            &["--batch", "1000000000"],
            "--batch-size 1000000000 is more than",
        ),
        (
            &["--eval-episodes", "18446744073709551615"],
            "--eval-episodes 18446744073709551615 is more than",
        ),
        (
            &["--batch", "5000"],
            "--batch-size 5000 is larger than its 1499 transitions",
        ),
    ];
    for (i, (flags, expect)) in cases.iter().enumerate() {
        let out = dir.path().join(format!("run{i}"));
        let args = [&["--algo", "bc", "--steps", "2"][..], flags].concat();
        let o = train_quietly(Path::new(data), &out, &args);
        assert!(!o.status.success(), "{flags:?} succeeded");
        assert!(text(&o).contains(expect), "{flags:?}: {}", text(&o));
        assert!(!text(&o).contains("panicked"), "{}", text(&o));
    }
}

fn config_json(run: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(run.join("config.json")).unwrap()).unwrap()
}

/// Every config.json key is settable: from a TOML file, from `--set`, and from a run's own
/// config.json fed back; flags win over the file; typos and wrong types are refused by key.
#[test]
fn every_hyperparameter_is_settable_by_its_config_key() {
    let dir = tempfile::tempdir().unwrap();
    let data = hopper_random(dir.path());
    let data = data.to_str().unwrap();
    let train = |out: &str, extra: &[&str]| {
        let out = dir.path().join(out);
        let head = ["--steps", "2", "--batch", "16", "--eval-episodes", "0"];
        (
            train_quietly(Path::new(data), &out, &[&head[..], extra].concat()),
            out,
        )
    };
    let toml = dir.path().join("iql.toml");
    std::fs::write(
        &toml,
        "algo = \"iql\"\nexpectile = 0.9\nhidden = [32, 32]\nbeta = 10\nlr_value = 0.001\n",
    )
    .unwrap();
    let (o, run) = train(
        "a",
        &[
            "--config",
            toml.to_str().unwrap(),
            "--set",
            "gamma=0.95",
            "--set",
            "activation=\"swish\"",
        ],
    );
    assert!(o.status.success(), "{}", text(&o));
    let c = config_json(&run);
    assert_eq!(c["algo"], "iql");
    assert_eq!(
        (
            c["expectile"].as_f64(),
            c["beta"].as_f64(),
            c["gamma"].as_f64()
        ),
        (Some(0.9), Some(10.0), Some(0.95))
    );
    assert_eq!(c["hidden"], serde_json::json!([32, 32]));
    assert_eq!(c["activation"], "swish");
    assert_eq!(c["batch_size"], 16, "the flag wins over the file");
    // The run's own config.json, fed back into a fresh run, gives the same config.
    let fed = run.join("config.json");
    let (o, again) = train("b", &["--config", fed.to_str().unwrap()]);
    assert!(o.status.success(), "{}", text(&o));
    assert_eq!(config_json(&again), c);
    for (flags, expect) in [
        (
            &["--set", "expectlie=0.8"][..],
            "unknown key \"expectlie\"; did you mean expectile?",
        ),
        (&["--set", "hidden=wide"][..], "--set hidden"),
        (
            &["--set", "env=walker2d"][..],
            "env = \"walker2d\", but the command has \"hopper\"",
        ),
        (&["--set", "expectile"][..], "expected key=value"),
    ] {
        let (o, _) = train("c", &[&["--algo", "bc"][..], flags].concat());
        assert!(!o.status.success(), "{flags:?} accepted");
        assert!(text(&o).contains(expect), "{flags:?}: {}", text(&o));
    }
    // reg sac reads the same way.
    let sac = dir.path().join("sac");
    let o = reg(&[
        "sac",
        "--env",
        "pointmass",
        "--steps",
        "300",
        "--warmup",
        "200",
        "--batch-size",
        "16",
        "--eval-episodes",
        "1",
        "--quiet",
        "--set",
        "gamma=0.95",
        "--set",
        "hidden=[16,16]",
        "--out",
        sac.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let c = config_json(&sac);
    assert_eq!(
        (c["gamma"].as_f64(), c["hidden"].clone()),
        (Some(0.95), serde_json::json!([16, 16]))
    );
    let o = reg(&[
        "sac",
        "--env",
        "pointmass",
        "--set",
        "gama=0.9",
        "--out",
        dir.path().join("s2").to_str().unwrap(),
    ]);
    assert!(text(&o).contains("did you mean gamma?"), "{}", text(&o));
}

/// Two BC steps on a small fixture: enough to start a run and write its log.
const TWO_BC_STEPS: [&str; 6] = ["--algo", "bc", "--steps", "2", "--batch-size", "64"];

/// An AntMaze file's terminals mark every row at the goal, so the pieces the trainer cuts
/// are named as such rather than counted as episodes (the fixture: 3 goal rows, 2 timeouts).
#[test]
fn an_antmaze_file_s_pieces_are_not_called_episodes() {
    let dir = tempfile::tempdir().unwrap();
    let data = crate::common::fixture_path("antmaze_umaze-v2.hdf5");
    let args = [&TWO_BC_STEPS[..], &["--eval-episodes", "0"]].concat();
    let o = train_quietly(&data, &dir.path().join("bc"), &args);
    assert!(o.status.success(), "{}", text(&o));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("398 transitions, 5 pieces cut at the goal's terminals and at timeouts"),
        "{err}"
    );
    assert!(!err.contains("episodes)"), "{err}");
}

/// An AntMaze run's evaluation lines count the episodes whose ant lay upside down; a hopper
/// run's have no such key.
#[test]
fn antmaze_evaluations_log_the_upside_down_episodes() {
    let dir = tempfile::tempdir().unwrap();
    let args = [
        &TWO_BC_STEPS[..],
        &["--eval-every", "2", "--eval-episodes", "2"],
    ]
    .concat();
    let runs = [
        (crate::common::fixture_path("antmaze_umaze-v2.hdf5"), true),
        (crate::common::fixture_path("hopper_medium-v2.hdf5"), false),
    ];
    for (data, ant) in runs {
        let out = dir.path().join(if ant { "ant" } else { "hopper" });
        let o = train_quietly(&data, &out, &args);
        assert!(o.status.success(), "{}", text(&o));
        let log = reg::run::log::read(&out.join("log.jsonl")).unwrap();
        let last = log.eval.last().expect("an evaluation at step 2");
        assert_eq!(last.step, 2);
        match last.upside_down {
            Some(n) => assert!(ant && n <= 2, "{n}"),
            None => assert!(!ant, "no upside_down on the AntMaze run's eval line"),
        }
    }
}
