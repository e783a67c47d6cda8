//! D4RL kitchen files (`kitchen_*-v0.hdf5`): flat arrays `observations` (N, 60) = noisy robot
//! qpos 9 + object qpos 21 + goal 30, `actions` (N, 9), `rewards`, `terminals`, `timeouts`.
//!
//! The observations carry no velocities, so they cannot become our 59-value observation by
//! reshaping. As Minari did, we split the arrays into episodes at `terminals | timeouts` and
//! replay each episode's actions through the environment from its reset state, keeping the
//! episodes that complete the run's task (up to the completing step).
//!
//! Not for: Minari's `D4RL/kitchen/*-v2` datasets, which do carry full observations (`minari`).

use std::path::Path;
use std::sync::Arc;

use rayon::prelude::*;

use super::generate::{demo_config, episode_seed};
use super::minari::Reader;
use super::replay::{completed_set, replay};
use super::set::{DemonstrationSet, Episode};
use super::DemoError;
use crate::env::kitchen::{KitchenConfig, KitchenModel, Task, ROBOT_DOFS};

/// Width of a D4RL kitchen observation.
pub const D4RL_OBSERVATION: usize = 60;

/// Reads a D4RL kitchen file and replays its episodes for `task` under `base`'s options.
pub fn read(path: &Path, kitchen: &Arc<KitchenModel>, base: &KitchenConfig, task: Task, seed: u64) -> Result<DemonstrationSet, DemoError> {
    if !path.is_file() {
        return Err(DemoError::new(path, None, "no such file (expected a D4RL kitchen HDF5 file)"));
    }
    let h5 = hdf5::File::open(path).map_err(|e| DemoError::hdf5(path, None, e))?;
    let reader = Reader { file: path, task };
    let (_, rows) = reader.matrix(&h5, "", "observations", Some(D4RL_OBSERVATION))?;
    let (actions, action_rows) = reader.matrix(&h5, "", "actions", Some(ROBOT_DOFS))?;
    if action_rows != rows {
        return Err(DemoError::new(path, Some("actions"), format!("{action_rows} rows, but `observations` has {rows}")));
    }
    if let Some(i) = actions.iter().position(|a| !a.is_finite()) {
        return Err(DemoError::new(path, Some("actions"), format!("row {} holds {}, expected finite numbers", i / ROBOT_DOFS, actions[i])));
    }
    let terminals = reader.flags(&h5, "", "terminals", rows)?;
    let timeouts = if h5.link_exists("timeouts") { reader.flags(&h5, "", "timeouts", rows)? } else { vec![false; rows] };
    let mut bounds = Vec::new();
    let mut start = 0;
    for i in 0..rows {
        if terminals[i] || timeouts[i] || i + 1 == rows {
            bounds.push((start, i + 1));
            start = i + 1;
        }
    }
    let config = demo_config(base, task);
    let replayed: Vec<Episode> = bounds
        .par_iter()
        .enumerate()
        .map(|(index, &(from, to))| {
            let actions = &actions[from * ROBOT_DOFS..to * ROBOT_DOFS];
            replay(kitchen, &config, episode_seed(seed, index), None, to - from, |t, _| std::array::from_fn(|j| actions[t * ROBOT_DOFS + j]))
        })
        .collect::<anyhow::Result<_>>()
        .map_err(|e| DemoError::new(path, None, format!("replaying its actions failed: {e}")))?;
    let generator = format!("D4RL file {}, actions replayed", path.file_name().map(|n| n.to_string_lossy()).unwrap_or_default());
    completed_set(path, task, seed, replayed, "d4rl", generator, "episodes")
}
