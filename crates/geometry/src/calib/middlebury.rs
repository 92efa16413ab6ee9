//! Middlebury's `calib.txt` (2014 and later; also what `phasor synth` writes):
//!
//! ```text
//! cam0=[3997.684 0 1176.728; 0 3997.684 1011.728; 0 0 1]
//! cam1=[3997.684 0 1307.839; 0 3997.684 1011.728; 0 0 1]
//! doffs=131.111
//! baseline=193.001
//! width=2964
//! height=1988
//! ```
//!
//! The baseline is in millimetres and `doffs` is `cam1`'s cx minus `cam0`'s; other keys (ndisp,
//! isint, vmin, vmax, dyavg, dymax) are not needed for depth and are ignored.

use super::{key_values, number, side, OtherLines};
use crate::{GeometryError, Rig};

/// The 3x3 matrix `[a b c; d e f; g h i]`, row-major.
fn matrix(source: &str, field: &str, text: &str) -> Result<[f64; 9], GeometryError> {
    let inner = text
        .trim()
        .strip_prefix('[')
        .and_then(|t| t.strip_suffix(']'))
        .ok_or_else(|| {
            GeometryError::field(
                source,
                field,
                "expected a matrix `[fx 0 cx; 0 fy cy; 0 0 1]`",
            )
        })?;
    let rows: Vec<&str> = inner.split(';').collect();
    let mut m = [0.0; 9];
    let mut n = 0;
    for row in &rows {
        for t in row.split_whitespace() {
            if n < 9 {
                m[n] = number(source, field, t)?;
            }
            n += 1;
        }
    }
    if rows.len() != 3 || n != 9 {
        return Err(GeometryError::field(
            source,
            field,
            format!(
                "expected 3 rows of 3 numbers, found {} rows and {n} numbers",
                rows.len()
            ),
        ));
    }
    if m[1] != 0.0 || m[3] != 0.0 || m[6] != 0.0 || m[7] != 0.0 || m[8] != 1.0 {
        return Err(GeometryError::field(
            source,
            field,
            "not a camera matrix: expected `[fx 0 cx; 0 fy cy; 0 0 1]` (no skew)",
        ));
    }
    // before cam1 is compared with cam0: a tolerance scaled by a negative focal length is no
    // tolerance, and the message would say that equal numbers differ
    if m[0] <= 0.0 || m[4] <= 0.0 {
        return Err(GeometryError::field(
            source,
            field,
            format!(
                "the focal lengths must be positive, got fx {} and fy {} px",
                m[0], m[4]
            ),
        ));
    }
    Ok(m)
}

pub(super) fn parse(source: &str, text: &str) -> Result<Rig, GeometryError> {
    let fields = key_values(source, text, '=', OtherLines::Refuse)?;
    let get = |key: &str| fields.get(key).map(|(_, v)| *v);
    let required = |key: &str| get(key).ok_or_else(|| GeometryError::field(source, key, "missing"));
    let cam0 = matrix(source, "cam0", required("cam0")?)?;
    let cam1 = get("cam1").map(|t| matrix(source, "cam1", t)).transpose()?;
    let baseline_mm = number(source, "baseline", required("baseline")?)?;
    if let Some(c1) = &cam1 {
        if (c1[0] - cam0[0]).abs() > 1e-6 * cam0[0] || (c1[5] - cam0[5]).abs() > 1e-3 {
            return Err(GeometryError::field(
                source,
                "cam1",
                format!(
                    "its focal length or principal point's y ({}, {}) differs from cam0's \
                     ({}, {}): not a rectified pair",
                    c1[0], c1[5], cam0[0], cam0[5]
                ),
            ));
        }
    }
    let doffs = match (get("doffs"), &cam1) {
        (Some(t), _) => number(source, "doffs", t)?,
        (None, Some(c1)) => c1[2] - cam0[2],
        (None, None) => 0.0,
    };
    let size = match (get("width"), get("height")) {
        (Some(w), Some(h)) => Some((
            side(source, "width", number(source, "width", w)?)?,
            side(source, "height", number(source, "height", h)?)?,
        )),
        (None, None) => None,
        (Some(_), None) => {
            return Err(GeometryError::field(
                source,
                "height",
                "missing (width is given)",
            ))
        }
        (None, Some(_)) => {
            return Err(GeometryError::field(
                source,
                "width",
                "missing (height is given)",
            ))
        }
    };
    Ok(Rig {
        fx: cam0[0],
        fy: cam0[4],
        cx: cam0[2],
        cy: cam0[5],
        baseline: baseline_mm / 1000.0,
        doffs,
        size,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    // a file in the layout of Middlebury 2014's, every key present
    const ADIRONDACK: &str = "cam0=[4161.221 0 1445.577; 0 4161.221 984.686; 0 0 1]
cam1=[4161.221 0 1654.636; 0 4161.221 984.686; 0 0 1]
doffs=209.059
baseline=176.252
width=2880
height=1988
ndisp=280
isint=0
vmin=27
vmax=260
dyavg=0.000
dymax=0.000
";

    #[test]
    fn reads_a_2014_file() {
        let r = parse("calib.txt", ADIRONDACK).unwrap();
        assert_eq!(
            (r.fx, r.fy, r.cx, r.cy),
            (4161.221, 4161.221, 1445.577, 984.686)
        );
        assert!((r.baseline - 0.176252).abs() < 1e-15, "{}", r.baseline);
        assert_eq!(r.doffs, 209.059);
        assert_eq!(r.size, Some((2880, 1988)));
    }

    #[test]
    fn doffs_defaults_to_the_principal_points_offset() {
        let text = ADIRONDACK.replace("doffs=209.059\n", "");
        let r = parse("calib.txt", &text).unwrap();
        assert!((r.doffs - 209.059).abs() < 1e-9, "{}", r.doffs);
    }

    #[test]
    fn bad_files_name_the_field() {
        let cases = [
            (
                ADIRONDACK.replace("baseline=176.252\n", ""),
                "calib.txt: baseline: missing",
            ),
            (
                ADIRONDACK.replace("4161.221 0 1445.577", "4161.221 0"),
                "calib.txt: cam0: expected 3 rows of 3 numbers",
            ),
            (
                ADIRONDACK.replace("baseline=176.252", "baseline=17x"),
                "calib.txt: baseline: `17x` is not a number",
            ),
            (
                ADIRONDACK.replace("cam1=[4161.221", "cam1=[4000"),
                "calib.txt: cam1: its focal length",
            ),
            (
                ADIRONDACK.replace("height=1988\n", ""),
                "calib.txt: height: missing (width is given)",
            ),
            (
                format!("{ADIRONDACK}baseline=1\n"),
                "calib.txt: baseline: given twice (lines 4 and 13)",
            ),
            (
                ADIRONDACK.replace("ndisp=280", "ndisp 280"),
                "calib.txt:7: expected `key=value`",
            ),
            (
                ADIRONDACK.replace(
                    "0 4161.221 984.686; 0 0 1]\ncam1",
                    "0 4161.221 984.686; 0 1 1]\ncam1",
                ),
                "calib.txt: cam0: not a camera matrix",
            ),
            // both cameras' focal lengths negative and equal: refused as negative, not as
            // different
            (
                ADIRONDACK.replace("[4161.221 0", "[-4161.221 0"),
                "calib.txt: cam0: the focal lengths must be positive, got fx -4161.221 and fy \
                 4161.221 px",
            ),
            (
                ADIRONDACK.replace("0 4161.221 984.686", "0 -4161.221 984.686"),
                "calib.txt: cam0: the focal lengths must be positive, got fx 4161.221 and fy \
                 -4161.221 px",
            ),
            (
                ADIRONDACK.replace("cam1=[4161.221 0", "cam1=[0 0"),
                "calib.txt: cam1: the focal lengths must be positive, got fx 0 and fy",
            ),
            (
                ADIRONDACK.replace(
                    "0 4161.221 984.686; 0 0 1]\ncam1",
                    "0 0 984.686; 0 0 1]\ncam1",
                ),
                "calib.txt: cam0: the focal lengths must be positive, got fx 4161.221 and fy 0 px",
            ),
        ];
        for (text, want) in cases {
            let e = parse("calib.txt", &text).unwrap_err().to_string();
            assert!(e.starts_with(want), "{e}\n  wanted {want}");
        }
    }

    #[test]
    fn a_focal_length_below_one_pixel_is_still_a_camera() {
        // positive is the rule, not "a plausible size": 0.5 px reads (a thumbnail's rescaled
        // calibration may hold such numbers), and the rig keeps it
        let text = ADIRONDACK.replace("4161.221", "0.5");
        let r = parse("calib.txt", &text).unwrap();
        assert_eq!((r.fx, r.fy), (0.5, 0.5));
    }

    #[test]
    fn cam1_on_each_side_of_its_thresholds() {
        let cam1 = |fx: &str, cy: &str| {
            let text = ADIRONDACK.replace(
                "cam1=[4161.221 0 1654.636; 0 4161.221 984.686",
                &format!("cam1=[{fx} 0 1654.636; 0 {fx} {cy}"),
            );
            parse("calib.txt", &text)
        };
        // the focal lengths within 1e-6 of cam0's (4.2e-3 px here), the rows within 1e-3 px
        assert!(cam1("4161.225", "984.686").is_ok());
        assert!(cam1("4161.217", "984.686").is_ok());
        assert!(cam1("4161.2255", "984.686").is_err());
        assert!(cam1("4161.221", "984.6869").is_ok());
        assert!(cam1("4161.221", "984.6851").is_ok());
        let e = cam1("4161.221", "984.6875").unwrap_err().to_string();
        assert!(
            e.contains("(4161.221, 984.6875) differs from cam0's (4161.221, 984.686)"),
            "{e}"
        );
        assert!(cam1("4161.221", "984.6845").is_err());
    }
}
