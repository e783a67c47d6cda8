//! Soft Actor-Critic on candle (CPU): the learning core.
//!
//! - [`SacConfig`]: every value of the method, with the paper code's values as
//!   [`SacConfig::paper`];
//! - [`networks`]: the tanh-squashed Gaussian actor and the twin critics with explicit forward
//!   and backward passes into buffers made once, initialised from a seeded RNG (Xavier-uniform
//!   weights, zero biases) so that a seed fixes them bit for bit; their matrix products run
//!   through oneDNN (`matmul`, `crate::onednn`) in f32 or, with [`Precision::Bf16`], with bf16
//!   inputs on the AMX units;
//! - [`adam`]: Adam's schedule; its moments sit packed beside each parameter and one fused
//!   kernel (`kernels`) updates parameter and moments in a single pass;
//! - [`Sac`]: acting and the gradient step, `update(&Batch) -> UpdateInfo`.
//!
//! Every random draw (initial weights, exploration, the reparameterisation noise, the
//! augmentation) comes from the agent's own seeded RNG, never from candle's unseeded one.
//!
//! Not for: when to update, phases or data collection (see the training loop), nor storage
//! (see `crate::buffer`).

pub mod adam;
mod config;
mod kernels;
mod matmul;
pub mod networks;
mod sac;

pub use config::{Alpha, Precision, SacConfig, SacConfigError};
pub use sac::{Sac, SacState, UpdateInfo};
