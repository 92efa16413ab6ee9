//! What the tests share: a seeded stream, the small graphs of the cross-runtime tests
//! (`zoo.rs`), plain-loop float64 references that share no code with the builder or the runtimes
//! (`reference.rs`), and running and comparing outputs.

pub mod npy;
mod reference;
mod zoo;

pub use reference::*;
pub use zoo::*;

use ndarray::{ArrayD, IxDyn};
use phasor_graph::{Graph, Tensor};
use phasor_io::XorShift;
use phasor_ops::{Kernel, TensorView};
use phasor_runtime::{Backend, Options, Session};

/// A xorshift stream: the same numbers on every machine.
pub struct Rng(XorShift);

impl Rng {
    pub fn new(seed: u64) -> Rng {
        Rng(XorShift::new(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15)))
    }

    /// Uniform in [-1, 1).
    pub fn uniform(&mut self) -> f32 {
        self.0.signed_f32()
    }

    pub fn vec(&mut self, n: usize, scale: f32) -> Vec<f32> {
        (0..n).map(|_| self.uniform() * scale).collect()
    }

    pub fn array(&mut self, shape: &[usize], scale: f32) -> ArrayD<f32> {
        ArrayD::from_shape_vec(IxDyn(shape), self.vec(shape.iter().product(), scale)).unwrap()
    }
}

/// The largest |a - b|, infinite where either is NaN: `f64::max` skips a NaN, so an output of
/// NaNs would otherwise pass.
pub fn max_abs_error(pairs: impl Iterator<Item = (f64, f64)>) -> f64 {
    pairs.fold(0.0, |m, (a, b)| {
        let d = (a - b).abs();
        if d.is_nan() {
            f64::INFINITY
        } else {
            m.max(d)
        }
    })
}

/// Max |a - b| over max(1, max |b|): the error relative to the output's scale.
pub fn scaled_error(a: &ArrayD<f32>, b: &T4) -> f64 {
    let a = a.as_standard_layout();
    assert_eq!(a.shape(), &b.s[..], "shapes differ");
    let scale = b.d.iter().fold(1.0f64, |m, v| m.max(v.abs()));
    max_abs_error(a.iter().zip(&b.d).map(|(x, y)| (*x as f64, *y))) / scale
}

pub fn max_abs_diff(a: &ArrayD<f32>, b: &ArrayD<f32>) -> f64 {
    assert_eq!(a.shape(), b.shape(), "shapes differ");
    max_abs_error(a.iter().zip(b.iter()).map(|(x, y)| (*x as f64, *y as f64)))
}

fn max_abs(b: &ArrayD<f32>) -> f64 {
    b.iter().fold(0.0f64, |m, v| m.max(v.abs() as f64))
}

/// Max |a - b| over max(1, max |b|) between two float32 arrays.
pub fn scaled_diff(a: &ArrayD<f32>, b: &ArrayD<f32>) -> f64 {
    max_abs_diff(a, b) / max_abs(b).max(1.0)
}

/// Max |a - b| over max |b|: for outputs whose scale is far from 1 (PhaseOnly's is ~1/sqrt(H*W)).
pub fn relative_to_scale(a: &ArrayD<f32>, b: &ArrayD<f32>) -> f64 {
    max_abs_diff(a, b) / max_abs(b)
}

/// Saves `g` as a temporary `name-*.onnx`, removed when the returned path is dropped.
pub fn save_temp(g: &Graph, name: &str) -> tempfile::TempPath {
    let path = tempfile::Builder::new()
        .prefix(&format!("{name}-"))
        .suffix(".onnx")
        .tempfile()
        .unwrap()
        .into_temp_path();
    phasor_io::write_atomic(&path, &g.to_bytes().unwrap()).unwrap();
    path
}

/// Runs `g`, saved to a temporary file, in tract and in onnxruntime.
pub fn run_both(g: &Graph, inputs: &[ArrayD<f32>]) -> Vec<(Backend, Vec<ArrayD<f32>>)> {
    let path = save_temp(g, "graph");
    [Backend::Tract, Backend::Ort]
        .into_iter()
        .map(|b| {
            let mut s =
                Session::load(&path, b, &Options::default()).unwrap_or_else(|e| panic!("{b}: {e}"));
            let views: Vec<_> = inputs.iter().map(|a| a.view()).collect();
            let outs = s
                .run(&views)
                .unwrap_or_else(|e| panic!("{b}: {e}"))
                .into_iter()
                .map(|(_, a)| a)
                .collect();
            (b, outs)
        })
        .collect()
}

/// `params` saved as a safetensors file and loaded back, as a user's checkpoint would be.
pub fn loaded_from_safetensors(params: &[(String, Tensor)]) -> phasornet::Weights {
    let file = tempfile::Builder::new()
        .suffix(".safetensors")
        .tempfile()
        .unwrap()
        .into_temp_path();
    phasornet::weights::save_safetensors(&file, params, None).unwrap();
    phasornet::Weights::from_file(&file).unwrap()
}

/// A kernel evaluated directly, outside any runtime.
pub fn evaluate_directly<K: Kernel>(k: &K, inputs: &[&ArrayD<f32>]) -> Vec<ArrayD<f32>> {
    let views: Vec<TensorView> = inputs
        .iter()
        .map(|a| TensorView {
            shape: a.shape(),
            data: a.as_slice().unwrap(),
        })
        .collect();
    k.evaluate(&views)
        .unwrap()
        .into_iter()
        .map(|(s, d)| ArrayD::from_shape_vec(s, d).unwrap())
        .collect()
}
