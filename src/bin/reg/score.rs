//! `reg score`: D4RL normalized score of undiscounted episode returns.

use anyhow::Context;
use reg::envs::score;

/// Arguments of `reg score`.
#[derive(clap::Args)]
pub struct Args {
    /// Env or D4RL dataset name (hopper, walker2d-medium-v2, antmaze-large-play-v2, a D4RL
    /// file name such as hopper_medium-v2.hdf5).
    #[arg(long)]
    env: String,
    /// Undiscounted episode return. Give several (`--return 1 0 1` or repeated) to score
    /// each and their mean.
    #[arg(
        long = "return",
        value_name = "R",
        required = true,
        num_args = 1..,
        allow_negative_numbers = true
    )]
    returns: Vec<f64>,
    /// Print one JSON object instead of text.
    #[arg(long)]
    json: bool,
}

/// Runs `reg score`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let refs = score::reference_returns(&args.env).context("reg score --env")?;
    let scores = args
        .returns
        .iter()
        .map(|&r| score::normalized_score(&args.env, r).context("reg score --return"))
        .collect::<anyhow::Result<Vec<f64>>>()?;
    let n = scores.len() as f64;
    let mean = scores.iter().sum::<f64>() / n;
    // Population standard deviation (np.std), as D4RL-style tables report it.
    let std = (scores.iter().map(|s| (s - mean).powi(2)).sum::<f64>() / n).sqrt();
    if args.json {
        let out = serde_json::json!({
            "env": args.env,
            "ref_min_score": refs.min,
            "ref_max_score": refs.max,
            "returns": args.returns,
            "normalized_scores": scores,
            "normalized_score": mean,
            "normalized_score_std": std,
        });
        println!("{out}");
        return Ok(());
    }
    for (r, s) in args.returns.iter().zip(&scores) {
        println!("{}: return {r} -> normalized score {s:.3}", args.env);
    }
    if scores.len() > 1 {
        println!(
            "{}: mean normalized score {mean:.3} (std {std:.3}) over {} returns",
            args.env,
            scores.len()
        );
    }
    println!(
        "(D4RL reference returns for {}: min {}, max {})",
        refs.env, refs.min, refs.max
    );
    Ok(())
}
