//! REG: one gradient step of Algorithm 1 (paper section 4.4; every open choice in
//! docs/ALGORITHM.md), in IQL's order:
//!
//! 1. value:  `L_V = mean(½ max(0, q − V(s))²) + α mean(V(s))`, `q = min(Q1', Q2')(s, a)`;
//! 2. policy: WBC gradient `g_wbc` of `−mean(w log π(a|s))`, `w = min(max(0, q − V(s)), 100)`
//!    with the updated V; PG gradient `g_pg` of `−mean((min(Q1',Q2')(s, ã) − b(s)) log π(ã|s))`,
//!    `ã ~ π(·|s)`; OPG `g = g_wbc + λ (g_pg − c g_wbc)`, `c = <g_pg,g_wbc>/max(|g_wbc|²,1e-10)`;
//! 3. critic: `L_Q = mean((Q1 − y)² + (Q2 − y)²)`, `y = r + γ (1 − done) V(s')`;
//! 4. Polyak: `Q' ← τ Q + (1 − τ) Q'`.
//!
//! [`update_plain`] is the step as written above, top to bottom. [`update`], which training
//! runs, is the same computation with independent work in parallel; `tests/integration/algo_parallel.rs`
//! requires the two to give the same bits. Steps 3-4 are shared with IQL
//! ([`super::common`]).

use super::batch::{standard_normal, Batch};
use super::common::{critic_step, critic_step_plain, grad_norm, scalar};
use super::config::{PgBaseline, TrainConfig};
use super::networks::{gaussian_log_prob, join, Networks};
use super::{Optimizers, StepStats};
use candle_core::{backprop::GradStore, DType, Result, Tensor, Var};
use rand_chacha::ChaCha8Rng;

/// One REG step on `batch`, plainly in the order of Algorithm 1 (`step`: the 0-based index
/// of this update, for the policy's cosine learning rate; `rng` draws the samples `ã`).
pub fn update_plain(
    nets: &Networks,
    opt: &mut Optimizers,
    config: &TrainConfig,
    batch: &Batch,
    rng: &mut ChaCha8Rng,
    step: usize,
) -> Result<StepStats> {
    // 1. Value step toward q = min(Q1', Q2')(s, a).
    let q = nets.q_target_min_plain(&batch.obs, &batch.act)?;
    let l_v = value_loss(&q, &nets.v(&batch.obs)?, config.alpha)?;
    opt.value.step(&l_v.backward()?)?;

    // 2. Policy step: WBC with the updated V, plus the orthogonal part of the policy
    // gradient on ã ~ N(mean, std) (clipped to [-1, 1] for the critics only) when λ > 0.
    let v_new = nets.v(&batch.obs)?.detach();
    let w = wbc_weights(&q, &v_new, config.max_weight)?;
    let (mean, log_std) = nets.actor.forward(&batch.obs)?;
    let l_wbc = w
        .mul(&gaussian_log_prob(&mean, &log_std, &batch.act)?)?
        .mean_all()?
        .neg()?;
    let mut grads = l_wbc.backward()?;
    let actor_vars = nets.actor.named_vars();
    let (mut opg, mut pg_loss) = (None, None);
    if config.lambda != 0.0 {
        let noise = standard_normal(batch.obs.dim(0)?, mean.dim(1)?, rng, mean.device())?;
        let a_pi = mean
            .detach()
            .add(&noise.broadcast_mul(&log_std.exp()?.detach())?)?;
        let q_pi = nets.q_target_min_plain(&batch.obs, &a_pi.clamp(-1.0, 1.0)?)?;
        let adv = match config.pg_baseline {
            PgBaseline::Value => q_pi.sub(&v_new)?,
            PgBaseline::None => q_pi,
        };
        let l_pg = adv
            .mul(&gaussian_log_prob(&mean, &log_std, &a_pi)?)?
            .mean_all()?
            .neg()?;
        let g_wbc = flatten_grads(&grads, &actor_vars)?;
        let g_pg = flatten_grads(&l_pg.backward()?, &actor_vars)?;
        let (g, stats) = opg_combine(&g_wbc, &g_pg, config.lambda);
        unflatten_grads(&g, &actor_vars, &mut grads)?;
        (opg, pg_loss) = (Some(stats), Some(scalar(&l_pg)?));
    }
    let g_wbc_norm = match opg {
        Some(s) => s.g_wbc_norm,
        None => grad_norm(&grads, &actor_vars)?,
    };
    opt.actor.lr = config.policy_lr_at(step);
    opt.actor.step(&grads)?;

    // 3-4. Critic step toward r + γ (1 − done) V(s'), then Polyak averaging.
    let v_next = nets.v(&batch.next_obs)?.detach();
    let critic_loss = critic_step_plain(nets, &mut opt.critic, opt.fused, config, batch, &v_next)?;

    Ok(StepStats {
        value_loss: Some(scalar(&l_v)?),
        policy_loss: scalar(&l_wbc)?,
        critic_loss: Some(critic_loss),
        pg_loss,
        g_wbc_norm: Some(g_wbc_norm),
        g_pg_norm: opg.map(|s| s.g_pg_norm),
        cos_wbc_pg: opg.map(|s| s.cos),
        pos_weight_frac: Some(positive_fraction(&w)?),
        lr_policy: opt.actor.lr,
        lr_value: opt.value.lr,
        lr_critic: opt.critic.lr,
    })
}

/// REG's value loss (eq. 10): `mean(½ max(0, q − v)²) + α mean(v)`; `q` is a constant.
pub fn value_loss(q: &Tensor, v: &Tensor, alpha: f64) -> Result<Tensor> {
    let gap = q.sub(v)?.relu()?;
    (gap.sqr()? * 0.5)?.mean_all()? + (v.mean_all()? * alpha)?
}

/// WBC weights `min(max(0, q − v), max_weight)` (eq. 9, clipped), no gradient.
pub fn wbc_weights(q: &Tensor, v: &Tensor, max_weight: f64) -> Result<Tensor> {
    q.sub(v)?.relu()?.minimum(max_weight)?.detach().contiguous()
}

/// The fraction of positive weights in `w`.
fn positive_fraction(w: &Tensor) -> Result<f64> {
    scalar(&w.gt(0.0)?.to_dtype(DType::F32)?.mean_all()?)
}

/// What OPG measured about the two gradients.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OpgStats {
    /// `||g_wbc||`.
    pub g_wbc_norm: f64,
    /// `||g_pg||`.
    pub g_pg_norm: f64,
    /// `cos(g_wbc, g_pg)` (0 when either is zero).
    pub cos: f64,
}

/// OPG (eq. 12) on flattened gradients: `g_wbc + λ (g_pg − c g_wbc)` with
/// `c = <g_pg, g_wbc> / max(<g_wbc, g_wbc>, 1e-10)`. Dot products in f64.
pub fn opg_combine(g_wbc: &[f32], g_pg: &[f32], lambda: f64) -> (Vec<f32>, OpgStats) {
    // The three dot products in one pass over both gradients, each summed in order from -0.0
    // (where `Iterator::sum` starts).
    let (mut ww, mut pp, mut pw) = (-0f64, -0f64, -0f64);
    for (&w, &p) in g_wbc.iter().zip(g_pg) {
        let (w, p) = (w as f64, p as f64);
        ww += w * w;
        pp += p * p;
        pw += p * w;
    }
    let c = pw / ww.max(1e-10);
    let g = g_wbc
        .iter()
        .zip(g_pg)
        .map(|(&w, &p)| (w as f64 + lambda * (p as f64 - c * w as f64)) as f32)
        .collect();
    let norms = ww.sqrt() * pp.sqrt();
    let stats = OpgStats {
        g_wbc_norm: ww.sqrt(),
        g_pg_norm: pp.sqrt(),
        cos: if norms > 0.0 { pw / norms } else { 0.0 },
    };
    (g, stats)
}

/// The gradients of `vars` concatenated in order into one vector (zeros for a parameter
/// the loss does not reach).
pub fn flatten_grads(grads: &GradStore, vars: &[(String, Var)]) -> Result<Vec<f32>> {
    let mut flat = Vec::new();
    for (_, var) in vars {
        match grads.get(var.as_tensor()) {
            Some(g) => flat.extend(g.flatten_all()?.to_vec1::<f32>()?),
            None => flat.extend(std::iter::repeat_n(0f32, var.elem_count())),
        }
    }
    Ok(flat)
}

/// Writes the flat gradient `flat` back into `grads`, parameter by parameter.
pub fn unflatten_grads(flat: &[f32], vars: &[(String, Var)], grads: &mut GradStore) -> Result<()> {
    let mut offset = 0;
    for (_, var) in vars {
        let n = var.elem_count();
        let g = Tensor::from_slice(&flat[offset..offset + n], var.shape(), var.device())?;
        grads.insert(var.as_tensor(), g);
        offset += n;
    }
    Ok(())
}

/// [`update_plain`] rearranged for speed, the step training runs (same arguments, same bits).
///
/// Independent work runs in parallel on the rayon pool ([`join`]): Q1 and Q2 (online and
/// target), the policy's forward pass and the target query on the data, the value step and
/// the critics' other forward passes, V(s) and V(s'), and finally the policy step and the
/// critic step. Every quantity is computed by the same ops as in the sequential order of
/// Algorithm 1, so the results are the same with any number of threads. A network's output
/// row depends on its input row alone (gemm blocks each sum by its length only), so the
/// separate passes over s and s', or a and ã, give the bits of one pass over both
/// (and so as the plain step's single passes).
pub fn update(
    nets: &Networks,
    opt: &mut Optimizers,
    config: &TrainConfig,
    batch: &Batch,
    rng: &mut ChaCha8Rng,
    step: usize,
) -> Result<StepStats> {
    let b = batch.obs.dim(0)?;
    // The policy's forward pass alongside the target critics on the data, q = min(Q1', Q2')(s, a)
    // (neither network changes before step 2, resp. 4); then, when λ > 0, the policy's sample
    // ã ~ N(mean, std) (drawn without gradient; clipped to [-1, 1] for the critic only).
    let ((mean, log_std), q) = join(
        || nets.actor.forward(&batch.obs),
        || nets.q_target_min(&batch.obs, &batch.act),
    )?;
    let sample = if config.lambda == 0.0 {
        None
    } else {
        let noise = standard_normal(b, mean.dim(1)?, rng, mean.device())?;
        Some(
            mean.detach()
                .add(&noise.broadcast_mul(&log_std.exp()?.detach())?)?,
        )
    };

    let Optimizers {
        actor: actor_opt,
        value: value_opt,
        critic: critic_opt,
        fused,
    } = opt;

    // 1. Value step on q; alongside, the online critics' forward pass for step 3 (their
    // parameters change only there) and the target critics on the sample for step 2.
    let (l_v, (q_online, q_pi)) = join(
        || {
            let v = nets.v(&batch.obs)?;
            let l_v = value_loss(&q, &v, config.alpha)?;
            value_opt.step(&l_v.backward()?)?;
            Ok(l_v)
        },
        || {
            join(
                || nets.q(&batch.obs, &batch.act),
                || match &sample {
                    None => Ok(None),
                    Some(a) => Ok(Some(nets.q_target_min(&batch.obs, &a.clamp(-1.0, 1.0)?)?)),
                },
            )
        },
    )?;

    // V(s) for the weights and V(s') for the critic target, with the updated V.
    let (v_new, v_next) = join(
        || Ok(nets.v(&batch.obs)?.detach()),
        || Ok(nets.v(&batch.next_obs)?.detach()),
    )?;

    // 2. Policy: WBC, plus the orthogonal part of the policy gradient when λ > 0; in
    // parallel with 3-4, the critic step toward r + γ(1 − done)V(s') and Polyak (the two
    // touch disjoint parameters).
    let policy_step = || -> Result<_> {
        let w = wbc_weights(&q, &v_new, config.max_weight)?;
        let pos_weight_frac = positive_fraction(&w)?;
        let logp = gaussian_log_prob(&mean, &log_std, &batch.act)?;
        let l_wbc = w.mul(&logp)?.mean_all()?.neg()?;
        let actor_vars = nets.actor.named_vars();
        let (grads, g_wbc_norm, g_pg_norm, cos, pg_loss) = match (&sample, &q_pi) {
            // λ = 0: plain WBC, no policy-gradient work at all.
            (None, _) | (_, None) => {
                let grads = l_wbc.backward()?;
                let norm = grad_norm(&grads, &actor_vars)?;
                (grads, norm, None, None, None)
            }
            (Some(sample), Some(q_pi)) => {
                let adv = match config.pg_baseline {
                    PgBaseline::Value => q_pi.sub(&v_new)?,
                    PgBaseline::None => q_pi.clone(),
                };
                let logp_pi = gaussian_log_prob(&mean, &log_std, sample)?;
                let l_pg = adv.mul(&logp_pi)?.mean_all()?.neg()?;
                // Two backward passes over the same (read-only) forward graph.
                let (mut grads, grads_pg) = join(|| l_wbc.backward(), || l_pg.backward())?;
                let g_wbc = flatten_grads(&grads, &actor_vars)?;
                let g_pg = flatten_grads(&grads_pg, &actor_vars)?;
                let (g, stats) = opg_combine(&g_wbc, &g_pg, config.lambda);
                unflatten_grads(&g, &actor_vars, &mut grads)?;
                (
                    grads,
                    stats.g_wbc_norm,
                    Some(stats.g_pg_norm),
                    Some(stats.cos),
                    Some(scalar(&l_pg)?),
                )
            }
        };
        let lr_policy = config.policy_lr_at(step);
        actor_opt.lr = lr_policy;
        actor_opt.step(&grads)?;
        Ok((
            scalar(&l_wbc)?,
            g_wbc_norm,
            g_pg_norm,
            cos,
            pg_loss,
            pos_weight_frac,
            lr_policy,
        ))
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
    let (policy, critic_loss) = join(policy_step, critic)?;
    let (policy_loss, g_wbc_norm, g_pg_norm, cos, pg_loss, pos_weight_frac, lr_policy) = policy;

    Ok(StepStats {
        value_loss: Some(scalar(&l_v)?),
        policy_loss,
        critic_loss: Some(critic_loss),
        pg_loss,
        g_wbc_norm: Some(g_wbc_norm),
        g_pg_norm,
        cos_wbc_pg: cos,
        pos_weight_frac: Some(pos_weight_frac),
        lr_policy,
        lr_value: value_opt.lr,
        lr_critic: critic_opt.lr,
    })
}
