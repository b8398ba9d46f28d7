//! The trained Gaussian actor as a [`Policy`]: a plain-Rust forward pass (no tensors), cheap
//! per observation and safe to share between evaluation threads.

use super::config::{Activation, TrainConfig};
use super::networks::Actor;
use super::AlgoError;
use crate::policy::{ActionSample, Policy};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

/// One dense layer, weight `out × in` row-major, kept transposed (`in × out`) as well so the
/// forward pass runs over contiguous output lanes.
#[derive(Debug, Clone, PartialEq)]
struct Dense {
    weight: Vec<f32>,
    weight_t: Vec<f32>,
    bias: Vec<f32>,
    inp: usize,
    out: usize,
}

/// Outputs per register tile of [`accumulate_columns`]: 64 f32 are eight AVX registers
/// (sixteen SSE ones), so a tile's sums stay in registers across all inputs.
const TILE: usize = 64;

/// `acc[o] = Σ_i weight_t[i][o] h[i]`, summed in input order from `Iterator::sum`'s
/// identity (overwrites `acc`). Outputs go in tiles of [`TILE`] held in registers while
/// the inputs stream past, instead of reloading and storing all of `acc` for each input.
/// Compiled for AVX2 too and picked at run time: eight lanes instead of SSE2's four.
/// Multiplies and adds stay separate instructions (Rust never fuses them), so every
/// version gives the same bits.
#[multiversion::multiversion(targets("x86_64+avx2"))]
fn accumulate_columns(weight_t: &[f32], h: &[f32], acc: &mut [f32]) {
    let out = acc.len();
    let zero: f32 = std::iter::empty::<f32>().sum();
    let full = out - out % TILE;
    for start in (0..full).step_by(TILE) {
        let mut tile = [zero; TILE];
        for (i, &x) in h.iter().enumerate() {
            let col = &weight_t[i * out + start..i * out + start + TILE];
            for (a, &w) in tile.iter_mut().zip(col) {
                *a += w * x;
            }
        }
        acc[start..start + TILE].copy_from_slice(&tile);
    }
    let rest = &mut acc[full..];
    rest.fill(zero);
    for (i, &x) in h.iter().enumerate() {
        let col = &weight_t[i * out + full..(i + 1) * out];
        for (a, &w) in rest.iter_mut().zip(col) {
            *a += w * x;
        }
    }
}

impl Dense {
    fn new(weight: Vec<f32>, bias: Vec<f32>, inp: usize, out: usize) -> Dense {
        let mut weight_t = vec![0f32; weight.len()];
        for o in 0..out {
            for i in 0..inp {
                weight_t[i * out + o] = weight[o * inp + i];
            }
        }
        Dense {
            weight,
            weight_t,
            bias,
            inp,
            out,
        }
    }

    /// `bias + W h`. Each output sums `w[o][i] h[i]` in input order from the identity of
    /// `Iterator::sum`, exactly as the row-by-row dot product ([`Dense::forward_rows`]) does,
    /// so the results are bit-identical; looping over inputs outside and outputs inside
    /// lets the compiler vectorise across outputs (a dot product's sequential f32 sum
    /// cannot be).
    fn forward(&self, h: &[f32]) -> Vec<f32> {
        let mut acc = vec![0f32; self.out];
        accumulate_columns(&self.weight_t, h, &mut acc);
        // `bias + sum` (f32 addition is commutative, so this is the same bits).
        for (a, &b) in acc.iter_mut().zip(&self.bias) {
            *a += b;
        }
        acc
    }

    /// `bias + W h` as one dot product per output row (the straightforward formulation).
    #[cfg(test)]
    fn forward_rows(&self, h: &[f32]) -> Vec<f32> {
        let mut out = self.bias.clone();
        for (o, row) in out.iter_mut().zip(self.weight.chunks_exact(self.inp)) {
            *o += row.iter().zip(h).map(|(w, x)| w * x).sum::<f32>();
        }
        out
    }
}

/// The MLP's output for one observation: `layers` in order, `activation` after each but the
/// last.
fn mlp_forward(layers: &[Dense], activation: Activation, obs: &[f64]) -> Vec<f32> {
    let mut h: Vec<f32> = obs.iter().map(|&x| x as f32).collect();
    let last = layers.len() - 1;
    for (i, l) in layers.iter().enumerate() {
        h = l.forward(&h);
        if i < last {
            for v in &mut h {
                *v = match activation {
                    Activation::Relu => v.max(0.0),
                    Activation::Swish => *v / (1.0 + (-*v).exp()),
                };
            }
        }
    }
    debug_assert_eq!(h.len(), layers[last].out);
    h
}

/// The Gaussian policy `N(tanh(MLP(s)), exp(log_std)²)`; its deterministic action is the
/// mean `tanh(MLP(s))` clipped to [-1, 1].
#[derive(Debug, Clone, PartialEq)]
pub struct GaussianPolicy {
    layers: Vec<Dense>,
    activation: Activation,
    /// Already clipped to the configured range.
    log_std: Vec<f32>,
    obs_dim: usize,
    act_dim: usize,
    description: String,
}

impl GaussianPolicy {
    /// Copies the weights of a training actor.
    pub fn from_actor(
        actor: &Actor,
        config: &TrainConfig,
        obs_dim: usize,
        act_dim: usize,
    ) -> Result<GaussianPolicy, AlgoError> {
        let mut layers = Vec::new();
        for l in &actor.net.layers {
            let (out, inp) = l.weight.as_tensor().dims2()?;
            layers.push(Dense::new(
                l.weight.as_tensor().flatten_all()?.to_vec1()?,
                l.bias.as_tensor().to_vec1()?,
                inp,
                out,
            ));
        }
        let log_std = actor.log_std.as_tensor().to_vec1::<f32>()?;
        GaussianPolicy::from_parts(layers, log_std, config, obs_dim, act_dim)
    }

    fn from_parts(
        layers: Vec<Dense>,
        log_std: Vec<f32>,
        config: &TrainConfig,
        obs_dim: usize,
        act_dim: usize,
    ) -> Result<GaussianPolicy, AlgoError> {
        let (lo, hi) = (config.log_std_min as f32, config.log_std_max as f32);
        Ok(GaussianPolicy {
            layers,
            activation: config.activation,
            log_std: log_std.iter().map(|s| s.clamp(lo, hi)).collect(),
            obs_dim,
            act_dim,
            description: format!(
                "{} gaussian policy, hidden {:?} {:?}, trained on {} ({} steps)",
                config.algo.name(),
                config.hidden,
                config.activation,
                config.dataset,
                config.steps
            ),
        })
    }

    /// Builds the policy from named actor tensors (`actor.l<i>.weight`, `actor.l<i>.bias`,
    /// `actor.log_std`) as a checkpoint stores them; `get(name)` returns `(shape, values)`.
    pub(crate) fn from_named(
        mut get: impl FnMut(&str) -> Option<(Vec<usize>, Vec<f32>)>,
        config: &TrainConfig,
        obs_dim: usize,
        act_dim: usize,
    ) -> Result<GaussianPolicy, String> {
        let mut layers = Vec::new();
        let mut expect_in = obs_dim;
        for i in 0..=config.hidden.len() {
            let expect_out = config.hidden.get(i).copied().unwrap_or(act_dim);
            let wname = format!("actor.l{i}.weight");
            let bname = format!("actor.l{i}.bias");
            let (ws, w) = get(&wname).ok_or_else(|| format!("tensor {wname} is missing"))?;
            let (bs, b) = get(&bname).ok_or_else(|| format!("tensor {bname} is missing"))?;
            if ws != [expect_out, expect_in] || bs != [expect_out] {
                return Err(format!(
                    "{wname} has shape {ws:?} and {bname} {bs:?}, expected [{expect_out}, {expect_in}] and [{expect_out}]"
                ));
            }
            layers.push(Dense::new(w, b, expect_in, expect_out));
            expect_in = expect_out;
        }
        let (ls_shape, log_std) =
            get("actor.log_std").ok_or_else(|| "tensor actor.log_std is missing".to_string())?;
        if ls_shape != [act_dim] {
            return Err(format!(
                "actor.log_std has shape {ls_shape:?}, expected [{act_dim}]"
            ));
        }
        GaussianPolicy::from_parts(layers, log_std, config, obs_dim, act_dim)
            .map_err(|e| e.to_string())
    }

    /// Observation width.
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    /// The clipped log standard deviation.
    pub fn log_std(&self) -> &[f32] {
        &self.log_std
    }

    /// The Gaussian mean `tanh(MLP(obs))` for one observation.
    pub fn mean(&self, obs: &[f64]) -> Vec<f32> {
        let h = mlp_forward(&self.layers, self.activation, obs);
        h.iter().map(|v| v.tanh()).collect()
    }
}

impl Policy for GaussianPolicy {
    fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    fn act_dim(&self) -> usize {
        self.act_dim
    }

    fn act_deterministic(&self, obs: &[f64]) -> Vec<Vec<f64>> {
        obs.chunks_exact(self.obs_dim.max(1))
            .map(|row| {
                self.mean(row)
                    .iter()
                    .map(|&m| (m as f64).clamp(-1.0, 1.0))
                    .collect()
            })
            .collect()
    }

    /// `a ~ N(mean, std²)`, clipped to [-1, 1]; `log_prob` is the Gaussian density of the
    /// unclipped draw (the density the policy was trained with).
    fn sample(&self, obs: &[f64], rng: &mut ChaCha8Rng) -> ActionSample {
        let mean = self.mean(obs);
        let mut action = Vec::with_capacity(self.act_dim);
        let mut log_prob = 0f64;
        for (&m, &ls) in mean.iter().zip(&self.log_std) {
            let z: f64 = StandardNormal.sample(&mut *rng);
            let a = m as f64 + (ls as f64).exp() * z;
            log_prob += -0.5 * z * z - ls as f64 - 0.5 * (2.0 * std::f64::consts::PI).ln();
            action.push(a.clamp(-1.0, 1.0));
        }
        ActionSample { action, log_prob }
    }

    fn describe(&self) -> String {
        self.description.clone()
    }
}

/// The SAC actor as a plain-Rust policy: `u ~ N(mean(s), exp(log_std(s))²)`, `a = tanh(u)`,
/// with `[mean | raw_log_std] = MLP(s)` (ReLU) and `log_std` rescaled by tanh into
/// `[log_std_min, log_std_max]` exactly as [`super::sac::SacActor`] does. Its deterministic
/// action is `tanh(mean)`.
#[derive(Debug, Clone, PartialEq)]
pub struct TanhGaussianPolicy {
    layers: Vec<Dense>,
    log_std_min: f32,
    log_std_max: f32,
    obs_dim: usize,
    act_dim: usize,
    description: String,
}

impl TanhGaussianPolicy {
    /// Builds the policy from its layers' `(weight out × in row-major, bias)`, input layer
    /// first; the last layer must have `2 · act_dim` outputs. `description` goes into
    /// dataset metadata.
    pub fn new(
        layers: Vec<(Vec<f32>, Vec<f32>)>,
        obs_dim: usize,
        act_dim: usize,
        log_std_range: (f64, f64),
        description: String,
    ) -> Result<TanhGaussianPolicy, String> {
        let mut dense = Vec::with_capacity(layers.len());
        let mut inp = obs_dim;
        for (i, (w, b)) in layers.into_iter().enumerate() {
            let out = b.len();
            if out == 0 || w.len() != out * inp {
                return Err(format!(
                    "actor layer {i}: weight has {} entries and bias {out}, expected {out}×{inp} and {out} > 0",
                    w.len()
                ));
            }
            dense.push(Dense::new(w, b, inp, out));
            inp = out;
        }
        if dense.is_empty() || inp != 2 * act_dim {
            return Err(format!(
                "the actor's output layer has {inp} outputs, expected 2 × {act_dim} (mean and log_std)"
            ));
        }
        Ok(TanhGaussianPolicy {
            layers: dense,
            log_std_min: log_std_range.0 as f32,
            log_std_max: log_std_range.1 as f32,
            obs_dim,
            act_dim,
            description,
        })
    }

    /// Copies the weights of a training actor.
    pub fn from_actor(
        actor: &super::sac::SacActor,
        obs_dim: usize,
        description: String,
    ) -> Result<TanhGaussianPolicy, AlgoError> {
        let mut layers = Vec::new();
        for l in &actor.net.layers {
            layers.push((
                l.weight.as_tensor().flatten_all()?.to_vec1::<f32>()?,
                l.bias.as_tensor().to_vec1::<f32>()?,
            ));
        }
        TanhGaussianPolicy::new(
            layers,
            obs_dim,
            actor.act_dim,
            (actor.log_std_min, actor.log_std_max),
            description,
        )
        .map_err(AlgoError::Config)
    }

    /// `(mean, log_std)` of the pre-tanh Gaussian for one observation.
    pub fn mean_log_std(&self, obs: &[f64]) -> (Vec<f32>, Vec<f32>) {
        let mut h = mlp_forward(&self.layers, Activation::Relu, obs);
        let half_range = 0.5 * (self.log_std_max - self.log_std_min);
        let log_std = h[self.act_dim..]
            .iter()
            .map(|&r| r.tanh() * half_range + (self.log_std_min + half_range))
            .collect();
        h.truncate(self.act_dim);
        (h, log_std)
    }
}

/// Draws `a = tanh(mean + exp(log_std) · z)`, `z ~ N(0, I)`, and its log-density
/// `Σ [log N(u; mean, std) − log(1 − tanh(u)²)]` (the tanh change of variables, evaluated
/// stably as `2 (ln 2 − u − softplus(−2u))`).
pub fn sample_tanh_gaussian(mean: &[f32], log_std: &[f32], rng: &mut ChaCha8Rng) -> ActionSample {
    let mut action = Vec::with_capacity(mean.len());
    let mut log_prob = 0f64;
    for (&m, &ls) in mean.iter().zip(log_std) {
        let z: f64 = StandardNormal.sample(&mut *rng);
        let (m, ls) = (m as f64, ls as f64);
        let u = m + ls.exp() * z;
        log_prob += -0.5 * z * z - ls - 0.5 * (2.0 * std::f64::consts::PI).ln();
        log_prob -= log_one_minus_tanh_sq(u);
        action.push(u.tanh().clamp(-1.0, 1.0));
    }
    ActionSample { action, log_prob }
}

/// `log(1 − tanh(u)²)` as `2 (ln 2 − u − softplus(−2u))`.
pub fn log_one_minus_tanh_sq(u: f64) -> f64 {
    let x = -2.0 * u;
    let softplus = x.max(0.0) + (-x.abs()).exp().ln_1p();
    2.0 * (std::f64::consts::LN_2 - u - softplus)
}

impl Policy for TanhGaussianPolicy {
    fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    fn act_dim(&self) -> usize {
        self.act_dim
    }

    fn act_deterministic(&self, obs: &[f64]) -> Vec<Vec<f64>> {
        obs.chunks_exact(self.obs_dim.max(1))
            .map(|row| {
                let (mean, _) = self.mean_log_std(row);
                mean.iter().map(|&m| (m as f64).tanh()).collect()
            })
            .collect()
    }

    /// `a = tanh(u)`, `u ~ N(mean, std²)`; `log_prob` is the density of `a` itself (the
    /// Gaussian density of `u` with the tanh correction).
    fn sample(&self, obs: &[f64], rng: &mut ChaCha8Rng) -> ActionSample {
        let (mean, log_std) = self.mean_log_std(obs);
        sample_tanh_gaussian(&mean, &log_std, rng)
    }

    fn describe(&self) -> String {
        self.description.clone()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    #[test]
    fn device_names_parse() {
        assert!(matches!(
            crate::algo::parse_device("cpu"),
            Ok(candle_core::Device::Cpu)
        ));
        for bad in ["gpu", "cuda:", "cuda:x", "cuda0"] {
            let err = crate::algo::parse_device(bad).unwrap_err().to_string();
            assert!(err.contains(bad), "{err}");
        }
        if !cfg!(feature = "cuda") {
            let err = crate::algo::parse_device("cuda:0").unwrap_err().to_string();
            assert!(err.contains("--features cuda"), "{err}");
        }
    }

    #[test]
    fn transposed_forward_is_bit_identical_to_row_dot_products() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for (inp, out) in [
            (11, 256),
            (256, 256),
            (256, 3),
            (1, 1),
            (17, 5),
            (9, 64),
            (13, 150),
        ] {
            let w: Vec<f32> = (0..inp * out)
                .map(|_| rng.random_range(-1.0..1.0))
                .collect();
            let mut b: Vec<f32> = (0..out).map(|_| rng.random_range(-0.1..0.1)).collect();
            // Signed zeros must come out the same too.
            b[0] = -0.0;
            let layer = Dense::new(w, b, inp, out);
            for _ in 0..20 {
                let mut h: Vec<f32> = (0..inp).map(|_| rng.random_range(-3.0..3.0)).collect();
                h[0] = 0.0;
                let fast: Vec<u32> = layer.forward(&h).iter().map(|v| v.to_bits()).collect();
                let slow: Vec<u32> = layer.forward_rows(&h).iter().map(|v| v.to_bits()).collect();
                assert_eq!(fast, slow, "{inp}x{out}");
            }
        }
    }
}
