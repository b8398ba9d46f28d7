//! A file made ready for the trainer: its env resolved and checked, its rows turned into
//! transitions and preprocessed.

use super::{
    minari, preprocess, DataError, Dataset, Preprocessing, ReadOptions, RewardScale, Transitions,
};
use crate::envs::EnvKind;
use std::ops::Range;
use std::path::Path;

/// A dataset ready for training.
#[derive(Debug, Clone)]
pub struct TrainingData {
    /// Preprocessed transitions.
    pub transitions: Transitions,
    /// Each episode's rows in `transitions`, in file order.
    pub episodes: Vec<Range<usize>>,
    /// The env the dataset belongs to.
    pub env: EnvKind,
    /// What was applied.
    pub preprocessing: Preprocessing,
    /// Facts about the preprocessing (episode count, reward scale).
    pub report: preprocess::Report,
    /// What made the file, when reg did ([`Dataset::generated_by`]).
    pub generated_by: Option<String>,
    /// The dataset's own score references (Minari's `ref_min_score`, `ref_max_score`).
    pub score_reference: Option<[f64; 2]>,
    /// Minari's `dataset_id`, for a Minari dataset (or one converted from one).
    pub minari_id: Option<String>,
}

/// A file's locomotion reward scale beside the one D4RL's file of the same name gets: the
/// preprocessing divides by each file's episode-return range, and Table 2's α values assume
/// D4RL's (docs/RESULTS.md, "Halfcheetah: the reward scale").
#[derive(Debug, Clone, Copy)]
pub struct ScaleAgainstD4rl {
    /// D4RL's statistics for the file's name.
    pub d4rl: &'static super::d4rl::D4rlStats,
    /// The reward scale D4RL's file gets.
    pub d4rl_scale: f64,
    /// This file's scale divided by D4RL's: an α acts here as α / ratio would on D4RL's file.
    pub ratio: f64,
}

impl TrainingData {
    /// How `file`'s reward scale (this data's) compares with D4RL's file of the same name;
    /// `None` unless the locomotion preprocessing applies and D4RL's return range is known.
    pub fn scale_against_d4rl(&self, file: &Path) -> Option<ScaleAgainstD4rl> {
        if self.preprocessing != Preprocessing::Locomotion {
            return None;
        }
        let d4rl = super::d4rl::stats_for_file(file)?;
        let d4rl_scale = d4rl.reward_scale()?;
        Some(ScaleAgainstD4rl {
            d4rl,
            d4rl_scale,
            ratio: self.report.reward_scale / d4rl_scale,
        })
    }

    /// The fraction of the transitions whose (preprocessed) reward lies below `alpha`. Where Q
    /// barely depends on the action, REG's value loss puts V about α below Q, so a step
    /// worth r that continues is worth about (r − γα)/(1 − γ) and one that ends the episode
    /// r: ending wins wherever r < α (docs/RESULTS.md, "Rewards below α").
    pub fn fraction_of_rewards_below(&self, alpha: f64) -> f64 {
        let r = &self.transitions.rewards;
        let n = r.iter().filter(|&&x| (x as f64) < alpha).count();
        n as f64 / r.len().max(1) as f64
    }

    /// Whether any transition ends its episode in a terminal (a fall), where a step can end
    /// an episode at all.
    pub fn has_terminals(&self) -> bool {
        self.transitions.dones.iter().any(|&d| d > 0.5)
    }

    /// Rescales the rewards of `file` (this data's) from the file's own rule to `scale`
    /// (a no-op for [`RewardScale`]'s default), and the report with them. Refused where the
    /// rewards are not scaled (AntMaze's `r − 1`) and, for `d4rl`, where D4RL's scale for
    /// the file's name is unknown.
    pub fn apply_reward_scale(&mut self, file: &Path, scale: RewardScale) -> Result<(), DataError> {
        let bad = |what: String| Err(DataError::Invalid(format!("reward_scale {scale}: {what}")));
        if scale.is_file() {
            return Ok(());
        }
        scale.check().map_err(DataError::Invalid)?;
        if self.preprocessing != Preprocessing::Locomotion {
            return bad(format!(
                "{}: AntMaze rewards are shifted (r - 1), not scaled; only \"file\" applies",
                file.display()
            ));
        }
        let target = match scale {
            RewardScale::Factor(f) => f,
            // `d4rl` (`file` returned above).
            RewardScale::Rule(_) => match self.scale_against_d4rl(file) {
                Some(s) => s.d4rl_scale,
                None => return bad(format!(
                    "{}: not the name of a D4RL locomotion file whose return range is known ({{hopper,walker2d,halfcheetah}}-{{medium,medium-replay,expert,medium-expert}}-v2); give the factor as a number instead",
                    file.display()
                )),
            },
        };
        let by = target / self.report.reward_scale;
        for r in &mut self.transitions.rewards {
            *r = (*r as f64 * by) as f32;
        }
        self.report.reward_scale = target;
        Ok(())
    }
}

/// Reads, validates, converts and preprocesses a dataset for training: the env comes from
/// `env` (a name) or else from the file (name or `metadata/env`).
pub fn load_training_data(file: &Path, env: Option<&str>) -> Result<TrainingData, DataError> {
    load_training_data_trusting(file, env, false)
}

/// [`load_training_data`]; `trust_flag` as in [`resolve_env`].
pub fn load_training_data_trusting(
    file: &Path,
    env: Option<&str>,
    trust_flag: bool,
) -> Result<TrainingData, DataError> {
    training_data_from(
        Dataset::read(file, ReadOptions::default())?,
        env,
        trust_flag,
    )
}

/// The environment a dataset is for: `env` (the `--env` flag) when given, else the file
/// name (`hopper-medium-v2.hdf5`), else `metadata/env`. Where two of the three name
/// different environments the error lists them all: a file named as one env that holds
/// another's data, or a flag that contradicts the file, would otherwise train with the wrong
/// preset or be evaluated in the wrong env. `trust_flag` takes `env` over the file.
pub fn resolve_env(d: &Dataset, env: Option<&str>, trust_flag: bool) -> Result<EnvKind, DataError> {
    use crate::envs::registry::resolve;
    let file = d.path.display();
    let flag = match env {
        Some(name) => Some(resolve(name).map_err(|e| DataError::Invalid(format!("--env: {e}")))?),
        None => None,
    };
    let file_name = d.path.file_name().map(|n| n.to_string_lossy().into_owned());
    let by_name = file_name.as_deref().and_then(|n| resolve(n).ok());
    let meta = d.metadata.get("metadata/env");
    let by_meta = meta.and_then(|m| resolve(m).ok());
    let known: Vec<EnvKind> = [flag, by_name, by_meta].into_iter().flatten().collect();
    let agree = known.windows(2).all(|w| w[0].same_env(w[1]));
    let flag_wins = trust_flag && flag.is_some();
    if !(agree || flag_wins) {
        let say = |k: Option<EnvKind>, raw: Option<&str>| match (k, raw) {
            (Some(k), _) => k.name().to_string(),
            (None, Some(r)) => format!("{r:?} (no known env)"),
            (None, None) => "nothing".to_string(),
        };
        return Err(DataError::Invalid(format!(
            "{file}: which environment is it? --env says {}, the file name says {}, metadata/env says {}; rename the file or fix metadata/env, or pass --trust-env to take --env's",
            say(flag, env),
            say(by_name, None),
            say(by_meta, meta.map(String::as_str)),
        )));
    }
    known.first().copied().ok_or_else(|| {
        DataError::Invalid(match meta {
            Some(m) => format!(
                "{file}: metadata/env is {m:?}, not a known environment, and the file name says none: pass --env"
            ),
            None => format!(
                "{file}: cannot tell the environment from the file name or metadata/env: pass --env"
            ),
        })
    })
}

/// [`load_training_data`] for a dataset already in memory (consumed: its buffers become the
/// transitions'); `trust_flag` as in [`resolve_env`].
pub fn training_data_from(
    d: Dataset,
    env: Option<&str>,
    trust_flag: bool,
) -> Result<TrainingData, DataError> {
    let file = d.path.clone();
    let generated_by = d.generated_by();
    let score_reference = minari::reference_scores(&d.metadata).map(|(lo, hi)| [lo, hi]);
    let minari_id = d.minari_id().map(String::from);
    let kind = resolve_env(&d, env, trust_flag)?;
    let spec = kind.spec();
    d.validate(Some((kind.name(), spec.obs_dim, spec.act_dim)))?;
    let (mut transitions, episodes) = d.into_transitions();
    if transitions.is_empty() {
        return Err(DataError::Invalid(format!(
            "{}: no transitions to train on",
            file.display()
        )));
    }
    let preprocessing = Preprocessing::for_env(kind);
    let report = preprocessing
        .apply(&mut transitions, &episodes)
        .map_err(|e| DataError::Invalid(format!("{}: {e}", file.display())))?;
    Ok(TrainingData {
        transitions,
        episodes,
        env: kind,
        preprocessing,
        report,
        generated_by,
        score_reference,
        minari_id,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn data(preprocessing: Preprocessing, reward_scale: f64) -> TrainingData {
        TrainingData {
            transitions: Transitions::default(),
            episodes: Vec::new(),
            env: crate::envs::registry::resolve("halfcheetah").unwrap(),
            preprocessing,
            report: preprocess::Report {
                episodes: 1,
                return_min: 0.0,
                return_max: 1000.0 / reward_scale,
                reward_scale,
                reward_shift: 0.0,
                actions_clipped: 0,
            },
            generated_by: None,
            score_reference: None,
            minari_id: None,
        }
    }

    #[test]
    fn the_scale_is_compared_with_d4rls_file_of_the_same_name_only_for_locomotion() {
        let file = Path::new("data/calibrated/halfcheetah-medium-v2.hdf5");
        let d4rl = super::super::d4rl::stats_for_file(file).unwrap();
        let (lo, hi) = d4rl.return_range.unwrap();
        let s = data(Preprocessing::Locomotion, 2.0 * 1000.0 / (hi - lo))
            .scale_against_d4rl(file)
            .expect("a D4RL name and the locomotion preprocessing");
        assert_eq!(s.d4rl.name, "halfcheetah-medium-v2");
        assert!((s.ratio - 2.0).abs() < 1e-12, "ratio {}", s.ratio);
        assert!((s.d4rl_scale - 1000.0 / (hi - lo)).abs() < 1e-12);
        let none = data(Preprocessing::Locomotion, 1.0);
        assert!(none.scale_against_d4rl(Path::new("mine.hdf5")).is_none());
        let antmaze = data(Preprocessing::AntMaze, 1.0);
        assert!(antmaze.scale_against_d4rl(file).is_none());
    }

    #[test]
    fn rewards_are_rescaled_to_d4rls_factor_or_a_given_one() {
        let file = Path::new("halfcheetah-medium-v2.hdf5");
        let d4rl = super::super::d4rl::stats_for_file(file)
            .unwrap()
            .reward_scale()
            .unwrap();
        let mut d = data(Preprocessing::Locomotion, 2.0);
        d.transitions.rewards = vec![2.0, -4.0, 0.5];
        d.apply_reward_scale(file, RewardScale::default()).unwrap();
        assert_eq!(d.transitions.rewards, [2.0, -4.0, 0.5]);
        d.apply_reward_scale(file, "d4rl".parse().unwrap()).unwrap();
        assert_eq!(d.report.reward_scale, d4rl);
        for (r, raw) in d.transitions.rewards.iter().zip([1.0, -2.0, 0.25]) {
            assert!(((*r as f64) - raw * d4rl).abs() < 1e-6, "{r}");
        }
        d.apply_reward_scale(file, RewardScale::Factor(3.0))
            .unwrap();
        for (r, raw) in d.transitions.rewards.iter().zip([1.0, -2.0, 0.25]) {
            assert!(((*r as f64) - raw * 3.0).abs() < 1e-6, "{r}");
        }
        let unknown = d.apply_reward_scale(Path::new("mine.hdf5"), "d4rl".parse().unwrap());
        assert!(unknown.unwrap_err().to_string().contains("mine.hdf5"));
        let mut antmaze = data(Preprocessing::AntMaze, 1.0);
        let e = antmaze.apply_reward_scale(file, RewardScale::Factor(2.0));
        assert!(e.unwrap_err().to_string().contains("AntMaze"));
        for bad in ["0", "-1", "nan", "inf", "D4RL", ""] {
            assert!(bad.parse::<RewardScale>().is_err(), "{bad}");
        }
        let json = |s: RewardScale| serde_json::to_string(&s).unwrap();
        assert_eq!(json("d4rl".parse().unwrap()), "\"d4rl\"");
        assert_eq!(json(RewardScale::Factor(0.5)), "0.5");
        let back: RewardScale = serde_json::from_str("\"file\"").unwrap();
        assert!(back.is_file());
    }
}
