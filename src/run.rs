//! One training run: one method (a schedule of expert ratios), one environment, one seed.
//! The whole algorithm, top to bottom, in [`train`].
//!
//! It emits one [`EpisodeRecord`] per training episode, one [`UpdateRecord`] per gradient step
//! and one [`EvaluationRecord`] per evaluation to a [`Sink`]; the harness writes those to files.
//!
//! Not for: files, grids of runs or parallelism (the harness), or the update's mathematics
//! (see `crate::agent`).

use std::time::Instant;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::agent::{Sac, SacConfig, SacState, UpdateInfo};
use crate::buffer::{Mixing, ReplayBuffer, Transition};
use crate::env::{EnvError, Environment, NumpyRng};
use crate::schedule::Schedule;

/// Everything a run needs besides the environment and the demonstrations.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunConfig {
    pub sac: SacConfig,
    pub schedule: Schedule,
    pub mixing: Mixing,
    /// Uniformly random actions for this many first env steps (0: the policy acts from the start).
    pub random_steps: usize,
    /// Evaluate the deterministic policy after every this many training episodes (0: never).
    pub evaluate_every: usize,
    pub evaluation_episodes: usize,
    pub seed: u64,
}

/// One training episode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeRecord {
    pub episode: usize,
    pub episode_return: f64,
    pub success: bool,
    pub length: usize,
    pub phase: usize,
    pub expert_ratio: f64,
    /// Env steps since the start of the run, this episode's included.
    pub env_steps: usize,
    pub updates: usize,
    pub wall_seconds: f64,
}

/// One gradient step: where it happened and what it measured.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct UpdateRecord {
    pub update: usize,
    pub episode: usize,
    pub env_steps: usize,
    #[serde(flatten)]
    pub info: UpdateInfo,
}

/// One evaluation of the deterministic policy, separate from training episodes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvaluationRecord {
    /// Training episodes completed before this evaluation.
    pub after_episode: usize,
    pub env_steps: usize,
    pub episodes: usize,
    pub mean_return: f64,
    pub success_rate: f64,
}

/// Where records go.
pub trait Sink {
    fn episode(&mut self, record: &EpisodeRecord);
    fn update(&mut self, record: &UpdateRecord);
    fn evaluation(&mut self, record: &EvaluationRecord);
    /// The run's last word: done, or diverged and where.
    fn finished(&mut self, outcome: &RunOutcome);
    /// Whether to be handed a checkpoint once `episodes_done` episodes are done (never, unless
    /// a sink asks).
    fn wants_checkpoint(&self, _episodes_done: usize) -> bool {
        false
    }
    /// A checkpoint between two episodes: with the records so far, all a run needs to go on.
    fn checkpoint(&mut self, _checkpoint: &Checkpoint<'_>) {}
    /// The agent to keep, handed over with each checkpoint and once more when the run is done
    /// (`final_policy`); a sink saves it or not.
    fn policy(&mut self, _agent: &Sac, _point: PolicyPoint) {}
    /// Asked after every episode: stop here (a signal came)? The run then writes a checkpoint
    /// and ends [`RunOutcome::Interrupted`], to be resumed later.
    fn should_stop(&self) -> bool {
        false
    }
}

/// When a policy is handed to [`Sink::policy`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PolicyPoint {
    pub episodes_done: usize,
    pub env_steps: usize,
    /// The run is done: this is the trained policy.
    pub final_policy: bool,
}

/// Where a run stands between two episodes, borrowed for writing (see [`TrainState`]).
#[derive(Serialize)]
pub struct Checkpoint<'a> {
    pub next_episode: usize,
    pub env_steps: usize,
    pub updates: usize,
    pub wall_seconds: f64,
    pub agent: SacState,
    pub buffer: &'a ReplayBuffer,
    pub sampling_rng: &'a ChaCha8Rng,
    pub env_rng: NumpyRng,
}

/// A [`Checkpoint`] read back: [`train_from`] continues from it exactly as the run would have
/// gone on (the records equal those of a run never interrupted).
#[derive(Debug, Clone, Deserialize)]
pub struct TrainState {
    pub next_episode: usize,
    pub env_steps: usize,
    pub updates: usize,
    pub wall_seconds: f64,
    pub agent: SacState,
    pub buffer: ReplayBuffer,
    pub sampling_rng: ChaCha8Rng,
    pub env_rng: NumpyRng,
}

/// Keeps every record in memory (tests, small runs).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct MemorySink {
    pub episodes: Vec<EpisodeRecord>,
    pub updates: Vec<UpdateRecord>,
    pub evaluations: Vec<EvaluationRecord>,
    pub outcome: Option<RunOutcome>,
}

impl Sink for MemorySink {
    fn episode(&mut self, record: &EpisodeRecord) {
        self.episodes.push(record.clone());
    }
    fn update(&mut self, record: &UpdateRecord) {
        self.updates.push(record.clone());
    }
    fn evaluation(&mut self, record: &EvaluationRecord) {
        self.evaluations.push(record.clone());
    }
    fn finished(&mut self, outcome: &RunOutcome) {
        self.outcome = Some(outcome.clone());
    }
}

/// How a run ended.
#[derive(Debug, Clone, PartialEq)]
pub enum RunOutcome {
    Done { episodes: usize, env_steps: usize, updates: usize },
    /// An update produced a non-finite value; the run stopped there (that update is recorded).
    Diverged { episode: usize, update: usize },
    /// Stopped between two episodes when its sink asked ([`Sink::should_stop`]), after a
    /// checkpoint of that point: resuming from it continues as if never stopped.
    Interrupted { next_episode: usize },
}

#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error("invalid run configuration: {0}")]
    Config(String),
    #[error(transparent)]
    Env(#[from] EnvError),
    #[error(transparent)]
    Buffer(#[from] crate::buffer::BufferError),
    #[error("candle: {0}")]
    Tensor(#[from] candle_core::Error),
}

/// The stages of a training step whose time [`Profile`] adds up.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stage {
    /// The environment's step (MuJoCo and the wrapper around it).
    Physics,
    /// Gradient updates (critics, actor, α, target).
    Updates,
    /// Drawing mini-batches from the replay buffer.
    Sampling,
    /// The policy choosing the next action.
    Acting,
    /// Storing the transition and handing records to the sink.
    Records,
}

impl Stage {
    pub const ALL: [Stage; 5] = [Stage::Physics, Stage::Updates, Stage::Sampling, Stage::Acting, Stage::Records];

    pub fn name(self) -> &'static str {
        match self {
            Stage::Physics => "physics",
            Stage::Updates => "updates",
            Stage::Sampling => "buffer sampling",
            Stage::Acting => "acting",
            Stage::Records => "records",
        }
    }
}

/// Where a run's time goes, stage by stage (`bench train`). Disabled, it reads no clock.
#[derive(Debug, Clone, Default)]
pub struct Profile {
    enabled: bool,
    seconds: [f64; 5],
}

impl Profile {
    /// A profile that measures.
    pub fn enabled() -> Profile {
        Profile { enabled: true, seconds: [0.0; 5] }
    }

    /// Seconds spent in `stage` so far.
    pub fn seconds(&self, stage: Stage) -> f64 {
        self.seconds[stage as usize]
    }

    fn time<T>(&mut self, stage: Stage, work: impl FnOnce() -> T) -> T {
        if !self.enabled {
            return work();
        }
        let start = Instant::now();
        let out = work();
        self.seconds[stage as usize] += start.elapsed().as_secs_f64();
        out
    }
}

/// One episode of a deterministic policy from `env.reset(Some(seed))`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EvaluationEpisode {
    pub seed: u64,
    pub episode_return: f64,
    pub success: bool,
    pub length: usize,
}

/// Runs one episode with `act` choosing every action, from the reset with `seed`.
pub fn evaluation_episode<E: Environment>(
    act: &mut dyn FnMut(&[f64]) -> candle_core::Result<Vec<f64>>,
    env: &mut E,
    seed: u64,
) -> Result<EvaluationEpisode, RunError> {
    let (mut obs, _) = env.reset(Some(seed));
    let (mut episode_return, mut length) = (0.0, 0usize);
    loop {
        let step = env.step(&act(&obs)?)?;
        episode_return += step.reward;
        length += 1;
        obs = step.observation;
        if step.terminated || step.truncated {
            return Ok(EvaluationEpisode { seed, episode_return, success: env.is_success(&step.info), length });
        }
    }
}

/// Runs the deterministic policy for `episodes` episodes on `env`, on seeds `seed`, `seed + 1`, …:
/// (mean return, success rate).
pub fn evaluate<E: Environment>(agent: &Sac, env: &mut E, episodes: usize, seed: u64) -> Result<(f64, f64), RunError> {
    let (mut total_return, mut successes) = (0.0, 0usize);
    for i in 0..episodes {
        let episode = evaluation_episode(&mut |obs| agent.act_deterministic(obs), env, seed.wrapping_add(i as u64))?;
        total_return += episode.episode_return;
        successes += usize::from(episode.success);
    }
    let n = episodes.max(1) as f64;
    Ok((total_return / n, successes as f64 / n))
}

/// The first seed of the evaluations during training of a run with `seed` (episode `i` of an
/// evaluation resets on this seed + `i`).
pub fn evaluation_seed(seed: u64) -> u64 {
    seed.wrapping_add(1_000_003)
}

/// Trains one agent. `eval_env` is a second environment for evaluations (so they never disturb
/// the training episodes' random streams).
pub fn train<E: Environment>(
    env: &mut E,
    eval_env: &mut E,
    demonstrations: &[Transition<'_>],
    config: &RunConfig,
    sink: &mut dyn Sink,
) -> Result<RunOutcome, RunError> {
    train_from(env, eval_env, demonstrations, config, sink, None)
}

/// [`train`], continuing from a checkpoint when `resume` is given (its demonstrations are
/// already in the saved buffer; `sink` must already hold the records before it).
pub fn train_from<E: Environment>(
    env: &mut E,
    eval_env: &mut E,
    demonstrations: &[Transition<'_>],
    config: &RunConfig,
    sink: &mut dyn Sink,
    resume: Option<TrainState>,
) -> Result<RunOutcome, RunError> {
    train_profiled(env, eval_env, demonstrations, config, sink, resume, &mut Profile::default())
}

/// [`train_from`], adding the time of each stage of the training steps to `profile`.
pub fn train_profiled<E: Environment>(
    env: &mut E,
    eval_env: &mut E,
    demonstrations: &[Transition<'_>],
    config: &RunConfig,
    sink: &mut dyn Sink,
    resume: Option<TrainState>,
    profile: &mut Profile,
) -> Result<RunOutcome, RunError> {
    config.sac.validate().map_err(|e| RunError::Config(e.to_string()))?;
    config.schedule.validate("schedule").map_err(|e| RunError::Config(e.to_string()))?;
    // A resumed run's demonstrations are in its saved buffer already.
    if resume.is_none() && config.schedule.uses_demonstrations() && demonstrations.is_empty() {
        return Err(RunError::Config("the schedule samples demonstrations, but none were given".into()));
    }
    let start = Instant::now();
    let (obs_size, act_size) = (env.observation_size(), env.action_size());
    let sac = &config.sac;
    let mut agent = Sac::new(obs_size, act_size, sac.clone(), config.seed)?;
    let mut sampling_rng = ChaCha8Rng::seed_from_u64(config.seed ^ 0x5eed_5a3b_1e00_u64);
    let mut buffer = ReplayBuffer::new(obs_size, act_size, sac.buffer_capacity, config.mixing);
    let (mut env_steps, mut updates, mut first_episode, mut earlier_seconds) = (0usize, 0usize, 0usize, 0.0);
    match resume {
        None => {
            if config.schedule.uses_demonstrations() {
                for t in demonstrations {
                    buffer.add_expert(t)?;
                }
            }
        }
        Some(state) => {
            if (state.buffer.obs_size(), state.buffer.act_size()) != (obs_size, act_size) {
                return Err(RunError::Config(format!(
                    "the checkpoint's buffer holds observations of {} and actions of {}; the environment has {obs_size} and {act_size}",
                    state.buffer.obs_size(),
                    state.buffer.act_size()
                )));
            }
            agent.restore(state.agent)?;
            buffer = state.buffer;
            sampling_rng = state.sampling_rng;
            env.set_random_state(state.env_rng);
            (env_steps, updates, first_episode, earlier_seconds) = (state.env_steps, state.updates, state.next_episode, state.wall_seconds);
        }
    }

    let total_episodes = config.schedule.total_episodes();
    for episode in first_episode..total_episodes {
        let phase = config.schedule.phase_of(episode).expect("episode inside the schedule");
        let expert_ratio = config.schedule.phases[phase].expert_ratio;
        // Seed the environment once; later episodes continue its random stream.
        let (mut obs, _) = env.reset((episode == 0).then_some(config.seed));
        let (mut episode_return, mut length) = (0.0, 0usize);
        let success = loop {
            // Updates come before each env step, once the buffer holds enough (the paper's order).
            if buffer.len() > sac.warmup_transitions && buffer.can_sample(sac.batch_size, expert_ratio) {
                for _ in 0..sac.updates_per_step {
                    let batch = profile.time(Stage::Sampling, || buffer.sample(sac.batch_size, expert_ratio, &mut sampling_rng))?;
                    let info = profile.time(Stage::Updates, || agent.update(&batch))?;
                    profile.time(Stage::Records, || sink.update(&UpdateRecord { update: updates, episode, env_steps, info }));
                    updates += 1;
                    if !info.is_finite() {
                        let outcome = RunOutcome::Diverged { episode, update: updates - 1 };
                        sink.finished(&outcome);
                        return Ok(outcome);
                    }
                }
            }
            let action = profile.time(Stage::Acting, || if env_steps < config.random_steps { Ok(agent.random_action()) } else { agent.act(&obs) })?;
            let step = profile.time(Stage::Physics, || env.step(&action))?;
            env_steps += 1;
            length += 1;
            episode_return += step.reward;
            // Only a true termination stops bootstrapping; the time limit does not.
            profile.time(Stage::Records, || {
                buffer.add(&Transition {
                    observation: &obs,
                    action: &action,
                    reward: step.reward,
                    next_observation: &step.observation,
                    terminated: step.terminated,
                })
            })?;
            obs = step.observation;
            if step.terminated || step.truncated {
                break env.is_success(&step.info);
            }
        };
        sink.episode(&EpisodeRecord {
            episode,
            episode_return,
            success,
            length,
            phase,
            expert_ratio,
            env_steps,
            updates,
            wall_seconds: earlier_seconds + start.elapsed().as_secs_f64(),
        });
        if config.evaluate_every > 0 && (episode + 1) % config.evaluate_every == 0 {
            let (mean_return, success_rate) =
                evaluate(&agent, eval_env, config.evaluation_episodes, evaluation_seed(config.seed))?;
            sink.evaluation(&EvaluationRecord {
                after_episode: episode + 1,
                env_steps,
                episodes: config.evaluation_episodes,
                mean_return,
                success_rate,
            });
        }
        let stop = episode + 1 < total_episodes && sink.should_stop();
        if episode + 1 < total_episodes && (stop || sink.wants_checkpoint(episode + 1)) {
            sink.checkpoint(&Checkpoint {
                next_episode: episode + 1,
                env_steps,
                updates,
                wall_seconds: earlier_seconds + start.elapsed().as_secs_f64(),
                agent: agent.state()?,
                buffer: &buffer,
                sampling_rng: &sampling_rng,
                env_rng: env.random_state(),
            });
            sink.policy(&agent, PolicyPoint { episodes_done: episode + 1, env_steps, final_policy: false });
        }
        if stop {
            let outcome = RunOutcome::Interrupted { next_episode: episode + 1 };
            sink.finished(&outcome);
            return Ok(outcome);
        }
    }
    sink.policy(&agent, PolicyPoint { episodes_done: total_episodes, env_steps, final_policy: true });
    let outcome = RunOutcome::Done { episodes: total_episodes, env_steps, updates };
    sink.finished(&outcome);
    Ok(outcome)
}
