//! Calibration files, each format read into one [`Rig`].
//!
//! | format | recognised by | lengths in |
//! |---|---|---|
//! | Middlebury `calib.txt` | a `cam0=` or `cam1=` line | millimetres |
//! | KITTI `calib_cam_to_cam.txt` (`P_rect_02`/`P_rect_03`), odometry `calib.txt` (`P2`/`P3`) | a `P_rect_0N:` or `PN:` line of numbers | metres |
//! | OpenCV FileStorage YAML or XML with `P1` and `P2` (or `Q`) from `stereoRectify` | `%YAML`, `<?xml`, `<opencv_storage>` or `!!opencv-matrix` | the calibration's own, stated by the caller |
//!
//! A file with the marks of two formats is refused, naming both and their lines ([`detect`]).
//!
//! The caller reads the files (so that size limits and special files are its policy) and hands
//! over their text with a name for the messages.

mod kitti;
mod middlebury;
mod opencv;

pub use opencv::{recorded_size, stereo_rig};

use std::collections::HashMap;

use crate::{GeometryError, Rig};

/// A length unit for calibrations that do not state theirs (OpenCV's).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LengthUnit {
    Metre,
    Centimetre,
    Millimetre,
}

impl LengthUnit {
    pub fn metres(self) -> f64 {
        match self {
            LengthUnit::Metre => 1.0,
            LengthUnit::Centimetre => 0.01,
            LengthUnit::Millimetre => 0.001,
        }
    }

    pub fn symbol(self) -> &'static str {
        match self {
            LengthUnit::Metre => "m",
            LengthUnit::Centimetre => "cm",
            LengthUnit::Millimetre => "mm",
        }
    }

    pub fn parse(text: &str) -> Option<LengthUnit> {
        match text {
            "m" => Some(LengthUnit::Metre),
            "cm" => Some(LengthUnit::Centimetre),
            "mm" => Some(LengthUnit::Millimetre),
            _ => None,
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    Middlebury,
    Kitti,
    OpenCv,
}

impl std::fmt::Display for Format {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Format::Middlebury => "Middlebury calib.txt",
            Format::Kitti => "KITTI calibration",
            Format::OpenCv => "OpenCV stereo calibration",
        })
    }
}

/// One calibration file's name (for messages) and text.
pub struct Source<'a> {
    pub name: &'a str,
    pub text: &'a str,
}

/// What a file's content says it is.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Detected {
    /// The marks of one family and of no other.
    Format(Format),
    /// No family's marks.
    Unknown,
    /// The marks of two families, each with the line (from 1) of its first mark, in file order:
    /// the file is read as neither, rather than guessed.
    Mixed([(Format, usize); 2]),
}

/// Which format a file's text is in, from its content. A family's marks: OpenCV FileStorage's
/// `%YAML` or `<?xml` header, `<opencv_storage>` or an `!!opencv-matrix` tag; Middlebury's
/// `cam0=` or `cam1=`; KITTI's projection keys (`P_rect_02:`, `P2:`) followed by numbers, which an
/// OpenCV YAML's `P2: !!opencv-matrix` is not. Comment lines (`#`) carry no marks.
pub fn detect(text: &str) -> Detected {
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    // the first line of each family's marks, in Format order: Middlebury, KITTI, OpenCV
    let mut first: [Option<usize>; 3] = [None; 3];
    for (n, line) in text.lines().map(str::trim).enumerate() {
        if line.starts_with('#') {
            continue;
        }
        let opencv = line.starts_with("%YAML")
            || line.starts_with("<?xml")
            || line.contains("<opencv_storage")
            || line.contains("!!opencv-matrix");
        let middlebury = line
            .split_once('=')
            .is_some_and(|(k, _)| matches!(k.trim(), "cam0" | "cam1"));
        let kitti = line.split_once(':').is_some_and(|(k, v)| {
            kitti::is_projection_key(k.trim())
                && v.trim_start()
                    .starts_with(|c: char| c.is_ascii_digit() || matches!(c, '-' | '+' | '.'))
        });
        for (i, marked) in [middlebury, kitti, opencv].into_iter().enumerate() {
            if marked && first[i].is_none() {
                first[i] = Some(n + 1);
            }
        }
    }
    let families = [Format::Middlebury, Format::Kitti, Format::OpenCv];
    let mut found: Vec<(Format, usize)> = families
        .into_iter()
        .zip(first)
        .filter_map(|(f, line)| line.map(|l| (f, l)))
        .collect();
    found.sort_by_key(|(_, line)| *line);
    match found.as_slice() {
        [] => Detected::Unknown,
        [(f, _)] => Detected::Format(*f),
        [a, b, ..] => Detected::Mixed([*a, *b]),
    }
}

/// Reads a calibration from one file, or from OpenCV's pair of files (`intrinsics.yml` and
/// `extrinsics.yml`, merged). `unit` is the unit of an OpenCV calibration's translation (the
/// square size's); the other formats state theirs, and giving one for them is an error.
pub fn parse(sources: &[Source], unit: Option<LengthUnit>) -> Result<(Rig, Format), GeometryError> {
    // a UTF-8 byte-order mark (Windows editors write one) is not part of the text
    let unmarked: Vec<Source> = sources
        .iter()
        .map(|s| Source {
            name: s.name,
            text: s.text.strip_prefix('\u{feff}').unwrap_or(s.text),
        })
        .collect();
    let sources = unmarked.as_slice();
    let Some(first) = sources.first() else {
        return Err(GeometryError::format(
            "--calib",
            "no calibration file given",
        ));
    };
    let formats: Vec<Format> = sources
        .iter()
        .map(|s| match detect(s.text) {
            Detected::Format(f) => Ok(f),
            Detected::Unknown => Err(GeometryError::format(
                s.name,
                "not a calibration this tool reads: expected Middlebury's calib.txt (a \
                 `cam0=` line), KITTI's calib_cam_to_cam.txt (`P_rect_02:`) or calib.txt \
                 (`P2:`), or an OpenCV YAML or XML file from stereoRectify (P1 and P2, or Q)",
            )),
            Detected::Mixed([(a, la), (b, lb)]) => Err(GeometryError::format(
                s.name,
                format!(
                    "has the marks of two formats, {a} (line {la}) and {b} (line {lb}): one \
                     file holds one format"
                ),
            )),
        })
        .collect::<Result<_, _>>()?;
    let format = formats[0];
    if sources.len() > 1 && formats.iter().any(|f| *f != Format::OpenCv) {
        let odd = sources
            .iter()
            .zip(&formats)
            .find(|(_, f)| **f != Format::OpenCv)
            .map(|(s, _)| s.name)
            .unwrap_or(first.name);
        return Err(GeometryError::format(
            odd,
            "several calibration files are merged only for OpenCV (intrinsics.yml and \
             extrinsics.yml); give one Middlebury or KITTI file",
        ));
    }
    if format != Format::OpenCv {
        if let Some(u) = unit {
            return Err(GeometryError::format(
                first.name,
                format!(
                    "--calib-unit {} applies to OpenCV calibrations only: a {format} states \
                     its unit ({})",
                    u.symbol(),
                    if format == Format::Middlebury {
                        "millimetres"
                    } else {
                        "metres"
                    }
                ),
            ));
        }
    }
    let rig = match format {
        Format::Middlebury => middlebury::parse(first.name, first.text)?,
        Format::Kitti => kitti::parse(first.name, first.text)?,
        Format::OpenCv => {
            let Some(unit) = unit else {
                return Err(GeometryError::format(
                    &names(sources),
                    "OpenCV calibrations carry no length unit: give --calib-unit m, cm or mm, \
                     the unit of the square size the rig was calibrated with",
                ));
            };
            opencv::parse(sources, unit)?
        }
    };
    Ok((rig.validated(&names(sources))?, format))
}

/// The files' names as messages give them: `intrinsics.yml + extrinsics.yml`.
pub(crate) fn names(sources: &[Source]) -> String {
    sources
        .iter()
        .map(|s| s.name)
        .collect::<Vec<_>>()
        .join(" + ")
}

/// A rig from plain numbers: focal length and principal point in pixels, baseline in metres.
/// Without a principal point the image centre is used (`(W - 1) / 2`, `(H - 1) / 2`).
pub fn from_numbers(
    focal: f64,
    baseline: f64,
    doffs: f64,
    principal: Option<(f64, f64)>,
    image: (usize, usize),
) -> Result<Rig, GeometryError> {
    let (cx, cy) =
        principal.unwrap_or(((image.0 as f64 - 1.0) / 2.0, (image.1 as f64 - 1.0) / 2.0));
    Rig {
        fx: focal,
        fy: focal,
        cx,
        cy,
        baseline,
        doffs,
        size: None,
    }
    .validated("--focal/--baseline")
}

/// How [`key_values`] treats a line without the separator.
pub(crate) enum OtherLines {
    /// Blank lines and `#` comments are skipped, any other such line is an error (Middlebury).
    Refuse,
    /// Every such line is skipped (KITTI's `calib_time: ...` has the separator, notes do not).
    Skip,
}

/// The `key SEP value` lines of a file, by key, with the line each came from; a key given twice
/// is refused naming both lines.
pub(crate) fn key_values<'t>(
    source: &str,
    text: &'t str,
    separator: char,
    other: OtherLines,
) -> Result<HashMap<&'t str, (usize, &'t str)>, GeometryError> {
    let mut fields = HashMap::new();
    for (i, line) in text.lines().enumerate() {
        let line = match other {
            OtherLines::Refuse => line.trim(),
            OtherLines::Skip => line,
        };
        if matches!(other, OtherLines::Refuse) && (line.is_empty() || line.starts_with('#')) {
            continue;
        }
        let Some((key, value)) = line.split_once(separator) else {
            match other {
                OtherLines::Skip => continue,
                OtherLines::Refuse => {
                    return Err(GeometryError::format(
                        &format!("{source}:{}", i + 1),
                        format!("expected `key{separator}value`, got `{line}`"),
                    ))
                }
            }
        };
        let key = key.trim();
        if let Some((first, _)) = fields.insert(key, (i + 1, value)) {
            return Err(GeometryError::field(
                source,
                key,
                format!("given twice (lines {first} and {})", i + 1),
            ));
        }
    }
    Ok(fields)
}

/// Parses one number of field `field`, naming the file and the field when it is not one.
pub(crate) fn number(source: &str, field: &str, text: &str) -> Result<f64, GeometryError> {
    let t = text.trim();
    let v: f64 = t
        .parse()
        .map_err(|_| GeometryError::field(source, field, format!("`{t}` is not a number")))?;
    if !v.is_finite() {
        return Err(GeometryError::field(
            source,
            field,
            format!("{t} is not finite"),
        ));
    }
    Ok(v)
}

/// Parses whitespace-separated numbers, expecting exactly `count`.
pub(crate) fn numbers(
    source: &str,
    field: &str,
    text: &str,
    count: usize,
) -> Result<Vec<f64>, GeometryError> {
    let values = text
        .split_whitespace()
        .map(|t| number(source, field, t))
        .collect::<Result<Vec<f64>, _>>()?;
    if values.len() != count {
        return Err(GeometryError::field(
            source,
            field,
            format!("expected {count} numbers, found {}", values.len()),
        ));
    }
    Ok(values)
}

/// An image side stored as a number: a whole number of pixels from 1 to [`phasor_io::MAX_SIDE`].
pub(crate) fn side(source: &str, field: &str, v: f64) -> Result<usize, GeometryError> {
    let max = phasor_io::MAX_SIDE;
    if v.fract() != 0.0 || !(1.0..=max as f64).contains(&v) {
        return Err(GeometryError::field(
            source,
            field,
            format!("an image side must be a whole number of pixels from 1 to {max}, got {v}"),
        ));
    }
    Ok(v as usize)
}

/// The rig of two rectified 3x4 projection matrices `P = K [I | t]` (row-major), the right one's
/// `P[0][3] = -fx * baseline` in `length` units: KITTI's and OpenCV's convention. The caller
/// names the fields `left` and `right` for messages.
pub(crate) fn from_projections(
    source: &str,
    (left_name, left): (&str, &[f64]),
    (right_name, right): (&str, &[f64]),
    metres_per_unit: f64,
) -> Result<Rig, GeometryError> {
    for (name, p) in [(left_name, left), (right_name, right)] {
        // a rectified camera: K = [fx 0 cx; 0 fy cy; 0 0 1] (the third row's translation may be
        // non-zero, as in KITTI's P_rect_02 against cam0)
        if p[8] != 0.0 || p[9] != 0.0 || p[10] != 1.0 {
            return Err(GeometryError::field(
                source,
                name,
                format!(
                    "its third row starts {} {} {}, where a camera's is 0 0 1",
                    p[8], p[9], p[10]
                ),
            ));
        }
        if p[1] != 0.0 || p[4] != 0.0 {
            return Err(GeometryError::field(
                source,
                name,
                format!(
                    "it has skew (P[0][1] = {}, P[1][0] = {}); a rectified camera has none",
                    p[1], p[4]
                ),
            ));
        }
    }
    let fx = left[0];
    if fx <= 0.0 {
        return Err(GeometryError::field(
            source,
            left_name,
            format!("the focal length P[0][0] must be positive, got {fx}"),
        ));
    }
    if (right[0] - fx).abs() > 1e-6 * fx || (right[5] - left[5]).abs() > 1e-6 * fx {
        return Err(GeometryError::field(
            source,
            right_name,
            format!(
                "its focal lengths ({}, {}) differ from {left_name}'s ({fx}, {}): not a \
                 rectified pair",
                right[0], right[5], left[5]
            ),
        ));
    }
    if (right[6] - left[6]).abs() > 1e-3 {
        return Err(GeometryError::field(
            source,
            right_name,
            format!(
                "its principal point's y ({}) differs from {left_name}'s ({}): not a rectified \
                 pair (rows would not match)",
                right[6], left[6]
            ),
        ));
    }
    let (tx, ty) = (right[3] - left[3], right[7] - left[7]);
    if ty.abs() > tx.abs() {
        return Err(GeometryError::field(
            source,
            right_name,
            "the cameras are one above the other (P[1][3] is the larger offset): a vertical rig; \
             rotate the pair by 90 degrees and calibrate it as a horizontal one",
        ));
    }
    Ok(Rig {
        fx,
        fy: left[5],
        cx: left[2],
        cy: left[6],
        baseline: -tx / fx * metres_per_unit,
        doffs: right[2] - left[2],
        size: None,
    })
}

#[cfg(test)]
mod properties;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn formats_are_recognised_by_content() {
        assert_eq!(
            detect("cam0=[1 0 0; 0 1 0; 0 0 1]\n"),
            Detected::Format(Format::Middlebury)
        );
        assert_eq!(
            detect("calib_time: x\nP_rect_02: 1 2\n"),
            Detected::Format(Format::Kitti)
        );
        assert_eq!(detect("P0: 1 2 3\n"), Detected::Format(Format::Kitti));
        assert_eq!(
            detect("%YAML:1.0\nM1: 3\n"),
            Detected::Format(Format::OpenCv)
        );
        assert_eq!(
            detect("<?xml version=\"1.0\"?>\n<opencv_storage>"),
            Detected::Format(Format::OpenCv)
        );
        assert_eq!(detect("focal 1000\n"), Detected::Unknown);
    }

    #[test]
    fn each_family_is_told_by_its_own_marks_and_two_are_not_guessed() {
        // an OpenCV YAML without its header: the tags mark it, and its `P2:` is not KITTI's
        let yaml = "P1: !!opencv-matrix\n   rows: 3\n   cols: 4\n   dt: d\n   data: [ 5.5e+02, 0., \
                    3.2e+02, 0., 0., 5.5e+02, 2.4e+02, 0., 0., 0., 1., 0. ]\nP2: !!opencv-matrix\n   \
                    rows: 3\n   cols: 4\n   dt: d\n   data: [ 5.5e+02, 0., 3.3e+02, -1815., 0., \
                    5.5e+02, 2.4e+02, 0., 0., 0., 1., 0. ]\n";
        assert_eq!(detect(yaml), Detected::Format(Format::OpenCv));
        let (rig, format) = parse(
            &[Source {
                name: "stereo.yml",
                text: yaml,
            }],
            Some(LengthUnit::Millimetre),
        )
        .unwrap();
        assert_eq!(format, Format::OpenCv);
        // -P2[0][3] / fx = 1815 / 550 = 3.3 mm
        assert!((rig.baseline - 0.0033).abs() < 1e-15, "{}", rig.baseline);
        // comments carry no marks
        assert_eq!(
            detect("# from stereo.yml, its !!opencv-matrix P2\nP2: 7 0 3 0 0 7 2 0 0 0 1 0\n"),
            Detected::Format(Format::Kitti)
        );
        let mixed = "cam0=[100 0 40; 0 100 30; 0 0 1]\ncam1=[100 0 40; 0 100 30; 0 0 1]\n\
                     baseline=50\nwidth=80\nheight=60\nP2: 100 0 40 0 0 100 30 0 0 0 1 0\n";
        assert_eq!(
            detect(mixed),
            Detected::Mixed([(Format::Middlebury, 1), (Format::Kitti, 6)])
        );
        let e = parse(
            &[Source {
                name: "calib.txt",
                text: mixed,
            }],
            None,
        )
        .unwrap_err();
        assert_eq!(
            e.to_string(),
            "calib.txt: has the marks of two formats, Middlebury calib.txt (line 1) and KITTI \
             calibration (line 6): one file holds one format"
        );
        // in file order, whichever family comes first
        assert_eq!(
            detect("P0: 1 0 0 0\n%YAML:1.0\n"),
            Detected::Mixed([(Format::Kitti, 1), (Format::OpenCv, 2)])
        );
        assert_eq!(
            detect("<?xml version=\"1.0\"?>\n<cam1=x>\ncam1=[1 0 0; 0 1 0; 0 0 1]\n"),
            Detected::Mixed([(Format::OpenCv, 1), (Format::Middlebury, 3)])
        );
    }

    #[test]
    fn a_byte_order_mark_is_not_part_of_the_text() {
        let text = "cam0=[100 0 40; 0 100 30; 0 0 1]\ncam1=[100 0 40; 0 100 30; 0 0 1]\nbaseline=50\nwidth=80\nheight=60\n";
        let marked = format!("\u{feff}{text}");
        let plain = parse(
            &[Source {
                name: "calib.txt",
                text,
            }],
            None,
        )
        .unwrap();
        let bom = parse(
            &[Source {
                name: "calib.txt",
                text: &marked,
            }],
            None,
        )
        .unwrap();
        assert_eq!(plain, bom);
        assert_eq!(bom.1, Format::Middlebury);
    }

    #[test]
    fn an_unknown_file_is_named() {
        let e = parse(
            &[Source {
                name: "x.txt",
                text: "hello",
            }],
            None,
        )
        .unwrap_err();
        assert!(e.to_string().starts_with("x.txt: not a calibration"), "{e}");
    }

    #[test]
    fn units_are_stated_once() {
        let mb = "cam0=[1000 0 10; 0 1000 10; 0 0 1]\nbaseline=100\n";
        let e = parse(
            &[Source {
                name: "calib.txt",
                text: mb,
            }],
            Some(LengthUnit::Metre),
        )
        .unwrap_err();
        assert!(e.to_string().contains("millimetres"), "{e}");
        let cv = "%YAML:1.0\nQ: !!opencv-matrix\n  rows: 4\n  cols: 4\n  dt: d\n  data: [1, 0, 0, \
                  -10, 0, 1, 0, -10, 0, 0, 0, 1000, 0, 0, 10, 0]\n";
        let e = parse(
            &[Source {
                name: "q.yml",
                text: cv,
            }],
            None,
        )
        .unwrap_err();
        assert!(e.to_string().contains("--calib-unit"), "{e}");
        let (rig, _) = parse(
            &[Source {
                name: "q.yml",
                text: cv,
            }],
            Some(LengthUnit::Centimetre),
        )
        .unwrap();
        // Q[3][2] = -1/Tx = 10: Tx = -0.1 cm
        assert!((rig.baseline - 0.001).abs() < 1e-15, "{}", rig.baseline);
    }

    #[test]
    fn two_files_only_for_opencv() {
        let mb = "cam0=[1000 0 10; 0 1000 10; 0 0 1]\nbaseline=100\n";
        let e = parse(
            &[
                Source {
                    name: "a.txt",
                    text: mb,
                },
                Source {
                    name: "b.txt",
                    text: mb,
                },
            ],
            None,
        )
        .unwrap_err();
        assert!(e.to_string().contains("only for OpenCV"), "{e}");
    }

    #[test]
    fn numbers_name_their_field() {
        let e = numbers("k.txt", "P_rect_02", "1 2 x", 3).unwrap_err();
        assert_eq!(e.to_string(), "k.txt: P_rect_02: `x` is not a number");
        let e = numbers("k.txt", "P_rect_02", "1 2", 3).unwrap_err();
        assert_eq!(
            e.to_string(),
            "k.txt: P_rect_02: expected 3 numbers, found 2"
        );
        assert!(number("k.txt", "f", "inf").is_err());
        assert!(side("k.txt", "width", 12.5).is_err());
    }

    #[test]
    fn projections_on_each_side_of_their_thresholds() {
        let left = [
            500.0, 0.0, 320.0, 0.0, 0.0, 510.0, 100.0, 0.0, 0.0, 0.0, 1.0, 0.0,
        ];
        let with = |i: usize, v: f64| {
            let mut right = left;
            right[3] = -50.0;
            right[i] = v;
            from_projections("p.txt", ("P2", &left), ("P3", &right), 1.0)
        };
        let rig = with(2, 330.0).unwrap();
        // fx from the left, fy its own, doffs the principal points' difference
        assert_eq!(
            (rig.fx, rig.fy, rig.cx, rig.cy),
            (500.0, 510.0, 320.0, 100.0)
        );
        assert_eq!((rig.baseline, rig.doffs), (0.1, 10.0));
        // rows: the principal points' y may differ by up to 1e-3 px (2^-10 in, 2^-9 out)
        assert!(with(6, 100.0 + 0.0009765625).is_ok());
        assert!(with(6, 100.0 - 0.0009765625).is_ok());
        let e = with(6, 100.0 + 0.001953125).unwrap_err().to_string();
        assert!(
            e.contains("principal point's y (100.001953125) differs from P2's (100)"),
            "{e}"
        );
        assert!(with(6, 100.0 - 0.001953125).is_err());
        // focal lengths: within 1e-6 of fx (2.5e-4 px of 500 in, 1e-3 out), for x and for y
        assert!(with(0, 500.000_25).is_ok());
        let e = with(0, 500.001).unwrap_err().to_string();
        assert!(
            e.contains("(500.001, 510) differ from P2's (500, 510)"),
            "{e}"
        );
        assert!(with(0, 499.999).is_err());
        assert!(with(5, 510.000_25).is_ok());
        assert!(with(5, 510.001).is_err());
        // a vertical offset as large as the horizontal one is still a horizontal rig; larger is not
        assert!(with(7, 50.0).is_ok());
        assert!(with(7, -50.0).is_ok());
        let e = with(7, 50.5).unwrap_err().to_string();
        assert!(e.contains("one above the other"), "{e}");
        // the focal length must be positive, in the left projection
        let mut flipped = left;
        flipped[0] = -500.0;
        assert!(from_projections("p.txt", ("P2", &flipped), ("P3", &flipped), 1.0).is_err());
    }
}
