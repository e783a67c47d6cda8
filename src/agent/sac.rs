//! `Sac`: acting, and one gradient step of critics, actor and (optionally) α.

use candle_core::{DType, Device, Result, Tensor};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use super::adam::{Adam, ScalarAdam};
use super::networks::{Actor, Mlp, TwinCritic, Wanted};

use super::{Alpha, SacConfig};
use crate::buffer::Batch;

/// What one gradient step measured; one row of the update records.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct UpdateInfo {
    pub critic_1_loss: f64,
    pub critic_2_loss: f64,
    pub actor_loss: f64,
    /// α used in this step.
    pub alpha: f64,
    /// Policy entropy estimate, −mean log π(a|s) on the batch.
    pub entropy: f64,
    /// Mean of min(Q1, Q2) over the batch's own actions.
    pub mean_q: f64,
}

impl UpdateInfo {
    /// Whether every value is finite (a diverging run is stopped on the first that is not).
    pub fn is_finite(&self) -> bool {
        [self.critic_1_loss, self.critic_2_loss, self.actor_loss, self.alpha, self.entropy, self.mean_q]
            .iter()
            .all(|v| v.is_finite())
    }
}

/// Everything that changes as an agent learns, for checkpoints: every parameter's state
/// (actor, critics, target critics), the optimisers, a learned temperature, the random stream.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SacState {
    parameters: Vec<Vec<f32>>,
    actor_optimiser: Adam,
    critic_optimiser: Adam,
    /// log α and its optimiser, when α is learned.
    temperature: Option<(f64, ScalarAdam)>,
    rng: ChaCha8Rng,
}

/// Temperature: a constant, or a learned log α with its optimiser and target entropy.
enum Temperature {
    Fixed(f64),
    Learned { log_alpha: f64, optimiser: ScalarAdam, target_entropy: f64 },
}

impl Temperature {
    fn value(&self) -> f64 {
        match self {
            Temperature::Fixed(alpha) => *alpha,
            Temperature::Learned { log_alpha, .. } => log_alpha.exp(),
        }
    }
}

/// Soft Actor-Critic: actor, twin critics, target critics, optimisers and the agent's RNG.
pub struct Sac {
    config: SacConfig,
    obs_size: usize,
    act_size: usize,
    actor: Actor,
    critic: TwinCritic,
    target: TwinCritic,
    actor_optimiser: Adam,
    critic_optimiser: Adam,
    temperature: Temperature,
    rng: ChaCha8Rng,
    device: Device,
}

fn scalar(t: &Tensor) -> Result<f64> {
    Ok(f64::from(t.to_dtype(DType::F32)?.to_scalar::<f32>()?))
}

/// Runs the two critics' halves of a step side by side: they are independent.
fn both<T: Send>(q1: &Mlp, q2: &Mlp, f: impl Fn(&Mlp) -> Result<T> + Sync) -> Result<(T, T)> {
    let (a, b) = rayon::join(|| f(q1), || f(q2));
    Ok((a?, b?))
}

/// `min(Q1, Q2)(s, a)` and the gradient of `−mean(min(Q1, Q2))` with respect to the actions:
/// the minimum routes each row's −1/B to the critic that gave it.
pub fn min_q_and_action_grad(critic: &TwinCritic, obs: &Tensor, actions: &Tensor) -> Result<(Tensor, Tensor)> {
    let (rows, obs_size, act_size) = (obs.dim(0)?, obs.dim(1)?, actions.dim(1)?);
    let input = Tensor::cat(&[obs, actions], 1)?;
    let (trace1, trace2) = both(&critic.q1, &critic.q2, |q| q.forward_traced(&input))?;
    let q_min = trace1.output.minimum(&trace2.output)?;
    let share = -1.0 / rows as f64;
    let first_is_min = trace1.output.le(&trace2.output)?.to_dtype(DType::F32)?;
    let d_q1 = (&first_is_min * share)?;
    let d_q2 = (first_is_min.affine(-1.0, 1.0)? * share)?;
    let (g1, g2) = rayon::join(
        || critic.q1.backward(&trace1, &d_q1, Wanted::Input),
        || critic.q2.backward(&trace2, &d_q2, Wanted::Input),
    );
    let d_input = (g1?.1.expect("input gradient asked for") + g2?.1.expect("input gradient asked for"))?;
    Ok((q_min, d_input.narrow(1, obs_size, act_size)?))
}

impl Sac {
    /// Builds the networks from `seed`: the same seed gives the same parameters and the same
    /// stream of noise.
    pub fn new(obs_size: usize, act_size: usize, config: SacConfig, seed: u64) -> Result<Sac> {
        let device = Device::Cpu;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let actor = Actor::new(obs_size, act_size, &config.hidden, config.log_std_bounds, &mut rng, &device)?;
        let critic = TwinCritic::new(obs_size, act_size, &config.hidden, &mut rng, &device)?;
        let target = critic.frozen_copy(&device)?;
        let temperature = match config.alpha {
            Alpha::Fixed { value } => Temperature::Fixed(value),
            Alpha::Auto { initial, learning_rate } => Temperature::Learned {
                log_alpha: initial.ln(),
                optimiser: ScalarAdam::new(learning_rate),
                target_entropy: -(act_size as f64),
            },
        };
        Ok(Sac {
            actor_optimiser: Adam::new(config.actor_learning_rate),
            critic_optimiser: Adam::new(config.critic_learning_rate),
            config,
            obs_size,
            act_size,
            actor,
            critic,
            target,
            temperature,
            rng,
            device,
        })
    }

    /// The agent's learning state (see [`SacState`]).
    pub fn state(&self) -> Result<SacState> {
        let params = self.actor.params().into_iter().chain(self.critic.params()).chain(self.target.params());
        Ok(SacState {
            parameters: params.map(|p| p.state_vec()).collect::<Result<_>>()?,
            actor_optimiser: self.actor_optimiser.clone(),
            critic_optimiser: self.critic_optimiser.clone(),
            temperature: match &self.temperature {
                Temperature::Fixed(_) => None,
                Temperature::Learned { log_alpha, optimiser, .. } => Some((*log_alpha, optimiser.clone())),
            },
            rng: self.rng.clone(),
        })
    }

    /// Continues from a saved state of an agent with the same configuration and sizes.
    pub fn restore(&mut self, state: SacState) -> Result<()> {
        let mut params = self.actor.params_mut();
        params.extend(self.critic.params_mut());
        params.extend(self.target.params_mut());
        if params.len() != state.parameters.len() {
            candle_core::bail!("a saved agent with {} parameters for one with {}", state.parameters.len(), params.len());
        }
        for (param, values) in params.into_iter().zip(state.parameters) {
            param.set_state_vec(values)?;
        }
        self.actor_optimiser = state.actor_optimiser;
        self.critic_optimiser = state.critic_optimiser;
        match (&mut self.temperature, state.temperature) {
            (Temperature::Learned { log_alpha, optimiser, .. }, Some((saved_log_alpha, saved_optimiser))) => {
                *log_alpha = saved_log_alpha;
                *optimiser = saved_optimiser;
            }
            (Temperature::Fixed(_), None) => {}
            _ => candle_core::bail!("a saved agent with another kind of temperature (fixed or learned α)"),
        }
        self.rng = state.rng;
        Ok(())
    }

    pub fn config(&self) -> &SacConfig {
        &self.config
    }

    /// The current α.
    pub fn alpha(&self) -> f64 {
        self.temperature.value()
    }

    pub fn actor(&self) -> &Actor {
        &self.actor
    }

    pub fn critic(&self) -> &TwinCritic {
        &self.critic
    }

    fn normal(&mut self, rows: usize, cols: usize) -> Result<Tensor> {
        let values: Vec<f32> = (0..rows * cols).map(|_| StandardNormal.sample(&mut self.rng)).collect();
        Tensor::from_vec(values, (rows, cols), &self.device)
    }

    fn observation(&self, obs: &[f64]) -> Result<Tensor> {
        let values: Vec<f32> = obs.iter().map(|&x| x as f32).collect();
        Tensor::from_vec(values, (1, self.obs_size), &self.device)
    }

    /// A stochastic action for exploration.
    pub fn act(&mut self, obs: &[f64]) -> Result<Vec<f64>> {
        let obs = self.observation(obs)?;
        let noise = self.normal(1, self.act_size)?;
        let sample = self.actor.sample(&obs, &noise)?;
        Ok(sample.actions.flatten_all()?.to_vec1::<f32>()?.into_iter().map(f64::from).collect())
    }

    /// A uniformly random action in [-1, 1] from the agent's RNG (exploration before learning).
    pub fn random_action(&mut self) -> Vec<f64> {
        use rand::Rng;
        (0..self.act_size).map(|_| self.rng.random_range(-1.0..=1.0)).collect()
    }

    /// The deterministic action `tanh(μ(s))`, for evaluation.
    pub fn act_deterministic(&self, obs: &[f64]) -> Result<Vec<f64>> {
        let action = self.actor.mean_action(&self.observation(obs)?)?;
        Ok(action.flatten_all()?.to_vec1::<f32>()?.into_iter().map(f64::from).collect())
    }

    /// The paper's augmentation: `x + N(0, (scale · mean|x|)²)` with one std for the batch.
    fn augment(&mut self, x: Tensor, cols: usize) -> Result<Tensor> {
        if self.config.augmentation_scale == 0.0 {
            return Ok(x);
        }
        let rows = x.dim(0)?;
        let std = scalar(&x.abs()?.mean_all()?)? * self.config.augmentation_scale;
        let noise = self.normal(rows, cols)?;
        x + (noise * std)?
    }

    /// One gradient step on a batch: critics, then actor, then α, then the soft target update.
    pub fn update(&mut self, batch: &Batch) -> Result<UpdateInfo> {
        let (b, o, a) = (batch.size, self.obs_size, self.act_size);
        let obs = Tensor::from_slice(&batch.observations, (b, o), &self.device)?;
        let actions = Tensor::from_slice(&batch.actions, (b, a), &self.device)?;
        let rewards = (Tensor::from_slice(&batch.rewards, (b, 1), &self.device)? * self.config.reward_scale)?;
        let next_obs = Tensor::from_slice(&batch.next_observations, (b, o), &self.device)?;
        let masks = Tensor::from_slice(&batch.masks, (b, 1), &self.device)?;
        let obs = self.augment(obs, o)?;
        let actions = self.augment(actions, a)?;
        let alpha = self.temperature.value();
        let next_noise = self.normal(b, a)?;
        let noise = self.normal(b, a)?;

        // Target: y = r + mask·γ·(min Q′(s′, a′) − α log π(a′|s′)), a′ ~ π(·|s′).
        let next = self.actor.sample(&next_obs, &next_noise)?;
        let next_input = Tensor::cat(&[&next_obs, &next.actions], 1)?;
        let (q1_next, q2_next) = both(&self.target.q1, &self.target.q2, |q| q.forward(&next_input))?;
        let soft_value = (q1_next.minimum(&q2_next)? - (&next.log_probs * alpha)?)?;
        let y = (rewards + (masks * soft_value)?.affine(self.config.gamma, 0.0)?)?;

        // Critics: minimise mse(Q1, y) + mse(Q2, y); d/dQ of mean((Q − y)²) is 2(Q − y)/B.
        let input = Tensor::cat(&[&obs, &actions], 1)?;
        let step = self.critic_optimiser.next_step();
        let ((critic_1_loss, q1), (critic_2_loss, q2)) = both(&self.critic.q1, &self.critic.q2, |q| {
            let trace = q.forward_traced(&input)?;
            let error = (&trace.output - &y)?;
            let loss = scalar(&error.sqr()?.mean_all()?)?;
            let (grads, _) = q.backward(&trace, &(error * (2.0 / b as f64))?, Wanted::Parameters)?;
            q.adam(&grads, &step)?;
            Ok((loss, trace.output))
        })?;
        let mean_q = scalar(&q1.minimum(&q2)?.mean_all()?)?;

        // Actor: minimise mean(α log π(a|s) − min(Q1, Q2)(s, a)), a ~ π(·|s), updated critics.
        let policy = self.actor.sample(&obs, &noise)?;
        let (q_min, d_actions) = min_q_and_action_grad(&self.critic, &obs, &policy.actions)?;
        let actor_loss = scalar(&((&policy.log_probs * alpha)? - &q_min)?.mean_all()?)?;
        let grad = self.actor.backward(&policy, &d_actions, alpha / b as f64)?;
        self.actor.adam(&grad, &self.actor_optimiser.next_step())?;
        let mean_log_prob = scalar(&policy.log_probs.mean_all()?)?;

        if let Temperature::Learned { log_alpha, optimiser, target_entropy } = &mut self.temperature {
            // α loss −mean(log α · (log π + target entropy)): its gradient in log α.
            let grad = -(mean_log_prob + *target_entropy);
            *log_alpha = optimiser.step(*log_alpha, grad);
        }

        self.target.soft_update_from(&self.critic, self.config.tau)?;
        Ok(UpdateInfo { critic_1_loss, critic_2_loss, actor_loss, alpha, entropy: -mean_log_prob, mean_q })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Var;

    #[test]
    fn twin_minimum_gradient_matches_autograd() {
        let device = Device::Cpu;
        let critic = TwinCritic::new(4, 2, &[6], &mut ChaCha8Rng::seed_from_u64(3), &device).unwrap();
        let obs = Tensor::from_vec((0..20).map(|i| (i as f32 * 0.37).sin()).collect::<Vec<_>>(), (5, 4), &device).unwrap();
        let actions = Var::from_tensor(&Tensor::from_vec((0..10).map(|i| (i as f32 * 0.71).cos()).collect::<Vec<_>>(), (5, 2), &device).unwrap()).unwrap();
        let (q_min, d_actions) = min_q_and_action_grad(&critic, &obs, actions.as_tensor()).unwrap();

        // The same with autograd, weights as plain tensors.
        let mlp = |m: &Mlp, x: &Tensor| -> Tensor {
            let mut h = x.clone();
            for (i, layer) in m.layers.iter().enumerate() {
                h = h.matmul(&layer.weight.value().unwrap()).unwrap().broadcast_add(&layer.bias.value().unwrap()).unwrap();
                if i + 1 < m.layers.len() {
                    h = h.relu().unwrap();
                }
            }
            h
        };
        let input = Tensor::cat(&[&obs, actions.as_tensor()], 1).unwrap();
        let min = mlp(&critic.q1, &input).minimum(&mlp(&critic.q2, &input)).unwrap();
        let loss = (min.mean_all().unwrap() * -1.0).unwrap();
        let grads = loss.backward().unwrap();
        let expected = grads.get(actions.as_tensor()).unwrap();
        let diff = (expected - &d_actions).unwrap().abs().unwrap().flatten_all().unwrap().max(0).unwrap().to_scalar::<f32>().unwrap();
        assert!(diff < 1e-6, "action gradient differs by {diff}");
        let q_diff = (min - q_min).unwrap().abs().unwrap().flatten_all().unwrap().max(0).unwrap().to_scalar::<f32>().unwrap();
        assert!(q_diff < 1e-6);
    }
}
