//! Displacement image files: a baked [`DisplacementImage`] written as a 16-bit greyscale PNG or a
//! 32-bit float OpenEXR, always with a JSON sidecar `<image path>.json` that carries what the
//! pixels alone do not: the value mapping, the size and the control mesh's atlas. A file pair
//! written by [`write_displacement`] is everything [`read_displacement`] (and a rebuild) needs.
//!
//! - **PNG** (`.png`): 16-bit greyscale; a code c stands for d = offset + scale * c, with
//!   offset and scale from [`quantisation_for`], so the rounding error is at most scale / 2
//!   (the paper's 0.48 mm figure is this step). Zlib level 9, with the row filter that does best
//!   on a sample of the rows (see `best_png_filter`); a 2048 x 2048 write takes 0.4-1 s.
//! - **EXR** (`.exr`): one 32-bit float channel named "Y" (greyscale, which DCC tools read as
//!   such) holding d itself, PIZ-compressed (lossless; 5-15% smaller than ZIP on smooth and on
//!   masked test images, though slower to read: 0.3 s against 0.06 s at 2048 x 2048). EXR's
//!   first scan line is the top one, as row 0 is here.
//! - **Sidecar**: `format` ("layermesh-displacement"), `version` (1), `encoding` ("png16" or
//!   "exr-f32"), `image` (file name), `width`, `height`, `scale`, `offset` (d = offset + scale *
//!   stored value for both encodings; 1 and 0 for EXR), `quantisation_step` (scale for PNG, 0 for
//!   EXR), `uv_convention`, `triangles` (T), `uvs` (6 T numbers: u0 v0 u1 v1 u2 v2 per
//!   triangle) and `charts` (T chart ids). Numbers are written in their shortest exact form and
//!   parsed back exactly. On reading, `image`, `quantisation_step` and `uv_convention` are
//!   informational (a renamed pair still reads); everything else is checked.
//!
//! The coverage mask is not stored: it only decides which texels count for the PNG's value
//! range, and empty texels are written as code 0 (PNG; it reads back as `offset`) or 0.0 (EXR).

use std::io::Cursor;
use std::path::{Path, PathBuf};

use exr::prelude as exrs;
use exr::prelude::{ReadChannels as _, ReadLayers as _, WritableImage as _};
use glam::DVec2;
use serde_json::{Map, Value};

use super::Atlas;
use crate::error::{Error, Result};

const SIDECAR_FORMAT: &str = "layermesh-displacement";
const SIDECAR_VERSION: u64 = 1;
const UV_CONVENTION: &str = "u right, v up; row 0 at v = 1";
const MAX_CODE: f64 = u16::MAX as f64;

/// A baked displacement image: width x height f32 values, row-major, row 0 at the top.
#[derive(Clone, Debug, PartialEq)]
pub struct DisplacementImage {
    pub width: u32,
    pub height: u32,
    pub values: Vec<f32>,
}

/// The file format, from the image path's extension.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ImageFormat {
    /// `.png`: 16-bit greyscale codes, d = offset + scale * code.
    Png16,
    /// `.exr`: one 32-bit float channel "Y" holding d.
    Exr,
}

impl ImageFormat {
    /// `.png` or `.exr`, in any case; anything else is [`Error::Unsupported`].
    pub fn from_path(path: &Path) -> Result<ImageFormat> {
        let ext = path.extension().map(|e| e.to_string_lossy().to_ascii_lowercase());
        match ext.as_deref() {
            Some("png") => Ok(ImageFormat::Png16),
            Some("exr") => Ok(ImageFormat::Exr),
            other => {
                let found = other.map_or("no extension".to_string(), |e| format!(".{e}"));
                Err(Error::Unsupported(format!(
                    "{}: unsupported displacement image ({found}); expected .png or .exr",
                    path.display()
                )))
            }
        }
    }

    /// The sidecar's `encoding` value.
    pub fn encoding(self) -> &'static str {
        match self {
            ImageFormat::Png16 => "png16",
            ImageFormat::Exr => "exr-f32",
        }
    }
}

/// How a PNG's 16-bit codes map to d: d = offset + scale * code.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Quantisation {
    pub scale: f64,
    pub offset: f64,
    /// The largest rounding error, scale / 2.
    pub max_error: f64,
}

impl Quantisation {
    fn new(scale: f64, offset: f64) -> Quantisation {
        Quantisation { scale, offset, max_error: scale / 2.0 }
    }

    /// The nearest code of d, clamped to [0, 65535].
    pub fn code(&self, d: f32) -> u16 {
        ((f64::from(d) - self.offset) / self.scale).round().clamp(0.0, MAX_CODE) as u16
    }

    /// The value a code stands for.
    pub fn value(&self, code: u16) -> f32 {
        (self.offset + self.scale * f64::from(code)) as f32
    }
}

/// What [`write_displacement`] wrote.
#[derive(Clone, Debug, PartialEq)]
pub struct WrittenImage {
    pub format: ImageFormat,
    pub sidecar_path: PathBuf,
    /// The PNG's value mapping; `None` for EXR, which stores d exactly.
    pub quantisation: Option<Quantisation>,
    pub image_bytes: u64,
    pub sidecar_bytes: u64,
}

/// What [`read_displacement`] read: the image in d units and the atlas's corner UVs and charts
/// (an [`Atlas`] needs the control mesh too: `Atlas::from_corner_uvs(control, uvs)`).
#[derive(Clone, Debug, PartialEq)]
pub struct ReadImage {
    pub image: DisplacementImage,
    pub uvs: Vec<[DVec2; 3]>,
    pub charts: Vec<u32>,
    pub format: ImageFormat,
    pub quantisation: Option<Quantisation>,
}

/// The sidecar of an image file: `<image path>.json`, e.g. `disp.png` -> `disp.png.json`.
pub fn sidecar_path(image_path: &Path) -> PathBuf {
    let mut path = image_path.as_os_str().to_owned();
    path.push(".json");
    PathBuf::from(path)
}

/// The PNG mapping for these values: offset = min, scale = (max - min) / 65535 over the values
/// that matter (all of them, or those where `mask != 0`). A constant image (or a mask with no
/// texel set) gets scale = max(|min|, 1) * 2^-16: any positive scale codes it exactly, and this
/// one keeps the reported step on the scale of the value rather than a meaningless 0. Panics if
/// `mask` is not one entry per value.
pub fn quantisation_for(values: &[f32], mask: Option<&[u8]>) -> Quantisation {
    quantisation_with_step(values, mask, 0.0)
}

/// As [`quantisation_for`], with a step of at least `min_step` (d units; 0 or less, or not
/// finite, for the finest step the 16 bits allow). A coarser step leaves the low bits of the
/// codes at zero where they would hold noise far below the error that matters, which is what
/// makes the PNG compress (about 1 bit per texel less per doubling of the step); the rounding
/// error stays at most `min_step / 2`. The offset is a multiple of the step, so the codes of
/// neighbouring images of one surface agree.
pub fn quantisation_with_step(values: &[f32], mask: Option<&[u8]>, min_step: f64) -> Quantisation {
    if let Some(m) = mask {
        assert_eq!(m.len(), values.len(), "quantisation_for: one mask entry per value");
    }
    let (min, max) = values
        .iter()
        .enumerate()
        .filter(|&(i, _)| mask.is_none_or(|m| m[i] != 0))
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), (_, &d)| {
            (lo.min(f64::from(d)), hi.max(f64::from(d)))
        });
    if min > max {
        return Quantisation::new(2f64.powi(-16), 0.0);
    }
    let full_range = Quantisation::new((max - min) / MAX_CODE, min);
    if !(min_step.is_finite() && min_step > full_range.scale) {
        if max == min {
            return Quantisation::new(min.abs().max(1.0) * 2f64.powi(-16), min);
        }
        return full_range;
    }
    let aligned = (min / min_step).floor() * min_step;
    let offset = if (max - aligned) / min_step <= MAX_CODE { aligned } else { min };
    Quantisation::new(min_step, offset)
}

/// Writes `image` to `path` (format from the extension) and its sidecar `<path>.json` with the
/// atlas. `mask` (one byte per texel, 0 = empty) keeps empty texels out of the PNG's value range;
/// their values are not written. Errors: [`Error::InvalidArgument`] for sizes that do not agree or
/// a non-finite value in a texel that matters or in the atlas, [`Error::Io`] if a file cannot be
/// written (no partial pair is left behind).
pub fn write_displacement(
    path: &Path,
    image: &DisplacementImage,
    atlas: &Atlas,
    mask: Option<&[u8]>,
) -> Result<WrittenImage> {
    write_displacement_with_step(path, image, atlas, mask, 0.0)
}

/// As [`write_displacement`], with a PNG quantisation step of at least `min_step` (see
/// [`quantisation_with_step`]; an EXR stores d exactly and ignores it).
pub fn write_displacement_with_step(
    path: &Path,
    image: &DisplacementImage,
    atlas: &Atlas,
    mask: Option<&[u8]>,
    min_step: f64,
) -> Result<WrittenImage> {
    let format = ImageFormat::from_path(path)?;
    check_for_writing(image, atlas, mask)?;
    let quantisation = match format {
        ImageFormat::Png16 => Some(quantisation_with_step(&image.values, mask, min_step)),
        ImageFormat::Exr => None,
    };
    let name = path.file_name().map_or(String::new(), |n| n.to_string_lossy().into_owned());
    let encoded = match quantisation {
        Some(q) => encode_png(image, mask, q, &name)?,
        None => encode_exr(image, mask, &name)?,
    };
    let sidecar = sidecar_json(format, &name, image, atlas, quantisation);
    let sidecar_path = sidecar_path(path);
    write_file(path, &encoded).and_then(|()| write_file(&sidecar_path, sidecar.as_bytes())).inspect_err(
        |_| {
            // A half-written pair would read as a mismatched one later: remove both.
            let _ = std::fs::remove_file(path);
            let _ = std::fs::remove_file(&sidecar_path);
        },
    )?;
    Ok(WrittenImage {
        format,
        sidecar_path,
        quantisation,
        image_bytes: encoded.len() as u64,
        sidecar_bytes: sidecar.len() as u64,
    })
}

/// Reads an image written by [`write_displacement`] (format from the extension) with its sidecar,
/// and returns the values in d units. Errors: [`Error::Io`] if the image or its sidecar cannot be
/// read, [`Error::Parse`] for a malformed file or a sidecar that does not describe the image,
/// [`Error::Unsupported`] for a valid image of another kind (e.g. 8-bit PNG, no float channel).
pub fn read_displacement(path: &Path) -> Result<ReadImage> {
    let format = ImageFormat::from_path(path)?;
    let side_path = sidecar_path(path);
    let side_name = side_path.display().to_string();
    let side_bytes = crate::files::read(&side_path).map_err(|e| match e {
        Error::Io { path: p, message } => Error::Io {
            path: p,
            message: format!(
                "{message}; it is the sidecar of {}, which needs it (scale, offset and atlas)",
                path.display()
            ),
        },
        e => e,
    })?;
    let name = path.display().to_string();
    let bytes = crate::files::read(path)?;
    read_displacement_bytes(format, &bytes, &name, &side_bytes, &side_name)
}

/// [`read_displacement`] of bytes in memory: the image (`name` labels errors) and its sidecar.
pub fn read_displacement_bytes(
    format: ImageFormat,
    bytes: &[u8],
    name: &str,
    side_bytes: &[u8],
    side_name: &str,
) -> Result<ReadImage> {
    let side = Sidecar::parse(side_bytes, side_name, format)?;
    let (width, height, values) = match format {
        ImageFormat::Png16 => {
            let (w, h, codes) = decode_png(bytes, name)?;
            let q = Quantisation::new(side.scale, side.offset);
            let mut values = fallible_vec(codes.len(), name)?;
            values.extend(codes.into_iter().map(|c| q.value(c)));
            (w, h, values)
        }
        ImageFormat::Exr => {
            let (w, h, mut values) = decode_exr(bytes, name)?;
            // Skipped when it is the identity, which would turn -0.0 into 0.0.
            if (side.scale, side.offset) != (1.0, 0.0) {
                values.iter_mut().for_each(|v| *v = (side.offset + side.scale * f64::from(*v)) as f32);
            }
            (w, h, values)
        }
    };
    if (width, height) != (side.width, side.height) {
        return Err(Error::Parse {
            path: side_name.to_string(),
            location: "keys \"width\", \"height\"".into(),
            message: format!(
                "the sidecar gives {} x {}, the image {name} is {width} x {height}",
                side.width, side.height
            ),
        });
    }
    Ok(ReadImage {
        image: DisplacementImage { width, height, values },
        uvs: side.uvs,
        charts: side.charts,
        format,
        quantisation: (format == ImageFormat::Png16).then(|| Quantisation::new(side.scale, side.offset)),
    })
}

fn check_for_writing(image: &DisplacementImage, atlas: &Atlas, mask: Option<&[u8]>) -> Result<()> {
    let texels = image.width as usize * image.height as usize;
    if texels == 0 || image.values.len() != texels {
        return Err(Error::InvalidArgument(format!(
            "displacement image of {} x {} has {} values, expected {texels} (and a nonzero size)",
            image.width,
            image.height,
            image.values.len()
        )));
    }
    if let Some(m) = mask
        && m.len() != texels
    {
        return Err(Error::InvalidArgument(format!(
            "coverage mask has {} entries, expected {texels} (one per texel)",
            m.len()
        )));
    }
    // Empty texels are not written, so whatever they hold is acceptable.
    let bad =
        image.values.iter().enumerate().find(|&(i, d)| !d.is_finite() && mask.is_none_or(|m| m[i] != 0));
    if let Some((i, d)) = bad {
        let (x, y) = (i % image.width as usize, i / image.width as usize);
        return Err(Error::InvalidArgument(format!(
            "displacement image texel ({x}, {y}) (x, y from the top left) is {d}; values must be finite"
        )));
    }
    let bad_uv = atlas.uvs().iter().position(|t| t.iter().any(|uv| !uv.is_finite()));
    if let Some(t) = bad_uv {
        return Err(Error::InvalidArgument(format!("atlas UVs of triangle {t} are not finite")));
    }
    Ok(())
}

fn write_file(path: &Path, bytes: &[u8]) -> Result<()> {
    crate::files::write_atomic(path, bytes)
}

pub(crate) fn encode_png(
    image: &DisplacementImage,
    mask: Option<&[u8]>,
    q: Quantisation,
    name: &str,
) -> Result<Vec<u8>> {
    let mut samples = Vec::with_capacity(image.values.len() * 2);
    for (i, &d) in image.values.iter().enumerate() {
        let code = if mask.is_none_or(|m| m[i] != 0) { q.code(d) } else { 0 };
        samples.extend_from_slice(&code.to_be_bytes());
    }
    let text = [
        ("Software", format!("layermesh {}", env!("CARGO_PKG_VERSION"))),
        (
            "Comment",
            format!(
                // tEXt is Latin-1: escaped, so that no file name makes the write fail.
                "layermesh displacement: d = {} + {} * code; size and atlas in {}.json",
                q.offset,
                q.scale,
                name.escape_default()
            ),
        ),
    ];
    let filter = best_png_filter(&samples, image.width, image.height);
    png_bytes(&samples, image.width, image.height, filter, &text)
        .map_err(|e| Error::InvalidArgument(format!("cannot encode {name} as PNG: {e}")))
}

/// The filter that compresses a sample of the rows best. PNG filters work on bytes, which
/// suits 16-bit samples poorly: the png crate's adaptive per-row choice is often beaten by one
/// fixed filter (on smooth images Up is up to 30% smaller), and which one wins depends on the
/// image. The sample is bands of 16 rows every 256 rows, so the trials cost about a third of
/// the final encoding.
fn best_png_filter(samples: &[u8], width: u32, height: u32) -> png::Filter {
    const BAND: usize = 16;
    const STRIDE: usize = 256;
    let row = width as usize * 2;
    let sample = (0..height as usize)
        .step_by(STRIDE)
        .flat_map(|start| start..(start + BAND).min(height as usize))
        .flat_map(|y| &samples[y * row..(y + 1) * row])
        .copied()
        .collect::<Vec<u8>>();
    let rows = (sample.len() / row) as u32;
    let candidates = [
        png::Filter::Adaptive,
        png::Filter::Up,
        png::Filter::Sub,
        png::Filter::Avg,
        png::Filter::Paeth,
        png::Filter::MinEntropy,
    ];
    candidates
        .into_iter()
        .min_by_key(|&f| png_bytes(&sample, width, rows, f, &[]).map_or(usize::MAX, |b| b.len()))
        .unwrap_or_default()
}

/// A 16-bit greyscale PNG of big-endian samples, zlib level 9.
fn png_bytes(
    samples: &[u8],
    width: u32,
    height: u32,
    filter: png::Filter,
    text: &[(&str, String)],
) -> std::result::Result<Vec<u8>, png::EncodingError> {
    let mut out = Vec::new();
    let mut encoder = png::Encoder::new(&mut out, width, height);
    encoder.set_color(png::ColorType::Grayscale);
    encoder.set_depth(png::BitDepth::Sixteen);
    encoder.set_compression(png::Compression::High);
    encoder.set_filter(filter);
    for (keyword, value) in text {
        encoder.add_text_chunk(keyword.to_string(), value.clone())?;
    }
    let mut writer = encoder.write_header()?;
    writer.write_image_data(samples)?;
    writer.finish()?;
    Ok(out)
}

fn encode_exr(image: &DisplacementImage, mask: Option<&[u8]>, name: &str) -> Result<Vec<u8>> {
    let values = match mask {
        None => image.values.clone(),
        Some(m) => image.values.iter().zip(m).map(|(&d, &c)| if c != 0 { d } else { 0.0 }).collect(),
    };
    let channel = exrs::AnyChannel::new("Y", exrs::FlatSamples::F32(values));
    let comment = format!("layermesh displacement (Y = d); atlas in {}.json", name.escape_default());
    let attributes =
        exrs::LayerAttributes { comments: Some(exrs::Text::from(comment.as_str())), ..Default::default() };
    let encoding = exrs::Encoding {
        compression: exrs::Compression::PIZ,
        blocks: exrs::Blocks::ScanLines,
        line_order: exrs::LineOrder::Increasing,
    };
    let layer = exrs::Layer::new(
        (image.width as usize, image.height as usize),
        attributes,
        encoding,
        exrs::AnyChannels::sort(exrs::SmallVec::from_vec(vec![channel])),
    );
    let mut out = Cursor::new(Vec::new());
    exrs::Image::from_layer(layer)
        .write()
        .to_buffered(&mut out)
        .map_err(|e| Error::InvalidArgument(format!("cannot encode {name} as EXR: {e}")))?;
    Ok(out.into_inner())
}

fn sidecar_json(
    format: ImageFormat,
    name: &str,
    image: &DisplacementImage,
    atlas: &Atlas,
    quantisation: Option<Quantisation>,
) -> String {
    let (scale, offset, step) = quantisation.map_or((1.0, 0.0, 0.0), |q| (q.scale, q.offset, q.scale));
    let number = |x: f64| Value::from(x).to_string();
    let uv_lines = atlas
        .uvs()
        .iter()
        .map(|t| {
            let coords = t.iter().flat_map(|uv| [uv.x, uv.y]).map(number).collect::<Vec<_>>();
            format!("    {}", coords.join(","))
        })
        .collect::<Vec<_>>();
    let charts = atlas.charts().iter().map(u32::to_string).collect::<Vec<_>>();
    // Written by hand rather than through a Map, to keep the keys in a readable order and one
    // triangle's UVs per line.
    format!(
        "{{\n  \"format\": \"{SIDECAR_FORMAT}\",\n  \"version\": {SIDECAR_VERSION},\n  \
         \"encoding\": \"{}\",\n  \"image\": {},\n  \"width\": {},\n  \"height\": {},\n  \
         \"scale\": {},\n  \"offset\": {},\n  \"quantisation_step\": {},\n  \
         \"uv_convention\": \"{UV_CONVENTION}\",\n  \"triangles\": {},\n  \"uvs\": [\n{}\n  ],\n  \
         \"charts\": [{}]\n}}\n",
        format.encoding(),
        Value::from(name),
        image.width,
        image.height,
        number(scale),
        number(offset),
        number(step),
        atlas.triangle_count(),
        uv_lines.join(",\n"),
        charts.join(","),
    )
}

/// The checked contents of a sidecar.
struct Sidecar {
    width: u32,
    height: u32,
    scale: f64,
    offset: f64,
    uvs: Vec<[DVec2; 3]>,
    charts: Vec<u32>,
}

impl Sidecar {
    fn parse(bytes: &[u8], name: &str, format: ImageFormat) -> Result<Sidecar> {
        let bad = |key: &str, message: String| Error::Parse {
            path: name.to_string(),
            location: format!("key \"{key}\""),
            message,
        };
        let root: Value = serde_json::from_slice(bytes).map_err(|e| Error::Parse {
            path: name.to_string(),
            location: format!("line {} column {}", e.line(), e.column()),
            message: format!("not valid JSON: {e}"),
        })?;
        let Value::Object(map) = root else {
            return Err(bad("(top level)", "expected a JSON object".into()));
        };
        let get = |key: &str| map.get(key).ok_or_else(|| bad(key, "missing".into()));
        let string = |key: &str| get(key)?.as_str().ok_or_else(|| bad(key, "expected a string".into()));
        let count = |key: &str| get(key)?.as_u64().ok_or_else(|| bad(key, "expected a whole number".into()));
        let finite = |key: &str| {
            get(key)?
                .as_f64()
                .filter(|x| x.is_finite())
                .ok_or_else(|| bad(key, "expected a finite number".into()))
        };

        if string("format")? != SIDECAR_FORMAT {
            return Err(bad("format", format!("expected \"{SIDECAR_FORMAT}\"")));
        }
        let version = count("version")?;
        if version > SIDECAR_VERSION {
            return Err(Error::Unsupported(format!(
                "{name}: sidecar version {version} is newer than this layermesh reads ({SIDECAR_VERSION})"
            )));
        }
        if version != SIDECAR_VERSION {
            return Err(bad("version", format!("{version} is not a sidecar version (1)")));
        }
        let encoding = string("encoding")?;
        if encoding != format.encoding() {
            return Err(bad(
                "encoding",
                format!("\"{encoding}\" does not match the image's extension (\"{}\")", format.encoding()),
            ));
        }
        let size = |key: &str| {
            u32::try_from(count(key)?)
                .ok()
                .filter(|&n| n > 0)
                .ok_or_else(|| bad(key, "expected a size from 1 to 2^32 - 1".into()))
        };
        let (width, height) = (size("width")?, size("height")?);
        let scale = finite("scale")?;
        if scale <= 0.0 {
            return Err(bad("scale", format!("{scale} is not positive")));
        }
        let offset = finite("offset")?;
        let triangles = count("triangles")?;
        let uvs = numbers(&map, "uvs", &bad)?;
        if uvs.len() as u64 != triangles.saturating_mul(6) {
            return Err(bad(
                "uvs",
                format!("{} numbers for {triangles} triangles, expected 6 per triangle", uvs.len()),
            ));
        }
        let uvs = uvs
            .chunks_exact(6)
            .map(|c| [DVec2::new(c[0], c[1]), DVec2::new(c[2], c[3]), DVec2::new(c[4], c[5])])
            .collect();
        let charts = numbers(&map, "charts", &bad)?;
        if charts.len() as u64 != triangles {
            return Err(bad("charts", format!("{} entries for {triangles} triangles", charts.len())));
        }
        let charts = charts
            .into_iter()
            .map(|c| (c.fract() == 0.0 && (0.0..=f64::from(u32::MAX)).contains(&c)).then_some(c as u32))
            .collect::<Option<Vec<u32>>>()
            .ok_or_else(|| bad("charts", "expected chart ids from 0 to 2^32 - 1".into()))?;
        Ok(Sidecar { width, height, scale, offset, uvs, charts })
    }
}

/// The finite numbers of the array `key`.
fn numbers(map: &Map<String, Value>, key: &str, bad: &dyn Fn(&str, String) -> Error) -> Result<Vec<f64>> {
    let array = map.get(key).ok_or_else(|| bad(key, "missing".into()))?;
    let array = array.as_array().ok_or_else(|| bad(key, "expected an array".into()))?;
    array
        .iter()
        .enumerate()
        .map(|(i, x)| {
            x.as_f64()
                .filter(|x| x.is_finite())
                .ok_or_else(|| bad(key, format!("entry {i} is not a finite number")))
        })
        .collect()
}

fn decode_png(bytes: &[u8], name: &str) -> Result<(u32, u32, Vec<u16>)> {
    let bad = |e: png::DecodingError| Error::Parse {
        path: name.to_string(),
        location: "PNG data".into(),
        message: e.to_string(),
    };
    let mut reader = png::Decoder::new(Cursor::new(bytes)).read_info().map_err(bad)?;
    let (color, depth) = (reader.info().color_type, reader.info().bit_depth);
    if color != png::ColorType::Grayscale || depth != png::BitDepth::Sixteen {
        let color = match color {
            png::ColorType::Grayscale => "greyscale",
            png::ColorType::Rgb => "RGB",
            png::ColorType::Indexed => "palette",
            png::ColorType::GrayscaleAlpha => "greyscale + alpha",
            png::ColorType::Rgba => "RGBA",
        };
        return Err(Error::Unsupported(format!(
            "{name}: the PNG is {}-bit {color}; a displacement PNG is 16-bit greyscale",
            depth as u8
        )));
    }
    let (w, h) = (reader.info().width, reader.info().height);
    // The header's size is the file's claim: refuse it before allocating (fuzzing found a
    // 1.7 KB PNG asking for 100 TB).
    check_texels(w as usize, h as usize, name, "PNG")?;
    let size = reader.output_buffer_size().ok_or_else(|| bad(png::DecodingError::LimitsExceeded))?;
    let mut buffer = crate::error::zeroed_bytes(size, &format!("{name}: PNG samples"))?;
    let frame = reader.next_frame(&mut buffer).map_err(bad)?;
    let row_bytes = frame.width as usize * 2;
    let mut codes = fallible_vec(frame.width as usize * frame.height as usize, name)?;
    for row in buffer.chunks_exact(frame.line_size).take(frame.height as usize) {
        codes.extend(row[..row_bytes].chunks_exact(2).map(|b| u16::from_be_bytes([b[0], b[1]])));
    }
    Ok((frame.width, frame.height, codes))
}

/// Most texels a map read from a file may have: 16384 x 16384, 1 GiB of f32 values (the
/// pipeline's largest map). The decoders allocate what a header claims before reading any
/// data, so the claim is checked first: fuzzing found a 1.7 KB PNG asking for 100 TB, a 2.6 KB
/// EXR asking for more than 1 GiB, and an EXR of 16-bit samples whose 1 GiB claim became 2 GiB
/// as f32.
pub(crate) const MAX_READ_TEXELS: usize = 1 << 28;

/// Largest sample data an EXR layer may claim (its channels together), also 1 GiB.
const MAX_EXR_PIXEL_BYTES: usize = 1 << 30;

fn check_texels(width: usize, height: usize, name: &str, format: &str) -> Result<()> {
    if width.checked_mul(height).is_none_or(|n| n > MAX_READ_TEXELS) {
        return Err(Error::Unsupported(format!(
            "{name}: {format} of {width} x {height} is too large to read (at most {MAX_READ_TEXELS} texels, \
             16384 x 16384)"
        )));
    }
    Ok(())
}

/// An empty vector with room for `len` values, allocated fallibly (the length comes from a
/// file's header).
fn fallible_vec<T>(len: usize, name: &str) -> Result<Vec<T>> {
    let mut v = Vec::new();
    v.try_reserve_exact(len).map_err(|_| Error::OutOfMemory(format!("{name}: {len} samples")))?;
    Ok(v)
}

fn decode_exr(bytes: &[u8], name: &str) -> Result<(u32, u32, Vec<f32>)> {
    let parse_error = |e: exrs::Error| Error::Parse {
        path: name.to_string(),
        location: "EXR header".into(),
        message: e.to_string(),
    };
    let meta = exr::meta::MetaData::read_from_buffered(Cursor::new(bytes), false).map_err(parse_error)?;
    for header in meta.headers.iter() {
        let (w, h) = (header.layer_size.0, header.layer_size.1);
        let sample_bytes: usize = header.channels.list.iter().map(|c| c.sample_type.bytes_per_sample()).sum();
        check_texels(w, h, name, "EXR layer")?;
        // The decoder reserves a block's claimed size before reading it, up to the header's
        // largest block, and a tile may be larger than the image: bound that too (CI fuzzing
        // found a tile claim of 1.75 GB on a small layer).
        if header.max_block_byte_size() > MAX_EXR_PIXEL_BYTES {
            return Err(Error::Unsupported(format!(
                "{name}: EXR blocks of {} bytes are too large to read (at most {MAX_EXR_PIXEL_BYTES})",
                header.max_block_byte_size()
            )));
        }
        let bytes = w.checked_mul(h).and_then(|n| n.checked_mul(sample_bytes));
        if bytes.is_none_or(|b| b > MAX_EXR_PIXEL_BYTES) {
            return Err(Error::Unsupported(format!(
                "{name}: EXR layer of {w} x {h} with {} channels is too large (at most {MAX_EXR_PIXEL_BYTES} bytes of \
                 samples)",
                header.channels.list.len()
            )));
        }
    }
    let image = exrs::read()
        .no_deep_data()
        .largest_resolution_level()
        .all_channels()
        .first_valid_layer()
        .all_attributes()
        .from_buffered(Cursor::new(bytes))
        .map_err(|e| match e {
            exrs::Error::NotSupported(m) => {
                Error::Unsupported(format!("{name}: EXR variant not supported: {m}"))
            }
            e => Error::Parse { path: name.to_string(), location: "EXR data".into(), message: e.to_string() },
        })?;
    let layer = image.layer_data;
    let mut channels = layer.channel_data.list;
    // One channel, whatever its name; else greyscale Y; else the red of RGB(A).
    let index = if channels.len() == 1 {
        Some(0)
    } else {
        let named = |n: &str| channels.iter().position(|c| c.name.eq(n));
        named("Y").or_else(|| named("R"))
    };
    let Some(index) = index else {
        let names = channels.iter().map(|c| c.name.to_string()).collect::<Vec<_>>();
        return Err(Error::Unsupported(format!(
            "{name}: EXR channels {names:?}; expected a single channel, Y, or R of RGB(A)"
        )));
    };
    let channel = channels.swap_remove(index);
    let unsupported = |what: &str| {
        Error::Unsupported(format!("{name}: EXR channel \"{}\" {what}; expected float samples", channel.name))
    };
    if channel.sampling != exrs::Vec2(1, 1) {
        return Err(unsupported("is subsampled"));
    }
    let values = match channel.sample_data {
        exrs::FlatSamples::F32(v) => v,
        exrs::FlatSamples::F16(v) => {
            let mut values = fallible_vec(v.len(), name)?;
            values.extend(v.into_iter().map(exrs::f16::to_f32));
            values
        }
        exrs::FlatSamples::U32(_) => return Err(unsupported("holds u32 samples")),
    };
    let (width, height) = (layer.size.0, layer.size.1);
    let too_large = || Error::Unsupported(format!("{name}: EXR of {width} x {height} is too large"));
    Ok((
        u32::try_from(width).map_err(|_| too_large())?,
        u32::try_from(height).map_err(|_| too_large())?,
        values,
    ))
}

#[cfg(test)]
mod tests;
