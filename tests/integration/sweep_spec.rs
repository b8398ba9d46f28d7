//! `reg sweep` specs: bad ones refused naming the file and the key, the committed studies/
//! expanding to their grids, `--dataset`/`--label`/`--seed` filters, and overrides taking
//! any config key (sweep_cli runs the grids).

use std::path::Path;

use crate::sweep_support::*;

#[test]
fn bad_specs_fail_naming_the_file_and_the_key() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    std::fs::write(dir.join("hopper-medium-v2.hdf5"), b"").unwrap();
    std::fs::write(dir.join("hopper-random-v2.hdf5"), b"").unwrap();
    let good_algo = "[[algos]]\nlabel = \"bc\"\nalgo = \"bc\"\n";
    let cases: Vec<(&str, String, Vec<&str>)> = vec![
        (
            "unknown top-level key",
            tiny_spec(&["hopper-medium-v2.hdf5"], &[0], good_algo).replace("seeds", "seed"),
            vec!["seed", "unknown field"],
        ),
        (
            "unknown override",
            tiny_spec(
                &["hopper-medium-v2.hdf5"],
                &[0],
                "[[algos]]\nlabel = \"reg\"\nalgo = \"reg\"\noverrides = { lamda = 0 }\n",
            ),
            vec!["algos[0].overrides", "unknown key \"lamda\"; did you mean lambda"],
        ),
        (
            "unknown algo",
            tiny_spec(
                &["hopper-medium-v2.hdf5"],
                &[0],
                "[[algos]]\nlabel = \"ppo\"\nalgo = \"ppo\"\n",
            ),
            vec!["algo = \"ppo\"", "unknown variant", "reg", "iql", "bc"],
        ),
        (
            "missing dataset",
            tiny_spec(&["hopper-medium-v2.hdf5", "data/nope-v2.hdf5"], &[0], good_algo),
            vec!["datasets[1]", "data/nope-v2.hdf5", "does not exist"],
        ),
        (
            "bad value",
            tiny_spec(
                &["hopper-medium-v2.hdf5"],
                &[0],
                "[[algos]]\nlabel = \"reg\"\nalgo = \"reg\"\noverrides = { alpha = -1, lambda = 0 }\n",
            ),
            vec!["algos[0].overrides", "alpha must be a finite number >= 0"],
        ),
        (
            "batch given twice",
            tiny_spec(
                &["hopper-medium-v2.hdf5"],
                &[0],
                "[[algos]]\nlabel = \"bc\"\nalgo = \"bc\"\noverrides = { batch = 16, batch_size = 32 }\n",
            ),
            vec!["batch and batch_size are the same setting"],
        ),
        (
            "bad type",
            tiny_spec(&["hopper-medium-v2.hdf5"], &[0], good_algo)
                .replace("steps = 200", "steps = \"many\""),
            vec!["steps", "invalid type"],
        ),
        (
            "REG without preset",
            tiny_spec(
                &["hopper-random-v2.hdf5"],
                &[0],
                "[[algos]]\nlabel = \"reg\"\nalgo = \"reg\"\n",
            ),
            vec!["algos[0]", "hopper-random-v2", "no REG preset"],
        ),
        (
            "no evaluations to score",
            tiny_spec(&["hopper-medium-v2.hdf5"], &[0], good_algo)
                .replace("steps = 200", "steps = 200\nscore_evals = 0"),
            vec!["score_evals", ">= 1"],
        ),
        (
            "duplicate label",
            tiny_spec(&["hopper-medium-v2.hdf5"], &[0], &format!("{good_algo}{good_algo}")),
            vec!["algos[1].label", "twice"],
        ),
    ];
    for (what, spec, needles) in cases {
        std::fs::write(dir.join("bad.toml"), spec).unwrap();
        let o = reg(dir, &["sweep", "bad.toml", "--dry-run"]);
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(1), "{what}: {err}");
        assert!(!err.contains("panicked"), "{what}: {err}");
        assert!(err.contains("bad.toml"), "{what}: names the file: {err}");
        for n in needles {
            assert!(err.contains(n), "{what}: {n:?} not in: {err}");
        }
    }
    let o = reg(dir, &["sweep", "missing.toml"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("missing.toml"), "{}", stderr(&o));
}

#[test]
fn finished_runs_need_no_dataset_file() {
    // A clone with a study's results committed and its data not made: planning works for
    // the finished runs, and a run that still has to train names the missing file.
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let spec = tiny_spec(
        &["data/hopper-medium-v2.hdf5"],
        &[0, 1],
        "[[algos]]\nlabel = \"bc\"\nalgo = \"bc\"\n",
    );
    std::fs::write(dir.join("s.toml"), spec).unwrap();
    let done = dir.join("results/hopper-medium-v2/bc/seed0");
    std::fs::create_dir_all(&done).unwrap();
    std::fs::write(done.join("summary.json"), b"{}").unwrap();
    let o = reg(dir, &["sweep", "s.toml", "--dry-run", "--seed", "0"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stdout(&o).contains("hopper-medium-v2/bc/seed0: done"),
        "{}",
        stdout(&o)
    );
    let o = reg(dir, &["sweep", "s.toml", "--dry-run"]);
    assert_eq!(o.status.code(), Some(1));
    let err = stderr(&o);
    for needle in [
        "s.toml",
        "datasets[0]",
        "data/hopper-medium-v2.hdf5",
        "does not exist",
    ] {
        assert!(err.contains(needle), "{needle:?} not in: {err}");
    }
}

#[test]
fn the_locomotion_study_spec_expands_to_its_48_runs() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let study = Path::new(env!("CARGO_MANIFEST_DIR")).join("studies/locomotion.toml");
    std::fs::copy(&study, dir.join("locomotion.toml")).unwrap();
    std::fs::create_dir_all(dir.join("data/generated")).unwrap();
    let datasets = [
        "hopper-medium-v2",
        "hopper-medium-replay-v2",
        "walker2d-medium-v2",
        "walker2d-medium-replay-v2",
    ];
    for d in datasets {
        std::fs::write(dir.join(format!("data/generated/{d}.hdf5")), b"").unwrap();
    }
    let o = reg(dir, &["sweep", "locomotion.toml", "--dry-run"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = stdout(&o);
    let commands: Vec<&str> = text.lines().filter(|l| !l.starts_with('#')).collect();
    assert_eq!(commands.len(), 48, "{text}");
    let mut i = 0;
    for d in datasets {
        for (label, algo) in [
            ("reg", "reg"),
            ("reg-lambda0", "reg"),
            ("iql", "iql"),
            ("bc", "bc"),
        ] {
            for seed in 0..3 {
                let c = commands[i];
                assert!(
                    c.contains(&format!(
                        " --dataset data/generated/{d}.hdf5 --algo {algo} --seed {seed} --steps 50000 --out results/{d}/{label}/seed{seed} --quiet "
                    )),
                    "{c}"
                );
                assert!(
                    c.ends_with(" --eval-every 10000 --eval-episodes 10 --checkpoint-every 10000"),
                    "{c}"
                );
                // Only reg-lambda0 overrides anything (λ); REG takes the Table-2 preset.
                assert_eq!(c.contains(" --lambda 0 "), label == "reg-lambda0", "{c}");
                assert!(!c.contains("--alpha"), "{c}");
                i += 1;
            }
        }
    }
}

/// Every spec in studies/ is one `scripts/queue` may start hours into a session: each must
/// expand to its datasets × algorithms × seeds, its overrides accepted.
#[test]
fn every_committed_study_spec_expands_to_its_grid() {
    let studies = Path::new(env!("CARGO_MANIFEST_DIR")).join("studies");
    let mut checked = 0;
    for entry in std::fs::read_dir(&studies).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_none_or(|e| e != "toml") {
            continue;
        }
        let text = std::fs::read_to_string(&path).unwrap();
        let spec: toml::Table = text.parse().unwrap();
        let list = |key: &str| spec[key].as_array().unwrap().clone();
        let (datasets, seeds, algos) = (list("datasets"), list("seeds"), list("algos"));
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path();
        std::fs::write(dir.join("spec.toml"), &text).unwrap();
        for d in &datasets {
            let file = dir.join(d.as_str().unwrap());
            std::fs::create_dir_all(file.parent().unwrap()).unwrap();
            std::fs::write(file, b"").unwrap();
        }
        let o = reg(dir, &["sweep", "spec.toml", "--dry-run"]);
        assert!(o.status.success(), "{}: {}", path.display(), stderr(&o));
        let text = stdout(&o);
        let commands = text.lines().filter(|l| !l.starts_with('#')).count();
        assert_eq!(
            commands,
            datasets.len() * seeds.len() * algos.len(),
            "{}: {text}",
            path.display()
        );
        checked += 1;
    }
    assert!(checked >= 10, "{checked} specs in {}", studies.display());
}

#[test]
fn filters_run_part_of_a_grid_whose_other_data_do_not_exist_yet() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let study = Path::new(env!("CARGO_MANIFEST_DIR")).join("studies/locomotion.toml");
    std::fs::copy(&study, dir.join("locomotion.toml")).unwrap();
    std::fs::create_dir_all(dir.join("data/generated")).unwrap();
    // Only the hopper medium data exist, as in the first session of the study.
    std::fs::write(dir.join("data/generated/hopper-medium-v2.hdf5"), b"").unwrap();

    let all = reg(dir, &["sweep", "locomotion.toml", "--dry-run"]);
    assert_eq!(all.status.code(), Some(1));
    assert!(
        stderr(&all).contains("datasets[1]") && stderr(&all).contains("hopper-medium-replay-v2"),
        "{}",
        stderr(&all)
    );

    let args = [
        "sweep",
        "locomotion.toml",
        "--dry-run",
        "--dataset",
        "hopper-medium-v2",
        "--label",
        "bc",
        "--label",
        "iql",
        "--seed",
        "1",
    ];
    let part = reg(dir, &args);
    assert!(part.status.success(), "{}", stderr(&part));
    let text = stdout(&part);
    let commands: Vec<&str> = text.lines().filter(|l| !l.starts_with('#')).collect();
    assert_eq!(commands.len(), 2, "{text}");
    assert!(commands[0].contains("--algo iql --seed 1 "), "{text}");
    assert!(commands[1].contains("--algo bc --seed 1 "), "{text}");
    // Grid positions are kept: iql seed 1 of the first dataset is run 8 of 48.
    assert!(text.contains("# 8/48 "), "{text}");

    let o = reg(
        dir,
        &[
            "sweep",
            "locomotion.toml",
            "--slurm",
            "part.sbatch",
            "--dataset",
            "hopper-medium-v2",
            "--seed",
            "0",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let script = std::fs::read_to_string(dir.join("part.sbatch")).unwrap();
    assert!(script.contains("#SBATCH --array=0,3,6,9\n"), "{script}");

    let o = reg(
        dir,
        &["sweep", "locomotion.toml", "--dry-run", "--label", "ppo"],
    );
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("--label ppo"), "{}", stderr(&o));

    // The table needs no data: every cell is still empty.
    let o = reg(dir, &["sweep", "locomotion.toml", "--report"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("0 of 48 runs scored"), "{}", stdout(&o));
}

/// An algo entry's `overrides` take any `reg train` config.json key, passed on as `--set`;
/// a key config.json does not have is refused naming the entry and the closest key.
#[test]
fn overrides_take_any_config_key_and_refuse_unknown_ones() {
    let algos = "[[algos]]\nlabel = \"iql-t9\"\nalgo = \"iql\"\n\
                 overrides = { expectile = 0.9, hidden = [16, 16], batch = 32 }\n";
    let text = tiny_spec(&["hopper-medium-v2.hdf5"], &[0], algos);
    let spec = reg::sweep::Spec::parse(Path::new("s.toml"), &text).unwrap();
    let args = &spec.runs()[0].train_args;
    for pair in [
        ["--set", "expectile=0.9"],
        ["--set", "hidden=[16, 16]"],
        ["--batch-size", "32"],
    ] {
        assert!(
            args.windows(2).any(|w| w == pair),
            "{pair:?} not in {args:?}"
        );
    }
    let algos = "[[algos]]\nlabel = \"iql\"\nalgo = \"iql\"\noverrides = { expectlie = 0.9 }\n";
    let text = tiny_spec(&["hopper-medium-v2.hdf5"], &[0], algos);
    let e = reg::sweep::Spec::parse(Path::new("s.toml"), &text)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("algos[0].overrides") && e.contains("did you mean expectile?"),
        "{e}"
    );
    let algos = "[[algos]]\nlabel = \"iql\"\nalgo = \"iql\"\noverrides = { hidden = \"wide\" }\n";
    let text = tiny_spec(&["hopper-medium-v2.hdf5"], &[0], algos);
    let e = reg::sweep::Spec::parse(Path::new("s.toml"), &text)
        .unwrap_err()
        .to_string();
    assert!(e.contains("hidden") && e.contains("wide"), "{e}");
}
