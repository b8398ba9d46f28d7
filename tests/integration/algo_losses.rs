//! Losses, gradients, OPG and the building blocks of the updates on tiny hand-computed cases.

use candle_core::{Device, Tensor, Var};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use reg::algo::common::{critic_loss, critic_target};
use reg::algo::config::Activation;
use reg::algo::config::{preset, Algo, TrainConfig};
use reg::algo::iql::{awr_weights, expectile_loss};
use reg::algo::networks::{gaussian_log_prob, orthogonal, polyak, Mlp, Networks};
use reg::algo::reg::{flatten_grads, opg_combine, unflatten_grads, value_loss, wbc_weights};
use reg::algo::AlgoError;

fn t(v: &[f32]) -> Tensor {
    Tensor::from_slice(v, v.len(), &Device::Cpu).unwrap()
}

fn vec(t: &Tensor) -> Vec<f32> {
    t.to_vec1::<f32>().unwrap()
}

fn scalar(t: &Tensor) -> f64 {
    t.to_scalar::<f32>().unwrap() as f64
}

fn close(a: &[f32], b: &[f64], tol: f64) {
    assert_eq!(a.len(), b.len(), "{a:?} vs {b:?}");
    for (x, y) in a.iter().zip(b) {
        assert!((*x as f64 - y).abs() <= tol, "{a:?} vs {b:?}");
    }
}

#[test]
fn reg_value_loss_and_gradient() {
    // u = q - v = [0.5, -1, 1]; L = mean(0.5 relu(u)^2) + alpha mean(v).
    let q = t(&[1.0, 2.0, 0.0]);
    let v = Var::from_tensor(&t(&[0.5, 3.0, -1.0])).unwrap();
    let loss = value_loss(&q, v.as_tensor(), 0.5).unwrap();
    assert!((scalar(&loss) - (0.5 * 1.25 / 3.0 + 0.5 * 2.5 / 3.0)).abs() < 1e-6);
    let grads = loss.backward().unwrap();
    // dL/dv_i = (-max(0, u_i) + alpha) / N.
    close(
        &vec(grads.get(v.as_tensor()).unwrap()),
        &[0.0, 0.5 / 3.0, -0.5 / 3.0],
        1e-6,
    );
}

#[test]
fn expectile_loss_and_gradient() {
    let q = t(&[1.0, 2.0, 0.0]);
    let v = Var::from_tensor(&t(&[0.5, 3.0, -1.0])).unwrap();
    let loss = expectile_loss(&q, v.as_tensor(), 0.7).unwrap();
    // |0.7 - 1(u<0)| u^2 = [0.7*0.25, 0.3*1, 0.7*1].
    assert!((scalar(&loss) - (0.175 + 0.3 + 0.7) / 3.0).abs() < 1e-6);
    let g = loss.backward().unwrap();
    // d/dv = -2 w u / N.
    close(
        &vec(g.get(v.as_tensor()).unwrap()),
        &[-0.7 / 3.0, 0.6 / 3.0, -1.4 / 3.0],
        1e-6,
    );
}

#[test]
fn wbc_and_awr_weights() {
    let w = wbc_weights(&t(&[1.0, 2.0, 200.0]), &t(&[0.5, 3.0, 50.0]), 100.0).unwrap();
    close(&vec(&w), &[0.5, 0.0, 100.0], 1e-6);
    let a = awr_weights(&t(&[1.0, 2.0, 0.0]), &t(&[0.5, 3.0, -2.0]), 3.0, 100.0).unwrap();
    close(&vec(&a), &[1.5f64.exp(), (-3.0f64).exp(), 100.0], 1e-4);
}

#[test]
fn critic_target_masks_terminal_transitions() {
    let y = critic_target(&t(&[1.0, 2.0]), &t(&[0.0, 1.0]), &t(&[10.0, 10.0]), 0.9).unwrap();
    close(&vec(&y), &[1.0 + 0.9 * 10.0, 2.0], 1e-6);
    let q1 = Var::from_tensor(&t(&[1.0, 2.0])).unwrap();
    let loss = critic_loss(q1.as_tensor(), &t(&[0.0, 4.0]), &t(&[1.0, 1.0])).unwrap();
    assert!((scalar(&loss) - (0.0 + 1.0 + 1.0 + 9.0) / 2.0).abs() < 1e-6);
    let g = loss.backward().unwrap();
    // d/dq1 = 2 (q1 - y) / N.
    close(&vec(g.get(q1.as_tensor()).unwrap()), &[0.0, 1.0], 1e-6);
}

#[test]
fn polyak_moves_targets_by_tau() {
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let dev = Device::Cpu;
    let online = Mlp::new(3, &[4], 1, Activation::Relu, &mut rng, &dev).unwrap();
    let target = Mlp::new(3, &[4], 1, Activation::Relu, &mut rng, &dev).unwrap();
    let before: Vec<Vec<f32>> = target
        .named_vars("t")
        .iter()
        .map(|(_, v)| v.flatten_all().unwrap().to_vec1().unwrap())
        .collect();
    polyak(&online, &target, 0.1).unwrap();
    for (((_, o), (_, tv)), b) in online
        .named_vars("o")
        .iter()
        .zip(target.named_vars("t"))
        .zip(before)
    {
        let o: Vec<f32> = o.flatten_all().unwrap().to_vec1().unwrap();
        let after: Vec<f32> = tv.flatten_all().unwrap().to_vec1().unwrap();
        for ((a, o), b) in after.iter().zip(&o).zip(&b) {
            assert!((a - (0.1 * o + 0.9 * b)).abs() < 1e-6);
        }
    }
}

#[test]
fn gaussian_log_prob_matches_the_formula() {
    let dev = Device::Cpu;
    let mean = Tensor::from_slice(&[0.0f32, 0.5], (1, 2), &dev).unwrap();
    let log_std = t(&[0.0, (0.5f32).ln()]);
    let a = Tensor::from_slice(&[1.0f32, 0.0], (1, 2), &dev).unwrap();
    let lp = gaussian_log_prob(&mean, &log_std, &a).unwrap();
    let c = 0.5 * (2.0 * std::f64::consts::PI).ln();
    // dim 0: z = 1; dim 1: z = -0.5/0.5 = -1, minus ln 0.5.
    let expect = (-0.5 - c) + (-0.5 - 0.5f64.ln() - c);
    close(&vec(&lp), &[expect], 1e-5);
}

#[test]
fn opg_adds_only_the_orthogonal_component() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    use rand_distr::{Distribution, StandardNormal};
    let g_wbc: Vec<f32> = (0..1000).map(|_| StandardNormal.sample(&mut rng)).collect();
    let g_pg: Vec<f32> = (0..1000).map(|_| StandardNormal.sample(&mut rng)).collect();
    let (g, stats) = opg_combine(&g_wbc, &g_pg, 0.7);
    let added: Vec<f64> = g
        .iter()
        .zip(&g_wbc)
        .map(|(&a, &b)| a as f64 - b as f64)
        .collect();
    let dot: f64 = added.iter().zip(&g_wbc).map(|(a, &b)| a * b as f64).sum();
    let na = added.iter().map(|a| a * a).sum::<f64>().sqrt();
    assert!(na > 1.0, "the added component is not trivial");
    assert!((dot / (na * stats.g_wbc_norm)).abs() < 1e-5);
    // λ = 0 is WBC exactly.
    let (g0, _) = opg_combine(&g_wbc, &g_pg, 0.0);
    assert_eq!(g0, g_wbc);
    // Aligned gradients: g_pg = 2 g_wbc gives g_wbc + λ·0.
    let aligned: Vec<f32> = g_wbc.iter().map(|x| 2.0 * x).collect();
    let (ga, sa) = opg_combine(&g_wbc, &aligned, 0.5);
    for (a, b) in ga.iter().zip(&g_wbc) {
        assert!((a - b).abs() < 1e-5);
    }
    assert!((sa.cos - 1.0).abs() < 1e-9);
    // Opposed gradients are removed entirely too (the "safety brake").
    let opposed: Vec<f32> = g_wbc.iter().map(|x| -3.0 * x).collect();
    let (go, so) = opg_combine(&g_wbc, &opposed, 0.5);
    assert!((so.cos + 1.0).abs() < 1e-9);
    for (a, b) in go.iter().zip(&g_wbc) {
        assert!((a - b).abs() < 1e-5);
    }
}

#[test]
fn opg_on_real_policy_gradients_round_trips_through_the_grad_store() {
    let config = {
        let mut c = TrainConfig::defaults(Algo::Reg, "pointmass", "x");
        c.hidden = vec![8, 8];
        c
    };
    let dev = Device::Cpu;
    let nets = Networks::new(&config, 4, 2, &dev).unwrap();
    let obs = Tensor::from_vec((0..20).map(|i| i as f32 * 0.1).collect(), (5, 4), &dev).unwrap();
    let act = Tensor::from_vec(
        (0..10).map(|i| (i as f32 * 0.37).sin()).collect(),
        (5, 2),
        &dev,
    )
    .unwrap();
    let (mean, log_std) = nets.actor.forward(&obs).unwrap();
    let lp = gaussian_log_prob(&mean, &log_std, &act).unwrap();
    let l1 = lp.mean_all().unwrap().neg().unwrap();
    let l2 = (lp.sqr().unwrap().mean_all().unwrap()).neg().unwrap();
    let vars = nets.actor.named_vars();
    let mut g1 = l1.backward().unwrap();
    let g2 = l2.backward().unwrap();
    let f1 = flatten_grads(&g1, &vars).unwrap();
    let f2 = flatten_grads(&g2, &vars).unwrap();
    let n_params: usize = vars.iter().map(|(_, v)| v.elem_count()).sum();
    assert_eq!(f1.len(), n_params);
    let (g, _) = opg_combine(&f1, &f2, 1.0);
    unflatten_grads(&g, &vars, &mut g1).unwrap();
    assert_eq!(flatten_grads(&g1, &vars).unwrap(), g);
    // The projected part is orthogonal to g_wbc in f32 too.
    let added: Vec<f64> = g.iter().zip(&f1).map(|(a, b)| (a - b) as f64).collect();
    let dot: f64 = added.iter().zip(&f1).map(|(a, &b)| a * b as f64).sum();
    let na = added.iter().map(|a| a * a).sum::<f64>().sqrt();
    let nw = f1.iter().map(|&a| (a as f64).powi(2)).sum::<f64>().sqrt();
    assert!((dot / (na * nw)).abs() < 1e-5);
}

#[test]
fn orthogonal_init_has_orthonormal_rows_times_gain() {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    for (rows, cols) in [(4, 10), (10, 4), (6, 6)] {
        let w = orthogonal(rows, cols, 2f64.sqrt(), &mut rng);
        // W Wᵀ = 2 I (rows ≤ cols) or Wᵀ W = 2 I (rows > cols).
        let (n, m, stride_outer, stride_inner) = if rows <= cols {
            (rows, cols, cols, 1)
        } else {
            (cols, rows, 1, cols)
        };
        for i in 0..n {
            for j in 0..n {
                let d: f64 = (0..m)
                    .map(|k| {
                        w[i * stride_outer + k * stride_inner] as f64
                            * w[j * stride_outer + k * stride_inner] as f64
                    })
                    .sum();
                let expect = if i == j { 2.0 } else { 0.0 };
                assert!((d - expect).abs() < 1e-5, "{rows}x{cols} ({i},{j}) = {d}");
            }
        }
    }
}

#[test]
fn presets_cosine_schedule_and_errors() {
    assert_eq!(preset("hopper-medium-v2"), Some((0.8, 0.4)));
    assert_eq!(preset("data/hopper_medium-v2.hdf5"), Some((0.8, 0.4)));
    assert_eq!(preset("antmaze-umaze-diverse-v0"), Some((0.5, 0.1)));
    assert_eq!(preset("halfcheetah-medium-expert"), Some((0.2, 0.0)));
    assert_eq!(preset("hopper-random-v2"), None);
    assert_eq!(
        preset("Ant_maze_big-maze_noisy_multistart_True_multigoal_True_sparse_fixed.hdf5"),
        Some((0.2, 0.4))
    );
    assert_eq!(
        preset("Ant_maze_u-maze_noisy_multistart_True_multigoal_True_sparse.hdf5"),
        Some((0.5, 0.1))
    );
    let err =
        TrainConfig::resolve(Algo::Reg, "hopper", "hopper-random-v2", None, None).unwrap_err();
    assert!(matches!(err, AlgoError::NoPreset { .. }));
    assert!(err.to_string().contains("--alpha"), "{err}");
    let c = TrainConfig::resolve(
        Algo::Reg,
        "hopper",
        "hopper-random-v2",
        Some(0.5),
        Some(0.1),
    )
    .unwrap();
    assert_eq!((c.alpha, c.lambda), (0.5, 0.1));
    assert!(TrainConfig::resolve(Algo::Bc, "hopper", "hopper-random-v2", None, None).is_ok());
    let c =
        TrainConfig::resolve(Algo::Reg, "antmaze-umaze", "antmaze-umaze-v2", None, None).unwrap();
    assert_eq!(c.hidden, vec![256, 256, 128, 64]);
    assert_eq!((c.expectile, c.beta), (0.9, 10.0));
    let mut c = TrainConfig::defaults(Algo::Reg, "hopper", "hopper-medium-v2");
    assert_eq!(
        (c.hidden.clone(), c.alpha, c.lambda),
        (vec![256, 256], 0.8, 0.4)
    );
    c.steps = 100;
    assert_eq!(c.policy_lr_at(0), 2e-4);
    assert!((c.policy_lr_at(50) - 1e-4).abs() < 1e-12);
    assert!(c.policy_lr_at(100).abs() < 1e-12);
}
