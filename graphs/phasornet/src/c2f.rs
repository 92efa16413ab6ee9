//! Coarse-to-fine cost-volume refinement (C2FCVR): 1/4 -> 1/2 -> 1, a disparity at each scale
//! (the last stage at 1/2 with `refine_scale` 2).

use phasor_graph::{Result, Value};

use crate::{c_of, Net};

impl Net<'_> {
    /// Twice the hypotheses of a volume (a fixed 1x1 conv: hypothesis 2i is i, 2i+1 the mean
    /// of i and i+1, the last repeated).
    pub fn deepen_volume(&mut self, cv: Value) -> Result<Value> {
        phasor_ops_onnx::deepen_volume(&mut self.g, cv)
    }

    /// Twice the hypotheses and twice the size (bilinear): `ai.phasornet.UpsampleVolume`, or in
    /// the standard form [`Net::deepen_volume`] then `Resize` (the two maps commute; that order
    /// runs the conv at a quarter of the pixels).
    pub fn upsample_volume(&mut self, cv: Value) -> Result<Value> {
        phasor_ops_onnx::upsample_volume(&mut self.g, cv, self.form)
    }

    /// CVR: fuse a volume with the left features, refine with light convs and LeakyReLU, as a
    /// residual on the volume. `bottleneck` uses 1x1-3x3-1x1 (the full-resolution stage).
    pub(crate) fn cost_volume_refinement(
        &mut self,
        name: &str,
        cv: Value,
        feat: Value,
        hidden: usize,
        bottleneck: bool,
    ) -> Result<Value> {
        let d = c_of(&self.g, cv);
        self.scoped(name, |n| {
            let k_outer = if bottleneck { 1 } else { 3 };
            let y = n.conv_over("0", &[cv, feat], hidden, k_outer, true)?;
            let y = n.lrelu(y)?;
            let y = n.conv("1", y, hidden, 3, 1, 1, true)?;
            let y = n.lrelu(y)?;
            let y = n.conv("2", y, d, k_outer, 1, 1, true)?;
            n.g.add(cv, y)
        })
    }

    /// Coarse-to-fine cost volume refinement: 1/4 -> 1/2 -> the finest scale, a disparity at
    /// each. `feats` are the left features at the finest scale (1, or 1/2 with
    /// `refine_scale` 2), 1/2 and 1/4. Returns the finest volume (`max_disp` hypotheses, one
    /// pixel apart) and the disparities (1/4, 1/2, finest).
    pub fn c2f(&mut self, cv4: Value, feats: [Value; 3]) -> Result<(Value, [Value; 3])> {
        let (h, hf) = (self.cfg.cvr_channels, self.cfg.cvr_full_channels);
        let at_full_size = self.cfg.refine_scale == 1;
        let window = self.cfg.d_init_window;
        self.scoped("c2f", |n| {
            let cv4 = n.cost_volume_refinement("cvr4", cv4, feats[2], h, false)?;
            n.probe("c2f.cvr4".into(), cv4);
            let d4 = n.soft_argmin(cv4, 4.0, 0)?;
            let cv2 = n.upsample_volume(cv4)?;
            let cv2 = n.cost_volume_refinement("cvr2", cv2, feats[1], h, false)?;
            n.probe("c2f.cvr2".into(), cv2);
            let d2 = n.soft_argmin(cv2, 2.0, 0)?;
            let cv1 = if at_full_size {
                n.upsample_volume(cv2)?
            } else {
                n.deepen_volume(cv2)?
            };
            let cv1 = n.cost_volume_refinement("cvr1", cv1, feats[0], hf, true)?;
            n.probe("c2f.cvr1".into(), cv1);
            let d1 = n.soft_argmin(cv1, 1.0, window)?;
            Ok((cv1, [d4, d2, d1]))
        })
    }
}
