//! Occupancy-grid maps in the format of the ROS map_server.
//!
//! A map is a YAML file naming an image (a PGM, read by [`super::pgm`]; or, with
//! the `png` feature, a PNG, PBM, PPM or PAM, decoded by the `image` crate —
//! without it those are refused naming the feature; the path is relative to the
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
//! emrl adds keys ROS ignores: `target: [xmin, ymin, xmax, ymax]` in metres,
//! the navigation target (the paper's green box), and optional `width` /
//! `height` in cells (if given, the image must have that size). Any other key is
//! refused with a "did you mean" (a misspelt `mode` would otherwise be silently
//! dropped). Rotated maps (yaw ≠ 0) are rejected: ROS itself ignores yaw in most
//! places, and silently ignoring it would misplace every obstacle. Every bad
//! value is a [`MapError`] naming the file and the field; files larger than
//! [`MAX_YAML_BYTES`] / [`MAX_IMAGE_BYTES`] and maps of more than [`MAX_CELLS`]
//! cells are refused before they are read or decoded.

use crate::env::domain::InputFile;
use std::path::{Path, PathBuf};

use thiserror::Error;

/// Errors of map loading. Each names the file and, where there is one, the
/// field; each message is one line (names from the file are shown escaped).
#[derive(Debug, Clone, PartialEq, Error)]
pub enum MapError {
    #[error("{file}: cannot read the file: {message}")]
    Read { file: String, message: String },
    #[error("{file}: not a valid map YAML: {message}")]
    Yaml { file: String, message: String },
    #[error("{file}: field `{field}`: found {found}, allowed {allowed}")]
    Field {
        file: String,
        field: String,
        found: String,
        allowed: String,
    },
    /// A key that is not a map key. It is not shown (the path may name any file, and
    /// a line of it can read as a key): its line, its length and the closest map key.
    #[error("{file}: {}an unknown key ({} characters, not shown){}; the keys are: {}", line.map(|l| format!("line {l}: ")).unwrap_or_default(), key.chars().count(), suggestion.as_ref().map(|s| format!(" (did you mean `{s}`?)")).unwrap_or_default(), MAP_KEYS.join(", "))]
    UnknownKey {
        file: String,
        /// The key as read (for callers; the message does not show it).
        key: String,
        line: Option<usize>,
        suggestion: Option<String>,
    },
    /// A key that is not a plain name (`root:$6$…` in a file that is not a map YAML):
    /// it is not shown, the file may be any file.
    #[error("{file}: {} a key that is not a key name ({chars} characters, not shown); is this a map YAML? The keys are: {}", line.map(|l| format!("line {l}:")).unwrap_or_default(), MAP_KEYS.join(", "))]
    OddKey {
        file: String,
        line: Option<usize>,
        chars: usize,
    },
    #[error("{file}: field `image`: cannot read the image `{}`: {message}", image.escape_debug())]
    ImageRead {
        file: String,
        image: String,
        message: String,
    },
    #[error("{file}: image `{}` cannot be decoded as a PGM or PNG image: {message}", image.escape_debug())]
    Image {
        file: String,
        image: String,
        message: String,
    },
    #[error("{file}: field `{field}`: the image `{}` is {width}×{height} cells, the YAML says {field}: {said}", image.escape_debug())]
    SizeMismatch {
        file: String,
        field: String,
        image: String,
        width: usize,
        height: usize,
        said: u64,
    },
    #[error("{file}: the map has no free cell (every cell is occupied or unknown)")]
    NoFreeCell { file: String },
}

impl MapError {
    fn field(file: &str, field: &str, found: impl std::fmt::Display, allowed: &str) -> Self {
        MapError::Field {
            file: file.to_string(),
            field: field.to_string(),
            found: found.to_string(),
            allowed: allowed.to_string(),
        }
    }
}

/// The keys a map YAML may hold: ROS map_server's, emrl's `target`, and the
/// optional `width` / `height` (in cells; if given, the image must have that size).
pub const MAP_KEYS: &[&str] = &[
    "image",
    "resolution",
    "origin",
    "negate",
    "occupied_thresh",
    "free_thresh",
    "mode",
    "target",
    "width",
    "height",
];

/// The largest map YAML file read (bytes); anything larger is not a map.
pub const MAX_YAML_BYTES: u64 = 1 << 20;
/// The largest image file read (bytes).
pub const MAX_IMAGE_BYTES: u64 = 256 << 20;
/// The largest map, in cells (4096 × 4096: 205 m square at 5 cm).
pub const MAX_CELLS: u64 = 1 << 24;

/// How pixel values turn into occupancy (ROS map_server's `mode`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MapMode {
    Trinary,
    Scale,
    Raw,
}

/// The YAML file, its fields checked for type and presence.
#[derive(Debug)]
struct MapYaml {
    image: String,
    resolution: f64,
    origin: Vec<f64>,
    occupied_thresh: f64,
    free_thresh: f64,
    negate: bool,
    mode: Option<String>,
    target: Option<Vec<f64>>,
    width: Option<u64>,
    height: Option<u64>,
}

/// A YAML value as it reads in a message (one line, at most about 60 characters).
/// The line (from 1) on which the key `key` is written, if one begins with it.
fn key_line(yaml: &str, key: &str) -> Option<usize> {
    yaml.lines()
        .position(|l| {
            let l = l.trim_start().trim_start_matches(['"', '\'']);
            l.starts_with(key)
        })
        .map(|i| i + 1)
}

/// serde_yaml's message without the text it quotes from the file (its duplicate-key
/// message quotes the key; the path may name any file): where, and what is wrong.
fn yaml_message(e: &serde_yaml_ng::Error, yaml: &str) -> String {
    let at = e
        .location()
        .map(|l| format!("line {}, column {}: ", l.line(), l.column()))
        .unwrap_or_default();
    let text = e.to_string();
    if text.contains("duplicate entry") {
        // serde_yaml places it at the mapping's start: the line of the second
        // top-level `key:` seen twice, when there is one.
        let mut seen = std::collections::HashSet::new();
        let line = yaml.lines().position(|l| {
            let top = !l.starts_with([' ', '\t', '#', '-']);
            let key = l
                .split(':')
                .next()
                .unwrap_or("")
                .trim()
                .trim_matches(['"', '\'']);
            top && l.contains(':') && !key.is_empty() && !seen.insert(key.to_string())
        });
        let at = line.map_or(at, |i| format!("line {}: ", i + 1));
        return format!("{at}a key is given twice (each key once)");
    }
    // Anything quoted is left out, then the location serde_yaml appends.
    let mut plain = String::new();
    let mut quoted = false;
    for c in text.chars() {
        match (c, quoted) {
            ('"', false) => {
                quoted = true;
                plain.push_str("(text not shown)");
            }
            ('"', true) => quoted = false,
            (c, false) => plain.push(c),
            _ => {}
        }
    }
    let plain = match plain.find(" at line ") {
        Some(i) => plain[..i].to_string(),
        None => plain,
    };
    format!("{at}{plain}")
}

fn describe(v: &serde_yaml_ng::Value) -> String {
    use serde_yaml_ng::Value;
    let kind = match v {
        Value::Null => return "null (no value)".into(),
        Value::Bool(_) => "the boolean",
        Value::Number(_) => "the number",
        Value::String(_) => "the string",
        Value::Sequence(_) => "the list",
        Value::Mapping(_) => "the mapping",
        Value::Tagged(_) => "the tagged value",
    };
    let text = match v {
        Value::String(s) => format!("{s:?}"),
        other => serde_yaml_ng::to_string(other).unwrap_or_default(),
    };
    let mut text = text.split_whitespace().collect::<Vec<_>>().join(" ");
    if text.chars().count() > 60 {
        text = text.chars().take(57).collect::<String>() + "...";
    }
    format!("{kind} {text}")
}

/// The deepest nesting of flow brackets (`[`, `{`) a map YAML may have. A map needs 1
/// (`origin: [x, y, θ]`); the YAML scanner takes time quadratic in the depth before
/// its own recursion limit (128) refuses it (a 200 KB file of nested brackets: 46 s),
/// so deeper files are refused by a linear scan first.
pub const MAX_YAML_NESTING: usize = 32;

/// The line and column (1-based) of the first flow bracket nested deeper than
/// [`MAX_YAML_NESTING`], outside quotes and comments; `None` if there is none.
fn too_deep(yaml: &str) -> Option<(usize, usize)> {
    let (mut depth, mut line, mut col) = (0usize, 1usize, 0usize);
    let (mut single, mut double, mut comment, mut escaped) = (false, false, false, false);
    let mut prev = '\n';
    for c in yaml.chars() {
        col += 1;
        if c == '\n' {
            (line, col, comment) = (line + 1, 0, false);
            prev = c;
            continue;
        }
        if comment {
            continue;
        }
        if double {
            match (escaped, c) {
                (true, _) => escaped = false,
                (false, '\\') => escaped = true,
                (false, '"') => double = false,
                _ => {}
            }
        } else if single {
            single = c != '\'';
        } else {
            match c {
                '#' if prev.is_whitespace() => comment = true,
                '"' => double = true,
                '\'' => single = true,
                '[' | '{' => {
                    depth += 1;
                    if depth > MAX_YAML_NESTING {
                        return Some((line, col));
                    }
                }
                ']' | '}' => depth = depth.saturating_sub(1),
                _ => {}
            }
        }
        prev = c;
    }
    None
}

impl MapYaml {
    /// Reads the fields from the YAML text, rejecting unknown keys, missing
    /// required keys and values of the wrong type by name.
    fn parse(file: &str, yaml: &str) -> Result<MapYaml, MapError> {
        use serde_yaml_ng::Value;
        if let Some((line, column)) = too_deep(yaml) {
            return Err(MapError::Yaml {
                file: file.to_string(),
                message: format!(
                    "brackets nested deeper than {MAX_YAML_NESTING} at line {line}, \
                     column {column} (a map YAML needs 1)"
                ),
            });
        }
        let value: Value = serde_yaml_ng::from_str(yaml).map_err(|e| MapError::Yaml {
            file: file.to_string(),
            message: yaml_message(&e, yaml),
        })?;
        let Value::Mapping(map) = value else {
            // What the file holds is named by its kind, never quoted: the path may name
            // any file (`map=/etc/shadow` would otherwise show its first line, #26).
            let kind = match value {
                Value::Null => "empty (no YAML document)",
                Value::Bool(_) => "a boolean",
                Value::Number(_) => "a number",
                Value::String(_) => "a string (text that is not `key: value` lines)",
                Value::Sequence(_) => "a list",
                Value::Mapping(_) => "a mapping",
                Value::Tagged(_) => "a tagged value",
            };
            return Err(MapError::Yaml {
                file: file.to_string(),
                message: format!(
                    "the whole file is {kind}; a map YAML is a mapping of keys ({})",
                    MAP_KEYS.join(", ")
                ),
            });
        };
        for key in map.keys() {
            let name = match key {
                Value::String(s) => s.clone(),
                other => describe(other),
            };
            if let Value::String(k) = key {
                let plain = k.chars().count() <= 40
                    && k.chars()
                        .all(|c| c.is_ascii_alphanumeric() || "_-.".contains(c));
                if !plain {
                    // Quoting it could show a line of any file (/etc/shadow's first line
                    // reads as a key): its line and length only.
                    let line = key_line(yaml, k);
                    return Err(MapError::OddKey {
                        file: file.to_string(),
                        line,
                        chars: k.chars().count(),
                    });
                }
            }
            if !MAP_KEYS.contains(&name.as_str()) {
                let suggestion = crate::params::did_you_mean(&name, MAP_KEYS).map(str::to_owned);
                return Err(MapError::UnknownKey {
                    file: file.to_string(),
                    line: key_line(yaml, &name),
                    key: name,
                    suggestion,
                });
            }
        }
        let get = |key: &str| map.get(key).filter(|v| !v.is_null());
        let missing = |key: &str, allowed: &str| {
            MapError::field(file, key, "nothing (the key is missing)", allowed)
        };
        let wrong =
            |key: &str, v: &Value, allowed: &str| MapError::field(file, key, describe(v), allowed);
        let number = |key: &str, allowed: &str| -> Result<Option<f64>, MapError> {
            match get(key) {
                None => Ok(None),
                Some(Value::Number(n)) => Ok(n.as_f64()),
                Some(v) => Err(wrong(key, v, allowed)),
            }
        };
        let numbers =
            |key: &str, len: usize, allowed: &str| -> Result<Option<Vec<f64>>, MapError> {
                match get(key) {
                    None => Ok(None),
                    Some(Value::Sequence(items)) if items.len() == len => items
                        .iter()
                        .map(|item| match item {
                            Value::Number(n) => n.as_f64().ok_or_else(|| wrong(key, item, allowed)),
                            _ => Err(wrong(key, item, allowed)),
                        })
                        .collect::<Result<Vec<f64>, _>>()
                        .map(Some),
                    Some(v) => Err(wrong(key, v, allowed)),
                }
            };
        let cells = |key: &str| -> Result<Option<u64>, MapError> {
            const ALLOWED: &str = "an integer >= 1 (the image's size in cells)";
            match get(key) {
                None => Ok(None),
                Some(v @ Value::Number(n)) => match n.as_u64() {
                    Some(c) if c >= 1 => Ok(Some(c)),
                    _ => Err(wrong(key, v, ALLOWED)),
                },
                Some(v) => Err(wrong(key, v, ALLOWED)),
            }
        };
        const IMAGE: &str = "the path of a PGM or PNG image (relative to the YAML file)";
        let image = match get("image") {
            None => return Err(missing("image", IMAGE)),
            Some(Value::String(s)) => s.clone(),
            Some(v) => return Err(wrong("image", v, IMAGE)),
        };
        const RES: &str = "a finite number > 0 (metres per pixel)";
        let resolution = number("resolution", RES)?.ok_or_else(|| missing("resolution", RES))?;
        const ORIGIN: &str = "[x, y, yaw], three finite numbers";
        let origin = numbers("origin", 3, ORIGIN)?.ok_or_else(|| missing("origin", ORIGIN))?;
        const THRESH: &str = "a number in [0, 1]";
        let occupied_thresh =
            number("occupied_thresh", THRESH)?.ok_or_else(|| missing("occupied_thresh", THRESH))?;
        let free_thresh =
            number("free_thresh", THRESH)?.ok_or_else(|| missing("free_thresh", THRESH))?;
        // `negate` is an integer 0/1 in ROS files; `true`/`false` is accepted too.
        const NEGATE: &str = "0 or 1";
        let negate = match get("negate") {
            None => return Err(missing("negate", NEGATE)),
            Some(Value::Bool(b)) => *b,
            Some(Value::Number(n)) if n.as_f64() == Some(0.0) => false,
            Some(Value::Number(n)) if n.as_f64() == Some(1.0) => true,
            Some(v) => return Err(wrong("negate", v, NEGATE)),
        };
        const MODE: &str = "one of trinary, scale, raw";
        let mode = match get("mode") {
            None => None,
            Some(Value::String(s)) => Some(s.clone()),
            Some(v) => return Err(wrong("mode", v, MODE)),
        };
        let target = numbers(
            "target",
            4,
            "[xmin, ymin, xmax, ymax], four numbers in metres",
        )?;
        Ok(MapYaml {
            image,
            resolution,
            origin,
            occupied_thresh,
            free_thresh,
            negate,
            mode,
            target,
            width: cells("width")?,
            height: cells("height")?,
        })
    }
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
    /// programming error; maps from files go through [`load_map`]).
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

/// A loaded map: the grid and the target named in the file, if any.
#[derive(Debug, Clone, PartialEq)]
pub struct Map {
    /// Where it came from (a path, or `s1` / `s2` for the built-in maps).
    pub source: String,
    pub grid: OccupancyGrid,
    /// The YAML's `target` key.
    pub target: Option<Rect>,
    pub mode: MapMode,
    /// SHA-256 (hex) of what the map was loaded from: the YAML text and the image
    /// bytes, so results can record the content they depend on, not only its path.
    pub digest: String,
    /// The two files one by one, the YAML then the image: absolute paths (for a
    /// built-in map its name, `(built in)`) and the SHA-256 of each.
    pub files: Vec<InputFile>,
}

/// SHA-256 of `bytes`, lower-case hex.
fn sha256_hex(bytes: &[u8]) -> String {
    use sha2::{Digest, Sha256};
    Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// A built-in map, its files named `s1 (built in)` and `s1.pgm (built in)`.
fn builtin(name: &str, yaml: &str, image: &'static [u8]) -> Result<Map, MapError> {
    let mut map = load_map_from_parts(name, yaml, |_| Ok(image.to_vec()))?;
    for f in &mut map.files {
        f.path = format!("{} (built in)", f.path);
    }
    Ok(map)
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
        "s1" => builtin("s1", S1_YAML, S1_PGM),
        "s2" => builtin("s2", S2_YAML, S2_PGM),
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

/// Reads a whole file of at most `max` bytes ([`crate::input::read_regular`]: a FIFO,
/// a device such as `/dev/zero` or a folder is refused before it is opened, a huge file
/// before it is read).
fn read_capped(path: &Path, max: u64) -> Result<Vec<u8>, String> {
    crate::input::read_regular(path, max).map_err(|e| e.to_string())
}

/// A decoded map image: RGBA on the 16-bit scale, row by row from the top.
struct Pixels {
    width: usize,
    height: usize,
    has_alpha: bool,
    rgba16: Vec<[u16; 4]>,
}

/// The image formats a map may name, told by their first bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum ImageKind {
    /// `P5` / `P2`: read by [`super::pgm`], always.
    Pgm,
    /// PNG, or a netpbm image other than a PGM (PBM, PPM, PAM): decoded by the
    /// `image` crate, with the `png` feature.
    Png,
    OtherPnm(&'static str),
}

fn image_kind(bytes: &[u8]) -> Option<ImageKind> {
    match bytes.get(..2)? {
        b"P2" | b"P5" => Some(ImageKind::Pgm),
        b"P1" | b"P4" => Some(ImageKind::OtherPnm("PBM")),
        b"P3" | b"P6" => Some(ImageKind::OtherPnm("PPM")),
        b"P7" => Some(ImageKind::OtherPnm("PAM")),
        _ if bytes.starts_with(b"\x89PNG\r\n\x1a\n") => Some(ImageKind::Png),
        _ => None,
    }
}

/// Decodes a map image, checking its size (against the YAML's `width` /
/// `height` and [`MAX_CELLS`]) from its header before decoding.
fn decode_image(
    bytes: &[u8],
    said_width: Option<u64>,
    said_height: Option<u64>,
    image: &str,
    file: &str,
) -> Result<Pixels, MapError> {
    let img_err = |message: String| MapError::Image {
        file: file.to_string(),
        image: image.to_string(),
        message,
    };
    let check_size = |w: u32, h: u32| -> Result<(), MapError> {
        let (width, height) = (w as usize, h as usize);
        if width == 0 || height == 0 {
            return Err(img_err("the image is empty".into()));
        }
        for (field, said, actual) in [("width", said_width, w), ("height", said_height, h)] {
            match said {
                Some(said) if said != u64::from(actual) => {
                    return Err(MapError::SizeMismatch {
                        file: file.to_string(),
                        field: field.into(),
                        image: image.to_string(),
                        width,
                        height,
                        said,
                    });
                }
                _ => {}
            }
        }
        if u64::from(w) * u64::from(h) > MAX_CELLS {
            return Err(img_err(format!(
                "the image is {width}×{height} pixels; at most {MAX_CELLS} cells are supported"
            )));
        }
        Ok(())
    };
    match image_kind(bytes) {
        Some(ImageKind::Pgm) => {
            let header =
                super::pgm::PgmHeader::parse(bytes).map_err(|e| img_err(e.to_string()))?;
            check_size(header.width(), header.height())?;
            let pgm = header.decode(bytes).map_err(|e| img_err(e.to_string()))?;
            Ok(Pixels {
                width: header.width() as usize,
                height: header.height() as usize,
                has_alpha: false,
                rgba16: pgm
                    .to_u16_scale()
                    .into_iter()
                    .map(|v| [v, v, v, u16::MAX])
                    .collect(),
            })
        }
        #[cfg(feature = "png")]
        Some(ImageKind::Png | ImageKind::OtherPnm(_)) => {
            decode_with_image_crate(bytes, &check_size, &img_err)
        }
        #[cfg(not(feature = "png"))]
        Some(ImageKind::Png) => Err(img_err(
            "the image is a PNG; map format PNG needs emrl's `png` feature (this build is without it); PGM maps are always read".into(),
        )),
        #[cfg(not(feature = "png"))]
        Some(ImageKind::OtherPnm(kind)) => Err(img_err(format!(
            "the image is a {kind}; map format {kind} needs emrl's `png` feature (this build is without it); PGM maps are always read"
        ))),
        None => Err(img_err(unknown_format(bytes))),
    }
}

/// The message for data that is neither a PGM nor a PNG.
fn unknown_format(bytes: &[u8]) -> String {
    #[cfg(feature = "png")]
    if let Ok(format) = image::guess_format(bytes) {
        return format!("the data is {format:?}; only PGM/PNM and PNG are supported");
    }
    if bytes.is_empty() {
        return "the file is empty; a map image is a PGM (P5 / P2) or a PNG".into();
    }
    // The file's bytes are not quoted: the path may name any file (#26).
    format!(
        "by its first bytes ({} bytes in all) it is neither a PGM (P5 / P2) nor a PNG",
        bytes.len()
    )
}

/// Decodes a PNG (or a PBM / PPM / PAM) with the `image` crate.
#[cfg(feature = "png")]
fn decode_with_image_crate(
    bytes: &[u8],
    check_size: &dyn Fn(u32, u32) -> Result<(), MapError>,
    img_err: &dyn Fn(String) -> MapError,
) -> Result<Pixels, MapError> {
    let format = image::guess_format(bytes).map_err(|e| img_err(e.to_string()))?;
    let reader = || image::ImageReader::with_format(std::io::Cursor::new(bytes), format);
    // The size first (from the header), so a wrong or huge image is refused before decoding.
    let (w, h) = reader()
        .into_dimensions()
        .map_err(|e| img_err(e.to_string()))?;
    check_size(w, h)?;
    let mut limits = image::Limits::default();
    limits.max_image_width = Some(w);
    limits.max_image_height = Some(h);
    limits.max_alloc = Some(MAX_CELLS * 8);
    let mut r = reader();
    r.limits(limits);
    let img = r.decode().map_err(|e| img_err(e.to_string()))?;
    if (img.width(), img.height()) != (w, h) {
        return Err(img_err(format!(
            "the header says {w}×{h}, the data {}×{}",
            img.width(),
            img.height()
        )));
    }
    Ok(Pixels {
        width: w as usize,
        height: h as usize,
        has_alpha: img.color().has_alpha(),
        rgba16: img.to_rgba16().pixels().map(|p| p.0).collect(),
    })
}

/// Loads a map YAML file and the image it names (relative to the YAML's folder).
pub fn load_map(yaml_path: &Path) -> Result<Map, MapError> {
    // Escaped, so that every message naming the file stays on one line.
    let file = yaml_path.display().to_string().escape_debug().to_string();
    let read_err = |message: String| MapError::Read {
        file: file.clone(),
        message,
    };
    let bytes = read_capped(yaml_path, MAX_YAML_BYTES).map_err(read_err)?;
    let text = String::from_utf8(bytes).map_err(|e| MapError::Read {
        file: file.clone(),
        message: format!("not UTF-8 text: {e}"),
    })?;
    let dir: PathBuf = yaml_path
        .parent()
        .map(Path::to_path_buf)
        .unwrap_or_default();
    let mut image_path = PathBuf::new();
    let mut map = load_map_from_parts(&file, &text, |image: &str| {
        let ip = Path::new(image);
        let ip = if ip.is_relative() {
            dir.join(ip)
        } else {
            ip.to_path_buf()
        };
        image_path = ip.clone();
        read_capped(&ip, MAX_IMAGE_BYTES).map_err(|message| MapError::ImageRead {
            file: file.clone(),
            image: image.to_string(),
            message: format!("{}: {message}", ip.display().to_string().escape_debug()),
        })
    })?;
    // The files by absolute path (relative to the working directory), so a saved
    // agent names them wherever it is loaded.
    for (f, path) in map.files.iter_mut().zip([yaml_path, image_path.as_path()]) {
        f.path = std::path::absolute(path)
            .unwrap_or_else(|_| path.to_path_buf())
            .display()
            .to_string();
    }
    Ok(map)
}

/// Parses a map from its YAML text; `read_image` fetches the image's bytes by the
/// name the YAML gives.
pub fn load_map_from_parts(
    file: &str,
    yaml: &str,
    read_image: impl FnOnce(&str) -> Result<Vec<u8>, MapError>,
) -> Result<Map, MapError> {
    let y = MapYaml::parse(file, yaml)?;

    // A normal (not subnormal) resolution: a cell's quarter must still be > 0.
    if !(y.resolution.is_finite() && y.resolution.is_normal() && y.resolution > 0.0) {
        return Err(MapError::field(
            file,
            "resolution",
            y.resolution,
            "a finite number > 0 (metres per pixel)",
        ));
    }
    if y.origin.len() != 3 || y.origin.iter().any(|v| !v.is_finite()) {
        return Err(MapError::field(
            file,
            "origin",
            format!("{:?}", y.origin),
            "[x, y, yaw], three finite numbers",
        ));
    }
    if y.origin[2] != 0.0 {
        return Err(MapError::field(
            file,
            "origin",
            format!("yaw {}", y.origin[2]),
            "yaw 0 (rotated maps are not supported)",
        ));
    }
    for (field, v) in [
        ("occupied_thresh", y.occupied_thresh),
        ("free_thresh", y.free_thresh),
    ] {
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
    let negate = y.negate;
    let mode = match y.mode.as_deref() {
        None | Some("trinary") => MapMode::Trinary,
        Some("scale") => MapMode::Scale,
        Some("raw") => MapMode::Raw,
        Some(m) => {
            return Err(MapError::field(
                file,
                "mode",
                format!("{m:?}"),
                "one of trinary, scale, raw",
            ))
        }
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
        return Err(MapError::field(
            file,
            "image",
            "an empty name",
            "the path of a PGM or PNG image",
        ));
    }
    let bytes = read_image(&y.image)?;
    let digest = {
        use sha2::{Digest, Sha256};
        let mut h = Sha256::new();
        h.update((yaml.len() as u64).to_le_bytes());
        h.update(yaml.as_bytes());
        h.update(&bytes);
        h.finalize().iter().map(|b| format!("{b:02x}")).collect()
    };
    let files = vec![
        InputFile {
            param: "map".into(),
            role: "map YAML".into(),
            path: file.to_string(),
            sha256: sha256_hex(yaml.as_bytes()),
        },
        InputFile {
            param: "map".into(),
            role: "map image".into(),
            path: y.image.clone(),
            sha256: sha256_hex(&bytes),
        },
    ];
    let pixels = decode_image(&bytes, y.width, y.height, &y.image, file)?;
    let (width, height, has_alpha) = (pixels.width, pixels.height, pixels.has_alpha);
    let mut blocked = vec![true; width * height];
    for (i, pixel) in pixels.rgba16.iter().enumerate() {
        let (px, py) = (i % width, i / width);
        let [r, g, b, a] = pixel.map(|c| f64::from(c) / 65535.0);
        let shade = if mode == MapMode::Trinary && has_alpha {
            (r + g + b + a) / 4.0
        } else {
            (r + g + b) / 3.0
        };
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
        let iy = height - 1 - py;
        blocked[iy * width + px] = !free;
    }
    let grid = OccupancyGrid {
        width,
        height,
        resolution: y.resolution,
        origin: [y.origin[0], y.origin[1]],
        blocked,
    };
    let extent = grid.extent();
    if !(extent.xmax.is_finite() && extent.ymax.is_finite()) {
        return Err(MapError::field(
            file,
            "resolution",
            y.resolution,
            &format!("a resolution for which the map's extent is finite (origin {:?}, {width}×{height} cells)", grid.origin),
        ));
    }
    if grid.free_cells() == 0 {
        return Err(MapError::NoFreeCell {
            file: file.to_string(),
        });
    }
    if let Some(t) = target {
        if !extent.contains_rect(&t) {
            return Err(MapError::field(
                file,
                "target",
                format!("{:?} (off the map)", t.to_array()),
                &format!(
                    "a rectangle inside the map's extent {:?}",
                    extent.to_array()
                ),
            ));
        }
    }
    Ok(Map {
        source: file.to_string(),
        grid,
        target,
        mode,
        digest,
        files,
    })
}
