//! A run directory, as `reg train` and `reg sac` write it and everything else reads it: the
//! names of its files ([`RunDir`]), its lock ([`lock`]), starting and resuming in it, its
//! JSONL log ([`log`]: written by [`log::JsonlLog`], read by [`log::read`]) and the loops'
//! progress readout ([`progress`]). Nothing here knows an algorithm.
//!
//! ```text
//! <out>/config.json              every setting of the run
//! <out>/log.jsonl                one JSON object per line: train intervals, evals, episodes
//! <out>/ckpt_<step>.safetensors  checkpoints; final.safetensors at the end
//! <out>/.lock                    held by the process that runs in it (its PID inside)
//! <out>/dataset.json             reg train runs: the file trained on, and whether reg made it
//! <out>/probes.jsonl             reg sac runs: make-dataset's probe cache
//! <out>/summary.json, train.log  reg sweep's runs: the summary and the captured output
//! ```

pub mod lock;
pub mod log;
pub mod progress;

pub use lock::RunLock;

use serde::{Deserialize, Serialize};
use serde_json::Value;
use std::path::{Path, PathBuf};

/// A run directory that cannot be used as asked, or a file in it that cannot be accessed.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// A file could not be read or written (the OS error is the `source`).
    #[error("cannot access {path}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        source: std::io::Error,
    },
    /// The directory is not in the expected state.
    #[error("{path}: {message}")]
    State {
        /// The directory.
        path: PathBuf,
        /// What is wrong, and what to do.
        message: String,
    },
}

pub(crate) fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> RunError + '_ {
    move |source| RunError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Name of the JSONL log in a run directory.
pub const LOG_FILE: &str = "log.jsonl";
/// Name of the settings file.
pub const CONFIG_FILE: &str = "config.json";
/// Name of the checkpoint written at the end of a run.
pub const FINAL_CHECKPOINT: &str = "final.safetensors";
/// The probe cache of a SAC run directory (`reg make-dataset` writes it; a fresh start or a
/// resume from an earlier step truncates it): one JSON line per probed checkpoint.
pub const PROBES_FILE: &str = "probes.jsonl";
/// What a `reg train` run was trained on ([`DatasetNote`], rewritten at every start).
pub const DATASET_FILE: &str = "dataset.json";
/// `reg sweep`'s summary of a finished run.
pub const SUMMARY_FILE: &str = "summary.json";
/// `reg sweep`'s capture of a run's stdout and stderr.
pub const OUTPUT_FILE: &str = "train.log";

/// Where a dataset file came from, as its own keys say.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct DataOrigin {
    /// The file, as given to `reg train --dataset`.
    pub path: String,
    /// What made it, when reg did (`reg 0.1.0 make-dataset --kind medium`, `reg 0.1.0
    /// collect`: from its `metadata/reg_version` and `metadata/recipe/kind`); `None` for a
    /// file reg did not write, such as one of D4RL's own.
    pub generated_by: Option<String>,
}

/// `dataset.json`: the data a run was trained on, so that its figures and readers can say
/// whether it was one of D4RL's files or a generated one.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct DatasetNote {
    /// The file and what made it.
    #[serde(flatten)]
    pub origin: DataOrigin,
    /// Transitions trained on (after preprocessing).
    pub transitions: usize,
    /// Their SHA-256, as every checkpoint of the run records it.
    pub transitions_sha256: String,
}

/// The files of one run directory, by what they are.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunDir {
    path: PathBuf,
}

impl RunDir {
    /// The run directory at `path` (nothing is read or created).
    pub fn new(path: impl Into<PathBuf>) -> RunDir {
        RunDir { path: path.into() }
    }

    /// The directory itself.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// `config.json`.
    pub fn config(&self) -> PathBuf {
        self.path.join(CONFIG_FILE)
    }

    /// `log.jsonl`.
    pub fn log(&self) -> PathBuf {
        self.path.join(LOG_FILE)
    }

    /// `probes.jsonl`.
    pub fn probes(&self) -> PathBuf {
        self.path.join(PROBES_FILE)
    }

    /// `dataset.json`.
    pub fn dataset_note(&self) -> PathBuf {
        self.path.join(DATASET_FILE)
    }

    /// The run's [`DatasetNote`]; `None` for a run without one (written before the note
    /// existed, or a `reg sac` run).
    pub fn read_dataset_note(&self) -> Result<Option<DatasetNote>, RunError> {
        let path = self.dataset_note();
        let text = match std::fs::read_to_string(&path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(source) => return Err(RunError::Io { path, source }),
        };
        serde_json::from_str(&text)
            .map(Some)
            .map_err(|e| RunError::State {
                path,
                message: format!("not a dataset note: {e}"),
            })
    }

    /// `summary.json`.
    pub fn summary(&self) -> PathBuf {
        self.path.join(SUMMARY_FILE)
    }

    /// `train.log`.
    pub fn output(&self) -> PathBuf {
        self.path.join(OUTPUT_FILE)
    }

    /// `final.safetensors`.
    pub fn final_checkpoint(&self) -> PathBuf {
        self.path.join(FINAL_CHECKPOINT)
    }

    /// The checkpoint written after `step` updates (env steps for `reg sac`).
    pub fn checkpoint(&self, step: usize) -> PathBuf {
        self.path.join(format!("ckpt_{step}.safetensors"))
    }

    /// The newest checkpoint (`final.safetensors` first, else the highest
    /// `ckpt_<step>.safetensors`), if any.
    pub fn latest_checkpoint(&self) -> Result<Option<PathBuf>, RunError> {
        let fin = self.final_checkpoint();
        if fin.is_file() {
            return Ok(Some(fin));
        }
        let entries = match std::fs::read_dir(&self.path) {
            Ok(e) => e,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(source) => {
                return Err(RunError::Io {
                    path: self.path.clone(),
                    source,
                })
            }
        };
        let mut best: Option<(usize, PathBuf)> = None;
        for entry in entries.flatten() {
            let name = entry.file_name().to_string_lossy().into_owned();
            if let Some(step) = checkpoint_step(&name) {
                if best.as_ref().is_none_or(|(b, _)| step > *b) {
                    best = Some((step, entry.path()));
                }
            }
        }
        Ok(best.map(|(_, p)| p))
    }

    /// Creates the directory, refuses one holding files that are not a run's (a fresh run),
    /// takes its lock (held until the returned guard drops), removes temporary files an
    /// interrupted run left, and says where a run in it starts:
    /// `Some(checkpoint)` to resume from (only with `resume`), `None` for a fresh run (a stale
    /// `log.jsonl` is then removed). A fresh run refuses a directory that already holds a
    /// checkpoint or a log.
    pub fn start(&self, resume: bool) -> Result<(Option<PathBuf>, RunLock), RunError> {
        let out = &self.path;
        if out.exists() && !out.is_dir() {
            return Err(RunError::State {
                path: out.to_path_buf(),
                message: "is a file, not a run directory: --out names a directory (it is created)"
                    .into(),
            });
        }
        std::fs::create_dir_all(out).map_err(io_err(out))?;
        // Before the lock, whose file would be left in a directory that is not a run's.
        if !resume {
            self.refuse_foreign_entries()?;
        }
        let lock = lock::lock(out)?;
        self.remove_stale_temporaries()?;
        Ok((self.start_point(resume)?, lock))
    }

    /// A fresh run starts only in a directory holding nothing but a run's own files (a
    /// sweep writes `train.log` before it starts one): its `config.json` and `dataset.json`
    /// would replace another tool's, and its start removes the `.tmp` files it finds.
    fn refuse_foreign_entries(&self) -> Result<(), RunError> {
        let entries = std::fs::read_dir(&self.path).map_err(io_err(&self.path))?;
        let mut foreign: Vec<String> = entries
            .flatten()
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .filter(|name| !is_run_entry(name))
            .collect();
        if foreign.is_empty() {
            return Ok(());
        }
        foreign.sort();
        let more = foreign.len().saturating_sub(5);
        foreign.truncate(5);
        Err(RunError::State {
            path: self.path.clone(),
            message: format!(
                "holds files that are not a run's ({}{}): a run starts in a new or empty directory; choose another --out",
                foreign.join(", "),
                if more > 0 { format!(" and {more} more") } else { String::new() }
            ),
        })
    }

    fn start_point(&self, resume: bool) -> Result<Option<PathBuf>, RunError> {
        let log_path = self.log();
        match self.latest_checkpoint()? {
            Some(path) if resume => Ok(Some(path)),
            Some(path) => Err(RunError::State {
                path: self.path.clone(),
                message: format!(
                    "already holds a run ({}); pass --resume to continue it or choose another --out",
                    path.display()
                ),
            }),
            None => {
                if !resume && log_path.exists() {
                    return Err(RunError::State {
                        path: self.path.clone(),
                        message: "already holds a log.jsonl but no checkpoint (a run that stopped before its first one): pass --resume to start it over in place, or choose another --out".into(),
                    });
                }
                std::fs::remove_file(&log_path).ok();
                Ok(None)
            }
        }
    }

    /// Removes the temporary files an interrupted write left in the directory and its
    /// `record/`: `.<name>.tmp` (checkpoints, logs, record chunks) and the replay buffer's
    /// `replay.hdf5.partial` (and its writer's `.partial.lock`).
    fn remove_stale_temporaries(&self) -> Result<(), RunError> {
        for dir in [self.path.clone(), self.path.join(RECORD_DIR)] {
            let Ok(entries) = std::fs::read_dir(&dir) else {
                continue;
            };
            for entry in entries.flatten() {
                let name = entry.file_name().to_string_lossy().into_owned();
                if (name.starts_with('.') && name.ends_with(".tmp")) || is_replay_partial(&name) {
                    std::fs::remove_file(entry.path()).map_err(io_err(&entry.path()))?;
                }
            }
        }
        Ok(())
    }

    /// Keeps the lines of `log.jsonl` of steps `<= step` (a resumed run rewrites what
    /// follows).
    pub fn truncate_log(&self, step: usize) -> Result<(), RunError> {
        log::truncate_jsonl(&self.log(), step)
    }

    /// Writes `config` as pretty JSON to `config.json` atomically.
    pub fn write_config<T: Serialize>(&self, config: &T) -> Result<(), RunError> {
        write_json(&self.config(), config)
    }

    /// Writes `note` to `dataset.json` atomically.
    pub fn write_dataset_note(&self, note: &DatasetNote) -> Result<(), RunError> {
        write_json(&self.dataset_note(), note)
    }
}

fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<(), RunError> {
    let json = serde_json::to_string_pretty(value).map_err(|e| RunError::State {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    write_atomic(path, json.as_bytes())
}

/// The folder of a SAC run's action record (its replay buffer rebuilds from it).
pub const RECORD_DIR: &str = "record";
/// A `reg sac` run's replay buffer (rebuilt from `record/` where missing).
pub const REPLAY_FILE: &str = "replay.hdf5";

/// Whether `name` is one a run directory's writers use: its files, checkpoints, lock,
/// `record/`, replay buffer and their temporaries.
fn is_run_entry(name: &str) -> bool {
    let own = |n: &str| {
        [
            CONFIG_FILE,
            LOG_FILE,
            FINAL_CHECKPOINT,
            PROBES_FILE,
            DATASET_FILE,
            SUMMARY_FILE,
            OUTPUT_FILE,
            lock::LOCK_FILE,
            RECORD_DIR,
            REPLAY_FILE,
        ]
        .contains(&n)
            || checkpoint_step(n).is_some()
    };
    let temporary = name
        .strip_prefix('.')
        .and_then(|n| n.strip_suffix(".tmp"))
        .is_some_and(own);
    own(name) || temporary || is_replay_partial(name)
}

/// Whether `name` is the replay buffer's file in writing or its writer's lock
/// (`replay.hdf5.partial`, `replay.hdf5.partial.lock`).
fn is_replay_partial(name: &str) -> bool {
    [".partial", ".partial.lock"]
        .iter()
        .any(|suffix| name.strip_suffix(suffix) == Some(REPLAY_FILE))
}

/// The step of a checkpoint file name `ckpt_<step>.safetensors`.
pub fn checkpoint_step(file_name: &str) -> Option<usize> {
    file_name
        .strip_prefix("ckpt_")
        .and_then(|s| s.strip_suffix(".safetensors"))
        .and_then(|s| s.parse::<usize>().ok())
}

/// The `config.json` keys in which `a` and `b` differ, except those in `ignore`.
pub fn config_diff<T: Serialize>(a: &T, b: &T, ignore: &[&str]) -> Vec<String> {
    let (Ok(Value::Object(a)), Ok(Value::Object(b))) =
        (serde_json::to_value(a), serde_json::to_value(b))
    else {
        return vec!["<unserializable>".into()];
    };
    a.iter()
        .filter(|(k, v)| !ignore.contains(&k.as_str()) && b.get(*k) != Some(v))
        .map(|(k, v)| {
            format!(
                "{k} (checkpoint {v}, now {})",
                b.get(k).unwrap_or(&Value::Null)
            )
        })
        .collect()
}

/// Writes `bytes` to `path` through a temporary sibling file and a rename, so that a reader
/// (or a crash) never sees half a file.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), RunError> {
    use std::io::Write;
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    // A name of its own for each write: two writers of one file (two sweeps of a spec ending
    // together, both writing its summary) would otherwise rename each other's file away.
    static WRITES: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let n = WRITES.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let tmp = path.with_file_name(format!(".{name}.{}-{n}.tmp", std::process::id()));
    let written = (|| {
        let mut f = std::fs::File::create(&tmp).map_err(io_err(&tmp))?;
        f.write_all(bytes).map_err(io_err(&tmp))?;
        f.sync_all().map_err(io_err(&tmp))?;
        drop(f);
        std::fs::rename(&tmp, path).map_err(io_err(path))
    })();
    if written.is_err() {
        // A full disk must not stay full of our half-written file.
        let _ = std::fs::remove_file(&tmp);
    }
    written
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn a_fresh_run_refuses_a_run_dir_and_resume_finds_the_newest_checkpoint() {
        let dir = tempfile::tempdir().unwrap();
        let run = RunDir::new(dir.path().join("run"));
        assert_eq!(run.start(false).unwrap().0, None);
        std::fs::write(run.log(), "{}\n").unwrap();
        let err = run.start(false).unwrap_err().to_string();
        assert!(err.contains("already holds a log.jsonl"), "{err}");
        // --resume without a checkpoint starts afresh and drops the stale log.
        assert_eq!(run.start(true).unwrap().0, None);
        assert!(!run.log().exists());
        for step in [5, 20, 10] {
            std::fs::write(run.checkpoint(step), b"").unwrap();
        }
        assert_eq!(run.start(true).unwrap().0, Some(run.checkpoint(20)));
        let err = run.start(false).unwrap_err().to_string();
        assert!(err.contains("already holds a run"), "{err}");
        // While one holder keeps the lock, nobody else starts in the directory.
        let held = lock::lock(run.path()).unwrap();
        let err = run.start(true).unwrap_err().to_string();
        assert!(
            err.contains(&format!("PID {}", std::process::id())),
            "{err}"
        );
        drop(held);
        assert!(run.start(true).is_ok());
        // final.safetensors outranks every ckpt_<step>.
        std::fs::write(run.final_checkpoint(), b"").unwrap();
        assert_eq!(
            run.latest_checkpoint().unwrap(),
            Some(run.final_checkpoint())
        );
    }

    #[test]
    fn two_writers_of_one_file_do_not_take_each_others_temporary() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("summary.md");
        let writers: Vec<_> = [b'a', b'b']
            .into_iter()
            .map(|c| {
                let path = path.clone();
                std::thread::spawn(move || {
                    for _ in 0..300 {
                        write_atomic(&path, &[c; 4096]).unwrap();
                    }
                })
            })
            .collect();
        for w in writers {
            w.join().unwrap();
        }
        let text = std::fs::read(&path).unwrap();
        assert!(text == [b'a'; 4096] || text == [b'b'; 4096]);
        let left = std::fs::read_dir(dir.path()).unwrap().count();
        assert_eq!(left, 1, "no temporary left behind");
    }

    #[test]
    fn checkpoint_steps_are_read_from_their_names_only() {
        assert_eq!(checkpoint_step("ckpt_120.safetensors"), Some(120));
        assert_eq!(checkpoint_step("ckpt_.safetensors"), None);
        assert_eq!(checkpoint_step("ckpt_12.safetensors.tmp"), None);
        assert_eq!(checkpoint_step(FINAL_CHECKPOINT), None);
    }

    #[test]
    fn config_diff_names_the_changed_keys_except_the_ignored_ones() {
        let a = json!({"seed": 0, "steps": 100, "lr": 0.1});
        let b = json!({"seed": 1, "steps": 200, "lr": 0.1});
        assert_eq!(
            config_diff(&a, &b, &["steps"]),
            vec!["seed (checkpoint 0, now 1)".to_string()]
        );
        assert_eq!(config_diff(&a, &b, &[]).len(), 2);
        assert!(config_diff(&a, &a, &[]).is_empty());
    }
}
