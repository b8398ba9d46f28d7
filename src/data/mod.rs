//! D4RL datasets: the HDF5 layout read and written, validation, `qlearning_dataset`
//! transitions, IQL's preprocessing, and native collection.
//!
//! - [`hdf5io`]: the on-disk layout (every variant D4RL ships), read and written.
//! - [`minari`]: Minari's layout (one group per episode), read into the same [`Dataset`]
//!   and written from one.
//! - [`Dataset`]: one file in memory (every array once, as f32), [`Dataset::validate`],
//!   [`Dataset::into_transitions`] (d4rl's `qlearning_dataset`), episode splitting, stitching.
//! - [`preprocess`]: IQL's reward scaling and action clipping, chosen from the env kind.
//! - [`collect`]: rolling a policy in a native env into a D4RL-layout file.
//! - [`Summary`] ([`Dataset::summary`]): what `reg dataset info` reports.
//! - [`load_training_data`]: all of the above in one call, for the trainer.

pub mod collect;
pub mod d4rl;
mod error;
mod hdf5_fd;
pub mod hdf5io;
pub mod minari;
pub mod preprocess;
mod summary;
mod target_lock;
mod training;

pub use error::DataError;
pub use hdf5io::{prepare_output, read, DatasetWriter, MetaValue, ReadOptions};
pub use preprocess::{Preprocessing, RewardScale, ScaleRule};
pub use summary::{GoalSummary, NormalizedReturns, Summary};
pub use training::{
    load_training_data, load_training_data_trusting, resolve_env, training_data_from,
    ScaleAgainstD4rl, TrainingData,
};

use crate::envs::EnvKind;
use std::collections::BTreeMap;
use std::ops::Range;
use std::path::{Path, PathBuf};

/// How far an action may lie outside [-1, 1] before the file is rejected (float rounding of
/// tanh outputs stays far below this).
pub const ACTION_TOLERANCE: f32 = 1e-3;

/// Transitions ready for training, as d4rl's `qlearning_dataset` makes them (row-major).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Transitions {
    /// Observation width.
    pub obs_dim: usize,
    /// Action width.
    pub act_dim: usize,
    /// `len × obs_dim`.
    pub observations: Vec<f32>,
    /// `len × act_dim`.
    pub actions: Vec<f32>,
    /// `len`.
    pub rewards: Vec<f32>,
    /// `len × obs_dim`: `observations[i + 1]` of the raw rows.
    pub next_observations: Vec<f32>,
    /// `len`: 1.0 where the transition ends in a true termination.
    pub dones: Vec<f32>,
}

impl Transitions {
    /// Number of transitions.
    pub fn len(&self) -> usize {
        self.rewards.len()
    }

    /// True when there are no transitions.
    pub fn is_empty(&self) -> bool {
        self.rewards.is_empty()
    }
}

/// A per-step array of `infos/` (qpos, qvel, action_log_probs, goal), row-major f32.
#[derive(Debug, Clone, PartialEq)]
pub struct Table {
    /// Entries per row (1 for a vector).
    pub width: usize,
    /// True for a `(N,)` array, false for `(N, width)`.
    pub one_d: bool,
    /// `N × width` values.
    pub data: Vec<f32>,
}

impl Table {
    /// The table of an HDF5 array of `shape` (N,) or (N, width) holding `data`.
    pub(crate) fn from_shape(data: Vec<f32>, shape: &[usize]) -> Table {
        Table {
            width: shape.get(1).copied().unwrap_or(1),
            one_d: shape.len() == 1,
            data,
        }
    }
}

/// One D4RL-layout file in memory: the raw rows, each array held once as f32.
#[derive(Debug, Clone, PartialEq)]
pub struct Dataset {
    /// Where it was read from (named in every error).
    pub path: PathBuf,
    /// Observation width.
    pub obs_dim: usize,
    /// Action width.
    pub act_dim: usize,
    /// `N × obs_dim`.
    pub observations: Vec<f32>,
    /// `N × act_dim`.
    pub actions: Vec<f32>,
    /// `N` (squeezed from `(N, 1)` when stored so).
    pub rewards: Vec<f32>,
    /// `N`: true MDP terminations (`terminals != 0`).
    pub terminals: Vec<bool>,
    /// `N`: time-limit truncations, when the file has them.
    pub timeouts: Option<Vec<bool>>,
    /// `N × obs_dim`, when the file has them (AntMaze files do not).
    pub next_observations: Option<Vec<f32>>,
    /// Every `infos/*` key the file has (loaded or not).
    pub info_keys: Vec<String>,
    /// `infos/*` arrays by name (`qpos`, …), loaded only with [`ReadOptions::infos`].
    pub infos: BTreeMap<String, Table>,
    /// `metadata/*` scalars by full key; arrays described by dtype and shape.
    pub metadata: BTreeMap<String, String>,
}

impl Dataset {
    /// What made the file when reg did, from the `metadata/reg_version` that `reg collect` and
    /// `reg make-dataset` write and the `metadata/recipe/kind` of the latter:
    /// `reg 0.1.0 make-dataset --kind medium`, `reg 0.1.0 collect`. `None` for a file without
    /// them (D4RL's own, or one another tool wrote).
    pub fn generated_by(&self) -> Option<String> {
        let version = self.metadata.get("metadata/reg_version")?;
        Some(match self.metadata.get("metadata/recipe/kind") {
            Some(kind) => format!("reg {version} make-dataset --kind {kind}"),
            None => format!("reg {version} collect"),
        })
    }

    /// Reads `file`: a D4RL-layout HDF5 file ([`hdf5io::read`]) or a Minari dataset (its
    /// folder, its `data/` folder or its `main_data.hdf5`: [`minari::read`]), told apart by
    /// content.
    pub fn read(file: &Path, opts: ReadOptions) -> Result<Dataset, DataError> {
        let d = if file.is_dir() {
            match minari::locate(file) {
                Some((main, meta)) => minari::read(&main, meta.as_deref(), opts)?,
                None => return Err(DataError::Invalid(format!(
                    "{}: is a folder; a dataset is a D4RL-layout .hdf5 file or a Minari dataset folder (one holding data/main_data.hdf5)",
                    file.display()
                ))),
            }
        } else if minari::is_minari_file(&hdf5io::open(file)?) {
            let meta = file.with_file_name(minari::METADATA);
            minari::read(file, meta.is_file().then_some(meta.as_path()), opts)?
        } else {
            hdf5io::read(file, opts)?
        };
        minari::check_reference_scores(&d.metadata, file)?;
        Ok(d)
    }

    /// Loads `infos/<name>` into [`Dataset::infos`] where the file has it and the read left
    /// it on disk, without reading the rest of the file again (`reg dataset info` needs an
    /// AntMaze file's qpos only once it knows the env). A Minari dataset is read again whole,
    /// its infos being per episode.
    pub fn load_info(&mut self, name: &str) -> Result<(), DataError> {
        let key = format!("infos/{name}");
        if self.infos.contains_key(name) || !self.info_keys.contains(&key) {
            return Ok(());
        }
        let table = if minari::is_minari_file(&hdf5io::open(&self.path)?) {
            Dataset::read(&self.path, ReadOptions { infos: true })?
                .infos
                .remove(name)
        } else {
            hdf5io::read_info(&self.path, name)?
        };
        if let Some(t) = table {
            let rows = t.data.len() / t.width.max(1);
            if rows != self.len() {
                return Err(DataError::Invalid(format!(
                    "{}: {key} has {rows} rows, the dataset read from it {}",
                    self.path.display(),
                    self.len()
                )));
            }
            self.infos.insert(name.to_string(), t);
        }
        Ok(())
    }

    /// Minari's `dataset_id`: a Minari dataset's own, or the one `reg dataset convert` kept
    /// in a D4RL file converted from one.
    pub fn minari_id(&self) -> Option<&str> {
        self.metadata
            .get("minari/dataset_id")
            .or_else(|| self.metadata.get("metadata/minari_dataset_id"))
            .map(String::as_str)
    }

    /// The returns that normalize this dataset's scores: Minari's `ref_min_score` and
    /// `ref_max_score` where its metadata has them, else D4RL's for its env.
    pub fn reference_returns(&self) -> Option<(f64, f64)> {
        minari::reference_scores(&self.metadata).or_else(|| {
            let r = crate::envs::score::reference_returns(self.env_kind()?.name()).ok()?;
            Some((r.min, r.max))
        })
    }

    /// Number of raw rows.
    pub fn len(&self) -> usize {
        self.rewards.len()
    }

    /// True when the file has no rows.
    pub fn is_empty(&self) -> bool {
        self.rewards.is_empty()
    }

    /// Whether row `i` is a timeout.
    pub fn timeout(&self, i: usize) -> bool {
        self.timeouts.as_ref().is_some_and(|t| t[i])
    }

    /// The environment this file belongs to: from its file name (`hopper-medium-v2.hdf5`)
    /// or else from `metadata/env`.
    pub fn env_kind(&self) -> Option<EnvKind> {
        let name = self.path.file_name()?.to_string_lossy().to_string();
        crate::envs::registry::resolve(&name)
            .ok()
            .or_else(|| crate::envs::registry::resolve(self.metadata.get("metadata/env")?).ok())
    }

    /// Content checks: every value finite, actions within [-1, 1] (± [`ACTION_TOLERANCE`]),
    /// and, given the env's `(name, obs_dim, act_dim)`, the widths match it.
    pub fn validate(&self, env: Option<(&str, usize, usize)>) -> Result<(), DataError> {
        if let Some((name, obs_dim, act_dim)) = env {
            for (key, got, expected) in [
                ("observations", self.obs_dim, obs_dim),
                ("actions", self.act_dim, act_dim),
            ] {
                if got != expected {
                    return Err(DataError::WidthMismatch {
                        file: self.path.clone(),
                        key: key.into(),
                        env: name.into(),
                        got,
                        expected,
                    });
                }
            }
        }
        let mut arrays: Vec<(&str, &[f32], usize)> = vec![
            ("observations", &self.observations, self.obs_dim),
            ("actions", &self.actions, self.act_dim),
            ("rewards", &self.rewards, 1),
        ];
        if let Some(next) = &self.next_observations {
            arrays.push(("next_observations", next, self.obs_dim));
        }
        for (key, data, width) in arrays {
            if let Some(pos) = data.iter().position(|x| !x.is_finite()) {
                return Err(DataError::NonFinite {
                    file: self.path.clone(),
                    key: key.into(),
                    row: pos / width.max(1),
                    column: pos % width.max(1),
                    value: data[pos],
                });
            }
        }
        let limit = 1.0 + ACTION_TOLERANCE;
        if let Some(pos) = self.actions.iter().position(|a| a.abs() > limit) {
            return Err(DataError::ActionOutOfRange {
                file: self.path.clone(),
                row: pos / self.act_dim.max(1),
                column: pos % self.act_dim.max(1),
                value: self.actions[pos],
            });
        }
        Ok(())
    }

    /// Indices of the rows `qlearning_dataset` keeps: every row but the last, less timeouts.
    fn kept(&self, i: usize) -> bool {
        i + 1 < self.len() && !self.timeout(i)
    }

    /// Whether the stored `next_observations[i]` disagrees with `observations[i + 1]`
    /// (an episode end the flags do not mark).
    fn next_mismatch(&self, i: usize, next_i: &[f32]) -> bool {
        let d = self.obs_dim;
        let following = &self.observations[(i + 1) * d..(i + 2) * d];
        let sq: f32 = next_i
            .iter()
            .zip(following)
            .map(|(a, b)| (a - b) * (a - b))
            .sum();
        sq.sqrt() > 1e-6
    }

    /// Episodes over the kept transitions (ranges of transition indices), by the rule of
    /// docs/ALGORITHM.md: an episode ends at a terminal, before a dropped timeout row, where the
    /// stored `next_observations[i]` differs from `observations[i + 1]` by more than 1e-6, and
    /// at the end. This equals IQL's split of d4rl's `qlearning_dataset` output.
    pub fn episodes(&self) -> Vec<Range<usize>> {
        let ends: Vec<bool> = (0..self.len())
            .filter(|&i| self.kept(i))
            .map(|i| self.ends_episode(i))
            .collect();
        ranges_from_ends(&ends)
    }

    fn ends_episode(&self, i: usize) -> bool {
        let d = self.obs_dim;
        self.terminals[i]
            || !self.kept(i + 1)
            || self
                .next_observations
                .as_ref()
                .is_some_and(|n| self.next_mismatch(i, &n[i * d..(i + 1) * d]))
    }

    /// d4rl's `qlearning_dataset` (`terminate_on_end=False`): for each row i but the last,
    /// skipping timeout rows, `(obs[i], act[i], r[i], obs[i + 1], terminals[i] != 0)`. The
    /// stored `next_observations` are not used (as in d4rl). Consumes the dataset and reuses
    /// its buffers, so the peak memory is the raw arrays plus at most one `N × obs_dim`
    /// buffer. Also returns the [`episodes`](Self::episodes).
    pub fn into_transitions(mut self) -> (Transitions, Vec<Range<usize>>) {
        let (d, a, n) = (self.obs_dim, self.act_dim, self.len());
        let stored = self.next_observations.take();
        let has_stored = stored.is_some();
        let mut next = stored.unwrap_or_else(|| vec![0.0; n * d]);
        let mut dones = Vec::with_capacity(n.saturating_sub(1));
        let mut ends = Vec::with_capacity(n.saturating_sub(1));
        let mut k = 0;
        for i in 0..n {
            if !self.kept(i) {
                continue;
            }
            // Row i's stored next obs is read before slot k <= i is overwritten.
            let mismatch = has_stored && self.next_mismatch(i, &next[i * d..(i + 1) * d]);
            ends.push(self.terminals[i] || !self.kept(i + 1) || mismatch);
            next[k * d..(k + 1) * d].copy_from_slice(&self.observations[(i + 1) * d..(i + 2) * d]);
            self.observations.copy_within(i * d..(i + 1) * d, k * d);
            self.actions.copy_within(i * a..(i + 1) * a, k * a);
            self.rewards[k] = self.rewards[i];
            dones.push(if self.terminals[i] { 1.0 } else { 0.0 });
            k += 1;
        }
        self.observations.truncate(k * d);
        self.actions.truncate(k * a);
        self.rewards.truncate(k);
        next.truncate(k * d);
        let t = Transitions {
            obs_dim: d,
            act_dim: a,
            observations: self.observations,
            actions: self.actions,
            rewards: self.rewards,
            next_observations: next,
            dones,
        };
        (t, ranges_from_ends(&ends))
    }

    /// D4RL's medium-expert stitching (`stitch_dataset.py`): `a` cut after its last
    /// terminal or timeout, then all of `b`. Keys present in only one file are dropped
    /// (`next_observations`, `infos/*`); a missing `timeouts` counts as all false.
    pub fn concat(a: &Dataset, b: &Dataset) -> Result<Dataset, DataError> {
        if a.obs_dim != b.obs_dim || a.act_dim != b.act_dim {
            return Err(DataError::Incompatible {
                a: a.path.clone(),
                b: b.path.clone(),
                detail: format!(
                    "observation/action widths {}/{} vs {}/{}",
                    a.obs_dim, a.act_dim, b.obs_dim, b.act_dim
                ),
            });
        }
        // Same widths are not the same robot (walker2d and halfcheetah are both 17/6).
        if let (Some(x), Some(y)) = (a.env_kind(), b.env_kind()) {
            if !x.same_env(y) {
                return Err(DataError::Incompatible {
                    a: a.path.clone(),
                    b: b.path.clone(),
                    detail: format!("the first is {} data, the second {}", x.name(), y.name()),
                });
            }
        }
        let cut = (0..a.len())
            .rev()
            .find(|&i| a.terminals[i] || a.timeout(i))
            .map_or(0, |i| i + 1);
        let join = |x: &[f32], y: &[f32], w: usize| [&x[..cut * w], y].concat();
        let join_flags = |x: &[bool], y: &[bool]| [&x[..cut], y].concat();
        let timeouts_a = a.timeouts.clone().unwrap_or_else(|| vec![false; a.len()]);
        let timeouts_b = b.timeouts.clone().unwrap_or_else(|| vec![false; b.len()]);
        let next = match (&a.next_observations, &b.next_observations) {
            (Some(x), Some(y)) => Some(join(x, y, a.obs_dim)),
            _ => None,
        };
        let mut infos = BTreeMap::new();
        for (name, ta) in &a.infos {
            if let Some(tb) = b.infos.get(name) {
                if ta.width == tb.width && ta.one_d == tb.one_d {
                    let data = join(&ta.data, &tb.data, ta.width);
                    infos.insert(name.clone(), Table { data, ..ta.clone() });
                }
            }
        }
        Ok(Dataset {
            path: a.path.clone(),
            obs_dim: a.obs_dim,
            act_dim: a.act_dim,
            observations: join(&a.observations, &b.observations, a.obs_dim),
            actions: join(&a.actions, &b.actions, a.act_dim),
            rewards: join(&a.rewards, &b.rewards, 1),
            terminals: join_flags(&a.terminals, &b.terminals),
            timeouts: Some(join_flags(&timeouts_a, &timeouts_b)),
            next_observations: next,
            info_keys: infos.keys().map(|k| format!("infos/{k}")).collect(),
            infos,
            metadata: BTreeMap::new(),
        })
    }
}

/// Episode ranges from per-transition "ends here" flags (the last always ends one).
fn ranges_from_ends(ends: &[bool]) -> Vec<Range<usize>> {
    let mut out = Vec::new();
    let mut start = 0;
    for (k, &end) in ends.iter().enumerate() {
        if end || k + 1 == ends.len() {
            out.push(start..k + 1);
            start = k + 1;
        }
    }
    out
}

/// Undiscounted return of each episode.
pub fn episode_returns(rewards: &[f32], episodes: &[Range<usize>]) -> Vec<f64> {
    episodes
        .iter()
        .map(|r| rewards[r.clone()].iter().map(|&x| x as f64).sum())
        .collect()
}
