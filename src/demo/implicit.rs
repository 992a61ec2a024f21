//! The demo character as a signed-distance bound: a smooth union of round cones (capsules with
//! different end radii), some scaled per axis, laid out as a humanoid in an A-pose; and the
//! "captured" surface detail (noise bumps and cloth-like wrinkle bands) the scan adds.
//!
//! Y up, metres, feet on y = 0, facing +z (the character's left is +x). Every piece is
//! 1-Lipschitz (exact round-cone distances, scaled by their smallest axis factor), and the
//! polynomial smooth minimum blends with a convex combination of gradients, so the body is
//! 1-Lipschitz; the detail adds a known slope bound ([`Detail::slope`]).

use glam::DVec3;

/// Distance to the round cone around segment a-b with radius ra at a and rb at b (the convex
/// hull of the two balls). Derived in the plane of the axis: the side is the common tangent
/// whose outward normal n makes n . (b - a) = ra - rb.
pub fn round_cone(p: DVec3, a: DVec3, b: DVec3, ra: f64, rb: f64) -> f64 {
    let axis = b - a;
    let len = axis.length();
    let rel = p - a;
    if len <= (ra - rb).abs() {
        // One ball contains the other.
        return if ra >= rb { rel.length() - ra } else { (p - b).length() - rb };
    }
    let u = axis / len;
    let t = rel.dot(u);
    let q = (rel - t * u).length();
    let s = (ra - rb) / len;
    let c = (1.0 - s * s).sqrt();
    // Position along the tangent line, from its contact with ball a (0) to ball b (len * c).
    let along = t * c - q * s;
    if along < 0.0 {
        rel.length() - ra
    } else if along > len * c {
        (p - b).length() - rb
    } else {
        t * s + q * c - ra
    }
}

/// Polynomial smooth minimum with blend radius k: equal to min(a, b) when |a - b| >= k.
pub fn smooth_min(a: f64, b: f64, k: f64) -> f64 {
    if k <= 0.0 {
        return a.min(b);
    }
    let h = (k - (a - b).abs()).max(0.0) / k;
    a.min(b) - 0.25 * k * h * h
}

/// One piece of the body: a round cone, optionally scaled per axis about `centre`, blended
/// into the pieces before it with radius `blend`.
#[derive(Clone, Debug)]
pub struct Piece {
    pub a: DVec3,
    pub b: DVec3,
    pub ra: f64,
    pub rb: f64,
    pub centre: DVec3,
    pub scale: DVec3,
    pub blend: f64,
    /// Centre and radius of a ball containing the piece.
    bound_centre: DVec3,
    bound_radius: f64,
    /// Radius of a ball about `centre` containing the piece before scaling.
    unscaled_radius: f64,
}

impl Piece {
    fn new(a: DVec3, b: DVec3, ra: f64, rb: f64, blend: f64) -> Piece {
        Piece::scaled(a, b, ra, rb, blend, 0.5 * (a + b), DVec3::ONE)
    }

    /// The cone a-b, ra, rb is given before scaling by `scale` about `centre`.
    fn scaled(a: DVec3, b: DVec3, ra: f64, rb: f64, blend: f64, centre: DVec3, scale: DVec3) -> Piece {
        let map = |p: DVec3| centre + (p - centre) * scale;
        let s = scale.max_element();
        let (wa, wb) = (map(a), map(b));
        let bound_centre = 0.5 * (wa + wb);
        let bound_radius = 0.5 * (wa - wb).length() + ra.max(rb) * s;
        let unscaled_radius = ((a - centre).length() + ra).max((b - centre).length() + rb);
        Piece { a, b, ra, rb, centre, scale, blend, bound_centre, bound_radius, unscaled_radius }
    }

    /// A lower bound of `distance(p)`: the unscaled cone lies in its ball, and scaling
    /// shrinks distances by at most the largest factor.
    fn lower_bound(&self, p: DVec3) -> f64 {
        let (lo, hi) = (self.scale.min_element(), self.scale.max_element());
        lo * ((p - self.centre).length() / hi - self.unscaled_radius)
    }

    pub fn distance(&self, p: DVec3) -> f64 {
        if self.scale == DVec3::ONE {
            return round_cone(p, self.a, self.b, self.ra, self.rb);
        }
        let q = self.centre + (p - self.centre) / self.scale;
        self.scale.min_element() * round_cone(q, self.a, self.b, self.ra, self.rb)
    }
}

/// Proportions of a body. The generic model uses the defaults; the scanned person differs.
#[derive(Clone, Debug, PartialEq)]
pub struct Proportions {
    /// Factor on the torso's width (x).
    pub torso_width: f64,
    /// Factor on the legs' length (hip to ankle).
    pub leg_length: f64,
    /// Factor on the head's size.
    pub head_scale: f64,
    /// Arms' angle below the horizontal, degrees.
    pub arm_angle_degrees: f64,
}

impl Proportions {
    /// The generic model of the class.
    pub fn generic() -> Proportions {
        Proportions { torso_width: 1.0, leg_length: 1.0, head_scale: 1.0, arm_angle_degrees: 48.0 }
    }

    /// The captured person: broader, longer-legged, bigger-headed, arms higher.
    pub fn scanned() -> Proportions {
        Proportions { torso_width: 1.08, leg_length: 1.04, head_scale: 1.05, arm_angle_degrees: 40.0 }
    }
}

/// A named joint of the body's skeleton at its bind position.
#[derive(Clone, Debug)]
pub struct BodyJoint {
    pub name: &'static str,
    pub parent: Option<usize>,
    pub position: DVec3,
}

/// A humanoid: its pieces (in blend order) and its skeleton's joints.
#[derive(Clone, Debug)]
pub struct Body {
    pub pieces: Vec<Piece>,
    pub joints: Vec<BodyJoint>,
}

/// Ankle height; the legs' base length from hip to ankle.
const ANKLE_Y: f64 = 0.085;
const LEG: f64 = 0.815;

impl Body {
    pub fn new(p: &Proportions) -> Body {
        let w = p.torso_width;
        let hs = p.head_scale;
        let hip_y = ANKLE_Y + LEG * p.leg_length;
        let v = |x: f64, y: f64, z: f64| DVec3::new(x, y, z);
        let torso = |y: f64, depth: f64| (v(0.0, y, 0.0), v(w, 1.0, depth));
        let mut pieces = Vec::new();
        let mut joints: Vec<BodyJoint> = Vec::new();
        let mut joint = |name: &'static str, parent: Option<usize>, position: DVec3| {
            joints.push(BodyJoint { name, parent, position });
            joints.len() - 1
        };

        // Torso: pelvis, abdomen and chest, wider than deep; the shoulder girdle across the top.
        let (c, s) = torso(hip_y + 0.02, 0.78);
        pieces.push(Piece::scaled(v(-0.07, c.y, 0.0), v(0.07, c.y, 0.0), 0.105, 0.105, 0.0, c, s));
        let (c, s) = torso(hip_y + 0.17, 0.74);
        pieces.push(Piece::scaled(
            v(0.0, hip_y + 0.08, 0.0),
            v(0.0, hip_y + 0.26, 0.0),
            0.125,
            0.125,
            0.05,
            c,
            s,
        ));
        let (c, s) = torso(hip_y + 0.38, 0.72);
        let chest_scale = v(s.x, 1.1, s.z);
        pieces.push(Piece::scaled(v(-0.06, c.y, 0.0), v(0.06, c.y, 0.0), 0.135, 0.135, 0.05, c, chest_scale));
        let shoulder_y = hip_y + 0.51;
        let (c, s) = torso(shoulder_y, 1.0);
        pieces.push(Piece::scaled(v(-0.17, c.y, 0.0), v(0.17, c.y, 0.0), 0.055, 0.055, 0.04, c, s));
        // Neck and head (a short vertical capsule, narrower than deep), with a nose.
        pieces.push(Piece::new(v(0.0, hip_y + 0.49, 0.0), v(0.0, hip_y + 0.64, 0.0), 0.05, 0.048, 0.03));
        let head_c = v(0.0, hip_y + 0.72 + 0.113 * (hs - 1.0), 0.01);
        let head_axis = v(0.0, 0.025, 0.0);
        pieces.push(Piece::scaled(
            head_c - head_axis,
            head_c + head_axis,
            0.088,
            0.088,
            0.03,
            head_c,
            v(0.92, 1.0, 1.1) * hs,
        ));
        let nose = head_c + v(0.0, -0.015, 0.094) * hs;
        pieces.push(Piece::new(nose, nose + v(0.0, -0.02, 0.0), 0.016 * hs, 0.018 * hs, 0.02));

        let hips = joint("hips", None, v(0.0, hip_y + 0.03, 0.0));
        let spine = joint("spine", Some(hips), v(0.0, hip_y + 0.16, 0.0));
        let chest = joint("chest", Some(spine), v(0.0, hip_y + 0.36, 0.0));
        let neck = joint("neck", Some(chest), v(0.0, hip_y + 0.53, 0.0));
        joint("head", Some(neck), v(0.0, hip_y + 0.66, 0.0));

        let angle = p.arm_angle_degrees.to_radians();
        for (side, sign) in [("left", 1.0), ("right", -1.0)] {
            let dir = v(sign * angle.cos(), -angle.sin(), 0.0);
            let shoulder = v(sign * 0.17 * w, shoulder_y, 0.0);
            let elbow = shoulder + 0.29 * dir;
            let wrist = elbow + 0.25 * dir;
            let tip = wrist + 0.085 * dir;
            pieces.push(Piece::new(shoulder, elbow, 0.05, 0.038, 0.03));
            pieces.push(Piece::new(elbow, wrist, 0.037, 0.027, 0.015));
            let hand_c = 0.5 * (wrist + 0.01 * dir + tip);
            pieces.push(Piece::scaled(
                wrist + 0.01 * dir,
                tip,
                0.032,
                0.028,
                0.015,
                hand_c,
                v(1.0, 1.0, 0.6),
            ));
            let names = match side {
                "left" => ["left_shoulder", "left_elbow", "left_wrist"],
                _ => ["right_shoulder", "right_elbow", "right_wrist"],
            };
            let s = joint(names[0], Some(chest), shoulder);
            let e = joint(names[1], Some(s), elbow);
            joint(names[2], Some(e), wrist);
        }
        for (side, sign) in [("left", 1.0), ("right", -1.0)] {
            let hip = v(sign * 0.09 * w, hip_y, 0.0);
            let ankle = v(sign * 0.125, ANKLE_Y, -0.01);
            let knee = 0.5 * (hip + ankle) + v(0.0, 0.0, 0.015);
            let heel = v(sign * 0.125, 0.042, -0.045);
            let toe_end = v(sign * 0.135, 0.03, 0.15);
            pieces.push(Piece::new(hip, knee, 0.085, 0.055, 0.025));
            pieces.push(Piece::new(knee, ankle, 0.052, 0.038, 0.015));
            pieces.push(Piece::new(heel, toe_end, 0.042, 0.03, 0.02));
            let names = match side {
                "left" => ["left_hip", "left_knee", "left_ankle", "left_toe"],
                _ => ["right_hip", "right_knee", "right_ankle", "right_toe"],
            };
            let h = joint(names[0], Some(hips), hip);
            let k = joint(names[1], Some(h), knee);
            let a = joint(names[2], Some(k), ankle);
            joint(names[3], Some(a), v(sign * 0.132, 0.035, 0.105));
        }
        Body { pieces, joints }
    }

    /// Signed-distance bound of the body (negative inside, 1-Lipschitz).
    pub fn distance(&self, p: DVec3) -> f64 {
        let mut acc = f64::INFINITY;
        for piece in &self.pieces {
            // A piece certainly farther than acc + blend cannot change the result.
            if piece.lower_bound(p) >= acc + piece.blend {
                continue;
            }
            let d = piece.distance(p);
            acc = if acc.is_finite() { smooth_min(acc, d, piece.blend) } else { d };
        }
        acc
    }

    /// Axis-aligned box containing the body, with `margin` on every side.
    pub fn bounds(&self, margin: f64) -> (DVec3, DVec3) {
        let mut lo = DVec3::splat(f64::INFINITY);
        let mut hi = DVec3::splat(f64::NEG_INFINITY);
        for piece in &self.pieces {
            lo = lo.min(piece.bound_centre - DVec3::splat(piece.bound_radius));
            hi = hi.max(piece.bound_centre + DVec3::splat(piece.bound_radius));
        }
        (lo - DVec3::splat(margin), hi + DVec3::splat(margin))
    }
}

/// A 64-bit mix (the splitmix64 finaliser): deterministic lattice hashing.
fn mix(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// Value at lattice point (i, j, k), uniform in [-1, 1].
fn lattice(seed: u64, i: i64, j: i64, k: i64) -> f64 {
    let h = mix(seed ^ mix((i as u64) ^ mix((j as u64) ^ mix(k as u64))));
    (h >> 11) as f64 / (1u64 << 52) as f64 - 1.0
}

/// Value noise in [-1, 1] with unit lattice spacing, quintic fade (C2 across cells).
/// Its gradient is at most 2 * 1.875 * sqrt(3) = 6.5 per unit.
pub fn value_noise(seed: u64, p: DVec3) -> f64 {
    let f = p.floor();
    let r = p - f;
    let (i, j, k) = (f.x as i64, f.y as i64, f.z as i64);
    let fade = |t: f64| t * t * t * (t * (t * 6.0 - 15.0) + 10.0);
    let (u, v, w) = (fade(r.x), fade(r.y), fade(r.z));
    let lerp = |a: f64, b: f64, t: f64| a + (b - a) * t;
    let c = |di: i64, dj: i64, dk: i64| lattice(seed, i + di, j + dj, k + dk);
    let x00 = lerp(c(0, 0, 0), c(1, 0, 0), u);
    let x10 = lerp(c(0, 1, 0), c(1, 1, 0), u);
    let x01 = lerp(c(0, 0, 1), c(1, 0, 1), u);
    let x11 = lerp(c(0, 1, 1), c(1, 1, 1), u);
    lerp(lerp(x00, x10, v), lerp(x01, x11, v), w)
}

/// A cloth-like wrinkle band: ridges across `axis` near `centre`, within `radius` of the axis.
#[derive(Clone, Debug)]
struct Band {
    centre: DVec3,
    axis: DVec3,
    half_width: f64,
    radius: f64,
    wavelength: f64,
}

/// The scan's surface detail: an outward displacement (metres) added to the body's surface.
#[derive(Clone, Debug)]
pub struct Detail {
    seed: u64,
    bands: Vec<Band>,
}

/// Bumps: amplitude and feature size of the two noise octaves.
const BUMP: [(f64, f64); 2] = [(0.002, 0.025), (0.0006, 0.014)];
/// Wrinkle amplitude, and the scale of the noise that bends the ridges.
const WRINKLE: f64 = 0.0025;
const WRINKLE_WARP: (f64, f64) = (1.5, 0.05);

impl Detail {
    /// Detail for `body`: bumps everywhere, wrinkle bands at the elbows, knees, waist and hems.
    pub fn new(body: &Body, seed: u64) -> Detail {
        let at =
            |name: &str| body.joints.iter().find(|j| j.name == name).map(|j| j.position).unwrap_or_default();
        let mut bands = Vec::new();
        let mut limb = |a: &str, b: &str, c: &str, radius: f64| {
            let (pa, pb, pc) = (at(a), at(b), at(c));
            let axis = (pc - pa).normalize_or(DVec3::Y);
            bands.push(Band { centre: pb, axis, half_width: 0.07, radius, wavelength: 0.03 });
        };
        limb("left_shoulder", "left_elbow", "left_wrist", 0.07);
        limb("right_shoulder", "right_elbow", "right_wrist", 0.07);
        limb("left_hip", "left_knee", "left_ankle", 0.08);
        limb("right_hip", "right_knee", "right_ankle", 0.08);
        // Trouser hems above the ankles, a shirt's folds at the waist.
        for (knee, ankle) in [("left_knee", "left_ankle"), ("right_knee", "right_ankle")] {
            let (k, a) = (at(knee), at(ankle));
            let axis = (k - a).normalize_or(DVec3::Y);
            bands.push(Band {
                centre: a + 0.1 * axis,
                axis,
                half_width: 0.05,
                radius: 0.08,
                wavelength: 0.025,
            });
        }
        let waist = 0.5 * (at("hips") + at("spine"));
        bands.push(Band { centre: waist, axis: DVec3::Y, half_width: 0.08, radius: 0.26, wavelength: 0.035 });
        Detail { seed, bands }
    }

    /// A bound on |grad displacement|: the noise octaves' and one band's (ridges, their bending
    /// and both windows), so body - detail is (1 + slope)-Lipschitz.
    pub fn slope() -> f64 {
        let bumps: f64 = BUMP.iter().map(|(a, s)| 6.5 * a / s).sum();
        let min_wavelength = 0.025;
        let (warp, warp_scale) = WRINKLE_WARP;
        // Ridge: 2 pi A / lambda; warp: A * warp * 6.5 / scale; windows: A * 1.54 / width each
        // (the smoothstep-squared windows' slopes, widths >= 0.02 m).
        let ridge = WRINKLE * std::f64::consts::TAU / min_wavelength;
        let bend = WRINKLE * warp * 6.5 / warp_scale;
        let windows = 2.0 * WRINKLE * 1.54 / 0.02;
        bumps + ridge + bend + windows
    }

    /// Outward displacement at p.
    pub fn displacement(&self, p: DVec3) -> f64 {
        let mut d = 0.0;
        for (o, (amplitude, size)) in BUMP.iter().enumerate() {
            d += amplitude * value_noise(self.seed.wrapping_add(o as u64), p / *size);
        }
        for (b, band) in self.bands.iter().enumerate() {
            let rel = p - band.centre;
            let t = rel.dot(band.axis);
            if t.abs() >= band.half_width {
                continue;
            }
            let r = (rel - t * band.axis).length();
            if r >= band.radius {
                continue;
            }
            let along = window(t.abs() / band.half_width);
            // The radial window fades over the outer 0.02 m.
            let across = window(((r - (band.radius - 0.02)) / 0.02).max(0.0));
            let warp =
                WRINKLE_WARP.0 * value_noise(self.seed.wrapping_add(100 + b as u64), p / WRINKLE_WARP.1);
            let phase = std::f64::consts::TAU * t / band.wavelength + warp;
            d += WRINKLE * along * across * phase.sin();
            // The bands do not overlap (tested): at most one applies, as `slope` assumes.
            break;
        }
        d
    }

    /// A bound on |displacement|.
    pub fn max_amplitude() -> f64 {
        BUMP.iter().map(|(a, _)| a).sum::<f64>() + WRINKLE
    }

    /// Whether p lies in more than one band (the bands must not overlap).
    pub fn bands_at(&self, p: DVec3) -> usize {
        self.bands
            .iter()
            .filter(|band| {
                let rel = p - band.centre;
                let t = rel.dot(band.axis);
                t.abs() < band.half_width && (rel - t * band.axis).length() < band.radius
            })
            .count()
    }
}

/// 1 at 0 falling smoothly to 0 at 1: (1 - x^2)^2, slope at most 1.54.
fn window(x: f64) -> f64 {
    if x >= 1.0 {
        0.0
    } else {
        let y = 1.0 - x * x;
        y * y
    }
}
