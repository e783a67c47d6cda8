//! oneDNN's matrix multiply, bound through a small C shim (`shim.c`), for the networks' dense
//! layers: f32 on the AVX-512 units, and bf16 inputs with f32 accumulation on the AMX units
//! where the CPU has them.
//!
//! Why oneDNN: measured on this machine (one core, batch 64, 512×512), its f32 matmul runs at
//! ~150 GFLOP/s where the pure-Rust `gemm` crate that candle uses runs at 50–100, and its bf16
//! matmul dispatches the AMX tiles (`brg:avx512_core_amx_bf16`) at 600–770 GFLOP/s. It is
//! Intel's library made for exactly these products (candle's own `mkl` feature plays the same
//! role, and cannot link here). Debian ships it as `libdnnl-dev` (2.6.3).
//!
//! A [`Matmul`] is one product of fixed shapes, strides, input type and epilogue (bias, ReLU),
//! created once and run many times: `dst (m×n, f32) = src (m×k) · weights (k×n) [+ bias] [ReLU]`.
//! Every run checks that each slice covers its operand's extent, so no call can read or write
//! outside the buffers it is given. Each call runs on the calling thread alone.
//!
//! This is the crate's second FFI module (with `crate::sim`); all of its `unsafe` is here.
//! Not for: what the products mean (see `crate::agent::networks`).

use std::ffi::{c_char, c_int, c_void, CStr};
use std::ptr::NonNull;
use std::sync::OnceLock;

use half::bf16;

#[repr(C)]
struct RawPlan {
    _private: [u8; 0],
}

extern "C" {
    #[allow(clippy::too_many_arguments)]
    fn ks_matmul_create(
        m: i64,
        n: i64,
        k: i64,
        bf16_inputs: c_int,
        src_rs: i64,
        src_cs: i64,
        wei_rs: i64,
        wei_cs: i64,
        dst_rs: i64,
        dst_cs: i64,
        with_bias: c_int,
        relu: c_int,
        error: *mut c_char,
        error_len: usize,
    ) -> *mut RawPlan;
    fn ks_matmul_destroy(plan: *mut RawPlan);
    fn ks_matmul_implementation(plan: *const RawPlan) -> *const c_char;
    fn ks_matmul_execute(plan: *mut RawPlan, src: *const c_void, weights: *const c_void, bias: *const f32, dst: *mut f32) -> c_int;
    fn ks_onednn_version(out: *mut c_char, len: usize);
    fn ks_onednn_effective_isa() -> c_int;
    /// oneDNN's own (libdnnl): the name of a `dnnl_cpu_isa_t`, a static string.
    fn dnnl_cpu_isa2str(isa: c_int) -> *const c_char;
}

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum OnednnError {
    #[error("oneDNN could not make a matmul for {shape}: {message}")]
    Create { shape: String, message: String },
    #[error("oneDNN matmul {shape} failed with status {status}")]
    Execute { shape: String, status: i32 },
    #[error("matmul {shape}: the {operand} slice holds {len} values, its strided extent needs {needed}")]
    Extent { shape: String, operand: &'static str, len: usize, needed: usize },
    #[error("matmul {shape}: {problem}")]
    Shape { shape: String, problem: String },
}

/// A strided matrix operand: `rows × cols`, element (r, c) at `r·row_stride + c·col_stride`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Strided {
    pub rows: usize,
    pub cols: usize,
    pub row_stride: usize,
    pub col_stride: usize,
}

impl Strided {
    /// A row-major `rows × cols` matrix.
    pub fn row_major(rows: usize, cols: usize) -> Strided {
        Strided { rows, cols, row_stride: cols, col_stride: 1 }
    }

    /// The same elements read as the transposed matrix.
    pub fn t(self) -> Strided {
        Strided { rows: self.cols, cols: self.rows, row_stride: self.col_stride, col_stride: self.row_stride }
    }

    /// Elements a slice must hold for every (r, c) to be inside it.
    pub fn extent(&self) -> usize {
        if self.rows == 0 || self.cols == 0 {
            return 0;
        }
        (self.rows - 1) * self.row_stride + (self.cols - 1) * self.col_stride + 1
    }
}

/// What a [`Matmul`] computes; also the key under which callers cache plans.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct MatmulSpec {
    pub src: Strided,
    pub weights: Strided,
    pub dst: Strided,
    /// bf16 source and weights (AMX where present), else f32.
    pub bf16_inputs: bool,
    pub bias: bool,
    pub relu: bool,
}

impl MatmulSpec {
    fn describe(&self) -> String {
        format!(
            "{}×{} · {}×{} ({}{}{})",
            self.src.rows,
            self.src.cols,
            self.weights.rows,
            self.weights.cols,
            if self.bf16_inputs { "bf16" } else { "f32" },
            if self.bias { " + bias" } else { "" },
            if self.relu { ", ReLU" } else { "" }
        )
    }
}

/// One prepared matrix product (see the module docs).
pub struct Matmul {
    plan: NonNull<RawPlan>,
    spec: MatmulSpec,
    implementation: String,
}

// SAFETY: a plan is plain heap state of oneDNN's with no thread affinity; it is only run
// through `&mut self`, so one thread at a time uses it.
unsafe impl Send for Matmul {}

impl Drop for Matmul {
    fn drop(&mut self) {
        // SAFETY: the plan came from ks_matmul_create, is destroyed once, and is not used after.
        unsafe { ks_matmul_destroy(self.plan.as_ptr()) }
    }
}

fn positive(value: usize) -> i64 {
    value as i64
}

impl Matmul {
    pub fn new(spec: MatmulSpec) -> Result<Matmul, OnednnError> {
        let shape_error = |problem: String| OnednnError::Shape { shape: spec.describe(), problem };
        if spec.src.cols != spec.weights.rows {
            return Err(shape_error(format!("the source has {} columns, the weights {} rows", spec.src.cols, spec.weights.rows)));
        }
        if (spec.dst.rows, spec.dst.cols) != (spec.src.rows, spec.weights.cols) {
            return Err(shape_error(format!("the destination is {}×{}", spec.dst.rows, spec.dst.cols)));
        }
        if [spec.src, spec.weights, spec.dst].iter().any(|s| s.rows == 0 || s.cols == 0) {
            return Err(shape_error("an empty operand".into()));
        }
        let mut error = [0 as c_char; 512];
        // SAFETY: every argument is a plain value or the error buffer, whose length is passed;
        // the shim copies what it needs and returns a new plan or null.
        let raw = unsafe {
            ks_matmul_create(
                positive(spec.src.rows),
                positive(spec.weights.cols),
                positive(spec.src.cols),
                c_int::from(spec.bf16_inputs),
                positive(spec.src.row_stride),
                positive(spec.src.col_stride),
                positive(spec.weights.row_stride),
                positive(spec.weights.col_stride),
                positive(spec.dst.row_stride),
                positive(spec.dst.col_stride),
                c_int::from(spec.bias),
                c_int::from(spec.relu),
                error.as_mut_ptr(),
                error.len(),
            )
        };
        let Some(plan) = NonNull::new(raw) else {
            // SAFETY: on failure the shim wrote a NUL-terminated message into the buffer.
            let message = unsafe { CStr::from_ptr(error.as_ptr()) }.to_string_lossy().into_owned();
            return Err(OnednnError::Create { shape: spec.describe(), message });
        };
        // SAFETY: the plan is valid; the returned string is owned by oneDNN's primitive
        // descriptor, which lives as long as the plan, and is copied out at once.
        let implementation = unsafe { CStr::from_ptr(ks_matmul_implementation(plan.as_ptr())) }.to_string_lossy().into_owned();
        Ok(Matmul { plan, spec, implementation })
    }

    pub fn spec(&self) -> &MatmulSpec {
        &self.spec
    }

    /// The kernel oneDNN chose, e.g. `brg:avx512_core_amx_bf16`.
    pub fn implementation(&self) -> &str {
        &self.implementation
    }

    fn check(&self, operand: &'static str, strided: &Strided, len: usize) -> Result<(), OnednnError> {
        let needed = strided.extent();
        if len < needed {
            return Err(OnednnError::Extent { shape: self.spec.describe(), operand, len, needed });
        }
        Ok(())
    }

    fn checked_run(&mut self, src: (*const c_void, usize), weights: (*const c_void, usize), bias: Option<&[f32]>, dst: &mut [f32]) -> Result<(), OnednnError> {
        let spec = self.spec;
        self.check("source", &spec.src, src.1)?;
        self.check("weights", &spec.weights, weights.1)?;
        self.check("destination", &spec.dst, dst.len())?;
        let bias_ptr = match (spec.bias, bias) {
            (true, Some(b)) if b.len() >= spec.dst.cols => b.as_ptr(),
            (true, other) => {
                return Err(OnednnError::Extent { shape: spec.describe(), operand: "bias", len: other.map_or(0, <[f32]>::len), needed: spec.dst.cols })
            }
            (false, _) => std::ptr::null(),
        };
        // SAFETY: every pointer comes from a live slice whose length covers the strided
        // extent the plan reads or writes (checked above; the bias needs n values); the source
        // and weights are only read; `dst` is exclusively borrowed, so nothing else reads or
        // writes it during the call; the plan is used by this thread alone (`&mut self`).
        let status = unsafe { ks_matmul_execute(self.plan.as_ptr(), src.0, weights.0, bias_ptr, dst.as_mut_ptr()) };
        if status != 0 {
            return Err(OnednnError::Execute { shape: spec.describe(), status });
        }
        Ok(())
    }

    /// Runs an f32 plan.
    pub fn run_f32(&mut self, src: &[f32], weights: &[f32], bias: Option<&[f32]>, dst: &mut [f32]) -> Result<(), OnednnError> {
        if self.spec.bf16_inputs {
            return Err(OnednnError::Shape { shape: self.spec.describe(), problem: "a bf16 plan run with f32 inputs".into() });
        }
        self.checked_run((src.as_ptr().cast(), src.len()), (weights.as_ptr().cast(), weights.len()), bias, dst)
    }

    /// Runs a bf16 plan.
    pub fn run_bf16(&mut self, src: &[bf16], weights: &[bf16], bias: Option<&[f32]>, dst: &mut [f32]) -> Result<(), OnednnError> {
        if !self.spec.bf16_inputs {
            return Err(OnednnError::Shape { shape: self.spec.describe(), problem: "an f32 plan run with bf16 inputs".into() });
        }
        self.checked_run((src.as_ptr().cast(), src.len()), (weights.as_ptr().cast(), weights.len()), bias, dst)
    }
}

/// The linked oneDNN's version, e.g. "2.6.3".
pub fn version() -> &'static str {
    static VERSION: OnceLock<String> = OnceLock::new();
    VERSION.get_or_init(|| {
        let mut out = [0 as c_char; 64];
        // SAFETY: the shim writes at most `len` bytes, NUL-terminated, into the buffer.
        unsafe { ks_onednn_version(out.as_mut_ptr(), out.len()) };
        // SAFETY: the buffer is NUL-terminated (snprintf).
        unsafe { CStr::from_ptr(out.as_ptr()) }.to_string_lossy().into_owned()
    })
}

/// The most capable instruction set oneDNN dispatches to on this CPU, e.g. `avx2` or
/// `avx512_core_amx` (oneDNN's `dnnl_cpu_isa_t` names, without their `cpu_isa_` prefix).
pub fn cpu_isa() -> &'static str {
    static ISA: OnceLock<String> = OnceLock::new();
    ISA.get_or_init(|| {
        // SAFETY: both take no pointers; the name is a static NUL-terminated string, or null for
        // a value oneDNN does not know.
        let name = unsafe { dnnl_cpu_isa2str(ks_onednn_effective_isa()) };
        if name.is_null() {
            return "unknown".into();
        }
        // SAFETY: non-null, static and NUL-terminated (above).
        unsafe { CStr::from_ptr(name) }.to_string_lossy().trim_start_matches("cpu_isa_").to_string()
    })
}

/// The kernel oneDNN picks here for a product of the paper networks' size (a batch of 64 through a
/// 512×512 layer), in bf16 or f32, and the instruction set it is generated for, e.g.
/// `gemm:jit on avx2` (f32 on an AMD EPYC; oneDNN names its f32 JIT `gemm:jit` on every CPU, so
/// the name alone does not tell them apart): kernels of other vector units sum in another order,
/// so records are bit for bit the same only where this is.
pub fn product_kernel(bf16: bool) -> String {
    static KERNELS: [OnceLock<String>; 2] = [OnceLock::new(), OnceLock::new()];
    KERNELS[bf16 as usize]
        .get_or_init(|| {
            let spec = MatmulSpec { src: Strided::row_major(64, 512), weights: Strided::row_major(512, 512), dst: Strided::row_major(64, 512), bf16_inputs: bf16, bias: false, relu: false };
            let implementation = Matmul::new(spec).map(|plan| plan.implementation().to_string()).unwrap_or_else(|e| format!("none ({e})"));
            format!("{implementation} on {}", cpu_isa())
        })
        .clone()
}

/// Whether two [`product_kernel`] descriptions name the same generated code, run on CPUs with
/// other extensions: a `brg:<isa>` kernel is generated for the instruction set its name carries
/// (e.g. `brg:avx512_core on avx512_core_bf16` and `brg:avx512_core on avx512_core`), while
/// `gemm:jit` is named alike whatever it is generated for, so only its full description tells.
pub fn same_kernel_code(a: &str, b: &str) -> bool {
    fn code(kernel: &str) -> &str {
        kernel.split(" on ").next().unwrap_or(kernel)
    }
    a == b || (code(a).starts_with("brg:") && code(a) == code(b))
}

/// Why bf16 matrix products would not run on the AMX units here, or `None` if they do: the CPU
/// lacks AMX-BF16, or Linux refused the tile-data permission oneDNN requests (oneDNN then falls
/// back silently to AVX-512 bf16, which is slower than f32, so the answer comes from the kernel
/// oneDNN actually picks for a probe product).
pub fn amx_unavailable() -> Option<String> {
    static ANSWER: OnceLock<Option<String>> = OnceLock::new();
    ANSWER
        .get_or_init(|| {
            let probe = Strided::row_major(64, 64);
            let spec = MatmulSpec { src: probe, weights: probe, dst: probe, bf16_inputs: true, bias: false, relu: false };
            match Matmul::new(spec) {
                Ok(plan) if plan.implementation().contains("amx") => None,
                Ok(plan) => Some(format!(
                    "oneDNN {} picks `{}` for bf16 products on this CPU, not an AMX kernel (the CPU has no AMX-BF16, or Linux refused the AMX permission)",
                    version(),
                    plan.implementation()
                )),
                Err(e) => Some(e.to_string()),
            }
        })
        .clone()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn reference(a: &[f32], sa: Strided, b: &[f32], sb: Strided) -> Vec<f32> {
        let mut out = vec![0.0; sa.rows * sb.cols];
        for r in 0..sa.rows {
            for c in 0..sb.cols {
                out[r * sb.cols + c] = (0..sa.cols).map(|i| a[r * sa.row_stride + i * sa.col_stride] * b[i * sb.row_stride + c * sb.col_stride]).sum();
            }
        }
        out
    }

    #[test]
    fn strided_products_with_bias_and_relu_match_a_plain_loop() {
        let (m, k, n) = (5, 7, 3);
        let a: Vec<f32> = (0..m * k).map(|i| ((i * 7 % 11) as f32 - 5.0) * 0.1).collect();
        let b: Vec<f32> = (0..k * n).map(|i| ((i * 5 % 13) as f32 - 6.0) * 0.1).collect();
        let bias = [0.3f32, -0.2, 0.1];
        // The weights read transposed: stored n×k, used as k×n.
        let b_t: Vec<f32> = (0..n * k).map(|i| b[(i % k) * n + i / k]).collect();
        let weights = Strided::row_major(n, k).t();
        let spec = MatmulSpec { src: Strided::row_major(m, k), weights, dst: Strided::row_major(m, n), bf16_inputs: false, bias: true, relu: true };
        let mut plan = Matmul::new(spec).unwrap();
        let mut dst = vec![0.0; m * n];
        plan.run_f32(&a, &b_t, Some(&bias), &mut dst).unwrap();
        let expected: Vec<f32> = reference(&a, spec.src, &b, Strided::row_major(k, n)).iter().enumerate().map(|(i, v)| (v + bias[i % n]).max(0.0)).collect();
        for (got, want) in dst.iter().zip(&expected) {
            assert!((got - want).abs() < 1e-5, "{dst:?} vs {expected:?}");
        }
        assert!(expected.iter().any(|&v| v == 0.0) && expected.iter().any(|&v| v > 0.0), "the case exercises the ReLU");
    }

    #[test]
    fn a_brgemm_kernel_is_the_same_code_on_cpus_with_other_extensions_and_gemm_jit_is_not() {
        assert!(same_kernel_code("gemm:jit on avx2", "gemm:jit on avx2"));
        assert!(same_kernel_code("brg:avx512_core on avx512_core_bf16", "brg:avx512_core on avx512_core"));
        assert!(!same_kernel_code("gemm:jit on avx2", "gemm:jit on avx512_core"), "gemm:jit's name does not say what it is generated for");
        assert!(!same_kernel_code("brg:avx512_core on avx512_core", "brg:avx512_core_amx on avx512_core_amx"));
        assert!(!same_kernel_code("brg:avx512_core on avx512_core", "gemm:jit on avx2"));
    }

    #[test]
    fn a_slice_shorter_than_its_operand_is_refused() {
        let s = Strided::row_major(4, 4);
        let mut plan = Matmul::new(MatmulSpec { src: s, weights: s, dst: s, bf16_inputs: false, bias: false, relu: false }).unwrap();
        let mut dst = vec![0.0; 16];
        let err = plan.run_f32(&[0.0; 15], &[0.0; 16], None, &mut dst).unwrap_err();
        assert!(matches!(err, OnednnError::Extent { operand: "source", len: 15, needed: 16, .. }), "{err}");
        assert!(Matmul::new(MatmulSpec { src: s, weights: Strided::row_major(3, 4), dst: s, bf16_inputs: false, bias: false, relu: false }).is_err());
    }

    #[test]
    fn bf16_products_agree_with_f32_to_bf16_rounding() {
        if let Some(reason) = amx_unavailable() {
            eprintln!("skipped: {reason}");
            return;
        }
        let (m, k, n) = (16, 64, 32);
        let a: Vec<f32> = (0..m * k).map(|i| ((i * 7 % 23) as f32 - 11.0) * 0.05).collect();
        let b: Vec<f32> = (0..k * n).map(|i| ((i * 5 % 19) as f32 - 9.0) * 0.05).collect();
        let spec = MatmulSpec { src: Strided::row_major(m, k), weights: Strided::row_major(k, n), dst: Strided::row_major(m, n), bf16_inputs: true, bias: false, relu: false };
        let mut plan = Matmul::new(spec).unwrap();
        let to_bf16 = |v: &[f32]| v.iter().map(|&x| bf16::from_f32(x)).collect::<Vec<_>>();
        let mut dst = vec![0.0; m * n];
        plan.run_bf16(&to_bf16(&a), &to_bf16(&b), None, &mut dst).unwrap();
        let expected = reference(&a, spec.src, &b, spec.weights);
        let scale: f32 = (0..k).map(|i| a[i].abs() * b[i * n].abs()).sum::<f32>().max(1.0);
        for (got, want) in dst.iter().zip(&expected) {
            // Inputs rounded to 8 mantissa bits: relative error per product ≤ 2⁻⁸.
            assert!((got - want).abs() <= 8e-3 * scale, "{got} vs {want}");
        }
        eprintln!("bf16 kernel here: {}", plan.implementation());
    }
}
