//! numpy's default random stream, bit for bit: `Generator(PCG64(SeedSequence(seed)))`.
//!
//! Gymnasium seeds every environment with `np.random.default_rng`-style generators, and the
//! kitchen's observation noise is drawn from one. Reproducing the stream exactly is what makes
//! "same seed, same observation as Gymnasium-Robotics" true rather than approximately true.
//!
//! Not for: the harness's own randomness (exploration, sampling), which needs no numpy parity.

/// numpy's `SeedSequence` (pool size 4) reduced to what `PCG64` asks of it.
mod seed_sequence {
    const INIT_A: u32 = 0x43b0_d7e5;
    const MULT_A: u32 = 0x931e_8875;
    const INIT_B: u32 = 0x8b51_f9dd;
    const MULT_B: u32 = 0x58f3_8ded;
    const MIX_MULT_L: u32 = 0xca01_f9dd;
    const MIX_MULT_R: u32 = 0x4973_f715;
    const XSHIFT: u32 = 16;
    const POOL_SIZE: usize = 4;

    fn hashmix(value: u32, hash_const: &mut u32) -> u32 {
        let mut value = value ^ *hash_const;
        *hash_const = hash_const.wrapping_mul(MULT_A);
        value = value.wrapping_mul(*hash_const);
        value ^ (value >> XSHIFT)
    }

    fn mix(x: u32, y: u32) -> u32 {
        let result = MIX_MULT_L.wrapping_mul(x).wrapping_sub(MIX_MULT_R.wrapping_mul(y));
        result ^ (result >> XSHIFT)
    }

    /// The entropy words of a non-negative integer seed: 32-bit little-endian limbs, at least one.
    fn entropy_words(seed: u128) -> Vec<u32> {
        let mut words = Vec::new();
        let mut rest = seed;
        loop {
            words.push(rest as u32);
            rest >>= 32;
            if rest == 0 {
                return words;
            }
        }
    }

    fn pool(seed: u128) -> [u32; POOL_SIZE] {
        let entropy = entropy_words(seed);
        let mut pool = [0u32; POOL_SIZE];
        let mut hash_const = INIT_A;
        for (i, slot) in pool.iter_mut().enumerate() {
            *slot = hashmix(entropy.get(i).copied().unwrap_or(0), &mut hash_const);
        }
        for src in 0..POOL_SIZE {
            for dst in 0..POOL_SIZE {
                if src != dst {
                    pool[dst] = mix(pool[dst], hashmix(pool[src], &mut hash_const));
                }
            }
        }
        for &word in entropy.iter().skip(POOL_SIZE) {
            for slot in pool.iter_mut() {
                *slot = mix(*slot, hashmix(word, &mut hash_const));
            }
        }
        pool
    }

    /// `SeedSequence(seed).generate_state(n, np.uint64)`.
    pub fn generate_state_u64(seed: u128, n: usize) -> Vec<u64> {
        let pool = pool(seed);
        let mut hash_const = INIT_B;
        let words: Vec<u32> = (0..2 * n)
            .map(|i| {
                let mut value = pool[i % POOL_SIZE] ^ hash_const;
                hash_const = hash_const.wrapping_mul(MULT_B);
                value = value.wrapping_mul(hash_const);
                value ^ (value >> XSHIFT)
            })
            .collect();
        // numpy views the uint32 words as little-endian uint64 pairs.
        words.chunks(2).map(|w| u64::from(w[0]) | (u64::from(w[1]) << 32)).collect()
    }
}

/// PCG-XSL-RR 128/64, numpy's `PCG64`, seeded as numpy seeds it.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct NumpyRng {
    state: u128,
    increment: u128,
}

const PCG_MULTIPLIER: u128 = (2_549_297_995_355_413_924u128 << 64) + 4_865_540_595_714_422_341u128;

impl NumpyRng {
    /// `np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed)))`.
    pub fn from_seed(seed: u64) -> NumpyRng {
        let words = seed_sequence::generate_state_u64(u128::from(seed), 4);
        let initial_state = (u128::from(words[0]) << 64) | u128::from(words[1]);
        let sequence = (u128::from(words[2]) << 64) | u128::from(words[3]);
        let mut rng = NumpyRng { state: 0, increment: (sequence << 1) | 1 };
        rng.advance();
        rng.state = rng.state.wrapping_add(initial_state);
        rng.advance();
        rng
    }

    fn advance(&mut self) {
        self.state = self.state.wrapping_mul(PCG_MULTIPLIER).wrapping_add(self.increment);
    }

    /// `bit_generator.random_raw()`.
    pub fn next_u64(&mut self) -> u64 {
        self.advance();
        let high = (self.state >> 64) as u64;
        let low = self.state as u64;
        (high ^ low).rotate_right((self.state >> 122) as u32)
    }

    /// A double in [0, 1) with 53 random bits, as numpy's `next_double`.
    pub fn next_f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / 9_007_199_254_740_992.0)
    }

    /// `Generator.uniform(low, high)` for one value: `low + (high - low) · next_double`.
    pub fn uniform(&mut self, low: f64, high: f64) -> f64 {
        low + (high - low) * self.next_f64()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn distinct_seeds_give_distinct_streams() {
        let mut a = NumpyRng::from_seed(0);
        let mut b = NumpyRng::from_seed(1);
        assert_ne!(a.next_u64(), b.next_u64());
    }

    #[test]
    fn uniform_stays_in_range() {
        let mut rng = NumpyRng::from_seed(3);
        for _ in 0..10_000 {
            let x = rng.uniform(-1.0, 1.0);
            assert!((-1.0..1.0).contains(&x));
        }
    }
}
