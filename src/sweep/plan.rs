//! How long the rest of a grid will take (`reg sweep --dry-run`), from the speed its own runs
//! measured: each pending run's steps left, at the training speed its label's runs logged on
//! its dataset (finished or part-done), else on the spec's other datasets. The speed is the
//! logs' `steps_per_s` (training time only; the evaluations add a few percent), as measured
//! on the machine and beside the load the runs had.

use super::spec::{RunState, SweepRun};
use super::summary::read_log;
use super::SweepError;
use crate::run::checkpoint_step;
use std::collections::BTreeMap;

/// A training speed and what it was measured on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Speed {
    /// Gradient steps per second.
    pub steps_per_s: f64,
    /// Runs whose logs it pools.
    pub runs: usize,
    /// Whether those runs are on the run's own dataset (else on the spec's others).
    pub same_dataset: bool,
}

/// Steps and seconds of training pooled over runs.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct Timed {
    steps: f64,
    seconds: f64,
    runs: usize,
}

impl Timed {
    fn add(&mut self, other: Timed) {
        self.steps += other.steps;
        self.seconds += other.seconds;
        self.runs += other.runs;
    }
}

/// The training speeds a grid's runs have logged, by label and dataset.
#[derive(Debug, Clone, Default)]
pub struct Speeds {
    by_label_dataset: BTreeMap<(String, String), Timed>,
}

impl Speeds {
    /// Reads the `log.jsonl` of every run of `runs` that has one.
    pub fn measure(runs: &[SweepRun]) -> Result<Speeds, SweepError> {
        let mut speeds = Speeds::default();
        for run in runs {
            if !run.records_path().is_file() {
                continue;
            }
            let (steps, seconds) = read_log(run)?.train_time();
            if seconds > 0.0 {
                let timed = Timed {
                    steps,
                    seconds,
                    runs: 1,
                };
                speeds.add(&run.label, &run.dataset, timed);
            }
        }
        Ok(speeds)
    }

    fn add(&mut self, label: &str, dataset: &str, timed: Timed) {
        self.by_label_dataset
            .entry((label.to_string(), dataset.to_string()))
            .or_default()
            .add(timed);
    }

    /// The speed to plan `run` with: its label's runs on its dataset, else its label's runs
    /// on the other datasets pooled (`None`: no run of its label has logged a step).
    pub fn speed(&self, run: &SweepRun) -> Option<Speed> {
        let key = (run.label.clone(), run.dataset.clone());
        let (timed, same_dataset) = match self.by_label_dataset.get(&key) {
            Some(t) => (*t, true),
            None => {
                let mut pooled = Timed::default();
                for ((label, _), t) in &self.by_label_dataset {
                    if *label == run.label {
                        pooled.add(*t);
                    }
                }
                (pooled, false)
            }
        };
        (timed.seconds > 0.0).then(|| Speed {
            steps_per_s: timed.steps / timed.seconds,
            runs: timed.runs,
            same_dataset,
        })
    }
}

/// The gradient steps `run` has left in `state`: all of them when fresh, those after its
/// newest checkpoint when it resumes, none when finished.
pub fn steps_left(run: &SweepRun, state: &RunState) -> usize {
    match state {
        RunState::Done | RunState::Finished => 0,
        RunState::Fresh => run.steps,
        RunState::Resume { checkpoint } => {
            let done = checkpoint
                .file_name()
                .and_then(|n| n.to_str())
                .and_then(checkpoint_step)
                .unwrap_or(0);
            run.steps.saturating_sub(done)
        }
    }
}

/// A duration for a plan: minutes under two hours, else hours.
pub fn duration_words(seconds: f64) -> String {
    if seconds < 7200.0 {
        format!("{:.0} min", (seconds / 60.0).max(1.0))
    } else {
        format!("{:.1} h", seconds / 3600.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::algo::Algo;
    use std::path::PathBuf;

    fn run(label: &str, dataset: &str) -> SweepRun {
        SweepRun {
            index: 0,
            dataset: dataset.into(),
            dataset_path: PathBuf::from(format!("{dataset}.hdf5")),
            label: label.into(),
            algo: Algo::Reg,
            seed: 0,
            steps: 100_000,
            dir: PathBuf::from("unused"),
            train_args: vec![],
            settings: toml::Table::new(),
        }
    }

    fn timed(steps: f64, seconds: f64) -> Timed {
        Timed {
            steps,
            seconds,
            runs: 1,
        }
    }

    #[test]
    fn a_run_is_timed_by_its_dataset_first_then_by_its_label_elsewhere() {
        let mut s = Speeds::default();
        s.add("reg", "hopper", timed(1000.0, 100.0));
        s.add("reg", "hopper", timed(3000.0, 100.0));
        s.add("reg", "walker2d", timed(1000.0, 50.0));
        s.add("bc", "walker2d", timed(1000.0, 10.0));
        // Pooled as steps over seconds, not as a mean of the runs' rates.
        let hopper = s.speed(&run("reg", "hopper")).unwrap();
        assert_eq!(hopper.steps_per_s, 20.0);
        assert_eq!((hopper.runs, hopper.same_dataset), (2, true));
        let cheetah = s.speed(&run("reg", "halfcheetah")).unwrap();
        assert_eq!(cheetah.steps_per_s, 5000.0 / 250.0);
        assert_eq!((cheetah.runs, cheetah.same_dataset), (3, false));
        assert_eq!(s.speed(&run("bc", "walker2d")).unwrap().steps_per_s, 100.0);
        assert_eq!(s.speed(&run("iql", "walker2d")), None);
    }

    #[test]
    fn steps_left_come_from_the_newest_checkpoint() {
        let r = run("reg", "hopper");
        let resume = |name: &str| RunState::Resume {
            checkpoint: PathBuf::from("runs/x").join(name),
        };
        assert_eq!(steps_left(&r, &RunState::Fresh), 100_000);
        assert_eq!(steps_left(&r, &resume("ckpt_30000.safetensors")), 70_000);
        assert_eq!(steps_left(&r, &RunState::Done), 0);
        assert_eq!(steps_left(&r, &RunState::Finished), 0);
    }

    #[test]
    fn durations_read_in_minutes_then_hours() {
        assert_eq!(duration_words(20.0), "1 min");
        assert_eq!(duration_words(1500.0), "25 min");
        assert_eq!(duration_words(7200.0), "2.0 h");
        assert_eq!(duration_words(45_000.0), "12.5 h");
    }
}
