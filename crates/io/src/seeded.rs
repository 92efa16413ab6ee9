//! The one seeded stream of the project: xorshift64 (shifts 13, 7, 17). Seeded weights, the
//! synthetic scenes of `phasor synth` and the tests' inputs all draw from it, so a seed gives the
//! same numbers on every machine and in every crate.

/// A xorshift64 stream. Its state is never zero (zero is xorshift's one fixed point).
#[derive(Clone, Debug)]
pub struct XorShift(u64);

impl XorShift {
    /// The stream whose state is `state | 1`.
    pub fn new(state: u64) -> XorShift {
        XorShift(state | 1)
    }

    /// The next 64 bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }

    /// Uniform in [0, 1), from the top 53 bits.
    pub fn unit_f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Uniform in [-1, 1), from the top 24 bits (exact in f32).
    pub fn signed_f32(&mut self) -> f32 {
        ((self.next_u64() >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
    }
}

#[cfg(test)]
mod tests {
    use super::XorShift;

    #[test]
    fn the_stream_is_xorshift64_13_7_17() {
        // the first outputs from state 1, worked by hand from the three shifts
        let mut s = XorShift::new(1);
        let a = 1u64 ^ (1 << 13);
        let a = a ^ (a >> 7);
        let a = a ^ (a << 17);
        assert_eq!(s.next_u64(), a);
        assert_eq!(a, 0x4082_2041);
        // the state stays odd-seeded: 0 and 1 are one stream
        assert_eq!(XorShift::new(0).next_u64(), XorShift::new(1).next_u64());
    }

    #[test]
    fn each_step_applies_the_three_shifts_as_xors() {
        // from a state with bits set everywhere the shifts land, so that an or or an and in
        // place of an xor gives other numbers (from state 1 the first step cannot tell them apart)
        let start = 0x9E37_79B9_7F4A_7C15u64;
        let mut s = XorShift::new(start);
        let mut x = start | 1;
        for step in 0..4 {
            let shifted_13 = x ^ (x << 13);
            let shifted_7 = shifted_13 ^ (shifted_13 >> 7);
            x = shifted_7 ^ (shifted_7 << 17);
            assert_eq!(s.next_u64(), x, "step {step}");
        }
    }

    #[test]
    fn the_floats_are_the_streams_top_bits_and_uniform() {
        let mut s = XorShift::new(7);
        let mut bits = s.clone();
        let (mut sum_unit, mut sum_signed, n) = (0f64, 0f64, 20_000);
        for _ in 0..n / 2 {
            let u = s.unit_f64();
            assert_eq!(u, (bits.next_u64() >> 11) as f64 / 2f64.powi(53));
            let v = s.signed_f32();
            assert_eq!(v, (bits.next_u64() >> 40) as f32 / 2f32.powi(23) - 1.0);
            sum_unit += u;
            sum_signed += f64::from(v);
        }
        // a uniform mean's standard error is 0.29 / sqrt(n / 2) = 0.003 on [0, 1) and twice that on
        // [-1, 1): 0.02 is over three of them
        assert!((sum_unit / (n / 2) as f64 - 0.5).abs() < 0.02);
        assert!((sum_signed / (n / 2) as f64).abs() < 0.02);
    }

    #[test]
    fn ranges() {
        let mut s = XorShift::new(0x9E37_79B9_7F4A_7C15);
        for _ in 0..10_000 {
            let u = s.unit_f64();
            assert!((0.0..1.0).contains(&u));
            let v = s.signed_f32();
            assert!((-1.0..1.0).contains(&v));
        }
    }
}
