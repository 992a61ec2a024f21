//! `layermesh batch`: the pipeline over every scan of a folder, a process per scan.

use std::collections::HashSet;
use std::panic::AssertUnwindSafe;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use layermesh::pipeline::{PipelineOptions, load_scan};
use serde_json::{Value, json};

use crate::args::{number, panic_message};
use crate::pipeline::{RunArgs, load_template_motion, pipeline_options, run_loaded};

/// `layermesh batch`.
#[derive(clap::Args)]
pub(crate) struct BatchArgs {
    /// The directory of scans (.obj, .ply, .gltf, .glb; not recursive)
    #[arg(value_name = "DIR")]
    pub(crate) dir: String,
    /// The results directory: a subdirectory per scan and batch.json
    #[arg(short = 'o', value_name = "OUTDIR")]
    pub(crate) out: String,
    /// Scans run at a time (sharing the --threads workers)
    #[arg(long, value_name = "N", default_value_t = 1, value_parser = number::<usize>)]
    pub(crate) jobs: usize,
    #[command(flatten)]
    pub(crate) run: RunArgs,
}

/// The scan files of a batch directory (mesh extensions, not hidden, not recursive) in name
/// order.
pub(crate) fn batch_scans(dir: &Path) -> Result<Vec<PathBuf>, String> {
    let entries =
        std::fs::read_dir(dir).map_err(|e| format!("{}: cannot read directory: {e}", dir.display()))?;
    let mut scans = Vec::new();
    for entry in entries {
        let path = entry.map_err(|e| format!("{}: cannot read directory: {e}", dir.display()))?.path();
        let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        let ext = path.extension().map(|e| e.to_string_lossy().to_ascii_lowercase()).unwrap_or_default();
        if !name.starts_with('.') && ["obj", "ply", "gltf", "glb"].contains(&ext.as_str()) && path.is_file() {
            scans.push(path);
        }
    }
    scans.sort();
    Ok(scans)
}

/// Each scan's output directory name, in order: its file stem, or stem-2, stem-3, ... when an
/// earlier scan has it (horse.obj and horse.ply go to horse and horse-2).
pub(crate) fn batch_names(scans: &[PathBuf]) -> Vec<String> {
    let mut taken = HashSet::new();
    scans
        .iter()
        .map(|p| {
            let stem = p.file_stem().map_or("scan".into(), |s| s.to_string_lossy().into_owned());
            let mut name = stem.clone();
            let mut k = 2;
            while !taken.insert(name.clone()) {
                name = format!("{stem}-{k}");
                k += 1;
            }
            name
        })
        .collect()
}

/// How one scan of a batch ended.
pub(crate) struct BatchRecord {
    pub(crate) scan: String,
    pub(crate) out_dir: String,
    pub(crate) seconds: f64,
    /// The stage that failed (None outside a stage) and the message; None when it succeeded.
    pub(crate) failure: Option<(Option<&'static str>, String)>,
}

impl BatchRecord {
    /// The scan's entry in batch.json.
    pub(crate) fn json(&self) -> Value {
        let (stage, error) = match &self.failure {
            Some((stage, error)) => (*stage, Some(error)),
            None => (None, None),
        };
        let status = if self.failure.is_none() { "ok" } else { "failed" };
        json!({
            "scan": self.scan, "status": status, "stage": stage, "error": error,
            "seconds": self.seconds, "out_dir": self.out_dir,
        })
    }

    /// "SCAN: ok in 1.23 s -> OUT/a" or "SCAN: failed after 0.01 s: stage 'load': ...".
    pub(crate) fn line(&self) -> String {
        match &self.failure {
            None => format!("{}: ok in {:.2} s -> {}", self.scan, self.seconds, self.out_dir),
            Some((_, error)) => format!("{}: failed after {:.2} s: {error}", self.scan, self.seconds),
        }
    }
}

/// `batch DIR -o OUT`: the pipeline on every scan in DIR, `--jobs` at a time; OUT/batch.json.
pub(crate) fn batch_cmd(args: &BatchArgs) -> Result<(), String> {
    let (dir, out) = (&args.dir, &args.out);
    let options = pipeline_options(&args.run, PipelineOptions::default())?;
    options.check().map_err(crate::option_flags::pipeline_message)?;
    let threads = args.run.common.threads;
    let jobs = args.jobs;
    if jobs == 0 {
        return Err("--jobs must be at least 1".into());
    }
    let scans = batch_scans(Path::new(dir))?;
    if scans.is_empty() {
        return Err(format!("{dir}: no scan files (.obj, .ply, .gltf, .glb) in it"));
    }
    let names = batch_names(&scans);
    let extras = layermesh::parallel::with_threads(threads, || load_template_motion(&args.run))
        .map_err(|e| e.to_string())?
        .map_err(|e| e.to_string())?;
    std::fs::create_dir_all(out).map_err(|e| format!("{out}: cannot create directory: {e}"))?;

    eprintln!("batch: {} scans in {dir}, {jobs} at a time", scans.len());
    let start = Instant::now();
    let run_one = |i: usize| {
        let scan = scans[i].display().to_string();
        let scan_out = Path::new(out).join(&names[i]);
        let t0 = Instant::now();
        // Every scan's jobs share the pool of `threads` workers (one pool per count).
        let result = std::panic::catch_unwind(AssertUnwindSafe(|| {
            layermesh::parallel::with_threads(threads, || {
                let loaded = load_scan(&scans[i])?;
                run_loaded(&scan, loaded, &extras, &options, &scan_out, None)
            })
        }));
        let failure = match result {
            Ok(Ok(Ok(_))) => None,
            Ok(Ok(Err(e))) => Some((Some(e.stage), crate::option_flags::pipeline_message(e))),
            Ok(Err(e)) => Some((None, e.to_string())),
            Err(panic) => Some((None, format!("internal error: {}", panic_message(&*panic)))),
        };
        let seconds = t0.elapsed().as_secs_f64();
        BatchRecord { scan, out_dir: scan_out.display().to_string(), seconds, failure }
    };
    let next = AtomicUsize::new(0);
    let finished = AtomicUsize::new(0);
    let records: Vec<Mutex<Option<BatchRecord>>> = scans.iter().map(|_| Mutex::new(None)).collect();
    std::thread::scope(|s| {
        for _ in 0..jobs.min(scans.len()) {
            s.spawn(|| {
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    if i >= scans.len() {
                        break;
                    }
                    let record = run_one(i);
                    let done = finished.fetch_add(1, Ordering::Relaxed) + 1;
                    eprintln!("batch: [{done}/{}] {}", scans.len(), record.line());
                    *records[i].lock().unwrap_or_else(|e| e.into_inner()) = Some(record);
                }
            });
        }
    });
    let records: Vec<BatchRecord> = records
        .into_iter()
        .map(|r| r.into_inner().unwrap_or_else(|e| e.into_inner()).expect("every scan ran"))
        .collect();

    let failed = records.iter().filter(|r| r.failure.is_some()).count();
    let seconds = start.elapsed().as_secs_f64();
    let summary = json!({
        "generator": format!("layermesh batch {}", env!("CARGO_PKG_VERSION")),
        "dir": dir, "out_dir": out, "jobs": jobs, "threads": threads,
        "scans": records.iter().map(BatchRecord::json).collect::<Vec<_>>(),
        "ok": records.len() - failed, "failed": failed, "seconds": seconds,
    });
    let path = Path::new(out).join("batch.json");
    let staged = Path::new(out).join(".batch.json.partial");
    let text = serde_json::to_string_pretty(&summary).expect("JSON values serialise");
    std::fs::write(&staged, text + "\n")
        .and_then(|()| std::fs::rename(&staged, &path))
        .map_err(|e| format!("{}: cannot write: {e}", path.display()))?;
    if args.run.common.output.json {
        println!("{summary}");
    } else {
        for r in &records {
            println!("{}", r.line());
        }
        println!(
            "{} scans, {} ok, {failed} failed, in {seconds:.2} s; summary in {}",
            records.len(),
            records.len() - failed,
            path.display()
        );
    }
    if failed > 0 {
        return Err(format!("{failed} of {} scans failed (see {})", records.len(), path.display()));
    }
    Ok(())
}
