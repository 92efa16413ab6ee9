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

#[derive(Debug)]
pub enum WeightsError {
    Read {
        path: PathBuf,
        message: String,
    },
    /// Displayed with the likely cause and at most [`SHOWN`] names per list; `{:#}` lists all.
    Mismatch {
        path: PathBuf,
        problems: WeightProblems,
    },
}

impl std::fmt::Display for WeightsError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            WeightsError::Read { path, message } => {
                write!(f, "cannot read weights {}: {message}", path.display())
            }
            WeightsError::Mismatch { path, problems } => {
                f.write_str(&mismatch(path, problems, f.alternate()))
            }
        }
    }
}

impl std::error::Error for WeightsError {}

/// Names shown per list unless the full list is asked for (`{:#}`, `phasor-export
/// --list-mismatches`).
pub const SHOWN: usize = 10;

fn mismatch(path: &Path, p: &WeightProblems, full: bool) -> String {
    let mut out = vec![format!("weights {} do not fit this model:", path.display())];
    let causes = diagnose(p);
    if !causes.is_empty() {
        out.push("  likely cause:".into());
        out.extend(causes.iter().map(|c| format!("    {c}")));
    }
    let closest = closest_names(p);
    if !closest.is_empty() {
        out.push("  closest expected names:".into());
        let n = if full {
            closest.len()
        } else {
            closest.len().min(SHOWN)
        };
        out.extend(closest[..n].iter().map(|(u, m)| format!("    {u} -> {m}")));
    }
    out.push(describe(p, full));
    let longest = [
        p.missing.len(),
        p.unexpected.len(),
        p.misshaped.len(),
        p.bad_dtype.len(),
    ];
    if !full && longest.iter().any(|&l| l > SHOWN) {
        out.push("  (phasor-export --list-mismatches lists every name)".into());
    }
    out.join("\n")
}

fn describe(p: &WeightProblems, full: bool) -> String {
    let mut out = Vec::new();
    let mut list = |title: String, lines: Vec<String>| {
        out.push(title);
        let n = if full {
            lines.len()
        } else {
            lines.len().min(SHOWN)
        };
        out.extend(lines[..n].iter().cloned());
        if n < lines.len() {
            out.push(format!("    ... and {} more", lines.len() - n));
        }
    };
    if !p.missing.is_empty() {
        list(
            format!("  missing ({}):", p.missing.len()),
            p.missing
                .iter()
                .map(|(n, s)| format!("    {n} {s:?}"))
                .collect(),
        );
    }
    if !p.misshaped.is_empty() {
        list(
            format!("  wrong shape ({}):", p.misshaped.len()),
            p.misshaped
                .iter()
                .map(|(n, want, got)| format!("    {n}: expected {want:?}, file has {got:?}"))
                .collect(),
        );
    }
    if !p.bad_dtype.is_empty() {
        list(
            format!(
                "  unsupported dtype ({}; float32, float64, float16 and bfloat16 load):",
                p.bad_dtype.len()
            ),
            p.bad_dtype
                .iter()
                .map(|(n, d)| format!("    {n}: {d}"))
                .collect(),
        );
    }
    if !p.unexpected.is_empty() {
        list(
            format!("  unexpected ({}):", p.unexpected.len()),
            p.unexpected.iter().map(|n| format!("    {n}")).collect(),
        );
    }
    out.join("\n")
}

fn parts(name: &str) -> Vec<&str> {
    name.split('.').collect()
}

/// What most likely makes the file's names differ from the model's: a prefix one side has and
/// the other lacks, a nesting level added or dropped, or a block renamed. Each cause is stated
/// with how many names it explains.
fn diagnose(p: &WeightProblems) -> Vec<String> {
    let missing: BTreeSet<&str> = p.missing.iter().map(|(n, _)| n.as_str()).collect();
    let unexpected: Vec<&str> = p.unexpected.iter().map(String::as_str).collect();
    if missing.is_empty() || unexpected.is_empty() {
        return Vec::new();
    }
    let total = unexpected.len();
    // a prefix in the file: `model.feature.stem.weight` for `feature.stem.weight`
    let mut extra: BTreeMap<String, usize> = BTreeMap::new();
    // a prefix the model has: `stem.weight` for `feature.stem.weight`
    let mut lacking: BTreeMap<String, usize> = BTreeMap::new();
    // one component more or fewer in the middle, or one renamed
    let mut nesting: BTreeMap<String, usize> = BTreeMap::new();
    let mut renamed: BTreeMap<(String, String), usize> = BTreeMap::new();
    let by_len: BTreeMap<usize, Vec<Vec<&str>>> =
        missing.iter().fold(BTreeMap::new(), |mut m, n| {
            let p = parts(n);
            m.entry(p.len()).or_insert_with(Vec::new).push(p);
            m
        });
    for u in &unexpected {
        let up = parts(u);
        if let Some(k) = (1..up.len()).find(|&k| missing.contains(up[k..].join(".").as_str())) {
            *extra.entry(up[..k].join(".") + ".").or_default() += 1;
            continue;
        }
        let suffix = format!(".{u}");
        if let Some(m) = missing
            .iter()
            .filter(|m| m.ends_with(&suffix))
            .min_by_key(|m| m.len())
        {
            let prefix = &m[..m.len() - u.len()];
            *lacking.entry(prefix.to_string()).or_default() += 1;
            continue;
        }
        let dropped = (0..up.len()).find_map(|i| {
            let mut q = up.clone();
            let c = q.remove(i);
            missing
                .contains(q.join(".").as_str())
                .then(|| format!("`{c}` is a level the model does not have"))
        });
        let added = || {
            by_len.get(&(up.len() + 1))?.iter().find_map(|m| {
                (0..m.len()).find_map(|i| {
                    let mut q = m.clone();
                    let c = q.remove(i);
                    (q == up).then(|| format!("the model has a level `{c}` the file lacks"))
                })
            })
        };
        if let Some(what) = dropped.or_else(added) {
            *nesting.entry(what).or_default() += 1;
            continue;
        }
        if let Some(ms) = by_len.get(&up.len()) {
            let one_off = ms.iter().find_map(|m| {
                let diff: Vec<usize> = (0..m.len()).filter(|&i| m[i] != up[i]).collect();
                (diff.len() == 1).then(|| (up[diff[0]].to_string(), m[diff[0]].to_string()))
            });
            if let Some(pair) = one_off {
                *renamed.entry(pair).or_default() += 1;
            }
        }
    }
    let share = |n: usize| format!("{n} of {total} unexpected names");
    let mut causes: Vec<(usize, String)> = Vec::new();
    for (prefix, n) in &extra {
        causes.push((*n, format!(
            "the file's names carry the prefix `{prefix}`, which the model's do not ({} fit once it is removed)",
            share(*n)
        )));
    }
    for (prefix, n) in &lacking {
        causes.push((*n, format!(
            "the file's names lack the prefix `{prefix}` (a state_dict of one submodule? {} fit with it)",
            share(*n)
        )));
    }
    for (what, n) in &nesting {
        causes.push((*n, format!("a nesting difference: {what} ({})", share(*n))));
    }
    for ((from, to), n) in &renamed {
        causes.push((
            *n,
            format!(
                "a renamed block: `{from}` in the file is `{to}` in the model ({})",
                share(*n)
            ),
        ));
    }
    // the causes that explain the most names first; a few suffice
    causes.sort_by_key(|(n, _)| std::cmp::Reverse(*n));
    causes.into_iter().take(3).map(|(_, c)| c).collect()
}

/// For each unexpected name, the missing name nearest to it (edit distance over dotted
/// components, then characters).
fn closest_names(p: &WeightProblems) -> Vec<(String, String)> {
    p.unexpected
        .iter()
        .filter_map(|u| {
            let up = parts(u);
            p.missing
                .iter()
                .map(|(m, _)| m)
                .min_by_key(|m| {
                    (
                        strsim::generic_levenshtein(&up, &parts(m)),
                        strsim::levenshtein(u, m),
                    )
                })
                .map(|m| (u.clone(), m.clone()))
        })
        .collect()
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

    /// Reads a safetensors file. f32 loads as is; f16, bf16 and f64 convert to f32 (f64 with a
    /// note). A DataParallel/DDP `module.` prefix on every name is stripped, with a note.
    /// PyTorch pickles are refused: reading one runs whatever code it holds.
    pub fn from_file(path: &Path) -> Result<Weights, WeightsError> {
        let bytes = std::fs::read(path).map_err(|e| WeightsError::Read {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        Weights::from_bytes(path, &bytes)
    }

    /// As [`Weights::from_file`], from bytes already read; `path` names them in messages.
    pub fn from_bytes(path: &Path, bytes: &[u8]) -> Result<Weights, WeightsError> {
        let read_err = |message: String| WeightsError::Read {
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
        let mut tensors = BTreeMap::new();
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
        Ok(Weights {
            source: Source::File {
                path: path.to_path_buf(),
                tensors,
            },
            used: Vec::new(),
            requested: BTreeSet::new(),
            problems: WeightProblems::default(),
            notes,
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
