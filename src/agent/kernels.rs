//! Fused element-wise kernels on candle tensors: one pass over memory where chains of tensor
//! operations would make several (Adam: eight; the policy's squashed Gaussian: a dozen), and
//! no allocation, so an update runs in buffers made once.
//!
//! [`apply`] is the bridge: it runs a plain-Rust kernel on a tensor's f32 elements in place
//! (a candle in-place op) with other tensors' elements to read. Kernels are deterministic:
//! each element is computed the same way whatever the thread.
//!
//! Not for: matrix products (see `matmul`), or what the kernels mean in SAC (see `networks`
//! and `sac`, which call them).

use candle_core::{bail, CpuStorage, InplaceOp1, Layout, Result, Storage, Tensor};
use half::bf16;
use multiversion::multiversion;

fn contiguous_f32<'a>(storage: &'a CpuStorage, layout: &Layout, what: &str) -> Result<&'a [f32]> {
    let (start, end) = layout.contiguous_offsets().ok_or_else(|| candle_core::Error::Msg(format!("{what}: not contiguous")))?;
    match storage {
        CpuStorage::F32(values) => Ok(&values[start..end]),
        _ => bail!("{what}: expected f32"),
    }
}

fn contiguous_f32_mut<'a>(storage: &'a mut CpuStorage, layout: &Layout, what: &str) -> Result<&'a mut [f32]> {
    let (start, end) = layout.contiguous_offsets().ok_or_else(|| candle_core::Error::Msg(format!("{what}: not contiguous")))?;
    match storage {
        CpuStorage::F32(values) => Ok(&mut values[start..end]),
        _ => bail!("{what}: expected f32"),
    }
}

/// The address of a tensor's storage, to refuse a kernel whose output is also an input (the
/// output is locked for writing while the inputs are read).
fn storage_address(tensor: &Tensor) -> Option<usize> {
    let (storage, _) = tensor.storage_and_layout();
    match &*storage {
        Storage::Cpu(CpuStorage::F32(values)) => Some(values.as_ptr() as usize),
        _ => None,
    }
}

struct Apply<'a, F> {
    name: &'static str,
    inputs: &'a [&'a Tensor],
    kernel: F,
}

impl<F> InplaceOp1 for Apply<'_, F>
where
    F: Fn(&mut [f32], &[&[f32]]) -> Result<()>,
{
    fn name(&self) -> &'static str {
        self.name
    }

    fn cpu_fwd(&self, storage: &mut CpuStorage, layout: &Layout) -> Result<()> {
        let guards: Vec<_> = self.inputs.iter().map(|t| t.storage_and_layout()).collect();
        let mut inputs = Vec::with_capacity(guards.len());
        for (guard, layout) in &guards {
            match &**guard {
                Storage::Cpu(cpu) => inputs.push(contiguous_f32(cpu, layout, self.name)?),
                _ => bail!("{}: expected a CPU tensor", self.name),
            }
        }
        (self.kernel)(contiguous_f32_mut(storage, layout, self.name)?, &inputs)
    }
}

/// Runs `kernel(output, inputs)` on the contiguous f32 elements of `output` (written in place)
/// and of each input (read). An input may not share storage with the output.
pub fn apply<F>(name: &'static str, output: &Tensor, inputs: &[&Tensor], kernel: F) -> Result<()>
where
    F: Fn(&mut [f32], &[&[f32]]) -> Result<()>,
{
    let out = storage_address(output);
    if out.is_some() && inputs.iter().any(|t| storage_address(t) == out) {
        bail!("{name}: an input shares the output's storage");
    }
    output.inplace_op1(&Apply { name, inputs, kernel })
}

/// Reads the contiguous f32 elements of `inputs` (losses and other scalars of a batch).
pub fn read<R>(name: &'static str, inputs: &[&Tensor], f: impl FnOnce(&[&[f32]]) -> R) -> Result<R> {
    let guards: Vec<_> = inputs.iter().map(|t| t.storage_and_layout()).collect();
    let mut slices = Vec::with_capacity(guards.len());
    for (guard, layout) in &guards {
        match &**guard {
            Storage::Cpu(cpu) => slices.push(contiguous_f32(cpu, layout, name)?),
            _ => bail!("{name}: expected a CPU tensor"),
        }
    }
    Ok(f(&slices))
}

fn check_len(name: &str, what: &str, got: usize, want: usize) -> Result<()> {
    if got != want {
        bail!("{name}: {what} holds {got} values, expected {want}");
    }
    Ok(())
}

/// f32 → bf16, rounding to nearest even (what oneDNN and PyTorch do); NaN stays NaN.
/// Branch-free, so it vectorises (`half`'s conversion branches per element).
#[inline(always)]
fn bf16_bits(x: f32) -> u16 {
    let bits = x.to_bits();
    let rounded = (bits.wrapping_add(0x7FFF + ((bits >> 16) & 1)) >> 16) as u16;
    let quiet_nan = ((bits >> 16) | 0x40) as u16;
    if bits & 0x7FFF_FFFF > 0x7F80_0000 { quiet_nan } else { rounded }
}

/// One f32 → bf16, as [`to_bf16`] converts a slice.
pub fn bf16_of(x: f32) -> bf16 {
    bf16::from_bits(bf16_bits(x))
}

/// f32 → bf16 (see [`bf16_bits`]) for a slice.
#[multiversion(targets("x86_64+avx512f+avx512bw+avx512vl", "x86_64+avx2+fma"))]
pub fn to_bf16(source: &[f32], out: &mut [bf16]) {
    for (o, &x) in out.iter_mut().zip(source) {
        *o = bf16::from_bits(bf16_bits(x));
    }
}

/// One Adam step on a packed state `[parameter | first moment | second moment]` (3n values)
/// with a gradient of n values, as PyTorch's Adam without weight decay:
/// `m ← β₁m + (1−β₁)g; v ← β₂v + (1−β₂)g²; p ← p − (lr/(1−β₁ᵗ))·m / (√(v/(1−β₂ᵗ)) + ε)`.
#[derive(Debug, Clone, Copy)]
pub struct AdamStep {
    pub step_size: f32,
    pub bias_correction2: f32,
    pub beta1: f32,
    pub beta2: f32,
    pub eps: f32,
}

impl AdamStep {
    /// The step on `state`; `mirror`, if given, receives the new parameter in bf16 in the
    /// same pass.
    pub fn apply(&self, state: &mut [f32], g: &[f32], mirror: Option<&mut [bf16]>) -> Result<()> {
        let n = g.len();
        check_len("adam", "the state", state.len(), 3 * n)?;
        let (p, rest) = state.split_at_mut(n);
        let (m, v) = rest.split_at_mut(n);
        match mirror {
            Some(mirror) => {
                check_len("adam", "the mirror", mirror.len(), n)?;
                adam_elements_mirrored(self, p, m, v, g, mirror);
            }
            None => adam_elements(self, p, m, v, g),
        }
        Ok(())
    }
}

#[inline(always)]
fn adam_element(step: &AdamStep, p: &mut f32, m: &mut f32, v: &mut f32, g: f32) {
    *m = flush_subnormal(step.beta1 * *m + (1.0 - step.beta1) * g);
    *v = flush_subnormal(step.beta2 * *v + (1.0 - step.beta2) * g * g);
    *p -= step.step_size * *m / ((*v / step.bias_correction2).sqrt() + step.eps);
}

/// Zero for a subnormal `x`, else `x`. The moments of a unit whose gradient has stopped (a dead
/// ReLU) decay geometrically into f32's subnormal range, and x86 cores take a microcode assist
/// for each operation on a subnormal, ~100× the normal cost: after 270 episodes of a kitchen run
/// this kernel took 71 % of the run's time (`perf`), the run a quarter of its fresh speed.
/// A flushed moment moves next to nothing: a subnormal m (< 2⁻¹²⁶) moves its parameter by
/// less than step·2⁻¹²⁶/ε (≈ 10⁻³⁴ at the paper's learning rate 10⁻⁴, ε = 10⁻⁸), and a
/// subnormal v adds less than 2⁻⁶³ to √v̂ + ε once v̂ ≈ v, below half an ulp of ε (2⁻⁵¹).
/// Branch-free (a compare and a select), so the loops still vectorise.
#[inline(always)]
fn flush_subnormal(x: f32) -> f32 {
    if x.abs() < f32::MIN_POSITIVE {
        0.0
    } else {
        x
    }
}

// Division and square root per element: worth the wider registers.
#[multiversion(targets("x86_64+avx512f+avx512bw+avx512vl", "x86_64+avx2+fma"))]
fn adam_elements(step: &AdamStep, p: &mut [f32], m: &mut [f32], v: &mut [f32], g: &[f32]) {
    for (((p, m), v), &g) in p.iter_mut().zip(m.iter_mut()).zip(v.iter_mut()).zip(g) {
        adam_element(step, p, m, v, g);
    }
}

#[multiversion(targets("x86_64+avx512f+avx512bw+avx512vl", "x86_64+avx2+fma"))]
fn adam_elements_mirrored(step: &AdamStep, p: &mut [f32], m: &mut [f32], v: &mut [f32], g: &[f32], mirror: &mut [bf16]) {
    for ((((p, m), v), &g), b) in p.iter_mut().zip(m.iter_mut()).zip(v.iter_mut()).zip(g).zip(mirror.iter_mut()) {
        adam_element(step, p, m, v, g);
        *b = bf16::from_bits(bf16_bits(*p));
    }
}

/// `target ← τ·source + (1 − τ)·target`; `mirror`, if given, receives the new target in bf16
/// in the same pass.
pub fn soft_update(target: &mut [f32], source: &[f32], tau: f32, mirror: Option<&mut [bf16]>) -> Result<()> {
    check_len("soft update", "the source", source.len(), target.len())?;
    match mirror {
        Some(mirror) => {
            check_len("soft update", "the mirror", mirror.len(), target.len())?;
            soft_update_mirrored(target, source, tau, mirror);
        }
        None => soft_update_elements(target, source, tau),
    }
    Ok(())
}

#[multiversion(targets("x86_64+avx512f+avx512bw+avx512vl", "x86_64+avx2+fma"))]
fn soft_update_elements(target: &mut [f32], source: &[f32], tau: f32) {
    for (t, &s) in target.iter_mut().zip(source) {
        *t = tau * s + (1.0 - tau) * *t;
    }
}

#[multiversion(targets("x86_64+avx512f+avx512bw+avx512vl", "x86_64+avx2+fma"))]
fn soft_update_mirrored(target: &mut [f32], source: &[f32], tau: f32, mirror: &mut [bf16]) {
    for ((t, &s), b) in target.iter_mut().zip(source).zip(mirror.iter_mut()) {
        *t = tau * s + (1.0 - tau) * *t;
        *b = bf16::from_bits(bf16_bits(*t));
    }
}

/// `grad ← grad ⊙ [activation > 0]`: a ReLU's backward pass given its output.
#[multiversion(targets("x86_64+avx512f+avx512bw+avx512vl", "x86_64+avx2+fma"))]
pub fn relu_backward(grad: &mut [f32], activation: &[f32]) -> Result<()> {
    check_len("relu backward", "the activation", activation.len(), grad.len())?;
    // Branch-free, so it vectorises: half the activations are zero, a branch mispredicts.
    for (g, &h) in grad.iter_mut().zip(activation) {
        *g = if h > 0.0 { *g } else { 0.0 };
    }
    Ok(())
}

/// The sum over rows of a (rows, cols) matrix: the bias gradient of a dense layer.
#[multiversion(targets("x86_64+avx512f+avx512bw+avx512vl", "x86_64+avx2+fma"))]
pub fn sum_rows(sums: &mut [f32], matrix: &[f32]) -> Result<()> {
    let cols = sums.len();
    if cols == 0 || matrix.len() % cols != 0 {
        bail!("sum rows: a matrix of {} values into {cols} sums", matrix.len());
    }
    sums.fill(0.0);
    for row in matrix.chunks_exact(cols) {
        for (s, &v) in sums.iter_mut().zip(row) {
            *s += v;
        }
    }
    Ok(())
}

/// Copies `parts` (each `rows × width_i`, row-major) side by side into `out` (`rows × Σ width_i`):
/// the critic's input `[observation | action]`.
pub fn concat_columns(out: &mut [f32], parts: &[&[f32]], rows: usize) -> Result<()> {
    let widths: Vec<usize> = parts.iter().map(|p| p.len() / rows.max(1)).collect();
    let width: usize = widths.iter().sum();
    check_len("concat", "the output", out.len(), rows * width)?;
    for (r, row) in out.chunks_exact_mut(width).enumerate() {
        let mut at = 0;
        for (part, &w) in parts.iter().zip(&widths) {
            row[at..at + w].copy_from_slice(&part[r * w..(r + 1) * w]);
            at += w;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;

    #[test]
    fn apply_writes_in_place_and_refuses_an_aliased_input() {
        let out = Tensor::zeros(4, candle_core::DType::F32, &Device::Cpu).unwrap();
        let input = Tensor::from_slice(&[1.0f32, 2.0, 3.0, 4.0], 4, &Device::Cpu).unwrap();
        apply("double", &out, &[&input], |o, i| {
            for (o, &x) in o.iter_mut().zip(i[0]) {
                *o = 2.0 * x;
            }
            Ok(())
        })
        .unwrap();
        assert_eq!(out.to_vec1::<f32>().unwrap(), vec![2.0, 4.0, 6.0, 8.0]);
        let view = out.narrow(0, 0, 4).unwrap();
        assert!(apply("alias", &out, &[&view], |_, _| Ok(())).is_err());
    }

    #[test]
    fn adam_flushes_subnormal_moments_and_leaves_normal_ones_to_the_formula() {
        let step = AdamStep { step_size: 1e-4, bias_correction2: 1.0, beta1: 0.9, beta2: 0.999, eps: 1e-8 };
        // A unit whose gradient stopped: both moments cross into the subnormal range.
        let (p0, m0, v0) = (0.5f32, 1.2e-38f32, 1.176e-38f32);
        assert!((step.beta1 * m0).is_subnormal() && (step.beta2 * v0).is_subnormal());
        let mut state = [p0, m0, v0];
        step.apply(&mut state, &[0.0], None).unwrap();
        assert_eq!(state[1..], [0.0, 0.0], "subnormal moments are flushed");
        assert_eq!(state[0].to_bits(), (p0 - step.step_size * (step.beta1 * m0) / ((step.beta2 * v0).sqrt() + step.eps)).to_bits(), "the flush moved nothing");
        // Normal values: exactly PyTorch's formula, mirrored or not.
        let (p, m, v, g) = ([0.3f32, -1.5, 2e-3], [1e-3f32, -2e-5, 0.2], [1e-6f32, 3e-9, 4e-2], [0.25f32, -1e-3, 7.0]);
        let mut state: Vec<f32> = p.iter().chain(&m).chain(&v).copied().collect();
        let mut mirror = vec![bf16::ZERO; 3];
        step.apply(&mut state, &g, Some(&mut mirror)).unwrap();
        for i in 0..3 {
            let m = step.beta1 * m[i] + (1.0 - step.beta1) * g[i];
            let v = step.beta2 * v[i] + (1.0 - step.beta2) * g[i] * g[i];
            let p = p[i] - step.step_size * m / ((v / step.bias_correction2).sqrt() + step.eps);
            assert_eq!([state[i], state[3 + i], state[6 + i]].map(f32::to_bits), [p, m, v].map(f32::to_bits), "element {i}");
            assert_eq!(mirror[i], bf16_of(p));
        }
    }

    #[test]
    fn bf16_rounding_is_round_to_nearest_even_as_half_does() {
        let values = [0.0f32, -0.0, 1.0, 1.00390625, 1.0078125, 1.01171875, -3.3e-5, 65504.0, 3.0e38, f32::INFINITY, f32::MIN_POSITIVE, 1e-40];
        let mut out = vec![bf16::ZERO; values.len()];
        to_bf16(&values, &mut out);
        for (&x, got) in values.iter().zip(&out) {
            assert_eq!(got.to_bits(), bf16::from_f32(x).to_bits(), "{x}");
        }
        let mut nan = [bf16::ZERO];
        to_bf16(&[f32::NAN], &mut nan);
        assert!(nan[0].is_nan());
    }

    #[test]
    fn rows_sum_and_columns_concatenate() {
        let mut sums = [0.0f32; 2];
        sum_rows(&mut sums, &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0]).unwrap();
        assert_eq!(sums, [9.0, 12.0]);
        let mut out = [0.0f32; 6];
        concat_columns(&mut out, &[&[1.0, 2.0, 3.0, 4.0], &[9.0, 8.0]], 2).unwrap();
        assert_eq!(out, [1.0, 2.0, 9.0, 3.0, 4.0, 8.0]);
    }
}
