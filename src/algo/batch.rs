//! Uniform minibatches (with replacement) from the training transitions.

use crate::data::Transitions;
use candle_core::{Device, Result, Tensor};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// One minibatch as tensors.
#[derive(Debug)]
pub struct Batch {
    /// `B × obs_dim`.
    pub obs: Tensor,
    /// `B × act_dim`.
    pub act: Tensor,
    /// `(B,)`.
    pub rew: Tensor,
    /// `B × obs_dim`.
    pub next_obs: Tensor,
    /// `(B,)`, 1.0 on true terminations.
    pub done: Tensor,
}

impl Batch {
    /// Gathers the rows `idx` of `data`.
    pub fn gather(data: &Transitions, idx: &[usize], device: &Device) -> Result<Batch> {
        let (od, ad, b) = (data.obs_dim, data.act_dim, idx.len());
        let rows = |src: &[f32], w: usize| -> Vec<f32> {
            let mut out = Vec::with_capacity(b * w);
            for &i in idx {
                out.extend_from_slice(&src[i * w..(i + 1) * w]);
            }
            out
        };
        Ok(Batch {
            obs: Tensor::from_vec(rows(&data.observations, od), (b, od), device)?,
            act: Tensor::from_vec(rows(&data.actions, ad), (b, ad), device)?,
            rew: Tensor::from_vec(rows(&data.rewards, 1), b, device)?,
            next_obs: Tensor::from_vec(rows(&data.next_observations, od), (b, od), device)?,
            done: Tensor::from_vec(rows(&data.dones, 1), b, device)?,
        })
    }

    /// `batch_size` indices drawn uniformly with replacement, then gathered.
    pub fn sample(
        data: &Transitions,
        batch_size: usize,
        rng: &mut ChaCha8Rng,
        device: &Device,
    ) -> Result<Batch> {
        let n = data.len();
        let idx: Vec<usize> = (0..batch_size).map(|_| rng.random_range(0..n)).collect();
        Batch::gather(data, &idx, device)
    }
}

/// `rows × cols` standard normal draws from `rng`, as a tensor (the policy noise; drawn here
/// rather than with candle's `randn` so that it follows the checkpointed RNG).
pub fn standard_normal(
    rows: usize,
    cols: usize,
    rng: &mut ChaCha8Rng,
    device: &Device,
) -> Result<Tensor> {
    use rand_distr::{Distribution, StandardNormal};
    let v: Vec<f32> = (0..rows * cols)
        .map(|_| StandardNormal.sample(&mut *rng))
        .collect();
    Tensor::from_vec(v, (rows, cols), device)
}
