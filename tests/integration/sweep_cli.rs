//! `reg sweep` end to end with tiny runs on small random hopper datasets: the grid's run
//! dirs and summaries, the results table, skipping finished runs, resuming an interrupted
//! one, `--report` and its markdown block, `--dry-run` and `--slurm`, and failing runs. The
//! specs themselves (bad ones, the committed ones, filters, overrides) are sweep_spec's.

use serde_json::Value;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

use crate::sweep_support::*;

const REG_AND_BC: &str = r#"
[[algos]]
label = "reg"
algo = "reg"
overrides = { alpha = 0.5, lambda = 0.2, batch = 64, log_every = 50 }

[[algos]]
label = "bc"
algo = "bc"
[algos.overrides]
batch = 64
log_every = 50
"#;

fn read_json(path: &Path) -> Value {
    let text = std::fs::read_to_string(path)
        .unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// Every file under `dir` with its contents.
fn snapshot(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap().flatten() {
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.insert(p.clone(), std::fs::read(&p).unwrap());
            }
        }
    }
    out
}

fn mean_std(v: &[f64]) -> (f64, f64) {
    let n = v.len() as f64;
    let m = v.iter().sum::<f64>() / n;
    (
        m,
        (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / n).sqrt(),
    )
}

/// The markdown row of `dataset` in `table`.
fn row<'a>(table: &'a str, dataset: &str) -> &'a str {
    table
        .lines()
        .find(|l| l.starts_with(&format!("| {dataset} |")))
        .unwrap_or_else(|| panic!("no row {dataset} in\n{table}"))
}

#[test]
fn sweep_runs_the_grid_skips_resumes_and_reports() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    collect(dir, "hopper-random-v2.hdf5", 0);
    collect(dir, "hopper-medium-v2.hdf5", 1);
    let datasets = ["hopper-random-v2", "hopper-medium-v2"];
    let files = datasets.map(|d| format!("{d}.hdf5"));
    let files: Vec<&str> = files.iter().map(String::as_str).collect();
    std::fs::write(
        dir.join("spec.toml"),
        tiny_spec(&files, &[0, 1], REG_AND_BC),
    )
    .unwrap();

    let o = reg(dir, &["sweep", "spec.toml", "--workers", "2"]);
    assert!(o.status.success(), "{}{}", stdout(&o), stderr(&o));
    assert!(stderr(&o).contains("RAYON_NUM_THREADS="), "{}", stderr(&o));
    let out = dir.join("results");

    // Every run dir holds a finished run and its summary.
    let mut scores: BTreeMap<(String, String), Vec<f64>> = BTreeMap::new();
    for d in datasets {
        for label in ["reg", "bc"] {
            for seed in [0u64, 1] {
                let run = out.join(d).join(label).join(format!("seed{seed}"));
                for f in ["config.json", "log.jsonl", "train.log", "final.safetensors"] {
                    assert!(run.join(f).is_file(), "{} missing", run.join(f).display());
                }
                let s = read_json(&run.join("summary.json"));
                assert_eq!(s["dataset"], d);
                assert_eq!(s["label"], label);
                assert_eq!(s["algo"], label);
                assert_eq!(s["seed"], seed);
                assert_eq!(s["steps"], 200);
                assert_eq!(s["eval_episodes"], 2);
                assert_eq!(s["hyperparameters"]["batch_size"], 64);
                assert_eq!(s["hyperparameters"]["seed"], seed);
                assert_eq!(s["hyperparameters"]["checkpoint_every"], 100);
                if label == "reg" {
                    assert_eq!(s["hyperparameters"]["alpha"], 0.5);
                    assert_eq!(s["hyperparameters"]["lambda"], 0.2);
                }
                assert_eq!(s["reg_version"], env!("CARGO_PKG_VERSION"));
                assert!(s["wall_seconds"].as_f64().unwrap() > 0.0);
                assert!(s["steps_per_s"].as_f64().unwrap() > 0.0);
                let cmd: Vec<&str> = s["command"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|v| v.as_str().unwrap())
                    .collect();
                let seed_s = seed.to_string();
                for pair in [
                    ["--seed", seed_s.as_str()],
                    ["--steps", "200"],
                    ["--algo", label],
                ] {
                    assert!(cmd.windows(2).any(|w| w == pair), "{cmd:?} lacks {pair:?}");
                }
                assert!(cmd.contains(&"--quiet"));
                // The summary's score is the log's final evaluation.
                let log = std::fs::read_to_string(run.join("log.jsonl")).unwrap();
                let last_eval: Value = log
                    .lines()
                    .map(|l| serde_json::from_str::<Value>(l).unwrap())
                    .rfind(|v| v["kind"] == "eval")
                    .unwrap();
                assert_eq!(last_eval["step"], 200);
                assert_eq!(s["score_mean"], last_eval["score_mean"]);
                assert_eq!(s["return_mean"], last_eval["return_mean"]);
                scores
                    .entry((d.to_string(), label.to_string()))
                    .or_default()
                    .push(s["score_mean"].as_f64().unwrap());
            }
        }
    }

    // The table: mean ± std over the two seeds, in markdown and JSON.
    let md = std::fs::read_to_string(out.join("summary.md")).unwrap();
    assert!(stdout(&o).contains(&md), "stdout prints the table");
    assert!(md.contains("| dataset | reg | bc |"), "{md}");
    let table = read_json(&out.join("summary.json"));
    assert_eq!(table["labels"], serde_json::json!(["reg", "bc"]));
    for (ri, d) in datasets.iter().enumerate() {
        let jrow = &table["rows"][ri];
        assert_eq!(jrow["dataset"], *d);
        let cells: Vec<String> = row(&md, d)
            .split('|')
            .map(|c| c.trim().to_string())
            .filter(|c| !c.is_empty())
            .skip(1)
            .collect();
        for (ci, label) in ["reg", "bc"].iter().enumerate() {
            let (m, s) = mean_std(&scores[&(d.to_string(), label.to_string())]);
            let cell = &jrow["cells"][ci];
            assert_eq!(cell["label"], *label);
            assert_eq!(cell["seeds"], serde_json::json!([0, 1]));
            assert_eq!(cell["complete"], true);
            assert!((cell["mean"].as_f64().unwrap() - m).abs() < 1e-12);
            assert!((cell["std"].as_f64().unwrap() - s).abs() < 1e-12);
            assert_eq!(cells[ci], format!("{m:.1} ± {s:.1} (2)"), "{md}");
        }
    }

    // A second invocation runs nothing and writes nothing into the run dirs.
    let runs_before = snapshot(&out.join(datasets[0]));
    let o = reg(dir, &["sweep", "spec.toml", "--workers", "2"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(stderr(&o).matches("summary.json exists").count(), 8);
    assert!(stderr(&o).contains("0 finished now, 8 already done"));
    assert_eq!(snapshot(&out.join(datasets[0])), runs_before);
    assert_eq!(std::fs::read_to_string(out.join("summary.md")).unwrap(), md);

    // --report alone regenerates the same table; --plot draws each dataset's curves.
    std::fs::remove_file(out.join("summary.md")).unwrap();
    let o = reg(dir, &["sweep", "spec.toml", "--report", "--plot"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(std::fs::read_to_string(out.join("summary.md")).unwrap(), md);
    for d in datasets {
        let png = std::fs::read(out.join(d).join("curves.png")).unwrap();
        assert!(png.starts_with(b"\x89PNG"), "{d}: not a PNG");
    }

    // --score-evals 2 scores each run by the mean of its evaluations at steps 100 and 200,
    // into its own files and its own block of the markdown file; the final-score table
    // and block stay as they are.
    let doc = dir.join("RESULTS.md");
    let both_blocks = "<!-- results:begin -->\nfinal\n<!-- results:end -->\n\
                       <!-- results:last-2:begin -->\nold\n<!-- results:last-2:end -->\n";
    std::fs::write(&doc, both_blocks).unwrap();
    let o = reg(
        dir,
        &[
            "sweep",
            "spec.toml",
            "--report",
            "--score-evals",
            "2",
            "--markdown",
            "RESULTS.md",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(std::fs::read_to_string(out.join("summary.md")).unwrap(), md);
    let last2 = std::fs::read_to_string(out.join("summary-last-2.md")).unwrap();
    assert!(
        last2.contains("last 2 evaluations (at steps 100, 200)"),
        "{last2}"
    );
    assert_eq!(
        std::fs::read_to_string(&doc).unwrap(),
        format!(
            "<!-- results:begin -->\nfinal\n<!-- results:end -->\n\
             <!-- results:last-2:begin -->\n{}\n<!-- results:last-2:end -->\n",
            last2.trim_end()
        )
    );
    let table2 = read_json(&out.join("summary-last-2.json"));
    assert_eq!(table2["score_evals"], 2);
    assert_eq!(table2["score_steps"], serde_json::json!([100, 200]));
    for (ri, d) in datasets.iter().enumerate() {
        for (ci, label) in ["reg", "bc"].iter().enumerate() {
            let per_run: Vec<f64> = [0, 1]
                .iter()
                .map(|seed| {
                    let log = out
                        .join(d)
                        .join(label)
                        .join(format!("seed{seed}/log.jsonl"));
                    let evals: Vec<f64> = std::fs::read_to_string(log)
                        .unwrap()
                        .lines()
                        .map(|l| serde_json::from_str::<Value>(l).unwrap())
                        .filter(|v| v["kind"] == "eval")
                        .map(|v| v["score_mean"].as_f64().unwrap())
                        .collect();
                    // Step 0 (the untrained policy), then the two the table averages.
                    assert_eq!(evals.len(), 3, "{d} {label} seed {seed}");
                    (evals[1] + evals[2]) / 2.0
                })
                .collect();
            let (m, s) = mean_std(&per_run);
            let cell = &table2["rows"][ri]["cells"][ci];
            assert!((cell["mean"].as_f64().unwrap() - m).abs() < 1e-12);
            assert!((cell["std"].as_f64().unwrap() - s).abs() < 1e-12);
            assert!(
                row(&last2, d).contains(&format!("{m:.1} ± {s:.1} (2)")),
                "{last2}"
            );
        }
    }
    // More evaluations than a run has: an error naming its log, no table.
    let o = reg(
        dir,
        &["sweep", "spec.toml", "--report", "--score-evals", "4"],
    );
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    for needle in ["log.jsonl", "score_evals = 4", "has 3"] {
        assert!(stderr(&o).contains(needle), "{}", stderr(&o));
    }
    assert!(!out.join("summary-last-4.md").exists());

    // A spec with `block = "NAME"` writes its own named block, leaving the unnamed ones (of
    // another study in the same file) as they are; a bad name is refused.
    let spec_text = std::fs::read_to_string(dir.join("spec.toml")).unwrap();
    std::fs::write(
        dir.join("named.toml"),
        format!("block = \"calibrated\"\n{spec_text}"),
    )
    .unwrap();
    let named =
        "<!-- results:calibrated:last-2:begin -->\nold\n<!-- results:calibrated:last-2:end -->\n";
    std::fs::write(&doc, format!("{both_blocks}{named}")).unwrap();
    let before = std::fs::read_to_string(&doc).unwrap();
    let o = reg(
        dir,
        &[
            "sweep",
            "named.toml",
            "--report",
            "--score-evals",
            "2",
            "--markdown",
            "RESULTS.md",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let after = std::fs::read_to_string(&doc).unwrap();
    assert!(after.starts_with(both_blocks), "{after}");
    assert_eq!(
        after,
        format!(
            "{both_blocks}<!-- results:calibrated:last-2:begin -->\n{}\n<!-- results:calibrated:last-2:end -->\n",
            last2.trim_end().replace("`spec.toml`", "`named.toml`")
        )
    );
    assert_ne!(after, before);
    std::fs::write(
        dir.join("bad.toml"),
        format!("block = \"a b\"\n{spec_text}"),
    )
    .unwrap();
    let o = reg(dir, &["sweep", "bad.toml", "--report"]);
    assert!(
        !o.status.success() && stderr(&o).contains("block"),
        "{}",
        stderr(&o)
    );

    // Interrupt one run after its first checkpoint: only ckpt_100 is left.
    let run = out.join(datasets[1]).join("bc").join("seed1");
    let before = read_json(&run.join("summary.json"));
    for e in std::fs::read_dir(&run).unwrap().flatten() {
        if e.file_name() != "ckpt_100.safetensors" {
            std::fs::remove_file(e.path()).unwrap();
        }
    }
    // --report shows the cell with one seed of two, and rewrites the marked block only.
    let (intro, outro) = (
        "# Results\n\nintro text\n\n",
        "\n\n## Findings\n\nkept as it is\n",
    );
    std::fs::write(
        &doc,
        format!("{intro}<!-- results:begin -->\nold table\n<!-- results:end -->{outro}"),
    )
    .unwrap();
    let o = reg(
        dir,
        &["sweep", "spec.toml", "--report", "--markdown", "RESULTS.md"],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let partial = std::fs::read_to_string(out.join("summary.md")).unwrap();
    let (m, _) = mean_std(&scores[&(datasets[1].to_string(), "bc".to_string())][..1]);
    assert!(
        row(&partial, datasets[1]).ends_with(&format!("| {m:.1} ± 0.0 (1 of 2) |")),
        "{partial}"
    );
    assert_eq!(row(&partial, datasets[0]), row(&md, datasets[0]));
    assert_eq!(
        std::fs::read_to_string(&doc).unwrap(),
        format!(
            "{intro}<!-- results:begin -->\n{}\n<!-- results:end -->{outro}",
            partial.trim_end()
        )
    );
    assert!(!run.join("summary.json").exists(), "--report runs nothing");

    // The next sweep resumes that run from its checkpoint and leaves the others alone.
    let others = snapshot(&out.join(datasets[0]));
    let o = reg(dir, &["sweep", "spec.toml", "--workers", "2"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("1 finished now, 7 already done"),
        "{}",
        stderr(&o)
    );
    assert_eq!(snapshot(&out.join(datasets[0])), others);
    let log = std::fs::read_to_string(run.join("train.log")).unwrap();
    assert!(
        log.contains("--resume") && log.contains("resumed from step 100"),
        "{log}"
    );
    let after = read_json(&run.join("summary.json"));
    assert_eq!(after["score_mean"], before["score_mean"], "resume is exact");
    assert_eq!(
        after["command"].as_array().unwrap().last().unwrap(),
        "--resume"
    );
    assert_eq!(std::fs::read_to_string(out.join("summary.md")).unwrap(), md);

    // The spec edited after its runs finished (REG's α, BC's steps): every sweep over it
    // refuses, naming each run and setting, rather than tabulating old runs as new ones.
    let edited = spec_text
        .replace("alpha = 0.5", "alpha = 0.6")
        .replace("steps = 200", "steps = 300");
    std::fs::write(dir.join("edited.toml"), &edited).unwrap();
    for args in [&["--report"][..], &["--dry-run"], &[]] {
        let o = reg(dir, &[&["sweep", "edited.toml"][..], args].concat());
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(1), "{args:?}: {err}");
        for needle in [
            "edited.toml: finished runs were trained with other settings",
            "hopper-random-v2/reg/seed0: alpha 0.5 → 0.6, steps 200 → 300",
            "hopper-random-v2/bc/seed0: steps 200 → 300",
        ] {
            assert!(err.contains(needle), "{args:?}: {needle:?} in {err}");
        }
    }
    assert_eq!(
        snapshot(&out.join(datasets[0])),
        others,
        "nothing rewritten"
    );
}

#[test]
fn dry_run_and_slurm_describe_the_same_grid() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    collect(dir, "hopper-random-v2.hdf5", 0);
    // Never opened unless its runs are started.
    std::fs::write(dir.join("walker2d-medium-v2.hdf5"), b"").unwrap();
    let algos = format!(
        "{REG_AND_BC}\n[[algos]]\nlabel = \"iql\"\nalgo = \"iql\"\noverrides = {{ batch = 64, pg_baseline = \"none\" }}\n"
    );
    let spec = tiny_spec(
        &["hopper-random-v2.hdf5", "walker2d-medium-v2.hdf5"],
        &[3, 4],
        &algos,
    );
    std::fs::write(dir.join("spec.toml"), spec).unwrap();

    let o = reg(dir, &["sweep", "spec.toml", "--dry-run"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = stdout(&o);
    let commands: Vec<&str> = text.lines().filter(|l| !l.starts_with('#')).collect();
    assert_eq!(commands.len(), 12, "{text}");
    assert_eq!(text.matches(": fresh").count(), 12, "{text}");
    let mut i = 0;
    for d in ["hopper-random-v2", "walker2d-medium-v2"] {
        for label in ["reg", "bc", "iql"] {
            for seed in [3, 4] {
                let c = commands[i];
                assert!(
                    c.contains(&format!(" --out results/{d}/{label}/seed{seed} ")),
                    "{c}"
                );
                assert!(
                    c.contains(&format!(
                        " --dataset {d}.hdf5 --algo {label} --seed {seed} --steps 200 "
                    )),
                    "{c}"
                );
                assert!(c.contains(" --eval-every 100 --eval-episodes 2 "), "{c}");
                assert!(c.contains(" --checkpoint-every 100"), "{c}");
                assert_eq!(
                    c.contains(" --alpha 0.5 --lambda 0.2 "),
                    label == "reg",
                    "{c}"
                );
                assert_eq!(c.contains(" --pg-baseline none "), label == "iql", "{c}");
                i += 1;
            }
        }
    }
    assert!(!dir.join("results").exists(), "--dry-run runs nothing");

    let o = reg(dir, &["sweep", "spec.toml", "--slurm", "job.sh"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("sbatch job.sh"), "{}", stdout(&o));
    let script = std::fs::read_to_string(dir.join("job.sh")).unwrap();
    assert!(script.starts_with("#!/bin/bash\n"));
    assert!(script.contains("\n#SBATCH --array=0-11\n"), "{script}");
    assert_eq!(script.matches("CMD=(").count(), 12);
    for (i, c) in commands.iter().enumerate() {
        assert!(
            script.contains(&format!("\n{i}) RUN_DIR="))
                && script.contains(&format!("CMD=({c}) ;;")),
            "index {i}: {c}\n{script}"
        );
    }
    assert!(script.contains("--report"), "documents the reporting step");
    assert!(!dir.join("results").exists(), "--slurm runs nothing");
    // Never over an existing file: the script itself, or the spec.
    let spec_before = std::fs::read(dir.join("spec.toml")).unwrap();
    for file in ["job.sh", "spec.toml"] {
        let o = reg(dir, &["sweep", "spec.toml", "--slurm", file]);
        assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
        assert!(
            stderr(&o).contains(&format!("--slurm {file}: the file exists")),
            "{}",
            stderr(&o)
        );
    }
    assert_eq!(std::fs::read_to_string(dir.join("job.sh")).unwrap(), script);
    assert_eq!(std::fs::read(dir.join("spec.toml")).unwrap(), spec_before);
    let syntax =
        crate::train_support::output(Command::new("bash").arg("-n").arg(dir.join("job.sh")));
    assert!(syntax.status.success(), "{}", stderr(&syntax));

    // Array index 1 (hopper-random-v2, reg, seed 4) as Slurm would run it; --report then
    // writes its summary and counts it in the table.
    let o = crate::train_support::output(
        Command::new("bash")
            .arg("job.sh")
            .current_dir(dir)
            .env("SLURM_ARRAY_TASK_ID", "1")
            .env("SLURM_CPUS_PER_TASK", "1"),
    );
    assert!(o.status.success(), "{}{}", stdout(&o), stderr(&o));
    let run = dir.join("results/hopper-random-v2/reg/seed4");
    assert!(run.join("final.safetensors").is_file());
    assert!(!run.join("summary.json").exists());
    let log = std::fs::read_to_string(run.join("train.log")).unwrap();
    assert!(log.contains("final evaluation"), "{log}");
    // A second execution of the same index leaves the finished run alone.
    let o = crate::train_support::output(
        Command::new("bash")
            .arg("job.sh")
            .current_dir(dir)
            .env("SLURM_ARRAY_TASK_ID", "1"),
    );
    assert!(stdout(&o).contains("finished already"), "{}", stdout(&o));
    assert_eq!(std::fs::read_to_string(run.join("train.log")).unwrap(), log);

    let o = reg(dir, &["sweep", "spec.toml", "--report"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let s = read_json(&run.join("summary.json"));
    assert_eq!(s["seed"], 4);
    assert!(s["wall_seconds"].is_null());
    assert!(s["score_mean"].is_f64());
    let md = std::fs::read_to_string(dir.join("results/summary.md")).unwrap();
    let cells: Vec<&str> = row(&md, "hopper-random-v2")
        .split('|')
        .map(str::trim)
        .collect();
    assert!(cells[2].ends_with("± 0.0 (1 of 2)"), "{md}");
    assert_eq!(cells[3], "–");
    assert_eq!(
        row(&md, "walker2d-medium-v2"),
        "| walker2d-medium-v2 | – | – | – |"
    );

    // The dry run now plans the rest at the speed that run logged: its label's runs on its
    // dataset first, then on the others; the labels nothing has timed are counted apart.
    let (mut steps, mut seconds) = (0.0, 0.0);
    for l in std::fs::read_to_string(run.join("log.jsonl"))
        .unwrap()
        .lines()
    {
        let v: Value = serde_json::from_str(l).unwrap();
        if let (Some(n), Some(rate)) = (v["interval_steps"].as_f64(), v["steps_per_s"].as_f64()) {
            steps += n;
            seconds += n / rate;
        }
    }
    assert_eq!(steps, 200.0, "the log times every step");
    let speed = steps / seconds;
    let o = reg(dir, &["sweep", "spec.toml", "--dry-run"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = stdout(&o);
    let line = |name: &str| {
        text.lines()
            .find(|l| l.starts_with('#') && l.contains(name))
            .unwrap_or_else(|| panic!("no line for {name}: {text}"))
    };
    assert!(line("hopper-random-v2/reg/seed4").ends_with(": done (skipped)"));
    let timed = format!("; 200 steps left, about 1 min at {speed:.1} steps/s");
    assert!(
        line("hopper-random-v2/reg/seed3")
            .ends_with(&format!("{timed} (as 1 run of reg logged on this dataset)")),
        "{text}"
    );
    assert!(
        line("walker2d-medium-v2/reg/seed3").ends_with(&format!(
            "{timed} (as 1 run of reg logged on the other datasets)"
        )),
        "{text}"
    );
    assert!(
        line("walker2d-medium-v2/bc/seed4")
            .ends_with("; 200 steps left, untimed (no run of bc has logged a step)"),
        "{text}"
    );
    assert!(
        text.contains(
            "\n# left: 11 of 12 selected runs, 2200 steps: about 1 min of one worker for the 3 timed; 8 untimed"
        ),
        "{text}"
    );
}

#[test]
fn a_failed_run_is_reported_and_the_sweep_goes_on() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    collect(dir, "hopper-random-v2.hdf5", 0);
    std::fs::write(dir.join("hopper-medium-v2.hdf5"), b"not an HDF5 file").unwrap();
    let algos = "[[algos]]\nlabel = \"bc\"\nalgo = \"bc\"\noverrides = { batch = 64 }\n";
    let spec = tiny_spec(
        &["hopper-medium-v2.hdf5", "hopper-random-v2.hdf5"],
        &[0],
        algos,
    );
    std::fs::write(dir.join("spec.toml"), spec).unwrap();

    let o = reg(dir, &["sweep", "spec.toml"]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    assert!(
        err.contains("FAILED hopper-medium-v2/bc/seed0 (exit code 1)"),
        "{err}"
    );
    // The tail of the failed run's train.log is shown.
    assert!(
        err.contains("    error: loading dataset hopper-medium-v2.hdf5"),
        "{err}"
    );
    assert!(err.contains("1 of 2 runs failed"), "{err}");
    // The other run went on and is in the table.
    assert!(dir
        .join("results/hopper-random-v2/bc/seed0/summary.json")
        .is_file());
    assert!(!dir
        .join("results/hopper-medium-v2/bc/seed0/summary.json")
        .exists());
    let md = stdout(&o);
    assert_eq!(row(&md, "hopper-medium-v2"), "| hopper-medium-v2 | – |");
    assert!(
        row(&md, "hopper-random-v2").ends_with(" ± 0.0 (1) |"),
        "{md}"
    );

    // A run whose train.log is locked (another reg sweep is running it) is left alone.
    let run = dir.join("results/hopper-random-v2/bc/seed0");
    std::fs::remove_file(run.join("summary.json")).unwrap();
    let log = std::fs::OpenOptions::new()
        .append(true)
        .open(run.join("train.log"))
        .unwrap();
    log.lock().unwrap();
    // It is not this sweep's failure: only the other run (its dataset still missing) fails.
    let o = reg(dir, &["sweep", "spec.toml"]);
    assert_eq!(o.status.code(), Some(1));
    let err = stderr(&o);
    assert!(
        err.contains("busy hopper-random-v2/bc/seed0: another reg sweep is running it"),
        "{err}"
    );
    assert!(
        err.contains("0 finished now, 0 already done, 1 left to another reg sweep, 1 failed"),
        "{err}"
    );
    assert!(err.contains("1 of 2 runs failed"), "{err}");
    assert!(!err.contains("FAILED hopper-random-v2"), "{err}");
    assert!(!run.join("summary.json").exists());
    // With the busy run alone selected, the sweep has nothing of its own to fail.
    let o = reg(
        dir,
        &["sweep", "spec.toml", "--dataset", "hopper-random-v2"],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("busy: hopper-random-v2/bc/seed0 (another reg sweep is running it)"),
        "{}",
        stderr(&o)
    );
    assert!(!run.join("summary.json").exists());
    drop(log);
    // Unlocked, the finished run only gets its summary written (nothing is trained).
    let before = std::fs::read_to_string(run.join("log.jsonl")).unwrap();
    let o = reg(dir, &["sweep", "spec.toml"]);
    let err = stderr(&o);
    assert!(
        err.contains("hopper-random-v2/bc/seed0: writing the summary of the finished run"),
        "{err}"
    );
    assert!(run.join("summary.json").is_file());
    assert_eq!(
        std::fs::read_to_string(run.join("log.jsonl")).unwrap(),
        before
    );
}
