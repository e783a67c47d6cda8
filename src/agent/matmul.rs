//! The networks' matrix products: candle tensors in, an existing candle tensor written, oneDNN
//! underneath (see `crate::onednn`), in f32 or with bf16 inputs.
//!
//! A [`Site`] is one place in a network that multiplies (a dense layer): it keeps the oneDNN
//! plans it has made, one per shape and layout, and the bf16 copies of its f32 operands. An
//! operand is an f32 tensor, read through its layout (so `x.t()` is a transposed read, no
//! copy), or a parameter's bf16 mirror ([`Mirror`]), kept up to date by the optimiser.
//!
//! Not for: element-wise work (see `kernels`) or what the products mean (see `networks`).

use std::sync::Mutex;

use candle_core::{bail, CpuStorage, InplaceOp2, Layout, Result, Storage, Tensor};
use half::bf16;

use super::config::Precision;
use super::kernels::{bf16_of, to_bf16};
use crate::onednn::{Matmul, MatmulSpec, Strided};

/// A bf16 copy of a parameter's value, row-major with the parameter's shape.
pub struct Mirror {
    pub rows: usize,
    pub cols: usize,
    pub values: Mutex<Vec<bf16>>,
}

impl Mirror {
    pub fn new(rows: usize, cols: usize, values: &[f32]) -> Mirror {
        let mut out = vec![bf16::ZERO; rows * cols];
        to_bf16(values, &mut out);
        Mirror { rows, cols, values: Mutex::new(out) }
    }

    /// Rewrites the copy from the parameter's f32 value.
    pub fn refresh(&self, values: &[f32]) {
        to_bf16(values, &mut self.values.lock().expect("not poisoned"));
    }

    /// The copy, for a kernel that rewrites it as it updates the value.
    pub fn lock(&self) -> std::sync::MutexGuard<'_, Vec<bf16>> {
        self.values.lock().expect("not poisoned")
    }
}

/// The right-hand side of a product.
#[derive(Clone, Copy)]
pub enum Weights<'a> {
    /// An f32 tensor (a parameter's value, or a gradient), `t()` for a transposed read.
    Tensor(&'a Tensor),
    /// A parameter's bf16 mirror, read as is or transposed.
    Mirror { mirror: &'a Mirror, transposed: bool },
}

/// The plans and conversion buffers of one multiplying place (see the module docs).
#[derive(Default)]
pub struct Site {
    state: Mutex<SiteState>,
}

#[derive(Default)]
struct SiteState {
    plans: Vec<Matmul>,
    src_bf16: Vec<bf16>,
    weights_bf16: Vec<bf16>,
}

fn strided(layout: &Layout) -> Result<(Strided, usize)> {
    let (rows, cols) = layout.shape().dims2()?;
    let stride = layout.stride();
    Ok((Strided { rows, cols, row_stride: stride[0], col_stride: stride[1] }, layout.start_offset()))
}

fn f32_values<'a>(storage: &'a CpuStorage, what: &str) -> Result<&'a [f32]> {
    match storage {
        CpuStorage::F32(values) => Ok(values),
        _ => bail!("{what}: expected f32"),
    }
}

/// Converts a strided f32 operand into a bf16 buffer: a row-major matrix or its transpose in
/// one pass over its elements, with the same strides; anything else gathered row-major.
fn gather_bf16(values: &[f32], offset: usize, s: Strided, out: &mut Vec<bf16>) -> Result<Strided> {
    if offset + s.extent() > values.len() {
        bail!("an operand of {} values read past its storage of {}", offset + s.extent(), values.len());
    }
    out.resize(s.rows * s.cols, bf16::ZERO);
    let dense = s.rows * s.cols;
    if s == Strided::row_major(s.rows, s.cols) || s == Strided::row_major(s.cols, s.rows).t() {
        to_bf16(&values[offset..offset + dense], out);
        return Ok(s);
    }
    if s.col_stride == 1 {
        for r in 0..s.rows {
            let start = offset + r * s.row_stride;
            to_bf16(&values[start..start + s.cols], &mut out[r * s.cols..(r + 1) * s.cols]);
        }
    } else {
        for r in 0..s.rows {
            for c in 0..s.cols {
                out[r * s.cols + c] = bf16_of(values[offset + r * s.row_stride + c * s.col_stride]);
            }
        }
    }
    Ok(Strided::row_major(s.rows, s.cols))
}

fn plan_for(plans: &mut Vec<Matmul>, spec: MatmulSpec) -> Result<&mut Matmul> {
    let index = match plans.iter().position(|p| *p.spec() == spec) {
        Some(i) => i,
        None => {
            plans.push(Matmul::new(spec).map_err(|e| candle_core::Error::Msg(e.to_string()))?);
            plans.len() - 1
        }
    };
    Ok(&mut plans[index])
}

struct Product<'a> {
    site: &'a Site,
    weights: Weights<'a>,
    bias: Option<&'a Tensor>,
    relu: bool,
    precision: Precision,
}

impl InplaceOp2 for Product<'_> {
    fn name(&self) -> &'static str {
        "matmul"
    }

    fn cpu_fwd(&self, dst: &mut CpuStorage, dst_layout: &Layout, src: &CpuStorage, src_layout: &Layout) -> Result<()> {
        let (dst_s, dst_offset) = strided(dst_layout)?;
        let (src_s, src_offset) = strided(src_layout)?;
        let dst_values = match dst {
            CpuStorage::F32(values) => &mut values[dst_offset..],
            _ => bail!("matmul destination: expected f32"),
        };
        let src_values = f32_values(src, "matmul source")?;
        let bias_guard = self.bias.map(|b| b.storage_and_layout());
        let bias: Option<&[f32]> = match &bias_guard {
            Some((guard, layout)) => match &**guard {
                Storage::Cpu(CpuStorage::F32(values)) => Some(&values[layout.start_offset()..]),
                _ => bail!("matmul bias: expected an f32 CPU tensor"),
            },
            None => None,
        };
        let mut state = self.site.state.lock().expect("not poisoned");
        let SiteState { plans, src_bf16, weights_bf16 } = &mut *state;
        match (self.precision, self.weights) {
            (Precision::F32, Weights::Tensor(w)) => {
                let (guard, w_layout) = w.storage_and_layout();
                let Storage::Cpu(w_storage) = &*guard else { bail!("matmul weights: expected a CPU tensor") };
                let (w_s, w_offset) = strided(w_layout)?;
                let w_values = f32_values(w_storage, "matmul weights")?;
                let spec = MatmulSpec { src: src_s, weights: w_s, dst: dst_s, bf16_inputs: false, bias: bias.is_some(), relu: self.relu };
                plan_for(plans, spec)?.run_f32(&src_values[src_offset..], &w_values[w_offset..], bias, dst_values)
            }
            (Precision::Bf16, weights) => {
                let src_b = gather_bf16(src_values, src_offset, src_s, src_bf16)?;
                let mirror_guard;
                let (w_s, w_values): (Strided, &[bf16]) = match weights {
                    Weights::Tensor(w) => {
                        let (guard, w_layout) = w.storage_and_layout();
                        let Storage::Cpu(w_storage) = &*guard else { bail!("matmul weights: expected a CPU tensor") };
                        let (w_s, w_offset) = strided(w_layout)?;
                        (gather_bf16(f32_values(w_storage, "matmul weights")?, w_offset, w_s, weights_bf16)?, weights_bf16)
                    }
                    Weights::Mirror { mirror, transposed } => {
                        mirror_guard = mirror.values.lock().expect("not poisoned");
                        let s = Strided::row_major(mirror.rows, mirror.cols);
                        (if transposed { s.t() } else { s }, &mirror_guard)
                    }
                };
                let spec = MatmulSpec { src: src_b, weights: w_s, dst: dst_s, bf16_inputs: true, bias: bias.is_some(), relu: self.relu };
                plan_for(plans, spec)?.run_bf16(src_bf16, w_values, bias, dst_values)
            }
            (Precision::F32, Weights::Mirror { .. }) => bail!("matmul: a bf16 mirror in an f32 product"),
        }
        .map_err(|e| candle_core::Error::Msg(e.to_string()))
    }
}

impl Site {
    /// `dst ← src · weights [+ bias] [ReLU]`, in `precision`; `dst` is written in place.
    pub fn product(&self, dst: &Tensor, src: &Tensor, weights: Weights<'_>, bias: Option<&Tensor>, relu: bool, precision: Precision) -> Result<()> {
        dst.inplace_op2(src, &Product { site: self, weights, bias, relu, precision })
    }
}
