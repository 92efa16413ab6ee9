//! The benchmarks' folder layouts: which files make one evaluation sample.
//!
//! | dataset | left, right | ground truth | split |
//! |---|---|---|---|
//! | kitti2015 | training/image_2, image_3 `*_10.png` | training/disp_occ_0 (all) or disp_noc_0 (noc) | all, noc |
//! | kitti2012 | training/colored_0, colored_1 `*_10.png` | training/disp_occ (all) or disp_noc (noc) | all, noc |
//! | middlebury, eth3d | `<scene>/im0.png`, `im1.png` | `<scene>/disp0GT.pfm`, with `mask0nocc.png` == 255 for noc | all, noc |
//! | sceneflow | frames_finalpass/TEST/`*/*/left/*.png`, right | disparity/TEST/`*/*/left/*.pfm` | finalpass, cleanpass |

use std::path::{Path, PathBuf};

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Dataset {
    Kitti2015,
    Kitti2012,
    Middlebury,
    Eth3d,
    SceneFlow,
}

impl Dataset {
    pub fn parse(name: &str) -> Option<Dataset> {
        Some(match name {
            "kitti2015" => Dataset::Kitti2015,
            "kitti2012" => Dataset::Kitti2012,
            "middlebury" => Dataset::Middlebury,
            "eth3d" => Dataset::Eth3d,
            "sceneflow" => Dataset::SceneFlow,
            _ => return None,
        })
    }

    pub fn splits(self) -> &'static [&'static str] {
        match self {
            Dataset::SceneFlow => &["finalpass", "cleanpass"],
            _ => &["all", "noc"],
        }
    }

    /// The benchmark's headline metric.
    pub fn headline(self) -> &'static str {
        match self {
            Dataset::Kitti2015 | Dataset::Kitti2012 => "D1",
            Dataset::Middlebury => "Bad 2.0",
            Dataset::Eth3d => "Bad 1.0",
            Dataset::SceneFlow => "EPE",
        }
    }
}

#[derive(Clone, Debug, PartialEq)]
pub struct Sample {
    pub name: String,
    pub left: PathBuf,
    pub right: PathBuf,
    pub gt: PathBuf,
    /// A mask restricting the pixels (255 = keep), for the noc split of Middlebury and ETH3D.
    pub mask: Option<PathBuf>,
}

#[derive(Debug, thiserror::Error)]
pub enum LayoutError {
    #[error("{}: not a {dataset} layout: {missing} is missing", root.display())]
    Missing {
        root: PathBuf,
        dataset: &'static str,
        missing: String,
    },
    #[error("{}: no {dataset} samples found ({what})", root.display())]
    Empty {
        root: PathBuf,
        dataset: &'static str,
        what: String,
    },
    #[error("unknown split `{split}` for {dataset}; choose one of: {}", choices.join(", "))]
    Split {
        split: String,
        dataset: &'static str,
        choices: Vec<&'static str>,
    },
    #[error("{}: a sample file is missing: {}", root.display(), file.display())]
    File { root: PathBuf, file: PathBuf },
}

fn sorted_dir(dir: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .map(|r| r.filter_map(|e| e.ok().map(|e| e.path())).collect())
        .unwrap_or_default();
    v.sort();
    v
}

fn need(root: &Path, dataset: &'static str, p: PathBuf) -> Result<PathBuf, LayoutError> {
    if p.exists() {
        Ok(p)
    } else {
        Err(LayoutError::Missing {
            root: root.to_path_buf(),
            dataset,
            missing: p.strip_prefix(root).unwrap_or(&p).display().to_string(),
        })
    }
}

/// The samples of `dataset` under `root` for `split` (its first split when None).
pub fn samples(
    dataset: Dataset,
    root: &Path,
    split: Option<&str>,
) -> Result<Vec<Sample>, LayoutError> {
    let label = match dataset {
        Dataset::Kitti2015 => "kitti2015",
        Dataset::Kitti2012 => "kitti2012",
        Dataset::Middlebury => "middlebury",
        Dataset::Eth3d => "eth3d",
        Dataset::SceneFlow => "sceneflow",
    };
    let split = split.unwrap_or(dataset.splits()[0]);
    if !dataset.splits().contains(&split) {
        return Err(LayoutError::Split {
            split: split.into(),
            dataset: label,
            choices: dataset.splits().to_vec(),
        });
    }
    let out = match dataset {
        Dataset::Kitti2015 | Dataset::Kitti2012 => {
            let (l, r, all, noc) = if dataset == Dataset::Kitti2015 {
                ("image_2", "image_3", "disp_occ_0", "disp_noc_0")
            } else {
                ("colored_0", "colored_1", "disp_occ", "disp_noc")
            };
            let t = need(root, label, root.join("training"))?;
            let (ld, rd) = (need(root, label, t.join(l))?, need(root, label, t.join(r))?);
            let gd = need(root, label, t.join(if split == "noc" { noc } else { all }))?;
            sorted_dir(&ld)
                .into_iter()
                .filter(|p| {
                    p.file_name()
                        .and_then(|n| n.to_str())
                        .is_some_and(|n| n.ends_with("_10.png"))
                })
                .map(|p| {
                    let f = p.file_name().unwrap().to_owned();
                    Sample {
                        name: f.to_string_lossy().trim_end_matches(".png").into(),
                        right: rd.join(&f),
                        gt: gd.join(&f),
                        left: p,
                        mask: None,
                    }
                })
                .collect::<Vec<_>>()
        }
        Dataset::Middlebury | Dataset::Eth3d => sorted_dir(root)
            .into_iter()
            .filter(|d| d.join("im0.png").exists())
            .map(|d| Sample {
                name: d.file_name().unwrap().to_string_lossy().into(),
                left: d.join("im0.png"),
                right: d.join("im1.png"),
                gt: d.join("disp0GT.pfm"),
                mask: (split == "noc").then(|| d.join("mask0nocc.png")),
            })
            .collect(),
        Dataset::SceneFlow => {
            let frames = need(root, label, root.join(format!("frames_{split}/TEST")))?;
            let disp = need(root, label, root.join("disparity/TEST"))?;
            let mut v = Vec::new();
            for letter in sorted_dir(&frames) {
                for seq in sorted_dir(&letter) {
                    for left in sorted_dir(&seq.join("left"))
                        .into_iter()
                        .filter(|p| p.extension().is_some_and(|e| e == "png"))
                    {
                        let rel = left.strip_prefix(&frames).unwrap().to_path_buf();
                        let stem = left.file_stem().unwrap().to_string_lossy().to_string();
                        let right = seq.join("right").join(left.file_name().unwrap());
                        let gt = disp.join(rel.parent().unwrap()).join(format!("{stem}.pfm"));
                        v.push(Sample {
                            name: rel.with_extension("").display().to_string(),
                            left,
                            right,
                            gt,
                            mask: None,
                        });
                    }
                }
            }
            v
        }
    };
    if out.is_empty() {
        let what = match dataset {
            Dataset::Middlebury | Dataset::Eth3d => "no <scene>/im0.png below the root".to_string(),
            Dataset::SceneFlow => format!("no frames_{split}/TEST/*/*/left/*.png"),
            _ => "no *_10.png left images".to_string(),
        };
        return Err(LayoutError::Empty {
            root: root.to_path_buf(),
            dataset: label,
            what,
        });
    }
    for s in &out {
        for f in [&s.left, &s.right, &s.gt]
            .into_iter()
            .chain(s.mask.as_ref())
        {
            if !f.exists() {
                return Err(LayoutError::File {
                    root: root.to_path_buf(),
                    file: f.clone(),
                });
            }
        }
    }
    Ok(out)
}
