//! `reg::algo::inspect`: the critic's view of a dataset, checked against the networks and
//! the data by hand.

use candle_core::{Device, Tensor};
use reg::algo::inspect::{
    by_steps_to_fall, by_time_step, correlation, critic_rows, early_rows_by_episode_length,
    effective_sample_fraction, group_stats, iql_weights_at, lost_to_backup, CriticRow,
};
use reg::algo::{Algo, AlgoError, Learner, TrainConfig};
use reg::data::Transitions;
use std::ops::Range;

/// Two episodes of a 4-dim/2-dim task: rows 0..5 end in a fall, rows 5..12 are cut.
fn data() -> (Transitions, Vec<Range<usize>>) {
    let n = 12;
    let f = |i: usize, k: usize| ((i * 7 + k * 3) % 11) as f32 / 5.0 - 1.0;
    let t = Transitions {
        obs_dim: 4,
        act_dim: 2,
        observations: (0..n * 4).map(|j| f(j / 4, j % 4)).collect(),
        actions: (0..n * 2).map(|j| f(j / 2 + 3, j % 2) * 0.9).collect(),
        rewards: (0..n).map(|i| 0.5 + i as f32 * 0.1).collect(),
        next_observations: (0..n * 4).map(|j| f(j / 4 + 1, j % 4)).collect(),
        dones: (0..n).map(|i| if i == 4 { 1.0 } else { 0.0 }).collect(),
    };
    (t, vec![0..5, 5..12])
}

fn learner(algo: Algo) -> Learner {
    let mut c = TrainConfig::defaults(algo, "pointmass", "test");
    c.hidden = vec![16, 16];
    c.alpha = 0.5;
    Learner::new(c, 4, 2, Device::Cpu).unwrap()
}

#[test]
fn rows_hold_the_networks_values_the_algorithms_weights_and_the_datas_returns() {
    let (t, episodes) = data();
    for algo in [Algo::Reg, Algo::Iql] {
        let l = learner(algo);
        let rows = critic_rows(&l, &t, &episodes).unwrap();
        assert_eq!(rows.len(), 12);
        let obs = Tensor::from_slice(&t.observations, (12, 4), &Device::Cpu).unwrap();
        let act = Tensor::from_slice(&t.actions, (12, 2), &Device::Cpu).unwrap();
        let q: Vec<f32> = l.nets.q_target_min(&obs, &act).unwrap().to_vec1().unwrap();
        let v: Vec<f32> = l.nets.v(&obs).unwrap().to_vec1().unwrap();
        let (beta, max_w) = (l.config.beta as f32, l.config.max_weight as f32);
        for (i, r) in rows.iter().enumerate() {
            assert_eq!(r.index, i);
            assert_eq!((r.q, r.v, r.reward), (q[i], v[i], t.rewards[i]), "row {i}");
            let w = match algo {
                Algo::Iql => (beta * (q[i] - v[i])).exp().min(max_w),
                _ => (q[i] - v[i]).max(0.0).min(max_w),
            };
            assert!(
                (r.weight - w).abs() <= 1e-5 * w.abs().max(1.0),
                "{algo:?} row {i}: {} vs {w}",
                r.weight
            );
        }
        // Episode 0 falls at row 4; episode 1 is cut.
        let falls: Vec<Option<usize>> = rows.iter().map(|r| r.steps_to_fall).collect();
        assert_eq!(&falls[..5], &[Some(5), Some(4), Some(3), Some(2), Some(1)]);
        assert!(falls[5..].iter().all(|f| f.is_none()));
        let steps: Vec<usize> = rows.iter().map(|r| r.t).collect();
        assert_eq!(steps, vec![0, 1, 2, 3, 4, 0, 1, 2, 3, 4, 5, 6]);
        // Return-to-go by hand: row 3 = r3 + γ r4; the last row of each episode = its reward.
        let g = l.config.gamma as f32;
        assert!((rows[3].return_to_go - (t.rewards[3] + g * t.rewards[4])).abs() < 1e-6);
        assert_eq!(rows[4].return_to_go, t.rewards[4]);
        assert_eq!(rows[11].return_to_go, t.rewards[11]);
        let by_hand: f32 = (5..12).rev().fold(0.0, |acc, i| t.rewards[i] + g * acc);
        assert!((rows[5].return_to_go - by_hand).abs() < 1e-5);
    }
}

#[test]
fn groups_partition_the_data_and_the_weight() {
    let (t, episodes) = data();
    let rows = critic_rows(&learner(Algo::Iql), &t, &episodes).unwrap();
    for groups in [by_steps_to_fall(&rows), by_time_step(&rows)] {
        let parts = &groups[..groups.len() - usize::from(groups.last().unwrap().label == "all")];
        let data: f64 = parts.iter().map(|g| g.data_share).sum();
        let weight: f64 = parts.iter().map(|g| g.weight_share).sum();
        assert!(
            (data - 1.0).abs() < 1e-12 && (weight - 1.0).abs() < 1e-9,
            "{data} {weight}"
        );
    }
    let falls = by_steps_to_fall(&rows);
    let labels: Vec<&str> = falls.iter().map(|g| g.label.as_str()).collect();
    assert_eq!(labels, ["1-5", "never falls"], "empty groups are left out");
    assert_eq!((falls[0].rows, falls[1].rows), (5, 7));
    let first = &falls[0];
    let mean_q = rows[..5].iter().map(|r| r.q as f64).sum::<f64>() / 5.0;
    assert!((first.q - mean_q).abs() < 1e-9);
    assert!((first.data_share - 5.0 / 12.0).abs() < 1e-12);
    assert!(group_stats(&rows, "none", |_| false).is_none());
    // The first 3 steps of each episode: 3 rows of the 5-step fall, 3 of the cut episode.
    let early = early_rows_by_episode_length(&rows, 3);
    let labels: Vec<&str> = early.iter().map(|g| g.label.as_str()).collect();
    assert_eq!(labels, ["falls in 1-14", "never falls"]);
    assert_eq!((early[0].rows, early[1].rows), (3, 3));
    let w = |r: &CriticRow| r.weight as f64;
    let share = (0..3).map(|i| w(&rows[i])).sum::<f64>()
        / [0, 1, 2, 5, 6, 7].iter().map(|&i| w(&rows[i])).sum::<f64>();
    assert!((early[0].weight_share - share).abs() < 1e-9);
    // IQL's weights are all positive.
    assert!(falls.iter().all(|g| g.positive == 1.0));
    assert!((correlation(&rows, |r| r.q as f64, |r| r.q as f64) - 1.0).abs() < 1e-9);
    assert!((correlation(&rows, |r| r.q as f64, |r| -2.0 * r.q as f64) + 1.0).abs() < 1e-9);

    // The effective sample fraction: 1 for equal weights, k / n for k equal non-zero ones,
    // between 1 / n and 1 otherwise.
    let n = rows.len() as f64;
    assert!((effective_sample_fraction(vec![0.7; rows.len()]) - 1.0).abs() < 1e-9);
    let two = (0..rows.len()).map(|i| if i < 2 { 0.7 } else { 0.0 });
    assert!((effective_sample_fraction(two) - 2.0 / n).abs() < 1e-9);
    let f = effective_sample_fraction(rows.iter().map(|r| r.weight));
    assert!(1.0 / n < f && f < 1.0, "IQL's unequal weights: {f}");
}

#[test]
fn iql_weights_at_another_beta_come_from_the_same_critic() {
    let (t, episodes) = data();
    let l = learner(Algo::Iql);
    let rows = critic_rows(&l, &t, &episodes).unwrap();
    let (beta, cap) = (l.config.beta, l.config.max_weight);
    // At the run's own β they are the weights it trains with, bit for bit.
    let own = iql_weights_at(&rows, beta, cap).unwrap();
    assert_eq!(own, rows.iter().map(|r| r.weight).collect::<Vec<_>>());
    // β 0 weighs every row alike; a larger β concentrates the weight (Kish's fraction falls).
    let ess = |b: f64| effective_sample_fraction(iql_weights_at(&rows, b, cap).unwrap());
    assert!((ess(0.0) - 1.0).abs() < 1e-12);
    let (low, high) = (ess(1.0), ess(30.0));
    assert!(high < low && low < 1.0, "β 1: {low}, β 30: {high}");
    // The cap holds at any β.
    assert!(iql_weights_at(&rows, 1e4, 5.0)
        .unwrap()
        .iter()
        .all(|&w| w <= 5.0));
}

#[test]
fn bc_and_mismatched_data_are_refused() {
    let (t, episodes) = data();
    let e = critic_rows(&learner(Algo::Bc), &t, &episodes).unwrap_err();
    assert!(
        matches!(e, AlgoError::Config(_)) && e.to_string().contains("no critic"),
        "{e}"
    );
    let mut c = TrainConfig::defaults(Algo::Reg, "pointmass", "test");
    c.hidden = vec![8];
    let wide = Learner::new(c, 5, 2, Device::Cpu).unwrap();
    let e = critic_rows(&wide, &t, &episodes).unwrap_err().to_string();
    assert!(e.contains("4/2") && e.contains("5/2"), "{e}");
}

#[test]
fn a_critic_that_fits_its_targets_is_the_return_to_go_less_what_v_loses() {
    // Two episodes (the first falls after 4 steps, the second is cut after 3) whose q obeys
    // q_t = r_t + γ V(s_{t+1}) exactly, with V below q by a different gap at every step.
    let g = 0.9;
    let (rewards, gaps) = (
        [1.0, 0.5, 2.0, 1.5, 0.3, 0.7, 1.1],
        [0.4, -0.2, 0.8, 0.1, 0.6, 0.3, 0.2],
    );
    let episodes = [0..4, 4..7];
    let mut rows = Vec::new();
    for ep in &episodes {
        let (mut q, mut ret) = (vec![0.0; ep.len()], vec![0.0; ep.len()]);
        for i in ep.clone().rev() {
            let j = i - ep.start;
            let (v_next, ret_next) = if j + 1 < ep.len() {
                (q[j + 1] - gaps[i + 1], ret[j + 1])
            } else {
                (0.0, 0.0)
            };
            q[j] = rewards[i] + g * v_next;
            ret[j] = rewards[i] + g * ret_next;
        }
        for i in ep.clone() {
            let j = i - ep.start;
            rows.push(CriticRow {
                index: i,
                steps_to_fall: None,
                t: j,
                reward: rewards[i] as f32,
                return_to_go: ret[j] as f32,
                q: q[j] as f32,
                v: (q[j] - gaps[i]) as f32,
                weight: 0.0,
            });
        }
    }
    let lost = lost_to_backup(&rows, g);
    for (r, l) in rows.iter().zip(&lost) {
        let fitted = r.return_to_go as f64 - l;
        assert!(
            (fitted - r.q as f64).abs() < 1e-5,
            "row {}: {fitted} vs {}",
            r.index,
            r.q
        );
    }
    // The last row of each episode loses nothing; the one before loses γ · its successor's gap.
    assert_eq!((lost[3], lost[6]), (0.0, 0.0));
    assert!((lost[5] - g * gaps[6]).abs() < 1e-6, "{}", lost[5]);
}
