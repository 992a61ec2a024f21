//! C ABI tests: compiles every `tests/c/*.c` program against the committed header
//! (`include/layermesh.h`) and the real shared library (`liblayermesh.so`, the crate's cdylib
//! that `cargo test` builds next to this test binary), runs it, and requires exit code 0 (each
//! program prints "N passed, M failed"). Also checks that the header compiles as C++17.
//!
//! With `LM_VALGRIND=1` every program runs under valgrind (memcheck, full leak check) and must
//! report 0 errors and 0 bytes definitely lost.
//!
//! Run: `cargo test --test c_abi -- --nocapture` (add `LM_VALGRIND=1` for memcheck).

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

const MANIFEST_DIR: &str = env!("CARGO_MANIFEST_DIR");

/// The directory holding the cdylib built for this test run. `cargo test` builds the library
/// target with all its crate types into `target/<profile>/deps` (next to this test binary) but,
/// unlike `cargo build`, does not copy the cdylib up to `target/<profile>`: a copy there is from
/// the last `cargo build` and may be stale. So `deps` comes first; `target/<profile>` is only a
/// fallback.
fn library_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("current_exe");
    let deps = exe.parent().expect("test binary directory").to_path_buf();
    let name = format!("{}layermesh{}", std::env::consts::DLL_PREFIX, std::env::consts::DLL_SUFFIX);
    let candidates = [deps.clone(), deps.parent().map(Path::to_path_buf).unwrap_or_else(|| deps.clone())];
    for dir in &candidates {
        if dir.join(&name).is_file() {
            return dir.clone();
        }
    }
    panic!(
        "{name} not found in {} or {}: cargo did not build the cdylib (is `cdylib` still in [lib] crate-type?)",
        candidates[0].display(),
        candidates[1].display()
    );
}

fn out_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("c_abi")
}

fn compiler(cpp: bool) -> cc::Tool {
    cc::Build::new()
        .cargo_metadata(false)
        .cpp(cpp)
        .target(env!("LM_TARGET"))
        .host(env!("LM_HOST"))
        .opt_level(0)
        .out_dir(env!("CARGO_TARGET_TMPDIR"))
        .get_compiler()
}

/// `program arg1 arg2 ...` (Command's Debug form also lists the whole environment).
fn command_line(cmd: &Command) -> String {
    std::iter::once(cmd.get_program())
        .chain(cmd.get_args())
        .map(|a| a.to_string_lossy().into_owned())
        .collect::<Vec<_>>()
        .join(" ")
}

fn show(output: &Output) -> String {
    format!(
        "--- stdout ---\n{}\n--- stderr ---\n{}",
        String::from_utf8_lossy(&output.stdout),
        String::from_utf8_lossy(&output.stderr)
    )
}

/// Compiles `tests/c/<name>.c` into an executable linked against the cdylib.
fn compile_c(name: &str, extra: &[&str]) -> PathBuf {
    let lib = library_dir();
    let out = out_dir();
    std::fs::create_dir_all(&out).expect("create the output directory");
    // Per-process names, so concurrent `cargo test` runs never overwrite each other's programs.
    let exe = out.join(format!("c_{name}-{}", std::process::id()));
    let src = Path::new(MANIFEST_DIR).join("tests/c").join(format!("{name}.c"));
    let mut cmd = compiler(false).to_command();
    cmd.current_dir(MANIFEST_DIR)
        .args(["-std=c99", "-Wall", "-Wextra", "-pedantic", "-Werror"])
        .arg(format!("-I{}", Path::new(MANIFEST_DIR).join("include").display()))
        .arg(&src)
        .args(extra)
        .args(sanitize_flags())
        .arg(format!("-L{}", lib.display()))
        .arg("-llayermesh")
        .arg("-lm")
        .arg(format!("-Wl,-rpath,{}", lib.display()))
        .arg("-o")
        .arg(&exe);
    let line = command_line(&cmd);
    let output = cmd.output().unwrap_or_else(|e| panic!("cannot run the C compiler ({line}): {e}"));
    assert!(output.status.success(), "compiling {} failed: {line}\n{}", src.display(), show(&output));
    exe
}

/// LM_C_SANITIZE: extra C compiler flags (scripts/sanitizers.sh sets
/// `-fsanitize=address,undefined ...` while the library is built with -Zsanitizer=address).
fn sanitize_flags() -> Vec<String> {
    std::env::var("LM_C_SANITIZE")
        .map(|f| f.split_whitespace().map(str::to_string).collect())
        .unwrap_or_default()
}

fn valgrind_requested() -> bool {
    matches!(std::env::var("LM_VALGRIND").as_deref(), Ok("1") | Ok("true") | Ok("yes"))
}

/// The lines of valgrind's report worth printing.
fn valgrind_summary(stderr: &str) -> Vec<&str> {
    const KEYS: [&str; 8] = [
        "ERROR SUMMARY",
        "definitely lost",
        "indirectly lost",
        "possibly lost",
        "still reachable",
        "in use at exit",
        "All heap blocks were freed",
        "no leaks are possible",
    ];
    stderr.lines().filter(|l| KEYS.iter().any(|k| l.contains(k))).collect()
}

/// Prints valgrind's summary and returns what is wrong with it: errors, or memory definitely lost.
fn check_valgrind(name: &str, stderr: &str) -> Vec<String> {
    println!("[{name}] valgrind summary:");
    for line in valgrind_summary(stderr) {
        println!("  {line}");
    }
    // Every process valgrind saw (a program may fork) must be clean.
    let mut problems = Vec::new();
    let errors: Vec<&str> = stderr.lines().filter(|l| l.contains("ERROR SUMMARY:")).collect();
    if errors.is_empty() || errors.iter().any(|l| !l.contains("ERROR SUMMARY: 0 errors")) {
        problems.push("valgrind reported errors (see stderr)".to_string());
    }
    let lost: Vec<&str> = stderr.lines().filter(|l| l.contains("definitely lost:")).collect();
    let no_leaks = stderr.contains("All heap blocks were freed") || stderr.contains("no leaks are possible");
    if lost.iter().any(|l| !l.contains("definitely lost: 0 bytes")) || (lost.is_empty() && !no_leaks) {
        problems.push("valgrind reported memory definitely lost (see stderr)".to_string());
    }
    problems
}

/// Runs a compiled C test program (under valgrind when LM_VALGRIND=1) and checks its result;
/// returns its standard output.
fn run(name: &str, exe: &Path) -> String {
    let valgrind = valgrind_requested();
    let mut cmd = if valgrind {
        let probe = Command::new("valgrind").arg("--version").output();
        assert!(
            probe.as_ref().is_ok_and(|o| o.status.success()),
            "LM_VALGRIND=1 is set but valgrind is not installed or does not run \
             (install it, e.g. apt-get install valgrind, or unset LM_VALGRIND)"
        );
        let mut c = Command::new("valgrind");
        c.env("LM_UNDER_VALGRIND", "1"); // the C programs allow more time for their watchdogs
        c.args([
            "--error-exitcode=1",
            "--leak-check=full",
            "--errors-for-leak-kinds=definite",
            "--show-leak-kinds=definite",
        ])
        .arg(exe);
        c
    } else {
        Command::new(exe)
    };
    // cargo test puts target/<profile> first on LD_LIBRARY_PATH, which beats the executable's
    // RUNPATH; the liblayermesh.so there is whatever the last `cargo build` uplifted (possibly
    // stale). Put the library built for this run first.
    let lib = library_dir();
    let mut path = std::ffi::OsString::from(lib.as_os_str());
    if let Some(old) = std::env::var_os("LD_LIBRARY_PATH") {
        path.push(":");
        path.push(old);
    }
    cmd.env("LD_LIBRARY_PATH", path).current_dir(out_dir());
    let output = cmd.output().unwrap_or_else(|e| panic!("cannot run {}: {e}", exe.display()));
    let stdout = String::from_utf8_lossy(&output.stdout);
    let stderr = String::from_utf8_lossy(&output.stderr);
    println!("[{name}] {} ({})", exe.display(), if valgrind { "under valgrind" } else { "native" });
    print!("{stdout}");
    if !stderr.is_empty() && !valgrind {
        eprintln!("[{name}] stderr:\n{stderr}");
    }
    let summary_line = stdout.lines().rev().find(|l| l.ends_with(" failed") && l.contains(" passed, "));
    let mut problems = Vec::new();
    match summary_line {
        None => problems.push("did not print \"N passed, M failed\" (crashed?)".to_string()),
        Some(l) if !l.ends_with(" 0 failed") => problems.push(format!("reported failures: {l}")),
        Some(_) => {}
    }
    if !output.status.success() {
        problems.push(format!("exited with {}", output.status));
    }
    if valgrind {
        problems.extend(check_valgrind(name, &stderr));
        if !problems.is_empty() {
            eprintln!("[{name}] valgrind stderr:\n{stderr}");
        }
    }
    assert!(problems.is_empty(), "[{name}] {}", problems.join("; "));
    let _ = std::fs::remove_file(exe); // kept for debugging when the test fails
    stdout.into_owned()
}

#[test]
fn c_displacement() {
    let exe = compile_c("displacement", &[]);
    run("displacement", &exe);
}

#[test]
fn c_fit() {
    let exe = compile_c("fit", &[]);
    run("fit", &exe);
}

/// Issue 20's defects through the C ABI, one named test function each (tests/c/hostile.c).
#[test]
fn c_hostile() {
    let exe = compile_c("hostile", &[]);
    run("hostile", &exe);
}

#[test]
fn c_hull() {
    let exe = compile_c("hull", &[]);
    run("hull", &exe);
}

#[test]
fn c_mesh() {
    let exe = compile_c("mesh", &[]);
    run("mesh", &exe);
}

#[test]
fn c_mesh_typed() {
    let exe = compile_c("mesh_typed", &[]);
    run("mesh_typed", &exe);
}

#[test]
fn c_metro() {
    let exe = compile_c("metro", &[]);
    run("metro", &exe);
}

#[test]
fn c_param() {
    let exe = compile_c("param", &[]);
    run("param", &exe);
}

#[test]
fn c_pipeline() {
    let exe = compile_c("pipeline", &[]);
    run("pipeline", &exe);
}

#[test]
fn c_simplify() {
    let exe = compile_c("simplify", &[]);
    run("simplify", &exe);
}

#[test]
fn c_skin() {
    let data = std::env::var("LAYERMESH_DATA")
        .unwrap_or_else(|_| Path::new(MANIFEST_DIR).join("../shared/data").display().to_string());
    let exe = compile_c("skin", &[&format!("-DLM_DATA_DIR=\"{data}\"")]);
    run("skin", &exe);
}

#[test]
fn c_threads() {
    let exe = compile_c("threads", &["-pthread"]);
    run("threads", &exe);
}

/// The status codes each fallible function's doc comment in the header lists after "Returns".
fn documented_statuses() -> Vec<(String, Vec<String>)> {
    let header =
        std::fs::read_to_string(Path::new(MANIFEST_DIR).join("include/layermesh.h")).expect("header");
    let statuses: Vec<String> = header
        .lines()
        .filter_map(|l| l.strip_prefix("#define LM_STATUS_"))
        .filter_map(|l| l.split_whitespace().next().map(str::to_string))
        .collect();
    let mut out = Vec::new();
    let mut rest = header.as_str();
    while let Some(start) = rest.find("/**") {
        let Some(len) = rest[start..].find("*/") else { break };
        let doc = &rest[start..start + len];
        let after = &rest[start + len + 2..];
        let decl: String = after.chars().take_while(|&c| c != '(').collect();
        let decl = decl.trim();
        if let Some(name) = decl.strip_prefix("LM_NODISCARD").unwrap_or(decl).trim().strip_prefix("LmStatus ")
        {
            // The statuses follow "Returns"; a doc without it ("As lm_other, and ...") lists
            // them in its text and inherits lm_other's.
            let returns = doc.find("Returns");
            let text = returns.map_or(doc, |i| &doc[i..]);
            let words: Vec<&str> =
                text.split(|c: char| c.is_whitespace() || matches!(c, ',' | '(' | ')' | ';')).collect();
            let status_of = |w: &str| {
                let t = w.trim_matches(|c: char| !(c.is_ascii_alphanumeric() || c == '_'));
                let t = t.trim_start_matches("LM_STATUS").trim_start_matches('_');
                statuses.iter().find(|s| s.as_str() == t).cloned()
            };
            // "Returns as lm_other" inherits lm_other's list; "no _X" removes X.
            let base = if returns.is_some() {
                (words.len() > 2 && words[1] == "as" && words[2].starts_with("lm_")).then(|| words[2])
            } else {
                words
                    .windows(2)
                    .find(|w| w[0].eq_ignore_ascii_case("as") && w[1].starts_with("lm_"))
                    .map(|w| w[1])
            };
            let inherits = base.map(|b| b.trim_end_matches(|c: char| !c.is_ascii_alphanumeric()).to_string());
            let removed: Vec<String> =
                words.windows(2).filter(|w| w[0] == "no").filter_map(|w| status_of(w[1])).collect();
            let listed: Vec<String> =
                words.iter().filter_map(|w| status_of(w)).filter(|s| !removed.contains(s)).collect();
            out.push((name.trim().to_string(), listed, inherits, removed));
        }
        rest = after;
    }
    let direct: Vec<(String, Vec<String>)> = out.iter().map(|(n, l, _, _)| (n.clone(), l.clone())).collect();
    out.into_iter()
        .map(|(name, mut listed, inherits, removed)| {
            if let Some((_, base)) = inherits.and_then(|b| direct.iter().find(|(n, _)| *n == b)) {
                listed.extend(base.iter().filter(|s| !removed.contains(s)).cloned());
            }
            listed.sort();
            listed.dedup();
            (name, listed)
        })
        .collect()
}

/// Pairs (function, status) the header lists that tests/c/statuses.c does not produce yet,
/// each with the reason. The test fails when one of them becomes produced (remove it here).
const KNOWN_GAPS: &[(&str, &str, &str)] = &[
    ("lm_atlas_generate", "OUT_OF_MEMORY", "needs a control mesh larger than memory"),
    ("lm_atlas_from_mesh_uvs", "OUT_OF_MEMORY", "allocations follow the mesh, which exists"),
    ("lm_atlas_from_corner_uvs", "OUT_OF_MEMORY", "allocations follow the mesh, which exists"),
    ("lm_displacement_bake_faces", "OUT_OF_MEMORY", "level <= 6 bounds the arrays by the mesh"),
    ("lm_displacement_rebuild", "OUT_OF_MEMORY", "level <= 6 bounds the output by the mesh"),
    ("lm_displacement_rebuild_faces", "OUT_OF_MEMORY", "level <= 6 bounds the output by the mesh"),
    ("lm_displacement_write", "OUT_OF_MEMORY", "the image exists in the caller's memory"),
    ("lm_param_build", "OUT_OF_MEMORY", "allocations follow the meshes, which exist"),
    ("lm_param_control", "OUT_OF_MEMORY", "a copy of an existing mesh"),
    ("lm_simplify_injective", "OUT_OF_MEMORY", "allocations follow the mesh, which exists"),
    ("lm_simplify_injective", "INVALID_MESH", "every LmMesh is valid; no input reaches it"),
    ("lm_skin_create", "OUT_OF_MEMORY", "allocations follow the mesh, which exists"),
    ("lm_skin_create_automatic", "OUT_OF_MEMORY", "allocations follow the mesh, which exists"),
    ("lm_detail_from_param", "OUT_OF_MEMORY", "allocations follow the mesh, which exists"),
    ("lm_detail_from_image", "OUT_OF_MEMORY", "level <= 6 bounds the output by the mesh"),
    ("lm_export_gltf", "OUT_OF_MEMORY", "allocations follow the handles, which exist"),
    ("lm_fit_mesh", "OUT_OF_MEMORY", "allocations follow the inputs, which exist"),
    ("lm_motion_retarget", "OUT_OF_MEMORY", "allocations follow the skeletons, which exist"),
    ("lm_skeleton_create", "OUT_OF_MEMORY", "the caller's arrays are as large as the joint count"),
];

/// Issue 20: every status the header lists for a function is produced by some input
/// (tests/c/statuses.c), but LM_STATUS_INTERNAL (a contained panic is a bug; the guard's unit
/// test produces it) and the KNOWN_GAPS above.
#[test]
fn c_statuses() {
    let exe = compile_c("statuses", &[]);
    let stdout = run("statuses", &exe);
    let produced: std::collections::BTreeSet<(String, String)> = stdout
        .lines()
        .filter_map(|l| l.strip_prefix("PRODUCED "))
        .filter_map(|l| {
            let mut it = l.split_whitespace();
            Some((it.next()?.to_string(), it.next()?.trim_start_matches("LM_STATUS_").to_string()))
        })
        .collect();
    let documented = documented_statuses();
    assert!(documented.len() >= 55, "only {} fallible functions found in the header", documented.len());
    let (mut listed, mut missing, mut closed, mut skipped) = (0, Vec::new(), Vec::new(), Vec::new());
    let under_a_tool = valgrind_requested() || std::env::var_os("LM_C_SANITIZE").is_some();
    for (function, statuses) in &documented {
        for status in statuses {
            if status == "INTERNAL" {
                continue;
            }
            listed += 1;
            let key = (function.clone(), status.clone());
            let gap = KNOWN_GAPS.iter().any(|(f, s, _)| f == function && s == status);
            match (produced.contains(&key), gap) {
                // Under valgrind or ASan the out-of-memory children (1 GiB of address space)
                // are skipped: those tools need the address space.
                (false, false) if status == "OUT_OF_MEMORY" && under_a_tool => {
                    skipped.push(format!("{function} {status}"))
                }
                (false, false) => missing.push(format!("{function} {status}")),
                (true, true) => closed.push(format!("{function} {status}")),
                _ => {}
            }
        }
    }
    // Statuses produced that the header does not list are undocumented behaviour.
    let undocumented: Vec<String> = produced
        .iter()
        .filter(|(f, s)| documented.iter().any(|(g, l)| g == f && !l.contains(s)))
        .map(|(f, s)| format!("{f} {s}"))
        .collect();
    println!(
        "statuses: {listed} documented pairs (INTERNAL aside), {} produced, {} known gaps",
        listed - missing.len() - skipped.len() - KNOWN_GAPS.len() + closed.len(),
        KNOWN_GAPS.len()
    );
    if !skipped.is_empty() {
        println!("statuses: not checked under valgrind/ASan (no 1 GiB children): {}", skipped.join(", "));
    }
    assert!(missing.is_empty(), "documented but never produced:\n  {}", missing.join("\n  "));
    assert!(closed.is_empty(), "produced now, remove from KNOWN_GAPS:\n  {}", closed.join("\n  "));
    assert!(undocumented.is_empty(), "produced but not documented:\n  {}", undocumented.join("\n  "));
}

/// Every tests/c/*.c program has a #[test] above (a new file needs one).
#[test]
fn every_c_program_is_tested() {
    let mut names: Vec<String> = std::fs::read_dir(Path::new(MANIFEST_DIR).join("tests/c"))
        .expect("tests/c")
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".c"))
        .collect();
    names.sort();
    assert_eq!(
        names,
        [
            "displacement.c",
            "fit.c",
            "hostile.c",
            "hull.c",
            "mesh.c",
            "mesh_typed.c",
            "metro.c",
            "param.c",
            "pipeline.c",
            "simplify.c",
            "skin.c",
            "statuses.c",
            "threads.c"
        ],
        "add a #[test] in tests/c_abi.rs for each new C program"
    );
}

/// The header is valid C++17 (extern "C", no C-only constructs), warnings as errors.
#[test]
fn header_compiles_as_cpp17() {
    let out = out_dir();
    std::fs::create_dir_all(&out).expect("create the output directory");
    let src = out.join(format!("header_cpp17-{}.cpp", std::process::id()));
    std::fs::write(
        &src,
        "#include \"layermesh.h\"\n\
         #include <type_traits>\n\
         static_assert(LM_ABI_VERSION >= 1, \"abi\");\n\
         static_assert(std::is_standard_layout<LmMetroOptions>::value, \"options are C structs\");\n\
         static_assert(sizeof(LmStatus) == 4, \"LmStatus is int32_t\");\n\
         static_assert(offsetof(LmMetroOptions, size) == 0, \"size comes first\");\n\
         static_assert(std::is_standard_layout<LmParamOptions>::value, \"options are C structs\");\n\
         static_assert(std::is_standard_layout<LmParamCheckReport>::value, \"reports are C structs\");\n\
         static_assert(std::is_standard_layout<LmSimplifyOptions>::value, \"options are C structs\");\n\
         static_assert(std::is_standard_layout<LmSimplifyReport>::value, \"reports are C structs\");\n\
         static_assert(std::is_standard_layout<LmAtlasOptions>::value, \"options are C structs\");\n\
         static_assert(std::is_standard_layout<LmAtlasReport>::value, \"reports are C structs\");\n\
         static_assert(std::is_standard_layout<LmBakeOptions>::value, \"options are C structs\");\n\
         static_assert(std::is_standard_layout<LmBakeReport>::value, \"reports are C structs\");\n\
         static_assert(std::is_standard_layout<LmFitOptions>::value, \"options are C structs\");\n\
         static_assert(std::is_standard_layout<LmFitReport>::value, \"reports are C structs\");\n\
         extern \"C\" int lm_cpp_progress(void *user, float fraction) { (void)user; return fraction > 2.0f; }\n\
         LmStatus lm_cpp_probe(const LmMesh *m, LmMetroReport *r) {\n\
           LmMetroOptions o = lm_metro_options_default();\n\
           o.progress = lm_cpp_progress;\n\
           return lm_metro(m, m, &o, r);\n\
         }\n\
         LmStatus lm_cpp_simplify(const LmMesh *m, LmMesh **c, LmSimplifyReport *r) {\n\
           LmSimplifyOptions o = lm_simplify_options_default();\n\
           o.target_triangles = 100;\n\
           o.flags = LM_SIMPLIFY_UNCONSTRAINED | LM_SIMPLIFY_NO_METRO;\n\
           return lm_simplify_injective(m, &o, lm_cpp_progress, nullptr, c, nullptr, r);\n\
         }\n\
         LmStatus lm_cpp_bake(const LmParam *p, const LmMesh *c, const LmMesh *d, const LmAtlas *a, float *img) {\n\
           LmBakeOptions o = lm_bake_options_default();\n\
           o.progress = lm_cpp_progress;\n\
           return lm_displacement_bake(p, c, d, a, 16, 16, &o, img, nullptr, 256, nullptr);\n\
         }\n\
         LmStatus lm_cpp_fit(const LmMesh *t, const float *pts, size_t n, LmMesh **f, LmFitReport *r) {\n\
           LmFitOptions o = lm_fit_options_default();\n\
           o.flags = LM_FIT_NO_METRO;\n\
           o.matching = LM_FIT_MATCHING_CLOSEST_POINT;\n\
           return lm_fit(t, pts, n, 0, &o, lm_cpp_progress, nullptr, f, r);\n\
         }\n",
    )
    .expect("write the C++ probe");
    let mut cmd = compiler(true).to_command();
    cmd.current_dir(MANIFEST_DIR)
        .args(["-std=c++17", "-Wall", "-Wextra", "-pedantic", "-Werror", "-x", "c++", "-fsyntax-only"])
        .arg(format!("-I{}", Path::new(MANIFEST_DIR).join("include").display()))
        .arg(&src);
    let line = command_line(&cmd);
    let output = cmd.output().unwrap_or_else(|e| panic!("cannot run the C++ compiler ({line}): {e}"));
    assert!(output.status.success(), "layermesh.h does not compile as C++17: {line}\n{}", show(&output));
    let _ = std::fs::remove_file(&src);
}
