//! Displacement maps: a 16-bit PNG or a float EXR with its JSON sidecar. Input: one byte
//! choosing the format, a little-endian u16 sidecar length, the sidecar, then the image.
#![no_main]
use layermesh::displacement::image::{ImageFormat, read_displacement_bytes};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if data.len() < 3 {
        return;
    }
    let format = if data[0] & 1 == 0 { ImageFormat::Png16 } else { ImageFormat::Exr };
    let side_len = (u16::from_le_bytes([data[1], data[2]]) as usize).min(data.len() - 3);
    let (side, image) = data[3..].split_at(side_len);
    if let Ok(read) = read_displacement_bytes(format, image, "fuzz", side, "fuzz.json") {
        assert_eq!(read.image.values.len(), read.image.width as usize * read.image.height as usize);
    }
});
