//! Command-line parsing (clap) and dispatch to the library. Errors are reported here, once,
//! with their whole chain of causes.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;

use anyhow::Context;
use clap::{Parser, Subcommand};

use kitchen_sac::bench;
use kitchen_sac::env::kitchen::{KitchenConfig, KitchenEnv, KitchenModel, ObservationLayout, Preset, Task};
use kitchen_sac::env::Environment;
use kitchen_sac::rollout;

#[derive(Parser)]
#[command(name = "kitchen-sac", version, about = "Three-phase SAC with online behaviour cloning on Franka Kitchen")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run an experiment's grid of runs (methods × tasks × seeds) in parallel.
    Sweep {
        /// Experiment file (TOML), e.g. experiments/all.toml.
        config: PathBuf,
        /// Runs at a time (default: the number of cores).
        #[arg(long)]
        jobs: Option<usize>,
        /// Run only shard I of N of the grid (e.g. 0/4), into the same layout.
        #[arg(long)]
        shard: Option<String>,
        /// Skip runs that already ended (the default).
        #[arg(long, conflicts_with = "fresh")]
        resume: bool,
        /// Rerun every run, even those that ended.
        #[arg(long)]
        fresh: bool,
        /// Print the grid, the demonstration sets and an estimate of the work; run nothing.
        #[arg(long)]
        dry_run: bool,
        /// Add runs to a sweep folder whose runs were computed on another backend (MuJoCo
        /// release or precision) than this machine's; the figures then flag the folder MIXED.
        #[arg(long)]
        allow_mixed_backends: bool,
        /// Override a value of the experiment file: a TOML value on a key path, e.g.
        /// `--set sac.hidden=[256,256] --set seeds=[0,1,2]` (repeatable; recorded in each
        /// run's config.json).
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
        /// Folder that holds sweep folders.
        #[arg(long, default_value = "results")]
        out: PathBuf,
    },
    /// Draw a sweep's figures (PNG and SVG, under DIR/figures) and write DIR/REPORT.md.
    Figures {
        /// The sweep folder, results/<sweep>.
        folder: PathBuf,
        /// EMA smoothing factor of the training figures (the paper's plots: 0.3).
        #[arg(long, default_value_t = 0.3)]
        ema_alpha: f64,
        /// Bootstrap resamples for confidence intervals.
        #[arg(long, default_value_t = 2000)]
        resamples: usize,
        /// Skip the paper's Figures 9–12 (frames of a saved policy's successful episode per
        /// task, rendered headless with MuJoCo on EGL).
        #[arg(long)]
        no_snapshots: bool,
    },
    /// Run one run of an experiment's grid, into the sweep's layout, on every core; an
    /// unfinished run continues from its checkpoint, an ended one is skipped (as in `sweep`).
    Run {
        config: PathBuf,
        #[arg(long)]
        task: Task,
        #[arg(long, value_enum)]
        method: kitchen_sac::method::Method,
        #[arg(long)]
        seed: u64,
        #[arg(long, default_value = "results")]
        out: PathBuf,
        /// Run it again from the start even if it ended or has a checkpoint.
        #[arg(long)]
        fresh: bool,
        /// As `sweep --allow-mixed-backends`.
        #[arg(long)]
        allow_mixed_backends: bool,
        /// Override a value of the experiment file, as `sweep --set`.
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
    },
    /// Evaluate a run's saved policy (deterministic actions) on fresh seeds: success rate and
    /// mean return with 95 % bootstrap intervals, printed and written as tables.
    Evaluate {
        /// A run folder, e.g. results/results/microwave/three-phase/seed-0.
        run_dir: PathBuf,
        /// Episodes, on seeds 2,000,000,000 + i (seeds no training episode or training-time
        /// evaluation uses).
        #[arg(long, default_value_t = 100)]
        episodes: usize,
        /// The environment seeds instead, one episode each (e.g. 5,6,7).
        #[arg(long, value_delimiter = ',', conflicts_with = "episodes")]
        seeds: Option<Vec<u64>>,
        /// Where the per-episode table goes (CSV and Parquet; a `-summary` table beside it).
        /// Default: RUN_DIR/policy/evaluation.csv.
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Rerun the first episodes of a run folder from its config.json and compare the records
    /// with the folder's tables, bit for bit (exit status 1 if any value differs).
    Verify {
        /// A run folder, e.g. results/results/microwave/three-phase/seed-0.
        run_dir: PathBuf,
        /// Episodes to rerun (all the folder has, if fewer). The default passes the paper
        /// configuration's warm-up, so updates are compared too; it takes minutes.
        #[arg(long, default_value_t = kitchen_sac::verify::DEFAULT_EPISODES)]
        episodes: usize,
    },
    /// Write the Parquet copies of the episode and evaluation tables that run folders lack, from
    /// their CSV ones: a run killed, or one stopped by a signal by a build older than commit
    /// ad0f583 (which kept only its live CSV tables). Runs another process is running are left
    /// alone; a run resumed later removes its Parquet tables again until it stops or ends.
    Tables {
        /// A run folder, a sweep folder (results/<sweep>) or a folder of sweeps.
        folder: PathBuf,
    },
    /// Look inside an unfinished run from its checkpoint: its critics' values and its policy's
    /// actions on the demonstrations and on its own transitions, and a mini-batch's make-up.
    Probe {
        /// A run folder with a checkpoint (an unfinished run).
        run_dir: PathBuf,
        /// Rows drawn from each store.
        #[arg(long, default_value_t = kitchen_sac::probe::DEFAULT_ROWS)]
        rows: usize,
    },
    /// Render an episode headless (MuJoCo's renderer on EGL) into PNG frames and an animated
    /// GIF: a run's saved policy, or the scripted expert with --expert.
    Render {
        /// A run folder with a saved policy (not with --expert).
        #[arg(required_unless_present = "expert")]
        run_dir: Option<PathBuf>,
        /// Render the scripted expert instead, on --task with the paper preset.
        #[arg(long, requires = "task", conflicts_with = "run_dir")]
        expert: bool,
        #[arg(long)]
        task: Option<Task>,
        /// Environment seed of the episode.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Draw every this many env steps (and the reset and the last step).
        #[arg(long, default_value_t = 5)]
        every: usize,
        /// Frame size in pixels, WIDTHxHEIGHT (at most 640x480).
        #[arg(long, default_value = "320x240")]
        size: String,
        /// Output folder. Default: RUN_DIR/video, or results/video-expert-<task>.
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Work with the environment directly.
    Env {
        #[command(subcommand)]
        command: EnvCommand,
    },
    /// Make, convert and inspect demonstration sets.
    Demos {
        #[command(subcommand)]
        command: DemosCommand,
    },
    /// Throughput benchmarks.
    Bench {
        #[command(subcommand)]
        command: BenchCommand,
    },
}

#[derive(Subcommand)]
enum EnvCommand {
    /// Replay a CSV of actions (one row of 9 values per step) from reset and write a per-step
    /// trace: step, reward, terminated, truncated, obs_*, qpos_* (the reset is step 0).
    Rollout {
        /// Task of the episode (e.g. microwave, "top burner" or top-burner).
        #[arg(long)]
        task: Task,
        /// Environment preset.
        #[arg(long, value_enum, default_value = "gymnasium")]
        preset: Preset,
        /// Seed of the observation noise.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// CSV file of actions.
        #[arg(long)]
        actions: PathBuf,
        /// Trace to write (CSV).
        #[arg(long)]
        out: PathBuf,
        /// Turn the observation noise off (physics only).
        #[arg(long)]
        no_noise: bool,
        /// Observe Gymnasium's 59 values only, without the task's achieved and desired goal.
        #[arg(long)]
        plain_observation: bool,
        /// Keep stepping after the episode terminates or is truncated.
        #[arg(long)]
        past_episode_end: bool,
    },
}

/// The formats `demos inspect` and `demos convert` read.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum DemoFormat {
    /// A Minari dataset folder or its main_data.hdf5 (ours included).
    Minari,
    /// A D4RL kitchen HDF5 file (actions replayed).
    D4rl,
    /// A Relay Policy Learning .mjl log, or a folder of them (controls replayed).
    Mjl,
    /// The paper's human_memory_<task>.npz.
    PaperNpz,
}

#[derive(Subcommand)]
enum DemosCommand {
    /// Run the scripted expert and write its successful episodes as a Minari dataset folder
    /// (OUT/data/main_data.hdf5 + OUT/data/metadata.json), labelled synthetic.
    Generate {
        #[arg(long)]
        task: Task,
        /// Successful episodes to keep.
        #[arg(long)]
        episodes: usize,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        #[arg(long, value_enum, default_value = "paper")]
        preset: Preset,
        /// The expert's variety where it differs from the default, as the keys of a TOML
        /// table, e.g. 'action_noise = 0.2, start_actions = 10' (keys: pregrasp_jitter, lead,
        /// max_step, start_actions, start_action_scale, action_noise).
        #[arg(long, value_parser = parse_variety)]
        variety: Option<kitchen_sac::demos::expert::ExpertVariety>,
        /// Dataset folder to write.
        #[arg(long)]
        out: PathBuf,
    },
    /// Episodes, steps, success rate, return and length statistics, and provenance of a set.
    Inspect {
        /// The file or folder.
        path: PathBuf,
        /// Task whose episodes to read (default: the task our own files record).
        #[arg(long)]
        task: Option<Task>,
        #[arg(long, value_enum, default_value = "minari")]
        format: DemoFormat,
        /// Preset of the environment that replays D4RL and .mjl actions.
        #[arg(long, value_enum, default_value = "paper")]
        preset: Preset,
    },
    /// Read a set in any supported format and write it as a Minari dataset folder.
    Convert {
        path: PathBuf,
        #[arg(long)]
        task: Task,
        #[arg(long, value_enum)]
        format: DemoFormat,
        #[arg(long, value_enum, default_value = "paper")]
        preset: Preset,
        #[arg(long)]
        out: PathBuf,
    },
}

#[derive(Subcommand)]
enum BenchCommand {
    /// Raw mj_step/s, env steps/s and the wrapper's cost, on one core and on all cores.
    Env {
        /// Episodes of 280 steps of each kind (environment, raw physics) per thread.
        #[arg(long, default_value_t = 3)]
        episodes: usize,
        /// Threads for the all-cores measurement (default: available cores).
        #[arg(long)]
        threads: Option<usize>,
    },
    /// Gradient updates per second for the paper's networks (512×2, batch 64), and GFLOP/s.
    Update {
        /// Timed updates per thread count.
        #[arg(long, default_value_t = 200)]
        updates: usize,
        /// Thread counts to measure, each in a process of its own (a rayon pool of that size).
        #[arg(long, value_delimiter = ',', default_value = "1,2")]
        threads: Vec<usize>,
        /// Observation size (63: a two-joint task with the paper's goal observation).
        #[arg(long, default_value_t = 63)]
        obs: usize,
        /// Arithmetic of the matrix products.
        #[arg(long, value_enum, default_value = "f32")]
        precision: PrecisionArg,
    },
    /// The paper's training loop end to end (paper preset, microwave, 512×2, batch 64, 4 updates
    /// per env step, every timed step updating): env steps/s and where the time goes, for one run
    /// on every core and for one run per core side by side.
    Train {
        /// Timed env steps per run.
        #[arg(long, default_value_t = 200)]
        steps: usize,
        /// Layouts to measure: `one` (one run, a pool of every core), `side-by-side` (one run
        /// per core, one thread each).
        #[arg(long, value_delimiter = ',', default_value = "one,side-by-side")]
        layouts: Vec<TrainLayout>,
        /// Arithmetic of the matrix products.
        #[arg(long, value_enum, default_value = "f32")]
        precision: PrecisionArg,
        /// Time a real run instead: episodes of the unfinished run in this folder, continued
        /// from its checkpoint (its networks, optimiser state, buffer and configuration) on one
        /// thread. The folder is only read.
        #[arg(long, value_name = "RUN_DIR", conflicts_with_all = ["steps", "layouts", "precision"])]
        from: Option<PathBuf>,
        /// Episodes to time with --from.
        #[arg(long, default_value_t = 1, requires = "from")]
        episodes: usize,
    },
    /// The scripted expert's success rate and mean length per task and preset.
    Expert {
        /// Tasks (default: all seven).
        #[arg(long, value_delimiter = ',')]
        tasks: Vec<Task>,
        /// Presets to run.
        #[arg(long, value_enum, value_delimiter = ',', default_value = "gymnasium,paper")]
        presets: Vec<Preset>,
        /// Seeds per task and preset.
        #[arg(long, default_value_t = 100)]
        episodes: usize,
    },
    /// Does SAC learn? Pendulum-v1, 20,000 env steps per seed; prints the last-10 mean return.
    Pendulum {
        /// Seeds to train (in parallel).
        #[arg(long, value_delimiter = ',', default_value = "0,1,2,3,4")]
        seeds: Vec<u64>,
        /// Arithmetic of the matrix products.
        #[arg(long, value_enum, default_value = "f32")]
        precision: PrecisionArg,
    },
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum PrecisionArg {
    F32,
    Bf16,
}

impl PrecisionArg {
    fn precision(self) -> kitchen_sac::agent::Precision {
        match self {
            PrecisionArg::F32 => kitchen_sac::agent::Precision::F32,
            PrecisionArg::Bf16 => kitchen_sac::agent::Precision::Bf16,
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum TrainLayout {
    One,
    SideBySide,
}

/// Marks the child process of `bench update` that measures one thread count.
const UPDATE_BENCH_CHILD: &str = "KITCHEN_SAC_UPDATE_BENCH_CHILD";

pub fn main() -> ExitCode {
    match run(Cli::parse()) {
        Ok(code) => code,
        Err(error) => {
            eprintln!("error: {error:#}");
            ExitCode::FAILURE
        }
    }
}

fn run(cli: Cli) -> anyhow::Result<ExitCode> {
    match cli.command {
        Command::Env { command: EnvCommand::Rollout { task, preset, seed, actions, out, no_noise, plain_observation, past_episode_end } } => {
            let mut config = KitchenConfig::preset(preset, vec![task]);
            if no_noise {
                config = config.without_noise();
            }
            if plain_observation {
                config.observation = ObservationLayout::Plain;
            }
            let mut env = KitchenEnv::new(config)?;
            let actions = rollout::read_actions(&actions, 9)?;
            let trace = rollout::rollout(&mut env, seed, &actions, past_episode_end)?;
            rollout::write_trace(&out, &trace)?;
            let last = trace.rows.last().expect("a trace holds at least the reset");
            eprintln!(
                "wrote {} ({} steps after reset{})",
                out.display(),
                trace.rows.len() - 1,
                if trace.unused_actions > 0 {
                    format!(
                        "; the episode {} at step {}, {} actions not replayed (see --past-episode-end)",
                        if last.terminated { "terminated" } else { "was truncated" },
                        last.step,
                        trace.unused_actions
                    )
                } else {
                    String::new()
                }
            );
            Ok(ExitCode::SUCCESS)
        }
        Command::Demos { command } => demos_command(command),
        Command::Render { run_dir, expert, task, seed, every, size, out } => {
            let (width, height) = size
                .split_once('x')
                .and_then(|(w, h)| Some((w.parse::<usize>().ok()?, h.parse::<usize>().ok()?)))
                .ok_or_else(|| anyhow::anyhow!("--size {size}: expected WIDTHxHEIGHT, e.g. 320x240"))?;
            let options = kitchen_sac::video::RenderOptions { width, height, every, ..Default::default() };
            let (recording, files) = if expert {
                let task = task.expect("clap requires --task with --expert");
                let mut env = kitchen_sac::video::environment(&KitchenConfig::preset(Preset::Paper, vec![task]))?;
                let expert = kitchen_sac::demos::expert::ScriptedExpert::new(&env, task)?;
                let out = out.unwrap_or_else(|| PathBuf::from("results").join(format!("video-expert-{}", task.slug())));
                kitchen_sac::video::render_episode(&mut env, task, &mut kitchen_sac::video::Actor::Expert(expert), seed, &options, &out)?
            } else {
                let run_dir = run_dir.expect("clap requires RUN_DIR without --expert");
                let spec = kitchen_sac::sweep::read_config(&run_dir)?;
                let policy = kitchen_sac::policy::Policy::load(&run_dir)?;
                let mut env = kitchen_sac::video::environment(&spec.env)?;
                policy.check_sizes(env.observation_size(), env.action_size()).map_err(|e| anyhow::anyhow!("{}: {e}", run_dir.display()))?;
                let out = out.unwrap_or_else(|| run_dir.join("video"));
                kitchen_sac::video::render_episode(&mut env, spec.task, &mut kitchen_sac::video::Actor::Policy(&policy), seed, &options, &out)?
            };
            let e = recording.episode;
            println!(
                "{} frames of an episode of {} steps on seed {}: {}, return {:.2}",
                recording.frames.len(),
                e.length,
                e.seed,
                if e.success { "success" } else { "no success" },
                e.episode_return
            );
            println!("wrote {} PNG frames and {}", files.len() - 1, files.last().expect("the GIF").display());
            Ok(ExitCode::SUCCESS)
        }
        Command::Evaluate { run_dir, episodes, seeds, out } => {
            let seeds = seeds.unwrap_or_else(|| (0..episodes as u64).map(|i| kitchen_sac::evaluate::FRESH_SEEDS + i).collect());
            anyhow::ensure!(!seeds.is_empty(), "--episodes must be at least 1");
            let evaluation = kitchen_sac::evaluate::evaluate_run(&run_dir, &seeds)?;
            print!("{}", kitchen_sac::evaluate::format_evaluation(&evaluation));
            let out = out.unwrap_or_else(|| run_dir.join(kitchen_sac::policy::FOLDER).join("evaluation.csv"));
            for file in kitchen_sac::evaluate::write_evaluation(&evaluation, &out)? {
                println!("wrote {}", file.display());
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Probe { run_dir, rows } => {
            print!("{}", kitchen_sac::probe::format_probe(&kitchen_sac::probe::probe_run(&run_dir, rows)?));
            Ok(ExitCode::SUCCESS)
        }
        Command::Verify { run_dir, episodes } => {
            let verification = kitchen_sac::verify::verify_run(&run_dir, episodes, &kitchen_sac::demos::source::Cache::default_location())?;
            print!("{}", kitchen_sac::verify::format_verification(&verification));
            Ok(if verification.reproduced() { ExitCode::SUCCESS } else { ExitCode::FAILURE })
        }
        Command::Tables { folder } => {
            use kitchen_sac::sweep::ParquetTables;
            for (dir, tables) in kitchen_sac::sweep::write_missing_parquet(&folder)? {
                let what = match tables {
                    ParquetTables::Wrote(files) => {
                        let files: Vec<String> = files.iter().map(|(file, rows)| format!("{file} ({rows} rows)")).collect();
                        format!("wrote {}", files.join(", "))
                    }
                    ParquetTables::Complete => "has its Parquet tables".to_string(),
                    ParquetTables::Running => "being run by another process, left alone".to_string(),
                };
                println!("{}: {what}", dir.display());
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Figures { folder, ema_alpha, resamples, no_snapshots } => {
            anyhow::ensure!(ema_alpha > 0.0 && ema_alpha <= 1.0, "--ema-alpha {ema_alpha}: expected a value in (0, 1]");
            anyhow::ensure!(resamples > 0, "--resamples must be at least 1");
            let options = kitchen_sac::figures::FigureOptions { ema_alpha, resamples, snapshots: !no_snapshots, ..Default::default() };
            let report = kitchen_sac::figures::make_figures(&folder, &options)?;
            for file in &report.files {
                println!("wrote {}", file.display());
            }
            for gap in &report.gaps {
                eprintln!("gap: {gap}");
            }
            for warning in &report.warnings {
                eprintln!("WARNING: {warning}");
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Sweep { config, jobs, shard, resume: _, fresh, dry_run, allow_mixed_backends, set, out } => {
            let experiment = kitchen_sac::experiment::Experiment::load_with(&config, &set)?;
            let mut options = kitchen_sac::sweep::SweepOptions::new(out);
            if let Some(jobs) = jobs {
                anyhow::ensure!(jobs > 0, "--jobs must be at least 1");
                options.jobs = jobs;
            }
            options.shard = shard.map(|s| kitchen_sac::sweep::parse_shard(&s)).transpose().map_err(anyhow::Error::msg)?;
            options.fresh = fresh;
            options.allow_mixed_backends = allow_mixed_backends;
            if dry_run {
                print!("{}", kitchen_sac::sweep::dry_run(&experiment, &options));
                return Ok(ExitCode::SUCCESS);
            }
            sweep_and_report(&experiment, &options)
        }
        Command::Run { config, task, method, seed, out, fresh, allow_mixed_backends, set } => {
            let mut experiment = kitchen_sac::experiment::Experiment::load_with(&config, &set)?;
            let before = experiment.runs.len();
            let grid = kitchen_sac::sweep::Grid::of(&experiment);
            experiment.runs.retain(|r| r.task == task && r.method == method && r.seed == seed);
            anyhow::ensure!(
                !experiment.runs.is_empty(),
                "{}: its grid ({before} runs) has no run {task} / {method} / seed {seed}",
                config.display()
            );
            let mut options = kitchen_sac::sweep::SweepOptions::new(out);
            options.jobs = 1;
            options.grid = Some(grid);
            options.fresh = fresh;
            options.allow_mixed_backends = allow_mixed_backends;
            sweep_and_report(&experiment, &options)
        }
        Command::Bench { command: BenchCommand::Env { episodes, threads } } => {
            let threads = threads.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
            anyhow::ensure!(episodes > 0, "--episodes must be at least 1");
            let config = KitchenConfig::preset(Preset::Gymnasium, vec![Task::Microwave]);
            let kitchen = Arc::new(KitchenModel::load_default(config.gravity).context("loading the kitchen model")?);
            eprintln!(
                "{}; {episodes} episode(s) of {} steps of each kind per thread, interleaved",
                kitchen_sac::sim::backend(),
                config.max_episode_steps
            );
            let rows = bench::env::run(kitchen, episodes, threads)?;
            let control = (threads > 1).then(|| bench::env::arithmetic_control(threads) / bench::env::arithmetic_control(1));
            print!("{}", bench::env::format_report(&rows, control));
            Ok(ExitCode::SUCCESS)
        }
        Command::Bench { command: BenchCommand::Update { updates, threads, obs, precision } } => {
            let config = kitchen_sac::agent::SacConfig { precision: precision.precision(), ..kitchen_sac::agent::SacConfig::paper() };
            let in_child = std::env::var_os(UPDATE_BENCH_CHILD).is_some();
            if !in_child {
                println!(
                    "threads  updates/s  GFLOP/s  (hidden {:?}, batch {}, obs {obs}, act 9, {}, oneDNN {})",
                    config.hidden,
                    config.batch_size,
                    config.precision.name(),
                    kitchen_sac::onednn::version()
                );
            }
            for n in threads {
                if in_child {
                    let result = bench::update::run(&config, obs, 9, updates, 20, n)?;
                    println!("{:>7}  {:>9.1}  {:>7.1}", result.threads, result.updates_per_second, result.gflops());
                    continue;
                }
                // Each thread count in a process of its own, so one measurement leaves nothing
                // (pools, caches, oneDNN's kernels) to the next.
                let status = std::process::Command::new(std::env::current_exe()?)
                    .args(["bench", "update", "--updates", &updates.to_string(), "--threads", &n.to_string(), "--obs", &obs.to_string()])
                    .args(["--precision", config.precision.name()])
                    .env(UPDATE_BENCH_CHILD, "1")
                    .status()?;
                anyhow::ensure!(status.success(), "the {n}-thread measurement failed");
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Bench { command: BenchCommand::Train { from: Some(run_dir), episodes, .. } } => {
            anyhow::ensure!(episodes > 0, "--episodes must be at least 1");
            eprintln!("{}; timing {episodes} episode(s) of {}", kitchen_sac::sim::backend(), run_dir.display());
            let (label, run) = bench::train::run_from_checkpoint(&run_dir, episodes)?;
            print!("{}", bench::train::format_report(&[(label, vec![run])]));
            Ok(ExitCode::SUCCESS)
        }
        Command::Bench { command: BenchCommand::Train { steps, layouts, precision, from: None, .. } } => {
            anyhow::ensure!(steps >= 2, "--steps must be at least 2");
            let sac = kitchen_sac::agent::SacConfig { precision: precision.precision(), ..kitchen_sac::agent::SacConfig::paper() };
            let kitchen = Arc::new(KitchenModel::load_default([0.0, 0.0, -1.0]).context("loading the kitchen model")?);
            let cores = kitchen_sac::sweep::available_cores();
            eprintln!(
                "MuJoCo {}; paper preset, microwave, hidden {:?}, batch {}, {} updates per env step, {} products; {steps} timed env steps per run; {cores} cores",
                kitchen_sac::sim::library_version_string(),
                sac.hidden,
                sac.batch_size,
                sac.updates_per_step,
                sac.precision.name()
            );
            let mut results = Vec::new();
            for layout in layouts {
                let (name, runs) = match layout {
                    TrainLayout::One => (format!("one run, {cores} threads"), vec![bench::train::run_one(kitchen.clone(), &sac, steps, cores)?]),
                    TrainLayout::SideBySide => (format!("{cores} runs side by side, 1 thread each"), bench::train::run_side_by_side(kitchen.clone(), &sac, steps, cores, 1)?),
                };
                results.push((name, runs));
            }
            print!("{}", bench::train::format_report(&results));
            Ok(ExitCode::SUCCESS)
        }
        Command::Bench { command: BenchCommand::Expert { tasks, presets, episodes } } => {
            let tasks = if tasks.is_empty() { Task::ALL.to_vec() } else { tasks };
            eprintln!("physics backend: {}", kitchen_sac::sim::backend());
            let rows = bench::expert::run(&tasks, &presets, episodes)?;
            print!("{}", bench::expert::format_report(&rows));
            Ok(ExitCode::SUCCESS)
        }
        Command::Bench { command: BenchCommand::Pendulum { seeds, precision } } => {
            eprintln!("{} products", precision.precision().name());
            let results = bench::pendulum::run(&seeds, precision.precision())?;
            print!("{}", bench::pendulum::format_report(&results));
            Ok(ExitCode::SUCCESS)
        }
    }
}

/// `--variety`'s value: the keys of an inline TOML table, validated.
fn parse_variety(keys: &str) -> Result<kitchen_sac::demos::expert::ExpertVariety, String> {
    #[derive(serde::Deserialize)]
    struct Wrapper {
        variety: kitchen_sac::demos::expert::ExpertVariety,
    }
    let wrapper: Wrapper = toml::from_str(&format!("variety = {{ {keys} }}")).map_err(|e| format!("{keys:?}: {}", e.message()))?;
    wrapper.variety.validate("--variety")?;
    Ok(wrapper.variety)
}

fn demos_command(command: DemosCommand) -> anyhow::Result<ExitCode> {
    use kitchen_sac::demos::{d4rl, generate, minari, mjl, npz, DemonstrationSet};
    let load_kitchen = |preset: Preset| -> anyhow::Result<(Arc<KitchenModel>, KitchenConfig)> {
        let config = KitchenConfig::preset(preset, vec![Task::Microwave]);
        let kitchen = Arc::new(KitchenModel::load_default(config.gravity).context("loading the kitchen model")?);
        Ok((kitchen, config))
    };
    let read = |path: &std::path::Path, task: Task, format: DemoFormat, preset: Preset| -> anyhow::Result<DemonstrationSet> {
        Ok(match format {
            DemoFormat::Minari => minari::read(path, task, minari::Selection::UntilTaskCompleted)?,
            DemoFormat::PaperNpz => npz::read(path, task)?,
            DemoFormat::D4rl => {
                let (kitchen, config) = load_kitchen(preset)?;
                d4rl::read(path, &kitchen, &config, task, 0)?
            }
            DemoFormat::Mjl => {
                let (kitchen, config) = load_kitchen(preset)?;
                mjl::read(path, &kitchen, &config, task, 0)?
            }
        })
    };
    match command {
        DemosCommand::Generate { task, episodes, seed, preset, variety, out } => {
            let (kitchen, config) = load_kitchen(preset)?;
            let started = std::time::Instant::now();
            let set = generate::generate(&kitchen, &config, task, episodes, seed, &variety.unwrap_or_default())?;
            let id = format!("kitchen-sac/scripted-{}-v0", task.slug());
            let file = minari::write(&set, &out, &id)?;
            println!("wrote {} ({} episodes, {} steps, {:.1} s)", file.display(), episodes, set.total_steps(), started.elapsed().as_secs_f64());
            print!("{}", format_inspection(&set));
        }
        DemosCommand::Inspect { path, task, format, preset } => {
            let task = match task {
                Some(task) => task,
                None if format == DemoFormat::Minari => recorded_task(&path)?,
                None => anyhow::bail!("{}: give --task for the {format:?} format, which does not record one", path.display()),
            };
            let set = read(&path, task, format, preset)?;
            print!("{}", format_inspection(&set));
        }
        DemosCommand::Convert { path, task, format, preset, out } => {
            let set = read(&path, task, format, preset)?;
            let id = format!("kitchen-sac/converted-{}-v0", task.slug());
            let file = minari::write(&set, &out, &id)?;
            println!("wrote {}", file.display());
            print!("{}", format_inspection(&set));
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// The task a Minari file of ours records in its provenance, or the only task of another one.
fn recorded_task(path: &std::path::Path) -> anyhow::Result<Task> {
    let file = kitchen_sac::demos::minari::data_file(path);
    let tasks = kitchen_sac::demos::minari::stored_tasks(&file)?;
    match tasks.as_slice() {
        [task] => Ok(*task),
        _ => anyhow::bail!(
            "{}: holds the tasks {}; choose one with --task",
            file.display(),
            tasks.iter().map(|t| format!("{:?}", t.name())).collect::<Vec<_>>().join(", ")
        ),
    }
}

fn format_inspection(set: &kitchen_sac::demos::DemonstrationSet) -> String {
    let s = set.stats();
    let p = set.provenance();
    let mut out = format!(
        "task:          {}\nsource:        {}{}\ngenerator:     {}\n",
        set.task(),
        p.source,
        if p.synthetic { " (SYNTHETIC: scripted, not human demonstrations)" } else { "" },
        p.generator
    );
    if let Some(seed) = p.seed {
        out += &format!("seed:          {seed}\n");
    }
    if let Some(origin) = &p.origin {
        out += &format!("read from:     {origin}\n");
    }
    out += &format!(
        "episodes:      {}\nsteps:         {}\nobservation:   {} values (59 + goal {} + goal {})\nsuccess rate:  {:.1} % ({} of {})\nreturn:        mean {:.3}, min {:.3}, max {:.3}\nlength:        mean {:.1}, min {}, max {}\narm spread:    {:.4} rad (std of the robot's joint positions across episodes at the same step, mean over joints and steps)\ncontent hash:  {}\n",
        s.episodes,
        s.steps,
        set.width(),
        set.task().goal().len(),
        set.task().goal().len(),
        100.0 * s.success_rate,
        s.successes,
        s.episodes,
        s.return_mean,
        s.return_min,
        s.return_max,
        s.length_mean,
        s.length_min,
        s.length_max,
        s.arm_spread,
        set.content_hash()
    );
    for note in &p.notes {
        out += &format!("note:          {note}\n");
    }
    out
}

fn sweep_and_report(experiment: &kitchen_sac::experiment::Experiment, options: &kitchen_sac::sweep::SweepOptions) -> anyhow::Result<ExitCode> {
    let report = kitchen_sac::sweep::run_sweep(experiment, options)?;
    eprintln!(
        "{}: {} runs ran, {} skipped; {} env steps in {:.1} s ({:.1} env steps/s)",
        report.folder.display(),
        report.ran,
        report.skipped,
        report.env_steps,
        report.wall_seconds,
        report.env_steps as f64 / report.wall_seconds.max(1e-9)
    );
    for failure in &report.failed {
        eprintln!("failed: {failure}");
    }
    for run in &report.busy {
        eprintln!("not run here: {run}: another process on this folder is running it");
    }
    if report.signalled {
        for run in &report.interrupted {
            eprintln!("interrupted: {run} (checkpointed)");
        }
        eprintln!("stopped by a signal; the same command resumes the sweep (exit status {INTERRUPTED_EXIT})");
        return Ok(ExitCode::from(INTERRUPTED_EXIT));
    }
    Ok(if report.failed.is_empty() { ExitCode::SUCCESS } else { ExitCode::FAILURE })
}

/// The exit status of a sweep stopped by SIGTERM or SIGINT after checkpointing its runs (BSD's
/// EX_TEMPFAIL: try again later); `scripts/slurm-array.sh` requeues its job on it.
const INTERRUPTED_EXIT: u8 = 75;
