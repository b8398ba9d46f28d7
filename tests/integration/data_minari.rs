//! Minari's layout: a dataset written by Minari's own code (tests/fixtures/minari/, made by
//! `scripts/make_minari_fixtures.py`) reads into what Minari's own reader returns; D4RL ⇄
//! Minari conversion keeps every array; `reg train` and `reg dataset info` take a Minari
//! folder; broken Minari files are refused naming the episode, key and row; and, where
//! Python with `minari` is at hand, Minari opens what reg writes.

use crate::common::{fixture_path, load_json, numbers};
use crate::train_support::{hdf5_guard, output, reg_output};
use reg::data::{minari, Dataset, ReadOptions};
use std::path::{Path, PathBuf};

fn read(path: &Path) -> Dataset {
    let _g = hdf5_guard();
    Dataset::read(path, ReadOptions { infos: true }).unwrap()
}

fn text(o: &std::process::Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

fn tiny() -> PathBuf {
    fixture_path("minari/hopper-tiny-v0")
}

fn row(values: &[f32], width: usize, i: usize) -> Vec<f64> {
    values[i * width..(i + 1) * width]
        .iter()
        .map(|&x| x as f64)
        .collect()
}

fn close(a: &[f64], b: &[f64]) -> bool {
    a.len() == b.len()
        && a.iter()
            .zip(b)
            .all(|(x, y)| (x - y).abs() <= 1e-6 * (1.0 + y.abs()))
}

/// Each episode as `minari.load_dataset` returned it (expected.json): its length, return,
/// first and final observation, last action, end flags and first info; the flat rows put
/// its first T observations in `observations` and its last T in `next_observations`.
#[test]
fn a_minari_dataset_reads_as_minari_reads_it() {
    let expected = load_json("minari/hopper-tiny-v0.expected.json");
    let d = read(&tiny());
    let w = d.obs_dim;
    assert_eq!(d.len() as u64, expected["total_steps"].as_u64().unwrap());
    assert_eq!(d.metadata["metadata/env"], "Hopper-v5");
    assert_eq!(d.reference_returns(), Some((-20.272305, 3234.3)));
    let next = d.next_observations.as_ref().unwrap();
    let timeouts = d.timeouts.as_ref().unwrap();
    let mut start = 0;
    let episodes = expected["episodes"].as_array().unwrap();
    assert_eq!(
        episodes.len() as u64,
        expected["total_episodes"].as_u64().unwrap()
    );
    for e in episodes {
        let t = e["steps"].as_u64().unwrap() as usize;
        let end = start + t - 1;
        let ret: f64 = d.rewards[start..=end].iter().map(|&r| r as f64).sum();
        assert!(
            (ret - e["reward_sum"].as_f64().unwrap()).abs() < 1e-4,
            "episode {e}"
        );
        assert!(close(
            &row(&d.observations, w, start),
            &numbers(&e["first_observation"])
        ));
        assert!(close(&row(next, w, end), &numbers(&e["last_observation"])));
        assert!(close(
            &row(&d.actions, d.act_dim, end),
            &numbers(&e["last_action"])
        ));
        assert_eq!(d.terminals[end], e["terminated"].as_bool().unwrap());
        assert_eq!(timeouts[end], e["truncated"].as_bool().unwrap());
        // Inside an episode, the next observation is the following row's.
        for i in start..end {
            assert_eq!(row(next, w, i), row(&d.observations, w, i + 1));
        }
        assert!(!d.terminals[start..end]
            .iter()
            .chain(&timeouts[start..end])
            .any(|&f| f));
        let x = &d.infos["x_position"];
        assert!((x.data[start] as f64 - e["x_position_first"].as_f64().unwrap()).abs() < 1e-6);
        start = end + 1;
    }
    assert_eq!(start, d.len());
    assert_eq!(d.episodes().len(), episodes.len());
    // One info loaded later is the one the whole read gives.
    let mut bare = {
        let _g = hdf5_guard();
        Dataset::read(&tiny(), ReadOptions::default()).unwrap()
    };
    assert!(bare.infos.is_empty());
    {
        let _g = hdf5_guard();
        bare.load_info("x_position").unwrap();
    }
    assert_eq!(bare.infos["x_position"], d.infos["x_position"]);
    // The folder, its data/ folder and its main_data.hdf5 are the same dataset.
    for path in [tiny().join("data"), tiny().join("data/main_data.hdf5")] {
        let other = read(&path);
        assert_eq!(
            (other.observations, other.rewards),
            (d.observations.clone(), d.rewards.clone())
        );
    }
}

fn same_arrays(a: &Dataset, b: &Dataset) {
    assert_eq!(
        (a.obs_dim, a.act_dim, a.len()),
        (b.obs_dim, b.act_dim, b.len())
    );
    assert_eq!(a.observations, b.observations);
    assert_eq!(a.actions, b.actions);
    assert_eq!(a.rewards, b.rewards);
    assert_eq!(a.terminals, b.terminals);
    let flags = |d: &Dataset| d.timeouts.clone().unwrap_or_else(|| vec![false; d.len()]);
    assert_eq!(flags(a), flags(b));
    assert_eq!(a.next_observations, b.next_observations);
    assert_eq!(a.infos, b.infos);
}

/// `reg dataset convert FROM TO`, which must succeed.
fn convert(from: &Path, to: &Path) {
    let o = reg_output(&[
        "dataset",
        "convert",
        from.to_str().unwrap(),
        to.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
}

/// D4RL → Minari → D4RL with `reg dataset convert` gives back every array bit for bit, and
/// Minari → D4RL → Minari too (Minari's float64 arrays held as float32 throughout).
#[test]
fn conversion_both_ways_keeps_every_array() {
    let dir = tempfile::tempdir().unwrap();
    let d4rl = fixture_path("hopper_medium-v2.hdf5");
    let as_minari = dir.path().join("hopper-medium");
    let back = dir.path().join("back.hdf5");
    convert(&d4rl, &as_minari);
    convert(&as_minari, &back);
    let original = read(&d4rl);
    same_arrays(&original, &read(&as_minari));
    same_arrays(&original, &read(&back));
    let meta: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(as_minari.join("data/metadata.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(meta["dataset_id"], "reg/hopper/medium-v0");
    assert_eq!(meta["reg_env"], "hopper");
    let spec: serde_json::Value = serde_json::from_str(meta["env_spec"].as_str().unwrap()).unwrap();
    assert_eq!(spec["id"], "Hopper-v4");
    assert_eq!(meta["ref_max_score"].as_f64(), Some(3234.3));

    let tiny_d4rl = dir.path().join("tiny.hdf5");
    let tiny_again = dir.path().join("tiny-again");
    convert(&tiny(), &tiny_d4rl);
    convert(&tiny_d4rl, &tiny_again);
    let source = read(&tiny());
    let again = read(&tiny_again);
    same_arrays(&source, &again);
    // The reference scores and the Minari id travel through the D4RL file.
    assert_eq!(
        read(&tiny_d4rl).reference_returns(),
        source.reference_returns()
    );
    assert_eq!(
        again.metadata["minari/dataset_id"],
        "reg-fixtures/hopper/tiny-v0"
    );
    assert_eq!(again.metadata["metadata/env"], "Hopper-v5");

    // Nothing is overwritten without --force; a file without next_observations cannot
    // become Minari's (it lacks each episode's final state).
    let o = reg_output(&[
        "dataset",
        "convert",
        d4rl.to_str().unwrap(),
        as_minari.to_str().unwrap(),
    ]);
    assert!(
        !o.status.success() && text(&o).contains("--force"),
        "{}",
        text(&o)
    );
    let antmaze = fixture_path("antmaze_umaze-v2.hdf5");
    let o = reg_output(&[
        "dataset",
        "convert",
        antmaze.to_str().unwrap(),
        dir.path().join("am").to_str().unwrap(),
    ]);
    assert!(
        !o.status.success() && text(&o).contains("next_observations"),
        "{}",
        text(&o)
    );
    assert!(!dir.path().join("am").exists() && !dir.path().join("am.partial").exists());

    // A folder another writer holds (its lock taken as a writer takes it) is refused, both
    // layouts, and the other writer's temporary folder is left alone.
    let busy = dir.path().join("busy");
    std::fs::create_dir_all(dir.path().join("busy.partial/data")).unwrap();
    let held = std::fs::File::create(dir.path().join("busy.partial.lock")).unwrap();
    held.lock().unwrap();
    let o = reg_output(&[
        "dataset",
        "convert",
        d4rl.to_str().unwrap(),
        busy.to_str().unwrap(),
    ]);
    assert!(
        o.status.code() == Some(1) && text(&o).contains("busy: is already being written"),
        "{}",
        text(&o)
    );
    assert!(dir.path().join("busy.partial/data").is_dir() && !busy.exists());
    let busy_d4rl = dir.path().join("busy.hdf5");
    let held_d4rl = std::fs::File::create(dir.path().join("busy.hdf5.partial.lock")).unwrap();
    held_d4rl.lock().unwrap();
    let o = reg_output(&[
        "dataset",
        "convert",
        as_minari.to_str().unwrap(),
        busy_d4rl.to_str().unwrap(),
    ]);
    assert!(
        o.status.code() == Some(1) && text(&o).contains("busy.hdf5: is already being written"),
        "{}",
        text(&o)
    );
    assert!(!busy_d4rl.exists());
}

/// `reg dataset info` and `reg train` take the Minari folder; the run evaluates in Hopper-v5
/// and normalizes with the dataset's own reference scores, which `reg eval` then uses too.
#[test]
fn reg_trains_and_reports_on_a_minari_folder() {
    let o = reg_output(&["dataset", "info", tiny().to_str().unwrap(), "--json"]);
    assert!(o.status.success(), "{}", text(&o));
    let info: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(info["env"], "hopper-v5");
    assert_eq!(info["episodes"], 6);
    let mean = info["return_mean"].as_f64().unwrap();
    let norm = info["normalized"]["mean"].as_f64().unwrap();
    assert!((norm - 100.0 * (mean + 20.272305) / (3234.3 + 20.272305)).abs() < 1e-9);

    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    let o = reg_output(&[
        "train",
        "--dataset",
        tiny().to_str().unwrap(),
        "--algo",
        "bc",
        "--steps",
        "20",
        "--batch",
        "32",
        "--eval-every",
        "10",
        "--eval-episodes",
        "2",
        "--quiet",
        "--out",
        run.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let config: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("config.json")).unwrap()).unwrap();
    assert_eq!(config["env"], "hopper-v5");
    assert_eq!(config["dataset"], "reg-fixtures/hopper/tiny-v0");
    assert_eq!(
        config["score_reference"],
        serde_json::json!([-20.272305, 3234.3])
    );
    let ckpt = run.join("final.safetensors");
    let o = reg_output(&[
        "eval",
        "--ckpt",
        ckpt.to_str().unwrap(),
        "--episodes",
        "2",
        "--json",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let report: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let ret = report["return_mean"].as_f64().unwrap();
    let score = report["score_mean"].as_f64().unwrap();
    assert!(
        (score - 100.0 * (ret + 20.272305) / 3254.572305).abs() < 1e-6,
        "{report}"
    );
}

/// Copies the fixture and edits its HDF5 file with `edit` (under the HDF5 guard).
fn broken(dir: &Path, edit: impl FnOnce(&hdf5::File)) -> PathBuf {
    let out = dir.join("broken");
    std::fs::create_dir_all(out.join("data")).unwrap();
    for f in ["main_data.hdf5", "metadata.json"] {
        std::fs::copy(tiny().join("data").join(f), out.join("data").join(f)).unwrap();
    }
    let _g = hdf5_guard();
    let f = hdf5::File::open_rw(out.join("data/main_data.hdf5")).unwrap();
    edit(&f);
    f.close().unwrap();
    out
}

fn read_err(path: &Path) -> String {
    let _g = hdf5_guard();
    Dataset::read(path, ReadOptions::default())
        .unwrap_err()
        .to_string()
}

#[test]
fn broken_minari_datasets_are_refused_naming_episode_key_and_row() {
    let dir = tempfile::tempdir().unwrap();
    // observations with T rows instead of T + 1.
    let p = broken(&dir.path().join("a"), |f| {
        let g = f.group("episode_2").unwrap();
        let obs: ndarray::Array2<f64> = g.dataset("observations").unwrap().read_2d().unwrap();
        g.unlink("observations").unwrap();
        let cut = obs.slice(ndarray::s![..obs.nrows() - 1, ..]).to_owned();
        g.new_dataset_builder()
            .with_data(&cut)
            .create("observations")
            .unwrap();
    });
    let e = read_err(&p);
    assert!(
        e.contains("episode_2/observations") && e.contains("T + 1"),
        "{e}"
    );
    // A NaN reward.
    let p = broken(&dir.path().join("b"), |f| {
        let ds = f.dataset("episode_1/rewards").unwrap();
        let mut r: Vec<f64> = ds.read_raw().unwrap();
        r[4] = f64::NAN;
        ds.write_raw(&r).unwrap();
    });
    let e = read_err(&p);
    assert!(
        e.contains("episode_1/rewards") && e.contains("row 4"),
        "{e}"
    );
    // A missing key.
    let p = broken(&dir.path().join("c"), |f| {
        f.group("episode_0").unwrap().unlink("truncations").unwrap();
    });
    let e = read_err(&p);
    assert!(e.contains("episode_0/truncations"), "{e}");
    // A termination before the episode's last step.
    let p = broken(&dir.path().join("d"), |f| {
        let ds = f.dataset("episode_1/terminations").unwrap();
        let mut t: Vec<bool> = ds.read_raw().unwrap();
        t[3] = true;
        ds.write_raw(&t).unwrap();
    });
    let e = read_err(&p);
    assert!(
        e.contains("episode_1/terminations") && e.contains("row 3"),
        "{e}"
    );
    // An info array of another width than in the episodes before.
    let p = broken(&dir.path().join("g"), |f| {
        let g = f.group("episode_3/infos").unwrap();
        let x: Vec<f64> = g.dataset("x_position").unwrap().read_raw().unwrap();
        g.unlink("x_position").unwrap();
        let wide = ndarray::Array2::from_shape_fn((x.len(), 2), |(i, _)| x[i]);
        g.new_dataset_builder()
            .with_data(&wide)
            .create("x_position")
            .unwrap();
    });
    let e = read_err(&p);
    assert!(
        e.contains("episode_3/infos/x_position") && e.contains("2 wide"),
        "{e}"
    );
    // Actions of width 0 (T rows of nothing): no rows would be appended for its
    // observations while its rewards were, misaligning every row after it.
    let p = broken(&dir.path().join("h"), |f| {
        let g = f.group("episode_1").unwrap();
        let t = g.dataset("actions").unwrap().shape()[0];
        g.unlink("actions").unwrap();
        g.new_dataset_builder()
            .with_data(&ndarray::Array2::<f32>::zeros((t, 0)))
            .create("actions")
            .unwrap();
    });
    let e = read_err(&p);
    assert!(
        e.contains("episode_1/actions") && e.contains("width of at least 1"),
        "{e}"
    );
    // Reference scores that would normalize every score to ±inf or NaN, or upside down.
    for (i, (min, max, key, expect)) in [
        ("5.0", "5.0", "ref_max_score", "not above ref_min_score 5"),
        (
            "3234.3",
            "-20.2",
            "ref_max_score",
            "not above ref_min_score 3234.3",
        ),
        (
            "\"nan\"",
            "3234.3",
            "ref_min_score",
            "finite number, found NaN",
        ),
    ]
    .into_iter()
    .enumerate()
    {
        let p = broken(&dir.path().join(format!("ref{i}")), |_| {});
        let meta = p.join("data/metadata.json");
        let text = std::fs::read_to_string(&meta)
            .unwrap()
            .replace(
                "\"ref_max_score\": 3234.3",
                &format!("\"ref_max_score\": {max}"),
            )
            .replace(
                "\"ref_min_score\": -20.272305",
                &format!("\"ref_min_score\": {min}"),
            );
        std::fs::write(&meta, text).unwrap();
        let e = read_err(&p);
        assert!(e.contains(key) && e.contains(expect), "{min}, {max}: {e}");
    }
    // metadata.json that is not JSON: named.
    let p = broken(&dir.path().join("e"), |_| {});
    std::fs::write(p.join("data/metadata.json"), "{ not json").unwrap();
    let e = read_err(&p);
    assert!(
        e.contains("metadata.json") && e.contains("not valid JSON"),
        "{e}"
    );
    // A folder that holds no Minari dataset.
    let e = read_err(dir.path());
    assert!(
        e.contains("is a folder") && e.contains("data/main_data.hdf5"),
        "{e}"
    );
    // Told apart by content: a D4RL file named main_data.hdf5 is still read as D4RL.
    let d4rl_named = dir.path().join("f").join("main_data.hdf5");
    std::fs::create_dir_all(d4rl_named.parent().unwrap()).unwrap();
    std::fs::copy(fixture_path("hopper_medium-v2.hdf5"), &d4rl_named).unwrap();
    assert_eq!(
        read(&d4rl_named).len(),
        read(&fixture_path("hopper_medium-v2.hdf5")).len()
    );
    // And the CLI exits non-zero with the same message.
    let p = dir.path().join("a/broken");
    let o = reg_output(&["dataset", "info", p.to_str().unwrap()]);
    assert!(!o.status.success() && text(&o).contains("episode_2/observations"));
}

/// Minari's own code opens what `reg dataset convert` writes. Needs a Python with `minari`
/// (`REG_MINARI_PYTHON`, else `python3`); skipped, saying so, where there is none.
#[test]
fn minari_itself_loads_a_converted_dataset() {
    let python = std::env::var("REG_MINARI_PYTHON").unwrap_or_else(|_| "python3".into());
    let has_minari = std::process::Command::new(&python)
        .args(["-c", "import minari"])
        .output()
        .is_ok_and(|o| o.status.success());
    if !has_minari {
        eprintln!("skipped: no Python with minari ({python}; set REG_MINARI_PYTHON)");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("hopper-medium");
    let d4rl = fixture_path("hopper_medium-v2.hdf5");
    convert(&d4rl, &out);
    let script = r#"
import sys, minari
ds = minari.MinariDataset(sys.argv[1])
eps = list(ds.iterate_episodes())
print(ds.total_episodes, ds.total_steps, ds.spec.env_spec.id, sum(len(e.actions) for e in eps),
      eps[0].observations.shape[0] - len(eps[0].actions))
"#;
    let o = output(
        std::process::Command::new(&python)
            .args(["-c", script])
            .arg(out.join("data")),
    );
    assert!(o.status.success(), "{}", text(&o));
    let d = read(&d4rl);
    let meta: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(out.join("data").join(minari::METADATA)).unwrap(),
    )
    .unwrap();
    let episodes = meta["total_episodes"].as_u64().unwrap();
    assert_eq!(
        String::from_utf8_lossy(&o.stdout).trim(),
        format!("{episodes} {} Hopper-v4 {} 1", d.len(), d.len())
    );
}
