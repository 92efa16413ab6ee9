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

    // calib_cam_to_cam.txt in the layout KITTI ships (raw data; the rectified values are
    // 2011_09_26's): all four cameras, grey pair first, each with the unrectified K, D, R, T
    // that the parser must skip and its rectified S, R and P
    const FULL_CAM_TO_CAM: &str = "calib_time: 09-Jan-2012 13:57:47
corner_dist: 9.950000e-02
S_00: 1.392000e+03 5.120000e+02
K_00: 9.842439e+02 0.000000e+00 6.900000e+02 0.000000e+00 9.808141e+02 2.331966e+02 0.000000e+00 0.000000e+00 1.000000e+00
D_00: -3.728755e-01 2.037299e-01 2.219027e-03 1.383707e-03 -7.233722e-02
R_00: 1.000000e+00 0.000000e+00 0.000000e+00 0.000000e+00 1.000000e+00 0.000000e+00 0.000000e+00 0.000000e+00 1.000000e+00
T_00: 2.573699e-16 -1.059758e-16 1.614870e-16
S_rect_00: 1.242000e+03 3.750000e+02
R_rect_00: 9.999239e-01 9.837760e-03 -7.445048e-03 -9.869795e-03 9.999421e-01 -4.278459e-03 7.402527e-03 4.351614e-03 9.999631e-01
P_rect_00: 7.215377e+02 0.000000e+00 6.095593e+02 0.000000e+00 0.000000e+00 7.215377e+02 1.728540e+02 0.000000e+00 0.000000e+00 0.000000e+00 1.000000e+00 0.000000e+00
S_01: 1.392000e+03 5.120000e+02
K_01: 9.895267e+02 0.000000e+00 7.020000e+02 0.000000e+00 9.878386e+02 2.455590e+02 0.000000e+00 0.000000e+00 1.000000e+00
D_01: -3.644661e-01 1.790019e-01 1.148107e-03 -6.298563e-04 -5.314062e-02
R_01: 9.993513e-01 1.860866e-02 -3.083487e-02 -1.887662e-02 9.997863e-01 -8.421873e-03 3.067156e-02 8.998467e-03 9.994890e-01
T_01: -5.370000e-01 4.822061e-03 -1.252488e-02
S_rect_01: 1.242000e+03 3.750000e+02
R_rect_01: 9.996878e-01 -8.976826e-03 2.331651e-02 8.876121e-03 9.999508e-01 4.418952e-03 -2.335503e-02 -4.210612e-03 9.997184e-01
P_rect_01: 7.215377e+02 0.000000e+00 6.095593e+02 -3.875744e+02 0.000000e+00 7.215377e+02 1.728540e+02 0.000000e+00 0.000000e+00 0.000000e+00 1.000000e+00 0.000000e+00
S_02: 1.392000e+03 5.120000e+02
K_02: 9.597910e+02 0.000000e+00 6.960217e+02 0.000000e+00 9.569251e+02 2.241806e+02 0.000000e+00 0.000000e+00 1.000000e+00
D_02: -3.691481e-01 1.968681e-01 1.353473e-03 5.677587e-04 -6.770705e-02
R_02: 9.999758e-01 -5.267463e-03 -4.552439e-03 5.251945e-03 9.999804e-01 -3.413835e-03 4.570332e-03 3.389843e-03 9.999838e-01
T_02: 5.956621e-02 2.900141e-04 2.577209e-03
S_rect_02: 1.242000e+03 3.750000e+02
R_rect_02: 9.998817e-01 1.511453e-02 -2.841595e-03 -1.511724e-02 9.998853e-01 -9.338510e-04 2.827154e-03 9.766976e-04 9.999955e-01
P_rect_02: 7.215377e+02 0.000000e+00 6.095593e+02 4.485728e+01 0.000000e+00 7.215377e+02 1.728540e+02 2.163791e-01 0.000000e+00 0.000000e+00 1.000000e+00 2.745884e-03
S_03: 1.392000e+03 5.120000e+02
K_03: 9.037596e+02 0.000000e+00 6.957519e+02 0.000000e+00 9.019653e+02 2.242509e+02 0.000000e+00 0.000000e+00 1.000000e+00
D_03: -3.639558e-01 1.788651e-01 6.029694e-04 -3.922424e-04 -5.382460e-02
R_03: 9.995599e-01 1.699522e-02 -2.431313e-02 -1.704422e-02 9.998531e-01 -1.809756e-03 2.427880e-02 2.223358e-03 9.997028e-01
T_03: -4.731050e-01 5.551470e-03 -5.250882e-03
S_rect_03: 1.242000e+03 3.750000e+02
R_rect_03: 9.998321e-01 -7.193136e-03 1.685599e-02 7.232804e-03 9.999712e-01 -2.293585e-03 -1.683901e-02 2.415116e-03 9.998553e-01
P_rect_03: 7.215377e+02 0.000000e+00 6.095593e+02 -3.395242e+02 0.000000e+00 7.215377e+02 1.728540e+02 2.199936e+00 0.000000e+00 0.000000e+00 1.000000e+00 2.729905e-03
";

    #[test]
    fn a_file_with_all_four_cameras_gives_the_colour_pair() {
        let r = parse("calib_cam_to_cam.txt", FULL_CAM_TO_CAM).unwrap();
        // cameras 2 and 3: (44.85728 + 339.5242) / 721.5377 m, not the grey pair's 387.5744
        assert!((r.baseline - 0.532_725).abs() < 1e-6, "{}", r.baseline);
        assert_eq!(r.size, Some((1242, 375)));
        assert_eq!(
            (r.fx, r.fy, r.cx, r.cy),
            (721.5377, 721.5377, 609.5593, 172.854)
        );
        // the file without the lines `drop` picks
        let without = |drop: &dyn Fn(&str) -> bool| -> String {
            FULL_CAM_TO_CAM
                .lines()
                .filter(|l| !drop(l))
                .map(|l| format!("{l}\n"))
                .collect()
        };
        // without the colour pair, the grey one: 387.5744 / 721.5377 m
        let grey = without(&|l| l.contains("_02:") || l.contains("_03:"));
        let r = parse("calib_cam_to_cam.txt", &grey).unwrap();
        assert!(
            (r.baseline - 387.5744 / 721.5377).abs() < 1e-12,
            "{}",
            r.baseline
        );
        // one camera of the colour pair alone is a broken file, not a reason to use the grey pair
        let half = without(&|l| l.starts_with("P_rect_03"));
        let e = parse("calib_cam_to_cam.txt", &half)
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with("calib_cam_to_cam.txt: P_rect_03: missing"),
            "{e}"
        );
    }

    #[test]
    fn the_odometry_file_with_four_cameras_gives_the_colour_pair() {
        // sequence 00's calib.txt: P2 and P3 carry the colour cameras' offsets from camera 0
        let text = "P0: 7.188560000000e+02 0.000000000000e+00 6.071928000000e+02 0.000000000000e+00 0.000000000000e+00 7.188560000000e+02 1.852157000000e+02 0.000000000000e+00 0.000000000000e+00 0.000000000000e+00 1.000000000000e+00 0.000000000000e+00
P1: 7.188560000000e+02 0.000000000000e+00 6.071928000000e+02 -3.861448000000e+02 0.000000000000e+00 7.188560000000e+02 1.852157000000e+02 0.000000000000e+00 0.000000000000e+00 0.000000000000e+00 1.000000000000e+00 0.000000000000e+00
P2: 7.188560000000e+02 0.000000000000e+00 6.071928000000e+02 4.538225000000e+01 0.000000000000e+00 7.188560000000e+02 1.852157000000e+02 -1.130887000000e-01 0.000000000000e+00 0.000000000000e+00 1.000000000000e+00 3.779761000000e-03
P3: 7.188560000000e+02 0.000000000000e+00 6.071928000000e+02 -3.372877000000e+02 0.000000000000e+00 7.188560000000e+02 1.852157000000e+02 2.369057000000e+00 0.000000000000e+00 0.000000000000e+00 1.000000000000e+00 4.915215000000e-03
Tr: 4.276802385584e-04 -9.999672484946e-01 -8.084491683471e-03 -1.198459927713e-02 -7.210626507497e-03 8.081198471645e-03 -9.999413164504e-01 -5.403984729748e-02 9.999738645903e-01 4.859485810390e-04 -7.206933692422e-03 -2.921968648686e-01
";
        let r = parse("calib.txt", text).unwrap();
        let want = (45.38225 + 337.2877) / 718.856;
        assert!((r.baseline - want).abs() < 1e-12, "{} {want}", r.baseline);
        assert_eq!((r.cx, r.cy, r.doffs), (607.1928, 185.2157, 0.0));
    }
}
