//! Evaluating a run's saved policy (`evaluate RUN_DIR`): the deterministic actor on fresh
//! seeds, each episode on the run's own environment configuration (its `config.json`), with
//! the success rate and the mean return and their 95 % bootstrap intervals.
//!
//! Seeds: training resets its first episode on the run's seed, and the evaluations during
//! training on `seed + 1,000,003 + i` ([`crate::run::evaluation_seed`]); by default this
//! evaluates on [`FRESH_SEEDS`]` + i`, which neither uses. Given the training evaluations' seeds,
//! it reproduces their numbers exactly (same code, same precision).
//!
//! Writes the table `<out>` (one row per episode: seed, return, success, length) and
//! `<out>-summary` (success rate and mean return, each with its interval), each as CSV and
//! Parquet.
//!
//! Not for: training or the evaluations inside it (see `crate::run`).

use std::path::{Path, PathBuf};
use std::sync::Arc;

use rayon::prelude::*;
use serde::Serialize;

use crate::env::kitchen::{KitchenEnv, KitchenModel};
use crate::env::Environment;
use crate::metrics::{records_frame, write_table};
use crate::policy::Policy;
use crate::run::{evaluation_episode, EvaluationEpisode};
use crate::stats::bootstrap_mean_ci;

/// The first of the default evaluation seeds.
pub const FRESH_SEEDS: u64 = 2_000_000_000;
/// Bootstrap resamples of the intervals.
const RESAMPLES: usize = 10_000;

/// What `evaluate` found.
#[derive(Debug, Clone, PartialEq)]
pub struct PolicyEvaluation {
    pub run_dir: PathBuf,
    pub label: String,
    pub after_episode: usize,
    pub episodes: Vec<EvaluationEpisode>,
    pub success_rate: Statistic,
    pub mean_return: Statistic,
}

/// A mean and its 95 % percentile-bootstrap interval.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Statistic {
    pub mean: f64,
    pub low: f64,
    pub high: f64,
}

impl Statistic {
    fn of(values: &[f64]) -> Statistic {
        let mean = values.iter().sum::<f64>() / values.len().max(1) as f64;
        let (low, high) = bootstrap_mean_ci(values, RESAMPLES, 0.95, 0);
        Statistic { mean, low, high }
    }
}

/// Reads the run's configuration and its saved policy, then plays one episode per seed (the
/// episodes in parallel on the current rayon pool; the result does not depend on the threads).
pub fn evaluate_run(run_dir: &Path, seeds: &[u64]) -> anyhow::Result<PolicyEvaluation> {
    anyhow::ensure!(!seeds.is_empty(), "no seeds to evaluate on");
    let spec = crate::sweep::read_config(run_dir)?;
    let policy = Policy::load(run_dir)?;
    if let Some(reason) = policy.precision_differs_here() {
        anyhow::bail!("{}: {reason}, which does not reproduce the run's own evaluations; evaluate it on a CPU with AMX-BF16", run_dir.display());
    }
    let model = Arc::new(KitchenModel::load_default(spec.env.gravity)?);
    let probe = KitchenEnv::with_model(model.clone(), spec.env.clone())?;
    policy.check_sizes(probe.observation_size(), probe.action_size()).map_err(|e| anyhow::anyhow!("{}: {e}", run_dir.display()))?;
    drop(probe);
    // Each worker acts through a policy of its own: one acting trace per thread.
    let episodes = seeds
        .par_iter()
        .map_init(
            || -> anyhow::Result<(Policy, KitchenEnv)> { Ok((Policy::load(run_dir)?, KitchenEnv::with_model(model.clone(), spec.env.clone())?)) },
            |state, &seed| -> anyhow::Result<EvaluationEpisode> {
                let (policy, env) = state.as_mut().map_err(|e| anyhow::anyhow!("{e:#}"))?;
                Ok(evaluation_episode(&mut |obs| policy.act(obs), env, seed)?)
            },
        )
        .collect::<anyhow::Result<Vec<_>>>()?;
    let successes: Vec<f64> = episodes.iter().map(|e| f64::from(u8::from(e.success))).collect();
    let returns: Vec<f64> = episodes.iter().map(|e| e.episode_return).collect();
    Ok(PolicyEvaluation {
        run_dir: run_dir.to_path_buf(),
        label: format!("{} / {} / seed {}", spec.task, spec.method.name(), spec.seed),
        after_episode: policy.card.after_episode,
        success_rate: Statistic::of(&successes),
        mean_return: Statistic::of(&returns),
        episodes,
    })
}

#[derive(Serialize)]
struct EpisodeRow {
    seed: u64,
    episode_return: f64,
    success: bool,
    length: usize,
}

#[derive(Serialize)]
struct SummaryRow {
    statistic: &'static str,
    mean: f64,
    ci_low: f64,
    ci_high: f64,
    episodes: usize,
    after_episode: usize,
}

/// Writes the tables `<out>` and `<out>-summary` (CSV and Parquet, each atomically); returns
/// the CSV files' paths.
pub fn write_evaluation(evaluation: &PolicyEvaluation, out: &Path) -> anyhow::Result<[PathBuf; 2]> {
    let stem = out.file_stem().map(|s| s.to_string_lossy().into_owned()).ok_or_else(|| anyhow::anyhow!("{}: expected a file path", out.display()))?;
    let dir = out.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir).map_err(|e| anyhow::anyhow!("{}: {e}", dir.display()))?;
    let rows: Vec<EpisodeRow> =
        evaluation.episodes.iter().map(|e| EpisodeRow { seed: e.seed, episode_return: e.episode_return, success: e.success, length: e.length }).collect();
    write_table(&mut records_frame(&rows, &["seed", "episode_return", "success", "length"])?, dir, &stem)?;
    let n = evaluation.episodes.len();
    let summary = [("success_rate", evaluation.success_rate), ("mean_return", evaluation.mean_return)]
        .map(|(statistic, s)| SummaryRow { statistic, mean: s.mean, ci_low: s.low, ci_high: s.high, episodes: n, after_episode: evaluation.after_episode });
    write_table(&mut records_frame(&summary, &["statistic", "mean", "ci_low", "ci_high", "episodes", "after_episode"])?, dir, &format!("{stem}-summary"))?;
    Ok([dir.join(format!("{stem}.csv")), dir.join(format!("{stem}-summary.csv"))])
}

/// The lines `evaluate` prints.
pub fn format_evaluation(evaluation: &PolicyEvaluation) -> String {
    let n = evaluation.episodes.len();
    let (s, r) = (evaluation.success_rate, evaluation.mean_return);
    format!(
        "{}: the policy saved after episode {}, {n} episodes on {}\n  success rate {:.3}  (95 % bootstrap interval {:.3} – {:.3})\n  mean return  {:.3}  (95 % bootstrap interval {:.3} – {:.3})\n",
        evaluation.label,
        evaluation.after_episode,
        crate::sim::backend(),
        s.mean,
        s.low,
        s.high,
        r.mean,
        r.low,
        r.high
    )
}
