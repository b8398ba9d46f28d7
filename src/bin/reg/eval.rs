//! `reg eval` (and the `reg-eval` binary, which includes this file): evaluate a trained
//! checkpoint in the native environment (deterministic actions, episodes in parallel), print
//! per-episode returns and the normalized score.

use anyhow::{bail, Context};
use reg::algo::evaluate_checkpoint;
use reg::envs::EnvKind;
use reg::eval::{EvalOptions, EvalReport};
use reg::plot::maze;
use std::path::{Path, PathBuf};

/// Arguments of `reg eval` / `reg-eval`.
#[derive(clap::Args)]
pub struct Args {
    /// Environment or D4RL dataset name (hopper, hopper-medium-v2, antmaze-umaze, ...);
    /// default: the env the checkpoint was trained on (given, it must agree with it).
    #[arg(long)]
    env: Option<String>,
    /// Checkpoint written by `reg train` (`ckpt_<step>.safetensors` or `final.safetensors`).
    #[arg(long)]
    ckpt: PathBuf,
    /// Episodes to run (in parallel on the available cores).
    #[arg(long, default_value_t = 10)]
    episodes: usize,
    /// Episode i resets the env with seed `seed + i`.
    #[arg(long, allow_negative_numbers = true, value_parser = reg::cli::parse_seed, default_value_t = 0)]
    seed: u64,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    json: bool,
    /// A fixed goal `x,y` for AntMaze.
    #[arg(long)]
    goal: Option<String>,
    /// Also draw the episodes into this PNG: for AntMaze the maze from above with every
    /// episode's xy path, for the other envs x position and reward over time.
    #[arg(long, value_name = "FILE.png")]
    plot: Option<PathBuf>,
}

fn parse_goal(s: &str) -> anyhow::Result<[f64; 2]> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    if parts.len() != 2 {
        bail!("--goal {s:?}: expected two numbers x,y");
    }
    let mut goal = [0.0; 2];
    for (g, p) in goal.iter_mut().zip(&parts) {
        *g = p
            .parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
            .with_context(|| format!("--goal {s:?}: {p:?} is not a finite number"))?;
    }
    Ok(goal)
}

/// Runs `reg eval`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let goal = args.goal.as_deref().map(parse_goal).transpose()?;
    let opts = EvalOptions {
        episodes: args.episodes,
        seed: args.seed,
        goal,
        reference: None,
    };
    let report = evaluate_checkpoint(args.env.as_deref(), &args.ckpt, &opts)?;
    if let Some(out) = &args.plot {
        let title = format!("{}: {}", report.env, args.ckpt.display());
        plot(&report.env, &report, out, &title)
            .with_context(|| format!("--plot {}", out.display()))?;
    }
    if args.json {
        let v = serde_json::json!({
            "env": report.env,
            "ckpt": args.ckpt.display().to_string(),
            "episodes": report.episodes,
            "return_mean": report.return_mean,
            "return_std": report.return_std,
            "score_mean": report.score_mean,
            "score_std": report.score_std,
            "upside_down": report.upside_down,
        });
        println!("{v}");
        return Ok(());
    }
    println!(
        "{:>8} {:>8} {:>12} {:>8}",
        "episode", "seed", "return", "length"
    );
    for (i, e) in report.episodes.iter().enumerate() {
        println!("{i:>8} {:>8} {:>12.3} {:>8}", e.seed, e.ret, e.length);
    }
    println!(
        "return {:.3} ± {:.3} over {} episodes",
        report.return_mean,
        report.return_std,
        report.episodes.len()
    );
    if let (Some(m), Some(s)) = (report.score_mean, report.score_std) {
        println!("normalized score {m:.2} ± {s:.2}");
    }
    if let Some(n) = report.upside_down {
        println!(
            "upside down at some step in {n} of {} episodes",
            report.episodes.len()
        );
    }
    Ok(())
}

fn plot(env: &str, report: &EvalReport, out: &Path, title: &str) -> anyhow::Result<()> {
    let traces = report.episodes.iter().map(|e| &e.trace);
    match reg::envs::registry::resolve(env)? {
        EnvKind::AntMaze(maze, _) => {
            let paths: Vec<Vec<[f64; 2]>> = traces.clone().map(|t| t.positions.clone()).collect();
            let goals: Vec<[f64; 2]> = traces.filter_map(|t| t.goal).collect();
            maze::maze_trajectories_for(maze, &goals, &paths, out, title)?;
        }
        _ => {
            let episodes: Vec<(Vec<f64>, Vec<f64>)> = traces
                .map(|t| {
                    (
                        t.positions.iter().map(|p| p[0]).collect(),
                        t.rewards.clone(),
                    )
                })
                .collect();
            maze::locomotion_traces(&episodes, out, title)?;
        }
    }
    eprintln!("wrote {}", out.display());
    Ok(())
}
