//! `reg sweep`: a grid of `reg train` runs from a TOML spec, and its results table.

use anyhow::{bail, Context};
use reg::sweep::{self, Event, ResultsTable, RunState, Spec, Speeds, SweepOptions, SweepRun};
use std::path::{Path, PathBuf};

/// Arguments of `reg sweep`.
#[derive(clap::Args)]
pub struct Args {
    /// The sweep spec (TOML; see studies/locomotion.toml).
    spec: PathBuf,
    /// Runs in parallel; each gets RAYON_NUM_THREADS = max(1, cores / workers).
    #[arg(long, default_value_t = 1)]
    workers: usize,
    /// Print each run's state and `reg train` command, and how long what is left will take
    /// at the training speed the grid's runs have logged; run nothing.
    #[arg(long, conflicts_with_all = ["slurm", "report"])]
    dry_run: bool,
    /// Write a Slurm job-array script for the grid to FILE instead of running.
    #[arg(long, value_name = "FILE", conflicts_with = "report")]
    slurm: Option<PathBuf>,
    /// Run nothing: summarise finished runs and print and write the results table.
    #[arg(long)]
    report: bool,
    /// Also rewrite the block between `<!-- results:begin -->` and `<!-- results:end -->`
    /// (`<!-- results:last-K:begin -->` … `end` for a table of the last K evaluations) in
    /// this markdown file with the table.
    #[arg(long, value_name = "FILE")]
    markdown: Option<PathBuf>,
    /// Score each run by the mean of its last K evaluations instead of the spec's
    /// `score_evals` (default 1: the final one); a table with K > 1 is written to
    /// <out>/summary-last-K.{md,json}, beside the final-score one.
    #[arg(long, value_name = "K", value_parser = clap::value_parser!(u64).range(1..))]
    score_evals: Option<u64>,
    /// Also draw each dataset's learning curves into <out>/<dataset>/curves.png.
    #[arg(long)]
    plot: bool,
    /// Run (or list, or script) only the runs of this dataset name (repeatable); the
    /// table still covers the whole grid.
    #[arg(long = "dataset", value_name = "NAME")]
    datasets: Vec<String>,
    /// Only the runs of this algo label (repeatable).
    #[arg(long = "label", value_name = "LABEL")]
    labels: Vec<String>,
    /// Only the runs of this seed (repeatable).
    #[arg(long = "seed", value_name = "SEED", allow_negative_numbers = true, value_parser = reg::cli::parse_seed)]
    seeds: Vec<u64>,
}

impl Args {
    /// The runs the filters select (all of them without filters); a filter value that
    /// matches nothing in the spec is an error.
    fn select(
        &self,
        spec: &Spec,
        runs: &[sweep::SweepRun],
    ) -> anyhow::Result<Vec<sweep::SweepRun>> {
        for d in &self.datasets {
            if !spec.datasets.iter().any(|s| &s.name == d) {
                bail!(
                    "--dataset {d}: the spec's datasets are {}",
                    names(spec.datasets.iter().map(|s| s.name.as_str()))
                );
            }
        }
        for l in &self.labels {
            if !spec.algos.iter().any(|a| &a.label == l) {
                bail!(
                    "--label {l}: the spec's labels are {}",
                    names(spec.algos.iter().map(|a| a.label.as_str()))
                );
            }
        }
        for s in &self.seeds {
            if !spec.seeds.contains(s) {
                bail!("--seed {s}: the spec's seeds are {:?}", spec.seeds);
            }
        }
        let keep = |r: &&sweep::SweepRun| {
            (self.datasets.is_empty() || self.datasets.contains(&r.dataset))
                && (self.labels.is_empty() || self.labels.contains(&r.label))
                && (self.seeds.is_empty() || self.seeds.contains(&r.seed))
        };
        Ok(runs.iter().filter(keep).cloned().collect())
    }
}

fn names<'a>(it: impl Iterator<Item = &'a str>) -> String {
    it.collect::<Vec<_>>().join(", ")
}

/// `--dry-run`: each selected run's state and command, and how long what is left will take
/// at the speed the grid's own runs logged.
fn dry_run(runs: &[SweepRun], selected: &[SweepRun], program: &Path) -> anyhow::Result<()> {
    let speeds = Speeds::measure(runs)?;
    let (mut left, mut steps, mut seconds, mut untimed) = (0, 0, 0.0, 0);
    for run in selected {
        let state = run.state()?;
        let mut line = match &state {
            RunState::Done => "done (skipped)".to_string(),
            RunState::Finished => "finished, summary to write".to_string(),
            RunState::Resume { checkpoint } => {
                format!("resume from {} (adds --resume)", checkpoint.display())
            }
            RunState::Fresh => "fresh".to_string(),
        };
        let n = sweep::steps_left(run, &state);
        if n > 0 {
            left += 1;
            steps += n;
            line += &match speeds.speed(run) {
                Some(s) => {
                    seconds += n as f64 / s.steps_per_s;
                    let measured = if s.same_dataset {
                        "this dataset"
                    } else {
                        "the other datasets"
                    };
                    let runs = if s.runs == 1 { "run" } else { "runs" };
                    format!(
                        "; {n} steps left, about {} at {:.1} steps/s (as {} {runs} of {} logged on {measured})",
                        sweep::duration_words(n as f64 / s.steps_per_s),
                        s.steps_per_s,
                        s.runs,
                        run.label
                    )
                }
                None => {
                    untimed += 1;
                    format!(
                        "; {n} steps left, untimed (no run of {} has logged a step)",
                        run.label
                    )
                }
            };
        }
        println!("# {}/{} {}: {line}", run.index + 1, runs.len(), run.name());
        println!("{}", sweep::shell_line(&run.command(program)));
    }
    let mut total = format!(
        "# left: {left} of {} selected runs, {steps} steps",
        selected.len()
    );
    if left > untimed {
        total += &format!(
            ": about {} of one worker for the {} timed",
            sweep::duration_words(seconds),
            left - untimed
        );
    }
    if untimed > 0 {
        total += &format!("; {untimed} untimed");
    }
    println!("{total} (training speed as logged, evaluations not counted)");
    Ok(())
}

/// Runs `reg sweep`.
pub fn run(args: Args) -> anyhow::Result<()> {
    if args.workers == 0 {
        bail!("--workers must be at least 1");
    }
    let mut spec = Spec::load(&args.spec)?;
    if let Some(k) = args.score_evals {
        spec.score_evals = k as usize;
    }
    let runs = spec.runs();
    let selected = args.select(&spec, &runs)?;
    // The whole grid: the table written after any run covers every finished one.
    sweep::check_finished(&args.spec, &runs)?;
    if !args.report {
        spec.check_datasets(&selected)?;
    }
    let program = std::env::current_exe().context("locating the reg binary")?;

    if args.dry_run {
        dry_run(&runs, &selected, &program)?;
        return Ok(());
    }
    if let Some(file) = &args.slurm {
        // Never over an existing file (the spec itself, a script being edited).
        let mut out = match std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(file)
        {
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => anyhow::bail!(
                "--slurm {}: the file exists; remove it or name another",
                file.display()
            ),
            opened => opened.with_context(|| format!("writing {}", file.display()))?,
        };
        std::io::Write::write_all(
            &mut out,
            sweep::slurm_script(&spec, &selected, &program).as_bytes(),
        )
        .with_context(|| format!("writing {}", file.display()))?;
        println!(
            "wrote {} ({} runs). Submit it with\n    sbatch {}\nand when all have finished, write the table with\n    reg sweep {} --report",
            file.display(),
            selected.len(),
            file.display(),
            args.spec.display()
        );
        return Ok(());
    }

    let mut failed = 0;
    if args.report {
        let n = sweep::summarize_finished(&runs, &program)?;
        if n > 0 {
            eprintln!("wrote the summary.json of {n} finished run(s)");
        }
    } else {
        let opts = SweepOptions {
            program,
            workers: args.workers,
        };
        eprintln!(
            "reg sweep {}: {} runs, {} worker(s), RAYON_NUM_THREADS={} each",
            args.spec.display(),
            selected.len(),
            opts.workers,
            opts.threads_per_run()
        );
        let outcome = sweep::run_sweep(&selected, &opts, &print_event)?;
        eprintln!(
            "{} finished now, {} already done, {} left to another reg sweep, {} failed",
            outcome.finished,
            outcome.skipped,
            outcome.busy.len(),
            outcome.failed.len()
        );
        for name in &outcome.busy {
            eprintln!("busy: {name} (another reg sweep is running it)");
        }
        for f in &outcome.failed {
            eprintln!("failed: {} ({})", f.name, f.message);
        }
        failed = outcome.failed.len();
    }

    let table = ResultsTable::collect(&spec, &runs)?;
    print!("{}", table.markdown());
    let [md, json] = sweep::write_table(&spec, &table)?;
    println!(
        "\n{} of {} runs scored; wrote {} and {}",
        table.finished_runs(),
        runs.len(),
        md.display(),
        json.display()
    );
    if let Some(file) = &args.markdown {
        let text =
            std::fs::read_to_string(file).with_context(|| format!("reading {}", file.display()))?;
        let text = sweep::replace_marked_block(file, &text, &table.markers(), &table.markdown())?;
        std::fs::write(file, text).with_context(|| format!("writing {}", file.display()))?;
        println!(
            "rewrote the block after {} in {}",
            table.markers()[0],
            file.display()
        );
    }
    if args.plot {
        for png in sweep::plot_datasets(&spec, &runs)? {
            println!("wrote {}", png.display());
        }
    }
    if failed > 0 {
        bail!("{failed} of {} runs failed (see above)", selected.len());
    }
    Ok(())
}

/// Progress on stderr, one line per event.
fn print_event(event: Event) {
    match event {
        Event::Skipped(run) => eprintln!("skip {}: summary.json exists", run.name()),
        Event::Started {
            run,
            state,
            position,
            pending,
        } => {
            let how = match state {
                RunState::Done => "finished meanwhile by another reg sweep".to_string(),
                RunState::Finished => "writing the summary of the finished run".to_string(),
                RunState::Resume { checkpoint } => {
                    format!("resuming from {}", checkpoint.display())
                }
                _ => "starting".to_string(),
            };
            eprintln!("[{position}/{pending}] {}: {how}", run.name());
        }
        Event::Finished { run, summary } => {
            let score = match (summary.score_mean, summary.score_std) {
                (Some(m), Some(s)) => format!("normalized score {m:.1} ± {s:.1}"),
                _ => "no normalized score".to_string(),
            };
            let time = summary
                .wall_seconds
                .map_or(String::new(), |s| format!(" in {s:.0} s"));
            eprintln!("done {}{time}: {score}", run.name());
        }
        Event::Busy(run) => eprintln!(
            "busy {}: another reg sweep is running it (its train.log is locked); left to it",
            run.name()
        ),
        Event::Failed(f) => {
            let code = f
                .exit_code
                .map_or("no exit code".to_string(), |c| format!("exit code {c}"));
            eprintln!(
                "FAILED {} ({code}): {}\n  last lines of its train.log:\n{}",
                f.name,
                f.message,
                f.log_tail
                    .lines()
                    .map(|l| format!("    {l}"))
                    .collect::<Vec<_>>()
                    .join("\n")
            );
        }
    }
}
