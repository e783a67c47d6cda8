//! `bench update`: gradient updates per second of the SAC step (critics, actor, α, soft target
//! update) for the paper's networks, and the arithmetic rate that implies.
//!
//! FLOPs are counted from the layer sizes, as the update computes them: a dense layer costs
//! `2·B·in·out` for its forward pass, as much again for its weight gradient and as much for the
//! gradient at its input. One update: the actor forward on s′ and both target critics forward;
//! both critics forward, their weight gradients and their input gradients above the first layer;
//! the actor and both critics forward again, the critics' input gradients through every layer,
//! and the actor's weight gradients and input gradients above its first layer.
//! `scripts/bench_update_torch.py` times the same update in PyTorch.

use std::time::Instant;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::agent::{Sac, SacConfig};
use crate::buffer::{Batch, Mixing, ReplayBuffer, Transition};

/// The result of one measurement.
#[derive(Debug, Clone)]
pub struct UpdateBench {
    pub threads: usize,
    pub updates_per_second: f64,
    pub flops_per_update: f64,
}

impl UpdateBench {
    pub fn gflops(&self) -> f64 {
        self.updates_per_second * self.flops_per_update / 1e9
    }
}

/// FLOPs of one update (see the module docs).
pub fn flops_per_update(obs: usize, act: usize, hidden: &[usize], batch: usize) -> f64 {
    let dense = |(fan_in, fan_out): (usize, usize)| 2.0 * (batch * fan_in * fan_out) as f64;
    let pairs = |sizes: &[usize]| -> Vec<(usize, usize)> { sizes.windows(2).map(|w| (w[0], w[1])).collect() };
    let trunk_sizes: Vec<usize> = std::iter::once(obs).chain(hidden.iter().copied()).collect();
    let features = *trunk_sizes.last().expect("at least the input");
    let trunk = pairs(&trunk_sizes);
    let heads = [(features, act), (features, act)];
    let critic_sizes: Vec<usize> = std::iter::once(obs + act).chain(hidden.iter().copied()).chain([1]).collect();
    let critic = pairs(&critic_sizes);
    let sum = |layers: &[(usize, usize)]| layers.iter().copied().map(dense).sum::<f64>();
    let actor_forward = sum(&trunk) + sum(&heads);
    let critic_forward = sum(&critic);
    let target = actor_forward + 2.0 * critic_forward;
    let critic_step = 2.0 * (critic_forward + critic_forward + sum(&critic[1..]));
    let actor_step = actor_forward + 2.0 * (critic_forward + critic_forward) + actor_forward + sum(&trunk[1..]) + sum(&heads);
    target + critic_step + actor_step
}

fn random_batches(obs: usize, act: usize, batch: usize, count: usize, seed: u64) -> anyhow::Result<Vec<Batch>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut buffer = ReplayBuffer::new(obs, act, 10_000, Mixing::Split);
    for _ in 0..10_000 {
        let o: Vec<f64> = (0..obs).map(|_| rng.random_range(-1.0..1.0)).collect();
        let a: Vec<f64> = (0..act).map(|_| rng.random_range(-1.0..1.0)).collect();
        let n: Vec<f64> = (0..obs).map(|_| rng.random_range(-1.0..1.0)).collect();
        let reward = f64::from(rng.random_bool(0.1) as u8);
        buffer.add(&Transition { observation: &o, action: &a, reward, next_observation: &n, terminated: reward > 0.0 })?;
    }
    (0..count).map(|_| Ok(buffer.sample(batch, 0.0, &mut rng)?)).collect()
}

/// Times `updates` updates (after `warmup` untimed ones) on a rayon pool of `threads` threads,
/// as a sweep runs them (the whole update on the pool, the critics split across it).
pub fn run(config: &SacConfig, obs: usize, act: usize, updates: usize, warmup: usize, threads: usize) -> anyhow::Result<UpdateBench> {
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build()?;
    pool.install(|| run_on_this_pool(config, obs, act, updates, warmup))
}

fn run_on_this_pool(config: &SacConfig, obs: usize, act: usize, updates: usize, warmup: usize) -> anyhow::Result<UpdateBench> {
    let batches = random_batches(obs, act, config.batch_size, 64, 1)?;
    let mut agent = Sac::new(obs, act, config.clone(), 0)?;
    for batch in batches.iter().cycle().take(warmup) {
        agent.update(batch)?;
    }
    let start = Instant::now();
    for batch in batches.iter().cycle().take(updates) {
        agent.update(batch)?;
    }
    let seconds = start.elapsed().as_secs_f64();
    Ok(UpdateBench {
        threads: rayon::current_num_threads(),
        updates_per_second: updates as f64 / seconds,
        flops_per_update: flops_per_update(obs, act, &config.hidden, config.batch_size),
    })
}

#[cfg(test)]
mod tests {
    #[test]
    fn flop_count_for_the_paper_networks() {
        // Σ in·out: actor trunk 63·512 + 512·512 = 294,400, heads 2·512·9 = 9,216;
        // critic 72·512 + 512·512 + 512 = 299,520, of which 262,656 above the first layer.
        let (trunk, heads, critic, critic_upper) = (294_400.0, 9_216.0, 299_520.0, 262_656.0);
        let unit = 2.0 * 64.0;
        let expected = unit * ((trunk + heads + 2.0 * critic)
            + 2.0 * (2.0 * critic + critic_upper)
            + (2.0 * (trunk + heads) + 4.0 * critic + (trunk - 63.0 * 512.0) + heads));
        assert_eq!(super::flops_per_update(63, 9, &[512, 512], 64), expected);
    }
}
