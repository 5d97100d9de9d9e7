//! The example binaries the tool tests run, found next to the test binary.

use std::path::PathBuf;

/// The example `name` built beside this test binary (`target/<profile>/examples/`). Missing: a
/// failure under CI, else `None` after printing one line saying what was skipped.
pub fn tool(name: &str) -> Option<PathBuf> {
    let exe = std::env::current_exe().ok()?;
    let bin = exe
        .parent()?
        .parent()?
        .join("examples")
        .join(format!("{name}{}", std::env::consts::EXE_SUFFIX));
    if !bin.exists() {
        assert!(std::env::var_os("CI").is_none(), "{name} example not built");
        println!("skipped: the {name} example was not built by this test run");
        return None;
    }
    Some(bin)
}
