//! Why a weights file does not fit the network: the lists of missing, unexpected, mis-shaped and
//! wrongly typed tensors, the likely cause (a prefix, another variant, a layout), and the
//! closest expected names. [`WeightsMismatch`] displays this report, as
//! [`crate::Error::WeightsMismatch`].

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// A weights file whose tensors do not fit the network. `{}` shows at most [`SHOWN`] names per
/// list; `{:#}` lists all.
#[derive(Debug)]
pub struct WeightsMismatch {
    pub path: PathBuf,
    pub problems: WeightProblems,
}

impl std::fmt::Display for WeightsMismatch {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&mismatch(&self.path, &self.problems, f.alternate()))
    }
}

impl std::error::Error for WeightsMismatch {}

/// Every problem a weights file has, collected before any is reported.
#[derive(Debug, Default)]
pub struct WeightProblems {
    pub missing: Vec<(String, Vec<usize>)>,
    pub unexpected: Vec<String>,
    pub misshaped: Vec<(String, Vec<usize>, Vec<usize>)>,
    pub bad_dtype: Vec<(String, String)>,
}

/// Names shown per list unless the full list is asked for (`{:#}`, `phasor-export
/// --list-mismatches`).
pub const SHOWN: usize = 10;

/// The report: the likely cause, the closest names, then each list (at most [`SHOWN`] names per
/// list unless `full`).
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
