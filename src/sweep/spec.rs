//! The spec file of a sweep ([`Spec`]), its algo entries' [`Overrides`], and the grid it
//! expands into ([`SweepRun`], each with its [`RunState`]).

use super::{io_err, SweepError};
use crate::algo::config::{dataset_name, preset};
use crate::algo::{Algo, PgBaseline, TrainConfig};
use crate::run::RunDir;
use serde::{Deserialize, Serialize};
use std::collections::HashSet;
use std::path::{Path, PathBuf};

/// The `reg train` flags a spec may set for an algo entry (all optional), and any other
/// `config.json` key (`expectile = 0.9`, `hidden = [512, 512]`), passed on as `--set`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "toml::Table", into = "toml::Table")]
pub struct Overrides {
    /// `--alpha`.
    pub alpha: Option<f64>,
    /// `--lambda`.
    pub lambda: Option<f64>,
    /// `--pg-baseline` (`value` or `none`).
    pub pg_baseline: Option<PgBaseline>,
    /// `--batch` (also read as `batch_size`, its config.json key).
    pub batch: Option<usize>,
    /// `--eval-every`.
    pub eval_every: Option<usize>,
    /// `--eval-episodes`.
    pub eval_episodes: Option<usize>,
    /// `--log-every`.
    pub log_every: Option<usize>,
    /// `--checkpoint-every`.
    pub checkpoint_every: Option<usize>,
    /// `--env`.
    pub env: Option<String>,
    /// Every other key: a `config.json` key of `reg train` (checked when the spec is read).
    pub config: toml::Table,
}

impl TryFrom<toml::Table> for Overrides {
    type Error = String;

    fn try_from(mut t: toml::Table) -> Result<Overrides, String> {
        fn take<T: serde::de::DeserializeOwned>(
            t: &mut toml::Table,
            key: &str,
        ) -> Result<Option<T>, String> {
            t.remove(key)
                .map(|v| v.try_into::<T>().map_err(|e| format!("{key}: {e}")))
                .transpose()
        }
        let batch = take(&mut t, "batch")?;
        let batch_size = take(&mut t, "batch_size")?;
        if batch.is_some() && batch_size.is_some() {
            return Err("batch and batch_size are the same setting: give one".into());
        }
        Ok(Overrides {
            alpha: take(&mut t, "alpha")?,
            lambda: take(&mut t, "lambda")?,
            pg_baseline: take(&mut t, "pg_baseline")?,
            batch: batch.or(batch_size),
            eval_every: take(&mut t, "eval_every")?,
            eval_episodes: take(&mut t, "eval_episodes")?,
            log_every: take(&mut t, "log_every")?,
            checkpoint_every: take(&mut t, "checkpoint_every")?,
            env: take(&mut t, "env")?,
            config: t,
        })
    }
}

impl From<Overrides> for toml::Table {
    fn from(o: Overrides) -> toml::Table {
        let mut t = o.config;
        let mut put = |key: &str, v: Option<toml::Value>| {
            if let Some(v) = v {
                t.insert(key.to_string(), v);
            }
        };
        put("alpha", o.alpha.map(toml::Value::Float));
        put("lambda", o.lambda.map(toml::Value::Float));
        put(
            "pg_baseline",
            o.pg_baseline
                .map(|b| toml::Value::String(pg_baseline_name(b).into())),
        );
        let int = |v: Option<usize>| v.map(|v| toml::Value::Integer(v as i64));
        put("batch", int(o.batch));
        put("eval_every", int(o.eval_every));
        put("eval_episodes", int(o.eval_episodes));
        put("log_every", int(o.log_every));
        put("checkpoint_every", int(o.checkpoint_every));
        put("env", o.env.map(toml::Value::String));
        t
    }
}

fn pg_baseline_name(b: PgBaseline) -> &'static str {
    match b {
        PgBaseline::Value => "value",
        PgBaseline::None => "none",
    }
}

impl Overrides {
    /// `self` where set, else `base`.
    fn or(&self, base: &Overrides) -> Overrides {
        let mut config = base.config.clone();
        config.extend(self.config.clone());
        Overrides {
            alpha: self.alpha.or(base.alpha),
            lambda: self.lambda.or(base.lambda),
            pg_baseline: self.pg_baseline.or(base.pg_baseline),
            batch: self.batch.or(base.batch),
            eval_every: self.eval_every.or(base.eval_every),
            eval_episodes: self.eval_episodes.or(base.eval_episodes),
            log_every: self.log_every.or(base.log_every),
            checkpoint_every: self.checkpoint_every.or(base.checkpoint_every),
            env: self.env.clone().or_else(|| base.env.clone()),
            config,
        }
    }

    /// Every override by its config.json key (`batch` as `batch_size`), but `env`: a name,
    /// which `reg train` records as its canonical env.
    fn config_table(&self) -> toml::Table {
        let mut table = toml::Table::from(self.clone());
        if let Some(batch) = table.remove("batch") {
            table.insert("batch_size".into(), batch);
        }
        table.remove("env");
        table
    }

    /// The config keys as `reg train`'s `--set` overrides (`key` names them in errors).
    fn config_overrides(&self, key: &str) -> Result<crate::algo::overrides::Overrides, String> {
        let mut o = crate::algo::overrides::Overrides::new();
        o.extend_table(&self.config, key)?;
        Ok(o)
    }

    /// The `reg train` flags, in a fixed order.
    fn flags(&self) -> Vec<String> {
        let mut out = Vec::new();
        let mut push = |flag: &str, value: Option<String>| {
            if let Some(v) = value {
                out.push(flag.to_string());
                out.push(v);
            }
        };
        push("--alpha", self.alpha.map(|v| v.to_string()));
        push("--lambda", self.lambda.map(|v| v.to_string()));
        push(
            "--pg-baseline",
            self.pg_baseline.map(|b| pg_baseline_name(b).to_string()),
        );
        push("--batch-size", self.batch.map(|v| v.to_string()));
        push("--eval-every", self.eval_every.map(|v| v.to_string()));
        push("--eval-episodes", self.eval_episodes.map(|v| v.to_string()));
        push("--log-every", self.log_every.map(|v| v.to_string()));
        push(
            "--checkpoint-every",
            self.checkpoint_every.map(|v| v.to_string()),
        );
        push("--env", self.env.clone());
        // Converted (and checked against config.json) once already, when the spec was read.
        if let Ok(o) = self.config_overrides("overrides") {
            out.extend(o.to_args());
        }
        out
    }

    /// Every override applied, by its config.json key, to `algo`'s defaults and judged by
    /// [`TrainConfig::validate`]: the one place where `reg train`, `--set` and a sweep spec
    /// have their values checked (`key` names the entry in errors). `env` is checked by name.
    fn validate(&self, algo: Algo, key: &str) -> Result<(), String> {
        if let Some(name) = &self.env {
            crate::envs::registry::resolve(name).map_err(|e| format!("{key}.env: {e}"))?;
        }
        let mut overrides = crate::algo::overrides::Overrides::new();
        overrides.extend_table(&self.config_table(), key)?;
        let config = TrainConfig::defaults(algo, "hopper", "hopper-medium-v2");
        overrides
            .apply(&config)?
            .validate()
            .map_err(|e| format!("{key}: {e}"))
    }
}

/// The spec file as written.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSpec {
    out: PathBuf,
    steps: usize,
    seeds: Vec<u64>,
    datasets: Vec<PathBuf>,
    eval_every: Option<usize>,
    eval_episodes: Option<usize>,
    checkpoint_every: Option<usize>,
    score_evals: Option<usize>,
    block: Option<String>,
    algos: Vec<AlgoEntry>,
}

/// One column of the grid: an algorithm with its flags.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AlgoEntry {
    /// Column name and run-dir name (`reg`, `reg-lambda0`, ...).
    pub label: String,
    /// The algorithm.
    pub algo: Algo,
    /// Flags of this entry's runs.
    #[serde(default)]
    pub overrides: Overrides,
}

/// A dataset of the grid.
#[derive(Debug, Clone, PartialEq)]
pub struct SpecDataset {
    /// The HDF5 file as the spec names it.
    pub path: PathBuf,
    /// Its D4RL name (`hopper-medium-v2`): the table row and run-dir name.
    pub name: String,
}

/// A parsed, checked sweep spec.
#[derive(Debug, Clone, PartialEq)]
pub struct Spec {
    /// The spec file.
    pub path: PathBuf,
    /// Output root.
    pub out: PathBuf,
    /// Gradient steps of every run.
    pub steps: usize,
    /// Seeds of every (dataset, algo) cell.
    pub seeds: Vec<u64>,
    /// Rows of the table.
    pub datasets: Vec<SpecDataset>,
    /// Flags of every run (`eval_every`, `eval_episodes`, `checkpoint_every`); an algo's own
    /// overrides win.
    pub common: Overrides,
    /// Columns of the table.
    pub algos: Vec<AlgoEntry>,
    /// A run's score in the table: the mean normalized score of its last `score_evals`
    /// evaluations (1: the final one; the paper's Table 1 averages the final 10).
    pub score_evals: usize,
    /// The name of the study's block in a `--markdown` file (`<!-- results:NAME:begin -->`),
    /// so that one file can hold the tables of several studies; `None`: the unnamed block.
    pub block: Option<String>,
}

/// Characters allowed in a label (it names a directory).
fn is_label(s: &str) -> bool {
    !s.is_empty()
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.'))
        && s != "."
        && s != ".."
}

impl Spec {
    /// Reads and checks the spec file at `path`.
    pub fn load(path: &Path) -> Result<Spec, SweepError> {
        let text = std::fs::read_to_string(path).map_err(io_err(path))?;
        Spec::parse(path, &text)
    }

    /// Parses and checks the text of a spec (`path` is used in errors and kept in the spec).
    /// Dataset files are not opened here: [`Spec::check_datasets`] checks the ones a set
    /// of runs needs, so a report or a partial grid works while other data are missing.
    pub fn parse(path: &Path, text: &str) -> Result<Spec, SweepError> {
        let err = |message: String| SweepError::Spec {
            path: path.to_path_buf(),
            message,
        };
        let raw: RawSpec = toml::from_str(text).map_err(|e| err(e.to_string()))?;
        if raw.steps == 0 {
            return Err(err("steps: expected an integer >= 1".into()));
        }
        if raw.seeds.is_empty() {
            return Err(err("seeds: expected at least one seed".into()));
        }
        if raw.score_evals == Some(0) {
            return Err(err("score_evals: expected an integer >= 1".into()));
        }
        if let Some(b) = raw.block.as_deref().filter(|b| !is_label(b)) {
            return Err(err(format!(
                "block: {b:?} is not a valid block name (letters, digits, '-', '_', '.')"
            )));
        }
        if raw.seeds.iter().collect::<HashSet<_>>().len() != raw.seeds.len() {
            return Err(err(format!("seeds: {:?} repeats a seed", raw.seeds)));
        }
        if raw.datasets.is_empty() {
            return Err(err("datasets: expected at least one HDF5 file".into()));
        }
        let mut datasets: Vec<SpecDataset> = Vec::new();
        for (i, file) in raw.datasets.iter().enumerate() {
            let name = dataset_name(&file.to_string_lossy());
            if let Some(other) = datasets.iter().find(|d| d.name == name) {
                return Err(err(format!(
                    "datasets[{i}]: {} has the same dataset name {name:?} as {}",
                    file.display(),
                    other.path.display()
                )));
            }
            datasets.push(SpecDataset {
                path: file.clone(),
                name,
            });
        }
        if raw.algos.is_empty() {
            return Err(err("algos: expected at least one [[algos]] entry".into()));
        }
        let mut labels = HashSet::new();
        for (i, a) in raw.algos.iter().enumerate() {
            let key = format!("algos[{i}]");
            if !is_label(&a.label) {
                return Err(err(format!(
                    "{key}.label: {:?} is not a valid label (letters, digits, '-', '_', '.')",
                    a.label
                )));
            }
            if !labels.insert(a.label.as_str()) {
                return Err(err(format!("{key}.label: {:?} appears twice", a.label)));
            }
            a.overrides
                .validate(a.algo, &format!("{key}.overrides"))
                .map_err(err)?;
            let explicit = a.overrides.alpha.is_some() && a.overrides.lambda.is_some();
            if a.algo == Algo::Reg && !explicit {
                if let Some(d) = datasets.iter().find(|d| preset(&d.name).is_none()) {
                    return Err(err(format!(
                        "{key}: dataset {} has no REG preset (paper Table 2); set overrides.alpha and overrides.lambda",
                        d.name
                    )));
                }
            }
        }
        Ok(Spec {
            path: path.to_path_buf(),
            out: raw.out,
            steps: raw.steps,
            seeds: raw.seeds,
            datasets,
            common: Overrides {
                eval_every: raw.eval_every,
                eval_episodes: raw.eval_episodes,
                checkpoint_every: raw.checkpoint_every,
                ..Overrides::default()
            },
            algos: raw.algos,
            score_evals: raw.score_evals.unwrap_or(1),
            block: raw.block,
        })
    }

    /// Every dataset file that one of `runs` still trains on (a fresh or resumed run) must
    /// exist (an error naming the spec's `datasets[i]` key otherwise). A run that finished
    /// needs only its own directory, so a clone holding a study's results without its data
    /// can still plan and report it.
    pub fn check_datasets(&self, runs: &[SweepRun]) -> Result<(), SweepError> {
        let mut training = Vec::new();
        for r in runs {
            if matches!(r.state()?, RunState::Fresh | RunState::Resume { .. }) {
                training.push(r.dataset.as_str());
            }
        }
        for (i, d) in self.datasets.iter().enumerate() {
            if training.contains(&d.name.as_str()) && !d.path.is_file() {
                return Err(SweepError::Spec {
                    path: self.path.clone(),
                    message: format!(
                        "datasets[{i}]: {} does not exist (relative paths are relative to the current directory)",
                        d.path.display()
                    ),
                });
            }
        }
        Ok(())
    }

    /// The grid, dataset-major, then algo entry, then seed (index `i` is Slurm's array index).
    pub fn runs(&self) -> Vec<SweepRun> {
        let mut runs = Vec::new();
        for d in &self.datasets {
            for a in &self.algos {
                for &seed in &self.seeds {
                    let dir = self
                        .out
                        .join(&d.name)
                        .join(&a.label)
                        .join(format!("seed{seed}"));
                    let mut train_args: Vec<String> = [
                        "train",
                        "--dataset",
                        &d.path.to_string_lossy(),
                        "--algo",
                        a.algo.name(),
                        "--seed",
                        &seed.to_string(),
                        "--steps",
                        &self.steps.to_string(),
                        "--out",
                        &dir.to_string_lossy(),
                        "--quiet",
                    ]
                    .iter()
                    .map(|s| s.to_string())
                    .collect();
                    let overrides = a.overrides.or(&self.common);
                    train_args.extend(overrides.flags());
                    let mut settings = overrides.config_table();
                    for (key, value) in [
                        ("algo", toml::Value::String(a.algo.name().into())),
                        ("steps", toml::Value::Integer(self.steps as i64)),
                        ("seed", toml::Value::Integer(seed as i64)),
                    ] {
                        settings.insert(key.into(), value);
                    }
                    runs.push(SweepRun {
                        index: runs.len(),
                        dataset: d.name.clone(),
                        dataset_path: d.path.clone(),
                        label: a.label.clone(),
                        algo: a.algo,
                        seed,
                        steps: self.steps,
                        dir,
                        train_args,
                        settings,
                    });
                }
            }
        }
        runs
    }
}

/// One run of the grid.
#[derive(Debug, Clone, PartialEq)]
pub struct SweepRun {
    /// Position in the grid.
    pub index: usize,
    /// Dataset name (table row).
    pub dataset: String,
    /// Dataset file.
    pub dataset_path: PathBuf,
    /// Algo label (table column).
    pub label: String,
    /// Algorithm.
    pub algo: Algo,
    /// Training seed.
    pub seed: u64,
    /// Gradient steps.
    pub steps: usize,
    /// Run directory.
    pub dir: PathBuf,
    /// The `reg train` arguments (without the program and without `--resume`).
    pub train_args: Vec<String>,
    /// The config.json values the spec sets for this run (its overrides, algo, steps and
    /// seed): what a finished run's summary must record.
    pub settings: toml::Table,
}

/// What a run directory holds.
#[derive(Debug, Clone, PartialEq)]
pub enum RunState {
    /// `summary.json` exists: nothing to do.
    Done,
    /// `final.safetensors` exists but no `summary.json`: only the summary is to write.
    Finished,
    /// A `ckpt_<step>.safetensors` exists: continue the run with `--resume`.
    Resume {
        /// The newest checkpoint.
        checkpoint: PathBuf,
    },
    /// Nothing to continue: start from step 0 (a `log.jsonl`/`config.json` of a run that
    /// never reached its first checkpoint is removed first).
    Fresh,
}

impl SweepRun {
    /// The run directory's files.
    pub fn files(&self) -> RunDir {
        RunDir::new(&self.dir)
    }

    /// `dir/summary.json`.
    pub fn summary_path(&self) -> PathBuf {
        self.files().summary()
    }

    /// `dir/train.log`: the subprocess's stdout and stderr.
    pub fn train_log_path(&self) -> PathBuf {
        self.files().output()
    }

    /// `dir/log.jsonl`: the run's training and evaluation records.
    pub fn records_path(&self) -> PathBuf {
        self.files().log()
    }

    /// `dataset/label/seedS`, for messages.
    pub fn name(&self) -> String {
        format!("{}/{}/seed{}", self.dataset, self.label, self.seed)
    }

    /// The command: `program` then [`SweepRun::train_args`].
    pub fn command(&self, program: &Path) -> Vec<String> {
        std::iter::once(program.to_string_lossy().into_owned())
            .chain(self.train_args.iter().cloned())
            .collect()
    }

    /// What the run directory holds now.
    pub fn state(&self) -> Result<RunState, SweepError> {
        if self.summary_path().is_file() {
            return Ok(RunState::Done);
        }
        let files = self.files();
        Ok(match files.latest_checkpoint()? {
            Some(p) if p == files.final_checkpoint() => RunState::Finished,
            Some(checkpoint) => RunState::Resume { checkpoint },
            None => RunState::Fresh,
        })
    }
}
