//! `reg rollout`: random-policy episodes in a native env, returns printed.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use reg::envs;
use reg::policy::{Policy, RandomPolicy};

/// Arguments of `reg rollout`.
#[derive(clap::Args)]
pub struct Args {
    /// Environment or D4RL dataset name (hopper, walker2d-medium-v2, antmaze-umaze-v2, ...).
    #[arg(long)]
    env: String,
    /// Number of episodes.
    #[arg(long, default_value_t = 3)]
    episodes: usize,
    /// Seed of the first reset and of the actions.
    #[arg(long, allow_negative_numbers = true, value_parser = reg::cli::parse_seed, default_value_t = 0)]
    seed: u64,
}

/// Runs `reg rollout`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let max = reg::eval::MAX_EPISODES;
    anyhow::ensure!(
        (1..=max).contains(&args.episodes),
        "--episodes {} must lie in 1..={max}",
        args.episodes
    );
    let mut env = envs::make(&args.env)?;
    let policy = RandomPolicy::new(env.obs_dim(), env.act_dim());
    let mut rng = ChaCha8Rng::seed_from_u64(args.seed);
    for episode in 0..args.episodes {
        let seed = (episode == 0).then_some(args.seed);
        let mut obs = env.reset(seed)?;
        let (mut ret, mut len) = (0.0, 0);
        loop {
            let step = env.step(&policy.sample(&obs, &mut rng).action)?;
            ret += step.reward;
            len += 1;
            obs = step.obs;
            if step.terminated || step.truncated {
                break;
            }
        }
        println!(
            "{} episode {episode}: return {ret:.3}, length {len}",
            env.spec().name
        );
    }
    Ok(())
}
