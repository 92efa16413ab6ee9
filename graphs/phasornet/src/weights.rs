//! Where the parameters come from: deterministic seeded initialisation, or a safetensors file
//! with PyTorch names and layouts. Every tensor the model asks for is recorded, so the weights
//! used can be saved, and every problem with a file is collected and reported at once.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use phasor_graph::Tensor;

/// How a parameter is initialised when no file provides it (PyTorch's defaults).
#[derive(Clone, Copy, Debug)]
pub enum Init {
    /// `U(-1/sqrt(fan_in), 1/sqrt(fan_in))`: nn.Conv2d's default for weight and bias.
    Uniform {
        fan_in: usize,
    },
    Const(f32),
}

#[derive(Debug, Default)]
pub struct WeightProblems {
    pub missing: Vec<(String, Vec<usize>)>,
    pub unexpected: Vec<String>,
    pub misshaped: Vec<(String, Vec<usize>, Vec<usize>)>,
    pub bad_dtype: Vec<(String, String)>,
}

#[derive(Debug, thiserror::Error)]
pub enum WeightsError {
    #[error("cannot read weights {}: {message}", path.display())]
    Read { path: PathBuf, message: String },
    #[error("weights {} do not fit this model:\n{}", path.display(), describe(problems))]
    Mismatch {
        path: PathBuf,
        problems: WeightProblems,
    },
}

fn describe(p: &WeightProblems) -> String {
    let mut out = Vec::new();
    if !p.missing.is_empty() {
        out.push(format!("  missing ({}):", p.missing.len()));
        out.extend(p.missing.iter().map(|(n, s)| format!("    {n} {s:?}")));
    }
    if !p.misshaped.is_empty() {
        out.push(format!("  wrong shape ({}):", p.misshaped.len()));
        out.extend(
            p.misshaped
                .iter()
                .map(|(n, want, got)| format!("    {n}: expected {want:?}, file has {got:?}")),
        );
    }
    if !p.bad_dtype.is_empty() {
        out.push(format!(
            "  unsupported dtype ({}; float32, float16 and bfloat16 load):",
            p.bad_dtype.len()
        ));
        out.extend(p.bad_dtype.iter().map(|(n, d)| format!("    {n}: {d}")));
    }
    if !p.unexpected.is_empty() {
        out.push(format!("  unexpected ({}):", p.unexpected.len()));
        out.extend(p.unexpected.iter().map(|n| format!("    {n}")));
    }
    out.join("\n")
}

/// PyTorch buffers a checkpoint carries that the exported graph does not need.
fn ignorable(name: &str) -> bool {
    name.ends_with(".num_batches_tracked")
}

enum Source {
    Seeded(u64),
    File {
        path: PathBuf,
        tensors: BTreeMap<String, Result<(Vec<usize>, Vec<f32>), String>>,
    },
}

pub struct Weights {
    source: Source,
    used: Vec<(String, Tensor)>,
    requested: BTreeSet<String>,
    problems: WeightProblems,
}

impl Weights {
    pub fn seeded(seed: u64) -> Weights {
        Weights {
            source: Source::Seeded(seed),
            used: Vec::new(),
            requested: BTreeSet::new(),
            problems: WeightProblems::default(),
        }
    }

    /// Reads a safetensors file; f32 loads as is, f16 and bf16 convert to f32.
    pub fn from_file(path: &Path) -> Result<Weights, WeightsError> {
        let read_err = |message: String| WeightsError::Read {
            path: path.to_path_buf(),
            message,
        };
        let bytes = std::fs::read(path).map_err(|e| read_err(e.to_string()))?;
        let st = safetensors::SafeTensors::deserialize(&bytes)
            .map_err(|e| read_err(format!("not a safetensors file: {e}")))?;
        let mut tensors = BTreeMap::new();
        for (name, view) in st.tensors() {
            let shape = view.shape().to_vec();
            let data = view.data();
            let values = match view.dtype() {
                safetensors::Dtype::F32 => Ok(data
                    .chunks_exact(4)
                    .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                    .collect()),
                safetensors::Dtype::F16 => Ok(data
                    .chunks_exact(2)
                    .map(|c| half::f16::from_le_bytes([c[0], c[1]]).to_f32())
                    .collect()),
                safetensors::Dtype::BF16 => Ok(data
                    .chunks_exact(2)
                    .map(|c| half::bf16::from_le_bytes([c[0], c[1]]).to_f32())
                    .collect()),
                other => Err(format!("{other:?}")),
            };
            tensors.insert(name, values.map(|v| (shape, v)));
        }
        Ok(Weights {
            source: Source::File {
                path: path.to_path_buf(),
                tensors,
            },
            used: Vec::new(),
            requested: BTreeSet::new(),
            problems: WeightProblems::default(),
        })
    }

    /// The parameter `name` of `shape`. A problem with the file is recorded and a zero tensor
    /// returned, so that building goes on and every problem is reported together.
    pub fn get(&mut self, name: &str, shape: &[usize], init: Init) -> Tensor {
        self.requested.insert(name.to_string());
        let n: usize = shape.iter().product();
        let t = match &self.source {
            Source::Seeded(seed) => Tensor::f32(shape, seeded_values(*seed, name, n, init)),
            Source::File { tensors, .. } => match tensors.get(name) {
                None => {
                    self.problems
                        .missing
                        .push((name.to_string(), shape.to_vec()));
                    Tensor::f32(shape, vec![0.0; n])
                }
                Some(Err(dtype)) => {
                    self.problems
                        .bad_dtype
                        .push((name.to_string(), dtype.clone()));
                    Tensor::f32(shape, vec![0.0; n])
                }
                Some(Ok((s, _))) if s != shape => {
                    self.problems
                        .misshaped
                        .push((name.to_string(), shape.to_vec(), s.clone()));
                    Tensor::f32(shape, vec![0.0; n])
                }
                Some(Ok((_, v))) => Tensor::f32(shape, v.clone()),
            },
        };
        self.used.push((name.to_string(), t.clone()));
        t
    }

    /// Every parameter used, in PyTorch layout, or the list of what did not fit the file.
    pub fn finish(mut self) -> Result<Vec<(String, Tensor)>, WeightsError> {
        if let Source::File { path, tensors } = &self.source {
            for (name, v) in tensors {
                if !self.requested.contains(name) && !ignorable(name) {
                    if let Err(d) = v {
                        self.problems.bad_dtype.push((name.clone(), d.clone()));
                    }
                    self.problems.unexpected.push(name.clone());
                }
            }
            let p = &self.problems;
            if !(p.missing.is_empty()
                && p.unexpected.is_empty()
                && p.misshaped.is_empty()
                && p.bad_dtype.is_empty())
            {
                return Err(WeightsError::Mismatch {
                    path: path.clone(),
                    problems: std::mem::take(&mut self.problems),
                });
            }
        }
        Ok(self.used)
    }
}

fn fnv1a(s: &str) -> u64 {
    s.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
        (h ^ b as u64).wrapping_mul(0x0100_0000_01b3)
    })
}

/// Values for one parameter from a stream seeded by the run's seed and the parameter's name, so a
/// parameter's values do not depend on which others exist.
fn seeded_values(seed: u64, name: &str, n: usize, init: Init) -> Vec<f32> {
    match init {
        Init::Const(c) => vec![c; n],
        Init::Uniform { fan_in } => {
            let bound = 1.0 / (fan_in.max(1) as f64).sqrt();
            let mut s = (fnv1a(name) ^ seed.wrapping_mul(0x9E37_79B9_7F4A_7C15)) | 1;
            (0..n)
                .map(|_| {
                    s ^= s << 13;
                    s ^= s >> 7;
                    s ^= s << 17;
                    let u = (s >> 11) as f64 / (1u64 << 53) as f64;
                    ((2.0 * u - 1.0) * bound) as f32
                })
                .collect()
        }
    }
}

/// Writes `tensors` as a float32 safetensors file, atomically.
pub fn save_safetensors(path: &Path, tensors: &[(String, Tensor)]) -> Result<(), String> {
    let bytes: Vec<(String, Vec<u8>, Vec<usize>)> = tensors
        .iter()
        .map(|(n, t)| {
            (
                n.clone(),
                t.as_f32()
                    .expect("parameters are float32")
                    .iter()
                    .flat_map(|v| v.to_le_bytes())
                    .collect(),
                t.shape.clone(),
            )
        })
        .collect();
    let views: Vec<(String, safetensors::tensor::TensorView)> = bytes
        .iter()
        .map(|(n, b, s)| {
            Ok((
                n.clone(),
                safetensors::tensor::TensorView::new(safetensors::Dtype::F32, s.clone(), b)
                    .map_err(|e| e.to_string())?,
            ))
        })
        .collect::<Result<_, String>>()?;
    let data = safetensors::tensor::serialize(views, None).map_err(|e| e.to_string())?;
    phasor_graph::write_atomic(path, &data)
        .map_err(|e| format!("cannot write {}: {e}", path.display()))
}
