//! Property tests over calibration text: a rig written in each format reads back as itself, and
//! no text, however mutated or forged, panics a reader or yields a camera that is not one.
//!
//! The README's test command runs proptest's default 256 cases per property; `PROPTEST_CASES`
//! runs a longer campaign.

use super::*;
use proptest::prelude::*;

/// A rectified rig as the formats record it (fy may differ from fx, as Middlebury allows).
#[derive(Clone, Debug)]
struct Drawn {
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
    baseline: f64,
    doffs: f64,
    size: (usize, usize),
}

fn drawn() -> impl Strategy<Value = Drawn> {
    (
        (20.0f64..8000.0, 0.8f64..1.25),
        (64usize..4000, 64usize..4000),
        (0.0f64..1.0, 0.0f64..1.0),
        (0.005f64..3.0, -50.0f64..250.0),
    )
        .prop_map(|((fx, k), (w, h), (u, v), (baseline, doffs))| Drawn {
            fx,
            fy: fx * k,
            cx: u * w as f64,
            cy: v * h as f64,
            baseline,
            doffs,
            size: (w, h),
        })
}

#[derive(Clone, Copy, Debug)]
enum Form {
    Middlebury,
    Kitti,
    Yaml,
    Xml,
}

/// `r` as a file of `form`; `{}` prints the shortest text that reads back as the same f64.
fn write(r: &Drawn, form: Form) -> String {
    let Drawn {
        fx,
        fy,
        cx,
        cy,
        baseline,
        doffs,
        size: (w, h),
    } = *r;
    let (cx1, tx, baseline_mm) = (cx + doffs, -fx * baseline, baseline * 1000.0);
    match form {
        Form::Middlebury => format!(
            "cam0=[{fx} 0 {cx}; 0 {fy} {cy}; 0 0 1]\ncam1=[{fx} 0 {cx1}; 0 {fy} {cy}; 0 0 1]\n\
             doffs={doffs}\nbaseline={baseline_mm}\nwidth={w}\nheight={h}\nndisp=290\n"
        ),
        Form::Kitti => format!(
            "calib_time: 09-Jan-2012 13:57:47\nS_rect_02: {w} {h}\n\
             P_rect_02: {fx} 0 {cx} 0 0 {fy} {cy} 0 0 0 1 0\n\
             P_rect_03: {fx} 0 {cx1} {tx} 0 {fy} {cy} 0 0 0 1 0\n"
        ),
        Form::Yaml | Form::Xml => {
            let p1 = format!("{fx}, 0, {cx}, 0, 0, {fy}, {cy}, 0, 0, 0, 1, 0");
            let p2 = format!("{fx}, 0, {cx1}, {tx}, 0, {fy}, {cy}, 0, 0, 0, 1, 0");
            if let Form::Yaml = form {
                let m = |name: &str, data: &str| {
                    format!(
                        "{name}: !!opencv-matrix\n   rows: 3\n   cols: 4\n   dt: d\n   \
                         data: [ {data} ]\n"
                    )
                };
                format!(
                    "%YAML:1.0\nimage_width: {w}\nimage_height: {h}\n{}{}",
                    m("P1", &p1),
                    m("P2", &p2)
                )
            } else {
                let m = |name: &str, data: &str| {
                    format!(
                        "<{name} type_id=\"opencv-matrix\">\n  <rows>3</rows>\n  <cols>4</cols>\n  \
                         <dt>d</dt>\n  <data>{}</data></{name}>\n",
                        data.replace(',', "")
                    )
                };
                format!(
                    "<?xml version=\"1.0\"?>\n<opencv_storage>\n<image_width>{w}</image_width>\n\
                     <image_height>{h}</image_height>\n{}{}</opencv_storage>\n",
                    m("P1", &p1),
                    m("P2", &p2)
                )
            }
        }
    }
}

fn read(text: &str, form: Form) -> Result<(Rig, Format), GeometryError> {
    let unit = matches!(form, Form::Yaml | Form::Xml).then_some(LengthUnit::Metre);
    parse(
        &[Source {
            name: "calib",
            text,
        }],
        unit,
    )
}

fn form() -> impl Strategy<Value = Form> {
    prop_oneof![
        Just(Form::Middlebury),
        Just(Form::Kitti),
        Just(Form::Yaml),
        Just(Form::Xml)
    ]
}

/// What a forged or mutated file puts in place of a number.
const HOSTILE: &[&str] = &[
    "nan",
    "inf",
    "-inf",
    "1e309",
    "-1e309",
    "1e308",
    "1e-320",
    "0",
    "-0",
    "-1",
    "",
    "0x10",
    "1,5",
    "1e",
    ".",
    "+",
    "٣",
    "1e41",
    "99999999999999999999",
    "&a",
    "*a",
    "[",
    "]",
    ";",
    "<x>",
];

#[derive(Clone, Debug)]
enum Edit {
    /// The n-th number becomes HOSTILE[k].
    Number(usize, usize),
    DeleteLine(usize),
    DuplicateLine(usize),
    /// The byte at i becomes this printable byte or newline.
    Byte(usize, u8),
}

fn edit() -> impl Strategy<Value = Edit> {
    prop_oneof![
        4 => (any::<usize>(), 0..HOSTILE.len()).prop_map(|(n, k)| Edit::Number(n, k)),
        1 => any::<usize>().prop_map(Edit::DeleteLine),
        1 => any::<usize>().prop_map(Edit::DuplicateLine),
        2 => (any::<usize>(), prop_oneof![Just(b'\n'), 32u8..127]).prop_map(|(i, b)| Edit::Byte(i, b)),
    ]
}

fn apply(text: &str, edit: &Edit) -> String {
    match edit {
        Edit::Number(n, k) => {
            // the spans of the numbers: runs of digits with their sign, point and exponent
            let bytes = text.as_bytes();
            let mut spans = Vec::new();
            let mut i = 0;
            while i < bytes.len() {
                if bytes[i].is_ascii_digit() {
                    let mut start = i;
                    if start > 0 && matches!(bytes[start - 1], b'-' | b'+') {
                        start -= 1;
                    }
                    while i < bytes.len()
                        && (bytes[i].is_ascii_digit() || matches!(bytes[i], b'.' | b'e' | b'-'))
                    {
                        i += 1;
                    }
                    spans.push((start, i));
                } else {
                    i += 1;
                }
            }
            match spans.get(n % spans.len().max(1)) {
                Some(&(a, b)) => format!("{}{}{}", &text[..a], HOSTILE[*k], &text[b..]),
                None => text.to_string(),
            }
        }
        Edit::DeleteLine(n) | Edit::DuplicateLine(n) => {
            let mut lines: Vec<&str> = text.lines().collect();
            if lines.is_empty() {
                return text.to_string();
            }
            let at = n % lines.len();
            if let Edit::DuplicateLine(_) = edit {
                lines.insert(at, lines[at]);
            } else {
                lines.remove(at);
            }
            lines.join("\n")
        }
        Edit::Byte(i, b) => {
            let mut bytes = text.as_bytes().to_vec();
            if !bytes.is_empty() {
                let at = i % bytes.len();
                bytes[at] = *b;
            }
            // the replaced byte may split a multi-byte character: the readers take text
            String::from_utf8_lossy(&bytes).into_owned()
        }
    }
}

/// What an accepted rig must be, whatever text it came from: a camera whose depth at a
/// disparity of 10 px is a finite, positive distance.
fn is_a_camera(r: &Rig) -> Result<(), String> {
    let finite = [r.fx, r.fy, r.cx, r.cy, r.baseline, r.doffs]
        .iter()
        .all(|v| v.is_finite());
    if !finite || r.fx <= 0.0 || r.fy <= 0.0 || r.baseline <= 0.0 {
        return Err(format!("not a camera: {r:?}"));
    }
    if let Some((w, h)) = r.size {
        if w == 0 || h == 0 || w > phasor_io::MAX_SIDE || h > phasor_io::MAX_SIDE {
            return Err(format!("size {w}x{h}"));
        }
    }
    Ok(())
}

fn close(a: f64, b: f64) -> bool {
    // each value is one or two f64 operations from the drawn one (-fx * B / fx; cx + doffs -
    // cx; B * 1000 / 1000): a few ulps, well inside 1e-12 of the larger magnitude
    (a - b).abs() <= 1e-12 * a.abs().max(b.abs()).max(1.0)
}

proptest! {
    #[test]
    fn a_rig_written_in_each_format_reads_back_as_itself(r in drawn(), form in form()) {
        let text = write(&r, form);
        let (rig, format) = read(&text, form).map_err(|e| TestCaseError::fail(format!("{e}\n{text}")))?;
        let expected = match form {
            Form::Middlebury => Format::Middlebury,
            Form::Kitti => Format::Kitti,
            Form::Yaml | Form::Xml => Format::OpenCv,
        };
        prop_assert_eq!(format, expected);
        for (name, got, want) in [
            ("fx", rig.fx, r.fx),
            ("fy", rig.fy, r.fy),
            ("cx", rig.cx, r.cx),
            ("cy", rig.cy, r.cy),
            ("baseline", rig.baseline, r.baseline),
            ("doffs", rig.doffs, r.doffs),
        ] {
            prop_assert!(close(got, want), "{name}: {got} against {want}\n{text}");
        }
        prop_assert_eq!(rig.size, Some(r.size));
    }

    #[test]
    fn a_mutated_calibration_is_a_camera_or_an_error_that_names_the_file(
        r in drawn(),
        form in form(),
        edits in prop::collection::vec(edit(), 1..4),
    ) {
        let text = edits.iter().fold(write(&r, form), |t, e| apply(&t, e));
        match read(&text, form) {
            Ok((rig, _)) => is_a_camera(&rig).map_err(|e| TestCaseError::fail(format!("{e}\n{text}")))?,
            Err(e) => prop_assert!(e.to_string().starts_with("calib"), "{e}"),
        }
    }

    #[test]
    fn forged_text_from_calibration_pieces_never_panics(
        pieces in prop::collection::vec(prop::sample::select(PIECES), 0..80),
        metre in any::<bool>(),
    ) {
        let text: String = pieces.concat();
        let _ = detect(&text);
        let unit = metre.then_some(LengthUnit::Metre);
        if let Ok((rig, _)) = parse(&[Source { name: "forged", text: &text }], unit) {
            is_a_camera(&rig).map_err(|e| TestCaseError::fail(format!("{e}\n{text}")))?;
        }
    }
}

/// The syntax of every format, for forged files.
const PIECES: &[&str] = &[
    "cam0=",
    "cam1=",
    "[",
    "]",
    ";",
    " ",
    "\n",
    "baseline=",
    "doffs=",
    "width=",
    "height=",
    "P2:",
    "P3:",
    "P_rect_02:",
    "P_rect_03:",
    "S_rect_02:",
    "%YAML:1.0\n",
    "P1: !!opencv-matrix\n",
    "P2: !!opencv-matrix\n",
    "Q: !!opencv-matrix\n",
    "   rows: 3\n",
    "   cols: 4\n",
    "   dt: d\n",
    "   data: [",
    ", ",
    "image_width: ",
    "image_height: ",
    "&a ",
    "*a",
    "<?xml version=\"1.0\"?>\n",
    "<opencv_storage>\n",
    "</opencv_storage>\n",
    "<P1 type_id=\"opencv-matrix\">",
    "</P1>",
    "<data>",
    "</data>",
    "<rows>3</rows>",
    "<cols>4</cols>",
    "0",
    "1",
    "-1",
    "100",
    "640",
    "0.5",
    "1e308",
    "1e-308",
    "nan",
    "inf",
    "-0",
    "\u{feff}",
    "#",
    "=",
    ":",
];
