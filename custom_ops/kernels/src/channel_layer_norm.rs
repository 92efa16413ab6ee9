//! `ai.phasornet.ChannelLayerNorm`: LayerNorm over the channel axis at each position.
//!
//! Contract (domain version 1):
//! - inputs X: float32 `[N, C, ...]` (rank >= 2, not empty); Scale and Bias: float32 `[C]`;
//! - output Y: float32, X's shape;
//! - attribute `epsilon`: float, default 1e-5, finite and >= 0;
//! - at each position, over the C values there: `mu = mean(x)`, `var = mean((x - mu)^2)` (biased),
//!   `Y = (x - mu) / sqrt(var + epsilon) * Scale[c] + Bias[c]`. In numpy, with
//!   `m = x.mean(1, keepdims=True)`: `(x - m) / np.sqrt(((x - m) ** 2).mean(1, keepdims=True) + eps)`
//!   times the scale and plus the bias, both broadcast along axis 1.
//!
//! This is Restormer's "WithBias" LayerNorm on NCHW tensors. ONNX's `LayerNormalization`
//! normalises trailing axes, so on NCHW it needs the tensor transposed to channels-last and back:
//! two more passes over a full-resolution map. The standard form is therefore the decomposition
//! (`ReduceMean`, `Sub`, `Mul`, `ReduceMean`, `Add`, `Sqrt`, `Div`, `Mul`, `Add`), which streams
//! the tensor through memory seven times; the kernel reads each block of positions once into
//! cache, and writes Y once.

use rayon::prelude::*;

use crate::{in_pool, Attrs, DimLike, Kernel, OpError, TensorView};

#[derive(Clone, Debug, PartialEq)]
pub struct ChannelLayerNorm {
    pub epsilon: f32,
}

impl Eq for ChannelLayerNorm {}

impl std::hash::Hash for ChannelLayerNorm {
    fn hash<H: std::hash::Hasher>(&self, h: &mut H) {
        self.epsilon.to_bits().hash(h)
    }
}

/// Restormer's and PyTorch's `LayerNorm` default.
pub const DEFAULT_EPSILON: f32 = 1e-5;

impl Default for ChannelLayerNorm {
    fn default() -> Self {
        ChannelLayerNorm {
            epsilon: DEFAULT_EPSILON,
        }
    }
}

/// Positions per task: at most this many, so that the per-position statistics live on the stack.
const MAX_BLOCK: usize = 1024;

/// Positions per task for `c` channels: a block of `c x block` inputs is about 128 KiB, so its
/// second and third reads come from the core's cache, not from memory.
fn block_len(c: usize) -> usize {
    ((32 * 1024) / c.max(1)).clamp(16, MAX_BLOCK) / 16 * 16
}

impl ChannelLayerNorm {
    /// The shape rule, for any dimension type: Y has X's shape; Scale and Bias are `[C]`.
    pub fn output_shape<D: DimLike>(&self, inputs: &[&[D]]) -> Result<Vec<D>, OpError> {
        let x = inputs[0];
        if x.len() < 2 {
            return Err(OpError::new(
                Self::OP_TYPE,
                format!(
                    "input X has rank {}; [N, C, ...] (rank >= 2) is required",
                    x.len()
                ),
            ));
        }
        for (name, p) in [("Scale", inputs[1]), ("Bias", inputs[2])] {
            if p.len() != 1 || p[0].known_different(&x[1]) {
                return Err(OpError::new(
                    Self::OP_TYPE,
                    format!(
                        "input {name} has shape {}; [{}] (X's channels) is required",
                        crate::format_dims(p),
                        x[1]
                    ),
                ));
            }
        }
        Ok(x.to_vec())
    }

    /// Normalises positions `start..start + len` of one batch item. `x` is the item's `[C, hw]`
    /// plane; `out[ch]` is channel `ch`'s part of Y for those positions.
    fn block(
        &self,
        x: &[f32],
        hw: usize,
        start: usize,
        scale: &[f32],
        bias: &[f32],
        out: &mut [&mut [f32]],
    ) {
        let c = out.len();
        let len = out[0].len();
        let mut mean = [0.0f32; MAX_BLOCK];
        let mut sd = [0.0f32; MAX_BLOCK];
        let (mean, sd) = (&mut mean[..len], &mut sd[..len]);
        let rows = || (0..c).map(|ch| &x[ch * hw + start..ch * hw + start + len]);
        for row in rows() {
            mean.iter_mut().zip(row).for_each(|(m, v)| *m += v);
        }
        mean.iter_mut().for_each(|m| *m /= c as f32);
        for row in rows() {
            sd.iter_mut()
                .zip(row)
                .zip(mean.iter())
                .for_each(|((s, v), m)| {
                    let d = v - m;
                    *s += d * d;
                });
        }
        sd.iter_mut()
            .for_each(|s| *s = (*s / c as f32 + self.epsilon).sqrt());
        for ((row, dst), (w, b)) in rows().zip(out.iter_mut()).zip(scale.iter().zip(bias)) {
            dst.iter_mut()
                .zip(row)
                .zip(mean.iter().zip(sd.iter()))
                .for_each(|((y, v), (m, s))| *y = (v - m) / s * w + b);
        }
    }
}

impl Kernel for ChannelLayerNorm {
    const OP_TYPE: &'static str = "ChannelLayerNorm";
    const NUM_INPUTS: usize = 3;
    const NUM_OUTPUTS: usize = 1;

    fn from_attrs(attrs: &dyn Attrs) -> Result<Self, OpError> {
        let epsilon = crate::epsilon_attr(attrs, Self::OP_TYPE, DEFAULT_EPSILON)?;
        Ok(ChannelLayerNorm { epsilon })
    }

    fn shape_rule<D: DimLike>(&self, inputs: &[&[D]]) -> Result<Vec<Vec<D>>, OpError> {
        Ok(vec![self.output_shape(inputs)?])
    }

    fn compute(&self, inputs: &[TensorView], outputs: &mut [&mut [f32]]) -> Result<(), OpError> {
        let shapes: Vec<&[usize]> = inputs.iter().map(|t| t.shape).collect();
        self.output_shapes(&shapes)?;
        let shape = inputs[0].shape;
        let (c, hw) = (shape[1], shape[2..].iter().product::<usize>());
        let (x, scale, bias) = (inputs[0].data, inputs[1].data, inputs[2].data);
        let y = &mut *outputs[0];
        if x.len() != y.len() {
            return Err(OpError::new(
                Self::OP_TYPE,
                "output buffer does not match the input",
            ));
        }
        // One task per (batch item, block of positions), holding that block's part of every
        // channel row of Y: the rows are split safely, and no two tasks share an element.
        let block = block_len(c);
        let blocks = hw.div_ceil(block);
        let tasks_len = shape[0] * blocks;
        let mut tasks: Vec<Vec<&mut [f32]>> = Vec::new();
        let reserve_error = |_| {
            OpError::new(
                Self::OP_TYPE,
                format!("cannot allocate the task list of {tasks_len} blocks"),
            )
        };
        tasks.try_reserve_exact(tasks_len).map_err(reserve_error)?;
        for _ in 0..tasks_len {
            let mut t = Vec::new();
            t.try_reserve_exact(c).map_err(reserve_error)?;
            tasks.push(t);
        }
        for (item, plane) in y.chunks_mut(c * hw).enumerate() {
            for row in plane.chunks_mut(hw) {
                for (k, part) in row.chunks_mut(block).enumerate() {
                    tasks[item * blocks + k].push(part);
                }
            }
        }
        in_pool(Self::OP_TYPE, || {
            tasks.into_par_iter().enumerate().for_each(|(i, mut out)| {
                let (item, k) = (i / blocks, i % blocks);
                let plane = &x[item * c * hw..(item + 1) * c * hw];
                self.block(plane, hw, k * block, scale, bias, &mut out);
            })
        })
    }

    fn summed_terms(&self, inputs: &[&[usize]]) -> usize {
        inputs[0].get(1).copied().unwrap_or(1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pseudo_random;
    use crate::EveryFloat;

    /// The contract's formula in float64, position by position.
    fn reference(x: &[f32], shape: &[usize], s: &[f32], b: &[f32], eps: f64) -> Vec<f64> {
        let (n, c, hw) = (shape[0], shape[1], shape[2..].iter().product::<usize>());
        let mut y = vec![0.0; x.len()];
        for item in 0..n {
            for p in 0..hw {
                let at = |ch: usize| item * c * hw + ch * hw + p;
                let mu = (0..c).map(|ch| x[at(ch)] as f64).sum::<f64>() / c as f64;
                let var = (0..c)
                    .map(|ch| (x[at(ch)] as f64 - mu).powi(2))
                    .sum::<f64>()
                    / c as f64;
                for ch in 0..c {
                    y[at(ch)] =
                        (x[at(ch)] as f64 - mu) / (var + eps).sqrt() * s[ch] as f64 + b[ch] as f64;
                }
            }
        }
        y
    }

    #[test]
    fn the_kernel_equals_the_formula_across_blocks_items_and_ranks() {
        // 1100 positions at 32 channels: one whole block of 1024 and a partial one; two items
        for (shape, eps) in [
            (vec![2usize, 32, 25, 44], 1e-5f32),
            (vec![1, 3, 7], 0.5),
            (vec![3, 192, 2, 9], 1e-5),
            (vec![2, 5], 1e-3),
        ] {
            let len = shape.iter().product();
            let c = shape[1];
            // an offset per channel, so a wrong mean shows
            let x: Vec<f32> = pseudo_random(len, 3)
                .iter()
                .enumerate()
                .map(|(i, v)| {
                    v * 2.0 + ((i / shape[2..].iter().product::<usize>()) % c) as f32 * 0.25
                })
                .collect();
            let s = pseudo_random(c, 5);
            let b = pseudo_random(c, 7);
            let views = [
                TensorView {
                    shape: &shape,
                    data: &x,
                },
                TensorView {
                    shape: &[c],
                    data: &s,
                },
                TensorView {
                    shape: &[c],
                    data: &b,
                },
            ];
            let out = ChannelLayerNorm { epsilon: eps }.evaluate(&views).unwrap();
            assert_eq!(out[0].0, shape);
            let want = reference(&x, &shape, &s, &b, eps as f64);
            let err = crate::max_error(&out[0].1, &want);
            // |Y| is a few units; float32 sums over at most 192 channels round to about 1e-6
            assert!(err < 1e-5, "{shape:?}: {err}");
        }
    }

    #[test]
    fn wrong_shapes_and_attributes_are_refused_with_the_input_named() {
        let k = ChannelLayerNorm::default();
        let e = |r: Result<Vec<Vec<usize>>, OpError>| r.unwrap_err().to_string();
        assert_eq!(
            e(k.output_shapes(&[&[1, 4, 2, 2], &[3], &[4]])),
            "ai.phasornet.ChannelLayerNorm: input Scale has shape [3]; [4] (X's channels) is required"
        );
        assert_eq!(
            e(k.output_shapes(&[&[1, 4, 2, 2], &[4], &[1, 4]])),
            "ai.phasornet.ChannelLayerNorm: input Bias has shape [1, 4]; [4] (X's channels) is required"
        );
        assert_eq!(
            e(k.output_shapes(&[&[4], &[4], &[4]])),
            "ai.phasornet.ChannelLayerNorm: input X has rank 1; [N, C, ...] (rank >= 2) is required"
        );
        assert_eq!(
            e(k.output_shapes(&[&[1, 4, 0, 2], &[4], &[4]])),
            "ai.phasornet.ChannelLayerNorm: input X of shape [1, 4, 0, 2] is empty"
        );
        assert_eq!(
            ChannelLayerNorm::from_attrs(&EveryFloat(0.25))
                .unwrap()
                .epsilon,
            0.25
        );
        for bad in [-1.0, f32::NAN, f32::INFINITY] {
            assert!(ChannelLayerNorm::from_attrs(&EveryFloat(bad))
                .unwrap_err()
                .to_string()
                .contains("attribute `epsilon` must be finite and >= 0"));
        }
    }

    #[test]
    fn blocks_stay_within_the_stack_buffers_and_near_128_kib() {
        for c in [1, 3, 16, 32, 85, 192, 4096] {
            let b = block_len(c);
            assert!(
                (16..=MAX_BLOCK).contains(&b) && b.is_multiple_of(16),
                "{c}: {b}"
            );
        }
        assert_eq!(block_len(32), 1024);
        assert_eq!(block_len(192), 160);
    }
}
