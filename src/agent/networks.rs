//! The actor and the twin critics, with explicit forward and backward passes that write into
//! buffers made once ("traces"), so an update allocates nothing.
//!
//! Why not candle's autograd: its backward pass computes every gradient of every operand
//! (critic weight gradients in the actor's loss, gradients of the input data) and accumulates
//! each into a fresh zero tensor; on these small networks that bookkeeping cost as much as the
//! arithmetic. Here each backward computes only what the update uses, and the tests check
//! every gradient against candle's autograd.
//!
//! Products run through oneDNN (`matmul`), in f32 or with bf16 inputs ([`Precision`]); in
//! bf16 each weight keeps a bf16 mirror that the optimiser and the soft update refresh, while
//! the values, Adam's moments and every element-wise step stay f32.
//!
//! Parameters are created from a seeded RNG, layer by layer in a fixed order, so the same seed
//! gives the same networks (candle's own initialisers are unseeded on the CPU).

use candle_core::{bail, DType, Device, Result, Tensor};
use rand::Rng;

use super::config::Precision;
use super::kernels::{apply, concat_columns, read, relu_backward, soft_update, sum_rows, AdamStep};
use super::matmul::{Mirror, Site, Weights};

/// A parameter; trained ones carry their Adam moments packed behind the value in one storage,
/// `[value | first moment | second moment]`, so one fused pass updates all three.
pub struct Param {
    state: Tensor,
    /// The value: a view of the state's first `len` elements, shaped `dims`.
    value: Tensor,
    /// A matrix's value read transposed (a view made once; the input gradient's operand).
    value_t: Option<Tensor>,
    /// The bf16 copy that bf16 products read (weights of bf16 networks).
    mirror: Option<Mirror>,
    len: usize,
    dims: Vec<usize>,
}

impl Param {
    fn new(values: Vec<f32>, dims: &[usize], trained: bool, mirrored: bool, device: &Device) -> Result<Param> {
        let len = values.len();
        let mirror = mirrored.then(|| Mirror::new(dims[0], dims.get(1).copied().unwrap_or(1), &values));
        let mut state = values;
        if trained {
            state.resize(3 * len, 0.0);
        }
        let stored = state.len();
        let state = Tensor::from_vec(state, stored, device)?;
        let (value, value_t) = Param::views(&state, len, dims)?;
        Ok(Param { state, value, value_t, mirror, len, dims: dims.to_vec() })
    }

    fn views(state: &Tensor, len: usize, dims: &[usize]) -> Result<(Tensor, Option<Tensor>)> {
        let value = state.narrow(0, 0, len)?.reshape(dims)?;
        let value_t = if dims.len() == 2 { Some(value.t()?) } else { None };
        Ok((value, value_t))
    }

    /// The value (a view into the state).
    pub fn value(&self) -> &Tensor {
        &self.value
    }

    /// The value's elements, copied out.
    pub fn to_vec(&self) -> Result<Vec<f32>> {
        self.value.flatten_all()?.to_vec1::<f32>()
    }

    /// How a product reads this parameter (a matrix) as its right-hand side.
    fn as_weights(&self, transposed: bool, precision: Precision) -> Result<Weights<'_>> {
        Ok(match (precision, &self.mirror) {
            (Precision::Bf16, Some(mirror)) => Weights::Mirror { mirror, transposed },
            _ if transposed => Weights::Tensor(self.value_t.as_ref().ok_or_else(|| candle_core::Error::Msg("a vector read as a matrix".into()))?),
            _ => Weights::Tensor(&self.value),
        })
    }

    fn refresh_mirror(&self, value: &[f32]) {
        if let Some(mirror) = &self.mirror {
            mirror.refresh(value);
        }
    }

    fn adam(&self, grad: &Tensor, step: &AdamStep) -> Result<()> {
        apply("adam", &self.state, &[grad], |state, grad| {
            let mut mirror = self.mirror.as_ref().map(Mirror::lock);
            step.apply(state, grad[0], mirror.as_deref_mut().map(Vec::as_mut_slice))
        })
    }

    fn soft_update_from(&self, source: &Param, tau: f64) -> Result<()> {
        apply("soft update", &self.value, &[&source.value], |target, source| {
            let mut mirror = self.mirror.as_ref().map(Mirror::lock);
            soft_update(target, source[0], tau as f32, mirror.as_deref_mut().map(Vec::as_mut_slice))
        })
    }

    /// The shape of the value (a weight is (fan_in, fan_out)).
    pub fn dims(&self) -> &[usize] {
        &self.dims
    }

    /// Replaces the value (a saved policy's), keeping the state's layout; Adam's moments, if
    /// any, are zeroed: a loaded network acts, it does not go on training.
    pub fn set_value(&mut self, values: &[f32]) -> Result<()> {
        if values.len() != self.len {
            bail!("a value of {} elements for a parameter of shape {:?}", values.len(), self.dims);
        }
        let mut state = values.to_vec();
        state.resize(self.state.dims1()?, 0.0);
        self.set_state_vec(state)
    }

    /// The whole state (the value, and for a trained parameter its Adam moments), copied out.
    pub fn state_vec(&self) -> Result<Vec<f32>> {
        self.state.to_vec1::<f32>()
    }

    /// Replaces the state with one [`Param::state_vec`] gave for a parameter of this shape.
    pub fn set_state_vec(&mut self, values: Vec<f32>) -> Result<()> {
        let stored = self.state.dims1()?;
        if values.len() != stored {
            bail!("a saved parameter of {} values for one of {stored}", values.len());
        }
        self.refresh_mirror(&values[..self.len]);
        self.state = Tensor::from_vec(values, stored, self.state.device())?;
        (self.value, self.value_t) = Param::views(&self.state, self.len, &self.dims)?;
        Ok(())
    }

    /// A copy without optimiser state (target networks).
    fn frozen_copy(&self, device: &Device) -> Result<Param> {
        Param::new(self.to_vec()?, &self.dims, false, self.mirror.is_some(), device)
    }
}

/// Gradients of one dense layer, in buffers of the parameters' shapes.
pub struct DenseGrad {
    pub weight: Tensor,
    pub bias: Tensor,
}

/// A dense layer `y = x W + b`, with `W` stored as (fan_in, fan_out), and the oneDNN plans of
/// its products.
pub struct Dense {
    pub weight: Param,
    pub bias: Param,
    site: Site,
    precision: Precision,
}

impl Dense {
    /// Xavier-uniform weights (±√(6 / (fan_in + fan_out))) and zero biases.
    pub fn new<R: Rng>(fan_in: usize, fan_out: usize, precision: Precision, rng: &mut R, device: &Device) -> Result<Dense> {
        let limit = (6.0 / (fan_in + fan_out) as f64).sqrt();
        let weights: Vec<f32> = (0..fan_in * fan_out).map(|_| rng.random_range(-limit..limit) as f32).collect();
        let weight = Param::new(weights, &[fan_in, fan_out], true, precision == Precision::Bf16, device)?;
        Dense::from_params(weight, Param::new(vec![0.0; fan_out], &[fan_out], true, false, device)?, precision)
    }

    fn from_params(weight: Param, bias: Param, precision: Precision) -> Result<Dense> {
        Ok(Dense { weight, bias, site: Site::default(), precision })
    }

    pub fn fan_in(&self) -> usize {
        self.weight.dims[0]
    }

    pub fn fan_out(&self) -> usize {
        self.weight.dims[1]
    }

    /// `out ← x W + b`, then ReLU if `relu` (one product with its epilogue).
    pub fn forward_into(&self, x: &Tensor, out: &Tensor, relu: bool) -> Result<()> {
        let weights = self.weight.as_weights(false, self.precision)?;
        self.site.product(out, x, weights, Some(self.bias.value()), relu, self.precision)
    }

    /// The parameters' gradient given the layer's input `x` and the gradient `dz` at its output.
    fn weight_grad_into(&self, x: &Tensor, dz: &Tensor, grad: &DenseGrad) -> Result<()> {
        self.site.product(&grad.weight, &x.t()?, Weights::Tensor(dz), None, false, self.precision)?;
        apply("bias gradient", &grad.bias, &[dz], |sums, dz| sum_rows(sums, dz[0]))
    }

    /// `dx ← dz Wᵀ`, the gradient at the layer's input.
    fn input_grad_into(&self, dz: &Tensor, dx: &Tensor) -> Result<()> {
        let weights = self.weight.as_weights(true, self.precision)?;
        self.site.product(dx, dz, weights, None, false, self.precision)
    }

    fn adam(&self, grad: &DenseGrad, step: &AdamStep) -> Result<()> {
        self.weight.adam(&grad.weight, step)?;
        self.bias.adam(&grad.bias, step)
    }

    fn params(&self) -> [&Param; 2] {
        [&self.weight, &self.bias]
    }

    fn frozen_copy(&self, device: &Device) -> Result<Dense> {
        Dense::from_params(self.weight.frozen_copy(device)?, self.bias.frozen_copy(device)?, self.precision)
    }

    fn new_grad(&self, device: &Device) -> Result<DenseGrad> {
        Ok(DenseGrad {
            weight: Tensor::zeros((self.fan_in(), self.fan_out()), DType::F32, device)?,
            bias: Tensor::zeros(self.fan_out(), DType::F32, device)?,
        })
    }
}

fn zeros(rows: usize, cols: usize, device: &Device) -> Result<Tensor> {
    Tensor::zeros((rows, cols), DType::F32, device)
}

/// Dense layers with ReLU between them, and after the last one if `relu_last`.
pub struct Mlp {
    pub layers: Vec<Dense>,
    relu_last: bool,
}

/// An [`Mlp`]'s buffers for one batch size: its input, each layer's output and the gradient
/// there, and the gradient at the input.
pub struct MlpTrace {
    pub input: Tensor,
    pub outputs: Vec<Tensor>,
    /// `grads[i]`: the gradient at `outputs[i]` (before its ReLU); the caller sets the last.
    pub grads: Vec<Tensor>,
    pub input_grad: Tensor,
}

impl MlpTrace {
    pub fn output(&self) -> &Tensor {
        self.outputs.last().expect("at least one layer")
    }

    pub fn output_grad(&self) -> &Tensor {
        self.grads.last().expect("at least one layer")
    }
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
    pub fn new<R: Rng>(sizes: &[usize], relu_last: bool, precision: Precision, rng: &mut R, device: &Device) -> Result<Mlp> {
        let layers = sizes.windows(2).map(|w| Dense::new(w[0], w[1], precision, rng, device)).collect::<Result<_>>()?;
        Ok(Mlp { layers, relu_last })
    }

    pub fn trace(&self, batch: usize, device: &Device) -> Result<MlpTrace> {
        let sizes = || self.layers.iter().map(|l| l.fan_out());
        Ok(MlpTrace {
            input: zeros(batch, self.layers[0].fan_in(), device)?,
            outputs: sizes().map(|n| zeros(batch, n, device)).collect::<Result<_>>()?,
            grads: sizes().map(|n| zeros(batch, n, device)).collect::<Result<_>>()?,
            input_grad: zeros(batch, self.layers[0].fan_in(), device)?,
        })
    }

    pub fn new_grads(&self, device: &Device) -> Result<Vec<DenseGrad>> {
        self.layers.iter().map(|l| l.new_grad(device)).collect()
    }

    /// Forward from `trace.input` into `trace.outputs`.
    pub fn forward(&self, trace: &MlpTrace) -> Result<()> {
        let last = self.layers.len() - 1;
        for (i, layer) in self.layers.iter().enumerate() {
            let input = if i == 0 { &trace.input } else { &trace.outputs[i - 1] };
            layer.forward_into(input, &trace.outputs[i], i < last || self.relu_last)?;
        }
        Ok(())
    }

    /// Back-propagates `trace.output_grad()` (the gradient at the output, after a final ReLU
    /// if there is one): parameter gradients into `grads`, or the gradient at the input into
    /// `trace.input_grad`.
    pub fn backward(&self, trace: &MlpTrace, grads: Option<&[DenseGrad]>, wanted: Wanted) -> Result<()> {
        let last = self.layers.len() - 1;
        if self.relu_last {
            apply("relu backward", &trace.grads[last], &[&trace.outputs[last]], |g, h| relu_backward(g, h[0]))?;
        }
        for (i, layer) in self.layers.iter().enumerate().rev() {
            let input = if i == 0 { &trace.input } else { &trace.outputs[i - 1] };
            if wanted == Wanted::Parameters {
                let grads = grads.ok_or_else(|| candle_core::Error::Msg("parameter gradients asked without buffers".into()))?;
                layer.weight_grad_into(input, &trace.grads[i], &grads[i])?;
            }
            if i > 0 {
                layer.input_grad_into(&trace.grads[i], &trace.grads[i - 1])?;
                // outputs[i - 1] is the ReLU's output of the layer below.
                apply("relu backward", &trace.grads[i - 1], &[&trace.outputs[i - 1]], |g, h| relu_backward(g, h[0]))?;
            } else if wanted == Wanted::Input {
                layer.input_grad_into(&trace.grads[0], &trace.input_grad)?;
            }
        }
        Ok(())
    }

    pub fn adam(&self, grads: &[DenseGrad], step: &AdamStep) -> Result<()> {
        self.layers.iter().zip(grads).try_for_each(|(layer, grad)| layer.adam(grad, step))
    }

    /// Every parameter, in a fixed order (layer by layer, weight then bias).
    pub fn params(&self) -> Vec<&Param> {
        self.layers.iter().flat_map(|l| l.params()).collect()
    }

    pub fn params_mut(&mut self) -> Vec<&mut Param> {
        self.layers.iter_mut().flat_map(|l| [&mut l.weight, &mut l.bias]).collect()
    }

    /// The names of [`Mlp::params`], in the same order, each under `prefix`: `{prefix}.{i}.weight`
    /// and `{prefix}.{i}.bias` for layer `i`.
    pub fn param_names(&self, prefix: &str) -> Vec<String> {
        (0..self.layers.len()).flat_map(|i| [format!("{prefix}.{i}.weight"), format!("{prefix}.{i}.bias")]).collect()
    }

    pub fn frozen_copy(&self, device: &Device) -> Result<Mlp> {
        Ok(Mlp { layers: self.layers.iter().map(|l| l.frozen_copy(device)).collect::<Result<_>>()?, relu_last: self.relu_last })
    }

    /// `self ← τ·online + (1 − τ)·self`, parameter by parameter (same layout by construction).
    pub fn soft_update_from(&self, online: &Mlp, tau: f64) -> Result<()> {
        self.params().iter().zip(online.params()).try_for_each(|(t, s)| t.soft_update_from(s, tau))
    }
}

const HALF_LOG_TWO_PI: f32 = 0.918_938_5;
/// Keeps `log(1 − tanh² u)` finite when |tanh u| reaches 1 in f32.
const TANH_EPSILON: f32 = 1e-6;

/// The tanh-squashed Gaussian policy: a ReLU trunk, then mean and log-std heads.
pub struct Actor {
    pub trunk: Mlp,
    pub mean: Dense,
    pub log_std: Dense,
    pub log_std_bounds: [f64; 2],
}

/// The actor's buffers for one batch size: the trunk's, the heads' outputs, the noise, the
/// sample (actions and their log-probabilities) and the backward pass's gradients.
pub struct ActorTrace {
    pub trunk: MlpTrace,
    pub mean: Tensor,
    log_std_raw: Tensor,
    log_std: Tensor,
    /// ε ~ N(0, 1), (batch, action); the caller fills it.
    pub noise: Tensor,
    /// (batch, action), in [-1, 1].
    pub actions: Tensor,
    /// (batch, 1)
    pub log_probs: Tensor,
    d_mean: Tensor,
    d_log_std: Tensor,
    d_features: Tensor,
}

/// Gradients of the actor's parameters.
pub struct ActorGrad {
    trunk: Vec<DenseGrad>,
    mean: DenseGrad,
    log_std: DenseGrad,
}

impl ActorGrad {
    /// Every gradient, in the order of [`Actor::params`].
    pub fn tensors(&self) -> Vec<&Tensor> {
        let mut out: Vec<&Tensor> = self.trunk.iter().flat_map(|g| [&g.weight, &g.bias]).collect();
        out.extend([&self.mean.weight, &self.mean.bias, &self.log_std.weight, &self.log_std.bias]);
        out
    }
}

impl Actor {
    pub fn new<R: Rng>(obs: usize, act: usize, hidden: &[usize], log_std_bounds: [f64; 2], precision: Precision, rng: &mut R, device: &Device) -> Result<Actor> {
        let sizes: Vec<usize> = std::iter::once(obs).chain(hidden.iter().copied()).collect();
        // ReLU after the trunk's last hidden layer too, none after the heads.
        let trunk = Mlp::new(&sizes, true, precision, rng, device)?;
        let width = *sizes.last().expect("at least the input size");
        Ok(Actor {
            trunk,
            mean: Dense::new(width, act, precision, rng, device)?,
            log_std: Dense::new(width, act, precision, rng, device)?,
            log_std_bounds,
        })
    }

    pub fn trace(&self, batch: usize, device: &Device) -> Result<ActorTrace> {
        let (act, width) = (self.mean.fan_out(), self.mean.fan_in());
        Ok(ActorTrace {
            trunk: self.trunk.trace(batch, device)?,
            mean: zeros(batch, act, device)?,
            log_std_raw: zeros(batch, act, device)?,
            log_std: zeros(batch, act, device)?,
            noise: zeros(batch, act, device)?,
            actions: zeros(batch, act, device)?,
            log_probs: zeros(batch, 1, device)?,
            d_mean: zeros(batch, act, device)?,
            d_log_std: zeros(batch, act, device)?,
            d_features: zeros(batch, width, device)?,
        })
    }

    pub fn new_grad(&self, device: &Device) -> Result<ActorGrad> {
        Ok(ActorGrad { trunk: self.trunk.new_grads(device)?, mean: self.mean.new_grad(device)?, log_std: self.log_std.new_grad(device)? })
    }

    fn heads(&self, trace: &ActorTrace) -> Result<()> {
        self.trunk.forward(&trace.trunk)?;
        let features = trace.trunk.output();
        self.mean.forward_into(features, &trace.mean, false)?;
        self.log_std.forward_into(features, &trace.log_std_raw, false)
    }

    /// Reparameterised sample from `trace.trunk.input` and `trace.noise`:
    /// `a = tanh(μ + σ·ε)` and `log π(a|s) = Σ [−ε²/2 − log σ − log √(2π) − log(1 − a² + 10⁻⁶)]`.
    pub fn sample(&self, trace: &ActorTrace) -> Result<()> {
        self.heads(trace)?;
        let [lo, hi] = self.log_std_bounds.map(|b| b as f32);
        apply("log-std clamp", &trace.log_std, &[&trace.log_std_raw], |out, raw| {
            for (o, &r) in out.iter_mut().zip(raw[0]) {
                *o = r.clamp(lo, hi);
            }
            Ok(())
        })?;
        apply("squashed gaussian", &trace.actions, &[&trace.mean, &trace.log_std, &trace.noise], |a, x| {
            for (((a, &mu), &log_std), &eps) in a.iter_mut().zip(x[0]).zip(x[1]).zip(x[2]) {
                *a = (mu + log_std.exp() * eps).tanh();
            }
            Ok(())
        })?;
        let act = self.mean.fan_out();
        apply("log-probability", &trace.log_probs, &[&trace.noise, &trace.log_std, &trace.actions], move |lp, x| {
            for (r, lp) in lp.iter_mut().enumerate() {
                let row = r * act..(r + 1) * act;
                *lp = x[0][row.clone()]
                    .iter()
                    .zip(&x[1][row.clone()])
                    .zip(&x[2][row])
                    .map(|((&eps, &log_std), &a)| -0.5 * eps * eps - log_std - HALF_LOG_TWO_PI - (1.0 - a * a + TANH_EPSILON).ln())
                    .sum();
            }
            Ok(())
        })
    }

    /// The deterministic action `tanh(μ)` (evaluation), into `trace.actions`.
    pub fn mean_action(&self, trace: &ActorTrace) -> Result<()> {
        self.heads(trace)?;
        apply("tanh", &trace.actions, &[&trace.mean], |a, mu| {
            for (a, &m) in a.iter_mut().zip(mu[0]) {
                *a = m.tanh();
            }
            Ok(())
        })
    }

    /// Gradients of a loss `L` that depends on the sample in `trace` through
    /// `d_actions = ∂L/∂a` (batch, action) and on each log-probability with the weight
    /// `d_log_prob`, into `grad`.
    pub fn backward(&self, trace: &ActorTrace, d_actions: &Tensor, d_log_prob: f64, grad: &ActorGrad) -> Result<()> {
        let d_lp = d_log_prob as f32;
        // ∂/∂a of −log(1 − a² + δ) is 2a / (1 − a² + δ); then through tanh: ·(1 − a²).
        apply("squash backward", &trace.d_mean, &[d_actions, &trace.actions], |d_mean, x| {
            for ((d, &da), &a) in d_mean.iter_mut().zip(x[0]).zip(x[1]) {
                let one_minus_a2 = 1.0 - a * a;
                *d = (da + d_lp * 2.0 * a / (one_minus_a2 + TANH_EPSILON)) * one_minus_a2;
            }
            Ok(())
        })?;
        // u = μ + σε with σ = exp(log σ), and log π has a −log σ term of its own; the clamp
        // passes gradient where it did not bind (bounds included, as PyTorch's).
        apply("log-std backward", &trace.d_log_std, &[&trace.d_mean, &trace.log_std, &trace.noise, &trace.log_std_raw], |d_ls, x| {
            for ((((d, &du), &log_std), &eps), &raw) in d_ls.iter_mut().zip(x[0]).zip(x[1]).zip(x[2]).zip(x[3]) {
                *d = if raw == log_std { du * log_std.exp() * eps - d_lp } else { 0.0 };
            }
            Ok(())
        })?;
        let features = trace.trunk.output();
        self.mean.weight_grad_into(features, &trace.d_mean, &grad.mean)?;
        self.log_std.weight_grad_into(features, &trace.d_log_std, &grad.log_std)?;
        // The trunk's output gradient: both heads' input gradients, summed.
        self.mean.input_grad_into(&trace.d_mean, &trace.d_features)?;
        self.log_std.input_grad_into(&trace.d_log_std, trace.trunk.output_grad())?;
        apply("sum", trace.trunk.output_grad(), &[&trace.d_features], |g, d| {
            for (g, &d) in g.iter_mut().zip(d[0]) {
                *g += d;
            }
            Ok(())
        })?;
        self.trunk.backward(&trace.trunk, Some(&grad.trunk), Wanted::Parameters)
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

    pub fn params_mut(&mut self) -> Vec<&mut Param> {
        let mut out = self.trunk.params_mut();
        out.extend([&mut self.mean.weight, &mut self.mean.bias, &mut self.log_std.weight, &mut self.log_std.bias]);
        out
    }

    /// The names of [`Actor::params`], in the same order: `trunk.{i}.weight`, `trunk.{i}.bias`,
    /// then `mean.weight`, `mean.bias`, `log_std.weight`, `log_std.bias`.
    pub fn param_names(&self) -> Vec<String> {
        let mut names = self.trunk.param_names("trunk");
        names.extend(["mean.weight", "mean.bias", "log_std.weight", "log_std.bias"].map(String::from));
        names
    }

    /// The deterministic action `tanh(μ(obs))` for one observation, through a trace of batch 1.
    pub fn deterministic_action(&self, trace: &ActorTrace, obs: &[f64]) -> Result<Vec<f64>> {
        let values: Vec<f32> = obs.iter().map(|&x| x as f32).collect();
        fill(&trace.trunk.input, &values)?;
        self.mean_action(trace)?;
        read("action", &[&trace.actions], |a| a[0].iter().map(|&x| f64::from(x)).collect())
    }
}

/// Two independent Q-networks over `[observation, action]`.
pub struct TwinCritic {
    pub q1: Mlp,
    pub q2: Mlp,
}

impl TwinCritic {
    pub fn new<R: Rng>(obs: usize, act: usize, hidden: &[usize], precision: Precision, rng: &mut R, device: &Device) -> Result<TwinCritic> {
        let sizes: Vec<usize> = std::iter::once(obs + act).chain(hidden.iter().copied()).chain(std::iter::once(1)).collect();
        Ok(TwinCritic { q1: Mlp::new(&sizes, false, precision, rng, device)?, q2: Mlp::new(&sizes, false, precision, rng, device)? })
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

    pub fn params_mut(&mut self) -> Vec<&mut Param> {
        let mut out = self.q1.params_mut();
        out.extend(self.q2.params_mut());
        out
    }

    /// The names of [`TwinCritic::params`], in the same order: `q1.{i}.*`, then `q2.{i}.*`.
    pub fn param_names(&self) -> Vec<String> {
        let mut names = self.q1.param_names("q1");
        names.extend(self.q2.param_names("q2"));
        names
    }
}

/// Writes `[observation | action]` into a critic trace's input.
pub fn set_critic_input(trace: &MlpTrace, observations: &Tensor, actions: &Tensor) -> Result<()> {
    let rows = observations.dim(0)?;
    apply("critic input", &trace.input, &[observations, actions], move |out, parts| concat_columns(out, parts, rows))
}

/// Copies `values` into a tensor of as many elements.
pub fn fill(tensor: &Tensor, values: &[f32]) -> Result<()> {
    apply("fill", tensor, &[], |out, _| {
        if out.len() != values.len() {
            bail!("fill: {} values into {}", values.len(), out.len());
        }
        out.copy_from_slice(values);
        Ok(())
    })
}

/// The mean of a tensor's elements, in f64.
pub fn mean(tensor: &Tensor) -> Result<f64> {
    read("mean", &[tensor], |x| x[0].iter().map(|&v| f64::from(v)).sum::<f64>() / x[0].len().max(1) as f64)
}

/// Elements in a set of parameters.
pub fn parameter_count(params: &[&Param]) -> usize {
    params.iter().map(|p| p.len).sum()
}

#[cfg(test)]
mod tests {
    //! Every hand-written gradient against candle's autograd on the same values.
    use super::*;
    use candle_core::{Var, D};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn random(rows: usize, cols: usize, seed: u64) -> Tensor {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let values: Vec<f32> = (0..rows * cols).map(|_| rng.random_range(-1.0f32..1.0)).collect();
        Tensor::from_vec(values, (rows, cols), &Device::Cpu).unwrap()
    }

    fn set(tensor: &Tensor, from: &Tensor) {
        fill(tensor, &from.flatten_all().unwrap().to_vec1::<f32>().unwrap()).unwrap();
    }

    fn vars_of(params: &[&Param]) -> Vec<Var> {
        params.iter().map(|p| Var::from_tensor(&p.value().copy().unwrap()).unwrap()).collect()
    }

    /// The MLP's forward pass written with autograd-tracked candle ops: (W, b) pairs in order.
    fn oracle_mlp(vars: &[Var], x: &Tensor, relu_last: bool) -> Tensor {
        let layers = vars.len() / 2;
        let mut h = x.clone();
        for l in 0..layers {
            h = h.matmul(vars[2 * l].as_tensor()).unwrap().broadcast_add(vars[2 * l + 1].as_tensor()).unwrap();
            if l + 1 < layers || relu_last {
                h = h.relu().unwrap();
            }
        }
        h
    }

    fn max_diff(a: &Tensor, b: &Tensor) -> f32 {
        (a - b).unwrap().abs().unwrap().flatten_all().unwrap().max(0).unwrap().to_scalar::<f32>().unwrap()
    }

    #[test]
    fn mlp_gradients_match_autograd() {
        let device = Device::Cpu;
        let mlp = Mlp::new(&[5, 7, 6, 3], false, Precision::F32, &mut ChaCha8Rng::seed_from_u64(1), &device).unwrap();
        let x = random(4, 5, 2);
        let weights = random(4, 3, 3);
        let trace = mlp.trace(4, &device).unwrap();
        set(&trace.input, &x);
        mlp.forward(&trace).unwrap();
        set(trace.output_grad(), &weights);
        let grads = mlp.new_grads(&device).unwrap();
        mlp.backward(&trace, Some(&grads), Wanted::Parameters).unwrap();

        let vars = vars_of(&mlp.params());
        let x_var = Var::from_tensor(&x).unwrap();
        let out = oracle_mlp(&vars, x_var.as_tensor(), false);
        assert!(max_diff(&out, trace.output()) < 1e-6);
        let oracle = (out * &weights).unwrap().sum_all().unwrap().backward().unwrap();
        let mine: Vec<&Tensor> = grads.iter().flat_map(|g| [&g.weight, &g.bias]).collect();
        for (var, mine) in vars.iter().zip(mine) {
            let expected = oracle.get(var.as_tensor()).unwrap();
            assert!(max_diff(expected, mine) < 1e-5, "parameter gradient differs by {}", max_diff(expected, mine));
        }
        set(trace.output_grad(), &weights);
        mlp.backward(&trace, None, Wanted::Input).unwrap();
        assert!(max_diff(oracle.get(x_var.as_tensor()).unwrap(), &trace.input_grad) < 1e-5);
    }

    #[test]
    fn actor_gradients_match_autograd_with_the_clamp_binding() {
        let device = Device::Cpu;
        // Narrow log-std bounds so that the clamp binds on some entries.
        let actor = Actor::new(5, 3, &[8, 8], [-0.05, 0.05], Precision::F32, &mut ChaCha8Rng::seed_from_u64(4), &device).unwrap();
        let obs = random(6, 5, 5);
        let noise = random(6, 3, 6);
        let d_actions = random(6, 3, 7);
        let d_log_prob = 0.37;
        let trace = actor.trace(6, &device).unwrap();
        set(&trace.trunk.input, &obs);
        set(&trace.noise, &noise);
        actor.sample(&trace).unwrap();
        let grad = actor.new_grad(&device).unwrap();
        actor.backward(&trace, &d_actions, d_log_prob, &grad).unwrap();

        let vars = vars_of(&actor.params());
        let trunk_vars = &vars[..actor.trunk.layers.len() * 2];
        let features = oracle_mlp(trunk_vars, &obs, true);
        let head = |w: &Var, b: &Var| features.matmul(w.as_tensor()).unwrap().broadcast_add(b.as_tensor()).unwrap();
        let n = vars.len();
        let mean = head(&vars[n - 4], &vars[n - 3]);
        let log_std = head(&vars[n - 2], &vars[n - 1]).clamp(-0.05, 0.05).unwrap();
        let clamped = (log_std.flatten_all().unwrap().abs().unwrap().ge(0.05 - 1e-7).unwrap().to_dtype(DType::F32).unwrap())
            .sum_all().unwrap().to_scalar::<f32>().unwrap();
        assert!(clamped > 0.0, "the test must exercise the clamp");
        let actions = (&mean + (log_std.exp().unwrap() * &noise).unwrap()).unwrap().tanh().unwrap();
        let gaussian = ((noise.sqr().unwrap() * -0.5).unwrap() - &log_std).unwrap().affine(1.0, -f64::from(HALF_LOG_TWO_PI)).unwrap();
        let squash = actions.sqr().unwrap().affine(-1.0, 1.0 + f64::from(TANH_EPSILON)).unwrap().log().unwrap();
        let log_probs = (gaussian - squash).unwrap().sum_keepdim(D::Minus1).unwrap();
        assert!(max_diff(&actions, &trace.actions) < 1e-6);
        assert!(max_diff(&log_probs, &trace.log_probs) < 1e-5);
        let loss = ((&actions * &d_actions).unwrap().sum_all().unwrap() + (log_probs.sum_all().unwrap() * d_log_prob).unwrap()).unwrap();
        let oracle = loss.backward().unwrap();
        for (i, (var, mine)) in vars.iter().zip(grad.tensors()).enumerate() {
            let expected = oracle.get(var.as_tensor()).unwrap();
            assert!(max_diff(expected, mine) < 1e-5, "parameter {i}: gradient differs by {}", max_diff(expected, mine));
        }
    }

    #[test]
    fn same_seed_same_parameters_and_soft_update_mixes() {
        let device = Device::Cpu;
        let make = |seed| TwinCritic::new(4, 2, &[8, 8], Precision::F32, &mut ChaCha8Rng::seed_from_u64(seed), &device).unwrap();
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
        let param = Param::new(vec![1.0, -2.0, 0.5], &[3], true, false, &device).unwrap();
        let grad = Tensor::from_slice(&[0.5f32, -1.0, 0.0], 3, &device).unwrap();
        let mut adam = super::super::adam::Adam::new(0.1);
        param.adam(&grad, &adam.next_step()).unwrap();
        // Step one: m̂ = g, v̂ = g², so each parameter moves by lr·sign(g) (0 where g = 0).
        let after = param.to_vec().unwrap();
        for (got, want) in after.iter().zip([0.9f32, -1.9, 0.5]) {
            assert!((got - want).abs() < 1e-6, "{after:?}");
        }
    }

    #[test]
    fn bf16_mirrors_follow_the_values_and_products_stay_close() {
        if let Some(reason) = crate::onednn::amx_unavailable() {
            eprintln!("skipped: {reason}");
            return;
        }
        let device = Device::Cpu;
        let exact = Mlp::new(&[16, 32, 4], false, Precision::F32, &mut ChaCha8Rng::seed_from_u64(9), &device).unwrap();
        let reduced = Mlp::new(&[16, 32, 4], false, Precision::Bf16, &mut ChaCha8Rng::seed_from_u64(9), &device).unwrap();
        let x = random(8, 16, 10);
        let (te, tr) = (exact.trace(8, &device).unwrap(), reduced.trace(8, &device).unwrap());
        set(&te.input, &x);
        set(&tr.input, &x);
        exact.forward(&te).unwrap();
        reduced.forward(&tr).unwrap();
        let diff = max_diff(te.output(), tr.output());
        assert!(diff > 0.0 && diff < 0.05, "bf16 inputs round to 8 mantissa bits: {diff}");
        // After a soft update towards another network, the mirror holds the new values.
        let other = Mlp::new(&[16, 32, 4], false, Precision::Bf16, &mut ChaCha8Rng::seed_from_u64(11), &device).unwrap();
        reduced.soft_update_from(&other, 1.0).unwrap();
        let mirror = reduced.layers[0].weight.mirror.as_ref().unwrap().values.lock().unwrap().clone();
        let value = reduced.layers[0].weight.to_vec().unwrap();
        assert!(mirror.iter().zip(&value).all(|(m, v)| (m.to_f32() - v).abs() <= v.abs() * 4e-3));
        assert_eq!(value, other.layers[0].weight.to_vec().unwrap());
    }
}
