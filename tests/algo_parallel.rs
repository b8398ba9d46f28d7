//! The REG and IQL updates run independent work in parallel (Q1 ∥ Q2, the value step ∥ the
//! critics' forward passes, V(s) ∥ V(s'), the policy step ∥ the critic step, split per-critic
//! backward passes). This test keeps the straightforward sequential update (Algorithm 1 in
//! order, one pass over s and s' and one target query over a and ã, one backward pass of the
//! summed critic loss, as the code was before the changes), written
//! with the library's public pieces, and requires the library's update on a two-thread pool
//! to give the same step statistics and the same bits in every parameter and Adam moment.

mod train_support;

use candle_core::{Result, Tensor};
use rand_chacha::ChaCha8Rng;
use reg::algo::batch::{standard_normal, Batch};
use reg::algo::config::PgBaseline;
use reg::algo::iql::{awr_weights, expectile_loss};
use reg::algo::networks::{gaussian_log_prob, polyak, Networks};
use reg::algo::reg::{
    critic_loss, critic_target, flatten_grads, grad_norm, opg_combine, unflatten_grads, value_loss,
    wbc_weights,
};
use reg::algo::{Algo, Learner, Optimizers, StepStats, TrainConfig};
use reg::data::Transitions;

fn scalar(t: &Tensor) -> Result<f64> {
    Ok(t.to_scalar::<f32>()? as f64)
}

/// Steps 3-4 in one piece: the summed critic loss, one backward pass, Adam, Polyak.
fn sequential_critic(
    nets: &Networks,
    opt: &mut Optimizers,
    c: &TrainConfig,
    batch: &Batch,
    v_next: &Tensor,
) -> Result<f64> {
    let y = critic_target(&batch.rew, &batch.done, v_next, c.gamma)?;
    let sa = Tensor::cat(&[&batch.obs, &batch.act], 1)?;
    let q1 = nets.q1.forward(&sa)?.squeeze(1)?;
    let q2 = nets.q2.forward(&sa)?.squeeze(1)?;
    let loss = critic_loss(&q1, &q2, &y)?;
    opt.critic.step(&loss.backward()?)?;
    polyak(&nets.q1, &nets.q1_target, c.tau)?;
    polyak(&nets.q2, &nets.q2_target, c.tau)?;
    scalar(&loss)
}

fn target_min(nets: &Networks, obs: &Tensor, act: &Tensor) -> Result<Tensor> {
    let sa = Tensor::cat(&[obs, act], 1)?;
    let q1 = nets.q1_target.forward(&sa)?.squeeze(1)?;
    let q2 = nets.q2_target.forward(&sa)?.squeeze(1)?;
    q1.minimum(&q2)?.detach().contiguous()
}

/// REG's update as it read before the parallel version (src/algo/reg.rs).
fn sequential_reg(
    nets: &Networks,
    opt: &mut Optimizers,
    c: &TrainConfig,
    batch: &Batch,
    rng: &mut ChaCha8Rng,
    step: usize,
) -> Result<StepStats> {
    let b = batch.obs.dim(0)?;
    let (mean, log_std) = nets.actor.forward(&batch.obs)?;
    let sample = if c.lambda == 0.0 {
        None
    } else {
        let noise = standard_normal(b, mean.dim(1)?, rng, mean.device())?;
        Some(
            mean.detach()
                .add(&noise.broadcast_mul(&log_std.exp()?.detach())?)?,
        )
    };
    let (q, q_pi) = match &sample {
        None => (target_min(nets, &batch.obs, &batch.act)?, None),
        Some(a) => {
            let obs2 = Tensor::cat(&[&batch.obs, &batch.obs], 0)?;
            let act2 = Tensor::cat(&[&batch.act, &a.clamp(-1.0, 1.0)?], 0)?;
            let both = target_min(nets, &obs2, &act2)?;
            (both.narrow(0, 0, b)?, Some(both.narrow(0, b, b)?))
        }
    };
    let v = nets.v(&batch.obs)?;
    let l_v = value_loss(&q, &v, c.alpha)?;
    opt.value.step(&l_v.backward()?)?;
    let v_both = nets
        .v(&Tensor::cat(&[&batch.obs, &batch.next_obs], 0)?)?
        .detach();
    let v_new = v_both.narrow(0, 0, b)?;
    let v_next = v_both.narrow(0, b, b)?;
    let w = wbc_weights(&q, &v_new, c.max_weight)?;
    let pos_weight_frac = scalar(&w.gt(0.0)?.to_dtype(candle_core::DType::F32)?.mean_all()?)?;
    let logp = gaussian_log_prob(&mean, &log_std, &batch.act)?;
    let l_wbc = w.mul(&logp)?.mean_all()?.neg()?;
    let mut grads = l_wbc.backward()?;
    let actor_vars = nets.actor.named_vars();
    let (g_wbc_norm, g_pg_norm, cos, pg_loss) = match (sample, q_pi) {
        (None, _) | (_, None) => (grad_norm(&grads, &actor_vars)?, None, None, None),
        (Some(sample), Some(q_pi)) => {
            let adv = match c.pg_baseline {
                PgBaseline::Value => q_pi.sub(&v_new)?,
                PgBaseline::None => q_pi,
            };
            let logp_pi = gaussian_log_prob(&mean, &log_std, &sample)?;
            let l_pg = adv.mul(&logp_pi)?.mean_all()?.neg()?;
            let grads_pg = l_pg.backward()?;
            let g_wbc = flatten_grads(&grads, &actor_vars)?;
            let g_pg = flatten_grads(&grads_pg, &actor_vars)?;
            let (g, stats) = opg_combine(&g_wbc, &g_pg, c.lambda);
            unflatten_grads(&g, &actor_vars, &mut grads)?;
            (
                stats.g_wbc_norm,
                Some(stats.g_pg_norm),
                Some(stats.cos),
                Some(scalar(&l_pg)?),
            )
        }
    };
    let lr_policy = c.policy_lr_at(step);
    opt.actor.lr = lr_policy;
    opt.actor.step(&grads)?;
    let critic_loss = sequential_critic(nets, opt, c, batch, &v_next)?;
    Ok(StepStats {
        value_loss: Some(scalar(&l_v)?),
        policy_loss: scalar(&l_wbc)?,
        critic_loss: Some(critic_loss),
        pg_loss,
        g_wbc_norm: Some(g_wbc_norm),
        g_pg_norm,
        cos_wbc_pg: cos,
        pos_weight_frac: Some(pos_weight_frac),
        lr_policy,
        lr_value: opt.value.lr,
        lr_critic: opt.critic.lr,
    })
}

/// IQL's update as it read before the parallel version (src/algo/iql.rs).
fn sequential_iql(
    nets: &Networks,
    opt: &mut Optimizers,
    c: &TrainConfig,
    batch: &Batch,
    step: usize,
) -> Result<StepStats> {
    let q = target_min(nets, &batch.obs, &batch.act)?;
    let v = nets.v(&batch.obs)?;
    let l_v = expectile_loss(&q, &v, c.expectile)?;
    opt.value.step(&l_v.backward()?)?;
    let b = batch.obs.dim(0)?;
    let v_both = nets
        .v(&Tensor::cat(&[&batch.obs, &batch.next_obs], 0)?)?
        .detach();
    let v_new = v_both.narrow(0, 0, b)?;
    let v_next = v_both.narrow(0, b, b)?;
    let w = awr_weights(&q, &v_new, c.beta, c.max_weight)?;
    let (mean, log_std) = nets.actor.forward(&batch.obs)?;
    let logp = gaussian_log_prob(&mean, &log_std, &batch.act)?;
    let l_pi = w.mul(&logp)?.mean_all()?.neg()?;
    let grads = l_pi.backward()?;
    let g_norm = grad_norm(&grads, &nets.actor.named_vars())?;
    let lr_policy = c.policy_lr_at(step);
    opt.actor.lr = lr_policy;
    opt.actor.step(&grads)?;
    let critic_loss = sequential_critic(nets, opt, c, batch, &v_next)?;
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

/// Every parameter and Adam moment as raw bits, by name.
fn state_bits(l: &Learner) -> Vec<(String, Vec<u32>)> {
    let mut tensors: Vec<(String, Tensor)> = l
        .nets
        .named_vars()
        .into_iter()
        .map(|(n, v)| (n, v.as_tensor().clone()))
        .collect();
    tensors.extend(l.opt.actor.state_tensors("actor"));
    tensors.extend(l.opt.value.state_tensors("value"));
    tensors.extend(l.opt.critic.state_tensors("critic"));
    tensors
        .into_iter()
        .map(|(n, t)| {
            let v = t.flatten_all().unwrap().to_vec1::<f32>().unwrap();
            (n, v.iter().map(|x| x.to_bits()).collect())
        })
        .collect()
}

fn learner(
    algo: Algo,
    lambda: f64,
    hidden: Vec<usize>,
    batch: usize,
    data: &Transitions,
) -> Learner {
    let mut c = TrainConfig::defaults(algo, "hopper", "hopper-medium-v2");
    c.lambda = lambda;
    c.hidden = hidden;
    c.batch_size = batch;
    c.steps = 40;
    Learner::new(c, data.obs_dim, data.act_dim, candle_core::Device::Cpu).unwrap()
}

/// `steps` library updates on a two-thread pool against `steps` sequential updates.
fn compare(algo: Algo, lambda: f64, hidden: Vec<usize>, batch: usize, steps: usize) {
    let data = train_support::random_transitions(600, 11, 3, 3, 25);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .unwrap();
    let mut parallel = learner(algo, lambda, hidden.clone(), batch, &data);
    let stats_parallel: Vec<String> = pool.install(|| {
        (0..steps)
            .map(|_| format!("{:?}", parallel.update(&data).unwrap()))
            .collect()
    });
    let mut seq = learner(algo, lambda, hidden, batch, &data);
    let stats_seq: Vec<String> = (0..steps)
        .map(|_| {
            let l = &mut seq;
            let batch = Batch::sample(&data, l.config.batch_size, &mut l.rng, &l.device).unwrap();
            let s = match algo {
                Algo::Reg => {
                    sequential_reg(&l.nets, &mut l.opt, &l.config, &batch, &mut l.rng, l.step)
                }
                Algo::Iql => sequential_iql(&l.nets, &mut l.opt, &l.config, &batch, l.step),
                Algo::Bc => unreachable!("BC has no parallel work"),
            }
            .unwrap();
            l.step += 1;
            format!("{s:?}")
        })
        .collect();
    assert_eq!(
        stats_parallel, stats_seq,
        "{algo:?} λ={lambda}: step statistics differ"
    );
    let (a, b) = (state_bits(&parallel), state_bits(&seq));
    assert_eq!(a.len(), b.len());
    for ((name, x), (_, y)) in a.iter().zip(&b) {
        assert!(
            x == y,
            "{algo:?} λ={lambda}: {name} differs from the sequential update"
        );
    }
    assert_eq!(parallel.rng, seq.rng, "{algo:?}: the RNG streams diverged");
}

#[test]
fn parallel_reg_matches_the_sequential_update_bit_for_bit() {
    compare(Algo::Reg, 0.4, vec![64, 48], 96, 12);
    compare(Algo::Reg, 0.0, vec![64, 48], 96, 12);
    // The benchmark's shapes (256 × 256, batch 512), where gemm splits its work across threads.
    compare(Algo::Reg, 0.4, vec![256, 256], 512, 3);
}

#[test]
fn parallel_iql_matches_the_sequential_update_bit_for_bit() {
    compare(Algo::Iql, 0.0, vec![64, 48], 96, 12);
    compare(Algo::Iql, 0.0, vec![256, 256], 512, 3);
}
