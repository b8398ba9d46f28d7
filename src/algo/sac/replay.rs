//! The replay buffer of `reg sac`: a ring buffer of transitions with D4RL's per-row extras
//! (`timeouts`, `infos/qpos`, `infos/qvel`, `infos/action_log_probs`), written to and read
//! from `replay.hdf5` in D4RL's layout.

use crate::data::{DataError, Dataset, DatasetWriter, MetaValue, ReadOptions, Transitions};
use std::ops::Range;
use std::path::Path;

pub use crate::run::REPLAY_FILE;

/// One env step as the replay buffer stores it.
#[derive(Debug, Clone, Copy)]
pub struct ReplayRow<'a> {
    /// Observation before the step.
    pub obs: &'a [f64],
    /// The action taken.
    pub action: &'a [f64],
    /// Its reward.
    pub reward: f64,
    /// Observation after the step.
    pub next_obs: &'a [f64],
    /// A true termination (not at the time limit).
    pub terminal: bool,
    /// The step hit the time limit.
    pub timeout: bool,
    /// `qpos` before the step.
    pub qpos: &'a [f64],
    /// `qvel` before the step.
    pub qvel: &'a [f64],
    /// Log-probability of the action under the policy that chose it.
    pub log_prob: f64,
}

/// A ring buffer of transitions with D4RL's per-row extras. The learning columns are a
/// [`Transitions`] (so [`crate::algo::batch::Batch::gather`] samples it directly; `dones` is the
/// `terminals` flag); rows are stored in slots `0..capacity`, the oldest overwritten first.
#[derive(Debug, Clone)]
pub struct ReplayBuffer {
    /// Maximum rows held.
    pub capacity: usize,
    /// Observations, actions, rewards, next observations, dones (by slot).
    pub data: Transitions,
    /// `timeouts` (by slot).
    pub timeouts: Vec<bool>,
    /// `infos/qpos` (by slot), `nq` wide.
    pub qpos: Vec<f32>,
    /// `infos/qvel` (by slot), `nv` wide.
    pub qvel: Vec<f32>,
    /// `infos/action_log_probs` (by slot).
    pub log_probs: Vec<f32>,
    /// Width of `qpos`.
    pub nq: usize,
    /// Width of `qvel`.
    pub nv: usize,
    /// The slot the next row goes to.
    next: usize,
    /// Rows pushed since the run began (the env-step count).
    pub inserted: usize,
}

fn put(dst: &mut Vec<f32>, slot: usize, src: impl ExactSizeIterator<Item = f32>) {
    let w = src.len();
    if dst.len() == slot * w {
        dst.extend(src);
    } else {
        for (d, s) in dst[slot * w..(slot + 1) * w].iter_mut().zip(src) {
            *d = s;
        }
    }
}

/// `x` as f32 values.
pub(crate) fn f32s(x: &[f64]) -> impl ExactSizeIterator<Item = f32> + '_ {
    x.iter().map(|&v| v as f32)
}

impl ReplayBuffer {
    /// An empty buffer for these widths.
    pub fn new(
        capacity: usize,
        obs_dim: usize,
        act_dim: usize,
        nq: usize,
        nv: usize,
    ) -> ReplayBuffer {
        ReplayBuffer {
            capacity,
            data: Transitions {
                obs_dim,
                act_dim,
                ..Transitions::default()
            },
            timeouts: Vec::new(),
            qpos: Vec::new(),
            qvel: Vec::new(),
            log_probs: Vec::new(),
            nq,
            nv,
            next: 0,
            inserted: 0,
        }
    }

    /// Rows held.
    pub fn len(&self) -> usize {
        self.data.len()
    }

    /// True when empty.
    pub fn is_empty(&self) -> bool {
        self.data.is_empty()
    }

    /// Adds a row, overwriting the oldest one when full.
    pub fn push(&mut self, row: &ReplayRow<'_>) {
        let slot = self.next;
        let d = &mut self.data;
        put(&mut d.observations, slot, f32s(row.obs));
        put(&mut d.actions, slot, f32s(row.action));
        put(&mut d.rewards, slot, std::iter::once(row.reward as f32));
        put(&mut d.next_observations, slot, f32s(row.next_obs));
        let done = if row.terminal { 1.0 } else { 0.0 };
        put(&mut d.dones, slot, std::iter::once(done));
        put(&mut self.qpos, slot, f32s(row.qpos));
        put(&mut self.qvel, slot, f32s(row.qvel));
        put(
            &mut self.log_probs,
            slot,
            std::iter::once(row.log_prob as f32),
        );
        if self.timeouts.len() == slot {
            self.timeouts.push(row.timeout);
        } else {
            self.timeouts[slot] = row.timeout;
        }
        self.next = (slot + 1) % self.capacity;
        self.inserted += 1;
    }

    /// The slot ranges in insertion order (oldest first).
    fn segments(&self) -> [Range<usize>; 2] {
        if self.len() < self.capacity {
            [0..self.len(), 0..0]
        } else {
            [self.next..self.capacity, 0..self.next]
        }
    }

    /// Writes the buffer to `path` in D4RL's layout, oldest row first, through a temporary
    /// file renamed when complete. `metadata/steps` records [`ReplayBuffer::inserted`].
    pub fn write_hdf5(&self, path: &Path, meta: &[(&str, MetaValue)]) -> Result<(), DataError> {
        let (od, ad) = (self.data.obs_dim, self.data.act_dim);
        let mut w = DatasetWriter::create(path)?;
        crate::data::collect::add_rollout_columns(&mut w, od, ad, self.nq, self.nv)?;
        let d = &self.data;
        for r in self.segments() {
            if r.is_empty() {
                continue;
            }
            let rows = |v: &[f32], width: usize| v[r.start * width..r.end * width].to_vec();
            w.append_f32("observations", &rows(&d.observations, od))?;
            w.append_f32("next_observations", &rows(&d.next_observations, od))?;
            w.append_f32("actions", &rows(&d.actions, ad))?;
            w.append_f32("rewards", &rows(&d.rewards, 1))?;
            let terminals: Vec<bool> = d.dones[r.clone()].iter().map(|&x| x != 0.0).collect();
            w.append_bool("terminals", &terminals)?;
            w.append_bool("timeouts", &self.timeouts[r.clone()])?;
            w.append_f32("infos/qpos", &rows(&self.qpos, self.nq))?;
            w.append_f32("infos/qvel", &rows(&self.qvel, self.nv))?;
            w.append_f32("infos/action_log_probs", &rows(&self.log_probs, 1))?;
        }
        w.set_meta("metadata/steps", &MetaValue::Int(self.inserted as i64))?;
        for (k, v) in meta {
            w.set_meta(k, v)?;
        }
        w.finish()?;
        Ok(())
    }

    /// Reads a replay file written by [`ReplayBuffer::write_hdf5`] back, keeping the rows of
    /// env steps `< keep_steps` (a file written after the checkpoint holds a few more).
    pub fn read_hdf5(
        path: &Path,
        capacity: usize,
        keep_steps: usize,
        widths: (usize, usize, usize, usize),
    ) -> Result<ReplayBuffer, DataError> {
        let (obs_dim, act_dim, nq, nv) = widths;
        let d = Dataset::read(path, ReadOptions { infos: true })?;
        let invalid = |m: String| DataError::Invalid(format!("{}: {m}", path.display()));
        if (d.obs_dim, d.act_dim) != (obs_dim, act_dim) {
            return Err(invalid(format!(
                "observations/actions are {}/{} wide, the run needs {obs_dim}/{act_dim}",
                d.obs_dim, d.act_dim
            )));
        }
        let steps: usize = d
            .metadata
            .get("metadata/steps")
            .and_then(|s| s.trim().parse().ok())
            .ok_or_else(|| invalid("metadata/steps is missing: not a reg sac replay".into()))?;
        if steps < keep_steps {
            return Err(invalid(format!(
                "holds the replay of {steps} env steps, the checkpoint is at step {keep_steps}"
            )));
        }
        let table = |name: &str, width: usize| -> Result<&[f32], DataError> {
            match d.infos.get(name) {
                Some(t) if t.width == width => Ok(&t.data),
                _ => Err(invalid(format!(
                    "infos/{name} is missing or not {width} wide"
                ))),
            }
        };
        let (qpos, qvel, logp) = (
            table("qpos", nq)?,
            table("qvel", nv)?,
            table("action_log_probs", 1)?,
        );
        let next = d
            .next_observations
            .as_ref()
            .ok_or_else(|| invalid("next_observations is missing".into()))?;
        let timeouts = d
            .timeouts
            .as_ref()
            .ok_or_else(|| invalid("timeouts is missing".into()))?;
        // Rows of steps >= keep_steps are at the end; keep at most `capacity` before them.
        let extra = steps - keep_steps;
        if extra > d.len() {
            return Err(invalid(format!(
                "holds {} rows up to env step {steps}, fewer than the {extra} written after the checkpoint at step {keep_steps}",
                d.len()
            )));
        }
        let rows = (d.len() - extra).min(capacity);
        let start = d.len() - extra - rows;
        let mut buf = ReplayBuffer::new(capacity, obs_dim, act_dim, nq, nv);
        let f64s = |v: &[f32], i: usize, w: usize| -> Vec<f64> {
            v[i * w..(i + 1) * w].iter().map(|&x| x as f64).collect()
        };
        for i in start..start + rows {
            buf.push(&ReplayRow {
                obs: &f64s(&d.observations, i, obs_dim),
                action: &f64s(&d.actions, i, act_dim),
                reward: d.rewards[i] as f64,
                next_obs: &f64s(next, i, obs_dim),
                terminal: d.terminals[i],
                timeout: timeouts[i],
                qpos: &f64s(qpos, i, nq),
                qvel: &f64s(qvel, i, nv),
                log_prob: logp[i] as f64,
            });
        }
        buf.inserted = keep_steps;
        Ok(buf)
    }
}
