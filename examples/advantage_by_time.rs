//! Where a trained critic puts the policy's weights in the data: for every transition of a
//! dataset, `q − V` with `q = min(Q1', Q2')(s, a)` and the weight the checkpoint's algorithm
//! gives it (REG `max(0, q − V)`, IQL `exp(β (q − V))`, both clipped), grouped by how many
//! steps remain before the episode falls (terminal) and by the time step within the episode.
//! A weight share above the data share means weighted behaviour cloning imitates that group
//! more than plain BC does. Used in docs/RESULTS.md to look into why REG loses on the
//! generated hopper data.
//!
//!     cargo run --release --example advantage_by_time -- CKPT DATASET.hdf5

use anyhow::{bail, Context};
use candle_core::{Device, Tensor};
use reg::algo::checkpoint::load_checkpoint;
use reg::algo::config::Algo;
use reg::data::preprocess::Preprocessing;
use reg::data::{Dataset, ReadOptions};
use std::path::PathBuf;

/// Per-transition facts.
struct Row {
    to_fall: Option<usize>,
    t: usize,
    reward: f32,
    ret: f32,
    q: f32,
    v: f32,
    w: f32,
}

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [ckpt, data] = args.as_slice() else {
        bail!("usage: advantage_by_time CKPT DATASET.hdf5");
    };
    let ck = load_checkpoint(&PathBuf::from(ckpt), &Device::Cpu)?;
    let config = &ck.learner.config;
    let d = Dataset::read(&PathBuf::from(data), ReadOptions::default())?;
    let kind = d
        .env_kind()
        .with_context(|| format!("{data}: cannot tell the env"))?;
    let (mut tr, episodes) = d.into_transitions();
    Preprocessing::for_env(kind).apply(&mut tr, &episodes)?;
    let (od, ad) = (tr.obs_dim, tr.act_dim);

    let nets = &ck.learner.nets;
    let (mut q_all, mut v_all) = (Vec::new(), Vec::new());
    for start in (0..tr.len()).step_by(8192) {
        let end = (start + 8192).min(tr.len());
        let obs = Tensor::from_slice(
            &tr.observations[start * od..end * od],
            (end - start, od),
            &Device::Cpu,
        )?;
        let act = Tensor::from_slice(
            &tr.actions[start * ad..end * ad],
            (end - start, ad),
            &Device::Cpu,
        )?;
        q_all.extend(nets.q_target_min(&obs, &act)?.to_vec1::<f32>()?);
        v_all.extend(nets.v(&obs)?.to_vec1::<f32>()?);
    }
    let weight = |gap: f32| -> f32 {
        let w = match config.algo {
            Algo::Iql => (config.beta as f32 * gap).exp(),
            _ => gap.max(0.0),
        };
        w.min(config.max_weight as f32)
    };

    let mut rows = Vec::with_capacity(tr.len());
    for ep in &episodes {
        let fell = tr.dones[ep.end - 1] > 0.5;
        // The data's discounted return-to-go (cut at the episode's end: a lower bound where
        // the episode was truncated rather than ended by a fall).
        let mut ret = vec![0.0f32; ep.len()];
        let mut g = 0.0f32;
        for i in ep.clone().rev() {
            g = tr.rewards[i] + config.gamma as f32 * g;
            ret[i - ep.start] = g;
        }
        for i in ep.clone() {
            rows.push(Row {
                to_fall: fell.then_some(ep.end - i),
                t: i - ep.start,
                reward: tr.rewards[i],
                ret: ret[i - ep.start],
                q: q_all[i],
                v: v_all[i],
                w: weight(q_all[i] - v_all[i]),
            });
        }
    }
    println!(
        "{ckpt}: {} at step {}; {data}: {} transitions, {} episodes ({} end in a fall)",
        config.algo.name(),
        ck.info.step,
        rows.len(),
        episodes.len(),
        episodes
            .iter()
            .filter(|e| tr.dones[e.end - 1] > 0.5)
            .count()
    );
    let total_w: f64 = rows.iter().map(|r| r.w as f64).sum();
    let n = rows.len() as f64;
    let fall_bins: [(&str, usize, usize); 7] = [
        ("1-5", 1, 5),
        ("6-20", 6, 20),
        ("21-50", 21, 50),
        ("51-100", 51, 100),
        ("101-200", 101, 200),
        ("201-400", 201, 400),
        (">400", 401, usize::MAX),
    ];
    let header = "| group | data share | weight share | ratio | reward | return-to-go | Q | V | Q − V | w > 0 |";
    let rule = "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|";
    let line = |label: &str, sel: &dyn Fn(&Row) -> bool| {
        let g: Vec<&Row> = rows.iter().filter(|r| sel(r)).collect();
        if g.is_empty() {
            return;
        }
        let m = g.len() as f64;
        let mean = |f: &dyn Fn(&Row) -> f32| g.iter().map(|r| f(r) as f64).sum::<f64>() / m;
        let ws = g.iter().map(|r| r.w as f64).sum::<f64>() / total_w;
        println!(
            "| {label} | {:.3} | {:.3} | {:.2} | {:.3} | {:.1} | {:.1} | {:.1} | {:.2} | {:.2} |",
            m / n,
            ws,
            ws / (m / n),
            mean(&|r| r.reward),
            mean(&|r| r.ret),
            mean(&|r| r.q),
            mean(&|r| r.v),
            mean(&|r| r.q - r.v),
            mean(&|r| (r.w > 0.0) as u8 as f32),
        );
    };
    println!(
        "\nby steps left before the fall (episodes that end in a terminal):\n\n{header}\n{rule}"
    );
    for (label, lo, hi) in fall_bins {
        line(label, &|r| {
            r.to_fall.is_some_and(|k| (lo..=hi).contains(&k))
        });
    }
    line("never falls", &|r| r.to_fall.is_none());
    println!("\nby time step within the episode:\n\n{header}\n{rule}");
    for (label, lo, hi) in [
        ("0-49", 0, 49),
        ("50-99", 50, 99),
        ("100-199", 100, 199),
        ("200-399", 200, 399),
        ("400-999", 400, 999),
    ] {
        line(label, &|r| (lo..=hi).contains(&r.t));
    }
    line("all", &|_| true);

    // Does the weight follow the reward (speed) rather than the return to come?
    let corr = |x: &dyn Fn(&Row) -> f64, y: &dyn Fn(&Row) -> f64| {
        let (mx, my) = (
            rows.iter().map(x).sum::<f64>() / n,
            rows.iter().map(y).sum::<f64>() / n,
        );
        let (mut sxy, mut sxx, mut syy) = (0.0, 0.0, 0.0);
        for r in &rows {
            let (dx, dy) = (x(r) - mx, y(r) - my);
            sxy += dx * dy;
            sxx += dx * dx;
            syy += dy * dy;
        }
        sxy / (sxx * syy).sqrt()
    };
    println!(
        "\nmean weight {:.3}; std of Q − V {:.3}; correlation of the weight with: reward {:.3}, Q − V with reward {:.3}",
        total_w / n,
        {
            let gap = |r: &Row| (r.q - r.v) as f64;
            let m = rows.iter().map(gap).sum::<f64>() / n;
            (rows.iter().map(|r| (gap(r) - m).powi(2)).sum::<f64>() / n).sqrt()
        },
        corr(&|r| r.w as f64, &|r| r.reward as f64),
        corr(&|r| (r.q - r.v) as f64, &|r| r.reward as f64),
    );
    Ok(())
}
