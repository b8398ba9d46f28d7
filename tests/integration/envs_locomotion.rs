//! Hopper, Walker2d, HalfCheetah and Ant behave as D4RL's `-v2` envs: reference trajectories
//! computed with MuJoCo 2.2.2 under gym/D4RL semantics are reproduced step for step, and
//! full headless episodes obey the time limit, termination rules, seeding and error rules.

use crate::common::{assert_close, load_json, numbers, start_from_fixture, vec_of};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use reg::envs::locomotion::{self, Robot};
use reg::envs::{self as envs, Env, EnvError};

const ROBOTS: [Robot; 4] = [
    Robot::Hopper,
    Robot::Walker2d,
    Robot::HalfCheetah,
    Robot::Ant,
];
const TOL: f64 = 1e-8;

fn random_action(rng: &mut ChaCha8Rng, n: usize) -> Vec<f64> {
    (0..n).map(|_| rng.random_range(-1.0..=1.0)).collect()
}

/// The termination rule of `environments.md` §2, written independently of the library:
/// `true` when the state is NOT healthy.
fn should_terminate(robot: Robot, qpos: &[f64], qvel: &[f64]) -> bool {
    let finite = qpos.iter().chain(qvel).all(|v| v.is_finite());
    match robot {
        Robot::Hopper => {
            let in_range = qpos[2..].iter().chain(qvel).all(|v| v.abs() < 100.0);
            !(finite && in_range && qpos[1] > 0.7 && qpos[2].abs() < 0.2)
        }
        Robot::Walker2d => !(qpos[1] > 0.8 && qpos[1] < 2.0 && qpos[2] > -1.0 && qpos[2] < 1.0),
        Robot::HalfCheetah => false,
        Robot::Ant => !(finite && qpos[2] >= 0.2 && qpos[2] <= 1.0),
    }
}

/// Reset noise half-width around `qpos0` (uniform) for each robot.
fn qpos_noise(robot: Robot) -> f64 {
    match robot {
        Robot::Hopper | Robot::Walker2d => 5e-3,
        Robot::HalfCheetah | Robot::Ant => 0.1,
    }
}

fn check_rollout(robot: Robot) {
    let fixture = load_json(&format!("rollouts/{}.json", robot.name()));
    let mut env = envs::make(robot.name()).unwrap();
    assert_eq!(
        env.spec().frame_skip as u64,
        fixture["frame_skip"].as_u64().unwrap()
    );
    assert_close("dt", &[env.dt()], &[fixture["dt"].as_f64().unwrap()], 1e-15);

    let obs0 = start_from_fixture(env.as_mut(), &fixture);
    assert_close("obs0", &obs0, &vec_of(&fixture, "obs0"), TOL);

    let steps = fixture["steps"].as_array().unwrap();
    assert!(!steps.is_empty());
    for (t, s) in steps.iter().enumerate() {
        let step = env.step(&vec_of(s, "action")).unwrap();
        let what = |field: &str| format!("{} step {t} {field}", robot.name());
        assert_close(&what("obs"), &step.obs, &vec_of(s, "obs"), TOL);
        assert_close(&what("reward"), &[step.reward], &numbers(&s["reward"]), TOL);
        assert_close(&what("qpos"), env.qpos(), &vec_of(s, "qpos"), TOL);
        assert_close(&what("qvel"), env.qvel(), &vec_of(s, "qvel"), TOL);
        assert_eq!(
            step.terminated,
            s["done"].as_bool().unwrap(),
            "{}",
            what("done")
        );
        assert!(!step.truncated, "{}", what("truncated"));
        // The fixture itself follows the written rule.
        assert_eq!(
            step.terminated,
            should_terminate(robot, env.qpos(), env.qvel()),
            "{}",
            what("rule")
        );
    }
}

#[test]
fn hopper_reproduces_reference_rollout() {
    check_rollout(Robot::Hopper);
}

#[test]
fn walker2d_reproduces_reference_rollout() {
    check_rollout(Robot::Walker2d);
}

#[test]
fn halfcheetah_reproduces_reference_rollout() {
    check_rollout(Robot::HalfCheetah);
}

#[test]
fn ant_reproduces_reference_rollout() {
    check_rollout(Robot::Ant);
}

#[test]
fn spec_dims_and_names() {
    let dims = [
        (Robot::Hopper, 11, 3),
        (Robot::Walker2d, 17, 6),
        (Robot::HalfCheetah, 17, 6),
        (Robot::Ant, 111, 8),
    ];
    for (robot, obs_dim, act_dim) in dims {
        let env = envs::make(robot.name()).unwrap();
        let spec = env.spec();
        assert_eq!(spec.name, robot.name());
        assert_eq!(
            (spec.obs_dim, spec.act_dim, spec.max_steps),
            (obs_dim, act_dim, 1000)
        );
        // D4RL dataset names resolve to the same env.
        let by_dataset = envs::make(&format!("{}-medium-v2", robot.name())).unwrap();
        assert_eq!(by_dataset.spec(), spec);
    }
}

/// A full 1000-step headless episode under random actions (stepping on past a termination,
/// as gym allows): `truncated` turns true exactly at step 1000, `terminated` is exactly the
/// written health rule on the post-step state, observations keep their width.
#[test]
fn full_random_episodes_follow_time_limit_and_termination_rules() {
    for robot in ROBOTS {
        for seed in [1_u64, 2] {
            let mut env = locomotion::make(robot).unwrap();
            let mut rng = ChaCha8Rng::seed_from_u64(100 + seed);
            let obs = env.reset(Some(seed)).unwrap();
            assert_eq!(obs.len(), env.obs_dim());
            assert_eq!(env.elapsed_steps(), 0);
            let mut first_termination = None;
            for t in 1..=1000 {
                let step = env.step(&random_action(&mut rng, env.act_dim())).unwrap();
                assert_eq!(step.obs.len(), env.obs_dim());
                assert!(step.obs.iter().all(|v| v.is_finite()));
                assert_eq!(env.elapsed_steps(), t);
                assert_eq!(step.truncated, t == 1000, "{} step {t}", robot.name());
                let rule = should_terminate(robot, env.qpos(), env.qvel());
                assert_eq!(
                    step.terminated,
                    rule,
                    "{} seed {seed} step {t}",
                    robot.name()
                );
                if step.terminated && first_termination.is_none() {
                    first_termination = Some(t);
                }
            }
            match robot {
                Robot::HalfCheetah => {
                    assert_eq!(first_termination, None, "HalfCheetah never terminates")
                }
                // A random hopper or walker falls well within an episode.
                Robot::Hopper | Robot::Walker2d => {
                    assert!(
                        first_termination.is_some(),
                        "{} seed {seed} never fell",
                        robot.name()
                    )
                }
                Robot::Ant => {}
            }
            // The next reset starts a fresh episode.
            env.reset(None).unwrap();
            assert_eq!(env.elapsed_steps(), 0);
            let step = env.step(&vec![0.0; env.act_dim()]).unwrap();
            assert!(!step.truncated);
        }
    }
}

/// Termination from states placed by hand, on both sides of each threshold.
#[test]
fn termination_rules_on_placed_states() {
    // (robot, qpos index, value, terminated after one zero-action step)
    let cases = [
        (Robot::Hopper, 2, 0.3, true),   // torso angle beyond 0.2
        (Robot::Hopper, 1, 0.5, true),   // torso below 0.7 (it cannot rise in 8 ms)
        (Robot::Hopper, 1, 1.25, false), // the initial pose is healthy
        (Robot::Walker2d, 2, 1.2, true),
        (Robot::Walker2d, 1, 2.5, true), // above 2.0
        (Robot::Walker2d, 1, 1.25, false),
        (Robot::HalfCheetah, 2, 3.0, false), // upside down still never terminates
        (Robot::Ant, 2, 1.5, true),          // torso above 1.0
        (Robot::Ant, 2, 0.75, false),
    ];
    for (robot, index, value, expected) in cases {
        let mut env = locomotion::make(robot).unwrap();
        env.reset(Some(0)).unwrap();
        let mut qpos = env.physics().model().qpos0().to_vec();
        qpos[index] = value;
        let nv = env.physics().model().nv();
        env.set_state(&qpos, &vec![0.0; nv]).unwrap();
        let step = env.step(&vec![0.0; env.act_dim()]).unwrap();
        assert_eq!(
            step.terminated,
            expected,
            "{} qpos[{index}] = {value}: qpos after {:?}",
            robot.name(),
            env.qpos()
        );
    }
    // Hopper's state-range check: a joint velocity of 150 is unhealthy.
    let mut env = locomotion::make(Robot::Hopper).unwrap();
    env.reset(Some(0)).unwrap();
    let qpos = env.physics().model().qpos0().to_vec();
    env.set_state(&qpos, &[0.0, 0.0, 0.0, 0.0, 0.0, 150.0])
        .unwrap();
    let step = env.step(&[0.0; 3]).unwrap();
    assert!(env.qvel()[5].abs() >= 100.0 && step.terminated);
}

#[test]
fn same_seed_same_trajectory_different_seed_different_reset() {
    let run = |robot: Robot, seed: u64| -> Vec<Vec<f64>> {
        let mut env = locomotion::make(robot).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut trace = vec![env.reset(Some(seed)).unwrap()];
        for _ in 0..200 {
            let step = env.step(&random_action(&mut rng, env.act_dim())).unwrap();
            let mut row = step.obs;
            row.extend([step.reward, f64::from(u8::from(step.terminated))]);
            row.extend_from_slice(env.qpos());
            trace.push(row);
        }
        trace
    };
    for robot in ROBOTS {
        let a = run(robot, 7);
        let b = run(robot, 7);
        assert_eq!(
            a,
            b,
            "{}: same seed must give a bit-identical trajectory",
            robot.name()
        );
        let c = run(robot, 8);
        assert_ne!(
            a[0],
            c[0],
            "{}: different seeds must give different resets",
            robot.name()
        );
    }
}

/// Resets draw qpos within `qpos0 ± noise` and successive unseeded resets differ.
#[test]
fn reset_distribution_and_rng_continuation() {
    for robot in ROBOTS {
        let mut env = locomotion::make(robot).unwrap();
        let qpos0 = env.physics().model().qpos0().to_vec();
        let mut resets = Vec::new();
        for i in 0..20 {
            env.reset(if i == 0 { Some(3) } else { None }).unwrap();
            let qpos = env.qpos().to_vec();
            let dev: Vec<f64> = qpos
                .iter()
                .zip(&qpos0)
                .map(|(q, q0)| (q - q0).abs())
                .collect();
            assert!(
                dev.iter().all(|&d| d <= qpos_noise(robot)),
                "{} reset {i}: {dev:?}",
                robot.name()
            );
            assert!(
                dev.iter().any(|&d| d > 0.0),
                "{} reset {i} has no noise",
                robot.name()
            );
            let qvel = env.qvel().to_vec();
            match robot {
                Robot::Hopper | Robot::Walker2d => assert!(qvel.iter().all(|v| v.abs() <= 5e-3)),
                // 0.1·N(0,1): a gross bound that any working normal sampler meets.
                Robot::HalfCheetah | Robot::Ant => assert!(qvel.iter().all(|v| v.abs() < 1.0)),
            }
            assert_eq!(env.elapsed_steps(), 0);
            resets.push(qpos);
        }
        for i in 1..resets.len() {
            assert_ne!(
                resets[i],
                resets[i - 1],
                "{}: unseeded resets continue the RNG",
                robot.name()
            );
        }
        // Reseeding reproduces the first reset.
        env.reset(Some(3)).unwrap();
        assert_eq!(env.qpos(), &resets[0][..]);
    }
}

#[test]
fn ant_observation_layout_has_zero_contact_forces() {
    let mut env = locomotion::make(Robot::Ant).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut obs = env.reset(Some(5)).unwrap();
    for t in 0..300 {
        assert_eq!(obs.len(), 111);
        assert_eq!(
            &obs[..13],
            &env.qpos()[2..],
            "step {t}: obs[0..13] = qpos[2..15]"
        );
        assert_eq!(&obs[13..27], env.qvel(), "step {t}: obs[13..27] = qvel");
        assert!(
            obs[27..111].iter().all(|&v| v == 0.0),
            "step {t}: contact block must be zero"
        );
        let step = env.step(&random_action(&mut rng, 8)).unwrap();
        obs = step.obs;
    }
}

/// Other obs layouts: qpos without x, then qvel (clipped to ±10 for Hopper/Walker2d only).
#[test]
fn planar_observation_layouts() {
    for robot in [Robot::Hopper, Robot::Walker2d, Robot::HalfCheetah] {
        let mut env = locomotion::make(robot).unwrap();
        env.reset(Some(0)).unwrap();
        let nq = env.qpos().len();
        let mut qvel = vec![0.0; nq];
        qvel[0] = 25.0;
        qvel[3] = -40.0;
        let qpos = env.qpos().to_vec();
        let obs = env.set_state(&qpos, &qvel).unwrap();
        assert_eq!(&obs[..nq - 1], &qpos[1..]);
        let clip = robot != Robot::HalfCheetah;
        let want: Vec<f64> = qvel
            .iter()
            .map(|&v| if clip { v.clamp(-10.0, 10.0) } else { v })
            .collect();
        assert_eq!(&obs[nq - 1..], &want[..], "{}", robot.name());
    }
}

/// `NormalizedBoxEnv` clips out-of-range actions to the control range.
#[test]
fn out_of_range_actions_are_clipped() {
    for robot in ROBOTS {
        let mut a = locomotion::make(robot).unwrap();
        let mut b = locomotion::make(robot).unwrap();
        a.reset(Some(1)).unwrap();
        b.reset(Some(1)).unwrap();
        let n = a.act_dim();
        let big: Vec<f64> = (0..n)
            .map(|i| if i % 2 == 0 { 7.0 } else { -3.0 })
            .collect();
        let unit: Vec<f64> = big.iter().map(|v| v.clamp(-1.0, 1.0)).collect();
        assert_eq!(
            a.step(&big).unwrap(),
            b.step(&unit).unwrap(),
            "{}",
            robot.name()
        );
    }
}

#[test]
fn bad_actions_are_errors_and_leave_the_state_alone() {
    for robot in ROBOTS {
        let mut env = locomotion::make(robot).unwrap();
        let n = env.act_dim();
        assert!(matches!(
            env.step(&vec![0.0; n]),
            Err(EnvError::NotReset(_))
        ));
        env.reset(Some(0)).unwrap();
        let before = (env.qpos().to_vec(), env.qvel().to_vec());

        let err = env.step(&vec![0.0; n + 1]).unwrap_err();
        assert!(
            matches!(err, EnvError::ActionLength { got, expected, .. } if got == n + 1 && expected == n),
            "{err:?}"
        );
        assert!(matches!(env.step(&[]), Err(EnvError::ActionLength { .. })));
        let mut nan = vec![0.0; n];
        nan[n - 1] = f64::NAN;
        let err = env.step(&nan).unwrap_err();
        assert!(
            matches!(err, EnvError::NonFiniteAction { index, .. } if index == n - 1),
            "{err:?}"
        );
        assert!(err.to_string().contains("NaN"), "{err}");
        let mut inf = vec![0.0; n];
        inf[0] = f64::INFINITY;
        assert!(matches!(
            env.step(&inf),
            Err(EnvError::NonFiniteAction { index: 0, .. })
        ));

        assert_eq!((env.qpos().to_vec(), env.qvel().to_vec()), before);
        assert_eq!(env.elapsed_steps(), 0);
        // Wrong state lengths are errors too.
        assert!(env.set_state(&[0.0; 2], &[0.0; 2]).is_err());
        assert!(env.step(&vec![0.0; n]).is_ok());
    }
}

#[test]
fn unknown_env_name_is_an_error_with_suggestions() {
    let err = envs::make("hoper").err().expect("unknown name");
    let text = err.to_string();
    assert!(matches!(err, EnvError::Unknown { .. }), "{err:?}");
    assert!(text.contains("hopper"), "{text}");
}

/// MuJoCo's bad-number warnings during a step come back as errors, not silent resets.
#[test]
fn simulation_warnings_are_step_errors() {
    for robot in ROBOTS {
        let mut env = locomotion::make(robot).unwrap();
        env.reset(Some(0)).unwrap();
        let qpos = env.qpos().to_vec();
        let mut qvel = env.qvel().to_vec();
        qvel[0] = 1e12; // beyond MuJoCo's mjMAXVAL (1e10)
        env.set_state(&qpos, &qvel).unwrap();
        let err = env.step(&vec![0.0; env.act_dim()]).unwrap_err();
        assert!(matches!(err, EnvError::Mujoco(_)), "{err:?}");
        assert!(err.to_string().contains("bad number in qvel"), "{err}");
        // The env recovers with a reset.
        env.reset(None).unwrap();
        assert!(env.step(&vec![0.0; env.act_dim()]).is_ok());
    }
}

fn reg_command(args: &[&str]) -> std::process::Command {
    let mut command = std::process::Command::new(env!("CARGO_BIN_EXE_reg"));
    command.args(args);
    command
}

fn reg_cli(args: &[&str]) -> std::process::Output {
    crate::train_support::output(&mut reg_command(args))
}

#[test]
fn reg_rollout_runs_every_locomotion_env() {
    for robot in ROBOTS {
        let out = reg_cli(&[
            "rollout",
            "--env",
            robot.name(),
            "--episodes",
            "2",
            "--seed",
            "4",
        ]);
        let stdout = String::from_utf8_lossy(&out.stdout);
        assert!(
            out.status.success(),
            "{}: {}",
            robot.name(),
            String::from_utf8_lossy(&out.stderr)
        );
        let lines: Vec<&str> = stdout.lines().collect();
        assert_eq!(lines.len(), 2, "{stdout}");
        for (i, line) in lines.iter().enumerate() {
            assert!(
                line.starts_with(&format!("{} episode {i}: return ", robot.name())),
                "{line}"
            );
            let len: usize = line.rsplit(' ').next().unwrap().parse().unwrap();
            assert!((1..=1000).contains(&len), "{line}");
            if robot == Robot::HalfCheetah {
                assert_eq!(len, 1000, "HalfCheetah episodes end only by the time limit");
            }
        }
    }
    let out = reg_cli(&["rollout", "--env", "hoper"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("did you mean hopper"));
    let out = reg_cli(&["rollout", "--env", "hopper", "--episodes", "0"]);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--episodes 0 must lie in 1..=100000"));
}

#[test]
fn reg_bench_prints_json_measurements() {
    let out = reg_cli(&[
        "bench",
        "--json",
        "--steps",
        "50",
        "--repeats",
        "1",
        "--env",
        "hopper",
        "--env",
        "ant",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).expect("valid JSON");
    let ms = report["measurements"].as_array().unwrap();
    let names: Vec<(&str, &str)> = ms
        .iter()
        .map(|m| {
            (
                m["config"]["env"].as_str().unwrap(),
                m["name"].as_str().unwrap(),
            )
        })
        .collect();
    assert_eq!(
        names,
        [
            ("hopper", "env_step"),
            ("hopper", "mj_step"),
            ("hopper", "mj_step_per_frame_skip"),
            ("ant", "env_step"),
            ("ant", "mj_step"),
            ("ant", "mj_step_per_frame_skip"),
        ]
    );
    assert!(ms.iter().all(|m| m["value"].as_f64().unwrap() > 0.0));
    assert_eq!(ms[1]["config"]["mj_steps"], "200");
    assert_eq!(ms[1]["config"]["repeats"], "1");
    assert!(report["machine"]["nproc"].as_u64().unwrap() >= 1);

    let out = reg_cli(&["bench", "--steps", "0"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--steps"));
}

/// `reg`'s thread settings reach training: the pool size the user gives is kept, candle's
/// elementwise pool is off, and small matmuls stay on one thread (gemm's split threshold).
#[test]
fn reg_bench_training_rows_record_the_thread_settings() {
    let out = crate::train_support::output(
        reg_command(&[
            "bench",
            "--only",
            "train",
            "--train-algo",
            "bc",
            "--train-steps",
            "1",
            "--repeats",
            "1",
            "--json",
        ])
        .env("RAYON_NUM_THREADS", "1")
        .env_remove("CANDLE_NUM_THREADS"),
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).expect("valid JSON");
    let row = report["measurements"]
        .as_array()
        .unwrap()
        .iter()
        .find(|m| m["name"] == "train_step")
        .expect("a train_step row");
    assert_eq!(row["config"]["algo"], "bc");
    assert_eq!(row["config"]["threads"], "1");
    assert_eq!(row["config"]["candle_threads"], "1");
    assert_eq!(row["config"]["gemm_split_from"], "8000000");
    assert!(row["value"].as_f64().unwrap() > 0.0);
}
