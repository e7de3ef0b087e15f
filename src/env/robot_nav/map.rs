//! Occupancy-grid maps in the format of the ROS map_server.
//!
//! A map is a YAML file naming an image (PGM or PNG, the path relative to the
//! YAML file) with `resolution` (m per pixel), `origin` `[x, y, yaw]` (the pose
//! of the image's lower-left pixel), `occupied_thresh`, `free_thresh`, `negate`
//! and optionally `mode` (`trinary`, the default, `scale` or `raw`). The pixel
//! semantics are ROS's (nav2 `map_io`): a pixel's shade is the mean of its
//! colour channels in [0, 1] (in `trinary` mode an alpha channel is averaged in
//! with them, as ROS does: an opaque white pixel stays white); its occupancy is
//! `p = 1 − shade` — i.e. `(255 − v)/255` for an 8-bit grey value `v` — or
//! `p = shade` when `negate` is 1. The top image row is the map's largest y.
//!
//! emrl's robot needs a binary map, so a cell is **free only if `p <
//! free_thresh`**; occupied cells (`p > occupied_thresh`), unknown cells
//! (between the thresholds), `scale`-mode cells that are not opaque, and `raw`
//! values outside 0..=100 all count as obstacles: a robot must not plan through
//! space nobody has seen. In `raw` mode the grey value `v` itself is the
//! occupancy in percent (`p = v / 100`, no negation), as in ROS 2's nav2.
//!
//! emrl adds one key ROS ignores: `target: [xmin, ymin, xmax, ymax]` in metres,
//! the navigation target (the paper's green box). Rotated maps (yaw ≠ 0) are
//! rejected: ROS itself ignores yaw in most places, and silently ignoring it would
//! misplace every obstacle.

use std::path::{Path, PathBuf};

use serde::Deserialize;
use thiserror::Error;

/// Errors of map loading. Each names the file and, where there is one, the field.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum MapError {
    #[error("{file}: cannot read the file: {message}")]
    Read { file: String, message: String },
    #[error("{file}: not a valid map YAML: {message}")]
    Yaml { file: String, message: String },
    #[error("{file}: field `{field}`: found {found}, allowed {allowed}")]
    Field { file: String, field: String, found: String, allowed: String },
    #[error("{file}: image `{image}` cannot be decoded as a PGM or PNG image: {message}")]
    Image { file: String, image: String, message: String },
    #[error("{file}: the map has no free cell (every cell is occupied or unknown)")]
    NoFreeCell { file: String },
}

impl MapError {
    fn field(file: &str, field: &str, found: impl std::fmt::Display, allowed: &str) -> Self {
        MapError::Field { file: file.to_string(), field: field.to_string(), found: found.to_string(), allowed: allowed.to_string() }
    }
}

/// How pixel values turn into occupancy (ROS map_server's `mode`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MapMode {
    Trinary,
    Scale,
    Raw,
}

/// The YAML file as written (unknown keys are ignored, as ROS does).
#[derive(Debug, Deserialize)]
struct MapYaml {
    image: String,
    resolution: f64,
    origin: Vec<f64>,
    occupied_thresh: f64,
    free_thresh: f64,
    negate: serde_yaml_ng::Value,
    #[serde(default)]
    mode: Option<String>,
    #[serde(default)]
    target: Option<Vec<f64>>,
}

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
        Rect { xmin: a[0], ymin: a[1], xmax: a[2], ymax: a[3] }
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
        self.to_array().iter().all(|v| v.is_finite()) && self.xmin < self.xmax && self.ymin < self.ymax
    }
    /// Whether `other` lies inside `self` (closed).
    pub fn contains_rect(&self, other: &Rect) -> bool {
        other.xmin >= self.xmin && other.xmax <= self.xmax && other.ymin >= self.ymin && other.ymax <= self.ymax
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
    /// programming error; maps from files go through [`load_map`]).
    pub fn from_cells(width: usize, height: usize, resolution: f64, origin: [f64; 2], blocked: Vec<bool>) -> Self {
        assert_eq!(blocked.len(), width * height, "occupancy grid: {width}×{height} cells expected");
        assert!(resolution > 0.0 && resolution.is_finite(), "occupancy grid: resolution must be > 0");
        OccupancyGrid { width, height, resolution, origin, blocked }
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
        Rect { xmin: x, ymin: y, xmax: x + self.resolution, ymax: y + self.resolution }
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
        let ix = if ix == self.width && fx == self.width as f64 { ix - 1 } else { ix };
        let iy = if iy == self.height && fy == self.height as f64 { iy - 1 } else { iy };
        (ix < self.width && iy < self.height).then_some((ix, iy))
    }
}

/// A loaded map: the grid and the target named in the file, if any.
#[derive(Debug, Clone, PartialEq)]
pub struct Map {
    /// Where it came from (a path, or `s1` / `s2` for the built-in maps).
    pub source: String,
    pub grid: OccupancyGrid,
    /// The YAML's `target` key.
    pub target: Option<Rect>,
    pub mode: MapMode,
}

/// The shipped worlds (generated by `tools/make_maps.py`).
const S1_YAML: &str = include_str!("../../../maps/s1.yaml");
const S1_PGM: &[u8] = include_bytes!("../../../maps/s1.pgm");
const S2_YAML: &str = include_str!("../../../maps/s2.yaml");
const S2_PGM: &[u8] = include_bytes!("../../../maps/s2.pgm");

/// Names of the built-in maps.
pub const BUILTIN_MAPS: [&str; 2] = ["s1", "s2"];

/// Loads a built-in map (`s1`, `s2`) or, for anything else, a map YAML file
/// (a relative path is relative to `base`, or to the working directory).
pub fn resolve_map(name_or_path: &str, base: Option<&Path>) -> Result<Map, MapError> {
    match name_or_path {
        "s1" => load_map_from_parts("s1", S1_YAML, |_| Ok(S1_PGM.to_vec())),
        "s2" => load_map_from_parts("s2", S2_YAML, |_| Ok(S2_PGM.to_vec())),
        path => {
            let p = Path::new(path);
            let p = match base {
                Some(b) if p.is_relative() => b.join(p),
                _ => p.to_path_buf(),
            };
            load_map(&p)
        }
    }
}

/// Loads a map YAML file and the image it names (relative to the YAML's folder).
pub fn load_map(yaml_path: &Path) -> Result<Map, MapError> {
    let file = yaml_path.display().to_string();
    let text = std::fs::read_to_string(yaml_path).map_err(|e| MapError::Read { file: file.clone(), message: e.to_string() })?;
    let dir: PathBuf = yaml_path.parent().map(Path::to_path_buf).unwrap_or_default();
    load_map_from_parts(&file, &text, |image: &str| {
        let ip = Path::new(image);
        let ip = if ip.is_relative() { dir.join(ip) } else { ip.to_path_buf() };
        std::fs::read(&ip).map_err(|e| MapError::Read { file: ip.display().to_string(), message: e.to_string() })
    })
}

/// Parses a map from its YAML text; `read_image` fetches the image's bytes by the
/// name the YAML gives.
pub fn load_map_from_parts(
    file: &str,
    yaml: &str,
    read_image: impl FnOnce(&str) -> Result<Vec<u8>, MapError>,
) -> Result<Map, MapError> {
    let y: MapYaml = serde_yaml_ng::from_str(yaml).map_err(|e| MapError::Yaml { file: file.to_string(), message: e.to_string() })?;

    if !(y.resolution.is_finite() && y.resolution > 0.0) {
        return Err(MapError::field(file, "resolution", y.resolution, "a finite number > 0 (metres per pixel)"));
    }
    if y.origin.len() != 3 || y.origin.iter().any(|v| !v.is_finite()) {
        return Err(MapError::field(file, "origin", format!("{:?}", y.origin), "[x, y, yaw], three finite numbers"));
    }
    if y.origin[2] != 0.0 {
        return Err(MapError::field(file, "origin", format!("yaw {}", y.origin[2]), "yaw 0 (rotated maps are not supported)"));
    }
    for (field, v) in [("occupied_thresh", y.occupied_thresh), ("free_thresh", y.free_thresh)] {
        if !(v.is_finite() && (0.0..=1.0).contains(&v)) {
            return Err(MapError::field(file, field, v, "a number in [0, 1]"));
        }
    }
    if y.free_thresh > y.occupied_thresh {
        return Err(MapError::field(
            file,
            "free_thresh",
            y.free_thresh,
            &format!("a number <= occupied_thresh ({})", y.occupied_thresh),
        ));
    }
    // `negate` is an integer 0/1 in ROS files; `true`/`false` is accepted too.
    let negate = match &y.negate {
        serde_yaml_ng::Value::Bool(b) => *b,
        serde_yaml_ng::Value::Number(n) if n.as_f64() == Some(0.0) => false,
        serde_yaml_ng::Value::Number(n) if n.as_f64() == Some(1.0) => true,
        other => {
            let found = serde_yaml_ng::to_string(other).unwrap_or_default();
            return Err(MapError::field(file, "negate", found.trim(), "0 or 1"));
        }
    };
    let mode = match y.mode.as_deref() {
        None | Some("trinary") => MapMode::Trinary,
        Some("scale") => MapMode::Scale,
        Some("raw") => MapMode::Raw,
        Some(m) => return Err(MapError::field(file, "mode", m, "one of trinary, scale, raw")),
    };
    let target = match &y.target {
        None => None,
        Some(t) => {
            let r = (t.len() == 4).then(|| Rect::from_array([t[0], t[1], t[2], t[3]]));
            match r {
                Some(r) if r.is_proper() => Some(r),
                _ => {
                    return Err(MapError::field(
                        file,
                        "target",
                        format!("{t:?}"),
                        "[xmin, ymin, xmax, ymax] in metres with xmin < xmax, ymin < ymax",
                    ))
                }
            }
        }
    };

    if y.image.trim().is_empty() {
        return Err(MapError::field(file, "image", "an empty name", "the path of a PGM or PNG image"));
    }
    let bytes = read_image(&y.image)?;
    let img_err = |message: String| MapError::Image { file: file.to_string(), image: y.image.clone(), message };
    let format = image::guess_format(&bytes).map_err(|e| img_err(e.to_string()))?;
    if !matches!(format, image::ImageFormat::Png | image::ImageFormat::Pnm) {
        return Err(img_err(format!("the data is {format:?}; only PGM/PNM and PNG are supported")));
    }
    let img = image::load_from_memory_with_format(&bytes, format).map_err(|e| img_err(e.to_string()))?;
    let (width, height) = (img.width() as usize, img.height() as usize);
    if width == 0 || height == 0 {
        return Err(img_err("the image is empty".into()));
    }
    let has_alpha = img.color().has_alpha();
    let rgba = img.to_rgba16();

    let mut blocked = vec![true; width * height];
    for (px, py, pixel) in rgba.enumerate_pixels() {
        let [r, g, b, a] = pixel.0.map(|c| f64::from(c) / 65535.0);
        let shade = if mode == MapMode::Trinary && has_alpha { (r + g + b + a) / 4.0 } else { (r + g + b) / 3.0 };
        let free = match mode {
            MapMode::Trinary | MapMode::Scale => {
                let p = if negate { shade } else { 1.0 - shade };
                let opaque = !(mode == MapMode::Scale && has_alpha && a < 1.0);
                // Free iff p < free_thresh (<= occupied_thresh): occupied
                // (p > occupied_thresh), unknown and intermediate cells all block.
                opaque && p < y.free_thresh
            }
            MapMode::Raw => {
                let v = (shade * 255.0).round();
                (0.0..=100.0).contains(&v) && v / 100.0 < y.free_thresh
            }
        };
        // Image row 0 is the top of the map.
        let iy = height - 1 - py as usize;
        blocked[iy * width + px as usize] = !free;
    }
    let grid = OccupancyGrid { width, height, resolution: y.resolution, origin: [y.origin[0], y.origin[1]], blocked };
    if grid.free_cells() == 0 {
        return Err(MapError::NoFreeCell { file: file.to_string() });
    }
    if let Some(t) = target {
        if !grid.extent().contains_rect(&t) {
            return Err(MapError::field(
                file,
                "target",
                format!("{:?}", t.to_array()),
                &format!("a rectangle inside the map's extent {:?}", grid.extent().to_array()),
            ));
        }
    }
    Ok(Map { source: file.to_string(), grid, target, mode })
}
