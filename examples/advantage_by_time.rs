//! Where a trained critic puts the policy's weights in the data (`reg::algo::inspect`): for
//! every transition of a dataset, `q − V` with `q = min(Q1', Q2')(s, a)` and the weight the
//! checkpoint's algorithm gives it (REG `max(0, q − V)`, IQL `exp(β (q − V))`, both
//! clipped), grouped by how many steps remain before the episode falls (terminal) and by the
//! time step within the episode. A weight share above the data share means weighted
//! behaviour cloning imitates that group more than plain BC does. docs/RESULTS.md uses it to
//! look into why REG loses on the generated hopper data.
//!
//!     cargo run --release --example advantage_by_time -- CKPT DATASET.hdf5 [OTHER_CKPT]
//!
//! With `OTHER_CKPT` (e.g. a BC run on the same data) it also prints, per action dimension,
//! the mean difference of the two policies' deterministic actions over the dataset's states.

use anyhow::bail;
use candle_core::Device;
use reg::algo::checkpoint::load_checkpoint;
use reg::algo::inspect::{
    by_steps_to_fall, by_time_step, correlation, critic_rows, early_rows_by_episode_length,
    effective_sample_fraction, iql_weights_at, lost_to_backup, CriticRow, GroupStats,
};
use reg::algo::Algo;
use reg::data::load_training_data;
use std::path::{Path, PathBuf};

fn table(groups: &[GroupStats]) {
    println!("| group | data share | weight share | ratio | reward | return-to-go | Q | V | Q − V | w > 0 |");
    println!("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|");
    for g in groups {
        println!(
            "| {} | {:.3} | {:.3} | {:.2} | {:.3} | {:.1} | {:.1} | {:.1} | {:.2} | {:.2} |",
            g.label,
            g.data_share,
            g.weight_share,
            g.ratio(),
            g.reward,
            g.return_to_go,
            g.q,
            g.v,
            g.gap,
            g.positive
        );
    }
}

/// Time steps counted as an episode's start.
const EARLY: usize = 10;

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (ckpt, data, other) = match args.as_slice() {
        [c, d] => (c, d, None),
        [c, d, o] => (c, d, Some(o)),
        _ => bail!("usage: advantage_by_time CKPT DATASET.hdf5 [OTHER_CKPT]"),
    };
    let ck = load_checkpoint(&PathBuf::from(ckpt), &Device::Cpu)?;
    // The transitions exactly as `reg train` saw them (rewards scaled, at the run's
    // `reward_scale`).
    let mut scaled = load_training_data(Path::new(data), None)?;
    scaled.apply_reward_scale(Path::new(data), ck.learner.config.reward_scale)?;
    let (tr, episodes) = (scaled.transitions, scaled.episodes);
    let rows = critic_rows(&ck.learner, &tr, &episodes)?;
    let falls = episodes
        .iter()
        .filter(|e| tr.dones[e.end - 1] > 0.5)
        .count();
    println!(
        "{ckpt}: {} at step {}; {data}: {} transitions, {} episodes ({falls} end in a fall)",
        ck.learner.config.algo.name(),
        ck.info.step,
        rows.len(),
        episodes.len(),
    );
    println!("\nby steps left before the fall (episodes that end in a terminal):\n");
    table(&by_steps_to_fall(&rows));
    println!("\nby time step within the episode:\n");
    table(&by_time_step(&rows));
    println!("\nthe first {EARLY} steps of each episode, by the episode's length:\n");
    table(&early_rows_by_episode_length(&rows, EARLY));
    let n = rows.len() as f64;
    let gap = |r: &CriticRow| (r.q - r.v) as f64;
    let mean_gap = rows.iter().map(gap).sum::<f64>() / n;
    let std_gap = (rows
        .iter()
        .map(|r| (gap(r) - mean_gap).powi(2))
        .sum::<f64>()
        / n)
        .sqrt();
    let total: f64 = rows.iter().map(|r| r.weight as f64).sum();
    println!(
        "\nmean weight {:.3}; std of Q − V {std_gap:.3}; correlation of the weight with: reward {:.3}, Q − V with reward {:.3}",
        total / n,
        correlation(&rows, |r| r.weight as f64, |r| r.reward as f64),
        correlation(&rows, gap, |r| r.reward as f64),
    );
    // How many transitions weighted BC effectively learns from, and how many weights are cut.
    let cap = ck.learner.config.max_weight as f32;
    let capped: Vec<&CriticRow> = rows.iter().filter(|r| r.weight >= cap).collect();
    println!(
        "effective sample size of the weights (Σw)²/(n Σw²) {:.4} of the transitions; at max_weight {cap}: {:.4} of them, holding {:.3} of the weight",
        effective_sample_fraction(rows.iter().map(|r| r.weight)),
        capped.len() as f64 / n,
        // `+ 0.0`: an empty sum of f64 is −0.0.
        capped.iter().map(|r| r.weight as f64).sum::<f64>() / total + 0.0,
    );
    // IQL's critic does not depend on β: how flat would the cloning's weights be at others?
    if ck.learner.config.algo == Algo::Iql {
        let mut line = String::from("effective sample size of IQL's weights on this critic at β");
        for beta in [0.3, 1.0, 3.0, 10.0] {
            let w = iql_weights_at(&rows, beta, ck.learner.config.max_weight)?;
            line += &format!(" {beta}: {:.4};", effective_sample_fraction(w));
        }
        println!("{}", line.trim_end_matches(';'));
    }
    // How much of Q's gap to the data's returns is V's gap, and how much the critic's lag?
    let lost = lost_to_backup(&rows, ck.learner.config.gamma);
    let mean_of = |f: &dyn Fn(usize) -> f64| (0..rows.len()).map(f).sum::<f64>() / n;
    // Along the data, a critic at its own fixed point has Q = return-to-go − lost.
    println!(
        "mean return-to-go {:.2}; the discounted Q − V ahead (what the backup loses) {:.2}; return-to-go less that {:.2}; Q {:.2}",
        mean_of(&|i| rows[i].return_to_go as f64),
        mean_of(&|i| lost[i]),
        mean_of(&|i| rows[i].return_to_go as f64 - lost[i]),
        mean_of(&|i| rows[i].q as f64),
    );
    // Does the weight follow the action within states?
    let a = tr.act_dim;
    let action = |r: &CriticRow| &tr.actions[r.index * a..(r.index + 1) * a];
    let weight = |r: &CriticRow| r.weight as f64;
    let per_dim: Vec<String> = (0..a)
        .map(|k| {
            let c = correlation(&rows, weight, |r| action(r)[k] as f64);
            format!("a[{k}] {c:.3}")
        })
        .collect();
    let norm = correlation(&rows, weight, |r| {
        action(r)
            .iter()
            .map(|&x| (x as f64).powi(2))
            .sum::<f64>()
            .sqrt()
    });
    println!(
        "correlation of the weight with the action: {}, |a| {norm:.3}",
        per_dim.join(", ")
    );
    // What weighted BC imitates at the start of an episode, against plain BC's target.
    let early: Vec<&CriticRow> = rows.iter().filter(|r| r.t < EARLY).collect();
    let w_sum: f64 = early.iter().map(|r| weight(r)).sum();
    let means: Vec<String> = (0..a)
        .map(|k| {
            let plain = early.iter().map(|r| action(r)[k] as f64).sum::<f64>() / early.len() as f64;
            let weighted = early
                .iter()
                .map(|r| weight(r) * action(r)[k] as f64)
                .sum::<f64>()
                / w_sum;
            format!("a[{k}] {weighted:+.3} ({plain:+.3})")
        })
        .collect();
    println!(
        "weighted (plain) mean data action over the first {EARLY} steps: {}",
        means.join(", ")
    );
    if let Some(other) = other {
        let mine = reg::algo::load_policy(&PathBuf::from(ckpt))?;
        let theirs = reg::algo::load_policy(&PathBuf::from(other))?;
        // Every 100th state is plenty for a mean.
        let obs: Vec<f64> = (0..tr.len())
            .step_by(100)
            .flat_map(|i| {
                tr.observations[i * tr.obs_dim..(i + 1) * tr.obs_dim]
                    .iter()
                    .map(|&x| x as f64)
            })
            .collect();
        let (am, at) = (mine.act_deterministic(&obs), theirs.act_deterministic(&obs));
        let m = am.len() as f64;
        let diff: Vec<String> = (0..a)
            .map(|k| {
                let d = am.iter().zip(&at).map(|(x, y)| x[k] - y[k]).sum::<f64>() / m;
                let data_mean = (0..tr.len())
                    .step_by(100)
                    .map(|i| tr.actions[i * a + k] as f64)
                    .sum::<f64>()
                    / m;
                format!("a[{k}] {d:+.3} (data mean {data_mean:+.3})")
            })
            .collect();
        println!(
            "mean deterministic action of {ckpt} minus {other}, over {} states: {}",
            am.len(),
            diff.join(", ")
        );
    }
    Ok(())
}
