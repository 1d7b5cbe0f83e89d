//! The harness's seeded choices, on the crate's own SplitMix64 (the same sequence on every
//! machine), so that a seed and an input number replay an input exactly.

use skelcache::synth::random::SplitMix64;

pub struct Rng(SplitMix64);

impl Rng {
    /// The generator of input `index` of `reader` under `seed`: every input is replayable on its own.
    pub fn for_input(seed: u64, reader: &str, index: u64) -> Rng {
        let name = reader.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| (h ^ b as u64).wrapping_mul(0x0000_0100_0000_01b3));
        let mut mixer = SplitMix64::new(seed ^ name.rotate_left(17) ^ index.wrapping_mul(0x9e37_79b9_7f4a_7c15));
        Rng(SplitMix64::new(mixer.next_u64()))
    }

    pub fn next_u64(&mut self) -> u64 {
        self.0.next_u64()
    }

    /// A number in 0..n (n > 0).
    pub fn below(&mut self, n: usize) -> usize {
        assert!(n > 0, "below(0)");
        (self.next_u64() % n as u64) as usize
    }

    /// True with probability `p`.
    pub fn chance(&mut self, p: f64) -> bool {
        self.0.unit() < p
    }

    pub fn pick<'a, T>(&mut self, items: &'a [T]) -> &'a T {
        &items[self.below(items.len())]
    }
}
