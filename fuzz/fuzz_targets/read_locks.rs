//! Lock files of `layermesh simplify` (--lock-edges, --lock-vertices): index lines.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Some((&count, text)) = data.split_first() else { return };
    let Ok(text) = std::str::from_utf8(text) else { return };
    let vertex_count = usize::from(count) * 37;
    for per_line in [Some(1), Some(2), None] {
        if let Ok(lines) = layermesh::simplify::parse_index_lines(text, "fuzz.txt", per_line, vertex_count) {
            for (_, indices) in lines {
                assert!(indices.iter().all(|&i| (i as usize) < vertex_count));
                assert!(per_line.is_none_or(|k| indices.len() == k));
            }
        }
    }
});
