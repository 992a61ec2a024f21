//! Structure-aware: a sequence of C ABI calls over a small pool of handles (meshes, params,
//! atlases), with fuzzed counts, options, capacities and NULLs. Every call must return a
//! documented status, never LM_STATUS_INTERNAL (a contained panic), write outputs only on
//! success, and leave the handles usable. Sizes are kept small so that each input runs fast.
#![no_main]
use std::ffi::CStr;
use std::ptr::null_mut;

use arbitrary::Arbitrary;
use layermesh::ffi::displacement::*;
use layermesh::ffi::*;
use libfuzzer_sys::fuzz_target;

#[derive(Arbitrary, Debug)]
enum Op {
    /// A mesh from up to 64 fuzzed positions (scaled bytes) and triangles.
    Create { positions: Vec<[i8; 3]>, triangles: Vec<[u8; 3]> },
    /// An octahedron subdivided `n` (1..=4) times per face edge, radius perturbed.
    Sphere { n: u8, bump: i8 },
    Destroy { mesh: u8 },
    Topology { mesh: u8 },
    Weld { mesh: u8, tolerance: f32 },
    CopyPositions { mesh: u8, capacity_slack: i8 },
    Metro { a: u8, b: u8, face_samples: u16, edge_samples: u16, flags: u8, diagonal: u8, cancel_at: u8 },
    Simplify { mesh: u8, target: u8, flags: u8, max_error: f32, cancel_at: u8, want_param: bool },
    ParamBuild { control: u8, detail: u8, max_abs_d: f32, tolerance: f32, cancel_at: u8 },
    ParamRebuild { param: u8, control: u8, capacity_slack: i8 },
    ParamCheck { param: u8, detail: u8, fold_samples: u16 },
    ParamDestroy { param: u8 },
    Atlas { mesh: u8, width: u16, height: u16, gutter: f32 },
    AtlasDestroy { atlas: u8 },
}

#[derive(Default)]
struct Pool {
    meshes: Vec<*mut LmMesh>,
    params: Vec<*mut LmParam>,
    atlases: Vec<*mut LmAtlas>,
}

fn pick<T>(v: &[*mut T], i: u8) -> *mut T {
    // Index past the end: NULL (every entry point must reject it with NULL_ARGUMENT).
    if v.is_empty() || usize::from(i) >= v.len() + 1 { null_mut() } else { v.get(usize::from(i)).copied().unwrap_or(null_mut()) }
}

fn checked(status: LmStatus, what: &str) -> LmStatus {
    if status == LM_STATUS_INTERNAL {
        let m = unsafe { CStr::from_ptr(lm_last_error_message()) };
        panic!("{what}: LM_STATUS_INTERNAL: {m:?}");
    }
    let m = unsafe { CStr::from_ptr(lm_last_error_message()) }.to_bytes();
    assert_eq!(status == LM_STATUS_OK, m.is_empty(), "{what}: status {status} with message {m:?}");
    status
}

struct Cancel {
    calls: u32,
    at: u32,
}

extern "C" fn cancel_progress(user: *mut std::ffi::c_void, fraction: f32) -> i32 {
    let c = unsafe { &mut *(user as *mut Cancel) };
    assert!((0.0..=1.0).contains(&fraction));
    c.calls += 1;
    i32::from(c.at != 0 && c.calls >= c.at)
}

unsafe fn make_sphere(n: u8, bump: i8) -> *mut LmMesh {
    let n = u32::from(n % 4) + 1;
    let axes: [[f32; 3]; 6] = [[1., 0., 0.], [-1., 0., 0.], [0., 1., 0.], [0., -1., 0.], [0., 0., 1.], [0., 0., -1.]];
    let faces = [[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]];
    let (mut p, mut t) = (Vec::<f32>::new(), Vec::<u32>::new());
    for f in faces {
        let mut index = std::collections::HashMap::new();
        for j in 0..=n {
            for i in 0..=(n - j) {
                let w = [(n - i - j) as f32, i as f32, j as f32];
                let mut q = [0f32; 3];
                for (c, qc) in q.iter_mut().enumerate() {
                    *qc = (w[0] * axes[f[0]][c] + w[1] * axes[f[1]][c] + w[2] * axes[f[2]][c]) / n as f32 + 0.0;
                }
                let len = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2]).sqrt();
                let r = 1.0 + f32::from(bump) / 1024.0 * (3.0 * q[0] / len).sin();
                index.insert((i, j), (p.len() / 3) as u32);
                p.extend(q.iter().map(|x| x / len * r));
            }
        }
        for j in 0..n {
            for i in 0..(n - j) {
                let (a, b, c) = (index[&(i, j)], index[&(i + 1, j)], index[&(i, j + 1)]);
                t.extend([a, b, c]);
                if i + j + 1 < n {
                    t.extend([b, index[&(i + 1, j + 1)], c]);
                }
            }
        }
    }
    let mut raw = null_mut();
    let mut welded = null_mut();
    unsafe {
        assert_eq!(lm_mesh_create(p.as_ptr(), p.len() / 3, 0, t.as_ptr(), t.len() / 3, &mut raw), LM_STATUS_OK);
        assert_eq!(lm_mesh_weld(raw, 0.0, &mut welded, null_mut(), 0, null_mut()), LM_STATUS_OK);
        lm_mesh_destroy(raw);
    }
    welded
}

fuzz_target!(|ops: Vec<Op>| {
    let mut pool = Pool::default();
    for op in ops.into_iter().take(12) {
        unsafe { step(&mut pool, op) };
    }
    for m in pool.meshes {
        unsafe { lm_mesh_destroy(m) };
    }
    for p in pool.params {
        unsafe { lm_param_destroy(p) };
    }
    for a in pool.atlases {
        unsafe { lm_atlas_destroy(a) };
    }
});

unsafe fn step(pool: &mut Pool, op: Op) {
    unsafe {
        match op {
            Op::Create { positions, triangles } => {
                let p: Vec<f32> = positions.iter().take(64).flat_map(|q| q.map(|x| f32::from(x) / 16.0)).collect();
                let t: Vec<u32> = triangles.iter().take(128).flat_map(|q| q.map(u32::from)).collect();
                let mut m = null_mut();
                let s = checked(lm_mesh_create(p.as_ptr(), p.len() / 3, 0, t.as_ptr(), t.len() / 3, &mut m), "create");
                assert_eq!(s == LM_STATUS_OK, !m.is_null());
                if !m.is_null() {
                    pool.meshes.push(m);
                }
            }
            Op::Sphere { n, bump } => pool.meshes.push(make_sphere(n, bump)),
            Op::Destroy { mesh } => {
                if !pool.meshes.is_empty() {
                    let i = usize::from(mesh) % pool.meshes.len();
                    lm_mesh_destroy(pool.meshes.swap_remove(i));
                }
            }
            Op::Topology { mesh } => {
                let mut r: LmTopologyReport = std::mem::zeroed();
                r.size = std::mem::size_of::<LmTopologyReport>() as u32;
                checked(lm_mesh_topology(pick(&pool.meshes, mesh), &mut r), "topology");
            }
            Op::Weld { mesh, tolerance } => {
                let mut out = null_mut();
                let s = checked(lm_mesh_weld(pick(&pool.meshes, mesh), f64::from(tolerance), &mut out, null_mut(), 0, null_mut()), "weld");
                assert_eq!(s == LM_STATUS_OK, !out.is_null());
                if !out.is_null() {
                    pool.meshes.push(out);
                }
            }
            Op::CopyPositions { mesh, capacity_slack } => {
                let m = pick(&pool.meshes, mesh);
                let n = lm_mesh_vertex_count(m);
                let capacity = (3 * n).saturating_add_signed(isize::from(capacity_slack));
                let mut out = vec![7f32; capacity.max(1)];
                let s = checked(lm_mesh_copy_positions(m, out.as_mut_ptr(), capacity), "copy_positions");
                if s != LM_STATUS_OK {
                    assert!(out.iter().all(|&x| x == 7.0), "written on failure");
                }
            }
            Op::Metro { a, b, face_samples, edge_samples, flags, diagonal, cancel_at } => {
                let mut o = lm_metro_options_default();
                o.face_samples = u64::from(face_samples % 4096);
                o.edge_samples = u64::from(edge_samples % 4096);
                o.flags = u32::from(flags % 16);
                o.diagonal = u32::from(diagonal % 3);
                o.num_threads = 1;
                let mut c = Cancel { calls: 0, at: u32::from(cancel_at % 4) };
                o.progress = Some(cancel_progress);
                o.progress_user = &mut c as *mut Cancel as *mut _;
                let mut r: LmMetroReport = std::mem::zeroed();
                r.size = std::mem::size_of::<LmMetroReport>() as u32;
                checked(lm_metro(pick(&pool.meshes, a), pick(&pool.meshes, b), &o, &mut r), "metro");
            }
            Op::Simplify { mesh, target, flags, max_error, cancel_at, want_param } => {
                let mut o = lm_simplify_options_default();
                o.target_triangles = u32::from(target) as _;
                o.max_error = f64::from(max_error);
                o.flags = u32::from(flags % 16) | LM_SIMPLIFY_NO_METRO;
                o.fold_samples = 100;
                o.num_threads = 1;
                let mut c = Cancel { calls: 0, at: u32::from(cancel_at % 4) };
                let (mut control, mut param) = (null_mut(), null_mut());
                let s = checked(
                    lm_simplify_injective(
                        pick(&pool.meshes, mesh),
                        &o,
                        Some(cancel_progress),
                        &mut c as *mut Cancel as *mut _,
                        &mut control,
                        if want_param { &mut param } else { null_mut() },
                        null_mut(),
                    ),
                    "simplify",
                );
                assert_eq!(s == LM_STATUS_OK, !control.is_null());
                if !control.is_null() {
                    pool.meshes.push(control);
                }
                if !param.is_null() {
                    pool.params.push(param);
                }
            }
            Op::ParamBuild { control, detail, max_abs_d, tolerance, cancel_at } => {
                let mut o = lm_param_options_default();
                o.max_abs_d = f64::from(max_abs_d);
                o.barycentric_tolerance = f64::from(tolerance);
                o.num_threads = 1;
                let mut c = Cancel { calls: 0, at: u32::from(cancel_at % 4) };
                o.progress = Some(cancel_progress);
                o.progress_user = &mut c as *mut Cancel as *mut _;
                let mut p = null_mut();
                let s = checked(
                    lm_param_build(pick(&pool.meshes, control), pick(&pool.meshes, detail), &o, &mut p, null_mut()),
                    "param_build",
                );
                assert_eq!(s == LM_STATUS_OK, !p.is_null());
                if !p.is_null() {
                    pool.params.push(p);
                }
            }
            Op::ParamRebuild { param, control, capacity_slack } => {
                let p = pick(&pool.params, param);
                let n = lm_param_point_count(p);
                let capacity = (3 * n).saturating_add_signed(isize::from(capacity_slack));
                let mut out = vec![0f32; capacity.max(1)];
                let s = checked(lm_param_rebuild(p, pick(&pool.meshes, control), out.as_mut_ptr(), capacity), "param_rebuild");
                if s == LM_STATUS_OK {
                    assert!(out[..3 * n].iter().all(|x| x.is_finite()));
                }
            }
            Op::ParamCheck { param, detail, fold_samples } => {
                let mut o = lm_param_check_options_default();
                o.fold_samples = u64::from(fold_samples % 2000);
                o.num_threads = 1;
                let mut r: LmParamCheckReport = std::mem::zeroed();
                r.size = std::mem::size_of::<LmParamCheckReport>() as u32;
                checked(lm_param_check(pick(&pool.params, param), pick(&pool.meshes, detail), &o, &mut r), "param_check");
            }
            Op::ParamDestroy { param } => {
                if !pool.params.is_empty() {
                    let i = usize::from(param) % pool.params.len();
                    lm_param_destroy(pool.params.swap_remove(i));
                }
            }
            Op::Atlas { mesh, width, height, gutter } => {
                let mut o = lm_atlas_options_default();
                o.width = u32::from(width % 512);
                o.height = u32::from(height % 512);
                o.gutter_texels = f64::from(gutter);
                let mut a = null_mut();
                let s = checked(lm_atlas_generate(pick(&pool.meshes, mesh), &o, &mut a, null_mut()), "atlas");
                assert_eq!(s == LM_STATUS_OK, !a.is_null());
                if !a.is_null() {
                    pool.atlases.push(a);
                }
            }
            Op::AtlasDestroy { atlas } => {
                if !pool.atlases.is_empty() {
                    let i = usize::from(atlas) % pool.atlases.len();
                    lm_atlas_destroy(pool.atlases.swap_remove(i));
                }
            }
        }
    }
}
