//! What every msckf tool shares, written once: the bad-row policy of the CSV inputs (each
//! skipped row reported on stderr with its file, line and reason; `--strict` stops at the
//! first with exit code 2) and a quiet exit 0 when stdout is closed early (`| head`).

#![allow(dead_code)] // each tool uses a part

use msckf::eval::{EvalError, Format, Trajectory};
use msckf::{BadRow, BadRowPolicy, FrontEndConfig, MsckfConfig, VioConfig};
use std::io::{self, Write};
use std::path::Path;
use std::process::ExitCode;

/// How a tool fails.
#[derive(Debug)]
pub enum Failure {
    /// Any error: message, exit code 1.
    Error(String),
    /// A bad input row under `--strict`: message, exit code 2.
    BadRow(String),
    /// stdout was closed by its reader (`| head`): exit code 0, nothing printed.
    PipeClosed,
}

impl From<String> for Failure {
    fn from(e: String) -> Self {
        Self::Error(e)
    }
}

impl From<&str> for Failure {
    fn from(e: &str) -> Self {
        Self::Error(e.to_string())
    }
}

impl From<io::Error> for Failure {
    /// A broken pipe is a closed reader, anything else an error.
    fn from(e: io::Error) -> Self {
        if e.kind() == io::ErrorKind::BrokenPipe {
            Self::PipeClosed
        } else {
            Self::Error(format!("cannot write the output: {e}"))
        }
    }
}

/// Writes one line to stderr. A closed stderr is ignored (a message cannot be given to no
/// one), where `eprintln!` would panic, e.g. under `tool 2>&1 | head`.
pub fn say(line: &str) {
    let _ = writeln!(io::stderr(), "{line}");
}

/// The policy of `--strict`.
pub fn policy(strict: bool) -> BadRowPolicy {
    if strict {
        BadRowPolicy::Strict
    } else {
        BadRowPolicy::Skip
    }
}

/// Reports the skipped rows on stderr, one line each.
pub fn report_skipped(tool: &str, rows: &[BadRow]) {
    for r in rows {
        say(&format!("{tool}: warning: {r}; row skipped"));
    }
}

/// The exit of `tool` after `result`: 0, 1 (error), 2 (bad row under `--strict`), or 0 quietly
/// when stdout was closed.
pub fn finish(tool: &str, result: Result<(), Failure>) -> ExitCode {
    match result {
        Ok(()) | Err(Failure::PipeClosed) => ExitCode::SUCCESS,
        Err(Failure::Error(e)) => {
            say(&format!("{tool}: {e}"));
            ExitCode::FAILURE
        }
        Err(Failure::BadRow(e)) => {
            say(&format!("{tool}: {e} (--strict)"));
            ExitCode::from(2)
        }
    }
}

/// Buffered stdout; write with `writeln!(out, …)?` and end with `out.flush()?` so a closed
/// pipe becomes [`Failure::PipeClosed`] instead of a panic.
pub fn stdout() -> io::BufWriter<io::StdoutLock<'static>> {
    io::BufWriter::new(io::stdout().lock())
}

/// Flushes `out`, a closed pipe being [`Failure::PipeClosed`].
pub fn flush(out: &mut impl Write) -> Result<(), Failure> {
    out.flush().map_err(Failure::from)
}

/// `(median, p99)` of a sample of durations in seconds, in milliseconds (NaN for none).
pub fn stats_ms(v: &mut [f64]) -> (f64, f64) {
    if v.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    v.sort_by(f64::total_cmp);
    let at = |q: f64| v[((v.len() - 1) as f64 * q).round() as usize] * 1e3;
    (at(0.5), at(0.99))
}

/// A trajectory file (TUM, or EuRoC ground truth `.csv`) under the bad-row policy: skipped rows
/// reported on stderr as `tool`'s, a bad row under `--strict` as `FILE:LINE: reason`.
pub fn load_trajectory(tool: &str, path: &Path, strict: bool) -> Result<Trajectory, Failure> {
    match Trajectory::load(path, Format::from_path(path), policy(strict)) {
        Ok((t, skipped)) => {
            report_skipped(tool, &skipped);
            Ok(t)
        }
        Err(EvalError::Parse { line, reason }) => Err(Failure::BadRow(format!(
            "{}:{line}: {reason}",
            path.display()
        ))),
        // Names its file already.
        Err(e @ EvalError::Io { .. }) => Err(Failure::Error(e.to_string())),
        Err(e) => Err(Failure::Error(format!("{}: {e}", path.display()))),
    }
}

/// The front-end and filter configuration of a `--config` YAML file (`frontend:` and `filter:`
/// sections), or the defaults without one.
pub fn vio_config(path: Option<&Path>) -> Result<(FrontEndConfig, MsckfConfig), String> {
    let Some(path) = path else {
        return Ok((FrontEndConfig::default(), MsckfConfig::default()));
    };
    let text = std::fs::read_to_string(path)
        .map_err(|e| format!("cannot read {}: {e}", path.display()))?;
    let cfg = VioConfig::from_yaml_str(&text).map_err(|e| format!("{}: {e}", path.display()))?;
    Ok((cfg.frontend, cfg.filter))
}
