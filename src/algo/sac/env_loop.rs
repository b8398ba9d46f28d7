//! The env side of a SAC run: the running episode stepped with given actions and recorded as
//! replay rows ([`Episode`]), and one iteration of the loop ([`SacLoop::step`]).

use super::config::SacConfig;
use super::learner::SacLearner;
use super::record::RecordChunk;
use super::replay::{f32s, ReplayBuffer, ReplayRow};
use super::update::SacStats;
use crate::algo::AlgoError;
use crate::envs::Env;
use candle_core::Device;

/// The env side of the loop: the running episode, stepped with given actions and recorded
/// as replay rows. `reg sac` and the rebuild of a replay from its action record
/// ([`super::rebuild_replay`]) both step the env only through it, so that both follow one rule.
pub struct Episode {
    env: Box<dyn Env>,
    obs: Vec<f64>,
    t: usize,
    ret: f64,
    max_steps: usize,
}

/// An episode that ended with a step: its return and length.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpisodeEnd {
    /// Undiscounted return.
    pub ret: f64,
    /// Steps.
    pub length: usize,
}

impl Episode {
    /// `env`, reset with `seed`.
    pub fn new(env: &str, seed: u64) -> Result<Episode, AlgoError> {
        let mut env = crate::envs::make(env)?;
        let obs = env.reset(Some(seed))?;
        let max_steps = env.max_steps();
        Ok(Episode {
            env,
            obs,
            t: 0,
            ret: 0.0,
            max_steps,
        })
    }

    /// Abandons the running episode and starts one reset with `seed`.
    pub fn restart(&mut self, seed: u64) -> Result<(), AlgoError> {
        self.begin(Some(seed))
    }

    /// Starts an episode: reset with `seed`, or from the env's own generator for `None`.
    fn begin(&mut self, seed: Option<u64>) -> Result<(), AlgoError> {
        self.obs = self.env.reset(seed)?;
        self.t = 0;
        self.ret = 0.0;
        Ok(())
    }

    /// An empty replay buffer of `capacity` rows for this env's widths.
    pub fn empty_replay(&self, capacity: usize) -> ReplayBuffer {
        let env = self.env.as_ref();
        let (nq, nv) = (env.qpos().len(), env.qvel().len());
        ReplayBuffer::new(capacity, env.obs_dim(), env.act_dim(), nq, nv)
    }

    /// The current observation.
    pub fn obs(&self) -> &[f64] {
        &self.obs
    }

    /// The env (for its dimensions).
    pub fn env(&self) -> &dyn Env {
        self.env.as_ref()
    }

    /// One env step with `action` rounded to f32 (the precision the replay and the action
    /// record keep, so that both replay exactly); the row goes to `replay` and `record`.
    /// At an episode's end (a termination or the time limit) the env is reset from its own
    /// generator and the finished episode is returned.
    pub fn step(
        &mut self,
        action: &[f64],
        log_prob: f64,
        replay: &mut ReplayBuffer,
        record: &mut RecordChunk,
    ) -> Result<Option<EpisodeEnd>, AlgoError> {
        let action: Vec<f64> = f32s(action).map(f64::from).collect();
        let (qpos, qvel) = (self.env.qpos().to_vec(), self.env.qvel().to_vec());
        let s = self.env.step(&action)?;
        self.t += 1;
        self.ret += s.reward;
        let timeout = self.t == self.max_steps;
        let terminal = !timeout && s.terminated;
        let row = ReplayRow {
            obs: &self.obs,
            action: &action,
            reward: s.reward,
            next_obs: &s.obs,
            terminal,
            timeout,
            qpos: &qpos,
            qvel: &qvel,
            log_prob,
        };
        replay.push(&row);
        record.push(&row);
        if terminal || timeout {
            let end = EpisodeEnd {
                ret: self.ret,
                length: self.t,
            };
            self.begin(None)?;
            return Ok(Some(end));
        }
        self.obs = s.obs;
        Ok(None)
    }
}

/// The learning loop's state: learner, replay buffer, running episode and the action
/// record of the current interval. [`SacLoop::step`] is one iteration of `reg sac`.
pub struct SacLoop {
    /// Networks, optimizers, RNG, env-step count.
    pub learner: SacLearner,
    /// The replay buffer.
    pub replay: ReplayBuffer,
    /// The running episode.
    pub episode: Episode,
    /// Actions since the last checkpoint.
    pub record: RecordChunk,
}

/// What one loop iteration did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoopStep {
    /// The episode that this step ended.
    pub episode_end: Option<EpisodeEnd>,
    /// The update's statistics (none during the warm-up).
    pub update: Option<SacStats>,
}

impl SacLoop {
    /// A fresh run of `config`: new networks, an empty buffer, the env reset with `seed`.
    pub fn fresh(config: SacConfig, device: Device) -> Result<SacLoop, AlgoError> {
        let episode = Episode::new(&config.env, config.seed)?;
        let (obs_dim, act_dim) = (episode.env().obs_dim(), episode.env().act_dim());
        let replay = episode.empty_replay(config.replay_size);
        let learner = SacLearner::new(config, obs_dim, act_dim, device)?;
        Ok(SacLoop {
            learner,
            replay,
            episode,
            record: RecordChunk::new(0, true, act_dim),
        })
    }

    /// One iteration: an action (uniform during the warm-up, else a policy sample), one env
    /// step into the buffer and the record, then one update once the warm-up is over.
    pub fn step(&mut self) -> Result<LoopStep, AlgoError> {
        let sample = self.learner.act(self.episode.obs())?;
        let episode_end = self.episode.step(
            &sample.action,
            sample.log_prob,
            &mut self.replay,
            &mut self.record,
        )?;
        self.learner.step += 1;
        let update = if self.learner.step > self.learner.config.warmup {
            Some(self.learner.update(&self.replay)?)
        } else {
            None
        };
        Ok(LoopStep {
            episode_end,
            update,
        })
    }
}
