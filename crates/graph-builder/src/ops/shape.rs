//! Shape and layout: `Reshape`, `DepthToSpace`, `Transpose`, `Concat`, `Split`, `Slice`, `Pad`,
//! `Gather`, `Unsqueeze`.

use super::*;
use crate::dim::Dim;
use crate::graph::{format_shape, Graph, Result, Value};
use crate::tensor::DType;

impl Graph {
    /// `Reshape` to `dims`. Dims equal to the input's at the same axis are written as 0 and one
    /// other symbolic dim as -1, so the shape stays a constant; otherwise it is computed from the
    /// graph inputs' shapes at run time.
    pub fn reshape(&mut self, x: Value, dims: &[Dim]) -> Result<Value> {
        let xs = self.shape(x).to_vec();
        let probe = self.begin("Reshape");
        let (pin, pout) = (product(&xs), product(dims));
        if pin != pout {
            return Err(probe.err(format!(
                "cannot reshape {} to {}: element counts {pin} and {pout} are not provably equal",
                format_shape(&xs),
                format_shape(dims)
            )));
        }
        let mut spec = Vec::with_capacity(dims.len());
        let mut inferred = false;
        for (i, d) in dims.iter().enumerate() {
            if let Some(c) = d.as_const() {
                if c == 0 {
                    return Err(probe.err("zero-sized reshape dims are not supported"));
                }
                spec.push(Some(c));
            } else if i < xs.len() && xs[i] == *d {
                spec.push(Some(0));
            } else if !inferred {
                inferred = true;
                spec.push(Some(-1));
            } else {
                spec.push(None);
            }
        }
        let shape_v = match spec.iter().copied().collect::<Option<Vec<i64>>>() {
            Some(c) => self.const_i64(&c)?,
            None => self.dims_value(dims)?,
        };
        let known = self.known(x).map(|k| k.to_vec());
        let dt = self.dtype(x);
        let v = self.single(&probe, &[Some(x), Some(shape_v)], vec![], dt, dims.to_vec())?;
        if let Some(k) = known {
            self.set_known(v, k);
        }
        Ok(v)
    }

    /// `Slice` of `x` to `[0, size)` on `axes`, the sizes read at run time from `like`'s shape, so
    /// every runtime sees the output dims as exactly `like`'s.
    pub fn crop_like(&mut self, x: Value, like: Value, axes: &[i64]) -> Result<Value> {
        let shape = self.shape_of(like)?;
        let idx = self.const_i64(axes)?;
        let ends = self.gather(shape, idx, 0)?;
        let starts = self.const_i64(&vec![0; axes.len()])?;
        let av = self.const_i64(axes)?;
        let ctx = self.begin("Slice");
        let (xs, ls) = (self.shape(x).to_vec(), self.shape(like).to_vec());
        if xs.len() != ls.len() {
            return Err(ctx.err(format!(
                "cannot crop {} like {}: ranks differ",
                format_shape(&xs),
                format_shape(&ls)
            )));
        }
        let mut out = xs.clone();
        for &a in axes {
            let a = norm_axis(&ctx, a, xs.len())?;
            out[a] = ls[a].clone();
        }
        let dt = self.dtype(x);
        self.single(
            &ctx,
            &[Some(x), Some(starts), Some(ends), Some(av)],
            vec![],
            dt,
            out,
        )
    }

    /// `Reshape` of `x` to the run-time shape of `like`.
    pub fn reshape_as(&mut self, x: Value, like: Value) -> Result<Value> {
        let shape_v = self.shape_of(like)?;
        let ctx = self.begin("Reshape");
        let (xs, ls) = (self.shape(x).to_vec(), self.shape(like).to_vec());
        let (pin, pout) = (product(&xs), product(&ls));
        if pin != pout {
            return Err(ctx.err(format!(
                "cannot reshape {} like {}: element counts {pin} and {pout} are not provably equal",
                format_shape(&xs),
                format_shape(&ls)
            )));
        }
        let dt = self.dtype(x);
        self.single(&ctx, &[Some(x), Some(shape_v)], vec![], dt, ls)
    }

    /// `DepthToSpace` of NCHW in CRD order, PyTorch's `pixel_shuffle`: channel
    /// `c * b * b + i * b + j` of `[N, C * b * b, H, W]` goes to `[N, C, H * b + i, W * b + j]`.
    pub fn depth_to_space(&mut self, x: Value, block: usize) -> Result<Value> {
        let ctx = self.begin("DepthToSpace");
        let xs = self.shape(x).to_vec();
        let b = block as i64;
        let c = xs.get(1).and_then(|c| c.as_const());
        let (Some(c), 4, true) = (c, xs.len(), b >= 1) else {
            return Err(ctx.err(format!(
                "needs NCHW with constant channels and a block of at least 1, got {} and {block}",
                format_shape(&xs)
            )));
        };
        if c % (b * b) != 0 {
            return Err(ctx.err(format!(
                "{c} channels do not divide into blocks of {block}x{block}"
            )));
        }
        let shape = vec![
            xs[0].clone(),
            Dim::from(c / (b * b)),
            &xs[2] * b,
            &xs[3] * b,
        ];
        let dt = self.dtype(x);
        self.single(
            &ctx,
            &[Some(x)],
            vec![attr_int("blocksize", b), attr_string("mode", "CRD")],
            dt,
            shape,
        )
    }

    pub fn transpose(&mut self, x: Value, perm: &[i64]) -> Result<Value> {
        let ctx = self.begin("Transpose");
        let xs = self.shape(x).to_vec();
        let mut seen = vec![false; xs.len()];
        if perm.len() != xs.len()
            || perm.iter().any(|&p| {
                p < 0 || p as usize >= xs.len() || std::mem::replace(&mut seen[p as usize], true)
            })
        {
            return Err(ctx.err(format!(
                "perm {perm:?} is not a permutation of the axes of {}",
                format_shape(&xs)
            )));
        }
        let shape = perm.iter().map(|&p| xs[p as usize].clone()).collect();
        let dt = self.dtype(x);
        self.single(&ctx, &[Some(x)], vec![attr_ints("perm", perm)], dt, shape)
    }

    pub fn concat(&mut self, xs: &[Value], axis: i64) -> Result<Value> {
        let ctx = self.begin("Concat");
        let Some(&first) = xs.first() else {
            return Err(ctx.err("no inputs"));
        };
        let rank = self.rank(first);
        let a = norm_axis(&ctx, axis, rank)?;
        let dt = self.dtype(first);
        let mut shape = self.shape(first).to_vec();
        let mut total = Dim::from(0i64);
        let mut known = Some(Vec::new());
        for &x in xs {
            let s = self.shape(x);
            if self.dtype(x) != dt
                || s.len() != rank
                || (0..rank).any(|i| i != a && s[i] != shape[i])
            {
                return Err(ctx.err(format!(
                    "input `{}` {} {} does not match {} {} outside axis {a}",
                    self.name_of(x),
                    self.dtype(x),
                    format_shape(s),
                    dt,
                    format_shape(&shape)
                )));
            }
            total = &total + &s[a];
            known = match (known, self.known(x)) {
                (Some(mut k), Some(kx)) => {
                    k.extend_from_slice(kx);
                    Some(k)
                }
                _ => None,
            };
        }
        shape[a] = total;
        let inputs: Vec<Option<Value>> = xs.iter().map(|&x| Some(x)).collect();
        let v = self.single(&ctx, &inputs, vec![attr_int("axis", axis)], dt, shape)?;
        if let (Some(k), true) = (known, rank == 1) {
            self.set_known(v, k);
        }
        Ok(v)
    }

    /// `Split` into pieces of the given (constant) sizes along `axis`.
    pub fn split(&mut self, x: Value, axis: i64, sizes: &[i64]) -> Result<Vec<Value>> {
        let split = self.const_i64(sizes)?;
        let ctx = self.begin("Split");
        let xs = self.shape(x).to_vec();
        let a = norm_axis(&ctx, axis, xs.len())?;
        let total: i64 = sizes.iter().sum();
        if Dim::from(total) != xs[a] {
            return Err(ctx.err(format!(
                "sizes {sizes:?} sum to {total}, but axis {a} of {} is {}",
                format_shape(&xs),
                xs[a]
            )));
        }
        let dt = self.dtype(x);
        let outs = sizes
            .iter()
            .map(|&s| {
                let mut sh = xs.clone();
                sh[a] = Dim::from(s);
                (dt, sh)
            })
            .collect();
        self.emit(
            &ctx,
            "",
            &[Some(x), Some(split)],
            vec![attr_int("axis", axis)],
            outs,
        )
    }

    /// `Slice` of `[start, end)` along each listed axis, step 1. Constant negative bounds count
    /// from the end and constant bounds are clamped as ONNX does; symbolic bounds are taken to lie
    /// within the axis.
    pub fn slice(&mut self, x: Value, ranges: &[(i64, Dim, Dim)]) -> Result<Value> {
        let xs = self.shape(x).to_vec();
        let probe = self.begin("Slice");
        let mut shape = xs.clone();
        let (mut starts, mut ends, mut axes) = (Vec::new(), Vec::new(), Vec::new());
        for (axis, start, end) in ranges {
            let a = norm_axis(&probe, *axis, xs.len())?;
            let n = &xs[a];
            let resolve = |b: &Dim| -> Dim {
                match (b.as_const(), n.as_const()) {
                    (Some(c), Some(nc)) => {
                        Dim::from(if c < 0 { (nc + c).max(0) } else { c.min(nc) })
                    }
                    (Some(c), None) if c < 0 => n + c,
                    (Some(c), None) if c == i64::MAX => n.clone(),
                    _ => b.clone(),
                }
            };
            let (s, e) = (resolve(start), resolve(end));
            let len = &e - &s;
            if let Some(c) = len.as_const() {
                if c < 0 {
                    return Err(probe.err(format!(
                        "empty or reversed range {start}..{end} on axis {a} of {}",
                        format_shape(&xs)
                    )));
                }
            }
            shape[a] = len;
            starts.push(start.clone());
            ends.push(end.clone());
            axes.push(*axis);
        }
        let sv = self.dims_value(&starts)?;
        let ev = self.dims_value(&ends)?;
        let av = self.const_i64(&axes)?;
        let dt = self.dtype(x);
        let known = match (self.known(x).map(|k| k.to_vec()), xs.len(), ranges) {
            (Some(k), 1, [(_, s, e)]) => match (s.as_const(), e.as_const()) {
                (Some(s), Some(e)) => {
                    let n = k.len() as i64;
                    let s = if s < 0 { (n + s).max(0) } else { s.min(n) } as usize;
                    let e = if e < 0 { (n + e).max(0) } else { e.min(n) } as usize;
                    Some(k[s..e.max(s)].to_vec())
                }
                _ => None,
            },
            _ => None,
        };
        let v = self.single(
            &probe,
            &[Some(x), Some(sv), Some(ev), Some(av)],
            vec![],
            dt,
            shape,
        )?;
        if let Some(k) = known {
            self.set_known(v, k);
        }
        Ok(v)
    }

    /// `Pad` with constant pads (ONNX order: all begins, then all ends).
    pub fn pad(&mut self, x: Value, pads: &[i64], mode: PadMode, value: f32) -> Result<Value> {
        let pv = self.const_i64(pads)?;
        let cv = if mode == PadMode::Constant {
            Some(self.scalar_f32(value)?)
        } else {
            None
        };
        let ctx = self.begin("Pad");
        let xs = self.shape(x).to_vec();
        if pads.len() != 2 * xs.len() {
            return Err(ctx.err(format!(
                "{} pads for rank {} ({})",
                pads.len(),
                xs.len(),
                format_shape(&xs)
            )));
        }
        let r = xs.len();
        let shape = (0..r).map(|i| &xs[i] + (pads[i] + pads[r + i])).collect();
        let m = match mode {
            PadMode::Constant => "constant",
            PadMode::Edge => "edge",
            PadMode::Reflect => "reflect",
        };
        let dt = self.dtype(x);
        self.single(
            &ctx,
            &[Some(x), Some(pv), cv],
            vec![attr_string("mode", m)],
            dt,
            shape,
        )
    }

    /// `Gather` along `axis` with int64 `indices`.
    pub fn gather(&mut self, x: Value, indices: Value, axis: i64) -> Result<Value> {
        let ctx = self.begin("Gather");
        self.expect_dtype(&ctx, indices, "indices", &[DType::I64])?;
        let xs = self.shape(x).to_vec();
        let a = norm_axis(&ctx, axis, xs.len())?;
        let mut shape = xs[..a].to_vec();
        shape.extend_from_slice(self.shape(indices));
        shape.extend_from_slice(&xs[a + 1..]);
        let known = match (
            self.known(x),
            self.constant_of(indices).and_then(|t| t.as_i64()),
        ) {
            (Some(k), Some(idx)) if xs.len() == 1 => idx
                .iter()
                .map(|&i| {
                    let n = k.len() as i64;
                    let i = if i < 0 { i + n } else { i };
                    (0..n).contains(&i).then(|| k[i as usize].clone())
                })
                .collect::<Option<Vec<_>>>(),
            _ => None,
        };
        if let Some(idx) = self.constant_of(indices).and_then(|t| t.as_i64()) {
            if let Some(n) = xs[a].as_const() {
                if let Some(bad) = idx.iter().find(|&&i| i < -n || i >= n) {
                    return Err(ctx.err(format!(
                        "index {bad} is out of range for axis {a} of size {n}"
                    )));
                }
            }
        }
        let dt = self.dtype(x);
        let v = self.single(
            &ctx,
            &[Some(x), Some(indices)],
            vec![attr_int("axis", axis)],
            dt,
            shape,
        )?;
        if let Some(k) = known {
            self.set_known(v, k);
        }
        Ok(v)
    }

    pub fn unsqueeze(&mut self, x: Value, axes: &[i64]) -> Result<Value> {
        let av = self.const_i64(axes)?;
        let ctx = self.begin("Unsqueeze");
        let xs = self.shape(x).to_vec();
        let out_rank = xs.len() + axes.len();
        let norm: Vec<usize> = axes
            .iter()
            .map(|&a| norm_axis(&ctx, a, out_rank))
            .collect::<Result<_>>()?;
        let mut it = xs.iter();
        let shape = (0..out_rank)
            .map(|i| {
                if norm.contains(&i) {
                    Dim::from(1i64)
                } else {
                    it.next().unwrap().clone()
                }
            })
            .collect();
        let dt = self.dtype(x);
        let known = self.known(x).map(|k| k.to_vec());
        let v = self.single(&ctx, &[Some(x), Some(av)], vec![], dt, shape)?;
        if let Some(k) = known {
            self.set_known(v, k);
        }
        Ok(v)
    }
}
