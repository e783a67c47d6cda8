//! The paper's own buffers, `human_memory_<task>.npz` (`np.savez`): `state` (N, 61 or 63),
//! `action` (N, 9), `reward` (N,), `next_state` (N, ·), `done` (N,), all float64, where a state
//! is observation (59) + achieved goal + desired goal of the task — our layout exactly.
//!
//! The file holds transitions; episodes are rebuilt by cutting after every `done` and wherever
//! a transition's `next_state` is not the next transition's `state` (a time-limit end, which
//! becomes a truncation).
//!
//! Not for: writing buffers (our own files are Minari datasets).

use std::path::Path;

use ndarray::{Array1, Array2};
use ndarray_npy::NpzReader;

use super::set::{DemonstrationSet, Episode, Provenance};
use super::DemoError;
use crate::env::kitchen::{Task, ROBOT_DOFS};

/// Reads a paper buffer for `task`.
pub fn read(path: &Path, task: Task) -> Result<DemonstrationSet, DemoError> {
    let file = std::fs::File::open(path).map_err(|e| DemoError::io(path, e))?;
    let mut npz = NpzReader::new(file).map_err(|e| DemoError::new(path, None, format!("not a readable .npz archive: {e}")))?;
    let width = DemonstrationSet::observation_width(task);
    let mut matrix = |name: &str, columns: usize, why: &str| -> Result<Array2<f64>, DemoError> {
        let array: Array2<f64> = npz.by_name(name).map_err(|e| DemoError::new(path, Some(name), format!("cannot read a 2-D float64 array: {e}")))?;
        if array.ncols() != columns {
            return Err(DemoError::new(path, Some(name), format!("has {} columns, expected {columns} ({why})", array.ncols())));
        }
        Ok(array.as_standard_layout().to_owned())
    };
    let why_state = format!("59 + 2 × {} for task {task}", task.goal().len());
    let state = matrix("state", width, &why_state)?;
    let next_state = matrix("next_state", width, &why_state)?;
    let action = matrix("action", ROBOT_DOFS, "the robot's 9 joint velocities")?;
    let mut vector = |name: &str| -> Result<Array1<f64>, DemoError> {
        npz.by_name(name).map_err(|e| DemoError::new(path, Some(name), format!("cannot read a 1-D float64 array: {e}")))
    };
    let reward = vector("reward")?;
    let done = vector("done")?;
    let n = state.nrows();
    for (name, rows) in [("next_state", next_state.nrows()), ("action", action.nrows()), ("reward", reward.len()), ("done", done.len())] {
        if rows != n {
            return Err(DemoError::new(path, Some(name), format!("has {rows} rows, but `state` has {n}")));
        }
    }
    if n == 0 {
        return Err(DemoError::new(path, Some("state"), "holds no transitions"));
    }
    if let Some((i, v)) = action.iter().enumerate().find(|(_, v)| !v.is_finite()) {
        return Err(DemoError::new(path, Some("action"), format!("row {} holds {v}, expected finite numbers", i / ROBOT_DOFS)));
    }
    let mut episodes = Vec::new();
    let mut current = Episode::starting_at(vec![], None);
    for i in 0..n {
        if current.actions.is_empty() {
            current.observations.extend(state.row(i).iter());
        }
        current.actions.extend(action.row(i).iter());
        current.rewards.push(reward[i]);
        let terminated = done[i] != 0.0;
        let continues = !terminated && i + 1 < n && next_state.row(i) == state.row(i + 1);
        current.terminations.push(terminated);
        current.truncations.push(!terminated && !continues);
        current.observations.extend(next_state.row(i).iter());
        if !continues {
            episodes.push(std::mem::replace(&mut current, Episode::starting_at(vec![], None)));
        }
    }
    let provenance = Provenance {
        source: "paper-npz".into(),
        synthetic: false,
        task,
        generator: "the paper's human demonstration buffer".into(),
        seed: None,
        origin: Some(path.display().to_string()),
        notes: vec![],
    };
    DemonstrationSet::new(task, provenance, episodes).map_err(|e| DemoError::invalid(path, e))
}
