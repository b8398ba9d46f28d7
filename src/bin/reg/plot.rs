//! `reg plot`: learning curves of training runs (normalized score and OPG diagnostics).

use anyhow::Context;
use reg::plot::curves::{draw_learning_curves, DEFAULT_SIZE};
use reg::plot::runs::{group_runs, read_run, score_curve};
use reg::plot::MAX_SIDE;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// Run folders written by `reg train` (each with config.json and log.jsonl). Runs of the
    /// same task and algorithm (different seeds) are averaged into one curve with a ±std band.
    #[arg(required = true, value_name = "RUN_DIR")]
    runs: Vec<PathBuf>,
    /// Output PNG file.
    #[arg(long)]
    out: PathBuf,
    /// Image width in pixels.
    #[arg(long, default_value_t = DEFAULT_SIZE.0)]
    width: u32,
    /// Image height in pixels.
    #[arg(long, default_value_t = DEFAULT_SIZE.1)]
    height: u32,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    anyhow::ensure!(
        (400..=MAX_SIDE).contains(&args.width) && (300..=MAX_SIDE).contains(&args.height),
        "--width must lie in 400..={MAX_SIDE} and --height in 300..={MAX_SIDE} pixels"
    );
    let runs = args
        .runs
        .iter()
        .map(|dir| read_run(dir).with_context(|| format!("reading run {}", dir.display())))
        .collect::<anyhow::Result<Vec<_>>>()?;
    for g in group_runs(&runs) {
        let members: Vec<_> = g.runs.iter().map(|&i| &runs[i]).collect();
        let curve = score_curve(&members);
        match (curve.steps.last(), curve.mean.last(), curve.std.last()) {
            (Some(step), Some(mean), Some(std)) => println!(
                "{}: {} run(s), last eval at step {step}: normalized score {mean:.1} ± {std:.1}",
                g.label,
                members.len()
            ),
            _ => println!("{}: {} run(s), no eval lines", g.label, members.len()),
        }
    }
    draw_learning_curves(&runs, &args.out, (args.width, args.height))
        .with_context(|| format!("writing {}", args.out.display()))?;
    println!("wrote {}", args.out.display());
    Ok(())
}
