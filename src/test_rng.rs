//! The unit tests' random inputs: xorshift64* (Vigna 2016), the same sequence for a seed on every
//! run, so that the tests need no crate for it.

pub(crate) struct TestRng(u64);

impl TestRng {
    /// `seed` must not be zero.
    pub fn new(seed: u64) -> TestRng {
        debug_assert_ne!(seed, 0);
        TestRng(seed)
    }

    pub fn next_u64(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }

    /// Uniform in `[0, 1)`, 24 bits.
    pub fn unit(&mut self) -> f32 {
        (self.next_u64() >> 40) as f32 / (1u64 << 24) as f32
    }

    /// Uniform in `[-1, 1)`.
    pub fn signed(&mut self) -> f32 {
        self.unit() * 2.0 - 1.0
    }
}
