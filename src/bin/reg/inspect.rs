//! `reg inspect`: where a trained critic puts the policy's weights in a dataset
//! (`reg::algo::inspect`). For every transition, `q − V` with `q = min(Q1', Q2')(s, a)` and
//! the weight the checkpoint's algorithm gives it (REG `max(0, q − V)`, IQL
//! `exp(β (q − V))`, both clipped), grouped by the steps left before the episode falls, by
//! the time step, and over each episode's first steps by its length; then the weights'
//! spread and effective sample size, Q against the return-to-go, and what the weights do to
//! the cloned actions. A weight share above the data share means weighted behaviour cloning
//! imitates that group more than BC does. docs/RESULTS.md reads REG's and IQL's runs with it.

use anyhow::{bail, Context};
use candle_core::Device;
use reg::algo::checkpoint::{load_checkpoint, load_policy_with_header};
use reg::algo::inspect::{
    by_steps_to_fall, by_time_step, correlation, critic_rows, early_rows_by_episode_length,
    effective_sample_fraction, iql_weights_at, lost_to_backup, CriticRow, GroupStats,
};
use reg::algo::{Algo, Learner};
use reg::data::{load_training_data, Transitions};
use reg::envs::registry::resolve;
use reg::policy::Policy;
use std::path::{Path, PathBuf};

/// Arguments of `reg inspect`.
#[derive(clap::Args)]
pub struct Args {
    /// A REG or IQL checkpoint (`ckpt_<step>.safetensors` or `final.safetensors`).
    #[arg(long)]
    ckpt: PathBuf,
    /// The dataset to read it on (usually the one it was trained on), as `reg train` sees it:
    /// preprocessed, rewards at the run's reward scale.
    #[arg(long)]
    dataset: PathBuf,
    /// Another checkpoint of the same env (a BC run, say): also print the mean difference of
    /// the two policies' deterministic actions over the dataset's states.
    #[arg(long, value_name = "CKPT")]
    against: Option<PathBuf>,
}

/// Time steps counted as an episode's start.
const EARLY: usize = 10;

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

/// Runs `reg inspect`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let (ckpt, data) = (args.ckpt.display(), args.dataset.display());
    let ck = load_checkpoint(&args.ckpt, &Device::Cpu)?;
    let config = &ck.learner.config;
    // The transitions exactly as `reg train` saw them (rewards scaled, at the run's
    // `reward_scale`).
    let mut scaled = load_training_data(&args.dataset, None)?;
    let trained_on =
        resolve(&config.env).with_context(|| format!("{ckpt}: its env {:?}", config.env))?;
    if !scaled.env.same_env(trained_on) {
        bail!(
            "{data} holds {} data, {ckpt} was trained on {}: its critic says nothing about these transitions",
            scaled.env.name(),
            trained_on.name()
        );
    }
    scaled.apply_reward_scale(&args.dataset, config.reward_scale)?;
    let (tr, episodes) = (scaled.transitions, scaled.episodes);
    let rows = critic_rows(&ck.learner, &tr, &episodes).with_context(|| format!("{ckpt}"))?;
    let falls = episodes
        .iter()
        .filter(|e| tr.dones[e.end - 1] > 0.5)
        .count();
    println!(
        "{ckpt}: {} at step {}; {data}: {} transitions, {} episodes ({falls} end in a fall)",
        config.algo.name(),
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
    let cap = config.max_weight as f32;
    let capped: Vec<&CriticRow> = rows.iter().filter(|r| r.weight >= cap).collect();
    println!(
        "effective sample size of the weights (Σw)²/(n Σw²) {:.4} of the transitions; at max_weight {cap}: {:.4} of them, holding {:.3} of the weight",
        effective_sample_fraction(rows.iter().map(|r| r.weight)),
        capped.len() as f64 / n,
        // `+ 0.0`: an empty sum of f64 is −0.0.
        capped.iter().map(|r| r.weight as f64).sum::<f64>() / total + 0.0,
    );
    // IQL's critic does not depend on β: how flat would the cloning's weights be at others?
    if config.algo == Algo::Iql {
        let mut line = String::from("effective sample size of IQL's weights on this critic at β");
        for beta in [0.3, 1.0, 3.0, 10.0] {
            let w = iql_weights_at(&rows, beta, config.max_weight)?;
            line += &format!(" {beta}: {:.4};", effective_sample_fraction(w));
        }
        println!("{}", line.trim_end_matches(';'));
    }
    // How much of Q's gap to the data's returns is V's gap, and how much the critic's lag?
    let lost = lost_to_backup(&rows, config.gamma);
    let mean_of = |f: &dyn Fn(usize) -> f64| (0..rows.len()).map(f).sum::<f64>() / n;
    // Along the data, a critic at its own fixed point has Q = return-to-go − lost.
    println!(
        "mean return-to-go {:.2}; the discounted Q − V ahead (what the backup loses) {:.2}; return-to-go less that {:.2}; Q {:.2}",
        mean_of(&|i| rows[i].return_to_go as f64),
        mean_of(&|i| lost[i]),
        mean_of(&|i| rows[i].return_to_go as f64 - lost[i]),
        mean_of(&|i| rows[i].q as f64),
    );
    print_action_weights(&rows, &tr);
    if let Some(other) = &args.against {
        print_policy_difference(&args, &ck.learner, other, &tr)?;
    }
    Ok(())
}

/// Whether the weight follows the action within states, and what weighted BC imitates at
/// the start of an episode against plain BC's target.
fn print_action_weights(rows: &[CriticRow], tr: &Transitions) {
    let a = tr.act_dim;
    let action = |r: &CriticRow| &tr.actions[r.index * a..(r.index + 1) * a];
    let weight = |r: &CriticRow| r.weight as f64;
    let per_dim: Vec<String> = (0..a)
        .map(|k| {
            let c = correlation(rows, weight, |r| action(r)[k] as f64);
            format!("a[{k}] {c:.3}")
        })
        .collect();
    let norm = correlation(rows, weight, |r| {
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
}

/// `--against`: the mean difference of the two policies' deterministic actions.
fn print_policy_difference(
    args: &Args,
    learner: &Learner,
    other: &Path,
    tr: &Transitions,
) -> anyhow::Result<()> {
    let (header, theirs) = load_policy_with_header(other)?;
    if (header.obs_dim, header.act_dim) != (tr.obs_dim, tr.act_dim) {
        bail!(
            "--against {}: its policy takes {}/{} wide observations/actions, {} has {}/{}",
            other.display(),
            header.obs_dim,
            header.act_dim,
            args.dataset.display(),
            tr.obs_dim,
            tr.act_dim
        );
    }
    let mine = learner.policy()?;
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
    let (a, m) = (tr.act_dim, am.len() as f64);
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
        "mean deterministic action of {} minus {}, over {} states: {}",
        args.ckpt.display(),
        other.display(),
        am.len(),
        diff.join(", ")
    );
    Ok(())
}
