//! `bench train`: the paper's training loop end to end, in env steps per second, and where the
//! time goes.
//!
//! The run is the benchmark's own: paper preset (500-step episodes, gravity (0, 0, −1)),
//! microwave, `SacConfig::paper()` (512×2 networks, batch 64, 4 updates per env step), phase I
//! of three-phase SAC (half of each mini-batch from the demonstrations), through
//! [`crate::run::train_profiled`], the loop every sweep runs. The expert store is filled with
//! random transitions of the task's sizes past the 64,000-transition warm-up, so every timed
//! env step does its four updates (the values in the buffer do not change the cost of a step).
//!
//! Two layouts of the same machine: one run whose rayon pool has every core, and one run per
//! core side by side (a pool of one thread each, as a sweep gives them). The machine's total is
//! the sum of the runs' rates. `scripts/bench_train_torch.py` times the same loop in PyTorch on
//! Gymnasium-Robotics.
//!
//! Fresh networks are not the whole truth: late in a run, subnormal optimiser moments once made
//! the update four times slower (see `agent::kernels::flush_subnormal`). `bench train --from
//! RUN_DIR` ([`run_from_checkpoint`]) therefore also times episodes of a real run, continued
//! from its checkpoint: its trained networks and optimiser state, its buffer, its schedule.

use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::agent::SacConfig;
use crate::buffer::{Mixing, Transition};
use crate::env::kitchen::{KitchenConfig, KitchenEnv, KitchenModel, Preset, Task};
use crate::env::Environment;
use crate::run::{train_profiled, EpisodeRecord, EvaluationRecord, MemorySink, Profile, RunConfig, RunOutcome, Sink, Stage, UpdateRecord};
use crate::schedule::{Phase, Schedule};

/// One run's measurement.
#[derive(Debug, Clone)]
pub struct TrainBench {
    /// Threads of the run's pool.
    pub threads: usize,
    pub env_steps: usize,
    pub updates: usize,
    /// Wall time of the timed steps.
    pub seconds: f64,
    pub profile: Profile,
}

impl TrainBench {
    pub fn env_steps_per_second(&self) -> f64 {
        self.env_steps as f64 / self.seconds
    }
}

/// The benchmark's run configuration for `steps` timed env steps (one episode of that length).
fn bench_config(sac: SacConfig, steps: usize) -> (KitchenConfig, RunConfig) {
    let mut env = KitchenConfig::preset(Preset::Paper, vec![Task::Microwave]);
    // One episode as long as the measurement, so no reset falls inside it; the random policy
    // does not open the door, so the episode runs to its end.
    env.max_episode_steps = steps;
    let run = RunConfig {
        sac,
        schedule: Schedule { phases: vec![Phase { expert_ratio: 0.5, episodes: 1 }] },
        mixing: Mixing::Split,
        random_steps: 0,
        evaluate_every: 0,
        evaluation_episodes: 0,
        seed: 0,
    };
    (env, run)
}

/// Random transitions of the environment's sizes, enough to pass the warm-up.
fn filler(obs_size: usize, act_size: usize, count: usize) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut values = |n: usize| -> Vec<f64> { (0..n).map(|_| rng.random_range(-1.0..1.0)).collect() };
    (values(count * obs_size), values(count * act_size), values(count * obs_size))
}

/// Times `steps` env steps of one run on a rayon pool of `threads` threads.
pub fn run_one(model: Arc<KitchenModel>, sac: &SacConfig, steps: usize, threads: usize) -> anyhow::Result<TrainBench> {
    let (env_config, run) = bench_config(sac.clone(), steps);
    let mut env = KitchenEnv::with_model(model.clone(), env_config.clone())?;
    let mut eval_env = KitchenEnv::with_model(model, env_config)?;
    let (obs_size, act_size) = (env.observation_size(), env.action_size());
    let count = sac.warmup_transitions + sac.batch_size;
    let (obs, actions, next) = filler(obs_size, act_size, count);
    let demonstrations: Vec<Transition<'_>> = (0..count)
        .map(|i| Transition {
            observation: &obs[i * obs_size..(i + 1) * obs_size],
            action: &actions[i * act_size..(i + 1) * act_size],
            reward: 0.0,
            next_observation: &next[i * obs_size..(i + 1) * obs_size],
            terminated: false,
        })
        .collect();
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build()?;
    pool.install(|| {
        let mut profile = Profile::enabled();
        let mut sink = MemorySink::default();
        let start = Instant::now();
        train_profiled(&mut env, &mut eval_env, &demonstrations, &run, &mut sink, None, &mut profile)?;
        let seconds = start.elapsed().as_secs_f64();
        let episode = sink.episodes.last().ok_or_else(|| anyhow::anyhow!("the bench episode did not end"))?;
        // The first step finds no agent transition to sample beside the expert ones.
        anyhow::ensure!(sink.updates.len() + sac.updates_per_step >= steps * sac.updates_per_step, "only {} updates in {steps} steps", sink.updates.len());
        Ok(TrainBench { threads, env_steps: episode.env_steps, updates: sink.updates.len(), seconds, profile })
    })
}

/// A resumed run's records, stopping it after `episodes` episodes.
struct StopAfter {
    records: MemorySink,
    episodes: usize,
}

impl Sink for StopAfter {
    fn episode(&mut self, record: &EpisodeRecord) {
        self.records.episode(record);
    }
    fn update(&mut self, record: &UpdateRecord) {
        self.records.update(record);
    }
    fn evaluation(&mut self, _: &EvaluationRecord) {}
    fn finished(&mut self, _: &RunOutcome) {}
    fn should_stop(&self) -> bool {
        self.records.episodes.len() >= self.episodes
    }
}

/// Times `episodes` training episodes of the unfinished run in `run_dir`, continued from its
/// checkpoint on a pool of one thread (as a sweep with a run per core gives it), in memory:
/// the folder is only read. Evaluations are left out (they are not training steps).
pub fn run_from_checkpoint(run_dir: &Path, episodes: usize) -> anyhow::Result<(String, TrainBench)> {
    let spec = crate::sweep::read_config(run_dir)?;
    let state = crate::sweep::read_checkpoint(run_dir)?;
    let label = format!("{}, from its checkpoint after episode {}", spec.label(), state.next_episode);
    let model = Arc::new(KitchenModel::load_default(spec.env.gravity)?);
    let mut env = KitchenEnv::with_model(model.clone(), spec.env.clone())?;
    let mut eval_env = KitchenEnv::with_model(model, spec.env.clone())?;
    let run = RunConfig { evaluate_every: 0, ..spec.run.clone() };
    let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build()?;
    pool.install(|| {
        let mut profile = Profile::enabled();
        let mut sink = StopAfter { records: MemorySink::default(), episodes };
        let start = Instant::now();
        train_profiled(&mut env, &mut eval_env, &[], &run, &mut sink, Some(state), &mut profile)?;
        let seconds = start.elapsed().as_secs_f64();
        let env_steps = sink.records.episodes.iter().map(|e| e.length).sum();
        Ok((label, TrainBench { threads: 1, env_steps, updates: sink.records.updates.len(), seconds, profile }))
    })
}

/// `runs` runs side by side, each on a pool of `threads` threads.
pub fn run_side_by_side(model: Arc<KitchenModel>, sac: &SacConfig, steps: usize, runs: usize, threads: usize) -> anyhow::Result<Vec<TrainBench>> {
    std::thread::scope(|scope| {
        let handles: Vec<_> = (0..runs).map(|_| scope.spawn(|| run_one(model.clone(), sac, steps, threads))).collect();
        handles.into_iter().map(|h| h.join().map_err(|_| anyhow::anyhow!("a bench run panicked"))?).collect()
    })
}

/// The report: per layout, each run's env steps/s and updates/s, the machine's total, and the
/// share of each stage in a run's time.
pub fn format_report(layouts: &[(String, Vec<TrainBench>)]) -> String {
    let mut out = String::new();
    for (name, runs) in layouts {
        let total: f64 = runs.iter().map(TrainBench::env_steps_per_second).sum();
        out += &format!("{name}: machine {total:.1} env steps/s\n");
        for (i, run) in runs.iter().enumerate() {
            out += &format!(
                "  run {i} ({} thread{}): {:.1} env steps/s, {:.1} updates/s, {} steps in {:.1} s\n",
                run.threads,
                if run.threads == 1 { "" } else { "s" },
                run.env_steps_per_second(),
                run.updates as f64 / run.seconds,
                run.env_steps,
                run.seconds
            );
            let mut line = String::from("    time per env step:");
            let mut accounted = 0.0;
            for stage in Stage::ALL {
                let seconds = run.profile.seconds(stage);
                accounted += seconds;
                line += &format!(" {} {:.2} ms ({:.0} %),", stage.name(), 1e3 * seconds / run.env_steps as f64, 100.0 * seconds / run.seconds);
            }
            let other = run.seconds - accounted;
            line += &format!(" other {:.2} ms ({:.0} %)\n", 1e3 * other / run.env_steps as f64, 100.0 * other / run.seconds);
            out += &line;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_bench_run_is_the_papers_phase_one_with_one_long_episode() {
        let (env, run) = bench_config(SacConfig::paper(), 300);
        assert_eq!(env.max_episode_steps, 300);
        assert_eq!(env.gravity, [0.0, 0.0, -1.0]);
        assert_eq!(run.sac, SacConfig::paper());
        assert_eq!(run.schedule.total_episodes(), 1);
        assert_eq!(run.schedule.expert_ratio(0), 0.5);
        assert_eq!(run.random_steps, 0, "the policy acts, so acting is timed");
    }
}
