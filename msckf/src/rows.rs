//! The one bad-row policy of every CSV reader of the crate (EuRoC `imu0/data.csv`,
//! `camN/data.csv` and ground truth, TUM trajectories), on the `csv` crate.
//!
//! A row that cannot be used (too few columns, a field that is not a number, a stamp not after
//! the previous one) is, by [`BadRowPolicy::Skip`], recorded as a [`BadRow`] naming the file,
//! the line and the reason, and skipped; by [`BadRowPolicy::Strict`] the first one is an error.
//! The tools print skipped rows on stderr and stop with exit code 2 under `--strict`.

use std::path::Path;
use thiserror::Error;

/// What a CSV reader does with a row it cannot use.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
#[non_exhaustive]
pub enum BadRowPolicy {
    /// Record the row as a [`BadRow`] and go on (the tools' default).
    #[default]
    Skip,
    /// The first bad row is an error (the tools' `--strict`; the plain loaders).
    Strict,
}

/// A row that could not be used.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("{file}:{line}: {reason}")]
pub struct BadRow {
    /// The file.
    pub file: String,
    /// 1-based line number.
    pub line: u64,
    /// What is wrong.
    pub reason: String,
}

/// How the fields of a row are separated.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum Separator {
    /// Commas (EuRoC).
    Comma,
    /// Spaces, tabs or commas, runs counting once (TUM).
    Whitespace,
}

/// Why a CSV file could not be read.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum ReadError {
    /// The file could not be opened or read.
    #[error("{0}")]
    Io(#[from] std::io::Error),
    /// A bad row under [`BadRowPolicy::Strict`].
    #[error(transparent)]
    Bad(BadRow),
}

/// Calls `row(fields)` for every data row of `path` (`#` comment or header lines and blank
/// lines skipped, fields trimmed, a UTF-8 BOM ignored); a row whose `row` returns `Err(reason)`
/// is handled by `policy`: pushed onto `skipped`, or returned as the error. The crate's readers
/// use it, and its tools for their own CSV inputs.
///
/// # Errors
/// As [`for_each_row_of`], and [`ReadError::Io`] when the file cannot be opened.
pub fn for_each_row(
    path: &Path,
    separator: Separator,
    policy: BadRowPolicy,
    skipped: &mut Vec<BadRow>,
    row: impl FnMut(&[&str]) -> Result<(), String>,
) -> Result<(), ReadError> {
    let source = std::fs::File::open(path).map_err(ReadError::Io)?;
    for_each_row_of(
        source,
        &path.display().to_string(),
        separator,
        policy,
        skipped,
        row,
    )
}

/// [`for_each_row`] of any reader, `file` naming it in [`BadRow`]s.
///
/// # Errors
/// [`ReadError::Io`] when reading fails, [`ReadError::Bad`] for the first bad row under
/// [`BadRowPolicy::Strict`].
pub fn for_each_row_of(
    source: impl std::io::Read,
    file: &str,
    separator: Separator,
    policy: BadRowPolicy,
    skipped: &mut Vec<BadRow>,
    mut row: impl FnMut(&[&str]) -> Result<(), String>,
) -> Result<(), ReadError> {
    let file = file.to_string();
    let mut reader = csv::ReaderBuilder::new()
        .has_headers(false)
        .flexible(true)
        .comment(Some(b'#'))
        .trim(csv::Trim::All)
        .delimiter(match separator {
            Separator::Comma => b',',
            Separator::Whitespace => b' ',
        })
        .from_reader(source);
    let mut record = csv::StringRecord::new();
    loop {
        let line_before = reader.position().line();
        let result = reader.read_record(&mut record);
        let line = record.position().map_or(line_before, |p| p.line());
        let reason = match result {
            Ok(false) => return Ok(()),
            Ok(true) => {
                let mut fields: Vec<&str> = Vec::with_capacity(record.len());
                match separator {
                    Separator::Comma => fields.extend(record.iter()),
                    Separator::Whitespace => fields.extend(
                        record
                            .iter()
                            .flat_map(|f| f.split(|c: char| c.is_whitespace() || c == ','))
                            .filter(|f| !f.is_empty()),
                    ),
                }
                if let Some(first) = fields.first_mut() {
                    *first = first.trim_start_matches('\u{feff}');
                }
                if fields.iter().all(|f| f.is_empty()) {
                    continue;
                }
                match row(&fields) {
                    Ok(()) => continue,
                    Err(reason) => reason,
                }
            }
            Err(e) => match e.into_kind() {
                csv::ErrorKind::Io(io) => return Err(ReadError::Io(io)),
                csv::ErrorKind::Utf8 { err, .. } => format!("not UTF-8: {err}"),
                other => format!("{other:?}"),
            },
        };
        let bad = BadRow {
            file: file.clone(),
            line,
            reason,
        };
        match policy {
            BadRowPolicy::Skip => skipped.push(bad),
            BadRowPolicy::Strict => return Err(ReadError::Bad(bad)),
        }
    }
}

/// The first `N` fields as finite numbers, a bad one named by its column in the error.
///
/// # Errors
/// The reason, for fewer than `N` fields or a field that is not a finite number.
pub fn numbers<const N: usize>(fields: &[&str]) -> Result<[f64; N], String> {
    if fields.len() < N {
        return Err(format!("expected {N} columns, got {}", fields.len()));
    }
    let mut out = [0.0; N];
    for (k, (slot, f)) in out.iter_mut().zip(fields).enumerate() {
        *slot = f
            .parse::<f64>()
            .map_err(|e| format!("column {}: `{f}` is not a number: {e}", k + 1))?;
        if !slot.is_finite() {
            return Err(format!("column {}: `{f}` is not finite", k + 1));
        }
    }
    Ok(out)
}

/// A stamp in whole nanoseconds, strictly after `last` when given.
///
/// # Errors
/// The reason, for a field that is not a whole number or a stamp not after `last`.
pub fn stamp_ns(field: &str, last: Option<u64>) -> Result<u64, String> {
    let t: u64 = field
        .parse()
        .map_err(|e| format!("stamp `{field}` is not a whole number of ns: {e}"))?;
    match last {
        Some(prev) if t <= prev => Err(format!("stamp {t} ns is not after the previous {prev} ns")),
        _ => Ok(t),
    }
}
