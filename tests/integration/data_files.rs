//! D4RL datasets through the library: the committed h5py fixtures (every layout variant),
//! `qlearning_dataset` semantics on hand-made tables, stitching, IQL preprocessing, and the
//! native collector round-tripped through HDF5.

use reg::data::collect::{collect, CollectConfig};
use reg::data::preprocess::ACTION_CLIP;
use reg::data::{
    hdf5io, load_training_data, Dataset, DatasetWriter, Preprocessing, ReadOptions, Table,
};
use reg::envs::EnvKind;
use reg::policy::{Policy, RandomPolicy};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

fn fixture(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name)
}

// The closed formulas scripts/make_fixtures.py writes (evaluated in f64 like numpy).
fn obs_f64(i: usize, j: usize) -> f64 {
    ((7 * i + 3 * j) % 101) as f64 / 100.0 - 0.5
}
fn action_f64(i: usize, j: usize) -> f64 {
    ((5 * i + 11 * j) % 41) as f64 / 20.0 - 1.0
}
fn reward_f64(i: usize) -> f64 {
    ((13 * i) % 17) as f64 / 10.0
}
fn table(n: usize, w: usize, f: impl Fn(usize, usize) -> f64) -> Vec<f32> {
    (0..n)
        .flat_map(|i| (0..w).map(move |j| (i, j)))
        .map(|(i, j)| f(i, j) as f32)
        .collect()
}
fn flags(n: usize, rows: &[usize]) -> Vec<bool> {
    (0..n).map(|i| rows.contains(&i)).collect()
}
/// Stored next obs: the following row inside an episode, the formula at 5000 + i at its end.
fn next_obs(n: usize, w: usize, ends: &[usize]) -> Vec<f32> {
    table(n, w, |i, j| {
        if ends.contains(&i) || i == n - 1 {
            obs_f64(5000 + i, j)
        } else {
            obs_f64(i + 1, j)
        }
    })
}

#[test]
fn hopper_medium_fixture_reads_d4rl_float32_layout() {
    let path = fixture("hopper_medium-v2.hdf5");
    let d = Dataset::read(&path, ReadOptions { infos: true }).unwrap();
    let n = 300;
    assert_eq!((d.len(), d.obs_dim, d.act_dim), (n, 11, 3));
    assert_eq!(d.observations, table(n, 11, obs_f64));
    assert_eq!(d.actions, table(n, 3, action_f64));
    // (N, 1) rewards squeezed to (N,).
    assert_eq!(
        d.rewards,
        (0..n).map(|i| reward_f64(i) as f32).collect::<Vec<_>>()
    );
    assert_eq!(d.terminals, flags(n, &[119]));
    assert_eq!(d.timeouts, Some(flags(n, &[219])));
    assert_eq!(d.next_observations, Some(next_obs(n, 11, &[119, 219])));
    assert_eq!(d.infos["qpos"].width, 6);
    assert_eq!(
        d.infos["qpos"].data,
        table(n, 6, |i, j| (i + j) as f64 / 1000.0)
    );
    assert_eq!(
        d.infos["qvel"].data,
        table(n, 6, |i, j| (i as f64 - j as f64) / 1000.0)
    );
    assert!(d.infos["action_log_probs"].one_d);
    assert_eq!(d.metadata["metadata/algorithm"], "SAC");
    assert_eq!(d.metadata["metadata/iteration"], "1000");
    assert_eq!(d.metadata["metadata/policy/nonlinearity"], "relu");
    assert!(d.metadata["metadata/policy/fc0/weight"].contains("[256, 11]"));
    assert_eq!(d.env_kind().map(EnvKind::name), Some("hopper"));
    d.validate(Some(("hopper", 11, 3))).unwrap();

    let s = d.summary();
    assert_eq!(
        (s.rows, s.transitions, s.episodes, s.terminals, s.timeouts),
        (300, 298, 3, 1, Some(1))
    );
    let (t, episodes) = d.into_transitions();
    // Rows 0..=119 (terminal), 120..=218 (ends before the dropped timeout row 219), 220..=298.
    assert_eq!(episodes, vec![0..120, 120..219, 219..298]);
    assert_eq!(t.len(), 298);
    let ret = |rows: std::ops::Range<usize>| rows.map(|i| reward_f64(i) as f32 as f64).sum::<f64>();
    let returns = [ret(0..120), ret(120..219), ret(220..299)];
    let (lo, hi) = returns
        .iter()
        .fold((f64::MAX, f64::MIN), |(l, h), &r| (l.min(r), h.max(r)));
    assert!((s.return_min.unwrap() - lo).abs() < 1e-9 && (s.return_max.unwrap() - hi).abs() < 1e-9);
    assert!((s.return_mean.unwrap() - returns.iter().sum::<f64>() / 3.0).abs() < 1e-9);
    let norm = s.normalized.as_ref().expect("hopper has reference scores");
    assert!((norm.max - 100.0 * (hi + 20.272305) / (3234.3 + 20.272305)).abs() < 1e-9);
    // Per transition: each kept row counts its episode's return (120, 99 and 79 kept rows).
    let per_row = (120.0 * returns[0] + 99.0 * returns[1] + 79.0 * returns[2]) / 298.0;
    assert!((s.return_per_transition_mean.unwrap() - per_row).abs() < 1e-9);
    let per_row_norm = 100.0 * (per_row + 20.272305) / (3234.3 + 20.272305);
    assert!((norm.per_transition_mean - per_row_norm).abs() < 1e-9);
}

#[test]
fn medium_replay_fixture_float64_and_unflagged_episode_end() {
    let d = Dataset::read(
        &fixture("hopper_medium_replay-v2.hdf5"),
        ReadOptions { infos: true },
    )
    .unwrap();
    let n = 250;
    // float64 on disk, f32 in memory: each value is the f64 rounded once.
    assert_eq!(d.observations, table(n, 11, obs_f64));
    assert_eq!(d.actions, table(n, 3, action_f64));
    assert_eq!(
        d.rewards,
        (0..n).map(|i| reward_f64(i) as f32).collect::<Vec<_>>()
    );
    assert_eq!(d.next_observations, Some(next_obs(n, 11, &[99, 199, 224])));
    assert_eq!(
        d.infos["qvel"].data,
        table(n, 6, |i, j| (i as f64 - j as f64) / 1000.0)
    );
    d.validate(Some(("hopper", 11, 3))).unwrap();
    let (t, episodes) = d.into_transitions();
    // The end at row 224 carries no flag: only next_observations[224] != observations[225].
    assert_eq!(episodes, vec![0..100, 100..199, 199..224, 224..248]);
    assert_eq!(t.len(), 248);
}

#[test]
fn antmaze_fixture_float_terminals_no_next_observations() {
    let path = fixture("antmaze_umaze-v2.hdf5");
    let d = Dataset::read(&path, ReadOptions { infos: true }).unwrap();
    assert_eq!((d.len(), d.obs_dim, d.act_dim), (400, 29, 8));
    assert_eq!(d.terminals, flags(400, &[50, 51, 52]));
    assert_eq!(d.timeouts, Some(flags(400, &[199, 399])));
    assert!(d.next_observations.is_none());
    assert_eq!(d.infos["goal"].data[..2], [0.75, 8.75]);
    assert!(d.metadata.is_empty());
    let kind = d.env_kind().expect("antmaze_umaze-v2 resolves");
    assert_eq!(Preprocessing::for_env(kind), Preprocessing::AntMaze);
    let (t, episodes) = d.clone().into_transitions();
    assert_eq!(episodes, vec![0..51, 51..52, 52..53, 53..199, 199..398]);
    // next obs comes from the following row even without a stored next_observations key.
    assert_eq!(t.next_observations[..29], d.observations[29..58]);

    let td = load_training_data(&path, None).unwrap();
    assert_eq!(td.preprocessing, Preprocessing::AntMaze);
    assert_eq!(td.episodes, episodes);
    let r = &td.transitions.rewards;
    assert_eq!((r[50], r[51], r[0]), (0.0, 0.0, -1.0)); // r - 1
    assert!(td
        .transitions
        .actions
        .iter()
        .all(|a| a.abs() <= ACTION_CLIP));
    assert!(td.report.actions_clipped > 0); // the fixture's actions reach ±1
}

#[test]
fn one_info_loads_after_a_read_without_infos() {
    let path = fixture("antmaze_umaze-v2.hdf5");
    let whole = Dataset::read(&path, ReadOptions { infos: true }).unwrap();
    let mut d = Dataset::read(&path, ReadOptions::default()).unwrap();
    assert!(d.infos.is_empty() && d.info_keys.contains(&"infos/qpos".to_string()));
    d.load_info("qpos").unwrap();
    assert_eq!(d.infos.keys().collect::<Vec<_>>(), ["qpos"]);
    assert_eq!(d.infos["qpos"], whole.infos["qpos"]);
    // A name the file lacks leaves the dataset as it was.
    d.load_info("no_such_info").unwrap();
    assert_eq!(d.infos.len(), 1);
    // A dataset whose rows differ from its file's (cut after reading) is refused.
    let mut cut = Dataset::read(&path, ReadOptions::default()).unwrap();
    cut.rewards.truncate(10);
    let err = cut.load_info("goal").unwrap_err().to_string();
    assert!(err.contains("infos/goal has 400 rows"), "{err}");
}

/// A hand-made table: obs[i] = [i, -i], act[i] = [i / 10], r[i] = i.
fn hand_made(terminals: &[usize], timeouts: &[usize], n: usize) -> Dataset {
    Dataset {
        path: PathBuf::from("hand-made.hdf5"),
        obs_dim: 2,
        act_dim: 1,
        observations: (0..n).flat_map(|i| [i as f32, -(i as f32)]).collect(),
        actions: (0..n).map(|i| i as f32 / 10.0).collect(),
        rewards: (0..n).map(|i| i as f32).collect(),
        terminals: flags(n, terminals),
        timeouts: Some(flags(n, timeouts)),
        next_observations: None,
        info_keys: vec![],
        infos: BTreeMap::new(),
        metadata: BTreeMap::new(),
    }
}

#[test]
fn qlearning_dataset_semantics_on_hand_made_table() {
    // Episode 0: rows 0..=2 (terminal at 2); episode 1: rows 3..=5 (timeout at 5); rows 6..=7.
    let (t, episodes) = hand_made(&[2], &[5], 8).into_transitions();
    let kept = [0usize, 1, 2, 3, 4, 6]; // timeout row 5 and last row 7 dropped
    assert_eq!(t.len(), kept.len());
    assert_eq!(t.rewards, kept.map(|i| i as f32).to_vec());
    assert_eq!(t.actions, kept.map(|i| i as f32 / 10.0).to_vec());
    assert_eq!(
        t.observations,
        kept.iter()
            .flat_map(|&i| [i as f32, -(i as f32)])
            .collect::<Vec<_>>()
    );
    // next obs = the following raw row, also across the terminal (masked by done).
    let next: Vec<f32> = kept
        .iter()
        .flat_map(|&i| [(i + 1) as f32, -((i + 1) as f32)])
        .collect();
    assert_eq!(t.next_observations, next);
    assert_eq!(t.dones, vec![0.0, 0.0, 1.0, 0.0, 0.0, 0.0]);
    assert_eq!(episodes, vec![0..3, 3..5, 5..6]);
    assert_eq!((t.obs_dim, t.act_dim), (2, 1));
}

#[test]
fn qlearning_without_timeouts_key_keeps_all_but_last() {
    let mut d = hand_made(&[1], &[], 4);
    d.timeouts = None;
    let (t, episodes) = d.into_transitions();
    assert_eq!(t.len(), 3);
    assert_eq!(t.dones, vec![0.0, 1.0, 0.0]);
    assert_eq!(episodes, vec![0..2, 2..3]);
}

#[test]
fn concat_cuts_first_dataset_after_its_last_episode_end() {
    // A: terminal at 2, timeout at 5, then 3 rows of an unfinished episode.
    let a = hand_made(&[2], &[5], 9);
    let mut b = hand_made(&[1], &[], 4);
    b.rewards = vec![100.0, 101.0, 102.0, 103.0];
    let c = Dataset::concat(&a, &b).unwrap();
    assert_eq!(c.len(), 6 + 4);
    assert_eq!(
        c.rewards,
        vec![0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 100.0, 101.0, 102.0, 103.0]
    );
    assert_eq!(c.terminals, flags(10, &[2, 7]));
    assert_eq!(c.timeouts, Some(flags(10, &[5])));
    assert_eq!(c.observations[12..14], [0.0, -0.0]);

    // Through a file and back: identical arrays.
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("stitched.hdf5");
    hdf5io::write(&out, &c, &[]).unwrap();
    let back = Dataset::read(&out, ReadOptions { infos: true }).unwrap();
    assert_eq!(back.observations, c.observations);
    assert_eq!(back.rewards, c.rewards);
    assert_eq!(back.terminals, c.terminals);
    assert_eq!(back.timeouts, c.timeouts);

    let wide = hand_made(&[], &[], 3);
    let mut narrow = wide.clone();
    narrow.obs_dim = 1;
    assert!(Dataset::concat(&wide, &narrow).is_err());
}

#[test]
fn locomotion_preprocessing_scales_by_return_range_and_clips_actions() {
    // Episodes [0, 1, 2] (return 3) and [3, 4] (return 7): range 4, scale 250.
    let (mut t, episodes) = hand_made(&[2], &[], 6).into_transitions();
    t.actions = vec![1.0, -1.0, 0.5, 0.999_999, -2.0];
    let r = Preprocessing::Locomotion.apply(&mut t, &episodes).unwrap();
    assert_eq!(
        (r.return_min, r.return_max, r.reward_scale),
        (3.0, 7.0, 250.0)
    );
    assert_eq!(t.rewards, vec![0.0, 250.0, 500.0, 750.0, 1000.0]);
    assert_eq!(
        t.actions,
        vec![ACTION_CLIP, -ACTION_CLIP, 0.5, ACTION_CLIP, -ACTION_CLIP]
    );
    assert_eq!(r.actions_clipped, 4);

    let (mut one, eps) = hand_made(&[], &[], 4).into_transitions();
    let err = Preprocessing::Locomotion.apply(&mut one, &eps).unwrap_err();
    assert!(err.to_string().contains("undefined"), "{err}");
}

#[test]
fn writer_dropped_unfinished_leaves_no_file() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("never.hdf5");
    {
        let mut w = DatasetWriter::create(&out).unwrap();
        w.add_column("rewards", 0, false).unwrap();
        w.append_f32("rewards", &[1.0, 2.0]).unwrap();
    }
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
}

/// A second writer of the same target is refused and leaves the first one's file whole
/// (libhdf5 would truncate it, and the first would rename the corrupt file into place); the
/// `.partial` and `.partial.lock` that a writer that died left are taken over.
#[test]
fn a_second_writer_of_one_target_is_refused() {
    // Every open here, under the guard: a child another test spawns holds none of them.
    let _g = crate::train_support::hdf5_guard();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("shared.hdf5");
    let mut first = DatasetWriter::create(&out).unwrap();
    first.add_column("rewards", 0, false).unwrap();
    let rewards: Vec<f32> = (0..50_000).map(|i| i as f32).collect();
    first.append_f32("rewards", &rewards).unwrap();
    let err = DatasetWriter::create(&out)
        .err()
        .expect("a second writer")
        .to_string();
    assert!(
        err.contains("shared.hdf5: is already being written")
            && err.contains("shared.hdf5.partial.lock is held by its writer"),
        "{err}"
    );
    first.append_f32("rewards", &[1.0]).unwrap();
    assert_eq!(first.finish().unwrap(), 50_001);
    let read = hdf5::File::open(&out).unwrap();
    let got: Vec<f32> = read.dataset("rewards").unwrap().read_raw().unwrap();
    assert_eq!(&got[..50_000], &rewards[..]);
    drop(read);

    let stale = dir.path().join("stale.hdf5");
    std::fs::write(
        dir.path().join("stale.hdf5.partial"),
        b"left by a killed writer",
    )
    .unwrap();
    std::fs::write(dir.path().join("stale.hdf5.partial.lock"), b"").unwrap();
    let mut w = DatasetWriter::create(&stale).unwrap();
    w.add_column("rewards", 0, false).unwrap();
    w.append_f32("rewards", &[3.0]).unwrap();
    assert_eq!(w.finish().unwrap(), 1);
    let mut left: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    left.sort();
    assert_eq!(left, ["shared.hdf5", "stale.hdf5"]);
}

/// libhdf5 opens files inheritable and locks them; reg marks its descriptors close-on-exec, so
/// a child started while a file is being written holds no descriptor of it (without that, the
/// child keeps the file locked, and the next open fails with "unable to lock file", until the
/// child exits). Linux: the child's descriptors are read from /proc.
#[test]
fn a_child_started_during_a_write_does_not_hold_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("written.hdf5");
    let mut w = DatasetWriter::create(&out).unwrap();
    w.add_column("rewards", 0, false).unwrap();
    let mut child = crate::train_support::spawn(std::process::Command::new("sleep").arg("30"));
    let fds: Vec<String> = std::fs::read_dir(format!("/proc/{}/fd", child.id()))
        .unwrap()
        .filter_map(|e| std::fs::read_link(e.ok()?.path()).ok())
        .map(|p| p.display().to_string())
        .collect();
    w.append_f32("rewards", &[1.0, 2.0]).unwrap();
    w.finish().unwrap();
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(
        !fds.iter().any(|f| f.contains("written.hdf5")),
        "the child inherited the file: {fds:?}"
    );
}

fn collect_to(env: &str, steps: usize, seed: u64, out: &Path) -> reg::data::collect::CollectStats {
    let mut e = reg::envs::make(env).unwrap();
    let policy = RandomPolicy::new(e.obs_dim(), e.act_dim());
    let cfg = CollectConfig {
        steps: Some(steps),
        episodes: None,
        seed,
        noise: 0.0,
        algorithm: "random".into(),
        deterministic: false,
    };
    collect(e.as_mut(), &policy, &cfg, out, &mut |_| {}).unwrap()
}

#[test]
fn collect_round_trip_matches_a_manual_rollout() {
    use rand::SeedableRng;
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("hopper-random.hdf5");
    let steps = 600;
    let stats = collect_to("hopper", steps, 7, &out);
    assert!(stats.terminals > 5, "random hopper falls often: {stats:?}");
    let d = Dataset::read(&out, ReadOptions { infos: true }).unwrap();
    assert_eq!(d.len(), steps);
    assert!(!dir.path().join("hopper-random.hdf5.partial").exists());

    // The same rollout by hand: reset(Some(seed)) once, policy RNG on stream 1.
    let mut env = reg::envs::make("hopper").unwrap();
    let policy = RandomPolicy::new(11, 3);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    rng.set_stream(1);
    let mut obs = env.reset(Some(7)).unwrap();
    let (mut o, mut nx, mut a, mut r, mut term, mut qp, mut qv, mut lp) = (
        vec![],
        vec![],
        vec![],
        vec![],
        vec![],
        vec![],
        vec![],
        vec![],
    );
    for _ in 0..steps {
        let s = policy.sample(&obs, &mut rng);
        o.extend(obs.iter().map(|&x| x as f32));
        qp.extend(env.qpos().iter().map(|&x| x as f32));
        qv.extend(env.qvel().iter().map(|&x| x as f32));
        let st = env.step(&s.action).unwrap();
        nx.extend(st.obs.iter().map(|&x| x as f32));
        a.extend(s.action.iter().map(|&x| x as f32));
        r.push(st.reward as f32);
        term.push(st.terminated);
        lp.push(s.log_prob as f32);
        obs = if st.terminated {
            env.reset(None).unwrap()
        } else {
            st.obs
        };
    }
    assert_eq!(d.observations, o);
    assert_eq!(d.next_observations, Some(nx));
    assert_eq!(d.actions, a);
    assert_eq!(d.rewards, r);
    assert_eq!(d.terminals, term);
    assert_eq!(d.timeouts, Some(vec![false; steps]));
    assert_eq!(d.infos["qpos"].data, qp);
    assert_eq!(d.infos["qvel"].data, qv);
    assert_eq!(d.infos["action_log_probs"].data, lp);
    // infos/qpos is the state BEFORE the step: hopper obs[0:5] = qpos[1:6], obs[5:11] = qvel.
    for i in 0..steps {
        assert_eq!(
            d.observations[i * 11..i * 11 + 5],
            d.infos["qpos"].data[i * 6 + 1..i * 6 + 6]
        );
        assert_eq!(
            d.observations[i * 11 + 5..i * 11 + 11],
            d.infos["qvel"].data[i * 6..i * 6 + 6]
        );
    }
    assert_eq!(d.metadata["metadata/env"], "hopper");
    assert_eq!(d.metadata["metadata/seed"], "7");
    assert_eq!(d.metadata["metadata/policy"], "random");
    d.validate(Some(("hopper", 11, 3))).unwrap();
}

#[test]
fn collect_marks_the_step_cap_as_timeout_never_terminal() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("halfcheetah-random.hdf5");
    let stats = collect_to("halfcheetah", 2100, 3, &out);
    assert_eq!((stats.episodes, stats.timeouts, stats.terminals), (2, 2, 0));
    let d = Dataset::read(&out, ReadOptions::default()).unwrap();
    assert_eq!(d.timeouts, Some(flags(2100, &[999, 1999])));
    assert_eq!(d.terminals, vec![false; 2100]);
    // After a timeout the next row starts a fresh episode: next_obs[999] != obs[1000].
    let next = d.next_observations.as_ref().unwrap();
    assert_ne!(
        next[999 * 17..1000 * 17],
        d.observations[1000 * 17..1001 * 17]
    );
    let s = d.summary();
    assert_eq!((s.transitions, s.episodes), (2097, 3));
}

#[test]
fn collect_antmaze_writes_the_goal() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("antmaze.hdf5");
    collect_to("antmaze-umaze", 40, 5, &out);
    let d = Dataset::read(&out, ReadOptions { infos: true }).unwrap();
    let goal: &Table = &d.infos["goal"];
    assert_eq!((goal.width, goal.data.len()), (2, 80));
    let mut env = reg::envs::make("antmaze-umaze").unwrap();
    env.reset(Some(5)).unwrap();
    let g = env.goal().unwrap();
    assert_eq!(goal.data[..2], [g[0] as f32, g[1] as f32]);
    assert_eq!(d.obs_dim, 29);
    assert_eq!(d.infos["qpos"].width, 15);
    assert_eq!(d.infos["qvel"].width, 14);
}

#[test]
fn collect_stops_after_the_requested_episodes_and_noise_keeps_actions_in_the_box() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("hopper.hdf5");
    let mut e = reg::envs::make("hopper").unwrap();
    let policy = RandomPolicy::new(11, 3);
    let cfg = CollectConfig {
        steps: None,
        episodes: Some(3),
        seed: 11,
        noise: 0.5,
        algorithm: "random".into(),
        deterministic: false,
    };
    let stats = collect(e.as_mut(), &policy, &cfg, &out, &mut |_| {}).unwrap();
    assert_eq!(stats.episodes, 3);
    let d = Dataset::read(&out, ReadOptions::default()).unwrap();
    assert_eq!(d.len(), stats.steps);
    assert!(
        d.terminals[d.len() - 1],
        "ends on the third episode's terminal"
    );
    assert_eq!(d.terminals.iter().filter(|&&t| t).count(), 3);
    assert!(d.actions.iter().all(|a| a.abs() <= 1.0));
    assert!(
        d.actions.iter().any(|a| a.abs() == 1.0),
        "sigma 0.5 noise gets clipped somewhere"
    );
}
