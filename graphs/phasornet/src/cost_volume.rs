//! The correlation volume (eq. 1) and the soft-argmin that reads a disparity from a volume.

use phasor_graph::{Dim, PadMode, Result, Value};

use crate::Net;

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

    /// Soft-argmin over the hypothesis axis: `step * sum_d softmax(cv)_d * d`, in input pixels,
    /// over the hypotheses within `window` of the largest (0: all) (`ai.phasornet.SoftArgmin`,
    /// or its decomposition in the standard form).
    pub fn soft_argmin(&mut self, cv: Value, step: f32, window: u32) -> Result<Value> {
        phasor_ops_onnx::soft_argmin(&mut self.g, cv, step, window, self.form)
    }
}
