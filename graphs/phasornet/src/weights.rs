//! Where the parameters come from: deterministic seeded initialisation, or a safetensors file
//! with PyTorch names and layouts. Every tensor the model asks for is recorded, so the weights
//! used can be saved, and every problem with a file is collected and reported at once.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use phasor_graph::Tensor;
use phasor_io::XorShift;

use crate::error::Error;
use crate::mismatch::{WeightProblems, WeightsMismatch};

/// How a parameter is initialised when no file provides it (PyTorch's defaults).
#[derive(Clone, Copy, Debug)]
pub enum Init {
    /// `U(-1/sqrt(fan_in), 1/sqrt(fan_in))`: nn.Conv2d's default for weight and bias.
    Uniform {
        fan_in: usize,
    },
    Const(f32),
}

/// PyTorch buffers a checkpoint carries that the exported graph does not need.
fn ignorable(name: &str) -> bool {
    name.ends_with(".num_batches_tracked")
}

/// The magnitude beyond which a weight draws a warning. Three layers of such weights overflow
/// float32 (1e15^3 x a fan-in of 1e3 > 3.4e38), and a trained network's weights are below 1e4;
/// so a larger value is most likely a corrupt or wrongly cast file.
pub const MAX_WEIGHT_MAGNITUDE: f32 = 1e15;

/// `name`'s values that are `what`, counted, with the first: `None` when there are none. (A
/// float64 beyond float32's range is infinite once cast, so it counts as infinite.)
fn count_of(name: &str, values: &[f32], what: &str, bad: impl Fn(f32) -> bool) -> Option<String> {
    let first = values.iter().position(|&v| bad(v))?;
    let count = values.iter().filter(|&&v| bad(v)).count();
    Some(format!(
        "`{name}`: {count} of {} values {what} (the first at index {first}: {})",
        values.len(),
        values[first]
    ))
}

/// The largest weights file read: twice the largest configuration inside the ranges of
/// `config.rs` (216M parameters) stored as float64.
pub const MAX_WEIGHTS_BYTES: u64 = 4 << 30;

/// A file's tensor as read: its shape and float32 data, or why it cannot be used.
type ReadTensor = Result<(Vec<usize>, Vec<f32>), String>;

enum Source {
    Seeded(u64),
    File {
        path: PathBuf,
        tensors: BTreeMap<String, ReadTensor>,
    },
}

/// The safetensors metadata key under which phasor-train, the shipping tools and
/// `phasor-export --save-weights` record the architecture the weights are for, as
/// [`Config`](crate::Config)'s JSON.
pub const CONFIG_METADATA_KEY: &str = "phasornet.config";

pub struct Weights {
    source: Source,
    /// The file's [`CONFIG_METADATA_KEY`] entry, as written.
    config_metadata: Option<String>,
    used: Vec<(String, Tensor)>,
    requested: BTreeSet<String>,
    problems: WeightProblems,
    notes: Vec<String>,
}

/// The prefix `nn.DataParallel` and DDP put before every name.
const DATA_PARALLEL_PREFIX: &str = "module.";

/// How to turn a PyTorch pickle into safetensors, where the user trusts it.
pub const CONVERT_HINT: &str = "convert it where you trust it: python -c \"import torch; \
from safetensors.torch import save_file; sd = torch.load('IN.pt', map_location='cpu', weights_only=True); \
save_file(sd.get('state_dict', sd), 'OUT.safetensors')\" (from a model: \
safetensors.torch.save_file(model.state_dict(), path))";

/// Whether `bytes` look like a `torch.save` file: a zip archive (PyTorch 1.6 and later) or a
/// bare pickle (protocol 2 and later start with 0x80).
fn is_pytorch_pickle(path: &Path, bytes: &[u8]) -> bool {
    let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("");
    bytes.starts_with(b"PK\x03\x04")
        || (bytes.first() == Some(&0x80) && bytes.get(1).is_some_and(|p| (2..=5).contains(p)))
        || matches!(ext, "pt" | "pth" | "ckpt")
}

impl Weights {
    pub fn seeded(seed: u64) -> Weights {
        Weights {
            source: Source::Seeded(seed),
            config_metadata: None,
            used: Vec::new(),
            requested: BTreeSet::new(),
            problems: WeightProblems::default(),
            notes: Vec::new(),
        }
    }

    /// What loading changed and the user should know: a stripped `module.` prefix, float64
    /// tensors cast to float32.
    pub fn notes(&self) -> &[String] {
        &self.notes
    }

    /// The architecture the file says its weights are for (its `phasornet.config` metadata), or
    /// `None` where it says nothing (seeded weights, files from other tools or from before the
    /// key). A malformed entry is an error naming the file.
    pub fn trained_config(&self) -> Option<Result<crate::Config, Error>> {
        let text = self.config_metadata.as_ref()?;
        let path = match &self.source {
            Source::File { path, .. } => path.clone(),
            Source::Seeded(_) => PathBuf::new(),
        };
        Some(
            crate::Config::from_json(text, None).map_err(|e| Error::WeightsRead {
                path,
                message: format!("its `{CONFIG_METADATA_KEY}` metadata: {e}"),
            }),
        )
    }

    /// Reads a safetensors file. f32 loads as is; f16, bf16 and f64 convert to f32 (f64 with a
    /// note). A DataParallel/DDP `module.` prefix on every name is stripped, with a note.
    /// PyTorch pickles are refused: reading one runs whatever code it holds.
    pub fn from_file(path: &Path) -> Result<Weights, Error> {
        let bytes =
            phasor_io::read_input(path, MAX_WEIGHTS_BYTES).map_err(|e| Error::WeightsRead {
                path: path.to_path_buf(),
                message: e.to_string(),
            })?;
        Weights::from_bytes(path, &bytes)
    }

    /// As [`Weights::from_file`], from bytes already read; `path` names them in messages.
    pub fn from_bytes(path: &Path, bytes: &[u8]) -> Result<Weights, Error> {
        let read_err = |message: String| Error::WeightsRead {
            path: path.to_path_buf(),
            message,
        };
        let st = match safetensors::SafeTensors::deserialize(bytes) {
            Ok(st) => st,
            Err(_) if is_pytorch_pickle(path, bytes) => {
                return Err(read_err(format!(
                "a PyTorch pickle (torch.save), not safetensors; loading a pickle runs the code \
                     it carries, so phasor-export reads only safetensors. To {CONVERT_HINT}"
            )))
            }
            Err(e) => return Err(read_err(format!("not a safetensors file: {e}"))),
        };
        // SafeTensors keeps the header's metadata private, so the header (tens of KB, against
        // megabytes of tensors) is read a second time for it
        let config_metadata = safetensors::SafeTensors::read_metadata(bytes)
            .ok()
            .and_then(|(_, m)| m.metadata().as_ref()?.get(CONFIG_METADATA_KEY).cloned());
        let mut notes = Vec::new();
        let names = st.names();
        let prefixed =
            !names.is_empty() && names.iter().all(|n| n.starts_with(DATA_PARALLEL_PREFIX));
        if prefixed {
            notes.push(format!(
                "every name starts with `{DATA_PARALLEL_PREFIX}` (a DataParallel/DDP state_dict); stripped it"
            ));
        }
        let mut cast = 0usize;
        let mut tensors: BTreeMap<String, ReadTensor> = BTreeMap::new();
        for (name, view) in st.tensors() {
            let name = match name.strip_prefix(DATA_PARALLEL_PREFIX) {
                Some(rest) if prefixed => rest.to_string(),
                _ => name,
            };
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
                safetensors::Dtype::F64 => {
                    if !ignorable(&name) {
                        cast += 1;
                    }
                    Ok(data
                        .chunks_exact(8)
                        .map(|c| f64::from_le_bytes(c.try_into().expect("8 bytes")) as f32)
                        .collect())
                }
                other => Err(format!("{other:?}")),
            };
            tensors.insert(name, values.map(|v| (shape, v)));
        }
        if cast > 0 {
            notes.push(format!("cast {cast} float64 tensors to float32"));
        }
        let values = || {
            tensors
                .iter()
                .filter_map(|(n, t)| Some((n, &t.as_ref().ok()?.1)))
        };
        let unusable: Vec<String> = values()
            .filter_map(|(name, v)| count_of(name, v, "NaN or infinite", |x| !x.is_finite()))
            .collect();
        if !unusable.is_empty() {
            return Err(read_err(format!(
                "{} tensors hold NaN or infinite values:\n  {}",
                unusable.len(),
                unusable.join("\n  ")
            )));
        }
        let huge = format!("beyond ±{MAX_WEIGHT_MAGNITUDE:e}");
        notes.extend(
            values()
                .filter_map(|(name, v)| {
                    count_of(name, v, &huge, |x| x.abs() > MAX_WEIGHT_MAGNITUDE)
                })
                .map(|c| {
                    format!(
                        "warning: {c}; the model's float32 arithmetic may overflow to inf or NaN"
                    )
                }),
        );
        Ok(Weights {
            source: Source::File {
                path: path.to_path_buf(),
                tensors,
            },
            config_metadata,
            used: Vec::new(),
            requested: BTreeSet::new(),
            problems: WeightProblems::default(),
            notes,
        })
    }

    /// The parameter `name` of `shape`. A problem with the file is recorded and a zero tensor
    /// returned, so that building goes on and every problem is reported together.
    pub fn get(&mut self, name: &str, shape: &[usize], init: Init) -> Tensor {
        Tensor::f32(shape, self.get_values(name, shape, init))
    }

    /// [`Weights::get`]'s float32 values, for a parameter folded into others before it becomes
    /// an initializer (ODConv's BatchNorm).
    pub fn get_values(&mut self, name: &str, shape: &[usize], init: Init) -> Vec<f32> {
        self.requested.insert(name.to_string());
        let n: usize = shape.iter().product();
        let v = match &self.source {
            Source::Seeded(seed) => seeded_values(*seed, name, n, init),
            Source::File { tensors, .. } => match tensors.get(name) {
                None => {
                    self.problems
                        .missing
                        .push((name.to_string(), shape.to_vec()));
                    vec![0.0; n]
                }
                Some(Err(dtype)) => {
                    self.problems
                        .bad_dtype
                        .push((name.to_string(), dtype.clone()));
                    vec![0.0; n]
                }
                Some(Ok((s, _))) if s != shape => {
                    self.problems
                        .misshaped
                        .push((name.to_string(), shape.to_vec(), s.clone()));
                    vec![0.0; n]
                }
                Some(Ok((_, v))) => v.clone(),
            },
        };
        self.used
            .push((name.to_string(), Tensor::f32(shape, v.clone())));
        v
    }

    /// Every parameter used, in PyTorch layout, or the list of what did not fit the file.
    pub fn finish(mut self) -> Result<Vec<(String, Tensor)>, Error> {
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
                return Err(Error::WeightsMismatch(WeightsMismatch {
                    path: path.clone(),
                    problems: std::mem::take(&mut self.problems),
                }));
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
            let mut s = XorShift::new(fnv1a(name) ^ seed.wrapping_mul(0x9E37_79B9_7F4A_7C15));
            (0..n)
                .map(|_| ((2.0 * s.unit_f64() - 1.0) * bound) as f32)
                .collect()
        }
    }
}

/// Writes `tensors` as a float32 safetensors file, atomically, recording `config` under
/// [`CONFIG_METADATA_KEY`] where one is given.
pub fn save_safetensors(
    path: &Path,
    tensors: &[(String, Tensor)],
    config: Option<&crate::Config>,
) -> Result<(), Error> {
    let failed = |message: String| Error::Save {
        path: path.to_path_buf(),
        message,
    };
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
                    .map_err(|e| failed(e.to_string()))?,
            ))
        })
        .collect::<Result<_, Error>>()?;
    let metadata = match config {
        Some(c) => Some(
            [(
                CONFIG_METADATA_KEY.to_string(),
                serde_json::to_string(c).map_err(|e| failed(e.to_string()))?,
            )]
            .into(),
        ),
        None => None,
    };
    let data =
        safetensors::tensor::serialize(views, metadata).map_err(|e| failed(e.to_string()))?;
    phasor_io::write_atomic(path, &data).map_err(|e| failed(e.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seeded_values_are_uniform_in_the_init_bound_and_differ_by_name_and_seed() {
        let (n, fan_in) = (40_000, 25);
        let bound = 0.2f32; // 1/sqrt(25)
        let v = seeded_values(3, "feature.stem.weight", n, Init::Uniform { fan_in });
        assert!(v.iter().all(|x| x.abs() <= bound), "outside +-{bound}");
        let u: Vec<f64> = v
            .iter()
            .map(|&x| ((x / bound) as f64 + 1.0) / 2.0)
            .collect();
        let mean = u.iter().sum::<f64>() / n as f64;
        let var = u.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64;
        let lag1 = u
            .windows(2)
            .map(|p| (p[0] - mean) * (p[1] - mean))
            .sum::<f64>()
            / (n as f64 * var);
        let mut buckets = [0usize; 16];
        u.iter()
            .for_each(|x| buckets[((x * 16.0) as usize).min(15)] += 1);
        // about four standard errors of 40,000 uniform draws each (mean 0.0014, variance 0.0004,
        // a bucket's share 0.0012, correlation 0.005)
        assert!((mean - 0.5).abs() < 0.006, "mean {mean}");
        assert!((var - 1.0 / 12.0).abs() < 0.0017, "variance {var}");
        assert!(lag1.abs() < 0.02, "lag-1 correlation {lag1}");
        for b in buckets {
            assert!(
                (b as f64 / n as f64 - 1.0 / 16.0).abs() < 0.005,
                "{buckets:?}"
            );
        }
        // a parameter's stream depends on its name and the seed, and only on them
        let first = |seed, name| seeded_values(seed, name, 8, Init::Uniform { fan_in });
        assert_eq!(first(3, "feature.stem.weight"), v[..8]);
        assert_ne!(first(3, "feature.stem.bias"), v[..8]);
        assert_ne!(first(3, "feature.stem.weigh"), v[..8]);
        assert_ne!(first(4, "feature.stem.weight"), v[..8]);
        assert_eq!(seeded_values(3, "x", 3, Init::Const(0.5)), [0.5; 3]);
    }
}
