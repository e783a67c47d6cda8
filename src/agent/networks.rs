//! The actor and the twin critics, with explicit forward and backward passes on candle tensors.
//!
//! Why not candle's autograd: its backward pass computes every gradient of every operand
//! (critic weight gradients in the actor's loss, gradients of the input data) and accumulates
//! each into a fresh zero tensor; on these small networks that bookkeeping cost as much as the
//! arithmetic. Here each backward computes only what the update uses. The tests check every
//! gradient against candle's autograd.
//!
//! Parameters are created from a seeded RNG, layer by layer in a fixed order, so the same seed
//! gives the same networks (candle's own initialisers are unseeded on the CPU).

use candle_core::{DType, Device, Result, Tensor, D};
use rand::Rng;

use super::kernels::{AdamStep, BiasActivation, ReluBackward, SoftUpdate, SumRows};

/// A parameter; trained ones carry their Adam moments packed behind the value in one storage,
/// `[value | first moment | second moment]`, so one fused pass updates all three.
pub struct Param {
    state: Tensor,
    len: usize,
    dims: Vec<usize>,
}

impl Param {
    fn new(values: Vec<f32>, dims: &[usize], trained: bool, device: &Device) -> Result<Param> {
        let len = values.len();
        let mut state = values;
        if trained {
            state.resize(3 * len, 0.0);
        }
        let stored = state.len();
        Ok(Param { state: Tensor::from_vec(state, stored, device)?, len, dims: dims.to_vec() })
    }

    /// The value, a view into the state.
    pub fn value(&self) -> Result<Tensor> {
        self.state.narrow(0, 0, self.len)?.reshape(self.dims.as_slice())
    }

    /// The value's elements, copied out.
    pub fn to_vec(&self) -> Result<Vec<f32>> {
        self.state.narrow(0, 0, self.len)?.to_vec1::<f32>()
    }

    fn adam(&self, grad: &Tensor, step: &AdamStep) -> Result<()> {
        self.state.inplace_op2(&grad.flatten_all()?.contiguous()?, step)
    }

    fn soft_update_from(&self, source: &Param, tau: f64) -> Result<()> {
        self.state.narrow(0, 0, self.len)?.inplace_op2(&source.state.narrow(0, 0, source.len)?, &SoftUpdate { tau: tau as f32 })
    }

    /// The whole state (the value, and for a trained parameter its Adam moments), copied out.
    pub fn state_vec(&self) -> Result<Vec<f32>> {
        self.state.to_vec1::<f32>()
    }

    /// Replaces the state with one [`Param::state_vec`] gave for a parameter of this shape.
    pub fn set_state_vec(&mut self, values: Vec<f32>) -> Result<()> {
        let stored = self.state.dims1()?;
        if values.len() != stored {
            candle_core::bail!("a saved parameter of {} values for one of {stored}", values.len());
        }
        self.state = Tensor::from_vec(values, stored, self.state.device())?;
        Ok(())
    }

    /// A copy without optimiser state (target networks).
    fn frozen_copy(&self, device: &Device) -> Result<Param> {
        Param::new(self.to_vec()?, &self.dims, false, device)
    }
}

/// Gradients of one dense layer.
pub struct DenseGrad {
    pub weight: Tensor,
    pub bias: Tensor,
}

/// A dense layer `y = x W + b`, with `W` stored as (fan_in, fan_out): the matrix multiply is
/// about 1.6× faster with a contiguous right-hand side than with a transposed one, and the
/// forward pass is the most frequent use.
pub struct Dense {
    pub weight: Param,
    pub bias: Param,
}

impl Dense {
    /// Xavier-uniform weights (±√(6 / (fan_in + fan_out))) and zero biases.
    pub fn new<R: Rng>(fan_in: usize, fan_out: usize, rng: &mut R, device: &Device) -> Result<Dense> {
        let limit = (6.0 / (fan_in + fan_out) as f64).sqrt();
        let weights: Vec<f32> = (0..fan_in * fan_out).map(|_| rng.random_range(-limit..limit) as f32).collect();
        Ok(Dense {
            weight: Param::new(weights, &[fan_in, fan_out], true, device)?,
            bias: Param::new(vec![0.0; fan_out], &[fan_out], true, device)?,
        })
    }

    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        self.forward_activated(x, false)
    }

    /// `x W + b`, then ReLU if `relu`; bias and activation in one pass over the product.
    fn forward_activated(&self, x: &Tensor, relu: bool) -> Result<Tensor> {
        let z = x.matmul(&self.weight.value()?)?;
        z.inplace_op2(&self.bias.value()?, &BiasActivation { relu })?;
        Ok(z)
    }

    /// Gradient of the parameters given the layer's input `x` and the gradient at its output.
    fn parameter_grad(&self, x: &Tensor, dz: &Tensor) -> Result<DenseGrad> {
        Ok(DenseGrad { weight: x.t()?.matmul(dz)?, bias: dz.contiguous()?.apply_op1_no_bwd(&SumRows)? })
    }

    /// Gradient at the layer's input.
    fn input_grad(&self, dz: &Tensor) -> Result<Tensor> {
        dz.matmul(&self.weight.value()?.t()?)
    }

    fn adam(&self, grad: &DenseGrad, step: &AdamStep) -> Result<()> {
        self.weight.adam(&grad.weight, step)?;
        self.bias.adam(&grad.bias, step)
    }

    fn params(&self) -> [&Param; 2] {
        [&self.weight, &self.bias]
    }

    fn frozen_copy(&self, device: &Device) -> Result<Dense> {
        Ok(Dense { weight: self.weight.frozen_copy(device)?, bias: self.bias.frozen_copy(device)? })
    }
}

/// Dense layers with ReLU between them (none after the last).
pub struct Mlp {
    pub layers: Vec<Dense>,
}

/// What a forward pass keeps for the backward pass: each layer's input.
pub struct MlpTrace {
    inputs: Vec<Tensor>,
    pub output: Tensor,
}

/// Which gradients a backward pass computes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Wanted {
    /// Parameter gradients (to train this network).
    Parameters,
    /// Only the gradient at the input (to train what feeds it).
    Input,
}

impl Mlp {
    /// Every parameter, in a fixed order (layer by layer, weight then bias).
    pub fn params_mut(&mut self) -> Vec<&mut Param> {
        self.layers.iter_mut().flat_map(|l| [&mut l.weight, &mut l.bias]).collect()
    }

    pub fn new<R: Rng>(sizes: &[usize], rng: &mut R, device: &Device) -> Result<Mlp> {
        Ok(Mlp { layers: sizes.windows(2).map(|w| Dense::new(w[0], w[1], rng, device)).collect::<Result<_>>()? })
    }

    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        Ok(self.forward_traced(x)?.output)
    }

    pub fn forward_traced(&self, x: &Tensor) -> Result<MlpTrace> {
        let mut inputs = Vec::with_capacity(self.layers.len());
        let mut h = x.clone();
        for (i, layer) in self.layers.iter().enumerate() {
            let z = layer.forward_activated(&h, i + 1 < self.layers.len())?;
            inputs.push(h);
            h = z;
        }
        Ok(MlpTrace { inputs, output: h })
    }

    /// Back-propagates `d_output`; returns the parameter gradients (first layer first) if
    /// asked for, and the gradient at the input if asked for.
    pub fn backward(&self, trace: &MlpTrace, d_output: &Tensor, wanted: Wanted) -> Result<(Vec<DenseGrad>, Option<Tensor>)> {
        let mut grads = Vec::new();
        let mut dz = d_output.clone();
        for (i, layer) in self.layers.iter().enumerate().rev() {
            if wanted == Wanted::Parameters {
                grads.push(layer.parameter_grad(&trace.inputs[i], &dz)?);
            }
            if i == 0 {
                break;
            }
            let dx = layer.input_grad(&dz)?;
            // inputs[i] is ReLU's output of the layer below.
            dx.inplace_op2(&trace.inputs[i], &ReluBackward)?;
            dz = dx;
        }
        grads.reverse();
        let input_grad = match wanted {
            Wanted::Input => Some(self.layers[0].input_grad(&dz)?),
            Wanted::Parameters => None,
        };
        Ok((grads, input_grad))
    }

    pub fn adam(&self, grads: &[DenseGrad], step: &AdamStep) -> Result<()> {
        self.layers.iter().zip(grads).try_for_each(|(layer, grad)| layer.adam(grad, step))
    }

    pub fn params(&self) -> Vec<&Param> {
        self.layers.iter().flat_map(|l| l.params()).collect()
    }

    pub fn frozen_copy(&self, device: &Device) -> Result<Mlp> {
        Ok(Mlp { layers: self.layers.iter().map(|l| l.frozen_copy(device)).collect::<Result<_>>()? })
    }

    /// `self ← τ·online + (1 − τ)·self`, parameter by parameter (same layout by construction).
    pub fn soft_update_from(&self, online: &Mlp, tau: f64) -> Result<()> {
        self.params().iter().zip(online.params()).try_for_each(|(t, s)| t.soft_update_from(s, tau))
    }
}

const HALF_LOG_TWO_PI: f64 = 0.918_938_533_204_672_7;
/// Keeps `log(1 − tanh² u)` finite when |tanh u| reaches 1 in f32.
const TANH_EPSILON: f64 = 1e-6;

/// The tanh-squashed Gaussian policy: a ReLU trunk, then mean and log-std heads.
pub struct Actor {
    pub trunk: Mlp,
    pub mean: Dense,
    pub log_std: Dense,
    pub log_std_bounds: [f64; 2],
}

/// A policy sample with what its backward pass needs.
pub struct ActorTrace {
    trunk: MlpTrace,
    features: Tensor,
    log_std_raw: Tensor,
    log_std: Tensor,
    noise: Tensor,
    /// (batch, action), in [-1, 1].
    pub actions: Tensor,
    /// (batch, 1)
    pub log_probs: Tensor,
}

/// Gradients of the actor's parameters.
pub struct ActorGrad {
    trunk: Vec<DenseGrad>,
    mean: DenseGrad,
    log_std: DenseGrad,
}

impl Actor {
    pub fn params_mut(&mut self) -> Vec<&mut Param> {
        let mut out = self.trunk.params_mut();
        out.extend([&mut self.mean.weight, &mut self.mean.bias, &mut self.log_std.weight, &mut self.log_std.bias]);
        out
    }

    pub fn new<R: Rng>(obs: usize, act: usize, hidden: &[usize], log_std_bounds: [f64; 2], rng: &mut R, device: &Device) -> Result<Actor> {
        let sizes: Vec<usize> = std::iter::once(obs).chain(hidden.iter().copied()).collect();
        let trunk = Mlp::new(&sizes, rng, device)?;
        let width = *sizes.last().expect("at least the input size");
        Ok(Actor { trunk, mean: Dense::new(width, act, rng, device)?, log_std: Dense::new(width, act, rng, device)?, log_std_bounds })
    }

    /// Reparameterised sample `a = tanh(μ + σ·ε)` with `ε` given (batch, action), and
    /// `log π(a|s) = Σ [−ε²/2 − log σ − log √(2π) − log(1 − a² + 10⁻⁶)]`.
    pub fn sample(&self, obs: &Tensor, noise: &Tensor) -> Result<ActorTrace> {
        let trunk = self.trunk.forward_traced(obs)?;
        // ReLU after the trunk's last hidden layer, none after the heads.
        let features = trunk.output.relu()?;
        let mean = self.mean.forward(&features)?;
        let log_std_raw = self.log_std.forward(&features)?;
        let log_std = log_std_raw.clamp(self.log_std_bounds[0], self.log_std_bounds[1])?;
        let actions = (&mean + (log_std.exp()? * noise)?)?.tanh()?;
        let gaussian = ((noise.sqr()? * -0.5)? - &log_std)?.affine(1.0, -HALF_LOG_TWO_PI)?;
        let squash = actions.sqr()?.affine(-1.0, 1.0 + TANH_EPSILON)?.log()?;
        let log_probs = (gaussian - squash)?.sum_keepdim(D::Minus1)?;
        Ok(ActorTrace { trunk, features, log_std_raw, log_std, noise: noise.clone(), actions, log_probs })
    }

    /// The deterministic action `tanh(μ)` (evaluation).
    pub fn mean_action(&self, obs: &Tensor) -> Result<Tensor> {
        self.mean.forward(&self.trunk.forward(obs)?.relu()?)?.tanh()
    }

    /// Gradients of a loss `L` that depends on the sample through `d_actions = ∂L/∂a`
    /// (batch, action) and on each log-probability with the same weight `d_log_prob`.
    pub fn backward(&self, trace: &ActorTrace, d_actions: &Tensor, d_log_prob: f64) -> Result<ActorGrad> {
        let a = &trace.actions;
        let one_minus_a2 = a.sqr()?.affine(-1.0, 1.0)?;
        // ∂/∂a of −log(1 − a² + δ) is 2a / (1 − a² + δ).
        let squash_grad = ((a * 2.0)? / one_minus_a2.affine(1.0, TANH_EPSILON)?)?;
        let d_a = (d_actions + (squash_grad * d_log_prob)?)?;
        let d_pre_tanh = (d_a * one_minus_a2)?;
        let d_mean = d_pre_tanh.clone();
        // u = μ + σε with σ = exp(log σ), and log π has a −log σ term of its own.
        let d_log_std = ((&d_pre_tanh * (trace.log_std.exp()? * &trace.noise)?)? - d_log_prob)?;
        // The clamp passes gradient where it did not bind (bounds included, as PyTorch's).
        let unclamped = trace.log_std_raw.eq(&trace.log_std)?.to_dtype(DType::F32)?;
        let d_log_std = (d_log_std * unclamped)?;
        let mean_grad = self.mean.parameter_grad(&trace.features, &d_mean)?;
        let log_std_grad = self.log_std.parameter_grad(&trace.features, &d_log_std)?;
        let d_features = (self.mean.input_grad(&d_mean)? + self.log_std.input_grad(&d_log_std)?)?;
        d_features.inplace_op2(&trace.features, &ReluBackward)?;
        let (trunk, _) = self.trunk.backward(&trace.trunk, &d_features, Wanted::Parameters)?;
        Ok(ActorGrad { trunk, mean: mean_grad, log_std: log_std_grad })
    }

    pub fn adam(&self, grad: &ActorGrad, step: &AdamStep) -> Result<()> {
        self.trunk.adam(&grad.trunk, step)?;
        self.mean.adam(&grad.mean, step)?;
        self.log_std.adam(&grad.log_std, step)
    }

    pub fn params(&self) -> Vec<&Param> {
        let mut params = self.trunk.params();
        params.extend(self.mean.params());
        params.extend(self.log_std.params());
        params
    }
}

/// Two independent Q-networks over `[observation, action]`.
pub struct TwinCritic {
    pub q1: Mlp,
    pub q2: Mlp,
}

impl TwinCritic {
    pub fn params_mut(&mut self) -> Vec<&mut Param> {
        let mut out = self.q1.params_mut();
        out.extend(self.q2.params_mut());
        out
    }

    pub fn new<R: Rng>(obs: usize, act: usize, hidden: &[usize], rng: &mut R, device: &Device) -> Result<TwinCritic> {
        let sizes: Vec<usize> = std::iter::once(obs + act).chain(hidden.iter().copied()).chain(std::iter::once(1)).collect();
        Ok(TwinCritic { q1: Mlp::new(&sizes, rng, device)?, q2: Mlp::new(&sizes, rng, device)? })
    }

    /// The target networks' starting point: a hard copy, without optimiser state.
    pub fn frozen_copy(&self, device: &Device) -> Result<TwinCritic> {
        Ok(TwinCritic { q1: self.q1.frozen_copy(device)?, q2: self.q2.frozen_copy(device)? })
    }

    pub fn soft_update_from(&self, online: &TwinCritic, tau: f64) -> Result<()> {
        self.q1.soft_update_from(&online.q1, tau)?;
        self.q2.soft_update_from(&online.q2, tau)
    }

    pub fn params(&self) -> Vec<&Param> {
        let mut params = self.q1.params();
        params.extend(self.q2.params());
        params
    }
}

/// Elements in a set of parameters.
pub fn parameter_count(params: &[&Param]) -> usize {
    params.iter().map(|p| p.len).sum()
}

#[cfg(test)]
mod tests {
    //! Every hand-written gradient against candle's autograd on the same values.
    use super::*;
    use candle_core::Var;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn random(rows: usize, cols: usize, seed: u64) -> Tensor {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let values: Vec<f32> = (0..rows * cols).map(|_| rng.random_range(-1.0f32..1.0)).collect();
        Tensor::from_vec(values, (rows, cols), &Device::Cpu).unwrap()
    }

    fn vars_of(params: &[&Param]) -> Vec<Var> {
        params.iter().map(|p| Var::from_tensor(&p.value().unwrap().copy().unwrap()).unwrap()).collect()
    }

    /// The MLP's forward pass written with autograd-tracked candle ops: (W, b) pairs in order.
    fn oracle_mlp(vars: &[Var], x: &Tensor) -> Tensor {
        let layers = vars.len() / 2;
        let mut h = x.clone();
        for l in 0..layers {
            h = h.matmul(vars[2 * l].as_tensor()).unwrap().broadcast_add(vars[2 * l + 1].as_tensor()).unwrap();
            if l + 1 < layers {
                h = h.relu().unwrap();
            }
        }
        h
    }

    fn max_diff(a: &Tensor, b: &Tensor) -> f32 {
        (a - b).unwrap().abs().unwrap().flatten_all().unwrap().max(0).unwrap().to_scalar::<f32>().unwrap()
    }

    fn flat_grads(grads: &[DenseGrad]) -> Vec<Tensor> {
        grads.iter().flat_map(|g| [g.weight.clone(), g.bias.clone()]).collect()
    }

    #[test]
    fn mlp_gradients_match_autograd() {
        let device = Device::Cpu;
        let mlp = Mlp::new(&[5, 7, 6, 3], &mut ChaCha8Rng::seed_from_u64(1), &device).unwrap();
        let x = random(4, 5, 2);
        let weights = random(4, 3, 3);
        let trace = mlp.forward_traced(&x).unwrap();
        let (grads, none) = mlp.backward(&trace, &weights, Wanted::Parameters).unwrap();
        assert!(none.is_none());

        let vars = vars_of(&mlp.params());
        let x_var = Var::from_tensor(&x).unwrap();
        let out = oracle_mlp(&vars, x_var.as_tensor());
        assert!(max_diff(&out, &trace.output) < 1e-6);
        let oracle = (out * &weights).unwrap().sum_all().unwrap().backward().unwrap();
        for (var, mine) in vars.iter().zip(flat_grads(&grads)) {
            let expected = oracle.get(var.as_tensor()).unwrap();
            assert!(max_diff(expected, &mine) < 1e-5, "parameter gradient differs by {}", max_diff(expected, &mine));
        }
        let (_, input) = mlp.backward(&trace, &weights, Wanted::Input).unwrap();
        assert!(max_diff(oracle.get(x_var.as_tensor()).unwrap(), &input.unwrap()) < 1e-5);
    }

    #[test]
    fn actor_gradients_match_autograd_with_the_clamp_binding() {
        let device = Device::Cpu;
        // Narrow log-std bounds so that the clamp binds on some entries.
        let actor = Actor::new(5, 3, &[8, 8], [-0.05, 0.05], &mut ChaCha8Rng::seed_from_u64(4), &device).unwrap();
        let obs = random(6, 5, 5);
        let noise = random(6, 3, 6);
        let d_actions = random(6, 3, 7);
        let d_log_prob = 0.37;
        let trace = actor.sample(&obs, &noise).unwrap();
        let grad = actor.backward(&trace, &d_actions, d_log_prob).unwrap();

        let vars = vars_of(&actor.params());
        let trunk_vars = &vars[..actor.trunk.layers.len() * 2];
        let features = oracle_mlp(trunk_vars, &obs).relu().unwrap();
        let head = |w: &Var, b: &Var| features.matmul(w.as_tensor()).unwrap().broadcast_add(b.as_tensor()).unwrap();
        let n = vars.len();
        let mean = head(&vars[n - 4], &vars[n - 3]);
        let log_std = head(&vars[n - 2], &vars[n - 1]).clamp(-0.05, 0.05).unwrap();
        let clamped = (log_std.flatten_all().unwrap().abs().unwrap().ge(0.05 - 1e-7).unwrap().to_dtype(DType::F32).unwrap())
            .sum_all().unwrap().to_scalar::<f32>().unwrap();
        assert!(clamped > 0.0, "the test must exercise the clamp");
        let actions = (&mean + (log_std.exp().unwrap() * &noise).unwrap()).unwrap().tanh().unwrap();
        let gaussian = ((noise.sqr().unwrap() * -0.5).unwrap() - &log_std).unwrap().affine(1.0, -HALF_LOG_TWO_PI).unwrap();
        let squash = actions.sqr().unwrap().affine(-1.0, 1.0 + TANH_EPSILON).unwrap().log().unwrap();
        let log_probs = (gaussian - squash).unwrap().sum_keepdim(D::Minus1).unwrap();
        assert!(max_diff(&actions, &trace.actions) < 1e-6);
        assert!(max_diff(&log_probs, &trace.log_probs) < 1e-5);
        let loss = ((&actions * &d_actions).unwrap().sum_all().unwrap() + (log_probs.sum_all().unwrap() * d_log_prob).unwrap()).unwrap();
        let oracle = loss.backward().unwrap();
        let mut mine = flat_grads(&grad.trunk);
        mine.extend([grad.mean.weight.clone(), grad.mean.bias.clone(), grad.log_std.weight.clone(), grad.log_std.bias.clone()]);
        for (i, (var, mine)) in vars.iter().zip(mine).enumerate() {
            let expected = oracle.get(var.as_tensor()).unwrap();
            assert!(max_diff(expected, &mine) < 1e-5, "parameter {i}: gradient differs by {}", max_diff(expected, &mine));
        }
    }

    #[test]
    fn same_seed_same_parameters_and_soft_update_mixes() {
        let device = Device::Cpu;
        let make = |seed| TwinCritic::new(4, 2, &[8, 8], &mut ChaCha8Rng::seed_from_u64(seed), &device).unwrap();
        let flat = |c: &TwinCritic| -> Vec<f32> { c.params().iter().flat_map(|p| p.to_vec().unwrap()).collect() };
        let (a, b, other) = (make(7), make(7), make(8));
        assert_eq!(flat(&a), flat(&b));
        assert_ne!(flat(&a), flat(&other));
        let target = other.frozen_copy(&device).unwrap();
        let before = flat(&target);
        target.soft_update_from(&a, 0.25).unwrap();
        for ((t, s), o) in flat(&target).iter().zip(flat(&a)).zip(before) {
            assert!((t - (0.25 * s + 0.75 * o)).abs() < 1e-6);
        }
        assert_eq!(flat(&other), flat(&other.frozen_copy(&device).unwrap()), "the copy has the same values");
        assert_eq!(parameter_count(&a.params()), 2 * ((6 * 8 + 8) + (8 * 8 + 8) + (8 + 1)));
    }

    #[test]
    fn adam_kernel_matches_the_textbook_step() {
        let device = Device::Cpu;
        let param = Param::new(vec![1.0, -2.0, 0.5], &[3], true, &device).unwrap();
        let grad = Tensor::from_slice(&[0.5f32, -1.0, 0.0], 3, &device).unwrap();
        let mut adam = super::super::adam::Adam::new(0.1);
        param.adam(&grad, &adam.next_step()).unwrap();
        // Step one: m̂ = g, v̂ = g², so each parameter moves by lr·sign(g) (0 where g = 0).
        let after = param.to_vec().unwrap();
        for (got, want) in after.iter().zip([0.9f32, -1.9, 0.5]) {
            assert!((got - want).abs() < 1e-6, "{after:?}");
        }
    }
}
