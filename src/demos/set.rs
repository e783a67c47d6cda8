//! A demonstration set: whole episodes of one task in the paper's observation layout
//! (Gymnasium's 59-value `observation`, then the task's achieved goal, then its desired goal),
//! with where they came from.
//!
//! Every reader and the generator build one through [`DemonstrationSet::new`], which checks the
//! widths and that every value is finite, so a set that exists is a usable one.
//!
//! Not for: file formats (see the sibling modules) or sampling (see `crate::buffer`).

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use crate::buffer::Transition;
use crate::env::kitchen::{ObservationLayout, Task, ROBOT_DOFS};

/// Width of Gymnasium's `observation` entry for the kitchen.
pub const BASE_OBSERVATION: usize = 59;

/// Where a set came from. Written into every file we produce.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Provenance {
    /// `scripted`, `minari`, `d4rl`, `mjl` or `paper-npz`.
    pub source: String,
    /// True for demonstrations made by a program rather than a person.
    pub synthetic: bool,
    pub task: Task,
    /// What produced the transitions: the generator and its version, or the original dataset.
    pub generator: String,
    /// The seed the set was generated or replayed with, if any.
    pub seed: Option<u64>,
    /// The file or folder the set was read from, if any.
    pub origin: Option<String>,
    /// Free-form facts worth keeping (environment options, episodes dropped and why).
    pub notes: Vec<String>,
}

/// One episode: `len + 1` observations and `len` actions, rewards and end flags.
#[derive(Debug, Clone, PartialEq)]
pub struct Episode {
    /// Row-major, `(len + 1) × width`.
    pub observations: Vec<f64>,
    /// Row-major, `len × 9`.
    pub actions: Vec<f64>,
    pub rewards: Vec<f64>,
    pub terminations: Vec<bool>,
    pub truncations: Vec<bool>,
    /// The environment seed of the episode, if known.
    pub seed: Option<u64>,
}

impl Episode {
    /// An episode with its first observation and no steps yet.
    pub fn starting_at(observation: Vec<f64>, seed: Option<u64>) -> Episode {
        Episode { observations: observation, actions: vec![], rewards: vec![], terminations: vec![], truncations: vec![], seed }
    }

    pub fn len(&self) -> usize {
        self.actions.len() / ROBOT_DOFS
    }

    pub fn is_empty(&self) -> bool {
        self.actions.is_empty()
    }

    /// Whether the episode completed its task (a step paid a reward).
    pub fn is_success(&self) -> bool {
        self.rewards.iter().any(|&r| r > 0.0)
    }

    pub fn episode_return(&self) -> f64 {
        self.rewards.iter().sum()
    }
}

/// A demonstration set failed its checks. `field` names the offending array, as the file
/// formats call it.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SetError {
    #[error("episode {episode}: `{field}` has {found} values, expected {expected} ({why})")]
    Shape { episode: usize, field: &'static str, found: usize, expected: usize, why: String },
    #[error("episode {episode}, step {step}: `{field}` holds {value}, expected a finite number")]
    NotFinite { episode: usize, step: usize, field: &'static str, value: f64 },
    #[error("episode {episode}, step {step}: `actions` holds {value}, outside the action space [-1, 1]")]
    ActionOutOfRange { episode: usize, step: usize, value: f64 },
    #[error("the set has no episodes")]
    Empty,
}

/// Episodes of one task with their provenance; see the module docs.
#[derive(Debug, Clone, PartialEq)]
pub struct DemonstrationSet {
    task: Task,
    provenance: Provenance,
    episodes: Vec<Episode>,
}

/// Episode and step statistics of a set, for `demos inspect`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SetStats {
    pub episodes: usize,
    pub steps: usize,
    pub successes: usize,
    pub success_rate: f64,
    pub return_mean: f64,
    pub return_min: f64,
    pub return_max: f64,
    pub length_mean: f64,
    pub length_min: usize,
    pub length_max: usize,
    /// How far the episodes' arms are apart at the same step: the standard deviation across
    /// episodes of each of the robot's 9 joint positions (arm and fingers: observation 0–8) at step t, averaged over
    /// the joints and over the steps every episode has (rad; 0 for a single episode). A narrow
    /// set (every episode on one path) has a small spread, whatever its length.
    pub arm_spread: f64,
}

impl DemonstrationSet {
    /// Width of one observation for `task`: 59 + achieved goal + desired goal.
    pub fn observation_width(task: Task) -> usize {
        BASE_OBSERVATION + 2 * task.goal().len()
    }

    /// Checks every episode (see [`SetError`]) and builds the set.
    pub fn new(task: Task, provenance: Provenance, episodes: Vec<Episode>) -> Result<DemonstrationSet, SetError> {
        if episodes.is_empty() {
            return Err(SetError::Empty);
        }
        let width = Self::observation_width(task);
        for (index, episode) in episodes.iter().enumerate() {
            check_episode(index, episode, width, task)?;
        }
        Ok(DemonstrationSet { task, provenance, episodes })
    }

    pub fn task(&self) -> Task {
        self.task
    }

    pub fn provenance(&self) -> &Provenance {
        &self.provenance
    }

    pub fn episodes(&self) -> &[Episode] {
        &self.episodes
    }

    /// The same set with one more provenance note.
    pub fn with_note(mut self, note: String) -> DemonstrationSet {
        self.provenance.notes.push(note);
        self
    }

    pub fn width(&self) -> usize {
        Self::observation_width(self.task)
    }

    pub fn total_steps(&self) -> usize {
        self.episodes.iter().map(Episode::len).sum()
    }

    /// Every transition, observations cut to `layout` (the plain layout keeps the first 59).
    pub fn transitions(&self, layout: ObservationLayout) -> impl Iterator<Item = Transition<'_>> + '_ {
        let width = self.width();
        let keep = match layout {
            ObservationLayout::GoalConditioned => width,
            ObservationLayout::Plain => BASE_OBSERVATION,
        };
        self.episodes.iter().flat_map(move |episode| {
            (0..episode.len()).map(move |t| Transition {
                observation: &episode.observations[t * width..t * width + keep],
                action: &episode.actions[t * ROBOT_DOFS..(t + 1) * ROBOT_DOFS],
                reward: episode.rewards[t],
                next_observation: &episode.observations[(t + 1) * width..(t + 1) * width + keep],
                terminated: episode.terminations[t],
            })
        })
    }

    pub fn stats(&self) -> SetStats {
        let lengths: Vec<usize> = self.episodes.iter().map(Episode::len).collect();
        let returns: Vec<f64> = self.episodes.iter().map(Episode::episode_return).collect();
        let n = self.episodes.len() as f64;
        let successes = self.episodes.iter().filter(|e| e.is_success()).count();
        SetStats {
            episodes: self.episodes.len(),
            steps: lengths.iter().sum(),
            successes,
            success_rate: successes as f64 / n,
            return_mean: returns.iter().sum::<f64>() / n,
            return_min: returns.iter().copied().fold(f64::INFINITY, f64::min),
            return_max: returns.iter().copied().fold(f64::NEG_INFINITY, f64::max),
            length_mean: lengths.iter().sum::<usize>() as f64 / n,
            length_min: lengths.iter().copied().min().unwrap_or(0),
            length_max: lengths.iter().copied().max().unwrap_or(0),
            arm_spread: self.arm_spread(),
        }
    }

    /// See [`SetStats::arm_spread`].
    fn arm_spread(&self) -> f64 {
        let n = self.episodes.len();
        let shortest = self.episodes.iter().map(Episode::len).min().unwrap_or(0);
        if n < 2 {
            return 0.0;
        }
        let width = self.width();
        let mut total = 0.0;
        for t in 0..=shortest {
            for joint in 0..ROBOT_DOFS {
                let values = self.episodes.iter().map(|e| e.observations[t * width + joint]);
                let mean = values.clone().sum::<f64>() / n as f64;
                let variance = values.map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
                total += variance.sqrt();
            }
        }
        total / ((shortest + 1) * ROBOT_DOFS) as f64
    }

    /// SHA-256 of the task and every number of every episode (not the provenance): two sets
    /// with the same hash feed a run the same data.
    pub fn content_hash(&self) -> String {
        let mut hasher = Sha256::new();
        hasher.update(self.task.name().as_bytes());
        for episode in &self.episodes {
            hasher.update((episode.len() as u64).to_le_bytes());
            for value in episode.observations.iter().chain(&episode.actions).chain(&episode.rewards) {
                hasher.update(value.to_le_bytes());
            }
            let flags: Vec<u8> = episode.terminations.iter().chain(&episode.truncations).map(|&b| b as u8).collect();
            hasher.update(&flags);
        }
        format!("{:x}", hasher.finalize())
    }
}

fn check_episode(index: usize, episode: &Episode, width: usize, task: Task) -> Result<(), SetError> {
    let len = episode.len();
    let shape = |field, found, expected, why: String| SetError::Shape { episode: index, field, found, expected, why };
    if episode.actions.len() != len * ROBOT_DOFS || len == 0 {
        return Err(shape("actions", episode.actions.len(), len.max(1) * ROBOT_DOFS, format!("at least one step of {ROBOT_DOFS} joint velocities")));
    }
    if episode.observations.len() != (len + 1) * width {
        return Err(shape(
            "observations",
            episode.observations.len(),
            (len + 1) * width,
            format!("{} steps + 1 rows of {width} for task {task} (59 + goal {} + goal {})", len, task.goal().len(), task.goal().len()),
        ));
    }
    for (field, found) in [("rewards", episode.rewards.len()), ("terminations", episode.terminations.len()), ("truncations", episode.truncations.len())] {
        if found != len {
            return Err(shape(field, found, len, "one per step".into()));
        }
    }
    let finite = |field: &'static str, values: &[f64], row: usize| -> Result<(), SetError> {
        match values.iter().position(|v| !v.is_finite()) {
            Some(i) => Err(SetError::NotFinite { episode: index, step: i / row, field, value: values[i] }),
            None => Ok(()),
        }
    };
    finite("observations", &episode.observations, width)?;
    finite("actions", &episode.actions, ROBOT_DOFS)?;
    finite("rewards", &episode.rewards, 1)?;
    if let Some(i) = episode.actions.iter().position(|a| a.abs() > 1.0) {
        return Err(SetError::ActionOutOfRange { episode: index, step: i / ROBOT_DOFS, value: episode.actions[i] });
    }
    Ok(())
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    pub(crate) fn provenance(task: Task) -> Provenance {
        Provenance {
            source: "test".into(),
            synthetic: true,
            task,
            generator: "unit test".into(),
            seed: Some(7),
            origin: None,
            notes: vec![],
        }
    }

    /// A two-step episode of `task` whose values count up from `start`.
    pub(crate) fn episode(task: Task, start: f64) -> Episode {
        let width = DemonstrationSet::observation_width(task);
        Episode {
            observations: (0..3 * width).map(|i| start + i as f64).collect(),
            actions: (0..2 * ROBOT_DOFS).map(|i| (i as f64 / 20.0) - 0.5).collect(),
            rewards: vec![0.0, 1.0],
            terminations: vec![false, true],
            truncations: vec![false, false],
            seed: Some(3),
        }
    }

    #[test]
    fn transitions_pair_each_observation_with_the_next() {
        let set = DemonstrationSet::new(Task::Microwave, provenance(Task::Microwave), vec![episode(Task::Microwave, 0.0)]).unwrap();
        let width = set.width();
        assert_eq!(width, 61);
        let transitions: Vec<_> = set.transitions(ObservationLayout::GoalConditioned).collect();
        assert_eq!(transitions.len(), 2);
        assert_eq!(transitions[1].observation[0], width as f64);
        assert_eq!(transitions[1].next_observation[0], 2.0 * width as f64);
        assert!(transitions[1].terminated && !transitions[0].terminated);
        let plain: Vec<_> = set.transitions(ObservationLayout::Plain).collect();
        assert_eq!(plain[0].observation.len(), BASE_OBSERVATION);
    }

    #[test]
    fn checks_name_the_field_and_the_step() {
        let task = Task::TopBurner;
        let mut bad = episode(task, 0.0);
        bad.actions[ROBOT_DOFS + 2] = f64::NAN;
        let err = DemonstrationSet::new(task, provenance(task), vec![episode(task, 0.0), bad]).unwrap_err();
        assert_eq!(err.to_string(), "episode 1, step 1: `actions` holds NaN, expected a finite number");

        let mut narrow = episode(task, 0.0);
        narrow.observations.truncate(3 * 61);
        let err = DemonstrationSet::new(task, provenance(task), vec![narrow]).unwrap_err();
        assert!(matches!(err, SetError::Shape { field: "observations", expected: 189, .. }), "{err}");

        let mut wild = episode(task, 0.0);
        wild.actions[0] = 1.5;
        assert!(matches!(DemonstrationSet::new(task, provenance(task), vec![wild]), Err(SetError::ActionOutOfRange { value, .. }) if value == 1.5));
        assert_eq!(DemonstrationSet::new(task, provenance(task), vec![]), Err(SetError::Empty));
    }

    #[test]
    fn stats_and_hash() {
        let task = Task::Microwave;
        let mut failed = episode(task, 5.0);
        failed.rewards = vec![0.0, 0.0];
        failed.terminations = vec![false, false];
        failed.truncations = vec![false, true];
        let set = DemonstrationSet::new(task, provenance(task), vec![episode(task, 0.0), failed]).unwrap();
        let stats = set.stats();
        assert_eq!((stats.episodes, stats.steps, stats.successes), (2, 4, 1));
        assert_eq!((stats.return_mean, stats.return_min, stats.return_max), (0.5, 0.0, 1.0));
        let same = DemonstrationSet::new(task, Provenance { seed: None, ..provenance(task) }, set.episodes().to_vec()).unwrap();
        assert_eq!(set.content_hash(), same.content_hash(), "provenance does not enter the hash");
        let mut other = set.episodes().to_vec();
        other[0].observations[4] += 1e-12;
        assert_ne!(set.content_hash(), DemonstrationSet::new(task, provenance(task), other).unwrap().content_hash());
    }
}
