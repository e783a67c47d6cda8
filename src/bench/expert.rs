//! `bench expert`: the scripted expert's success rate and mean episode length per task and
//! preset, over many seeds (each seed: the observation noise and the expert's jitter).

use std::sync::Arc;

use rayon::prelude::*;

use crate::demos::expert::ScriptedExpert;
use crate::env::kitchen::{KitchenConfig, KitchenEnv, KitchenModel, Preset, Task};
use crate::env::Environment;

/// One (task, preset) line of the table.
#[derive(Debug, Clone)]
pub struct ExpertRow {
    pub task: Task,
    pub preset: Preset,
    /// Share of successful episodes.
    pub success_rate: f64,
    /// Mean length of the successful episodes (0 if none).
    pub mean_length: f64,
    pub episodes: usize,
}

/// One episode; returns (success, length).
fn episode(kitchen: &Arc<KitchenModel>, config: &KitchenConfig, task: Task, seed: u64) -> anyhow::Result<(bool, usize)> {
    let mut env = KitchenEnv::with_model(kitchen.clone(), config.clone())?;
    let mut expert = ScriptedExpert::new(&env, task)?;
    let (mut obs, _) = env.reset(Some(seed));
    expert.begin_episode(&env, seed);
    loop {
        let action = expert.act(&env, &obs);
        let step = env.step(&action)?;
        obs = step.observation;
        if step.terminated || step.truncated {
            return Ok((env.is_success(&step.info), env.elapsed_steps()));
        }
    }
}

pub fn run(tasks: &[Task], presets: &[Preset], episodes: usize) -> anyhow::Result<Vec<ExpertRow>> {
    let mut rows = Vec::new();
    for &preset in presets {
        let base = KitchenConfig::preset(preset, vec![Task::Microwave]);
        let kitchen = Arc::new(KitchenModel::load_default(base.gravity)?);
        for &task in tasks {
            let config = KitchenConfig { tasks: vec![task], ..base.clone() };
            let done: Vec<(bool, usize)> =
                (0..episodes as u64).into_par_iter().map(|seed| episode(&kitchen, &config, task, seed)).collect::<anyhow::Result<_>>()?;
            let successes: Vec<usize> = done.iter().filter(|(s, _)| *s).map(|(_, l)| *l).collect();
            let mean_length = if successes.is_empty() { 0.0 } else { successes.iter().sum::<usize>() as f64 / successes.len() as f64 };
            let success_rate = successes.len() as f64 / done.len().max(1) as f64;
            rows.push(ExpertRow { task, preset, success_rate, mean_length, episodes });
        }
    }
    Ok(rows)
}

pub fn format_report(rows: &[ExpertRow]) -> String {
    let mut out = String::from("task            preset     episodes  success  mean length of successes\n");
    for row in rows {
        let preset = format!("{:?}", row.preset).to_lowercase();
        out += &format!("{:<15} {:<10} {:>8}  {:>6.1} %  {:>8.1}\n", row.task.name(), preset, row.episodes, 100.0 * row.success_rate, row.mean_length);
    }
    out
}
