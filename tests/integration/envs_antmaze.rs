//! AntMaze conformance: compiled models and 40-step trajectories against the MuJoCo 2.2.2
//! references, goal sampling and schedules, the sparse reward, time limits, and names.

use crate::common::{assert_close, assert_model_matches, load_json, numbers, vec_of};
use reg::envs::antmaze::{self, GoalSchedule, Maze};
use reg::envs::registry::{self, EnvKind};
use reg::envs::{Env, EnvError};

const TOL: f64 = 1e-8;

fn fixture_name(maze: Maze) -> String {
    format!("antmaze_{}.json", maze.name())
}

#[test]
fn compiled_models_equal_the_reference() {
    for maze in Maze::ALL {
        let reference = load_json(&format!("models/{}", fixture_name(maze)));
        let model = maze.model().unwrap();
        assert_model_matches(&model, &reference);
        assert_eq!(
            reference["frame_skip"].as_u64(),
            Some(antmaze::FRAME_SKIP as u64)
        );
        // Walls come right after the floor, named and ordered row-major.
        let names = model.geom_names();
        let walls = maze.wall_cells();
        assert_eq!(names[0].as_deref(), Some("floor"));
        for (k, (i, j)) in walls.iter().enumerate() {
            assert_eq!(names[k + 1], Some(format!("block_{i}_{j}")));
        }
        assert_eq!(names[walls.len() + 1].as_deref(), Some("torso_geom"));
    }
}

#[test]
fn maze_layout_matches_d4rl() {
    let blocks: Vec<usize> = Maze::ALL.iter().map(|m| m.wall_cells().len()).collect();
    assert_eq!(blocks, [18, 38, 62]);
    let goals: Vec<[f64; 2]> = Maze::ALL
        .iter()
        .map(|m| m.cell_xy(m.goal_cells()[0]))
        .collect();
    assert_eq!(goals, [[0.0, 8.0], [20.0, 20.0], [32.0, 24.0]]);
    for maze in Maze::ALL {
        assert_eq!(maze.reset_cell(), (1, 1));
        assert_eq!(maze.cell_xy(maze.reset_cell()), [0.0, 0.0]);
        assert_eq!(maze.goal_cells().len(), 1);
    }
}

/// Replays a reference trajectory from its reset state with its fixed goal.
fn replay(name: &str, maze: Maze) {
    let reference = load_json(&format!("rollouts/{}", fixture_name(maze)));
    let mut env = registry::make(name).unwrap();
    let goal = vec_of(&reference, "goal");
    env.set_fixed_goal([goal[0], goal[1]]).unwrap();
    env.reset(Some(0)).unwrap();
    assert_eq!(env.goal(), Some([goal[0], goal[1]]));
    let obs0 = env
        .set_state(
            &vec_of(&reference, "reset_qpos"),
            &vec_of(&reference, "reset_qvel"),
        )
        .unwrap();
    assert_close(
        &format!("{name} obs0"),
        &obs0,
        &vec_of(&reference, "obs0"),
        TOL,
    );
    let steps = reference["steps"].as_array().unwrap();
    assert_eq!(steps.len(), 40);
    for (t, want) in steps.iter().enumerate() {
        let step = env.step(&vec_of(want, "action")).unwrap();
        let ctrl = env.physics().data.ctrl().to_vec();
        assert_close(
            &format!("{name} ctrl[{t}]"),
            &ctrl,
            &vec_of(want, "ctrl"),
            TOL,
        );
        assert_close(
            &format!("{name} obs[{t}]"),
            &step.obs,
            &vec_of(want, "obs"),
            TOL,
        );
        assert_close(
            &format!("{name} reward[{t}]"),
            &[step.reward],
            &numbers(&want["reward"]),
            TOL,
        );
        assert_eq!(
            step.terminated,
            want["done"].as_bool().unwrap(),
            "{name} done[{t}]"
        );
        assert!(!step.truncated);
    }
}

#[test]
fn trajectories_match_the_reference() {
    replay("antmaze-umaze-v2", Maze::Umaze);
    replay("antmaze-medium-play-v2", Maze::Medium);
    replay("antmaze-large-diverse-v0", Maze::Large);
}

#[test]
fn spaces_and_action_scaling() {
    let mut env = registry::make("antmaze-umaze-v2").unwrap();
    assert_eq!((env.obs_dim(), env.act_dim()), (29, 8));
    assert!((env.dt() - 0.1).abs() < 1e-15);
    let model = env.physics().model();
    assert!(model
        .actuator_ctrlrange()
        .iter()
        .all(|r| *r == [-30.0, 30.0]));
    env.reset(Some(3)).unwrap();
    let action = [-1.5, -1.0, -0.5, 0.0, 0.25, 0.5, 1.0, 2.0];
    env.step(&action).unwrap();
    let want: Vec<f64> = action
        .iter()
        .map(|a| (30.0 * a).clamp(-30.0, 30.0))
        .collect();
    assert_close("ctrl", env.physics().data.ctrl(), &want, 1e-12);
}

#[test]
fn reset_noise_is_d4rls() {
    let mut env = registry::make("antmaze-medium-diverse-v2").unwrap();
    let qpos0 = env.physics().model().qpos0().to_vec();
    let (mut dq, mut sq, mut n) = (0.0_f64, 0.0, 0.0);
    for seed in 0..200 {
        let obs = env.reset(Some(seed)).unwrap();
        assert_eq!(&obs[..15], env.qpos());
        assert_eq!(&obs[15..], env.qvel());
        // The quaternion (3..7) is left out: MuJoCo normalizes it in place.
        for (k, (q, q0)) in env.qpos().iter().zip(&qpos0).enumerate() {
            if !(3..7).contains(&k) {
                dq = dq.max((q - q0).abs());
            }
        }
        for v in env.qvel() {
            sq += v * v;
            n += 1.0;
        }
    }
    assert!(dq < 0.1 && dq > 0.09, "qpos noise reaches {dq}");
    let std = (sq / n).sqrt();
    assert!((std - 0.1).abs() < 0.01, "qvel noise std {std}");
}

fn inside(goal: [f64; 2], maze: Maze) -> bool {
    let ([xl, yl], [xh, yh]) = maze.goal_region();
    (xl..=xh).contains(&goal[0]) && (yl..=yh).contains(&goal[1])
}

#[test]
fn v2_goals_are_redrawn_each_episode_inside_the_goal_region() {
    for (name, maze) in [
        ("antmaze-umaze-v2", Maze::Umaze),
        ("antmaze-medium-play-v2", Maze::Medium),
        ("antmaze-large-play-v2", Maze::Large),
    ] {
        let mut env = registry::make(name).unwrap();
        env.reset(Some(11)).unwrap();
        let mut goals = vec![env.goal().unwrap()];
        for _ in 0..299 {
            env.reset(None).unwrap();
            goals.push(env.goal().unwrap());
        }
        assert!(
            goals.iter().all(|&g| inside(g, maze)),
            "{name}: goal outside"
        );
        let (lo, _) = maze.goal_region();
        for axis in 0..2 {
            let vals: Vec<f64> = goals.iter().map(|g| g[axis] - lo[axis]).collect();
            let mean = vals.iter().sum::<f64>() / vals.len() as f64;
            let min = vals.iter().cloned().fold(f64::INFINITY, f64::min);
            let max = vals.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
            // U(0,1) + U(0,0.5): mean 0.75, std ≈ 0.32; the range is well covered.
            assert!((mean - 0.75).abs() < 0.06, "{name} axis {axis} mean {mean}");
            assert!(
                min < 0.2 && max > 1.3,
                "{name} axis {axis} range {min}..{max}"
            );
        }
        let distinct = goals
            .iter()
            .map(|g| (g[0].to_bits(), g[1].to_bits()))
            .collect::<std::collections::HashSet<_>>();
        assert_eq!(distinct.len(), goals.len(), "{name}: repeated goals");

        // The same seed gives the same goal sequence.
        let mut again = registry::make(name).unwrap();
        again.reset(Some(11)).unwrap();
        assert_eq!(again.goal().unwrap(), goals[0]);
        again.reset(None).unwrap();
        assert_eq!(again.goal().unwrap(), goals[1]);
    }
}

#[test]
fn v0_and_v1_goals_stay_fixed_per_env() {
    for name in [
        "antmaze-umaze-v0",
        "antmaze-medium-diverse-v1",
        "antmaze-large-play-v0",
    ] {
        let mut env = registry::make(name).unwrap();
        // Before any reset: the goal a first reset(None) draws.
        let before = env.goal().unwrap();
        env.reset(None).unwrap();
        assert_eq!(env.goal().unwrap(), before, "{name}");
        let mut env = registry::make(name).unwrap();
        env.reset(Some(5)).unwrap();
        let goal = env.goal().unwrap();
        for seed in 0..50 {
            env.reset(if seed % 2 == 0 { None } else { Some(seed) })
                .unwrap();
            assert_eq!(env.goal().unwrap(), goal, "{name}");
        }
        // Different seeds give different fixed goals.
        let mut other = registry::make(name).unwrap();
        other.reset(Some(6)).unwrap();
        assert_ne!(other.goal().unwrap(), goal, "{name}");
        // A v2 env with the same seed starts from the same goal.
        let kind = registry::resolve(name).unwrap();
        let EnvKind::AntMaze(maze, GoalSchedule::PerInstance) = kind else {
            panic!("{name} resolved to {kind:?}");
        };
        let mut v2 = registry::make(antmaze::env_name(maze, GoalSchedule::PerEpisode)).unwrap();
        v2.reset(Some(5)).unwrap();
        assert_eq!(v2.goal().unwrap(), goal);
    }
}

#[test]
fn set_fixed_goal_holds_for_later_episodes() {
    let mut env = registry::make("antmaze-large-diverse-v2").unwrap();
    env.reset(Some(1)).unwrap();
    env.set_fixed_goal([8.0, 16.5]).unwrap();
    for seed in 0..20 {
        env.reset(if seed % 3 == 0 { Some(seed) } else { None })
            .unwrap();
        assert_eq!(env.goal(), Some([8.0, 16.5]));
    }
    // Locomotion envs have no goal to set.
    let mut hopper = registry::make("hopper").unwrap();
    assert!(matches!(
        hopper.set_fixed_goal([0.0, 0.0]),
        Err(EnvError::Invalid(_))
    ));
}

/// Puts the ant, at rest, `offset` away from the goal and takes one zero-action step.
fn step_near_goal(env: &mut dyn Env, offset: [f64; 2]) -> reg::envs::Step {
    let goal = env.goal().unwrap();
    let mut qpos = env.physics().model().qpos0().to_vec();
    qpos[0] = goal[0] + offset[0];
    qpos[1] = goal[1] + offset[1];
    env.set_state(&qpos, &[0.0; 14]).unwrap();
    env.step(&[0.0; 8]).unwrap()
}

#[test]
fn reaching_the_goal_pays_one_and_ends_the_episode() {
    for name in [
        "antmaze-umaze-v2",
        "antmaze-medium-play-v2",
        "antmaze-large-diverse-v2",
    ] {
        let mut env = registry::make(name).unwrap();
        env.reset(Some(2)).unwrap();
        let step = step_near_goal(env.as_mut(), [0.0, 0.0]);
        assert_eq!(
            (step.reward, step.terminated),
            (1.0, true),
            "{name} at the goal"
        );
        assert!(!step.truncated);
        env.reset(None).unwrap();
        let step = step_near_goal(env.as_mut(), [0.3, -0.2]);
        assert_eq!(
            (step.reward, step.terminated),
            (1.0, true),
            "{name} 0.36 m away"
        );
        env.reset(None).unwrap();
        let step = step_near_goal(env.as_mut(), [0.0, 0.8]);
        assert_eq!(
            (step.reward, step.terminated),
            (0.0, false),
            "{name} 0.8 m away"
        );
        // The reward is measured on the post-step qpos, exactly at radius 0.5.
        let q = env.qpos();
        let goal = env.goal().unwrap();
        let d = ((q[0] - goal[0]).powi(2) + (q[1] - goal[1]).powi(2)).sqrt();
        assert!(d > antmaze::GOAL_RADIUS);
    }
}

#[test]
fn full_episodes_truncate_at_the_time_limit() {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    for (name, cap) in [
        ("antmaze-umaze-v2", 700),
        ("antmaze-medium-v2", 1000),
        ("antmaze-large", 1000),
    ] {
        let mut env = registry::make(name).unwrap();
        assert_eq!(env.max_steps(), cap);
        env.reset(Some(0)).unwrap();
        let mut ret = 0.0;
        for t in 1..=cap {
            let action: Vec<f64> = (0..8).map(|_| rng.random_range(-1.0..1.0)).collect();
            let step = env.step(&action).unwrap();
            ret += step.reward;
            assert!(
                !step.terminated,
                "{name}: a random walk reached the goal at {t}"
            );
            assert_eq!(step.truncated, t == cap, "{name} step {t}");
            assert!(step.obs.iter().all(|v| v.is_finite()));
        }
        assert_eq!(ret, 0.0);
        assert_eq!(env.elapsed_steps(), cap);
    }
}

#[test]
fn names_resolve() {
    use GoalSchedule::{PerEpisode as V2, PerInstance as V0};
    let cases = [
        ("antmaze-umaze", Maze::Umaze, V2),
        ("antmaze-medium", Maze::Medium, V2),
        ("antmaze-large", Maze::Large, V2),
        ("antmaze-umaze-v2", Maze::Umaze, V2),
        ("antmaze-umaze-diverse-v2", Maze::Umaze, V2),
        ("antmaze-medium-play-v2", Maze::Medium, V2),
        ("antmaze-medium-diverse-v2", Maze::Medium, V2),
        ("antmaze-large-play-v2", Maze::Large, V2),
        ("antmaze-large-diverse-v2", Maze::Large, V2),
        ("antmaze-umaze-v0", Maze::Umaze, V0),
        ("antmaze-umaze-diverse-v1", Maze::Umaze, V0),
        ("antmaze-medium-play-v0", Maze::Medium, V0),
        ("antmaze-medium-diverse-v1", Maze::Medium, V0),
        ("antmaze-large-play-v1", Maze::Large, V0),
        ("antmaze-large-diverse-v0", Maze::Large, V0),
        ("AntMaze-Large-Diverse-v2", Maze::Large, V2),
        ("data/antmaze_umaze_diverse-v2.hdf5", Maze::Umaze, V2),
        (
            "Ant_maze_u-maze_noisy_multistart_False_multigoal_False_sparse_fixed.hdf5",
            Maze::Umaze,
            V2,
        ),
        (
            "/data/Ant_maze_big-maze_noisy_multistart_True_multigoal_False_sparse_fixed.hdf5",
            Maze::Medium,
            V2,
        ),
        (
            "Ant_maze_hardest-maze_noisy_multistart_True_multigoal_True_sparse_fixed.hdf5",
            Maze::Large,
            V2,
        ),
        (
            "Ant_maze_hardest-maze_noisy_multistart_True_multigoal_True_sparse.hdf5",
            Maze::Large,
            V0,
        ),
        (
            "Ant_maze_medium_noisy_multistart_True_multigoal_True_sparse.hdf5",
            Maze::Medium,
            V0,
        ),
    ];
    for (name, maze, goals) in cases {
        let kind = registry::resolve(name).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(kind, EnvKind::AntMaze(maze, goals), "{name}");
        // The canonical name resolves back to the same kind.
        assert_eq!(registry::resolve(kind.name()).unwrap(), kind);
    }
    let env = registry::make("antmaze-medium-play-v0").unwrap();
    assert_eq!(env.spec().name, "antmaze-medium-v0");
    assert_eq!(env.max_steps(), 1000);
    for name in registry::known_names() {
        registry::resolve(&name).unwrap_or_else(|e| panic!("known name {name}: {e}"));
    }
    // umaze: plain and -diverse; medium, large: plain, -play, -diverse; each bare and v0-v2.
    assert_eq!(antmaze::known_names().len(), (2 + 3 + 3) * 4);
}

#[test]
fn unknown_names_are_rejected_with_suggestions() {
    for (name, expect) in [
        ("antmaze-medum-play-v2", "antmaze-medium-play-v2"),
        ("antmaze-umaze-v3", "antmaze-umaze-v2"),
        ("antmaze-large-plays-v2", "antmaze-large-play-v2"),
    ] {
        match registry::resolve(name) {
            Err(EnvError::Unknown { close, .. }) => {
                assert!(close.iter().any(|c| c == expect), "{name}: {close:?}")
            }
            other => panic!("{name} resolved: {other:?}"),
        }
    }
    for name in [
        "antmaze-umaze-play-v2",
        "antmaze-medium-v3",
        "antmaze-huge-v2",
        // No such D4RL datasets: umaze has no -play, medium no single-start file.
        "Ant_maze_u-maze_noisy_multistart_True_multigoal_False_sparse_fixed.hdf5",
        "Ant_maze_big-maze_noisy_multistart_False_multigoal_False_sparse_fixed.hdf5",
        "Ant_maze_umaze_noisy_multistart_False_multigoal_False_sparse_fixed.hdf5",
    ] {
        assert!(
            registry::resolve(name).is_err(),
            "{name} should not resolve"
        );
    }
}

#[test]
fn reg_rollout_runs_antmaze() {
    let out =
        crate::train_support::output(std::process::Command::new(env!("CARGO_BIN_EXE_reg")).args([
            "rollout",
            "--env",
            "antmaze-umaze-v2",
            "--episodes",
            "1",
            "--seed",
            "4",
        ]));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains("antmaze-umaze episode 0: return 0.000, length 700"),
        "{stdout}"
    );
}
