//! D4RL normalized scores: `100 · (R − min) / (max − min)` for an undiscounted episode return
//! `R`, with the reference returns of `d4rl/infos.py` (spec: `environments.md` section 4).
//!
//! D4RL copies the `<env>-random-v0` references to every dataset of that env (all versions),
//! and gives every AntMaze dataset min 0 and max 1 (so the AntMaze score is the success
//! rate in percent). [`REFERENCE_RETURNS`] holds one row per env; [`covered_names`] lists the
//! dataset names each row covers.

use super::antmaze;
use super::registry::{close_matches, normalize_name, LOCOMOTION_DATASETS};

/// The reference returns of one D4RL env and all its datasets.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReferenceReturns {
    /// The env the row covers: `hopper`, `halfcheetah`, `walker2d`, `ant`, or `antmaze`
    /// (every AntMaze maze and dataset).
    pub env: &'static str,
    /// `REF_MIN_SCORE`: the return that normalizes to 0 (a random policy's).
    pub min: f64,
    /// `REF_MAX_SCORE`: the return that normalizes to 100 (an expert's).
    pub max: f64,
}

impl ReferenceReturns {
    /// `100 · (R − min) / (max − min)`.
    pub fn normalize(&self, ret: f64) -> f64 {
        100.0 * (ret - self.min) / (self.max - self.min)
    }

    /// The return whose normalized score is `score` (the inverse of [`normalize`](Self::normalize)).
    pub fn unnormalize(&self, score: f64) -> f64 {
        score / 100.0 * (self.max - self.min) + self.min
    }
}

/// D4RL's reference returns (`d4rl/infos.py`), one row per env.
pub const REFERENCE_RETURNS: [ReferenceReturns; 5] = [
    ReferenceReturns {
        env: "hopper",
        min: -20.272305,
        max: 3234.3,
    },
    ReferenceReturns {
        env: "halfcheetah",
        min: -280.178953,
        max: 12135.0,
    },
    ReferenceReturns {
        env: "walker2d",
        min: 1.629008,
        max: 4592.3,
    },
    ReferenceReturns {
        env: "ant",
        min: -325.6,
        max: 3879.7,
    },
    ReferenceReturns {
        env: "antmaze",
        min: 0.0,
        max: 1.0,
    },
];

/// A scoring error.
#[derive(Debug, thiserror::Error)]
pub enum ScoreError {
    /// A name with no D4RL reference returns.
    #[error("no D4RL reference returns for {name:?}{}", suggestion(.close))]
    Unknown {
        /// The name given.
        name: String,
        /// Covered names close to it.
        close: Vec<String>,
    },
    /// The return is NaN or infinite.
    #[error("return {0} is not a finite number")]
    NonFinite(f64),
}

fn suggestion(close: &[String]) -> String {
    if close.is_empty() {
        String::new()
    } else {
        format!("; did you mean {}?", close.join(", "))
    }
}

/// The (lower-case) names a row covers. Locomotion: the env, `<env>-<dataset>` and
/// `<env>-<dataset>-v{0,1,2}` for the six datasets (D4RL itself has no `full-replay-v0`;
/// the refs would be the same). AntMaze: every name `antmaze::known_names` lists.
pub fn covered_names(row: &ReferenceReturns) -> Vec<String> {
    if row.env == "antmaze" {
        return antmaze::known_names();
    }
    let mut names = vec![row.env.to_string()];
    for ds in LOCOMOTION_DATASETS {
        names.push(format!("{}-{ds}", row.env));
        for v in ["v0", "v1", "v2"] {
            names.push(format!("{}-{ds}-{v}", row.env));
        }
    }
    names
}

/// Every name with reference returns.
pub fn all_names() -> Vec<String> {
    REFERENCE_RETURNS.iter().flat_map(covered_names).collect()
}

/// The reference returns for an env or D4RL dataset name. Names are read as the env registry
/// reads them: case-insensitive, `_` as `-`, directories and `.hdf5` dropped, and D4RL's
/// AntMaze file names (`Ant_maze_big-maze_noisy_multistart_True_multigoal_False_sparse_fixed.hdf5`).
pub fn reference_returns(name: &str) -> Result<ReferenceReturns, ScoreError> {
    let normalized = normalize_name(name);
    let n = antmaze::d4rl_name_from_file(&normalized).unwrap_or(normalized);
    REFERENCE_RETURNS
        .iter()
        .find(|row| covered_names(row).contains(&n))
        .copied()
        .ok_or_else(|| ScoreError::Unknown {
            name: name.to_string(),
            close: close_matches(&n, &all_names()),
        })
}

/// D4RL's normalized score ×100 of an undiscounted episode return on `name`.
pub fn normalized_score(name: &str, ret: f64) -> Result<f64, ScoreError> {
    if !ret.is_finite() {
        return Err(ScoreError::NonFinite(ret));
    }
    Ok(reference_returns(name)?.normalize(ret))
}
