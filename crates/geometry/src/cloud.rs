//! Depth maps and coloured point clouds from a disparity map and a rig, and their files.

use crate::Rig;
use phasor_eval::formats::{
    encode_npy, encode_pfm, encode_png16, extension, Disparity, FormatError,
};
use std::path::Path;

/// Which pixels get a depth.
#[derive(Clone, Copy, Debug)]
pub struct DepthRange {
    /// Pixels whose `d + doffs` is below this are dropped (pixels).
    pub min_disparity: f64,
    /// Pixels farther than this are dropped (metres).
    pub max_depth: f64,
}

impl Default for DepthRange {
    /// Below 1 px of disparity a one-pixel error more than doubles the depth, so those pixels
    /// carry no usable depth; no far limit beyond that.
    fn default() -> DepthRange {
        DepthRange {
            min_disparity: 1.0,
            max_depth: f64::INFINITY,
        }
    }
}

/// The depth in metres of each pixel of a row-major `width` x `height` disparity map, `None`
/// where the disparity is unknown or outside `range`.
pub fn depth_map(rig: &Rig, disparity: &[f32], range: DepthRange) -> Vec<Option<f64>> {
    disparity
        .iter()
        .map(|&d| {
            rig.depth(d, range.min_disparity)
                .filter(|z| *z <= range.max_depth)
        })
        .collect()
}

/// The bytes of a depth map (metres, `None` unknown) in the format `path`'s extension names:
/// `.pfm` or `.npy` float32 with infinity for unknown, as the disparity files, or `.png` 16-bit
/// millimetres (rounded) with 0 for unknown, as depth cameras write them. Also returns how many
/// known depths a PNG could not hold (beyond 65.535 m, or below 0.5 mm), which it stores as
/// unknown.
pub fn encode_depth(
    path: &Path,
    width: usize,
    height: usize,
    depth: &[Option<f64>],
) -> Result<(Vec<u8>, usize), FormatError> {
    assert_eq!(
        depth.len(),
        width * height,
        "the depth map fills {width}x{height}"
    );
    let metres = || {
        Disparity::new(
            width,
            height,
            depth
                .iter()
                .map(|z| z.map_or(f32::INFINITY, |z| z as f32))
                .collect(),
        )
    };
    match extension(path).as_str() {
        "pfm" => Ok((encode_pfm(&metres()), 0)),
        "npy" => Ok((encode_npy(&metres()), 0)),
        "png" => {
            let mut lost = 0;
            let raw: Vec<u16> = depth
                .iter()
                .map(|z| match z.map(|z| (z * 1000.0).round()) {
                    Some(mm) if (1.0..=65535.0).contains(&mm) => mm as u16,
                    Some(_) => {
                        lost += 1;
                        0
                    }
                    None => 0,
                })
                .collect();
            Ok((encode_png16(path, width, height, raw)?, lost))
        }
        _ => Err(FormatError::Invalid {
            path: path.to_path_buf(),
            message: "unknown depth format; use .pfm or .npy (metres) or .png (16-bit \
                      millimetres)"
                .into(),
        }),
    }
}

/// Marks unknown the pixels whose disparity differs from one of its 8 neighbours' by more than
/// `max_jump` px: at a depth edge a network blends the two sides, and such pixels land between
/// the surfaces ("flying pixels"). An unknown neighbour does not count. Returns how many were
/// dropped.
pub fn drop_jumps(
    depth: &mut [Option<f64>],
    disparity: &[f32],
    width: usize,
    max_jump: f32,
) -> usize {
    if width == 0 || disparity.is_empty() {
        return 0;
    }
    let height = disparity.len() / width;
    let mut drop = vec![false; disparity.len()];
    for y in 0..height {
        for x in 0..width {
            let d = disparity[y * width + x];
            if !d.is_finite() {
                continue;
            }
            'neighbours: for ny in y.saturating_sub(1)..(y + 2).min(height) {
                for nx in x.saturating_sub(1)..(x + 2).min(width) {
                    let n = disparity[ny * width + nx];
                    if n.is_finite() && (n - d).abs() > max_jump {
                        drop[y * width + x] = true;
                        break 'neighbours;
                    }
                }
            }
        }
    }
    let mut dropped = 0;
    for (z, gone) in depth.iter_mut().zip(drop) {
        if gone && z.is_some() {
            *z = None;
            dropped += 1;
        }
    }
    dropped
}

/// A point with its colour.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Point {
    pub xyz: [f32; 3],
    pub rgb: [u8; 3],
}

/// The points of every pixel with a depth, row by row; `rgb` is the left image, row-major RGB,
/// the disparity's size.
pub fn points(rig: &Rig, width: usize, depth: &[Option<f64>], rgb: &[u8]) -> Vec<Point> {
    assert_eq!(
        rgb.len(),
        depth.len() * 3,
        "the colours must cover the depth map"
    );
    depth
        .iter()
        .enumerate()
        .filter_map(|(i, z)| {
            let z = (*z)?;
            let p = rig.point((i % width) as f64, (i / width) as f64, z);
            Some(Point {
                xyz: p.map(|v| v as f32),
                rgb: [rgb[3 * i], rgb[3 * i + 1], rgb[3 * i + 2]],
            })
        })
        .collect()
}

/// A binary little-endian PLY file of the points: `float x, y, z` (metres, the left camera's
/// frame: x right, y down, z forward) and `uchar red, green, blue`, 15 bytes a vertex.
pub fn encode_ply(points: &[Point], comment: &str) -> Vec<u8> {
    let comment: String = comment
        .chars()
        .map(|c| if c.is_control() { ' ' } else { c })
        .collect();
    let header = format!(
        "ply\nformat binary_little_endian 1.0\ncomment {comment}\nelement vertex {}\n\
         property float x\nproperty float y\nproperty float z\n\
         property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n",
        points.len()
    );
    let mut out = Vec::with_capacity(header.len() + points.len() * 15);
    out.extend_from_slice(header.as_bytes());
    for p in points {
        for v in p.xyz {
            out.extend_from_slice(&v.to_le_bytes());
        }
        out.extend_from_slice(&p.rgb);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rig() -> Rig {
        Rig {
            fx: 100.0,
            fy: 100.0,
            cx: 1.0,
            cy: 0.0,
            baseline: 0.5,
            doffs: 0.0,
            size: None,
        }
    }

    #[test]
    fn a_plane_by_hand() {
        // 3x2 pixels at 10 px: Z = 100 * 0.5 / 10 = 5 m everywhere, one pixel unknown
        let d = [10.0, 10.0, 10.0, 10.0, f32::INFINITY, 0.5];
        let z = depth_map(&rig(), &d, DepthRange::default());
        assert_eq!(z, [Some(5.0), Some(5.0), Some(5.0), Some(5.0), None, None]);
        let rgb: Vec<u8> = (0..18).collect();
        let p = points(&rig(), 3, &z, &rgb);
        assert_eq!(p.len(), 4);
        // pixel (0, 1): X = (0 - 1) * 5 / 100, Y = 1 * 5 / 100
        assert_eq!(p[3].xyz, [-0.05, 0.05, 5.0]);
        assert_eq!(p[3].rgb, [9, 10, 11]);
        let far = DepthRange {
            max_depth: 4.0,
            ..DepthRange::default()
        };
        assert!(depth_map(&rig(), &d, far).iter().all(Option::is_none));
    }

    #[test]
    fn jumps_drop_both_sides_of_an_edge() {
        // a 4x3 map with a 10 px step between columns 1 and 2, and one unknown pixel
        let d = [
            5.0,
            5.0,
            15.0,
            15.0, //
            5.0,
            5.2,
            15.0,
            f32::INFINITY, //
            5.0,
            5.0,
            5.5,
            5.0,
        ];
        let mut z: Vec<Option<f64>> = d.iter().map(|v| v.is_finite().then_some(1.0)).collect();
        let dropped = drop_jumps(&mut z, &d, 4, 1.0);
        // an empty map (a zero-width file) drops nothing and does not divide by its width
        assert_eq!(drop_jumps(&mut [], &[], 0, 1.0), 0);
        assert_eq!(drop_jumps(&mut [Some(1.0)], &[1.0], 0, 1.0), 0);
        let kept: Vec<bool> = z.iter().map(Option::is_some).collect();
        assert_eq!(
            kept,
            [
                true, false, false, true, // 15 beside 15 and an unknown pixel: kept
                true, false, false, false, //
                true, false, false, false, // each touches a 15
            ]
        );
        assert_eq!(dropped, 7);
    }

    #[test]
    fn ply_layout() {
        let p = [Point {
            xyz: [1.0, -2.0, 3.5],
            rgb: [1, 2, 3],
        }];
        let bytes = encode_ply(&p, "from\nx");
        let text = String::from_utf8_lossy(&bytes);
        let end = text.find("end_header\n").unwrap() + "end_header\n".len();
        assert!(text.starts_with("ply\nformat binary_little_endian 1.0\ncomment from x\n"));
        assert!(text.contains("element vertex 1\n"));
        assert_eq!(bytes.len(), end + 15);
        assert_eq!(&bytes[end..end + 4], &1.0f32.to_le_bytes());
        assert_eq!(&bytes[end + 8..end + 12], &3.5f32.to_le_bytes());
        assert_eq!(&bytes[end + 12..], &[1, 2, 3]);
    }

    /// Which pixels of a `w`-wide map `drop_jumps` keeps.
    fn kept_after_jumps(d: &[f32], w: usize, max_jump: f32) -> Vec<bool> {
        let mut z = vec![Some(1.0); d.len()];
        drop_jumps(&mut z, d, w, max_jump);
        z.iter().map(Option::is_some).collect()
    }

    #[test]
    fn jumps_are_found_in_every_direction_and_not_at_the_threshold() {
        // a step between rows (a horizontal edge), 3 wide and 4 high
        let rows = [5.0, 5.0, 5.0, 5.0, 5.0, 5.0, 9.0, 9.0, 9.0, 9.0, 9.0, 9.0];
        let kept = kept_after_jumps(&rows, 3, 1.0);
        assert_eq!(
            kept,
            [true, true, true, false, false, false, false, false, false, true, true, true]
        );
        // one far pixel in a corner, then in the opposite corner: only its 8-neighbourhood
        // goes, whichever side of it they lie (above, below, left, right, diagonal)
        for corner in [0usize, 8] {
            let mut d = [5.0f32; 9];
            d[corner] = 20.0;
            let kept = kept_after_jumps(&d, 3, 1.0);
            let (cx, cy) = (corner % 3, corner / 3);
            for (i, k) in kept.iter().enumerate() {
                let near = (i % 3).abs_diff(cx) <= 1 && (i / 3).abs_diff(cy) <= 1;
                assert_eq!(*k, !near, "pixel {i} with the far pixel at {corner}");
            }
        }
        // a difference of exactly max_jump is not a jump; the next float above is
        assert!(kept_after_jumps(&[5.0, 6.0], 2, 1.0).iter().all(|k| *k));
        let just_over = [5.0, f32::from_bits(6.0f32.to_bits() + 1)];
        assert!(just_over[1] - just_over[0] > 1.0);
        assert!(kept_after_jumps(&just_over, 2, 1.0).iter().all(|k| !*k));
    }

    #[test]
    fn depth_limits_keep_their_own_value() {
        // Z = 100 * 0.5 / 10 = 5 m: a far limit of exactly 5 m keeps it
        let at = DepthRange {
            max_depth: 5.0,
            ..DepthRange::default()
        };
        assert_eq!(depth_map(&rig(), &[10.0], at), [Some(5.0)]);
        // d exactly at the minimum disparity is kept: Z = 100 * 0.5 / 1
        assert_eq!(
            depth_map(&rig(), &[1.0, 0.999], DepthRange::default()),
            [Some(50.0), None]
        );
    }

    #[test]
    fn points_of_an_anisotropic_camera() {
        // fx 100, fy 50, principal point (1, 0.5): a 2x2 map at Z = 5 m
        let r = Rig {
            fy: 50.0,
            cy: 0.5,
            ..rig()
        };
        let z = [Some(5.0); 4];
        let rgb: Vec<u8> = (0..12).collect();
        let p = points(&r, 2, &z, &rgb);
        // pixel (1, 0): X = 0, Y = (0 - 0.5) 5 / 50; pixel (0, 1): X = -5 / 100, Y = 0.5 * 5 / 50
        assert_eq!(p[1].xyz, [0.0, -0.05, 5.0]);
        assert_eq!(p[2].xyz, [-0.05, 0.05, 5.0]);
        assert_eq!(p[2].rgb, [6, 7, 8]);
    }

    #[test]
    fn depth_files_hold_metres_or_millimetres() {
        let dir = tempfile::tempdir().unwrap();
        // 3 wide and 2 high, so that a width and a height swapped show; 1 mm and 65.535 m are
        // the PNG's own ends
        let depth = [
            Some(1.25),
            None,
            Some(70.0),
            Some(0.0004),
            Some(0.001),
            Some(65.535),
        ];
        for name in ["d.pfm", "d.npy"] {
            let path = dir.path().join(name);
            let (bytes, lost) = encode_depth(&path, 3, 2, &depth).unwrap();
            assert_eq!(lost, 0);
            std::fs::write(&path, bytes).unwrap();
            let back = phasor_eval::formats::read_disparity(&path).unwrap();
            assert_eq!((back.width, back.height), (3, 2), "{name}");
            let want = [1.25, f32::INFINITY, 70.0, 0.0004, 0.001, 65.535];
            assert_eq!(back.data, want, "{name}");
        }
        let path = dir.path().join("d.png");
        let (bytes, lost) = encode_depth(&path, 3, 2, &depth).unwrap();
        assert_eq!(lost, 2, "70 m and 0.4 mm do not fit in 1..65535 mm");
        std::fs::write(&path, &bytes).unwrap();
        let img = phasor_eval::formats::open_image(&path)
            .unwrap()
            .into_luma16();
        assert_eq!(img.dimensions(), (3, 2));
        assert_eq!(img.into_raw(), [1250, 0, 0, 0, 1, 65535]);
        let e = encode_depth(Path::new("d.tiff"), 3, 2, &depth).unwrap_err();
        assert!(
            e.to_string().starts_with("d.tiff: unknown depth format"),
            "{e}"
        );
    }
}
