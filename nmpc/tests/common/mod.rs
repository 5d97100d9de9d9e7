//! What the IPOPT fixture tests share.

use serde_json::Value;

/// The `problems` of `tests/fixtures/<name>`, or `None` after saying why (the fixtures ship
/// with the repository, not the package; under CI a missing file is a failure).
pub fn fixtures(name: &str) -> Option<Vec<Value>> {
    let path = format!("{}/tests/fixtures/{name}", env!("CARGO_MANIFEST_DIR"));
    match std::fs::read_to_string(&path) {
        Ok(text) => {
            let v: Value = serde_json::from_str(&text).expect("fixture file is JSON");
            Some(v["problems"].as_array().expect("problems array").clone())
        }
        Err(e) => {
            assert!(
                std::env::var("CI").is_err(),
                "fixture {path} missing under CI: {e}"
            );
            println!(
                "skipped: {path} not found ({e}); it ships with the repository, not the package"
            );
            None
        }
    }
}
