//! The networks every algorithm shares: MLPs with orthogonal initialisation, the value
//! network V(s), the twin critics Q1, Q2 with their targets, and the Gaussian policy.
//!
//! Parameters are plain `candle` [`Var`]s with stable names (`actor.l0.weight`, ...), so a
//! checkpoint is a flat safetensors file any reader opens.

use super::config::{Activation, TrainConfig};
use candle_core::{DType, Device, Result, Tensor, Var, D};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

/// `ln(2π) / 2`, the constant of the Gaussian log-density.
const HALF_LN_2PI: f64 = 0.918_938_533_204_672_7;

/// A matrix with orthonormal rows or columns (whichever are fewer), scaled by `gain`: the
/// `(rows × cols)` row-major result of `jax.nn.initializers.orthogonal(gain)`'s recipe
/// (QR of a standard normal matrix, signs fixed by `diag(R)`).
pub fn orthogonal(rows: usize, cols: usize, gain: f64, rng: &mut ChaCha8Rng) -> Vec<f32> {
    // Work on a tall matrix (n ≥ m) and transpose at the end if needed.
    let (n, m) = if rows >= cols {
        (rows, cols)
    } else {
        (cols, rows)
    };
    let mut a: Vec<f64> = (0..n * m)
        .map(|_| StandardNormal.sample(&mut *rng))
        .collect();
    // Modified Gram-Schmidt on the m columns of the n×m matrix `a` (column j at a[i*m + j]).
    for j in 0..m {
        for k in 0..j {
            let dot: f64 = (0..n).map(|i| a[i * m + j] * a[i * m + k]).sum();
            for i in 0..n {
                a[i * m + j] -= dot * a[i * m + k];
            }
        }
        let norm: f64 = (0..n).map(|i| a[i * m + j].powi(2)).sum::<f64>().sqrt();
        // diag(R) = norm > 0, so the sign correction of the QR recipe is the identity here.
        for i in 0..n {
            a[i * m + j] /= norm.max(1e-300);
        }
    }
    let mut out = vec![0f32; rows * cols];
    for r in 0..rows {
        for c in 0..cols {
            let v = if rows >= cols {
                a[r * m + c]
            } else {
                a[c * m + r]
            };
            out[r * cols + c] = (gain * v) as f32;
        }
    }
    out
}

/// One fully connected layer `y = x Wᵀ + b` (weight `out × in`, as torch and candle store it).
#[derive(Debug)]
pub struct Linear {
    /// `out × in`.
    pub weight: Var,
    /// `out`.
    pub bias: Var,
}

impl Linear {
    fn new(inp: usize, out: usize, rng: &mut ChaCha8Rng, device: &Device) -> Result<Linear> {
        let w = orthogonal(out, inp, 2f64.sqrt(), rng);
        Ok(Linear {
            weight: Var::from_tensor(&Tensor::from_vec(w, (out, inp), device)?)?,
            bias: Var::zeros(out, DType::F32, device)?,
        })
    }

    /// `x Wᵀ + b`; `fused` adds the bias with [`super::fused::bias_add`] (same values and
    /// gradients, a cheaper backward pass) where the tensors are on the CPU.
    fn forward(&self, x: &Tensor, fused: bool) -> Result<Tensor> {
        let xw = x.matmul(&self.weight.t()?)?;
        if fused && super::fused::is_cpu_f32_contiguous(&xw) {
            super::fused::bias_add(&xw, &self.bias)
        } else {
            xw.broadcast_add(&self.bias)
        }
    }
}

/// A multilayer perceptron: hidden layers with an activation, then a linear output.
#[derive(Debug)]
pub struct Mlp {
    /// Layers, input first; the last one is the output layer.
    pub layers: Vec<Linear>,
    /// Hidden nonlinearity.
    pub activation: Activation,
    /// Use the fused CPU layer kernel [`super::fused::linear`] (default; identical results to
    /// candle's matmul, `broadcast_add` and `relu` or `silu`, which `false` selects).
    pub fused: bool,
}

impl Mlp {
    /// `inp → hidden… → out`, orthogonal init with gain √2, zero biases.
    pub fn new(
        inp: usize,
        hidden: &[usize],
        out: usize,
        activation: Activation,
        rng: &mut ChaCha8Rng,
        device: &Device,
    ) -> Result<Mlp> {
        let mut sizes = vec![inp];
        sizes.extend_from_slice(hidden);
        sizes.push(out);
        let layers = sizes
            .windows(2)
            .map(|w| Linear::new(w[0], w[1], rng, device))
            .collect::<Result<Vec<_>>>()?;
        Ok(Mlp {
            layers,
            activation,
            fused: true,
        })
    }

    /// Forward pass.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let mut h = x.clone();
        let last = self.layers.len() - 1;
        for (i, layer) in self.layers.iter().enumerate() {
            let (w, b) = (layer.weight.as_tensor(), layer.bias.as_tensor());
            if self.fused && super::fused::linear_applies(&h, w, b) {
                // One node per layer (same values and gradients as the unfused ops below).
                let activation = (i < last).then_some(self.activation);
                h = super::fused::linear(&h, w, b, activation)?;
                continue;
            }
            h = layer.forward(&h, self.fused)?;
            if i < last {
                h = match self.activation {
                    Activation::Relu if self.fused && super::fused::is_cpu_f32_contiguous(&h) => {
                        super::fused::relu(&h)?
                    }
                    Activation::Relu => h.relu()?,
                    Activation::Swish => h.silu()?,
                };
            }
        }
        Ok(h)
    }

    /// Parameters with their names under `prefix`, in a fixed order (layer by layer,
    /// weight before bias).
    pub fn named_vars(&self, prefix: &str) -> Vec<(String, Var)> {
        let mut out = Vec::with_capacity(2 * self.layers.len());
        for (i, l) in self.layers.iter().enumerate() {
            out.push((format!("{prefix}.l{i}.weight"), l.weight.clone()));
            out.push((format!("{prefix}.l{i}.bias"), l.bias.clone()));
        }
        out
    }
}

/// The Gaussian policy: `mean = tanh(MLP(s))`, a learned state-independent `log_std`
/// clipped to `[log_std_min, log_std_max]`, no tanh squashing of samples.
#[derive(Debug)]
pub struct Actor {
    /// Trunk and mean head.
    pub net: Mlp,
    /// `act_dim`, initialised to 0.
    pub log_std: Var,
    /// Lower clip of `log_std`.
    pub log_std_min: f64,
    /// Upper clip of `log_std`.
    pub log_std_max: f64,
}

impl Actor {
    /// `(mean, log_std)` for a batch of observations: `(B × act_dim, act_dim)`.
    pub fn forward(&self, obs: &Tensor) -> Result<(Tensor, Tensor)> {
        let mean = self.net.forward(obs)?.tanh()?;
        let log_std = self
            .log_std
            .as_tensor()
            .clamp(self.log_std_min, self.log_std_max)?;
        Ok((mean, log_std))
    }

    /// Named parameters in the fixed order OPG flattens them: trunk layers, then `log_std`.
    pub fn named_vars(&self) -> Vec<(String, Var)> {
        let mut v = self.net.named_vars("actor");
        v.push(("actor.log_std".to_string(), self.log_std.clone()));
        v
    }
}

/// `log N(actions | mean, exp(log_std))` summed over action dims: shape `(B,)`.
pub fn gaussian_log_prob(mean: &Tensor, log_std: &Tensor, actions: &Tensor) -> Result<Tensor> {
    let z = actions.sub(mean)?.broadcast_div(&log_std.exp()?)?;
    let per_dim = (z.sqr()? * -0.5)?.broadcast_sub(log_std)?;
    let act_dim = mean.dim(D::Minus1)? as f64;
    per_dim.sum(D::Minus1)? - act_dim * HALF_LN_2PI
}

/// Every network of a run.
#[derive(Debug)]
pub struct Networks {
    /// The policy.
    pub actor: Actor,
    /// V(s).
    pub value: Mlp,
    /// Q1(s, a).
    pub q1: Mlp,
    /// Q2(s, a).
    pub q2: Mlp,
    /// Target of Q1 (Polyak average).
    pub q1_target: Mlp,
    /// Target of Q2 (Polyak average).
    pub q2_target: Mlp,
}

impl Networks {
    /// Builds and initialises every network from `config.seed` (targets copy Q1, Q2).
    pub fn new(
        config: &TrainConfig,
        obs_dim: usize,
        act_dim: usize,
        device: &Device,
    ) -> Result<Networks> {
        let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
        let h = &config.hidden;
        let act = config.activation;
        let actor_net = Mlp::new(obs_dim, h, act_dim, act, &mut rng, device)?;
        let value = Mlp::new(obs_dim, h, 1, act, &mut rng, device)?;
        let q1 = Mlp::new(obs_dim + act_dim, h, 1, act, &mut rng, device)?;
        let q2 = Mlp::new(obs_dim + act_dim, h, 1, act, &mut rng, device)?;
        let q1_target = copy_mlp(&q1)?;
        let q2_target = copy_mlp(&q2)?;
        Ok(Networks {
            actor: Actor {
                net: actor_net,
                log_std: Var::zeros(act_dim, DType::F32, device)?,
                log_std_min: config.log_std_min,
                log_std_max: config.log_std_max,
            },
            value,
            q1,
            q2,
            q1_target,
            q2_target,
        })
    }

    /// Selects the fused CPU kernels of every network's forward/backward pass (`true`, the
    /// default) or candle's plain ops (`false`); both give identical results.
    pub fn set_fused(&mut self, fused: bool) {
        for mlp in [
            &mut self.actor.net,
            &mut self.value,
            &mut self.q1,
            &mut self.q2,
            &mut self.q1_target,
            &mut self.q2_target,
        ] {
            mlp.fused = fused;
        }
    }

    /// Every parameter by name (the checkpoint layout).
    pub fn named_vars(&self) -> Vec<(String, Var)> {
        let mut v = self.actor.named_vars();
        v.extend(self.value.named_vars("value"));
        v.extend(self.q1.named_vars("q1"));
        v.extend(self.q2.named_vars("q2"));
        v.extend(self.q1_target.named_vars("q1_target"));
        v.extend(self.q2_target.named_vars("q2_target"));
        v
    }

    /// Parameters of both online critics (one optimizer updates them together).
    pub fn critic_vars(&self) -> Vec<(String, Var)> {
        let mut v = self.q1.named_vars("q1");
        v.extend(self.q2.named_vars("q2"));
        v
    }

    /// V(s) as shape `(B,)`.
    pub fn v(&self, obs: &Tensor) -> Result<Tensor> {
        self.value.forward(obs)?.squeeze(1)
    }

    /// `(Q1(s,a), Q2(s,a))`, each `(B,)` (the two networks run in parallel).
    pub fn q(&self, obs: &Tensor, act: &Tensor) -> Result<(Tensor, Tensor)> {
        twin_parallel(&self.q1, &self.q2, obs, act)
    }

    /// `min(Q1', Q2')(s, a)` of the target critics, `(B,)`, detached from the graph (the two
    /// networks run in parallel).
    pub fn q_target_min(&self, obs: &Tensor, act: &Tensor) -> Result<Tensor> {
        twin_min_parallel(&self.q1_target, &self.q2_target, obs, act)
    }

    /// [`Networks::q_target_min`] with one network after the other (the plain updates).
    pub fn q_target_min_plain(&self, obs: &Tensor, act: &Tensor) -> Result<Tensor> {
        twin_min(&self.q1_target, &self.q2_target, obs, act)
    }
}

/// `(q1(s, a), q2(s, a))` of a pair of critics on `concat(s, a)`, each `(B,)`, one network
/// after the other.
pub fn twin(q1: &Mlp, q2: &Mlp, obs: &Tensor, act: &Tensor) -> Result<(Tensor, Tensor)> {
    let sa = Tensor::cat(&[obs, act], 1)?;
    Ok((q1.forward(&sa)?.squeeze(1)?, q2.forward(&sa)?.squeeze(1)?))
}

/// [`twin`] with the two networks in parallel ([`join`]; same values).
pub fn twin_parallel(q1: &Mlp, q2: &Mlp, obs: &Tensor, act: &Tensor) -> Result<(Tensor, Tensor)> {
    let sa = Tensor::cat(&[obs, act], 1)?;
    join(
        || q1.forward(&sa)?.squeeze(1),
        || q2.forward(&sa)?.squeeze(1),
    )
}

/// `min(q1, q2)(s, a)`, `(B,)`, detached from the graph.
pub fn twin_min(q1: &Mlp, q2: &Mlp, obs: &Tensor, act: &Tensor) -> Result<Tensor> {
    let (a, b) = twin(q1, q2, obs, act)?;
    a.minimum(&b)?.detach().contiguous()
}

/// [`twin_min`] with the two networks in parallel (same values).
pub fn twin_min_parallel(q1: &Mlp, q2: &Mlp, obs: &Tensor, act: &Tensor) -> Result<Tensor> {
    let (a, b) = twin_parallel(q1, q2, obs, act)?;
    a.minimum(&b)?.detach().contiguous()
}

/// Runs two independent computations on the rayon pool, in parallel where a thread is free
/// (sequentially with one thread), and returns both results or the first error.
///
/// The update steps use it for work on disjoint networks (Q1 and Q2, the policy and the
/// critics). Each side performs exactly the ops it would perform alone (candle's ops and
/// its gemm calls give the same bits whatever thread runs them), so results do not depend
/// on the number of threads.
pub fn join<A: Send, B: Send>(
    a: impl FnOnce() -> Result<A> + Send,
    b: impl FnOnce() -> Result<B> + Send,
) -> Result<(A, B)> {
    let (a, b) = rayon::join(a, b);
    Ok((a?, b?))
}

fn copy_mlp(src: &Mlp) -> Result<Mlp> {
    let layers = src
        .layers
        .iter()
        .map(|l| {
            Ok(Linear {
                weight: Var::from_tensor(&l.weight.as_tensor().copy()?)?,
                bias: Var::from_tensor(&l.bias.as_tensor().copy()?)?,
            })
        })
        .collect::<Result<Vec<_>>>()?;
    Ok(Mlp {
        layers,
        activation: src.activation,
        fused: src.fused,
    })
}

/// Polyak averaging `target ← tau · online + (1 − tau) · target`, parameter by parameter
/// (on the CPU by a fused in-place loop, bit-identical to [`polyak_reference`]).
pub fn polyak(online: &Mlp, target: &Mlp, tau: f64) -> Result<()> {
    for (o, t) in online.layers.iter().zip(&target.layers) {
        for (ov, tv) in [(&o.weight, &t.weight), (&o.bias, &t.bias)] {
            if !super::fused::polyak_step(ov.as_tensor(), tv.as_tensor(), tau)? {
                polyak_param_reference(ov, tv, tau)?;
            }
        }
    }
    Ok(())
}

/// [`polyak`] written with candle tensor ops (the readable formulation).
pub fn polyak_reference(online: &Mlp, target: &Mlp, tau: f64) -> Result<()> {
    for (o, t) in online.layers.iter().zip(&target.layers) {
        for (ov, tv) in [(&o.weight, &t.weight), (&o.bias, &t.bias)] {
            polyak_param_reference(ov, tv, tau)?;
        }
    }
    Ok(())
}

fn polyak_param_reference(ov: &Var, tv: &Var, tau: f64) -> Result<()> {
    let next = ((ov.as_tensor() * tau)? + (tv.as_tensor() * (1.0 - tau))?)?;
    tv.set(&next)
}
