//! IQL (Kostrikov et al. 2021) in the same trainer: expectile value regression, AWR policy
//! extraction, and REG's critic step and Polyak averaging (same order as the reference).

use super::batch::Batch;
use super::config::TrainConfig;
use super::networks::gaussian_log_prob;
use super::networks::Networks;
use super::reg::{critic_and_polyak, grad_norm, scalar};
use super::{Optimizers, StepStats};
use candle_core::{DType, Result, Tensor};

/// Expectile loss `mean(|τ − 1(q − v < 0)| (q − v)²)`; `q` is a constant.
pub fn expectile_loss(q: &Tensor, v: &Tensor, expectile: f64) -> Result<Tensor> {
    let diff = q.sub(v)?;
    // |τ − 1(u < 0)| is τ where u ≥ 0 and 1 − τ where u < 0.
    let negative = diff.lt(0.0)?.to_dtype(DType::F32)?.detach();
    let weight = negative.affine(1.0 - 2.0 * expectile, expectile)?;
    weight.mul(&diff.sqr()?)?.mean_all()
}

/// AWR weights `min(exp(β (q − v)), max_weight)`, no gradient.
pub fn awr_weights(q: &Tensor, v: &Tensor, beta: f64, max_weight: f64) -> Result<Tensor> {
    (q.sub(v)? * beta)?
        .exp()?
        .minimum(max_weight)?
        .detach()
        .contiguous()
}

/// One IQL step on `batch` (`step`: 0-based update index, for the cosine learning rate).
pub fn update(
    nets: &Networks,
    opt: &mut Optimizers,
    config: &TrainConfig,
    batch: &Batch,
    step: usize,
) -> Result<StepStats> {
    let q = nets.q_target_min(&batch.obs, &batch.act)?;
    let v = nets.v(&batch.obs)?;
    let l_v = expectile_loss(&q, &v, config.expectile)?;
    opt.value.step(&l_v.backward()?)?;

    let b = batch.obs.dim(0)?;
    let v_both = nets
        .v(&Tensor::cat(&[&batch.obs, &batch.next_obs], 0)?)?
        .detach();
    let v_new = v_both.narrow(0, 0, b)?;
    let v_next = v_both.narrow(0, b, b)?;

    let w = awr_weights(&q, &v_new, config.beta, config.max_weight)?;
    let (mean, log_std) = nets.actor.forward(&batch.obs)?;
    let logp = gaussian_log_prob(&mean, &log_std, &batch.act)?;
    let l_pi = w.mul(&logp)?.mean_all()?.neg()?;
    let grads = l_pi.backward()?;
    let g_norm = grad_norm(&grads, &nets.actor.named_vars())?;
    let lr_policy = config.policy_lr_at(step);
    opt.actor.lr = lr_policy;
    opt.actor.step(&grads)?;

    let critic_loss = critic_and_polyak(nets, opt, config, batch, &v_next)?;
    Ok(StepStats {
        value_loss: Some(scalar(&l_v)?),
        policy_loss: scalar(&l_pi)?,
        critic_loss: Some(critic_loss),
        pg_loss: None,
        g_wbc_norm: Some(g_norm),
        g_pg_norm: None,
        cos_wbc_pg: None,
        pos_weight_frac: None,
        lr_policy,
        lr_value: opt.value.lr,
        lr_critic: opt.critic.lr,
    })
}
