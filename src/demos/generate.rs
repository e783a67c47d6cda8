//! Demonstration sets made by the scripted expert: successful episodes only, in order of their
//! seeds, so the same (task, count, seed, environment options) gives the same set, bit for bit,
//! however many threads run it.
//!
//! Not for: the expert's control (see `expert`) or caching (see `source`).

use std::sync::Arc;

use rand::{RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use super::expert::{ExpertVariety, ScriptedExpert};
use super::set::{DemonstrationSet, Episode, Provenance};
use crate::env::kitchen::{KitchenConfig, KitchenEnv, KitchenModel, ObservationLayout, Task};
use crate::env::Environment;

/// Names the generator in every set's provenance. Bump the version whenever the expert's
/// behaviour changes, so cached sets of the old expert are not reused.
pub const GENERATOR: &str = "kitchen-sac scripted expert v1";

/// Why a set could not be generated.
#[derive(Debug, thiserror::Error)]
pub enum GenerateError {
    #[error("the scripted expert solved {task} in only {solved} of {attempts} attempts; {wanted} demonstrations were asked for")]
    TooFewSuccesses { task: Task, solved: usize, attempts: usize, wanted: usize },
    #[error("asked for 0 demonstrations of {0}")]
    NoEpisodes(Task),
    #[error(transparent)]
    Other(#[from] anyhow::Error),
}

/// Time limit of demonstration episodes, whatever the run's own limit: a short-horizon run
/// (a CI sweep) still learns from whole, successful demonstrations.
pub const DEMO_MAX_STEPS: usize = 500;

/// The environment options demonstrations of `task` are made with: `base`, for `task` alone,
/// with the goal-conditioned observation (a set keeps all of it; runs cut what they need) and
/// [`DEMO_MAX_STEPS`] steps.
pub fn demo_config(base: &KitchenConfig, task: Task) -> KitchenConfig {
    KitchenConfig { tasks: vec![task], observation: ObservationLayout::GoalConditioned, max_episode_steps: DEMO_MAX_STEPS, ..base.clone() }
}

/// The environment seed of candidate episode `index` of a set generated with `seed`.
pub fn episode_seed(seed: u64, index: usize) -> u64 {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_word_pos(2 * index as u128);
    rng.next_u64()
}

/// `episodes` successful demonstrations of `task` under `base`'s options, by the expert with
/// `variety`.
pub fn generate(kitchen: &Arc<KitchenModel>, base: &KitchenConfig, task: Task, episodes: usize, seed: u64, variety: &ExpertVariety) -> Result<DemonstrationSet, GenerateError> {
    if episodes == 0 {
        return Err(GenerateError::NoEpisodes(task));
    }
    let config = demo_config(base, task);
    let max_attempts = 2 * episodes + 20;
    let mut kept: Vec<Episode> = Vec::with_capacity(episodes);
    let mut attempts = 0;
    while kept.len() < episodes && attempts < max_attempts {
        let batch = (episodes - kept.len()).max(2).min(max_attempts - attempts);
        let results: Vec<Episode> = (attempts..attempts + batch)
            .into_par_iter()
            .map(|i| run_episode(kitchen, &config, task, episode_seed(seed, i), variety))
            .collect::<anyhow::Result<_>>()?;
        attempts += batch;
        kept.extend(results.into_iter().filter(Episode::is_success));
    }
    if kept.len() < episodes {
        return Err(GenerateError::TooFewSuccesses { task, solved: kept.len(), attempts, wanted: episodes });
    }
    kept.truncate(episodes);
    let mut notes = vec![
        format!("environment options: {}", serde_json::to_string(&config).expect("config serialises")),
        format!("kept the first {episodes} successful episodes of {attempts} attempted"),
    ];
    if !variety.is_default() {
        notes.push(format!("expert variety: {}", variety.describe()));
    }
    let provenance = Provenance {
        source: "scripted".into(),
        synthetic: true,
        task,
        generator: GENERATOR.into(),
        seed: Some(seed),
        origin: None,
        notes,
    };
    DemonstrationSet::new(task, provenance, kept).map_err(|e| GenerateError::Other(e.into()))
}

fn run_episode(kitchen: &Arc<KitchenModel>, config: &KitchenConfig, task: Task, seed: u64, variety: &ExpertVariety) -> anyhow::Result<Episode> {
    let mut env = KitchenEnv::with_model(kitchen.clone(), config.clone())?;
    let mut expert = ScriptedExpert::with_variety(&env, task, variety.clone())?;
    let (mut observation, _) = env.reset(Some(seed));
    expert.begin_episode(&env, seed);
    let mut episode = Episode::starting_at(observation.clone(), Some(seed));
    loop {
        let action = expert.act(&env, &observation);
        let step = env.step(&action)?;
        episode.actions.extend_from_slice(&action);
        episode.observations.extend_from_slice(&step.observation);
        episode.rewards.push(step.reward);
        episode.terminations.push(step.terminated);
        episode.truncations.push(step.truncated);
        observation = step.observation;
        if step.terminated || step.truncated {
            return Ok(episode);
        }
    }
}
