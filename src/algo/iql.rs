//! IQL (Kostrikov et al. 2021) in the same trainer, in the order of the official
//! implementation: expectile value regression, AWR policy extraction, then the critic step
//! and Polyak averaging it shares with REG ([`super::common`]).
//!
//! [`update_plain`] is the step top to bottom; [`update`], which training runs, is the same
//! computation with independent work in parallel (`tests/integration/algo_parallel.rs`: same bits).

use super::batch::Batch;
use super::common::{critic_step, critic_step_plain, grad_norm, scalar};
use super::config::TrainConfig;
use super::networks::gaussian_log_prob;
use super::networks::{join, Networks};
use super::{Optimizers, StepStats};
use candle_core::{DType, Result, Tensor};

/// One IQL step on `batch`, plainly in order (`step`: 0-based update index, for the cosine
/// learning rate).
pub fn update_plain(
    nets: &Networks,
    opt: &mut Optimizers,
    config: &TrainConfig,
    batch: &Batch,
    step: usize,
) -> Result<StepStats> {
    // Value: expectile regression toward q = min(Q1', Q2')(s, a).
    let q = nets.q_target_min_plain(&batch.obs, &batch.act)?;
    let l_v = expectile_loss(&q, &nets.v(&batch.obs)?, config.expectile)?;
    opt.value.step(&l_v.backward()?)?;

    // Policy: advantage-weighted regression with the updated V.
    let v_new = nets.v(&batch.obs)?.detach();
    let w = awr_weights(&q, &v_new, config.beta, config.max_weight)?;
    let (mean, log_std) = nets.actor.forward(&batch.obs)?;
    let l_pi = w
        .mul(&gaussian_log_prob(&mean, &log_std, &batch.act)?)?
        .mean_all()?
        .neg()?;
    let grads = l_pi.backward()?;
    let g_norm = grad_norm(&grads, &nets.actor.named_vars())?;
    opt.actor.lr = config.policy_lr_at(step);
    opt.actor.step(&grads)?;

    // Critics toward r + γ (1 − done) V(s'), then Polyak averaging.
    let v_next = nets.v(&batch.next_obs)?.detach();
    let critic_loss = critic_step_plain(nets, &mut opt.critic, opt.fused, config, batch, &v_next)?;

    Ok(StepStats {
        value_loss: Some(scalar(&l_v)?),
        policy_loss: scalar(&l_pi)?,
        critic_loss: Some(critic_loss),
        pg_loss: None,
        g_wbc_norm: Some(g_norm),
        g_pg_norm: None,
        cos_wbc_pg: None,
        pos_weight_frac: None,
        lr_policy: opt.actor.lr,
        lr_value: opt.value.lr,
        lr_critic: opt.critic.lr,
    })
}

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

/// [`update_plain`] rearranged for speed, the step training runs (same bits).
///
/// Independent work runs in parallel on the rayon pool ([`join`], the same results with any
/// number of threads): the value step alongside the policy's and the online critics' forward
/// passes, V(s) alongside V(s') (the bits of one pass over both, as in [`super::reg::update`]),
/// then the policy step alongside the critic step.
pub fn update(
    nets: &Networks,
    opt: &mut Optimizers,
    config: &TrainConfig,
    batch: &Batch,
    step: usize,
) -> Result<StepStats> {
    let Optimizers {
        actor: actor_opt,
        value: value_opt,
        critic: critic_opt,
        fused,
    } = opt;
    let q = nets.q_target_min(&batch.obs, &batch.act)?;
    // Neither the policy nor the online critics change before their own steps.
    let (l_v, ((mean, log_std), q_online)) = join(
        || {
            let v = nets.v(&batch.obs)?;
            let l_v = expectile_loss(&q, &v, config.expectile)?;
            value_opt.step(&l_v.backward()?)?;
            Ok(l_v)
        },
        || {
            join(
                || nets.actor.forward(&batch.obs),
                || nets.q(&batch.obs, &batch.act),
            )
        },
    )?;

    let (v_new, v_next) = join(
        || Ok(nets.v(&batch.obs)?.detach()),
        || Ok(nets.v(&batch.next_obs)?.detach()),
    )?;

    let policy_step = || -> Result<_> {
        let w = awr_weights(&q, &v_new, config.beta, config.max_weight)?;
        let logp = gaussian_log_prob(&mean, &log_std, &batch.act)?;
        let l_pi = w.mul(&logp)?.mean_all()?.neg()?;
        let grads = l_pi.backward()?;
        let g_norm = grad_norm(&grads, &nets.actor.named_vars())?;
        let lr_policy = config.policy_lr_at(step);
        actor_opt.lr = lr_policy;
        actor_opt.step(&grads)?;
        Ok((scalar(&l_pi)?, g_norm, lr_policy))
    };
    let critic = || {
        critic_step(
            nets,
            critic_opt,
            *fused,
            config,
            batch,
            (&q_online.0, &q_online.1),
            &v_next,
        )
    };
    let ((policy_loss, g_norm, lr_policy), critic_loss) = join(policy_step, critic)?;
    Ok(StepStats {
        value_loss: Some(scalar(&l_v)?),
        policy_loss,
        critic_loss: Some(critic_loss),
        pg_loss: None,
        g_wbc_norm: Some(g_norm),
        g_pg_norm: None,
        cos_wbc_pg: None,
        pos_weight_frac: None,
        lr_policy,
        lr_value: value_opt.lr,
        lr_critic: critic_opt.lr,
    })
}
