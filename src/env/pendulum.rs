//! Pendulum-v1 with Gymnasium's exact dynamics: the sanity check that SAC itself is right,
//! independent of the kitchen.
//!
//! One difference of interface, none of dynamics: actions are normalised to [-1, 1] like every
//! environment here, and scaled to Gymnasium's torque range [-2, 2] inside `step`.
//! Observations are `[cos θ, sin θ, θ̇]`, rounded to `f32` as Gymnasium returns them. The initial
//! state is drawn from numpy's PCG64 stream as Gymnasium draws it, so seeds agree with it.

use super::{check_action, EnvError, Environment, NumpyRng, Step};

const MAX_SPEED: f64 = 8.0;
const MAX_TORQUE: f64 = 2.0;
const DT: f64 = 0.05;
const GRAVITY: f64 = 10.0;
const MASS: f64 = 1.0;
const LENGTH: f64 = 1.0;

/// Pendulum-v1 under Gymnasium's 200-step time limit.
#[derive(Debug, Clone)]
pub struct Pendulum {
    theta: f64,
    theta_dot: f64,
    rng: NumpyRng,
    elapsed_steps: usize,
    max_episode_steps: usize,
}

impl Default for Pendulum {
    fn default() -> Self {
        Pendulum::new()
    }
}

impl Pendulum {
    pub fn new() -> Pendulum {
        Pendulum { theta: 0.0, theta_dot: 0.0, rng: NumpyRng::from_seed(0), elapsed_steps: 0, max_episode_steps: 200 }
    }

    /// The true state (θ, θ̇).
    pub fn state(&self) -> (f64, f64) {
        (self.theta, self.theta_dot)
    }

    fn observe(&self) -> Vec<f64> {
        [self.theta.cos(), self.theta.sin(), self.theta_dot].iter().map(|&x| f64::from(x as f32)).collect()
    }
}

/// Python's `((x + π) % 2π) − π`.
fn angle_normalize(x: f64) -> f64 {
    (x + std::f64::consts::PI).rem_euclid(2.0 * std::f64::consts::PI) - std::f64::consts::PI
}

impl Environment for Pendulum {
    type Info = ();

    fn random_state(&self) -> NumpyRng {
        self.rng.clone()
    }

    fn set_random_state(&mut self, rng: NumpyRng) {
        self.rng = rng;
    }

    fn observation_size(&self) -> usize {
        3
    }

    fn action_size(&self) -> usize {
        1
    }

    fn max_episode_steps(&self) -> usize {
        self.max_episode_steps
    }

    fn reset(&mut self, seed: Option<u64>) -> (Vec<f64>, ()) {
        if let Some(seed) = seed {
            self.rng = NumpyRng::from_seed(seed);
        }
        let pi = std::f64::consts::PI;
        self.theta = self.rng.uniform(-pi, pi);
        self.theta_dot = self.rng.uniform(-1.0, 1.0);
        self.elapsed_steps = 0;
        (self.observe(), ())
    }

    fn step(&mut self, action: &[f64]) -> Result<Step<()>, EnvError> {
        check_action(action, 1)?;
        let u = (action[0].clamp(-1.0, 1.0) * MAX_TORQUE).clamp(-MAX_TORQUE, MAX_TORQUE);
        let (th, thdot) = (self.theta, self.theta_dot);
        let cost = angle_normalize(th).powi(2) + 0.1 * thdot.powi(2) + 0.001 * u.powi(2);
        let new_thdot = (thdot
            + (3.0 * GRAVITY / (2.0 * LENGTH) * th.sin() + 3.0 / (MASS * LENGTH.powi(2)) * u) * DT)
            .clamp(-MAX_SPEED, MAX_SPEED);
        self.theta = th + new_thdot * DT;
        self.theta_dot = new_thdot;
        self.elapsed_steps += 1;
        Ok(Step {
            observation: self.observe(),
            reward: -cost,
            terminated: false,
            truncated: self.elapsed_steps >= self.max_episode_steps,
            info: (),
        })
    }

    /// Pendulum has no success; episodes are judged by return.
    fn is_success(&self, _info: &()) -> bool {
        false
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn angle_normalize_wraps_like_python() {
        let pi = std::f64::consts::PI;
        assert_eq!(angle_normalize(0.0), 0.0);
        assert!((angle_normalize(3.0 * pi / 2.0) + pi / 2.0).abs() < 1e-12);
        assert!((angle_normalize(-3.0 * pi / 2.0) - pi / 2.0).abs() < 1e-12);
    }

    #[test]
    fn truncates_after_200_steps() {
        let mut env = Pendulum::new();
        env.reset(Some(0));
        for t in 1..=200 {
            let step = env.step(&[0.3]).unwrap();
            assert_eq!(step.truncated, t == 200);
            assert!(!step.terminated);
        }
    }
}
