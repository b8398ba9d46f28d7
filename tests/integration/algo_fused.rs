//! The fused CPU kernels (Adam, Polyak averaging, the MLP layer: `reg::algo::fused`) give bit-identical
//! results to the straightforward candle formulation: whole training runs of every
//! algorithm, with both selections, must end with the same bits in every parameter and
//! optimizer moment and report the same losses.

use reg::algo::{Algo, Learner, TrainConfig};
use reg::data::Transitions;

/// `steps` updates at widths `hidden` and minibatch size `batch`, on `env`'s networks
/// (hopper: ReLU; antmaze-umaze: swish for REG and BC).
struct Size {
    env: &'static str,
    hidden: Vec<usize>,
    batch: usize,
    steps: usize,
}

fn small() -> Size {
    Size {
        env: "hopper",
        hidden: vec![64, 48],
        batch: 96,
        steps: 12,
    }
}

fn run(
    algo: Algo,
    lambda: f64,
    fused: bool,
    size: &Size,
    data: &Transitions,
) -> (Vec<String>, Learner) {
    let mut c = TrainConfig::defaults(algo, size.env, "hopper-medium-v2");
    c.lambda = lambda;
    c.hidden = size.hidden.clone();
    c.batch_size = size.batch;
    c.steps = 40;
    let mut learner =
        Learner::new(c, data.obs_dim, data.act_dim, candle_core::Device::Cpu).unwrap();
    learner.set_fused_kernels(fused);
    let stats = (0..size.steps)
        .map(|_| format!("{:?}", learner.update(data).unwrap()))
        .collect();
    (stats, learner)
}

#[test]
fn fused_kernels_match_the_candle_formulation_bit_for_bit() {
    let data = crate::train_support::random_transitions(500, 11, 3, 7, 30);
    // The benchmark's shapes too: gemm's blocking depends on the matrix sizes.
    let full = Size {
        env: "hopper",
        hidden: vec![256, 256],
        batch: 512,
        steps: 2,
    };
    let swish = || Size {
        env: "antmaze-umaze",
        hidden: vec![64, 48, 32],
        ..small()
    };
    for (algo, lambda, size) in [
        (Algo::Reg, 0.4, small()),
        (Algo::Reg, 0.0, small()),
        (Algo::Iql, 0.0, small()),
        (Algo::Bc, 0.0, small()),
        (Algo::Reg, 0.4, full),
        (Algo::Reg, 0.4, swish()),
        (Algo::Bc, 0.0, swish()),
    ] {
        let activation = TrainConfig::defaults(algo, size.env, "").activation;
        let (stats_fused, fused) = run(algo, lambda, true, &size, &data);
        let (stats_ref, reference) = run(algo, lambda, false, &size, &data);
        assert_eq!(
            stats_fused, stats_ref,
            "{algo:?} λ={lambda} {activation:?}: step statistics differ"
        );
        let (a, b) = (
            crate::train_support::learner_bits(&fused),
            crate::train_support::learner_bits(&reference),
        );
        assert_eq!(a.len(), b.len());
        for ((name, x), (_, y)) in a.iter().zip(&b) {
            assert!(
                x == y,
                "{algo:?} λ={lambda} {activation:?}: {name} differs between fused and reference"
            );
        }
        // The runs really trained: the weights moved away from the initialisation.
        let init = Learner::new(
            fused.config.clone(),
            data.obs_dim,
            data.act_dim,
            candle_core::Device::Cpu,
        )
        .unwrap();
        assert_ne!(
            crate::train_support::learner_bits(&init)[0].1,
            a[0].1,
            "{algo:?}: actor weights did not change"
        );
    }
}
