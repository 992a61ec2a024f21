//! The committed C header must equal a fresh cbindgen run. Regenerate with
//! `LM_UPDATE_HEADER=1 cargo test --test header`.

#[test]
fn header_is_current() {
    let dir = env!("CARGO_MANIFEST_DIR");
    let config = cbindgen::Config::from_file(format!("{dir}/cbindgen.toml")).expect("cbindgen.toml");
    let mut fresh = Vec::new();
    cbindgen::Builder::new()
        .with_crate(dir)
        .with_config(config)
        .generate()
        .expect("cbindgen generates the header")
        .write(&mut fresh);
    let path = format!("{dir}/include/layermesh.h");
    if std::env::var_os("LM_UPDATE_HEADER").is_some() {
        std::fs::write(&path, &fresh).expect("write include/layermesh.h");
        return;
    }
    let committed = std::fs::read(&path).unwrap_or_default();
    assert!(
        committed == fresh,
        "include/layermesh.h is stale: run LM_UPDATE_HEADER=1 cargo test --test header and commit it"
    );
}
