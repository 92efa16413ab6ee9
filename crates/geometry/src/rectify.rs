//! Rectification of a calibrated stereo pair by Bouguet's method, as OpenCV's `stereoRectify`
//! computes it (with its default `CALIB_ZERO_DISPARITY`), and the pixel maps of
//! `initUndistortRectifyMap` with bilinear resampling.
//!
//! Each camera is turned by half the rotation between them, then both by the rotation that
//! makes the baseline the x axis; the new cameras share one focal length (the mean of the two
//! vertical ones, as OpenCV 5 takes it) and one principal point, centred on the undistorted image
//! corners.

use crate::GeometryError;

pub type Mat3 = [[f64; 3]; 3];

/// A camera before rectification: the matrix K and OpenCV's distortion coefficients
/// (k1, k2, p1, p2[, k3[, k4, k5, k6[, s1, s2, s3, s4]]]), zeros where not given.
#[derive(Clone, Debug, PartialEq)]
pub struct Camera {
    pub k: Mat3,
    pub distortion: [f64; 12],
}

impl Camera {
    /// A camera from K and 0, 4, 5, 8, 12 or 14 coefficients (14 only with the tilt at zero:
    /// tilted sensors are not modelled).
    pub fn new(
        k: Mat3,
        coefficients: &[f64],
        source: &str,
        field: &str,
    ) -> Result<Camera, GeometryError> {
        if !matches!(coefficients.len(), 0 | 4 | 5 | 8 | 12 | 14) {
            return Err(GeometryError::field(
                source,
                field,
                format!(
                    "OpenCV has 4, 5, 8, 12 or 14 distortion coefficients, found {}",
                    coefficients.len()
                ),
            ));
        }
        if coefficients.len() == 14 && (coefficients[12] != 0.0 || coefficients[13] != 0.0) {
            return Err(GeometryError::field(
                source,
                field,
                "a tilted sensor (tau_x, tau_y not zero) is not supported",
            ));
        }
        let mut distortion = [0.0; 12];
        for (d, c) in distortion.iter_mut().zip(coefficients) {
            *d = *c;
        }
        Ok(Camera { k, distortion })
    }

    /// Normalised, undistorted coordinates of pixel (u, v): OpenCV's `undistortPoints`, which
    /// inverts the distortion by 5 fixed-point iterations.
    fn undistort(&self, u: f64, v: f64) -> (f64, f64) {
        let [k1, k2, p1, p2, k3, k4, k5, k6, s1, s2, s3, s4] = self.distortion;
        let (fx, fy, cx, cy) = (self.k[0][0], self.k[1][1], self.k[0][2], self.k[1][2]);
        // K may have skew: invert its upper triangle
        let skew = self.k[0][1];
        let y0 = (v - cy) / fy;
        let x0 = (u - cx - skew * y0) / fx;
        let (mut x, mut y) = (x0, y0);
        for _ in 0..5 {
            let r2 = x * x + y * y;
            let icdist =
                (1.0 + ((k6 * r2 + k5) * r2 + k4) * r2) / (1.0 + ((k3 * r2 + k2) * r2 + k1) * r2);
            if icdist < 0.0 {
                return (x0, y0);
            }
            let dx = 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x) + s1 * r2 + s2 * r2 * r2;
            let dy = p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y + s3 * r2 + s4 * r2 * r2;
            x = (x0 - dx) * icdist;
            y = (y0 - dy) * icdist;
        }
        (x, y)
    }

    /// The pixel that normalised coordinates (x, y) are imaged at, distortion included.
    fn distort(&self, x: f64, y: f64) -> (f64, f64) {
        let [k1, k2, p1, p2, k3, k4, k5, k6, s1, s2, s3, s4] = self.distortion;
        let (x2, y2) = (x * x, y * y);
        let r2 = x2 + y2;
        let xy2 = 2.0 * x * y;
        let kr = (1.0 + ((k3 * r2 + k2) * r2 + k1) * r2) / (1.0 + ((k6 * r2 + k5) * r2 + k4) * r2);
        let xd = x * kr + p1 * xy2 + p2 * (r2 + 2.0 * x2) + s1 * r2 + s2 * r2 * r2;
        let yd = y * kr + p1 * (r2 + 2.0 * y2) + p2 * xy2 + s3 * r2 + s4 * r2 * r2;
        (
            self.k[0][0] * xd + self.k[0][1] * yd + self.k[0][2],
            self.k[1][1] * yd + self.k[1][2],
        )
    }
}

/// A calibrated rig: the right camera sees a point X of the left camera's frame at `r X + t`.
#[derive(Clone, Debug, PartialEq)]
pub struct StereoRig {
    pub left: Camera,
    pub right: Camera,
    pub r: Mat3,
    pub t: [f64; 3],
}

/// What `stereoRectify` returns: the rotations and projections of the rectified cameras and the
/// reprojection matrix.
#[derive(Clone, Debug, PartialEq)]
pub struct Rectification {
    pub r1: Mat3,
    pub r2: Mat3,
    pub p1: [[f64; 4]; 3],
    pub p2: [[f64; 4]; 3],
    pub q: [[f64; 4]; 4],
}

pub fn mul(a: &Mat3, b: &Mat3) -> Mat3 {
    let mut out = [[0.0; 3]; 3];
    for (i, row) in out.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = (0..3).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    out
}

fn transpose(a: &Mat3) -> Mat3 {
    let mut out = [[0.0; 3]; 3];
    for (i, row) in a.iter().enumerate() {
        for (j, v) in row.iter().enumerate() {
            out[j][i] = *v;
        }
    }
    out
}

fn apply(a: &Mat3, v: [f64; 3]) -> [f64; 3] {
    [0, 1, 2].map(|i| a[i][0] * v[0] + a[i][1] * v[1] + a[i][2] * v[2])
}

fn inverse(a: &Mat3) -> Option<Mat3> {
    let c = |i: usize, j: usize| {
        let (r0, r1) = ((i + 1) % 3, (i + 2) % 3);
        let (c0, c1) = ((j + 1) % 3, (j + 2) % 3);
        a[r0][c0] * a[r1][c1] - a[r0][c1] * a[r1][c0]
    };
    let det = a[0][0] * c(0, 0) + a[0][1] * c(0, 1) + a[0][2] * c(0, 2);
    if det.abs() < 1e-300 {
        return None;
    }
    let mut out = [[0.0; 3]; 3];
    for (i, row) in out.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = c(j, i) / det;
        }
    }
    Some(out)
}

/// The rotation matrix of a rotation vector (axis times angle).
pub fn rotation_matrix(w: [f64; 3]) -> Mat3 {
    let theta = (w[0] * w[0] + w[1] * w[1] + w[2] * w[2]).sqrt();
    if theta < 1e-300 {
        return [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    }
    let [x, y, z] = w.map(|v| v / theta);
    let (s, c) = theta.sin_cos();
    let t = 1.0 - c;
    [
        [c + t * x * x, t * x * y - s * z, t * x * z + s * y],
        [t * x * y + s * z, c + t * y * y, t * y * z - s * x],
        [t * x * z - s * y, t * y * z + s * x, c + t * z * z],
    ]
}

/// The rotation vector of a rotation matrix.
pub fn rotation_vector(r: &Mat3) -> [f64; 3] {
    let v = [r[2][1] - r[1][2], r[0][2] - r[2][0], r[1][0] - r[0][1]];
    let s = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt() / 2.0;
    let c = ((r[0][0] + r[1][1] + r[2][2] - 1.0) / 2.0).clamp(-1.0, 1.0);
    if s < 1e-5 {
        if c > 0.0 {
            return [0.0; 3];
        }
        // near pi: the axis from R = 2 a a^T - I, its largest component from the diagonal and
        // the others from that one's row (signs read off a component near 0 would be noise)
        let d = [0, 1, 2].map(|i| ((r[i][i] + 1.0) / 2.0).max(0.0));
        let i = (0..3).fold(0, |m, j| if d[j] > d[m] { j } else { m });
        let ai = d[i].sqrt();
        let mut a = [0.0; 3];
        for (j, aj) in a.iter_mut().enumerate() {
            *aj = if j == i {
                ai
            } else {
                (r[i][j] + r[j][i]) / (4.0 * ai)
            };
        }
        let theta = s.atan2(c);
        return a.map(|v| v * theta);
    }
    let theta = s.atan2(c);
    v.map(|x| x / (2.0 * s) * theta)
}

/// Checks that `r` is a rotation: orthonormal with determinant 1, to 1e-6.
pub fn check_rotation(r: &Mat3, source: &str, field: &str) -> Result<(), GeometryError> {
    let rtr = mul(&transpose(r), r);
    let off = (0..3)
        .flat_map(|i| (0..3).map(move |j| (i, j)))
        .map(|(i, j)| (rtr[i][j] - if i == j { 1.0 } else { 0.0 }).abs())
        .fold(0.0, f64::max);
    let det = r[0][0] * (r[1][1] * r[2][2] - r[1][2] * r[2][1])
        - r[0][1] * (r[1][0] * r[2][2] - r[1][2] * r[2][0])
        + r[0][2] * (r[1][0] * r[2][1] - r[1][1] * r[2][0]);
    if off > 1e-6 || (det - 1.0).abs() > 1e-6 {
        return Err(GeometryError::field(
            source,
            field,
            format!("not a rotation: R^T R is off the identity by {off:.2e} and det R = {det:.6}"),
        ));
    }
    Ok(())
}

/// `stereoRectify(K1, D1, K2, D2, size, R, T, flags = CALIB_ZERO_DISPARITY, alpha)` for a
/// horizontal rig. `alpha` < 0 keeps OpenCV's default scale; 0 keeps only valid pixels, 1 keeps
/// every source pixel, between is a blend.
pub fn stereo_rectify(
    rig: &StereoRig,
    size: (usize, usize),
    alpha: f64,
) -> Result<Rectification, GeometryError> {
    let (nx, ny) = (size.0 as f64, size.1 as f64);
    let half = rotation_vector(&rig.r).map(|v| v * -0.5);
    let r_r = rotation_matrix(half);
    let t = apply(&r_r, rig.t);
    let norm_t = (t[0] * t[0] + t[1] * t[1] + t[2] * t[2]).sqrt();
    if !(norm_t.is_finite() && norm_t > 0.0) {
        return Err(GeometryError::field(
            "--calib",
            "T",
            format!(
                "{:?}: the cameras are at one place (or T is not finite); a stereo rig needs a baseline",
                rig.t
            ),
        ));
    }
    if t[0].abs().max(t[1].abs()) < 1e-3 * norm_t {
        return Err(GeometryError::field(
            "--calib",
            "T",
            format!(
                "{:?} lies along the optical axis: the cameras are one behind the other, which no \
                 rectification makes a side-by-side pair of",
                rig.t
            ),
        ));
    }
    let idx = if t[0].abs() > t[1].abs() { 0 } else { 1 };
    if idx != 0 {
        return Err(GeometryError::field(
            "--calib",
            "T",
            "the cameras are one above the other: a vertical rig; rotate the images by 90 degrees first",
        ));
    }
    let c = t[idx];
    let nt = (t[0] * t[0] + t[1] * t[1] + t[2] * t[2]).sqrt();
    let mut uu = [0.0; 3];
    uu[idx] = if c > 0.0 { 1.0 } else { -1.0 };
    // the rotation taking t onto the x axis
    let mut ww = [
        t[1] * uu[2] - t[2] * uu[1],
        t[2] * uu[0] - t[0] * uu[2],
        t[0] * uu[1] - t[1] * uu[0],
    ];
    let nw = (ww[0] * ww[0] + ww[1] * ww[1] + ww[2] * ww[2]).sqrt();
    if nw > 0.0 {
        let scale = (c.abs() / nt).acos() / nw;
        ww = ww.map(|v| v * scale);
    }
    let w_r = rotation_matrix(ww);
    let r1 = mul(&w_r, &transpose(&r_r));
    let r2 = mul(&w_r, &r_r);
    let t = apply(&r2, rig.t);

    // OpenCV 5's choice: the mean of the two vertical focal lengths (OpenCV 4 took the smaller,
    // shortened for barrel distortion)
    let fc_new = (rig.left.k[idx ^ 1][idx ^ 1] + rig.right.k[idx ^ 1][idx ^ 1]) / 2.0;
    // principal points that centre each image's undistorted, rotated corners
    let mut cc = [[0.0; 2]; 2];
    for (k, (cam, r)) in [(&rig.left, &r1), (&rig.right, &r2)]
        .into_iter()
        .enumerate()
    {
        let mut avg = [0.0; 2];
        for i in 0..4 {
            let (u, v) = (((i % 2) as f64) * (nx - 1.0), ((i / 2) as f64) * (ny - 1.0));
            let (x, y) = cam.undistort(u, v);
            let p = apply(r, [x, y, 1.0]);
            avg[0] += fc_new * p[0] / p[2] / 4.0;
            avg[1] += fc_new * p[1] / p[2] / 4.0;
        }
        cc[k] = [(nx - 1.0) / 2.0 - avg[0], (ny - 1.0) / 2.0 - avg[1]];
    }
    // CALIB_ZERO_DISPARITY: one principal point for both
    let mean = [(cc[0][0] + cc[1][0]) / 2.0, (cc[0][1] + cc[1][1]) / 2.0];
    cc = [mean, mean];

    let projection = |f: f64, c: [f64; 2], tx: f64| {
        [
            [f, 0.0, c[0], tx],
            [0.0, f, c[1], 0.0],
            [0.0, 0.0, 1.0, 0.0],
        ]
    };
    let mut s = 1.0;
    if alpha >= 0.0 {
        let alpha = alpha.min(1.0);
        let p1 = projection(fc_new, cc[0], 0.0);
        let p2 = projection(fc_new, cc[1], t[idx] * fc_new);
        let mut s0: f64 = f64::MIN;
        let mut s1: f64 = f64::MAX;
        for (cam, r, p, c) in [(&rig.left, &r1, &p1, cc[0]), (&rig.right, &r2, &p2, cc[1])] {
            let (inner, outer) = rectangles(cam, r, p, size);
            // each side's reach from the principal point: to pixel 0 and to the last pixel's
            // centre (w - 1), as OpenCV 5 takes it
            s0 = s0
                .max(c[0] / (c[0] - inner[0]))
                .max(c[1] / (c[1] - inner[1]))
                .max((nx - 1.0 - c[0]) / (inner[2] - c[0]))
                .max((ny - 1.0 - c[1]) / (inner[3] - c[1]));
            s1 = s1
                .min(c[0] / (c[0] - outer[0]))
                .min(c[1] / (c[1] - outer[1]))
                .min((nx - 1.0 - c[0]) / (outer[2] - c[0]))
                .min((ny - 1.0 - c[1]) / (outer[3] - c[1]));
        }
        s = s0 * (1.0 - alpha) + s1 * alpha;
    }
    let fc_new = fc_new * s;
    let p1 = projection(fc_new, cc[0], 0.0);
    let p2 = projection(fc_new, cc[1], t[idx] * fc_new);
    let q = [
        [1.0, 0.0, 0.0, -cc[0][0]],
        [0.0, 1.0, 0.0, -cc[0][1]],
        [0.0, 0.0, 0.0, fc_new],
        [0.0, 0.0, -1.0 / t[idx], (cc[0][0] - cc[1][0]) / t[idx]],
    ];
    let out_of_range = |name: &str| {
        GeometryError::field(
            "--calib",
            name,
            format!(
                "the rectified camera is not finite (focal length {fc_new} px): the intrinsics or \
                 the distortion coefficients are out of any camera's range"
            ),
        )
    };
    if !fc_new.is_finite() || fc_new <= 0.0 {
        return Err(out_of_range("P1, P2"));
    }
    for (name, values) in [
        ("R1", r1.concat()),
        ("R2", r2.concat()),
        ("P1", p1.concat()),
        ("P2", p2.concat()),
        ("Q", q.concat()),
    ] {
        if !values.iter().all(|v| v.is_finite()) {
            return Err(out_of_range(name));
        }
    }
    Ok(Rectification { r1, r2, p1, p2, q })
}

/// The 3x3 camera part of a projection `P = K [I | t]`.
fn camera_part(p: &[[f64; 4]; 3]) -> Mat3 {
    p.map(|row| [row[0], row[1], row[2]])
}

/// The rectangles inside and around the image of a 9x9 grid over the source image, undistorted
/// and projected by (r, p): `[x0, y0, x1, y1]` each, as OpenCV's `getRectangles`.
fn rectangles(
    cam: &Camera,
    r: &Mat3,
    p: &[[f64; 4]; 3],
    size: (usize, usize),
) -> ([f64; 4], [f64; 4]) {
    const N: usize = 9;
    let mut inner = [f64::MIN, f64::MIN, f64::MAX, f64::MAX];
    let mut outer = [f64::MAX, f64::MAX, f64::MIN, f64::MIN];
    let pr = mul(&camera_part(p), r);
    for y in 0..N {
        for x in 0..N {
            // from the first pixel's centre to the last's, as OpenCV 5 samples it (OpenCV 4
            // went one past the last)
            let u = x as f64 * (size.0 as f64 - 1.0) / (N - 1) as f64;
            let v = y as f64 * (size.1 as f64 - 1.0) / (N - 1) as f64;
            let (xn, yn) = cam.undistort(u, v);
            let q = apply(&pr, [xn, yn, 1.0]);
            let (px, py) = (q[0] / q[2], q[1] / q[2]);
            outer = [
                outer[0].min(px),
                outer[1].min(py),
                outer[2].max(px),
                outer[3].max(py),
            ];
            if x == 0 {
                inner[0] = inner[0].max(px);
            }
            if x == N - 1 {
                inner[2] = inner[2].min(px);
            }
            if y == 0 {
                inner[1] = inner[1].max(py);
            }
            if y == N - 1 {
                inner[3] = inner[3].min(py);
            }
        }
    }
    (inner, outer)
}

/// For each pixel of the rectified image, the source pixel it samples (`initUndistortRectifyMap`
/// with CV_32FC1 maps): row-major x and y maps.
/// A camera whose rectified matrix cannot be inverted (a focal length near 0) is an error.
pub fn rectify_map(
    cam: &Camera,
    r: &Mat3,
    p: &[[f64; 4]; 3],
    size: (usize, usize),
) -> Result<(Vec<f32>, Vec<f32>), GeometryError> {
    let pr = mul(&camera_part(p), r);
    let ir = inverse(&pr)
        .filter(|m| m.iter().flatten().all(|v| v.is_finite()))
        .ok_or_else(|| {
            GeometryError::field(
                "--calib",
                "P1, P2",
                format!(
                "the rectified camera (focal length {} px) cannot be inverted: a focal length in \
                 the calibration is near 0",
                p[0][0]
            ),
            )
        })?;
    let (w, h) = size;
    let mut map_x = Vec::with_capacity(w * h);
    let mut map_y = Vec::with_capacity(w * h);
    for v in 0..h {
        for u in 0..w {
            let q = apply(&ir, [u as f64, v as f64, 1.0]);
            let (x, y) = (q[0] / q[2], q[1] / q[2]);
            let (su, sv) = cam.distort(x, y);
            map_x.push(su as f32);
            map_y.push(sv as f32);
        }
    }
    Ok((map_x, map_y))
}

/// Samples an interleaved 8-bit image (`channels` per pixel) at the maps' points, bilinearly;
/// outside the source is black, and a point on the edge blends with it (OpenCV's `remap` with
/// INTER_LINEAR and BORDER_CONSTANT).
pub fn remap(src: &[u8], size: (usize, usize), channels: usize, map: (&[f32], &[f32])) -> Vec<u8> {
    let (w, h) = (size.0 as i64, size.1 as i64);
    let mut out = Vec::with_capacity(map.0.len() * channels);
    for (&x, &y) in map.0.iter().zip(map.1) {
        let (x0, y0) = (x.floor(), y.floor());
        let (fx, fy) = (x - x0, y - y0);
        let (x0, y0) = (x0 as i64, y0 as i64);
        for c in 0..channels {
            let at = |xi: i64, yi: i64| -> f32 {
                if xi < 0 || yi < 0 || xi >= w || yi >= h {
                    0.0
                } else {
                    src[((yi * w + xi) as usize) * channels + c] as f32
                }
            };
            let top = at(x0, y0) * (1.0 - fx) + at(x0 + 1, y0) * fx;
            let bottom = at(x0, y0 + 1) * (1.0 - fx) + at(x0 + 1, y0 + 1) * fx;
            out.push((top * (1.0 - fy) + bottom * fy).round().clamp(0.0, 255.0) as u8);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: &[f64], b: &[f64], tol: f64) -> bool {
        a.iter().zip(b).all(|(x, y)| (x - y).abs() <= tol)
    }

    #[test]
    fn rotations_round_trip() {
        for w in [
            [0.1, -0.2, 0.05],
            [0.0, 0.0, 0.0],
            [3.0, 0.1, -0.2],
            [0.0, 3.1, 0.0],
        ] {
            let back = rotation_vector(&rotation_matrix(w));
            assert!(close(&back, &w, 1e-9), "{w:?} -> {back:?}");
        }
        // half turns, where the axis comes from the diagonal and its signs from the rest: the
        // vector may come back as -w (the same rotation), so the matrices are compared
        let pi = std::f64::consts::PI;
        let k = pi / 3f64.sqrt();
        for w in [
            [pi, 0.0, 0.0],
            [0.0, pi, 0.0],
            [0.0, 0.0, pi],
            [k, k, k],
            [k, -k, k],
            [k, k, -k],
            [0.0, pi / 2f64.sqrt(), -pi / 2f64.sqrt()],
            [0.0, 0.6 * pi, 0.8 * pi],
        ] {
            let back = rotation_vector(&rotation_matrix(w));
            let norm = (back[0] * back[0] + back[1] * back[1] + back[2] * back[2]).sqrt();
            assert!((norm - pi).abs() < 1e-9, "{w:?} -> {back:?}");
            let (a, b) = (rotation_matrix(w), rotation_matrix(back));
            assert!(
                close(a.as_flattened(), b.as_flattened(), 1e-9),
                "{w:?} -> {back:?}"
            );
        }
        let r = rotation_matrix([0.3, 0.2, 0.1]);
        assert!(check_rotation(&r, "e.yml", "R").is_ok());
        let mut bad = r;
        bad[0][0] += 0.01;
        let e = check_rotation(&bad, "e.yml", "R").unwrap_err().to_string();
        assert!(e.starts_with("e.yml: R: not a rotation"), "{e}");
    }

    #[test]
    fn undistort_inverts_distort() {
        let cam = Camera::new(
            [[500.0, 0.0, 320.0], [0.0, 510.0, 240.0], [0.0, 0.0, 1.0]],
            &[-0.2, 0.05, 0.001, -0.002, 0.0],
            "t",
            "D1",
        )
        .unwrap();
        let (x, y) = cam.undistort(100.0, 50.0);
        let (u, v) = cam.distort(x, y);
        // five fixed-point steps, as OpenCV takes: a few hundredths of a pixel at the corner
        assert!(
            (u - 100.0).abs() < 0.05 && (v - 50.0).abs() < 0.05,
            "{u} {v}"
        );
        assert!(Camera::new(cam.k, &[0.1; 6], "t", "D1").is_err());
    }

    #[test]
    fn impossible_rigs_are_errors_that_name_the_field() {
        let k = [[100.0, 0.0, 47.5], [0.0, 100.0, 31.5], [0.0, 0.0, 1.0]];
        let cam = Camera::new(k, &[], "t", "D").unwrap();
        let rig = |t: [f64; 3], cam: &Camera| StereoRig {
            left: cam.clone(),
            right: cam.clone(),
            r: rotation_matrix([0.0, 0.0, 0.0]),
            t,
        };
        let e = |r: Result<Rectification, GeometryError>| match r {
            Ok(_) => "accepted".to_string(),
            Err(e) => e.to_string(),
        };
        assert!(e(stereo_rectify(&rig([0.0; 3], &cam), (96, 64), 0.0))
            .contains("T: [0.0, 0.0, 0.0]: the cameras are at one place"));
        assert!(
            e(stereo_rectify(&rig([0.0, 0.0, 0.2], &cam), (96, 64), 0.0))
                .contains("along the optical axis")
        );
        assert!(
            e(stereo_rectify(&rig([0.0, -0.1, 0.0], &cam), (96, 64), 0.0)).contains("vertical rig")
        );
        // a focal length of 5e-151 px: an error, not a panic, whichever step finds it
        let tiny = [[100.0, 0.0, 47.5], [0.0, 5e-151, 31.5], [0.0, 0.0, 1.0]];
        let tiny = Camera::new(tiny, &[], "t", "D").unwrap();
        let r = rig([-0.1, 0.0, 0.0], &tiny);
        let outcome = stereo_rectify(&r, (96, 64), 0.0)
            .and_then(|rect| rectify_map(&r.left, &rect.r1, &rect.p1, (96, 64)).map(|_| rect));
        let message = e(outcome);
        assert!(message.starts_with("--calib: P"), "{message}");
        // distortion far beyond any lens: never an inf or NaN in P1
        let wild = Camera::new(k, &[1e300, 0.0, 0.0, 0.0, 0.0], "t", "D").unwrap();
        let message = e(stereo_rectify(&rig([-0.1, 0.0, 0.0], &wild), (96, 64), 0.0));
        assert!(message.contains("not finite"), "{message}");
    }

    #[test]
    fn a_rectified_rig_shares_rows() {
        // two cameras toed in and rolled: after rectification a point has one row in both
        let k = [[600.0, 0.0, 320.0], [0.0, 600.0, 240.0], [0.0, 0.0, 1.0]];
        let cam = Camera::new(k, &[], "t", "D").unwrap();
        let rig = StereoRig {
            left: cam.clone(),
            right: cam,
            r: rotation_matrix([0.01, -0.03, 0.02]),
            t: [-0.1, 0.004, 0.002],
        };
        let rect = stereo_rectify(&rig, (640, 480), -1.0).unwrap();
        for point in [[0.2, -0.1, 2.0], [-0.5, 0.3, 4.0], [0.0, 0.0, 1.0]] {
            let pl = apply(&rect.r1, point);
            let right_cam = apply(&rig.r, point);
            let pr = apply(&rect.r2, [0, 1, 2].map(|i| right_cam[i] + rig.t[i]));
            let row =
                |p: [f64; 3], proj: &[[f64; 4]; 3]| (proj[1][1] * p[1] + proj[1][2] * p[2]) / p[2];
            assert!((row(pl, &rect.p1) - row(pr, &rect.p2)).abs() < 1e-9);
        }
        // the baseline is along x, with the right camera at -B fx in P2
        assert!(rect.p2[0][3] < 0.0);
        let b = -rect.p2[0][3] / rect.p2[0][0];
        assert!(
            (b - (0.1f64 * 0.1 + 0.004 * 0.004 + 0.002 * 0.002).sqrt()).abs() < 1e-12,
            "{b}"
        );
    }
}
