//! A rectified stereo rig: what turns a disparity into depth and points.

use crate::GeometryError;

/// The left camera of a rectified, horizontal pair, and the pair's baseline.
///
/// Depth is `Z = fx * baseline / (d + doffs)`; a pixel (x, y) at depth Z is the point
/// `((x - cx) Z / fx, (y - cy) Z / fy, Z)` in the left camera's frame (x right, y down, z forward,
/// as OpenCV's). Pixel centres are at integer coordinates.
#[derive(Clone, Debug, PartialEq)]
pub struct Rig {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    /// The distance between the two optical centres, in metres.
    pub baseline: f64,
    /// The right principal point's x minus the left's, in pixels (Middlebury's `doffs`).
    pub doffs: f64,
    /// The image size (width, height) the calibration is for, where its file records it.
    pub size: Option<(usize, usize)>,
}

/// How far the width and height ratios may differ for a resize to count as uniform: 1%, which
/// covers rounding an odd side (1110 rows to a third is 370, 1282 columns is 427.3, 0.08% apart)
/// and refuses a crop or a change of aspect.
const ASPECT_TOLERANCE: f64 = 0.01;

impl Rig {
    /// Checks that the numbers describe a camera: finite, positive focal lengths and baseline.
    pub fn validated(self, source: &str) -> Result<Rig, GeometryError> {
        let fields = [
            ("fx", self.fx),
            ("fy", self.fy),
            ("cx", self.cx),
            ("cy", self.cy),
            ("baseline", self.baseline),
            ("doffs", self.doffs),
        ];
        for (name, v) in fields {
            if !v.is_finite() {
                return Err(GeometryError::field(
                    source,
                    name,
                    format!("{v} is not finite"),
                ));
            }
        }
        for (name, v) in [("fx", self.fx), ("fy", self.fy)] {
            if v <= 0.0 {
                return Err(GeometryError::field(
                    source,
                    name,
                    format!("the focal length must be positive, got {v}"),
                ));
            }
        }
        if self.baseline <= 0.0 {
            return Err(GeometryError::field(
                source,
                "baseline",
                format!(
                    "the baseline must be positive (the right camera to the right of the left), \
                     got {} m",
                    self.baseline
                ),
            ));
        }
        if let Some((w, h)) = self.size {
            if w == 0 || h == 0 {
                return Err(GeometryError::field(
                    source,
                    "size",
                    format!("the image size {w}x{h} is empty"),
                ));
            }
        }
        Ok(self)
    }

    /// The rig for images of `width` x `height`, scaled when they were resized from the size the
    /// calibration is for (`calibrated`, else the size its file records; with neither, the
    /// calibration is taken as the images'). Focal lengths, principal points and doffs scale with
    /// the ratios, about pixel centres (`c' = (c + 0.5) s - 0.5`, as an area or bilinear resize
    /// maps them); the baseline does not change.
    pub fn for_image(
        &self,
        width: usize,
        height: usize,
        calibrated: Option<(usize, usize)>,
        source: &str,
    ) -> Result<Rig, GeometryError> {
        let Some((w0, h0)) = calibrated.or(self.size) else {
            return Ok(self.clone());
        };
        if (w0, h0) == (width, height) {
            return Ok(Rig {
                size: Some((width, height)),
                ..self.clone()
            });
        }
        let sx = width as f64 / w0 as f64;
        let sy = height as f64 / h0 as f64;
        if (sx / sy - 1.0).abs() > ASPECT_TOLERANCE {
            return Err(GeometryError::field(
                source,
                "size",
                format!(
                    "the calibration is for {w0}x{h0} images but the pair is {width}x{height}: \
                     not a uniform resize (x {sx:.4}, y {sy:.4}); crop or resize the pair as \
                     the calibration was made, or calibrate at this size"
                ),
            ));
        }
        Ok(Rig {
            fx: self.fx * sx,
            fy: self.fy * sy,
            cx: (self.cx + 0.5) * sx - 0.5,
            cy: (self.cy + 0.5) * sy - 0.5,
            baseline: self.baseline,
            doffs: self.doffs * sx,
            size: Some((width, height)),
        })
    }

    /// The depth in metres of a disparity `d` (pixels), or None where `d + doffs` is below
    /// `min_disparity` or `d` is not finite.
    pub fn depth(&self, d: f32, min_disparity: f64) -> Option<f64> {
        if !d.is_finite() {
            return None;
        }
        let shifted = d as f64 + self.doffs;
        (shifted >= min_disparity && shifted > 0.0).then(|| self.fx * self.baseline / shifted)
    }

    /// The point in the left camera's frame (metres) seen at pixel (x, y) at depth `z`.
    pub fn point(&self, x: f64, y: f64, z: f64) -> [f64; 3] {
        [(x - self.cx) * z / self.fx, (y - self.cy) * z / self.fy, z]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rig() -> Rig {
        Rig {
            fx: 1000.0,
            fy: 1000.0,
            cx: 319.5,
            cy: 239.5,
            baseline: 0.1,
            doffs: 2.0,
            size: Some((640, 480)),
        }
    }

    #[test]
    fn depth_and_points_by_hand() {
        let r = rig();
        // 1000 * 0.1 / (48 + 2) = 2 m
        assert_eq!(r.depth(48.0, 1.0), Some(2.0));
        assert_eq!(r.depth(f32::INFINITY, 1.0), None);
        assert_eq!(
            r.depth(-1.5, 1.0),
            None,
            "d + doffs = 0.5: positive but below 1 px"
        );
        assert_eq!(r.depth(-1.5, 0.0), Some(200.0));
        assert_eq!(r.depth(-2.0, 0.0), None, "d + doffs = 0: at infinity");
        assert_eq!(r.point(419.5, 139.5, 2.0), [0.2, -0.2, 2.0]);
    }

    #[test]
    fn halving_scales_about_pixel_centres() {
        let half = rig().for_image(320, 240, None, "t").unwrap();
        assert_eq!(half.fx, 500.0);
        // the centre of a 640-wide image (319.5) is the centre of a 320-wide one (159.5)
        assert_eq!(half.cx, 159.5);
        assert_eq!(half.cy, 119.5);
        assert_eq!(half.doffs, 1.0);
        assert_eq!(half.baseline, 0.1);
        // a point keeps its depth: disparity halves with the image
        assert_eq!(rig().depth(48.0, 1.0), half.depth(24.0, 1.0));
    }

    #[test]
    fn a_crop_is_refused_naming_both_sizes() {
        let e = rig().for_image(640, 400, None, "calib.txt").unwrap_err();
        let m = e.to_string();
        assert!(
            m.contains("calib.txt") && m.contains("640x480") && m.contains("640x400"),
            "{m}"
        );
        // without a recorded size the calibration is the images'
        let no_size = Rig {
            size: None,
            ..rig()
        };
        assert_eq!(no_size.for_image(64, 40, None, "t").unwrap().fx, 1000.0);
        // a given size wins over none
        assert_eq!(
            no_size
                .for_image(320, 240, Some((640, 480)), "t")
                .unwrap()
                .fx,
            500.0
        );
    }

    #[test]
    fn impossible_cameras_are_refused_by_field() {
        let bad = Rig {
            baseline: -0.1,
            ..rig()
        }
        .validated("calib.txt")
        .unwrap_err();
        assert!(bad.to_string().contains("baseline"), "{bad}");
        let bad = Rig { fy: 0.0, ..rig() }.validated("calib.txt").unwrap_err();
        assert!(bad.to_string().contains("fy"), "{bad}");
        let bad = Rig {
            cx: f64::NAN,
            ..rig()
        }
        .validated("calib.txt")
        .unwrap_err();
        assert!(bad.to_string().contains("cx"), "{bad}");
    }

    #[test]
    fn an_anisotropic_camera_off_centre() {
        // fx != fy and a principal point far from the centre: each axis uses its own
        let r = Rig {
            fx: 800.0,
            fy: 600.0,
            cx: 100.25,
            cy: 300.75,
            baseline: 0.2,
            doffs: 3.0,
            size: Some((640, 480)),
        };
        // Z = 800 * 0.2 / (77 + 3) = 2 m; X = (500.25 - 100.25) 2 / 800, Y = (0.75 - 300.75) 2 / 600
        assert_eq!(r.depth(77.0, 1.0), Some(2.0));
        assert_eq!(r.point(500.25, 0.75, 2.0), [1.0, -1.0, 2.0]);
        // three quarters: each focal length, principal point and doffs by its own axis
        let s = r.for_image(480, 360, None, "t").unwrap();
        assert_eq!((s.fx, s.fy), (600.0, 450.0));
        assert_eq!(s.cx, (100.25 + 0.5) * 0.75 - 0.5);
        assert_eq!(s.cy, (300.75 + 0.5) * 0.75 - 0.5);
        assert_eq!((s.doffs, s.baseline), (2.25, 0.2));
        assert_eq!(s.size, Some((480, 360)));
        // a third of 1282x1110 rounds to 427x370: x and y scale by their own ratios
        let odd = Rig {
            size: Some((1282, 1110)),
            ..r
        }
        .for_image(427, 370, None, "t")
        .unwrap();
        assert_eq!(odd.fx, 800.0 * (427.0 / 1282.0));
        assert_eq!(odd.fy, 600.0 * (370.0 / 1110.0));
        assert_eq!(odd.doffs, 3.0 * (427.0 / 1282.0));
    }

    #[test]
    fn values_on_each_threshold() {
        let r = rig();
        // d + doffs exactly at the minimum disparity is kept: 1000 * 0.1 / 1
        assert_eq!(r.depth(-1.0, 1.0), Some(100.0));
        assert_eq!(r.depth(-1.0, 1.0 + 1e-9), None);
        // a resize within 1% of uniform is one (0.9% here), beyond it a crop (1.1%)
        let square = Rig {
            size: Some((1000, 1000)),
            ..rig()
        };
        assert!(square.for_image(1009, 1000, None, "t").is_ok());
        assert!(square.for_image(1000, 1009, None, "t").is_ok());
        assert!(square.for_image(1011, 1000, None, "t").is_err());
        assert!(square.for_image(1000, 1011, None, "t").is_err());
        // an empty recorded size, and a zero baseline, are refused; a tiny positive one is not
        assert!(Rig {
            size: Some((0, 480)),
            ..rig()
        }
        .validated("t")
        .is_err());
        assert!(Rig {
            baseline: 0.0,
            ..rig()
        }
        .validated("t")
        .is_err());
        assert!(Rig {
            baseline: 1e-300,
            ..rig()
        }
        .validated("t")
        .is_ok());
        assert!(Rig { fx: 0.0, ..rig() }.validated("t").is_err());
    }
}
