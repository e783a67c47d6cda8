//! The training loop: determinism, phases and demonstrations, divergence.

mod common;

use kitchen_sac::agent::{Alpha, Precision, Sac, SacConfig};
use kitchen_sac::buffer::{ReplayBuffer, Transition};
use kitchen_sac::buffer::Mixing;
use kitchen_sac::env::kitchen::{KitchenConfig, KitchenEnv, Preset, Task};
use kitchen_sac::env::pendulum::Pendulum;
use kitchen_sac::demos::{generate, DemonstrationSet};
use kitchen_sac::env::kitchen::{KitchenModel, ObservationLayout};
use kitchen_sac::run::{train, train_from, Checkpoint, EpisodeRecord, EvaluationRecord, MemorySink, RunConfig, RunOutcome, Sink, TrainState, UpdateRecord};
use kitchen_sac::schedule::{Phase, Schedule};

fn tiny_sac() -> SacConfig {
    SacConfig {
        hidden: vec![16, 16],
        actor_learning_rate: 1e-3,
        critic_learning_rate: 1e-3,
        batch_size: 16,
        buffer_capacity: 10_000,
        updates_per_step: 2,
        warmup_transitions: 40,
        alpha: Alpha::Auto { initial: 0.5, learning_rate: 1e-3 },
        ..SacConfig::paper()
    }
}

fn pendulum_run(seed: u64, episodes: usize) -> RunConfig {
    RunConfig {
        sac: tiny_sac(),
        schedule: Schedule::constant(0.0, episodes),
        mixing: Mixing::Split,
        random_steps: 30,
        evaluate_every: 2,
        evaluation_episodes: 1,
        seed,
    }
}

/// Records without wall-clock times, which are the only thing allowed to differ.
fn timeless(mut sink: MemorySink) -> MemorySink {
    sink.episodes.iter_mut().for_each(|e: &mut EpisodeRecord| e.wall_seconds = 0.0);
    sink
}

#[test]
fn same_config_and_seed_give_bit_identical_records() {
    let run = |seed| {
        let mut sink = MemorySink::default();
        let outcome = train(&mut Pendulum::new(), &mut Pendulum::new(), &[], &pendulum_run(seed, 4), &mut sink).unwrap();
        (outcome, timeless(sink))
    };
    let (first, second, other) = (run(3), run(3), run(4));
    // Updates run before env step k (0-based) once the buffer holds more than 40, i.e. k >= 41.
    assert_eq!(first.0, RunOutcome::Done { episodes: 4, env_steps: 800, updates: 2 * (800 - 41) });
    assert_eq!(first.1.updates.len(), 2 * 759);
    assert_eq!(first.1.evaluations.len(), 2);
    assert_eq!(first, second, "same seed, same records");
    assert_ne!(first.1.updates, other.1.updates, "another seed, other records");
}

#[test]
fn bf16_runs_are_deterministic_too() {
    let run = |seed| {
        let mut config = pendulum_run(seed, 2);
        config.sac.precision = Precision::Bf16;
        let mut sink = MemorySink::default();
        train(&mut Pendulum::new(), &mut Pendulum::new(), &[], &config, &mut sink).unwrap();
        timeless(sink)
    };
    let (first, second) = (run(3), run(3));
    assert!(!first.updates.is_empty());
    assert_eq!(first, second, "same seed, same records in bf16");
}

/// Per-update losses of bf16 and f32 agents from the same initial state on the same fixed
/// batches (the paper's networks and batch size, the kitchen's sizes): bf16 rounds the
/// products' inputs to 8 mantissa bits, so the losses agree to about a percent, step by step,
/// while the two agents drift apart only slowly.
#[test]
fn bf16_losses_follow_the_f32_losses_on_fixed_batches() {
    if let Some(reason) = kitchen_sac::onednn::amx_unavailable() {
        eprintln!("skipped: {reason}");
        return;
    }
    let (obs, act) = (63, 9);
    let mut buffer = ReplayBuffer::new(obs, act, 4096, Mixing::Split);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    use rand::{Rng, SeedableRng};
    for _ in 0..4096 {
        let o: Vec<f64> = (0..obs).map(|_| rng.random_range(-1.0..1.0)).collect();
        let a: Vec<f64> = (0..act).map(|_| rng.random_range(-1.0..1.0)).collect();
        let n: Vec<f64> = (0..obs).map(|_| rng.random_range(-1.0..1.0)).collect();
        let reward = f64::from(rng.random_bool(0.2) as u8);
        buffer.add(&Transition { observation: &o, action: &a, reward, next_observation: &n, terminated: false }).unwrap();
    }
    let batches: Vec<_> = (0..20).map(|_| buffer.sample(64, 0.0, &mut rng).unwrap()).collect();
    let losses = |precision| {
        let mut agent = Sac::new(obs, act, SacConfig { precision, ..SacConfig::paper() }, 11).unwrap();
        assert_eq!(agent.precision(), precision, "this machine runs bf16 on AMX (see onednn::amx_unavailable)");
        batches.iter().map(|b| agent.update(b).unwrap()).collect::<Vec<_>>()
    };
    let (exact, reduced) = (losses(Precision::F32), losses(Precision::Bf16));
    let relative = |a: f64, b: f64| (a - b).abs() / a.abs().max(b.abs()).max(1e-3);
    let mut worst = (0.0f64, 0.0f64, 0.0f64);
    for (e, r) in exact.iter().zip(&reduced) {
        worst.0 = worst.0.max(relative(e.critic_1_loss, r.critic_1_loss)).max(relative(e.critic_2_loss, r.critic_2_loss));
        worst.1 = worst.1.max(relative(e.actor_loss, r.actor_loss));
        worst.2 = worst.2.max(relative(e.mean_q, r.mean_q));
    }
    eprintln!("largest relative differences over 20 updates: critic loss {:.2e}, actor loss {:.2e}, mean Q {:.2e}", worst.0, worst.1, worst.2);
    // Stated tolerance: 3 % per update for the losses and mean Q (measured: see the output).
    assert!(worst.0 < 0.03 && worst.1 < 0.03 && worst.2 < 0.03, "{worst:?}");
    assert!(worst.0 > 0.0, "the two precisions must differ at all");
}

#[test]
fn a_diverging_run_stops_cleanly_and_says_so() {
    // Rewards of up to -16 scaled by 1e38 overflow f32: the first critic loss is infinite.
    let mut config = pendulum_run(0, 3);
    config.sac.reward_scale = 1e38;
    let mut sink = MemorySink::default();
    let outcome = train(&mut Pendulum::new(), &mut Pendulum::new(), &[], &config, &mut sink).unwrap();
    assert_eq!(outcome, RunOutcome::Diverged { episode: 0, update: 0 });
    assert_eq!(sink.outcome, Some(outcome), "the records say the run diverged");
    assert_eq!(sink.updates.len(), 1, "the offending update is recorded");
    assert!(!sink.updates[0].info.critic_1_loss.is_finite());
    assert!(sink.episodes.is_empty(), "the unfinished episode is not reported as a finished one");
}

#[test]
fn a_schedule_that_needs_demonstrations_without_any_is_an_error() {
    let mut config = pendulum_run(0, 2);
    config.schedule = Schedule::constant(0.5, 2);
    let err = train(&mut Pendulum::new(), &mut Pendulum::new(), &[], &config, &mut MemorySink::default()).unwrap_err();
    assert!(err.to_string().contains("none were given"), "{err}");
    config.schedule.phases[0].expert_ratio = 2.0;
    let err = train(&mut Pendulum::new(), &mut Pendulum::new(), &[], &config, &mut MemorySink::default()).unwrap_err();
    assert!(err.to_string().contains("schedule[0].expert_ratio"), "{err}");
}

/// Two scripted microwave demonstrations under the paper preset.
fn kitchen_demonstrations() -> DemonstrationSet {
    let config = KitchenConfig::preset(Preset::Paper, vec![Task::Microwave]);
    let kitchen = std::sync::Arc::new(KitchenModel::load_default(config.gravity).unwrap());
    generate::generate(&kitchen, &config, Task::Microwave, 2, 0, &Default::default()).unwrap()
}

#[test]
fn three_phase_kitchen_run_switches_phases_and_is_deterministic() {
    let mut kitchen = KitchenConfig::preset(Preset::Paper, vec![Task::Microwave]);
    kitchen.max_episode_steps = 12;
    let set = kitchen_demonstrations();
    let demonstrations: Vec<_> = set.transitions(ObservationLayout::GoalConditioned).collect();
    assert_eq!(demonstrations[0].observation.len(), 61);
    let n = demonstrations.len();
    let config = RunConfig {
        sac: SacConfig { warmup_transitions: n + 4, updates_per_step: 1, ..tiny_sac() },
        schedule: Schedule {
            phases: vec![
                Phase { episodes: 1, expert_ratio: 0.5 },
                Phase { episodes: 1, expert_ratio: 0.25 },
                Phase { episodes: 1, expert_ratio: 0.0 },
            ],
        },
        mixing: Mixing::Split,
        random_steps: 0,
        evaluate_every: 0,
        evaluation_episodes: 0,
        seed: 11,
    };
    let run = || {
        let mut env = KitchenEnv::new(kitchen.clone()).unwrap();
        let mut eval_env = KitchenEnv::new(kitchen.clone()).unwrap();
        let mut sink = MemorySink::default();
        let outcome = train(&mut env, &mut eval_env, &demonstrations, &config, &mut sink).unwrap();
        (outcome, timeless(sink))
    };
    let (outcome, sink) = run();
    // n demonstrations + k agent steps reach the (n + 4)-transition warm-up from step k = 5 on.
    assert_eq!(outcome, RunOutcome::Done { episodes: 3, env_steps: 36, updates: 36 - 5 });
    let phases: Vec<(usize, f64)> = sink.episodes.iter().map(|e| (e.phase, e.expert_ratio)).collect();
    assert_eq!(phases, vec![(0, 0.5), (1, 0.25), (2, 0.0)]);
    assert!(sink.episodes.iter().all(|e| e.length == 12));
    assert_eq!(run(), (outcome, sink), "same config and seed, same records");
}

/// Records to memory and keeps the bytes of the checkpoint after `at` episodes.
struct CheckpointingSink {
    inner: MemorySink,
    at: usize,
    saved: Option<(Vec<u8>, MemorySink)>,
}

impl Sink for CheckpointingSink {
    fn episode(&mut self, record: &EpisodeRecord) {
        self.inner.episode(record)
    }
    fn update(&mut self, record: &UpdateRecord) {
        self.inner.update(record)
    }
    fn evaluation(&mut self, record: &EvaluationRecord) {
        self.inner.evaluation(record)
    }
    fn finished(&mut self, outcome: &RunOutcome) {
        self.inner.finished(outcome)
    }
    fn wants_checkpoint(&self, episodes_done: usize) -> bool {
        episodes_done == self.at
    }
    fn checkpoint(&mut self, checkpoint: &Checkpoint<'_>) {
        let bytes = bincode::serde::encode_to_vec(checkpoint, bincode::config::standard()).unwrap();
        self.saved = Some((bytes, self.inner.clone()));
    }
}

#[test]
fn a_run_resumed_from_a_checkpoint_matches_the_uninterrupted_run() {
    // Auto α, random steps and evaluations: every piece of state a checkpoint must carry.
    let config = pendulum_run(5, 6);
    let mut whole = MemorySink::default();
    train(&mut Pendulum::new(), &mut Pendulum::new(), &[], &config, &mut whole).unwrap();

    let mut sink = CheckpointingSink { inner: MemorySink::default(), at: 3, saved: None };
    train(&mut Pendulum::new(), &mut Pendulum::new(), &[], &config, &mut sink).unwrap();
    let (bytes, before) = sink.saved.expect("a checkpoint after episode 3");
    assert_eq!(before.episodes.len(), 3);
    let (state, _): (TrainState, usize) = bincode::serde::decode_from_slice(&bytes, bincode::config::standard()).unwrap();
    assert_eq!(state.next_episode, 3);

    // A fresh process would start here: new environments, the records so far, the state.
    let mut resumed = MemorySink { outcome: None, ..before };
    train_from(&mut Pendulum::new(), &mut Pendulum::new(), &[], &config, &mut resumed, Some(state)).unwrap();
    assert_eq!(timeless(resumed), timeless(whole));
}
