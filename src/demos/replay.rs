//! Replaying actions through the environment: how D4RL files and `.mjl` logs, which lack the
//! 59-value observation (no velocities, or raw simulator states), become episodes in our layout.
//!
//! Not for: reading the files (see `d4rl`, `mjl`).

use std::sync::Arc;

use std::path::Path;

use super::set::{DemonstrationSet, Episode, Provenance};
use super::DemoError;
use crate::env::kitchen::Task;
use crate::env::kitchen::{KitchenConfig, KitchenEnv, KitchenModel, ROBOT_DOFS};
use crate::env::Environment;

/// Replays up to `steps` actions from `start` (a simulator state, or the environment's reset
/// state). `action_at(t, observation)` gives action `t` from the latest observation. The episode
/// ends where the environment ends it (task completed, time limit) or when the actions run out,
/// which counts as a truncation.
pub(super) fn replay(
    kitchen: &Arc<KitchenModel>,
    config: &KitchenConfig,
    seed: u64,
    start: Option<(&[f64], &[f64])>,
    steps: usize,
    mut action_at: impl FnMut(usize, &[f64]) -> [f64; ROBOT_DOFS],
) -> anyhow::Result<Episode> {
    let mut env = KitchenEnv::with_model(kitchen.clone(), config.clone())?;
    let (mut observation, _) = match start {
        Some((qpos, qvel)) => env.reset_to_state(Some(seed), qpos, qvel)?,
        None => env.reset(Some(seed)),
    };
    let mut episode = Episode::starting_at(observation.clone(), Some(seed));
    for t in 0..steps {
        let action = action_at(t, &observation);
        let step = env.step(&action)?;
        let out_of_actions = t + 1 == steps;
        episode.actions.extend_from_slice(&action);
        episode.observations.extend_from_slice(&step.observation);
        episode.rewards.push(step.reward);
        episode.terminations.push(step.terminated);
        episode.truncations.push(step.truncated || (out_of_actions && !step.terminated));
        observation = step.observation;
        if step.terminated || step.truncated {
            break;
        }
    }
    Ok(episode)
}

/// The replayed episodes of the file or folder `path` that complete `task`, as a set; the others
/// are dropped (and counted in the provenance). `unit` names what one episode came from.
pub(super) fn completed_set(path: &Path, task: Task, seed: u64, replayed: Vec<Episode>, source: &str, generator: String, unit: &str) -> Result<DemonstrationSet, DemoError> {
    let total = replayed.len();
    let kept: Vec<Episode> = replayed.into_iter().filter(Episode::is_success).collect();
    if kept.is_empty() {
        return Err(DemoError::new(
            path,
            None,
            format!("none of its {total} {unit} completes the task {task} when replayed; is {task} a task these demonstrations perform?"),
        ));
    }
    let provenance = Provenance {
        source: source.into(),
        synthetic: false,
        task,
        generator,
        seed: Some(seed),
        origin: Some(path.display().to_string()),
        notes: vec![format!("{} of {total} {unit} complete {task} when replayed; the others were dropped", kept.len())],
    };
    DemonstrationSet::new(task, provenance, kept).map_err(|e| DemoError::invalid(path, e))
}
