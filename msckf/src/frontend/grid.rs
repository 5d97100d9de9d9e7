//! Grid-based feature selection: spread new corners over the image as the S-MSCKF front end
//! does — the best corners per grid cell, a minimum distance to every other feature, and the
//! features already being tracked kept and counted.

use crate::error::ImageError;
use crate::frontend::fast::{Corner, Region};

/// Parameters of the selection.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Serialize, serde::Deserialize),
    serde(default, deny_unknown_fields)
)]
pub struct GridConfig {
    /// Grid rows (cells along `v`).
    pub rows: u32,
    /// Grid columns (cells along `u`).
    pub cols: u32,
    /// Features a cell may hold, tracked ones included (msckf_vio's `grid_max_feature_num`).
    pub per_cell: u32,
    /// A new feature must be at least this far, in pixels along `u` or `v`
    /// (Chebyshev distance), from every tracked and every newly selected feature.
    pub min_distance: u32,
}

impl Default for GridConfig {
    /// 6 × 8 cells of 4 features (at most 192, the ~200 features of the S-MSCKF front end) and
    /// 10 px between features.
    fn default() -> Self {
        Self {
            rows: 6,
            cols: 8,
            per_cell: 4,
            min_distance: 10,
        }
    }
}

/// Selects corners on a grid; buffers are allocated by [`GridSelector::new`] and reused.
#[derive(Debug, Clone)]
pub struct GridSelector {
    config: GridConfig,
    width: u32,
    height: u32,
    /// 1 where a new feature would be too close to an existing one.
    occupied: Vec<u8>,
    /// New corners each cell may still take.
    room: Vec<u32>,
    sorted: Vec<Corner>,
    selected: Vec<Corner>,
    max_candidates: usize,
}

impl GridSelector {
    /// A selector for `width × height` images that accepts up to `max_candidates` corners per
    /// call (a [`crate::FastDetector`] of the same size never returns more than
    /// `(width − 6)(height − 6)`).
    ///
    /// # Errors
    /// [`ImageError::InvalidSize`] for a zero image size, [`ImageError::InvalidGrid`] for zero
    /// rows, columns or features per cell, or more cells than pixels,
    /// [`ImageError::TooManyCandidates`] for `max_candidates` above the pixel count.
    pub fn new(
        width: u32,
        height: u32,
        config: GridConfig,
        max_candidates: usize,
    ) -> Result<Self, ImageError> {
        if width == 0 || height == 0 {
            return Err(ImageError::InvalidSize {
                width,
                height,
                reason: "the image must have at least one pixel",
            });
        }
        if config.rows == 0
            || config.cols == 0
            || config.per_cell == 0
            || config.rows > height
            || config.cols > width
        {
            return Err(ImageError::InvalidGrid {
                rows: config.rows,
                cols: config.cols,
                per_cell: config.per_cell,
            });
        }
        // A detector reports each pixel at most once.
        let pixels = width as usize * height as usize;
        if max_candidates > pixels {
            return Err(ImageError::TooManyCandidates {
                got: max_candidates,
                capacity: pixels,
            });
        }
        let cells = config.rows as usize * config.cols as usize;
        Ok(Self {
            config,
            width,
            height,
            occupied: vec![0; width as usize * height as usize],
            room: vec![0; cells],
            sorted: Vec::with_capacity(max_candidates),
            selected: Vec::with_capacity(max_candidates.min(cells * config.per_cell as usize)),
            max_candidates,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &GridConfig {
        &self.config
    }

    /// Grid cell index (`row · cols + col`) of a pixel inside the image.
    pub fn cell_of(&self, x: u32, y: u32) -> usize {
        cell_index(&self.config, self.width, self.height, x, y)
    }

    /// New features from `candidates`, given the positions `(u, v)` of the features already
    /// tracked. Candidates are visited by decreasing score (ties: by row, then column) and kept
    /// when their cell holds fewer than `per_cell` features (tracked ones included) and no
    /// tracked or kept feature is closer than `min_distance`. The result is in that order.
    ///
    /// Tracked positions that are non-finite or outside the image are ignored; so are
    /// candidates outside the image. Tracked features are never removed, even from a cell that
    /// holds more than `per_cell` of them.
    ///
    /// # Errors
    /// [`ImageError::TooManyCandidates`] when there are more candidates than the selector was
    /// set up for.
    pub fn select(
        &mut self,
        candidates: &[Corner],
        tracked: &[(f32, f32)],
    ) -> Result<&[Corner], ImageError> {
        self.check(candidates)?;
        self.occupy_tracked(tracked);
        self.room.fill(self.config.per_cell);
        for (x, y) in tracked_pixels(self.width, self.height, tracked) {
            let cell = self.cell_of(x, y);
            self.room[cell] = self.room[cell].saturating_sub(1);
        }
        self.pick(candidates)
    }

    /// As [`GridSelector::select`], but cell `c` keeps at most `room[c]` new corners, whatever
    /// the tracked features in it (which still keep candidates `min_distance` away). A front
    /// end that expects some candidates to fail a later test offers a cell several per free
    /// place.
    ///
    /// # Errors
    /// [`ImageError::RoomMismatch`] when `room` does not have one entry per cell,
    /// [`ImageError::TooManyCandidates`] as for `select`.
    pub fn select_with_room(
        &mut self,
        candidates: &[Corner],
        tracked: &[(f32, f32)],
        room: &[u32],
    ) -> Result<&[Corner], ImageError> {
        if room.len() != self.room.len() {
            return Err(ImageError::RoomMismatch {
                got: room.len(),
                cells: self.room.len(),
            });
        }
        self.check(candidates)?;
        self.occupy_tracked(tracked);
        self.room.copy_from_slice(room);
        self.pick(candidates)
    }

    /// Refuses more candidates than the selector was set up for.
    fn check(&self, candidates: &[Corner]) -> Result<(), ImageError> {
        if candidates.len() > self.max_candidates {
            return Err(ImageError::TooManyCandidates {
                got: candidates.len(),
                capacity: self.max_candidates,
            });
        }
        Ok(())
    }

    /// Marks the pixels too close to the tracked features.
    fn occupy_tracked(&mut self, tracked: &[(f32, f32)]) {
        self.occupied.fill(0);
        for (x, y) in tracked_pixels(self.width, self.height, tracked) {
            self.occupy(x, y);
        }
    }

    /// The selection from `candidates` into the cells' `room`, the tracked features' pixels
    /// occupied.
    fn pick(&mut self, candidates: &[Corner]) -> Result<&[Corner], ImageError> {
        self.selected.clear();
        // Candidates in cells without room can never be kept: drop them
        // before ordering. Then order by decreasing score, ties by row then column: for
        // candidates already in row-major order (as a detector reports them) a stable counting
        // sort on the 8-bit score does it in linear time.
        let (width, height, config) = (self.width, self.height, self.config);
        let room = &self.room;
        let keep = |c: &&Corner| {
            let (x, y) = (u32::from(c.x), u32::from(c.y));
            x < width && y < height && room[cell_index(&config, width, height, x, y)] > 0
        };
        let row_major = candidates
            .windows(2)
            .all(|w| (w[0].y, w[0].x) <= (w[1].y, w[1].x));
        self.sorted.clear();
        if row_major {
            let mut start = [0usize; 257];
            for c in candidates.iter().filter(keep) {
                start[255 - usize::from(c.score) + 1] += 1;
            }
            for k in 1..257 {
                start[k] += start[k - 1];
            }
            self.sorted.resize(
                start[256],
                Corner {
                    x: 0,
                    y: 0,
                    score: 0,
                },
            );
            for c in candidates.iter().filter(keep) {
                let slot = &mut start[255 - usize::from(c.score)];
                self.sorted[*slot] = *c;
                *slot += 1;
            }
        } else {
            self.sorted.extend(candidates.iter().filter(keep));
            self.sorted
                .sort_unstable_by(|a, b| b.score.cmp(&a.score).then((a.y, a.x).cmp(&(b.y, b.x))));
        }
        for i in 0..self.sorted.len() {
            let c = self.sorted[i];
            let (x, y) = (u32::from(c.x), u32::from(c.y));
            let cell = self.cell_of(x, y);
            if self.room[cell] == 0
                || self.occupied[y as usize * self.width as usize + x as usize] != 0
            {
                continue;
            }
            self.room[cell] -= 1;
            self.occupy(x, y);
            self.selected.push(c);
        }
        Ok(&self.selected)
    }

    /// The pixel rectangle of cell `cell` (`row · cols + col`): the pixels whose
    /// [`GridSelector::cell_of`] it is. Cells past the last one are empty.
    pub fn cell_bounds(&self, cell: usize) -> Region {
        let cols = self.config.cols as usize;
        if cell >= cols * self.config.rows as usize {
            return Region {
                x0: 0,
                y0: 0,
                x1: 0,
                y1: 0,
            };
        }
        let (col, row) = ((cell % cols) as u64, (cell / cols) as u64);
        // The first pixel of column c is ⌈c·width/cols⌉ (cell_of takes ⌊x·cols/width⌋).
        let first = |k: u64, size: u32, n: u32| {
            let (size, n) = (u64::from(size), u64::from(n));
            (k * size).div_ceil(n) as u32
        };
        Region {
            x0: first(col, self.width, self.config.cols),
            y0: first(row, self.height, self.config.rows),
            x1: first(col + 1, self.width, self.config.cols),
            y1: first(row + 1, self.height, self.config.rows),
        }
    }

    /// Marks the pixels closer than `min_distance` (Chebyshev) to `(x, y)`.
    fn occupy(&mut self, x: u32, y: u32) {
        if self.config.min_distance == 0 {
            return;
        }
        let r = self.config.min_distance - 1;
        let (x0, x1) = (x.saturating_sub(r), x.saturating_add(r).min(self.width - 1));
        let (y0, y1) = (
            y.saturating_sub(r),
            y.saturating_add(r).min(self.height - 1),
        );
        let w = self.width as usize;
        for yy in y0..=y1 {
            self.occupied[yy as usize * w + x0 as usize..=yy as usize * w + x1 as usize].fill(1);
        }
    }
}

/// The pixels `(u, v)` of the `tracked` positions, rounded, leaving out non-finite ones and
/// those outside the `width × height` image.
fn tracked_pixels(
    width: u32,
    height: u32,
    tracked: &[(f32, f32)],
) -> impl Iterator<Item = (u32, u32)> + '_ {
    tracked.iter().filter_map(move |&(u, v)| {
        if !(u.is_finite() && v.is_finite()) {
            return None;
        }
        let (x, y) = (u.round(), v.round());
        if x < 0.0 || y < 0.0 || x >= width as f32 || y >= height as f32 {
            return None;
        }
        Some((x as u32, y as u32))
    })
}

/// Cell index (`row · cols + col`) of pixel `(x, y)` of a `width × height` image.
fn cell_index(config: &GridConfig, width: u32, height: u32, x: u32, y: u32) -> usize {
    let col = (u64::from(x) * u64::from(config.cols) / u64::from(width)) as usize;
    let row = (u64::from(y) * u64::from(config.rows) / u64::from(height)) as usize;
    row * config.cols as usize + col
}
