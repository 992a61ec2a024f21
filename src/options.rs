//! The error of an options struct's `validate()`: which field is at fault, in the library's own
//! words. Every stage's options type checks its own rules once (`SimplifyOptions::validate`,
//! `ParamOptions::validate`, ...); the front ends only translate the field names: the C ABI to
//! `options->field`, the CLI to its flags, the pipeline to its own options.

use std::fmt;

/// One option value that is not acceptable. The message reads as a sentence once the field's
/// name stands before it: `name(field)`, then `[index]` for an element of a list field, then
/// ` is VALUE` when `value` is set, then `problem`, which continues the sentence (it starts with
/// its own punctuation or a space: `": must be finite and > 0"`, `" needs the injective mode"`).
/// Other fields the problem names are written `{field}`, so that each front end names them its
/// way too.
#[derive(Clone, Debug, PartialEq)]
pub struct OptionError {
    /// The field of the options struct, as the Rust struct names it (`"fold_guard"`).
    pub field: &'static str,
    /// The element at fault, for a list field (`locked_edges[3]`).
    pub index: Option<usize>,
    /// The value at fault, as written in the message (`"-1"`, `"(1, 3)"`), or None when the
    /// problem is not one value (a missing field, a combination of fields).
    pub value: Option<String>,
    /// What is wrong, continuing the sentence; `{other}` names another field.
    pub problem: String,
}

impl OptionError {
    /// `field` is `value`: `problem`, e.g. `value(..., "-1", ": must be finite and > 0")`.
    pub(crate) fn value(field: &'static str, value: impl fmt::Display, problem: impl Into<String>) -> Self {
        OptionError { field, index: None, value: Some(value.to_string()), problem: problem.into() }
    }

    /// `field`[`index`] is `value` `problem`.
    pub(crate) fn element(
        field: &'static str,
        index: usize,
        value: impl fmt::Display,
        problem: impl Into<String>,
    ) -> Self {
        OptionError { field, index: Some(index), value: Some(value.to_string()), problem: problem.into() }
    }

    /// `field` `problem`, about no one value (`" needs the injective mode"`).
    pub(crate) fn field(field: &'static str, problem: impl Into<String>) -> Self {
        OptionError { field, index: None, value: None, problem: problem.into() }
    }

    /// The message with every field named by `name` (the field itself and every `{other}` in
    /// the problem).
    pub fn render(&self, name: &dyn Fn(&str) -> String) -> String {
        let mut s = name(self.field);
        if let Some(i) = self.index {
            s.push_str(&format!("[{i}]"));
        }
        if let Some(v) = &self.value {
            s.push_str(" is ");
            s.push_str(v);
        }
        s.push_str(&self.problem_with(name));
        s
    }

    /// The problem alone, its `{other}` fields named by `name`.
    pub fn problem_with(&self, name: &dyn Fn(&str) -> String) -> String {
        let mut out = String::with_capacity(self.problem.len());
        let mut rest = self.problem.as_str();
        while let Some(open) = rest.find('{') {
            let Some(len) = rest[open..].find('}') else { break };
            out.push_str(&rest[..open]);
            out.push_str(&name(&rest[open + 1..open + len]));
            rest = &rest[open + len + 1..];
        }
        out.push_str(rest);
        out
    }
}

impl fmt::Display for OptionError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.render(&|n| n.to_string()))
    }
}

impl std::error::Error for OptionError {}

/// Ok when `v` is None or finite and > 0; else the error for `field`.
pub(crate) fn positive(field: &'static str, v: Option<f64>) -> Result<(), OptionError> {
    match v {
        Some(x) if !(x.is_finite() && x > 0.0) => {
            Err(OptionError::value(field, x, ": must be finite and > 0"))
        }
        _ => Ok(()),
    }
}

/// Ok when `v` is None or finite and >= 0; else the error for `field`.
pub(crate) fn non_negative(field: &'static str, v: Option<f64>) -> Result<(), OptionError> {
    match v {
        Some(x) if !(x.is_finite() && x >= 0.0) => {
            Err(OptionError::value(field, x, ": must be finite and >= 0"))
        }
        _ => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn render_names_the_field_and_the_fields_it_mentions() {
        let e = OptionError::field("target_triangles", " is not set, nor {max_error}");
        assert_eq!(e.to_string(), "target_triangles is not set, nor max_error");
        let c = e.render(&|n| format!("options->{n}"));
        assert_eq!(c, "options->target_triangles is not set, nor options->max_error");
        let e = OptionError::element("locked_edges", 3, "(1, 3)", ": not an edge");
        assert_eq!(e.to_string(), "locked_edges[3] is (1, 3): not an edge");
        assert_eq!(
            positive("fold_guard", Some(-1.0)).unwrap_err().to_string(),
            "fold_guard is -1: must be finite and > 0"
        );
        assert_eq!(positive("fold_guard", Some(f64::NAN)).unwrap_err().value.as_deref(), Some("NaN"));
        assert!(positive("fold_guard", None).is_ok() && non_negative("max_error", Some(0.0)).is_ok());
        assert!(non_negative("max_error", Some(-0.5)).is_err());
    }
}
