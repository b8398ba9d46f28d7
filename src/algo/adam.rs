//! Adam with its state in the open, so checkpoints can store and restore it.
//!
//! The update is exactly candle-nn's `AdamW` with `weight_decay = 0` (same formula, same
//! operation order); candle's `AdamW` keeps its moments private, which would make an exact
//! `--resume` impossible.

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
        })
    }

    /// One update from `grads`; parameters without a gradient are left alone (their
    /// moments too), as in candle's optimizers.
    pub fn step(&mut self, grads: &GradStore) -> Result<()> {
        self.step += 1;
        let (b1, b2) = (self.beta1, self.beta2);
        let scale_m = 1.0 / (1.0 - b1.powi(self.step as i32));
        let scale_v = 1.0 / (1.0 - b2.powi(self.step as i32));
        for p in &self.params {
            let Some(g) = grads.get(p.var.as_tensor()) else {
                continue;
            };
            let next_m = ((p.m.as_tensor() * b1)? + (g * (1.0 - b1))?)?;
            let next_v = ((p.v.as_tensor() * b2)? + (g.sqr()? * (1.0 - b2))?)?;
            let m_hat = (&next_m * scale_m)?;
            let v_hat = (&next_v * scale_v)?;
            let update = (m_hat / (v_hat.sqrt()? + self.eps)?)?;
            let next_theta = (p.var.as_tensor() - (update * self.lr)?)?;
            p.m.set(&next_m)?;
            p.v.set(&next_v)?;
            p.var.set(&next_theta)?;
        }
        Ok(())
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
