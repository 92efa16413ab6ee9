//! The benchmarks' folder layouts, built file by file in a scratch folder as each benchmark ships
//! them: which files make a sample, which are skipped, and what each error names.

use std::path::{Path, PathBuf};

use phasor_eval::datasets::*;

fn scratch() -> tempfile::TempDir {
    tempfile::Builder::new()
        .prefix("phasor-datasets-")
        .tempdir()
        .unwrap()
}

/// Empty files at `rels` below `root`: the layout code only looks at names.
fn touch(root: &Path, rels: &[&str]) {
    for rel in rels {
        let p = root.join(rel);
        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
        std::fs::write(p, b"").unwrap();
    }
}

fn names(samples: &[Sample]) -> Vec<&str> {
    samples.iter().map(|s| s.name.as_str()).collect()
}

#[test]
fn names_splits_and_headline_metrics_are_the_benchmarks() {
    let all = [
        ("kitti2015", Dataset::Kitti2015, "D1"),
        ("kitti2012", Dataset::Kitti2012, "D1"),
        ("middlebury", Dataset::Middlebury, "Bad 2.0"),
        ("eth3d", Dataset::Eth3d, "Bad 1.0"),
        ("sceneflow", Dataset::SceneFlow, "EPE"),
    ];
    for (name, dataset, headline) in all {
        assert_eq!(Dataset::parse(name), Some(dataset), "{name}");
        assert_eq!(dataset.headline(), headline, "{name}");
        let splits: &[&str] = if dataset == Dataset::SceneFlow {
            &["finalpass", "cleanpass"]
        } else {
            &["all", "noc"]
        };
        assert_eq!(dataset.splits(), splits, "{name}");
    }
    for unknown in ["", "kitti", "KITTI2015", "sceneflow "] {
        assert_eq!(Dataset::parse(unknown), None, "{unknown:?}");
    }
}

fn kitti(root: &Path, dirs: [&str; 4]) {
    for d in dirs {
        // frame 11 is the second frame of the scene-flow pair, with no ground truth
        touch(
            &root.join("training").join(d),
            &["000001_10.png", "000000_10.png", "000000_11.png"],
        );
    }
}

#[test]
fn kitti_pairs_frame_10_of_each_camera_with_the_split_s_ground_truth() {
    for (dataset, dirs) in [
        (
            Dataset::Kitti2015,
            ["image_2", "image_3", "disp_occ_0", "disp_noc_0"],
        ),
        (
            Dataset::Kitti2012,
            ["colored_0", "colored_1", "disp_occ", "disp_noc"],
        ),
    ] {
        let tmp = scratch();
        let root = tmp.path();
        kitti(root, dirs);
        let t = root.join("training");
        for (split, gt_dir) in [
            (None, dirs[2]),
            (Some("all"), dirs[2]),
            (Some("noc"), dirs[3]),
        ] {
            let s = samples(dataset, root, split).unwrap();
            assert_eq!(
                names(&s),
                ["000000_10", "000001_10"],
                "{dataset:?} {split:?}"
            );
            assert_eq!(
                s[1],
                Sample {
                    name: "000001_10".into(),
                    left: t.join(dirs[0]).join("000001_10.png"),
                    right: t.join(dirs[1]).join("000001_10.png"),
                    gt: t.join(gt_dir).join("000001_10.png"),
                    mask: None,
                },
                "{dataset:?} {split:?}"
            );
        }
        // the other KITTI's folder names are not this one's
        let other = if dataset == Dataset::Kitti2015 {
            Dataset::Kitti2012
        } else {
            Dataset::Kitti2015
        };
        let e = samples(other, root, None).unwrap_err().to_string();
        assert!(e.contains("is missing"), "{e}");
    }
}

#[test]
fn middlebury_and_eth3d_take_every_scene_folder_with_an_im0_and_mask_only_noc() {
    for dataset in [Dataset::Middlebury, Dataset::Eth3d] {
        let tmp = scratch();
        let root = tmp.path();
        for scene in ["Piano", "Adirondack"] {
            touch(
                &root.join(scene),
                &["im0.png", "im1.png", "disp0GT.pfm", "mask0nocc.png"],
            );
        }
        // a folder that is not a scene, and a stray file
        touch(root, &["notes/readme.txt", "calib.txt"]);
        let all = samples(dataset, root, None).unwrap();
        assert_eq!(names(&all), ["Adirondack", "Piano"], "{dataset:?}");
        let piano = root.join("Piano");
        assert_eq!(
            all[1],
            Sample {
                name: "Piano".into(),
                left: piano.join("im0.png"),
                right: piano.join("im1.png"),
                gt: piano.join("disp0GT.pfm"),
                mask: None,
            }
        );
        let noc = samples(dataset, root, Some("noc")).unwrap();
        assert_eq!(
            noc[1].mask,
            Some(piano.join("mask0nocc.png")),
            "{dataset:?}"
        );
        assert_eq!(noc[0].mask, Some(root.join("Adirondack/mask0nocc.png")));
    }
}

#[test]
fn sceneflow_walks_letter_sequence_and_left_frames_of_the_chosen_pass() {
    let tmp = scratch();
    let root = tmp.path();
    for pass in ["finalpass", "cleanpass"] {
        for rel in [
            "A/0000/left/0006.png",
            "A/0000/left/0007.png",
            "B/0012/left/0010.png",
        ] {
            touch(
                &root.join(format!("frames_{pass}/TEST")),
                &[rel, &rel.replace("left", "right")],
            );
        }
        // not a frame
        touch(
            &root.join(format!("frames_{pass}/TEST")),
            &["A/0000/left/Thumbs.db"],
        );
    }
    for rel in [
        "A/0000/left/0006.pfm",
        "A/0000/left/0007.pfm",
        "B/0012/left/0010.pfm",
    ] {
        touch(&root.join("disparity/TEST"), &[rel]);
    }
    for (split, pass) in [(None, "finalpass"), (Some("cleanpass"), "cleanpass")] {
        let s = samples(Dataset::SceneFlow, root, split).unwrap();
        assert_eq!(
            names(&s),
            ["A/0000/left/0006", "A/0000/left/0007", "B/0012/left/0010"],
            "{split:?}"
        );
        let frames: PathBuf = root.join(format!("frames_{pass}/TEST/B/0012"));
        assert_eq!(
            s[2],
            Sample {
                name: "B/0012/left/0010".into(),
                left: frames.join("left/0010.png"),
                right: frames.join("right/0010.png"),
                gt: root.join("disparity/TEST/B/0012/left/0010.pfm"),
                mask: None,
            },
            "{split:?}"
        );
    }
}

#[test]
fn a_wrong_layout_split_or_missing_file_is_named() {
    let tmp = scratch();
    let root = tmp.path();
    let err = |d, split| samples(d, root, split).unwrap_err().to_string();

    let e = err(Dataset::Kitti2015, Some("finalpass"));
    assert!(
        e.contains("unknown split `finalpass` for kitti2015; choose one of: all, noc"),
        "{e}"
    );
    let e = err(Dataset::SceneFlow, Some("noc"));
    assert!(e.contains("choose one of: finalpass, cleanpass"), "{e}");

    let e = err(Dataset::Kitti2012, None);
    assert!(
        e.contains("not a kitti2012 layout: training is missing"),
        "{e}"
    );
    let e = err(Dataset::SceneFlow, None);
    assert!(e.contains("frames_finalpass/TEST is missing"), "{e}");

    // folders present, no samples in them
    let e = err(Dataset::Middlebury, None);
    assert!(
        e.contains("no middlebury samples found (no <scene>/im0.png below the root)"),
        "{e}"
    );
    std::fs::create_dir_all(root.join("training/image_2")).unwrap();
    std::fs::create_dir_all(root.join("training/image_3")).unwrap();
    std::fs::create_dir_all(root.join("training/disp_occ_0")).unwrap();
    let e = err(Dataset::Kitti2015, None);
    assert!(
        e.contains("no kitti2015 samples found (no *_10.png left images)"),
        "{e}"
    );
    assert!(err(Dataset::Kitti2015, Some("noc")).contains("training/disp_noc_0 is missing"));
    std::fs::create_dir_all(root.join("frames_finalpass/TEST/A/0000/left")).unwrap();
    std::fs::create_dir_all(root.join("disparity/TEST")).unwrap();
    let e = err(Dataset::SceneFlow, None);
    assert!(
        e.contains("no sceneflow samples found (no frames_finalpass/TEST/*/*/left/*.png)"),
        "{e}"
    );

    // a sample whose right view, ground truth or mask is absent
    touch(
        root,
        &[
            "training/image_2/000000_10.png",
            "training/disp_occ_0/000000_10.png",
        ],
    );
    let e = err(Dataset::Kitti2015, None);
    assert!(
        e.contains("a sample file is missing") && e.contains("image_3/000000_10.png"),
        "{e}"
    );
    touch(
        root,
        &["Piano/im0.png", "Piano/im1.png", "Piano/disp0GT.pfm"],
    );
    assert!(samples(Dataset::Middlebury, root, None).is_ok());
    let e = err(Dataset::Middlebury, Some("noc"));
    assert!(e.contains("Piano/mask0nocc.png"), "{e}");
}
