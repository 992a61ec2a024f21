//! Writes a small skinned, animated scene as a glTF binary, for `scripts/check_gltf.sh` (the
//! Khronos validator and Blender's importer):
//!
//!     cargo run --release --example export_sample -- OUT.glb
//!
//! The scene: a two-joint skeleton ("hip" and "knee", the root turned and moved off the
//! origin), a cylinder bent at the knee and skinned to both joints (blended over the middle
//! rings), a 31-frame clip at 30 fps (1 s) that bends the knee and sways the root, and a static
//! grid with uvs carrying a 16-bit PNG displacement image. The image is written by
//! `displacement::image::write_displacement` next to the output (`OUT_displacement.png` and its
//! sidecar) and embedded from there.
//!
//! With `--variants`, also `OUT_one_frame.glb` (a one-frame clip), `OUT_unorm16_weights.glb`
//! (the weights as normalized 16-bit codes), `OUT_static.glb` (no skeleton), `OUT_forest.glb` (a second, unweighted root joint) and `OUT_wide.glb` (300
//! joints, a 72204-vertex tube: 16-bit joint indices and 32-bit vertex indices).

use std::f64::consts::PI;
use std::path::{Path, PathBuf};

use glam::{DQuat, DVec3, Vec2, Vec3};
use layermesh::Mesh;
use layermesh::displacement::Atlas;
use layermesh::displacement::image::{DisplacementImage, write_displacement};
use layermesh::skin::{
    Clip, ExportImage, ExportMesh, GltfExport, Joint, Pose, Rigid, Skeleton, SkinWeights, WeightFormat,
    write_glb,
};

const SEGMENTS: usize = 16;
const RINGS: usize = 16;
const FRAMES: usize = 31;

fn main() {
    let args: Vec<PathBuf> = std::env::args_os().skip(1).map(PathBuf::from).collect();
    let (out, variants) = match args.as_slice() {
        [out] => (out, false),
        [out, flag] if flag.as_os_str() == "--variants" => (out, true),
        _ => {
            eprintln!("usage: export_sample OUT.glb [--variants]");
            std::process::exit(2);
        }
    };
    if let Err(e) = run(out, variants) {
        eprintln!("export_sample: {e}");
        std::process::exit(1);
    }
}

fn io_error(path: &Path, e: std::io::Error) -> layermesh::Error {
    layermesh::Error::Io { path: path.display().to_string(), message: e.to_string() }
}

fn save(path: &Path, export: &GltfExport) -> layermesh::Result<()> {
    let glb = write_glb(export)?;
    std::fs::write(path, &glb).map_err(|e| io_error(path, e))?;
    println!("{}: {} bytes", path.display(), glb.len());
    Ok(())
}

fn run(out: &Path, variants: bool) -> layermesh::Result<()> {
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| io_error(dir, e))?;
    }
    let hip = Joint {
        name: "hip".into(),
        parent: None,
        bind: Rigid::new(DQuat::from_rotation_y(0.4), DVec3::new(0.5, 0.25, -0.25)),
    };
    let knee = Joint {
        name: "knee".into(),
        parent: Some(0),
        bind: Rigid::new(DQuat::from_rotation_z(-0.5), DVec3::new(0.0, 1.0, 0.0)),
    };
    let skeleton = Skeleton::new(vec![hip.clone(), knee.clone()])?;
    let (leg, weights) = bent_cylinder(&skeleton)?;
    let grid = grid()?;

    // The displacement image, written as layermesh writes them and embedded from the file.
    let size = 64u32;
    let values = (0..size * size)
        .map(|i| {
            let (x, y) = (f64::from(i % size) / f64::from(size), f64::from(i / size) / f64::from(size));
            (0.01 * (2.0 * PI * x).sin() * (2.0 * PI * y).cos()) as f32
        })
        .collect();
    let image = DisplacementImage { width: size, height: size, values };
    let stem = out.file_stem().map_or("sample".into(), |s| s.to_string_lossy().into_owned());
    let png_path = out.with_file_name(format!("{stem}_displacement.png"));
    let written = write_displacement(&png_path, &image, &Atlas::from_mesh_uvs(&grid)?, None)?;
    let png = std::fs::read(&png_path).map_err(|e| io_error(&png_path, e))?;
    let q = written.quantisation.expect("a PNG has a quantisation");
    // write_displacement's codes: d = offset + scale * code; glTF's texels: code / 65535.
    let displacement = ExportImage { png: &png, offset: q.offset, scale: q.scale * 65535.0 };

    let clip = bend(&skeleton);
    let scene = GltfExport {
        skeleton: Some(&skeleton),
        meshes: vec![
            ExportMesh { name: "leg", mesh: &leg, weights: Some(&weights), displacement: false },
            ExportMesh { name: "ground", mesh: &grid, weights: None, displacement: true },
        ],
        clip: Some(&clip),
        displacement: Some(displacement),
        generator: concat!("layermesh ", env!("CARGO_PKG_VERSION"), " export_sample"),
        weights: WeightFormat::F32,
    };
    save(out, &scene)?;
    if !variants {
        return Ok(());
    }
    let variant = |name: &str| out.with_file_name(format!("{stem}_{name}.glb"));

    // One frame.
    let mut still = clip.clone();
    still.frames.truncate(1);
    save(&variant("one_frame"), &GltfExport { clip: Some(&still), ..scene.clone() })?;

    // The weights as normalized 16-bit codes (what the pipeline writes for computed weights).
    save(&variant("unorm16_weights"), &GltfExport { weights: WeightFormat::Unorm16, ..scene.clone() })?;

    // No skeleton: both meshes static.
    let mut meshes = scene.meshes.clone();
    meshes[0].weights = None;
    save(&variant("static"), &GltfExport { skeleton: None, clip: None, meshes, ..scene.clone() })?;

    // A forest: a second root joint ("prop") that nothing is weighted to, animated too.
    let prop = Joint {
        name: "prop".into(),
        parent: None,
        bind: Rigid::new(DQuat::from_rotation_x(0.2), DVec3::new(-1.0, 0.5, 0.0)),
    };
    let forest = Skeleton::new(vec![hip, knee, prop])?;
    let forest_clip = bend(&forest);
    save(
        &variant("forest"),
        &GltfExport { skeleton: Some(&forest), clip: Some(&forest_clip), ..scene.clone() },
    )?;

    // Wide: 300 joints in a chain (JOINTS_0 as unsigned shorts) and a cylinder of more than
    // 65536 vertices (indices as unsigned ints) along it.
    let chain = Skeleton::new(
        (0..300usize)
            .map(|j| Joint {
                name: format!("link{j}"),
                parent: j.checked_sub(1),
                bind: Rigid::new(DQuat::IDENTITY, DVec3::new(0.0, 0.01, 0.0)),
            })
            .collect(),
    )?;
    let (tube, tube_weights) = chain_cylinder(&chain)?;
    let wave = bend(&chain);
    save(
        &variant("wide"),
        &GltfExport {
            skeleton: Some(&chain),
            meshes: vec![ExportMesh {
                name: "tube",
                mesh: &tube,
                weights: Some(&tube_weights),
                displacement: false,
            }],
            clip: Some(&wave),
            displacement: None,
            generator: scene.generator,
            weights: WeightFormat::F32,
        },
    )
}

/// FRAMES frames at 30 fps: every non-root joint bends about z, the roots turn about y and
/// drift along z.
fn bend(skeleton: &Skeleton) -> Clip {
    let frames = (0..FRAMES)
        .map(|f| {
            let s = f as f64 / (FRAMES - 1) as f64;
            let mut pose = skeleton.bind_pose();
            let bend = 1.2 / (skeleton.len() as f64 - 1.0).max(1.0);
            for (j, joint) in skeleton.joints().iter().enumerate() {
                let bind = joint.bind.rotation;
                if joint.parent.is_some() {
                    pose.rotations[j] = DQuat::from_rotation_z(-bend * (PI * s).sin()) * bind;
                } else {
                    pose.rotations[j] = DQuat::from_rotation_y(0.3 * (2.0 * PI * s).sin()) * bind;
                    pose.translations[j] += DVec3::new(0.0, 0.0, 0.5 * s);
                }
            }
            pose
        })
        .collect::<Vec<Pose>>();
    Clip { name: "bend".into(), frame_time: 1.0 / 30.0, frames }
}

/// A straight tube of radius 0.05 along a chain of joints 0.01 apart on +y, 2188 rings of 33
/// vertices, each ring weighted to the two joints around it.
fn chain_cylinder(chain: &Skeleton) -> layermesh::Result<(Mesh, SkinWeights)> {
    let (rings, segments) = (2187u32, 32u32);
    let top = 0.01 * chain.len() as f64;
    let mut positions = Vec::new();
    let mut lists = Vec::new();
    for r in 0..=rings {
        let y = 0.01 + (top - 0.01) * f64::from(r) / f64::from(rings);
        let at = (y / 0.01 - 1.0).clamp(0.0, (chain.len() - 1) as f64);
        let (j, t) = (at.floor() as usize, at.fract());
        for s in 0..=segments {
            let a = 2.0 * PI * f64::from(s) / f64::from(segments);
            positions.push(Vec3::new((0.05 * a.cos()) as f32, y as f32, (0.05 * a.sin()) as f32));
            let next = (j + 1).min(chain.len() - 1);
            lists.push(vec![(j, 1.0 - t), (next, t)]);
        }
    }
    let mut triangles = Vec::new();
    let row = segments + 1;
    for r in 0..rings {
        for s in 0..segments {
            let (a, b, c, d) = (r * row + s, r * row + s + 1, (r + 1) * row + s + 1, (r + 1) * row + s);
            triangles.push([a, c, b]);
            triangles.push([a, d, c]);
        }
    }
    let (weights, _) = SkinWeights::from_lists(lists, chain.len())?;
    Ok((Mesh::new(positions, triangles)?, weights))
}

/// A cylinder of radius 0.15 around the bone chain in its bind pose: rings 0..=RINGS/2 in the
/// hip's frame, the rest in the knee's, weights blending over the middle quarter.
fn bent_cylinder(skeleton: &Skeleton) -> layermesh::Result<(Mesh, SkinWeights)> {
    let world = skeleton.bind_world();
    let mut positions = Vec::new();
    let mut uvs = Vec::new();
    let mut lists = Vec::new();
    for r in 0..=RINGS {
        let y = 2.0 * r as f64 / RINGS as f64;
        for s in 0..=SEGMENTS {
            let a = 2.0 * PI * s as f64 / SEGMENTS as f64;
            let (local, frame) = if y <= 1.0 { (y, &world[0]) } else { (y - 1.0, &world[1]) };
            let p = frame.apply(DVec3::new(0.15 * a.cos(), local, 0.15 * a.sin()));
            positions.push(p.as_vec3());
            uvs.push(Vec2::new(s as f32 / SEGMENTS as f32, r as f32 / RINGS as f32));
            let t = ((y - 0.75) / 0.5).clamp(0.0, 1.0);
            lists.push(vec![(0usize, 1.0 - t), (1usize, t)]);
        }
    }
    let mut triangles = Vec::new();
    let row = (SEGMENTS + 1) as u32;
    for r in 0..RINGS as u32 {
        for s in 0..SEGMENTS as u32 {
            let (a, b, c, d) = (r * row + s, r * row + s + 1, (r + 1) * row + s + 1, (r + 1) * row + s);
            triangles.push([a, c, b]);
            triangles.push([a, d, c]);
        }
    }
    let mesh = Mesh::new(positions, triangles)?.with_uvs(uvs)?;
    let (weights, _) = SkinWeights::from_lists(lists, skeleton.len())?;
    Ok((mesh, weights))
}

/// An 8 x 8 grid on the ground (y = 0), uvs over [0, 1]^2.
fn grid() -> layermesh::Result<Mesh> {
    let n = 8u32;
    let mut positions = Vec::new();
    let mut uvs = Vec::new();
    for j in 0..=n {
        for i in 0..=n {
            let (u, v) = (i as f32 / n as f32, j as f32 / n as f32);
            positions.push(Vec3::new(2.0 * u - 1.0, 0.0, 1.0 - 2.0 * v));
            uvs.push(Vec2::new(u, v));
        }
    }
    let mut triangles = Vec::new();
    for j in 0..n {
        for i in 0..n {
            let a = j * (n + 1) + i;
            triangles.push([a, a + 1, a + n + 2]);
            triangles.push([a, a + n + 2, a + n + 1]);
        }
    }
    Mesh::new(positions, triangles)?.with_uvs(uvs)
}
