//! `Resize`.

use super::*;
use crate::dim::Dim;
use crate::graph::{format_shape, Graph, Result, Value};
use crate::tensor::Tensor;

impl Graph {
    /// `Resize` of the spatial axes (2..) by per-axis scales. Symbolic axes need integer scales
    /// or scales 1/k.
    pub fn resize(
        &mut self,
        x: Value,
        spatial_scales: &[f32],
        mode: ResizeMode,
        coordinate_mode: &str,
    ) -> Result<Value> {
        let xs = self.shape(x).to_vec();
        let mut scales = vec![1.0f32; 2];
        scales.extend_from_slice(spatial_scales);
        let sv = self.constant(Tensor::f32(&[scales.len()], scales.clone()))?;
        let ctx = self.begin("Resize");
        if scales.len() != xs.len() {
            return Err(ctx.err(format!(
                "{} spatial scales for input {}",
                spatial_scales.len(),
                format_shape(&xs)
            )));
        }
        let mut shape = Vec::new();
        for (d, &s) in xs.iter().zip(&scales) {
            shape.push(if let Some(c) = d.as_const() {
                Dim::from((c as f64 * s as f64).floor() as i64)
            } else if s >= 1.0 && s.fract() == 0.0 {
                d * (s as i64)
            } else if s < 1.0 && (1.0 / s).fract() == 0.0 {
                d.div_floor((1.0 / s) as i64)
            } else {
                return Err(ctx.err(format!("scale {s} on symbolic axis {d}")));
            });
        }
        let mut attrs = vec![
            attr_string(
                "mode",
                match mode {
                    ResizeMode::Nearest => "nearest",
                    ResizeMode::Linear => "linear",
                },
            ),
            attr_string("coordinate_transformation_mode", coordinate_mode),
        ];
        if mode == ResizeMode::Nearest {
            attrs.push(attr_string("nearest_mode", "floor"));
        }
        let dt = self.dtype(x);
        self.single(&ctx, &[Some(x), None, Some(sv)], attrs, dt, shape)
    }
}
