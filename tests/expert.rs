//! The scripted expert, through the environment's normal action interface.

mod common;

use common::*;
use kitchen_sac::demos::expert::ScriptedExpert;
use kitchen_sac::env::kitchen::{KitchenConfig, Preset, Task};
use kitchen_sac::env::Environment;

fn solve(task: Task, preset: Preset, seed: u64) -> (bool, usize) {
    let mut env = kitchen(KitchenConfig::preset(preset, vec![task]));
    let mut expert = ScriptedExpert::new(&env, task).unwrap();
    let (mut obs, _) = env.reset(Some(seed));
    expert.begin_episode(&env, seed);
    loop {
        let action = expert.act(&env, &obs);
        assert!(action.iter().all(|a| (-1.0..=1.0).contains(a)), "actions stay in the action space");
        let step = env.step(&action).unwrap();
        obs = step.observation;
        if step.terminated || step.truncated {
            return (env.is_success(&step.info), env.elapsed_steps());
        }
    }
}

#[test]
fn expert_solves_every_task_under_both_presets() {
    let mut cases: Vec<(Task, Preset)> = Task::ALL.iter().map(|&t| (t, Preset::Gymnasium)).collect();
    cases.extend(Task::PAPER.iter().map(|&t| (t, Preset::Paper)));
    for (seed, (task, preset)) in cases.into_iter().enumerate() {
        let (success, length) = solve(task, preset, seed as u64);
        assert!(success, "{task} ({preset:?}, seed {seed}) not solved in {length} steps");
        assert!(length < 200, "{task}: {length} steps");
    }
}
