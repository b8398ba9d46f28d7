//! Adam with its state in the open, so checkpoints can store and restore it.
//!
//! The update is exactly candle-nn's `AdamW` with `weight_decay = 0` (same formula, same
//! operation order); candle's `AdamW` keeps its moments private, which would make an exact
//! `--resume` impossible.

use super::fused;
use candle_core::{backprop::GradStore, Result, Tensor, Var};

/// One parameter with its first and second moments.
#[derive(Debug)]
pub struct AdamParam {
    /// Checkpoint name of the parameter (`actor.l0.weight`).
    pub name: String,
    /// The parameter.
    pub var: Var,
    /// First moment estimate.
    pub m: Var,
    /// Second moment estimate.
    pub v: Var,
}

/// Adam (Kingma & Ba) over a fixed list of named parameters.
#[derive(Debug)]
pub struct Adam {
    /// Parameters and moments, in a fixed order.
    pub params: Vec<AdamParam>,
    /// Updates made so far (bias correction uses `step` after incrementing).
    pub step: usize,
    /// Learning rate of the next update.
    pub lr: f64,
    /// β1.
    pub beta1: f64,
    /// β2.
    pub beta2: f64,
    /// ε.
    pub eps: f64,
    /// Use the fused CPU kernel (default); `false` runs [`Adam::step_reference`]'s candle
    /// formulation (for comparing the two).
    pub fused: bool,
}

impl Adam {
    /// Zero moments for every parameter.
    pub fn new(
        vars: Vec<(String, Var)>,
        lr: f64,
        beta1: f64,
        beta2: f64,
        eps: f64,
    ) -> Result<Adam> {
        let params = vars
            .into_iter()
            .map(|(name, var)| {
                Ok(AdamParam {
                    m: Var::zeros(var.shape(), var.dtype(), var.device())?,
                    v: Var::zeros(var.shape(), var.dtype(), var.device())?,
                    name,
                    var,
                })
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(Adam {
            params,
            step: 0,
            lr,
            beta1,
            beta2,
            eps,
            fused: true,
        })
    }

    /// One update from `grads`; parameters without a gradient are left alone (their
    /// moments too), as in candle's optimizers. On the CPU each parameter is updated by one
    /// fused in-place loop ([`super::fused::adam_step`], bit-identical to
    /// [`Adam::step_reference`]); elsewhere by the candle formulation.
    pub fn step(&mut self, grads: &GradStore) -> Result<()> {
        self.step += 1;
        let (b1, b2) = (self.beta1, self.beta2);
        let scale_m = 1.0 / (1.0 - b1.powi(self.step as i32));
        let scale_v = 1.0 / (1.0 - b2.powi(self.step as i32));
        // The f32 values candle's affine ops use for these scalars.
        let coefs = fused::AdamCoefs {
            b1: b1 as f32,
            one_minus_b1: (1.0 - b1) as f32,
            b2: b2 as f32,
            one_minus_b2: (1.0 - b2) as f32,
            scale_m: scale_m as f32,
            scale_v: scale_v as f32,
            eps: self.eps as f32,
            lr: self.lr as f32,
        };
        for p in &self.params {
            let Some(g) = grads.get(p.var.as_tensor()) else {
                continue;
            };
            let g = g.contiguous()?;
            if !self.fused
                || !fused::adam_step(
                    p.var.as_tensor(),
                    p.m.as_tensor(),
                    p.v.as_tensor(),
                    &g,
                    coefs,
                )?
            {
                self.update_param_reference(p, &g, scale_m, scale_v)?;
            }
        }
        Ok(())
    }

    /// [`Adam::step`] written with candle tensor ops (the readable formulation; the fused
    /// kernel must match it bit for bit).
    pub fn step_reference(&mut self, grads: &GradStore) -> Result<()> {
        self.step += 1;
        let (b1, b2) = (self.beta1, self.beta2);
        let scale_m = 1.0 / (1.0 - b1.powi(self.step as i32));
        let scale_v = 1.0 / (1.0 - b2.powi(self.step as i32));
        for p in &self.params {
            let Some(g) = grads.get(p.var.as_tensor()) else {
                continue;
            };
            self.update_param_reference(p, g, scale_m, scale_v)?;
        }
        Ok(())
    }

    fn update_param_reference(
        &self,
        p: &AdamParam,
        g: &Tensor,
        scale_m: f64,
        scale_v: f64,
    ) -> Result<()> {
        let (b1, b2) = (self.beta1, self.beta2);
        let next_m = ((p.m.as_tensor() * b1)? + (g * (1.0 - b1))?)?;
        let next_v = ((p.v.as_tensor() * b2)? + (g.sqr()? * (1.0 - b2))?)?;
        let m_hat = (&next_m * scale_m)?;
        let v_hat = (&next_v * scale_v)?;
        let update = (m_hat / (v_hat.sqrt()? + self.eps)?)?;
        let next_theta = (p.var.as_tensor() - (update * self.lr)?)?;
        p.m.set(&next_m)?;
        p.v.set(&next_v)?;
        p.var.set(&next_theta)
    }

    /// `(name, tensor)` of every moment, named `adam.<opt>.m.<param>` / `adam.<opt>.v.<param>`.
    pub fn state_tensors(&self, opt: &str) -> Vec<(String, Tensor)> {
        let mut out = Vec::with_capacity(2 * self.params.len());
        for p in &self.params {
            out.push((format!("adam.{opt}.m.{}", p.name), p.m.as_tensor().clone()));
            out.push((format!("adam.{opt}.v.{}", p.name), p.v.as_tensor().clone()));
        }
        out
    }
}
