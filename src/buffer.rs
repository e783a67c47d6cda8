//! The weighted replay buffer: demonstrations and the agent's own transitions, mixed per
//! mini-batch by an expert ratio.
//!
//! - The expert store holds the demonstrations and is never overwritten.
//! - The agent store is cyclic: once full, each new transition replaces the oldest one.
//! - A mini-batch of `B` takes exactly `floor(B · ratio)` expert transitions and the rest from
//!   the agent store ([`Mixing::Split`], the default), or — the paper code's quirk — the rest
//!   uniformly from everything stored, demonstrations included ([`Mixing::PaperCode`]), so its
//!   "0 %" phase still sees demonstrations in proportion to their share.
//!
//! Storage is `f32`. One transition costs `4 · (2·obs + act + 2)` bytes (observation and next
//! observation stored apart, reward and bootstrap mask), so for the paper's 63-value observation
//! and 9 actions a 1,000,000-transition buffer takes 4 · 137 · 10⁶ B ≈ 548 MB
//! ([`ReplayBuffer::bytes_per_transition`]).
//!
//! Not for: choosing the ratio (see `crate::schedule`) or transforming batches (the agent
//! scales rewards and augments states).

use rand::Rng;
use serde::{Deserialize, Serialize};

/// How the non-expert part of a mini-batch is drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Mixing {
    /// The rest from the agent store only: the ratio is the exact expert share.
    #[default]
    Split,
    /// The rest uniformly from expert and agent data together, as the paper's code did.
    PaperCode,
}

/// One transition, borrowed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Transition<'a> {
    pub observation: &'a [f64],
    pub action: &'a [f64],
    pub reward: f64,
    pub next_observation: &'a [f64],
    /// The episode ended inside the MDP here: no bootstrapping from `next_observation`.
    /// A time-limit truncation is not a termination.
    pub terminated: bool,
}

/// A sampled mini-batch, row-major, ready to become tensors.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Batch {
    pub size: usize,
    pub observations: Vec<f32>,
    pub actions: Vec<f32>,
    pub rewards: Vec<f32>,
    pub next_observations: Vec<f32>,
    /// 0 where the transition terminated the episode, else 1.
    pub masks: Vec<f32>,
    /// How many rows the expert ratio drew from the demonstrations (the first rows).
    pub expert_rows: usize,
    /// How many rows came from the demonstrations in all: the first `expert_rows`, and under
    /// [`Mixing::PaperCode`] those of the rest that fell on a demonstration.
    pub demonstration_rows: usize,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BufferError {
    #[error("transition has an observation of {got} values, the buffer stores {expected}")]
    ObservationSize { expected: usize, got: usize },
    #[error("transition has an action of {got} values, the buffer stores {expected}")]
    ActionSize { expected: usize, got: usize },
    #[error("a mini-batch needs {needed} {store} transitions, but that store is empty")]
    Empty { store: &'static str, needed: usize },
    #[error("{expert} demonstrations leave no room for the agent in a buffer of {capacity}")]
    NoRoom { expert: usize, capacity: usize },
    #[error("expert ratio {0} is outside [0, 1]")]
    Ratio(f64),
}

/// `floor(size · ratio)`: the demonstration rows of a batch.
fn expert_rows(size: usize, expert_ratio: f64) -> usize {
    (size as f64 * expert_ratio).floor() as usize
}

/// Column storage for transitions.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct Store {
    obs_size: usize,
    act_size: usize,
    observations: Vec<f32>,
    actions: Vec<f32>,
    rewards: Vec<f32>,
    next_observations: Vec<f32>,
    masks: Vec<f32>,
}

impl Store {
    fn new(obs_size: usize, act_size: usize) -> Store {
        Store { obs_size, act_size, observations: vec![], actions: vec![], rewards: vec![], next_observations: vec![], masks: vec![] }
    }

    fn len(&self) -> usize {
        self.rewards.len()
    }

    fn push(&mut self, t: &Transition) {
        self.observations.extend(t.observation.iter().map(|&x| x as f32));
        self.actions.extend(t.action.iter().map(|&x| x as f32));
        self.rewards.push(t.reward as f32);
        self.next_observations.extend(t.next_observation.iter().map(|&x| x as f32));
        self.masks.push(if t.terminated { 0.0 } else { 1.0 });
    }

    fn overwrite(&mut self, i: usize, t: &Transition) {
        fn store(dst: &mut [f32], src: &[f64]) {
            dst.iter_mut().zip(src).for_each(|(d, &s)| *d = s as f32);
        }
        let (o, a) = (self.obs_size, self.act_size);
        store(&mut self.observations[i * o..(i + 1) * o], t.observation);
        store(&mut self.actions[i * a..(i + 1) * a], t.action);
        self.rewards[i] = t.reward as f32;
        store(&mut self.next_observations[i * o..(i + 1) * o], t.next_observation);
        self.masks[i] = if t.terminated { 0.0 } else { 1.0 };
    }

    fn copy_row(&self, i: usize, batch: &mut Batch) {
        let (o, a) = (self.obs_size, self.act_size);
        batch.observations.extend_from_slice(&self.observations[i * o..(i + 1) * o]);
        batch.actions.extend_from_slice(&self.actions[i * a..(i + 1) * a]);
        batch.rewards.push(self.rewards[i]);
        batch.next_observations.extend_from_slice(&self.next_observations[i * o..(i + 1) * o]);
        batch.masks.push(self.masks[i]);
    }
}

/// Demonstrations plus a cyclic store of the agent's transitions.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReplayBuffer {
    expert: Store,
    agent: Store,
    agent_capacity: usize,
    /// Where the next agent transition goes once the agent store is full.
    next_slot: usize,
    mixing: Mixing,
}

impl ReplayBuffer {
    /// A buffer of `capacity` transitions in all; demonstrations count against it.
    pub fn new(obs_size: usize, act_size: usize, capacity: usize, mixing: Mixing) -> ReplayBuffer {
        ReplayBuffer {
            expert: Store::new(obs_size, act_size),
            agent: Store::new(obs_size, act_size),
            agent_capacity: capacity,
            next_slot: 0,
            mixing,
        }
    }

    /// Bytes one stored transition takes.
    pub fn obs_size(&self) -> usize {
        self.expert.obs_size
    }

    pub fn act_size(&self) -> usize {
        self.expert.act_size
    }

    pub fn bytes_per_transition(obs_size: usize, act_size: usize) -> usize {
        4 * (2 * obs_size + act_size + 2)
    }

    fn check(&self, t: &Transition) -> Result<(), BufferError> {
        let (o, a) = (self.expert.obs_size, self.expert.act_size);
        for got in [t.observation.len(), t.next_observation.len()] {
            if got != o {
                return Err(BufferError::ObservationSize { expected: o, got });
            }
        }
        if t.action.len() != a {
            return Err(BufferError::ActionSize { expected: a, got: t.action.len() });
        }
        Ok(())
    }

    /// Adds demonstrations; they take room from the agent store and are never overwritten.
    pub fn add_expert(&mut self, t: &Transition) -> Result<(), BufferError> {
        self.check(t)?;
        if self.agent_capacity <= 1 {
            return Err(BufferError::NoRoom { expert: self.expert.len() + 1, capacity: self.capacity() });
        }
        self.expert.push(t);
        self.agent_capacity -= 1;
        Ok(())
    }

    /// Adds one of the agent's transitions, replacing the oldest when the agent store is full.
    pub fn add(&mut self, t: &Transition) -> Result<(), BufferError> {
        self.check(t)?;
        if self.agent.len() < self.agent_capacity {
            self.agent.push(t);
        } else {
            self.agent.overwrite(self.next_slot, t);
            self.next_slot = (self.next_slot + 1) % self.agent_capacity;
        }
        Ok(())
    }

    pub fn expert_len(&self) -> usize {
        self.expert.len()
    }

    pub fn agent_len(&self) -> usize {
        self.agent.len()
    }

    /// Transitions stored in all.
    pub fn len(&self) -> usize {
        self.expert.len() + self.agent.len()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    pub fn capacity(&self) -> usize {
        self.expert.len() + self.agent_capacity
    }

    pub fn mixing(&self) -> Mixing {
        self.mixing
    }

    /// Whether [`sample`](Self::sample) can draw a batch at this ratio: the stores it needs
    /// are not empty.
    pub fn can_sample(&self, size: usize, expert_ratio: f64) -> bool {
        let expert_rows = expert_rows(size, expert_ratio);
        (expert_rows == 0 || self.expert.len() > 0) && (expert_rows == size || self.rest_pool() > 0)
    }

    /// How many transitions the non-expert part of a batch draws from.
    fn rest_pool(&self) -> usize {
        match self.mixing {
            Mixing::Split => self.agent.len(),
            Mixing::PaperCode => self.len(),
        }
    }

    /// Samples `size` transitions with replacement: `floor(size · expert_ratio)` from the
    /// demonstrations first, then the rest as [`Mixing`] says.
    pub fn sample<R: Rng>(&self, size: usize, expert_ratio: f64, rng: &mut R) -> Result<Batch, BufferError> {
        if !(0.0..=1.0).contains(&expert_ratio) {
            return Err(BufferError::Ratio(expert_ratio));
        }
        let expert_rows = expert_rows(size, expert_ratio);
        let rest = size - expert_rows;
        if expert_rows > 0 && self.expert.len() == 0 {
            return Err(BufferError::Empty { store: "expert", needed: expert_rows });
        }
        if rest > 0 && self.rest_pool() == 0 {
            return Err(BufferError::Empty { store: "agent", needed: rest });
        }
        let (o, a) = (self.expert.obs_size, self.expert.act_size);
        let mut batch = Batch {
            size,
            observations: Vec::with_capacity(size * o),
            actions: Vec::with_capacity(size * a),
            rewards: Vec::with_capacity(size),
            next_observations: Vec::with_capacity(size * o),
            masks: Vec::with_capacity(size),
            expert_rows,
            demonstration_rows: expert_rows,
        };
        for _ in 0..expert_rows {
            self.expert.copy_row(rng.random_range(0..self.expert.len()), &mut batch);
        }
        for _ in 0..rest {
            match self.mixing {
                Mixing::Split => self.agent.copy_row(rng.random_range(0..self.agent.len()), &mut batch),
                Mixing::PaperCode => {
                    // Index space [0, size): demonstrations first, as the paper's buffer lays them out.
                    let i = rng.random_range(0..self.len());
                    if i < self.expert.len() {
                        self.expert.copy_row(i, &mut batch);
                        batch.demonstration_rows += 1;
                    } else {
                        self.agent.copy_row(i - self.expert.len(), &mut batch);
                    }
                }
            }
        }
        Ok(batch)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    /// A transition whose first observation value tags where it came from.
    fn tagged(tag: f64) -> ([f64; 2], [f64; 1]) {
        ([tag, 0.0], [0.5])
    }

    fn add(buffer: &mut ReplayBuffer, tag: f64, expert: bool) {
        let (obs, act) = tagged(tag);
        let t = Transition { observation: &obs, action: &act, reward: tag, next_observation: &obs, terminated: false };
        if expert { buffer.add_expert(&t).unwrap() } else { buffer.add(&t).unwrap() }
    }

    /// Demonstrations tagged negative, agent data positive.
    fn filled(mixing: Mixing) -> ReplayBuffer {
        let mut buffer = ReplayBuffer::new(2, 1, 100, mixing);
        for i in 0..20 {
            add(&mut buffer, -(i as f64) - 1.0, true);
        }
        for i in 0..30 {
            add(&mut buffer, i as f64 + 1.0, false);
        }
        buffer
    }

    #[test]
    fn split_takes_exactly_floor_b_times_ratio_expert_rows() {
        let buffer = filled(Mixing::Split);
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        for (ratio, expected) in [(0.0, 0), (0.25, 16), (0.5, 32), (1.0, 64), (0.3, 19)] {
            for _ in 0..20 {
                let batch = buffer.sample(64, ratio, &mut rng).unwrap();
                let expert = batch.rewards.iter().filter(|&&r| r < 0.0).count();
                assert_eq!((batch.expert_rows, expert), (expected, expected), "ratio {ratio}");
                assert!(batch.rewards[..expected].iter().all(|&r| r < 0.0), "expert rows come first");
                assert_eq!(batch.observations.len(), 64 * 2);
            }
        }
    }

    #[test]
    fn expert_data_survives_the_agent_store_wrapping() {
        let mut buffer = ReplayBuffer::new(2, 1, 10, Mixing::Split);
        for i in 0..4 {
            add(&mut buffer, -(i as f64) - 1.0, true);
        }
        for i in 0..25 {
            add(&mut buffer, i as f64 + 1.0, false);
        }
        assert_eq!((buffer.expert_len(), buffer.agent_len(), buffer.capacity()), (4, 6, 10));
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let experts = buffer.sample(400, 1.0, &mut rng).unwrap();
        let mut seen: Vec<i32> = experts.rewards.iter().map(|&r| r as i32).collect();
        seen.sort();
        seen.dedup();
        assert_eq!(seen, vec![-4, -3, -2, -1], "every demonstration is still there");
        let agent = buffer.sample(400, 0.0, &mut rng).unwrap();
        let mut seen: Vec<i32> = agent.rewards.iter().map(|&r| r as i32).collect();
        seen.sort();
        seen.dedup();
        assert_eq!(seen, (20..=25).collect::<Vec<_>>(), "only the newest 6 agent transitions remain");
    }

    #[test]
    fn paper_mixing_draws_the_rest_from_everything() {
        let buffer = filled(Mixing::PaperCode);
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let (mut expert_in_rest, mut rest_rows) = (0usize, 0usize);
        for _ in 0..400 {
            let batch = buffer.sample(64, 0.25, &mut rng).unwrap();
            assert_eq!(batch.expert_rows, 16);
            assert!(batch.rewards[..16].iter().all(|&r| r < 0.0));
            let in_rest = batch.rewards[16..].iter().filter(|&&r| r < 0.0).count();
            assert_eq!(batch.demonstration_rows, 16 + in_rest, "every demonstration row is counted");
            expert_in_rest += in_rest;
            rest_rows += 48;
        }
        // Demonstrations are 20 of the 50 stored transitions: 40 % of the rest, within sampling error.
        let share = expert_in_rest as f64 / rest_rows as f64;
        assert!((share - 0.4).abs() < 0.02, "expert share of the rest {share}");
        // The split never does that.
        let split = filled(Mixing::Split).sample(64, 0.0, &mut rng).unwrap();
        assert!(split.rewards.iter().all(|&r| r > 0.0));
        assert_eq!((split.expert_rows, split.demonstration_rows), (0, 0));
    }

    #[test]
    fn sampling_is_deterministic_per_seed_and_checks_sizes() {
        let buffer = filled(Mixing::Split);
        let a = buffer.sample(32, 0.5, &mut ChaCha8Rng::seed_from_u64(9)).unwrap();
        let b = buffer.sample(32, 0.5, &mut ChaCha8Rng::seed_from_u64(9)).unwrap();
        assert_eq!(a, b);
        let empty = ReplayBuffer::new(2, 1, 10, Mixing::Split);
        assert!(matches!(empty.sample(8, 0.5, &mut ChaCha8Rng::seed_from_u64(0)), Err(BufferError::Empty { store: "expert", .. })));
        let mut buffer = ReplayBuffer::new(2, 1, 10, Mixing::Split);
        let t = Transition { observation: &[0.0; 3], action: &[0.0], reward: 0.0, next_observation: &[0.0; 2], terminated: true };
        assert_eq!(buffer.add(&t), Err(BufferError::ObservationSize { expected: 2, got: 3 }));
        assert_eq!(ReplayBuffer::bytes_per_transition(63, 9), 548);
    }
}
