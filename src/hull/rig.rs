//! The rig file (docs/hull.md, docs/hull-rig.schema.json) and its PNG silhouettes.
//!
//! `{"views": [{"image": "cam0.png", "K": [[fx,0,cx],[0,fy,cy],[0,0,1]], "R": [[..],[..],[..]],
//! "t": [tx,ty,tz], "distortion": [k1,k2,p1,p2,k3], "width": W, "height": H}, ...], "units": "m"}`,
//! or `"P"` (3x4) instead of K/R/t. Image paths are relative to the rig file's folder.

use std::io::Cursor;
use std::path::{Path, PathBuf};

use serde_json::Value;

use super::{Camera, Silhouette, validate_views};
use crate::error::{Error, Result};

#[derive(Clone, Debug, PartialEq)]
pub struct RigView {
    /// The image path as resolved against the rig file's folder.
    pub image: PathBuf,
    pub camera: Camera,
    /// Declared image size, checked against the image when given.
    pub size: Option<(u32, u32)>,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Rig {
    pub views: Vec<RigView>,
    pub units: String,
}

/// Largest image accepted (pixels); a header claiming more is refused before decoding.
pub const MAX_IMAGE_PIXELS: u64 = 1 << 28;

fn numbers(v: &Value, rows: usize, cols: usize, what: &str) -> std::result::Result<Vec<Vec<f64>>, String> {
    let shape = || format!("{what} must be a {rows}x{cols} array of numbers");
    let rs = v.as_array().filter(|r| r.len() == rows).ok_or_else(shape)?;
    rs.iter()
        .map(|r| {
            let cs = r.as_array().filter(|c| c.len() == cols).ok_or_else(shape)?;
            cs.iter().map(|x| x.as_f64().filter(|x| x.is_finite()).ok_or_else(shape)).collect()
        })
        .collect()
}

fn vector(v: &Value, n: usize, what: &str) -> std::result::Result<Vec<f64>, String> {
    let shape = || format!("{what} must be an array of {n} finite numbers");
    let xs = v.as_array().filter(|x| x.len() == n).ok_or_else(shape)?;
    xs.iter().map(|x| x.as_f64().filter(|x| x.is_finite()).ok_or_else(shape)).collect()
}

fn parse_view(v: &Value, base: &Path) -> std::result::Result<RigView, String> {
    let obj = v.as_object().ok_or("must be an object")?;
    let image = obj.get("image").and_then(Value::as_str).ok_or("\"image\" (a path) is required")?;
    let camera = if let Some(p) = obj.get("P") {
        if obj.contains_key("K") || obj.contains_key("R") || obj.contains_key("t") {
            return Err("give either \"P\" or \"K\", \"R\", \"t\", not both".into());
        }
        let p = numbers(p, 3, 4, "P")?;
        let p: [[f64; 4]; 3] = std::array::from_fn(|i| std::array::from_fn(|j| p[i][j]));
        Camera::from_projection(p).map_err(|e| e.to_string())?
    } else {
        let get = |k: &str| obj.get(k).ok_or(format!("\"{k}\" is required (or \"P\")"));
        let k = numbers(get("K")?, 3, 3, "K")?;
        let r = numbers(get("R")?, 3, 3, "R")?;
        let t = vector(get("t")?, 3, "t")?;
        let m = |a: &Vec<Vec<f64>>| -> [[f64; 3]; 3] {
            std::array::from_fn(|i| std::array::from_fn(|j| a[i][j]))
        };
        Camera::new(m(&k), m(&r), [t[0], t[1], t[2]])
    };
    let mut camera = camera;
    if let Some(d) = obj.get("distortion") {
        let d = vector(d, 5, "distortion")?;
        camera.distortion = [d[0], d[1], d[2], d[3], d[4]];
    }
    let dim = |k: &str| -> std::result::Result<Option<u32>, String> {
        obj.get(k)
            .map(|v| v.as_u64().filter(|&x| x > 0 && x <= u32::MAX as u64).map(|x| x as u32))
            .map(|x| x.ok_or(format!("\"{k}\" must be a positive integer")))
            .transpose()
    };
    let size = match (dim("width")?, dim("height")?) {
        (Some(w), Some(h)) => Some((w, h)),
        (None, None) => None,
        _ => return Err("give both \"width\" and \"height\" or neither".into()),
    };
    Ok(RigView { image: base.join(image), camera, size })
}

/// Parses a rig file's text; `name` is used in messages, `base` resolves image paths.
pub fn parse_rig(text: &str, name: &str, base: &Path) -> Result<Rig> {
    let parse = |location: String, message: String| Error::Parse { path: name.into(), location, message };
    let root: Value = serde_json::from_str(text).map_err(|e| parse("JSON".into(), e.to_string()))?;
    let views = root
        .get("views")
        .and_then(Value::as_array)
        .ok_or_else(|| parse("views".into(), "\"views\" (an array) is required".into()))?;
    let units = match root.get("units") {
        None => "m".to_string(),
        Some(u) => u.as_str().ok_or_else(|| parse("units".into(), "must be a string".into()))?.to_string(),
    };
    let views = views
        .iter()
        .enumerate()
        .map(|(i, v)| parse_view(v, base).map_err(|m| parse(format!("views[{i}]"), m)))
        .collect::<Result<Vec<_>>>()?;
    if views.len() < 2 {
        return Err(parse(
            "views".into(),
            format!("a visual hull needs at least 2 views, got {}", views.len()),
        ));
    }
    Ok(Rig { views, units })
}

pub fn read_rig(path: &Path) -> Result<Rig> {
    let bytes = crate::files::read(path)?;
    let name = path.display().to_string();
    let text = std::str::from_utf8(&bytes).map_err(|e| Error::Parse {
        path: name.clone(),
        location: "text".into(),
        message: e.to_string(),
    })?;
    parse_rig(text, &name, path.parent().unwrap_or(Path::new(".")))
}

/// Decodes a silhouette PNG: 8- or 16-bit (lower depths and palettes expanded), grey, grey +
/// alpha, RGB or RGBA. A pixel is foreground when its value exceeds `threshold` times the
/// full range: the grey value, the largest of R, G, B, or the alpha when there is one.
pub fn decode_silhouette(bytes: &[u8], name: &str, threshold: f64) -> Result<Silhouette> {
    if !(0.0..1.0).contains(&threshold) {
        return Err(Error::InvalidArgument(format!("threshold {threshold} must be in [0, 1)")));
    }
    let bad = |e: png::DecodingError| Error::Parse {
        path: name.into(),
        location: "PNG data".into(),
        message: e.to_string(),
    };
    let mut decoder = png::Decoder::new(Cursor::new(bytes));
    decoder.set_transformations(png::Transformations::EXPAND);
    let mut reader = decoder.read_info().map_err(bad)?;
    let (w, h) = (reader.info().width, reader.info().height);
    if w as u64 * h as u64 > MAX_IMAGE_PIXELS {
        return Err(Error::Unsupported(format!(
            "{name}: a {w} x {h} image is too large (at most {MAX_IMAGE_PIXELS} pixels)"
        )));
    }
    let size = reader.output_buffer_size().ok_or_else(|| bad(png::DecodingError::LimitsExceeded))?;
    let mut buffer = crate::error::zeroed_bytes(size, &format!("{name}: PNG samples"))?;
    let frame = reader.next_frame(&mut buffer).map_err(bad)?;
    let (colour, depth) = (frame.color_type, frame.bit_depth);
    let channels = colour.samples();
    let wide = depth == png::BitDepth::Sixteen;
    let full = if wide { 65535.0 } else { 255.0 };
    let cut = threshold * full;
    let mut mask = Vec::with_capacity(w as usize * h as usize);
    for row in buffer.chunks_exact(frame.line_size).take(h as usize) {
        for x in 0..w as usize {
            let sample = |c: usize| -> f64 {
                let i = (x * channels + c) * if wide { 2 } else { 1 };
                if wide { u16::from_be_bytes([row[i], row[i + 1]]) as f64 } else { row[i] as f64 }
            };
            let value = match colour {
                png::ColorType::GrayscaleAlpha => sample(1),
                png::ColorType::Rgba => sample(3),
                png::ColorType::Rgb => sample(0).max(sample(1)).max(sample(2)),
                _ => sample(0),
            };
            mask.push((value > cut) as u8);
        }
    }
    Ok(Silhouette { width: w, height: h, mask })
}

/// Reads a rig file and its silhouettes and checks them all; every error names the view.
pub fn load_views(path: &Path, threshold: f64) -> Result<(Rig, Vec<Camera>, Vec<Silhouette>)> {
    let rig = read_rig(path)?;
    let name = path.display();
    let mut silhouettes = Vec::with_capacity(rig.views.len());
    for (i, v) in rig.views.iter().enumerate() {
        let at =
            |m: String| Error::InvalidArgument(format!("{name}: views[{i}] ({}): {m}", v.image.display()));
        let bytes = crate::files::read(&v.image).map_err(|e| match e {
            Error::Io { message, .. } => {
                Error::Io { path: format!("{name}: views[{i}] ({})", v.image.display()), message }
            }
            other => other,
        })?;
        let s = decode_silhouette(&bytes, &v.image.display().to_string(), threshold)
            .map_err(|e| at(e.to_string()))?;
        if let Some((w, h)) = v.size
            && (w, h) != (s.width, s.height)
        {
            return Err(at(format!("the image is {} x {}, the rig says {w} x {h}", s.width, s.height)));
        }
        v.camera.validate(s.width, s.height).map_err(|e| at(e.to_string()))?;
        if s.foreground_pixels() == 0 {
            return Err(at(format!("the silhouette is empty (no pixel above threshold {threshold})")));
        }
        silhouettes.push(s);
    }
    let cameras: Vec<Camera> = rig.views.iter().map(|v| v.camera).collect();
    validate_views(&cameras, &silhouettes)?;
    Ok((rig, cameras, silhouettes))
}

fn rows(m: &[[f64; 3]; 3]) -> Value {
    Value::from(m.iter().map(|r| r.to_vec()).collect::<Vec<_>>())
}

/// Writes `cam{i}.png` (8-bit grey, 255 on foreground) per view and `rig.json` into `dir`;
/// returns the rig file's path.
pub fn write_rig(dir: &Path, cameras: &[Camera], silhouettes: &[Silhouette]) -> Result<PathBuf> {
    let mut views = Vec::new();
    for (i, (c, s)) in cameras.iter().zip(silhouettes).enumerate() {
        let file = format!("cam{i}.png");
        let mut bytes = Vec::new();
        let io = |e: png::EncodingError| Error::Io {
            path: file.clone(),
            message: format!("cannot encode PNG: {e}"),
        };
        {
            let mut encoder = png::Encoder::new(&mut bytes, s.width, s.height);
            encoder.set_color(png::ColorType::Grayscale);
            encoder.set_depth(png::BitDepth::Eight);
            let mut writer = encoder.write_header().map_err(io)?;
            let grey: Vec<u8> = s.mask.iter().map(|&m| if m != 0 { 255 } else { 0 }).collect();
            writer.write_image_data(&grey).map_err(io)?;
            writer.finish().map_err(io)?;
        }
        crate::files::write_atomic(&dir.join(&file), &bytes)?;
        let mut v = serde_json::json!({"image": file, "K": rows(&c.k), "R": rows(&c.r), "t": c.t.to_vec(),
            "width": s.width, "height": s.height});
        if c.has_distortion() {
            v["distortion"] = Value::from(c.distortion.to_vec());
        }
        views.push(v);
    }
    let rig = serde_json::json!({"views": views, "units": "m"});
    let path = dir.join("rig.json");
    let text = serde_json::to_string_pretty(&rig).unwrap_or_default();
    crate::files::write_atomic(&path, text.as_bytes())?;
    Ok(path)
}
