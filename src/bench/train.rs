//! Training speed: REG, IQL, BC and SAC updates, the whole `reg sac` loop, and the matmul
//! limit of the machine ([`train_benchmarks`]).

use super::{best_rate, BenchError, Measurement};
use crate::algo::batch::Batch;
use crate::algo::config::Activation;
use crate::algo::sac::replay::ReplayBuffer;
use crate::algo::sac::{self, SacConfig, SacLearner, SacLoop};
use crate::algo::{Algo, AlgoError, Learner, TrainConfig};
use crate::data::Transitions;
use candle_core::{Device, Tensor};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// Settings of [`train_benchmarks`]: gradient steps of each algorithm on synthetic data of
/// an env's widths (no dataset file needed; the speed of an update does not depend on the
/// values).
#[derive(Debug, Clone, PartialEq)]
pub struct TrainBenchConfig {
    /// `(label, algorithm, λ)` rows to measure; λ only matters for REG.
    pub algos: Vec<(String, Algo, f64)>,
    /// The env whose observation and action widths the synthetic data has, and whose
    /// networks (`TrainConfig::defaults`: hidden widths, activation) each offline row
    /// trains: hopper 256×256 ReLU; AntMaze REG and BC [256, 256, 128, 64] swish, IQL
    /// 256×256 ReLU.
    pub env: String,
    /// Minibatch size of every offline row instead of each algorithm's own `reg train`
    /// default (REG and BC 512, IQL 256); also the batch of the matmul rows (default 512).
    pub batch_size: Option<usize>,
    /// Hidden layer widths of every network instead of the env's defaults (the SAC rows:
    /// instead of SAC's 256×256).
    pub hidden: Option<Vec<usize>>,
    /// Untimed updates before timing (allocator and cache warm-up).
    pub warmup: usize,
    /// Timed updates per repetition.
    pub steps: usize,
    /// Timed repetitions; the best rate is reported.
    pub repeats: usize,
    /// Synthetic transitions to sample minibatches from.
    pub transitions: usize,
    /// Seed of the data and of the networks.
    pub seed: u64,
    /// Fused CPU kernels (the default) or the straightforward candle formulation (for a
    /// before/after comparison in one run; results are identical).
    pub fused: bool,
    /// SAC rows to measure: `sac` (the update alone, on synthetic data) and `sac_loop` (the
    /// whole `reg sac` iteration on hopper: action, env step, replay, update).
    pub sac_rows: Vec<String>,
    /// Minibatch size of the SAC rows (SAC's own default, 256).
    pub sac_batch_size: usize,
}

/// The SAC rows [`train_benchmarks`] can measure; `sac_plain` (the plain sequential update,
/// `sac::update_plain`, for before/after comparisons) only when asked for.
pub const SAC_ROWS: [&str; 3] = ["sac", "sac_loop", "sac_plain"];

impl Default for TrainBenchConfig {
    fn default() -> Self {
        TrainBenchConfig {
            algos: vec![
                ("reg".into(), Algo::Reg, 0.4),
                ("reg_lambda0".into(), Algo::Reg, 0.0),
                ("iql".into(), Algo::Iql, 0.0),
                ("bc".into(), Algo::Bc, 0.0),
            ],
            env: "hopper".into(),
            batch_size: None,
            hidden: None,
            warmup: 5,
            steps: 50,
            repeats: 3,
            transitions: 100_000,
            seed: 0,
            fused: true,
            sac_rows: vec!["sac".into(), "sac_loop".into()],
            sac_batch_size: 256,
        }
    }
}

/// Synthetic transitions: standard normal observations and rewards, uniform actions in
/// [-1, 1], 1 % terminations.
pub fn synthetic_transitions(n: usize, obs_dim: usize, act_dim: usize, seed: u64) -> Transitions {
    use rand::Rng;
    use rand_distr::{Distribution, StandardNormal};
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut normal =
        |len: usize| -> Vec<f32> { (0..len).map(|_| StandardNormal.sample(&mut rng)).collect() };
    let observations = normal(n * obs_dim);
    let next_observations = normal(n * obs_dim);
    let rewards = normal(n);
    let mut rng = ChaCha8Rng::seed_from_u64(seed.wrapping_add(1));
    let actions = (0..n * act_dim)
        .map(|_| rng.random_range(-1.0f32..1.0))
        .collect();
    let dones = (0..n)
        .map(|_| if rng.random_bool(0.01) { 1.0 } else { 0.0 })
        .collect();
    Transitions {
        obs_dim,
        act_dim,
        observations,
        actions,
        rewards,
        next_observations,
        dones,
    }
}

fn bench_train_config(config: &TrainBenchConfig, algo: Algo, lambda: f64) -> TrainConfig {
    // The dataset name only selects Table 2's α and λ, which the row sets itself.
    let mut c = TrainConfig::defaults(algo, &config.env, &format!("{}-v2", config.env));
    c.alpha = 0.1;
    c.lambda = lambda;
    if let Some(hidden) = &config.hidden {
        c.hidden = hidden.clone();
    }
    if let Some(batch_size) = config.batch_size {
        c.batch_size = batch_size;
    }
    c.seed = config.seed;
    c
}

/// `train_step` (gradient steps/s) for each configured algorithm: a fresh learner, `warmup`
/// untimed updates, then the best of `repeats` runs of `steps` timed updates (each update
/// includes its minibatch sampling, as in `reg train`). Threads: candle's matmuls use the
/// rayon pool (`RAYON_NUM_THREADS`).
pub fn train_benchmarks(config: &TrainBenchConfig) -> Result<Vec<Measurement>, BenchError> {
    if config.steps == 0 {
        return Err(BenchError::Config(
            "--train-steps must be at least 1".into(),
        ));
    }
    let spec = crate::envs::registry::resolve(&config.env)?.spec();
    let data = synthetic_transitions(
        config.transitions.max(1),
        spec.obs_dim,
        spec.act_dim,
        config.seed,
    );
    let mut out = Vec::new();
    for (label, algo, lambda) in &config.algos {
        let tc = bench_train_config(config, *algo, *lambda);
        let setup = step_setup(config, &data, tc.batch_size, &tc.hidden, tc.activation);
        let mut learner = Learner::new(tc, data.obs_dim, data.act_dim, Device::Cpu)?;
        learner.set_fused_kernels(config.fused);
        for _ in 0..config.warmup {
            learner.update(&data)?;
        }
        let best = best_rate(config.repeats, config.steps as f64, || {
            for _ in 0..config.steps {
                learner.update(&data)?;
            }
            Ok(())
        })?;
        let row = [("algo", label.clone()), ("lambda", lambda.to_string())];
        out.push(Measurement::new(
            "train_step",
            &[&row[..], &setup].concat(),
            best,
            "steps/s",
        ));
    }
    for row in &config.sac_rows {
        out.push(sac_benchmark(config, row, &data)?);
    }
    out.extend(matmul_benchmarks(config)?);
    Ok(out)
}

/// The configuration columns every training row shares: widths, networks, batch, threads,
/// kernels.
fn step_setup(
    config: &TrainBenchConfig,
    data: &Transitions,
    batch: usize,
    hidden: &[usize],
    activation: Activation,
) -> Vec<(&'static str, String)> {
    vec![
        ("obs_dim", data.obs_dim.to_string()),
        ("act_dim", data.act_dim.to_string()),
        ("batch", batch.to_string()),
        ("hidden", format!("{hidden:?}").replace(' ', "")),
        ("activation", format!("{activation:?}").to_lowercase()),
        ("threads", rayon::current_num_threads().to_string()),
        // Candle's elementwise thread pool (its size is read once, from this variable or
        // else the CPU count; see docs/BENCHMARKS.md).
        (
            "candle_threads",
            std::env::var("CANDLE_NUM_THREADS").unwrap_or_else(|_| "auto".into()),
        ),
        // Multiply-adds from which a matmul is split over the threads (`reg` sets it).
        (
            "gemm_split_from",
            gemm::get_threading_threshold().to_string(),
        ),
        (
            "kernels",
            if config.fused { "fused" } else { "reference" }.into(),
        ),
        ("steps", config.steps.to_string()),
        ("repeats", config.repeats.max(1).to_string()),
    ]
}

/// One SAC row (`sac_step`, steps/s): `sac`, the update alone on minibatches of the
/// synthetic `data` (as a replay buffer); `sac_loop`, the whole iteration of `reg sac` on
/// hopper ([`SacLoop::step`]: action, env step, replay and record, update), after a
/// warm-up of `warmup` random steps plus `warmup` iterations, untimed. Evaluation and
/// checkpoints are not part of either (`reg sac` keeps them out of its steps/s too).
fn sac_benchmark(
    config: &TrainBenchConfig,
    row: &str,
    data: &Transitions,
) -> Result<Measurement, BenchError> {
    let defaults = SacConfig::defaults("hopper");
    let sac_config = SacConfig {
        seed: config.seed,
        batch_size: config.sac_batch_size,
        hidden: config
            .hidden
            .clone()
            .unwrap_or_else(|| defaults.hidden.clone()),
        warmup: config.warmup.max(1),
        ..defaults
    };
    let setup = step_setup(
        config,
        data,
        config.sac_batch_size,
        &sac_config.hidden,
        Activation::Relu,
    );
    let best = match row {
        "sac" | "sac_plain" => {
            let mut l = SacLearner::new(sac_config, data.obs_dim, data.act_dim, Device::Cpu)?;
            l.set_fused_kernels(config.fused);
            let mut replay = ReplayBuffer::new(data.len(), data.obs_dim, data.act_dim, 0, 0);
            replay.data = data.clone();
            let update = |l: &mut SacLearner| -> Result<(), BenchError> {
                if row == "sac" {
                    l.update(&replay)?;
                    return Ok(());
                }
                let batch = Batch::sample(&replay.data, l.config.batch_size, &mut l.rng, &l.device)
                    .map_err(AlgoError::from)?;
                // On the pool, as `SacLearner::update` runs the fast one.
                let (nets, opt, config, rng) = (&l.nets, &mut l.opt, &l.config, &mut l.rng);
                rayon::scope(|_| sac::update_plain(nets, opt, config, &batch, rng))
                    .map_err(AlgoError::from)?;
                Ok(())
            };
            for _ in 0..config.warmup {
                update(&mut l)?;
            }
            best_rate(config.repeats, config.steps as f64, || {
                for _ in 0..config.steps {
                    update(&mut l)?;
                }
                Ok(())
            })?
        }
        "sac_loop" => {
            let warmup = sac_config.warmup;
            let mut lp = SacLoop::fresh(sac_config, Device::Cpu)?;
            lp.learner.set_fused_kernels(config.fused);
            for _ in 0..warmup + config.warmup {
                lp.step()?;
            }
            best_rate(config.repeats, config.steps as f64, || {
                for _ in 0..config.steps {
                    lp.step()?;
                }
                Ok(())
            })?
        }
        other => {
            return Err(BenchError::Config(format!(
                "unknown SAC row {other:?}: expected one of {SAC_ROWS:?}"
            )))
        }
    };
    let name = [("algo", row.to_string())];
    Ok(Measurement::new(
        "sac_step",
        &[&name[..], &setup].concat(),
        best,
        "steps/s",
    ))
}

/// `matmul` (GFLOP/s): candle's f32 matmul alone on the two products that dominate a
/// training step, the hidden layer's forward (`batch × h · h × h`) and its weight gradient
/// (`h × batch · batch × h`), `h` the first hidden width: the speed the training rows would
/// reach if a step were nothing but matmuls. `10 × steps` products per repetition (at least 100),
/// after `warmup` untimed ones; best of `repeats`.
fn matmul_benchmarks(config: &TrainBenchConfig) -> Result<Vec<Measurement>, BenchError> {
    let h = config
        .hidden
        .as_ref()
        .and_then(|h| h.first().copied())
        .unwrap_or(256);
    // REG's minibatch, the largest of the offline rows'.
    let b = config.batch_size.unwrap_or(512);
    let products = (10 * config.steps).max(100);
    let mut out = Vec::new();
    for (label, (m, k, n)) in [("forward", (b, h, h)), ("weight_grad", (h, b, h))] {
        let lhs = Tensor::rand(-1f32, 1f32, (m, k), &Device::Cpu).map_err(AlgoError::from)?;
        let rhs = Tensor::rand(-1f32, 1f32, (k, n), &Device::Cpu).map_err(AlgoError::from)?;
        let product = || lhs.matmul(&rhs).map_err(AlgoError::from);
        for _ in 0..config.warmup {
            product()?;
        }
        let gflop = 2.0 * (m * k * n * products) as f64 / 1e9;
        let best = best_rate(config.repeats, gflop, || {
            for _ in 0..products {
                product()?;
            }
            Ok(())
        })?;
        out.push(Measurement::new(
            "matmul",
            &[
                ("product", label.into()),
                ("shape", format!("{m}x{k}*{k}x{n}")),
                ("threads", rayon::current_num_threads().to_string()),
                ("products", products.to_string()),
                ("repeats", config.repeats.max(1).to_string()),
            ],
            best,
            "GFLOP/s",
        ));
    }
    Ok(out)
}
