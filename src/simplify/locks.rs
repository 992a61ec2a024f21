//! Lock files (`layermesh simplify --lock-edges FILE --lock-vertices FILE`, also `fit --exclude
//! / --fix`): text where `#` starts a comment, blank lines are skipped, and every other line
//! holds whitespace-separated 0-based vertex indices. Errors are `NAME: line N: message`.

/// Splits `text` into its non-blank lines' fields (comments removed) and passes each to `parse`
/// with a function that turns a message into the `NAME: line N: message` error. Returns each
/// parsed line with its 1-based number.
pub fn parse_fields_lines<T>(
    text: &str,
    name: &str,
    mut parse: impl FnMut(&dyn Fn(String) -> String, &[&str]) -> Result<T, String>,
) -> Result<Vec<(usize, T)>, String> {
    let mut lines = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let bad = |message: String| format!("{name}: line {}: {message}", n + 1);
        let fields: Vec<&str> = line.split('#').next().unwrap_or("").split_whitespace().collect();
        if fields.is_empty() {
            continue;
        }
        lines.push((n + 1, parse(&bad, &fields)?));
    }
    Ok(lines)
}

/// Index lines: every non-blank line holds exactly `per_line` (None: any number of) 0-based
/// vertex indices below `vertex_count`. Returns each line's indices with its 1-based number.
pub fn parse_index_lines(
    text: &str,
    name: &str,
    per_line: Option<usize>,
    vertex_count: usize,
) -> Result<Vec<(usize, Vec<u32>)>, String> {
    let what = match per_line {
        Some(1) => "one vertex index",
        _ => "two vertex indices",
    };
    parse_fields_lines(text, name, |bad, fields| {
        if per_line.is_some_and(|k| fields.len() != k) {
            return Err(bad(format!(
                "expected {what}, found {} fields '{}'",
                fields.len(),
                fields.join(" ")
            )));
        }
        fields.iter().map(|f| parse_vertex(f, vertex_count).map_err(bad)).collect()
    })
}

/// A 0-based vertex index below `vertex_count`.
pub fn parse_vertex(field: &str, vertex_count: usize) -> Result<u32, String> {
    let i: u64 =
        field.parse().map_err(|_| format!("'{field}' is not a vertex index (a non-negative integer)"))?;
    if i >= vertex_count as u64 {
        return Err(format!(
            "vertex {i} is out of range: the mesh has {vertex_count} vertices (indices are 0-based)"
        ));
    }
    Ok(i as u32)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn index_lines_name_the_line_and_the_problem() {
        let text = "# edges\n0 1\n\n 2 3 # tail\n";
        assert_eq!(
            parse_index_lines(text, "e.txt", Some(2), 4).unwrap(),
            vec![(2, vec![0, 1]), (4, vec![2, 3])]
        );
        let e = parse_index_lines("0 1\n5 1\n", "e.txt", Some(2), 4).unwrap_err();
        assert_eq!(
            e,
            "e.txt: line 2: vertex 5 is out of range: the mesh has 4 vertices (indices are 0-based)"
        );
        let e = parse_index_lines("0 1 2\n", "e.txt", Some(2), 4).unwrap_err();
        assert!(e.starts_with("e.txt: line 1: expected two vertex indices, found 3"), "{e}");
        assert!(parse_index_lines("-1\n", "v.txt", Some(1), 4).unwrap_err().contains("not a vertex index"));
        assert!(parse_index_lines("18446744073709551616\n", "v.txt", None, 4).is_err());
    }
}
