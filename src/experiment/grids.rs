//! The policy-grid and map files of a results folder (`trials/<label>/policy.<t>.csv`,
//! the map raster for policy plots).

use super::files;
use super::setup::MapRaster;
use super::spec::ExperimentError;
use super::trial::PolicyPoint;
use crate::env::Bounds;
use std::path::Path;

/// Writes a policy grid as CSV (`x,y,action,dx,dy`; empty where not free), via a
/// temporary file and a rename.
pub fn write_policy(path: &Path, points: &[PolicyPoint]) -> Result<(), ExperimentError> {
    files::replace(path, &policy_bytes(path, points)?)
}

/// A policy grid as the bytes of its CSV file.
pub(super) fn policy_bytes(
    path: &Path,
    points: &[PolicyPoint],
) -> Result<Vec<u8>, ExperimentError> {
    let mut w = csv::Writer::from_writer(Vec::new());
    for p in points {
        w.serialize(p).map_err(|e| ExperimentError::csv(path, e))?;
    }
    w.into_inner()
        .map_err(|e| ExperimentError::csv_into_inner(path, e))
}

/// Reads a policy grid written by [`write_policy`]; refuses an empty grid and
/// non-finite coordinates.
pub fn read_policy(path: &Path) -> Result<Vec<PolicyPoint>, ExperimentError> {
    let bytes = crate::input::read(path).map_err(|e| ExperimentError::io(path, e))?;
    parse_policy(&bytes).map_err(|why| ExperimentError::damaged(path, why))
}

/// Parses and checks the bytes of a policy-grid file.
pub(super) fn parse_policy(bytes: &[u8]) -> Result<Vec<PolicyPoint>, String> {
    let mut r = csv::Reader::from_reader(bytes);
    let header = r.headers().map_err(|e| e.to_string())?.clone();
    if header.iter().collect::<Vec<_>>() != ["x", "y", "action", "dx", "dy"] {
        return Err(
            "not a policy grid written by emrl (expected the header x,y,action,dx,dy)".into(),
        );
    }
    let points: Vec<PolicyPoint> = r
        .deserialize()
        .collect::<Result<_, _>>()
        .map_err(|e| e.to_string())?;
    if points.is_empty() {
        return Err("no grid points".into());
    }
    for (i, p) in points.iter().enumerate() {
        let finite = p.x.is_finite()
            && p.y.is_finite()
            && p.dx.is_none_or(f64::is_finite)
            && p.dy.is_none_or(f64::is_finite);
        if !finite {
            return Err(format!("row {}: non-finite value", i + 2));
        }
    }
    Ok(points)
}

/// Writes a map raster as CSV: a header `x0,y0,x1,y1,nx,ny,target_x0,target_y0,target_x1,target_y1`
/// line, then one line of `0`/`1` per row from the bottom (`1` = blocked).
pub fn write_map(path: &Path, map: &MapRaster) -> Result<(), ExperimentError> {
    let mut s = String::from("x0,y0,x1,y1,nx,ny,target_x0,target_y0,target_x1,target_y1\n");
    let ny = map.blocked.len();
    let nx = map.blocked.first().map_or(0, |r| r.len());
    let t = map
        .target
        .map(|t| t.map(|v| v.to_string()))
        .unwrap_or_else(|| std::array::from_fn(|_| String::new()));
    s += &format!(
        "{},{},{},{},{nx},{ny},{}\n",
        map.bounds.low[0],
        map.bounds.low[1],
        map.bounds.high[0],
        map.bounds.high[1],
        t.join(",")
    );
    for row in &map.blocked {
        s += &row
            .iter()
            .map(|b| if *b { "1" } else { "0" })
            .collect::<Vec<_>>()
            .join("");
        s.push('\n');
    }
    files::replace(path, s.as_bytes())
}

/// Reads a map written by [`write_map`].
pub fn read_map(path: &Path) -> Result<MapRaster, ExperimentError> {
    let text = crate::input::read_to_string(path).map_err(|e| ExperimentError::io(path, e))?;
    let bad = || ExperimentError::damaged(path, "not a map file written by emrl");
    let mut lines = text.lines().skip(1);
    let head: Vec<&str> = lines.next().ok_or_else(bad)?.split(',').collect();
    if head.len() != 10 {
        return Err(bad());
    }
    let f = |i: usize| head[i].parse::<f64>().map_err(|_| bad());
    let bounds = Bounds::new(vec![f(0)?, f(1)?], vec![f(2)?, f(3)?]);
    let target = if head[6].is_empty() {
        None
    } else {
        Some([f(6)?, f(7)?, f(8)?, f(9)?])
    };
    let blocked: Vec<Vec<bool>> = lines
        .map(|l| l.chars().map(|c| c == '1').collect())
        .collect();
    Ok(MapRaster {
        bounds,
        blocked,
        target,
    })
}
