//! A small software renderer for reports: shaded meshes (a z-buffered rasteriser, Lambert
//! shading from a head light plus ambient), per-vertex colours such as error heat maps, a colour
//! ramp with a legend, and 8-bit RGB PNG output. No display or GPU needed; deterministic.

use std::path::Path;

use glam::DVec3;

use crate::error::{Error, Result};
use crate::mesh::Mesh;

/// An 8-bit RGB image, row-major, row 0 at the top.
#[derive(Clone, Debug, PartialEq)]
pub struct Image {
    pub width: u32,
    pub height: u32,
    pub pixels: Vec<[u8; 3]>,
}

impl Image {
    pub fn new(width: u32, height: u32, background: [u8; 3]) -> Image {
        Image { width, height, pixels: vec![background; width as usize * height as usize] }
    }

    pub fn get(&self, x: u32, y: u32) -> [u8; 3] {
        self.pixels[(y * self.width + x) as usize]
    }

    fn put(&mut self, x: i64, y: i64, c: [u8; 3]) {
        if x >= 0 && y >= 0 && (x as u32) < self.width && (y as u32) < self.height {
            self.pixels[(y as u32 * self.width + x as u32) as usize] = c;
        }
    }

    /// Writes an 8-bit RGB PNG.
    pub fn save_png(&self, path: &Path) -> Result<()> {
        let name = path.display().to_string();
        let io = |e: String| Error::Io { path: name.clone(), message: e };
        let mut bytes = Vec::new();
        let mut encoder = png::Encoder::new(&mut bytes, self.width, self.height);
        encoder.set_color(png::ColorType::Rgb);
        encoder.set_depth(png::BitDepth::Eight);
        let mut writer = encoder.write_header().map_err(|e| io(format!("cannot encode PNG: {e}")))?;
        let flat: Vec<u8> = self.pixels.iter().flatten().copied().collect();
        writer.write_image_data(&flat).map_err(|e| io(format!("cannot encode PNG: {e}")))?;
        writer.finish().map_err(|e| io(format!("cannot encode PNG: {e}")))?;
        crate::files::write_atomic(path, &bytes)
    }
}

/// Where the camera looks from: a direction from the mesh's centre (the camera frames the
/// whole bounding sphere) and the up vector.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct View {
    pub direction: DVec3,
    pub up: DVec3,
    /// Vertical field of view in degrees.
    pub fov_degrees: f64,
}

impl Default for View {
    fn default() -> Self {
        View { direction: DVec3::new(0.6, 0.35, 1.0), up: DVec3::Y, fov_degrees: 30.0 }
    }
}

/// The colour ramp of heat maps, t in [0, 1]: dark blue, cyan, green, yellow, red.
pub fn heat_colour(t: f64) -> [u8; 3] {
    const STOPS: [[f64; 3]; 5] =
        [[0.10, 0.15, 0.60], [0.10, 0.70, 0.90], [0.20, 0.80, 0.30], [0.95, 0.85, 0.15], [0.85, 0.10, 0.10]];
    let t = if t.is_finite() { t.clamp(0.0, 1.0) } else { 0.0 } * (STOPS.len() - 1) as f64;
    let i = (t.floor() as usize).min(STOPS.len() - 2);
    let f = t - i as f64;
    std::array::from_fn(|c| ((STOPS[i][c] * (1.0 - f) + STOPS[i + 1][c] * f) * 255.0).round() as u8)
}

/// Renders `mesh` shaded, coloured per vertex (`colours`, one per vertex) or light grey.
pub fn render(
    mesh: &Mesh,
    colours: Option<&[[u8; 3]]>,
    view: &View,
    width: u32,
    height: u32,
) -> Result<Image> {
    if width == 0 || height == 0 || width > 8192 || height > 8192 {
        return Err(Error::InvalidArgument(format!(
            "image size {width} x {height} must be in 1..=8192 each"
        )));
    }
    if let Some(c) = colours
        && c.len() != mesh.vertex_count()
    {
        return Err(Error::InvalidArgument(format!(
            "{} colours for {} vertices",
            c.len(),
            mesh.vertex_count()
        )));
    }
    let dir = view
        .direction
        .try_normalize()
        .ok_or_else(|| Error::InvalidArgument("view direction is zero".into()))?;
    let (lo, hi) = mesh.bbox();
    let centre = (lo + hi) * 0.5;
    let radius = ((hi - lo).length() * 0.5).max(1e-12);
    let fov = view.fov_degrees.clamp(1.0, 170.0).to_radians();
    let distance = radius / (fov * 0.5).sin();
    let eye = centre + dir * distance;
    let aspect = width as f64 / height as f64;
    // Camera basis: forward, right, up; perspective divide by the depth along forward.
    let forward = -dir;
    let right = forward
        .cross(view.up)
        .try_normalize()
        .ok_or_else(|| Error::InvalidArgument("view up is parallel to the view direction".into()))?;
    let up = right.cross(forward);
    let focal = 1.0 / (fov * 0.5).tan();
    let normals = mesh.vertex_normals();
    let screen: Vec<DVec3> = mesh
        .positions()
        .iter()
        .map(|p| {
            let d = p.as_dvec3() - eye;
            let z = d.dot(forward);
            let (x, y) = (focal * d.dot(right) / (z * aspect), focal * d.dot(up) / z);
            DVec3::new((x + 1.0) * 0.5 * width as f64, (1.0 - y) * 0.5 * height as f64, z)
        })
        .collect();
    let shade: Vec<f64> = normals
        .iter()
        .zip(mesh.positions())
        .map(|(n, p)| {
            let to_eye = (eye - p.as_dvec3()).normalize_or_zero();
            0.25 + 0.75 * n.dot(to_eye).abs()
        })
        .collect();
    let base = |v: usize| colours.map(|c| c[v]).unwrap_or([205, 205, 200]);
    let mut image = Image::new(width, height, [255, 255, 255]);
    let mut depth = vec![f64::INFINITY; width as usize * height as usize];
    for tri in mesh.triangles() {
        let [a, b, c] = tri.map(|v| screen[v as usize]);
        if [a, b, c].iter().any(|p| !p.is_finite() || p.z <= distance * 1e-3) {
            continue;
        }
        let area = (b.x - a.x) * (c.y - a.y) - (b.y - a.y) * (c.x - a.x);
        if area.abs() < 1e-12 {
            continue;
        }
        let x0 = a.x.min(b.x).min(c.x).floor().max(0.0) as i64;
        let x1 = a.x.max(b.x).max(c.x).ceil().min(width as f64 - 1.0) as i64;
        let y0 = a.y.min(b.y).min(c.y).floor().max(0.0) as i64;
        let y1 = a.y.max(b.y).max(c.y).ceil().min(height as f64 - 1.0) as i64;
        for y in y0..=y1 {
            for x in x0..=x1 {
                let (px, py) = (x as f64 + 0.5, y as f64 + 0.5);
                let wa = ((b.x - px) * (c.y - py) - (b.y - py) * (c.x - px)) / area;
                let wb = ((c.x - px) * (a.y - py) - (c.y - py) * (a.x - px)) / area;
                let wc = 1.0 - wa - wb;
                if wa < 0.0 || wb < 0.0 || wc < 0.0 {
                    continue;
                }
                let z = wa * a.z + wb * b.z + wc * c.z;
                let slot = (y as u32 * width + x as u32) as usize;
                if z >= depth[slot] {
                    continue;
                }
                depth[slot] = z;
                let [i, j, k] = tri.map(|v| v as usize);
                let s = wa * shade[i] + wb * shade[j] + wc * shade[k];
                let colour: [u8; 3] = std::array::from_fn(|ch| {
                    let v = wa * base(i)[ch] as f64 + wb * base(j)[ch] as f64 + wc * base(k)[ch] as f64;
                    (v * s).round().clamp(0.0, 255.0) as u8
                });
                image.put(x, y, colour);
            }
        }
    }
    Ok(image)
}

/// 3 x 5 pixel glyphs for legend labels and titles: digits, '.', '-', '+', lower-case 'e' (the
/// numbers' exponent), upper-case letters, '(', ')', ',', ':', '%', '/' and ' '. Each row's
/// bits 4, 2, 1 are its left, middle and right pixels; any other character is blank.
fn glyph(c: char) -> [u8; 5] {
    match c {
        '0' => [7, 5, 5, 5, 7],
        '1' => [2, 6, 2, 2, 7],
        '2' => [7, 1, 7, 4, 7],
        '3' => [7, 1, 7, 1, 7],
        '4' => [5, 5, 7, 1, 1],
        '5' => [7, 4, 7, 1, 7],
        '6' => [7, 4, 7, 5, 7],
        '7' => [7, 1, 1, 1, 1],
        '8' => [7, 5, 7, 5, 7],
        '9' => [7, 5, 7, 1, 7],
        '.' => [0, 0, 0, 0, 2],
        '-' => [0, 0, 7, 0, 0],
        '+' => [0, 2, 7, 2, 0],
        'e' => [0, 7, 7, 4, 7],
        'A' => [2, 5, 7, 5, 5],
        'B' => [6, 5, 6, 5, 6],
        'C' => [3, 4, 4, 4, 3],
        'D' => [6, 5, 5, 5, 6],
        'E' => [7, 4, 6, 4, 7],
        'F' => [7, 4, 6, 4, 4],
        'G' => [3, 4, 5, 5, 3],
        'H' => [5, 5, 7, 5, 5],
        'I' => [7, 2, 2, 2, 7],
        'J' => [1, 1, 1, 5, 2],
        'K' => [5, 5, 6, 5, 5],
        'L' => [4, 4, 4, 4, 7],
        'M' => [5, 7, 7, 5, 5],
        'N' => [6, 5, 5, 5, 5],
        'O' => [2, 5, 5, 5, 2],
        'P' => [6, 5, 6, 4, 4],
        'Q' => [2, 5, 5, 7, 3],
        'R' => [6, 5, 6, 5, 5],
        'S' => [3, 4, 2, 1, 6],
        'T' => [7, 2, 2, 2, 2],
        'U' => [5, 5, 5, 5, 7],
        'V' => [5, 5, 5, 5, 2],
        'W' => [5, 5, 7, 7, 5],
        'X' => [5, 5, 2, 5, 5],
        'Y' => [5, 5, 2, 2, 2],
        'Z' => [7, 1, 2, 4, 7],
        '(' => [1, 2, 2, 2, 1],
        ')' => [4, 2, 2, 2, 4],
        ',' => [0, 0, 0, 2, 4],
        ':' => [0, 2, 0, 2, 0],
        '%' => [5, 1, 2, 4, 5],
        '/' => [1, 1, 2, 4, 4],
        _ => [0, 0, 0, 0, 0],
    }
}

/// Draws `text` (the characters of [`glyph`]) at (x, y), each glyph pixel `scale` pixels.
pub fn draw_text(image: &mut Image, text: &str, x: i64, y: i64, scale: i64, colour: [u8; 3]) {
    glyph_pixels(text, scale, |dx, dy| image.put(x + dx, y + dy, colour));
}

/// Draws `text` turned a quarter turn anticlockwise, read from bottom to top: its first
/// character's bottom-left corner (as upright text) at (x, y + 1) with the line going up.
pub fn draw_text_vertical(image: &mut Image, text: &str, x: i64, y: i64, scale: i64, colour: [u8; 3]) {
    // Upright (dx, dy) goes to (dy, -dx): rows become columns, left to right becomes upwards.
    glyph_pixels(text, scale, |dx, dy| image.put(x + dy, y - dx, colour));
}

/// Calls `put(dx, dy)` for every pixel of `text` set upright at the origin, each glyph pixel
/// `scale` x `scale` pixels and each character 4 glyph pixels wide.
fn glyph_pixels(text: &str, scale: i64, mut put: impl FnMut(i64, i64)) {
    for (k, ch) in text.chars().enumerate() {
        for (row, bits) in glyph(ch).iter().enumerate() {
            for col in (0..3).filter(|col| bits & (4 >> col) != 0) {
                for dy in 0..scale {
                    for dx in 0..scale {
                        put((k as i64 * 4 + col) * scale + dx, row as i64 * scale + dy);
                    }
                }
            }
        }
    }
}

/// Adds a vertical colour bar of the heat ramp at the right edge, labelled with `min` at the
/// bottom, `max` at the top and the middle value, and `title` (what the numbers are and their
/// unit, e.g. "DISTANCE TO MODEL (SCAN UNITS)"; upper case, see [`glyph`]) read upwards along
/// the bar's left side. A picture `h` pixels high has room for `(h / 160).max(1)` x 34
/// characters of title.
pub fn draw_legend(image: &mut Image, min: f64, max: f64, title: &str) {
    let (w, h) = (image.width as i64, image.height as i64);
    let scale = (h / 160).max(1);
    let (bar_w, margin) = (12 * scale, 8 * scale);
    let (top, bottom) = (margin + 4 * scale, h - margin - 4 * scale);
    let x0 = w - margin - bar_w - 28 * scale;
    for y in top..=bottom {
        let t = (bottom - y) as f64 / (bottom - top).max(1) as f64;
        for x in x0..x0 + bar_w {
            image.put(x, y, heat_colour(t));
        }
    }
    let label = |v: f64| format!("{v:.2e}");
    let black = [20, 20, 20];
    draw_text(image, &label(max), x0 + bar_w + 2 * scale, top - 2 * scale, scale, black);
    draw_text(
        image,
        &label((min + max) * 0.5),
        x0 + bar_w + 2 * scale,
        (top + bottom) / 2 - 2 * scale,
        scale,
        black,
    );
    draw_text(image, &label(min), x0 + bar_w + 2 * scale, bottom - 4 * scale, scale, black);
    // The title, centred on the bar, 3 glyph pixels left of it.
    let length = (4 * title.chars().count() as i64 - 1).max(0) * scale;
    draw_text_vertical(image, title, x0 - 8 * scale, (top + bottom + length) / 2, scale, black);
}

/// Per-vertex heat colours of `values` over [min, max] (min = max: all at the bottom colour).
pub fn heat_colours(values: &[f64], min: f64, max: f64) -> Vec<[u8; 3]> {
    let span = max - min;
    values.iter().map(|&v| heat_colour(if span > 0.0 { (v - min) / span } else { 0.0 })).collect()
}

/// The silhouette of `mesh` in a calibrated view: `project` maps a world point to pixel
/// coordinates (pixel (0, 0) is the centre of the top-left pixel; None behind the camera), and a
/// pixel is foreground (true) when its centre lies in the projection of some triangle, edges
/// included. Triangles with a corner behind the camera are skipped. Row-major, row 0 at the top.
pub fn silhouette(
    mesh: &Mesh,
    project: &(dyn Fn(DVec3) -> Option<glam::DVec2> + Sync),
    width: u32,
    height: u32,
) -> Result<Vec<bool>> {
    if width == 0 || height == 0 || width > 65536 || height > 65536 {
        return Err(Error::InvalidArgument(format!(
            "image size {width} x {height} must be in 1..=65536 each"
        )));
    }
    let (w, h) = (width as usize, height as usize);
    let mut mask = Vec::new();
    mask.try_reserve_exact(w * h)
        .map_err(|_| Error::OutOfMemory(format!("a silhouette of {width} x {height}")))?;
    mask.resize(w * h, false);
    let screen: Vec<Option<glam::DVec2>> = mesh.positions().iter().map(|p| project(p.as_dvec3())).collect();
    for tri in mesh.triangles() {
        let [Some(a), Some(b), Some(c)] = tri.map(|v| screen[v as usize]) else { continue };
        let area = (b.x - a.x) * (c.y - a.y) - (b.y - a.y) * (c.x - a.x);
        if area == 0.0 || !area.is_finite() {
            continue;
        }
        let x0 = a.x.min(b.x).min(c.x).ceil().max(0.0);
        let x1 = a.x.max(b.x).max(c.x).floor().min(w as f64 - 1.0);
        let y0 = a.y.min(b.y).min(c.y).ceil().max(0.0);
        let y1 = a.y.max(b.y).max(c.y).floor().min(h as f64 - 1.0);
        if x0 > x1 || y0 > y1 {
            continue;
        }
        for y in y0 as usize..=y1 as usize {
            let py = y as f64;
            for x in x0 as usize..=x1 as usize {
                let px = x as f64;
                let wa = ((b.x - px) * (c.y - py) - (b.y - py) * (c.x - px)) / area;
                let wb = ((c.x - px) * (a.y - py) - (c.y - py) * (a.x - px)) / area;
                if wa >= 0.0 && wb >= 0.0 && wa + wb <= 1.0 {
                    mask[x + w * y] = true;
                }
            }
        }
    }
    Ok(mask)
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Vec3;

    fn quad() -> Mesh {
        let p = vec![
            Vec3::new(-1.0, -1.0, 0.0),
            Vec3::new(1.0, -1.0, 0.0),
            Vec3::new(1.0, 1.0, 0.0),
            Vec3::new(-1.0, 1.0, 0.0),
        ];
        Mesh::new(p, vec![[0, 1, 2], [0, 2, 3]]).unwrap()
    }

    #[test]
    fn a_square_facing_the_camera_fills_the_middle_and_leaves_the_corners() {
        let view = View { direction: DVec3::Z, up: DVec3::Y, fov_degrees: 30.0 };
        let img = render(&quad(), None, &view, 101, 101).unwrap();
        // Facing the camera, lit by a head light: every corner sees the eye (at distance
        // d = sqrt 2 / sin 15°) at cos = d / sqrt(d^2 + 2), shade 0.25 + 0.75 cos, interpolated.
        let d = 2f64.sqrt() / 15f64.to_radians().sin();
        let shade = 0.25 + 0.75 * d / (d * d + 2.0).sqrt();
        let grey = [205.0, 205.0, 200.0].map(|c: f64| (c * shade).round() as u8);
        assert_eq!(img.get(50, 50), grey);
        // The square's half-diagonal is the framing radius, so its edges reach ~0.7 of the way
        // to the image border: the corners stay background.
        assert_eq!(img.get(0, 0), [255, 255, 255]);
        let covered = img.pixels.iter().filter(|p| **p != [255, 255, 255]).count();
        // Framing radius sqrt 2 at distance sqrt 2 / sin 15°: the half side 1 spans
        // sin 15° / (sqrt 2 tan 15°) = cos 15° / sqrt 2 of the half image.
        let expected = (101.0 * 15f64.to_radians().cos() / 2f64.sqrt()).powi(2);
        assert!(
            (covered as f64 / expected - 1.0).abs() < 0.1,
            "{covered} pixels covered, about {expected:.0} expected"
        );
        // Per-vertex colours are interpolated: red and blue halves meet in the middle.
        let colours = [[255, 0, 0], [255, 0, 0], [0, 0, 255], [0, 0, 255]];
        let img = render(&quad(), Some(&colours), &view, 101, 101).unwrap();
        let low = img.get(50, 75);
        let high = img.get(50, 25);
        assert!(low[0] > low[2] && high[2] > high[0], "{low:?} {high:?}");
    }

    #[test]
    fn the_nearer_surface_hides_the_farther_one() {
        let mut p: Vec<Vec3> = quad().positions().to_vec();
        p.extend(quad().positions().iter().map(|v| Vec3::new(v.x * 0.5, v.y * 0.5, v.z + 0.5)));
        let mesh = Mesh::new(p, vec![[0, 1, 2], [0, 2, 3], [4, 5, 6], [4, 6, 7]]).unwrap();
        let colours = [[255, 0, 0]; 4].into_iter().chain([[0, 0, 255]; 4]).collect::<Vec<_>>();
        let view = View { direction: DVec3::Z, up: DVec3::Y, fov_degrees: 30.0 };
        let img = render(&mesh, Some(&colours), &view, 101, 101).unwrap();
        let c = img.get(50, 50);
        assert!(c[2] > 200 && c[0] == 0, "the small blue square in front: {c:?}");
    }

    #[test]
    fn ramp_legend_png_and_errors() {
        assert_eq!(heat_colour(0.0), [26, 38, 153]);
        assert_eq!(heat_colour(1.0), [217, 26, 26]);
        assert_eq!(heat_colour(f64::NAN), heat_colour(0.0));
        let mut img = Image::new(200, 160, [255, 255, 255]);
        draw_legend(&mut img, 0.0, 0.5, "");
        assert!(img.pixels.contains(&[20, 20, 20]), "labels drawn");
        assert!(img.pixels.contains(&heat_colour(1.0)));
        let path = std::env::temp_dir().join(format!("layermesh-render-{}.png", std::process::id()));
        img.save_png(&path).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(&bytes[1..4], b"PNG");
        std::fs::remove_file(&path).unwrap();
        assert!(render(&quad(), None, &View::default(), 0, 10).is_err());
        assert!(
            render(&quad(), Some(&[[0, 0, 0]]), &View::default(), 10, 10)
                .unwrap_err()
                .to_string()
                .contains("1 colours for 4")
        );
        assert_eq!(heat_colours(&[0.0, 1.0], 0.0, 1.0), vec![heat_colour(0.0), heat_colour(1.0)]);
    }

    /// The legend's title: every pixel of each glyph drawn, upwards in the strip left of the
    /// bar, and nothing else there.
    #[test]
    fn the_legend_says_what_its_numbers_are() {
        let black = [20, 20, 20];
        let title = "DISTANCE TO MODEL (SCAN UNITS)";
        // Every character of the titles the pipeline draws has a glyph of its own.
        let letters: Vec<[u8; 5]> = title.chars().filter(|c| *c != ' ').map(glyph).collect();
        assert!(letters.iter().all(|g| g.iter().any(|&r| r != 0)), "a blank glyph in {title:?}");
        let all: Vec<[u8; 5]> = ('A'..='Z').map(glyph).collect();
        for (i, g) in all.iter().enumerate() {
            assert!(!all[..i].contains(g), "{} looks like an earlier letter", (b'A' + i as u8) as char);
        }
        for (h, scale) in [(160u32, 1i64), (480, 3)] {
            let w = 2 * h;
            let (mut with, mut without) =
                (Image::new(w, h, [255, 255, 255]), Image::new(w, h, [255, 255, 255]));
            draw_legend(&mut with, 0.0, 0.5, title);
            draw_legend(&mut without, 0.0, 0.5, "");
            let changed: Vec<(u32, u32)> = (0..h)
                .flat_map(|y| (0..w).map(move |x| (x, y)))
                .filter(|&(x, y)| with.get(x, y) != without.get(x, y))
                .collect();
            // As many pixels as the glyphs have bits, each scale x scale, all black.
            let bits: u32 = title.chars().flat_map(glyph).map(|r| r.count_ones()).sum();
            assert_eq!(changed.len() as i64, bits as i64 * scale * scale);
            assert!(changed.iter().all(|&(x, y)| with.get(x, y) == black));
            // In the strip between the picture and the bar (60 x scale wide at the right edge,
            // the bar 48 x scale from it), and within the picture's height.
            let x0 = w as i64 - 48 * scale;
            assert!(changed.iter().all(|&(x, y)| {
                (x0 - 8 * scale..x0 - 3 * scale).contains(&(x as i64)) && y > 0 && y < h - 1
            }));
            // Read upwards: the first character ('D') is at the bottom, the last (')', whose
            // right column is blank) on top.
            let lowest = changed.iter().map(|p| p.1).max().unwrap();
            let highest = changed.iter().map(|p| p.1).min().unwrap();
            assert_eq!(lowest - highest + 1, (4 * (title.len() as u32 - 1) + 2) * scale as u32);
            // The 'D' (rows 6 5 5 5 6) turned: its first column (row 0 upright: bits 4, 2) at
            // the bottom two glyph pixels of the leftmost column.
            let left = changed.iter().map(|p| p.0).min().unwrap();
            assert_eq!(with.get(left, lowest), black);
            assert_eq!(with.get(left, lowest - scale as u32), black);
            assert_eq!(with.get(left, lowest - 2 * scale as u32), [255, 255, 255]);
        }
    }
}
