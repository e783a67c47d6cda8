//! `Sac`: acting, and one gradient step of critics, actor and (optionally) α.

use candle_core::{DType, Device, Result, Tensor};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use super::adam::{Adam, ScalarAdam};
use super::kernels::{apply, read};
use super::networks::{fill, set_critic_input, Actor, ActorGrad, ActorTrace, DenseGrad, Mlp, MlpTrace, TwinCritic, Wanted};
use super::{Alpha, Precision, SacConfig};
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

/// The buffers of one update for a batch size, made once.
struct Workspace {
    batch: usize,
    observations: Tensor,
    actions: Tensor,
    next_observations: Tensor,
    /// The actor's sample (next states for the target, then states for the actor's loss).
    policy: ActorTrace,
    /// One trace per critic (target, then critic step, then the actor's loss).
    critics: [MlpTrace; 2],
    y: Tensor,
    d_actions: Tensor,
    critic_grads: [Vec<DenseGrad>; 2],
    actor_grad: ActorGrad,
}

/// Soft Actor-Critic: actor, twin critics, target critics, optimisers and the agent's RNG.
pub struct Sac {
    config: SacConfig,
    /// The precision the products run in (the configured one, or f32 where AMX is missing).
    precision: Precision,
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
    workspace: Option<Workspace>,
    /// The actor's buffers for one observation (acting, evaluation).
    acting: ActorTrace,
}

/// Runs the two critics' halves of a step side by side: they are independent.
fn both<T: Send>(f1: impl FnOnce() -> Result<T> + Send, f2: impl FnOnce() -> Result<T> + Send) -> Result<(T, T)> {
    let (a, b) = rayon::join(f1, f2);
    Ok((a?, b?))
}

/// For critic inputs `[s | a]` already in `traces`: `min(Q1, Q2)(s, a)` per row, and into
/// `d_actions` the gradient of `−mean(min(Q1, Q2))` with respect to the actions (the minimum
/// routes each row's −1/B to the critic that gave it).
pub fn min_q_and_action_grad(critic: &TwinCritic, traces: &[MlpTrace; 2], obs_size: usize, d_actions: &Tensor) -> Result<Vec<f32>> {
    both(|| critic.q1.forward(&traces[0]), || critic.q2.forward(&traces[1]))?;
    let (q1, q2) = (traces[0].output(), traces[1].output());
    let rows = q1.dim(0)?;
    let share = -1.0 / rows as f32;
    apply("min routing", traces[0].output_grad(), &[q1, q2], |d, q| {
        for ((d, &a), &b) in d.iter_mut().zip(q[0]).zip(q[1]) {
            *d = if a <= b { share } else { 0.0 };
        }
        Ok(())
    })?;
    apply("min routing", traces[1].output_grad(), &[q1, q2], |d, q| {
        for ((d, &a), &b) in d.iter_mut().zip(q[0]).zip(q[1]) {
            *d = if a <= b { 0.0 } else { share };
        }
        Ok(())
    })?;
    both(|| critic.q1.backward(&traces[0], None, Wanted::Input), || critic.q2.backward(&traces[1], None, Wanted::Input))?;
    let width = traces[0].input.dim(1)?;
    apply("action gradient", d_actions, &[&traces[0].input_grad, &traces[1].input_grad], |d, g| {
        let act = width - obs_size;
        for (r, row) in d.chunks_exact_mut(act).enumerate() {
            let at = r * width + obs_size;
            for (i, d) in row.iter_mut().enumerate() {
                *d = g[0][at + i] + g[1][at + i];
            }
        }
        Ok(())
    })?;
    read("min q", &[q1, q2], |q| q[0].iter().zip(q[1]).map(|(&a, &b)| a.min(b)).collect())
}

impl Sac {
    /// Builds the networks from `seed`: the same seed gives the same parameters and the same
    /// stream of noise. bf16 products on a CPU without AMX fall back to f32, with a message.
    pub fn new(obs_size: usize, act_size: usize, config: SacConfig, seed: u64) -> Result<Sac> {
        let device = Device::Cpu;
        let precision = config.precision.effective();
        if precision != config.precision {
            let reason = crate::onednn::amx_unavailable().unwrap_or_default();
            eprintln!("sac.precision = \"{}\" asked, but {reason}; the products run in {}", config.precision.name(), precision.name());
        }
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let actor = Actor::new(obs_size, act_size, &config.hidden, config.log_std_bounds, precision, &mut rng, &device)?;
        let critic = TwinCritic::new(obs_size, act_size, &config.hidden, precision, &mut rng, &device)?;
        let target = critic.frozen_copy(&device)?;
        let temperature = match config.alpha {
            Alpha::Fixed { value } => Temperature::Fixed(value),
            Alpha::Auto { initial, learning_rate } => Temperature::Learned {
                log_alpha: initial.ln(),
                optimiser: ScalarAdam::new(learning_rate),
                target_entropy: -(act_size as f64),
            },
        };
        let acting = actor.trace(1, &device)?;
        Ok(Sac {
            actor_optimiser: Adam::new(config.actor_learning_rate),
            critic_optimiser: Adam::new(config.critic_learning_rate),
            config,
            precision,
            obs_size,
            act_size,
            actor,
            critic,
            target,
            temperature,
            rng,
            device,
            workspace: None,
            acting,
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
        // The networks' views were rebuilt; so are the buffers that cached them.
        self.workspace = None;
        self.acting = self.actor.trace(1, &self.device)?;
        Ok(())
    }

    pub fn config(&self) -> &SacConfig {
        &self.config
    }

    /// The precision the products run in.
    pub fn precision(&self) -> Precision {
        self.precision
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

    fn normal(&mut self, count: usize) -> Vec<f32> {
        (0..count).map(|_| StandardNormal.sample(&mut self.rng)).collect()
    }

    fn load_observation(&self, obs: &[f64]) -> Result<()> {
        let values: Vec<f32> = obs.iter().map(|&x| x as f32).collect();
        fill(&self.acting.trunk.input, &values)
    }

    fn acting_actions(&self) -> Result<Vec<f64>> {
        read("action", &[&self.acting.actions], |a| a[0].iter().map(|&x| f64::from(x)).collect())
    }

    /// A stochastic action for exploration.
    pub fn act(&mut self, obs: &[f64]) -> Result<Vec<f64>> {
        self.load_observation(obs)?;
        let noise = self.normal(self.act_size);
        fill(&self.acting.noise, &noise)?;
        self.actor.sample(&self.acting)?;
        self.acting_actions()
    }

    /// A uniformly random action in [-1, 1] from the agent's RNG (exploration before learning).
    pub fn random_action(&mut self) -> Vec<f64> {
        use rand::Rng;
        (0..self.act_size).map(|_| self.rng.random_range(-1.0..=1.0)).collect()
    }

    /// The deterministic action `tanh(μ(s))`, for evaluation.
    pub fn act_deterministic(&self, obs: &[f64]) -> Result<Vec<f64>> {
        self.actor.deterministic_action(&self.acting, obs)
    }

    /// `min(Q1, Q2)(s, a)` of the online critics for each row of `observations` / `actions`
    /// (row-major), without gradients: a diagnostic, on buffers of its own.
    pub fn min_q(&self, observations: &[f32], actions: &[f32]) -> Result<Vec<f32>> {
        let rows = observations.len() / self.obs_size;
        if rows == 0 || observations.len() != rows * self.obs_size || actions.len() != rows * self.act_size {
            candle_core::bail!("min_q: {} observation and {} action values for sizes {} and {}", observations.len(), actions.len(), self.obs_size, self.act_size);
        }
        let traces = [self.critic.q1.trace(rows, &self.device)?, self.critic.q2.trace(rows, &self.device)?];
        let observations = Tensor::from_slice(observations, (rows, self.obs_size), &self.device)?;
        let actions = Tensor::from_slice(actions, (rows, self.act_size), &self.device)?;
        for trace in &traces {
            set_critic_input(trace, &observations, &actions)?;
        }
        both(|| self.critic.q1.forward(&traces[0]), || self.critic.q2.forward(&traces[1]))?;
        read("min q", &[traces[0].output(), traces[1].output()], |q| q[0].iter().zip(q[1]).map(|(&a, &b)| a.min(b)).collect())
    }

    /// −log π(a|s) for one action a ~ π(·|s) per row of `observations` (row-major), the noise
    /// drawn from `rng`, without gradients: a diagnostic, on buffers of its own. Its mean over
    /// rows estimates the policy's entropy at those states.
    pub fn sampled_neg_log_prob(&self, observations: &[f32], rng: &mut impl rand::Rng) -> Result<Vec<f32>> {
        let rows = observations.len() / self.obs_size;
        if rows == 0 || observations.len() != rows * self.obs_size {
            candle_core::bail!("sampled_neg_log_prob: {} observation values for size {}", observations.len(), self.obs_size);
        }
        let trace = self.actor.trace(rows, &self.device)?;
        fill(&trace.trunk.input, observations)?;
        let noise: Vec<f32> = (0..rows * self.act_size).map(|_| StandardNormal.sample(rng)).collect();
        fill(&trace.noise, &noise)?;
        self.actor.sample(&trace)?;
        read("log π", &[&trace.log_probs], |lp| lp[0].iter().map(|&x| -x).collect())
    }

    /// The paper's augmentation: `x + N(0, (scale · mean|x|)²)` with one std for the batch.
    fn augmented(&mut self, x: &[f32]) -> Vec<f32> {
        if self.config.augmentation_scale == 0.0 {
            return x.to_vec();
        }
        let mean_abs = x.iter().map(|v| f64::from(v.abs())).sum::<f64>() / x.len().max(1) as f64;
        let std = (mean_abs * self.config.augmentation_scale) as f32;
        let noise = self.normal(x.len());
        x.iter().zip(noise).map(|(&v, n)| v + n * std).collect()
    }

    fn workspace(&mut self, batch: usize) -> Result<Workspace> {
        match self.workspace.take() {
            Some(ws) if ws.batch == batch => Ok(ws),
            _ => {
                let device = &self.device;
                let zeros = |cols: usize| Tensor::zeros((batch, cols), DType::F32, device);
                Ok(Workspace {
                    batch,
                    observations: zeros(self.obs_size)?,
                    actions: zeros(self.act_size)?,
                    next_observations: zeros(self.obs_size)?,
                    policy: self.actor.trace(batch, device)?,
                    critics: [self.critic.q1.trace(batch, device)?, self.critic.q2.trace(batch, device)?],
                    y: zeros(1)?,
                    d_actions: zeros(self.act_size)?,
                    critic_grads: [self.critic.q1.new_grads(device)?, self.critic.q2.new_grads(device)?],
                    actor_grad: self.actor.new_grad(device)?,
                })
            }
        }
    }

    /// One gradient step on a batch: critics, then actor, then α, then the soft target update.
    pub fn update(&mut self, batch: &Batch) -> Result<UpdateInfo> {
        let mut ws = self.workspace(batch.size)?;
        let result = self.update_in(batch, &mut ws);
        self.workspace = Some(ws);
        result
    }

    fn update_in(&mut self, batch: &Batch, ws: &mut Workspace) -> Result<UpdateInfo> {
        let (b, o) = (batch.size, self.obs_size);
        let observations = self.augmented(&batch.observations);
        let actions = self.augmented(&batch.actions);
        fill(&ws.observations, &observations)?;
        fill(&ws.actions, &actions)?;
        fill(&ws.next_observations, &batch.next_observations)?;
        let alpha = self.temperature.value();
        let next_noise = self.normal(b * self.act_size);
        let noise = self.normal(b * self.act_size);
        let (actor, critic, target) = (&self.actor, &self.critic, &self.target);
        let [c1, c2] = &ws.critics;

        // Target: y = r + mask·γ·(min Q′(s′, a′) − α log π(a′|s′)), a′ ~ π(·|s′).
        fill(&ws.policy.trunk.input, &batch.next_observations)?;
        fill(&ws.policy.noise, &next_noise)?;
        actor.sample(&ws.policy)?;
        both(
            || { set_critic_input(c1, &ws.next_observations, &ws.policy.actions)?; target.q1.forward(c1) },
            || { set_critic_input(c2, &ws.next_observations, &ws.policy.actions)?; target.q2.forward(c2) },
        )?;
        let (gamma, scale) = (self.config.gamma as f32, self.config.reward_scale as f32);
        apply("target", &ws.y, &[c1.output(), c2.output(), &ws.policy.log_probs], |y, x| {
            for (i, y) in y.iter_mut().enumerate() {
                let soft_value = x[0][i].min(x[1][i]) - alpha as f32 * x[2][i];
                *y = batch.rewards[i] * scale + batch.masks[i] * gamma * soft_value;
            }
            Ok(())
        })?;

        // Critics: minimise mse(Q1, y) + mse(Q2, y); d/dQ of mean((Q − y)²) is 2(Q − y)/B.
        let step = self.critic_optimiser.next_step();
        let [g1, g2] = &ws.critic_grads;
        let y = &ws.y;
        let critic_step = |q: &Mlp, trace: &MlpTrace, grads: &[DenseGrad]| -> Result<f64> {
            set_critic_input(trace, &ws.observations, &ws.actions)?;
            q.forward(trace)?;
            apply("critic error", trace.output_grad(), &[trace.output(), y], |d, x| {
                for ((d, &q), &y) in d.iter_mut().zip(x[0]).zip(x[1]) {
                    *d = 2.0 * (q - y) / b as f32;
                }
                Ok(())
            })?;
            let loss = read("critic loss", &[trace.output(), y], |x| {
                x[0].iter().zip(x[1]).map(|(&q, &y)| f64::from(q - y).powi(2)).sum::<f64>() / b as f64
            })?;
            q.backward(trace, Some(grads), Wanted::Parameters)?;
            q.adam(grads, &step)?;
            Ok(loss)
        };
        let (critic_1_loss, critic_2_loss) = both(|| critic_step(&critic.q1, c1, g1), || critic_step(&critic.q2, c2, g2))?;
        let mean_q = read("mean q", &[c1.output(), c2.output()], |q| {
            q[0].iter().zip(q[1]).map(|(&a, &b)| f64::from(a.min(b))).sum::<f64>() / b as f64
        })?;

        // Actor: minimise mean(α log π(a|s) − min(Q1, Q2)(s, a)), a ~ π(·|s), updated critics.
        fill(&ws.policy.trunk.input, &observations)?;
        fill(&ws.policy.noise, &noise)?;
        actor.sample(&ws.policy)?;
        set_critic_input(c1, &ws.observations, &ws.policy.actions)?;
        set_critic_input(c2, &ws.observations, &ws.policy.actions)?;
        let q_min = min_q_and_action_grad(critic, &ws.critics, o, &ws.d_actions)?;
        let (actor_loss, mean_log_prob) = read("actor loss", &[&ws.policy.log_probs], |lp| {
            let mean_lp = lp[0].iter().map(|&v| f64::from(v)).sum::<f64>() / b as f64;
            let mean_q_min = q_min.iter().map(|&v| f64::from(v)).sum::<f64>() / b as f64;
            (alpha * mean_lp - mean_q_min, mean_lp)
        })?;
        actor.backward(&ws.policy, &ws.d_actions, alpha / b as f64, &ws.actor_grad)?;
        actor.adam(&ws.actor_grad, &self.actor_optimiser.next_step())?;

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
        let critic = TwinCritic::new(4, 2, &[6], Precision::F32, &mut ChaCha8Rng::seed_from_u64(3), &device).unwrap();
        let obs = Tensor::from_vec((0..20).map(|i| (i as f32 * 0.37).sin()).collect::<Vec<_>>(), (5, 4), &device).unwrap();
        let actions = Var::from_tensor(&Tensor::from_vec((0..10).map(|i| (i as f32 * 0.71).cos()).collect::<Vec<_>>(), (5, 2), &device).unwrap()).unwrap();
        let traces = [critic.q1.trace(5, &device).unwrap(), critic.q2.trace(5, &device).unwrap()];
        for t in &traces {
            set_critic_input(t, &obs, actions.as_tensor()).unwrap();
        }
        let d_actions = Tensor::zeros((5, 2), DType::F32, &device).unwrap();
        let q_min = min_q_and_action_grad(&critic, &traces, 4, &d_actions).unwrap();

        // The same with autograd, weights as plain tensors.
        let mlp = plain_forward;
        let input = Tensor::cat(&[&obs, actions.as_tensor()], 1).unwrap();
        let min = mlp(&critic.q1, &input).minimum(&mlp(&critic.q2, &input)).unwrap();
        let loss = (min.mean_all().unwrap() * -1.0).unwrap();
        let grads = loss.backward().unwrap();
        let expected = grads.get(actions.as_tensor()).unwrap();
        let diff = (expected - &d_actions).unwrap().abs().unwrap().flatten_all().unwrap().max(0).unwrap().to_scalar::<f32>().unwrap();
        assert!(diff < 1e-6, "action gradient differs by {diff}");
        let min: Vec<f32> = min.flatten_all().unwrap().to_vec1().unwrap();
        assert!(min.iter().zip(&q_min).all(|(a, b)| (a - b).abs() < 1e-6));
    }

    /// An MLP's forward pass with plain tensor operations (ReLU between layers).
    fn plain_forward(m: &Mlp, x: &Tensor) -> Tensor {
        let mut h = x.clone();
        for (i, layer) in m.layers.iter().enumerate() {
            h = h.matmul(layer.weight.value()).unwrap().broadcast_add(layer.bias.value()).unwrap();
            if i + 1 < m.layers.len() {
                h = h.relu().unwrap();
            }
        }
        h
    }

    #[test]
    fn min_q_is_the_twin_minimum_of_the_online_critics() {
        let config = SacConfig { hidden: vec![6], precision: Precision::F32, ..SacConfig::paper() };
        let agent = Sac::new(4, 2, config, 7).unwrap();
        let obs: Vec<f32> = (0..20).map(|i| (i as f32 * 0.37).sin()).collect();
        let actions: Vec<f32> = (0..10).map(|i| (i as f32 * 0.71).cos()).collect();
        let q = agent.min_q(&obs, &actions).unwrap();
        let device = Device::Cpu;
        let input = Tensor::cat(&[&Tensor::from_slice(&obs, (5, 4), &device).unwrap(), &Tensor::from_slice(&actions, (5, 2), &device).unwrap()], 1).unwrap();
        let (q1, q2) = (plain_forward(&agent.critic().q1, &input), plain_forward(&agent.critic().q2, &input));
        let expected: Vec<f32> = q1.minimum(&q2).unwrap().flatten_all().unwrap().to_vec1().unwrap();
        assert_eq!(q.len(), 5);
        assert!(q.iter().zip(&expected).all(|(a, b)| (a - b).abs() < 1e-5), "{q:?} against {expected:?}");
        assert!(agent.min_q(&obs[..19], &actions).is_err(), "a partial row is refused");
    }

    #[test]
    fn sampled_neg_log_prob_is_the_squashed_gaussians_formula_on_the_drawn_noise() {
        let config = SacConfig { hidden: vec![6], precision: Precision::F32, ..SacConfig::paper() };
        let agent = Sac::new(4, 2, config, 7).unwrap();
        let obs: Vec<f32> = (0..20).map(|i| (i as f32 * 0.37).sin()).collect();
        let got = agent.sampled_neg_log_prob(&obs, &mut ChaCha8Rng::seed_from_u64(3)).unwrap();
        // The same noise, drawn again, through the heads computed with plain tensor ops.
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let noise: Vec<f32> = (0..10).map(|_| StandardNormal.sample(&mut rng)).collect();
        let actor = agent.actor();
        let dense = |d: &super::super::networks::Dense, x: &Tensor| x.matmul(d.weight.value()).unwrap().broadcast_add(d.bias.value()).unwrap();
        let mut h = Tensor::from_slice(&obs, (5, 4), &Device::Cpu).unwrap();
        for layer in &actor.trunk.layers {
            h = dense(layer, &h).relu().unwrap();
        }
        let mu: Vec<f32> = dense(&actor.mean, &h).flatten_all().unwrap().to_vec1().unwrap();
        let log_std: Vec<f32> = dense(&actor.log_std, &h).flatten_all().unwrap().to_vec1().unwrap();
        for (row, &value) in got.iter().enumerate() {
            let mut log_prob = 0.0f64;
            for i in row * 2..row * 2 + 2 {
                let ls = f64::from(log_std[i]).clamp(-20.0, 2.0);
                let a = (f64::from(mu[i]) + ls.exp() * f64::from(noise[i])).tanh();
                log_prob += -0.5 * f64::from(noise[i]).powi(2) - ls - 0.5 * (2.0 * std::f64::consts::PI).ln() - (1.0 - a * a + 1e-6).ln();
            }
            assert!((f64::from(value) + log_prob).abs() < 1e-4, "row {row}: {value} against {}", -log_prob);
        }
        assert_eq!(got, agent.sampled_neg_log_prob(&obs, &mut ChaCha8Rng::seed_from_u64(3)).unwrap(), "the same noise, the same values");
        assert!(agent.sampled_neg_log_prob(&obs[..19], &mut rng).is_err(), "a partial row is refused");
    }
}
