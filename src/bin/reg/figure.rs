//! `reg figure`: figures of the paper that need no training run.

use anyhow::Context;
use reg::plot::regression::{draw_figure, run_experiment, RegressionConfig};
use reg::plot::MAX_SIDE;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    #[command(subcommand)]
    figure: Figure,
}

#[derive(clap::Subcommand)]
enum Figure {
    /// Appendix B / Figure 4: expectile vs REG value regression on synthetic data (3×3 grid).
    Regression(RegressionArgs),
}

#[derive(clap::Args)]
struct RegressionArgs {
    /// Output PNG file.
    #[arg(long)]
    out: PathBuf,
    /// Seed of the data and of the network initialisation.
    #[arg(long, allow_negative_numbers = true, value_parser = reg::cli::parse_seed, default_value_t = 0)]
    seed: u64,
    /// Adam steps per fit.
    #[arg(long, default_value_t = RegressionConfig::default().steps)]
    steps: usize,
    /// Data points per noise profile.
    #[arg(long, default_value_t = RegressionConfig::default().points)]
    points: usize,
    /// Image width in pixels.
    #[arg(long, default_value_t = 1200)]
    width: u32,
    /// Image height in pixels.
    #[arg(long, default_value_t = 1000)]
    height: u32,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    match args.figure {
        Figure::Regression(a) => regression(a),
    }
}

fn regression(a: RegressionArgs) -> anyhow::Result<()> {
    anyhow::ensure!(a.steps > 0, "--steps must be > 0");
    anyhow::ensure!(a.points > 0, "--points must be > 0");
    anyhow::ensure!(
        (300..=MAX_SIDE).contains(&a.width) && (300..=MAX_SIDE).contains(&a.height),
        "--width and --height must lie in 300..={MAX_SIDE} pixels"
    );
    let config = RegressionConfig {
        seed: a.seed,
        steps: a.steps,
        points: a.points,
        ..RegressionConfig::default()
    };
    let exp = run_experiment(&config).context("fitting the regression figure")?;
    println!(
        "fraction of points above each fit ({} points per profile):",
        config.points
    );
    for p in &exp.profiles {
        let fmt = |fits: &[reg::plot::regression::Fit]| {
            fits.iter()
                .map(|f| format!("{}: {:.3}", f.loss.label(), f.frac_above))
                .collect::<Vec<_>>()
                .join("  ")
        };
        println!(
            "  {:<26} expectile [{}]  REG [{}]",
            p.profile.title(),
            fmt(&p.expectile),
            fmt(&p.reg)
        );
    }
    draw_figure(&exp, &a.out, (a.width, a.height))
        .with_context(|| format!("writing {}", a.out.display()))?;
    println!("wrote {}", a.out.display());
    Ok(())
}
