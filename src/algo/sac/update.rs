//! Soft Actor-Critic (Haarnoja et al. 2018, "Soft Actor-Critic Algorithms and Applications":
//! the version with a learned temperature), the online learner behind `reg sac`.
//!
//! - Twin critics Q1, Q2 with Polyak-averaged targets; the target of both is
//!   `y = r + γ (1 − done) (min(Q1', Q2')(s', a') − α log π(a'|s'))`, `a' ~ π(·|s')`.
//!   `done` is 1 on true terminations only: time-limit truncations bootstrap.
//! - A tanh-squashed Gaussian actor: one MLP `s → (mean, raw_log_std)`, with
//!   `log_std = log_std_min + ½ (log_std_max − log_std_min)(tanh(raw) + 1)` (the tanh
//!   rescaling of CleanRL / SpinningUp-style SAC, range [-5, 2] by default), and actions
//!   `a = tanh(mean + std · ε)`.
//! - The temperature `α = exp(log_alpha)`, optimised toward the target entropy `−|A|`.
//!
//! [`update`] is the whole gradient step, top to bottom. The env loop, replay buffer and run
//! directory are in [`mod@super::run`].

use super::config::SacConfig;
use crate::algo::adam::Adam;
use crate::algo::batch::{standard_normal, Batch};
use crate::algo::config::Activation;
use crate::algo::fused;
use crate::algo::networks::{
    join, polyak, polyak_reference, twin, twin_min, twin_min_parallel, twin_parallel, Mlp,
};
use candle_core::{DType, Device, Result, Tensor, Var, D};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// `ln(2π) / 2`.
const HALF_LN_2PI: f64 = 0.918_938_533_204_672_7;

/// `log_std_min + ½ (log_std_max − log_std_min)(tanh(raw) + 1)`: the head's raw output
/// mapped smoothly into `[log_std_min, log_std_max]` (gradients never vanish at a clip).
pub fn rescale_log_std(raw: &Tensor, log_std_min: f64, log_std_max: f64) -> Result<Tensor> {
    let half_range = 0.5 * (log_std_max - log_std_min);
    raw.tanh()?.affine(half_range, log_std_min + half_range)
}

/// `log(1 − tanh(u)²)` elementwise, as `2 (ln 2 − u − softplus(−2u))`: exact, and finite
/// where `tanh(u)` rounds to ±1.
pub fn log_one_minus_tanh_sq(u: &Tensor) -> Result<Tensor> {
    let x = u.affine(-2.0, 0.0)?;
    // softplus(x) = max(x, 0) + ln(1 + exp(−|x|)).
    let softplus = (x.relu()? + x.abs()?.neg()?.exp()?.affine(1.0, 1.0)?.log()?)?;
    u.add(&softplus)?.affine(-2.0, 2.0 * std::f64::consts::LN_2)
}

/// The log-density of `a = tanh(u)`, `u = mean + exp(log_std) · eps`, summed over action
/// dims: `Σ [−½ eps² − log_std − ½ ln 2π − log(1 − tanh(u)²)]`, shape `(B,)`.
pub fn squashed_log_prob(eps: &Tensor, log_std: &Tensor, u: &Tensor) -> Result<Tensor> {
    let gaussian = (eps.sqr()? * -0.5)?.sub(log_std)?;
    let per_dim = gaussian.sub(&log_one_minus_tanh_sq(u)?)?;
    let act_dim = u.dim(D::Minus1)? as f64;
    per_dim.sum(D::Minus1)? - act_dim * HALF_LN_2PI
}

/// The soft Bellman target `r + γ (1 − done)(q_next − α logp_next)`, no gradient. `done` is
/// 1 on true terminations only, so a time-limit truncation still bootstraps.
pub fn soft_target(
    rew: &Tensor,
    done: &Tensor,
    q_next: &Tensor,
    logp_next: &Tensor,
    alpha: f64,
    gamma: f64,
) -> Result<Tensor> {
    let soft_value = q_next.sub(&(logp_next * alpha)?)?;
    let not_done = done.affine(-1.0, 1.0)?;
    rew.add(&(not_done.mul(&soft_value)? * gamma)?)?
        .detach()
        .contiguous()
}

/// `mlp(x)` with the parameters taken as constants (ReLU hidden layers): the gradient
/// reaches `x` only. With `mlp.fused` each layer is one [`fused::linear`] node, which skips
/// the weight gradients of a detached layer (candle's matmul backward computes them and
/// drops them); the values and the gradient reaching `x` are the same either way.
pub fn forward_frozen(mlp: &Mlp, x: &Tensor) -> Result<Tensor> {
    let mut h = x.clone();
    let last = mlp.layers.len() - 1;
    for (i, l) in mlp.layers.iter().enumerate() {
        let w = l.weight.as_tensor().detach();
        let b = l.bias.as_tensor().detach();
        if mlp.fused && fused::linear_applies(&h, &w, &b) {
            h = fused::linear(&h, &w, &b, (i < last).then_some(Activation::Relu))?;
            continue;
        }
        h = h.matmul(&w.t()?)?.broadcast_add(&b)?;
        if i < last {
            h = h.relu()?;
        }
    }
    Ok(h)
}

/// The tanh-squashed Gaussian actor: one MLP `s → [mean | raw_log_std]` (`2·act_dim`
/// outputs, the two heads sharing the trunk).
#[derive(Debug)]
pub struct SacActor {
    /// `obs_dim → hidden… → 2·act_dim`; parameters named `actor.l<i>.{weight,bias}`.
    pub net: Mlp,
    /// Action width.
    pub act_dim: usize,
    /// Lower end of the `log_std` range.
    pub log_std_min: f64,
    /// Upper end of the `log_std` range.
    pub log_std_max: f64,
}

impl SacActor {
    /// `(mean, log_std)` of the pre-tanh Gaussian, each `B × act_dim`.
    pub fn forward(&self, obs: &Tensor) -> Result<(Tensor, Tensor)> {
        let out = self.net.forward(obs)?;
        let mean = out.narrow(1, 0, self.act_dim)?;
        let raw = out.narrow(1, self.act_dim, self.act_dim)?;
        let log_std = rescale_log_std(&raw, self.log_std_min, self.log_std_max)?;
        Ok((mean, log_std))
    }

    /// A reparameterised sample `a = tanh(mean + std · eps)` for the standard normal `eps`
    /// (`B × act_dim`), with its log-probability `(B,)`; differentiable in the actor.
    pub fn sample(&self, obs: &Tensor, eps: &Tensor) -> Result<(Tensor, Tensor)> {
        let (mean, log_std) = self.forward(obs)?;
        let u = mean.add(&log_std.exp()?.mul(eps)?)?;
        let log_prob = squashed_log_prob(eps, &log_std, &u)?;
        Ok((u.tanh()?, log_prob))
    }
}

/// Every SAC network and the temperature.
#[derive(Debug)]
pub struct SacNets {
    /// π.
    pub actor: SacActor,
    /// Q1(s, a).
    pub q1: Mlp,
    /// Q2(s, a).
    pub q2: Mlp,
    /// Polyak average of Q1.
    pub q1_target: Mlp,
    /// Polyak average of Q2.
    pub q2_target: Mlp,
    /// `ln α`, shape `(1,)`.
    pub log_alpha: Var,
}

impl SacNets {
    /// Fresh networks from `config.seed` (orthogonal init with gain √2, zero biases, as
    /// every network of the project); targets start as copies; `α = init_alpha`.
    pub fn new(
        config: &SacConfig,
        obs_dim: usize,
        act_dim: usize,
        device: &Device,
    ) -> Result<SacNets> {
        let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
        let h = &config.hidden;
        let relu = Activation::Relu;
        let actor = Mlp::new(obs_dim, h, 2 * act_dim, relu, &mut rng, device)?;
        let q1 = Mlp::new(obs_dim + act_dim, h, 1, relu, &mut rng, device)?;
        let q2 = Mlp::new(obs_dim + act_dim, h, 1, relu, &mut rng, device)?;
        // The targets' own init is overwritten: τ = 1 copies the online critics.
        let q1_target = Mlp::new(obs_dim + act_dim, h, 1, relu, &mut rng, device)?;
        let q2_target = Mlp::new(obs_dim + act_dim, h, 1, relu, &mut rng, device)?;
        polyak(&q1, &q1_target, 1.0)?;
        polyak(&q2, &q2_target, 1.0)?;
        let log_alpha = Var::from_tensor(&Tensor::new(&[config.init_alpha.ln() as f32], device)?)?;
        Ok(SacNets {
            actor: SacActor {
                net: actor,
                act_dim,
                log_std_min: config.log_std_min,
                log_std_max: config.log_std_max,
            },
            q1,
            q2,
            q1_target,
            q2_target,
            log_alpha,
        })
    }

    /// The current temperature `exp(log_alpha)`.
    pub fn alpha(&self) -> Result<f64> {
        Ok((self.log_alpha.as_tensor().to_vec1::<f32>()?[0] as f64).exp())
    }

    /// `(Q1(s, a), Q2(s, a))`, each `(B,)`, one network after the other.
    pub fn q_plain(&self, obs: &Tensor, act: &Tensor) -> Result<(Tensor, Tensor)> {
        twin(&self.q1, &self.q2, obs, act)
    }

    /// [`SacNets::q_plain`] with Q1 and Q2 in parallel (same values).
    pub fn q(&self, obs: &Tensor, act: &Tensor) -> Result<(Tensor, Tensor)> {
        twin_parallel(&self.q1, &self.q2, obs, act)
    }

    /// `min(Q1', Q2')(s, a)` of the targets, `(B,)`, detached, one after the other.
    pub fn q_target_min_plain(&self, obs: &Tensor, act: &Tensor) -> Result<Tensor> {
        twin_min(&self.q1_target, &self.q2_target, obs, act)
    }

    /// [`SacNets::q_target_min_plain`] with Q1' and Q2' in parallel (same values).
    pub fn q_target_min(&self, obs: &Tensor, act: &Tensor) -> Result<Tensor> {
        twin_min_parallel(&self.q1_target, &self.q2_target, obs, act)
    }

    /// Selects the fused CPU layer kernels of every network (`true`, the default) or
    /// candle's plain ops (`false`); both give identical results.
    pub fn set_fused(&mut self, fused: bool) {
        for mlp in [
            &mut self.actor.net,
            &mut self.q1,
            &mut self.q2,
            &mut self.q1_target,
            &mut self.q2_target,
        ] {
            mlp.fused = fused;
        }
    }

    /// Every tensor a checkpoint stores, by name: `actor.*`, `q1.*`, `q2.*`, `q1_target.*`,
    /// `q2_target.*`, `log_alpha`.
    pub fn named_vars(&self) -> Vec<(String, Var)> {
        let mut v = self.actor.net.named_vars("actor");
        v.extend(self.critic_vars());
        v.extend(self.q1_target.named_vars("q1_target"));
        v.extend(self.q2_target.named_vars("q2_target"));
        v.push(("log_alpha".to_string(), self.log_alpha.clone()));
        v
    }

    /// Both online critics' parameters (one optimizer steps them together).
    pub fn critic_vars(&self) -> Vec<(String, Var)> {
        let mut v = self.q1.named_vars("q1");
        v.extend(self.q2.named_vars("q2"));
        v
    }
}

/// The three optimizers: actor, both critics, temperature.
#[derive(Debug)]
pub struct SacOptimizers {
    /// The actor's parameters.
    pub actor: Adam,
    /// Q1 and Q2.
    pub critic: Adam,
    /// `log_alpha`.
    pub alpha: Adam,
    /// Fused CPU kernels for Adam and Polyak averaging (default; bit-identical to the candle
    /// formulation, which `false` selects).
    pub fused: bool,
}

impl SacOptimizers {
    /// Fresh Adam state for `nets`.
    pub fn new(nets: &SacNets, config: &SacConfig) -> Result<SacOptimizers> {
        let make = |vars, lr| {
            Adam::new(
                vars,
                lr,
                config.adam_beta1,
                config.adam_beta2,
                config.adam_eps,
            )
        };
        Ok(SacOptimizers {
            actor: make(nets.actor.net.named_vars("actor"), config.lr_actor)?,
            critic: make(nets.critic_vars(), config.lr_critic)?,
            alpha: make(
                vec![("log_alpha".to_string(), nets.log_alpha.clone())],
                config.lr_alpha,
            )?,
            fused: true,
        })
    }

    /// Selects the fused CPU kernels of the three optimizers and of Polyak averaging.
    pub fn set_fused(&mut self, fused: bool) {
        self.fused = fused;
        for adam in [&mut self.actor, &mut self.critic, &mut self.alpha] {
            adam.fused = fused;
        }
    }
}

/// What one SAC step measured.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SacStats {
    /// `mean((Q1 − y)²) + mean((Q2 − y)²)`.
    pub critic_loss: f64,
    /// `mean(α log π(ã|s) − min(Q1, Q2)(s, ã))`.
    pub actor_loss: f64,
    /// `−mean(log_alpha · (log π(ã|s) + target_entropy))`.
    pub alpha_loss: f64,
    /// α used in this step (before its update).
    pub alpha: f64,
    /// `−mean(log π(ã|s))`, the policy's entropy estimate.
    pub entropy: f64,
}

/// One SAC gradient step on `batch`, plainly in the order of the algorithm (the reference
/// that [`update`], the rearranged fast version training runs, must match bit for bit);
/// `rng` draws the policy noise.
///
/// 1. critics toward `y = r + γ(1 − done)(min(Q1',Q2')(s',a') − α log π(a'|s'))`;
/// 2. actor: minimise `α log π(ã|s) − min(Q1,Q2)(s,ã)` with the updated critics;
/// 3. temperature: minimise `−log_alpha · (log π(ã|s) + target_entropy)`;
/// 4. Polyak: `Q' ← τ Q + (1 − τ) Q'`.
pub fn update_plain(
    nets: &SacNets,
    opt: &mut SacOptimizers,
    config: &SacConfig,
    batch: &Batch,
    rng: &mut ChaCha8Rng,
) -> Result<SacStats> {
    let (b, act_dim) = batch.act.dims2()?;
    let device = batch.obs.device();
    let target_entropy = config.target_entropy_for(act_dim);
    let alpha = nets.alpha()?;

    // 1. Critics. The next action is sampled from the current policy, without gradient.
    let eps_next = standard_normal(b, act_dim, rng, device)?;
    let (a_next, logp_next) = nets.actor.sample(&batch.next_obs, &eps_next)?;
    let q_next = nets.q_target_min_plain(&batch.next_obs, &a_next.detach())?;
    let y = soft_target(
        &batch.rew,
        &batch.done,
        &q_next,
        &logp_next.detach(),
        alpha,
        config.gamma,
    )?;
    let (q1, q2) = nets.q_plain(&batch.obs, &batch.act)?;
    let critic_loss = (q1.sub(&y)?.sqr()?.mean_all()? + q2.sub(&y)?.sqr()?.mean_all()?)?;
    opt.critic.step(&critic_loss.backward()?)?;

    // 2. Actor, through the reparameterised sample and the just-updated critics (held
    // constant: the gradient flows through them to the action only).
    let eps = standard_normal(b, act_dim, rng, device)?;
    let (a_pi, logp) = nets.actor.sample(&batch.obs, &eps)?;
    let sa_pi = Tensor::cat(&[&batch.obs, &a_pi], 1)?;
    let q1_pi = forward_frozen(&nets.q1, &sa_pi)?.squeeze(1)?;
    let q2_pi = forward_frozen(&nets.q2, &sa_pi)?.squeeze(1)?;
    let actor_loss = (logp.affine(alpha, 0.0)? - q1_pi.minimum(&q2_pi)?)?.mean_all()?;
    opt.actor.step(&actor_loss.backward()?)?;

    // 3. Temperature.
    let logp = logp.detach();
    let alpha_loss = alpha_loss(&nets.log_alpha, &logp, target_entropy)?;
    opt.alpha.step(&alpha_loss.backward()?)?;

    // 4. Targets.
    let polyak = if opt.fused { polyak } else { polyak_reference };
    polyak(&nets.q1, &nets.q1_target, config.tau)?;
    polyak(&nets.q2, &nets.q2_target, config.tau)?;

    stats(&critic_loss, &actor_loss, &alpha_loss, alpha, &logp)
}

/// The step's statistics from its three losses and the sample's log-probabilities.
fn stats(
    critic_loss: &Tensor,
    actor_loss: &Tensor,
    alpha_loss: &Tensor,
    alpha: f64,
    logp: &Tensor,
) -> Result<SacStats> {
    let scalar = |t: &Tensor| -> Result<f64> { t.to_dtype(DType::F64)?.to_scalar::<f64>() };
    Ok(SacStats {
        critic_loss: scalar(critic_loss)?,
        actor_loss: scalar(actor_loss)?,
        alpha_loss: scalar(alpha_loss)?,
        alpha,
        entropy: -scalar(&logp.mean_all()?)?,
    })
}

/// `−mean(log_alpha · (logp + target_entropy))`, `logp` a constant.
fn alpha_loss(log_alpha: &Var, logp: &Tensor, target_entropy: f64) -> Result<Tensor> {
    log_alpha
        .as_tensor()
        .broadcast_mul(&logp.affine(1.0, target_entropy)?)?
        .mean_all()?
        .neg()
}

/// One SAC gradient step on `batch`, the same computation as [`update_plain`] rearranged to
/// run independent work in parallel on the rayon pool ([`join`]); same bits in every
/// parameter, moment and statistic (`tests/integration/algo_sac.rs` compares the two):
///
/// - Both noise draws come first, in the plain order (the step's only random draws).
/// - The actor's sample on s is taken before the critic step, which leaves the actor alone;
///   it runs beside the soft target (the actor on s', then Q1' ∥ Q2') and the online
///   critics on (s, a) (Q1 ∥ Q2).
/// - The critic loss is the sum of the two critics' own terms, each reaching only its
///   critic's parameters: the two backward passes run apart, beside the temperature step
///   (which needs only log π(ã|s)).
/// - The actor step on the updated critics (held constant, Q1 ∥ Q2 forward) runs beside
///   Polyak averaging (which writes only the targets).
pub fn update(
    nets: &SacNets,
    opt: &mut SacOptimizers,
    config: &SacConfig,
    batch: &Batch,
    rng: &mut ChaCha8Rng,
) -> Result<SacStats> {
    let (b, act_dim) = batch.act.dims2()?;
    let device = batch.obs.device();
    let target_entropy = config.target_entropy_for(act_dim);
    let alpha = nets.alpha()?;
    let eps_next = standard_normal(b, act_dim, rng, device)?;
    let eps = standard_normal(b, act_dim, rng, device)?;

    let (y, ((a_pi, logp), (q1, q2))) = join(
        || {
            let (a_next, logp_next) = nets.actor.sample(&batch.next_obs, &eps_next)?;
            let q_next = nets.q_target_min(&batch.next_obs, &a_next.detach())?;
            let logp_next = logp_next.detach();
            soft_target(
                &batch.rew,
                &batch.done,
                &q_next,
                &logp_next,
                alpha,
                config.gamma,
            )
        },
        || {
            join(
                || nets.actor.sample(&batch.obs, &eps),
                || nets.q(&batch.obs, &batch.act),
            )
        },
    )?;

    // 1. Critics ∥ 3. temperature.
    let SacOptimizers {
        actor: actor_opt,
        critic: critic_opt,
        alpha: alpha_opt,
        fused,
    } = opt;
    let logp_const = logp.detach();
    let (critic_loss, alpha_loss) = join(
        || {
            let (l1, l2) = (
                q1.sub(&y)?.sqr()?.mean_all()?,
                q2.sub(&y)?.sqr()?.mean_all()?,
            );
            let (mut grads, grads_q2) = join(|| l1.backward(), || l2.backward())?;
            grads.extend(grads_q2)?;
            critic_opt.step(&grads)?;
            l1 + l2
        },
        || {
            let loss = alpha_loss(&nets.log_alpha, &logp_const, target_entropy)?;
            alpha_opt.step(&loss.backward()?)?;
            Ok(loss)
        },
    )?;

    // 2. Actor through the updated critics ∥ 4. targets.
    let polyak = if *fused { polyak } else { polyak_reference };
    let (actor_loss, ()) = join(
        || {
            let sa_pi = Tensor::cat(&[&batch.obs, &a_pi], 1)?;
            let (q1_pi, q2_pi) = join(
                || forward_frozen(&nets.q1, &sa_pi)?.squeeze(1),
                || forward_frozen(&nets.q2, &sa_pi)?.squeeze(1),
            )?;
            let loss = (logp.affine(alpha, 0.0)? - q1_pi.minimum(&q2_pi)?)?.mean_all()?;
            actor_opt.step(&loss.backward()?)?;
            Ok(loss)
        },
        || {
            polyak(&nets.q1, &nets.q1_target, config.tau)?;
            polyak(&nets.q2, &nets.q2_target, config.tau)
        },
    )?;

    stats(&critic_loss, &actor_loss, &alpha_loss, alpha, &logp_const)
}
