//! YAML documents through serde, as OpenCV writes them: its `%YAML:1.0` first line is not a YAML
//! directive (YAML spells it `%YAML 1.2`), so directive lines are dropped before parsing.
//! Errors name the field path (`triangulation.max_depth: invalid type: …`).

use serde::de::DeserializeOwned;

/// `text` without its directive lines (`%…`).
fn body(text: &str) -> String {
    text.lines()
        .filter(|l| !l.trim_start().starts_with('%'))
        .collect::<Vec<_>>()
        .join("\n")
}

/// Whether the document is empty or `null` (a file with only comments, say).
fn is_empty(body: &str) -> Result<bool, String> {
    serde_norway::from_str::<serde_norway::Value>(body)
        .map(|v| v.is_null())
        .map_err(|e| e.to_string())
}

/// Deserialises the first document of `text`, directive lines ignored; `None` for an empty
/// document; a syntax or type error as text naming the field path.
pub(crate) fn parse<T: DeserializeOwned>(text: &str) -> Result<Option<T>, String> {
    let body = body(text);
    if is_empty(&body)? {
        return Ok(None);
    }
    let de = serde_norway::Deserializer::from_str(&body);
    serde_path_to_error::deserialize(de).map(Some).map_err(|e| {
        let path = e.path().to_string();
        if path == "." {
            e.into_inner().to_string()
        } else {
            format!("{path}: {}", e.into_inner())
        }
    })
}

/// As [`parse`], an empty document being `T::default()`.
pub(crate) fn parse_or_default<T: DeserializeOwned + Default>(text: &str) -> Result<T, String> {
    parse(text).map(Option::unwrap_or_default)
}

/// Deserialises `value` (a section of a larger document), errors naming the path after
/// `prefix`.
pub(crate) fn from_value<T: DeserializeOwned>(
    value: serde_norway::Value,
    prefix: &str,
) -> Result<T, String> {
    serde_path_to_error::deserialize(value).map_err(|e| {
        let path = e.path().to_string();
        if path == "." {
            format!("{prefix}: {}", e.into_inner())
        } else {
            format!("{prefix}.{path}: {}", e.into_inner())
        }
    })
}

/// [`body`] for the callers that parse sections themselves.
pub(crate) fn value(text: &str) -> Result<serde_norway::Value, String> {
    serde_norway::from_str(&body(text)).map_err(|e| e.to_string())
}
