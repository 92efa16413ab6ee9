//! Disparity files as the benchmarks store them.
//!
//! - PFM (Middlebury, ETH3D, Scene Flow): `Pf` (1 channel) or `PF` (3, the first is read), width
//!   and height, then a scale whose sign is the byte order (negative: little-endian); rows are
//!   stored bottom to top. Infinity marks an unknown disparity.
//! - KITTI 16-bit PNG: disparity = value / 256; 0 marks an unknown disparity.
//! - `.npy` (through ndarray-npy): float32 or float64, C or Fortran order, shape (H, W),
//!   (1, H, W) or (1, 1, H, W); NaN and infinity mark unknown values.
//!
//! Writers are atomic (temporary file, then rename). The encoders are public so that depth maps
//! (`phasor_geometry::cloud::encode_depth`) are written in the same formats.

use std::path::{Path, PathBuf};

/// A disparity map in row-major order, top row first; unknown pixels are `f32::INFINITY`.
#[derive(Clone, Debug, PartialEq)]
pub struct Disparity {
    pub width: usize,
    pub height: usize,
    pub data: Vec<f32>,
}

impl Disparity {
    pub fn new(width: usize, height: usize, data: Vec<f32>) -> Disparity {
        assert_eq!(
            width * height,
            data.len(),
            "disparity data does not fill {width}x{height}"
        );
        Disparity {
            width,
            height,
            data,
        }
    }

    pub fn at(&self, x: usize, y: usize) -> f32 {
        self.data[y * self.width + x]
    }
}

#[derive(Debug, thiserror::Error)]
pub enum FormatError {
    #[error("cannot read {}: {error}", path.display())]
    Io {
        path: PathBuf,
        error: std::io::Error,
    },
    #[error("cannot write {}: {error}", path.display())]
    Write {
        path: PathBuf,
        error: std::io::Error,
    },
    #[error("{}: {message}", path.display())]
    Invalid { path: PathBuf, message: String },
    #[error("{}: unknown disparity format; use .pfm, .png (KITTI 16-bit) or .npy", path.display())]
    UnknownFormat { path: PathBuf },
}

fn invalid(path: &Path, message: impl Into<String>) -> FormatError {
    FormatError::Invalid {
        path: path.to_path_buf(),
        message: message.into(),
    }
}

/// `path`'s extension in lower case ("" without one): what picks a format.
pub fn extension(path: &Path) -> String {
    path.extension()
        .and_then(|e| e.to_str())
        .unwrap_or("")
        .to_ascii_lowercase()
}

/// Reads a disparity file, choosing the format by extension.
pub fn read_disparity(path: &Path) -> Result<Disparity, FormatError> {
    match extension(path).as_str() {
        "pfm" => read_pfm(path),
        "png" => read_kitti_png(path),
        "npy" => read_npy(path),
        _ => Err(FormatError::UnknownFormat {
            path: path.to_path_buf(),
        }),
    }
}

/// Writes a disparity file, choosing the format by extension.
pub fn write_disparity(path: &Path, d: &Disparity) -> Result<(), FormatError> {
    write_bytes(path, &encode_disparity(path, d)?)
}

/// The bytes of a disparity file in the format `path`'s extension names, for callers that write
/// it together with other files ([`phasor_io::write_atomic_all`]).
pub fn encode_disparity(path: &Path, d: &Disparity) -> Result<Vec<u8>, FormatError> {
    match extension(path).as_str() {
        "pfm" => Ok(encode_pfm(d)),
        "png" => encode_kitti_png(path, d),
        "npy" => Ok(encode_npy(d)),
        _ => Err(FormatError::UnknownFormat {
            path: path.to_path_buf(),
        }),
    }
}

/// The longest side of a disparity file, mask or image any tool reads: the project's one limit.
pub const MAX_SIDE: usize = phasor_io::MAX_SIDE;

/// The most pixels a disparity or mask file may declare: 2^28 (16384 x 16384), far beyond any
/// benchmark's images, so that a forged header cannot make a reader allocate without bound.
pub const MAX_PIXELS: usize = MAX_SIDE * MAX_SIDE;

/// `width * height` if it is within [`MAX_PIXELS`], else why not.
fn checked_pixels(path: &Path, width: usize, height: usize) -> Result<usize, FormatError> {
    match width.checked_mul(height) {
        Some(n) if n <= MAX_PIXELS => Ok(n),
        _ => Err(invalid(
            path,
            format!(
                "{width}x{height} is more than the {MAX_PIXELS} pixels a disparity file may have"
            ),
        )),
    }
}

/// The image crate's limits for reading `path`: at most [`MAX_PIXELS`] and [`MAX_SIDE`] per side.
pub fn open_image(path: &Path) -> Result<image::DynamicImage, FormatError> {
    let bytes = read_bytes(path)?;
    let mut reader = image::ImageReader::new(std::io::Cursor::new(bytes))
        .with_guessed_format()
        .map_err(|error| FormatError::Io {
            path: path.to_path_buf(),
            error,
        })?;
    let mut limits = image::Limits::default();
    limits.max_image_width = Some(MAX_SIDE as u32);
    limits.max_image_height = Some(MAX_SIDE as u32);
    // 16-bit RGBA at the pixel limit, with the decoder's own buffers
    limits.max_alloc = Some((MAX_PIXELS as u64) * 8 + (64 << 20));
    reader.limits(limits);
    reader
        .decode()
        .map_err(|e| invalid(path, format!("cannot decode image: {e}")))
}

/// The largest disparity or image file read: [`MAX_PIXELS`] of 16-bit RGBA (8 bytes a pixel,
/// more than float32 PFM or npy take) and room for headers.
pub const MAX_FILE_BYTES: u64 = (MAX_PIXELS as u64) * 8 + (1 << 20);

/// A regular file of at most [`MAX_FILE_BYTES`]: a FIFO or a device named as a disparity or an
/// image is refused, not waited on.
fn read_bytes(path: &Path) -> Result<Vec<u8>, FormatError> {
    phasor_io::read_input(path, MAX_FILE_BYTES).map_err(|error| FormatError::Io {
        path: path.to_path_buf(),
        error,
    })
}

fn write_bytes(path: &Path, bytes: &[u8]) -> Result<(), FormatError> {
    phasor_io::write_atomic(path, bytes).map_err(|error| FormatError::Write {
        path: path.to_path_buf(),
        error,
    })
}

/// The next whitespace-separated header token, and the position after it.
fn token(bytes: &[u8], mut pos: usize) -> Option<(&str, usize)> {
    while pos < bytes.len() && bytes[pos].is_ascii_whitespace() {
        pos += 1;
    }
    let start = pos;
    while pos < bytes.len() && !bytes[pos].is_ascii_whitespace() {
        pos += 1;
    }
    (pos > start)
        .then(|| (std::str::from_utf8(&bytes[start..pos]).ok(), pos))
        .and_then(|(t, p)| t.map(|t| (t, p)))
}

/// The first bytes of `path`, to check its magic before the whole file is read.
fn read_head(path: &Path, n: usize) -> Result<Vec<u8>, FormatError> {
    phasor_io::read_input_head(path, n).map_err(|error| FormatError::Io {
        path: path.to_path_buf(),
        error,
    })
}

pub fn read_pfm(path: &Path) -> Result<Disparity, FormatError> {
    let bad = |m: &str| invalid(path, format!("not a PFM file: {m}"));
    let head = read_head(path, 2)?;
    if head.is_empty() {
        return Err(bad("empty"));
    }
    if head != b"Pf" && head != b"PF" {
        return Err(bad("it does not start with Pf or PF"));
    }
    let bytes = read_bytes(path)?;
    let (magic, p) = token(&bytes, 0).ok_or_else(|| bad("empty"))?;
    let channels = match magic {
        "Pf" => 1,
        "PF" => 3,
        _ => return Err(bad("it does not start with Pf or PF")),
    };
    let (w, p) = token(&bytes, p).ok_or_else(|| bad("no width"))?;
    let (h, p) = token(&bytes, p).ok_or_else(|| bad("no height"))?;
    let (scale, p) = token(&bytes, p).ok_or_else(|| bad("no scale"))?;
    let width: usize = w.parse().map_err(|_| bad("bad width"))?;
    let height: usize = h.parse().map_err(|_| bad("bad height"))?;
    let scale: f32 = scale.parse().map_err(|_| bad("bad scale"))?;
    if scale == 0.0 || !scale.is_finite() {
        return Err(bad("scale must be non-zero"));
    }
    // exactly one whitespace byte ends the header
    let start = p + 1;
    let need = checked_pixels(path, width, height)? * channels * 4;
    if bytes.len().saturating_sub(start) < need {
        return Err(invalid(
            path,
            format!(
                "{width}x{height} PFM needs {need} data bytes, the file has {}",
                bytes.len().saturating_sub(start)
            ),
        ));
    }
    let little = scale < 0.0;
    let mut data = vec![0f32; width * height];
    for row in 0..height {
        // stored bottom to top
        let y = height - 1 - row;
        for x in 0..width {
            let o = start + 4 * ((row * width + x) * channels);
            let b = [bytes[o], bytes[o + 1], bytes[o + 2], bytes[o + 3]];
            data[y * width + x] = if little {
                f32::from_le_bytes(b)
            } else {
                f32::from_be_bytes(b)
            };
        }
    }
    Ok(Disparity {
        width,
        height,
        data,
    })
}

/// Writes a little-endian grayscale PFM (scale -1).
pub fn write_pfm(path: &Path, d: &Disparity) -> Result<(), FormatError> {
    write_bytes(path, &encode_pfm(d))
}

/// The bytes [`write_pfm`] writes.
pub fn encode_pfm(d: &Disparity) -> Vec<u8> {
    let mut out = format!("Pf\n{} {}\n-1\n", d.width, d.height).into_bytes();
    for row in (0..d.height).rev() {
        for v in &d.data[row * d.width..(row + 1) * d.width] {
            out.extend_from_slice(&v.to_le_bytes());
        }
    }
    out
}

pub fn read_kitti_png(path: &Path) -> Result<Disparity, FormatError> {
    let img = open_image(path)?;
    let gray = match img {
        image::DynamicImage::ImageLuma16(g) => g,
        other => {
            return Err(invalid(
                path,
                format!(
                    "a KITTI disparity PNG is 16-bit grayscale, this one is {:?}",
                    other.color()
                ),
            ))
        }
    };
    let (w, h) = gray.dimensions();
    let data = gray
        .into_raw()
        .into_iter()
        .map(|v| {
            if v == 0 {
                f32::INFINITY
            } else {
                v as f32 / 256.0
            }
        })
        .collect();
    Ok(Disparity {
        width: w as usize,
        height: h as usize,
        data,
    })
}

/// Writes a KITTI 16-bit PNG: round(d * 256), clamped to 1..65535 (a valid 0 becomes 1/256, as
/// 0 means unknown); unknown and negative values as 0.
pub fn write_kitti_png(path: &Path, d: &Disparity) -> Result<(), FormatError> {
    write_bytes(path, &encode_kitti_png(path, d)?)
}

fn encode_kitti_png(path: &Path, d: &Disparity) -> Result<Vec<u8>, FormatError> {
    let raw: Vec<u16> = d
        .data
        .iter()
        .map(|&v| {
            if v.is_finite() && v >= 0.0 {
                (v * 256.0).round().clamp(1.0, 65535.0) as u16
            } else {
                0
            }
        })
        .collect();
    encode_png16(path, d.width, d.height, raw)
}

/// A 16-bit grey PNG of `raw`, row-major `width` x `height`; `path` only names it in errors.
pub fn encode_png16(
    path: &Path,
    width: usize,
    height: usize,
    raw: Vec<u16>,
) -> Result<Vec<u8>, FormatError> {
    let img = image::ImageBuffer::<image::Luma<u16>, _>::from_raw(width as u32, height as u32, raw)
        .expect("buffer fits");
    let mut bytes = Vec::new();
    img.write_to(
        &mut std::io::Cursor::new(&mut bytes),
        image::ImageFormat::Png,
    )
    .map_err(|e| invalid(path, e.to_string()))?;
    Ok(bytes)
}

/// Reads a float32 or float64 `.npy` (either byte order, C or Fortran order) of shape (H, W),
/// (1, H, W) or (1, 1, H, W), through ndarray-npy. The magic is checked before the file is read,
/// and the header's shape against the pixel limit and the file's length before the data is
/// allocated.
pub fn read_npy(path: &Path) -> Result<Disparity, FormatError> {
    use ndarray_npy::npy::header::{Header, ReadHeaderError};
    use ndarray_npy::{ReadNpyError, ReadNpyExt};
    let bad = |m: String| invalid(path, format!("not a supported .npy file: {m}"));
    // the magic first: a large file of something else is refused before it is read
    if read_head(path, 6)? != b"\x93NUMPY" {
        return Err(bad("missing the \\x93NUMPY magic".into()));
    }
    let bytes = read_bytes(path)?;
    let mut cursor = std::io::Cursor::new(&bytes[..]);
    let header = Header::from_reader(&mut cursor).map_err(|e| match e {
        ReadHeaderError::Io(io) if io.kind() == std::io::ErrorKind::UnexpectedEof => bad(format!(
            "the header is cut short (the file has {} bytes)",
            bytes.len()
        )),
        e => bad(e.to_string()),
    })?;
    let start = cursor.position() as usize;
    let descr = match &header.type_descriptor {
        py_literal::Value::String(d) => d.as_str(),
        other => return Err(bad(format!("dtype {other}; float32 or float64 is read"))),
    };
    let size = match descr {
        "<f4" | ">f4" => 4,
        "<f8" | ">f8" => 8,
        d => return Err(bad(format!("dtype '{d}'; float32 or float64 is read"))),
    };
    let (h, w) = match header.shape.as_slice() {
        [h, w] | [1, h, w] | [1, 1, h, w] => (*h, *w),
        other => {
            return Err(bad(format!(
                "shape {other:?}; (H, W), (1, H, W) or (1, 1, H, W) is read"
            )))
        }
    };
    // before ndarray-npy allocates the shape the header declares
    let need = checked_pixels(path, w, h)? * size;
    let have = bytes.len() - start;
    if have < need {
        return Err(invalid(
            path,
            format!("{h}x{w} needs {need} data bytes, the file has {have}"),
        ));
    }
    let read_err = |e: ReadNpyError| bad(e.to_string());
    let values: Vec<f32> = if size == 4 {
        let a = ndarray::ArrayD::<f32>::read_npy(&bytes[..]).map_err(read_err)?;
        a.iter().copied().collect()
    } else {
        let a = ndarray::ArrayD::<f64>::read_npy(&bytes[..]).map_err(read_err)?;
        a.iter().map(|&v| v as f32).collect()
    };
    let data = values
        .into_iter()
        .map(|v| if v.is_nan() { f32::INFINITY } else { v })
        .collect();
    Ok(Disparity {
        width: w,
        height: h,
        data,
    })
}

/// Writes a float32 (H, W) `.npy` (format 1.0).
pub fn write_npy(path: &Path, d: &Disparity) -> Result<(), FormatError> {
    write_bytes(path, &encode_npy(d))
}

/// The bytes [`write_npy`] writes.
pub fn encode_npy(d: &Disparity) -> Vec<u8> {
    use ndarray_npy::WriteNpyExt;
    let array = ndarray::ArrayView2::from_shape((d.height, d.width), &d.data)
        .expect("a disparity's data fills its size");
    let mut out = Vec::with_capacity(128 + 4 * d.data.len());
    array
        .write_npy(&mut out)
        .expect("writing to memory does not fail");
    out
}

/// An 8-bit mask (Middlebury/ETH3D `mask0nocc.png`, KITTI masks): `true` where the pixel counts.
/// Middlebury and ETH3D mark non-occluded pixels 255 and occluded ones 128.
pub fn read_mask(
    path: &Path,
    keep: impl Fn(u8) -> bool,
) -> Result<(usize, usize, Vec<bool>), FormatError> {
    let img = open_image(path)?;
    let g = img.to_luma8();
    let (w, h) = g.dimensions();
    Ok((
        w as usize,
        h as usize,
        g.into_raw().into_iter().map(keep).collect(),
    ))
}
