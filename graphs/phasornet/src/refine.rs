//! The gated coarse-to-fine refinement module (GCFRM): Stream-1, a full-resolution conv
//! stream, coupled with Stream-2, a WQA encoder-decoder from 1 to 1/8 with CDGA skips (eq. 7).
//! With `refine_scale` 2 both streams run one level lower (1/2 to 1/16), and a convex
//! upsampling brings the result to full size.

use phasor_graph::{ConvOpts, PadMode, ResizeMode, Result, Tensor, Value};

use crate::{c_of, Net};

impl Net<'_> {
    /// pi, a Stream-1 stage: three 3x3 convs with ReLU over the concatenation of `parts`.
    pub(crate) fn stream_one_stage(&mut self, name: &str, parts: &[Value]) -> Result<Value> {
        let cs = self.cfg.stream1_channels;
        self.scoped(name, |n| {
            let mut y = n.conv_over("0", parts, cs, 3, true)?;
            y = n.g.relu(y)?;
            for i in 1..3 {
                y = n.conv(&i.to_string(), y, cs, 3, 1, 1, true)?;
                y = n.g.relu(y)?;
            }
            Ok(y)
        })
    }

    /// Phi_down: a Stream-1 map (full resolution) brought to 1/2^level by a strided conv.
    pub(crate) fn phi_down(
        &mut self,
        name: &str,
        x: Value,
        level: usize,
        cout: usize,
    ) -> Result<Value> {
        if level == 0 {
            return self.conv(name, x, cout, 1, 1, 1, true);
        }
        let s = 1usize << level;
        let cin = c_of(&self.g, x);
        let (w, b) = self.conv_params(name, [cout, cin, s, s], Some(cout))?;
        self.scoped(name, |n| {
            n.g.conv(x, w, b, &ConvOpts::valid().stride(s as i64))
        })
    }

    /// A Stream-2 map at 1/2^level projected to Stream-1's width and upsampled to full size.
    pub(crate) fn stream_two_to_one(
        &mut self,
        name: &str,
        y: Value,
        level: usize,
    ) -> Result<Value> {
        let cs = self.cfg.stream1_channels;
        let p = self.conv(name, y, cs, 1, 1, 1, true)?;
        if level == 0 {
            return Ok(p);
        }
        let s = (1usize << level) as f32;
        self.g.resize(p, &[s, s], ResizeMode::Linear, "half_pixel")
    }

    /// RAFT-Stereo's convex upsampling by 2 of the half-resolution disparity `d` (already in
    /// full-resolution pixels): each full-resolution pixel is a convex combination of the 3x3
    /// half-resolution values around its parent, weighted by a softmax over the nine of a mask
    /// that two convs predict from `parts`. Border values repeat (RAFT pads with zeros, which
    /// pulls the border towards 0 until the mask learns to avoid it).
    pub(crate) fn convex_upsample(
        &mut self,
        name: &str,
        d: Value,
        parts: &[Value],
    ) -> Result<Value> {
        let hidden = parts.iter().map(|p| c_of(&self.g, *p)).sum();
        self.scoped(name, |n| {
            let m = n.conv_over("0", parts, hidden, 3, true)?;
            let m = n.g.relu(m)?;
            let m = n.conv("1", m, 9 * 4, 1, 1, 1, true)?;
            // RAFT's 0.25 keeps the softmax soft at the start of training
            let quarter = n.g.scalar_f32(0.25)?;
            let m = n.g.mul(m, quarter)?;
            // [N, 9 taps, 4 sub-pixels (2i + j), h, w], normalised over the taps
            let s = n.g.shape(m).to_vec();
            let dims = [s[0].clone(), 9.into(), 4.into(), s[2].clone(), s[3].clone()];
            let m = n.g.reshape(m, &dims)?;
            let top = n.g.reduce_max(m, &[1], true)?;
            let shifted = n.g.sub(m, top)?;
            let e = n.g.exp(shifted)?;
            // tap 3 ky + kx of the edge-padded disparity, [N, 9, 1, h, w]
            let padded = n.g.pad(d, &[0, 0, 1, 1, 0, 0, 1, 1], PadMode::Edge, 0.0)?;
            let mut one_hot = vec![0f32; 81];
            for k in 0..9 {
                one_hot[k * 9 + k] = 1.0;
            }
            let picks = n.g.constant(Tensor::f32(&[9, 1, 3, 3], one_hot))?;
            let taps = n.g.conv(padded, picks, None, &ConvOpts::valid())?;
            let taps = n.g.unsqueeze(taps, &[2])?;
            let weighted = n.g.mul(e, taps)?;
            let num = n.g.reduce_sum(weighted, &[1], false)?;
            let den = n.g.reduce_sum(e, &[1], false)?;
            let up = n.g.div(num, den)?;
            n.g.depth_to_space(up, 2)
        })
    }

    /// GCFRM: the conv stream (x0..x6) coupled with the wavelet transformer encoder-decoder
    /// (1 -> 1/8 -> 1, or 1/2 -> 1/16 -> 1/2); the residual is added to d_init, and at
    /// `refine_scale` 2 the sum is upsampled to full size.
    pub fn refine(&mut self, cv1: Value, f1: Value, d_init: Value) -> Result<Value> {
        let (cg, cs) = (self.cfg.refine_channels, self.cfg.stream1_channels);
        let heads = self.cfg.refine_heads;
        self.scoped("refine", |n| {
            // Stream-1 input and Stream-2 input projection
            let s1_in = n.conv_over("stream1.input", &[f1, d_init], cs, 1, true)?;
            let mut x = n.stream_one_stage("stream1.stages.0", &[s1_in])?;
            n.probe("refine.stream1.0".into(), x);
            let mut cur = n.conv_over("input", &[cv1, f1, d_init], cg, 1, true)?;
            let mut skips = Vec::new();
            let mut stage = 1;
            for (level, &level_heads) in heads.iter().enumerate().take(3) {
                let c = cg << level;
                let xd = n.phi_down(&format!("encoder.{level}.down_stream1"), x, level, cs)?;
                let fused =
                    n.conv_over(&format!("encoder.{level}.fuse"), &[cur, xd], c, 1, true)?;
                let e = n.wqa_block(&format!("encoder.{level}.block"), fused, level_heads)?;
                let y = n.stream_two_to_one(&format!("stream1.from_stream2.{stage}"), e, level)?;
                x = n.stream_one_stage(&format!("stream1.stages.{stage}"), &[x, y])?;
                n.probe(format!("refine.stream1.{stage}"), x);
                stage += 1;
                n.probe(format!("refine.encoder.{level}"), e);
                skips.push(e);
                cur = n.conv(
                    &format!("encoder.{level}.downsample"),
                    e,
                    2 * c,
                    3,
                    2,
                    1,
                    true,
                )?;
            }
            let mut z = n.wqa_block("bottleneck", cur, heads[3])?;
            n.probe("refine.bottleneck".into(), z);
            for level in (0..3).rev() {
                let c = cg << level;
                let up_name = format!("decoder.{level}.up");
                let cin = c_of(&n.g, z);
                let (w, b) = n.conv_params(&up_name, [cin, 2 * c, 2, 2], Some(2 * c))?;
                let up = n.scoped(&up_name, |n| {
                    n.g.conv_transpose(z, w, b, &ConvOpts::valid().stride(2))
                })?;
                let skip = if n.cfg.cdga {
                    n.cdga(&format!("decoder.{level}.cdga"), skips[level])?
                } else {
                    skips[level]
                };
                let xd = n.phi_down(&format!("decoder.{level}.down_stream1"), x, level, c)?;
                let fused = n.conv_over(
                    &format!("decoder.{level}.fuse"),
                    &[up, skip, xd],
                    c,
                    1,
                    true,
                )?;
                z = n.wqa_block(&format!("decoder.{level}.block"), fused, heads[level])?;
                n.probe(format!("refine.decoder.{level}"), z);
                let y = n.stream_two_to_one(&format!("stream1.from_stream2.{stage}"), z, level)?;
                x = n.stream_one_stage(&format!("stream1.stages.{stage}"), &[x, y])?;
                n.probe(format!("refine.stream1.{stage}"), x);
                stage += 1;
            }
            let residual = n.conv_over("output", &[z, x], 1, 1, true)?;
            let d = n.g.add(d_init, residual)?;
            if n.cfg.refine_scale == 1 {
                return Ok(d);
            }
            n.convex_upsample("upsample", d, &[z, x])
        })
    }
}
