//! Adam's schedule (step count, bias corrections) for tensor parameters, whose moments live
//! packed beside each parameter (see `networks::Param`), and a scalar Adam for log α.

use super::kernels::AdamStep;

const BETA1: f64 = 0.9;
const BETA2: f64 = 0.999;
const EPS: f64 = 1e-8;

/// One optimiser's step counter and learning rate; [`Adam::next_step`] yields the fused kernel
/// for the next step (PyTorch's Adam, no weight decay).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Adam {
    learning_rate: f64,
    steps: u64,
}

impl Adam {
    pub fn new(learning_rate: f64) -> Adam {
        Adam { learning_rate, steps: 0 }
    }

    /// Advances the step count and returns the kernel that applies that step.
    pub fn next_step(&mut self) -> AdamStep {
        self.steps += 1;
        let t = self.steps as i32;
        AdamStep {
            step_size: (self.learning_rate / (1.0 - BETA1.powi(t))) as f32,
            bias_correction2: (1.0 - BETA2.powi(t)) as f32,
            beta1: BETA1 as f32,
            beta2: BETA2 as f32,
            eps: EPS as f32,
        }
    }

    pub fn steps(&self) -> u64 {
        self.steps
    }
}

/// Adam on one scalar (the temperature's log α).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ScalarAdam {
    schedule: Adam,
    m: f64,
    v: f64,
}

impl ScalarAdam {
    pub fn new(learning_rate: f64) -> ScalarAdam {
        ScalarAdam { schedule: Adam::new(learning_rate), m: 0.0, v: 0.0 }
    }

    /// Returns the parameter after one step against `grad`.
    pub fn step(&mut self, value: f64, grad: f64) -> f64 {
        self.schedule.steps += 1;
        let t = self.schedule.steps as i32;
        self.m = BETA1 * self.m + (1.0 - BETA1) * grad;
        self.v = BETA2 * self.v + (1.0 - BETA2) * grad * grad;
        let m_hat = self.m / (1.0 - BETA1.powi(t));
        let v_hat = self.v / (1.0 - BETA2.powi(t));
        value - self.schedule.learning_rate * m_hat / (v_hat.sqrt() + EPS)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn first_adam_step_moves_by_the_learning_rate() {
        // With m̂ = g and v̂ = g² on step one, Adam moves by lr·sign(g) (up to ε).
        let mut adam = ScalarAdam::new(0.01);
        let after = adam.step(1.0, 3.0);
        assert!((after - 0.99).abs() < 1e-8, "{after}");
        let kernel = Adam::new(0.01).next_step();
        assert!((kernel.step_size - 0.1).abs() < 1e-6, "lr / (1 - 0.9)");
    }
}
