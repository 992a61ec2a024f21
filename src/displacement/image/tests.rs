use std::sync::atomic::{AtomicUsize, Ordering};

use glam::Vec3;

use super::*;

/// Fuzzing (read_map, issue 20) found a 2.6 KB EXR and a 1.7 KB PNG whose headers claim
/// images the decoders allocated more than 1 GiB (the PNG: 100 TB) for; both are refused
/// from the header now. The inputs are kept as seeds of the target
/// (fuzz/corpus/read_map/seed-regression-*).
#[test]
fn fuzzed_maps_with_huge_headers_are_refused_before_decoding() {
    for data in [
        &include_bytes!("../../../fuzz/corpus/read_map/seed-regression-exr-huge-layer")[..],
        &include_bytes!("../../../fuzz/corpus/read_map/seed-regression-png-huge-image")[..],
    ] {
        let side_len = (u16::from_le_bytes([data[1], data[2]]) as usize).min(data.len() - 3);
        let (side, image) = data[3..].split_at(side_len);
        let format = if data[0] & 1 == 0 { ImageFormat::Png16 } else { ImageFormat::Exr };
        let e = read_displacement_bytes(format, image, "fuzz", side, "fuzz.json").unwrap_err();
        assert!(matches!(e, Error::Unsupported(_) | Error::Parse { .. }), "{e}");
    }
}

/// An EXR of one 16-bit channel "Y", one tile of `width` x `height`, no compression, whose
/// offset table points past the end: a header with no pixel data.
fn exr_header_only(width: i32, height: i32) -> Vec<u8> {
    exr_header_with_tiles(width, height, width, height)
}

/// As [`exr_header_only`], with tiles of `tile_w` x `tile_h`.
fn exr_header_with_tiles(width: i32, height: i32, tile_w: i32, tile_h: i32) -> Vec<u8> {
    fn attribute(out: &mut Vec<u8>, name: &str, kind: &str, value: &[u8]) {
        for s in [name, kind] {
            out.extend_from_slice(s.as_bytes());
            out.push(0);
        }
        out.extend_from_slice(&(value.len() as i32).to_le_bytes());
        out.extend_from_slice(value);
    }
    let le = |v: &[i32]| v.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>();
    let mut out = vec![0x76, 0x2f, 0x31, 0x01];
    out.extend_from_slice(&(2u32 | 0x200).to_le_bytes()); // version 2, single-part tiled
    let mut channels = b"Y\0".to_vec();
    channels.extend_from_slice(&1i32.to_le_bytes()); // HALF
    channels.extend_from_slice(&[0, 0, 0, 0]); // pLinear, reserved
    channels.extend_from_slice(&le(&[1, 1])); // x and y sampling
    channels.push(0);
    attribute(&mut out, "channels", "chlist", &channels);
    attribute(&mut out, "compression", "compression", &[0]);
    let window = le(&[0, 0, width - 1, height - 1]);
    attribute(&mut out, "dataWindow", "box2i", &window);
    attribute(&mut out, "displayWindow", "box2i", &window);
    attribute(&mut out, "lineOrder", "lineOrder", &[0]);
    attribute(&mut out, "pixelAspectRatio", "float", &1f32.to_le_bytes());
    attribute(&mut out, "screenWindowCenter", "v2f", &[0; 8]);
    attribute(&mut out, "screenWindowWidth", "float", &1f32.to_le_bytes());
    let mut tiles = le(&[tile_w, tile_h]);
    tiles.push(0); // one level
    attribute(&mut out, "tiles", "tiledesc", &tiles);
    out.push(0);
    out.extend_from_slice(&(1u64 << 40).to_le_bytes()); // the one tile's offset
    out
}

/// A 16-bit greyscale PNG whose header claims `width` x `height` and whose data is one
/// texel's: a 1 x 1 PNG with the IHDR size (and its CRC) rewritten.
fn png_header_only(width: u32, height: u32) -> Vec<u8> {
    let mut out = Vec::new();
    let mut encoder = png::Encoder::new(&mut out, 1, 1);
    encoder.set_color(png::ColorType::Grayscale);
    encoder.set_depth(png::BitDepth::Sixteen);
    encoder.write_header().unwrap().write_image_data(&[0, 0]).unwrap();
    // Signature (8), IHDR length (4), then "IHDR" and its 13 bytes, covered by the CRC.
    out[16..20].copy_from_slice(&width.to_be_bytes());
    out[20..24].copy_from_slice(&height.to_be_bytes());
    let crc = out[12..29].iter().fold(!0u32, |mut crc, &b| {
        crc ^= u32::from(b);
        for _ in 0..8 {
            crc = if crc & 1 == 1 { (crc >> 1) ^ 0xEDB8_8320 } else { crc >> 1 };
        }
        crc
    });
    out[29..33].copy_from_slice(&(!crc).to_be_bytes());
    out
}

/// The CI fuzz run of read_map ran out of memory (libFuzzer's 1 GiB malloc limit) on a
/// header whose 16-bit samples fitted the old 1 GiB bound and became 2 GiB as f32. Now a
/// map read from a file is bounded by texels, 16384 x 16384, whatever its sample type;
/// the largest map that passes is refused only by the missing data.
#[test]
fn headers_claiming_more_than_16384_squared_texels_are_refused_before_allocating() {
    let read = |format: ImageFormat, image: &[u8], w: u32, h: u32| {
        let side = format!(
            r#"{{"format":"layermesh-displacement","version":1,"encoding":"{}","width":{w},"height":{h},
                "scale":1.0,"offset":0.0,"triangles":1,"uvs":[0,0,1,0,0,1],"charts":[0]}}"#,
            format.encoding()
        );
        read_displacement_bytes(format, image, "map", side.as_bytes(), "map.json")
    };
    for (w, h) in [(16384, 16385), (16384, 32768), (65536, 65536)] {
        for (format, image) in [
            (ImageFormat::Exr, exr_header_only(w as i32, h as i32)),
            (ImageFormat::Png16, png_header_only(w, h)),
        ] {
            let e = read(format, &image, w, h).unwrap_err();
            assert!(matches!(&e, Error::Unsupported(m) if m.contains("too large to read")), "{w} x {h}: {e}");
        }
    }
    // At the bound the header passes and the PNG fails for want of data, not of size.
    let e = read(ImageFormat::Png16, &png_header_only(16384, 16384), 16384, 16384).unwrap_err();
    assert!(matches!(e, Error::Parse { .. }), "{e}");
    // A small image whose one tile claims 2^31 16-bit samples (4 GiB) is refused too.
    let e = read(ImageFormat::Exr, &exr_header_with_tiles(4, 3, 1 << 16, 1 << 15), 4, 3).unwrap_err();
    assert!(matches!(&e, Error::Unsupported(m) if m.contains("EXR blocks of")), "{e}");
    // The hand-built EXR header is valid: a small one fails for its missing data only.
    let e = read(ImageFormat::Exr, &exr_header_only(4, 3), 4, 3).unwrap_err();
    assert!(matches!(&e, Error::Parse { message, .. } if message.contains("missing bytes")), "{e}");
}

use crate::mesh::Mesh;

/// A fresh directory under the system temp dir, removed on drop.
struct TempDir(PathBuf);

impl TempDir {
    fn new() -> TempDir {
        static NEXT: AtomicUsize = AtomicUsize::new(0);
        let n = NEXT.fetch_add(1, Ordering::Relaxed);
        let dir = std::env::temp_dir().join(format!("layermesh-image-test-{}-{n}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        TempDir(dir)
    }

    fn path(&self, file: &str) -> PathBuf {
        self.0.join(file)
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// A strip of `n` triangles with pseudo-random 53-bit UVs, whose shortest decimal forms
/// are long: exactly the numbers a lossy JSON float parser gets wrong. Each triangle lies
/// in its own cell of a grid, so the atlas is valid (no overlaps).
fn strip_atlas(n: u32) -> Atlas {
    let positions = (0..n + 2).map(|i| Vec3::new(i as f32, (i % 2) as f32, 0.0)).collect();
    let triangles = (0..n).map(|i| [i, i + 1, i + 2]).collect();
    let mesh = Mesh::new(positions, triangles).unwrap();
    let mut state = 0x9E37_79B9_7F4A_7C15u64;
    let mut next = || {
        state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    let k = (n as f64).sqrt().ceil();
    let uvs = (0..n)
        .map(|t| {
            let cell = DVec2::new((t as f64 % k).floor(), (t as f64 / k).floor());
            // Corners in three separate thirds of the cell, so no triangle is degenerate.
            [0.0, 1.0, 2.0].map(|c| {
                let (x, y) = (next(), next());
                (cell
                    + DVec2::new(
                        (c + 0.1 + 0.8 * x) / 3.0,
                        if c == 1.0 { 0.1 + 0.3 * y } else { 0.6 + 0.3 * y },
                    ))
                    / k
            })
        })
        .collect();
    Atlas::from_corner_uvs(&mesh, uvs).unwrap()
}

/// Smooth values of a few millimetres (in metres), with a slope so that min and max are
/// single texels.
fn smooth(width: u32, height: u32) -> DisplacementImage {
    let values = (0..height)
        .flat_map(|y| {
            (0..width).map(move |x| {
                let (x, y) = (x as f32, y as f32);
                0.003 * (x * 0.21).sin() * (y * 0.17).cos() + 1e-4 * x - 5e-4
            })
        })
        .collect();
    DisplacementImage { width, height, values }
}

fn min_max(values: &[f32]) -> (f64, f64) {
    let min = values.iter().fold(f32::INFINITY, |a, &b| a.min(b));
    let max = values.iter().fold(f32::NEG_INFINITY, |a, &b| a.max(b));
    (f64::from(min), f64::from(max))
}

fn assert_within_step(read: &[f32], written: &[f32], q: Quantisation) {
    assert_eq!(read.len(), written.len());
    for (i, (&r, &w)) in read.iter().zip(written).enumerate() {
        let bound = q.max_error * (1.0 + 1e-9) + f64::from(w.abs().max(r.abs())) * f64::from(f32::EPSILON);
        assert!(f64::from((r - w).abs()) <= bound, "texel {i}: read {r}, wrote {w}, bound {bound}");
    }
}

fn rewrite_sidecar(image_path: &Path, edit: impl FnOnce(&mut Map<String, Value>)) {
    let path = sidecar_path(image_path);
    let mut root: Value = serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
    edit(root.as_object_mut().unwrap());
    std::fs::write(&path, serde_json::to_vec(&root).unwrap()).unwrap();
}

fn parse_location(result: Result<ReadImage>) -> String {
    match result {
        Err(Error::Parse { location, .. }) => location,
        other => panic!("expected a parse error, got {other:?}"),
    }
}

#[test]
fn png_round_trip_is_within_half_a_step() {
    let dir = TempDir::new();
    let path = dir.path("disp.png");
    let image = smooth(61, 37);
    let atlas = strip_atlas(2);
    let written = write_displacement(&path, &image, &atlas, None).unwrap();

    let q = written.quantisation.unwrap();
    let (min, max) = min_max(&image.values);
    assert_eq!(q.offset, min);
    assert_eq!(q.scale, (max - min) / 65535.0);
    assert_eq!(q.max_error, q.scale / 2.0);
    assert_eq!(written.format, ImageFormat::Png16);
    assert_eq!(written.sidecar_path, dir.path("disp.png.json"));
    assert_eq!(written.image_bytes, std::fs::metadata(&path).unwrap().len());
    assert_eq!(written.sidecar_bytes, std::fs::metadata(&written.sidecar_path).unwrap().len());

    let read = read_displacement(&path).unwrap();
    assert_eq!(read.format, ImageFormat::Png16);
    assert_eq!(read.quantisation, Some(q));
    assert_eq!((read.image.width, read.image.height), (61, 37));
    assert_within_step(&read.image.values, &image.values, q);
    // The extremes are codes 0 and 65535.
    let (read_min, read_max) = min_max(&read.image.values);
    assert_eq!(read_min, min);
    assert!((read_max - max).abs() <= max.abs() * 1e-7);
}

#[test]
fn a_coarser_step_rounds_within_half_of_it_and_compresses() {
    // Smooth detail plus noise far below the step: what a baked scan map holds.
    let mut image = smooth(128, 96);
    let mut state = 12345u64;
    for d in &mut image.values {
        state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        *d += ((state >> 40) as f32 / (1u64 << 24) as f32 - 0.5) * 2e-7;
    }
    let (min, max) = min_max(&image.values);
    let finest = quantisation_for(&image.values, None);
    assert_eq!(quantisation_with_step(&image.values, None, 0.0), finest);
    // A step finer than the range allows is the finest step.
    assert_eq!(quantisation_with_step(&image.values, None, finest.scale / 2.0), finest);

    let atlas = strip_atlas(2);
    let dir = TempDir::new();
    let mut last_bytes = u64::MAX;
    for step in [finest.scale, 1e-6, 4e-6, 1.6e-5] {
        let q = quantisation_with_step(&image.values, None, step);
        assert!(q.scale >= step, "step {step}: scale {}", q.scale);
        if step > finest.scale {
            assert_eq!(q.scale, step);
            let k = q.offset / step;
            assert!((k - k.round()).abs() < 1e-9, "offset {} is not a multiple of {step}", q.offset);
            assert!(q.offset <= min && (max - q.offset) / step <= 65535.0);
        }
        let path = dir.path(&format!("step-{step}.png"));
        let written = write_displacement_with_step(&path, &image, &atlas, None, step).unwrap();
        assert_eq!(written.quantisation, Some(q));
        let read = read_displacement(&path).unwrap();
        assert_within_step(&read.image.values, &image.values, q);
        // Independent of the code: every value read is within step/2 of the one written.
        for (r, w) in read.image.values.iter().zip(&image.values) {
            assert!(f64::from((r - w).abs()) <= q.scale / 2.0 + 1e-9, "{r} vs {w} at step {step}");
        }
        assert!(written.image_bytes < last_bytes, "step {step}: {} bytes", written.image_bytes);
        last_bytes = written.image_bytes;
    }
}

#[test]
fn exr_round_trip_is_bit_exact() {
    let dir = TempDir::new();
    let path = dir.path("disp.EXR");
    let mut image = smooth(40, 23);
    let extremes = [-0.0, 0.0, f32::MAX, f32::MIN, f32::MIN_POSITIVE, 1e-45, -3.5e-40, 1.0 / 3.0];
    image.values[..extremes.len()].copy_from_slice(&extremes);
    // Arbitrary finite bit patterns in the bottom rows: nothing for the codec to smooth.
    let mut state = 12345u32;
    for v in &mut image.values[600..] {
        state = state.wrapping_mul(1664525).wrapping_add(1013904223);
        *v = f32::from_bits(state & 0xBFFF_FFFF);
    }
    let written = write_displacement(&path, &image, &strip_atlas(3), None).unwrap();
    assert_eq!(written.format, ImageFormat::Exr);
    assert_eq!(written.quantisation, None);

    let read = read_displacement(&path).unwrap();
    assert_eq!(read.format, ImageFormat::Exr);
    assert_eq!(read.quantisation, None);
    assert_eq!((read.image.width, read.image.height), (40, 23));
    let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&read.image.values), bits(&image.values));
}

#[test]
fn atlas_and_sidecar_round_trip_exactly() {
    let dir = TempDir::new();
    let atlas = strip_atlas(500);
    let image = smooth(16, 8);
    for (file, encoding, step_is_scale) in [("a.png", "png16", true), ("a.exr", "exr-f32", false)] {
        let path = dir.path(file);
        let written = write_displacement(&path, &image, &atlas, None).unwrap();
        let read = read_displacement(&path).unwrap();
        assert_eq!(read.uvs, atlas.uvs());
        assert_eq!(read.charts, atlas.charts());

        let side: Value = serde_json::from_slice(&std::fs::read(&written.sidecar_path).unwrap()).unwrap();
        assert_eq!(side["format"], "layermesh-displacement");
        assert_eq!(side["version"], 1);
        assert_eq!(side["encoding"], encoding);
        assert_eq!(side["image"], file);
        assert_eq!((side["width"].as_u64(), side["height"].as_u64()), (Some(16), Some(8)));
        assert_eq!(side["uv_convention"], UV_CONVENTION);
        assert_eq!(side["triangles"], 500);
        assert_eq!(side["uvs"].as_array().unwrap().len(), 3000);
        let step = side["quantisation_step"].as_f64().unwrap();
        assert_eq!(step, if step_is_scale { side["scale"].as_f64().unwrap() } else { 0.0 });
    }
}

#[test]
fn mask_keeps_empty_texels_out_of_the_range() {
    let dir = TempDir::new();
    let mut image = smooth(20, 10);
    let mask = (0..200).map(|i| u8::from(i % 7 != 0)).collect::<Vec<u8>>();
    for (d, _) in image.values.iter_mut().zip(&mask).filter(|&(_, &m)| m == 0) {
        *d = 1e6;
    }
    image.values[7] = f32::NAN;
    let covered = image.values.iter().zip(&mask).filter(|&(_, &m)| m != 0).map(|(&d, _)| d);
    let (min, max) = min_max(&covered.collect::<Vec<_>>());

    let q = quantisation_for(&image.values, Some(&mask));
    assert_eq!((q.offset, q.scale), (min, (max - min) / 65535.0));
    let png = dir.path("m.png");
    assert_eq!(write_displacement(&png, &image, &strip_atlas(2), Some(&mask)).unwrap().quantisation, Some(q));
    let exr = dir.path("m.exr");
    write_displacement(&exr, &image, &strip_atlas(2), Some(&mask)).unwrap();

    let from_png = read_displacement(&png).unwrap().image.values;
    let from_exr = read_displacement(&exr).unwrap().image.values;
    for i in 0..200 {
        if mask[i] != 0 {
            assert_within_step(&from_png[i..=i], &image.values[i..=i], q);
            assert_eq!(from_exr[i], image.values[i]);
        } else {
            assert_eq!(from_png[i], q.offset as f32);
            assert_eq!(from_exr[i], 0.0);
        }
    }
}

#[test]
fn constant_images_are_exact() {
    let dir = TempDir::new();
    for (d, scale) in [(0.25f32, 2f64.powi(-16)), (-3.0, 3.0 * 2f64.powi(-16)), (0.0, 2f64.powi(-16))] {
        let image = DisplacementImage { width: 5, height: 3, values: vec![d; 15] };
        let q = quantisation_for(&image.values, None);
        assert_eq!((q.offset, q.scale), (f64::from(d), scale));
        for file in ["c.png", "c.exr"] {
            let path = dir.path(file);
            write_displacement(&path, &image, &strip_atlas(1), None).unwrap();
            assert_eq!(read_displacement(&path).unwrap().image.values, image.values);
        }
    }
    // A mask with nothing covered: nothing matters, the scale is still positive.
    let q = quantisation_for(&[1.0, 2.0], Some(&[0, 0]));
    assert_eq!((q.offset, q.scale), (0.0, 2f64.powi(-16)));
}

#[test]
fn format_comes_from_the_extension() {
    assert_eq!(ImageFormat::from_path(Path::new("d.PnG")).unwrap(), ImageFormat::Png16);
    assert_eq!(ImageFormat::from_path(Path::new("x/d.exr")).unwrap(), ImageFormat::Exr);
    assert_eq!(sidecar_path(Path::new("x/disp.png")), PathBuf::from("x/disp.png.json"));
    for (file, found) in [("d.tif", ".tif"), ("d", "no extension")] {
        let image = smooth(2, 2);
        for result in [
            write_displacement(Path::new(file), &image, &strip_atlas(1), None).map(|_| ()),
            read_displacement(Path::new(file)).map(|_| ()),
        ] {
            match result {
                Err(Error::Unsupported(m)) => assert!(m.contains(found), "{m}"),
                other => panic!("{other:?}"),
            }
        }
    }
}

#[test]
fn any_file_name_can_be_written() {
    let dir = TempDir::new();
    let image = smooth(6, 5);
    for file in ["d\u{e9}placement \u{4f4d}\u{79fb}.png", "\u{4f4d}\u{79fb} \"q\".exr"] {
        let path = dir.path(file);
        write_displacement(&path, &image, &strip_atlas(1), None).unwrap();
        let read = read_displacement(&path).unwrap();
        assert_eq!(read.image.width, 6);
        let side: Value = serde_json::from_slice(&std::fs::read(sidecar_path(&path)).unwrap()).unwrap();
        assert_eq!(side["image"], file);
    }
}

#[test]
fn missing_sidecar_is_an_io_error_naming_it() {
    let dir = TempDir::new();
    let path = dir.path("d.png");
    let written = write_displacement(&path, &smooth(4, 4), &strip_atlas(1), None).unwrap();
    std::fs::remove_file(&written.sidecar_path).unwrap();
    match read_displacement(&path) {
        Err(Error::Io { path, message }) => {
            assert_eq!(path, written.sidecar_path.display().to_string());
            assert!(message.contains("needs it"), "{message}");
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn malformed_sidecars_are_parse_errors_naming_the_key() {
    let dir = TempDir::new();
    let path = dir.path("d.png");
    let fresh = || write_displacement(&path, &smooth(4, 3), &strip_atlas(2), None).unwrap();

    let written = fresh();
    std::fs::write(&written.sidecar_path, b"{\"format\": ").unwrap();
    assert!(parse_location(read_displacement(&path)).starts_with("line 1"));

    type Edit = fn(&mut Map<String, Value>);
    let edits: [(&str, Edit); 9] = [
        ("\"scale\"", |m| drop(m.remove("scale"))),
        ("\"scale\"", |m| drop(m.insert("scale".into(), Value::from(-1.0)))),
        ("\"offset\"", |m| drop(m.insert("offset".into(), Value::from("zero")))),
        ("\"uvs\"", |m| drop(m["uvs"].as_array_mut().unwrap().pop())),
        ("\"charts\"", |m| drop(m.insert("charts".into(), Value::from(vec![0, 1, 2])))),
        ("\"width\"", |m| drop(m.insert("width".into(), Value::from(5)))),
        ("\"height\"", |m| drop(m.insert("height".into(), Value::from(0)))),
        ("\"encoding\"", |m| drop(m.insert("encoding".into(), Value::from("exr-f32")))),
        ("\"format\"", |m| drop(m.insert("format".into(), Value::from("something")))),
    ];
    for (key, edit) in edits {
        fresh();
        rewrite_sidecar(&path, edit);
        let location = parse_location(read_displacement(&path));
        assert!(location.contains(key), "{key}: {location}");
    }

    fresh();
    rewrite_sidecar(&path, |m| drop(m.insert("version".into(), Value::from(2))));
    assert!(matches!(read_displacement(&path), Err(Error::Unsupported(m)) if m.contains("version 2")));
}

#[test]
fn bad_images_to_write_are_invalid_arguments() {
    let dir = TempDir::new();
    let path = dir.path("d.exr");
    let atlas = strip_atlas(1);
    let mut image = smooth(5, 4);
    image.values[2 * 5 + 3] = f32::INFINITY;
    match write_displacement(&path, &image, &atlas, None) {
        Err(Error::InvalidArgument(m)) => assert!(m.contains("(3, 2)"), "{m}"),
        other => panic!("{other:?}"),
    }
    let short = DisplacementImage { width: 5, height: 4, values: vec![0.0; 19] };
    let empty = DisplacementImage { width: 0, height: 4, values: vec![] };
    for (image, mask) in [(&short, None), (&empty, None), (&smooth(5, 4), Some(&[1u8; 19][..]))] {
        let result = write_displacement(&path, image, &atlas, mask);
        assert!(matches!(result, Err(Error::InvalidArgument(_))), "{result:?}");
    }
    assert!(!path.exists());
}

#[test]
fn unwritable_directory_is_an_io_error() {
    let dir = TempDir::new();
    let path = dir.path("no/such/dir/d.png");
    let result = write_displacement(&path, &smooth(3, 3), &strip_atlas(1), None);
    assert!(matches!(result, Err(Error::Io { .. })), "{result:?}");
}

#[test]
fn damaged_images_are_errors_not_panics() {
    let dir = TempDir::new();
    for file in ["d.png", "d.exr"] {
        let path = dir.path(file);
        write_displacement(&path, &smooth(64, 48), &strip_atlas(1), None).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        // PNG: everything up to the trailing IEND chunk (12 bytes) carries data.
        for len in (0..bytes.len() - 12).step_by(97).chain([bytes.len() - 13]) {
            std::fs::write(&path, &bytes[..len]).unwrap();
            assert!(read_displacement(&path).is_err(), "{file} truncated to {len} bytes");
        }
        let mut flipped = bytes.clone();
        flipped[bytes.len() / 2] ^= 0x5a;
        std::fs::write(&path, &flipped).unwrap();
        let _ = read_displacement(&path);
    }
    // A PNG checks its chunks' CRCs: a flipped byte is found.
    let path = dir.path("d.png");
    write_displacement(&path, &smooth(64, 48), &strip_atlas(1), None).unwrap();
    let mut bytes = std::fs::read(&path).unwrap();
    let middle = bytes.len() / 2;
    bytes[middle] ^= 0x5a;
    std::fs::write(&path, &bytes).unwrap();
    assert!(matches!(read_displacement(&path), Err(Error::Parse { .. })));
}

#[test]
fn other_png_kinds_are_unsupported() {
    let dir = TempDir::new();
    let path = dir.path("d.png");
    write_displacement(&path, &smooth(3, 2), &strip_atlas(1), None).unwrap();
    let mut bytes = Vec::new();
    let mut encoder = png::Encoder::new(&mut bytes, 3, 2);
    encoder.set_color(png::ColorType::Rgb);
    encoder.set_depth(png::BitDepth::Eight);
    let mut writer = encoder.write_header().unwrap();
    writer.write_image_data(&[7; 18]).unwrap();
    writer.finish().unwrap();
    std::fs::write(&path, &bytes).unwrap();
    match read_displacement(&path) {
        Err(Error::Unsupported(m)) => assert!(m.contains("8-bit RGB"), "{m}"),
        other => panic!("{other:?}"),
    }
}

#[test]
fn foreign_exr_channels_are_read() {
    let dir = TempDir::new();
    let path = dir.path("d.exr");
    let (width, height) = (6usize, 4usize);
    let f16s = (0..width * height).map(|i| exrs::f16::from_f32(i as f32 * 0.25)).collect::<Vec<_>>();
    let f32s = |k: f32| (0..width * height).map(|i| i as f32 * k).collect::<Vec<f32>>();
    let cases = [
        vec![exrs::AnyChannel::new("height", exrs::FlatSamples::F16(f16s))],
        vec![
            exrs::AnyChannel::new("R", exrs::FlatSamples::F32(f32s(0.25))),
            exrs::AnyChannel::new("G", exrs::FlatSamples::F32(f32s(2.0))),
            exrs::AnyChannel::new("B", exrs::FlatSamples::F32(f32s(3.0))),
            exrs::AnyChannel::new("A", exrs::FlatSamples::F32(f32s(4.0))),
        ],
    ];
    for channels in cases {
        write_displacement(&path, &smooth(width as u32, height as u32), &strip_atlas(1), None).unwrap();
        let layer = exrs::Layer::new(
            (width, height),
            exrs::LayerAttributes::default(),
            exrs::Encoding::FAST_LOSSLESS,
            exrs::AnyChannels::sort(exrs::SmallVec::from_vec(channels)),
        );
        exrs::Image::from_layer(layer).write().to_file(&path).unwrap();
        assert_eq!(read_displacement(&path).unwrap().image.values, f32s(0.25));
    }
}
