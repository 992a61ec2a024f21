//! lm_pipeline_run: the whole pipeline (scan file in, output directory out) through the C ABI,
//! and lm_pipeline_report_json to read a run's full report.

use std::ffi::{c_char, c_void};
use std::path::Path;
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use super::LmProgressFn;
use super::args::{read_path, require_out, write_out};
use super::guard::entry;
use super::metro::{LmDistanceStats, check_threads};
use super::options::{Versioned, c_option_error, read_options, report_size, write_report};
use super::status::{FfiError, LM_STATUS_BUFFER_TOO_SMALL, LM_STATUS_PARSE, LmStatus};
use crate::pipeline::{
    Inputs, PipelineError, PipelineOptions, PipelineReport, StageProgress, load_motion, load_scan,
    load_template, overall_fraction,
};

/// LmPipelineReport.path: no template; the control mesh is the injective simplification
/// (paper 2.5).
pub const LM_PIPELINE_PATH_NO_TEMPLATE: u32 = 0;
/// LmPipelineReport.path: a generic model was fitted to the scan (paper 2.2).
pub const LM_PIPELINE_PATH_TEMPLATE: u32 = 1;

/// Options for lm_pipeline_run. Initialise with lm_pipeline_options_default(); the fields
/// mirror `layermesh pipeline`'s flags (docs/pipeline.md).
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct LmPipelineOptions {
    /// sizeof(LmPipelineOptions); set by lm_pipeline_options_default().
    pub size: u32,
    /// Control-mesh triangles without a template (--faces); default 1500, at least 4.
    pub faces: u32,
    /// Displacement map width and height (--map); 0 (default) = chosen from the scan's
    /// sampling and the rebuilt level's, a power of two in 256..=4096.
    pub map_size: u32,
    /// Highest subdivision level rebuilt (--level); default 3.
    pub level: u32,
    /// Metro face samples per direction and level (--metro-samples); default 200000.
    pub metro_samples: u64,
    /// Fold-test samples of the parameterisation check (--fold-samples); default 100000.
    pub fold_samples: u64,
    /// Joints of the automatic skeleton (--joints); default 6.
    pub chain_joints: u32,
    /// Side of the square pictures in pixels (--picture-size); default 640.
    pub picture_size: u32,
    /// The built-in animation cycle's length in seconds; default 2.
    pub cycle_seconds: f64,
    /// The built-in cycle's largest joint rotation in degrees; default 15.
    pub cycle_degrees: f64,
    /// The scan's up direction, for the pictures' camera (--up); default (0, 1, 0).
    pub up: [f64; 3],
    /// Animation frames pictured; default 4.
    pub animation_pictures: u32,
    /// Worker threads (--threads); 0 (default) = all cores. Results do not depend on it.
    pub num_threads: u32,
    /// The injective simplification's fold guard (--fold-guard): 1 by default, 0 = off.
    pub fold_guard: f64,
    /// A skinned glTF template (--template), UTF-8 path; NULL (default) = none.
    pub template_path: *const c_char,
    /// A motion clip, BVH or glTF (--motion), UTF-8 path; NULL (default) = none.
    pub motion_path: *const c_char,
    /// The 16-bit PNG's quantisation step relative to the scan's diagonal (--map-step), in
    /// 0..=1e-3 (0 = the finest step the value range allows), or LM_MAP_STEP_AUTO (the
    /// default): 6.4e-5 at level 3, halved per level above and doubled per level below.
    pub map_step: f64,
}

unsafe impl Versioned for LmPipelineOptions {
    const MIN_SIZE: usize = std::mem::size_of::<LmPipelineOptions>();
}

/// The main figures of a run; the full report is `out_dir/report.json`
/// (lm_pipeline_report_json). Sizes are in bytes.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default)]
pub struct LmPipelineReport {
    /// Set to sizeof(LmPipelineReport) before the call.
    pub size: u32,
    /// LM_PIPELINE_PATH_*.
    pub path: u32,
    /// Wall time of the whole run.
    pub seconds: f64,
    /// The control mesh's triangles.
    pub control_triangles: u64,
    /// The control mesh's vertices.
    pub control_vertices: u64,
    /// The displacement map's width (= height).
    pub map_size: u32,
    /// The highest level rebuilt (levels 0..=level are in `out_dir`).
    pub level: u32,
    /// Metro of the highest level against the scan: samples on the scan.
    pub forward: LmDistanceStats,
    /// Metro of the highest level against the scan: samples on the level.
    pub backward: LmDistanceStats,
    /// max(forward.max, backward.max).
    pub hausdorff: f64,
    /// The scan's bounding-box diagonal (relative figures divide by it).
    pub diagonal: f64,
    /// The scan file as given.
    pub scan_file_bytes: u64,
    /// The scan as binary PLY (positions and triangles).
    pub scan_binary_ply_bytes: u64,
    /// control.obj.
    pub control_obj_bytes: u64,
    /// displacement.png (16-bit).
    pub displacement_png_bytes: u64,
    /// layered.glb: skeleton, skinned control mesh with its atlas, the map.
    pub layered_glb_bytes: u64,
    /// model.glb: layered.glb plus the animation and the level-L detail mesh.
    pub model_glb_bytes: u64,
    /// Files the report lists (every file written into `out_dir` but report.json and
    /// report.md themselves).
    pub file_count: u32,
    /// Warnings of all stages (listed in the JSON report).
    pub warning_count: u32,
    /// Bytes lm_pipeline_report_json needs for this run's report, terminating NUL included.
    pub report_json_bytes: u64,
}

unsafe impl Versioned for LmPipelineReport {
    const MIN_SIZE: usize = std::mem::size_of::<LmPipelineReport>();
}

/// `LmPipelineOptions::map_step`'s default: a quantisation step that follows the level.
pub const LM_MAP_STEP_AUTO: f64 = -1.0;

/// Default options: those of `layermesh pipeline` without flags (no template, no motion,
/// 1500 control triangles, automatic map size and step, level 3, all cores).
#[unsafe(no_mangle)]
pub extern "C" fn lm_pipeline_options_default() -> LmPipelineOptions {
    let d = PipelineOptions::default();
    LmPipelineOptions {
        size: std::mem::size_of::<LmPipelineOptions>() as u32,
        faces: u32::try_from(d.faces).unwrap_or(u32::MAX),
        map_size: d.map_size,
        level: d.level,
        metro_samples: d.metro_samples,
        fold_samples: d.fold_samples,
        chain_joints: u32::try_from(d.chain_joints).unwrap_or(u32::MAX),
        picture_size: d.picture_size,
        cycle_seconds: d.cycle_seconds,
        cycle_degrees: d.cycle_degrees,
        up: d.up,
        animation_pictures: u32::try_from(d.animation_pictures).unwrap_or(u32::MAX),
        num_threads: 0,
        fold_guard: d.fold_guard.unwrap_or(0.0),
        template_path: std::ptr::null(),
        motion_path: std::ptr::null(),
        map_step: d.map_step,
    }
}

/// The core options, validated (`PipelineOptions::validate`; errors name the stage `options`
/// and the field `options->field`).
fn core_options(o: &LmPipelineOptions) -> Result<PipelineOptions, FfiError> {
    let core = PipelineOptions {
        faces: o.faces as usize,
        map_size: o.map_size,
        level: o.level,
        metro_samples: o.metro_samples,
        fold_samples: o.fold_samples,
        chain_joints: o.chain_joints as usize,
        cycle_seconds: o.cycle_seconds,
        cycle_degrees: o.cycle_degrees,
        picture_size: o.picture_size,
        up: o.up,
        animation_pictures: o.animation_pictures as usize,
        // 0 (or -0) is off.
        fold_guard: (o.fold_guard != 0.0).then_some(o.fold_guard),
        map_step: o.map_step,
    };
    core.validate().map_err(|e| {
        let c = c_option_error(&e, &[("fold_guard", "off")]);
        FfiError::new(c.status, format!("stage 'options': {}", c.message))
    })?;
    Ok(core)
}

/// The C callback over the whole run: one monotone fraction, throttled to 1 % steps or
/// 50 ms, the last call (1.0) when the last stage ends, before anything is moved into place.
struct RunProgress {
    f: unsafe extern "C" fn(*mut c_void, f32) -> i32,
    user: *mut c_void,
    last: Mutex<(f32, Instant)>,
    cancelled: AtomicBool,
}

// SAFETY: the callback and its `user` pointer are the caller's responsibility (documented in
// the header); `last` serializes the calls.
unsafe impl Sync for RunProgress {}
unsafe impl Send for RunProgress {}

impl StageProgress for RunProgress {
    fn report(&self, stage: &'static str, fraction: f32) {
        let overall = overall_fraction(stage, fraction);
        let mut last = self.last.lock().unwrap_or_else(|e| e.into_inner());
        let due = overall >= last.0 + 0.01
            || (overall > last.0 && last.1.elapsed() >= crate::progress::INTERVAL)
            || (overall == 1.0 && last.0 < 1.0);
        if !due || self.cancelled.load(Ordering::Relaxed) {
            return;
        }
        *last = (overall, Instant::now());
        // SAFETY: a callback supplied by the caller for the duration of this call.
        if unsafe { (self.f)(self.user, overall) } != 0 {
            self.cancelled.store(true, Ordering::Relaxed);
        }
    }

    fn cancelled(&self) -> bool {
        self.cancelled.load(Ordering::Relaxed)
    }
}

fn pipeline_error(e: PipelineError, out_dir: &Path) -> FfiError {
    let inner = FfiError::from(e.error);
    let message =
        format!("stage '{}': {}; nothing was written to {}", e.stage, inner.message, out_dir.display());
    FfiError::new(inner.status, message)
}

fn c_report(r: &PipelineReport, json_bytes: u64) -> LmPipelineReport {
    let figure = |stage: &str, key: &str| r.stage(stage).and_then(|s| s.number(key)).unwrap_or(0.0);
    let top = r.levels.last();
    LmPipelineReport {
        size: 0,
        path: if r.path == "template" { LM_PIPELINE_PATH_TEMPLATE } else { LM_PIPELINE_PATH_NO_TEMPLATE },
        seconds: r.seconds,
        control_triangles: figure("control", "triangles") as u64,
        control_vertices: figure("control", "vertices") as u64,
        map_size: figure("displacement", "width") as u32,
        level: top.map_or(0, |l| l.level),
        forward: top.map(|l| LmDistanceStats::from(&l.metro.forward)).unwrap_or_default(),
        backward: top.map(|l| LmDistanceStats::from(&l.metro.backward)).unwrap_or_default(),
        hausdorff: top.map_or(0.0, |l| l.metro.hausdorff),
        diagonal: top.map_or(0.0, |l| l.metro.diagonal),
        scan_file_bytes: r.sizes.scan_file.unwrap_or(0),
        scan_binary_ply_bytes: r.sizes.scan_binary_ply,
        control_obj_bytes: r.sizes.control_obj,
        displacement_png_bytes: r.sizes.displacement_png,
        layered_glb_bytes: r.sizes.layered_glb,
        model_glb_bytes: r.sizes.model_glb,
        file_count: u32::try_from(r.files.len()).unwrap_or(u32::MAX),
        warning_count: u32::try_from(r.warnings().len()).unwrap_or(u32::MAX),
        report_json_bytes: json_bytes,
    }
}

/// Runs the whole pipeline (docs/pipeline.md) on the scan at `scan_path` and writes the
/// layered model, its levels, pictures, report.json and report.md into `out_dir`, as
/// `layermesh pipeline --scan SCAN -o OUT_DIR` does.
///
/// - `scan_path`: OBJ, PLY or glTF file, UTF-8 path.
/// - `out_dir`: created; an existing directory must be empty or hold an earlier pipeline
///   result, which is replaced only once the new run has succeeded. A failed or cancelled run
///   writes nothing there.
/// - `options`: NULL for defaults; else initialised by lm_pipeline_options_default().
/// - `progress`: may be NULL; one fraction over the whole run. Non-zero return cancels (at the
///   current stage's next checkpoint).
/// - `out_report`: may be NULL; else set `out_report->size` first. Written only on success.
///
/// Errors name the stage ("stage 'load': ..."). Returns LM_STATUS_OK, _NULL_ARGUMENT,
/// _INVALID_ARGUMENT (an option out of range, a path not UTF-8, options/report size),
/// _UNSUPPORTED (options from a newer header), _IO (a file cannot be read, out_dir cannot be
/// written), _PARSE (a malformed or empty scan, template or motion), _NOT_MANIFOLD (a scan the
/// control stage cannot simplify), _OUT_OF_MEMORY, _CANCELLED, _INTERNAL. Thread-safe;
/// reentrant (runs on distinct out_dirs).
#[must_use]
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lm_pipeline_run(
    scan_path: *const c_char,
    out_dir: *const c_char,
    options: *const LmPipelineOptions,
    progress: LmProgressFn,
    user: *mut c_void,
    out_report: *mut LmPipelineReport,
) -> LmStatus {
    entry("lm_pipeline_run", || {
        let scan_path = unsafe { read_path(scan_path, "scan_path")? };
        let out_dir = unsafe { read_path(out_dir, "out_dir")? };
        let o = unsafe { read_options(options, lm_pipeline_options_default(), "options")? };
        let size = unsafe { report_size(out_report, "out_report")? };
        let template = match o.template_path.is_null() {
            true => None,
            false => Some(unsafe { read_path(o.template_path, "options->template_path")? }),
        };
        let motion = match o.motion_path.is_null() {
            true => None,
            false => Some(unsafe { read_path(o.motion_path, "options->motion_path")? }),
        };
        let core = core_options(&o)?;
        let threads = check_threads(o.num_threads)?;
        let sink = progress.map(|f| RunProgress {
            f,
            user,
            last: Mutex::new((-1.0, Instant::now())),
            cancelled: AtomicBool::new(false),
        });
        let report = crate::parallel::with_threads(threads, || {
            let (scan, bytes) = load_scan(&scan_path)?;
            let template = template.as_deref().map(load_template).transpose()?;
            let motion = motion.as_deref().map(load_motion).transpose()?;
            let name = scan_path.display().to_string();
            let inputs = Inputs {
                scan: &scan,
                scan_name: &name,
                scan_bytes: Some(bytes),
                template: template.as_ref(),
                motion: motion.as_ref(),
            };
            crate::pipeline::run(&inputs, &core, &out_dir, sink.as_ref().map(|s| s as &dyn StageProgress))
        })?
        .map_err(|e| pipeline_error(e, &out_dir))?;
        if size.is_some() {
            let json_bytes = std::fs::metadata(out_dir.join("report.json")).map_or(0, |m| m.len() + 1);
            unsafe { write_report(out_report, size, c_report(&report, json_bytes)) };
        }
        Ok(())
    })
}

/// Reads the full report of the pipeline run in `out_dir` (its report.json: every stage's
/// figures and warnings, Metro per level, sizes, files; the fields of `layermesh pipeline
/// --json`) as NUL-terminated UTF-8 JSON.
///
/// - `out_dir`: a directory written by lm_pipeline_run or `layermesh pipeline`.
/// - `buffer`, `capacity`: the caller's buffer of `capacity` bytes. Pass NULL and 0 to ask for
///   the size only.
/// - `out_length`: required; receives the bytes needed, terminating NUL included (on success:
///   a size query, or the bytes written).
///
/// Returns LM_STATUS_OK, _NULL_ARGUMENT, _INVALID_ARGUMENT (path not UTF-8, a NULL buffer with
/// a non-zero capacity), _IO (no report.json), _PARSE (report.json is not a pipeline report),
/// _BUFFER_TOO_SMALL (nothing written), _INTERNAL. Thread-safe; reentrant.
#[must_use]
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lm_pipeline_report_json(
    out_dir: *const c_char,
    buffer: *mut c_char,
    capacity: usize,
    out_length: *mut usize,
) -> LmStatus {
    entry("lm_pipeline_report_json", || {
        let dir = unsafe { read_path(out_dir, "out_dir")? };
        require_out(out_length, "out_length")?;
        if buffer.is_null() && capacity != 0 {
            return Err(FfiError::invalid(format!("buffer is NULL but capacity is {capacity}")));
        }
        let path = dir.join("report.json");
        let bytes = crate::files::read(&path)?;
        let not_a_report = || {
            FfiError::new(LM_STATUS_PARSE, format!("{} is not a layermesh pipeline report", path.display()))
        };
        let value: serde_json::Value = serde_json::from_slice(&bytes).map_err(|_| not_a_report())?;
        let generator = value.get("generator").and_then(|g| g.as_str()).unwrap_or("");
        if !generator.starts_with(crate::pipeline::GENERATOR) || bytes.contains(&0) {
            return Err(not_a_report());
        }
        let needed = bytes.len() + 1;
        if !buffer.is_null() {
            if capacity < needed {
                return Err(FfiError::new(
                    LM_STATUS_BUFFER_TOO_SMALL,
                    format!("buffer capacity is {capacity} bytes, {needed} needed; nothing was written"),
                ));
            }
            // SAFETY: the caller's buffer holds `capacity` >= needed bytes.
            unsafe {
                std::ptr::copy_nonoverlapping(bytes.as_ptr(), buffer as *mut u8, bytes.len());
                buffer.add(bytes.len()).write(0);
            }
        }
        unsafe { write_out(out_length, needed) };
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ffi::status::{
        LM_STATUS_CANCELLED, LM_STATUS_INVALID_ARGUMENT, LM_STATUS_IO, LM_STATUS_NULL_ARGUMENT, LM_STATUS_OK,
    };
    use crate::ffi::test_support::last;
    use crate::pipeline::STAGES;
    use std::ffi::CString;

    /// A fresh, empty directory of its own under the system temp directory.
    fn scratch(name: &str) -> std::path::PathBuf {
        let d = std::env::temp_dir().join(format!("lm_ffi_pipeline_{}_{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn c_path(p: &Path) -> CString {
        CString::new(p.to_str().unwrap()).unwrap()
    }

    #[test]
    fn defaults_mirror_the_core() {
        let o = lm_pipeline_options_default();
        let d = PipelineOptions::default();
        assert_eq!(o.size as usize, std::mem::size_of::<LmPipelineOptions>());
        assert_eq!(o.faces as usize, d.faces);
        assert_eq!((o.map_size, o.level, o.picture_size), (d.map_size, d.level, d.picture_size));
        assert_eq!((o.metro_samples, o.fold_samples), (d.metro_samples, d.fold_samples));
        assert_eq!(o.chain_joints as usize, d.chain_joints);
        assert_eq!((o.cycle_seconds, o.cycle_degrees), (d.cycle_seconds, d.cycle_degrees));
        assert_eq!(o.up, d.up);
        assert_eq!(o.animation_pictures as usize, d.animation_pictures);
        assert_eq!((o.num_threads, o.fold_guard), (0, 1.0));
        assert!(d.fold_guard == Some(1.0) && o.template_path.is_null() && o.motion_path.is_null());
        assert_eq!(o.map_step, d.map_step);
        assert_eq!((LM_MAP_STEP_AUTO, o.map_step), (crate::pipeline::MAP_STEP_AUTO, LM_MAP_STEP_AUTO));
    }

    #[test]
    fn every_option_converts_to_the_core() {
        let o = LmPipelineOptions {
            faces: 11,
            map_size: 128,
            level: 2,
            metro_samples: 3300,
            fold_samples: 44,
            chain_joints: 5,
            picture_size: 66,
            cycle_seconds: 1.5,
            cycle_degrees: 20.0,
            up: [0.0, 0.0, 1.0],
            animation_pictures: 2,
            fold_guard: 1.25,
            map_step: 2e-5,
            ..lm_pipeline_options_default()
        };
        let c = core_options(&o).unwrap();
        assert_eq!(c.map_step, 2e-5);
        assert_eq!((c.faces, c.map_size, c.level, c.picture_size), (11, 128, 2, 66));
        assert_eq!((c.metro_samples, c.fold_samples, c.chain_joints), (3300, 44, 5));
        assert_eq!((c.cycle_seconds, c.cycle_degrees, c.up), (1.5, 20.0, [0.0, 0.0, 1.0]));
        assert_eq!((c.animation_pictures, c.fold_guard), (2, Some(1.25)));
        assert_eq!(core_options(&lm_pipeline_options_default()).unwrap().fold_guard, Some(1.0));
        assert_eq!(core_options(&LmPipelineOptions { fold_guard: 0.0, ..o }).unwrap().fold_guard, None);
        for bad in [-1.0, f64::NAN, f64::INFINITY] {
            let e = core_options(&LmPipelineOptions { fold_guard: bad, ..o }).unwrap_err();
            assert_eq!(e.status, LM_STATUS_INVALID_ARGUMENT);
            assert!(e.message.contains("options->fold_guard"), "{}", e.message);
        }
        // The core's rules, named as the C struct names the fields.
        let e = core_options(&LmPipelineOptions { fold_guard: -1.0, ..o }).unwrap_err();
        assert_eq!(
            e.message,
            "stage 'options': options->fold_guard is -1: must be finite and > 0, or 0 for off"
        );
        let e = core_options(&LmPipelineOptions { map_step: 0.01, ..o }).unwrap_err();
        assert!(e.message.starts_with("stage 'options': options->map_step is 0.01"), "{}", e.message);
        let auto = core_options(&LmPipelineOptions { map_step: LM_MAP_STEP_AUTO, ..o }).unwrap();
        assert_eq!(auto.map_step_relative(), 1.28e-4, "level 2: twice level 3's");
    }

    #[test]
    fn overall_fraction_is_monotone_and_ends_at_one() {
        let mut prev = -1.0f32;
        for stage in STAGES {
            for k in 0..=10 {
                let f = overall_fraction(stage, k as f32 / 10.0);
                assert!(f >= prev && (0.0..=1.0).contains(&f), "{stage} {k}: {f} after {prev}");
                prev = f;
            }
        }
        assert_eq!(overall_fraction("report", 1.0), 1.0);
        assert_eq!(overall_fraction("load", 0.0), 0.0);
        assert_eq!(overall_fraction("no such stage", 0.5), 0.0);
    }

    struct Calls {
        fractions: Vec<f32>,
        cancel_above: f32,
    }

    unsafe extern "C" fn record(user: *mut c_void, fraction: f32) -> i32 {
        let calls = unsafe { &mut *(user as *mut Calls) };
        calls.fractions.push(fraction);
        i32::from(fraction > calls.cancel_above)
    }

    fn sink(calls: &mut Calls) -> RunProgress {
        RunProgress {
            f: record,
            user: calls as *mut Calls as *mut c_void,
            last: Mutex::new((-1.0, Instant::now())),
            cancelled: AtomicBool::new(false),
        }
    }

    #[test]
    fn progress_is_throttled_and_a_nonzero_return_cancels() {
        let mut calls = Calls { fractions: Vec::new(), cancel_above: 2.0 };
        let p = sink(&mut calls);
        for stage in STAGES {
            for k in 0..=1000 {
                p.report(stage, k as f32 / 1000.0);
            }
        }
        assert!(!p.cancelled());
        // 1 % steps over the run: about 100 calls (more only when 50 ms pass between reports).
        assert!((90..=200).contains(&calls.fractions.len()), "{} calls", calls.fractions.len());
        assert!(calls.fractions.windows(2).all(|w| w[1] > w[0]));
        assert_eq!(*calls.fractions.last().unwrap(), 1.0);

        let mut calls = Calls { fractions: Vec::new(), cancel_above: 0.3 };
        let p = sink(&mut calls);
        for stage in STAGES {
            p.report(stage, 0.0);
            p.report(stage, 1.0);
        }
        assert!(p.cancelled());
        // No call after the one that asked to stop.
        let first_above = calls.fractions.iter().position(|&f| f > 0.3).unwrap();
        assert_eq!(first_above + 1, calls.fractions.len());
    }

    #[test]
    fn cancelling_at_the_first_call_writes_nothing() {
        let dir = scratch("cancel");
        let scan = dir.join("scan.obj");
        std::fs::write(&scan, "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n")
            .unwrap();
        let out = dir.join("out");
        let (scan_c, out_c) = (c_path(&scan), c_path(&out));
        let mut calls = Calls { fractions: Vec::new(), cancel_above: -1.0 };
        let mut report =
            LmPipelineReport { size: std::mem::size_of::<LmPipelineReport>() as u32, ..Default::default() };
        let s = unsafe {
            lm_pipeline_run(
                scan_c.as_ptr(),
                out_c.as_ptr(),
                std::ptr::null(),
                Some(record),
                &mut calls as *mut Calls as *mut c_void,
                &mut report,
            )
        };
        assert_eq!(s, LM_STATUS_CANCELLED, "{}", last());
        assert!(last().contains("stage 'load'") && last().contains("nothing was written"), "{}", last());
        assert_eq!(calls.fractions, [0.0]);
        assert!(!out.exists());
        assert_eq!(report.report_json_bytes, 0);
        // Only the scan is left: no staging directory beside the output.
        assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 1);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn run_rejects_null_paths_and_short_structs() {
        let p = CString::new("x.obj").unwrap();
        let null = std::ptr::null();
        let defaults: *const LmPipelineOptions = std::ptr::null();
        let s = unsafe {
            lm_pipeline_run(null, p.as_ptr(), defaults, None, std::ptr::null_mut(), std::ptr::null_mut())
        };
        assert_eq!(s, LM_STATUS_NULL_ARGUMENT);
        assert!(last().contains("scan_path"), "{}", last());
        let s = unsafe {
            lm_pipeline_run(p.as_ptr(), null, defaults, None, std::ptr::null_mut(), std::ptr::null_mut())
        };
        assert_eq!(s, LM_STATUS_NULL_ARGUMENT);
        assert!(last().contains("out_dir"), "{}", last());
        let short = LmPipelineOptions { size: 8, ..lm_pipeline_options_default() };
        let s = unsafe {
            lm_pipeline_run(p.as_ptr(), p.as_ptr(), &short, None, std::ptr::null_mut(), std::ptr::null_mut())
        };
        assert_eq!(s, LM_STATUS_INVALID_ARGUMENT);
        assert!(last().contains("options->size"), "{}", last());
        let mut report = LmPipelineReport { size: 2, ..Default::default() };
        let s = unsafe {
            lm_pipeline_run(p.as_ptr(), p.as_ptr(), defaults, None, std::ptr::null_mut(), &mut report)
        };
        assert_eq!(s, LM_STATUS_INVALID_ARGUMENT);
        assert!(last().contains("out_report->size"), "{}", last());
        assert_eq!(report.size, 2);
    }

    #[test]
    fn report_json_copies_report_json_with_its_nul() {
        let dir = scratch("json");
        let dir_c = c_path(&dir);
        let mut len = 0usize;
        let s = unsafe { lm_pipeline_report_json(dir_c.as_ptr(), std::ptr::null_mut(), 0, &mut len) };
        assert_eq!(s, LM_STATUS_IO, "{}", last());
        let text = format!("{{\"generator\": \"{} 0.1.0\", \"stages\": []}}", crate::pipeline::GENERATOR);
        std::fs::write(dir.join("report.json"), &text).unwrap();
        let s = unsafe { lm_pipeline_report_json(dir_c.as_ptr(), std::ptr::null_mut(), 0, &mut len) };
        assert_eq!(s, LM_STATUS_OK, "{}", last());
        assert_eq!(len, text.len() + 1);
        let mut buf = vec![b'x' as c_char; len];
        let mut got = 7usize;
        let s = unsafe { lm_pipeline_report_json(dir_c.as_ptr(), buf.as_mut_ptr(), len - 1, &mut got) };
        assert_eq!(s, LM_STATUS_BUFFER_TOO_SMALL);
        assert!(last().contains(&format!("{len} needed")), "{}", last());
        assert!(got == 7 && buf.iter().all(|&c| c == b'x' as c_char));
        let s = unsafe { lm_pipeline_report_json(dir_c.as_ptr(), buf.as_mut_ptr(), len, &mut got) };
        assert_eq!(s, LM_STATUS_OK);
        assert_eq!(got, len);
        let copied = unsafe { std::ffi::CStr::from_ptr(buf.as_ptr()) };
        assert_eq!(copied.to_str().unwrap(), text);
        std::fs::write(dir.join("report.json"), "{\"generator\": \"another tool\"}").unwrap();
        let s = unsafe { lm_pipeline_report_json(dir_c.as_ptr(), buf.as_mut_ptr(), len, &mut got) };
        assert_eq!(s, LM_STATUS_PARSE);
        assert!(last().contains("not a layermesh pipeline report"), "{}", last());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
