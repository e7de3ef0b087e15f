//! The geometry of a loaded map: rectangles in metres and the binary occupancy grid,
//! with the conversions between cells and positions the robot and its collision
//! checks use.

/// An axis-aligned rectangle `[xmin, ymin, xmax, ymax]` in metres (closed).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rect {
    pub xmin: f64,
    pub ymin: f64,
    pub xmax: f64,
    pub ymax: f64,
}

impl Rect {
    /// From `[xmin, ymin, xmax, ymax]`.
    pub fn from_array(a: [f64; 4]) -> Self {
        Rect {
            xmin: a[0],
            ymin: a[1],
            xmax: a[2],
            ymax: a[3],
        }
    }
    pub fn to_array(&self) -> [f64; 4] {
        [self.xmin, self.ymin, self.xmax, self.ymax]
    }
    /// Whether `(x, y)` lies in the closed rectangle.
    pub fn contains(&self, x: f64, y: f64) -> bool {
        x >= self.xmin && x <= self.xmax && y >= self.ymin && y <= self.ymax
    }
    /// Finite, with `xmin < xmax` and `ymin < ymax`.
    pub fn is_proper(&self) -> bool {
        self.to_array().iter().all(|v| v.is_finite())
            && self.xmin < self.xmax
            && self.ymin < self.ymax
    }
    /// Whether `other` lies inside `self` (closed).
    pub fn contains_rect(&self, other: &Rect) -> bool {
        other.xmin >= self.xmin
            && other.xmax <= self.xmax
            && other.ymin >= self.ymin
            && other.ymax <= self.ymax
    }
}

/// A binary occupancy grid: cell `(ix, iy)` covers
/// `[x0 + ix·res, x0 + (ix+1)·res] × [y0 + iy·res, y0 + (iy+1)·res]`, with `iy = 0`
/// the bottom row (the image's last row).
#[derive(Debug, Clone, PartialEq)]
pub struct OccupancyGrid {
    width: usize,
    height: usize,
    resolution: f64,
    origin: [f64; 2],
    /// Row-major from the bottom row: `blocked[iy * width + ix]` (occupied or unknown).
    blocked: Vec<bool>,
}

impl OccupancyGrid {
    /// A grid from cell values (`blocked[iy * width + ix]`, `iy = 0` at the bottom).
    /// Panics if the sizes disagree or the resolution is not positive (a
    /// programming error; maps from files go through [`load_map`](super::load_map)).
    pub fn from_cells(
        width: usize,
        height: usize,
        resolution: f64,
        origin: [f64; 2],
        blocked: Vec<bool>,
    ) -> Self {
        assert_eq!(
            blocked.len(),
            width * height,
            "occupancy grid: {width}×{height} cells expected"
        );
        assert!(
            resolution > 0.0 && resolution.is_finite(),
            "occupancy grid: resolution must be > 0"
        );
        OccupancyGrid {
            width,
            height,
            resolution,
            origin,
            blocked,
        }
    }
    /// Number of cells along x.
    pub fn width(&self) -> usize {
        self.width
    }
    /// Number of cells along y.
    pub fn height(&self) -> usize {
        self.height
    }
    /// Side of a cell in metres.
    pub fn resolution(&self) -> f64 {
        self.resolution
    }
    /// Position `[x, y]` of the lower-left corner of cell (0, 0) in metres.
    pub fn origin(&self) -> [f64; 2] {
        self.origin
    }
    /// Whether cell `(ix, iy)` is an obstacle (occupied or unknown). Cells outside
    /// the grid count as obstacles.
    pub fn is_occupied(&self, ix: usize, iy: usize) -> bool {
        ix >= self.width || iy >= self.height || self.blocked[iy * self.width + ix]
    }
    /// The number of free cells.
    pub fn free_cells(&self) -> usize {
        self.blocked.iter().filter(|b| !**b).count()
    }
    /// The map's extent in metres.
    pub fn extent(&self) -> Rect {
        Rect {
            xmin: self.origin[0],
            ymin: self.origin[1],
            xmax: self.origin[0] + self.width as f64 * self.resolution,
            ymax: self.origin[1] + self.height as f64 * self.resolution,
        }
    }
    /// The square of cell `(ix, iy)` in metres.
    pub fn cell_rect(&self, ix: usize, iy: usize) -> Rect {
        let x = self.origin[0] + ix as f64 * self.resolution;
        let y = self.origin[1] + iy as f64 * self.resolution;
        Rect {
            xmin: x,
            ymin: y,
            xmax: x + self.resolution,
            ymax: y + self.resolution,
        }
    }
    /// The cell containing `(x, y)`, if it is on the map.
    pub fn cell_of(&self, x: f64, y: f64) -> Option<(usize, usize)> {
        let fx = (x - self.origin[0]) / self.resolution;
        let fy = (y - self.origin[1]) / self.resolution;
        if !(fx >= 0.0 && fy >= 0.0) {
            return None;
        }
        let (ix, iy) = (fx as usize, fy as usize);
        // A point on the far edge belongs to the last cell.
        let ix = if ix == self.width && fx == self.width as f64 {
            ix - 1
        } else {
            ix
        };
        let iy = if iy == self.height && fy == self.height as f64 {
            iy - 1
        } else {
            iy
        };
        (ix < self.width && iy < self.height).then_some((ix, iy))
    }
}
