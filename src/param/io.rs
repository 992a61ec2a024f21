//! The `.lmp` file: a parameterisation with the control mesh it was built on, self-contained.
//!
//! Little-endian throughout:
//!
//! | bytes    | field                                                    |
//! |----------|----------------------------------------------------------|
//! | 8        | magic `LMPARAM\0`                                        |
//! | 4        | u32 format version (1)                                   |
//! | 4        | u32 reserved, 0                                          |
//! | 8, 8, 8  | u64 control vertex count V, control triangle count T, point count N |
//! | 8, 8     | f64 envelope max_abs_d, f64 barycentric tolerance        |
//! | 12 V     | control positions, f32 x y z                             |
//! | 12 T     | control triangles, u32 i j k                             |
//! | 4 N      | u32 triangle per point                                   |
//! | 8 N x 3  | f64 alpha per point, then f64 beta, then f64 d           |
//! | N        | u8 status per point (0 mapped, 1 outside)                |
//! | 8        | u64 FNV-1a hash of every byte before it                  |
//!
//! Loading checks the size, the hash and every value, so a truncated or corrupted file gives
//! `Error::Parse` naming what is wrong.

use std::path::Path;

use glam::Vec3;

use super::{Param, PointParam, PointStatus};

/// How far below 0 an Outside point's closest-point barycentrics may be (rounding).
const OUTSIDE_SLACK: f64 = 1e-9;
use crate::error::{Error, Result};
use crate::mesh::Mesh;

pub const MAGIC: &[u8; 8] = b"LMPARAM\0";
pub const FORMAT_VERSION: u32 = 1;
const HEADER: usize = 8 + 4 + 4 + 24 + 16;

fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &b| (h ^ b as u64).wrapping_mul(0x0000_0100_0000_01b3))
}

impl Param {
    /// The `.lmp` bytes.
    pub fn to_bytes(&self) -> Vec<u8> {
        let (nv, nt, n) = (self.control.vertex_count(), self.control.triangle_count(), self.points.len());
        let mut b = Vec::with_capacity(HEADER + 12 * nv + 12 * nt + 29 * n + 8);
        b.extend_from_slice(MAGIC);
        b.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
        b.extend_from_slice(&0u32.to_le_bytes());
        for c in [nv, nt, n] {
            b.extend_from_slice(&(c as u64).to_le_bytes());
        }
        b.extend_from_slice(&self.max_abs_d.to_le_bytes());
        b.extend_from_slice(&self.barycentric_tolerance.to_le_bytes());
        for p in self.control.positions() {
            for x in p.to_array() {
                b.extend_from_slice(&x.to_le_bytes());
            }
        }
        for t in self.control.triangles() {
            for i in t {
                b.extend_from_slice(&i.to_le_bytes());
            }
        }
        for p in &self.points {
            b.extend_from_slice(&p.triangle.to_le_bytes());
        }
        for field in [|p: &PointParam| p.alpha, |p: &PointParam| p.beta, |p: &PointParam| p.d] {
            for p in &self.points {
                b.extend_from_slice(&field(p).to_le_bytes());
            }
        }
        b.extend(self.points.iter().map(|p| p.status as u8));
        let h = fnv1a(&b);
        b.extend_from_slice(&h.to_le_bytes());
        b
    }

    /// Parses `.lmp` bytes; `name` labels errors (a path or "<memory>").
    pub fn from_bytes(bytes: &[u8], name: &str) -> Result<Param> {
        let bad = |location: &str, message: String| Error::Parse {
            path: name.to_string(),
            location: location.to_string(),
            message,
        };
        if bytes.len() < HEADER + 8 {
            return Err(bad("header", format!("{} bytes is too short for a .lmp file", bytes.len())));
        }
        if &bytes[..8] != MAGIC {
            return Err(bad("header", "not a layermesh parameterisation (bad magic)".into()));
        }
        let u32_at = |o: usize| u32::from_le_bytes(bytes[o..o + 4].try_into().unwrap());
        let u64_at = |o: usize| u64::from_le_bytes(bytes[o..o + 8].try_into().unwrap());
        let f64_at = |o: usize| f64::from_le_bytes(bytes[o..o + 8].try_into().unwrap());
        let version = u32_at(8);
        if version != FORMAT_VERSION {
            return Err(bad(
                "header",
                format!("format version {version}; this library reads {FORMAT_VERSION}"),
            ));
        }
        let (nv, nt, n) = (u64_at(16), u64_at(24), u64_at(32));
        let expected = (|| {
            let body = 12u64
                .checked_mul(nv)?
                .checked_add(12u64.checked_mul(nt)?)?
                .checked_add(29u64.checked_mul(n)?)?;
            body.checked_add((HEADER + 8) as u64)
        })();
        if expected != Some(bytes.len() as u64) {
            return Err(bad(
                "header",
                format!(
                    "counts (V={nv}, T={nt}, N={n}) need {} bytes; the file has {} (truncated or corrupt)",
                    expected.map_or("more than 2^64".to_string(), |e| e.to_string()),
                    bytes.len()
                ),
            ));
        }
        let body = bytes.len() - 8;
        if fnv1a(&bytes[..body]) != u64_at(body) {
            return Err(bad("checksum", "the content hash does not match (corrupt file)".into()));
        }
        let (nv, nt, n) = (nv as usize, nt as usize, n as usize);
        let (max_abs_d, tolerance) = (f64_at(40), f64_at(48));
        let envelope_ok = max_abs_d.is_finite() && max_abs_d > 0.0;
        let tolerance_ok = tolerance.is_finite() && (0.0..0.5).contains(&tolerance);
        if !envelope_ok || !tolerance_ok {
            return Err(bad("header", format!("envelope {max_abs_d} or tolerance {tolerance} out of range")));
        }
        let mut o = HEADER;
        let f32_at = |o: usize| f32::from_le_bytes(bytes[o..o + 4].try_into().unwrap());
        let positions: Vec<Vec3> = (0..nv)
            .map(|i| Vec3::new(f32_at(o + 12 * i), f32_at(o + 12 * i + 4), f32_at(o + 12 * i + 8)))
            .collect();
        o += 12 * nv;
        let triangles: Vec<[u32; 3]> =
            (0..nt).map(|i| [u32_at(o + 12 * i), u32_at(o + 12 * i + 4), u32_at(o + 12 * i + 8)]).collect();
        o += 12 * nt;
        let control = Mesh::new(positions, triangles).map_err(|e| bad("control mesh", e.to_string()))?;
        let tri_of = o;
        let (alpha_of, beta_of, d_of, status_of) = (o + 4 * n, o + 12 * n, o + 20 * n, o + 28 * n);
        let mut points = Vec::with_capacity(n);
        for i in 0..n {
            let triangle = u32_at(tri_of + 4 * i);
            let (alpha, beta, d) = (f64_at(alpha_of + 8 * i), f64_at(beta_of + 8 * i), f64_at(d_of + 8 * i));
            let status = match bytes[status_of + i] {
                0 => PointStatus::Mapped,
                1 => PointStatus::Outside,
                s => return Err(bad(&format!("point {i}"), format!("unknown status {s}"))),
            };
            if triangle as usize >= nt {
                return Err(bad(&format!("point {i}"), format!("triangle {triangle} of {nt}")));
            }
            if !(alpha.is_finite() && beta.is_finite() && d.is_finite()) {
                return Err(bad(&format!("point {i}"), "non-finite alpha, beta or d".into()));
            }
            // The ranges the mapper produces (issue 20: alpha = 2 or d = 1e300 loaded and
            // rebuilt to Inf). Mapped: inside the triangle within the tolerance, |d| within the
            // envelope. Outside (the closest point): barycentrics in [0, 1] up to rounding.
            let gamma = 1.0 - alpha - beta;
            let slack = match status {
                PointStatus::Mapped => tolerance,
                PointStatus::Outside => OUTSIDE_SLACK,
            };
            if !(alpha >= -slack && beta >= -slack && gamma >= -slack) {
                return Err(bad(
                    &format!("point {i}"),
                    format!(
                        "barycentrics alpha {alpha}, beta {beta}, 1 - alpha - beta {gamma} are out of range (each must be >= -{slack})"
                    ),
                ));
            }
            if status == PointStatus::Mapped && d.abs() > max_abs_d {
                return Err(bad(
                    &format!("point {i}"),
                    format!("d {d} of a mapped point is outside the envelope {max_abs_d}"),
                ));
            }
            points.push(PointParam { triangle, alpha, beta, d, status });
        }
        let param = Param { control, max_abs_d, barycentric_tolerance: tolerance, points };
        // Every point must rebuild to a position f32 can hold (an Outside point's d is not
        // bounded by the envelope).
        if let Some(i) = param.first_unrepresentable(param.control()) {
            let p = param.points()[i];
            return Err(bad(
                &format!("point {i}"),
                format!("d {} rebuilds to a position outside the f32 range", p.d),
            ));
        }
        Ok(param)
    }

    pub fn save(&self, path: impl AsRef<Path>) -> Result<()> {
        let path = path.as_ref();
        crate::files::write_atomic(path, &self.to_bytes())
    }

    pub fn load(path: impl AsRef<Path>) -> Result<Param> {
        let path = path.as_ref();
        let name = path.display().to_string();
        let bytes = crate::files::read(path)?;
        Self::from_bytes(&bytes, &name)
    }
}
