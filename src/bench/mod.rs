//! Benchmarks behind `reg bench`: named measurements with their configuration, value and
//! unit, gathered in a [`Report`] that prints as a table or as JSON.
//!
//! A benchmark is a function returning [`Measurement`]s; `reg bench` pushes them into one
//! [`Report`]. To add one (training throughput, evaluation speed, ...), write a function
//! next to [`env_benchmarks`] with its own config struct and push its results.
//!
//! The simulation benchmark ([`env_benchmarks`]) measures, for each environment, env steps
//! per second under a random policy (the whole `Env::step`: action scaling, `frame_skip` ×
//! `mj_step`, reward, termination, observation, plus resets at episode ends) next to the
//! bare `mj_step` rate on the same compiled model replaying the same episodes (same starts,
//! same controls, so the same contacts), and that rate divided by `frame_skip` (the
//! env-step rate the physics alone would allow). Numbers are only meaningful from a
//! release build ([`Machine::build`] records which).

mod env;
mod eval;
mod train;

pub use env::*;
pub use eval::*;
pub use train::*;

use crate::algo::AlgoError;
use crate::envs::EnvError;
use crate::eval::EvalError;
use crate::mujoco::MujocoError;
use serde::Serialize;
use std::fmt::Write as _;
use std::time::Instant;

/// A benchmark error.
#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    /// The environment could not be built or stepped.
    #[error(transparent)]
    Env(#[from] EnvError),
    /// MuJoCo failed during the bare-physics loop.
    #[error(transparent)]
    Mujoco(#[from] MujocoError),
    /// Training failed.
    #[error(transparent)]
    Algo(#[from] AlgoError),
    /// An evaluation failed.
    #[error(transparent)]
    Eval(#[from] EvalError),
    /// A configuration value that cannot be measured.
    #[error("invalid benchmark configuration: {0}")]
    Config(String),
}

/// One measured quantity.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Measurement {
    /// What was measured, e.g. `env_step`.
    pub name: String,
    /// The settings it was measured under, as (key, value) pairs in display order.
    pub config: Vec<(String, String)>,
    /// The measured value.
    pub value: f64,
    /// Its unit, e.g. `steps/s`.
    pub unit: String,
}

impl Measurement {
    /// A measurement with its config given as string pairs.
    pub fn new(name: &str, config: &[(&str, String)], value: f64, unit: &str) -> Measurement {
        Measurement {
            name: name.to_string(),
            config: config
                .iter()
                .map(|(k, v)| (k.to_string(), v.clone()))
                .collect(),
            value,
            unit: unit.to_string(),
        }
    }

    /// The config as `key=value` pairs separated by spaces.
    pub fn config_text(&self) -> String {
        self.config
            .iter()
            .map(|(k, v)| format!("{k}={v}"))
            .collect::<Vec<_>>()
            .join(" ")
    }
}

/// The machine and build the measurements come from.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Machine {
    /// Logical CPUs available to this process.
    pub nproc: usize,
    /// `model name` from /proc/cpuinfo (or `unknown`).
    pub cpu_model: String,
    /// MuJoCo library version, e.g. 222.
    pub mujoco_version: i32,
    /// `release` or `debug` (debug numbers are not meaningful).
    pub build: String,
    /// 1-minute load average when the report was started (from /proc/loadavg; a busy
    /// machine gives lower numbers), or `None` where unavailable.
    pub load_average: Option<f64>,
    /// The widest vector instructions gemm's matmul kernels use here: `avx512f`, `avx2+fma`
    /// or `baseline` (gemm picks its kernels at run time; AVX-512 doubles the matmul rate).
    pub matmul_simd: String,
}

impl Machine {
    /// Describes the current machine.
    pub fn current() -> Machine {
        let cpu_model = std::fs::read_to_string("/proc/cpuinfo")
            .ok()
            .and_then(|text| {
                text.lines()
                    .find(|l| l.starts_with("model name"))
                    .and_then(|l| l.split_once(':'))
                    .map(|(_, v)| v.trim().to_string())
            })
            .unwrap_or_else(|| "unknown".into());
        Machine {
            nproc: std::thread::available_parallelism().map_or(1, |n| n.get()),
            cpu_model,
            mujoco_version: crate::mujoco::version(),
            build: if cfg!(debug_assertions) {
                "debug"
            } else {
                "release"
            }
            .into(),
            load_average: std::fs::read_to_string("/proc/loadavg")
                .ok()
                .and_then(|t| t.split_whitespace().next()?.parse().ok()),
            matmul_simd: matmul_simd().into(),
        }
    }
}

/// See [`Machine::matmul_simd`].
fn matmul_simd() -> &'static str {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            return "avx512f";
        }
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            return "avx2+fma";
        }
    }
    "baseline"
}

/// Measurements with the machine they were taken on.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Report {
    /// Where the numbers come from.
    pub machine: Machine,
    /// The measurements, in the order they were taken.
    pub measurements: Vec<Measurement>,
}

impl Report {
    /// An empty report for the current machine.
    pub fn new() -> Report {
        Report {
            machine: Machine::current(),
            measurements: Vec::new(),
        }
    }

    /// Appends measurements.
    pub fn extend(&mut self, measurements: impl IntoIterator<Item = Measurement>) {
        self.measurements.extend(measurements);
    }

    /// The report as pretty JSON (`{"machine": {...}, "measurements": [{"name", "config":
    /// {key: value}, "value", "unit"}]}`).
    pub fn to_json(&self) -> String {
        let measurements: Vec<serde_json::Value> = self
            .measurements
            .iter()
            .map(|m| {
                let config: serde_json::Map<String, serde_json::Value> = m
                    .config
                    .iter()
                    .map(|(k, v)| (k.clone(), serde_json::Value::String(v.clone())))
                    .collect();
                serde_json::json!({
                    "name": m.name,
                    "config": config,
                    "value": m.value,
                    "unit": m.unit,
                })
            })
            .collect();
        let value = serde_json::json!({
            "machine": self.machine,
            "measurements": measurements,
        });
        serde_json::to_string_pretty(&value).expect("a report always serialises")
    }

    /// The report as an aligned text table preceded by a machine line.
    pub fn to_table(&self) -> String {
        let m = &self.machine;
        let load = m
            .load_average
            .map_or(String::new(), |l| format!(", load average {l:.2}"));
        let mut out = format!(
            "machine: {} ({} CPUs{load}, matmul {}), MuJoCo {}, {} build\n",
            m.cpu_model, m.nproc, m.matmul_simd, m.mujoco_version, m.build
        );
        let rows: Vec<[String; 4]> = self
            .measurements
            .iter()
            .map(|m| {
                [
                    m.name.clone(),
                    m.config_text(),
                    format_value(m.value),
                    m.unit.clone(),
                ]
            })
            .collect();
        let header = ["measurement", "config", "value", "unit"].map(String::from);
        let mut width = header.clone().map(|h| h.len());
        for row in &rows {
            for (w, cell) in width.iter_mut().zip(row) {
                *w = (*w).max(cell.len());
            }
        }
        for row in std::iter::once(&header).chain(&rows) {
            let _ = writeln!(
                out,
                "{:<w0$}  {:<w1$}  {:>w2$}  {}",
                row[0],
                row[1],
                row[2],
                row[3],
                w0 = width[0],
                w1 = width[1],
                w2 = width[2]
            );
        }
        out
    }
}

impl Default for Report {
    fn default() -> Self {
        Report::new()
    }
}

fn format_value(v: f64) -> String {
    if v.abs() >= 100.0 {
        format!("{v:.0}")
    } else {
        format!("{v:.3}")
    }
}

/// The best rate over `repeats` (at least 1) timed calls of `run`, each doing `units` of work.
pub(super) fn best_rate(
    repeats: usize,
    units: f64,
    mut run: impl FnMut() -> Result<(), BenchError>,
) -> Result<f64, BenchError> {
    let mut best = 0f64;
    for _ in 0..repeats.max(1) {
        let start = Instant::now();
        run()?;
        best = best.max(units / start.elapsed().as_secs_f64());
    }
    Ok(best)
}

/// `peak_rss`: the process's peak resident memory so far (`VmHWM` of /proc/self/status), in
/// MiB; `None` where /proc is unavailable.
pub fn peak_memory() -> Option<Measurement> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let kib: f64 = status
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))?
        .trim()
        .trim_end_matches("kB")
        .trim()
        .parse()
        .ok()?;
    Some(Measurement::new(
        "peak_rss",
        &[("scope", "whole bench process".into())],
        kib / 1024.0,
        "MiB",
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn report_prints_table_and_json() {
        let mut report = Report::new();
        report.extend([Measurement::new(
            "env_step",
            &[("env", "hopper".into()), ("steps", "10".into())],
            12345.6,
            "steps/s",
        )]);
        let table = report.to_table();
        assert!(table.contains("env_step"), "{table}");
        assert!(table.contains("env=hopper steps=10"), "{table}");
        assert!(table.contains("12346"), "{table}");
        let json: serde_json::Value = serde_json::from_str(&report.to_json()).unwrap();
        assert_eq!(json["measurements"][0]["config"]["env"], "hopper");
        assert_eq!(json["measurements"][0]["value"], 12345.6);
        assert!(json["machine"]["nproc"].as_u64().unwrap() >= 1);
    }

    #[test]
    fn env_benchmarks_measure_every_env() {
        let config = EnvBenchConfig {
            envs: vec!["hopper".into(), "ant".into()],
            steps: 50,
            seed: 1,
            repeats: 2,
        };
        let ms = env_benchmarks(&config).unwrap();
        assert_eq!(ms.len(), 6);
        assert!(ms.iter().all(|m| m.value.is_finite() && m.value > 0.0));
        let hopper_mj = &ms[1];
        assert_eq!(hopper_mj.name, "mj_step");
        assert!((ms[2].value - hopper_mj.value / 4.0).abs() < 1e-9 * hopper_mj.value);
        assert!(env_benchmarks(&EnvBenchConfig { steps: 0, ..config }).is_err());
        let bad = EnvBenchConfig {
            envs: vec!["nope".into()],
            steps: 1,
            seed: 0,
            repeats: 1,
        };
        assert!(matches!(env_benchmarks(&bad), Err(BenchError::Env(_))));
    }

    #[test]
    fn train_and_eval_benchmarks_report_their_rows() {
        let config = TrainBenchConfig {
            hidden: Some(vec![16, 16]),
            batch_size: Some(8),
            warmup: 1,
            steps: 2,
            repeats: 1,
            transitions: 50,
            sac_batch_size: 8,
            ..TrainBenchConfig::default()
        };
        let ms = train_benchmarks(&config).unwrap();
        let rows: Vec<(&str, &str)> = ms
            .iter()
            .map(|m| (m.name.as_str(), m.config[0].1.as_str()))
            .collect();
        assert_eq!(
            rows,
            [
                ("train_step", "reg"),
                ("train_step", "reg_lambda0"),
                ("train_step", "iql"),
                ("train_step", "bc"),
                ("sac_step", "sac"),
                ("sac_step", "sac_loop"),
                ("matmul", "forward"),
                ("matmul", "weight_grad"),
            ]
        );
        assert_eq!(ms[6].config[1].1, "8x16*16x16");
        assert_eq!(ms[7].config[1].1, "16x8*8x16");
        assert!(ms.iter().all(|m| m.value.is_finite() && m.value > 0.0));
        assert!(train_benchmarks(&TrainBenchConfig { steps: 0, ..config }).is_err());

        let eval = EvalBenchConfig {
            episodes: 2,
            hidden: vec![8],
            steps_per_env: 30,
            repeats: 1,
            ..EvalBenchConfig::default()
        };
        let ms = eval_benchmarks(&eval).unwrap();
        let names: Vec<&str> = ms.iter().map(|m| m.name.as_str()).collect();
        assert_eq!(
            names,
            [
                "eval_env_step",
                "policy_env_step",
                "policy_mj_step_per_frame_skip",
                "policy_forward"
            ]
        );
        assert!(ms.iter().all(|m| m.value.is_finite() && m.value > 0.0));
        let peak = peak_memory().expect("Linux has /proc/self/status");
        assert!(peak.value > 1.0, "{peak:?}");
    }

    #[test]
    fn antmaze_rows_train_the_networks_and_batches_reg_train_gives_each_algorithm_there() {
        let config = TrainBenchConfig {
            env: "antmaze-umaze".into(),
            algos: vec![
                ("reg".into(), crate::algo::Algo::Reg, 0.4),
                ("iql".into(), crate::algo::Algo::Iql, 0.0),
            ],
            warmup: 1,
            steps: 1,
            repeats: 1,
            transitions: 20,
            sac_rows: vec![],
            ..TrainBenchConfig::default()
        };
        let ms = train_benchmarks(&config).unwrap();
        let column =
            |m: &Measurement, key: &str| m.config.iter().find(|(k, _)| k == key).unwrap().1.clone();
        let rows: Vec<[String; 5]> = ms
            .iter()
            .filter(|m| m.name == "train_step")
            .map(|m| ["obs_dim", "act_dim", "hidden", "activation", "batch"].map(|k| column(m, k)))
            .collect();
        assert_eq!(
            rows,
            [
                ["29", "8", "[256,256,128,64]", "swish", "512"].map(String::from),
                ["29", "8", "[256,256]", "relu", "256"].map(String::from),
            ]
        );
        let unknown = TrainBenchConfig {
            env: "nope".into(),
            ..config
        };
        assert!(matches!(
            train_benchmarks(&unknown),
            Err(BenchError::Env(_))
        ));
    }
}
