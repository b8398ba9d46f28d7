//! A [`Dataset`] written in Minari's layout ([`write`]).

use super::{h5, MAIN_DATA, METADATA, WRITTEN_VERSION};
use crate::data::hdf5io::{h5_err, io_err};
use crate::data::target_lock::TargetLock;
use crate::data::{DataError, Dataset};
use serde_json::{json, Value};
use std::path::Path;

/// Checks that a Minari dataset folder may be written at `out`: not the input itself, not an
/// existing path unless `force` (then it is replaced once the new one is complete), and its
/// parent folder created.
pub fn prepare_output(out: &Path, force: bool, input: &Path) -> Result<(), DataError> {
    let invalid = |m: &str| DataError::Invalid(format!("{}: {m}", out.display()));
    if out.exists() {
        let same = match (out.canonicalize(), input.canonicalize()) {
            (Ok(a), Ok(b)) => b.starts_with(&a),
            _ => false,
        };
        if same {
            return Err(invalid(
                "holds the input of this command; write the result elsewhere",
            ));
        }
        if !force {
            return Err(invalid("exists; pass --force to replace it"));
        }
    }
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(io_err(dir))?;
    }
    Ok(())
}

/// What [`write()`] puts in `metadata.json` besides the counts and spaces.
#[derive(Debug, Clone, PartialEq)]
pub struct WriteSpec {
    /// Minari's `dataset_id` (`namespace/name-vN`, e.g. `reg/hopper/medium-v0`).
    pub dataset_id: String,
    /// Gymnasium's env id (`Hopper-v4`) and entry point, when Gymnasium has the env; `None`
    /// writes a null `env_spec` (reg's own envs: D4RL's ant, AntMaze).
    pub gymnasium: Option<(String, String)>,
    /// reg's env name, kept in `reg_env` so that reg reads the env back whatever the spec.
    pub reg_env: String,
    /// Episode length limit of the env.
    pub max_episode_steps: usize,
    /// `ref_min_score`, `ref_max_score` (D4RL's references), when the env has them.
    pub reference: Option<(f64, f64)>,
    /// `algorithm_name`.
    pub algorithm: String,
}

/// Writes `d` as a Minari dataset folder `out` (`out/data/main_data.hdf5` and
/// `out/data/metadata.json`), through `out.partial` renamed when complete. Episodes are cut
/// where `terminals` or `timeouts` is set, or where the stored `next_observations` leave
/// the next row (and at the end); each needs the state it ended in, so a file without
/// `next_observations` (D4RL's AntMaze files) cannot be written. Arrays are written as they
/// are held (float32); rewards as float64 and flags as bool, as Minari writes them.
pub fn write(out: &Path, d: &Dataset, spec: &WriteSpec) -> Result<usize, DataError> {
    let Some(next) = &d.next_observations else {
        return Err(DataError::Invalid(format!(
            "{}: has no next_observations; Minari's layout stores the state each episode ended in, which this file does not hold",
            d.path.display()
        )));
    };
    let tmp = out.with_file_name(format!(
        "{}.partial",
        out.file_name()
            .map(|n| n.to_string_lossy())
            .unwrap_or_default()
    ));
    // Held to the end: a second writer of `out` would remove this one's folder.
    let _lock = TargetLock::take(out, &tmp)?;
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp).map_err(io_err(&tmp))?;
    }
    let data_dir = tmp.join("data");
    std::fs::create_dir_all(&data_dir).map_err(io_err(&data_dir))?;
    let written = write_into(&data_dir, d, next, spec);
    let episodes = match written {
        Ok(n) => n,
        Err(e) => {
            let _ = std::fs::remove_dir_all(&tmp);
            return Err(e);
        }
    };
    if out.exists() {
        // prepare_output allowed a replacement (--force): the old one goes once the new is
        // complete.
        let removed = if out.is_dir() {
            std::fs::remove_dir_all(out)
        } else {
            std::fs::remove_file(out)
        };
        removed.map_err(io_err(out))?;
    }
    std::fs::rename(&tmp, out).map_err(io_err(out))?;
    Ok(episodes)
}

fn write_into(
    data_dir: &Path,
    d: &Dataset,
    next: &[f32],
    spec: &WriteSpec,
) -> Result<usize, DataError> {
    let main = data_dir.join(MAIN_DATA);
    let f = hdf5::File::create(&main).map_err(h5_err(&main, "/"))?;
    let (w, a) = (d.obs_dim, d.act_dim);
    let ends = episode_ends(d, next);
    let mut start = 0;
    for (k, &end) in ends.iter().enumerate() {
        let name = format!("episode_{k}");
        let g = f.create_group(&name).map_err(h5_err(&main, &name))?;
        let t = end + 1 - start;
        let mut obs = d.observations[start * w..(end + 1) * w].to_vec();
        obs.extend_from_slice(&next[end * w..(end + 1) * w]);
        let rewards: Vec<f64> = d.rewards[start..=end].iter().map(|&r| r as f64).collect();
        let truncations: Vec<bool> = (start..=end).map(|i| d.timeout(i)).collect();
        let key = |k: &str| format!("{name}/{k}");
        let matrix = |rows: usize, width: usize, values: &[f32]| {
            ndarray::Array2::from_shape_vec((rows, width), values.to_vec())
        };
        let put2 = |k: &str, rows: usize, width: usize, values: &[f32]| {
            let arr = matrix(rows, width, values)
                .map_err(|e| DataError::Invalid(format!("{}: {e}", key(k))))?;
            g.new_dataset_builder()
                .with_data(&arr)
                .create(k)
                .map(|_| ())
                .map_err(h5(&main, key(k)))
        };
        put2("observations", t + 1, w, &obs)?;
        put2("actions", t, a, &d.actions[start * a..(end + 1) * a])?;
        g.new_dataset_builder()
            .with_data(&rewards)
            .create("rewards")
            .map_err(h5(&main, key("rewards")))?;
        g.new_dataset_builder()
            .with_data(&d.terminals[start..=end])
            .create("terminations")
            .map_err(h5(&main, key("terminations")))?;
        g.new_dataset_builder()
            .with_data(&truncations)
            .create("truncations")
            .map_err(h5(&main, key("truncations")))?;
        let infos = g.create_group("infos").map_err(h5(&main, key("infos")))?;
        for (info, table) in &d.infos {
            let rows = &table.data[start * table.width..(end + 1) * table.width];
            let made = if table.one_d {
                infos
                    .new_dataset_builder()
                    .with_data(rows)
                    .create(info.as_str())
            } else {
                let arr = matrix(t, table.width, rows)
                    .map_err(|e| DataError::Invalid(format!("{}: {e}", key(info))))?;
                infos
                    .new_dataset_builder()
                    .with_data(&arr)
                    .create(info.as_str())
            };
            made.map_err(h5(&main, key(&format!("infos/{info}"))))?;
        }
        for (attr, value) in [("id", k as i64), ("total_steps", t as i64)] {
            g.new_attr::<i64>()
                .create(attr)
                .and_then(|at| at.write_scalar(&value))
                .map_err(h5(&main, key(attr)))?;
        }
        start = end + 1;
    }
    f.close().map_err(h5_err(&main, "/"))?;
    let meta = metadata_json(d, spec, ends.len());
    let path = data_dir.join(METADATA);
    let text = serde_json::to_string(&meta).map_err(|e| DataError::Invalid(e.to_string()))?;
    std::fs::write(&path, text).map_err(io_err(&path))?;
    Ok(ends.len())
}

/// The last row of each episode: a terminal or timeout, a row whose stored next
/// observation is not the next row's, and the file's last row.
fn episode_ends(d: &Dataset, next: &[f32]) -> Vec<usize> {
    let w = d.obs_dim;
    (0..d.len())
        .filter(|&i| {
            i + 1 == d.len()
                || d.terminals[i]
                || d.timeout(i)
                || next[i * w..(i + 1) * w] != d.observations[(i + 1) * w..(i + 2) * w]
        })
        .collect()
}

fn box_space(width: usize, low: f64, high: f64) -> String {
    // Minari serialises spaces as JSON strings; infinities as JSON's non-standard Infinity,
    // which Python's json module reads.
    let bound = |x: f64| {
        if x.is_infinite() {
            if x > 0.0 { "Infinity" } else { "-Infinity" }.to_string()
        } else {
            format!("{x:?}")
        }
    };
    let list = |x: f64| vec![bound(x); width].join(", ");
    format!(
        r#"{{"type": "Box", "dtype": "float32", "shape": [{width}], "low": [{}], "high": [{}]}}"#,
        list(low),
        list(high)
    )
}

fn metadata_json(d: &Dataset, spec: &WriteSpec, episodes: usize) -> Value {
    let env_spec = spec.gymnasium.as_ref().map(|(id, entry)| {
        json!({
            "id": id, "entry_point": entry, "reward_threshold": null, "nondeterministic": false,
            "max_episode_steps": spec.max_episode_steps, "order_enforce": true,
            "disable_env_checker": false, "kwargs": {}, "additional_wrappers": [],
            "vector_entry_point": null
        })
        .to_string()
    });
    let mut m = json!({
        "total_episodes": episodes,
        "total_steps": d.len(),
        "data_format": "hdf5",
        "observation_space": box_space(d.obs_dim, f64::NEG_INFINITY, f64::INFINITY),
        "action_space": box_space(d.act_dim, -1.0, 1.0),
        "env_spec": env_spec,
        "dataset_id": spec.dataset_id,
        "algorithm_name": spec.algorithm,
        "minari_version": WRITTEN_VERSION,
        "reg_env": spec.reg_env,
        "reg_version": env!("CARGO_PKG_VERSION"),
    });
    if let Some((lo, hi)) = spec.reference {
        m["ref_min_score"] = json!(lo);
        m["ref_max_score"] = json!(hi);
        m["num_episodes_average_score"] = json!(100);
    }
    m
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn boxes_serialise_as_minari_writes_them() {
        assert_eq!(
            box_space(2, -1.0, 1.0),
            r#"{"type": "Box", "dtype": "float32", "shape": [2], "low": [-1.0, -1.0], "high": [1.0, 1.0]}"#
        );
        assert!(box_space(1, f64::NEG_INFINITY, f64::INFINITY).contains("[-Infinity]"));
    }
}
