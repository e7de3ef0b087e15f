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
//!
//! The parts: `yaml` reads the YAML's keys, `raster` decodes the image and
//! classifies its pixels, `grid` holds the loaded grid's geometry; this module
//! checks the values and puts them together.

mod grid;
mod raster;
mod yaml;

pub use grid::{OccupancyGrid, Rect};

use crate::env::domain::InputFile;
use std::path::{Path, PathBuf};
use yaml::MapYaml;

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

/// The deepest nesting of flow brackets (`[`, `{`) a map YAML may have. A map needs 1
/// (`origin: [x, y, θ]`); the YAML scanner takes time quadratic in the depth before
/// its own recursion limit (128) refuses it (a 200 KB file of nested brackets: 46 s),
/// so deeper files are refused by a linear scan first.
pub const MAX_YAML_NESTING: usize = 32;

/// How pixel values turn into occupancy (ROS map_server's `mode`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MapMode {
    Trinary,
    Scale,
    Raw,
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
    let pixels = raster::decode_image(&bytes, y.width, y.height, &y.image, file)?;
    let (width, height) = (pixels.width, pixels.height);
    let blocked = pixels.blocked(mode, negate, y.free_thresh);
    let grid = OccupancyGrid::from_cells(
        width,
        height,
        y.resolution,
        [y.origin[0], y.origin[1]],
        blocked,
    );
    let extent = grid.extent();
    if !(extent.xmax.is_finite() && extent.ymax.is_finite()) {
        return Err(MapError::field(
            file,
            "resolution",
            y.resolution,
            &format!("a resolution for which the map's extent is finite (origin {:?}, {width}×{height} cells)", grid.origin()),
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
