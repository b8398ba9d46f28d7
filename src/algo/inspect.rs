//! A trained critic seen through a dataset: for every transition, `q = min(Q1', Q2')(s, a)`,
//! `V(s)`, the weight the run's algorithm gives it in its policy loss (REG
//! [`super::reg::wbc_weights`], IQL [`super::iql::awr_weights`]), and what the data says
//! about it (reward, discounted return-to-go, time step, steps left before a fall). Grouped
//! shares of data and weight show what weighted behaviour cloning imitates more than BC
//! does (`reg inspect`, docs/RESULTS.md).

use super::{iql, reg, Algo, AlgoError, Learner};
use crate::data::Transitions;
use candle_core::Tensor;
use std::ops::Range;

/// One transition as the critic and the data see it.
#[derive(Debug, Clone, PartialEq)]
pub struct CriticRow {
    /// The transition's index in the data.
    pub index: usize,
    /// Steps from this transition to the end of an episode that ends in a terminal (1 for
    /// the terminal transition itself); `None` in an episode that does not end in one.
    pub steps_to_fall: Option<usize>,
    /// Time step within the episode (0 first).
    pub t: usize,
    /// Reward (as trained on: after preprocessing).
    pub reward: f32,
    /// `sum_k γ^k r_{t+k}` to the episode's end (a lower bound where the episode was cut
    /// rather than ended by a fall).
    pub return_to_go: f32,
    /// `min(Q1', Q2')(s, a)`.
    pub q: f32,
    /// `V(s)`.
    pub v: f32,
    /// The policy-loss weight of the learner's algorithm.
    pub weight: f32,
}

/// Transitions evaluated per forward pass.
const CHUNK: usize = 8192;

/// [`CriticRow`]s of every transition in `episodes` (ranges into `data`, as
/// [`crate::data::Dataset::into_transitions`] returns them), in episode order. BC has no
/// critic and is refused.
pub fn critic_rows(
    learner: &Learner,
    data: &Transitions,
    episodes: &[Range<usize>],
) -> Result<Vec<CriticRow>, AlgoError> {
    let c = &learner.config;
    if c.algo == Algo::Bc {
        return Err(AlgoError::Config(
            "a BC run trains no critic: nothing to inspect".into(),
        ));
    }
    if (data.obs_dim, data.act_dim) != (learner.obs_dim, learner.act_dim) {
        return Err(AlgoError::Data {
            dataset: c.dataset.clone(),
            message: format!(
                "observations/actions are {}/{} wide, the checkpoint's networks take {}/{}",
                data.obs_dim, data.act_dim, learner.obs_dim, learner.act_dim
            ),
        });
    }
    let (od, ad, n) = (data.obs_dim, data.act_dim, data.len());
    let (mut q, mut v, mut w) = (
        Vec::with_capacity(n),
        Vec::with_capacity(n),
        Vec::with_capacity(n),
    );
    for start in (0..n).step_by(CHUNK) {
        let end = (start + CHUNK).min(n);
        let rows = end - start;
        let dev = &learner.device;
        let obs = Tensor::from_slice(&data.observations[start * od..end * od], (rows, od), dev)?;
        let act = Tensor::from_slice(&data.actions[start * ad..end * ad], (rows, ad), dev)?;
        let qc = learner.nets.q_target_min(&obs, &act)?;
        let vc = learner.nets.v(&obs)?;
        let wc = match c.algo {
            Algo::Iql => iql::awr_weights(&qc, &vc, c.beta, c.max_weight)?,
            _ => reg::wbc_weights(&qc, &vc, c.max_weight)?,
        };
        q.extend(qc.to_vec1::<f32>()?);
        v.extend(vc.to_vec1::<f32>()?);
        w.extend(wc.to_vec1::<f32>()?);
    }
    let gamma = c.gamma as f32;
    let mut out = Vec::with_capacity(n);
    for ep in episodes {
        let fell = data.dones[ep.end - 1] > 0.5;
        let mut ret = vec![0.0f32; ep.len()];
        let mut g = 0.0f32;
        for i in ep.clone().rev() {
            g = data.rewards[i] + gamma * g;
            ret[i - ep.start] = g;
        }
        for i in ep.clone() {
            out.push(CriticRow {
                index: i,
                steps_to_fall: fell.then_some(ep.end - i),
                t: i - ep.start,
                reward: data.rewards[i],
                return_to_go: ret[i - ep.start],
                q: q[i],
                v: v[i],
                weight: w[i],
            });
        }
    }
    Ok(out)
}

/// Per row, the discounted sum of `q − V` over the rest of its episode from the next row on,
/// `Σ_k γ^(k+1) (q − V)_(t+k+1)`: what the backup `r + γ V(s')` loses wherever V sits below
/// q. A critic that fits its targets along the data's episodes has
/// `q_t = return_to_go_t − lost_t`, so the mean of `return_to_go − lost` is where Q heads
/// given V, and its distance from the mean Q is the critic's own lag. `rows` as
/// [`critic_rows`] returns them (episodes in order, each starting at `t = 0`).
pub fn lost_to_backup(rows: &[CriticRow], gamma: f64) -> Vec<f64> {
    let mut lost = vec![0.0; rows.len()];
    for i in (0..rows.len().saturating_sub(1)).rev() {
        if rows[i + 1].t > 0 {
            lost[i] = gamma * ((rows[i + 1].q - rows[i + 1].v) as f64 + lost[i + 1]);
        }
    }
    lost
}

/// Means over one group of rows, and its shares of the data and of the total weight.
#[derive(Debug, Clone, PartialEq)]
pub struct GroupStats {
    /// What the group is (`"21-50"`, `"never falls"`).
    pub label: String,
    /// Rows in the group.
    pub rows: usize,
    /// Its fraction of all rows.
    pub data_share: f64,
    /// Its fraction of the summed weight.
    pub weight_share: f64,
    /// Mean reward.
    pub reward: f64,
    /// Mean return-to-go.
    pub return_to_go: f64,
    /// Mean q.
    pub q: f64,
    /// Mean V.
    pub v: f64,
    /// Mean `q − V`.
    pub gap: f64,
    /// Fraction with a positive weight.
    pub positive: f64,
}

impl GroupStats {
    /// `weight_share / data_share`: above 1, weighted BC imitates the group more than BC.
    pub fn ratio(&self) -> f64 {
        self.weight_share / self.data_share
    }
}

/// [`GroupStats`] of the rows `select` picks (`None` if it picks none).
pub fn group_stats(
    rows: &[CriticRow],
    label: &str,
    select: impl Fn(&CriticRow) -> bool,
) -> Option<GroupStats> {
    let total_w: f64 = rows.iter().map(|r| r.weight as f64).sum();
    let g: Vec<&CriticRow> = rows.iter().filter(|r| select(r)).collect();
    if g.is_empty() {
        return None;
    }
    let m = g.len() as f64;
    let mean = |f: fn(&CriticRow) -> f32| g.iter().map(|r| f(r) as f64).sum::<f64>() / m;
    Some(GroupStats {
        label: label.to_string(),
        rows: g.len(),
        data_share: m / rows.len() as f64,
        weight_share: g.iter().map(|r| r.weight as f64).sum::<f64>() / total_w,
        reward: mean(|r| r.reward),
        return_to_go: mean(|r| r.return_to_go),
        q: mean(|r| r.q),
        v: mean(|r| r.v),
        gap: mean(|r| r.q - r.v),
        positive: mean(|r| (r.weight > 0.0) as u8 as f32),
    })
}

/// One group per band `(label, lo, hi)` of `key` (inclusive; rows whose key is `None` fall
/// in none), empty bands left out.
fn banded(
    rows: &[CriticRow],
    bands: &[(&str, usize, usize)],
    key: impl Fn(&CriticRow) -> Option<usize>,
) -> Vec<GroupStats> {
    bands
        .iter()
        .filter_map(|&(label, lo, hi)| {
            group_stats(rows, label, |r| {
                key(r).is_some_and(|k| (lo..=hi).contains(&k))
            })
        })
        .collect()
}

/// Groups by steps left before the fall (1-5, 6-20, 21-50, 51-100, 101-200, 201-400, > 400),
/// then the episodes that never fall.
pub fn by_steps_to_fall(rows: &[CriticRow]) -> Vec<GroupStats> {
    let bands = [
        ("1-5", 1, 5),
        ("6-20", 6, 20),
        ("21-50", 21, 50),
        ("51-100", 51, 100),
        ("101-200", 101, 200),
        ("201-400", 201, 400),
        ("> 400", 401, usize::MAX),
    ];
    let mut out = banded(rows, &bands, |r| r.steps_to_fall);
    out.extend(group_stats(rows, "never falls", |r| {
        r.steps_to_fall.is_none()
    }));
    out
}

/// Groups by time step within the episode (0-49, 50-99, 100-199, 200-399, ≥ 400), then all.
pub fn by_time_step(rows: &[CriticRow]) -> Vec<GroupStats> {
    let bands = [
        ("0-49", 0, 49),
        ("50-99", 50, 99),
        ("100-199", 100, 199),
        ("200-399", 200, 399),
        (">= 400", 400, usize::MAX),
    ];
    let mut out = banded(rows, &bands, |r| Some(r.t));
    out.extend(group_stats(rows, "all", |_| true));
    out
}

/// The rows of the first `first_steps` time steps of every episode, grouped by how long
/// their episode lasts before it falls (1-14, 15-29, 30-99, ≥ 100 steps), then the episodes
/// that never fall: where the policy's first actions come from. Shares are of these rows
/// and their weight.
pub fn early_rows_by_episode_length(rows: &[CriticRow], first_steps: usize) -> Vec<GroupStats> {
    let early: Vec<CriticRow> = rows.iter().filter(|r| r.t < first_steps).cloned().collect();
    let length = |r: &CriticRow| r.steps_to_fall.map(|k| r.t + k);
    let bands = [
        ("falls in 1-14", 1, 14),
        ("falls in 15-29", 15, 29),
        ("falls in 30-99", 30, 99),
        ("falls in >= 100", 100, usize::MAX),
    ];
    let mut out = banded(&early, &bands, length);
    out.extend(group_stats(&early, "never falls", |r| length(r).is_none()));
    out
}

/// Pearson correlation of `x` and `y` over the rows (NaN when either is constant).
pub fn correlation(
    rows: &[CriticRow],
    x: impl Fn(&CriticRow) -> f64,
    y: impl Fn(&CriticRow) -> f64,
) -> f64 {
    let n = rows.len() as f64;
    let (mx, my) = (
        rows.iter().map(&x).sum::<f64>() / n,
        rows.iter().map(&y).sum::<f64>() / n,
    );
    let (mut sxy, mut sxx, mut syy) = (0.0, 0.0, 0.0);
    for r in rows {
        let (dx, dy) = (x(r) - mx, y(r) - my);
        sxy += dx * dy;
        sxx += dx * dx;
        syy += dy * dy;
    }
    sxy / (sxx * syy).sqrt()
}

/// Kish's effective sample size of the weights as a fraction of the rows,
/// `(Σw)² / (n Σw²)`: 1 when every row weighs the same, `k / n` when `k` rows share all the
/// weight equally. What weighted behaviour cloning learns from is about this fraction of a
/// batch (NaN when every weight is zero).
pub fn effective_sample_fraction(weights: impl IntoIterator<Item = f32>) -> f64 {
    let (n, sum, sum_sq) = weights.into_iter().fold((0, 0.0, 0.0), |(n, s, s2), w| {
        let w = w as f64;
        (n + 1, s + w, s2 + w * w)
    });
    sum * sum / (n as f64 * sum_sq)
}

/// The weights IQL gives these rows at inverse temperature `beta` ([`iql::awr_weights`] of
/// each row's `q` and `V`). IQL's critic and value are trained without β (only its actor's
/// loss has it), so one IQL run's rows give the weights of every β on that critic.
pub fn iql_weights_at(
    rows: &[CriticRow],
    beta: f64,
    max_weight: f64,
) -> Result<Vec<f32>, AlgoError> {
    let dev = candle_core::Device::Cpu;
    let q = Tensor::from_iter(rows.iter().map(|r| r.q), &dev)?;
    let v = Tensor::from_iter(rows.iter().map(|r| r.v), &dev)?;
    Ok(iql::awr_weights(&q, &v, beta, max_weight)?.to_vec1::<f32>()?)
}
