//! YAML documents as OpenCV writes them: its `%YAML:1.0` first line is not a YAML directive
//! (YAML spells it `%YAML 1.2`), so directive lines are dropped before parsing.

use yaml_rust2::{Yaml, YamlLoader};

/// The documents of `text`, directive lines (`%…`) ignored; a parse error as text.
pub(crate) fn load(text: &str) -> Result<Vec<Yaml>, String> {
    let body: String = text
        .lines()
        .filter(|l| !l.trim_start().starts_with('%'))
        .collect::<Vec<_>>()
        .join("\n");
    YamlLoader::load_from_str(&body).map_err(|e| e.to_string())
}
