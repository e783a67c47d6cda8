//! Environments: the reinforcement-learning interface over the simulation.
//!
//! [`Environment`] is what the training loop sees: reset with a seed, step with an action,
//! observation and action sizes, and episode information. [`kitchen`] is FrankaKitchen-v1,
//! reproduced from Gymnasium-Robotics 1.4.2 and checked against it by the parity tests;
//! [`pendulum`] is Pendulum-v1, the sanity check for the learning code.
//!
//! Not here: the physics itself (`crate::sim`), and anything about learning (`crate::agent`).

pub mod kitchen;
mod numpy_rng;
pub mod pendulum;

pub use numpy_rng::NumpyRng;

/// The result of one environment step.
#[derive(Debug, Clone, PartialEq)]
pub struct Step<I> {
    pub observation: Vec<f64>,
    pub reward: f64,
    /// The episode ended inside the MDP (e.g. every task completed): no bootstrapping past it.
    pub terminated: bool,
    /// The episode was cut by the time limit: the state still has a value.
    pub truncated: bool,
    pub info: I,
}

/// An episodic environment with continuous actions in [-1, 1].
pub trait Environment {
    /// Per-step information beyond the reward (task completions for the kitchen).
    type Info: Clone + std::fmt::Debug;

    fn observation_size(&self) -> usize;
    fn action_size(&self) -> usize;
    /// Steps after which an episode is truncated.
    fn max_episode_steps(&self) -> usize;

    /// Starts an episode. `Some(seed)` reseeds the environment's random stream (as Gymnasium's
    /// `reset(seed=...)`); `None` continues it.
    fn reset(&mut self, seed: Option<u64>) -> (Vec<f64>, Self::Info);

    /// Applies one action; errors if the action has the wrong length or a non-finite value.
    fn step(&mut self, action: &[f64]) -> Result<Step<Self::Info>, EnvError>;

    /// Whether the episode so far counts as a success.
    fn is_success(&self, info: &Self::Info) -> bool;

    /// The random stream, for checkpoints taken between episodes (where a reset is all the
    /// rest of the state there is).
    fn random_state(&self) -> NumpyRng;

    /// Continues from a saved random stream.
    fn set_random_state(&mut self, rng: NumpyRng);
}

/// What can go wrong in an environment.
#[derive(Debug, thiserror::Error)]
pub enum EnvError {
    #[error("action has {got} values, but this environment takes {expected}")]
    ActionLength { expected: usize, got: usize },
    #[error("action[{index}] is {value}: every action value must be a finite number")]
    ActionNotFinite { index: usize, value: f64 },
    #[error("{what}[{index}] is {value}: the state must be finite")]
    StateNotFinite { what: &'static str, index: usize, value: f64 },
    #[error(
        "the simulation became unstable (MuJoCo reported non-finite accelerations at t = {time:.3} s \
         and reset its state); reset the environment to start a new episode"
    )]
    Unstable { time: f64 },
    #[error(transparent)]
    Sim(#[from] crate::sim::SimError),
}

/// Checks an action's length and that every value is finite.
pub fn check_action(action: &[f64], expected: usize) -> Result<(), EnvError> {
    if action.len() != expected {
        return Err(EnvError::ActionLength { expected, got: action.len() });
    }
    match action.iter().position(|a| !a.is_finite()) {
        Some(index) => Err(EnvError::ActionNotFinite { index, value: action[index] }),
        None => Ok(()),
    }
}
