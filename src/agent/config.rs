//! SAC's hyper-parameters, one documented struct; the paper code's values are a named preset.

use serde::{Deserialize, Serialize};

/// How the entropy temperature α is set.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", tag = "mode", deny_unknown_fields)]
pub enum Alpha {
    /// A constant α (the paper's code: 0.1, never tuned).
    Fixed { value: f64 },
    /// α tuned by gradient descent towards a target entropy of −dim(action) (what the paper's
    /// text describes), starting from `initial`.
    Auto { initial: f64, learning_rate: f64 },
}

/// The arithmetic of the networks' matrix products.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Precision {
    /// f32 products (AVX-512).
    #[default]
    F32,
    /// bf16 inputs with f32 accumulation on the AMX units; master weights, Adam's moments,
    /// losses and every element-wise step stay f32. Needs a CPU with AMX-BF16.
    Bf16,
}

impl Precision {
    pub fn name(self) -> &'static str {
        match self {
            Precision::F32 => "f32",
            Precision::Bf16 => "bf16",
        }
    }

    /// The precision the products run in when this one is asked: bf16 needs AMX (see
    /// `crate::onednn::amx_unavailable`), else f32.
    pub fn effective(self) -> Precision {
        match self {
            Precision::Bf16 if crate::onednn::amx_unavailable().is_some() => Precision::F32,
            asked => asked,
        }
    }
}

/// Every value of the method. Field docs are the meaning; [`SacConfig::paper`] the paper's code.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SacConfig {
    /// Hidden layer widths of actor and critics (ReLU between layers).
    pub hidden: Vec<usize>,
    pub actor_learning_rate: f64,
    pub critic_learning_rate: f64,
    /// Discount γ.
    pub gamma: f64,
    /// Soft target update rate τ, applied after every gradient step.
    pub tau: f64,
    pub batch_size: usize,
    /// Transitions the replay buffer holds, demonstrations included.
    pub buffer_capacity: usize,
    /// Gradient steps per environment step (done before the step, as the paper's code).
    pub updates_per_step: usize,
    /// Updates start only once the buffer holds more than this many transitions.
    pub warmup_transitions: usize,
    /// Rewards are multiplied by this when sampled.
    pub reward_scale: f64,
    /// The paper's augmentation: Gaussian noise on sampled states and actions with one scalar
    /// std per batch, `augmentation_scale · mean(|x|)`; next states untouched. 0 turns it off.
    pub augmentation_scale: f64,
    pub alpha: Alpha,
    /// The actor's log-std is clamped to this range.
    pub log_std_bounds: [f64; 2],
    /// The networks' matrix products: `"f32"` (the default) or `"bf16"` (AMX).
    #[serde(default)]
    pub precision: Precision,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("sac option `{key}` = {value}: {expected}")]
pub struct SacConfigError {
    pub key: &'static str,
    pub value: String,
    pub expected: &'static str,
}

impl SacConfig {
    /// The paper's code: 512×2 networks, Adam 1e-4, γ 0.99, τ 0.005, batch 64, buffer 10⁶,
    /// 4 updates per step after 64,000 transitions, rewards ×100, augmentation 0.1, α = 0.1.
    pub fn paper() -> SacConfig {
        SacConfig {
            hidden: vec![512, 512],
            actor_learning_rate: 1e-4,
            critic_learning_rate: 1e-4,
            gamma: 0.99,
            tau: 0.005,
            batch_size: 64,
            buffer_capacity: 1_000_000,
            updates_per_step: 4,
            warmup_transitions: 64 * 1000,
            reward_scale: 100.0,
            augmentation_scale: 0.1,
            alpha: Alpha::Fixed { value: 0.1 },
            log_std_bounds: [-20.0, 2.0],
            precision: Precision::F32,
        }
    }

    pub fn validate(&self) -> Result<(), SacConfigError> {
        let fail = |key, value: String, expected| Err(SacConfigError { key, value, expected });
        if self.hidden.is_empty() || self.hidden.contains(&0) {
            return fail("hidden", format!("{:?}", self.hidden), "expected at least one layer, each wider than 0");
        }
        for (key, lr) in [("actor_learning_rate", self.actor_learning_rate), ("critic_learning_rate", self.critic_learning_rate)] {
            if !(lr.is_finite() && lr > 0.0) {
                return fail(key, lr.to_string(), "expected a finite number > 0");
            }
        }
        if !(0.0..=1.0).contains(&self.gamma) {
            return fail("gamma", self.gamma.to_string(), "expected a number in [0, 1]");
        }
        if !(0.0..=1.0).contains(&self.tau) {
            return fail("tau", self.tau.to_string(), "expected a number in [0, 1]");
        }
        if self.batch_size == 0 {
            return fail("batch_size", "0".into(), "expected at least 1");
        }
        if self.buffer_capacity < self.batch_size {
            return fail("buffer_capacity", self.buffer_capacity.to_string(), "expected at least batch_size");
        }
        if !(self.reward_scale.is_finite()) {
            return fail("reward_scale", self.reward_scale.to_string(), "expected a finite number");
        }
        if !(self.augmentation_scale.is_finite() && self.augmentation_scale >= 0.0) {
            return fail("augmentation_scale", self.augmentation_scale.to_string(), "expected a finite number >= 0");
        }
        match self.alpha {
            Alpha::Fixed { value } if !(value.is_finite() && value >= 0.0) => {
                return fail("alpha.value", value.to_string(), "expected a finite number >= 0")
            }
            Alpha::Auto { initial, learning_rate } if !(initial > 0.0 && initial.is_finite() && learning_rate > 0.0) => {
                return fail("alpha", format!("initial {initial}, learning_rate {learning_rate}"), "expected initial > 0 and learning_rate > 0")
            }
            _ => {}
        }
        let [lo, hi] = self.log_std_bounds;
        if !(lo < hi) {
            return fail("log_std_bounds", format!("{:?}", self.log_std_bounds), "expected [low, high] with low < high");
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_preset_is_valid_and_checks_catch_bad_values() {
        let paper = SacConfig::paper();
        assert!(paper.validate().is_ok());
        assert_eq!(SacConfig { gamma: 1.5, ..paper.clone() }.validate().unwrap_err().key, "gamma");
        assert_eq!(SacConfig { hidden: vec![], ..paper.clone() }.validate().unwrap_err().key, "hidden");
        assert_eq!(SacConfig { alpha: Alpha::Fixed { value: f64::NAN }, ..paper }.validate().unwrap_err().key, "alpha.value");
    }
}
