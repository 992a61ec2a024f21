//! The hand-written glTF reader (`mesh::io::read_gltf`) against the `gltf` crate (gltf-rs), on
//! the two things that decide which to stand on: speed on real files, and behaviour on
//! malformed ones (mutants of a real file: byte flips, truncations, JSON edits). Each reader
//! gets the same bytes; a panic is caught and counted.
//!
//! cargo run --release --manifest-path tools/gltf-compare/Cargo.toml -- FILE.glb [MORE.glb ...]
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::time::Instant;

/// Positions, normals, TEXCOORD_0 and triangle indices of every triangle primitive, as the
/// `gltf` crate reads them (what `read_gltf` decodes; node transforms are not applied here).
fn with_gltf_crate(bytes: &[u8]) -> Result<(usize, usize), String> {
    let (doc, buffers, _) = gltf::import_slice(bytes).map_err(|e| e.to_string())?;
    let (mut vertices, mut triangles) = (0, 0);
    for mesh in doc.meshes() {
        for p in mesh.primitives() {
            if p.mode() != gltf::mesh::Mode::Triangles {
                continue;
            }
            let reader = p.reader(|b| buffers.get(b.index()).map(|d| &d.0[..]));
            let positions: Vec<[f32; 3]> = reader.read_positions().ok_or("no POSITION")?.collect();
            let normals: Vec<[f32; 3]> = reader.read_normals().map_or_else(Vec::new, |n| n.collect());
            let uvs: Vec<[f32; 2]> =
                reader.read_tex_coords(0).map_or_else(Vec::new, |t| t.into_f32().collect());
            std::hint::black_box((&normals, &uvs));
            let indices: Vec<u32> = match reader.read_indices() {
                Some(i) => i.into_u32().collect(),
                None => (0..positions.len() as u32).collect(),
            };
            vertices += positions.len();
            triangles += indices.len() / 3;
        }
    }
    Ok((vertices, triangles))
}

fn with_layermesh(bytes: &[u8]) -> Result<(usize, usize), String> {
    let (mesh, _) = layermesh::mesh::io::read_gltf(bytes, "input.glb", None).map_err(|e| e.to_string())?;
    Ok((mesh.vertex_count(), mesh.triangle_count()))
}

fn median_ms(
    f: impl Fn() -> Result<(usize, usize), String>,
    runs: usize,
) -> (f64, Result<(usize, usize), String>) {
    let mut times = Vec::new();
    let mut last = Err(String::new());
    for _ in 0..runs {
        let t = Instant::now();
        last = f();
        times.push(t.elapsed().as_secs_f64() * 1e3);
    }
    times.sort_by(f64::total_cmp);
    (times[runs / 2], last)
}

#[derive(Default, Debug)]
struct Outcomes {
    ok: usize,
    error: usize,
    panic: usize,
}

fn outcome(o: &mut Outcomes, f: impl FnOnce() -> Result<(usize, usize), String>) {
    match catch_unwind(AssertUnwindSafe(f)) {
        Ok(Ok(_)) => o.ok += 1,
        Ok(Err(_)) => o.error += 1,
        Err(_) => o.panic += 1,
    }
}

/// A deterministic generator (xorshift64*), so every run mutates the same way.
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n as u64) as usize
    }
}

/// The GLB's JSON chunk: (start, end) of its bytes.
fn json_span(bytes: &[u8]) -> Option<(usize, usize)> {
    let len = u32::from_le_bytes(bytes.get(12..16)?.try_into().ok()?) as usize;
    Some((20, (20 + len).min(bytes.len())))
}

fn mutant(original: &[u8], rng: &mut Rng) -> Vec<u8> {
    let mut b = original.to_vec();
    match rng.below(4) {
        // Flip a few bytes anywhere.
        0 => {
            for _ in 0..1 + rng.below(8) {
                let i = rng.below(b.len());
                b[i] ^= 1 << rng.below(8);
            }
        }
        // Truncate.
        1 => b.truncate(rng.below(b.len())),
        // Change a digit of the JSON (counts, offsets, indices, strides).
        _ => {
            if let Some((s, e)) = json_span(&b) {
                let digits: Vec<usize> = (s..e).filter(|&i| b[i].is_ascii_digit()).collect();
                for _ in 0..1 + rng.below(3) {
                    let i = digits[rng.below(digits.len())];
                    b[i] = b"0123456789"[rng.below(10)];
                }
            }
        }
    }
    b
}

fn main() {
    let files: Vec<String> = std::env::args().skip(1).collect();
    assert!(!files.is_empty(), "usage: gltf_compare FILE.glb [MORE.glb ...]");
    std::panic::set_hook(Box::new(|_| {}));
    for path in &files {
        let bytes = std::fs::read(path).unwrap();
        let runs = if bytes.len() > 4_000_000 { 11 } else { 51 };
        let (ours, a) = median_ms(|| with_layermesh(&bytes), runs);
        let (theirs, b) = median_ms(|| with_gltf_crate(&bytes), runs);
        println!(
            "{path} ({} bytes): layermesh {ours:.3} ms {a:?}, gltf crate {theirs:.3} ms {b:?}, ratio {:.2} (medians of {runs})",
            bytes.len(),
            ours / theirs
        );
        let mut rng = Rng(0x9E37_79B9_7F4A_7C15);
        let (mut o_ours, mut o_theirs) = (Outcomes::default(), Outcomes::default());
        let count = 2000;
        for _ in 0..count {
            let m = mutant(&bytes, &mut rng);
            outcome(&mut o_ours, || with_layermesh(&m));
            outcome(&mut o_theirs, || with_gltf_crate(&m));
        }
        println!("  {count} mutants: layermesh {o_ours:?}; gltf crate {o_theirs:?}");
    }
}
