//! PhasorNet as an ONNX graph. One file per block of the paper's figure, named as its parameter
//! scope: [`Net::feature`] (PAT, the phase-augmented transformer), [`Net::cost_volume`],
//! [`Net::c2f`] (C2FCVR), [`Net::refine`] (GCFRM) with [`Net::wavelet_query_attention`] and
//! [`Net::cdga`], over the shared layers. Parameter names are the safetensors
//! (PyTorch) names; the PyTorch twin in `graphs/phasornet/python` has the same modules.

mod c2f;
mod cdga;
pub mod choose;
pub mod config;
mod cost_volume;
mod error;
mod feature;
mod layers;
pub mod mismatch;
pub mod naming;
mod refine;
pub mod shipped;
pub mod weights;
mod wqa;

use phasor_graph::{DType, Dim, Graph, PadMode, Result, Tensor, Value};
use phasor_ops::Wavelet;
use phasor_ops_onnx::OpForm;

pub use config::{Config, WqaForm, VARIANTS};
pub use error::Error;
pub use weights::{Init, Weights};

/// The input multiple the network needs: 1/4 features, and the GCFRM bottleneck (1/8, or 1/16
/// with `refine_scale` 2) whose WQA wavelet pair must see even sizes. Inputs are padded to it
/// inside the graph.
pub const PAD_MULTIPLE: i64 = 32;

/// The size one image side is padded to inside the graph.
pub fn padded_size(v: usize) -> usize {
    v.div_ceil(PAD_MULTIPLE as usize) * PAD_MULTIPLE as usize
}
pub const MIN_SIZE: usize = 64;

/// What to build.
#[derive(Clone, Debug)]
pub struct ExportOptions {
    pub config: Config,
    pub ops: OpForm,
    /// A fixed input size instead of symbolic H and W.
    pub size: Option<(usize, usize)>,
    /// Also output internal tensors (features, volumes, both GCFRM streams) under their
    /// [`PROBES`] names, at the padded size, for checks against the PyTorch twin.
    pub probes: bool,
    /// Also output `peak`: the finest cost volume's largest softmax weight at each pixel, 1/D
    /// to 1, which `phasor infer --confidence` combines with a left-right check.
    pub peak: bool,
}

/// The internal tensors `probes` adds as outputs, prefixed `probe.`; the twin returns the
/// same names. Sizes are the padded input's, over 1, 2, 4 or 8 by the level (twice that for
/// `c2f.cvr1` and GCFRM's with `refine_scale` 2).
pub const PROBES: [&str; 24] = [
    "feature.0.left",
    "feature.0.right",
    "feature.1.left",
    "feature.1.right",
    "feature.2.left",
    "feature.2.right",
    "cost_volume",
    "c2f.cvr4",
    "c2f.cvr2",
    "c2f.cvr1",
    "refine.stream1.0",
    "refine.stream1.1",
    "refine.stream1.2",
    "refine.stream1.3",
    "refine.stream1.4",
    "refine.stream1.5",
    "refine.stream1.6",
    "refine.encoder.0",
    "refine.encoder.1",
    "refine.encoder.2",
    "refine.bottleneck",
    "refine.decoder.2",
    "refine.decoder.1",
    "refine.decoder.0",
];

pub struct Net<'a> {
    pub g: Graph,
    pub w: &'a mut Weights,
    pub cfg: Config,
    pub form: OpForm,
    wavelet: Wavelet,
    /// Parameters already in the graph: both views share the feature weights.
    params: std::collections::HashMap<String, Value>,
    /// The internal tensors recorded for [`ExportOptions::probes`], when asked for.
    probes: Option<Vec<(String, Value)>>,
}

/// Builds PhasorNet; the weights used are in `weights` afterwards (see [`Weights::finish`]).
pub fn build(opts: &ExportOptions, weights: &mut Weights) -> std::result::Result<Graph, Error> {
    let mut net = Net::new(Graph::new("phasornet"), weights, &opts.config, opts.ops)?;
    if opts.probes {
        net.probes = Some(Vec::new());
    }
    net.phasornet(opts.size, opts.peak)?;
    Ok(net.g)
}

impl<'a> Net<'a> {
    /// A builder of the network's blocks into `g`: [`build`] makes the whole network with it,
    /// and tests build single blocks (the cost volume, the soft-argmin) to check them alone.
    pub fn new(
        g: Graph,
        weights: &'a mut Weights,
        config: &Config,
        form: OpForm,
    ) -> std::result::Result<Net<'a>, Error> {
        config
            .validate()
            .map_err(|e| Error::Config(format!("configuration: {e}")))?;
        let wavelet = Wavelet::new(&config.wavelet, "zero", "Dwt2")
            .map_err(|e| Error::Config(e.to_string()))?;
        Ok(Net {
            g,
            w: weights,
            cfg: config.clone(),
            form,
            wavelet,
            params: Default::default(),
            probes: None,
        })
    }
}

pub(crate) fn c_of(g: &Graph, x: Value) -> usize {
    g.shape(x)[1]
        .as_const()
        .expect("channel counts are constant") as usize
}

impl Net<'_> {
    pub(crate) fn scoped<T>(&mut self, part: &str, f: impl FnOnce(&mut Self) -> T) -> T {
        self.g.push_scope(part);
        let out = f(self);
        self.g.pop_scope();
        out
    }

    /// Records `v` as the probe `name` (one of [`PROBES`]) when probes are asked for.
    pub(crate) fn probe(&mut self, name: String, v: Value) {
        debug_assert!(PROBES.contains(&name.as_str()), "{name} is not in PROBES");
        if let Some(p) = &mut self.probes {
            p.push((name, v));
        }
    }

    pub(crate) fn param(&mut self, leaf: &str, shape: &[usize], init: Init) -> Result<Value> {
        let name = self.g.param_name(leaf);
        if let Some(v) = self.params.get(&name) {
            return Ok(*v);
        }
        let t = self.w.get(&name, shape, init);
        let v = self.g.initializer(&name, t)?;
        self.params.insert(name, v);
        Ok(v)
    }

    /// Normalises 0..255 RGB with the ImageNet mean and deviation.
    pub fn normalise(&mut self, x: Value) -> Result<Value> {
        let mean = [0.485f32, 0.456, 0.406];
        let std = [0.229f32, 0.224, 0.225];
        let scale = self.g.constant(Tensor::f32(
            &[1, 3, 1, 1],
            std.iter().map(|s| 1.0 / (255.0 * s)).collect(),
        ))?;
        let shift = self.g.constant(Tensor::f32(
            &[1, 3, 1, 1],
            mean.iter().zip(&std).map(|(m, s)| -m / s).collect(),
        ))?;
        let y = self.g.mul(x, scale)?;
        self.g.add(y, shift)
    }

    /// Pads to a multiple of 32 with the edge values: a constant pad of 31, then a slice to
    /// `ceil(size/32)*32` (a pad computed from Shape would not optimise in tract).
    fn pad_to_multiple(&mut self, x: Value) -> Result<Value> {
        let m = PAD_MULTIPLE;
        let p = self
            .g
            .pad(x, &[0, 0, 0, 0, 0, 0, m - 1, m - 1], PadMode::Edge, 0.0)?;
        let (h, w) = (self.g.dim(x, 2), self.g.dim(x, 3));
        let hp = (&h + (m - 1)).div_floor(m) * m;
        let wp = (&w + (m - 1)).div_floor(m) * m;
        self.g
            .slice(p, &[(2, Dim::from(0i64), hp), (3, Dim::from(0i64), wp)])
    }

    /// The crop of a map at 1/`scale` to the input's `ceil(size/scale)`.
    fn crop(&mut self, x: Value, h: &Dim, w: &Dim, scale: i64) -> Result<Value> {
        let (hc, wc) = (
            (h + (scale - 1)).div_floor(scale),
            (w + (scale - 1)).div_floor(scale),
        );
        self.g
            .slice(x, &[(2, Dim::from(0i64), hc), (3, Dim::from(0i64), wc)])
    }

    /// The largest softmax weight over a volume's hypotheses, `exp(max - logsumexp)`: standard
    /// ops that read the volume twice and write one value per position (C2FCVR's cost, in
    /// `phasor bench`).
    fn peak(&mut self, cv: Value) -> Result<Value> {
        self.scoped("c2f", |n| {
            n.scoped("peak", |n| {
                let m = n.g.reduce_max(cv, &[1], true)?;
                let lse = n.g.reduce_log_sum_exp(cv, &[1], true)?;
                let x = n.g.sub(m, lse)?;
                n.g.exp(x)
            })
        })
    }

    pub fn phasornet(&mut self, size: Option<(usize, usize)>, peak: bool) -> Result<()> {
        let (h, w) = match size {
            Some((h, w)) => (Dim::from(h), Dim::from(w)),
            None => (Dim::sym("H"), Dim::sym("W")),
        };
        let shape = [Dim::sym("N"), 3i64.into(), h.clone(), w.clone()];
        let left = self.g.input("left", DType::F32, &shape)?;
        let right = self.g.input("right", DType::F32, &shape)?;
        let mut views = Vec::new();
        for x in [left, right] {
            let x = self.normalise(x)?;
            views.push(self.pad_to_multiple(x)?);
        }
        let feats = self.feature(views[0], views[1])?;
        let cv4 = self.cost_volume(feats[2].0, feats[2].1, self.cfg.max_disp / 4)?;
        self.probe("cost_volume".into(), cv4);
        let scale = self.cfg.refine_scale as i64;
        let finest = match scale {
            1 => feats[0].0,
            _ => self.average_pool_2(feats[0].0)?,
        };
        let (cv1, [d4, d2, d1]) = self.c2f(cv4, [finest, feats[1].0, feats[2].0])?;
        let peak = peak.then(|| self.peak(cv1)).transpose()?;
        let d = self.refine(cv1, finest, d1)?;
        let out = self.crop(d, &h, &w, 1)?;
        self.g.output(out, "disparity")?;
        for (v, s, name) in [
            (d1, scale, "disparity_init"),
            (d2, 2, "disparity_half"),
            (d4, 4, "disparity_quarter"),
        ] {
            let c = self.crop(v, &h, &w, s)?;
            self.g.output(c, name)?;
        }
        if let Some(p) = peak {
            let c = self.crop(p, &h, &w, scale)?;
            self.g.output(c, "peak")?;
        }
        for (name, v) in self.probes.take().unwrap_or_default() {
            self.g.output(v, &format!("probe.{name}"))?;
        }
        Ok(())
    }
}
