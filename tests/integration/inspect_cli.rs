//! `reg inspect` through the binary: on a short REG run, its figures are the library's
//! (`reg::algo::inspect`) on the same checkpoint and data as training saw them; `--against`
//! compares two policies; a BC checkpoint, another env's data, and missing files are refused
//! naming what is wrong.

use crate::sweep_support::{reg, stderr, stdout};
use candle_core::Device;
use reg::algo::checkpoint::load_checkpoint;
use reg::algo::inspect::critic_rows;
use reg::data::load_training_data;
use std::path::Path;

/// A random-policy dataset of `env` with 2000 steps at `dir/name`, by `reg collect`.
fn collect(dir: &Path, env: &str, name: &str) {
    let o = reg(
        dir,
        &[
            "collect", "--env", env, "--policy", "random", "--steps", "2000", "--seed", "3",
            "--out", name, "--quiet",
        ],
    );
    assert!(o.status.success(), "reg collect: {}", stderr(&o));
}

/// `reg train` of `algo` for 100 steps into `dir/out` (REG with α 0.5 and λ 0.2: the file's
/// name has no Table-2 preset).
fn train(dir: &Path, algo: &str, out: &str) {
    let mut args = vec![
        "train",
        "--dataset",
        "hopper-random-v2.hdf5",
        "--algo",
        algo,
        "--steps",
        "100",
        "--batch-size",
        "64",
        "--eval-episodes",
        "0",
        "--out",
        out,
        "--quiet",
    ];
    if algo == "reg" {
        args.extend(["--alpha", "0.5", "--lambda", "0.2"]);
    }
    let o = reg(dir, &args);
    assert!(o.status.success(), "reg train {algo}: {}", stderr(&o));
}

#[test]
fn inspect_prints_the_librarys_figures_and_refuses_what_it_cannot_read() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    collect(dir, "hopper", "hopper-random-v2.hdf5");
    collect(dir, "walker2d", "walker2d-random-v2.hdf5");
    train(dir, "reg", "reg");
    train(dir, "bc", "bc");
    let ckpt = "reg/final.safetensors";

    let inspect = |extra: &[&str]| {
        let head = [
            "inspect",
            "--ckpt",
            ckpt,
            "--dataset",
            "hopper-random-v2.hdf5",
        ];
        reg(dir, &[&head[..], extra].concat())
    };
    let o = inspect(&[]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = stdout(&o);

    // The same rows from the library, on the data as `reg train` preprocessed it.
    let (rows, episodes, falls) = {
        let _g = crate::train_support::hdf5_guard();
        let ck = load_checkpoint(&dir.join(ckpt), &Device::Cpu).unwrap();
        let mut data = load_training_data(&dir.join("hopper-random-v2.hdf5"), None).unwrap();
        data.apply_reward_scale(
            &dir.join("hopper-random-v2.hdf5"),
            ck.learner.config.reward_scale,
        )
        .unwrap();
        let rows = critic_rows(&ck.learner, &data.transitions, &data.episodes).unwrap();
        let t = &data.transitions;
        let falls = data
            .episodes
            .iter()
            .filter(|e| t.dones[e.end - 1] > 0.5)
            .count();
        (rows, data.episodes.len(), falls)
    };
    assert!(falls > 0, "a random hopper falls");
    let first = text.lines().next().unwrap();
    assert_eq!(
        first,
        format!(
            "{ckpt}: reg at step 100; hopper-random-v2.hdf5: {} transitions, {episodes} episodes ({falls} end in a fall)",
            rows.len()
        )
    );
    let mean_weight = rows.iter().map(|r| r.weight as f64).sum::<f64>() / rows.len() as f64;
    assert!(
        text.contains(&format!("\nmean weight {mean_weight:.3}; ")),
        "{text}"
    );
    let mean_q = rows.iter().map(|r| r.q as f64).sum::<f64>() / rows.len() as f64;
    assert!(text.contains(&format!("; Q {mean_q:.2}\n")), "{text}");
    // Every table's groups share out all of the data and all of the weight.
    assert!(text.contains("\n| all | 1.000 | 1.000 | 1.00 | "), "{text}");
    for title in [
        "by steps left before the fall",
        "by time step within the episode",
        "the first 10 steps of each episode",
    ] {
        assert!(text.contains(title), "{title}: {text}");
    }
    assert!(!text.contains("mean deterministic action"), "{text}");
    assert!(
        !text.contains("IQL's weights"),
        "IQL's β line is for IQL runs"
    );

    let o = inspect(&["--against", "bc/final.safetensors"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let line = stdout(&o)
        .lines()
        .find(|l| l.starts_with("mean deterministic action of"))
        .map(str::to_string)
        .unwrap_or_else(|| panic!("{}", stdout(&o)));
    let states = rows.len().div_ceil(100);
    assert!(
        line.starts_with(&format!(
            "mean deterministic action of {ckpt} minus bc/final.safetensors, over {states} states: a[0] "
        )),
        "{line}"
    );
    assert_eq!(line.matches("(data mean ").count(), 3, "{line}");

    let refused = |args: &[&str], expect: &[&str]| {
        let o = reg(dir, &[&["inspect"], args].concat());
        assert!(!o.status.success(), "{args:?} succeeded");
        let err = stderr(&o);
        for e in expect {
            assert!(err.contains(e), "{args:?}: {e:?} not in {err}");
        }
        assert!(!err.contains("panicked"), "{err}");
    };
    refused(
        &[
            "--ckpt",
            "bc/final.safetensors",
            "--dataset",
            "hopper-random-v2.hdf5",
        ],
        &["a BC run trains no critic"],
    );
    refused(
        &["--ckpt", ckpt, "--dataset", "walker2d-random-v2.hdf5"],
        &[
            "walker2d-random-v2.hdf5 holds walker2d data",
            "trained on hopper",
        ],
    );
    refused(
        &[
            "--ckpt",
            "nothing.safetensors",
            "--dataset",
            "hopper-random-v2.hdf5",
        ],
        &["nothing.safetensors"],
    );
    refused(
        &["--ckpt", ckpt, "--dataset", "missing.hdf5"],
        &["missing.hdf5"],
    );
    refused(
        &[
            "--ckpt",
            ckpt,
            "--dataset",
            "hopper-random-v2.hdf5",
            "--against",
            "nothing.safetensors",
        ],
        &["nothing.safetensors"],
    );
}
