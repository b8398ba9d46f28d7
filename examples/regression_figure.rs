//! The paper's Appendix B / Figure 4 from the library: expectile vs REG value regression on
//! synthetic data, drawn as a 3×3 grid.
//!
//!     cargo run --release --example regression_figure -- regression.png

use reg::plot::regression::{draw_figure, run_experiment, RegressionConfig};
use std::path::PathBuf;

fn main() -> anyhow::Result<()> {
    let out = PathBuf::from(
        std::env::args()
            .nth(1)
            .unwrap_or_else(|| "regression.png".into()),
    );
    let exp = run_experiment(&RegressionConfig::default())?;
    for p in &exp.profiles {
        let above: Vec<String> = p
            .expectile
            .iter()
            .chain(&p.reg)
            .map(|f| format!("{}: {:.2}", f.loss.label(), f.frac_above))
            .collect();
        println!(
            "{:<26} fraction above: {}",
            p.profile.title(),
            above.join(", ")
        );
    }
    draw_figure(&exp, &out, (1200, 1000))?;
    println!("wrote {}", out.display());
    Ok(())
}
