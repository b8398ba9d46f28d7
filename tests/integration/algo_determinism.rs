//! Same seed and data give identical losses and weights, with one thread and with two
//! (candle's CPU matmuls run on the rayon pool they are called from).

use reg::algo::{Algo, Learner, TrainConfig};
use reg::data::Transitions;

/// Losses of `steps` updates and the final actor weights, on a pool of `threads` threads.
fn run(threads: usize, steps: usize, data: &Transitions) -> (Vec<String>, Vec<f32>) {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    pool.install(|| {
        // Full-size networks (256 × 256, batch 512) as the real runs use them.
        let mut c = TrainConfig::defaults(Algo::Reg, "hopper", "hopper-medium-v2");
        c.steps = 1000;
        let mut learner =
            Learner::new(c, data.obs_dim, data.act_dim, candle_core::Device::Cpu).unwrap();
        let losses = (0..steps)
            .map(|_| format!("{:?}", learner.update(data).unwrap()))
            .collect();
        let w = learner.nets.actor.net.layers[1]
            .weight
            .as_tensor()
            .flatten_all()
            .unwrap()
            .to_vec1()
            .unwrap();
        (losses, w)
    })
}

#[test]
fn training_is_bit_identical_across_runs_and_thread_counts() {
    let data = crate::train_support::random_transitions(5000, 11, 3, 0, 50);
    let one = run(1, 6, &data);
    let two = run(2, 6, &data);
    let again = run(2, 6, &data);
    assert_eq!(two, again, "two runs on two threads differ");
    assert_eq!(one, two, "one thread and two threads differ");
}
