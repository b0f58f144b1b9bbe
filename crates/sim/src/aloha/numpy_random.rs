//! numpy's legacy `np.random.RandomState(seed).uniform(low, high)`, bit for bit: MT19937 seeded
//! with `init_genrand(seed)` (what an integer seed does), doubles from two 32-bit draws (27 and
//! 26 bits). gym-aloha samples its initial object poses with it, so the same seed gives the
//! same episode here as there.

const N: usize = 624;
const M: usize = 397;

pub struct RandomState {
    mt: [u32; N],
    index: usize,
}

impl RandomState {
    /// `np.random.RandomState(seed)` for an integer seed (0 ..= 2^32 - 1).
    pub fn new(seed: u32) -> Self {
        let mut mt = [0u32; N];
        mt[0] = seed;
        for i in 1..N {
            mt[i] = 1_812_433_253u32
                .wrapping_mul(mt[i - 1] ^ (mt[i - 1] >> 30))
                .wrapping_add(i as u32);
        }
        Self { mt, index: N }
    }

    fn regenerate(&mut self) {
        const UPPER: u32 = 0x8000_0000;
        const LOWER: u32 = 0x7fff_ffff;
        const MATRIX_A: u32 = 0x9908_b0df;
        for i in 0..N {
            let y = (self.mt[i] & UPPER) | (self.mt[(i + 1) % N] & LOWER);
            let mag = if y & 1 == 1 { MATRIX_A } else { 0 };
            self.mt[i] = self.mt[(i + M) % N] ^ (y >> 1) ^ mag;
        }
        self.index = 0;
    }

    fn next_u32(&mut self) -> u32 {
        if self.index >= N {
            self.regenerate();
        }
        let mut y = self.mt[self.index];
        self.index += 1;
        y ^= y >> 11;
        y ^= (y << 7) & 0x9d2c_5680;
        y ^= (y << 15) & 0xefc6_0000;
        y ^ (y >> 18)
    }

    /// `random_sample()`: [0, 1) with 53 random bits.
    pub fn random_sample(&mut self) -> f64 {
        let a = f64::from(self.next_u32() >> 5);
        let b = f64::from(self.next_u32() >> 6);
        (a * 67_108_864.0 + b) / 9_007_199_254_740_992.0
    }

    /// `uniform(low, high)`, one draw per element in order.
    pub fn uniform<const K: usize>(&mut self, ranges: [[f64; 2]; K]) -> [f64; K] {
        ranges.map(|[low, high]| low + (high - low) * self.random_sample())
    }
}
