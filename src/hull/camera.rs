//! Calibrated pinhole cameras in OpenCV's convention: a world point X is at camera coordinates
//! `R X + t`, the camera looks along +z, and pixel coordinates are `K (x/z, y/z, 1)` after
//! OpenCV's radial-tangential distortion of (x/z, y/z). Pixel (0, 0) is the centre of the
//! top-left pixel, so pixel (i, j) covers [i - 0.5, i + 0.5] x [j - 0.5, j + 0.5].

use glam::{DMat3, DVec2, DVec3};

use crate::error::{Error, Result};

/// A calibrated view: intrinsics `k` (row-major, last row 0 0 1), rotation `r`, translation
/// `t`, and OpenCV's distortion coefficients (k1, k2, p1, p2, k3), all zero for none.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Camera {
    pub k: [[f64; 3]; 3],
    pub r: [[f64; 3]; 3],
    pub t: [f64; 3],
    pub distortion: [f64; 5],
}

/// Tolerance of the orthonormality check of R (max |R^T R - I| entry).
pub const ORTHONORMAL_TOLERANCE: f64 = 1e-6;

fn mat(m: &[[f64; 3]; 3]) -> DMat3 {
    // glam is column-major: the columns of `m` are its rows' components.
    DMat3::from_cols(
        DVec3::new(m[0][0], m[1][0], m[2][0]),
        DVec3::new(m[0][1], m[1][1], m[2][1]),
        DVec3::new(m[0][2], m[1][2], m[2][2]),
    )
}

impl Camera {
    /// A camera from K, R, t without distortion.
    pub fn new(k: [[f64; 3]; 3], r: [[f64; 3]; 3], t: [f64; 3]) -> Camera {
        Camera { k, r, t, distortion: [0.0; 5] }
    }

    /// Splits a 3x4 projection matrix `P ~ K [R | t]` (any non-zero scale or sign) into K with
    /// a positive diagonal and last row 0 0 1, a rotation R (det +1) and t.
    pub fn from_projection(p: [[f64; 4]; 3]) -> Result<Camera> {
        if p.iter().flatten().any(|v| !v.is_finite()) {
            return Err(Error::InvalidArgument("P has a non-finite entry".into()));
        }
        let row = |i: usize| DVec3::new(p[i][0], p[i][1], p[i][2]);
        let mut m = [row(0), row(1), row(2)];
        let mut p4 = DVec3::new(p[0][3], p[1][3], p[2][3]);
        let det = m[0].dot(m[1].cross(m[2]));
        let scale = m[2].length();
        if scale == 0.0 || det.abs() <= 1e-12 * scale.powi(3).max(m[0].length().powi(3)) {
            return Err(Error::InvalidArgument("P's left 3x3 block is singular".into()));
        }
        // P and -P are the same camera; choose the sign that makes det(M) > 0 (det R = +1, K
        // with a positive diagonal), then RQ-decompose M = K R row by row from the bottom.
        if det < 0.0 {
            m = m.map(|r| -r);
            p4 = -p4;
        }
        let k33 = m[2].length();
        let r3 = m[2] / k33;
        let k23 = m[1].dot(r3);
        let v = m[1] - k23 * r3;
        let k22 = v.length();
        let r2 = v / k22;
        let (k12, k13) = (m[0].dot(r2), m[0].dot(r3));
        let v = m[0] - k12 * r2 - k13 * r3;
        let k11 = v.length();
        let r1 = v / k11;
        let kmat = [[k11, k12, k13], [0.0, k22, k23], [0.0, 0.0, k33]];
        let t = mat(&kmat).inverse() * p4;
        let kn = kmat.map(|r| r.map(|v| v / k33));
        Ok(Camera::new(kn, [r1.to_array(), r2.to_array(), r3.to_array()], t.to_array()))
    }

    /// Checks the camera for an image of `width` x `height`: finite entries, K upper
    /// triangular with last row 0 0 1, non-singular with positive focal lengths, the
    /// principal point inside the image, R orthonormal with det +1.
    pub fn validate(&self, width: u32, height: u32) -> Result<()> {
        let bad = |m: String| Err(Error::InvalidArgument(m));
        let all = self.k.iter().flatten().chain(self.r.iter().flatten()).chain(&self.t);
        if all.chain(&self.distortion).any(|v| !v.is_finite()) {
            return bad("K, R, t or distortion has a non-finite entry".into());
        }
        let k = &self.k;
        if k[1][0] != 0.0 || k[2][0] != 0.0 || k[2][1] != 0.0 || k[2][2] != 1.0 {
            return bad(format!("K's lower part must be [[., ., .], [0, ., .], [0, 0, 1]], got {k:?}"));
        }
        if k[0][0].abs() < 1e-9 || k[1][1].abs() < 1e-9 {
            return bad(format!("K is singular (fx = {}, fy = {})", k[0][0], k[1][1]));
        }
        if k[0][0] < 0.0 || k[1][1] < 0.0 {
            return bad(format!("K's focal lengths must be positive (fx = {}, fy = {})", k[0][0], k[1][1]));
        }
        let (cx, cy) = (k[0][2], k[1][2]);
        if !(-0.5..=width as f64 - 0.5).contains(&cx) || !(-0.5..=height as f64 - 0.5).contains(&cy) {
            return bad(format!(
                "the image is {width} x {height} but K's principal point ({cx}, {cy}) lies outside it"
            ));
        }
        let r = mat(&self.r);
        let e = r.transpose() * r - DMat3::IDENTITY;
        let err = e.to_cols_array().iter().fold(0.0f64, |a, v| a.max(v.abs()));
        if err > ORTHONORMAL_TOLERANCE {
            return bad(format!("R is not orthonormal (max |R^T R - I| entry {err:.3e})"));
        }
        if r.determinant() < 0.0 {
            return bad("R is a reflection (det R = -1), not a rotation".into());
        }
        Ok(())
    }

    /// The camera centre in world coordinates, -R^T t.
    pub fn centre(&self) -> DVec3 {
        -(mat(&self.r).transpose() * DVec3::from_array(self.t))
    }

    pub(crate) fn has_distortion(&self) -> bool {
        self.distortion.iter().any(|&d| d != 0.0)
    }

    /// The world point in camera coordinates.
    pub fn to_camera(&self, x: DVec3) -> DVec3 {
        mat(&self.r) * x + DVec3::from_array(self.t)
    }

    /// Pixel coordinates of the normalised image point (x/z, y/z), distorted.
    pub fn normalised_to_pixel(&self, n: DVec2) -> DVec2 {
        let n = if self.has_distortion() { self.distort(n) } else { n };
        let k = &self.k;
        DVec2::new(k[0][0] * n.x + k[0][1] * n.y + k[0][2], k[1][1] * n.y + k[1][2])
    }

    /// The pixel of a world point and its depth, None behind the camera (depth <= 0).
    pub fn project(&self, x: DVec3) -> Option<DVec2> {
        let c = self.to_camera(x);
        (c.z > 0.0).then(|| self.normalised_to_pixel(DVec2::new(c.x / c.z, c.y / c.z)))
    }

    fn distort(&self, n: DVec2) -> DVec2 {
        let [k1, k2, p1, p2, k3] = self.distortion;
        let r2 = n.length_squared();
        let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
        DVec2::new(
            n.x * radial + 2.0 * p1 * n.x * n.y + p2 * (r2 + 2.0 * n.x * n.x),
            n.y * radial + p1 * (r2 + 2.0 * n.y * n.y) + 2.0 * p2 * n.x * n.y,
        )
    }

    /// The normalised image point of a pixel: K^-1, then the distortion inverted by fixed-point
    /// iteration (OpenCV's undistortPoints scheme), 20 rounds.
    pub fn pixel_to_normalised(&self, p: DVec2) -> DVec2 {
        let k = &self.k;
        let y = (p.y - k[1][2]) / k[1][1];
        let x = (p.x - k[0][2] - k[0][1] * y) / k[0][0];
        let d = DVec2::new(x, y);
        if !self.has_distortion() {
            return d;
        }
        let [k1, k2, p1, p2, k3] = self.distortion;
        let mut n = d;
        for _ in 0..20 {
            let r2 = n.length_squared();
            let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
            let dx = 2.0 * p1 * n.x * n.y + p2 * (r2 + 2.0 * n.x * n.x);
            let dy = p1 * (r2 + 2.0 * n.y * n.y) + 2.0 * p2 * n.x * n.y;
            n = DVec2::new((d.x - dx) / radial, (d.y - dy) / radial);
        }
        n
    }

    /// A camera-frame direction in world coordinates, R^T v.
    pub fn direction_to_world(&self, v: DVec3) -> DVec3 {
        mat(&self.r).transpose() * v
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn look_at(eye: DVec3, target: DVec3, up: DVec3) -> ([[f64; 3]; 3], [f64; 3]) {
        let z = (target - eye).normalize();
        let x = z.cross(up).normalize();
        let y = z.cross(x);
        let r = [x.to_array(), y.to_array(), z.to_array()];
        let t = -(mat(&r) * eye);
        (r, t.to_array())
    }

    #[test]
    #[allow(clippy::needless_range_loop)] // P's entries by row and column, as written in a book
    fn projection_matrix_decomposes_to_the_camera_that_made_it() {
        let k = [[800.0, 0.5, 320.0], [0.0, 790.0, 240.0], [0.0, 0.0, 1.0]];
        let (r, t) = look_at(DVec3::new(1.0, 2.0, 3.0), DVec3::ZERO, DVec3::Y);
        let cam = Camera::new(k, r, t);
        let (km, rm) = (mat(&k), mat(&r));
        let mut p = [[0.0; 4]; 3];
        for i in 0..3 {
            for j in 0..3 {
                p[i][j] = -2.5 * (km * rm).row(i)[j];
            }
            p[i][3] = -2.5 * (km * DVec3::from_array(t))[i];
        }
        let back = Camera::from_projection(p).unwrap();
        for (a, b) in back
            .k
            .iter()
            .flatten()
            .chain(back.r.iter().flatten())
            .zip(k.iter().flatten().chain(r.iter().flatten()))
        {
            assert!((a - b).abs() < 1e-9, "{back:?} against {cam:?}");
        }
        let x = DVec3::new(0.1, -0.2, 0.3);
        assert!((back.project(x).unwrap() - cam.project(x).unwrap()).length() < 1e-9);
    }

    #[test]
    fn undistortion_inverts_distortion() {
        let k = [[500.0, 0.0, 256.0], [0.0, 500.0, 256.0], [0.0, 0.0, 1.0]];
        let mut cam = Camera::new(k, [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], [0.0; 3]);
        cam.distortion = [-0.2, 0.05, 0.001, -0.002, 0.0];
        for n in [DVec2::new(0.3, -0.2), DVec2::new(-0.4, 0.1), DVec2::ZERO] {
            let p = cam.normalised_to_pixel(n);
            assert!((cam.pixel_to_normalised(p) - n).length() < 1e-10);
        }
    }

    #[test]
    fn validation_names_what_is_wrong() {
        let k = [[500.0, 0.0, 256.0], [0.0, 500.0, 256.0], [0.0, 0.0, 1.0]];
        let id = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
        assert!(Camera::new(k, id, [0.0; 3]).validate(512, 512).is_ok());
        let msg = |c: Camera, w| c.validate(w, w).unwrap_err().to_string();
        assert!(msg(Camera::new(k, id, [0.0; 3]), 256).contains("principal point"));
        let mut ks = k;
        ks[1][1] = 0.0;
        assert!(msg(Camera::new(ks, id, [0.0; 3]), 512).contains("singular"));
        let mut rs = id;
        rs[0][0] = 1.01;
        assert!(msg(Camera::new(k, rs, [0.0; 3]), 512).contains("not orthonormal"));
        rs = id;
        rs[2][2] = -1.0;
        assert!(msg(Camera::new(k, rs, [0.0; 3]), 512).contains("reflection"));
    }
}
