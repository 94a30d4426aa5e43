//! The link's own random numbers: SplitMix64 exactly as the design defines it
//! (docs/design.md, "The link"), plus uniform and normal draws built on it. Ours rather than a
//! crate's so a seed gives bit-identical runs whatever crate versions are in the lock file.

/// The SplitMix64 increment (docs/design.md, "The link").
const GOLDEN_GAMMA: u64 = 0x9E37_79B9_7F4A_7C15;
/// 2⁻⁵³: maps the top 53 bits of a draw onto [0, 1).
const UNIT_SCALE: f64 = 1.0 / (1u64 << 53) as f64;

/// The SplitMix64 finaliser applied to one state value.
fn mix(state: u64) -> u64 {
    let mut z = state;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The generator (docs/design.md, "The link"): `state += γ; z = mix(state)`; `U = (z >> 11)·2⁻⁵³`.
#[derive(Debug, Clone)]
pub struct SplitMix64 {
    state: u64,
}

impl SplitMix64 {
    /// A generator starting from `seed` (every seed is valid).
    pub fn new(seed: u64) -> Self {
        Self { state: seed }
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(GOLDEN_GAMMA);
        mix(self.state)
    }

    /// Uniform on [0, 1) with 53 random bits.
    pub fn next_unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * UNIT_SCALE
    }

    /// The `index`-th (0-based) unit draw of a generator seeded with `seed`, without stepping
    /// through the earlier ones: SplitMix64's state after k steps is `seed + k·γ`. This is what
    /// makes the `hold` and `linear` delays pure functions of time.
    pub fn unit_at(seed: u64, index: u64) -> f64 {
        let state = seed.wrapping_add(GOLDEN_GAMMA.wrapping_mul(index.wrapping_add(1)));
        (mix(state) >> 11) as f64 * UNIT_SCALE
    }
}

/// Uniform, Bernoulli and normal draws for the link's random elements.
#[derive(Debug, Clone)]
pub struct LinkRng {
    source: SplitMix64,
    /// Box–Muller yields two deviates; the second is kept for the next call.
    spare_normal: Option<f64>,
}

impl LinkRng {
    /// A generator starting from `seed` (the same seed, the same draws).
    pub fn new(seed: u64) -> Self {
        Self {
            source: SplitMix64::new(seed),
            spare_normal: None,
        }
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.source.next_u64()
    }

    /// Uniform on [0, 1).
    pub fn unit(&mut self) -> f64 {
        self.source.next_unit()
    }

    /// Uniform on [low, high).
    pub fn uniform(&mut self, low: f64, high: f64) -> f64 {
        low + (high - low) * self.unit()
    }

    /// True with probability `p` (p ≤ 0 never, p ≥ 1 always).
    pub fn chance(&mut self, p: f64) -> bool {
        self.unit() < p
    }

    /// Uniform integer in [0, n); `n` must be > 0. Multiply-shift: bias below 2⁻³² for the
    /// small n used here (byte positions in a frame).
    pub fn below(&mut self, n: usize) -> usize {
        ((u128::from(self.next_u64()) * n as u128) >> 64) as usize
    }

    /// Standard normal deviate (Box–Muller).
    pub fn standard_normal(&mut self) -> f64 {
        if let Some(spare) = self.spare_normal.take() {
            return spare;
        }
        // 1 − U is in (0, 1], so the logarithm is finite.
        let radius = (-2.0 * (1.0 - self.unit()).ln()).sqrt();
        let angle = std::f64::consts::TAU * self.unit();
        self.spare_normal = Some(radius * angle.sin());
        radius * angle.cos()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The first outputs for seed 12345, from the reference implementation's checkpoints.json.
    const REFERENCE_U64: [u64; 3] = [
        2454886589211414944,
        3778200017661327597,
        2205171434679333405,
    ];

    #[test]
    fn splitmix_matches_reference_outputs() {
        let mut rng = SplitMix64::new(12345);
        for expected in REFERENCE_U64 {
            assert_eq!(rng.next_u64(), expected);
        }
    }

    #[test]
    fn unit_at_jumps_to_the_same_draw() {
        let mut rng = SplitMix64::new(777);
        for index in 0..50 {
            assert_eq!(
                rng.next_unit().to_bits(),
                SplitMix64::unit_at(777, index).to_bits()
            );
        }
    }

    #[test]
    fn normal_draws_have_unit_moments() {
        let mut rng = LinkRng::new(9);
        let n = 200_000;
        let draws: Vec<f64> = (0..n).map(|_| rng.standard_normal()).collect();
        let mean = draws.iter().sum::<f64>() / n as f64;
        let var = draws.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64;
        assert!(mean.abs() < 0.01, "mean {mean}");
        assert!((var - 1.0).abs() < 0.01, "variance {var}");
    }

    #[test]
    fn below_stays_in_range_and_covers_it() {
        let mut rng = LinkRng::new(3);
        let mut seen = [false; 7];
        for _ in 0..1000 {
            let k = rng.below(7);
            assert!(k < 7);
            seen[k] = true;
        }
        assert!(seen.iter().all(|&s| s));
    }
}
