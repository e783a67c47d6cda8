//! `figures`: a sweep folder's metrics files turned into the paper's figures, comparison
//! figures and `REPORT.md`. It reads only what a sweep wrote (manifests, configs, Parquet
//! tables, the summary), so it works on a sweep from another machine or a cluster.
//!
//! - Training figures, one per (method, task), four panels as the paper's Figures 3–8: reward per
//!   episode, critic 1, critic 2 and actor loss per update, each seed smoothed with pandas' EMA
//!   (α = 0.3 by default), the mean over seeds drawn with the range over seeds shaded, phase
//!   boundaries marked. File names say which paper figure a plot reproduces.
//! - Critic-and-policy figures, one per (method, task): the mini-batches' mean min Q, the
//!   policy's entropy and α per update, smoothed the same way, with the marks that tell a
//!   reward-driven critic from one that only carries the entropy bonus (the entropy of uniform
//!   actions, and with a fixed α their soft value where no reward comes). The Q panel turns
//!   logarithmic when a critic runs away by orders of magnitude (see `runaway_axis`).
//! - Comparison figures, one per task: the success rate over the last 50 episodes against
//!   episodes and against env steps, one line per method (mean over seeds) with a 95 % bootstrap
//!   band across seeds.
//! - A summary figure: final success (last 100 episodes) per method and task, interquartile mean
//!   over seeds with 95 % stratified-bootstrap intervals (rliable's practice), and over all tasks.
//! - `REPORT.md`: success per phase and over the last 100 episodes, mean and 95 % interval over
//!   seeds, beside the paper's numbers; mean Q and entropy per run and phase; the
//!   demonstrations' source and links to every figure.
//!
//! It also writes each run's `updates-smoothed.{csv,parquet}` from its full update table (every
//! k-th update; losses, α, entropy and mean Q each smoothed over every update), which committed
//! results keep instead of the full table; older smoothed tables without α, entropy and mean Q
//! still draw the loss panels.
//!
//! Every figure is written as PNG and SVG; text uses an embedded DejaVu Sans. A run whose files
//! are missing is listed as a gap in the report and named on the figures it is missing from.
//! The physics backend (the MuJoCo release in each run's manifest) is on every figure's title
//! and in the report; a folder whose runs were simulated on different releases is flagged on
//! the titles, in the report and as a warning, because their results are not comparable.
//!
//! Not for: computing the statistics (see `crate::stats`) or running anything.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Once;

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use crate::demos::source::DemoSource;
use crate::env::kitchen::Task;
use crate::experiment::RunSpec;
use crate::metrics::{column, read_parquet, read_table};
use crate::sweep::RunStatus;
use polars::prelude::DataType;
use crate::method::Method;
use crate::stats::{bootstrap_mean_ci, ema, iqm, mean, stratified_bootstrap_iqm_ci};
use crate::sweep::{Manifest, CONFIG, MANIFEST};

type PlotResult = Result<(), Box<dyn std::error::Error>>;

/// Options of the `figures` command.
#[derive(Debug, Clone, PartialEq)]
pub struct FigureOptions {
    /// EMA smoothing factor of the training figures (the paper's plots: 0.3).
    pub ema_alpha: f64,
    /// Bootstrap resamples for intervals.
    pub resamples: usize,
    /// Episodes of the trailing window of the success-rate curves.
    pub success_window: usize,
    /// Draw the paper's Figures 9–12 (frames of a successful episode of a saved policy per
    /// task), which renders with MuJoCo on EGL.
    pub snapshots: bool,
}

impl Default for FigureOptions {
    fn default() -> FigureOptions {
        FigureOptions { ema_alpha: 0.3, resamples: 2000, success_window: 50, snapshots: true }
    }
}

/// The paper's success rates for three-phase SAC in its code's logs (phase I, II, III, last 100
/// episodes), as `experiments/README.md` lists them.
pub const PAPER_THREE_PHASE: [(Task, [f64; 4]); 4] = [
    (Task::Microwave, [0.20, 0.90, 0.98, 0.99]),
    (Task::TopBurner, [0.01, 0.16, 0.74, 0.99]),
    (Task::SlideCabinet, [0.38, 0.93, 1.00, 1.00]),
    (Task::HingeCabinet, [0.00, 0.00, 0.19, 0.83]),
];

/// The paper's other two results, in words (its code's logs, as `experiments/README.md` lists them).
pub const PAPER_BASELINES: [(Method, &str); 2] = [
    (Method::Sac, "0 successes in 473 episodes; critic loss diverging to ~1e22 (microwave)"),
    (Method::SacDemos, "86 % of episodes successful (microwave)"),
];

/// Which paper figure a (method, task) plot reproduces.
pub fn paper_figure(method: Method, task: Task) -> Option<u32> {
    match (method, task) {
        (Method::Sac, Task::Microwave) => Some(3),
        (Method::SacDemos, Task::Microwave) => Some(4),
        (Method::ThreePhase, Task::Microwave) => Some(5),
        (Method::ThreePhase, Task::TopBurner) => Some(6),
        (Method::ThreePhase, Task::HingeCabinet) => Some(7),
        (Method::ThreePhase, Task::SlideCabinet) => Some(8),
        _ => None,
    }
}

/// One update record as the figures draw it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct UpdateRow {
    pub update: usize,
    pub episode: usize,
    pub critic_1_loss: f64,
    pub critic_2_loss: f64,
    pub actor_loss: f64,
    /// `None` in a smoothed table written before these were kept: its run is left out of the
    /// critic-and-policy figure.
    pub critic_policy: Option<CriticPolicy>,
}

/// What the losses do not show: the temperature, the policy's entropy and the critics' values.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct CriticPolicy {
    pub alpha: f64,
    /// −mean log π(a|s) on the mini-batch, nats.
    pub entropy: f64,
    /// Mean of min(Q1, Q2) on the mini-batch's own actions.
    pub mean_q: f64,
}

impl UpdateRow {
    /// A row of a run's update table (the record `run::UpdateRecord` writes).
    pub(crate) fn from_info(update: usize, episode: usize, info: &crate::agent::UpdateInfo) -> Self {
        UpdateRow {
            update,
            episode,
            critic_1_loss: info.critic_1_loss,
            critic_2_loss: info.critic_2_loss,
            actor_loss: info.actor_loss,
            critic_policy: Some(CriticPolicy { alpha: info.alpha, entropy: info.entropy, mean_q: info.mean_q }),
        }
    }
}

/// Update rows kept per run for plotting. A full-length run has millions of updates; each
/// loss is smoothed over all of them as it is read, and only every k-th smoothed row is kept,
/// with k fixed by the run's configuration, so the seeds of a (method, task) keep the same
/// update indices.
const UPDATE_POINTS: usize = 4000;

/// One run's data, as read from its folder.
#[derive(Debug, Clone)]
struct Run {
    dir: PathBuf,
    spec: RunSpec,
    manifest: Manifest,
    /// (episode, return, success, env_steps)
    episodes: Vec<(usize, f64, bool, usize)>,
    /// Every `update_stride`-th update, losses already smoothed (EMA over every update).
    updates: Vec<UpdateRow>,
    update_stride: usize,
    /// Files the folder lacks.
    missing: Vec<String>,
}

/// What `figures` wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct FiguresReport {
    pub files: Vec<PathBuf>,
    pub gaps: Vec<String>,
    /// What the caller must tell the user, e.g. that the runs used different MuJoCo releases.
    pub warnings: Vec<String>,
}

/// What a run was computed with: "MuJoCo <version>, <precision>" (the physics release from
/// the manifest, and the precision of the networks' products, from the manifest or, in older
/// folders, the configuration).
fn setting(run: &Run) -> String {
    let precision = if run.manifest.precision.is_empty() { run.spec.run.sac.precision.name() } else { run.manifest.precision.as_str() };
    crate::sweep::backend_setting(&run.manifest.mujoco_version, precision)
}

/// The settings (physics backend and precision) of some runs, with run counts.
fn backends<'a>(runs: impl IntoIterator<Item = &'a Run>) -> BTreeMap<String, usize> {
    let mut counts = BTreeMap::new();
    for run in runs {
        *counts.entry(setting(run)).or_insert(0) += 1;
    }
    counts
}

/// What a title says about the demonstrations of its runs: a mark where any of them learned
/// from scripted ones, nothing where none did (vanilla SAC uses no demonstrations, so its
/// figures carry no mark even in a sweep whose other methods do).
fn demonstrations_label<'a>(runs: impl IntoIterator<Item = &'a Run>) -> &'static str {
    let synthetic = runs.into_iter().any(|r| r.manifest.demonstrations.as_ref().is_some_and(|d| d.synthetic));
    if synthetic { " (synthetic scripted demonstrations)" } else { "" }
}

/// What a title says about the backends of its runs: ", MuJoCo 2.2.2", or a loud mark when
/// they differ.
fn backend_label(backends: &BTreeMap<String, usize>) -> String {
    match backends.len() {
        0 => String::new(),
        1 => format!(", {}", backends.keys().next().unwrap()),
        _ => format!(" — MIXED BACKENDS: {}", backends.keys().cloned().collect::<Vec<_>>().join(" + ")),
    }
}

/// "MuJoCo 2.2.2: 12 runs, MuJoCo 3.3.7: 6 runs".
fn backend_counts(backends: &BTreeMap<String, usize>) -> String {
    backends.iter().map(|(b, n)| format!("{b}: {n} run{}", if *n == 1 { "" } else { "s" })).collect::<Vec<_>>().join(", ")
}

fn register_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        for style in [FontStyle::Normal, FontStyle::Bold] {
            plotters::style::register_font("sans-serif", style, dejavu::sans::regular()).unwrap_or_else(|_| panic!("the embedded DejaVu Sans is a valid font"));
        }
    });
}

fn read_runs(folder: &Path, alpha: f64) -> anyhow::Result<(Vec<Run>, Vec<String>)> {
    anyhow::ensure!(folder.is_dir(), "{}: no such folder (expected a sweep folder, results/<sweep>)", folder.display());
    let mut manifests = Vec::new();
    let mut stack = vec![folder.to_path_buf()];
    while let Some(dir) = stack.pop() {
        for entry in std::fs::read_dir(&dir)?.flatten() {
            let path = entry.path();
            if path.is_dir() {
                stack.push(path);
            } else if path.file_name().is_some_and(|n| n == MANIFEST) {
                manifests.push(path);
            }
        }
    }
    manifests.sort();
    anyhow::ensure!(
        !manifests.is_empty(),
        "{}: not a sweep folder: no run folders with a {MANIFEST} below it (expected results/<sweep>/<task>/<method>/seed-<k>/)",
        folder.display()
    );
    let (mut runs, mut gaps) = (Vec::new(), Vec::new());
    for path in manifests {
        let dir = path.parent().expect("a file in a folder");
        let relative = dir.strip_prefix(folder).unwrap_or(dir).display().to_string();
        let manifest: Manifest = match std::fs::read_to_string(&path).map_err(|e| e.to_string()).and_then(|t| serde_json::from_str(&t).map_err(|e| e.to_string())) {
            Ok(m) => m,
            Err(e) => {
                gaps.push(format!("{relative}: unreadable {MANIFEST} ({e})"));
                continue;
            }
        };
        let spec: RunSpec = match std::fs::read_to_string(dir.join(CONFIG)).map_err(|e| e.to_string()).and_then(|t| serde_json::from_str(&t).map_err(|e| e.to_string())) {
            Ok(s) => s,
            Err(e) => {
                gaps.push(format!("{relative}: missing or unreadable {CONFIG} ({e})"));
                continue;
            }
        };
        // Updates a run of this configuration makes at most, for a stride common to its seeds.
        let most_updates = spec.run.schedule.total_episodes() * spec.env.max_episode_steps * spec.run.sac.updates_per_step;
        let update_stride = most_updates.div_ceil(UPDATE_POINTS).max(1);
        let mut run = Run { dir: dir.to_path_buf(), spec, manifest, episodes: vec![], updates: vec![], update_stride, missing: vec![] };
        // A run still going has its CSV tables so far; an ended one its Parquet tables.
        match read_table(dir, "episodes") {
            Ok(frame) => {
                let (episode, ret) = (column(&frame, "episode", DataType::Int64)?, column(&frame, "episode_return", DataType::Float64)?);
                let (success, steps) = (column(&frame, "success", DataType::Boolean)?, column(&frame, "env_steps", DataType::Int64)?);
                let episode = episode.i64()?.into_no_null_iter().map(|v| v as usize);
                let ret = ret.f64()?.into_no_null_iter();
                let success = success.bool()?.iter().map(|v| v.unwrap_or(false));
                let steps = steps.i64()?.into_no_null_iter().map(|v| v as usize);
                run.episodes = episode.zip(ret).zip(success).zip(steps).map(|(((e, r), s), n)| (e, r, s, n)).collect();
            }
            Err(_) => run.missing.push("episodes.parquet".into()),
        }
        match read_table(dir, "updates") {
            Ok(frame) if frame.height() > 0 => {
                let rows = update_rows(&frame)?;
                run.updates = smooth_updates(&rows, alpha, update_stride);
                // What the loss panels draw, small enough to commit with a run's results.
                write_smoothed_updates(dir, &run.updates, alpha, update_stride)?;
            }
            Ok(_) => {}
            Err(_) => match read_smoothed_updates(dir, alpha, update_stride) {
                Ok(rows) => run.updates = rows,
                Err(why) => run.missing.push(format!("updates.parquet ({why})")),
            },
        }
        if run.manifest.status.is_unfinished() {
            if run.episodes.is_empty() {
                gaps.push(format!("{relative}: still running (started {}), no records yet", run.manifest.started));
            } else {
                // A stopped run has its whole tables (written as it stopped, or by `tables` from its
                // CSV ones once its process was gone); a running one has live CSV ones.
                let tables = if dir.join("episodes.parquet").exists() { "its tables as it stopped" } else { "its live tables" };
                gaps.push(format!(
                    "{relative}: unfinished ({}), {} of {} episodes so far (drawn from {tables})",
                    unfinished_state(&run),
                    run.episodes.len(),
                    run.spec.run.schedule.total_episodes()
                ));
            }
        } else if !run.missing.is_empty() {
            gaps.push(format!("{relative}: missing {}", run.missing.join(", ")));
        }
        runs.push(run);
    }
    Ok((runs, gaps))
}

/// Whether `run` is the grid's run `planned`.
fn in_grid_run(run: &Run, planned: &crate::sweep::GridRun) -> bool {
    run.spec.task == planned.task && run.spec.method.name() == planned.method && run.spec.seed == planned.seed
}

/// How the runs stand: done, unfinished, ended badly, not started (with a grid).
fn status_section(runs: &[Run], grid: Option<&crate::sweep::Grid>) -> String {
    let count = |pick: fn(RunStatus) -> bool| runs.iter().filter(|r| pick(r.manifest.status)).count();
    let (done, unfinished, bad) = (count(|s| s == RunStatus::Done), count(RunStatus::is_unfinished), count(|s| matches!(s, RunStatus::Diverged | RunStatus::Failed)));
    let mut out = "## Status\n\n".to_string();
    match grid {
        Some(grid) => {
            let not_started = grid.runs.iter().filter(|g| !runs.iter().any(|r| in_grid_run(r, g))).count();
            out += &format!(
                "The grid of `{}` (from the folder's `grid.json`) has {} runs: {done} done, {unfinished} unfinished (running or interrupted), {bad} diverged or failed, {not_started} not started.\n\n",
                grid.experiment.display(),
                grid.runs.len()
            );
        }
        None => out += &format!("{} runs in the folder (it has no `grid.json`, so runs not started are not known): {done} done, {unfinished} unfinished, {bad} diverged or failed.\n\n", runs.len()),
    }
    out
}

/// How an unfinished run stands: still running, or interrupted with a checkpoint to resume (or
/// without one: checkpoints stay on the machine that wrote them, so a clone reruns it).
fn unfinished_state(run: &Run) -> &'static str {
    match run.manifest.status {
        RunStatus::Interrupted if run.dir.join(crate::sweep::CHECKPOINT).exists() => "interrupted, checkpointed",
        RunStatus::Interrupted => "interrupted, no checkpoint here: reruns from its start",
        _ => "running",
    }
}

/// The unfinished seeds among `runs`, each with its episodes so far, grouped by their state, which
/// each group names once: "seed 1 at 525/1400, seed 2 at 341/1400 (interrupted, …); seed 4 at
/// 12/1400 (running)". Empty when every run ended.
fn unfinished_seeds<'a>(runs: impl IntoIterator<Item = &'a Run>) -> String {
    let mut by_state: Vec<(&str, Vec<String>)> = Vec::new();
    for run in runs.into_iter().filter(|r| r.manifest.status.is_unfinished()) {
        let seed = format!("seed {} at {}/{}", run.spec.seed, run.episodes.len(), run.spec.run.schedule.total_episodes());
        let state = unfinished_state(run);
        match by_state.iter_mut().find(|(s, _)| *s == state) {
            Some((_, seeds)) => seeds.push(seed),
            None => by_state.push((state, vec![seed])),
        }
    }
    by_state.iter().map(|(state, seeds)| format!("{} ({state})", seeds.join(", "))).collect::<Vec<_>>().join("; ")
}

/// One row of `updates-smoothed.{csv,parquet}`: every `stride`-th update, each value smoothed
/// with an EMA of factor `ema_alpha` over every update, as the figures draw them. `alpha`,
/// `entropy` and `mean_q` are empty in tables made from update tables without them.
#[derive(serde::Serialize)]
struct SmoothedUpdate {
    update: usize,
    episode: usize,
    critic_1_loss: f64,
    critic_2_loss: f64,
    actor_loss: f64,
    alpha: Option<f64>,
    entropy: Option<f64>,
    mean_q: Option<f64>,
    ema_alpha: f64,
    stride: usize,
}

const SMOOTHED_COLUMNS: [&str; 10] = ["update", "episode", "critic_1_loss", "critic_2_loss", "actor_loss", "alpha", "entropy", "mean_q", "ema_alpha", "stride"];

/// The rows of an update table (full or smoothed); its `alpha`, `entropy` and `mean_q` may be
/// absent (tables written before they were kept) or empty.
fn update_rows(frame: &polars::prelude::DataFrame) -> anyhow::Result<Vec<UpdateRow>> {
    let ints = |name: &str| -> anyhow::Result<Vec<usize>> { Ok(column(frame, name, DataType::Int64)?.i64()?.into_no_null_iter().map(|v| v as usize).collect()) };
    let floats = |name: &str| -> anyhow::Result<Vec<f64>> { Ok(column(frame, name, DataType::Float64)?.f64()?.into_no_null_iter().collect()) };
    let optional = |name: &str| -> anyhow::Result<Option<Vec<Option<f64>>>> {
        if frame.column(name).is_err() {
            return Ok(None);
        }
        Ok(Some(column(frame, name, DataType::Float64)?.f64()?.iter().collect()))
    };
    let (u, e, c1, c2, a) = (ints("update")?, ints("episode")?, floats("critic_1_loss")?, floats("critic_2_loss")?, floats("actor_loss")?);
    let (alpha, entropy, mean_q) = (optional("alpha")?, optional("entropy")?, optional("mean_q")?);
    let at = |values: &Option<Vec<Option<f64>>>, i: usize| values.as_ref().and_then(|v| v[i]);
    Ok((0..u.len())
        .map(|i| UpdateRow {
            update: u[i],
            episode: e[i],
            critic_1_loss: c1[i],
            critic_2_loss: c2[i],
            actor_loss: a[i],
            critic_policy: match (at(&alpha, i), at(&entropy, i), at(&mean_q, i)) {
                (Some(alpha), Some(entropy), Some(mean_q)) => Some(CriticPolicy { alpha, entropy, mean_q }),
                _ => None,
            },
        })
        .collect())
}

/// Every `stride`-th of `rows`, each value smoothed (EMA of factor `alpha`) over all of them.
pub(crate) fn smooth_updates(rows: &[UpdateRow], alpha: f64, stride: usize) -> Vec<UpdateRow> {
    let smooth = |pick: &dyn Fn(&UpdateRow) -> f64| ema(&rows.iter().map(pick).collect::<Vec<_>>(), alpha);
    let (c1, c2, a) = (smooth(&|r| r.critic_1_loss), smooth(&|r| r.critic_2_loss), smooth(&|r| r.actor_loss));
    // Smoothed only where every row has them: an EMA does not skip holes.
    let critic_policy = rows.iter().all(|r| r.critic_policy.is_some()).then(|| {
        let of = |pick: fn(&CriticPolicy) -> f64| smooth(&|r: &UpdateRow| r.critic_policy.as_ref().map_or(f64::NAN, pick));
        (of(|c| c.alpha), of(|c| c.entropy), of(|c| c.mean_q))
    });
    (0..rows.len())
        .step_by(stride)
        .map(|i| UpdateRow {
            critic_1_loss: c1[i],
            critic_2_loss: c2[i],
            actor_loss: a[i],
            critic_policy: critic_policy.as_ref().map(|(al, en, q)| CriticPolicy { alpha: al[i], entropy: en[i], mean_q: q[i] }),
            ..rows[i]
        })
        .collect()
}

/// The `updates-smoothed` table of smoothed rows.
pub(crate) fn smoothed_updates_frame(rows: &[UpdateRow], alpha: f64, stride: usize) -> polars::prelude::PolarsResult<polars::prelude::DataFrame> {
    let records: Vec<SmoothedUpdate> = rows
        .iter()
        .map(|r| SmoothedUpdate {
            update: r.update,
            episode: r.episode,
            critic_1_loss: r.critic_1_loss,
            critic_2_loss: r.critic_2_loss,
            actor_loss: r.actor_loss,
            alpha: r.critic_policy.map(|c| c.alpha),
            entropy: r.critic_policy.map(|c| c.entropy),
            mean_q: r.critic_policy.map(|c| c.mean_q),
            ema_alpha: alpha,
            stride,
        })
        .collect();
    crate::metrics::records_frame(&records, &SMOOTHED_COLUMNS)
}

fn write_smoothed_updates(dir: &Path, rows: &[UpdateRow], alpha: f64, stride: usize) -> anyhow::Result<()> {
    crate::metrics::write_table(&mut smoothed_updates_frame(rows, alpha, stride)?, dir, "updates-smoothed")?;
    Ok(())
}

/// The smoothed, thinned updates a run folder keeps without its full update table (committed
/// results), if they were made with this smoothing and stride.
fn read_smoothed_updates(dir: &Path, alpha: f64, stride: usize) -> Result<Vec<UpdateRow>, String> {
    let frame = read_parquet(&dir.join("updates-smoothed.parquet")).map_err(|_| "and no updates-smoothed.parquet".to_string())?;
    let ints = |name: &str| -> Result<Vec<usize>, String> { Ok(frame.column(name).map_err(|e| e.to_string())?.i64().map_err(|e| e.to_string())?.into_no_null_iter().map(|v| v as usize).collect()) };
    let floats = |name: &str| -> Result<Vec<f64>, String> { Ok(frame.column(name).map_err(|e| e.to_string())?.f64().map_err(|e| e.to_string())?.into_no_null_iter().collect()) };
    let (made_alpha, made_stride) = (floats("ema_alpha")?, ints("stride")?);
    if made_alpha.first().is_some_and(|&a| a != alpha) || made_stride.first().is_some_and(|&s| s != stride) {
        return Err(format!(
            "its updates-smoothed.parquet was made with EMA α = {} and stride {}, not {alpha} and {stride}",
            made_alpha.first().unwrap_or(&f64::NAN),
            made_stride.first().unwrap_or(&0)
        ));
    }
    update_rows(&frame).map_err(|e| format!("its updates-smoothed.parquet: {e}"))
}

/// How many seeds a curve averages: `most` at its start, `at_end` over its last points (fewer
/// where some runs are shorter: unfinished, or ended with fewer updates).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct SeedCount {
    most: usize,
    at_end: usize,
}

impl SeedCount {
    fn of(series: &[Vec<f64>]) -> SeedCount {
        let longest = series.iter().map(Vec::len).max().unwrap_or(0);
        SeedCount { most: series.iter().filter(|s| !s.is_empty()).count(), at_end: series.iter().filter(|s| s.len() == longest).count() }
    }

    /// The mean line's legend entry.
    fn mean_label(self) -> String {
        match self {
            SeedCount { most: 0 | 1, .. } => "1 seed".to_string(),
            SeedCount { most, at_end } if at_end == most => format!("mean of {most} seeds"),
            SeedCount { most, at_end } => format!("mean of {most} seeds ({at_end} where the others end)"),
        }
    }
}

/// Mean and range over seeds of series indexed 0.., where each seed may be shorter.
fn across_seeds(series: &[Vec<f64>]) -> Vec<(f64, f64, f64)> {
    let len = series.iter().map(Vec::len).max().unwrap_or(0);
    (0..len)
        .map(|i| {
            let values: Vec<f64> = series.iter().filter_map(|s| s.get(i).copied()).collect();
            (mean(&values), values.iter().copied().fold(f64::INFINITY, f64::min), values.iter().copied().fold(f64::NEG_INFINITY, f64::max))
        })
        .collect()
}

/// Every `step`-th point (and the last), for plotting long series.
fn thin<T: Copy>(points: &[(usize, T)], max_points: usize) -> Vec<(usize, T)> {
    let step = points.len().div_ceil(max_points.max(1)).max(1);
    let mut out: Vec<(usize, T)> = points.iter().step_by(step).copied().collect();
    if let (Some(last), Some(kept)) = (points.last(), out.last()) {
        if last.0 != kept.0 {
            out.push(*last);
        }
    }
    out
}

const COLOURS: [RGBColor; 3] = [RGBColor(31, 119, 180), RGBColor(214, 39, 40), RGBColor(44, 160, 44)];

fn method_colour(method: Method) -> RGBColor {
    COLOURS[Method::ALL.iter().position(|&m| m == method).unwrap_or(0)]
}

fn bounds(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values.filter(|v| v.is_finite()).fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| (lo.min(v), hi.max(v)));
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    if hi - lo < 1e-9 {
        // A flat series (no success yet, say) still gets a readable axis.
        return (lo - 0.5, hi + 0.5);
    }
    let pad = (hi - lo) * 0.05;
    (lo - pad, hi + pad)
}

/// How a panel's y axis maps values.
#[derive(Debug, Clone, Copy, PartialEq)]
enum YAxis {
    Linear,
    /// Logarithmic (positive values: critic losses span ~300 at the start, ~1 later, ~1e22 when
    /// a critic diverges, and a linear axis draws all but the first updates as a flat line).
    Log,
    /// Linear, clipped to the 1st–99th percentile of the values (padded), for a series that can
    /// be negative and spike (the actor loss); the panel's title says so.
    Robust,
}

/// The axis for a series that stays on one scale while a run learns but can run away by orders
/// of magnitude (the critics' mean Q: ~60–80 on a learning run, 5e8 on a diverging one, where a
/// linear axis draws the learning part as a flat line at 0): logarithmic when the 1st percentile
/// is positive and the 99th more than 1000 times it, else linear clipped to that range.
fn runaway_axis(values: &[f64]) -> YAxis {
    match (quantile(values, 0.01), quantile(values, 0.99)) {
        (Some(p1), Some(p99)) if p1 > 0.0 && p99 > 1e3 * p1 => YAxis::Log,
        _ => YAxis::Robust,
    }
}

/// Whether numbers of this magnitude are written in scientific notation, on an axis's ticks and
/// in the report: from 10⁵ on (a plain "500000000.0" is wider than the label area and is cut at
/// the figure's edge); below that plotters' own labels, whose precision follows the range, and
/// one decimal read better.
fn needs_scientific_notation(magnitude: f64) -> bool {
    magnitude >= 1e5
}

/// A mean Q in the report: one decimal on a learning run's scale, scientific on a diverged one's
/// (127651791048.5 reads as a column of digits; 1.28e11 as the divergence it is).
fn q_cell(q: f64) -> String {
    if needs_scientific_notation(q.abs()) {
        format!("{q:.2e}")
    } else {
        format!("{q:.1}")
    }
}

/// The `q`-quantile of finite values (nearest rank).
fn quantile(values: &[f64], q: f64) -> Option<f64> {
    let mut v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    Some(v[((v.len() - 1) as f64 * q).round() as usize])
}

/// One panel: mean line, shaded range, vertical boundaries.
#[allow(clippy::too_many_arguments)]
fn panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    title: &str,
    x_label: &str,
    y_label: &str,
    curve: &[(usize, (f64, f64, f64))],
    boundaries: &[usize],
    seeds: SeedCount,
    axis: YAxis,
    reference: Option<(f64, &str)>,
) -> PlotResult
where
    DB::ErrorType: 'static,
{
    let x_max = curve.last().map_or(1, |p| p.0.max(1)) as f64;
    let mut values: Vec<f64> = curve.iter().flat_map(|(_, (m, lo, hi))| [*m, *lo, *hi]).collect();
    values.extend(reference.map(|(y, _)| y));
    let mut builder = ChartBuilder::on(area);
    builder.margin(12).x_label_area_size(40).y_label_area_size(70);
    match axis {
        YAxis::Log => {
            let positive: Vec<f64> = values.iter().copied().filter(|v| *v > 0.0 && v.is_finite()).collect();
            let lo = positive.iter().copied().fold(f64::INFINITY, f64::min);
            let hi = positive.iter().copied().fold(0.0, f64::max);
            let (lo, hi) = if lo.is_finite() && hi > lo { (lo / 1.5, hi * 1.5) } else { (1e-3, 1.0) };
            let floor = lo;
            let clamp = move |v: f64| v.max(floor);
            let curve: Vec<(usize, (f64, f64, f64))> = curve.iter().map(|(x, (m, l, h))| (*x, (clamp(*m), clamp(*l), clamp(*h)))).collect();
            builder.caption(format!("{title} (log scale)"), ("sans-serif", 18));
            let mut chart = builder.build_cartesian_2d(0.0..x_max, (lo..hi).log_scale())?;
            chart
                .configure_mesh()
                .x_desc(x_label)
                .y_desc(y_label)
                .x_label_formatter(&|x| format!("{x:.0}"))
                .y_label_formatter(&|y| format!("{y:.0e}"))
                .label_style(("sans-serif", 13))
                .axis_desc_style(("sans-serif", 14))
                .draw()?;
            let (ln_lo, ln_hi) = (lo.ln(), hi.ln());
            panel_series(&mut chart, &curve, boundaries, seeds, (lo, hi), reference, &|y| (y.max(floor).ln() - ln_lo) / (ln_hi - ln_lo))
        }
        YAxis::Linear | YAxis::Robust => {
            let (y_lo, y_hi, caption) = match (axis, quantile(&values, 0.01), quantile(&values, 0.99)) {
                (YAxis::Robust, Some(p1), Some(p99)) if p99 > p1 => {
                    let pad = (p99 - p1) * 0.1;
                    (p1 - pad, p99 + pad, format!("{title} (y clipped to the 1–99 % range)"))
                }
                _ => {
                    let (lo, hi) = bounds(values.iter().copied());
                    (lo, hi, title.to_string())
                }
            };
            let clamp = move |v: f64| v.clamp(y_lo, y_hi);
            let curve: Vec<(usize, (f64, f64, f64))> = curve.iter().map(|(x, (m, l, h))| (*x, (clamp(*m), clamp(*l), clamp(*h)))).collect();
            builder.caption(caption, ("sans-serif", 18));
            let mut chart = builder.build_cartesian_2d(0.0..x_max, y_lo..y_hi)?;
            let reach = y_lo.abs().max(y_hi.abs());
            let scientific = |y: &f64| format!("{y:.1e}");
            let mut mesh = chart.configure_mesh();
            mesh.x_desc(x_label)
                .y_desc(y_label)
                .x_label_formatter(&|x| format!("{x:.0}"))
                .label_style(("sans-serif", 13))
                .axis_desc_style(("sans-serif", 14));
            if needs_scientific_notation(reach) {
                mesh.y_label_formatter(&scientific);
            }
            mesh.draw()?;
            panel_series(&mut chart, &curve, boundaries, seeds, (y_lo, y_hi), reference, &|y| (y - y_lo) / (y_hi - y_lo))
        }
    }
}

/// Where a panel's legend covers the fewest of its points, given as (x, y) fractions of the plot
/// area (0 at the left and bottom): the upper right unless something is drawn there (a critic
/// running away fills the upper right of its log panel, a collapsing entropy its reference line).
fn legend_position(points: &[(f64, f64)]) -> SeriesLabelPosition {
    // The legend box: about 45 % of a panel's width and a quarter of its height.
    let corners = [
        (SeriesLabelPosition::UpperRight, 0.55..=1.0, 0.75..=1.0),
        (SeriesLabelPosition::UpperLeft, 0.0..=0.45, 0.75..=1.0),
        (SeriesLabelPosition::MiddleRight, 0.55..=1.0, 0.375..=0.625),
        (SeriesLabelPosition::LowerRight, 0.55..=1.0, 0.0..=0.25),
        (SeriesLabelPosition::LowerLeft, 0.0..=0.45, 0.0..=0.25),
        (SeriesLabelPosition::MiddleLeft, 0.0..=0.45, 0.375..=0.625),
    ];
    // The first corner with the fewest points: ties keep the upper right.
    let mut best = (usize::MAX, SeriesLabelPosition::UpperRight);
    for (position, xs, ys) in corners {
        let n = points.iter().filter(|(x, y)| xs.contains(x) && ys.contains(y)).count();
        if n < best.0 {
            best = (n, position);
        }
    }
    best.1
}

/// A panel's mean line, seed range, phase boundaries and legend, on either kind of y axis.
fn panel_series<'a, DB, Y>(
    chart: &mut ChartContext<'a, DB, Cartesian2d<plotters::coord::types::RangedCoordf64, Y>>,
    curve: &[(usize, (f64, f64, f64))],
    boundaries: &[usize],
    seeds: SeedCount,
    (y_lo, y_hi): (f64, f64),
    reference: Option<(f64, &str)>,
    y_fraction: &dyn Fn(f64) -> f64,
) -> PlotResult
where
    DB: DrawingBackend + 'a,
    DB::ErrorType: 'static,
    Y: Ranged<ValueType = f64>,
{
    let colour = COLOURS[0];
    if seeds.most > 1 {
        let mut band: Vec<(f64, f64)> = curve.iter().map(|(x, (_, _, hi))| (*x as f64, *hi)).collect();
        band.extend(curve.iter().rev().map(|(x, (_, lo, _))| (*x as f64, *lo)));
        chart
            .draw_series(std::iter::once(Polygon::new(band, colour.mix(0.2).filled())))?
            .label(format!("range over {} seeds", seeds.most))
            .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 20, y + 5)], colour.mix(0.2).filled()));
    }
    chart
        // Width 1: wider polylines grow miter spikes at the sharp turns of noisy loss curves.
        .draw_series(LineSeries::new(curve.iter().map(|(x, (m, _, _))| (*x as f64, *m)), colour.stroke_width(1)))?
        .label(seeds.mean_label())
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2)));
    if let Some((y, label)) = reference {
        let x_max = curve.last().map_or(1.0, |p| p.0 as f64);
        let red = RED.mix(0.8);
        chart
            .draw_series(DashedLineSeries::new([(0.0, y), (x_max, y)], 8, 5, red.stroke_width(1)))?
            .label(label.to_string())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], red.stroke_width(1)));
    }
    for (i, &b) in boundaries.iter().enumerate() {
        let series = chart.draw_series(std::iter::once(PathElement::new(vec![(b as f64, y_lo), (b as f64, y_hi)], BLACK.mix(0.6).stroke_width(1))))?;
        if i == 0 {
            series.label("phase boundary").legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK.mix(0.6)));
        }
    }
    let x_max = curve.last().map_or(1.0, |p| (p.0 as f64).max(1.0));
    let mut drawn: Vec<(f64, f64)> = curve.iter().flat_map(|(x, (m, lo, hi))| [*m, *lo, *hi].map(|y| (*x as f64 / x_max, y_fraction(y)))).collect();
    if let Some((y, _)) = reference {
        drawn.extend((0..=100).map(|i| (i as f64 / 100.0, y_fraction(y))));
    }
    let position = legend_position(&drawn);
    chart.configure_series_labels().position(position).label_font(("sans-serif", 13)).background_style(WHITE.mix(0.85)).border_style(BLACK.mix(0.5)).draw()?;
    Ok(())
}

/// Draws a figure twice, as `<dir>/<stem>.png` and `.svg` (each written to a temporary name and
/// renamed), with `$root` bound to the drawing area; records both paths in `$files`.
macro_rules! render {
    ($files:expr, $dir:expr, $stem:expr, $size:expr, |$root:ident| $body:expr) => {{
        let png = $dir.join(format!("{}.png", $stem));
        let svg = $dir.join(format!("{}.svg", $stem));
        let (png_tmp, svg_tmp) = ($dir.join(format!(".{}.png.tmp.png", $stem)), $dir.join(format!(".{}.svg.tmp.svg", $stem)));
        {
            let $root = BitMapBackend::new(&png_tmp, $size).into_drawing_area();
            $root.fill(&WHITE).map_err(|e| anyhow::anyhow!("{}: {e}", png.display()))?;
            let drawn: PlotResult = $body;
            drawn.map_err(|e| anyhow::anyhow!("{}: {e}", png.display()))?;
            $root.present().map_err(|e| anyhow::anyhow!("{}: {e}", png.display()))?;
        }
        {
            let $root = SVGBackend::new(&svg_tmp, $size).into_drawing_area();
            $root.fill(&WHITE).map_err(|e| anyhow::anyhow!("{}: {e}", svg.display()))?;
            let drawn: PlotResult = $body;
            drawn.map_err(|e| anyhow::anyhow!("{}: {e}", svg.display()))?;
            $root.present().map_err(|e| anyhow::anyhow!("{}: {e}", svg.display()))?;
        }
        std::fs::rename(&png_tmp, &png)?;
        std::fs::rename(&svg_tmp, &svg)?;
        $files.push(png);
        $files.push(svg);
    }};
}

/// The episodes at which `run`'s phases after the first begin.
fn phase_boundaries(run: &Run) -> Vec<usize> {
    let phases = &run.spec.run.schedule.phases;
    phases
        .iter()
        .scan(0, |total, p| {
            *total += p.episodes;
            Some(*total)
        })
        .take(phases.len().saturating_sub(1))
        .collect()
}

/// The first update of each boundary episode, from `run`'s records (the seeds of a figure share
/// the schedule; the first seed's updates place the marks).
fn update_boundaries(run: &Run, episode_bounds: &[usize]) -> Vec<usize> {
    episode_bounds.iter().filter_map(|&b| run.updates.iter().find(|u| u.episode >= b).map(|u| u.update)).collect()
}

/// A figure's title across its header: on one line in the largest font up to 22 px that fits the
/// width, else wrapped at spaces onto as many lines as the header's height holds, in the largest
/// font that fits them all (an unfinished run's title names its seeds and their episodes; on one
/// line it ran past both edges of the figure).
fn title_header<DB: DrawingBackend>(header: &DrawingArea<DB, Shift>, title: &str) -> PlotResult
where
    DB::ErrorType: 'static,
{
    let (width, height) = header.dim_in_pixel();
    let (size, lines) = header_title_lines(header, title)?;
    let line_height = title_line_height(size);
    // Lines in a block centred on the header's middle, each centred across it.
    let top = (height.saturating_sub(line_height * lines.len() as u32) / 2) as i32;
    let style = ("sans-serif", size).into_text_style(header).pos(Pos::new(HPos::Center, VPos::Top));
    for (i, line) in lines.iter().enumerate() {
        header.draw_text(line, &style, ((width / 2) as i32, top + (i as u32 * line_height) as i32))?;
    }
    Ok(())
}

/// The font size and lines `title_header` draws `title` in, measured in the header's own fonts:
/// its text box is the header less 10 px at each side and 3 px above and below.
fn header_title_lines<DB: DrawingBackend>(header: &DrawingArea<DB, Shift>, title: &str) -> Result<(u32, Vec<String>), DrawingAreaErrorKind<DB::ErrorType>> {
    let (width, height) = header.dim_in_pixel();
    let width_at = |text: &str, size: u32| header.estimate_text_size(text, &("sans-serif", size).into_text_style(header)).map(|(w, _)| w);
    title_lines(title, width.saturating_sub(20), height.saturating_sub(6), width_at)
}

/// The height one title line takes at font `size`, its gap to the next included.
fn title_line_height(size: u32) -> u32 {
    size * 6 / 5
}

/// The font size and lines of a title `room` pixels wide and `height` high: one line in the
/// largest size from 22 down to 16 px that fits; else the largest size down to 9 px whose
/// wrapping at spaces fits every line across and all of them down. At each size a wrapping that
/// ends its lines where the title's phrases end (after a comma, semicolon, colon or dash) comes
/// first, so "seed 3 at 1359/1400" stays on one line; where that takes too many lines, lines
/// filled word by word. Where even that fails (a word wider than the header), the smallest
/// size's wrapping, so nothing of the title is dropped.
fn title_lines<E>(title: &str, room: u32, height: u32, width_at: impl Fn(&str, u32) -> Result<u32, E>) -> Result<(u32, Vec<String>), E> {
    for size in (16..=22).rev() {
        if width_at(title, size)? <= room {
            return Ok((size, vec![title.to_string()]));
        }
    }
    let ends_phrase = |word: &str| word == "—" || word.ends_with([',', ';', ':']);
    // Lines filled word by word; with `at_phrases`, a word that does not fit takes with it to the
    // next line the words since the line's last phrase end, where the line keeps half its room.
    let wrap = |size: u32, at_phrases: bool| -> Result<(Vec<String>, bool), E> {
        let mut lines: Vec<Vec<&str>> = Vec::new();
        let mut fits = true;
        for word in title.split(' ') {
            let Some(line) = lines.last_mut() else {
                fits &= width_at(word, size)? <= room;
                lines.push(vec![word]);
                continue;
            };
            if width_at(&format!("{} {word}", line.join(" ")), size)? <= room {
                line.push(word);
                continue;
            }
            let mut next = Vec::new();
            if let Some(cut) = line.iter().rposition(|w| ends_phrase(w)).map(|i| i + 1).filter(|&cut| at_phrases && cut < line.len()) {
                let carried = format!("{} {word}", line[cut..].join(" "));
                if width_at(&line[..cut].join(" "), size)? * 2 >= room && width_at(&carried, size)? <= room {
                    next = line.split_off(cut);
                }
            }
            next.push(word);
            fits &= width_at(&next.join(" "), size)? <= room;
            lines.push(next);
        }
        Ok((lines.iter().map(|line| line.join(" ")).collect(), fits))
    };
    for size in (9..=21).rev() {
        for at_phrases in [true, false] {
            let (lines, fits) = wrap(size, at_phrases)?;
            if fits && lines.len() as u32 * title_line_height(size) <= height {
                return Ok((size, lines));
            }
        }
    }
    Ok((9, wrap(9, false)?.0))
}

/// A loss panel: its name, the column it draws, its y axis.
type LossPanel = (&'static str, fn(&UpdateRow) -> f64, YAxis);

/// The four panels of one (method, task).
fn draw_training<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, title: &str, runs: &[&Run], alpha: f64) -> PlotResult
where
    DB::ErrorType: 'static,
{
    let (header, body) = root.split_vertically(50);
    title_header(&header, title)?;
    let panels = body.split_evenly((2, 2));
    let episode_bounds = phase_boundaries(runs[0]);
    let rewards: Vec<Vec<f64>> = runs.iter().map(|r| ema(&r.episodes.iter().map(|e| e.1).collect::<Vec<_>>(), alpha)).collect();
    let reward_curve: Vec<(usize, (f64, f64, f64))> = across_seeds(&rewards).into_iter().enumerate().collect();
    let smoothed = format!("EMA, α = {alpha}");
    // The paper's linear reward panel.
    panel(&panels[0], "reward per episode", "episode", &format!("return ({smoothed})"), &thin(&reward_curve, 1500), &episode_bounds, SeedCount::of(&rewards), YAxis::Linear, None)?;
    let update_bounds = update_boundaries(runs[0], &episode_bounds);
    let losses: [LossPanel; 3] =
        [("critic 1 loss", |u| u.critic_1_loss, YAxis::Log), ("critic 2 loss", |u| u.critic_2_loss, YAxis::Log), ("actor loss", |u| u.actor_loss, YAxis::Robust)];
    for (area, (name, pick, axis)) in panels[1..].iter().zip(losses) {
        // Already smoothed when read; the seeds share the stride, so positions align.
        let stride = runs[0].update_stride;
        let series: Vec<Vec<f64>> = runs.iter().map(|r| r.updates.iter().map(pick).collect()).collect();
        let curve: Vec<(usize, (f64, f64, f64))> = across_seeds(&series).into_iter().enumerate().map(|(i, v)| (i * stride, v)).collect();
        if curve.is_empty() {
            area.titled(&format!("{name}: no updates recorded"), ("sans-serif", 16))?;
            continue;
        }
        panel(area, &format!("{name} per update"), "update", &format!("loss ({smoothed})"), &thin(&curve, 1500), &update_bounds, SeedCount::of(&series), axis, None)?;
    }
    Ok(())
}

/// The critics' values, the policy's entropy and α per update, for the runs that recorded them
/// (the caller draws the figure only when at least one did). The entropy panel marks act_dim·ln 2, the most a tanh-squashed
/// policy on [−1, 1]^act_dim can have (uniform actions); the Q panel γ·α·H/(1 − γ) at that
/// entropy, the soft value of acting uniformly at random where no reward ever comes.
fn draw_critic_policy<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, title: &str, runs: &[&Run], alpha: f64) -> PlotResult
where
    DB::ErrorType: 'static,
{
    let (header, body) = root.split_vertically(50);
    title_header(&header, title)?;
    let panels = body.split_evenly((1, 3));
    let runs: Vec<&Run> = runs.iter().copied().filter(|r| r.updates.first().is_some_and(|u| u.critic_policy.is_some())).collect();
    let Some(first) = runs.first() else {
        return Ok(());
    };
    let update_bounds = update_boundaries(first, &phase_boundaries(first));
    let uniform_entropy = uniform_entropy();
    let uniform_value = uniform_soft_value(&first.spec.run.sac);
    let q_label = uniform_value.map(|v| format!("uniform actions, no reward: γ·α·H/(1 − γ) = {v:.1}"));
    let h_label = format!("uniform actions: {} · ln 2 = {uniform_entropy:.2} nats", crate::env::kitchen::ROBOT_DOFS);
    let smoothed = format!("EMA, α = {alpha}");
    let stride = first.update_stride;
    let per_seed = |pick: fn(&CriticPolicy) -> f64| -> Vec<Vec<f64>> {
        runs.iter().map(|r| r.updates.iter().filter_map(|u| u.critic_policy.as_ref().map(pick)).collect()).collect()
    };
    let curve = |per_seed: &[Vec<f64>]| -> Vec<(usize, (f64, f64, f64))> {
        across_seeds(per_seed).into_iter().enumerate().map(|(i, v)| (i * stride, v)).collect()
    };
    let series = |pick: fn(&CriticPolicy) -> f64| curve(&per_seed(pick));
    let mean_q_per_seed = per_seed(|c| c.mean_q);
    let seeds = SeedCount::of(&mean_q_per_seed);
    let mean_q = thin(&curve(&mean_q_per_seed), 1500);
    let q_axis = runaway_axis(&mean_q.iter().map(|(_, (m, _, _))| *m).collect::<Vec<f64>>());
    panel(&panels[0], "mean min(Q1, Q2) of the mini-batch", "update", &format!("Q ({smoothed})"), &mean_q, &update_bounds, seeds, q_axis, uniform_value.zip(q_label.as_deref()))?;
    panel(&panels[1], "policy entropy, −mean log π", "update", &format!("nats ({smoothed})"), &thin(&series(|c| c.entropy), 1500), &update_bounds, seeds, YAxis::Linear, Some((uniform_entropy, &h_label)))?;
    let alpha_title = match first.spec.run.sac.alpha {
        crate::agent::Alpha::Fixed { value } => format!("temperature α (fixed at {value})"),
        crate::agent::Alpha::Auto { .. } => "temperature α (learned)".to_string(),
    };
    panel(&panels[2], &alpha_title, "update", "α", &thin(&series(|c| c.alpha), 1500), &update_bounds, seeds, YAxis::Linear, None)?;
    Ok(())
}

/// A trailing-window success rate per episode.
fn success_rate(episodes: &[(usize, f64, bool, usize)], window: usize) -> Vec<f64> {
    let mut out = Vec::with_capacity(episodes.len());
    let mut successes = 0usize;
    for (i, e) in episodes.iter().enumerate() {
        successes += usize::from(e.2);
        if i >= window {
            successes -= usize::from(episodes[i - window].2);
        }
        out.push(successes as f64 / (i + 1).min(window) as f64);
    }
    out
}

/// Mean over seeds and its 95 % bootstrap band at each x, over the seeds that reach it: a curve
/// goes on to its longest seed (cut at the shortest, one interrupted run would cut every seed).
fn mean_band(series: &[Vec<f64>], resamples: usize, points: usize) -> Vec<(usize, (f64, f64, f64))> {
    let len = series.iter().map(Vec::len).max().unwrap_or(0);
    let step = len.div_ceil(points.max(1)).max(1);
    (0..len)
        .step_by(step)
        .map(|i| {
            let values: Vec<f64> = series.iter().filter_map(|s| s.get(i).copied()).collect();
            let (lo, hi) = bootstrap_mean_ci(&values, resamples, 0.95, i as u64);
            (i, (mean(&values), lo, hi))
        })
        .collect()
}

/// The success panels' y range: from just below 0, so a method that never succeeds shows as a line
/// above the axis.
const SUCCESS_AXIS: std::ops::Range<f64> = -0.03..1.05;

/// Success rate against episodes and against env steps, one line per method, for one task.
fn draw_comparison<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, title: &str, by_method: &[(Method, Vec<&Run>)], options: &FigureOptions) -> PlotResult
where
    DB::ErrorType: 'static,
{
    let (header, body) = root.split_vertically(50);
    title_header(&header, title)?;
    let panels = body.split_evenly((1, 2));
    for (k, area) in panels.iter().enumerate() {
        let by_steps = k == 1;
        let mut curves = Vec::new();
        for (method, runs) in by_method {
            let rates: Vec<Vec<f64>> = runs.iter().map(|r| success_rate(&r.episodes, options.success_window)).collect();
            let (seeds, curve): (SeedCount, Vec<(f64, (f64, f64, f64))>) = if by_steps {
                // Each seed as a step function of env steps, on a common grid up to its last
                // episode's end (runs that succeed end their episodes early, so take fewer steps).
                let end = runs.iter().filter_map(|r| r.episodes.last().map(|e| e.3)).max().unwrap_or(0);
                let grid: Vec<usize> = (1..=200).map(|g| g * end / 200).collect();
                let on_grid: Vec<Vec<f64>> = runs
                    .iter()
                    .zip(&rates)
                    .map(|(r, rate)| {
                        let last = r.episodes.last().map_or(0, |e| e.3);
                        grid.iter().take_while(|&&g| g <= last).map(|&g| r.episodes.iter().rposition(|e| e.3 <= g).map_or(0.0, |i| rate[i])).collect()
                    })
                    .collect();
                (SeedCount::of(&on_grid), mean_band(&on_grid, options.resamples, 200).into_iter().map(|(i, v)| (grid[i] as f64, v)).collect())
            } else {
                (SeedCount::of(&rates), mean_band(&rates, options.resamples, 300).into_iter().map(|(i, v)| (i as f64 + 1.0, v)).collect())
            };
            curves.push((*method, seeds, curve));
        }
        let x_max = curves.iter().flat_map(|(_, _, c)| c.last().map(|p| p.0)).fold(1.0, f64::max);
        let mut chart = ChartBuilder::on(area)
            .caption(if by_steps { "against env steps" } else { "against episodes" }, ("sans-serif", 18))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0..x_max, SUCCESS_AXIS)?;
        chart
            .configure_mesh()
            .x_desc(if by_steps { "env steps" } else { "episode" })
            .x_label_formatter(&|x| format!("{x:.0}"))
            .y_desc(format!("success rate (last {} episodes)", options.success_window))
            .label_style(("sans-serif", 13))
            .axis_desc_style(("sans-serif", 14))
            .draw()?;
        for (k, (method, seeds, curve)) in curves.iter().enumerate() {
            let colour = method_colour(*method);
            // Each line wider than the ones drawn over it: methods that never succeed all lie
            // at 0, and the last drawn would hide the others.
            let width = curves.len() - k;
            if seeds.most > 1 {
                let mut band: Vec<(f64, f64)> = curve.iter().map(|(x, (_, _, hi))| (*x, *hi)).collect();
                band.extend(curve.iter().rev().map(|(x, (_, lo, _))| (*x, *lo)));
                chart.draw_series(std::iter::once(Polygon::new(band, colour.mix(0.15).filled())))?;
            }
            chart
                .draw_series(LineSeries::new(curve.iter().map(|(x, (m, _, _))| (*x, *m)), colour.stroke_width(width as u32)))?
                .label(format!("{method} ({}{})", seeds.mean_label(), if seeds.most > 1 { ", 95 % bootstrap band" } else { "" }))
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(width as u32 + 1)));
        }
        let drawn: Vec<(f64, f64)> =
            curves.iter().flat_map(|(_, _, c)| c.iter().flat_map(|(x, (m, lo, hi))| [*m, *lo, *hi].map(|y| (x / x_max, (y - SUCCESS_AXIS.start) / (SUCCESS_AXIS.end - SUCCESS_AXIS.start))))).collect();
        chart.configure_series_labels().position(legend_position(&drawn)).label_font(("sans-serif", 13)).background_style(WHITE.mix(0.85)).border_style(BLACK.mix(0.5)).draw()?;
    }
    Ok(())
}

/// Final success per (task, method): IQM over seeds and its 95 % interval, plus all tasks.
struct FinalScore {
    group: String,
    method: Method,
    iqm: f64,
    interval: (f64, f64),
}

/// Only runs that ended count: an unfinished run's last 100 episodes so far are not its final
/// success (a three-phase run interrupted in phase II would score its phase-II success).
fn final_scores(runs: &[Run], resamples: usize) -> Vec<FinalScore> {
    let last_100 = |r: &Run| {
        let tail = &r.episodes[r.episodes.len().saturating_sub(100)..];
        tail.iter().filter(|e| e.2).count() as f64 / tail.len().max(1) as f64
    };
    let mut out = Vec::new();
    for method in Method::ALL {
        let mut per_task: BTreeMap<Task, Vec<f64>> = BTreeMap::new();
        for run in runs.iter().filter(|r| r.spec.method == method && !r.episodes.is_empty() && !r.manifest.status.is_unfinished()) {
            per_task.entry(run.spec.task).or_default().push(last_100(run));
        }
        for (task, scores) in &per_task {
            let interval = stratified_bootstrap_iqm_ci(std::slice::from_ref(scores), resamples, 0.95, 7);
            out.push(FinalScore { group: task.name().to_string(), method, iqm: iqm(scores), interval });
        }
        if per_task.len() > 1 {
            let strata: Vec<Vec<f64>> = per_task.values().cloned().collect();
            let all: Vec<f64> = strata.concat();
            let interval = stratified_bootstrap_iqm_ci(&strata, resamples, 0.95, 7);
            out.push(FinalScore { group: "all tasks".into(), method, iqm: iqm(&all), interval });
        }
    }
    out
}

fn draw_final<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, title: &str, scores: &[FinalScore]) -> PlotResult
where
    DB::ErrorType: 'static,
{
    let mut groups: Vec<String> = Vec::new();
    for s in scores {
        if !groups.contains(&s.group) {
            groups.push(s.group.clone());
        }
    }
    let mut chart = ChartBuilder::on(root)
        .caption(title, ("sans-serif", 20))
        .margin(15)
        .x_label_area_size(50)
        .y_label_area_size(70)
        .build_cartesian_2d(-0.5..groups.len() as f64 - 0.5, -0.03..1.05)?;
    let names = groups.clone();
    chart
        .configure_mesh()
        .x_labels(groups.len())
        .x_label_formatter(&move |x| names.get(x.round() as usize).cloned().unwrap_or_default())
        .y_desc("success, last 100 episodes (IQM over seeds)")
        .label_style(("sans-serif", 13))
        .axis_desc_style(("sans-serif", 14))
        .disable_x_mesh()
        .draw()?;
    for (k, method) in Method::ALL.iter().enumerate() {
        let colour = method_colour(*method);
        let offset = (k as f64 - 1.0) * 0.2;
        let points: Vec<&FinalScore> = scores.iter().filter(|s| s.method == *method).collect();
        if points.is_empty() {
            continue;
        }
        let position = |s: &FinalScore| groups.iter().position(|g| *g == s.group).unwrap_or(0) as f64 + offset;
        chart.draw_series(points.iter().map(|s| PathElement::new(vec![(position(s), s.interval.0), (position(s), s.interval.1)], colour.stroke_width(2))))?;
        chart
            .draw_series(points.iter().map(|s| Circle::new((position(s), s.iqm), 5, colour.filled())))?
            .label(format!("{method} (IQM, 95 % stratified-bootstrap interval)"))
            .legend(move |(x, y)| Circle::new((x + 10, y), 5, colour.filled()));
    }
    chart.configure_series_labels().position(SeriesLabelPosition::UpperRight).label_font(("sans-serif", 13)).background_style(WHITE.mix(0.85)).border_style(BLACK.mix(0.5)).draw()?;
    Ok(())
}

/// Reads a sweep folder and writes every figure and `REPORT.md` into it (figures under
/// `figures/`).
pub fn make_figures(folder: &Path, options: &FigureOptions) -> anyhow::Result<FiguresReport> {
    register_font();
    let (runs, mut gaps) = read_runs(folder, options.ema_alpha)?;
    let grid = crate::sweep::read_grid(folder);
    for planned in grid.iter().flat_map(|g| &g.runs).filter(|g| !runs.iter().any(|r| in_grid_run(r, g))) {
        gaps.push(format!("{}/{}/seed-{}: not started ({} episodes planned)", planned.task.slug(), planned.method, planned.seed, planned.episodes));
    }
    let mut warnings = Vec::new();
    let running = runs.iter().filter(|r| r.manifest.status.is_unfinished()).count();
    if !folder.join("summary.parquet").exists() || running > 0 {
        // A sweep writes its summary when it ends; one still running has none yet, or an old one.
        crate::sweep::write_summary(folder)?;
        warnings.push(format!("{}: {running} run(s) unfinished; the summary and figures show their records so far", folder.display()));
    }
    let out = folder.join("figures");
    std::fs::create_dir_all(&out)?;
    let mut files = Vec::new();
    let all_backends = backends(&runs);
    if all_backends.len() > 1 {
        warnings.push(format!(
            "{}: MIXED BACKENDS: these runs were computed with different MuJoCo releases or precisions ({}); their physics differ after \
             contact, so the figures and REPORT.md pool results that are not comparable (both say so)",
            folder.display(),
            backend_counts(&all_backends)
        ));
    }

    let mut groups: BTreeMap<(Task, Method), Vec<&Run>> = BTreeMap::new();
    for run in runs.iter().filter(|r| !r.episodes.is_empty()) {
        groups.entry((run.spec.task, run.spec.method)).or_default().push(run);
    }
    let mut training = Vec::new();
    for ((task, method), group) in &groups {
        let stem = match paper_figure(*method, *task) {
            Some(n) => format!("figure-{n}-{}-{}", task.slug(), method.name()),
            None => format!("training-{}-{}", task.slug(), method.name()),
        };
        let missing: Vec<String> = runs.iter().filter(|r| r.spec.task == *task && r.spec.method == *method && r.episodes.is_empty()).map(|r| format!("seed {}", r.spec.seed)).collect();
        let unfinished = unfinished_seeds(group.iter().copied());
        let demo_label = demonstrations_label(group.iter().copied());
        let title = format!(
            "{}{task}, {method}{demo_label}{}{}{}",
            paper_figure(*method, *task).map(|n| format!("Paper Figure {n}: ")).unwrap_or_default(),
            backend_label(&backends(group.iter().copied())),
            if unfinished.is_empty() { String::new() } else { format!(" — UNFINISHED: {unfinished}") },
            if missing.is_empty() { String::new() } else { format!(" — missing: {}", missing.join(", ")) }
        );
        render!(files, out, stem, (1400, 1000), |root| draw_training(&root, &title, group, options.ema_alpha));
        let recorded = group.iter().filter(|r| r.updates.first().is_some_and(|u| u.critic_policy.is_some())).count();
        let critic_policy = (recorded > 0).then(|| format!("critic-policy-{}-{}", task.slug(), method.name()));
        if let Some(stem) = &critic_policy {
            let left_out = if recorded < group.len() { format!(" — {} of {} seeds (the rest recorded no Q or entropy)", recorded, group.len()) } else { String::new() };
            let title = format!("{task}, {method}: critics, policy entropy, α{demo_label}{}{left_out}", backend_label(&backends(group.iter().copied())));
            render!(files, out, stem.clone(), (1800, 600), |root| draw_critic_policy(&root, &title, group, options.ema_alpha));
        }
        training.push((*task, *method, stem, critic_policy));
    }
    let mut comparisons = Vec::new();
    let tasks: Vec<Task> = groups.keys().map(|(t, _)| *t).collect::<std::collections::BTreeSet<_>>().into_iter().collect();
    for task in &tasks {
        let by_method: Vec<(Method, Vec<&Run>)> = Method::ALL.iter().filter_map(|m| groups.get(&(*task, *m)).map(|g| (*m, g.clone()))).collect();
        let stem = format!("success-{}", task.slug());
        let drawn: Vec<&Run> = by_method.iter().flat_map(|(_, g)| g.iter().copied()).collect();
        let unfinished: Vec<String> = by_method
            .iter()
            .filter_map(|(method, group)| Some(unfinished_seeds(group.iter().copied())).filter(|u| !u.is_empty()).map(|u| format!("{method} {u}")))
            .collect();
        let title = format!(
            "{task}: success rate of the three methods{}{}{}",
            demonstrations_label(drawn.iter().copied()),
            backend_label(&backends(drawn.iter().copied())),
            if unfinished.is_empty() { String::new() } else { format!(" — UNFINISHED: {}", unfinished.join("; ")) }
        );
        render!(files, out, stem, (1600, 700), |root| draw_comparison(&root, &title, &by_method, options));
        comparisons.push((*task, stem));
    }
    let scores = final_scores(&runs, options.resamples);
    let left_out = runs.iter().filter(|r| r.manifest.status.is_unfinished() && !r.episodes.is_empty()).count();
    let final_title = format!(
        "Final success per method and task{}{}{}",
        demonstrations_label(&runs),
        backend_label(&all_backends),
        if left_out == 0 { String::new() } else { format!(" — ended runs only ({left_out} unfinished left out)") }
    );
    render!(files, out, "final-success", (1300, 700), |root| draw_final(&root, &final_title, &scores));

    let mut snapshots = Vec::new();
    if options.snapshots {
        for (number, task) in SNAPSHOT_FIGURES {
            match snapshot_figure(&runs, number, task, &out) {
                Ok(Some((file, label))) => {
                    files.push(file.clone());
                    snapshots.push((number, task, Some(file), label));
                }
                Ok(None) if runs.iter().any(|r| r.spec.task == task) => {
                    let ended = ended_three_phase_runs(&runs, task);
                    let why = if ended.is_empty() {
                        "no three-phase run of this task has ended"
                    } else if ended.iter().any(|r| r.dir.join(crate::policy::FOLDER).join(crate::policy::CARD).exists()) {
                        "no finished three-phase run's saved policy succeeded in its last evaluation"
                    } else {
                        "no finished three-phase run of this task has a saved policy (made before policies were saved)"
                    };
                    snapshots.push((number, task, None, format!("not drawn: {why}")));
                }
                Ok(None) => {}
                Err(e) => {
                    // A figure drawn before, where the policy could be replayed, stays linked.
                    let earlier = snapshot_path(&out, number, task);
                    if earlier.exists() {
                        let shows = std::fs::read_to_string(earlier.with_extension("txt")).map(|l| format!("{}; ", l.trim())).unwrap_or_default();
                        snapshots.push((number, task, Some(earlier), format!("{shows}drawn by an earlier `figures`, not redrawn here: {e:#}")));
                    } else {
                        snapshots.push((number, task, None, format!("not drawn: {e:#}")));
                    }
                    warnings.push(format!("Figure {number} ({task}) not drawn: {e:#}"));
                }
            }
        }
    }
    let report = report(folder, &runs, grid.as_ref(), &gaps, &training, &comparisons, &snapshots, options)?;
    let report_path = folder.join("REPORT.md");
    crate::atomic_file::write_atomically(&report_path, |w| std::io::Write::write_all(w, report.as_bytes()))?;
    files.push(report_path);
    Ok(FiguresReport { files, gaps, warnings })
}

/// The paper's snapshot figures: its number for each task.
const SNAPSHOT_FIGURES: [(u32, Task); 4] = [(9, Task::HingeCabinet), (10, Task::TopBurner), (11, Task::SlideCabinet), (12, Task::Microwave)];
const SNAPSHOT_FRAMES: usize = 6;

/// The last evaluation of a run, if it came after its last episode: (episodes, success rate).
fn last_evaluation(dir: &Path, total_episodes: usize) -> Option<(usize, f64)> {
    let frame = read_table(dir, "evaluations").ok()?;
    let last = frame.height().checked_sub(1)?;
    let value = |name: &str, dtype: DataType| column(&frame, name, dtype).ok().and_then(|c| c.get(last).ok().map(|v| v.extract::<f64>()).flatten());
    let after = value("after_episode", DataType::Int64)? as usize;
    let episodes = value("episodes", DataType::Int64)? as usize;
    (after == total_episodes).then_some((episodes, value("success_rate", DataType::Float64)?))
}

/// The three-phase runs of `task` that ended, lowest seed first: the ones a snapshot may show.
fn ended_three_phase_runs(runs: &[Run], task: Task) -> Vec<&Run> {
    let mut ended: Vec<&Run> = runs.iter().filter(|r| r.spec.task == task && r.spec.method == Method::ThreePhase && r.manifest.status == RunStatus::Done).collect();
    ended.sort_by_key(|r| r.spec.seed);
    ended
}

fn snapshot_path(out: &Path, number: u32, task: Task) -> PathBuf {
    out.join(format!("figure-{number}-{}-snapshots.png", task.slug()))
}

/// Figure `number`: frames of the first successful evaluation episode (the run's own
/// evaluation seeds) of a finished three-phase run's saved policy on `task`, lowest seed
/// first; PNG only (the frames are pixels). Returns the file and which run and episode it shows;
/// an error where a run that succeeded cannot be replayed here (another backend or precision, or
/// its weights absent) and no other run was drawn, so that the caller keeps an earlier figure.
fn snapshot_figure(runs: &[Run], number: u32, task: Task, out: &Path) -> anyhow::Result<Option<(PathBuf, String)>> {
    let candidates = ended_three_phase_runs(runs, task);
    // Why a run that succeeded in its last evaluation could not be replayed: its card is here
    // but its weights are not (a clone keeps only some), or they do not load.
    let mut unreadable = None;
    for run in candidates {
        // The run's last evaluation used its final policy on its evaluation seeds: only if it
        // succeeded there is one of those episodes worth replaying (the others are not tried:
        // a 500-step episode is seconds to minutes of physics).
        let Some((episodes, success_rate)) = last_evaluation(&run.dir, run.spec.run.schedule.total_episodes()) else { continue };
        if success_rate <= 0.0 {
            continue;
        }
        let card = run.dir.join(crate::policy::FOLDER).join(crate::policy::CARD);
        let policy = match crate::policy::Policy::load(&run.dir) {
            Ok(policy) => policy,
            Err(e) => {
                if card.exists() && unreadable.is_none() {
                    let actor = run.dir.join(crate::policy::FOLDER).join(crate::policy::ACTOR);
                    unreadable = Some(if actor.exists() {
                        format!("{}'s policy does not load: {e}", run.spec.label())
                    } else {
                        format!("{}'s policy weights ({}/{}) are not in its folder", run.spec.label(), crate::policy::FOLDER, crate::policy::ACTOR)
                    });
                }
                continue;
            }
        };
        if !policy.card.final_policy {
            continue;
        }
        // Physics differ between MuJoCo releases after contact: replay on the run's own.
        anyhow::ensure!(
            run.manifest.backend.is_empty() || run.manifest.backend == crate::sim::backend(),
            "{}'s policy was trained on {}, this binary runs {}: draw it with a binary of that backend (e.g. --features mujoco-3)",
            run.spec.label(),
            run.manifest.backend,
            crate::sim::backend()
        );
        if let Some(reason) = policy.precision_differs_here() {
            anyhow::bail!("{}'s policy: {reason}", run.spec.label());
        }
        let mut env = crate::video::environment(&run.spec.env)?;
        let first = crate::run::evaluation_seed(run.spec.seed);
        let seeds: Vec<u64> = (0..episodes as u64).map(|i| first + i).collect();
        let options = crate::video::RenderOptions::default();
        let Some(recording) = crate::video::success_frames(&mut env, task, &policy, &seeds, SNAPSHOT_FRAMES, &options)? else { continue };
        let label = format!("{} / seed {}, evaluation episode on env seed {} ({} steps, {})", run.spec.method.name(), run.spec.seed, recording.episode.seed, recording.episode.length, setting(run));
        let title = format!("Paper Figure {number}: {task}, the saved three-phase policy (seed {}) in a successful evaluation episode", run.spec.seed);
        let path = snapshot_path(out, number, task);
        let (w, h) = (options.width as u32, options.height as u32);
        let gap = 8;
        let size = (SNAPSHOT_FRAMES as u32 * (w + gap) + gap, h + 90);
        let temporary = out.join(format!(".figure-{number}.tmp.png"));
        {
            let root = BitMapBackend::new(&temporary, size).into_drawing_area();
            root.fill(&WHITE).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
            root.draw(&Text::new(title.clone(), (gap as i32, 8), ("sans-serif", 18).into_font())).map_err(|e| anyhow::anyhow!("{e}"))?;
            for (i, (step, frame)) in recording.steps.iter().zip(&recording.frames).enumerate() {
                let x = (gap + i as u32 * (w + gap)) as i32;
                let element = BitMapElement::with_owned_buffer((x, 36), (w, h), frame.rgb.clone()).expect("width × height × 3 bytes");
                root.draw(&element).map_err(|e| anyhow::anyhow!("{e}"))?;
                root.draw(&Text::new(format!("step {step}"), (x + w as i32 / 2 - 28, 36 + h as i32 + 8), ("sans-serif", 16).into_font())).map_err(|e| anyhow::anyhow!("{e}"))?;
            }
            root.draw(&Text::new(label.clone(), (gap as i32, 36 + h as i32 + 34), ("sans-serif", 14).into_font())).map_err(|e| anyhow::anyhow!("{e}"))?;
            root.present().map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        }
        std::fs::rename(&temporary, &path)?;
        // What the frames show, for a `figures` that cannot replay the policy (another CPU).
        crate::atomic_file::write_atomically(&path.with_extension("txt"), |w| std::io::Write::write_all(w, label.as_bytes()))?;
        return Ok(Some((path, label)));
    }
    match unreadable {
        Some(why) => anyhow::bail!(why),
        None => Ok(None),
    }
}

/// The report's section on the physics backend: one line, or a loud warning and which run used
/// which release when they differ.
fn backend_section(runs: &[Run]) -> String {
    let all = backends(runs);
    let mut out = String::from("## Physics backend and precision

");
    if all.len() <= 1 {
        let backend = all.keys().next().cloned().unwrap_or_else(|| "unknown".into());
        let which = if runs.len() == 1 { "The one run was".to_string() } else { format!("All {} runs were", runs.len()) };
        out += &format!("{which} simulated on {backend} (the MuJoCo release, then the precision of the networks' matrix products; from each run's `manifest.json`).

");
        return out;
    }
    out += &format!(
        "**WARNING: MIXED BACKENDS.** These runs were computed with different MuJoCo releases or precisions ({}). \
         Physics differ after contact between releases, and bf16 products round differently from f32, so the tables \
         and figures below pool results that are not comparable; compare results only within one setting (the \
         table's last column says which rows mix them).

",
        backend_counts(&all)
    );
    for backend in all.keys() {
        let mut seeds: BTreeMap<(Task, Method), Vec<u64>> = BTreeMap::new();
        for run in runs.iter().filter(|r| setting(r) == *backend) {
            seeds.entry((run.spec.task, run.spec.method)).or_default().push(run.spec.seed);
        }
        let groups: Vec<String> = seeds
            .iter_mut()
            .map(|((task, method), seeds)| {
                seeds.sort_unstable();
                let seeds: Vec<String> = seeds.iter().map(u64::to_string).collect();
                format!("{task} / {method} (seed{} {})", if seeds.len() == 1 { "" } else { "s" }, seeds.join(", "))
            })
            .collect();
        out += &format!("- {backend}: {}
", groups.join("; "));
    }
    out + "
"
}

fn cell(values: &[f64], resamples: usize) -> String {
    if values.is_empty() {
        return "–".into();
    }
    let m = mean(values);
    if values.len() == 1 {
        return format!("{m:.2}");
    }
    let (lo, hi) = bootstrap_mean_ci(values, resamples, 0.95, 11);
    format!("{m:.2} [{lo:.2}, {hi:.2}]")
}

/// The most entropy a tanh-squashed policy on the kitchen's [−1, 1]^9 actions can have: that of
/// uniform actions, 9 · ln 2 nats.
fn uniform_entropy() -> f64 {
    crate::env::kitchen::ROBOT_DOFS as f64 * std::f64::consts::LN_2
}

/// With a fixed α, the soft value of acting uniformly at random where no reward ever comes:
/// Q = γ·(Q + α·H) at every step, so Q = γ·α·H/(1 − γ).
fn uniform_soft_value(sac: &crate::agent::SacConfig) -> Option<f64> {
    match sac.alpha {
        crate::agent::Alpha::Fixed { value } => Some(sac.gamma * value * uniform_entropy() / (1.0 - sac.gamma)),
        crate::agent::Alpha::Auto { .. } => None,
    }
}

/// Per run and phase, the mini-batches' mean min Q and the policy's entropy: the means of the
/// smoothed, thinned update rows whose episode falls in the phase.
fn critic_policy_section(runs: &[Run]) -> String {
    let (value, scale) = runs.first().map_or((String::new(), String::new()), |r| {
        let sac = &r.spec.run.sac;
        let value = uniform_soft_value(sac).map_or(String::new(), |v| format!(" = {v:.1} (γ = {}, α fixed at {})", sac.gamma, match sac.alpha { crate::agent::Alpha::Fixed { value } => value, crate::agent::Alpha::Auto { initial, .. } => initial }));
        (value, format!(", scaled by {} when sampled,", sac.reward_scale))
    });
    let mut out = format!(
        "
## Critics and policy

Per phase, the mean over its updates of the mini-batches' mean min(Q1, Q2) and of the policy's entropy estimate (−mean log π, nats), from the smoothed update rows. \
For scale: uniformly random actions have an entropy of {} · ln 2 = {:.2} nats, the most a policy on the kitchen's actions can have, and where no reward ever comes acting so is worth γ·α·H/(1 − γ){value}; \
a success is a reward of 1{scale} and ends the episode.

| task | method | seed | {} |
|---|---|---|{}
",
        crate::env::kitchen::ROBOT_DOFS,
        uniform_entropy(),
        (1..=3).map(|p| format!("phase {p}: Q / entropy")).collect::<Vec<_>>().join(" | "),
        "---|".repeat(3)
    );
    let mut rows = 0;
    for run in runs.iter().filter(|r| r.updates.iter().any(|u| u.critic_policy.is_some())) {
        let mut start = 0;
        let cells: Vec<String> = (0..3)
            .map(|k| {
                let Some(phase) = run.spec.run.schedule.phases.get(k) else { return "–".to_string() };
                let range = start..start + phase.episodes;
                start = range.end;
                let values: Vec<&CriticPolicy> = run.updates.iter().filter(|u| range.contains(&u.episode)).filter_map(|u| u.critic_policy.as_ref()).collect();
                if values.is_empty() {
                    return "–".to_string();
                }
                let n = values.len() as f64;
                let mean_q = values.iter().map(|c| c.mean_q).sum::<f64>() / n;
                format!("{} / {:.2}", q_cell(mean_q), values.iter().map(|c| c.entropy).sum::<f64>() / n)
            })
            .collect();
        out += &format!("| {} | {} | {} | {} |\n", run.spec.task, run.spec.method.name(), run.spec.seed, cells.join(" | "));
        rows += 1;
    }
    if rows == 0 {
        out += "| – | – | – | no run recorded Q or entropy | | |\n";
    }
    out
}

#[allow(clippy::too_many_arguments)]
fn report(
    folder: &Path,
    runs: &[Run],
    grid: Option<&crate::sweep::Grid>,
    gaps: &[String],
    training: &[(Task, Method, String, Option<String>)],
    comparisons: &[(Task, String)],
    snapshots: &[(u32, Task, Option<PathBuf>, String)],
    options: &FigureOptions,
) -> anyhow::Result<String> {
    let summary = crate::metrics::read_parquet(&folder.join("summary.parquet"))?;
    let text = |name: &str| -> anyhow::Result<Vec<String>> { Ok(summary.column(name)?.str()?.iter().map(|s| s.unwrap_or("").to_string()).collect()) };
    let float = |name: &str| -> anyhow::Result<Vec<Option<f64>>> { Ok(summary.column(name)?.cast(&polars::prelude::DataType::Float64)?.f64()?.iter().collect()) };
    let (tasks, methods) = (text("task")?, text("method")?);
    let columns = [float("phase_1")?, float("phase_2")?, float("phase_3")?, float("last_100")?];
    let summary_seeds: Vec<Option<u64>> = summary.column("seed")?.cast(&polars::prelude::DataType::UInt64)?.u64()?.iter().collect();
    let statuses: Vec<RunStatus> = text("status")?
        .into_iter()
        .map(|s| {
            serde_json::from_value(serde_json::Value::String(s.clone()))
                .map_err(|e| anyhow::anyhow!("{}: status {s:?}: {e}", folder.join("summary.parquet").display()))
        })
        .collect::<anyhow::Result<_>>()?;
    let name = folder.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let commits: BTreeMap<String, usize> = runs.iter().fold(BTreeMap::new(), |mut m, r| {
        *m.entry(r.manifest.git_commit.clone()).or_insert(0) += 1;
        m
    });
    let mut out = format!(
        "# Sweep `{name}`

Made by kitchen-sac, a reproduction of *Robot Arm Manipulation using Online Behavior Cloning with Softer \
Actor-Critic* (code <https://github.com/keivalya/arm-manipulation-behavior-cloning>, dataset \
<https://huggingface.co/datasets/keivalya/arm-manipulation-behavior-cloning>). Runs made at commit{} {}.

",
        if commits.len() == 1 { "" } else { "s" },
        commits.iter().map(|(c, n)| format!("`{c}` ({n} run{})", if *n == 1 { "" } else { "s" })).collect::<Vec<_>>().join(", ")
    );
    out += &status_section(runs, grid);
    out += &backend_section(runs);
    let mut sources: Vec<String> = runs
        .iter()
        .filter_map(|r| {
            // A set made by the expert with another variety than the default says which.
            let variety = match &r.spec.demos {
                Some(DemoSource::Scripted { variety, .. }) if !variety.is_default() => format!(", expert variety: {}", variety.describe()),
                _ => String::new(),
            };
            r.manifest.demonstrations.as_ref().map(|d| format!("{}: {} — {} ({} episodes, {} transitions{variety}, content hash {}){}", r.spec.task, d.source, d.generator, d.episodes, d.transitions, &d.content_hash[..16], if d.synthetic { " — **SYNTHETIC** scripted demonstrations, not the paper's human teleoperation" } else { "" }))
        })
        .collect();
    sources.sort();
    sources.dedup();
    out += "## Demonstrations

";
    if sources.is_empty() {
        out += "None of these runs used demonstrations.
";
    }
    for s in &sources {
        out += &format!("- {s}
");
    }
    out += &format!(
        "
## Success rates

Share of successful episodes in each phase and over the last 100 episodes: mean over the seeds whose runs ended and its 95 % bootstrap interval ({} resamples), from `summary.csv`; an unfinished run is listed beside them with its records so far, and only where no run of a task and method has ended are the cells the unfinished runs' records so far (pooled where there are several, each run's own beside them). The paper's numbers are its code's logs for three-phase SAC (one unseeded run each, human demonstrations; see `experiments/README.md` in the repository).

",
        options.resamples
    );
    out += "| task | method | seeds | phase 1 | phase 2 | phase 3 | last 100 | paper (I / II / III / last 100) | physics |
|---|---|---|---|---|---|---|---|---|
";
    let mut keys: Vec<(String, String)> = tasks.iter().cloned().zip(methods.iter().cloned()).collect();
    keys.extend(grid.iter().flat_map(|g| &g.runs).map(|g| (g.task.name().to_string(), g.method.clone())));
    keys.sort();
    keys.dedup();
    for (task, method) in &keys {
        let rows: Vec<usize> = (0..tasks.len()).filter(|&i| tasks[i] == *task && methods[i] == *method).collect();
        // The mean is over the runs that ended; only where none has, over the unfinished ones'
        // records so far (the seeds cell says which).
        let (ended, unfinished_rows): (Vec<usize>, Vec<usize>) = rows.iter().partition(|&&i| !statuses[i].is_unfinished());
        let counted = if ended.is_empty() { &unfinished_rows } else { &ended };
        let cells: Vec<String> = columns.iter().map(|c| cell(&counted.iter().filter_map(|&i| c[i]).collect::<Vec<_>>(), options.resamples)).collect();
        let paper = match (task.parse::<Task>(), method.as_str()) {
            (Ok(t), "three-phase") => PAPER_THREE_PHASE.iter().find(|(pt, _)| *pt == t).map(|(_, v)| format!("{:.2} / {:.2} / {:.2} / {:.2}", v[0], v[1], v[2], v[3])),
            (Ok(Task::Microwave), m) => PAPER_BASELINES.iter().find(|(pm, _)| pm.name() == m).map(|(_, s)| s.to_string()),
            _ => None,
        };
        let row_backends = backends(runs.iter().filter(|r| Ok(r.spec.task) == task.parse::<Task>() && r.spec.method.name() == method));
        let physics = match row_backends.len() {
            0 => "–".to_string(),
            1 => row_backends.keys().next().unwrap().clone(),
            _ => format!("**MIXED**: {}", backend_counts(&row_backends)),
        };
        let unfinished: Vec<String> = runs
            .iter()
            .filter(|r| Ok(r.spec.task) == task.parse::<Task>() && r.spec.method.name() == method && r.manifest.status.is_unfinished())
            .map(|r| {
                // Its own records so far wherever the cells are not its alone: beside a mean over
                // ended runs, or pooled with other unfinished runs of other lengths.
                let so_far = match unfinished_rows.iter().find(|&&i| summary_seeds[i] == Some(r.spec.seed)) {
                    Some(&i) if !ended.is_empty() || unfinished_rows.len() > 1 => {
                        format!(" — so far {}", columns.iter().map(|c| c[i].map_or("–".to_string(), |v| format!("{v:.2}"))).collect::<Vec<_>>().join(" / "))
                    }
                    _ => String::new(),
                };
                format!("seed {} at {}/{}, {}{so_far}", r.spec.seed, r.episodes.len(), r.spec.run.schedule.total_episodes(), unfinished_state(r))
            })
            .collect();
        let planned = grid.map(|g| g.runs.iter().filter(|p| p.task.name() == task.as_str() && p.method == *method).count());
        let of_planned = |n: usize| planned.map_or(n.to_string(), |planned| format!("{n} of {planned}"));
        let mut seeds = if rows.is_empty() { format!("{} (not started)", of_planned(0)) } else { format!("{} ended", of_planned(ended.len())) };
        if !unfinished.is_empty() {
            let note = if ended.is_empty() { "**unfinished**, the cells are records so far" } else { "**unfinished, not in the mean**" };
            seeds += &format!(" ({note}: {})", unfinished.join("; "));
        }
        out += &format!("| {task} | {method} | {seeds} | {} | {} | {} | {} | {} | {physics} |
", cells[0], cells[1], cells[2], cells[3], paper.unwrap_or_else(|| "–".into()));
    }
    out += &critic_policy_section(runs);
    out += "
## Figures

";
    for (task, method, stem, critic_policy) in training {
        out += &format!("- {task}, {method}: [PNG](figures/{stem}.png), [SVG](figures/{stem}.svg)");
        if let Some(c) = critic_policy {
            out += &format!("; critics, entropy, α: [PNG](figures/{c}.png), [SVG](figures/{c}.svg)");
        }
        out += "\n";
    }
    for (task, stem) in comparisons {
        out += &format!("- {task}, the methods compared: [PNG](figures/{stem}.png), [SVG](figures/{stem}.svg)
");
    }
    out += "- final success, IQM with stratified-bootstrap intervals: [PNG](figures/final-success.png), [SVG](figures/final-success.svg)
";
    for (number, task, file, label) in snapshots {
        match file.as_ref().and_then(|f| f.file_name()) {
            Some(name) => out += &format!("- Figure {number} ({task}), frames of a successful episode: [PNG](figures/{}) — {label}\n", name.to_string_lossy()),
            None => out += &format!("- Figure {number} ({task}): {label}\n"),
        }
    }
    out += "
## Gaps

";
    if gaps.is_empty() {
        out += "None: every run folder has its files.
";
    }
    for g in gaps {
        out += &format!("- {g}
");
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_runaway_series_gets_a_log_axis_and_a_learning_one_a_clipped_linear_one() {
        let learning: Vec<f64> = (0..1000).map(|i| 60.0 + (i % 20) as f64).collect();
        assert_eq!(runaway_axis(&learning), YAxis::Robust);
        let diverging: Vec<f64> = (0..1000).map(|i| 30.0 * 1.02f64.powi(i / 2)).collect();
        assert_eq!(runaway_axis(&diverging), YAxis::Log);
        // Negative values have no place on a log axis, however wide the range.
        let through_zero: Vec<f64> = (0..1000).map(|i| -50.0 + 1e6 * i as f64).collect();
        assert_eq!(runaway_axis(&through_zero), YAxis::Robust);
    }

    #[test]
    fn a_mean_over_seeds_of_different_lengths_says_how_many_remain() {
        let series = |lengths: &[usize]| -> Vec<Vec<f64>> { lengths.iter().map(|&n| vec![1.0; n]).collect() };
        assert_eq!(SeedCount::of(&series(&[1400, 1400])).mean_label(), "mean of 2 seeds");
        // Two runs ended, two still early on (an unfinished seed must not pass for a whole one).
        assert_eq!(SeedCount::of(&series(&[1400, 1400, 33, 84])).mean_label(), "mean of 4 seeds (2 where the others end)");
        // A run with no updates yet is no seed of a loss curve.
        assert_eq!(SeedCount::of(&series(&[500, 0])).mean_label(), "1 seed");
    }

    #[test]
    fn a_success_curve_goes_on_to_its_longest_seed_over_the_seeds_that_reach_it() {
        // Two seeds of 400 episodes and one interrupted at 100: the curve is not cut at 100.
        let series = vec![vec![1.0; 400], vec![0.0; 400], vec![0.25; 100]];
        let band = mean_band(&series, 200, 400);
        assert_eq!(band.len(), 400);
        assert!((band[0].1 .0 - 1.25 / 3.0).abs() < 1e-12 && (band[99].1 .0 - 1.25 / 3.0).abs() < 1e-12, "{:?}", band[99]);
        // Past the short seed, the mean is over the two that reach there.
        assert_eq!(band[100].1 .0, 0.5);
        let (lo, hi) = (band[399].1 .1, band[399].1 .2);
        assert!(lo >= 0.0 && hi <= 1.0 && lo <= 0.5 && hi >= 0.5, "band ({lo}, {hi})");
        let mean_of_short_and_long = mean_band(&[vec![0.0; 10], vec![1.0; 20]], 100, 20);
        assert_eq!(mean_of_short_and_long[5].1 .0, 0.5);
        assert_eq!(mean_of_short_and_long[15].1, (1.0, 1.0, 1.0), "one seed left: its value, no band");
    }

    /// A title's font size, lines and widest line in a header of `width` × 50 px, as the header draws it.
    fn header_lines(title: &str, width: u32) -> (u32, Vec<String>, u32) {
        register_font();
        let mut svg = String::new();
        let header = SVGBackend::with_string(&mut svg, (width, 50)).into_drawing_area();
        let (size, lines) = header_title_lines(&header, title).unwrap();
        let style = ("sans-serif", size).into_text_style(&header);
        let widest = lines.iter().map(|l| header.estimate_text_size(l, &style).unwrap().0).max().unwrap();
        (size, lines, widest)
    }

    #[test]
    fn a_title_too_long_for_its_header_gets_a_smaller_font_then_more_lines() {
        let (short, lines, _) = header_lines("Paper Figure 8: slide cabinet", 600);
        assert_eq!((short, lines.len()), (22, 1), "a title that fits keeps the full size on one line");
        let (smaller, lines, widest) = header_lines("Paper Figure 7: hinge cabinet, three-phase (synthetic scripted demonstrations)", 700);
        assert!(smaller < 22 && lines.len() == 1 && widest <= 680, "{smaller} px, {lines:?}, {widest} px");
        // Session 46's Figure 6 title: on one line it ran past both edges even at 12 px.
        let long = "Paper Figure 6: top burner, three-phase (synthetic scripted demonstrations), MuJoCo 3.3.7, f32 — UNFINISHED: seed 1 at 525/1400, \
                    seed 2 at 341/1400, seed 3 at 1172/1400 (interrupted, no checkpoint here: reruns from its start); seed 4 at 12/1400 (running)";
        let (size, lines, widest) = header_lines(long, 1400);
        assert!(lines.len() >= 2, "{lines:?}");
        assert!(widest <= 1380, "every line fits across: {widest} px of 1380");
        assert!(lines.len() as u32 * title_line_height(size) <= 44, "and all of them down: {} lines at {size} px", lines.len());
        assert!(size >= 12, "in a readable size: {size} px");
        assert_eq!(lines.join(" "), long, "nothing of the title is dropped");
        let ends_phrase = |line: &str| line.ends_with([',', ';', ':']) || line.ends_with('—');
        assert!(lines[..lines.len() - 1].iter().all(|line| ends_phrase(line)), "lines end where phrases end: {lines:?}");
        // The header draws each line.
        let mut svg = String::new();
        {
            let header = SVGBackend::with_string(&mut svg, (1400, 50)).into_drawing_area();
            title_header(&header, long).unwrap();
        }
        let drawn: Vec<&str> = svg.split("<text").skip(1).filter_map(|e| Some(e.split_once('>')?.1.split_once("</text>")?.0.trim())).collect();
        assert_eq!(drawn, lines, "{svg}");
    }

    #[test]
    fn the_legend_goes_where_the_curves_are_not() {
        let flat_low: Vec<(f64, f64)> = (0..100).map(|i| (i as f64 / 100.0, 0.1)).collect();
        assert!(matches!(legend_position(&flat_low), SeriesLabelPosition::UpperRight), "an empty upper right keeps the legend");
        // A critic running away on a log axis: up the left edge, then along the top.
        let runaway: Vec<(f64, f64)> = (0..100).map(|i| (i as f64 / 100.0, (0.8 + i as f64 / 500.0).min(1.0))).chain((0..10).map(|i| (0.0, i as f64 / 10.0))).collect();
        assert!(matches!(legend_position(&runaway), SeriesLabelPosition::MiddleRight), "{:?}", legend_position(&runaway));
    }

    #[test]
    fn numbers_turn_scientific_from_1e5() {
        assert!(!needs_scientific_notation(90.0));
        assert!(!needs_scientific_notation(99_999.0));
        assert!(needs_scientific_notation(5.2e8));
        assert_eq!(q_cell(75.34), "75.3");
        assert_eq!(q_cell(127_651_791_048.5), "1.28e11");
        assert_eq!(q_cell(-3.0e6), "-3.00e6");
    }
}
