//! The correlation volume (eq. 1) and the soft-argmin that reads a disparity from a volume.

use phasor_graph::{ConvOpts, Dim, PadMode, Result, Tensor, Value};

use crate::{c_of, Net};

impl Net<'_> {
    /// The correlation volume, eq. 1: `CV(d, h, w) = <f_L(h, w), f_R(h, w - d)> / C` for
    /// d in 0..D/4, zero where w - d falls outside the image.
    pub fn cost_volume(&mut self, fl: Value, fr: Value, hypotheses: usize) -> Result<Value> {
        self.g.scoped("cost_volume", |g| {
            let d = hypotheses as i64;
            let pr = g.pad(fr, &[0, 0, 0, d, 0, 0, 0, 0], PadMode::Constant, 0.0)?;
            let mut planes = Vec::with_capacity(hypotheses);
            for k in 0..d {
                // columns [d - k, W + d - k) of the padded right features: f_R(w - k)
                let end = if k == 0 {
                    Dim::from(i64::MAX)
                } else {
                    Dim::from(-k)
                };
                let shifted = g.slice(pr, &[(3, Dim::from(d - k), end)])?;
                let prod = g.mul(fl, shifted)?;
                planes.push(g.reduce_mean(prod, &[1], true)?);
            }
            g.concat(&planes, 1)
        })
    }

    /// Soft-argmin over the hypothesis axis: `step * sum_d softmax(cv)_d * d`, in input pixels.
    /// Written as max, exp and one 1x1 conv giving both sums: onnxruntime's Softmax over a
    /// non-last axis transposes the whole volume twice (6.6 of 20 s at 384x1248).
    pub fn soft_argmin(&mut self, cv: Value, step: f32) -> Result<Value> {
        let d = c_of(&self.g, cv);
        let m = self.g.reduce_max(cv, &[1], true)?;
        let shifted = self.g.sub(cv, m)?;
        let e = self.g.exp(shifted)?;
        let sums = (0..d)
            .map(|_| 1.0)
            .chain((0..d).map(|i| i as f32 * step))
            .collect();
        let sums = self.g.constant(Tensor::f32(&[2, d, 1, 1], sums))?;
        let sums = self.g.conv(e, sums, None, &ConvOpts::valid())?;
        let parts = self.g.split(sums, 1, &[1, 1])?;
        self.g.div(parts[1], parts[0])
    }
}
