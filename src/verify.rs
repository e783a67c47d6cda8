//! Rerunning a run folder's first episodes to check its records (`verify RUN_DIR`): a run of
//! the folder's own `config.json` with its schedule cut after N episodes, in memory, whose
//! records are compared value for value, bit for bit, with the folder's tables.
//!
//! Training is deterministic by construction, and no record of the first N episodes depends on
//! what comes after them (a phase's ratio is fixed per episode, evaluations come every k
//! episodes), so the cut run's records are a prefix of the whole run's: its episodes (all
//! columns but `wall_seconds`, a time), its evaluations, and its updates — the full table
//! where the folder has one, else the smoothed, thinned `updates-smoothed` table that committed
//! results keep, made again from the rerun's updates with the table's own EMA factor and stride.
//! The demonstrations' content hash is compared with the manifest's too.
//!
//! A different MuJoCo release or precision cannot give the same numbers, nor can products that
//! oneDNN computes with another kernel (another vector-unit family sums them in another order;
//! the manifest names the kernel), so those are refused (with what to build instead or where to
//! run it). Allowed and said: a different commit (the check then tells whether the training
//! arithmetic is unchanged between the two), and the same `brg:` kernel on a CPU with other
//! extensions (`brg:avx512_core` on an AVX-512 CPU with or without BF16: the code is generated
//! for the instruction set its name carries; see [`crate::onednn::same_kernel_code`]).
//!
//! Not for: a run's policy on fresh seeds (see `crate::evaluate`), or resuming a run (see
//! `crate::sweep`).

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use polars::prelude::*;

use crate::demos::source::Cache;
use crate::env::kitchen::{KitchenEnv, KitchenModel};
use crate::metrics::{read_parquet, read_table, records_frame};
use crate::run::{train, MemorySink, RunOutcome};
use crate::schedule::Phase;
use crate::sweep::{self, EPISODE_COLUMNS, EVALUATION_COLUMNS, UPDATE_COLUMNS};

/// Episodes rerun unless told otherwise: past the paper configuration's warm-up (64,000
/// transitions; the first update of vanilla SAC is in episode 128), so updates are compared too.
pub const DEFAULT_EPISODES: usize = 150;

/// Columns that hold times, not results.
const TIMES: [&str; 1] = ["wall_seconds"];

/// One table's comparison.
#[derive(Debug, Clone, PartialEq)]
pub struct TableCheck {
    pub table: String,
    pub rows: usize,
    pub columns: usize,
    /// How the table was compared, when not as is.
    pub how: Option<String>,
    /// The first differing value and how many differ; `None`: identical.
    pub difference: Option<String>,
}

/// What `verify` found.
#[derive(Debug, Clone, PartialEq)]
pub struct Verification {
    pub run_dir: PathBuf,
    pub label: String,
    pub episodes: usize,
    pub recorded_episodes: usize,
    pub recorded_commit: String,
    /// Updates the rerun made.
    pub updates: usize,
    pub notes: Vec<String>,
    pub tables: Vec<TableCheck>,
    pub seconds: f64,
}

impl Verification {
    pub fn reproduced(&self) -> bool {
        self.tables.iter().all(|t| t.difference.is_none())
    }
}

/// Reruns the first `episodes` episodes of the run in `run_dir` (all it has, if fewer) and
/// compares the records.
pub fn verify_run(run_dir: &Path, episodes: usize, cache: &Cache) -> anyhow::Result<Verification> {
    anyhow::ensure!(episodes > 0, "--episodes must be at least 1");
    let started = Instant::now();
    let spec = sweep::read_config(run_dir)?;
    let manifest = sweep::read_manifest(run_dir).ok_or_else(|| anyhow::anyhow!("{}: no readable manifest.json: expected a run folder", run_dir.display()))?;
    let here = crate::sim::library_version_string();
    anyhow::ensure!(
        manifest.mujoco_version == here,
        "{}: recorded on MuJoCo {}, and this binary simulates with MuJoCo {here}, so its physics differ after the first contact; \
         build the one it was made with (MuJoCo 3.3.7: `scripts/setup.sh --mujoco 3.3.7` and `cargo run --release --features mujoco-3 -- verify …`)",
        run_dir.display(),
        manifest.mujoco_version
    );
    let precision = spec.run.sac.precision.effective().name();
    anyhow::ensure!(
        manifest.precision.is_empty() || manifest.precision == precision,
        "{}: recorded with {} matrix products, and on this CPU its configuration runs {precision}: the numbers cannot match",
        run_dir.display(),
        manifest.precision
    );
    let kernel = sweep::kernel_here(&spec);
    let recorded_kernel = manifest.product_kernel.split(sweep::KERNEL_THEN).next().unwrap_or_default();
    anyhow::ensure!(
        recorded_kernel.is_empty() || crate::onednn::same_kernel_code(recorded_kernel, &kernel),
        "{}: recorded on a CPU where oneDNN's products ran in `{}`, and on this one they run in `{kernel}`: other vector units sum \
         the products in another order, so the records cannot match bit for bit; verify it on a CPU like the one that made it",
        run_dir.display(),
        recorded_kernel
    );
    let recorded_episodes = read_table(run_dir, "episodes").map_err(|e| anyhow::anyhow!("{}: {e}", run_dir.display()))?;
    anyhow::ensure!(recorded_episodes.height() > 0, "{}: the run has no episode records yet", run_dir.display());
    let episodes = episodes.min(recorded_episodes.height());

    let mut notes = Vec::new();
    if !recorded_kernel.is_empty() && recorded_kernel != kernel {
        notes.push(format!(
            "recorded where oneDNN's products ran in `{recorded_kernel}`, rerun in `{kernel}`: the same kernel code on a CPU with other extensions"
        ));
    }
    let this_commit = sweep::git_commit();
    if manifest.git_commit != this_commit {
        notes.push(format!(
            "recorded at commit {}, rerun at {}: the records match only if the training arithmetic is the same in both",
            short(&manifest.git_commit),
            short(&this_commit)
        ));
    }
    if !manifest.earlier_commits.is_empty() {
        let earlier: Vec<&str> = manifest.earlier_commits.iter().map(|c| short(c)).collect();
        notes.push(format!("the run was resumed across commits (earlier: {})", earlier.join(", ")));
    }

    let model = Arc::new(KitchenModel::load_default(spec.env.gravity)?);
    let model_hash = sweep::model_hash(model.model_dir());
    if !manifest.model_hash.is_empty() && manifest.model_hash != model_hash {
        notes.push(format!("the kitchen model's files differ from the run's (hash {} here, {} recorded)", short(&model_hash), short(&manifest.model_hash)));
    }
    let demos = spec.demos.as_ref().map(|source| source.load(&model, &spec.env, spec.task, cache)).transpose()?;
    let mut tables = Vec::new();
    if let (Some(set), Some(recorded)) = (&demos, &manifest.demonstrations) {
        let hash = set.content_hash();
        tables.push(TableCheck {
            table: "demonstrations".into(),
            rows: set.episodes().len(),
            columns: 1,
            how: Some("their content hash".into()),
            difference: (hash != recorded.content_hash).then(|| format!("content hash {} here, {} recorded", short(&hash), short(&recorded.content_hash))),
        });
    }

    let mut run = spec.run.clone();
    run.schedule.phases = cut_after(&run.schedule.phases, episodes);
    let mut env = KitchenEnv::with_model(model.clone(), spec.env.clone())?;
    let mut eval_env = KitchenEnv::with_model(model, spec.env.clone())?;
    let transitions: Vec<_> = demos.as_ref().map(|set| set.transitions(spec.env.observation).collect()).unwrap_or_default();
    let mut sink = MemorySink::default();
    let outcome = train(&mut env, &mut eval_env, &transitions, &run, &mut sink)?;
    if let RunOutcome::Diverged { episode, update } = outcome {
        notes.push(format!("the rerun diverged at update {update} (episode {episode})"));
    }

    let rerun = records_frame(&sink.episodes, &EPISODE_COLUMNS)?;
    tables.push(compare_prefix("episodes", &recorded_episodes, &rerun, None));
    let rerun = records_frame(&sink.evaluations, &EVALUATION_COLUMNS)?;
    match read_table(run_dir, "evaluations") {
        Ok(recorded) => tables.push(compare_prefix("evaluations", &recorded, &rerun, None)),
        Err(_) if rerun.height() == 0 => {}
        Err(e) => tables.push(missing("evaluations", &rerun, &e.to_string())),
    }
    let rerun = records_frame(&sink.updates, &UPDATE_COLUMNS)?;
    match read_table(run_dir, "updates") {
        Ok(recorded) => tables.push(compare_prefix("updates", &recorded, &rerun, None)),
        Err(_) => match read_parquet(&run_dir.join("updates-smoothed.parquet")) {
            Ok(recorded) => tables.push(compare_smoothed(&recorded, &sink)?),
            Err(_) if rerun.height() == 0 => {}
            Err(e) => tables.push(missing("updates", &rerun, &format!("neither updates nor updates-smoothed: {e}"))),
        },
    }
    Ok(Verification {
        run_dir: run_dir.to_path_buf(),
        label: spec.label(),
        episodes,
        recorded_episodes: recorded_episodes.height(),
        recorded_commit: manifest.git_commit,
        updates: sink.updates.len(),
        notes,
        tables,
        seconds: started.elapsed().as_secs_f64(),
    })
}

/// The phases of the first `episodes` episodes, the last one cut short.
fn cut_after(phases: &[Phase], episodes: usize) -> Vec<Phase> {
    let mut left = episodes;
    let mut out = Vec::new();
    for phase in phases {
        if left == 0 {
            break;
        }
        let taken = phase.episodes.min(left);
        out.push(Phase { episodes: taken, ..phase.clone() });
        left -= taken;
    }
    out
}

fn short(commit: &str) -> &str {
    commit.get(..7).unwrap_or(commit)
}

fn missing(table: &str, rerun: &DataFrame, why: &str) -> TableCheck {
    TableCheck { table: table.into(), rows: rerun.height(), columns: rerun.width(), how: None, difference: Some(format!("the run folder has no such table ({why})")) }
}

/// Compares the rerun's rows with the recorded table's first rows, column by column (the
/// rerun's columns but times), each value as f64 bits.
fn compare_prefix(table: &str, recorded: &DataFrame, rerun: &DataFrame, how: Option<String>) -> TableCheck {
    let (columns, absent): (Vec<String>, Vec<String>) = rerun
        .get_column_names()
        .into_iter()
        .map(|c| c.to_string())
        .filter(|c| !TIMES.contains(&c.as_str()))
        .partition(|c| recorded.column(c).is_ok());
    // A table written before a column was kept: the columns it has are compared, and the
    // report says which it lacks.
    let how = match (how, absent.is_empty()) {
        (how, true) => how,
        (None, false) => Some(format!("not in the recorded table, not compared: {}", absent.join(", "))),
        (Some(how), false) => Some(format!("{how}; not in the recorded table, not compared: {}", absent.join(", "))),
    };
    let mut check = TableCheck { table: table.into(), rows: rerun.height(), columns: columns.len(), how, difference: None };
    if recorded.height() < rerun.height() {
        check.difference = Some(format!("the rerun made {} rows, the run folder has {}", rerun.height(), recorded.height()));
        return check;
    }
    let key = columns.first().cloned().unwrap_or_default();
    let values = |frame: &DataFrame, name: &str| -> Result<Vec<Option<f64>>, String> {
        let column = frame.column(name).map_err(|_| format!("the run folder's table has no column {name}"))?;
        let column = column.cast(&DataType::Float64).map_err(|e| format!("column {name}: {e}"))?;
        Ok(column.f64().map_err(|e| e.to_string())?.iter().take(rerun.height()).collect())
    };
    let keys = values(rerun, &key).unwrap_or_default();
    let (mut first, mut differing) = (None, 0usize);
    for name in &columns {
        let (a, b) = match (values(recorded, name), values(rerun, name)) {
            (Ok(a), Ok(b)) => (a, b),
            (Err(why), _) | (_, Err(why)) => {
                check.difference = Some(why);
                return check;
            }
        };
        for (row, (a, b)) in a.iter().zip(&b).enumerate() {
            let same = match (a, b) {
                (Some(a), Some(b)) => a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan()),
                (None, None) => true,
                _ => false,
            };
            if !same {
                differing += 1;
                if first.is_none() {
                    let key_value = keys.get(row).copied().flatten().map_or("?".to_string(), |k| k.to_string());
                    first = Some(format!("row {row} ({key} {key_value}), {name}: recorded {}, rerun {}", show(*a), show(*b)));
                }
            }
        }
    }
    if let Some(first) = first {
        check.difference = Some(format!("{first}; {differing} value(s) differ in all"));
    }
    check
}

fn show(value: Option<f64>) -> String {
    value.map_or("null".into(), |v| format!("{v:?}"))
}

/// The recorded `updates-smoothed` table against the rerun's updates smoothed and thinned the
/// way the table says it was made (its `ema_alpha` and `stride` columns).
fn compare_smoothed(recorded: &DataFrame, sink: &MemorySink) -> anyhow::Result<TableCheck> {
    let first = |name: &str| -> anyhow::Result<f64> {
        let column = recorded.column(name).map_err(|_| anyhow::anyhow!("updates-smoothed.parquet has no column {name}"))?.cast(&DataType::Float64)?;
        Ok(column.f64()?.get(0).unwrap_or(f64::NAN))
    };
    let (alpha, stride) = if recorded.height() == 0 { (0.3, 1) } else { (first("ema_alpha")?, first("stride")? as usize) };
    let updates: Vec<_> = sink.updates.iter().map(|u| crate::figures::UpdateRow::from_info(u.update, u.episode, &u.info)).collect();
    let rerun = crate::figures::smoothed_updates_frame(&crate::figures::smooth_updates(&updates, alpha, stride.max(1)), alpha, stride.max(1))?;
    Ok(compare_prefix("updates-smoothed", recorded, &rerun, Some(format!("{} updates, smoothed and thinned as the table was: EMA α = {alpha}, a row per {stride} update(s)", sink.updates.len()))))
}

/// The report `verify` prints.
pub fn format_verification(v: &Verification) -> String {
    let mut out = format!(
        "{}: its first {} of {} recorded episodes, rerun from its config.json in {:.0} s\n",
        v.label, v.episodes, v.recorded_episodes, v.seconds
    );
    for note in &v.notes {
        out.push_str(&format!("  note: {note}\n"));
    }
    for t in &v.tables {
        let verdict = match &t.difference {
            None => "identical".to_string(),
            Some(d) => format!("DIFFERENT: {d}"),
        };
        out.push_str(&format!("  {:<18} {:>8} rows × {} columns: {verdict}", t.table, t.rows, t.columns));
        if let Some(how) = &t.how {
            out.push_str(&format!(" ({how})"));
        }
        if t.table == "episodes" {
            out.push_str(" (wall_seconds, a time, not compared)");
        }
        out.push('\n');
    }
    if v.updates == 0 {
        out.push_str("  no update happened in these episodes (the warm-up); ask for more with --episodes\n");
    }
    out.push_str(if v.reproduced() { "reproduced: every compared value is equal, bit for bit\n" } else { "NOT reproduced\n" });
    out
}
