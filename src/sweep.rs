//! A sweep: the runs of an experiment's grid (or one shard of it), in parallel on a rayon
//! pool, each writing its records, resolved configuration and manifest under
//! `<out>/<sweep>/<task>/<method>/seed-<k>/`, then the summary of every run found there.
//!
//! - Threads: at most `--jobs` runs at a time (default: one per core), never more than the runs
//!   left; each run gets a rayon pool of its own with the cores shared among the runs that can
//!   run now ([`threads_per_run`]), so a grid smaller than the machine, or its last runs, use
//!   the spare cores for their matrix multiplies and twin critics. The count is in each run's
//!   manifest.
//! - A run's `manifest.json` is written when it starts (`running`) and rewritten when it ends
//!   (`done`, `diverged` or `failed` with the reason) or a signal stops it (`interrupted`);
//!   every file is written atomically. While it runs its tables are live CSV files; when it
//!   ends or stops, the whole tables in CSV and Parquet (a run killed outright keeps the CSV
//!   ones: [`write_missing_parquet`] writes their Parquet copies once its process is gone).
//! - Every `checkpoint_every` episodes (`[run]`, default 50) a run saves `checkpoint.bin`:
//!   networks, optimisers, replay buffer, schedule position, every random stream, and the
//!   records so far. A sweep run again on the same folder skips runs whose manifest says they
//!   ended and continues the others from their checkpoint (or their start, without one); the
//!   records then equal those of a run never interrupted. `--fresh` reruns everything.
//! - A run that fails is recorded and the sweep goes on; the caller exits non-zero.
//! - `--shard I/N` takes every N-th run of the grid from I, into the same layout, so shards on
//!   several machines fill one folder; the summary reads whatever runs the folder holds.
//! - A run is locked while a process runs it (an advisory lock on
//!   `<sweep>/.locks/<task>-<method>-seed-<k>.lock`, released when the process ends, however it
//!   ends): a second sweep or `run` on the same folder skips that run and says so, rather than
//!   writing the same files at once.
//! - `grid.json` in the sweep's folder lists the whole grid of the experiment the last `sweep` or `run`
//!   on it was given (every shard's runs; [`Grid`]), so a reader of the folder knows which runs
//!   have not started (`run`, one run of a grid, records the whole grid too).
//!
//! Not for: parsing experiment files (see `crate::experiment`) or plotting.

use std::collections::{BTreeMap, BTreeSet};
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Instant;

use indicatif::{MultiProgress, ProgressBar, ProgressDrawTarget, ProgressStyle};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use crate::atomic_file::write_atomically;
use crate::demos::source::{Cache, DemoSource};
use crate::demos::DemonstrationSet;
use crate::env::kitchen::{KitchenEnv, KitchenModel, ObservationLayout, Task};
use crate::experiment::{Experiment, RunSpec};
use crate::metrics::{self, records_frame, summarise_episodes, write_table, LiveCsv};
use crate::agent::{Sac, UpdateInfo};
use crate::policy;
use crate::run::{train_from, Checkpoint, EpisodeRecord, EvaluationRecord, MemorySink, PolicyPoint, RunOutcome, Sink, TrainState, UpdateRecord};

pub const MANIFEST: &str = "manifest.json";
pub const CONFIG: &str = "config.json";
pub const CHECKPOINT: &str = "checkpoint.bin";
pub const GRID: &str = "grid.json";
const LOCKS: &str = ".locks";

/// Takes the run's lock in the sweep folder, or `None` if another process holds it.
fn lock_run(folder: &Path, spec: &RunSpec) -> anyhow::Result<Option<std::fs::File>> {
    lock_run_named(folder, spec.task, spec.method.name(), spec.seed)
}

/// [`lock_run`] for the run of `task`, `method` and `seed`, as its manifest names it.
fn lock_run_named(folder: &Path, task: Task, method: &str, seed: u64) -> anyhow::Result<Option<std::fs::File>> {
    let dir = folder.join(LOCKS);
    std::fs::create_dir_all(&dir).map_err(|e| anyhow::anyhow!("{}: {e}", dir.display()))?;
    let path = dir.join(format!("{}-{}-seed-{}.lock", task.slug(), method, seed));
    let file = std::fs::OpenOptions::new().create(true).truncate(false).write(true).open(&path).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    match file.try_lock() {
        Ok(()) => Ok(Some(file)),
        Err(std::fs::TryLockError::WouldBlock) => Ok(None),
        Err(std::fs::TryLockError::Error(e)) => Err(anyhow::anyhow!("{}: {e}", path.display())),
    }
}

/// `grid.json`: the experiment file and every run of its grid, in the grid's order.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Grid {
    pub experiment: PathBuf,
    pub runs: Vec<GridRun>,
}

/// One run of a [`Grid`]: its folder is `<task slug>/<method>/seed-<seed>`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GridRun {
    pub task: Task,
    pub method: String,
    pub seed: u64,
    pub episodes: usize,
}

impl Grid {
    pub fn of(experiment: &Experiment) -> Grid {
        Grid {
            experiment: experiment.file.clone(),
            runs: experiment.runs.iter().map(|r| GridRun { task: r.task, method: r.method.name().to_string(), seed: r.seed, episodes: r.run.schedule.total_episodes() }).collect(),
        }
    }
}

/// A sweep folder's `grid.json`, if it has a readable one.
pub fn read_grid(folder: &Path) -> Option<Grid> {
    serde_json::from_str(&std::fs::read_to_string(folder.join(GRID)).ok()?).ok()
}

/// How a run ended, or that it has not.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RunStatus {
    Running,
    /// Stopped by a signal between two episodes, with a checkpoint there: resumed like a
    /// running one.
    Interrupted,
    Done,
    Diverged,
    Failed,
}

impl RunStatus {
    /// Running or interrupted: a sweep on the folder continues it.
    pub fn is_unfinished(self) -> bool {
        matches!(self, RunStatus::Running | RunStatus::Interrupted)
    }
}

/// What a run's folder says about where it came from and how it ended.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    pub sweep: String,
    pub task: Task,
    pub method: String,
    pub seed: u64,
    pub status: RunStatus,
    pub reason: Option<String>,
    pub crate_version: String,
    pub git_commit: String,
    pub mujoco_version: String,
    /// The physics backend, e.g. "MuJoCo 3.3.7 (PyPI wheel)" (empty in older manifests).
    #[serde(default)]
    pub backend: String,
    /// The precision the networks' products ran in ("f32" or "bf16"; empty in older manifests).
    #[serde(default)]
    pub precision: String,
    pub model_hash: String,
    pub demonstrations: Option<DemoProvenance>,
    pub started: String,
    pub ended: Option<String>,
    pub episodes: usize,
    pub env_steps: usize,
    pub updates: usize,
    /// Seconds of training, across resumptions (the last episode's `wall_seconds`; manifests
    /// written before this was so give only the last process's time).
    pub wall_seconds: f64,
    /// Threads of the run's own pool (0 in manifests written before they were recorded).
    #[serde(default)]
    pub threads: usize,
    /// The commits of the binaries that ran this run before it was last resumed, oldest first
    /// (`git_commit` is the latest one's).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub earlier_commits: Vec<String>,
    /// The kernel oneDNN picked for the run's products on the CPU that ran it
    /// ([`crate::onednn::product_kernel`]; empty in older manifests): records repeat bit for
    /// bit only on a CPU that picks the same code ([`crate::onednn::same_kernel_code`]). A run
    /// resumed on a CPU that picks another lists both, the first records' first, joined by
    /// [`KERNEL_THEN`].
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub product_kernel: String,
}

/// Joins the kernels of a run resumed on another CPU in [`Manifest::product_kernel`].
pub const KERNEL_THEN: &str = ", then ";

/// The demonstrations a run learned from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DemoProvenance {
    pub source: String,
    pub synthetic: bool,
    pub generator: String,
    pub episodes: usize,
    pub transitions: usize,
    pub content_hash: String,
}

/// How to run a sweep.
#[derive(Debug, Clone, PartialEq)]
pub struct SweepOptions {
    pub jobs: usize,
    /// (index, count)
    pub shard: Option<(usize, usize)>,
    /// Rerun runs that already ended.
    pub fresh: bool,
    /// The folder that holds sweep folders (`results`).
    pub out: PathBuf,
    /// Where generated demonstrations are cached.
    pub cache: Cache,
    /// Show live progress bars (a terminal) or print plain lines.
    pub progress_bars: bool,
    /// The grid `grid.json` records; `None`: the experiment's (`run` passes the whole grid of
    /// the experiment it takes one run from).
    pub grid: Option<Grid>,
    /// Add runs to a folder whose runs were computed on another backend (see
    /// [`refuse_mixed_backends`]).
    pub allow_mixed_backends: bool,
}

impl SweepOptions {
    pub fn new(out: impl Into<PathBuf>) -> SweepOptions {
        SweepOptions {
            jobs: available_cores(),
            shard: None,
            fresh: false,
            out: out.into(),
            cache: Cache::default_location(),
            progress_bars: std::io::stderr().is_terminal(),
            allow_mixed_backends: false,
            grid: None,
        }
    }
}

pub fn available_cores() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

/// Threads for a run that starts while `unfinished` runs of the sweep have not ended (itself
/// included) and at most `workers` run at once: the cores shared among the runs that can run
/// now, at least one each.
pub fn threads_per_run(cores: usize, workers: usize, unfinished: usize) -> usize {
    (cores / workers.min(unfinished).max(1)).max(1)
}

/// What a sweep did.
#[derive(Debug, Clone, PartialEq)]
pub struct SweepReport {
    pub folder: PathBuf,
    pub ran: usize,
    pub skipped: usize,
    pub failed: Vec<String>,
    /// Runs stopped by a signal, with a checkpoint (resume with the same command).
    pub interrupted: Vec<String>,
    /// A SIGTERM or SIGINT came: some runs may not have started.
    pub signalled: bool,
    /// Runs skipped because another process was running them.
    pub busy: Vec<String>,
    pub env_steps: usize,
    pub wall_seconds: f64,
}

/// Parses `--shard I/N`.
pub fn parse_shard(text: &str) -> Result<(usize, usize), String> {
    let (i, n) = text.split_once('/').ok_or_else(|| format!("--shard {text:?}: expected I/N, e.g. 0/4"))?;
    let (i, n): (usize, usize) = (i.trim().parse().map_err(|_| format!("--shard {text:?}: I is not a number"))?, n.trim().parse().map_err(|_| format!("--shard {text:?}: N is not a number"))?);
    if n == 0 || i >= n {
        return Err(format!("--shard {text:?}: expected 0 ≤ I < N"));
    }
    Ok((i, n))
}

/// The runs this invocation is responsible for.
pub fn selected_runs<'a>(experiment: &'a Experiment, options: &SweepOptions) -> Vec<&'a RunSpec> {
    match options.shard {
        Some((index, count)) => experiment.shard(index, count),
        None => experiment.runs.iter().collect(),
    }
}

/// The `--dry-run` text: the grid, the demonstration sets, an estimate of the work.
pub fn dry_run(experiment: &Experiment, options: &SweepOptions) -> String {
    let runs = selected_runs(experiment, options);
    let folder = options.out.join(&experiment.name);
    let mut out = format!("sweep {:?} from {} into {}\n", experiment.name, experiment.file.display(), folder.display());
    if let Some((i, n)) = options.shard {
        out += &format!("shard {i}/{n}: {} of {} runs\n", runs.len(), experiment.runs.len());
    }
    let workers = options.jobs.clamp(1, runs.len().max(1));
    let threads = threads_per_run(available_cores(), workers, runs.len());
    out += &format!("{} runs, {workers} at a time, {threads} thread(s) each:\n", runs.len());
    let (mut episodes, mut steps, mut updates, mut update_flops) = (0usize, 0usize, 0usize, 0.0f64);
    for spec in &runs {
        let e = spec.run.schedule.total_episodes();
        let s = e * spec.env.max_episode_steps;
        let u = s * spec.run.sac.updates_per_step;
        episodes += e;
        steps += s;
        updates += u;
        let sac = &spec.run.sac;
        // FrankaKitchen-v1 observes 59 robot and object values, then the task's achieved and
        // desired goal when goal-conditioned; its arm takes 9 actions.
        let obs = match spec.env.observation {
            ObservationLayout::Plain => 59,
            ObservationLayout::GoalConditioned => 59 + 2 * spec.task.goal().len(),
        };
        let per_update = crate::bench::update::flops_per_update(obs, 9, &sac.hidden, sac.batch_size);
        // Measured on the 2-core development machine (bench update): the products make about
        // 100 GFLOP/s in f32 and 190 in bf16 for the whole machine (its two vCPUs share one
        // core's vector units, so runs side by side do not add to it).
        let rate = if sac.precision.effective() == crate::agent::Precision::Bf16 { 190e9 } else { 100e9 };
        update_flops += u as f64 * per_update / rate;
        let state = match read_manifest(&folder.join(spec.relative_dir())) {
            Some(m) if !m.status.is_unfinished() && !options.fresh => format!(" [{:?}: skipped]", m.status).to_lowercase(),
            _ => String::new(),
        };
        out += &format!("  {:<45} {:>6} episodes, ≤ {:>8} env steps{state}\n", spec.label(), e, s);
    }
    let mut sets: BTreeSet<(Task, String)> = BTreeSet::new();
    for spec in &runs {
        if let Some(source) = &spec.demos {
            sets.insert((spec.task, source.describe()));
        }
    }
    out += "demonstration sets:\n";
    if sets.is_empty() {
        out += "  none\n";
    }
    for (task, description) in &sets {
        let cached = runs.iter().find(|s| s.task == *task && s.demos.is_some()).and_then(|s| match &s.demos {
            Some(DemoSource::Scripted { episodes, seed, variety }) => Some(options.cache.scripted_path(&s.env, *task, *episodes, *seed, variety)),
            _ => None,
        });
        let state = match cached {
            Some(path) if path.exists() => format!(" (cached: {})", path.display()),
            Some(path) => format!(" (to generate into {})", path.display()),
            None => " (to read)".into(),
        };
        out += &format!("  {task}: {description}{state}\n");
    }
    // Physics per core, measured with bench env: ~100 env steps/s on MuJoCo 2.2.2, ~500 on 3.3.7.
    let physics_rate = if crate::sim::library_version() >= 300 { 500.0 } else { 100.0 };
    let cores = available_cores().min(workers) as f64;
    let hours = (steps as f64 / physics_rate / cores + update_flops) / 3600.0;
    out += &format!(
        "work (upper bound, every episode at its time limit): {episodes} episodes, {steps} env steps, {updates} updates; \
         about {hours:.1} h on a machine like the 2-core one this was measured on ({} physics at {physics_rate:.0} env steps/s \
         per core, the update's products at 100 GFLOP/s in f32 or 190 in bf16 per machine)\n",
        crate::sim::backend()
    );
    if let (Some(reason), true) = (crate::onednn::amx_unavailable(), runs.iter().any(|s| s.run.sac.precision != s.run.sac.precision.effective())) {
        out += &format!("precision: bf16 is asked, but {reason}: the products run in f32 on this machine\n");
    }
    let todo: Vec<&RunSpec> = runs.iter().copied().filter(|spec| options.fresh || read_manifest(&folder.join(spec.relative_dir())).is_none_or(|m| m.status.is_unfinished())).collect();
    if let Err(e) = refuse_mixed_backends(&folder, &todo, options) {
        out += &format!("would stop before it starts: {e:#}\n");
    }
    out
}

/// A run folder's resolved configuration (`config.json`), with an error that says what a run
/// folder is.
pub fn read_config(run_dir: &Path) -> anyhow::Result<RunSpec> {
    let path = run_dir.join(CONFIG);
    let text = std::fs::read_to_string(&path).map_err(|e| anyhow::anyhow!("{}: {e}: expected a run folder (results/<sweep>/<task>/<method>/seed-<k>)", path.display()))?;
    serde_json::from_str(&text).map_err(|e| anyhow::anyhow!("{}: not a run configuration: {e}", path.display()))
}

/// What a run's numbers were computed on: the MuJoCo release (the physics differ after contact
/// from one release to the next) and the precision of the networks' products (bf16 rounds them
/// differently). Runs that differ in it do not pool.
pub fn backend_setting(mujoco_version: &str, precision: &str) -> String {
    format!("MuJoCo {mujoco_version}, {precision}")
}

/// The setting this process computes `spec` on (bf16 asked falls back to f32 without AMX).
fn setting_here(spec: &RunSpec) -> String {
    backend_setting(&crate::sim::library_version_string(), spec.run.sac.precision.effective().name())
}

/// The kernel this CPU computes `spec`'s products with ([`Manifest::product_kernel`]).
pub fn kernel_here(spec: &RunSpec) -> String {
    crate::onednn::product_kernel(spec.run.sac.precision.effective() == crate::agent::Precision::Bf16)
}

/// A run folder's manifest, if it has a readable one.
pub fn read_manifest(dir: &Path) -> Option<Manifest> {
    let text = std::fs::read_to_string(dir.join(MANIFEST)).ok()?;
    serde_json::from_str(&text).ok()
}

fn write_json<T: Serialize>(path: &Path, value: &T) -> std::io::Result<()> {
    let text = serde_json::to_string_pretty(value).expect("serialises");
    write_atomically(path, |w| std::io::Write::write_all(w, text.as_bytes()))
}

fn now() -> String {
    chrono::Utc::now().to_rfc3339_opts(chrono::SecondsFormat::Secs, true)
}

/// The commit the binary was built from (`KITCHEN_SAC_GIT_COMMIT` at build time).
pub fn git_commit() -> String {
    option_env!("KITCHEN_SAC_GIT_COMMIT").unwrap_or("unknown").to_string()
}

/// SHA-256 over the model folder's files (names and contents, in name order).
pub fn model_hash(dir: &Path) -> String {
    fn collect(dir: &Path, out: &mut Vec<PathBuf>) {
        if let Ok(entries) = std::fs::read_dir(dir) {
            for entry in entries.flatten() {
                let path = entry.path();
                if path.is_dir() {
                    collect(&path, out);
                } else if !path.file_name().is_some_and(|n| n.to_string_lossy().starts_with('.')) {
                    out.push(path);
                }
            }
        }
    }
    let mut files = Vec::new();
    collect(dir, &mut files);
    files.sort();
    let mut hasher = Sha256::new();
    for file in files {
        hasher.update(file.strip_prefix(dir).unwrap_or(&file).to_string_lossy().as_bytes());
        hasher.update(std::fs::read(&file).unwrap_or_default());
    }
    format!("{:x}", hasher.finalize())
}

/// Records of a run, kept until it ends, with progress and checkpoints.
struct RunSink {
    records: MemorySink,
    /// The CSV tables as the records come (episodes, updates, evaluations); `None` once one
    /// could not be written (the tables at the end are written from `records` all the same).
    live: Option<LiveTables>,
    progress: Progress,
    checkpoint_every: usize,
    dir: PathBuf,
    policy: policy::SaveContext,
    /// Set by SIGTERM or SIGINT.
    stop: Arc<AtomicBool>,
}

/// A run's three tables while it runs: episode and evaluation rows appended as they happen,
/// update rows with the episode they belong to.
struct LiveTables {
    episodes: LiveCsv,
    updates: LiveCsv,
    evaluations: LiveCsv,
}

impl LiveTables {
    /// The tables holding `records` (none, or a checkpoint's): a resumed run's files cut back.
    fn create(dir: &Path, records: &MemorySink) -> Result<LiveTables, metrics::MetricsError> {
        // A running run has only its live CSV tables: the Parquet ones of its last stop are gone.
        for stem in ["episodes", "updates", "evaluations"] {
            let _ = std::fs::remove_file(dir.join(format!("{stem}.parquet")));
        }
        Ok(LiveTables {
            episodes: LiveCsv::create(&dir.join("episodes.csv"), &EPISODE_COLUMNS, &records.episodes)?,
            updates: LiveCsv::create(&dir.join("updates.csv"), &UPDATE_COLUMNS, &records.updates)?,
            evaluations: LiveCsv::create(&dir.join("evaluations.csv"), &EVALUATION_COLUMNS, &records.evaluations)?,
        })
    }
}

impl RunSink {
    fn live(&mut self, write: impl FnOnce(&mut LiveTables) -> Result<(), metrics::MetricsError>) {
        if let Some(live) = &mut self.live {
            if let Err(e) = write(live) {
                eprintln!("{}: the live tables stop here ({e}); the run goes on and writes its tables when it ends", self.progress.label);
                self.live = None;
            }
        }
    }
}

/// The records of a checkpoint, read back (update records as plain tuples: the binary format
/// cannot hold their flattened fields).
#[derive(Deserialize)]
struct SavedRecords {
    episodes: Vec<EpisodeRecord>,
    updates: Vec<(usize, usize, usize, UpdateInfo)>,
    evaluations: Vec<EvaluationRecord>,
}

/// [`SavedRecords`] borrowed for writing (same fields, same order), so a checkpoint copies no
/// episode or evaluation record.
#[derive(Serialize)]
struct SavingRecords<'a> {
    episodes: &'a [EpisodeRecord],
    updates: Vec<(usize, usize, usize, UpdateInfo)>,
    evaluations: &'a [EvaluationRecord],
}

impl SavedRecords {
    fn into_sink(self) -> MemorySink {
        MemorySink {
            episodes: self.episodes,
            updates: self.updates.into_iter().map(|(update, episode, env_steps, info)| UpdateRecord { update, episode, env_steps, info }).collect(),
            evaluations: self.evaluations,
            outcome: None,
        }
    }
}

fn save_checkpoint(path: &Path, checkpoint: &Checkpoint<'_>, records: &SavingRecords<'_>) -> std::io::Result<()> {
    write_atomically(path, |w| {
        bincode::serde::encode_into_std_write((checkpoint, records), w, bincode::config::standard()).map(|_| ()).map_err(std::io::Error::other)
    })
}

/// The training state in a run folder's checkpoint (networks, optimisers, buffer, random
/// streams), without its records.
pub fn read_checkpoint(run_dir: &Path) -> anyhow::Result<TrainState> {
    let path = run_dir.join(CHECKPOINT);
    load_checkpoint(&path).map(|(state, _)| state).map_err(|e| anyhow::anyhow!("{}: {e}: expected the checkpoint of an unfinished run", path.display()))
}

fn load_checkpoint(path: &Path) -> Result<(TrainState, SavedRecords), String> {
    let file = std::fs::File::open(path).map_err(|e| e.to_string())?;
    let mut reader = std::io::BufReader::new(file);
    bincode::serde::decode_from_std_read(&mut reader, bincode::config::standard()).map_err(|e| e.to_string())
}

impl Sink for RunSink {
    fn episode(&mut self, record: &EpisodeRecord) {
        self.progress.episode(record);
        self.records.episode(record);
        // The episode's updates first: a reader never sees an episode without its updates.
        self.live(|live| {
            live.updates.flush()?;
            live.episodes.push(record);
            live.episodes.flush()
        });
    }
    fn update(&mut self, record: &UpdateRecord) {
        self.records.update(record);
        self.live(|live| {
            live.updates.push(record);
            Ok(())
        });
    }
    fn evaluation(&mut self, record: &EvaluationRecord) {
        self.progress.evaluation(record);
        self.records.evaluation(record);
        self.live(|live| {
            live.evaluations.push(record);
            live.evaluations.flush()
        });
    }
    fn finished(&mut self, outcome: &RunOutcome) {
        self.records.finished(outcome);
    }
    fn wants_checkpoint(&self, episodes_done: usize) -> bool {
        self.checkpoint_every > 0 && episodes_done % self.checkpoint_every == 0
    }
    fn checkpoint(&mut self, checkpoint: &Checkpoint<'_>) {
        let records = SavingRecords {
            episodes: &self.records.episodes,
            updates: self.records.updates.iter().map(|u| (u.update, u.episode, u.env_steps, u.info)).collect(),
            evaluations: &self.records.evaluations,
        };
        // A checkpoint that cannot be written costs only a longer resume; the run goes on.
        if let Err(e) = save_checkpoint(&self.dir.join(CHECKPOINT), checkpoint, &records) {
            eprintln!("{}: cannot write a checkpoint: {e}", self.progress.label);
        }
    }
    fn should_stop(&self) -> bool {
        self.stop.load(Ordering::SeqCst)
    }
    fn policy(&mut self, agent: &Sac, point: PolicyPoint) {
        if let Err(e) = policy::save(&self.dir, agent, &self.policy, point.episodes_done, point.env_steps, point.final_policy) {
            eprintln!("{}: cannot save the policy: {e:#}", self.progress.label);
        }
    }
}

/// A run's progress: a bar on a terminal, a line per tenth of the run otherwise, each saying
/// how learning goes (phase, recent successes, the last evaluation) and how fast.
struct Progress {
    bar: ProgressBar,
    overall: ProgressBar,
    label: String,
    total: usize,
    phases: usize,
    plain: bool,
    /// Successes of the last [`RECENT`] episodes.
    recent: std::collections::VecDeque<bool>,
    last_evaluation: Option<f64>,
    phase: usize,
    /// Where this session of the run started: the rates and the ETA count from there.
    started: Instant,
    first_episode: usize,
    first_env_steps: usize,
    next_episode: usize,
    env_steps: usize,
    /// Env steps of every run of the sweep in this session, for the machine's rate.
    machine: Arc<MachineRate>,
}

/// Episodes of the moving success rate.
const RECENT: usize = 20;

/// The sweep's env steps since it started, over all runs.
struct MachineRate {
    started: Instant,
    env_steps: AtomicUsize,
}

impl MachineRate {
    fn message(&self) -> String {
        let rate = self.env_steps.load(Ordering::Relaxed) as f64 / self.started.elapsed().as_secs_f64().max(1e-9);
        format!("{rate:.0} env steps/s (machine)")
    }
}

fn duration(seconds: f64) -> String {
    let s = seconds.max(0.0).round() as u64;
    match s {
        0..60 => format!("{s}s"),
        60..3600 => format!("{}m{:02}s", s / 60, s % 60),
        _ => format!("{}h{:02}m", s / 3600, s % 3600 / 60),
    }
}

impl Progress {
    /// Picks up where a resumed run's records end.
    fn resume(&mut self, records: &MemorySink) {
        self.bar.set_position(records.episodes.len() as u64);
        self.overall.inc(records.episodes.len() as u64);
        for record in records.episodes.iter().rev().take(RECENT).rev() {
            self.recent.push_back(record.success);
        }
        if let Some(last) = records.episodes.last() {
            (self.phase, self.first_episode, self.first_env_steps, self.env_steps) = (last.phase, last.episode + 1, last.env_steps, last.env_steps);
            self.next_episode = self.first_episode;
        }
        self.last_evaluation = records.evaluations.last().map(|e| e.success_rate);
        self.bar.set_message(self.message());
    }

    fn message(&self) -> String {
        let seconds = self.started.elapsed().as_secs_f64().max(1e-9);
        let done_here = self.next_episode - self.first_episode;
        let rate = (self.env_steps - self.first_env_steps) as f64 / seconds;
        let left = self.total.saturating_sub(self.next_episode);
        let eta = if done_here > 0 { duration(seconds / done_here as f64 * left as f64) } else { "?".into() };
        let success = if self.recent.is_empty() { "-".into() } else { format!("{:.2}", self.recent.iter().filter(|&&s| s).count() as f64 / self.recent.len() as f64) };
        let evaluation = self.last_evaluation.map_or("-".into(), |e| format!("{e:.2}"));
        format!("phase {}/{}, success {success} (last {RECENT}), eval {evaluation}, {rate:.0} env steps/s, ETA {eta}", self.phase + 1, self.phases)
    }

    fn episode(&mut self, record: &EpisodeRecord) {
        self.bar.set_position(record.episode as u64 + 1);
        self.overall.inc(1);
        if self.recent.len() == RECENT {
            self.recent.pop_front();
        }
        self.recent.push_back(record.success);
        self.phase = record.phase;
        self.next_episode = record.episode + 1;
        self.machine.env_steps.fetch_add(record.env_steps - self.env_steps, Ordering::Relaxed);
        self.env_steps = record.env_steps;
        self.bar.set_message(self.message());
        self.overall.set_message(self.machine.message());
        let done = record.episode + 1;
        if self.plain && (done * 10 / self.total.max(1) != record.episode * 10 / self.total.max(1) || done == self.total) {
            eprintln!("{}: episode {done}/{}, {} env steps, return {:.2}; {}", self.label, self.total, record.env_steps, record.episode_return, self.message());
        }
    }

    fn evaluation(&mut self, record: &EvaluationRecord) {
        self.last_evaluation = Some(record.success_rate);
        self.bar.set_message(self.message());
    }
}

/// The flag SIGTERM and SIGINT set (registered once per process). A second Ctrl-C while it is
/// set exits at once, with status 1; a second SIGTERM changes nothing (a cluster may send one to
/// every process of a job and its script pass one on: both must let the checkpoint be written).
fn stop_on_signals() -> anyhow::Result<Arc<AtomicBool>> {
    static FLAG: std::sync::OnceLock<Arc<AtomicBool>> = std::sync::OnceLock::new();
    if let Some(flag) = FLAG.get() {
        return Ok(flag.clone());
    }
    let flag = Arc::new(AtomicBool::new(false));
    // The conditional one first: it fires only if the flag is already set.
    signal_hook::flag::register_conditional_shutdown(signal_hook::consts::SIGINT, 1, flag.clone())?;
    for signal in [signal_hook::consts::SIGTERM, signal_hook::consts::SIGINT] {
        signal_hook::flag::register(signal, flag.clone())?;
    }
    Ok(FLAG.get_or_init(|| flag).clone())
}

/// Runs the sweep (or its shard) and writes the summary.
pub fn run_sweep(experiment: &Experiment, options: &SweepOptions) -> anyhow::Result<SweepReport> {
    let started = Instant::now();
    let folder = options.out.join(&experiment.name);
    std::fs::create_dir_all(&folder).map_err(|e| anyhow::anyhow!("{}: {e}", folder.display()))?;
    write_json(&folder.join(GRID), options.grid.as_ref().unwrap_or(&Grid::of(experiment)))?;
    let runs = selected_runs(experiment, options);
    if !options.fresh {
        refuse_changed_configurations(&folder, &runs)?;
    }
    let (todo, skipped): (Vec<&RunSpec>, Vec<&RunSpec>) = runs.into_iter().partition(|spec| {
        options.fresh || read_manifest(&folder.join(spec.relative_dir())).is_none_or(|m| m.status.is_unfinished())
    });
    refuse_mixed_backends(&folder, &todo, options)?;
    let stop = stop_on_signals()?;
    for spec in &skipped {
        eprintln!("{}: already ended, skipped (--fresh reruns it)", spec.label());
    }

    // One shared model per gravity; demonstration sets made or read before any run starts, so
    // an unreadable source stops the sweep before it has spent anything.
    let mut models: Vec<([f64; 3], Arc<KitchenModel>)> = Vec::new();
    for spec in &todo {
        if !models.iter().any(|(g, _)| *g == spec.env.gravity) {
            models.push((spec.env.gravity, Arc::new(KitchenModel::load_default(spec.env.gravity)?)));
        }
    }
    let model_for = |gravity: [f64; 3]| models.iter().find(|(g, _)| *g == gravity).map(|(_, m)| m.clone()).expect("loaded above");
    let mut sets: Vec<(Task, DemoSource, Arc<DemonstrationSet>)> = Vec::new();
    for spec in &todo {
        if let Some(source) = &spec.demos {
            if !sets.iter().any(|(t, s, _)| *t == spec.task && s == source) {
                eprintln!("demonstrations for {}: {}", spec.task, source.describe());
                let set = source.load(&model_for(spec.env.gravity), &spec.env, spec.task, &options.cache)?;
                sets.push((spec.task, source.clone(), Arc::new(set)));
            }
        }
    }
    let model_hash = todo.first().map(|s| model_hash(model_for(s.env.gravity).model_dir())).unwrap_or_default();

    let cores = available_cores();
    let workers = options.jobs.clamp(1, todo.len().max(1));
    let bars = MultiProgress::with_draw_target(if options.progress_bars { ProgressDrawTarget::stderr() } else { ProgressDrawTarget::hidden() });
    let total_episodes: usize = todo.iter().map(|s| s.run.schedule.total_episodes()).sum();
    let overall = bars.add(ProgressBar::new(total_episodes as u64));
    overall.set_style(ProgressStyle::with_template("sweep {bar:30} {pos}/{len} episodes, {elapsed} elapsed, ETA {eta}, {msg}").expect("template"));
    let machine = Arc::new(MachineRate { started: Instant::now(), env_steps: AtomicUsize::new(0) });
    let failed = Mutex::new(Vec::new());
    let interrupted = Mutex::new(Vec::new());
    let env_steps = Mutex::new(0usize);
    let (next_run, ended_runs) = (AtomicUsize::new(0), AtomicUsize::new(0));
    let busy = Mutex::new(Vec::new());
    let run_next = |index: usize| -> anyhow::Result<()> {
        let spec = todo[index];
        let Some(_lock) = lock_run(&folder, spec)? else {
            eprintln!("{}: being run by another process on this folder, skipped", spec.label());
            busy.lock().expect("not poisoned").push(spec.label());
            return Ok(());
        };
        // The cores are shared among the runs still to end, so a grid smaller than the
        // machine (or its last runs) gets the spare cores.
        let threads = threads_per_run(cores, workers, todo.len() - ended_runs.load(Ordering::SeqCst));
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).thread_name(move |i| format!("run-{index}-{i}")).build()?;
        let dir = folder.join(spec.relative_dir());
        let demos = spec.demos.as_ref().and_then(|source| sets.iter().find(|(t, s, _)| *t == spec.task && s == source).map(|(_, _, set)| set.clone()));
        let bar = bars.add(ProgressBar::new(spec.run.schedule.total_episodes() as u64));
        bar.set_style(ProgressStyle::with_template("{prefix:40} {bar:30} {pos}/{len} episodes {elapsed} {msg}").expect("template"));
        bar.set_prefix(spec.label());
        let progress = Progress {
            bar: bar.clone(),
            overall: overall.clone(),
            label: spec.label(),
            total: spec.run.schedule.total_episodes(),
            phases: spec.run.schedule.phases.len(),
            plain: !options.progress_bars,
            recent: Default::default(),
            last_evaluation: None,
            phase: 0,
            started: Instant::now(),
            first_episode: 0,
            first_env_steps: 0,
            next_episode: 0,
            env_steps: 0,
            machine: machine.clone(),
        };
        let context = RunContext { resume: !options.fresh, sweep: &experiment.name, model: model_for(spec.env.gravity), model_hash: &model_hash, threads, stop: stop.clone() };
        // The run's matrix multiplies and twin critics split across its own pool.
        match pool.install(|| run_one(spec, &dir, demos.as_deref(), &context, progress)) {
            Ok((manifest, steps_here)) => {
                *env_steps.lock().expect("not poisoned") += steps_here;
                if manifest.status == RunStatus::Interrupted {
                    interrupted.lock().expect("not poisoned").push(format!("{}: after episode {}", spec.label(), manifest.episodes));
                }
                if manifest.status == RunStatus::Failed {
                    failed.lock().expect("not poisoned").push(format!("{}: {}", spec.label(), manifest.reason.unwrap_or_default()));
                }
                if !options.progress_bars {
                    eprintln!("{}: {:?} after {} episodes, {:.0} s", spec.label(), manifest.status, manifest.episodes, manifest.wall_seconds);
                }
            }
            Err(e) => failed.lock().expect("not poisoned").push(format!("{}: {e:#}", spec.label())),
        }
        bar.finish_and_clear();
        Ok(())
    };
    std::thread::scope(|scope| {
        for _ in 0..workers {
            scope.spawn(|| loop {
                // After a signal no run starts; the running ones stop at their next episode's end.
                if stop.load(Ordering::SeqCst) {
                    break;
                }
                let index = next_run.fetch_add(1, Ordering::SeqCst);
                if index >= todo.len() {
                    break;
                }
                if let Err(e) = run_next(index) {
                    failed.lock().expect("not poisoned").push(format!("{}: {e:#}", todo[index].label()));
                }
                ended_runs.fetch_add(1, Ordering::SeqCst);
            });
        }
    });
    overall.finish_and_clear();
    let summary = write_summary(&folder)?;
    eprint!("{}", format_summary(&summary));
    let busy = busy.into_inner().expect("not poisoned");
    let not_started = if stop.load(Ordering::SeqCst) { todo.len().saturating_sub(next_run.load(Ordering::SeqCst)) } else { 0 };
    Ok(SweepReport {
        folder,
        ran: todo.len() - not_started - busy.len(),
        skipped: skipped.len(),
        failed: failed.into_inner().expect("not poisoned"),
        interrupted: interrupted.into_inner().expect("not poisoned"),
        signalled: stop.load(Ordering::SeqCst),
        busy,
        env_steps: env_steps.into_inner().expect("not poisoned"),
        wall_seconds: started.elapsed().as_secs_f64(),
    })
}

/// A sweep folder resumes only the configuration it started with: any run folder whose
/// `config.json` differs from the run the experiment now describes stops the sweep before it
/// starts, naming the keys that differ (`--fresh` reruns them under the new one).
fn refuse_changed_configurations(folder: &Path, runs: &[&RunSpec]) -> anyhow::Result<()> {
    let mut changed = Vec::new();
    for spec in runs {
        let path = folder.join(spec.relative_dir()).join(CONFIG);
        let Ok(text) = std::fs::read_to_string(&path) else { continue };
        // Read through RunSpec, so keys added since the folder was written take their defaults.
        let saved = serde_json::from_str::<RunSpec>(&text).map(|s| serde_json::to_value(s).expect("serialises")).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        let now = serde_json::to_value(spec).expect("serialises");
        let keys = differing_keys(&saved, &now, "");
        if !keys.is_empty() {
            let shown: Vec<String> = keys.iter().take(6).cloned().collect();
            changed.push(format!("  {}: {}{}", spec.label(), shown.join("; "), if keys.len() > 6 { format!("; and {} more", keys.len() - 6) } else { String::new() }));
        }
    }
    anyhow::ensure!(
        changed.is_empty(),
        "{}: {} run folder(s) were started under another configuration than the experiment's now (saved → now):\n{}\n\
         Resuming would mix two configurations in one run. Restore the experiment file (and its --set overrides), use another --out \
         or sweep name, or rerun these runs from the start with --fresh.",
        folder.display(),
        changed.len(),
        changed.join("\n")
    );
    Ok(())
}

/// Stops a sweep that would compute runs on another backend ([`backend_setting`]) than the
/// folder's other runs were computed on — a folder continued on another machine (one without
/// AMX-BF16 falls back to f32). Resuming a run from a checkpoint made on another backend is
/// refused outright: half its records would come from each, and its manifest could name only
/// one. New runs beside runs of another backend are refused unless `allow_mixed_backends`.
/// A run about to start again from its beginning (`--fresh`, or no checkpoint) counts as new.
fn refuse_mixed_backends(folder: &Path, todo: &[&RunSpec], options: &SweepOptions) -> anyhow::Result<()> {
    let todo_dirs: Vec<PathBuf> = todo.iter().map(|spec| folder.join(spec.relative_dir())).collect();
    let mut resumed_elsewhere = Vec::new();
    let mut others: BTreeMap<String, usize> = BTreeMap::new();
    for manifest_path in find_manifests(folder) {
        let dir = manifest_path.parent().expect("a file in a folder");
        let Some(manifest) = read_manifest(dir) else { continue };
        let precision = if manifest.precision.is_empty() {
            // Manifests from before the precision was recorded: the configuration's.
            std::fs::read_to_string(dir.join(CONFIG)).ok().and_then(|t| serde_json::from_str::<RunSpec>(&t).ok()).map(|s| s.run.sac.precision.name().to_string()).unwrap_or_default()
        } else {
            manifest.precision.clone()
        };
        let theirs = backend_setting(&manifest.mujoco_version, &precision);
        match todo_dirs.iter().position(|d| d == dir) {
            // Started again from its beginning: nothing of its old backend stays.
            Some(_) if options.fresh || !dir.join(CHECKPOINT).exists() => {}
            Some(i) => {
                let here = setting_here(todo[i]);
                if theirs != here {
                    resumed_elsewhere.push(format!("  {}: {} episodes on {theirs}; this machine would continue it on {here}", todo[i].label(), manifest.episodes));
                }
            }
            None => *others.entry(theirs).or_insert(0) += 1,
        }
    }
    let fallback = match crate::onednn::amx_unavailable() {
        Some(reason) if todo.iter().any(|s| s.run.sac.precision != s.run.sac.precision.effective()) => format!(" (bf16 is asked, but {reason}, so products run in f32)"),
        _ => String::new(),
    };
    anyhow::ensure!(
        resumed_elsewhere.is_empty(),
        "{}: {} unfinished run(s) were started on another backend than this machine's{fallback}:\n{}\n\
         A run continued on another backend would mix two kinds of numbers in one run. Resume them on a machine like the one \
         that started them, or rerun them from the start with --fresh.",
        folder.display(),
        resumed_elsewhere.len(),
        resumed_elsewhere.join("\n")
    );
    let mut here: BTreeMap<String, usize> = BTreeMap::new();
    for spec in todo {
        *here.entry(setting_here(spec)).or_insert(0) += 1;
    }
    let foreign: Vec<String> = others.iter().filter(|(s, _)| !here.contains_key(*s)).map(|(s, n)| format!("{s} ({n} run{})", if *n == 1 { "" } else { "s" })).collect();
    anyhow::ensure!(
        foreign.is_empty() || here.is_empty() || options.allow_mixed_backends,
        "{}: its runs were computed on {}, and this machine would compute the {} run(s) left on {}{fallback}. Runs on different \
         backends do not pool (their physics or their rounding differ; the figures would flag the folder MIXED). Run them on a \
         machine like the first, sweep into another --out, or pass --allow-mixed-backends.",
        folder.display(),
        foreign.join(", "),
        todo.len(),
        here.keys().cloned().collect::<Vec<_>>().join(", ")
    );
    Ok(())
}

/// The key paths where two JSON values differ, with both values.
fn differing_keys(saved: &serde_json::Value, now: &serde_json::Value, path: &str) -> Vec<String> {
    use serde_json::Value;
    match (saved, now) {
        (Value::Object(a), Value::Object(b)) => {
            let keys: BTreeSet<&String> = a.keys().chain(b.keys()).collect();
            keys.into_iter()
                .flat_map(|k| {
                    let sub = if path.is_empty() { k.clone() } else { format!("{path}.{k}") };
                    differing_keys(a.get(k).unwrap_or(&Value::Null), b.get(k).unwrap_or(&Value::Null), &sub)
                })
                .collect()
        }
        (Value::Array(a), Value::Array(b)) if a.len() == b.len() => {
            a.iter().zip(b).enumerate().flat_map(|(i, (x, y))| differing_keys(x, y, &format!("{path}[{i}]"))).collect()
        }
        _ if saved == now => vec![],
        _ => vec![format!("{path}: {saved} → {now}")],
    }
}

struct RunContext<'a> {
    /// Continue unfinished runs from their checkpoints (not with `--fresh`).
    resume: bool,
    sweep: &'a str,
    model: Arc<KitchenModel>,
    model_hash: &'a str,
    /// Threads of the run's own pool (its matrix multiplies and twin critics).
    threads: usize,
    stop: Arc<AtomicBool>,
}

/// One run into `dir`: manifest `running`, train, tables, config, manifest with the outcome,
/// and the env steps it made in this invocation. A training error is recorded as `failed` (and
/// returned in the manifest), not raised.
fn run_one(spec: &RunSpec, dir: &Path, demos: Option<&DemonstrationSet>, context: &RunContext, progress: Progress) -> anyhow::Result<(Manifest, usize)> {
    // Resume from a checkpoint of this very configuration, if the folder has one.
    let same_config = std::fs::read_to_string(dir.join(CONFIG)).ok().and_then(|t| serde_json::from_str::<RunSpec>(&t).ok()).is_some_and(|saved| saved == *spec);
    let resume = if context.resume && same_config && dir.join(CHECKPOINT).exists() {
        match load_checkpoint(&dir.join(CHECKPOINT)) {
            Ok(saved) => Some(saved),
            Err(e) => {
                eprintln!("{}: unreadable checkpoint ({e}); starting the run again", spec.label());
                None
            }
        }
    } else {
        None
    };
    if resume.is_none() {
        let _ = std::fs::remove_dir_all(dir);
        std::fs::create_dir_all(dir).map_err(|e| anyhow::anyhow!("{}: {e}", dir.display()))?;
        write_json(&dir.join(CONFIG), spec)?;
    }
    let started = Instant::now();
    let mut manifest = Manifest {
        sweep: context.sweep.to_string(),
        task: spec.task,
        method: spec.method.name().to_string(),
        seed: spec.seed,
        status: RunStatus::Running,
        reason: None,
        crate_version: env!("CARGO_PKG_VERSION").to_string(),
        git_commit: git_commit(),
        mujoco_version: crate::sim::library_version_string(),
        backend: crate::sim::backend(),
        precision: spec.run.sac.precision.effective().name().to_string(),
        model_hash: context.model_hash.to_string(),
        demonstrations: demos.map(|set| DemoProvenance {
            source: set.provenance().source.clone(),
            synthetic: set.provenance().synthetic,
            generator: set.provenance().generator.clone(),
            episodes: set.episodes().len(),
            transitions: set.total_steps(),
            content_hash: set.content_hash(),
        }),
        started: now(),
        ended: None,
        episodes: 0,
        env_steps: 0,
        updates: 0,
        wall_seconds: 0.0,
        threads: context.threads,
        earlier_commits: Vec::new(),
        product_kernel: kernel_here(spec),
    };
    if let (Some(previous), true) = (read_manifest(dir), resume.is_some()) {
        manifest.started = previous.started;
        manifest.earlier_commits = previous.earlier_commits;
        if previous.git_commit != manifest.git_commit {
            manifest.earlier_commits.push(previous.git_commit);
        }
        // The first records were made with the earlier kernel: keep it first (verify reruns those).
        let latest_kernel = previous.product_kernel.rsplit(KERNEL_THEN).next().unwrap_or_default();
        if latest_kernel == manifest.product_kernel {
            manifest.product_kernel = previous.product_kernel;
        } else if !latest_kernel.is_empty() {
            manifest.product_kernel = format!("{}{KERNEL_THEN}{}", previous.product_kernel, manifest.product_kernel);
        }
    }
    write_json(&dir.join(MANIFEST), &manifest)?;
    // A bad environment configuration fails the run like any training error (below).
    let env = KitchenEnv::with_model(context.model.clone(), spec.env.clone());
    let observation_parts = env.as_ref().map(KitchenEnv::observation_parts).unwrap_or_default();
    let mut sink = RunSink {
        records: MemorySink::default(),
        live: None,
        progress,
        checkpoint_every: spec.checkpoint_every,
        dir: dir.to_path_buf(),
        policy: policy::SaveContext {
            task: spec.task,
            method: spec.method.name().to_string(),
            seed: spec.seed,
            layout: spec.env.observation,
            observation_parts,
            git_commit: git_commit(),
        },
        stop: context.stop.clone(),
    };
    let state = resume.map(|(state, records)| {
        eprintln!("{}: resuming from its checkpoint after episode {}", spec.label(), state.next_episode);
        sink.records = records.into_sink();
        sink.progress.resume(&sink.records);
        state
    });
    let resumed_at_steps = sink.records.episodes.last().map_or(0, |e| e.env_steps);
    match LiveTables::create(dir, &sink.records) {
        Ok(live) => sink.live = Some(live),
        Err(e) => eprintln!("{}: no live tables ({e}); the run writes its tables when it ends", spec.label()),
    }
    let result = (|| -> anyhow::Result<RunOutcome> {
        let mut env = env?;
        let mut eval_env = KitchenEnv::with_model(context.model.clone(), spec.env.clone())?;
        let transitions: Vec<_> = demos.map(|set| set.transitions(spec.env.observation).collect()).unwrap_or_default();
        Ok(train_from(&mut env, &mut eval_env, &transitions, &spec.run, &mut sink, state)?)
    })();
    // The whole tables (CSV and Parquet) replace the live ones once no process writes them: when
    // the run ends, and when a signal stops it (its records then end at its checkpoint, which it
    // keeps), so a stopped run's folder is as readable as an ended one's until it is resumed.
    sink.live = None;
    let interrupted = matches!(result, Ok(RunOutcome::Interrupted { .. }));
    match write_records(dir, &sink.records) {
        Ok(()) => {}
        // A stopped run's checkpoint holds every record and its live CSV tables stay whole (each
        // table is replaced atomically or not at all), so its folder stays readable and resumable:
        // the manifest still says where it stopped, and `tables` writes the Parquet ones later.
        Err(e) if interrupted => eprintln!(
            "{}: its whole tables were not written ({e:#}); its CSV tables hold its records, `kitchen-sac tables` writes their Parquet copies",
            spec.label()
        ),
        Err(e) => return Err(e),
    }
    let records = &sink.records;
    manifest.episodes = records.episodes.len();
    manifest.env_steps = records.episodes.last().map_or(0, |e| e.env_steps);
    manifest.updates = records.updates.len();
    // The whole run's time, across resumptions: the episodes' clock carries on from a
    // checkpoint, this process's does not.
    manifest.wall_seconds = records.episodes.last().map_or_else(|| started.elapsed().as_secs_f64(), |e| e.wall_seconds);
    manifest.ended = Some(now());
    match result {
        Ok(RunOutcome::Done { .. }) => manifest.status = RunStatus::Done,
        Ok(RunOutcome::Diverged { episode, update }) => {
            manifest.status = RunStatus::Diverged;
            manifest.reason = Some(format!("a non-finite value at update {update} (episode {episode})"));
        }
        Ok(RunOutcome::Interrupted { next_episode }) => {
            manifest.status = RunStatus::Interrupted;
            manifest.ended = None;
            manifest.reason = Some(format!("stopped by a signal after episode {next_episode}, with a checkpoint there; the same sweep command resumes it"));
        }
        Err(e) => {
            manifest.status = RunStatus::Failed;
            manifest.reason = Some(format!("{e:#}"));
        }
    }
    write_json(&dir.join(MANIFEST), &manifest)?;
    if !interrupted {
        // An ended run needs no checkpoint: its records are complete.
        let _ = std::fs::remove_file(dir.join(CHECKPOINT));
    }
    // The env steps of this invocation (a resumed run's earlier ones were counted before).
    let steps_here = manifest.env_steps.saturating_sub(resumed_at_steps);
    Ok((manifest, steps_here))
}

pub(crate) static EPISODE_COLUMNS: [&str; 9] = ["episode", "episode_return", "success", "length", "phase", "expert_ratio", "env_steps", "updates", "wall_seconds"];
pub(crate) static UPDATE_COLUMNS: [&str; 9] = ["update", "episode", "env_steps", "critic_1_loss", "critic_2_loss", "actor_loss", "alpha", "entropy", "mean_q"];
pub(crate) static EVALUATION_COLUMNS: [&str; 5] = ["after_episode", "env_steps", "episodes", "mean_return", "success_rate"];

fn write_records(dir: &Path, sink: &MemorySink) -> anyhow::Result<()> {
    write_table(&mut records_frame(&sink.episodes, &EPISODE_COLUMNS)?, dir, "episodes")?;
    write_table(&mut records_frame(&sink.updates, &UPDATE_COLUMNS)?, dir, "updates")?;
    write_table(&mut records_frame(&sink.evaluations, &EVALUATION_COLUMNS)?, dir, "evaluations")?;
    Ok(())
}

/// What [`write_missing_parquet`] found in one run folder.
#[derive(Debug, Clone, PartialEq)]
pub enum ParquetTables {
    /// The Parquet tables it wrote from the CSV ones, with their rows.
    Wrote(Vec<(String, usize)>),
    /// Its episode and evaluation tables were in both formats already.
    Complete,
    /// A process is running it (it holds the run's lock): its tables are left to that process.
    Running,
}

/// Gives every run folder under `folder` (a run, a sweep or a folder of sweeps) whose process is
/// gone the Parquet copies of its episode and evaluation tables it lacks, from its CSV ones: a
/// run killed before it could write them, or stopped by a signal by a version that wrote only its
/// live CSV tables then. The CSV tables are left as they are; the full update table too (a
/// committed run carries its smoothed copy, in both formats). A run resumed later removes them
/// again, as it removes those it wrote itself.
pub fn write_missing_parquet(folder: &Path) -> anyhow::Result<Vec<(PathBuf, ParquetTables)>> {
    let manifests = find_manifests(folder);
    anyhow::ensure!(!manifests.is_empty(), "{}: no run folder (one with a {MANIFEST}) under it", folder.display());
    let mut found = Vec::new();
    for manifest_path in manifests {
        let dir = manifest_path.parent().expect("a file in a folder").to_path_buf();
        let manifest = read_manifest(&dir).ok_or_else(|| anyhow::anyhow!("{}: not a run's manifest", manifest_path.display()))?;
        // A run folder is <sweep>/<task>/<method>/seed-<k>; its lock is in the sweep's folder.
        let absolute = dir.canonicalize().map_err(|e| anyhow::anyhow!("{}: {e}", dir.display()))?;
        let sweep_folder = absolute.ancestors().nth(3).ok_or_else(|| anyhow::anyhow!("{}: not in a sweep's <task>/<method>/seed-<k> layout", dir.display()))?;
        let Some(_lock) = lock_run_named(sweep_folder, manifest.task, &manifest.method, manifest.seed)? else {
            found.push((dir, ParquetTables::Running));
            continue;
        };
        let wrote: Vec<(String, usize)> = [parquet_from_csv::<EpisodeRecord>(&dir, "episodes", &EPISODE_COLUMNS)?, parquet_from_csv::<EvaluationRecord>(&dir, "evaluations", &EVALUATION_COLUMNS)?]
            .into_iter()
            .flatten()
            .collect();
        found.push((dir, if wrote.is_empty() { ParquetTables::Complete } else { ParquetTables::Wrote(wrote) }));
    }
    Ok(found)
}

/// Writes `dir/stem.parquet` from `dir/stem.csv`, its rows read as `T`, unless it exists;
/// the file's name and rows if it wrote it.
fn parquet_from_csv<T: Serialize + serde::de::DeserializeOwned>(dir: &Path, stem: &str, columns: &[&str]) -> anyhow::Result<Option<(String, usize)>> {
    let parquet = dir.join(format!("{stem}.parquet"));
    if parquet.exists() {
        return Ok(None);
    }
    let mut frame = records_frame(&metrics::read_csv_records::<T>(&dir.join(format!("{stem}.csv")))?, columns)?;
    metrics::write_parquet(&mut frame, &parquet)?;
    Ok(Some((format!("{stem}.parquet"), frame.height())))
}

/// One row of the sweep summary.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SummaryRow {
    pub task: String,
    pub method: String,
    pub seed: u64,
    pub status: String,
    pub episodes: usize,
    pub env_steps: usize,
    pub phase_1: Option<f64>,
    pub phase_2: Option<f64>,
    pub phase_3: Option<f64>,
    pub last_100: Option<f64>,
    /// Mean episode return over the run: a finer regression signal than success.
    pub mean_return: Option<f64>,
    /// The last update's losses (none before the first update).
    pub final_critic_1_loss: Option<f64>,
    pub final_actor_loss: Option<f64>,
}

/// Reads every run folder under `folder` (any shard's), writes `summary.csv` / `.parquet`.
pub fn write_summary(folder: &Path) -> anyhow::Result<Vec<SummaryRow>> {
    // The final losses come from a run's full update table, which stays on the machine that ran
    // it (git keeps only the smoothed copy): where it is gone, the summary written beside it
    // still holds them, for the same records.
    let earlier = earlier_final_losses(folder);
    let mut rows = Vec::new();
    for manifest_path in find_manifests(folder) {
        let dir = manifest_path.parent().expect("a file in a folder");
        let Some(manifest) = read_manifest(dir) else { continue };
        let spec: RunSpec = serde_json::from_str(&std::fs::read_to_string(dir.join(CONFIG))?).map_err(|e| anyhow::anyhow!("{}: {e}", dir.join(CONFIG).display()))?;
        // A run still going: its live CSV tables so far.
        let summary = match metrics::read_table(dir, "episodes") {
            Ok(frame) => Some(summarise_episodes(&frame, spec.run.schedule.phases.len())?),
            Err(_) => None,
        };
        let phase = |p: usize| summary.as_ref().and_then(|s| s.phase_success.get(p).copied().flatten());
        let episodes = summary.as_ref().map_or(0, |s| s.episodes);
        let last_losses = match metrics::read_table(dir, "updates") {
            Ok(frame) => metrics::last_losses(&frame)?,
            Err(_) => earlier.get(&(manifest.task.name().to_string(), manifest.method.clone(), manifest.seed, episodes)).copied(),
        };
        rows.push(SummaryRow {
            task: manifest.task.name().to_string(),
            method: manifest.method.clone(),
            seed: manifest.seed,
            status: serde_json::to_value(manifest.status)?.as_str().unwrap_or("?").to_string(),
            episodes,
            env_steps: summary.as_ref().map_or(0, |s| s.env_steps),
            phase_1: phase(0),
            phase_2: phase(1),
            phase_3: phase(2),
            last_100: summary.as_ref().and_then(|s| s.last_100_success),
            mean_return: summary.as_ref().and_then(|s| s.mean_return),
            final_critic_1_loss: last_losses.map(|(critic, _)| critic),
            final_actor_loss: last_losses.map(|(_, actor)| actor),
        });
    }
    rows.sort_by(|a, b| (&a.task, &a.method, a.seed).cmp(&(&b.task, &b.method, b.seed)));
    let columns = [
        "task", "method", "seed", "status", "episodes", "env_steps", "phase_1", "phase_2", "phase_3", "last_100", "mean_return", "final_critic_1_loss",
        "final_actor_loss",
    ];
    write_table(&mut records_frame(&rows, &columns)?, folder, "summary")?;
    Ok(rows)
}

/// The final losses of the folder's existing `summary.parquet`, by (task, method, seed,
/// episodes): a run's row is reused only for as many episodes as it summarised.
fn earlier_final_losses(folder: &Path) -> BTreeMap<(String, String, u64, usize), (f64, f64)> {
    let mut out = BTreeMap::new();
    let Ok(frame) = metrics::read_parquet(&folder.join("summary.parquet")) else { return out };
    let text = |name: &str| frame.column(name).ok().and_then(|c| c.str().ok().map(|c| c.iter().map(|v| v.unwrap_or("").to_string()).collect::<Vec<_>>()));
    let number = |name: &str| frame.column(name).ok().and_then(|c| c.cast(&polars::prelude::DataType::Float64).ok()).and_then(|c| c.f64().ok().map(|c| c.iter().collect::<Vec<_>>()));
    let (Some(tasks), Some(methods), Some(seeds), Some(episodes), Some(critic), Some(actor)) =
        (text("task"), text("method"), number("seed"), number("episodes"), number("final_critic_1_loss"), number("final_actor_loss"))
    else {
        return out;
    };
    for i in 0..tasks.len() {
        if let (Some(seed), Some(episodes), Some(critic), Some(actor)) = (seeds[i], episodes[i], critic[i], actor[i]) {
            out.insert((tasks[i].clone(), methods[i].clone(), seed as u64, episodes as usize), (critic, actor));
        }
    }
    out
}

fn find_manifests(folder: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut stack = vec![folder.to_path_buf()];
    while let Some(dir) = stack.pop() {
        let Ok(entries) = std::fs::read_dir(&dir) else { continue };
        for entry in entries.flatten() {
            let path = entry.path();
            if path.is_dir() {
                stack.push(path);
            } else if path.file_name().is_some_and(|n| n == MANIFEST) {
                out.push(path);
            }
        }
    }
    out.sort();
    out
}

pub fn format_summary(rows: &[SummaryRow]) -> String {
    let cell = |v: Option<f64>| v.map_or("    -".to_string(), |v| format!("{v:5.2}"));
    let mut out = String::from("task            method        seed  status    episodes  phase 1  phase 2  phase 3  last 100\n");
    for r in rows {
        out += &format!(
            "{:<15} {:<12} {:>5}  {:<8} {:>9}    {}    {}    {}     {}\n",
            r.task,
            r.method,
            r.seed,
            r.status,
            r.episodes,
            cell(r.phase_1),
            cell(r.phase_2),
            cell(r.phase_3),
            cell(r.last_100)
        );
    }
    out
}

#[cfg(test)]
mod tests {
    use super::threads_per_run;

    #[test]
    fn runs_share_the_cores_of_the_runs_that_can_run_now() {
        // One run on two cores gets both; two side by side one each; the last of many, alone,
        // gets the cores the ended ones left.
        assert_eq!(threads_per_run(2, 2, 1), 2);
        assert_eq!(threads_per_run(2, 1, 5), 2);
        assert_eq!(threads_per_run(2, 2, 5), 1);
        assert_eq!(threads_per_run(16, 4, 2), 8);
        assert_eq!(threads_per_run(2, 8, 8), 1, "never fewer than one");
    }
}
