//! Stereo camera geometry: the calibration files users have, depth from disparity, and point
//! clouds.
//!
//! - [`calib`] reads Middlebury's `calib.txt`, KITTI's `calib_cam_to_cam.txt` (and the odometry
//!   `calib.txt`), and OpenCV's stereo YAML or XML, into one [`Rig`].
//! - [`Rig`] turns a disparity into depth and points, and scales itself to a resized pair.
//! - [`cloud`] makes the depth map and the coloured point cloud, and encodes them (PFM, npy or
//!   16-bit PNG depth files; binary PLY).
//! - [`rectify`] rectifies a calibrated, unrectified pair (Bouguet's method, as OpenCV's
//!   `stereoRectify`), from the cameras [`calib::stereo_rig`] reads.

pub mod calib;
pub mod cloud;
pub mod rectify;
mod rig;

pub use rig::Rig;

use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum GeometryError {
    #[error("cannot read {}: {error}", path.display())]
    Io {
        path: PathBuf,
        error: std::io::Error,
    },
    /// A field that is missing, malformed or impossible; `file` names the file (or the flags).
    #[error("{file}: {field}: {message}")]
    Field {
        file: String,
        field: String,
        message: String,
    },
    /// A file that is not a calibration this crate reads.
    #[error("{file}: {message}")]
    Format { file: String, message: String },
}

impl GeometryError {
    pub(crate) fn field(
        source: &str,
        field: impl Into<String>,
        message: impl Into<String>,
    ) -> GeometryError {
        GeometryError::Field {
            file: source.to_string(),
            field: field.into(),
            message: message.into(),
        }
    }

    pub(crate) fn format(source: &str, message: impl Into<String>) -> GeometryError {
        GeometryError::Format {
            file: source.to_string(),
            message: message.into(),
        }
    }
}
