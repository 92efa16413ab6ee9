//! OpenCV's FileStorage files, YAML (`%YAML:1.0`) or XML (`<opencv_storage>`), as
//! `stereoRectify`'s users save them: `P1` and `P2` (3x4), or `Q` (4x4), as `opencv-matrix`
//! nodes. `intrinsics.yml` (M1, D1, M2, D2) and `extrinsics.yml` (R, T, R1, R2, P1, P2, Q) may
//! be given together; their keys are merged. `image_width` and `image_height`, where present,
//! give the calibrated size.

use std::collections::HashMap;

use yaml_rust2::{Yaml, YamlLoader};

use super::{from_projections, numbers, side, LengthUnit, Source};
use crate::rectify::{check_rotation, rotation_matrix, Camera, Mat3, StereoRig};
use crate::{GeometryError, Rig};

#[derive(Debug)]
enum Value {
    Matrix {
        rows: usize,
        cols: usize,
        data: Vec<f64>,
    },
    Number(f64),
    Other,
}

/// Where each top-level key came from, and its value.
type Nodes = HashMap<String, (String, Value)>;

/// Refuses YAML aliases before anything is built: the loader copies an aliased node at each
/// use, so a kilobyte of nested aliases makes gigabytes ("billion laughs"). OpenCV never writes
/// them. One pass of the parser's events, which sees an alias as one event.
fn refuse_aliases(source: &str, body: &str) -> Result<(), GeometryError> {
    use yaml_rust2::parser::{Event, MarkedEventReceiver, Parser};
    use yaml_rust2::scanner::Marker;
    struct Aliases(Option<usize>);
    impl MarkedEventReceiver for Aliases {
        fn on_event(&mut self, ev: Event, mark: Marker) {
            if matches!(ev, Event::Alias(_)) && self.0.is_none() {
                self.0 = Some(mark.line());
            }
        }
    }
    let mut found = Aliases(None);
    Parser::new_from_str(body)
        .load(&mut found, true)
        .map_err(|e| GeometryError::format(source, format!("not valid YAML: {e}")))?;
    match found.0 {
        Some(_) => Err(GeometryError::format(
            source,
            "a YAML alias (`*name`): calibrations are read without anchors and aliases, which \
             OpenCV never writes",
        )),
        None => Ok(()),
    }
}

fn yaml_number(y: &Yaml) -> Option<f64> {
    match y {
        Yaml::Real(_) => y.as_f64(),
        Yaml::Integer(i) => Some(*i as f64),
        _ => None,
    }
}

fn yaml_matrix(source: &str, key: &str, node: &Yaml) -> Result<Value, GeometryError> {
    let size = |field: &str| -> Result<usize, GeometryError> {
        match &node[field] {
            Yaml::Integer(n) if (1..=16).contains(n) => Ok(*n as usize),
            _ => Err(GeometryError::field(
                source,
                key,
                format!("`{field}` must be a whole number from 1 to 16"),
            )),
        }
    };
    let (rows, cols) = (size("rows")?, size("cols")?);
    let Yaml::Array(items) = &node["data"] else {
        return Err(GeometryError::field(
            source,
            key,
            "`data` must be a list of numbers",
        ));
    };
    let data = items
        .iter()
        .map(|i| {
            yaml_number(i).filter(|v| v.is_finite()).ok_or_else(|| {
                GeometryError::field(source, key, format!("`data` holds {i:?}, not a number"))
            })
        })
        .collect::<Result<Vec<f64>, _>>()?;
    Ok(Value::Matrix { rows, cols, data })
}

fn read_yaml(source: &str, text: &str, nodes: &mut Nodes) -> Result<(), GeometryError> {
    // OpenCV writes `%YAML:1.0`, which no YAML 1.x parser accepts as a directive
    let body: String = text
        .lines()
        .filter(|l| !l.starts_with("%YAML"))
        .collect::<Vec<_>>()
        .join("\n");
    refuse_aliases(source, &body)?;
    let docs = YamlLoader::load_from_str(&body)
        .map_err(|e| GeometryError::format(source, format!("not valid YAML: {e}")))?;
    for doc in docs {
        let Yaml::Hash(map) = doc else {
            continue;
        };
        for (k, v) in map {
            let Some(key) = k.as_str() else { continue };
            let value = match &v {
                Yaml::Hash(_) if v["data"] != Yaml::BadValue => yaml_matrix(source, key, &v)?,
                _ => yaml_number(&v).map(Value::Number).unwrap_or(Value::Other),
            };
            insert(nodes, source, key, value)?;
        }
    }
    Ok(())
}

fn read_xml(source: &str, text: &str, nodes: &mut Nodes) -> Result<(), GeometryError> {
    let doc = roxmltree::Document::parse(text)
        .map_err(|e| GeometryError::format(source, format!("not valid XML: {e}")))?;
    let root = doc.root_element();
    if root.tag_name().name() != "opencv_storage" {
        return Err(GeometryError::format(
            source,
            format!(
                "the root element is <{}>, not <opencv_storage>",
                root.tag_name().name()
            ),
        ));
    }
    for node in root.children().filter(|n| n.is_element()) {
        let key = node.tag_name().name();
        let child = |name: &str| {
            node.children()
                .find(|c| c.is_element() && c.tag_name().name() == name)
                .map(|c| c.text().unwrap_or("").trim().to_string())
        };
        let value = if let Some(data) = child("data") {
            let size = |field: &str| -> Result<usize, GeometryError> {
                child(field)
                    .and_then(|t| t.parse::<usize>().ok())
                    .filter(|n| (1..=16).contains(n))
                    .ok_or_else(|| {
                        GeometryError::field(
                            source,
                            key,
                            format!("<{field}> must be a whole number from 1 to 16"),
                        )
                    })
            };
            let (rows, cols) = (size("rows")?, size("cols")?);
            let count = data.split_whitespace().count();
            Value::Matrix {
                rows,
                cols,
                data: numbers(source, key, &data, count)?,
            }
        } else {
            match node
                .text()
                .map(str::trim)
                .and_then(|t| t.parse::<f64>().ok())
            {
                Some(v) if node.children().all(|c| !c.is_element()) => Value::Number(v),
                _ => Value::Other,
            }
        };
        insert(nodes, source, key, value)?;
    }
    Ok(())
}

fn insert(nodes: &mut Nodes, source: &str, key: &str, value: Value) -> Result<(), GeometryError> {
    if let Some((first, _)) = nodes.get(key) {
        return Err(GeometryError::field(
            source,
            key,
            if first == source {
                "given twice".to_string()
            } else {
                format!("also given in {first}")
            },
        ));
    }
    nodes.insert(key.to_string(), (source.to_string(), value));
    Ok(())
}

/// The named matrix's data, which must be `rows` x `cols`.
fn matrix<'a>(
    nodes: &'a Nodes,
    key: &str,
    rows: usize,
    cols: usize,
) -> Result<Option<(&'a str, &'a [f64])>, GeometryError> {
    let Some((source, value)) = nodes.get(key) else {
        return Ok(None);
    };
    match value {
        Value::Matrix {
            rows: r,
            cols: c,
            data,
        } if (*r, *c) == (rows, cols) && data.len() == rows * cols => Ok(Some((source, data))),
        Value::Matrix {
            rows: r,
            cols: c,
            data,
        } => Err(GeometryError::field(
            source,
            key,
            format!(
                "expected a {rows}x{cols} matrix, found {r}x{c} with {} values",
                data.len()
            ),
        )),
        _ => Err(GeometryError::field(
            source,
            key,
            "expected an opencv-matrix",
        )),
    }
}

fn read_all(sources: &[Source]) -> Result<Nodes, GeometryError> {
    let mut nodes = Nodes::new();
    for s in sources {
        if s.text.trim_start().starts_with('<') {
            read_xml(s.name, s.text, &mut nodes)?;
        } else {
            read_yaml(s.name, s.text, &mut nodes)?;
        }
    }
    Ok(nodes)
}

/// A 1xN or Nx1 matrix's values.
fn vector<'a>(nodes: &'a Nodes, key: &str) -> Result<Option<(&'a str, &'a [f64])>, GeometryError> {
    match nodes.get(key) {
        None => Ok(None),
        Some((source, Value::Matrix { rows, cols, data }))
            if (*rows == 1 || *cols == 1) && data.len() == rows * cols =>
        {
            Ok(Some((source, data)))
        }
        Some((source, _)) => Err(GeometryError::field(
            source,
            key,
            "expected a 1xN or Nx1 opencv-matrix",
        )),
    }
}

fn mat3(data: &[f64]) -> Mat3 {
    [
        [data[0], data[1], data[2]],
        [data[3], data[4], data[5]],
        [data[6], data[7], data[8]],
    ]
}

/// The rig before rectification, from `stereoCalibrate`'s output as OpenCV's samples save it:
/// M1, D1, M2, D2 (intrinsics.yml) and R, T (extrinsics.yml). R may be a 3x3 matrix or a
/// rotation vector. Lengths stay in the file's unit: rectification does not need them.
pub fn stereo_rig(sources: &[Source]) -> Result<StereoRig, GeometryError> {
    let nodes = read_all(sources)?;
    let names = super::names(sources);
    let missing = |key: &str| {
        GeometryError::field(
            &names,
            key,
            "missing: rectification needs M1, D1, M2, D2, R and T",
        )
    };
    let mut cameras = Vec::new();
    for (m, d) in [("M1", "D1"), ("M2", "D2")] {
        let (source, k) = matrix(&nodes, m, 3, 3)?.ok_or_else(|| missing(m))?;
        let k = mat3(k);
        if k[1][0] != 0.0
            || k[2][0] != 0.0
            || k[2][1] != 0.0
            || k[2][2] != 1.0
            || k[0][0] <= 0.0
            || k[1][1] <= 0.0
        {
            return Err(GeometryError::field(
                source,
                m,
                "not a camera matrix [fx s cx; 0 fy cy; 0 0 1] with positive focal lengths",
            ));
        }
        let (dsource, coefficients) = vector(&nodes, d)?.unwrap_or((source, &[]));
        cameras.push(Camera::new(k, coefficients, dsource, d)?);
    }
    let r = match (matrix(&nodes, "R", 3, 3), vector(&nodes, "R")) {
        (Ok(Some((source, r))), _) => {
            let r = mat3(r);
            check_rotation(&r, source, "R")?;
            r
        }
        (_, Ok(Some((_, w)))) if w.len() == 3 => rotation_matrix([w[0], w[1], w[2]]),
        (Ok(None), _) => return Err(missing("R")),
        (Err(e), _) => return Err(e),
    };
    let (source, t) = vector(&nodes, "T")?.ok_or_else(|| missing("T"))?;
    if t.len() != 3 {
        return Err(GeometryError::field(
            source,
            "T",
            format!("expected 3 values, found {}", t.len()),
        ));
    }
    let right = cameras.pop().expect("two cameras");
    let left = cameras.pop().expect("two cameras");
    Ok(StereoRig {
        left,
        right,
        r,
        t: [t[0], t[1], t[2]],
    })
}

/// `image_width` and `image_height`, where the files record them: both or neither.
fn image_size(nodes: &Nodes, names: &str) -> Result<Option<(usize, usize)>, GeometryError> {
    let number = |key: &str| match nodes.get(key) {
        Some((source, Value::Number(v))) => Some(side(source, key, *v)),
        Some((source, _)) => Some(Err(GeometryError::field(source, key, "expected a number"))),
        None => None,
    };
    match (number("image_width"), number("image_height")) {
        (Some(w), Some(h)) => Ok(Some((w?, h?))),
        (None, None) => Ok(None),
        // half a size would be ignored, and the rig then applied to a resized pair unscaled
        (Some(_), None) | (None, Some(_)) => {
            let (given, missing) = match nodes.contains_key("image_width") {
                true => ("image_width", "image_height"),
                false => ("image_height", "image_width"),
            };
            Err(GeometryError::field(
                names,
                missing,
                format!("missing, while {given} is given: the image size needs both"),
            ))
        }
    }
}

/// The image size (W, H) the rig's files record, for rectification's check against the pair.
pub fn recorded_size(sources: &[Source]) -> Result<Option<(usize, usize)>, GeometryError> {
    image_size(&read_all(sources)?, &super::names(sources))
}

pub(super) fn parse(sources: &[Source], unit: LengthUnit) -> Result<Rig, GeometryError> {
    let nodes = read_all(sources)?;
    let names = super::names(sources);
    let metres = unit.metres();
    let mut rig = match (matrix(&nodes, "P1", 3, 4)?, matrix(&nodes, "P2", 3, 4)?) {
        (Some((source, p1)), Some((_, p2))) => {
            let rig = from_projections(source, ("P1", p1), ("P2", p2), metres)?;
            // stereoRectify writes Q from the same cameras: one that disagrees is another rig's
            if let Some((q_source, q)) = matrix(&nodes, "Q", 4, 4)? {
                let from_q = from_q(q_source, q, metres)?;
                let close = |a: f64, b: f64| (a - b).abs() <= 1e-6 * a.abs().max(b.abs()).max(1.0);
                let fields = [
                    ("f", rig.fx, from_q.fx),
                    ("cx", rig.cx, from_q.cx),
                    ("cy", rig.cy, from_q.cy),
                    ("baseline", rig.baseline, from_q.baseline),
                    ("doffs", rig.doffs, from_q.doffs),
                ];
                if let Some((name, p, q)) = fields.iter().find(|(_, p, q)| !close(*p, *q)) {
                    return Err(GeometryError::field(
                        q_source,
                        "Q",
                        format!(
                            "its {name} ({q}) differs from P1 and P2's ({p}): Q and the \
                             projections are not one rectification"
                        ),
                    ));
                }
            }
            rig
        }
        (Some((source, _)), None) | (None, Some((source, _))) => {
            return Err(GeometryError::field(
                source,
                if nodes.contains_key("P1") { "P2" } else { "P1" },
                "missing: both rectified projections are needed",
            ));
        }
        (None, None) => match matrix(&nodes, "Q", 4, 4)? {
            Some((source, q)) => from_q(source, q, metres)?,
            None => {
                let has_cameras = ["M1", "R", "T"].iter().any(|k| nodes.contains_key(*k));
                return Err(GeometryError::field(
                    &names,
                    "P1, P2",
                    if has_cameras {
                        "missing, and no Q: these are the cameras before rectification (M1, D1, \
                         R, T); rectify the pair first (OpenCV's stereoRectify gives P1, P2 and \
                         Q), or give extrinsics.yml too"
                    } else {
                        "missing, and no Q: expected stereoRectify's output"
                    },
                ));
            }
        },
    };
    rig.size = image_size(&nodes, &names)?;
    Ok(rig)
}

/// The rig of a reprojection matrix `Q = [1 0 0 -cx; 0 1 0 -cy; 0 0 0 f; 0 0 -1/Tx (cx - cx')/Tx]`.
fn from_q(source: &str, q: &[f64], metres: f64) -> Result<Rig, GeometryError> {
    let expected_zero = [1, 2, 4, 6, 8, 9, 10, 12, 13];
    if q[0] != 1.0 || q[5] != 1.0 || expected_zero.iter().any(|&i| q[i] != 0.0) {
        return Err(GeometryError::field(
            source,
            "Q",
            "not a horizontal rig's reprojection matrix: expected \
             [1 0 0 -cx; 0 1 0 -cy; 0 0 0 f; 0 0 -1/Tx (cx - cx')/Tx]",
        ));
    }
    if q[14] == 0.0 {
        return Err(GeometryError::field(
            source,
            "Q",
            "Q[3][2] (-1/Tx) is 0: no baseline",
        ));
    }
    Ok(Rig {
        fx: q[11],
        fy: q[11],
        cx: -q[3],
        cy: -q[7],
        baseline: metres / q[14],
        doffs: q[15] / q[14],
        size: None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const EXTRINSICS_YAML: &str = "%YAML:1.0
R: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 1., 0., 0., 0., 1., 0., 0., 0., 1. ]
T: !!opencv-matrix
   rows: 3
   cols: 1
   dt: d
   data: [ -3.3, 0., 0. ]
P1: !!opencv-matrix
   rows: 3
   cols: 4
   dt: d
   data: [ 5.5e+02, 0., 3.2e+02, 0., 0., 5.5e+02, 2.4e+02, 0., 0., 0., 1., 0. ]
P2: !!opencv-matrix
   rows: 3
   cols: 4
   dt: d
   data: [ 5.5e+02, 0., 3.3e+02, -1815., 0., 5.5e+02, 2.4e+02, 0., 0., 0., 1., 0. ]
";

    const EXTRINSICS_XML: &str = "<?xml version=\"1.0\"?>
<opencv_storage>
<image_width>640</image_width>
<image_height>480</image_height>
<P1 type_id=\"opencv-matrix\">
  <rows>3</rows>
  <cols>4</cols>
  <dt>d</dt>
  <data>
    5.5e+02 0. 3.2e+02 0. 0. 5.5e+02 2.4e+02 0. 0. 0. 1. 0.</data></P1>
<P2 type_id=\"opencv-matrix\">
  <rows>3</rows>
  <cols>4</cols>
  <dt>d</dt>
  <data>
    5.5e+02 0. 3.3e+02 -1815. 0. 5.5e+02 2.4e+02 0. 0. 0. 1. 0.</data></P2>
</opencv_storage>
";

    fn one(name: &str, text: &str) -> Result<Rig, GeometryError> {
        parse(&[Source { name, text }], LengthUnit::Centimetre)
    }

    #[test]
    fn yaml_and_xml_give_the_same_rig() {
        let y = one("extrinsics.yml", EXTRINSICS_YAML).unwrap();
        let x = one("extrinsics.xml", EXTRINSICS_XML).unwrap();
        assert_eq!((y.fx, y.cx, y.cy, y.doffs), (550.0, 320.0, 240.0, 10.0));
        // -P2[0][3] / fx = 3.3 cm
        assert!((y.baseline - 0.033).abs() < 1e-15, "{}", y.baseline);
        assert_eq!(
            Rig {
                size: None,
                ..x.clone()
            },
            y
        );
        assert_eq!(x.size, Some((640, 480)));
    }

    #[test]
    fn a_q_that_disagrees_with_the_projections_is_refused() {
        // Q for P1, P2 above: f 550, c (320, 240), Tx = -3.3 cm, cx' - cx = 10
        let q = |f: &str| {
            format!(
                "Q: !!opencv-matrix\n   rows: 4\n   cols: 4\n   dt: d\n   data: [ 1., 0., 0., -3.2e+02, \
                 0., 1., 0., -2.4e+02, 0., 0., 0., {f}, 0., 0., 3.0303030303030303e-01, \
                 3.0303030303030303e+00 ]\n"
            )
        };
        let agreeing = format!("{EXTRINSICS_YAML}{}", q("5.5e+02"));
        assert_eq!(
            one("e.yml", &agreeing).unwrap(),
            one("e.yml", EXTRINSICS_YAML).unwrap()
        );
        let e = one("e.yml", &format!("{EXTRINSICS_YAML}{}", q("6.5e+02")))
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with("e.yml: Q: its f (650) differs from P1 and P2's (550)"),
            "{e}"
        );
    }

    #[test]
    fn half_an_image_size_is_refused() {
        let e = one(
            "extrinsics.xml",
            &EXTRINSICS_XML.replace("<image_height>480</image_height>\n", ""),
        )
        .unwrap_err()
        .to_string();
        assert_eq!(e, "extrinsics.xml: image_height: missing, while image_width is given: the image size needs both");
        let e = one(
            "extrinsics.xml",
            &EXTRINSICS_XML.replace("<image_width>640</image_width>\n", ""),
        )
        .unwrap_err()
        .to_string();
        assert!(
            e.starts_with("extrinsics.xml: image_width: missing, while image_height"),
            "{e}"
        );
    }

    #[test]
    fn yaml_aliases_are_refused_before_they_are_expanded() {
        // nested aliases, each level nine uses of the one before: the shape of a "billion
        // laughs" file, small enough here that a loader without the guard finishes (and the
        // message below then fails) instead of filling the memory
        let mut text = String::from("%YAML:1.0\na: &a [1, 1, 1, 1, 1, 1, 1, 1, 1]\n");
        for w in ["a", "b", "c", "d"].windows(2) {
            let refs = vec![format!("*{}", w[0]); 9].join(", ");
            text.push_str(&format!("{}: &{} [{refs}]\n", w[1], w[1]));
        }
        text.push_str(&EXTRINSICS_YAML["%YAML:1.0\n".len()..]);
        let e = one("laughs.yml", &text).unwrap_err().to_string();
        assert!(e.starts_with("laughs.yml: a YAML alias"), "{e}");
        // an anchor that nothing refers to is harmless, and read
        let anchored = EXTRINSICS_YAML.replace("T: !!opencv-matrix", "T: &t !!opencv-matrix");
        assert!(one("anchored.yml", &anchored).is_ok());
    }

    #[test]
    fn intrinsics_and_extrinsics_merge() {
        let intrinsics = "%YAML:1.0\nM1: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   \
                          data: [ 5e2, 0., 3e2, 0., 5e2, 2e2, 0., 0., 1. ]\n";
        let r = parse(
            &[
                Source {
                    name: "intrinsics.yml",
                    text: intrinsics,
                },
                Source {
                    name: "extrinsics.yml",
                    text: EXTRINSICS_YAML,
                },
            ],
            LengthUnit::Metre,
        )
        .unwrap();
        assert_eq!(r.fx, 550.0, "the rectified P1, not M1");
        let e = parse(
            &[Source {
                name: "intrinsics.yml",
                text: intrinsics,
            }],
            LengthUnit::Metre,
        )
        .unwrap_err();
        assert!(e.to_string().contains("rectify the pair first"), "{e}");
        let e = parse(
            &[
                Source {
                    name: "a.yml",
                    text: EXTRINSICS_YAML,
                },
                Source {
                    name: "b.yml",
                    text: EXTRINSICS_YAML,
                },
            ],
            LengthUnit::Metre,
        )
        .unwrap_err();
        assert!(
            e.to_string().starts_with("b.yml: R: also given in a.yml"),
            "{e}"
        );
    }

    #[test]
    fn bad_files_name_the_field() {
        let cases = [
            (
                EXTRINSICS_YAML.replace(
                    "rows: 3\n   cols: 4\n   dt: d\n   data: [ 5.5e+02, 0., 3.3e+02",
                    "rows: 4\n   cols: 4\n   dt: d\n   data: [ 5.5e+02, 0., 3.3e+02",
                ),
                "extrinsics.yml: P2: expected a 3x4 matrix, found 4x4",
            ),
            (
                EXTRINSICS_YAML.replace("-1815.", "x"),
                "extrinsics.yml: P2: `data` holds",
            ),
            (
                EXTRINSICS_YAML.replace("P2:", "P3:"),
                "extrinsics.yml: P2: missing",
            ),
            (
                EXTRINSICS_YAML.replace("data: [ 1.,", "data: [ [1.,"),
                "extrinsics.yml: not valid YAML",
            ),
            (
                EXTRINSICS_YAML.replace(
                    "-1815., 0., 5.5e+02, 2.4e+02, 0.",
                    "0., 0., 5.5e+02, 2.4e+02, -1815.",
                ),
                "extrinsics.yml: P2: the cameras are one above the other",
            ),
        ];
        for (text, want) in cases {
            let e = one("extrinsics.yml", &text).unwrap_err().to_string();
            assert!(e.starts_with(want), "{e}\n  wanted {want}");
        }
        let e = one(
            "e.xml",
            &EXTRINSICS_XML.replace("<rows>3</rows>", "<rows>three</rows>"),
        )
        .unwrap_err()
        .to_string();
        assert!(e.starts_with("e.xml: P1: <rows> must be"), "{e}");
        let e = one("e.xml", &EXTRINSICS_XML.replace("</P2>\n", ""))
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("e.xml: not valid XML"), "{e}");
    }

    #[test]
    fn q_alone_is_enough() {
        // Q of the same rig: cx 320, cy 240, f 550, Tx -3.3, cx' 330
        let q = [
            1.0,
            0.,
            0.,
            -320.,
            0.,
            1.,
            0.,
            -240.,
            0.,
            0.,
            0.,
            550.,
            0.,
            0.,
            1. / 3.3,
            10. / 3.3,
        ];
        let r = from_q("q.yml", &q, 0.01).unwrap();
        let p = one("e.yml", EXTRINSICS_YAML).unwrap();
        assert!((r.baseline - p.baseline).abs() < 1e-15);
        assert!((r.doffs - p.doffs).abs() < 1e-12, "{} {}", r.doffs, p.doffs);
        assert_eq!((r.fx, r.cx, r.cy), (p.fx, p.cx, p.cy));
    }

    #[test]
    fn a_q_is_refused_for_any_entry_off_its_pattern() {
        // each entry a horizontal rig's Q holds at 0 (or 1), moved alone, is refused
        let good = [
            1.0, 0., 0., -320., 0., 1., 0., -240., 0., 0., 0., 550., 0., 0., 0.3, 3.0,
        ];
        assert!(from_q("q.yml", &good, 0.01).is_ok());
        for i in [0, 1, 2, 4, 5, 6, 8, 9, 10, 12, 13, 14] {
            let mut q = good;
            q[i] = if q[i] == 0.0 { 0.25 } else { 0.0 };
            assert!(from_q("q.yml", &q, 0.01).is_err(), "Q entry {i} = {}", q[i]);
        }
    }

    #[test]
    fn camera_matrices_need_positive_focal_lengths_and_no_more() {
        let rig = |k: &str| {
            let text = format!(
                "%YAML:1.0\nM1: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ {k} ]\n\
                 M2: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ 5e2, 0., 3e2, 0., 5e2, 2e2, 0., 0., 1. ]\n\
                 R: !!opencv-matrix\n   rows: 3\n   cols: 1\n   dt: d\n   data: [ 0., 0., 0. ]\n\
                 T: !!opencv-matrix\n   rows: 3\n   cols: 1\n   dt: d\n   data: [ -1., 0., 0. ]\n"
            );
            stereo_rig(&[Source {
                name: "i.yml",
                text: &text,
            }])
        };
        // half a pixel is absurd but positive: a camera; zero or below is not
        assert!(rig("0.5, 0., 3e2, 0., 0.5, 2e2, 0., 0., 1.").is_ok());
        for k in [
            "0., 0., 3e2, 0., 5e2, 2e2, 0., 0., 1.",
            "5e2, 0., 3e2, 0., 0., 2e2, 0., 0., 1.",
            "5e2, 0., 3e2, 0., -5e2, 2e2, 0., 0., 1.",
            "5e2, 0., 3e2, 0.1, 5e2, 2e2, 0., 0., 1.",
            "5e2, 0., 3e2, 0., 5e2, 2e2, 0.1, 0., 1.",
            "5e2, 0., 3e2, 0., 5e2, 2e2, 0., 0.1, 1.",
            "5e2, 0., 3e2, 0., 5e2, 2e2, 0., 0., 2.",
        ] {
            let e = rig(k).unwrap_err().to_string();
            assert!(e.starts_with("i.yml: M1: not a camera matrix"), "{k}: {e}");
        }
        // R as a rotation vector: the identity here
        let r = rig("5e2, 0., 3e2, 0., 5e2, 2e2, 0., 0., 1.").unwrap();
        assert_eq!(r.r, rotation_matrix([0.0; 3]));
        assert_eq!(r.t, [-1.0, 0.0, 0.0]);
    }
}
