//! The camera a disparity becomes depth and points through: the arguments `phasor infer` and
//! `phasor depth` share (a calibration file, or --focal/--baseline), the calibration files
//! `phasor rectify` reads too, and the depth and point-cloud files they write.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use phasor_eval::Disparity;
use phasor_geometry::calib::{self, LengthUnit, Source};
use phasor_geometry::cloud::{self, DepthRange};
use phasor_geometry::Rig;

/// A calibration file is a few kilobytes; 1 MiB leaves room for comments and refuses a wrong
/// file (an image) at once.
const MAX_CALIB_BYTES: u64 = 1 << 20;

#[derive(clap::Args)]
pub struct CameraArgs {
    /// Depth: the rectified rig's calibration: Middlebury's calib.txt, KITTI's
    /// calib_cam_to_cam.txt (the colour pair, P_rect_02/03) or odometry calib.txt, or OpenCV's
    /// stereoRectify output as FileStorage YAML/XML (P1 and P2, or Q). Give OpenCV's
    /// intrinsics.yml and extrinsics.yml as two --calib. The format is read from the contents.
    #[arg(long, value_name = "FILE", conflicts_with = "focal")]
    calib: Vec<PathBuf>,
    /// The length unit of an OpenCV calibration's translation (the square size's unit): OpenCV
    /// stores none. Middlebury's are millimetres and KITTI's metres, as their files say.
    #[arg(long, value_name = "UNIT", value_parser = ["m", "cm", "mm"])]
    calib_unit: Option<String>,
    /// The image size the calibration was made at, where its file does not record it
    /// (Middlebury's width/height, KITTI's S_rect_02 and OpenCV's image_width/image_height do).
    /// When the pair is smaller or larger by a uniform factor, the focal length, principal point
    /// and doffs are scaled to it and the baseline is kept; a crop is refused.
    #[arg(long, value_name = "WxH", value_parser = crate::limits::parse_size_wh)]
    calib_size: Option<(usize, usize)>,
    /// Depth without a file: the focal length in pixels (at the pair's size)
    #[arg(long, value_name = "PX", requires = "baseline")]
    focal: Option<f64>,
    /// With --focal: the baseline in metres
    #[arg(long, value_name = "M", requires = "focal")]
    baseline: Option<f64>,
    /// With --focal: the right principal point's x minus the left's, in pixels
    #[arg(
        long,
        value_name = "PX",
        requires = "focal",
        default_value_t = 0.0,
        allow_hyphen_values = true
    )]
    doffs: f64,
    /// With --focal: the principal point (default: the image centre)
    #[arg(long, value_name = "CX,CY", requires = "focal", value_parser = parse_point)]
    principal: Option<(f64, f64)>,
    /// Write the depth in metres: .pfm or .npy (float32, inf where unknown) or .png (16-bit
    /// millimetres, 0 where unknown or beyond 65.535 m). In batch mode (`infer --left-dir` or
    /// `--list`), a folder of one file per pair, named as its disparity, in --depth-format
    #[arg(long, value_name = "FILE|DIR")]
    depth: Option<PathBuf>,
    /// Batch mode: the depth files' format
    #[arg(long, default_value = "pfm", value_parser = ["pfm", "npy", "png"], requires = "depth")]
    depth_format: String,
    /// Write the points as a binary little-endian PLY (float x, y, z in metres in the left
    /// camera's frame: x right, y down, z forward; uchar red, green, blue from the left image).
    /// In batch mode, a folder of one .ply per pair
    #[arg(long, value_name = "FILE.ply|DIR")]
    ply: Option<PathBuf>,
    /// Drop pixels farther than this many metres (from --depth and --ply, as the two options
    /// below)
    #[arg(long, value_name = "M", allow_hyphen_values = true)]
    max_depth: Option<f64>,
    /// Drop pixels whose disparity plus doffs is below this many pixels, where one pixel of
    /// error more than doubles the depth
    #[arg(
        long,
        value_name = "PX",
        default_value_t = 1.0,
        allow_hyphen_values = true
    )]
    min_disparity: f64,
    /// Drop pixels whose disparity differs from a neighbour's by more than this many pixels:
    /// the blended disparities at depth edges, which land between the two surfaces
    #[arg(long, value_name = "PX", allow_hyphen_values = true)]
    max_jump: Option<f32>,
}

fn parse_point(text: &str) -> Result<(f64, f64), String> {
    let (x, y) = text
        .split_once(',')
        .ok_or_else(|| format!("expected CX,CY, got `{text}`"))?;
    let v = |t: &str| {
        t.trim()
            .parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
            .ok_or_else(|| format!("`{t}` is not a number"))
    };
    Ok((v(x)?, v(y)?))
}

/// Where one pair's depth map and point cloud go.
pub struct Targets {
    pub depth: Option<PathBuf>,
    pub ply: Option<PathBuf>,
}

impl Targets {
    pub fn paths(&self) -> impl Iterator<Item = &Path> {
        self.depth.iter().chain(&self.ply).map(PathBuf::as_path)
    }
}

/// The files depth and point-cloud output write, encoded, with what to tell the user.
pub struct Encoded {
    pub files: Vec<(PathBuf, Vec<u8>)>,
    pub notes: Vec<String>,
}

impl CameraArgs {
    /// Whether any depth output is asked for.
    pub fn wanted(&self) -> bool {
        self.depth.is_some() || self.ply.is_some()
    }

    pub fn wants_colours(&self) -> bool {
        self.ply.is_some()
    }

    pub fn inputs(&self) -> Vec<&Path> {
        self.calib.iter().map(PathBuf::as_path).collect()
    }

    /// The depth and PLY files of one pair: the files given, or in batch mode the files named
    /// `stem` in the folders given.
    pub fn targets(&self, batch: Option<&str>) -> Targets {
        match batch {
            None => Targets {
                depth: self.depth.clone(),
                ply: self.ply.clone(),
            },
            Some(stem) => Targets {
                depth: self
                    .depth
                    .as_ref()
                    .map(|d| d.join(format!("{stem}.{}", self.depth_format))),
                ply: self.ply.as_ref().map(|d| d.join(format!("{stem}.ply"))),
            },
        }
    }

    /// In batch mode, makes the output folders.
    pub fn create_folders(&self) -> anyhow::Result<()> {
        for d in self.depth.iter().chain(&self.ply) {
            std::fs::create_dir_all(d).with_context(|| format!("cannot create {}", d.display()))?;
        }
        Ok(())
    }

    /// Refuses a camera given without an output, an output without a camera, and bad ranges,
    /// before any work is done. In batch mode --depth and --ply name folders.
    pub fn check(&self, batch: bool) -> anyhow::Result<()> {
        let camera = !self.calib.is_empty() || self.focal.is_some();
        if self.wanted() && !camera {
            bail!("--depth and --ply need the camera: --calib FILE, or --focal and --baseline");
        }
        if camera && !self.wanted() {
            bail!("a camera (--calib or --focal) is given but no --depth or --ply to write");
        }
        if let Some(p) = self.ply.as_ref().filter(|_| !batch) {
            if !p.extension().is_some_and(|e| e.eq_ignore_ascii_case("ply")) {
                bail!(
                    "{}: the point cloud is a PLY file; give a name ending in .ply",
                    p.display()
                );
            }
        }
        if let Some(d) = self.depth.as_ref().filter(|_| !batch) {
            let ext = d.extension().and_then(|e| e.to_str()).unwrap_or("");
            if !["pfm", "npy", "png"].contains(&ext.to_ascii_lowercase().as_str()) {
                bail!(
                    "{}: --depth writes .pfm or .npy (metres) or .png (16-bit millimetres)",
                    d.display()
                );
            }
        }
        if let Some(m) = self.max_depth {
            if !(m.is_finite() && m > 0.0) {
                bail!("--max-depth must be a positive number of metres, got {m}");
            }
        }
        if !(self.min_disparity.is_finite() && self.min_disparity > 0.0) {
            bail!(
                "--min-disparity must be a positive number of pixels, got {}",
                self.min_disparity
            );
        }
        if let Some(j) = self.max_jump {
            if !(j.is_finite() && j > 0.0) {
                bail!("--max-jump must be a positive number of pixels, got {j}");
            }
        }
        if self.calib_unit.is_some() && self.calib.is_empty() {
            bail!("--calib-unit applies to an OpenCV --calib file");
        }
        Ok(())
    }

    /// Reads and checks the calibration, once for a whole run.
    pub fn load(&self) -> anyhow::Result<Camera<'_>> {
        if self.focal.is_some() {
            return Ok(Camera {
                args: self,
                file: None,
            });
        }
        let files = CalibrationFiles::read(&self.calib)?;
        let unit = self.calib_unit.as_deref().and_then(LengthUnit::parse);
        let (rig, format) = calib::parse(&files.sources(), unit)?;
        let names = files.joined_names();
        if let (Some(given), Some(recorded)) = (self.calib_size, rig.size) {
            if given != recorded {
                bail!(
                    "{names}: the file records {}x{} but --calib-size says {}x{}",
                    recorded.0,
                    recorded.1,
                    given.0,
                    given.1
                );
            }
        }
        Ok(Camera {
            args: self,
            file: Some(CalibrationRig { rig, format, names }),
        })
    }
}

/// The calibration files of a run as read: their names (for messages) and texts.
pub struct CalibrationFiles {
    names: Vec<String>,
    texts: Vec<String>,
}

impl CalibrationFiles {
    /// Each a regular file within [`MAX_CALIB_BYTES`].
    pub fn read(paths: &[PathBuf]) -> anyhow::Result<CalibrationFiles> {
        let texts = paths
            .iter()
            .map(|p| {
                phasor_io::read_input_text(p, MAX_CALIB_BYTES)
                    .with_context(|| format!("cannot read calibration {}", p.display()))
            })
            .collect::<anyhow::Result<Vec<String>>>()?;
        let names = paths.iter().map(|p| p.display().to_string()).collect();
        Ok(CalibrationFiles { names, texts })
    }

    pub fn sources(&self) -> Vec<Source<'_>> {
        self.names
            .iter()
            .zip(&self.texts)
            .map(|(name, text)| Source { name, text })
            .collect()
    }

    /// `intrinsics.yml + extrinsics.yml`, as messages name the files together.
    pub fn joined_names(&self) -> String {
        self.names.join(" + ")
    }
}

/// A calibration file's rig, at the size the file is for.
struct CalibrationRig {
    rig: Rig,
    format: calib::Format,
    names: String,
}

/// The camera arguments with their calibration read, ready for every pair of a run.
pub struct Camera<'a> {
    args: &'a CameraArgs,
    /// None for --focal/--baseline, whose principal point depends on the pair's size.
    file: Option<CalibrationRig>,
}

impl Camera<'_> {
    pub fn wants_colours(&self) -> bool {
        self.args.wants_colours()
    }

    /// The rig for a pair of `width` x `height`, with a line saying where it came from.
    fn rig(&self, width: usize, height: usize) -> anyhow::Result<(Rig, String)> {
        let a = self.args;
        let Some(CalibrationRig { rig, format, names }) = &self.file else {
            let (f, b) = (a.focal.unwrap_or_default(), a.baseline.unwrap_or_default());
            let rig = calib::from_numbers(f, b, a.doffs, a.principal, (width, height))?;
            return Ok((rig, "--focal/--baseline".to_string()));
        };
        let scaled = rig.for_image(width, height, a.calib_size, names)?;
        let how = match a.calib_size.or(rig.size) {
            Some((w, h)) if (w, h) != (width, height) => {
                format!("{format}, scaled from {w}x{h} to {width}x{height}")
            }
            Some(_) => format!("{format}, at its size"),
            None => format!("{format}, taken to be at the pair's size"),
        };
        Ok((scaled, format!("{names} ({how})")))
    }

    /// Whether this camera fits a pair of `width` x `height` (a calibration refuses a crop or
    /// another aspect), so that a run can be refused before the model loads.
    pub fn check_size(&self, width: usize, height: usize) -> anyhow::Result<()> {
        self.rig(width, height).map(|_| ())
    }

    /// Encodes the asked-for depth map and point cloud of `disparity`, coloured by `left_rgb`
    /// (8-bit RGB, row-major, the disparity's size) when a PLY is asked for.
    pub fn encode(
        &self,
        disparity: &Disparity,
        left_rgb: Option<&[u8]>,
        targets: &Targets,
    ) -> anyhow::Result<Encoded> {
        let a = self.args;
        if disparity.width == 0 || disparity.height == 0 {
            bail!(
                "the disparity is {}x{}: an empty map has no depth",
                disparity.width,
                disparity.height
            );
        }
        let (rig, from) = self.rig(disparity.width, disparity.height)?;
        let range = DepthRange {
            min_disparity: a.min_disparity,
            max_depth: a.max_depth.unwrap_or(f64::INFINITY),
        };
        let mut depth = cloud::depth_map(&rig, &disparity.data, range);
        let mut notes = vec![format!(
            "camera: fx {:.3} px, fy {:.3} px, principal point ({:.2}, {:.2}), baseline {:.6} m, \
             doffs {:.3} px, from {from}",
            rig.fx, rig.fy, rig.cx, rig.cy, rig.baseline, rig.doffs
        )];
        if let Some(jump) = a.max_jump {
            let dropped = cloud::drop_jumps(&mut depth, &disparity.data, disparity.width, jump);
            notes.push(format!(
                "--max-jump {jump}: dropped {dropped} pixels at depth edges"
            ));
        }
        // the files hold float32: a depth beyond its range would be written as inf (the depth
        // files' "unknown", and no PLY coordinate at all), one below it as 0 m
        let outside = |z: f64| {
            !z.is_finite() || z.abs() > f32::MAX as f64 || z.abs() < f32::MIN_POSITIVE as f64
        };
        if let Some((i, z)) = depth
            .iter()
            .enumerate()
            .find_map(|(i, z)| z.filter(|z| outside(*z)).map(|z| (i, z)))
        {
            bail!(
                "the depth at pixel ({}, {}) is {z:e} m, outside float32's range: the camera's \
                 f x baseline ({:e} px m, from {from}) is out of any rig's range",
                i % disparity.width,
                i / disparity.width,
                rig.fx * rig.baseline
            );
        }
        let (known, lo, hi) = depth
            .iter()
            .flatten()
            .fold((0usize, f64::INFINITY, 0f64), |(n, lo, hi), z| {
                (n + 1, lo.min(*z), hi.max(*z))
            });
        notes.push(if known == 0 {
            "no pixel has a depth in range".to_string()
        } else {
            format!(
                "{:.1}% of pixels have a depth, {lo:.3} m to {hi:.3} m",
                100.0 * known as f64 / depth.len() as f64
            )
        });
        let mut files = Vec::new();
        if let Some(path) = &targets.depth {
            let (bytes, lost) =
                cloud::encode_depth(path, disparity.width, disparity.height, &depth)?;
            if lost > 0 {
                notes.push(format!(
                    "{}: {lost} depths outside 1..65535 mm are stored as unknown (0); .pfm or .npy \
                     keep them",
                    path.display()
                ));
            }
            files.push((path.clone(), bytes));
        }
        if let Some(path) = &targets.ply {
            let rgb = left_rgb.context("a point cloud needs the left image's colours")?;
            let points = cloud::points(&rig, disparity.width, &depth, rgb);
            if let Some(p) = points.iter().find(|p| !p.xyz.iter().all(|v| v.is_finite())) {
                bail!(
                    "a point of the cloud is {:?} m, outside float32's range: the camera (fx {:e}, \
                     fy {:e} px, from {from}) is out of any rig's range",
                    p.xyz,
                    rig.fx,
                    rig.fy
                );
            }
            let comment = format!(
                "phasor: fx {} fy {} cx {} cy {} baseline {} m doffs {}",
                rig.fx, rig.fy, rig.cx, rig.cy, rig.baseline, rig.doffs
            );
            notes.push(format!("{}: {} points", path.display(), points.len()));
            files.push((path.clone(), cloud::encode_ply(&points, &comment)));
        }
        Ok(Encoded { files, notes })
    }
}

/// The left image as 8-bit RGB, row-major, from the [1, 3, H, W] array the model reads.
pub fn rgb_bytes(image: &ndarray::Array4<f32>) -> Vec<u8> {
    let (h, w) = (image.shape()[2], image.shape()[3]);
    let mut out = Vec::with_capacity(h * w * 3);
    for y in 0..h {
        for x in 0..w {
            for c in 0..3 {
                out.push(image[[0, c, y, x]].round().clamp(0.0, 255.0) as u8);
            }
        }
    }
    out
}

/// Writes every encoded file or none, then says what was written.
pub fn write_all(encoded: &Encoded) -> anyhow::Result<()> {
    let files: Vec<(&Path, &[u8])> = encoded
        .files
        .iter()
        .map(|(p, b)| (p.as_path(), b.as_slice()))
        .collect();
    crate::write_all_or_nothing(&files)?;
    for n in &encoded.notes {
        eprintln!("{n}");
    }
    Ok(())
}
