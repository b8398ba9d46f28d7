//! Fused CPU kernels: the optimizer and Polyak updates as one in-place loop per parameter
//! instead of a chain of candle ops (each of which allocates and writes a whole temporary),
//! and the MLP layers as candle custom ops with one-pass backward passes ([`linear`]: the
//! whole `relu(x Wᵀ + b)` or `swish(x Wᵀ + b)` as one graph node; [`bias_add`] and [`relu`]
//! on their own).
//!
//! Every kernel computes exactly the f32 operations, in the same order, that the candle
//! formulation it replaces performs (candle's `t * s` is `affine(s, 0)`, i.e. `t * s + 0`
//! in f32; `t + s` is `t * 1 + s`; a sum over rows runs in row order from +0), so results
//! are bit-identical: `tests/integration/algo_fused.rs` trains with both selections
//! ([`crate::algo::Learner::set_fused_kernels`]) and compares every parameter and moment bit
//! for bit. On a non-CPU device, or a tensor that is not a contiguous f32 tensor, the
//! callers use the candle formulation ([`super::adam::Adam::step_reference`],
//! [`super::networks::polyak_reference`], `broadcast_add`, `relu`).

use super::config::Activation;
use candle_core::backend::BackendStorage;
use candle_core::{CpuStorage, InplaceOp1, Layout, Result, Shape, Storage, Tensor};
use std::sync::OnceLock;

/// Runs `f` on the f32 values of `t` if it is a contiguous f32 tensor on the CPU.
pub fn with_cpu_slice<R>(t: &Tensor, f: impl FnOnce(&[f32]) -> R) -> Option<R> {
    let (storage, layout) = t.storage_and_layout();
    let Storage::Cpu(CpuStorage::F32(data)) = &*storage else {
        return None;
    };
    let (start, end) = layout.contiguous_offsets()?;
    Some(f(&data[start..end]))
}

/// True if `t` lives on the CPU as f32 with a contiguous layout.
pub fn is_cpu_f32_contiguous(t: &Tensor) -> bool {
    with_cpu_slice(t, |_| ()).is_some()
}

/// An in-place op that hands the tensor's contiguous f32 values to a closure.
struct InPlace<F: Fn(&mut [f32])>(F);

impl<F: Fn(&mut [f32])> InplaceOp1 for InPlace<F> {
    fn name(&self) -> &'static str {
        "reg-fused-inplace"
    }

    fn cpu_fwd(&self, storage: &mut CpuStorage, layout: &Layout) -> Result<()> {
        let CpuStorage::F32(data) = storage else {
            candle_core::bail!("fused kernel: expected an f32 tensor");
        };
        let Some((start, end)) = layout.contiguous_offsets() else {
            candle_core::bail!("fused kernel: expected a contiguous tensor");
        };
        (self.0)(&mut data[start..end]);
        Ok(())
    }
}

/// Applies `f` to the values of `t` in place (a contiguous f32 CPU tensor).
pub fn update_in_place(t: &Tensor, f: impl Fn(&mut [f32])) -> Result<()> {
    t.inplace_op1(&InPlace(f))
}

/// Coefficients of one Adam update, as the candle formulation converts them to f32.
#[derive(Debug, Clone, Copy)]
pub struct AdamCoefs {
    /// β1.
    pub b1: f32,
    /// 1 − β1.
    pub one_minus_b1: f32,
    /// β2.
    pub b2: f32,
    /// 1 − β2.
    pub one_minus_b2: f32,
    /// 1 / (1 − β1ᵗ).
    pub scale_m: f32,
    /// 1 / (1 − β2ᵗ).
    pub scale_v: f32,
    /// ε.
    pub eps: f32,
    /// Learning rate.
    pub lr: f32,
}

/// One Adam update of `theta` with moments `m`, `v` and gradient `g` (all contiguous f32 CPU
/// tensors of one shape, `g` not sharing storage with the others). Returns `Ok(false)`
/// without touching anything if a tensor does not qualify.
pub fn adam_step(theta: &Tensor, m: &Tensor, v: &Tensor, g: &Tensor, c: AdamCoefs) -> Result<bool> {
    if ![theta, m, v].iter().all(|t| is_cpu_f32_contiguous(t)) {
        return Ok(false);
    }
    let Some(done) = with_cpu_slice(g, |g| -> Result<()> {
        // next_m = (m * b1 + 0) + (g * (1 − b1) + 0)
        update_in_place(m, |m| {
            for (m, &g) in m.iter_mut().zip(g) {
                *m = (*m * c.b1 + 0.0) + (g * c.one_minus_b1 + 0.0);
            }
        })?;
        // next_v = (v * b2 + 0) + ((g * g) * (1 − b2) + 0)
        update_in_place(v, |v| {
            for (v, &g) in v.iter_mut().zip(g) {
                *v = (*v * c.b2 + 0.0) + ((g * g) * c.one_minus_b2 + 0.0);
            }
        })
    }) else {
        return Ok(false);
    };
    done?;
    // θ = θ − ((m̂ / (sqrt(v̂) * 1 + ε)) * lr + 0), m̂ = m * scale_m + 0, v̂ = v * scale_v + 0.
    let updated = with_cpu_slice(m, |m| {
        with_cpu_slice(v, |v| {
            update_in_place(theta, |theta| {
                for ((t, &m), &v) in theta.iter_mut().zip(m).zip(v) {
                    let m_hat = m * c.scale_m + 0.0;
                    let v_hat = v * c.scale_v + 0.0;
                    let update = m_hat / (v_hat.sqrt() * 1.0 + c.eps);
                    *t -= update * c.lr + 0.0;
                }
            })
        })
    });
    match updated {
        Some(Some(r)) => r.map(|()| true),
        _ => candle_core::bail!("fused Adam: moments changed device or layout mid-update"),
    }
}

/// Polyak averaging `target ← (online * τ + 0) + (target * (1 − τ) + 0)` in place. Returns
/// `Ok(false)` without touching anything if a tensor does not qualify.
pub fn polyak_step(online: &Tensor, target: &Tensor, tau: f64) -> Result<bool> {
    if !is_cpu_f32_contiguous(target) {
        return Ok(false);
    }
    let (a, b) = (tau as f32, (1.0 - tau) as f32);
    match with_cpu_slice(online, |o| {
        update_in_place(target, |t| {
            for (t, &o) in t.iter_mut().zip(o) {
                *t = (o * a + 0.0) + (*t * b + 0.0);
            }
        })
    }) {
        Some(r) => r.map(|()| true),
        None => Ok(false),
    }
}

/// `x + b` for `x: (B, N)` and a bias `b: (N,)`, with a backward pass that sums the output
/// gradient over the batch in one vectorised row-by-row loop. The forward values are those of
/// `x.broadcast_add(b)`; the gradients are those candle's autograd gives it (the bias sum
/// runs over rows in order from +0, as candle's `sum_keepdim(0)` does, only without the
/// per-element index arithmetic of a non-last-dim reduction).
pub fn bias_add(x: &Tensor, b: &Tensor) -> Result<Tensor> {
    x.apply_op2(b, BiasAdd)
}

struct BiasAdd;

impl candle_core::CustomOp2 for BiasAdd {
    fn name(&self) -> &'static str {
        "reg-bias-add"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, candle_core::Shape)> {
        let (CpuStorage::F32(x), CpuStorage::F32(b)) = (s1, s2) else {
            candle_core::bail!("bias_add: expected f32 tensors");
        };
        let (rows, cols) = l1.shape().dims2()?;
        if l2.shape().dims1()? != cols {
            candle_core::bail!(
                "bias_add: bias of shape {:?} for input {:?}",
                l2.shape(),
                l1.shape()
            );
        }
        let (Some((x0, x1)), Some((b0, b1))) = (l1.contiguous_offsets(), l2.contiguous_offsets())
        else {
            candle_core::bail!("bias_add: expected contiguous tensors");
        };
        let (x, b) = (&x[x0..x1], &b[b0..b1]);
        let mut out = Vec::with_capacity(rows * cols);
        for row in x.chunks_exact(cols.max(1)) {
            out.extend(row.iter().zip(b).map(|(&x, &b)| x + b));
        }
        Ok((CpuStorage::F32(out), l1.shape().clone()))
    }

    fn bwd(
        &self,
        _x: &Tensor,
        _b: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>)> {
        let grad = grad.contiguous()?;
        let grad_b = grad.apply_op1_no_bwd(&ColumnSum)?;
        Ok((Some(grad), Some(grad_b)))
    }
}

/// Column sums of a `(B, N)` tensor: `(N,)`, each summed over rows in order from +0.
struct ColumnSum;

impl candle_core::CustomOp1 for ColumnSum {
    fn name(&self) -> &'static str {
        "reg-column-sum"
    }

    fn cpu_fwd(
        &self,
        storage: &CpuStorage,
        layout: &Layout,
    ) -> Result<(CpuStorage, candle_core::Shape)> {
        let CpuStorage::F32(g) = storage else {
            candle_core::bail!("column sum: expected an f32 tensor");
        };
        let (_, cols) = layout.shape().dims2()?;
        let Some((g0, g1)) = layout.contiguous_offsets() else {
            candle_core::bail!("column sum: expected a contiguous tensor");
        };
        let mut sum = vec![0f32; cols];
        for row in g[g0..g1].chunks_exact(cols.max(1)) {
            for (s, &v) in sum.iter_mut().zip(row) {
                *s += v;
            }
        }
        Ok((CpuStorage::F32(sum), candle_core::Shape::from(cols)))
    }
}

/// `max(x, 0)` with a one-pass backward `grad · 1(x ≥ 0)`: the values and gradients of
/// candle's `relu` (whose backward builds a zero tensor, compares against it element by
/// element through the generic binary path, converts the mask to f32 and multiplies).
pub fn relu(x: &Tensor) -> Result<Tensor> {
    x.apply_op1(Relu)
}

/// The contiguous f32 values of a CPU storage, or an error naming `op`.
fn contiguous_f32<'a>(storage: &'a CpuStorage, layout: &Layout, op: &str) -> Result<&'a [f32]> {
    let CpuStorage::F32(data) = storage else {
        candle_core::bail!("{op}: expected an f32 tensor");
    };
    let Some((start, end)) = layout.contiguous_offsets() else {
        candle_core::bail!("{op}: expected a contiguous tensor");
    };
    Ok(&data[start..end])
}

struct Relu;

impl candle_core::CustomOp1 for Relu {
    fn name(&self) -> &'static str {
        "reg-relu"
    }

    fn cpu_fwd(
        &self,
        storage: &CpuStorage,
        layout: &Layout,
    ) -> Result<(CpuStorage, candle_core::Shape)> {
        let x = contiguous_f32(storage, layout, "relu")?;
        let out = x.iter().map(|v| v.max(0f32)).collect();
        Ok((CpuStorage::F32(out), layout.shape().clone()))
    }

    fn bwd(&self, arg: &Tensor, _res: &Tensor, grad: &Tensor) -> Result<Option<Tensor>> {
        let grad = grad.contiguous()?;
        let arg = arg.contiguous()?;
        Ok(Some(grad.apply_op2_no_bwd(&arg, &ReluGrad)?))
    }
}

/// `grad · (1 if x ≥ 0 else 0)`, element by element (`grad` first, `x` second).
struct ReluGrad;

impl candle_core::CustomOp2 for ReluGrad {
    fn name(&self) -> &'static str {
        "reg-relu-grad"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, candle_core::Shape)> {
        let grad = contiguous_f32(s1, l1, "relu backward")?;
        let x = contiguous_f32(s2, l2, "relu backward")?;
        if grad.len() != x.len() {
            candle_core::bail!("relu backward: {:?} vs {:?}", l1.shape(), l2.shape());
        }
        let out = grad
            .iter()
            .zip(x)
            .map(|(&g, &x)| g * if x >= 0.0 { 1.0 } else { 0.0 })
            .collect();
        Ok((CpuStorage::F32(out), l1.shape().clone()))
    }
}

/// One MLP layer `x Wᵀ + b` (`x: (B, in)`, `W: (out, in)`, `b: (out,)`), followed by
/// `activation` (none for an output layer), as one graph node instead of four or more
/// (transpose, matmul, bias add, the activation).
///
/// The forward pass makes the very gemm call of `x.matmul(&w.t())`, then adds the bias and
/// applies the activation in place on its output, recording its derivative at each element:
/// ReLU's `1(pre ≥ 0)`, or swish's `σ(pre) (1 − y) + y` with `σ(pre) = 1 / (exp(−pre) + 1)`
/// and `y = pre / (1 + exp(−pre))`, the f32 operations of candle's `silu` and of its
/// backward pass, from one `exp` instead of two. The backward pass computes
/// `δ = grad · derivative` and then the gradients with the same gemm calls candle's autograd
/// makes for the unfused layer: `dx = δ W` (skipped when `x` needs no gradient),
/// `dW = (xᵀ δ)ᵀ`, `db` the column sum of δ. Candle's autograd adds each node's gradient to a
/// zero tensor, which turns `-0.0` entries into `+0.0`; δ keeps them, and they give the same
/// sums (every sum here starts from `+0.0`). So values and gradients are bit-identical to the
/// unfused layer (`tests/integration/algo_fused.rs`).
pub fn linear(
    x: &Tensor,
    weight: &Tensor,
    bias: &Tensor,
    activation: Option<Activation>,
) -> Result<Tensor> {
    x.apply_op3(
        weight,
        bias,
        Linear {
            activation,
            derivative: OnceLock::new(),
        },
    )
}

/// True if the fused [`linear`] applies: a 2-D input and the layer's tensors all contiguous
/// f32 CPU tensors.
pub fn linear_applies(x: &Tensor, weight: &Tensor, bias: &Tensor) -> bool {
    x.rank() == 2 && [x, weight, bias].iter().all(|t| is_cpu_f32_contiguous(t))
}

struct Linear {
    activation: Option<Activation>,
    /// The activation's derivative per output element, recorded by the forward pass for the
    /// backward pass.
    derivative: OnceLock<Derivative>,
}

/// An activation's derivative at each element of a layer's output.
enum Derivative {
    /// ReLU: `1(pre ≥ 0)`.
    Relu(Vec<bool>),
    /// Swish: `σ(pre) (1 − y) + y`.
    Swish(Vec<f32>),
}

impl candle_core::CustomOp3 for Linear {
    fn name(&self) -> &'static str {
        "reg-linear"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let (rows, inp) = l1.shape().dims2()?;
        let (out, w_inp) = l2.shape().dims2()?;
        if w_inp != inp || l3.shape().dims1()? != out {
            candle_core::bail!(
                "linear: input {:?}, weight {:?}, bias {:?}",
                l1.shape(),
                l2.shape(),
                l3.shape()
            );
        }
        // `x.matmul(&w.t())`: the same storage call with the same layouts.
        let xw = s1.matmul(s2, (1, rows, out, inp), l1, &l2.transpose(0, 1)?)?;
        let CpuStorage::F32(mut y) = xw else {
            candle_core::bail!("linear: expected f32 tensors");
        };
        let b = contiguous_f32(s3, l3, "linear")?;
        let n = y.len();
        let chunks = y.chunks_exact_mut(out.max(1));
        // The bias, then the activation and its derivative. A node runs its
        // forward pass once; a second call would find the same values.
        match self.activation {
            None => {
                for row in chunks {
                    for (v, &b) in row.iter_mut().zip(b) {
                        *v += b;
                    }
                }
            }
            Some(Activation::Relu) => {
                let mut active = Vec::with_capacity(n);
                for row in chunks {
                    active.extend(row.iter_mut().zip(b).map(|(v, &b)| {
                        let pre = *v + b;
                        *v = pre.max(0f32);
                        pre >= 0.0
                    }));
                }
                let _ = self.derivative.set(Derivative::Relu(active));
            }
            Some(Activation::Swish) => {
                let mut slope = Vec::with_capacity(n);
                for row in chunks {
                    slope.extend(row.iter_mut().zip(b).map(|(v, &b)| {
                        let pre = *v + b;
                        let e = (-pre).exp();
                        // candle: silu `v / (1 + exp(-v))`; its backward's sigmoid
                        // `recip(exp(-v) * 1 + 1)` and `sigmoid * (node * -1 + 1) + node`
                        // (`x * 1` is `x`, and `x * -1 + 1` is `1 - x`, exactly).
                        let silu = pre / (1.0 + e);
                        let sigmoid = (e + 1.0).recip();
                        *v = silu;
                        sigmoid * (1.0 - silu) + silu
                    }));
                }
                let _ = self.derivative.set(Derivative::Swish(slope));
            }
        }
        Ok((CpuStorage::F32(y), Shape::from((rows, out))))
    }

    fn bwd(
        &self,
        x: &Tensor,
        weight: &Tensor,
        bias: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let grad = grad.contiguous()?;
        let delta = match (self.activation, self.derivative.get()) {
            (None, _) => grad,
            (Some(_), Some(derivative)) => grad.apply_op1_no_bwd(&DerivativeGrad(derivative))?,
            (Some(_), None) => {
                candle_core::bail!("linear backward: the forward pass did not run on the CPU")
            }
        };
        let grad_x = if x.track_op() {
            Some(delta.matmul(weight)?)
        } else {
            None
        };
        // A layer held constant (weights passed detached, as SAC's actor step passes its
        // critics) needs no weight gradients: only the input's.
        if !weight.track_op() && !bias.track_op() {
            return Ok((grad_x, None, None));
        }
        let grad_w = x.t()?.matmul(&delta)?.apply_op1_no_bwd(&Transpose)?;
        let grad_b = delta.apply_op1_no_bwd(&ColumnSum)?;
        Ok((grad_x, Some(grad_w), Some(grad_b)))
    }
}

/// The transpose of a contiguous `(R, C)` tensor as a contiguous `(C, R)` one, the values of
/// `t().contiguous()`: gathered one output row at a time (the source rows a gather touches
/// stay in cache for the next output rows) instead of through candle's per-element strided
/// index, which took 4 % of an IQL step (docs/BENCHMARKS.md).
struct Transpose;

impl candle_core::CustomOp1 for Transpose {
    fn name(&self) -> &'static str {
        "reg-transpose"
    }

    fn cpu_fwd(&self, storage: &CpuStorage, layout: &Layout) -> Result<(CpuStorage, Shape)> {
        let x = contiguous_f32(storage, layout, "transpose")?;
        let (rows, cols) = layout.shape().dims2()?;
        let mut out = Vec::with_capacity(x.len());
        for c in 0..cols {
            out.extend(x[c..].iter().step_by(cols).copied());
        }
        Ok((CpuStorage::F32(out), Shape::from((cols, rows))))
    }
}

/// `grad · derivative` element by element, the activation's backward pass in [`Linear`].
struct DerivativeGrad<'a>(&'a Derivative);

impl candle_core::CustomOp1 for DerivativeGrad<'_> {
    fn name(&self) -> &'static str {
        "reg-activation-grad"
    }

    fn cpu_fwd(&self, storage: &CpuStorage, layout: &Layout) -> Result<(CpuStorage, Shape)> {
        let grad = contiguous_f32(storage, layout, "linear backward")?;
        let outputs = match self.0 {
            Derivative::Relu(active) => active.len(),
            Derivative::Swish(slope) => slope.len(),
        };
        if grad.len() != outputs {
            candle_core::bail!(
                "linear backward: gradient {:?} for {outputs} outputs",
                layout.shape()
            );
        }
        let out = match self.0 {
            Derivative::Relu(active) => grad
                .iter()
                .zip(active)
                .map(|(&g, &a)| g * if a { 1.0 } else { 0.0 })
                .collect(),
            Derivative::Swish(slope) => grad.iter().zip(slope).map(|(&g, &s)| g * s).collect(),
        };
        Ok((CpuStorage::F32(out), layout.shape().clone()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{Device, Var};

    fn bits(t: &Tensor) -> Vec<u32> {
        let v: Vec<f32> = t.flatten_all().unwrap().to_vec1().unwrap();
        v.iter().map(|x| x.to_bits()).collect()
    }

    /// The fused layer against candle's `matmul`, `broadcast_add` and `relu`/`silu`: outputs
    /// and every gradient bit for bit, with pre-activations far into both tails (where
    /// `exp(−pre)` overflows or vanishes).
    #[test]
    fn fused_layer_matches_candle_ops_bit_for_bit() {
        let dev = Device::Cpu;
        let x = Var::from_tensor(&(Tensor::randn(0f32, 4.0, (37, 19), &dev).unwrap())).unwrap();
        let w = Var::from_tensor(&Tensor::randn(0f32, 3.0, (23, 19), &dev).unwrap()).unwrap();
        let b = Var::from_tensor(&Tensor::randn(0f32, 1.0, 23, &dev).unwrap()).unwrap();
        let upstream = Tensor::randn(0f32, 1.0, (37, 23), &dev).unwrap();
        for activation in [None, Some(Activation::Relu), Some(Activation::Swish)] {
            let fused = linear(&x, &w, &b, activation).unwrap();
            let pre = x
                .matmul(&w.t().unwrap())
                .unwrap()
                .broadcast_add(&b)
                .unwrap();
            let plain = match activation {
                None => pre,
                Some(Activation::Relu) => pre.relu().unwrap(),
                Some(Activation::Swish) => pre.silu().unwrap(),
            };
            assert!(
                bits(&fused) == bits(&plain),
                "{activation:?}: values differ"
            );
            let g_fused = (&fused * &upstream)
                .unwrap()
                .sum_all()
                .unwrap()
                .backward()
                .unwrap();
            let g_plain = (&plain * &upstream)
                .unwrap()
                .sum_all()
                .unwrap()
                .backward()
                .unwrap();
            for (name, v) in [("x", &x), ("w", &w), ("b", &b)] {
                assert!(
                    bits(g_fused.get(v).unwrap()) == bits(g_plain.get(v).unwrap()),
                    "{activation:?}: the gradients of {name} differ"
                );
            }
        }
    }
}
