//! KITTI's calibrations: `calib_cam_to_cam.txt` (raw data and the 2012/2015 stereo benchmarks)
//! with `P_rect_00` .. `P_rect_03` and `S_rect_0N` (the rectified size), and the odometry
//! benchmark's `calib.txt` with `P0` .. `P3`. Lines are `key: numbers`; translations are in
//! metres. The colour pair (cameras 2 and 3, the benchmarks' `image_2`/`image_3`) is used where
//! the file has it, else the grey pair (0 and 1).

use super::{from_projections, key_values, numbers, side, OtherLines};
use crate::{GeometryError, Rig};

pub(super) fn is_projection_key(key: &str) -> bool {
    matches!(
        key,
        "P_rect_00" | "P_rect_01" | "P_rect_02" | "P_rect_03" | "P0" | "P1" | "P2" | "P3"
    )
}

pub(super) fn parse(source: &str, text: &str) -> Result<Rig, GeometryError> {
    let fields = key_values(source, text, ':', OtherLines::Skip)?;
    let pairs = [
        ("P_rect_02", "P_rect_03", "S_rect_02"),
        ("P_rect_00", "P_rect_01", "S_rect_00"),
        ("P2", "P3", ""),
        ("P0", "P1", ""),
    ];
    let Some((left, right, size_key)) = pairs
        .iter()
        .find(|(l, r, _)| fields.contains_key(l) || fields.contains_key(r))
    else {
        return Err(GeometryError::field(
            source,
            "P_rect_02",
            "missing (and no P_rect_00, P2 or P0)",
        ));
    };
    let matrix = |key: &str| -> Result<Vec<f64>, GeometryError> {
        let (_, text) = fields.get(key).ok_or_else(|| {
            GeometryError::field(
                source,
                key,
                "missing: the pair needs both cameras' projections",
            )
        })?;
        numbers(source, key, text, 12)
    };
    let (pl, pr) = (matrix(left)?, matrix(right)?);
    let mut rig = from_projections(source, (left, &pl), (right, &pr), 1.0)?;
    if let Some((_, text)) = fields.get(size_key) {
        let s = numbers(source, size_key, text, 2)?;
        rig.size = Some((side(source, size_key, s[0])?, side(source, size_key, s[1])?));
    }
    Ok(rig)
}

#[cfg(test)]
mod tests {
    use super::*;

    // the rectified part of a calib_cam_to_cam.txt, in the benchmark's layout
    const CAM_TO_CAM: &str = "calib_time: 09-Jan-2012 13:57:47
corner_dist: 9.950000e-02
S_rect_02: 1.242000e+03 3.750000e+02
R_rect_02: 1 0 0 0 1 0 0 0 1
P_rect_02: 7.215377e+02 0.000000e+00 6.095593e+02 4.485728e+01 0.000000e+00 7.215377e+02 1.728540e+02 2.163791e-01 0.000000e+00 0.000000e+00 1.000000e+00 2.745884e-03
S_rect_03: 1.242000e+03 3.750000e+02
P_rect_03: 7.215377e+02 0.000000e+00 6.095593e+02 -3.395242e+02 0.000000e+00 7.215377e+02 1.728540e+02 2.199936e+00 0.000000e+00 0.000000e+00 1.000000e+00 2.729905e-03
";

    #[test]
    fn reads_the_colour_pair() {
        let r = parse("calib_cam_to_cam.txt", CAM_TO_CAM).unwrap();
        assert_eq!(r.fx, 721.5377);
        assert_eq!((r.cx, r.cy), (609.5593, 172.854));
        // (44.85728 + 339.5242) / 721.5377 m
        assert!((r.baseline - 0.532_725).abs() < 1e-6, "{}", r.baseline);
        assert_eq!(r.doffs, 0.0);
        assert_eq!(r.size, Some((1242, 375)));
    }

    #[test]
    fn reads_the_odometry_layout() {
        let text = "P0: 718.856 0 607.1928 0 0 718.856 185.2157 0 0 0 1 0\n\
                    P1: 718.856 0 607.1928 -386.1448 0 718.856 185.2157 0 0 0 1 0\n\
                    Tr: 1 0 0 0 0 1 0 0 0 0 1 0\n";
        let r = parse("calib.txt", text).unwrap();
        assert!((r.baseline - 386.1448 / 718.856).abs() < 1e-12);
        assert_eq!(r.size, None);
    }

    #[test]
    fn bad_files_name_the_field() {
        let cases = [
            (
                CAM_TO_CAM.replace("P_rect_03", "Q_rect_03"),
                "calib_cam_to_cam.txt: P_rect_03: missing",
            ),
            (
                CAM_TO_CAM.replace("2.729905e-03", ""),
                "calib_cam_to_cam.txt: P_rect_03: expected 12 numbers, found 11",
            ),
            (
                CAM_TO_CAM.replace("-3.395242e+02", "3.395242e+O2"),
                "calib_cam_to_cam.txt: P_rect_03: `3.395242e+O2` is not a number",
            ),
            (
                CAM_TO_CAM.replace(
                    "6.095593e+02 -3.395242e+02 0.000000e+00 7.215377e+02 1.728540e+02",
                    "6.095593e+02 -3.395242e+02 0.000000e+00 7.215377e+02 1.928540e+02",
                ),
                "calib_cam_to_cam.txt: P_rect_03: its principal point's y",
            ),
            (
                CAM_TO_CAM.replace("S_rect_02: 1.242000e+03", "S_rect_02: 1.2425e+03"),
                "calib_cam_to_cam.txt: S_rect_02: an image side",
            ),
            (
                format!("{CAM_TO_CAM}P_rect_02: 1\n"),
                "calib_cam_to_cam.txt: P_rect_02: given twice",
            ),
            // a zero third row, and skew, which a rectified camera has not
            (
                CAM_TO_CAM.replace(
                    "2.199936e+00 0.000000e+00 0.000000e+00 1.000000e+00",
                    "2.199936e+00 0.000000e+00 0.000000e+00 0.000000e+00",
                ),
                "calib_cam_to_cam.txt: P_rect_03: its third row starts 0 0 0",
            ),
            (
                CAM_TO_CAM.replace(
                    "P_rect_02: 7.215377e+02 0.000000e+00",
                    "P_rect_02: 7.215377e+02 1.000000e-01",
                ),
                "calib_cam_to_cam.txt: P_rect_02: it has skew",
            ),
        ];
        for (text, want) in cases {
            let e = parse("calib_cam_to_cam.txt", &text)
                .unwrap_err()
                .to_string();
            assert!(e.starts_with(want), "{e}\n  wanted {want}");
        }
        // the baseline's sign: the right camera swapped with the left
        let swapped = CAM_TO_CAM.replace("4.485728e+01", "-7.0e+02");
        let e = parse("c.txt", &swapped)
            .map(|r| r.validated("c.txt"))
            .unwrap()
            .unwrap_err();
        assert!(e.to_string().contains("baseline must be positive"), "{e}");
    }
}
