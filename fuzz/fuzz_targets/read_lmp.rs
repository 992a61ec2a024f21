//! .lmp parameterisation reader; a loaded file rebuilds over its own control mesh.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let mut bytes = data.to_vec();
    // Most mutations break the hash; half the inputs get a correct one, so that the fields
    // behind it are reached.
    if bytes.len() > 8 && bytes[8] & 0x80 != 0 {
        let body = bytes.len() - 8;
        let h = bytes[..body]
            .iter()
            .fold(0xcbf2_9ce4_8422_2325u64, |h, &b| (h ^ b as u64).wrapping_mul(0x0000_0100_0000_01b3));
        bytes[8] &= 0x7f;
        bytes[body..].copy_from_slice(&h.to_le_bytes());
    }
    if let Ok(param) = layermesh::param::Param::from_bytes(&bytes, "fuzz.lmp") {
        let rebuilt = param.rebuild(param.control()).expect("a loaded file rebuilds over its own control");
        assert!(rebuilt.iter().all(|p| p.as_vec3().is_finite()));
    }
});
