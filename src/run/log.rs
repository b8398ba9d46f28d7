//! A run's `log.jsonl` (written by `reg train` and `reg sac`), one JSON object per line:
//! - `{"kind":"train","step",...}`: the averages of a log interval (losses, OPG diagnostics,
//!   learning rates, speed);
//! - `{"kind":"eval","step","score_mean","return_mean",...,"scores":[...]}`: an evaluation;
//! - `{"kind":"episode",...}`: a finished training episode (`reg sac`).
//!
//! [`JsonlLog`] writes it, [`truncate_jsonl`] cuts it back on `--resume`, and [`parse`] reads
//! it: lines of other kinds and keys not read here are ignored; numbers may be `null` (how the
//! log writes NaN) or missing. The figures, `reg sweep`'s summaries and `reg make-dataset`'s
//! choice of checkpoint all read logs through [`parse`].

use super::{io_err, write_atomic, RunError, LOG_FILE};
use serde::Serialize;
use serde_json::Value;
use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};

/// `out/log.jsonl` opened for appending, one JSON object per line.
pub struct JsonlLog {
    file: File,
    path: PathBuf,
}

impl JsonlLog {
    /// Opens (or creates) `out/log.jsonl` for appending.
    pub fn open(out: &Path) -> Result<JsonlLog, RunError> {
        let path = out.join(LOG_FILE);
        let file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&path)
            .map_err(io_err(&path))?;
        Ok(JsonlLog { file, path })
    }

    /// Appends `v` as one line, in one write (a reader beside the run never sees half of it),
    /// with the wall-clock time it was written as `unix_time` (seconds since 1970, UTC), so
    /// that a run's progress can be put on a clock; like `steps_per_s`, it is the one field
    /// two identical runs do not share.
    pub fn write(&mut self, v: &Value) -> Result<(), RunError> {
        self.append(v.clone())
    }

    /// Appends a typed line ([`TrainRecord`], [`EvalRecord`], ...) as [`JsonlLog::write`]
    /// does: its keys sorted, NaN written as `null`.
    pub fn record<T: Serialize>(&mut self, line: &T) -> Result<(), RunError> {
        let v = serde_json::to_value(line).map_err(|e| RunError::State {
            path: self.path.clone(),
            message: format!("a log line: {e}"),
        })?;
        self.append(v)
    }

    fn append(&mut self, mut v: Value) -> Result<(), RunError> {
        if let Value::Object(fields) = &mut v {
            let now = std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0.0, |d| (d.as_millis() as f64) / 1000.0);
            fields.insert("unix_time".into(), now.into());
        }
        self.file
            .write_all(format!("{v}\n").as_bytes())
            .map_err(io_err(&self.path))
    }
}

/// Keeps the lines of the JSONL file `log` whose `"step"` is at most `step` (a missing file
/// is fine): what a run resumed from `step` will redo is forgotten.
pub fn truncate_jsonl(log: &Path, step: usize) -> Result<(), RunError> {
    let text = match std::fs::read_to_string(log) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        Err(e) => return Err(io_err(log)(e)),
    };
    let mut kept = String::new();
    for line in text.lines() {
        let line_step = serde_json::from_str::<Value>(line)
            .ok()
            .and_then(|v| v.get("step").and_then(Value::as_u64));
        if matches!(line_step, Some(s) if s as usize <= step) {
            kept.push_str(line);
            kept.push('\n');
        }
    }
    write_atomic(log, kept.as_bytes())
}

/// One `"kind":"train"` line of `reg train` (the trainer writes it, the figures and
/// summaries read it; `reg sac`'s train lines have SAC's own keys and read as this with the
/// keys it lacks as `None`).
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "kind", rename = "train")]
pub struct TrainRecord {
    /// Gradient step.
    pub step: u64,
    /// Steps averaged into this line.
    pub interval_steps: Option<u64>,
    /// Value loss.
    pub value_loss: Option<f64>,
    /// Policy loss.
    pub policy_loss: Option<f64>,
    /// Critic loss.
    pub critic_loss: Option<f64>,
    /// REG's policy-gradient loss (with λ > 0).
    pub pg_loss: Option<f64>,
    /// ‖g_wbc‖ (REG).
    pub g_wbc_norm: Option<f64>,
    /// ‖g_pg‖ (REG).
    pub g_pg_norm: Option<f64>,
    /// cos(g_wbc, g_pg) (REG).
    pub cos_wbc_pg: Option<f64>,
    /// Fraction of the batch with a positive WBC weight.
    pub pos_weight_frac: Option<f64>,
    /// Policy learning rate.
    pub lr_policy: Option<f64>,
    /// Value learning rate.
    pub lr_value: Option<f64>,
    /// Critic learning rate.
    pub lr_critic: Option<f64>,
    /// Training speed.
    pub steps_per_s: Option<f64>,
}

/// One `"kind":"eval"` line (both loops write it; the figures, summaries and
/// `reg make-dataset`'s checkpoint choice read it).
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "kind", rename = "eval")]
pub struct EvalRecord {
    /// 1-based line of the log it was read from (0 for a record being written).
    #[serde(skip)]
    pub line: usize,
    /// Step at which the policy was evaluated (gradient steps, or env steps for `reg sac`).
    pub step: u64,
    /// Mean D4RL normalized score over the episodes (`None`: an env without reference
    /// returns).
    pub score_mean: Option<f64>,
    /// Its standard deviation over the episodes.
    pub score_std: Option<f64>,
    /// Mean undiscounted return.
    pub return_mean: Option<f64>,
    /// Its standard deviation.
    pub return_std: Option<f64>,
    /// Number of episodes.
    pub episodes: Option<u64>,
    /// Per-episode normalized scores (NaN, written `null`, where the env has none).
    pub scores: Vec<f64>,
    /// Per-episode returns.
    pub returns: Vec<f64>,
    /// Per-episode lengths.
    pub lengths: Vec<u64>,
    /// For an ant: the episodes in which it lay upside down at some step (absent for the
    /// other robots, and in logs written before reg recorded it).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub upside_down: Option<u64>,
}

/// One `"kind":"episode"` line: a training episode of `reg sac` that ended at `step`.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "kind", rename = "episode")]
pub struct EpisodeRecord {
    /// The env step it ended at.
    pub step: u64,
    /// Its undiscounted return.
    #[serde(rename = "return")]
    pub ret: f64,
    /// Its length.
    pub length: u64,
}

/// The train and eval lines of a log, in file order.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RunLog {
    /// Train lines.
    pub train: Vec<TrainRecord>,
    /// Eval lines.
    pub eval: Vec<EvalRecord>,
}

impl RunLog {
    /// Steps and seconds of the train intervals that have both `interval_steps` and a
    /// positive `steps_per_s` (training time only: evaluations and the gaps between the
    /// sessions of a resumed run are not in it).
    pub fn train_time(&self) -> (f64, f64) {
        let (mut steps, mut seconds) = (0.0, 0.0);
        for t in &self.train {
            if let (Some(n), Some(rate)) = (t.interval_steps, t.steps_per_s) {
                if rate > 0.0 {
                    let n = n as f64;
                    steps += n;
                    seconds += n / rate;
                }
            }
        }
        (steps, seconds)
    }

    /// Mean training speed: steps over the time of the train intervals (`None` when no
    /// line has both `interval_steps` and a positive `steps_per_s`).
    pub fn steps_per_s(&self) -> Option<f64> {
        let (steps, seconds) = self.train_time();
        (seconds > 0.0).then(|| steps / seconds)
    }
}

/// A log that cannot be read, or a line that is not what was expected.
#[derive(Debug, thiserror::Error)]
#[error("{}{}", path.display(), match line { 0 => format!(": {message}"), n => format!(":{n}: {message}") })]
pub struct LogError {
    /// The log file.
    pub path: PathBuf,
    /// 1-based line number (0 when the file itself cannot be read).
    pub line: usize,
    /// What was wrong, and what was expected.
    pub message: String,
}

impl LogError {
    /// The message with its line (`line 3: not valid JSON: …`), without the path.
    pub fn detail(&self) -> String {
        match self.line {
            0 => self.message.clone(),
            n => format!("line {n}: {}", self.message),
        }
    }
}

/// Reads and parses the log at `path`.
pub fn read(path: &Path) -> Result<RunLog, LogError> {
    let text = std::fs::read_to_string(path).map_err(|e| LogError {
        path: path.to_path_buf(),
        line: 0,
        message: format!("cannot read: {e}"),
    })?;
    parse(path, &text)
}

/// Parses the text of a log (`path` is only used in errors).
pub fn parse(path: &Path, text: &str) -> Result<RunLog, LogError> {
    let mut log = RunLog::default();
    for (i, line) in text.lines().enumerate() {
        let bad = |message: String| LogError {
            path: path.to_path_buf(),
            line: i + 1,
            message,
        };
        if line.trim().is_empty() {
            continue;
        }
        let value: Value =
            serde_json::from_str(line).map_err(|e| bad(format!("not valid JSON: {e}")))?;
        let kind = match value.get("kind") {
            Some(Value::String(k)) => k.clone(),
            Some(other) => return Err(bad(format!("key `kind`: expected a string, got {other}"))),
            None => {
                return Err(bad(
                    "missing key `kind` (expected \"train\" or \"eval\")".into()
                ))
            }
        };
        let fields = Fields {
            obj: value
                .as_object()
                .ok_or_else(|| bad("expected a JSON object".into()))?,
        };
        let err = |e: String| bad(format!("{kind} line: {e}"));
        match kind.as_str() {
            "train" => log.train.push(TrainRecord {
                step: fields.step().map_err(err)?,
                interval_steps: fields.opt("interval_steps").map_err(err)?.map(|v| v as u64),
                value_loss: fields.opt("value_loss").map_err(err)?,
                policy_loss: fields.opt("policy_loss").map_err(err)?,
                critic_loss: fields.opt("critic_loss").map_err(err)?,
                pg_loss: fields.opt("pg_loss").map_err(err)?,
                g_wbc_norm: fields.opt("g_wbc_norm").map_err(err)?,
                g_pg_norm: fields.opt("g_pg_norm").map_err(err)?,
                cos_wbc_pg: fields.opt("cos_wbc_pg").map_err(err)?,
                pos_weight_frac: fields.opt("pos_weight_frac").map_err(err)?,
                lr_policy: fields.opt("lr_policy").map_err(err)?,
                lr_value: fields.opt("lr_value").map_err(err)?,
                lr_critic: fields.opt("lr_critic").map_err(err)?,
                steps_per_s: fields.opt("steps_per_s").map_err(err)?,
            }),
            "eval" => log.eval.push(EvalRecord {
                line: i + 1,
                step: fields.step().map_err(err)?,
                score_mean: fields.opt("score_mean").map_err(err)?,
                score_std: fields.opt("score_std").map_err(err)?,
                return_mean: fields.opt("return_mean").map_err(err)?,
                return_std: fields.opt("return_std").map_err(err)?,
                episodes: fields.opt("episodes").map_err(err)?.map(|v| v as u64),
                scores: fields.numbers("scores").map_err(err)?,
                returns: fields.numbers("returns").map_err(err)?,
                lengths: fields
                    .numbers("lengths")
                    .map_err(err)?
                    .into_iter()
                    .map(|v| v as u64)
                    .collect(),
                upside_down: fields.opt("upside_down").map_err(err)?.map(|v| v as u64),
            }),
            _ => {} // other kinds (e.g. a future "info" line)
        }
    }
    Ok(log)
}

/// Typed access to the keys of one log line, with messages naming the key.
struct Fields<'a> {
    obj: &'a serde_json::Map<String, Value>,
}

impl Fields<'_> {
    fn step(&self) -> Result<u64, String> {
        match self.obj.get("step") {
            Some(v) => v
                .as_u64()
                .ok_or_else(|| format!("key `step`: expected an unsigned integer, got {v}")),
            None => Err("missing key `step` (expected an unsigned integer)".into()),
        }
    }

    /// A number, or `None` when the key is missing or `null` (how JSON writes NaN).
    fn opt(&self, key: &str) -> Result<Option<f64>, String> {
        match self.obj.get(key) {
            None | Some(Value::Null) => Ok(None),
            Some(Value::Number(n)) => Ok(n.as_f64()),
            Some(other) => Err(format!("key `{key}`: expected a number, got {other}")),
        }
    }

    /// An array of numbers (`null` entries read as NaN), empty when the key is missing.
    fn numbers(&self, key: &str) -> Result<Vec<f64>, String> {
        match self.obj.get(key) {
            None | Some(Value::Null) => Ok(Vec::new()),
            Some(Value::Array(a)) => a
                .iter()
                .map(|v| match v {
                    Value::Number(n) => n
                        .as_f64()
                        .ok_or_else(|| format!("key `{key}`: bad number {n}")),
                    Value::Null => Ok(f64::NAN),
                    other => Err(format!("key `{key}`: expected numbers, got {other}")),
                })
                .collect(),
            Some(other) => Err(format!(
                "key `{key}`: expected an array of numbers, got {other}"
            )),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn truncate_jsonl_keeps_the_lines_up_to_the_step() {
        use serde_json::json;
        let dir = tempfile::tempdir().unwrap();
        let lines = [
            json!({"kind": "train", "step": 10}),
            json!({"kind": "eval", "step": 20}),
            json!({"kind": "train", "step": 30}),
        ];
        let mut log = JsonlLog::open(dir.path()).unwrap();
        for l in &lines {
            log.write(l).unwrap();
        }
        drop(log);
        let path = dir.path().join(LOG_FILE);
        truncate_jsonl(&path, 20).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        // Each line as written, with the wall-clock time the log adds.
        let kept: Vec<Value> = text
            .lines()
            .map(|l| {
                let mut v: Value = serde_json::from_str(l).unwrap();
                assert!(v["unix_time"].as_f64().unwrap() > 1.7e9, "{l}");
                v.as_object_mut().unwrap().remove("unix_time");
                v
            })
            .collect();
        assert_eq!(kept, lines[..2]);
    }

    #[test]
    fn reads_train_and_eval_lines_and_the_mean_speed() {
        let text = concat!(
            "{\"kind\":\"train\",\"step\":1000,\"interval_steps\":1000,\"steps_per_s\":50.0,\"value_loss\":null}\n",
            "\n",
            "{\"kind\":\"eval\",\"step\":1000,\"score_mean\":null,\"return_mean\":12.5,\"scores\":[1.0,null]}\n",
            "{\"kind\":\"info\",\"msg\":\"ignored\"}\n",
            "{\"kind\":\"train\",\"step\":2000,\"interval_steps\":1000,\"steps_per_s\":25.0}\n",
        );
        let log = parse(Path::new("log.jsonl"), text).unwrap();
        assert_eq!(log.train.len(), 2);
        assert_eq!(log.train[0].value_loss, None);
        let e = &log.eval[0];
        assert_eq!(
            (e.line, e.step, e.score_mean, e.return_mean),
            (3, 1000, None, Some(12.5))
        );
        assert_eq!(e.scores[0], 1.0);
        assert!(e.scores[1].is_nan());
        // 2000 steps in 20 s + 40 s.
        assert!((log.steps_per_s().unwrap() - 2000.0 / 60.0).abs() < 1e-12);
        assert_eq!(RunLog::default().steps_per_s(), None);
    }

    #[test]
    fn errors_name_the_file_line_and_key() {
        let err = |text: &str| {
            parse(Path::new("r/log.jsonl"), text)
                .unwrap_err()
                .to_string()
        };
        assert!(err("{\"kind\":\"train\",\"step\":1}\n{oops\n")
            .starts_with("r/log.jsonl:2: not valid JSON"));
        let e = err("{\"kind\":\"eval\",\"step\":1,\"return_mean\":\"high\"}\n");
        assert!(
            e.starts_with("r/log.jsonl:1: eval line: key `return_mean`"),
            "{e}"
        );
        let e = read(Path::new("/nonexistent/log.jsonl")).unwrap_err();
        assert_eq!(e.line, 0);
        assert!(
            e.to_string()
                .starts_with("/nonexistent/log.jsonl: cannot read"),
            "{e}"
        );
        assert!(e.detail().starts_with("cannot read"), "{}", e.detail());
        let e = parse(Path::new("log.jsonl"), "{}").unwrap_err();
        assert!(
            e.detail().starts_with("line 1: missing key `kind`"),
            "{}",
            e.detail()
        );
    }
}
