// Forwards the target and host triples so tests/c_abi.rs can drive the cc crate.
fn main() {
    println!("cargo:rustc-env=LM_TARGET={}", std::env::var("TARGET").unwrap_or_default());
    println!("cargo:rustc-env=LM_HOST={}", std::env::var("HOST").unwrap_or_default());
    println!("cargo:rerun-if-changed=build.rs");
}
