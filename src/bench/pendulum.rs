//! `bench pendulum`: does the SAC learn? Pendulum-v1 for 20,000 env steps (100 episodes) on
//! several seeds; the mean return of the last 10 training episodes should reach −200 on at least
//! 4 of 5 seeds (the RL Zoo's tuned Stable-Baselines3 SAC scores about −175 there).

use rayon::prelude::*;

use crate::agent::{Alpha, Precision, SacConfig};
use crate::buffer::Mixing;
use crate::env::pendulum::Pendulum;
use crate::run::{train, MemorySink, RunConfig, RunOutcome};
use crate::schedule::Schedule;

/// The Pendulum hyper-parameters: the RL Zoo's for SAC (lr 1e-3, batch 256, τ 0.005, γ 0.99,
/// auto α, one update per step after 100 random steps), with 128×2 networks instead of 256×2.
pub fn pendulum_config(seed: u64, precision: Precision) -> RunConfig {
    RunConfig {
        sac: SacConfig {
            hidden: vec![128, 128],
            actor_learning_rate: 1e-3,
            critic_learning_rate: 1e-3,
            gamma: 0.99,
            tau: 0.005,
            batch_size: 256,
            buffer_capacity: 1_000_000,
            updates_per_step: 1,
            warmup_transitions: 100,
            reward_scale: 1.0,
            augmentation_scale: 0.0,
            alpha: Alpha::Auto { initial: 1.0, learning_rate: 1e-3 },
            log_std_bounds: [-20.0, 2.0],
            precision,
        },
        schedule: Schedule::constant(0.0, 100),
        mixing: Mixing::Split,
        random_steps: 100,
        evaluate_every: 0,
        evaluation_episodes: 0,
        seed,
    }
}

/// One seed's result.
#[derive(Debug, Clone)]
pub struct PendulumResult {
    pub seed: u64,
    pub last_10_mean_return: f64,
    pub env_steps: usize,
    pub wall_seconds: f64,
    pub diverged: bool,
}

/// Trains every seed (in parallel on the rayon pool) and reports each.
pub fn run(seeds: &[u64], precision: Precision) -> anyhow::Result<Vec<PendulumResult>> {
    seeds
        .par_iter()
        .map(|&seed| {
            let config = pendulum_config(seed, precision);
            let (mut env, mut eval_env) = (Pendulum::new(), Pendulum::new());
            let mut sink = MemorySink::default();
            let outcome = train(&mut env, &mut eval_env, &[], &config, &mut sink)?;
            let last: Vec<f64> = sink.episodes.iter().rev().take(10).map(|e| e.episode_return).collect();
            Ok(PendulumResult {
                seed,
                last_10_mean_return: last.iter().sum::<f64>() / last.len().max(1) as f64,
                env_steps: sink.episodes.last().map_or(0, |e| e.env_steps),
                wall_seconds: sink.episodes.last().map_or(0.0, |e| e.wall_seconds),
                diverged: matches!(outcome, RunOutcome::Diverged { .. }),
            })
        })
        .collect()
}

pub fn format_report(results: &[PendulumResult]) -> String {
    let mut out = String::from("seed  env steps  last-10 mean return  wall s  verdict\n");
    for r in results {
        let verdict = if r.diverged { "diverged" } else if r.last_10_mean_return >= -200.0 { "solved (>= -200)" } else { "not solved" };
        out += &format!("{:>4}  {:>9}  {:>19.1}  {:>6.0}  {verdict}\n", r.seed, r.env_steps, r.last_10_mean_return, r.wall_seconds);
    }
    let solved = results.iter().filter(|r| !r.diverged && r.last_10_mean_return >= -200.0).count();
    out += &format!("{solved} of {} seeds reach -200 (target: at least 4 of 5)\n", results.len());
    out
}
