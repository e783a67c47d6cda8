//! `bench env`: how fast the kitchen steps, and what the wrapper costs.
//!
//! Two loops simulate the same trajectory, episode by episode in turn: the environment
//! (`KitchenEnv::step`: action mapping, 40 `mj_step`, observation noise, reward) and raw physics
//! (the same control targets, recorded from the environment once, fed to `mj_step` directly). The physics ceiling is
//! `mj_step/s ÷ 40` env steps per second; the wrapper's cost is how far below it the environment
//! runs. Both run on one thread, then on every core with one environment per thread sharing one
//! model. The report names the physics backend (`crate::sim::backend`), whose speeds differ ~5x.

use std::sync::{Arc, Barrier};
use std::time::Instant;

use crate::env::kitchen::{KitchenConfig, KitchenEnv, KitchenModel, Preset, Task, FRAME_SKIP, INIT_QPOS};
use crate::env::Environment;
use crate::sim::Data;

/// One measurement at one thread count.
#[derive(Debug, Clone, PartialEq)]
pub struct EnvBenchRow {
    pub threads: usize,
    /// `mj_step` calls per second, all threads together.
    pub mj_steps_per_second: f64,
    /// Environment steps per second, all threads together.
    pub env_steps_per_second: f64,
}

impl EnvBenchRow {
    /// `mj_step/s ÷ 40`: the most env steps per second the physics allows.
    pub fn ceiling(&self) -> f64 {
        self.mj_steps_per_second / FRAME_SKIP as f64
    }

    /// Share of the ceiling lost to the environment's own work.
    pub fn wrapper_cost(&self) -> f64 {
        1.0 - self.env_steps_per_second / self.ceiling()
    }
}

/// The action of step `t`: a slow sinusoid on every joint, so the arm moves as a policy's would.
fn bench_action(t: usize) -> [f64; 9] {
    std::array::from_fn(|j| 0.6 * (2.0 * std::f64::consts::PI * t as f64 / 30.0 + 0.7 * j as f64).sin())
}

fn bench_config() -> KitchenConfig {
    KitchenConfig::preset(Preset::Gymnasium, vec![Task::Microwave])
}

/// The control targets the environment sends during one episode.
fn record_controls(kitchen: &Arc<KitchenModel>, steps: usize) -> anyhow::Result<Vec<[f64; 9]>> {
    let mut env = KitchenEnv::with_model(kitchen.clone(), bench_config())?;
    env.reset(Some(0));
    let mut controls = Vec::with_capacity(steps);
    for t in 0..steps {
        env.step(&bench_action(t))?;
        let mut ctrl = [0.0; 9];
        ctrl.copy_from_slice(env.data().ctrl());
        controls.push(ctrl);
    }
    Ok(controls)
}

/// One thread's measurement: environment episodes and raw-physics episodes, interleaved one
/// by one so that drifts of the machine's speed hit both alike.
fn measure_thread(kitchen: &Arc<KitchenModel>, controls: &[[f64; 9]], episodes: usize, start_line: &Barrier) -> anyhow::Result<EnvBenchRow> {
    let mut env = KitchenEnv::with_model(kitchen.clone(), bench_config())?;
    let mut data = Data::new(kitchen.model().clone());
    let zero_qvel = vec![0.0; kitchen.model().nv()];
    let (mut env_steps, mut env_seconds, mut mj_steps, mut mj_seconds) = (0usize, 0.0, 0usize, 0.0);
    start_line.wait();
    for _ in 0..episodes {
        let start = Instant::now();
        // Seed 0, as when the controls were recorded: the same trajectory, contact for contact.
        env.reset(Some(0));
        for t in 0..controls.len() {
            env.step(&bench_action(t))?;
        }
        env_seconds += start.elapsed().as_secs_f64();
        env_steps += controls.len();

        let start = Instant::now();
        data.reset();
        data.set_state(&INIT_QPOS, &zero_qvel)?;
        for ctrl in controls {
            data.ctrl_mut().copy_from_slice(ctrl);
            for _ in 0..FRAME_SKIP {
                data.step();
            }
        }
        mj_seconds += start.elapsed().as_secs_f64();
        mj_steps += controls.len() * FRAME_SKIP;
    }
    Ok(EnvBenchRow { threads: 1, mj_steps_per_second: mj_steps as f64 / mj_seconds, env_steps_per_second: env_steps as f64 / env_seconds })
}

/// Measures on `threads` threads at once (one environment and one `Data` per thread, one shared
/// model); rates add up over threads.
fn measure(kitchen: &Arc<KitchenModel>, controls: &[[f64; 9]], episodes: usize, threads: usize) -> anyhow::Result<EnvBenchRow> {
    let start_line = Barrier::new(threads);
    let rows: Vec<anyhow::Result<EnvBenchRow>> = std::thread::scope(|scope| {
        let handles: Vec<_> =
            (0..threads).map(|_| scope.spawn(|| measure_thread(kitchen, controls, episodes, &start_line))).collect();
        handles.into_iter().map(|h| h.join().expect("benchmark thread panicked")).collect()
    });
    let mut total = EnvBenchRow { threads, mj_steps_per_second: 0.0, env_steps_per_second: 0.0 };
    for row in rows {
        let row = row?;
        total.mj_steps_per_second += row.mj_steps_per_second;
        total.env_steps_per_second += row.env_steps_per_second;
    }
    Ok(total)
}

/// Operations per second of a pure-arithmetic loop on `threads` threads at once: how well the
/// machine itself scales across its cores right now, with no memory traffic to share. Sixteen
/// independent multiply-adds per iteration keep the floating-point units busy, so two threads
/// sharing one physical core (SMT siblings) or a busy host show up as scaling below 2x.
pub fn arithmetic_control(threads: usize) -> f64 {
    const ITERATIONS: u64 = 20_000_000;
    let start = Instant::now();
    std::thread::scope(|scope| {
        for t in 0..threads {
            scope.spawn(move || {
                let mut x: [f64; 16] = std::array::from_fn(|i| 1.0 + (i + t) as f64);
                for _ in 0..ITERATIONS {
                    for v in x.iter_mut() {
                        *v = *v * 0.999_999_9 + 1e-7;
                    }
                    x = std::hint::black_box(x);
                }
                std::hint::black_box(x)
            });
        }
    });
    (threads as u64 * ITERATIONS * 16) as f64 / start.elapsed().as_secs_f64()
}

/// Measures at one thread and at `all_threads`, `episodes` episodes of 280 steps of each kind
/// per thread.
pub fn run(kitchen: Arc<KitchenModel>, episodes: usize, all_threads: usize) -> anyhow::Result<Vec<EnvBenchRow>> {
    let controls = record_controls(&kitchen, bench_config().max_episode_steps)?;
    let mut thread_counts = vec![1];
    if all_threads > 1 {
        thread_counts.push(all_threads);
    }
    thread_counts.into_iter().map(|threads| measure(&kitchen, &controls, episodes, threads)).collect()
}

/// The table `bench env` prints, headed by the physics backend it ran on (numbers from two
/// backends are never to be mixed); `control` is the arithmetic loop's scaling, if measured.
pub fn format_report(rows: &[EnvBenchRow], control: Option<f64>) -> String {
    let mut out = format!("physics backend: {}\n", crate::sim::backend());
    out += "threads  mj_step/s  ceiling (env steps/s)  env steps/s  wrapper cost\n";
    for row in rows {
        out += &format!(
            "{:>7}  {:>9.0}  {:>21.1}  {:>11.1}  {:>11.2} %\n",
            row.threads,
            row.mj_steps_per_second,
            row.ceiling(),
            row.env_steps_per_second,
            100.0 * row.wrapper_cost()
        );
    }
    if let [one, all, ..] = rows {
        out += &format!(
            "scaling, {} threads over 1: mj_step {:.2}x, env steps {:.2}x\n",
            all.threads,
            all.mj_steps_per_second / one.mj_steps_per_second,
            all.env_steps_per_second / one.env_steps_per_second
        );
        if let Some(control) = control {
            out += &format!("machine's own scaling now (pure arithmetic, {} threads over 1): {control:.2}x\n", all.threads);
        }
    }
    out
}
