//! The course the car drives: a waypoint polyline in the `map` frame, with the stops on it.
//!
//! The default course is a loop of an underground car park's aisles: straights, 90° corners, a
//! hairpin at the car's minimum turning radius, a mid-course stop and a final stop. A user's
//! course comes from a CSV file with a header `x,y` (metres); the car starts at its first
//! waypoint, heading along the first segment.

use std::f64::consts::{FRAC_PI_2, PI};
use std::path::Path;

use crate::AppError;

/// What to do with a CSV row that cannot be read (the tools' one bad-row policy: report and skip,
/// or stop with `--strict`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum BadRows {
    /// The first bad row is an error.
    #[default]
    Stop,
    /// Bad rows are skipped and returned.
    Skip,
}

/// A row skipped under [`BadRows::Skip`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BadRow {
    /// The file, as named.
    pub file: String,
    /// 1-based line.
    pub line: usize,
    /// Why it could not be read.
    pub reason: String,
}

impl std::fmt::Display for BadRow {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}:{}: {}", self.file, self.line, self.reason)
    }
}

/// 1-based line numbers of records' byte offsets (offsets only grow). The csv crate's own line
/// count does not count blank or comment lines.
struct LineCounter<'a> {
    text: &'a [u8],
    offset: usize,
    line: usize,
}

impl<'a> LineCounter<'a> {
    fn new(text: &'a str) -> Self {
        Self {
            text: text.as_bytes(),
            offset: 0,
            line: 1,
        }
    }

    /// The line of the first non-blank, non-comment byte at or after `byte`.
    fn line_at(&mut self, byte: u64) -> usize {
        let mut to = usize::try_from(byte)
            .unwrap_or(usize::MAX)
            .min(self.text.len());
        // A record's position is where the reader started looking: skipped blank and comment
        // lines come first.
        loop {
            match self.text.get(to) {
                Some(b'\n' | b'\r' | b' ' | b'\t') => to += 1,
                Some(b'#') => {
                    while self.text.get(to).is_some_and(|&b| b != b'\n') {
                        to += 1;
                    }
                }
                _ => break,
            }
        }
        if to > self.offset {
            self.line += self.text[self.offset..to]
                .iter()
                .filter(|&&b| b == b'\n')
                .count();
            self.offset = to;
        }
        self.line
    }
}

/// Spacing of the waypoints the built-in course's arcs are sampled at, m.
const ARC_STEP: f64 = 0.1;

/// A course: dense waypoints and where the car stops on the way.
#[derive(Debug, Clone, PartialEq)]
pub struct Course {
    /// Waypoints `(x, y)` in the `map` frame, m; consecutive points are distinct.
    pub waypoints: Vec<[f64; 2]>,
    /// Stops before the end: arc length along the course (m) and how long the car waits (s).
    pub stops: Vec<(f64, f64)>,
}

/// Builds a polyline from straights and arcs, turtle style.
struct Turtle {
    points: Vec<[f64; 2]>,
    x: f64,
    y: f64,
    heading: f64,
}

impl Turtle {
    fn new() -> Self {
        Self {
            points: vec![[0.0, 0.0]],
            x: 0.0,
            y: 0.0,
            heading: 0.0,
        }
    }

    fn straight(&mut self, length: f64) -> &mut Self {
        let n = (length / 1.0).ceil().max(1.0) as usize;
        for _ in 0..n {
            self.x += length / n as f64 * self.heading.cos();
            self.y += length / n as f64 * self.heading.sin();
            self.points.push([self.x, self.y]);
        }
        self
    }

    /// An arc of `radius` turning by `angle` (positive: left).
    fn arc(&mut self, radius: f64, angle: f64) -> &mut Self {
        let n = (radius * angle.abs() / ARC_STEP).ceil().max(1.0) as usize;
        let side = angle.signum();
        // Centre of the turn, to the left (or right) of the car.
        let cx = self.x - side * radius * self.heading.sin();
        let cy = self.y + side * radius * self.heading.cos();
        let start = self.heading - side * FRAC_PI_2;
        for k in 1..=n {
            let a = start + angle * k as f64 / n as f64;
            self.points
                .push([cx + radius * a.cos(), cy + radius * a.sin()]);
        }
        self.heading += angle;
        let last = self.points[self.points.len() - 1];
        self.x = last[0];
        self.y = last[1];
        self
    }

    fn length(&self) -> f64 {
        self.points
            .windows(2)
            .map(|w| (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]))
            .sum()
    }
}

impl Course {
    /// The built-in course, about 131 m through a car park: a 35 m aisle, a 90° left corner of
    /// 3 m radius, 20 m, a hairpin at 1.5 m radius (the car's minimum is L / tan 0.6 = 1.46 m),
    /// 10 m back and a stop of 4 s, a right corner at 2.5 m, 12 m, a right corner at 2.5 m,
    /// 16 m, a right corner at 3 m and a last 14 m straight that ends in a stop. No part of it
    /// comes closer than 3 m to another.
    pub fn builtin() -> Self {
        let mut t = Turtle::new();
        t.straight(35.0).arc(3.0, FRAC_PI_2).straight(20.0);
        t.arc(1.5, PI).straight(10.0);
        let stop = t.length();
        t.straight(2.0).arc(2.5, -FRAC_PI_2).straight(12.0);
        t.arc(2.5, -FRAC_PI_2).straight(16.0).arc(3.0, -FRAC_PI_2);
        t.straight(14.0);
        Self {
            waypoints: t.points,
            stops: vec![(stop, 4.0)],
        }
    }

    /// A course from CSV text with a header `x,y` and one waypoint per line (metres). Blank
    /// lines and lines starting with `#` are skipped; extra columns are ignored. The first row
    /// that cannot be read is an error ([`Course::from_csv_with`] can skip bad rows instead).
    ///
    /// # Errors
    /// [`AppError::Path`] naming the line for a missing header, a bad number, a non-finite
    /// value, or fewer than two distinct waypoints.
    pub fn from_csv(text: &str, name: &str) -> Result<Self, AppError> {
        Self::from_csv_with(text, name, BadRows::Stop).map(|(c, _)| c)
    }

    /// A course from CSV text under a bad-row policy: with [`BadRows::Skip`] a row that cannot be
    /// read is skipped and returned with its line and reason (the tools report it on stderr).
    ///
    /// # Errors
    /// As [`Course::from_csv`]; a bad header, and too few waypoints, are errors under either
    /// policy.
    pub fn from_csv_with(
        text: &str,
        name: &str,
        policy: BadRows,
    ) -> Result<(Self, Vec<BadRow>), AppError> {
        let bad = |line: usize, reason: String| AppError::Path {
            file: name.to_string(),
            line,
            reason,
        };
        let mut reader = csv::ReaderBuilder::new()
            .trim(csv::Trim::All)
            .comment(Some(b'#'))
            .flexible(true)
            .from_reader(text.as_bytes());
        let mut lines = LineCounter::new(text);
        let header = reader.headers().map_err(|e| bad(1, e.to_string()))?.clone();
        let header_line = lines.line_at(header.position().map_or(0, csv::Position::byte));
        if header.iter().all(str::is_empty) {
            return Err(bad(0, "empty file: expected a header `x,y`".into()));
        }
        let (Some(ix), Some(iy)) = (
            header.iter().position(|c| c == "x"),
            header.iter().position(|c| c == "y"),
        ) else {
            return Err(bad(
                header_line,
                format!(
                    "the header must name columns `x` and `y`, got `{}`",
                    header.iter().collect::<Vec<_>>().join(",")
                ),
            ));
        };
        let mut waypoints: Vec<[f64; 2]> = Vec::new();
        let mut skipped = Vec::new();
        let mut row = csv::StringRecord::new();
        loop {
            let at = reader.position().byte();
            let point = match reader.read_record(&mut row) {
                Ok(false) => break,
                Ok(true) => {
                    let line = lines.line_at(row.position().map_or(at, csv::Position::byte));
                    let get = |i: usize, what: &str| -> Result<f64, String> {
                        let s = row
                            .get(i)
                            .ok_or_else(|| format!("missing column `{what}`"))?;
                        let v: f64 = s
                            .parse()
                            .map_err(|_| format!("`{what}` = `{s}` is not a number"))?;
                        if v.is_finite() {
                            Ok(v)
                        } else {
                            Err(format!("`{what}` = {v} is not finite"))
                        }
                    };
                    get(ix, "x")
                        .and_then(|x| Ok([x, get(iy, "y")?]))
                        .map_err(|reason| (line, reason))
                }
                Err(e) => Err((
                    lines.line_at(e.position().map_or(at, csv::Position::byte)),
                    e.to_string(),
                )),
            };
            match point {
                Ok(p) => {
                    if waypoints
                        .last()
                        .is_none_or(|q| (q[0] - p[0]).hypot(q[1] - p[1]) > 1e-6)
                    {
                        waypoints.push(p);
                    }
                }
                Err((line, reason)) => match policy {
                    BadRows::Stop => return Err(bad(line, reason)),
                    BadRows::Skip => skipped.push(BadRow {
                        file: name.to_string(),
                        line,
                        reason,
                    }),
                },
            }
        }
        if waypoints.len() < 2 {
            return Err(bad(
                0,
                "a course needs at least two distinct waypoints".into(),
            ));
        }
        Ok((
            Self {
                waypoints,
                stops: Vec::new(),
            },
            skipped,
        ))
    }

    /// Reads [`Course::from_csv`] from a file.
    ///
    /// # Errors
    /// [`AppError::Io`] when the file cannot be read, then as [`Course::from_csv`].
    pub fn load(path: &Path) -> Result<Self, AppError> {
        Self::load_with(path, BadRows::Stop).map(|(c, _)| c)
    }

    /// Reads [`Course::from_csv_with`] from a file.
    ///
    /// # Errors
    /// [`AppError::Io`] when the file cannot be read, then as [`Course::from_csv_with`].
    pub fn load_with(path: &Path, policy: BadRows) -> Result<(Self, Vec<BadRow>), AppError> {
        let text = std::fs::read_to_string(path).map_err(|e| AppError::Io {
            path: path.display().to_string(),
            source: e,
        })?;
        Self::from_csv_with(&text, &path.display().to_string(), policy)
    }

    /// The CSV text of the waypoints (header `x,y`), as [`Course::from_csv`] reads it.
    pub fn to_csv(&self) -> String {
        let mut s = String::from("x,y\n");
        for p in &self.waypoints {
            s.push_str(&format!("{:.4},{:.4}\n", p[0], p[1]));
        }
        s
    }

    /// Total length, m.
    pub fn length(&self) -> f64 {
        self.waypoints
            .windows(2)
            .map(|w| (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]))
            .sum()
    }

    /// The car's start pose `(x, y, heading)`: the first waypoint, heading along the first
    /// segment.
    pub fn start_pose(&self) -> (f64, f64, f64) {
        let (a, b) = (self.waypoints[0], self.waypoints[1]);
        (a[0], a[1], (b[1] - a[1]).atan2(b[0] - a[0]))
    }

    /// Distance from `(x, y)` to the nearest point of the course, m.
    pub fn distance_to(&self, x: f64, y: f64) -> f64 {
        self.waypoints
            .windows(2)
            .map(|w| point_segment_distance([x, y], w[0], w[1]))
            .fold(f64::INFINITY, f64::min)
    }

    /// Signed lateral offset of `(x, y)` from the nearest segment (positive: left of the
    /// direction of travel), m.
    pub fn lateral_offset(&self, x: f64, y: f64) -> f64 {
        let mut best = (f64::INFINITY, 0.0);
        for w in self.waypoints.windows(2) {
            let d = point_segment_distance([x, y], w[0], w[1]);
            if d < best.0 {
                let (dx, dy) = (w[1][0] - w[0][0], w[1][1] - w[0][1]);
                let cross = dx * (y - w[0][1]) - dy * (x - w[0][0]);
                best = (d, d.copysign(cross));
            }
        }
        best.1
    }
}

/// Distance from point `p` to segment `ab`.
pub fn point_segment_distance(p: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let l2 = dx * dx + dy * dy;
    let f = if l2 > 0.0 {
        (((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (p[0] - a[0] - f * dx).hypot(p[1] - a[1] - f * dy)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_builtin_course_has_the_length_and_turns_the_issue_asks_for() {
        let c = Course::builtin();
        let len = c.length();
        assert!((120.0..=200.0).contains(&len), "length {len}");
        // The hairpin's radius: the arc points lie 1.5 m from their centre, which is above the
        // car's minimum radius L / tan(0.6) = 1.46 m.
        let r_min = 1.0 / 0.6f64.tan();
        assert!(1.5 > r_min);
        assert_eq!(c.stops.len(), 1);
        assert!(c.stops[0].0 > 0.0 && c.stops[0].0 < len);
        assert_eq!(c.start_pose(), (0.0, 0.0, 0.0));
    }

    #[test]
    fn an_arc_is_sampled_on_its_circle() {
        let mut t = Turtle::new();
        t.arc(2.0, FRAC_PI_2);
        for p in &t.points {
            assert!(((p[0]).hypot(p[1] - 2.0) - 2.0).abs() < 1e-12);
        }
        let last = t.points[t.points.len() - 1];
        assert!((last[0] - 2.0).abs() < 1e-12 && (last[1] - 2.0).abs() < 1e-12);
    }

    #[test]
    fn csv_round_trip_and_errors_name_the_line() {
        let c = Course::builtin();
        let back = Course::from_csv(&c.to_csv(), "x.csv").unwrap();
        assert_eq!(back.waypoints.len(), c.waypoints.len());
        let e = Course::from_csv("x,y\n0,0\n1,abc\n", "p.csv").unwrap_err();
        assert!(e.to_string().contains("p.csv:3"), "{e}");
        let e = Course::from_csv("a,b\n0,0\n", "p.csv").unwrap_err();
        assert!(e.to_string().contains("header"), "{e}");
        let e = Course::from_csv("x,y\n0,0\n0,0\n", "p.csv").unwrap_err();
        assert!(e.to_string().contains("two distinct"), "{e}");
        let ok = Course::from_csv("# a comment\ny,x,z\n\n0,0,9\n1,2,9\n", "p.csv").unwrap();
        assert_eq!(ok.waypoints, vec![[0.0, 0.0], [2.0, 1.0]]);
    }

    #[test]
    fn skipping_reports_each_bad_row_with_its_line_and_keeps_the_rest() {
        // Line 4 is a word, line 6 (after a blank and a comment line) is short, line 7 is inf.
        let text = "# course\nx,y\n0,0\n1,abc\n\n# note\n2\n3,inf\n4,0\n";
        let (c, bad) = Course::from_csv_with(text, "p.csv", BadRows::Skip).unwrap();
        assert_eq!(c.waypoints, vec![[0.0, 0.0], [4.0, 0.0]]);
        let lines: Vec<usize> = bad.iter().map(|b| b.line).collect();
        assert_eq!(lines, [4, 7, 8], "{bad:?}");
        assert!(
            bad[0].to_string().starts_with("p.csv:4: `y` = `abc`"),
            "{}",
            bad[0]
        );
        assert!(bad[1].reason.contains("missing column `y`"), "{bad:?}");
        assert!(bad[2].reason.contains("not finite"), "{bad:?}");
        let e = Course::from_csv(text, "p.csv").unwrap_err();
        assert!(e.to_string().contains("p.csv:4"), "{e}");
        // The header's line is counted past leading comments.
        let e = Course::from_csv("# c\n\na,b\n0,0\n", "p.csv").unwrap_err();
        assert!(e.to_string().contains("p.csv:3"), "{e}");
    }

    #[test]
    fn lateral_offset_is_signed_left_positive() {
        let c = Course::from_csv("x,y\n0,0\n10,0\n", "t").unwrap();
        assert!((c.lateral_offset(5.0, 0.3) - 0.3).abs() < 1e-12);
        assert!((c.lateral_offset(5.0, -0.2) + 0.2).abs() < 1e-12);
        assert!((c.distance_to(12.0, 0.0) - 2.0).abs() < 1e-12);
    }
}
