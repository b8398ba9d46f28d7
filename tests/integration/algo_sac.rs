//! Online SAC (`reg sac`), its update: the hand-computed pieces against direct formulas, the
//! replay ring buffer, learning on `pointmass`, and the rearranged update against the plain
//! one. The run directory and the CLI are in `algo_sac_run`.

use crate::sac_support::{log_lines, opts, read_replay, small_config, state_bits};
use candle_core::{Device, Tensor};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use reg::algo::batch::Batch;
use reg::algo::policy::{log_one_minus_tanh_sq, sample_tanh_gaussian};
use reg::algo::sac as online;
use reg::algo::sac::replay::{ReplayBuffer, ReplayRow};
use reg::algo::sac::{self, SacConfig, SacLearner};

/// log π(tanh(u)) by the change of variables written out directly: the Gaussian density of
/// u minus log(1 − tanh(u)²).
fn direct_log_prob(mean: &[f64], log_std: &[f64], u: &[f64]) -> f64 {
    let mut lp = 0.0;
    for ((&m, &ls), &u) in mean.iter().zip(log_std).zip(u) {
        let s = ls.exp();
        lp += -0.5 * ((u - m) / s).powi(2) - ls - 0.5 * (2.0 * std::f64::consts::PI).ln();
        lp -= (1.0 - u.tanh().powi(2)).ln();
    }
    lp
}

#[test]
fn tanh_log_prob_correction_matches_the_direct_formula() {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let (b, a) = (32, 3);
    let mean: Vec<f32> = (0..b * a).map(|_| rng.random_range(-1.5..1.5)).collect();
    let log_std: Vec<f32> = (0..b * a).map(|_| rng.random_range(-2.0..0.5)).collect();
    let eps: Vec<f32> = (0..b * a).map(|_| rng.random_range(-2.0..2.0)).collect();
    let dev = Device::Cpu;
    let t = |v: &[f32]| Tensor::from_vec(v.to_vec(), (b, a), &dev).unwrap();
    let u: Vec<f32> = (0..b * a)
        .map(|i| mean[i] + log_std[i].exp() * eps[i])
        .collect();
    let got = sac::squashed_log_prob(&t(&eps), &t(&log_std), &t(&u))
        .unwrap()
        .to_vec1::<f32>()
        .unwrap();
    let f = |v: &[f32]| v.iter().map(|&x| x as f64).collect::<Vec<f64>>();
    for (r, &g) in got.iter().enumerate() {
        let s = r * a..(r + 1) * a;
        let want = direct_log_prob(&f(&mean[s.clone()]), &f(&log_std[s.clone()]), &f(&u[s]));
        assert!(
            (g as f64 - want).abs() < 1e-3 * (1.0 + want.abs()),
            "row {r}: {g} vs {want}"
        );
    }
    // The stable form stays finite where tanh(u) rounds to ±1 and matches the asymptote
    // log(1 − tanh²u) → ln 4 − 2|u|.
    for u in [20.0, -35.0, 400.0] {
        let v = log_one_minus_tanh_sq(u);
        assert!(
            (v - (4f64.ln() - 2.0 * f64::abs(u))).abs() < 1e-9,
            "{u}: {v}"
        );
    }
    let big = Tensor::new(&[[30f32, -30.0]], &dev).unwrap();
    let v = sac::log_one_minus_tanh_sq(&big)
        .unwrap()
        .to_vec2::<f32>()
        .unwrap();
    assert!((v[0][0] - (4f32.ln() - 60.0)).abs() < 1e-4, "{v:?}");

    // The plain-Rust sampler: same draw, same density.
    let (m, ls) = ([0.3f32, -0.7], [-0.5f32, 0.2]);
    let mut r1 = ChaCha8Rng::seed_from_u64(9);
    let mut r2 = r1.clone();
    let s = sample_tanh_gaussian(&m, &ls, &mut r1);
    let z: Vec<f64> = (0..2)
        .map(|_| rand_distr::Distribution::sample(&rand_distr::StandardNormal, &mut r2))
        .collect();
    let u: Vec<f64> = (0..2)
        .map(|i| m[i] as f64 + (ls[i] as f64).exp() * z[i])
        .collect();
    for (a, u) in s.action.iter().zip(&u) {
        assert!((a - u.tanh()).abs() < 1e-12);
    }
    let want = direct_log_prob(&f(&m), &f(&ls), &u);
    assert!((s.log_prob - want).abs() < 1e-9, "{} vs {want}", s.log_prob);
}

#[test]
fn targets_bootstrap_timeouts_but_not_terminals() {
    let dev = Device::Cpu;
    // Row 0 ends in a true termination, row 1 at the time limit, row 2 mid-episode.
    let mut buf = ReplayBuffer::new(10, 1, 1, 1, 1);
    for (terminal, timeout) in [(true, false), (false, true), (false, false)] {
        buf.push(&ReplayRow {
            obs: &[0.0],
            action: &[0.0],
            reward: 1.0,
            next_obs: &[0.0],
            terminal,
            timeout,
            qpos: &[0.0],
            qvel: &[0.0],
            log_prob: 0.0,
        });
    }
    let batch = Batch::gather(&buf.data, &[0, 1, 2], &dev).unwrap();
    assert_eq!(batch.done.to_vec1::<f32>().unwrap(), [1.0, 0.0, 0.0]);
    let q_next = Tensor::new(&[10f32, 10.0, -4.0], &dev).unwrap();
    let logp_next = Tensor::new(&[-1f32, 2.0, 0.5], &dev).unwrap();
    let (alpha, gamma) = (0.2, 0.99);
    let y = sac::soft_target(&batch.rew, &batch.done, &q_next, &logp_next, alpha, gamma)
        .unwrap()
        .to_vec1::<f32>()
        .unwrap();
    let want = [
        1.0,
        1.0 + gamma * (10.0 - alpha * 2.0),
        1.0 + gamma * (-4.0 - alpha * 0.5),
    ];
    for (g, w) in y.iter().zip(want) {
        assert!((*g as f64 - w).abs() < 1e-5, "{y:?} vs {want:?}");
    }
}

#[test]
fn replay_ring_buffer_keeps_the_newest_rows_in_order() {
    let dir = tempfile::tempdir().unwrap();
    let mut buf = ReplayBuffer::new(4, 1, 1, 1, 1);
    for i in 0..7 {
        let x = i as f64;
        buf.push(&ReplayRow {
            obs: &[x],
            action: &[0.5],
            reward: x,
            next_obs: &[x + 1.0],
            terminal: false,
            timeout: i == 5,
            qpos: &[x],
            qvel: &[-x],
            log_prob: -x,
        });
    }
    assert_eq!(buf.len(), 4);
    let path = dir.path().join("r.hdf5");
    buf.write_hdf5(&path, &[]).unwrap();
    let d = read_replay(&path);
    assert_eq!(d.observations, [3.0, 4.0, 5.0, 6.0]);
    assert_eq!(d.timeouts.as_deref().unwrap(), [false, false, true, false]);
    assert_eq!(d.infos["qvel"].data, [-3.0, -4.0, -5.0, -6.0]);
    // Read back as the buffer after step 6 (the file holds 7 steps): the last row dropped.
    let back = ReplayBuffer::read_hdf5(&path, 4, 6, (1, 1, 1, 1)).unwrap();
    assert_eq!(back.data.observations, [3.0, 4.0, 5.0]);
    assert_eq!(back.inserted, 6);
}

#[test]
fn sac_learns_pointmass_online() {
    let random = crate::train_support::random_policy_return(10);
    let dir = tempfile::tempdir().unwrap();
    let config = small_config("pointmass", 2500);
    let summary = online::run(config, &opts(dir.path(), false)).unwrap();
    let ret = summary.final_eval.unwrap().return_mean;
    eprintln!("pointmass: random {random:.1}, SAC after 2500 steps {ret:.1}");
    // Measured: random −160; seeds 0–3 reach −64, −64, −90, −60.
    assert!(ret > random + 45.0, "SAC {ret:.1} vs random {random:.1}");
    // α was tuned down from 1 and the log has the documented keys.
    let lines = log_lines(dir.path());
    let last_train = lines.iter().rev().find(|v| v["kind"] == "train").unwrap();
    for key in [
        "critic_loss",
        "actor_loss",
        "alpha",
        "entropy",
        "alpha_loss",
        "steps_per_s",
        "unix_time",
    ] {
        assert!(last_train[key].is_number(), "{key} in {last_train}");
    }
    assert!(last_train["alpha"].as_f64().unwrap() < 0.9);
    // Warm-up intervals have no losses.
    let first = lines.iter().find(|v| v["kind"] == "train").unwrap();
    assert!(first["critic_loss"].is_null(), "{first}");
}

/// `reg sac` runs the rearranged update (`sac::update`: independent passes in parallel,
/// fused layers, in-place Adam and Polyak); the plain sequential one on candle's own ops
/// (`sac::update_plain`, kernels unfused) is the reference. On a two-thread pool both give
/// the same statistics and the same bits in every parameter and moment, step after step.
#[test]
fn fast_sac_update_is_bit_identical_to_the_plain_one() {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .unwrap();
    pool.install(|| {
        let config = SacConfig {
            batch_size: 48,
            hidden: vec![32, 32],
            ..SacConfig::defaults("hopper")
        };
        let mut replay = ReplayBuffer::new(400, 11, 3, 0, 0);
        replay.data = reg::bench::synthetic_transitions(400, 11, 3, 7);
        let fresh = SacLearner::new(config.clone(), 11, 3, Device::Cpu).unwrap();
        let mut fast = SacLearner::new(config.clone(), 11, 3, Device::Cpu).unwrap();
        let mut plain = SacLearner::new(config.clone(), 11, 3, Device::Cpu).unwrap();
        plain.set_fused_kernels(false);
        for step in 0..25 {
            let s_fast = fast.update(&replay).unwrap();
            let batch = Batch::sample(
                &replay.data,
                config.batch_size,
                &mut plain.rng,
                &Device::Cpu,
            )
            .unwrap();
            let s_plain = sac::update_plain(
                &plain.nets,
                &mut plain.opt,
                &plain.config,
                &batch,
                &mut plain.rng,
            )
            .unwrap();
            assert_eq!(s_fast, s_plain, "statistics of step {step}");
        }
        let (f, p, init) = (state_bits(&fast), state_bits(&plain), state_bits(&fresh));
        assert_eq!(f.len(), p.len());
        for ((name, a), (_, b)) in f.iter().zip(&p) {
            assert!(
                a == b,
                "{name} differs between the fast and the plain update"
            );
        }
        // Training moved every parameter (the comparison is not of two untouched copies).
        for ((name, a), (_, b)) in f.iter().zip(&init) {
            assert!(a != b || name.starts_with("adam"), "{name} never changed");
        }
    });
}
