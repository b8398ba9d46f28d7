//! IQL's dataset preprocessing, which REG follows (docs/ALGORITHM.md, "Data"), in
//! one place: which rule applies is chosen from the env kind.
//!
//! - Locomotion: `r ← r · 1000 / (max episode return − min episode return)`.
//! - AntMaze: `r ← r − 1`.
//! - Both: actions clipped to `±(1 − 1e-5)` (so that `atanh` of a dataset action is finite).
//!   No observation normalization.

use super::{episode_returns, Transitions};
use crate::envs::EnvKind;
use serde::{Deserialize, Serialize};
use std::ops::Range;

/// IQL's action clip bound, `1 − 1e-5`.
pub const ACTION_CLIP: f32 = 1.0 - 1e-5;

/// Which preprocessing a dataset gets.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum Preprocessing {
    /// Gym-MuJoCo locomotion: reward scaling by the episode-return range.
    Locomotion,
    /// AntMaze: reward shift `r − 1`.
    AntMaze,
}

/// Which factor scales locomotion rewards (`reg train --reward-scale`, config.json's
/// `reward_scale`): IQL's rule on the file's own returns, D4RL's file's factor, or a number.
///
/// Table 2's α values assume D4RL's files, whose return ranges a generated file may not share
/// (the calibrated halfcheetah-medium-v2 spans 4,488-4,995 against D4RL's −310-5,309, so its
/// own rule scales by 11 times D4RL's): `d4rl` trains on the scale the paper's α was set for.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum RewardScale {
    /// `"file"` or `"d4rl"`.
    Rule(ScaleRule),
    /// Rewards multiplied by this factor.
    Factor(f64),
}

/// The named [`RewardScale`]s.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ScaleRule {
    /// `1000 / (max − min)` of this file's episode returns (IQL's rule; the default).
    File,
    /// The factor D4RL's file of the same name gets under that rule
    /// ([`super::d4rl::D4rlStats::reward_scale`]).
    D4rl,
}

impl Default for RewardScale {
    fn default() -> RewardScale {
        RewardScale::Rule(ScaleRule::File)
    }
}

impl RewardScale {
    /// Whether this is the default, the file's own rule.
    pub fn is_file(&self) -> bool {
        *self == RewardScale::default()
    }

    /// A factor must be a positive finite number.
    pub fn check(&self) -> Result<(), String> {
        match *self {
            RewardScale::Factor(f) if !(f.is_finite() && f > 0.0) => Err(format!(
                "reward_scale {f}: expected \"file\", \"d4rl\" or a positive number"
            )),
            _ => Ok(()),
        }
    }
}

impl std::fmt::Display for RewardScale {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            RewardScale::Rule(ScaleRule::File) => write!(f, "file"),
            RewardScale::Rule(ScaleRule::D4rl) => write!(f, "d4rl"),
            RewardScale::Factor(x) => write!(f, "{x}"),
        }
    }
}

impl std::str::FromStr for RewardScale {
    type Err = String;

    fn from_str(s: &str) -> Result<RewardScale, String> {
        let scale =
            match s {
                "file" => RewardScale::Rule(ScaleRule::File),
                "d4rl" => RewardScale::Rule(ScaleRule::D4rl),
                _ => RewardScale::Factor(s.parse().map_err(|_| {
                    format!("{s:?}: expected \"file\", \"d4rl\" or a positive number")
                })?),
            };
        scale.check()?;
        Ok(scale)
    }
}

/// What [`Preprocessing::apply`] did.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Report {
    /// Episodes found.
    pub episodes: usize,
    /// Smallest episode return before scaling.
    pub return_min: f64,
    /// Largest episode return before scaling.
    pub return_max: f64,
    /// The factor rewards were multiplied by (1 for AntMaze).
    pub reward_scale: f64,
    /// The shift added after scaling (−1 for AntMaze, 0 for locomotion).
    pub reward_shift: f64,
    /// Action entries the clip changed.
    pub actions_clipped: usize,
}

/// Why preprocessing could not be applied.
#[derive(Debug, thiserror::Error)]
pub enum PreprocessError {
    /// Reward scaling divides by the return range, which is zero here.
    #[error("every one of the {episodes} episodes has return {ret}: reward scaling 1000/(max - min) is undefined")]
    ZeroReturnRange {
        /// Episodes.
        episodes: usize,
        /// Their common return.
        ret: f64,
    },
}

impl Preprocessing {
    /// The rule for an env: AntMaze envs get the shift, everything else the scaling.
    pub fn for_env(kind: EnvKind) -> Preprocessing {
        if kind.name().starts_with("antmaze") {
            Preprocessing::AntMaze
        } else {
            Preprocessing::Locomotion
        }
    }

    /// Applies the rule in place. `episodes` are ranges of transition indices.
    pub fn apply(
        self,
        t: &mut Transitions,
        episodes: &[Range<usize>],
    ) -> Result<Report, PreprocessError> {
        let returns = episode_returns(&t.rewards, episodes);
        let return_min = returns.iter().cloned().fold(f64::INFINITY, f64::min);
        let return_max = returns.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
        let (reward_scale, reward_shift) = match self {
            Preprocessing::Locomotion => {
                let range = return_max - return_min;
                // NaN-safe: anything but a positive range is refused.
                if range.partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater) {
                    return Err(PreprocessError::ZeroReturnRange {
                        episodes: returns.len(),
                        ret: return_min,
                    });
                }
                (1000.0 / range, 0.0)
            }
            Preprocessing::AntMaze => (1.0, -1.0),
        };
        for r in &mut t.rewards {
            *r = (*r as f64 * reward_scale + reward_shift) as f32;
        }
        let mut actions_clipped = 0;
        for a in &mut t.actions {
            let c = a.clamp(-ACTION_CLIP, ACTION_CLIP);
            actions_clipped += usize::from(c != *a);
            *a = c;
        }
        Ok(Report {
            episodes: returns.len(),
            return_min,
            return_max,
            reward_scale,
            reward_shift,
            actions_clipped,
        })
    }
}
