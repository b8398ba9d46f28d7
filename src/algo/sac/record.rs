//! The action record of a `reg sac` run: each env step's action and its log-probability, in
//! chunk files `record/actions_<start>_<end>.safetensors`, one per interval between two
//! checkpoints.
//!
//! The physics is deterministic and the loop resets the env by fixed rules (seed `seed +
//! step` where a chunk starts with a restart, the env's own generator at an episode end), so
//! stepping the env through the recorded actions rebuilds the run's replay buffer row for
//! row: a run directory without `replay.hdf5` (tens of MB) can still be resumed and its
//! medium-replay dataset remade from a few MB of record. Each chunk stores the SHA-256 of
//! the replay rows it produced (observations, actions, rewards, flags, `qpos`, `qvel`), so a
//! rebuild that does not reproduce them (another MuJoCo build, say) is an error, never a
//! silently different buffer. The log-probabilities are stored, not derived, and the digest
//! does not cover them (chunks already written keep their format).

use super::replay::ReplayRow;
use crate::algo::checkpoint::{self, CheckpointFile};
use crate::algo::AlgoError;
use candle_core::{Device, Tensor};
use sha2::{Digest, Sha256};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// The record's folder inside a run directory.
pub use crate::run::RECORD_DIR;

/// The actions of one interval as the loop produces them, with the digest of their rows.
#[derive(Debug, Clone)]
pub struct RecordChunk {
    /// Env step of the first action.
    pub start: usize,
    /// The env was reset with seed `seed + start` before the first action (a fresh run, a
    /// resume), rather than continuing the running episode.
    pub restart: bool,
    /// Action width.
    pub act_dim: usize,
    /// `len × act_dim` actions, as the env executed them.
    pub actions: Vec<f32>,
    /// Their log-probabilities under the policy that chose them.
    pub log_probs: Vec<f32>,
    digest: Sha256,
}

impl RecordChunk {
    /// An empty chunk from env step `start`.
    pub fn new(start: usize, restart: bool, act_dim: usize) -> RecordChunk {
        RecordChunk {
            start,
            restart,
            act_dim,
            actions: Vec::new(),
            log_probs: Vec::new(),
            digest: Sha256::new(),
        }
    }

    /// Steps recorded.
    pub fn len(&self) -> usize {
        self.log_probs.len()
    }

    /// True when nothing is recorded.
    pub fn is_empty(&self) -> bool {
        self.log_probs.is_empty()
    }

    /// The env step after the last recorded one.
    pub fn end(&self) -> usize {
        self.start + self.len()
    }

    /// Records one env step: its action and log-probability, and the row's values (as the
    /// replay stores them, f32) into the digest.
    pub fn push(&mut self, row: &ReplayRow<'_>) {
        self.actions.extend(row.action.iter().map(|&a| a as f32));
        self.log_probs.push(row.log_prob as f32);
        let d = &mut self.digest;
        for part in [row.obs, row.action, row.next_obs, row.qpos, row.qvel] {
            for &v in part {
                d.update((v as f32).to_le_bytes());
            }
        }
        d.update((row.reward as f32).to_le_bytes());
        d.update([u8::from(row.terminal), u8::from(row.timeout)]);
    }

    /// Hex SHA-256 of the rows pushed so far.
    pub fn digest_hex(&self) -> String {
        hex(&self.digest.clone().finalize())
    }

    /// The chunk that continues this one (same episode, no restart).
    pub fn next(&self) -> RecordChunk {
        RecordChunk::new(self.end(), false, self.act_dim)
    }

    /// Writes the chunk to `run/record/actions_<start>_<end>.safetensors` atomically.
    pub fn write(&self, run: &Path, env: &str) -> Result<PathBuf, AlgoError> {
        let dir = run.join(RECORD_DIR);
        std::fs::create_dir_all(&dir).map_err(|source| AlgoError::Io {
            path: dir.clone(),
            source,
        })?;
        let path = dir.join(chunk_name(self.start, self.end()));
        let n = self.len();
        let tensors = vec![
            (
                "actions".to_string(),
                Tensor::from_slice(&self.actions, (n, self.act_dim), &Device::Cpu)?,
            ),
            (
                "action_log_probs".to_string(),
                Tensor::from_slice(&self.log_probs, n, &Device::Cpu)?,
            ),
        ];
        let meta = HashMap::from([
            ("kind".to_string(), "sac action record".to_string()),
            ("env".to_string(), env.to_string()),
            ("start".to_string(), self.start.to_string()),
            ("end".to_string(), self.end().to_string()),
            ("restart".to_string(), self.restart.to_string()),
            ("replay_sha256".to_string(), self.digest_hex()),
        ]);
        checkpoint::write_tensors(&path, &tensors, meta)?;
        Ok(path)
    }
}

fn chunk_name(start: usize, end: usize) -> String {
    format!("actions_{start:08}_{end:08}.safetensors")
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// A chunk read back from a run directory.
#[derive(Debug, Clone)]
pub struct StoredChunk {
    /// The file.
    pub path: PathBuf,
    /// First env step.
    pub start: usize,
    /// The env step after the last one.
    pub end: usize,
    /// See [`RecordChunk::restart`].
    pub restart: bool,
    /// `(end − start) × act_dim` actions.
    pub actions: Vec<f32>,
    /// `end − start` log-probabilities.
    pub log_probs: Vec<f32>,
    /// SHA-256 of the replay rows the chunk produced.
    pub replay_sha256: String,
}

fn record_err(path: &Path, message: String) -> AlgoError {
    AlgoError::RunDir {
        path: path.to_path_buf(),
        message,
    }
}

fn read_chunk(path: &Path, env: &str, act_dim: usize) -> Result<StoredChunk, AlgoError> {
    let file = CheckpointFile::open(path)?;
    let err = |m: String| record_err(path, m);
    if file.meta("kind")? != "sac action record" {
        return Err(err("not a reg sac action record".into()));
    }
    if file.meta("env")? != env {
        return Err(err(format!(
            "records env {}, the run trains on {env}",
            file.meta("env")?
        )));
    }
    let start: usize = file.parse("start")?;
    let end: usize = file.parse("end")?;
    let restart: bool = file.parse("restart")?;
    let (shape, actions) = file.tensor("actions")?;
    let (_, log_probs) = file.tensor("action_log_probs")?;
    let n = end.checked_sub(start).unwrap_or(usize::MAX);
    if shape != [n, act_dim] || log_probs.len() != n {
        return Err(err(format!(
            "holds actions of shape {shape:?} and {} log-probabilities for steps {start}..{end} of a {act_dim}-dimensional action",
            log_probs.len()
        )));
    }
    Ok(StoredChunk {
        path: path.to_path_buf(),
        start,
        end,
        restart,
        actions,
        log_probs,
        replay_sha256: file.meta("replay_sha256")?.to_string(),
    })
}

/// Every chunk of `run/record/` in step order, checked to cover env steps `0..up_to`
/// without a gap or overlap and to end exactly at `up_to` (chunks past it are skipped).
pub fn read_record(
    run: &Path,
    env: &str,
    act_dim: usize,
    up_to: usize,
) -> Result<Vec<StoredChunk>, AlgoError> {
    let dir = run.join(RECORD_DIR);
    let mut chunks = Vec::new();
    for path in chunk_files(&dir)? {
        let chunk = read_chunk(&path, env, act_dim)?;
        if chunk.end <= up_to {
            chunks.push(chunk);
        }
    }
    chunks.sort_by_key(|c| c.start);
    let mut covered = 0;
    for c in &chunks {
        if c.start != covered {
            return Err(record_err(
                &dir,
                format!(
                    "the record has no actions for env steps {covered}..{} (next chunk: {})",
                    c.start,
                    c.path.display()
                ),
            ));
        }
        covered = c.end;
    }
    if covered != up_to {
        return Err(record_err(
            &dir,
            format!("the record covers env steps 0..{covered}, the run needs 0..{up_to}"),
        ));
    }
    Ok(chunks)
}

/// The chunk files in `dir` (none when it does not exist).
fn chunk_files(dir: &Path) -> Result<Vec<PathBuf>, AlgoError> {
    let entries = match std::fs::read_dir(dir) {
        Ok(e) => e,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(source) => {
            return Err(AlgoError::Io {
                path: dir.to_path_buf(),
                source,
            })
        }
    };
    let mut files = Vec::new();
    for entry in entries.flatten() {
        let name = entry.file_name().to_string_lossy().into_owned();
        if name.starts_with("actions_") && name.ends_with(".safetensors") {
            files.push(entry.path());
        }
    }
    files.sort();
    Ok(files)
}

/// Removes the chunks that end after env step `step` (a run resumed from there records
/// them anew). A chunk that straddles `step` is an error: chunks end at checkpoints.
pub fn discard_from(run: &Path, step: usize) -> Result<(), AlgoError> {
    let dir = run.join(RECORD_DIR);
    for path in chunk_files(&dir)? {
        let name = path
            .file_stem()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        let bounds: Vec<usize> = name
            .trim_start_matches("actions_")
            .split('_')
            .filter_map(|p| p.parse().ok())
            .collect();
        let [start, end] = bounds[..] else {
            return Err(record_err(&path, "not named actions_<start>_<end>".into()));
        };
        if end <= step {
            continue;
        }
        if start < step {
            return Err(record_err(
                &path,
                format!("covers env steps {start}..{end}, across the resume point {step}"),
            ));
        }
        std::fs::remove_file(&path).map_err(|source| AlgoError::Io {
            path: path.clone(),
            source,
        })?;
    }
    Ok(())
}
