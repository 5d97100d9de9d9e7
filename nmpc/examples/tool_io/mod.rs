//! What the crate's tools (`ocp_solve`, `track`) share: stdout that survives `| head`, and the
//! one bad-row policy of their CSV readers.

use std::io::{ErrorKind, Write};
use std::path::Path;

/// Writes one line to stdout. A closed pipe (`| head`) ends the tool quietly with exit 0; any
/// other write error ends it with a message and exit 1.
pub fn emit(args: std::fmt::Arguments<'_>) {
    let mut out = std::io::stdout().lock();
    let written = out
        .write_fmt(args)
        .and_then(|()| out.write_all(b"\n"))
        .and_then(|()| out.flush());
    if let Err(e) = written {
        if e.kind() == ErrorKind::BrokenPipe {
            std::process::exit(0);
        }
        eprintln!("error: writing to stdout: {e}");
        std::process::exit(1);
    }
}

/// `println!` for the tools: [`emit`].
macro_rules! outln {
    ($($arg:tt)*) => {
        $crate::tool_io::emit(format_args!($($arg)*))
    };
}
pub(crate) use outln;

/// A CSV file that could not be used (with `--strict`, its first bad row).
#[derive(Debug)]
pub struct CsvError(pub String);

impl std::fmt::Display for CsvError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

/// Reads a CSV of numbers with the tools' bad-row policy: blank lines and `#` comments are
/// skipped, a first row that is not numeric is the header, and a bad row (a field that is not a
/// finite number, or a row whose width differs from the first data row's or is not one of
/// `widths`) is reported on stderr with its file, line number and reason, and skipped. With
/// `strict` the first bad row is an error instead (the tools exit with 2).
///
/// Returns the rows and the number of rows skipped.
pub fn read_numeric_csv(
    path: &Path,
    widths: &[usize],
    strict: bool,
) -> Result<(Vec<Vec<f64>>, usize), CsvError> {
    let file = path.display();
    let mut reader = csv::ReaderBuilder::new()
        .has_headers(false)
        .flexible(true)
        .comment(Some(b'#'))
        .trim(csv::Trim::All)
        .from_path(path)
        .map_err(|e| CsvError(format!("{file}: {e}")))?;
    let mut rows: Vec<Vec<f64>> = Vec::new();
    let mut skipped = 0;
    let mut seen_any = false;
    for record in reader.records() {
        let record = match record {
            Ok(r) => r,
            Err(e) => {
                let line = e.position().map_or(0, |p| p.line());
                bad_row(&file, line, &e.to_string(), strict)?;
                skipped += 1;
                continue;
            }
        };
        let line = record.position().map_or(0, |p| p.line());
        if record.iter().all(str::is_empty) {
            continue;
        }
        let parsed: Result<Vec<f64>, String> = record
            .iter()
            .enumerate()
            .map(|(i, f)| match f.parse::<f64>() {
                Ok(v) if v.is_finite() => Ok(v),
                Ok(_) => Err(format!("field {} ({f:?}) is not finite", i + 1)),
                Err(_) => Err(format!("field {} ({f:?}) is not a number", i + 1)),
            })
            .collect();
        let first = !seen_any;
        seen_any = true;
        let reason = match parsed {
            Ok(v) => {
                let expected = rows.first().map(Vec::len);
                match expected {
                    Some(w) if v.len() != w => {
                        format!("{} fields, expected {w} like the first row", v.len())
                    }
                    None if !widths.contains(&v.len()) => {
                        format!("{} fields, expected {}", v.len(), one_of(widths))
                    }
                    _ => {
                        rows.push(v);
                        continue;
                    }
                }
            }
            // A first row of names (no field a number) is the header.
            Err(_) if first && record.iter().all(|f| f.parse::<f64>().is_err()) => continue,
            Err(reason) => reason,
        };
        bad_row(&file, line, &reason, strict)?;
        skipped += 1;
    }
    if rows.is_empty() {
        return Err(CsvError(format!(
            "{file}: no usable rows of {} numbers",
            one_of(widths)
        )));
    }
    Ok((rows, skipped))
}

fn one_of(widths: &[usize]) -> String {
    let w: Vec<String> = widths.iter().map(usize::to_string).collect();
    w.join(" or ")
}

fn bad_row(
    file: &std::path::Display<'_>,
    line: u64,
    reason: &str,
    strict: bool,
) -> Result<(), CsvError> {
    if strict {
        return Err(CsvError(format!("{file}:{line}: {reason} (--strict)")));
    }
    eprintln!("warning: {file}:{line}: {reason}; row skipped");
    Ok(())
}
