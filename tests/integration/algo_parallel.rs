//! The REG and IQL updates that training runs (`reg::update`, `iql::update`) run independent
//! work in parallel (Q1 ∥ Q2, the value step ∥ the critics' forward passes, V(s) ∥ V(s'),
//! the policy step ∥ the critic step, split per-critic backward passes). The library keeps
//! the plain sequential step beside each (`reg::update_plain`, `iql::update_plain`: the
//! algorithm top to bottom, one backward pass of the summed critic loss); this test requires
//! the fast update on a two-thread pool to give the same step statistics and the same bits in
//! every parameter and Adam moment as the plain one on the main thread.

use reg::algo::batch::Batch;
use reg::algo::{iql, reg as reg_algo, Algo, Learner, TrainConfig};
use reg::data::Transitions;

fn learner(
    algo: Algo,
    lambda: f64,
    hidden: Vec<usize>,
    batch: usize,
    data: &Transitions,
) -> Learner {
    let mut c = TrainConfig::defaults(algo, "hopper", "hopper-medium-v2");
    c.lambda = lambda;
    c.hidden = hidden;
    c.batch_size = batch;
    c.steps = 40;
    Learner::new(c, data.obs_dim, data.act_dim, candle_core::Device::Cpu).unwrap()
}

/// `steps` fast updates on a two-thread pool against `steps` plain updates.
fn compare(algo: Algo, lambda: f64, hidden: Vec<usize>, batch: usize, steps: usize) {
    let data = crate::train_support::random_transitions(600, 11, 3, 3, 25);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .unwrap();
    let mut parallel = learner(algo, lambda, hidden.clone(), batch, &data);
    let stats_parallel: Vec<String> = pool.install(|| {
        (0..steps)
            .map(|_| format!("{:?}", parallel.update(&data).unwrap()))
            .collect()
    });
    let mut seq = learner(algo, lambda, hidden, batch, &data);
    let stats_seq: Vec<String> = (0..steps)
        .map(|_| {
            let l = &mut seq;
            let batch = Batch::sample(&data, l.config.batch_size, &mut l.rng, &l.device).unwrap();
            let s = match algo {
                Algo::Reg => reg_algo::update_plain(
                    &l.nets, &mut l.opt, &l.config, &batch, &mut l.rng, l.step,
                ),
                Algo::Iql => iql::update_plain(&l.nets, &mut l.opt, &l.config, &batch, l.step),
                Algo::Bc => unreachable!("BC has no parallel work"),
            }
            .unwrap();
            l.step += 1;
            format!("{s:?}")
        })
        .collect();
    assert_eq!(
        stats_parallel, stats_seq,
        "{algo:?} λ={lambda}: step statistics differ"
    );
    let (a, b) = (
        crate::train_support::learner_bits(&parallel),
        crate::train_support::learner_bits(&seq),
    );
    assert_eq!(a.len(), b.len());
    for ((name, x), (_, y)) in a.iter().zip(&b) {
        assert!(
            x == y,
            "{algo:?} λ={lambda}: {name} differs from the sequential update"
        );
    }
    assert_eq!(parallel.rng, seq.rng, "{algo:?}: the RNG streams diverged");
}

#[test]
fn fast_reg_update_matches_the_plain_one_bit_for_bit() {
    compare(Algo::Reg, 0.4, vec![64, 48], 96, 12);
    compare(Algo::Reg, 0.0, vec![64, 48], 96, 12);
    // The benchmark's shapes (256 × 256, batch 512), where gemm splits its work across threads.
    compare(Algo::Reg, 0.4, vec![256, 256], 512, 3);
}

#[test]
fn fast_iql_update_matches_the_plain_one_bit_for_bit() {
    compare(Algo::Iql, 0.0, vec![64, 48], 96, 12);
    compare(Algo::Iql, 0.0, vec![256, 256], 512, 3);
}
