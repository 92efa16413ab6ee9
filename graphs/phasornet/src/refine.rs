//! The gated coarse-to-fine refinement module (GCFRM): Stream-1, a full-resolution conv
//! stream, coupled with Stream-2, a WQA encoder-decoder from 1 to 1/8 with CDGA skips (eq. 7).

use phasor_graph::{ConvOpts, ResizeMode, Result, Value};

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

    /// GCFRM: the full-resolution conv stream (x0..x6) coupled with the wavelet transformer
    /// encoder-decoder (1 -> 1/8 -> 1); the residual is added to d_init.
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
            n.g.add(d_init, residual)
        })
    }
}
