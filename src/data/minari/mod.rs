//! Minari's dataset layout (Farama's maintained successor of D4RL), read into the same
//! [`Dataset`](crate::data::Dataset) that a D4RL file gives and written from one.
//!
//! A Minari dataset is a folder `<dataset>/data/` holding `main_data.hdf5`, one group
//! `episode_<k>` per episode (`observations` with T + 1 rows, the last the state the
//! episode ended in; `actions`, `rewards`, `terminations`, `truncations` with T rows;
//! optional `infos/`), and `metadata.json` (the env's `env_spec`, the spaces, and optional
//! `ref_min_score` / `ref_max_score`; Minari before 0.5 kept these as attributes of the
//! HDF5 file's root instead).
//!
//! Episode k's rows become rows of the flat D4RL layout: `observations` = its first T
//! observations, `next_observations` = its last T, `terminals` = `terminations`, `timeouts`
//! = `truncations`, as stored (an episode whose last step carries neither flag still ends
//! there: its stored next observation is not the next row's, the rule D4RL's files follow).
//! `infos/<key>` arrays of T + 1 rows
//! (the reset's info, then each step's) give their first T rows: the state before each step,
//! as in the D4RL layout's `infos/qpos`.
//!
//! The two directions: `read.rs` ([`read()`]) and `write.rs` ([`write()`]).

mod read;
mod write;

pub use read::read;
pub use write::{prepare_output, write, WriteSpec};

use super::hdf5io::bad;
use super::DataError;
use crate::envs::locomotion::Robot;
use crate::envs::EnvKind;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The HDF5 file of a Minari dataset, inside its `data/` folder.
pub const MAIN_DATA: &str = "main_data.hdf5";
/// Minari's metadata file, beside [`MAIN_DATA`].
pub const METADATA: &str = "metadata.json";
/// The Minari version whose layout [`write()`] produces (its `minari_version` key).
pub const WRITTEN_VERSION: &str = "0.5.4";

/// Prefix of the Minari keys a [`Dataset`](crate::data::Dataset) read from Minari carries in its `metadata` map
/// (`minari/env_id`, `minari/ref_min_score`, ...), beside the D4RL-style `metadata/env`.
pub const META_PREFIX: &str = "minari/";

/// Where a path given as a dataset points in Minari's layout: the `main_data.hdf5`, and the
/// `metadata.json` beside it if there is one. `path` may name the dataset folder, its
/// `data/` folder or the HDF5 file; a folder without `data/main_data.hdf5` or
/// `main_data.hdf5` is not a Minari dataset (`None`), whatever its name.
pub fn locate(path: &Path) -> Option<(PathBuf, Option<PathBuf>)> {
    let main = if path.is_dir() {
        [path.join("data").join(MAIN_DATA), path.join(MAIN_DATA)]
            .into_iter()
            .find(|p| p.is_file())?
    } else {
        path.to_path_buf()
    };
    let meta = main.with_file_name(METADATA);
    Some((main.clone(), meta.is_file().then_some(meta)))
}

/// Whether an open HDF5 file is in Minari's layout: episode groups at its root and no
/// D4RL `observations` array. Decided by content, never by the file's name.
pub fn is_minari_file(f: &hdf5::File) -> bool {
    !f.link_exists("observations")
        && f.member_names()
            .map(|names| names.iter().any(|n| episode_id(n).is_some()))
            .unwrap_or(false)
}

fn episode_id(name: &str) -> Option<u64> {
    name.strip_prefix("episode_")?.parse().ok()
}

/// Where a dataset's metadata keeps Minari's reference scores: Minari's own keys, or the
/// `metadata/ref_*_score` that `reg dataset convert` keeps them in a D4RL file.
const REFERENCE_PREFIXES: [&str; 2] = ["minari/", "metadata/"];

/// Minari's reference scores of the dataset, when its metadata has both (checked by
/// [`check_reference_scores`] when the dataset was read).
pub fn reference_scores(metadata: &BTreeMap<String, String>) -> Option<(f64, f64)> {
    REFERENCE_PREFIXES.iter().find_map(|prefix| {
        let get = |k: &str| reference_value(metadata, &format!("{prefix}{k}"))?.ok();
        Some((get("ref_min_score")?, get("ref_max_score")?))
    })
}

/// A reference score's value: absent where the key is missing or null, else the number or
/// the text that is not one.
fn reference_value(metadata: &BTreeMap<String, String>, key: &str) -> Option<Result<f64, String>> {
    let text = metadata.get(key)?;
    if text == "null" || text == "None" {
        return None;
    }
    Some(text.parse::<f64>().map_err(|_| text.clone()))
}

/// Refuses reference scores that would normalize every score to ±inf or NaN, or upside
/// down: each present one must be a finite number, and `ref_max_score` above `ref_min_score`.
pub fn check_reference_scores(
    metadata: &BTreeMap<String, String>,
    file: &Path,
) -> Result<(), DataError> {
    for prefix in REFERENCE_PREFIXES {
        let mut values = [None, None];
        for (value, name) in values.iter_mut().zip(["ref_min_score", "ref_max_score"]) {
            let key = format!("{prefix}{name}");
            match reference_value(metadata, &key) {
                None => {}
                Some(Ok(v)) if v.is_finite() => *value = Some(v),
                Some(found) => {
                    let found = found.map_or_else(|text| format!("{text:?}"), |v| v.to_string());
                    return Err(bad(
                        file,
                        &key,
                        format!("expected a finite number, found {found}"),
                    ));
                }
            }
        }
        if let [Some(lo), Some(hi)] = values {
            if hi <= lo {
                return Err(bad(
                    file,
                    &format!("{prefix}ref_max_score"),
                    format!("is {hi}, not above ref_min_score {lo}: scores would not normalize"),
                ));
            }
        }
    }
    Ok(())
}

/// Gymnasium's id and entry point for an env, where Gymnasium has the same env: D4RL's
/// Hopper, Walker2d and HalfCheetah are its `-v4`, reg's `-v5` envs its `-v5`. D4RL's ant
/// and AntMaze have no Gymnasium twin (`None`).
pub fn gymnasium_spec(kind: EnvKind) -> Option<(String, String)> {
    let (id, module, class) = match kind {
        EnvKind::Locomotion(Robot::Hopper) => ("Hopper-v4", "hopper_v4", "HopperEnv"),
        EnvKind::Locomotion(Robot::Walker2d) => ("Walker2d-v4", "walker2d_v4", "Walker2dEnv"),
        EnvKind::Locomotion(Robot::HalfCheetah) => {
            ("HalfCheetah-v4", "half_cheetah_v4", "HalfCheetahEnv")
        }
        EnvKind::LocomotionV5(Robot::Hopper) => ("Hopper-v5", "hopper_v5", "HopperEnv"),
        EnvKind::LocomotionV5(Robot::Walker2d) => ("Walker2d-v5", "walker2d_v5", "Walker2dEnv"),
        EnvKind::LocomotionV5(Robot::HalfCheetah) => {
            ("HalfCheetah-v5", "half_cheetah_v5", "HalfCheetahEnv")
        }
        EnvKind::LocomotionV5(Robot::Ant) => ("Ant-v5", "ant_v5", "AntEnv"),
        _ => return None,
    };
    Some((
        id.to_string(),
        format!("gymnasium.envs.mujoco.{module}:{class}"),
    ))
}

fn h5(file: &Path, key: String) -> impl FnOnce(hdf5::Error) -> DataError + '_ {
    move |cause| DataError::Hdf5 {
        file: file.to_path_buf(),
        key: Some(key),
        cause,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn episode_names_are_read_by_number() {
        assert_eq!(episode_id("episode_12"), Some(12));
        assert_eq!(episode_id("episode_x"), None);
        assert_eq!(episode_id("observations"), None);
    }
}
