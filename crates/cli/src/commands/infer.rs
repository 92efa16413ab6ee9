//! `phasor infer`: an exported model on one image pair, a folder of pairs or a list.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};

use super::{BackendArg, ThreadArgs};
use crate::camera::{self, Camera, CameraArgs};

#[derive(clap::Args)]
pub struct InferArgs {
    /// The model: a `phasor export` file (custom ops need the ort or tract backend; a
    /// `--ops standard` export runs on every backend)
    #[arg(long)]
    model: PathBuf,
    /// The runtime that runs the model
    #[arg(long, value_enum, default_value = "ort")]
    backend: BackendArg,
    #[command(flatten)]
    threads: ThreadArgs,
    /// The left image (with RIGHT and -o)
    #[arg(requires_all = ["right", "output"], conflicts_with_all = ["left_dir", "list"])]
    left: Option<PathBuf>,
    /// The right image, the same size as the left
    right: Option<PathBuf>,
    /// Output file, or the output folder in batch mode
    #[arg(short = 'o', long = "output")]
    output: Option<PathBuf>,
    /// Also write a turbo-coloured PNG of the disparity with a colour bar below it (its range is
    /// printed); one pair only
    #[arg(long, value_name = "FILE.png", conflicts_with_all = ["left_dir", "list"])]
    color: Option<PathBuf>,
    /// The disparities --color spans, blue to red, instead of the map's own 0.5% to 99.5%
    /// quantiles (to compare maps, or a map with its ground truth through `phasor color`)
    #[arg(long, value_name = "LO:HI", requires = "color", allow_hyphen_values = true,
          value_parser = crate::colour::parse_colour_range)]
    color_range: Option<(f32, f32)>,
    /// No colour bar under the --color view: the PNG is then exactly the disparity's size
    #[arg(long, requires = "color")]
    no_color_legend: bool,
    /// Batch or a video's frames: the left images, in name order (a numbered sequence); the right
    /// image of the same name is read from --right-dir. One session runs them all and the frames
    /// per second are reported
    #[arg(long, requires_all = ["right_dir", "output"])]
    left_dir: Option<PathBuf>,
    /// Batch: the right images, each named as its left image in --left-dir
    #[arg(long)]
    right_dir: Option<PathBuf>,
    /// Batch: a file of lines `LEFT RIGHT OUT`
    #[arg(long, conflicts_with = "left_dir")]
    list: Option<PathBuf>,
    /// Batch: the extension of the outputs
    #[arg(long, default_value = "pfm", value_parser = ["pfm", "png", "npy"])]
    format: String,
    /// Print one JSON object per pair on stdout (its sizes, disparity range and quantiles,
    /// known share, seconds, files written, and the camera's notes), and for a batch a last one
    /// with the frames per second; the messages stay on stderr
    #[arg(long)]
    json: bool,
    /// Batch: no progress bar (it is drawn only where stderr is a terminal)
    #[arg(long)]
    quiet: bool,
    /// Also write each pixel's confidence, 0 to 1, as a 16-bit PNG (65535 is 1), .npy or .pfm:
    /// the finest cost volume's peak times a left-right check against the mirrored pair, which
    /// runs the model a second time. The model needs its `peak` output (`phasor export
    /// --peak`); one pair only
    #[arg(long, value_name = "FILE", conflicts_with_all = ["left_dir", "list"])]
    confidence: Option<PathBuf>,
    /// Make the pixels whose confidence is below T (0 to 1) unknown in every output: NaN in PFM
    /// and npy, 0 in a KITTI PNG, black in --color, no point in the PLY and no depth. Runs the
    /// second pass, as --confidence does
    #[arg(long, value_name = "T", value_parser = parse_threshold)]
    min_confidence: Option<f32>,
    /// Fill the pixels --min-confidence refuses from the confident pixels of their own surface:
    /// an edge-aware fill guided by the left image, as OpenCV's WLS filter serves SGBM. A pixel
    /// that no confident pixel reaches keeps the network's own value, so the map is dense
    /// again. The network's own figures are without it (docs/eval.md)
    #[arg(long, requires = "min_confidence")]
    fill: bool,
    /// How far --fill reaches, in pixels of a plain surface
    #[arg(long, value_name = "PX", requires = "fill", default_value_t = phasor_eval::fill::DEFAULT.space,
          value_parser = positive)]
    fill_space: f32,
    /// The colour step that stops --fill: grey levels summed over R, G and B, each such step
    /// counting as `--fill-space` pixels of distance
    #[arg(long, value_name = "LEVELS", requires = "fill", default_value_t = phasor_eval::fill::DEFAULT.colour,
          value_parser = positive)]
    fill_colour: f32,
    #[command(flatten)]
    camera: CameraArgs,
}

/// A fill's reach or colour step: a finite number above 0.
fn positive(s: &str) -> Result<f32, String> {
    match s.parse::<f32>() {
        Ok(v) if v.is_finite() && v > 0.0 => Ok(v),
        Ok(v) => Err(format!("a finite number above 0 is needed, got {v}")),
        Err(_) => Err(format!("expected a number above 0, got `{s}`")),
    }
}

/// A confidence threshold: a number from 0 to 1.
pub fn parse_threshold(s: &str) -> Result<f32, String> {
    match s.parse::<f32>() {
        Ok(t) if (0.0..=1.0).contains(&t) => Ok(t),
        Ok(t) => Err(format!("a confidence is from 0 to 1, got {t}")),
        Err(_) => Err(format!("expected a number from 0 to 1, got `{s}`")),
    }
}

/// What one pair writes besides its disparity.
struct Extras<'a> {
    colour: Option<&'a Path>,
    colour_range: Option<(f32, f32)>,
    /// Whether the colour view gets its colour bar.
    legend: bool,
    /// The camera, where depth or a cloud is asked for.
    camera: Option<&'a Camera<'a>>,
    targets: &'a camera::Targets,
    /// Whether to say the camera used (once a sequence is enough).
    say: bool,
    /// Whether to print the pair's JSON report on stdout.
    json: bool,
    /// Where to write the confidence map.
    confidence: Option<&'a Path>,
    /// Pixels below this confidence become unknown.
    min_confidence: Option<f32>,
    /// The fill of the unknown pixels, if asked ([`phasor_eval::fill`]).
    fill: Option<phasor_eval::fill::FillParams>,
}

/// Runs one pair, then writes what [`finish`] writes.
fn write_output(
    stereo: &mut crate::Stereo,
    paths: (&Path, &Path, &Path),
    extras: Extras,
) -> anyhow::Result<()> {
    let started = std::time::Instant::now();
    let model_before = stereo.model_seconds;
    let ran = stereo.run_files_keeping_left(paths.0, paths.1, extras.wants_confidence())?;
    let model = stereo.model_seconds - model_before;
    finish(ran, paths, extras, (model, started))
}

impl Extras<'_> {
    fn wants_confidence(&self) -> bool {
        self.confidence.is_some() || self.min_confidence.is_some()
    }
}

/// Writes a run's disparity, and its colour view, depth and cloud if asked, all or nothing.
/// `seconds`: the model's seconds for the pair, and when its decoding began.
fn finish(
    ran: crate::Ran,
    (left, right, out): (&Path, &Path, &Path),
    extras: Extras,
    (model_seconds, started): (f64, std::time::Instant),
) -> anyhow::Result<()> {
    let Extras {
        colour,
        colour_range,
        legend,
        camera,
        targets,
        say,
        json,
        confidence,
        min_confidence,
        fill,
    } = extras;
    let (mut d, left_image, swapped) = (ran.disparity, ran.left, ran.swapped);
    let own = fill.map(|_| d.data.clone());
    let unknown_below = match (&ran.confidence, min_confidence) {
        (Some(c), Some(t)) => Some(phasor_eval::confidence::mask_below(&mut d, c, t)),
        _ => None,
    };
    let filled = fill.zip(own).map(|(p, own)| {
        let guide = left_image
            .as_slice()
            .expect("read_rgb gives a standard layout");
        let filled = phasor_eval::fill::fill(&mut d, guide, p);
        // what the fill cannot reach keeps the network's value
        for (v, o) in d.data.iter_mut().zip(own) {
            if !v.is_finite() {
                *v = o;
            }
        }
        filled
    });
    if swapped {
        eprintln!(
            "phasor: warning: {} and {} look swapped: the right view's content lies to the right \
             of the left's, where a rectified pair has it to the left; give the left camera's \
             image first",
            left.display(),
            right.display()
        );
    }
    let bytes = phasor_eval::formats::encode_disparity(out, &d)?;
    let mut files: Vec<(&Path, &[u8])> = vec![(out, &bytes)];
    let confidence_bytes = match (confidence, &ran.confidence) {
        (Some(p), Some(c)) => Some(phasor_eval::confidence::encode(p, d.width, d.height, c)?),
        _ => None,
    };
    if let (Some(p), Some(b)) = (confidence, &confidence_bytes) {
        files.push((p, b));
    }
    let geometry = camera
        .map(|camera| {
            let rgb = camera
                .wants_colours()
                .then(|| camera::rgb_bytes(&left_image));
            camera.encode(&d, rgb.as_deref(), targets)
        })
        .transpose()?;
    for (p, b) in geometry.iter().flat_map(|g| &g.files) {
        files.push((p, b));
    }
    let view = colour
        .map(|_| crate::colour::encode_colour(&d, colour_range, legend))
        .transpose()?;
    if let (Some(c), Some(v)) = (colour, &view) {
        files.push((c, &v.png));
    }
    crate::write_all_or_nothing(&files)?;
    if let (Some(c), Some(v)) = (colour, &view) {
        eprintln!("{}", v.describe(c));
    }
    for n in geometry.iter().filter(|_| say).flat_map(|g| &g.notes) {
        eprintln!("{n}");
    }
    if json {
        let report = serde_json::json!({
            "kind": "pair",
            "left": left,
            "right": right,
            "width": d.width,
            "height": d.height,
            "swapped": swapped,
            "disparity": summary(&d.data),
            "confidence": ran.confidence.as_ref().map(|c| serde_json::json!({
                "mean": c.iter().map(|&v| v as f64).sum::<f64>() / c.len().max(1) as f64,
                "min_confidence": min_confidence,
                "unknown_below": unknown_below,
                "filled": filled,
            })),
            "seconds": {
                "model": model_seconds,
                "total": started.elapsed().as_secs_f64(),
            },
            "written": files.iter().map(|(p, _)| p).collect::<Vec<_>>(),
            "camera": geometry.as_ref().map(|g| &g.notes),
        });
        println!("{report}");
    }
    Ok(())
}

/// A disparity map's known share, range and quantiles (nearest rank), for `--json`; null
/// figures where no pixel is known.
fn summary(values: &[f32]) -> serde_json::Value {
    let known = crate::colour::known_sorted(values);
    let at = |q: f64| crate::colour::quantile(&known, q);
    serde_json::json!({
        "known": known.len() as f64 / values.len().max(1) as f64,
        "min": at(0.0),
        "p0_5": at(0.005),
        "median": at(0.5),
        "p99_5": at(0.995),
        "max": at(1.0),
    })
}

pub fn run(a: InferArgs) -> anyhow::Result<()> {
    let threads = a.threads.checked()?;
    let fill_params = phasor_eval::fill::FillParams {
        space: a.fill_space,
        colour: a.fill_colour,
    };
    let batch = a.left.is_none();
    a.camera.check(batch)?;
    let mut jobs: Vec<(PathBuf, PathBuf, PathBuf)> = Vec::new();
    if let (Some(l), Some(r), Some(o)) = (&a.left, &a.right, &a.output) {
        jobs.push((l.clone(), r.clone(), o.clone()));
    } else if let (Some(ld), Some(rd), Some(out)) = (&a.left_dir, &a.right_dir, &a.output) {
        let mut lefts: Vec<PathBuf> = std::fs::read_dir(ld)
            .with_context(|| format!("cannot list {}", ld.display()))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| {
                p.extension().and_then(|e| e.to_str()).is_some_and(|e| {
                    crate::IMAGE_EXTENSIONS.contains(&e.to_ascii_lowercase().as_str())
                })
            })
            .collect();
        lefts.sort();
        if lefts.is_empty() {
            bail!(
                "{}: no images (.{})",
                ld.display(),
                crate::IMAGE_EXTENSIONS.join(", .")
            );
        }
        for l in lefts {
            let name = l.file_name().unwrap();
            let stem = l.file_stem().unwrap().to_string_lossy().to_string();
            jobs.push((
                l.clone(),
                rd.join(name),
                out.join(format!("{stem}.{}", a.format)),
            ));
        }
    } else if let Some(list) = &a.list {
        // 64 MiB: a list of a few hundred thousand pairs
        let text = phasor_io::read_input_text(list, 64 << 20)
            .with_context(|| format!("cannot read {}", list.display()))?;
        for (i, line) in text
            .lines()
            .enumerate()
            .filter(|(_, l)| !l.trim().is_empty() && !l.starts_with('#'))
        {
            let parts: Vec<&str> = line.split_whitespace().collect();
            let [l, r, o] = parts.as_slice() else {
                bail!(
                    "{}:{}: expected `LEFT RIGHT OUT`, got `{line}`",
                    list.display(),
                    i + 1
                );
            };
            jobs.push((l.into(), r.into(), o.into()));
        }
    } else {
        bail!("give LEFT RIGHT -o OUT, or --left-dir/--right-dir with -o DIR, or --list FILE");
    }
    if jobs.is_empty() {
        if let Some(list) = &a.list {
            bail!(
                "{}: no pairs (every line is blank or a # comment)",
                list.display()
            );
        }
    }
    let mut inputs: Vec<&Path> = vec![&a.model];
    let mut outputs: Vec<&Path> = Vec::new();
    for (l, r, o) in &jobs {
        inputs.extend([l.as_path(), r.as_path()]);
        outputs.push(o);
    }
    if let Some(c) = &a.color {
        outputs.push(c);
    }
    if let Some(c) = &a.confidence {
        outputs.push(c);
        if !matches!(
            phasor_eval::formats::extension(c).as_str(),
            "png" | "npy" | "pfm"
        ) {
            bail!(
                "--confidence {}: a confidence map is written as .png (16-bit), .npy or .pfm; \
                 give one of those names",
                c.display()
            );
        }
    }
    // each pair's depth and cloud, named as its disparity in batch mode
    let targets: Vec<camera::Targets> = jobs
        .iter()
        .map(|(_, _, o)| {
            let stem = o.file_stem().map(|s| s.to_string_lossy().to_string());
            a.camera.targets(if batch { stem.as_deref() } else { None })
        })
        .collect();
    inputs.extend(a.camera.inputs());
    outputs.extend(targets.iter().flat_map(camera::Targets::paths));
    crate::refuse_overwriting(&inputs, &outputs)?;
    // names the writers would refuse only after the model ran are refused now
    for (_, _, o) in &jobs {
        let ext = o
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase);
        if !matches!(ext.as_deref(), Some("pfm" | "png" | "npy")) {
            bail!(
                "{}: a disparity is written as .pfm (float), .png (KITTI 16-bit) or .npy; give \
                 one of those names",
                o.display()
            );
        }
    }
    if let Some(c) = &a.color {
        let ext = c.extension().and_then(|e| e.to_str());
        if !ext.is_some_and(|e| e.eq_ignore_ascii_case("png")) {
            bail!(
                "--color {}: the colour view is a PNG; give a name ending in .png",
                c.display()
            );
        }
    }
    let camera = a.camera.wanted().then(|| a.camera.load()).transpose()?;
    // a calibration that cannot fit a pair (a crop, another aspect) is refused before the model
    // loads, from the left images' headers
    if let Some(camera) = &camera {
        for (left, _, _) in &jobs {
            if let Some((w, h)) = crate::image_size(left) {
                camera
                    .check_size(w, h)
                    .with_context(|| left.display().to_string())?;
            }
        }
    }
    // the batch folder is made once every check has passed, and removed again if the model
    // cannot load, so that a refused run leaves nothing behind
    let new_folder = match (&a.left_dir, &a.output) {
        (Some(_), Some(out)) if !out.exists() => Some(out.as_path()),
        _ => None,
    };
    if let (Some(_), Some(out)) = (&a.left_dir, &a.output) {
        std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    }
    let mut stereo = match crate::Stereo::load(&a.model, a.backend.into(), threads) {
        Ok(s) => s,
        Err(e) => {
            if let Some(d) = new_folder {
                let _ = std::fs::remove_dir(d);
            }
            return Err(e);
        }
    };
    if (a.confidence.is_some() || a.min_confidence.is_some()) && !stereo.has_peak() {
        if let Some(d) = new_folder {
            let _ = std::fs::remove_dir(d);
        }
        bail!("{}", stereo.no_peak());
    }
    if batch {
        a.camera.create_folders()?;
    }
    if !batch {
        let (l, r, o) = &jobs[0];
        let extras = Extras {
            colour: a.color.as_deref(),
            colour_range: a.color_range,
            legend: !a.no_color_legend,
            camera: camera.as_ref(),
            targets: &targets[0],
            say: true,
            json: a.json,
            confidence: a.confidence.as_deref(),
            min_confidence: a.min_confidence,
            fill: a.fill.then_some(fill_params),
        };
        return write_output(&mut stereo, (l, r, o), extras);
    }
    let bar = crate::progress(jobs.len(), a.quiet);
    let started = std::time::Instant::now();
    let extras = |i: usize| Extras {
        colour: None,
        colour_range: None,
        legend: false,
        camera: camera.as_ref(),
        targets: &targets[i],
        // the camera is said once, for the first pair
        say: i == 0,
        json: a.json,
        confidence: None,
        min_confidence: a.min_confidence,
        fill: a.fill.then_some(fill_params),
    };
    // Three stages, one pair in each: the next pair is decoded and the last one written while
    // the model runs. The first error stops every stage; the pairs before it are written.
    std::thread::scope(|scope| -> anyhow::Result<()> {
        let (decoded_tx, decoded) = std::sync::mpsc::sync_channel(1);
        let (ran_tx, ran) = std::sync::mpsc::sync_channel::<(usize, crate::Ran, f64, _)>(1);
        let jobs = &jobs;
        scope.spawn(move || {
            for (i, (l, r, _)) in jobs.iter().enumerate() {
                let begun = std::time::Instant::now();
                let pair = crate::read_pair(l, r);
                let failed = pair.is_err();
                if decoded_tx.send((i, pair, begun)).is_err() || failed {
                    break;
                }
            }
        });
        let bar_w = bar.clone();
        let writer = scope.spawn(move || -> anyhow::Result<()> {
            for (i, ran, model, begun) in ran {
                let (l, r, o) = &jobs[i];
                bar_w.set_message(l.display().to_string());
                bar_w.suspend(|| finish(ran, (l, r, o), extras(i), (model, begun)))?;
                bar_w.inc(1);
            }
            Ok(())
        });
        let mut failed = Ok(());
        for (i, pair, begun) in decoded {
            let before = stereo.model_seconds;
            match pair.and_then(|p| stereo.run_pair(p, extras(i).wants_confidence())) {
                Ok(r) => {
                    if ran_tx
                        .send((i, r, stereo.model_seconds - before, begun))
                        .is_err()
                    {
                        break; // the writer failed: its error is the one to report
                    }
                }
                Err(e) => {
                    failed = Err(e);
                    break;
                }
            }
        }
        drop(ran_tx);
        match writer.join() {
            Ok(written) => written.and(failed),
            Err(panic) => std::panic::resume_unwind(panic),
        }
    })?;
    bar.finish_and_clear();
    let wall = started.elapsed().as_secs_f64();
    let n = jobs.len() as f64;
    // one session for the whole sequence: the first frame's warm-up is in the figures
    eprintln!(
        "wrote {} disparities in {wall:.2} s: {:.2} frames per second ({:.2} counting the model \
         alone, {:.3} s a frame; decoding and writing overlap it, but for the first and last \
         pairs)",
        jobs.len(),
        n / wall,
        n / stereo.model_seconds.max(1e-9),
        stereo.model_seconds / n
    );
    if a.json {
        let report = serde_json::json!({
            "kind": "summary",
            "frames": jobs.len(),
            "seconds": wall,
            "model_seconds": stereo.model_seconds,
            "frames_per_second": n / wall,
        });
        println!("{report}");
    }
    Ok(())
}
