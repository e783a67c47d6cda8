//! Looking inside an unfinished run (`probe RUN_DIR`): from its checkpoint, what its critics
//! make of the demonstrations and of the agent's own transitions, how far its policy is from the
//! expert's actions, and what a mini-batch of its current phase holds. The questions to ask of a
//! run that does not learn a task: are the expert rows in the batches, do the critics value the
//! expert's actions above the policy's, does the policy imitate the demonstrations at all.
//!
//! Rows are drawn from the checkpoint's buffer with a fixed seed, so the same checkpoint gives
//! the same numbers. Nothing is written; the run folder is only read.
//!
//! Not for: training (see `crate::run`) or a policy's success on fresh seeds (see
//! `crate::evaluate`).

use std::path::Path;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::agent::Sac;
use crate::buffer::{Batch, Mixing};
use crate::stats::mean;

/// Rows drawn from each store unless told otherwise.
pub const DEFAULT_ROWS: usize = 2048;

/// What the critics and the policy make of one set of rows.
#[derive(Debug, Clone, PartialEq)]
pub struct RowStats {
    pub rows: usize,
    /// Mean of min(Q1, Q2)(s, a) over the rows' own actions.
    pub q_data: f64,
    /// Mean of min(Q1, Q2)(s, π(s)), π the deterministic policy.
    pub q_policy: f64,
    /// Share of rows where the data's action is valued above the policy's.
    pub data_above_policy: f64,
    /// Root mean square of π(s) − a over rows and action dimensions (actions lie in [−1, 1]).
    pub action_rms: f64,
    /// The policy's entropy at the rows' states, −mean log π(a|s) with a ~ π(·|s), nats.
    pub entropy: f64,
    pub mean_reward: f64,
    /// Share of rows that ended their episode (reward-bearing terminations).
    pub terminal: f64,
}

/// What `probe` found.
#[derive(Debug, Clone, PartialEq)]
pub struct Probe {
    pub label: String,
    pub next_episode: usize,
    pub env_steps: usize,
    pub updates: usize,
    pub phase: usize,
    pub expert_ratio: f64,
    pub expert_transitions: usize,
    pub agent_transitions: usize,
    pub mixing: Mixing,
    pub batch_size: usize,
    pub batch_expert_rows: usize,
    pub act_size: usize,
    pub alpha: f64,
    pub expert: Option<RowStats>,
    pub agent: Option<RowStats>,
}

/// Reads the run's configuration and checkpoint and measures `rows` rows of each store.
pub fn probe_run(run_dir: &Path, rows: usize) -> anyhow::Result<Probe> {
    anyhow::ensure!(rows > 0, "--rows must be at least 1");
    let spec = crate::sweep::read_config(run_dir)?;
    let crate::run::TrainState { agent: saved, buffer, next_episode, env_steps, updates, .. } = crate::sweep::read_checkpoint(run_dir)?;
    let buffer = &buffer;
    let mut agent = Sac::new(buffer.obs_size(), buffer.act_size(), spec.run.sac.clone(), spec.run.seed)?;
    agent.restore(saved)?;
    let schedule = &spec.run.schedule;
    let phase = schedule.phase_of(next_episode).unwrap_or(schedule.phases.len().saturating_sub(1));
    let expert_ratio = schedule.phases.get(phase).map_or(0.0, |p| p.expert_ratio);
    let mut rng = ChaCha8Rng::seed_from_u64(0x009e_0be5);
    let batch_size = spec.run.sac.batch_size;
    let batch_expert_rows = if buffer.can_sample(batch_size, expert_ratio) { buffer.sample(batch_size, expert_ratio, &mut rng)?.demonstration_rows } else { 0 };
    let measure = |ratio: f64, rng: &mut ChaCha8Rng| -> anyhow::Result<Option<RowStats>> {
        if !buffer.can_sample(rows, ratio) {
            return Ok(None);
        }
        let batch = buffer.sample(rows, ratio, rng)?;
        Ok(Some(row_stats(&agent, &batch, buffer.obs_size(), buffer.act_size(), rng)?))
    };
    let expert = if buffer.expert_len() > 0 { measure(1.0, &mut rng)? } else { None };
    let agent_rows = if buffer.agent_len() > 0 && buffer.mixing() == Mixing::Split { measure(0.0, &mut rng)? } else { None };
    Ok(Probe {
        label: spec.label(),
        next_episode,
        env_steps,
        updates,
        phase,
        expert_ratio,
        expert_transitions: buffer.expert_len(),
        agent_transitions: buffer.agent_len(),
        mixing: buffer.mixing(),
        batch_size,
        batch_expert_rows,
        act_size: buffer.act_size(),
        alpha: agent.alpha(),
        expert,
        agent: agent_rows,
    })
}

fn row_stats(agent: &Sac, batch: &Batch, obs_size: usize, act_size: usize, rng: &mut ChaCha8Rng) -> anyhow::Result<RowStats> {
    let mut policy_actions = Vec::with_capacity(batch.size * act_size);
    for row in batch.observations.chunks_exact(obs_size) {
        let obs: Vec<f64> = row.iter().map(|&x| f64::from(x)).collect();
        policy_actions.extend(agent.act_deterministic(&obs)?.into_iter().map(|x| x as f32));
    }
    let q_data = agent.min_q(&batch.observations, &batch.actions)?;
    let q_policy = agent.min_q(&batch.observations, &policy_actions)?;
    let as_f64 = |v: &[f32]| v.iter().map(|&x| f64::from(x)).collect::<Vec<f64>>();
    let squared: Vec<f64> = batch.actions.iter().zip(&policy_actions).map(|(&a, &p)| f64::from(p - a).powi(2)).collect();
    Ok(RowStats {
        rows: batch.size,
        q_data: mean(&as_f64(&q_data)),
        q_policy: mean(&as_f64(&q_policy)),
        data_above_policy: q_data.iter().zip(&q_policy).filter(|(d, p)| d > p).count() as f64 / batch.size as f64,
        action_rms: mean(&squared).sqrt(),
        entropy: mean(&as_f64(&agent.sampled_neg_log_prob(&batch.observations, rng)?)),
        mean_reward: mean(&as_f64(&batch.rewards)),
        terminal: batch.masks.iter().filter(|&&m| m == 0.0).count() as f64 / batch.size as f64,
    })
}

/// A line of the report: its name and how a store's statistics show in it.
type StatLine = (&'static str, fn(&RowStats) -> String);

/// The report `probe` prints.
pub fn format_probe(p: &Probe) -> String {
    let mut out = format!(
        "{}: its checkpoint after episode {} ({} env steps, {} updates), phase {} (expert ratio {})\n",
        p.label,
        p.next_episode,
        p.env_steps,
        p.updates,
        p.phase + 1,
        p.expert_ratio
    );
    out += &format!("  buffer: {} demonstration transitions, {} of the agent's ({:?} mixing); α = {}\n", p.expert_transitions, p.agent_transitions, p.mixing, p.alpha);
    out += &format!("  a mini-batch of this phase: {} of {} rows from the demonstrations\n", p.batch_expert_rows, p.batch_size);
    let column = |s: &Option<RowStats>, f: fn(&RowStats) -> String| s.as_ref().map_or("–".to_string(), f);
    out += &format!("  {:<44} {:>16} {:>16}\n", "rows drawn from", "demonstrations", "the agent's own");
    let lines: [StatLine; 8] = [
        ("rows", |s| s.rows.to_string()),
        ("mean min Q(s, a), the rows' own actions", |s| format!("{:.3}", s.q_data)),
        ("mean min Q(s, π(s)), the policy's action", |s| format!("{:.3}", s.q_policy)),
        ("rows where Q(s, a) > Q(s, π(s))", |s| format!("{:.1} %", 100.0 * s.data_above_policy)),
        ("RMS of π(s) − a per action dimension", |s| format!("{:.3}", s.action_rms)),
        ("policy entropy −mean log π(a|s), nats", |s| format!("{:.2}", s.entropy)),
        ("mean reward", |s| format!("{:.4}", s.mean_reward)),
        ("rows that ended an episode", |s| format!("{:.2} %", 100.0 * s.terminal)),
    ];
    for (name, f) in lines {
        out += &format!("  {name:<44} {:>16} {:>16}\n", column(&p.expert, f), column(&p.agent, f));
    }
    out += &format!("  (uniform actions on [−1, 1]^{}: an entropy of {:.2} nats, the most a policy can have)\n", p.act_size, p.act_size as f64 * std::f64::consts::LN_2);
    if p.mixing != Mixing::Split {
        out += "  (the paper-code mixing draws the agent's rows from the whole buffer, so they are not shown apart)\n";
    }
    out
}
