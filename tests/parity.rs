//! Parity with the reference: Gymnasium-Robotics 1.4.2 (on mujoco 3.3.7), through the
//! committed fixture `tests/fixtures/reference.json`.
//!
//! Each test says which backend it ran on and holds it to its own tolerance: a build on the
//! reference's own MuJoCo release (the `mujoco-3` feature) must agree exactly, 0.0 at every
//! step, contact included; Debian's 2.2.2 to 1e-12 at reset and 1e-6 until the robot first
//! touches something (after contact the two releases' collision code parts the trajectories).

mod common;

use common::*;
use kitchen_sac::env::kitchen::{KitchenEnv, Task};
use kitchen_sac::env::{Environment, NumpyRng};

/// How closely this build's physics must follow the reference.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Tolerance {
    /// The reference's MuJoCo release: every value equal, at every step.
    Exact,
    /// Another release: reset within 1e-12, steps within 1e-6 before the first robot contact.
    OtherRelease { reset: f64, before_contact: f64 },
}

/// Prints the backend and returns its tolerance: exact when the library loaded is the release
/// the fixture was written on (its `generator.mujoco`).
fn tolerance(test: &str) -> Tolerance {
    let reference_release = reference()["generator"]["mujoco"].as_str().unwrap().to_string();
    let library = kitchen_sac::sim::library_version_string();
    let tolerance = if library == reference_release {
        Tolerance::Exact
    } else {
        Tolerance::OtherRelease { reset: 1e-12, before_contact: 1e-6 }
    };
    eprintln!("{test}: backend {}, reference on MuJoCo {reference_release}: {tolerance:?}", kitchen_sac::sim::backend());
    tolerance
}

#[test]
fn numpy_pcg64_stream_is_bit_identical() {
    for case in reference()["numpy_rng"].as_array().unwrap() {
        let seed: u64 = case["seed"].as_str().unwrap().parse().unwrap();
        let mut rng = NumpyRng::from_seed(seed);
        let raw: Vec<u64> = (0..8).map(|_| rng.next_u64()).collect();
        let expected: Vec<u64> = case["raw_u64"].as_array().unwrap().iter().map(|v| v.as_str().unwrap().parse().unwrap()).collect();
        assert_eq!(raw, expected, "raw PCG64 output for seed {seed}");
        let mut rng = NumpyRng::from_seed(seed);
        let uniform: Vec<f64> = (0..16).map(|_| rng.uniform(-1.0, 1.0)).collect();
        assert_eq!(uniform, floats(&case["uniform_m1_1"]), "uniform(-1, 1) for seed {seed}");
    }
}

#[test]
fn task_indices_are_the_reference_ones() {
    let env = kitchen(gymnasium(vec![Task::Microwave]));
    let reference = reference();
    for task in Task::ALL {
        let expected: Vec<usize> =
            reference["task_indices"][task.name()].as_array().unwrap().iter().map(|v| v.as_u64().unwrap() as usize).collect();
        assert_eq!(env.kitchen().task_qpos(task), expected.as_slice(), "{task}");
    }
}

#[test]
fn reset_observation_matches_for_seeds_0_1_42() {
    let limit = match tolerance("reset") {
        Tolerance::Exact => 0.0,
        Tolerance::OtherRelease { reset, .. } => reset,
    };
    for case in reference()["resets"].as_array().unwrap() {
        let seed = case["seed"].as_u64().unwrap();
        let mut env = kitchen(gymnasium(tasks(&case["tasks"])));
        let (obs, info) = env.reset(Some(seed));
        let expected = floats(&case["obs"]);
        assert_eq!(obs.len(), 61);
        let diff = max_abs_diff(&obs, &expected);
        assert!(diff <= limit, "seed {seed}: reset observation differs by {diff:e} (limit {limit:e})");
        assert_eq!(info.tasks_to_complete, vec![Task::Microwave]);
    }
}

#[test]
fn reset_reseeds_and_none_continues_the_stream() {
    let mut env = kitchen(gymnasium(vec![Task::Microwave]));
    let (first, _) = env.reset(Some(5));
    let (continued, _) = env.reset(None);
    let (again, _) = env.reset(Some(5));
    assert_eq!(first, again, "the same seed gives the same observation");
    assert_ne!(first, continued, "reset(None) continues the random stream");
}

/// What replaying a reference rollout found.
struct Replay {
    /// First step with robot contact, in the reference.
    first_contact: Option<usize>,
    /// First step where qpos or the observation parts by more than 1e-6.
    parted: Option<usize>,
    /// Largest difference before the first contact.
    worst_before_contact: f64,
    /// Largest difference over every step, and the first step where it occurs.
    worst: (f64, usize),
}

/// Replays a reference rollout, comparing qpos and the observation at reset and every step.
fn replay(case: &serde_json::Value) -> Replay {
    let mut config = gymnasium(tasks(&case["tasks"]));
    config.gravity = floats(&case["gravity"]).try_into().unwrap();
    if !case["noise"].as_bool().unwrap() {
        config = config.without_noise();
    }
    let mut env: KitchenEnv = kitchen(config);
    let (obs, _) = env.reset(Some(case["seed"].as_u64().unwrap()));
    let expected_qpos: Vec<Vec<f64>> = case["qpos"].as_array().unwrap().iter().map(floats).collect();
    let expected_obs: Vec<Vec<f64>> = case["obs"].as_array().unwrap().iter().map(floats).collect();
    let contact: Vec<bool> = case["robot_contact"].as_array().unwrap().iter().map(|v| v.as_bool().unwrap()).collect();
    let first_contact = contact.iter().position(|&c| c);
    let mut parted = None;
    let mut worst_before_contact = max_abs_diff(&obs, &expected_obs[0]);
    let mut worst = (worst_before_contact, 0);
    for (t, action) in case["actions"].as_array().unwrap().iter().enumerate() {
        let step = env.step(&floats(action)).expect("a valid action");
        let step_index = t + 1;
        let qpos_diff = max_abs_diff(env.data().qpos(), &expected_qpos[step_index]);
        let obs_diff = max_abs_diff(&step.observation, &expected_obs[step_index]);
        let diff = qpos_diff.max(obs_diff);
        if parted.is_none() && diff > 1e-6 {
            parted = Some(step_index);
        }
        if first_contact.is_none_or(|c| step_index < c) {
            worst_before_contact = worst_before_contact.max(diff);
        }
        if diff > worst.0 {
            worst = (diff, step_index);
        }
    }
    Replay { first_contact, parted, worst_before_contact, worst }
}

/// Every rollout, contact included, under the reference's release; until the robot first
/// touches something under another.
#[test]
fn physics_matches_the_reference() {
    let tolerance = tolerance("physics");
    let mut contact_replayed = false;
    for case in reference()["rollouts"].as_array().unwrap() {
        let name = case["name"].as_str().unwrap();
        let replay = replay(case);
        contact_replayed |= replay.first_contact.is_some();
        let report = format!(
            "rollout {name}: first robot contact at step {}, qpos/observation part by > 1e-6 at step {}, \
             largest difference before contact {:.3e}, over all {} steps {:.3e} (first at step {})",
            replay.first_contact.map_or("never".to_string(), |s| s.to_string()),
            replay.parted.map_or("never".to_string(), |s| s.to_string()),
            replay.worst_before_contact,
            case["actions"].as_array().unwrap().len(),
            replay.worst.0,
            replay.worst.1,
        );
        eprintln!("{report}");
        match tolerance {
            Tolerance::Exact => assert_eq!(replay.worst.0, 0.0, "{report}"),
            Tolerance::OtherRelease { before_contact, .. } => assert!(replay.worst_before_contact <= before_contact, "{report}"),
        }
    }
    assert!(contact_replayed, "the fixture has a rollout in which the robot touches something");
}

#[test]
fn rewards_termination_and_task_removal_match() {
    for case in reference()["scenarios"].as_array().unwrap() {
        let name = case["name"].as_str().unwrap();
        let mut config = gymnasium(tasks(&case["tasks"]));
        let options = &case["options"];
        if let Some(v) = options.get("remove_task_when_completed") {
            config.remove_task_when_completed = v.as_bool().unwrap();
        }
        if let Some(v) = options.get("terminate_on_tasks_completed") {
            config.terminate_on_tasks_completed = v.as_bool().unwrap();
        }
        if let Some(v) = options.get("max_episode_steps") {
            config.max_episode_steps = v.as_u64().unwrap() as usize;
        }
        let mut env = kitchen(config);
        env.reset(Some(case["seed"].as_u64().unwrap()));
        let expected = case["steps"].as_array().unwrap();
        let mut step_index = 0;
        for item in case["plan"].as_array().unwrap() {
            let (kind, arg) = (item[0].as_str().unwrap(), &item[1]);
            if kind == "set" {
                let task: Task = arg.as_str().unwrap().parse().unwrap();
                let mut qpos = env.data().qpos().to_vec();
                for (&i, &g) in env.kitchen().task_qpos(task).iter().zip(task.goal()) {
                    qpos[i] = g;
                }
                let qvel = env.data().qvel().to_vec();
                env.set_state(&qpos, &qvel).unwrap();
                continue;
            }
            for _ in 0..arg.as_u64().unwrap() {
                let step = env.step(&[0.0; 9]).unwrap();
                let want = &expected[step_index];
                let at = format!("scenario {name}, step {}", step_index + 1);
                assert_eq!(step.reward, want["reward"].as_f64().unwrap(), "{at}: reward");
                assert_eq!(step.terminated, want["terminated"].as_bool().unwrap(), "{at}: terminated");
                assert_eq!(step.truncated, want["truncated"].as_bool().unwrap(), "{at}: truncated");
                assert_eq!(sorted_names(&step.info.tasks_to_complete), names(&want["tasks_to_complete"]), "{at}: tasks_to_complete");
                assert_eq!(sorted_names(&step.info.step_task_completions), names(&want["step_task_completions"]), "{at}: step_task_completions");
                assert_eq!(
                    sorted_names(&step.info.episode_task_completions),
                    names(&want["episode_task_completions"]),
                    "{at}: episode_task_completions"
                );
                step_index += 1;
            }
        }
        assert_eq!(step_index, expected.len(), "scenario {name}: every reference step replayed");
    }
}
