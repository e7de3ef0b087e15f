//! Plots, read from results files: learning curves and policy maps (PNG and SVG).
//!
//! Text is drawn with DejaVu Sans, embedded in the binary (`assets/DejaVuSans.ttf`,
//! Bitstream Vera licence in `assets/DejaVuSans-LICENSE.txt`) and registered with
//! plotters' `ab_glyph` backend, so plots render on machines without system fonts.

use crate::experiment::results::Curve;
use crate::experiment::runner::{MapRaster, PolicyPoint};
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::Path;
use std::sync::Once;

const FONT: &[u8] = include_bytes!(concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/assets/DejaVuSans.ttf"
));
const FAMILY: &str = "sans-serif";

/// Errors of plotting.
#[derive(Debug, thiserror::Error)]
#[error("plot {path}: {message}")]
pub struct PlotError {
    pub path: String,
    pub message: String,
}

fn err(path: &Path, e: impl std::fmt::Display) -> PlotError {
    PlotError {
        path: path.display().to_string(),
        message: e.to_string(),
    }
}

/// Registers the embedded font (once per process).
pub fn register_fonts() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        for style in [FontStyle::Normal, FontStyle::Bold] {
            // The embedded font is a valid TrueType file; a failure here is a build defect.
            plotters::style::register_font(FAMILY, style, FONT)
                .unwrap_or_else(|_| panic!("embedded DejaVuSans.ttf is not a valid font"));
        }
    });
}

/// Colours of the methods, in order (colour-blind-safe Okabe–Ito palette).
const PALETTE: [RGBColor; 8] = [
    RGBColor(0, 114, 178),
    RGBColor(213, 94, 0),
    RGBColor(0, 158, 115),
    RGBColor(204, 121, 167),
    RGBColor(230, 159, 0),
    RGBColor(86, 180, 233),
    RGBColor(0, 0, 0),
    RGBColor(240, 228, 66),
];

/// Draws learning curves to `<stem>.png` and `<stem>.svg`.
/// The legend goes to the upper right when `legend_upper` (curves that fall, like
/// errors), else to the lower right (curves that rise, like returns).
pub fn plot_curves(
    stem: &Path,
    title: &str,
    y_label: &str,
    curves: &[Curve],
    legend_upper: bool,
) -> Result<(), PlotError> {
    register_fonts();
    let png = stem.with_extension("png");
    let svg = stem.with_extension("svg");
    write_png(&png, (900, 560), |root| {
        draw_curves(root, title, y_label, curves, legend_upper)
    })?;
    write_svg(&svg, (900, 560), |root| {
        draw_curves(root, title, y_label, curves, legend_upper)
    })
}

/// Draws a PNG of `size` in memory, then writes it ([`replace_plot`]).
fn write_png(
    path: &Path,
    (w, h): (u32, u32),
    draw: impl FnOnce(&DrawingArea<BitMapBackend<'_>, Shift>) -> Result<(), String>,
) -> Result<(), PlotError> {
    let mut pixels = vec![0u8; w as usize * h as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut pixels, (w, h)).into_drawing_area();
        draw(&root).map_err(|e| err(path, e))?;
        root.present().map_err(|e| err(path, e))?;
    }
    let mut png = Vec::new();
    {
        use image::ImageEncoder;
        image::codecs::png::PngEncoder::new(&mut png)
            .write_image(&pixels, w, h, image::ExtendedColorType::Rgb8)
            .map_err(|e| err(path, format!("cannot encode the PNG: {e}")))?;
    }
    replace_plot(path, &png)
}

/// Draws an SVG of `size` in memory, then writes it ([`replace_plot`]).
fn write_svg(
    path: &Path,
    size: (u32, u32),
    draw: impl FnOnce(&DrawingArea<SVGBackend<'_>, Shift>) -> Result<(), String>,
) -> Result<(), PlotError> {
    let mut text = String::new();
    {
        let root = SVGBackend::with_string(&mut text, size).into_drawing_area();
        draw(&root).map_err(|e| err(path, e))?;
        root.present().map_err(|e| err(path, e))?;
    }
    replace_plot(path, text.as_bytes())
}

/// Writes a drawn plot through a new temporary file's handle and renames it over
/// `path` ([`crate::experiment::files::replace`]), so a failed write leaves the earlier
/// plot as it was and an error names `path`, not the temporary file.
fn replace_plot(path: &Path, bytes: &[u8]) -> Result<(), PlotError> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        if !dir.is_dir() {
            return Err(err(
                path,
                format!("the folder {} does not exist", dir.display()),
            ));
        }
    }
    // A link or a special file at `path` is refused; the temporary file is made new
    // (never through a link) and written through its handle only.
    crate::experiment::files::replace(path, bytes).map_err(|e| match e {
        crate::experiment::ExperimentError::NotRegular { kind, .. } => err(
            path,
            format!(
                "is {kind}; emrl writes only to a regular file or a new name, never \
                 through a link or into a special file: remove it, or choose another path"
            ),
        ),
        crate::experiment::ExperimentError::Io { cause, .. } => err(path, cause),
        e => err(path, e),
    })
}

fn draw_curves<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
    y_label: &str,
    curves: &[Curve],
    legend_upper: bool,
) -> Result<(), String>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let n = curves
        .iter()
        .map(|c| c.mean.len())
        .max()
        .unwrap_or(1)
        .max(2);
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for c in curves {
        for v in c.lo.iter().chain(&c.hi).chain(&c.mean) {
            if v.is_finite() {
                lo = lo.min(*v);
                hi = hi.max(*v);
            }
        }
    }
    if !lo.is_finite() {
        (lo, hi) = (0.0, 1.0);
    }
    if hi - lo < 1e-9 {
        (lo, hi) = (lo - 1.0, hi + 1.0);
    }
    let pad = 0.05 * (hi - lo);
    // Tick labels with as many decimals as the range needs.
    let prec = match hi - lo {
        r if r >= 50.0 => 0,
        r if r >= 5.0 => 1,
        r if r >= 0.5 => 2,
        _ => 3,
    };
    let mut chart = ChartBuilder::on(root)
        .caption(title, (FAMILY, 20))
        .margin(12)
        .x_label_area_size(45)
        .y_label_area_size(70)
        .build_cartesian_2d(1f64..n as f64, (lo - pad)..(hi + pad))
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .x_desc("episode")
        .y_desc(y_label)
        .x_label_formatter(&|x| format!("{x:.0}"))
        .y_label_formatter(&|y| format!("{y:.prec$}"))
        .label_style((FAMILY, 14))
        .axis_desc_style((FAMILY, 15))
        .light_line_style(RGBColor(235, 235, 235))
        .draw()
        .map_err(|e| e.to_string())?;
    for (i, c) in curves.iter().enumerate() {
        let col = PALETTE[i % PALETTE.len()];
        let pts = |v: &[f64]| -> Vec<(f64, f64)> {
            v.iter()
                .enumerate()
                .filter(|(_, y)| y.is_finite())
                .map(|(e, y)| ((e + 1) as f64, *y))
                .collect()
        };
        let mut band = pts(&c.lo);
        band.extend(pts(&c.hi).into_iter().rev());
        if band.len() >= 3 {
            chart
                .draw_series(std::iter::once(Polygon::new(band, col.mix(0.18).filled())))
                .map_err(|e| e.to_string())?;
        }
        chart
            .draw_series(LineSeries::new(pts(&c.mean), col.stroke_width(2)))
            .map_err(|e| e.to_string())?
            .label(c.label.clone())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], col.stroke_width(3)));
    }
    chart
        .configure_series_labels()
        .label_font((FAMILY, 14))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .position(if legend_upper {
            SeriesLabelPosition::UpperRight
        } else {
            SeriesLabelPosition::LowerRight
        })
        .draw()
        .map_err(|e| e.to_string())?;
    Ok(())
}

/// Draws a policy map (obstacles, target, greedy-action arrows) to `<stem>.png` and `.svg`.
pub fn plot_policy(
    stem: &Path,
    title: &str,
    map: Option<&MapRaster>,
    points: &[PolicyPoint],
) -> Result<(), PlotError> {
    register_fonts();
    let png = stem.with_extension("png");
    let svg = stem.with_extension("svg");
    if points.is_empty() {
        return Err(err(&png, "no grid points to draw"));
    }
    let (x0, y0, x1, y1) = match map {
        Some(m) => (
            m.bounds.low[0],
            m.bounds.low[1],
            m.bounds.high[0],
            m.bounds.high[1],
        ),
        None => {
            let f = |g: fn(&PolicyPoint) -> f64, min: bool| {
                points.iter().map(g).fold(
                    if min {
                        f64::INFINITY
                    } else {
                        f64::NEG_INFINITY
                    },
                    |a, b| if min { a.min(b) } else { a.max(b) },
                )
            };
            (
                f(|p| p.x, true),
                f(|p| p.y, true),
                f(|p| p.x, false),
                f(|p| p.y, false),
            )
        }
    };
    if ![x0, y0, x1, y1].iter().all(|v| v.is_finite()) || x1 <= x0 || y1 <= y0 {
        return Err(err(
            &png,
            format!("the grid spans no area (x {x0}..{x1}, y {y0}..{y1})"),
        ));
    }
    let w = 860u32;
    let h =
        ((w as f64 - 80.0) * (y1 - y0) / (x1 - x0).max(1e-9) + 90.0).clamp(200.0, 1400.0) as u32;
    write_png(&png, (w, h), |root| {
        draw_policy(root, title, map, points, (x0, y0, x1, y1))
    })?;
    write_svg(&svg, (w, h), |root| {
        draw_policy(root, title, map, points, (x0, y0, x1, y1))
    })
}

fn draw_policy<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
    map: Option<&MapRaster>,
    points: &[PolicyPoint],
    (x0, y0, x1, y1): (f64, f64, f64, f64),
) -> Result<(), String>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let mut chart = ChartBuilder::on(root)
        .caption(title, (FAMILY, 18))
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(45)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc("x (m)")
        .y_desc("y (m)")
        .label_style((FAMILY, 13))
        .axis_desc_style((FAMILY, 14))
        .draw()
        .map_err(|e| e.to_string())?;
    let grey = RGBColor(90, 90, 90);
    if let Some(m) = map {
        let ny = m.blocked.len();
        let nx = m.blocked.first().map_or(0, |r| r.len());
        if nx > 0 && ny > 0 {
            let (cw, ch) = ((x1 - x0) / nx as f64, (y1 - y0) / ny as f64);
            // One rectangle per run of blocked cells in a row (rows from the bottom).
            let mut rects = Vec::new();
            for (iy, row) in m.blocked.iter().enumerate() {
                let mut ix = 0;
                while ix < row.len() {
                    if row[ix] {
                        let start = ix;
                        while ix < row.len() && row[ix] {
                            ix += 1;
                        }
                        let ya = y0 + iy as f64 * ch;
                        rects.push(Rectangle::new(
                            [(x0 + start as f64 * cw, ya), (x0 + ix as f64 * cw, ya + ch)],
                            grey.filled(),
                        ));
                    } else {
                        ix += 1;
                    }
                }
            }
            chart.draw_series(rects).map_err(|e| e.to_string())?;
        }
        if let Some([tx0, ty0, tx1, ty1]) = m.target {
            chart
                .draw_series(std::iter::once(Rectangle::new(
                    [(tx0, ty0), (tx1, ty1)],
                    RGBColor(0, 170, 60).filled(),
                )))
                .map_err(|e| e.to_string())?;
        }
    }
    // Arrow length: 70% of the grid spacing.
    let mut xs: Vec<f64> = points.iter().map(|p| p.x).collect();
    xs.sort_by(f64::total_cmp);
    xs.dedup();
    let spacing = if xs.len() > 1 {
        xs[1] - xs[0]
    } else {
        (x1 - x0) / 10.0
    };
    let len = 0.7 * spacing;
    let blue = RGBColor(0, 80, 200);
    for p in points {
        let (Some(dx), Some(dy)) = (p.dx, p.dy) else {
            if p.action.is_some() {
                chart
                    .draw_series(std::iter::once(Circle::new((p.x, p.y), 2, blue.filled())))
                    .map_err(|e| e.to_string())?;
            }
            continue;
        };
        let norm = (dx * dx + dy * dy).sqrt().max(1e-12);
        let (ux, uy) = (dx / norm, dy / norm);
        let (ax, ay) = (p.x - ux * len * 0.5, p.y - uy * len * 0.5);
        let (bx, by) = (p.x + ux * len * 0.5, p.y + uy * len * 0.5);
        let head = 0.35 * len;
        let rot = |c: f64, s: f64| (bx - head * (ux * c - uy * s), by - head * (uy * c + ux * s));
        let (c, s) = (0.5f64.cos(), 0.5f64.sin());
        let h1 = rot(c, s);
        let h2 = rot(c, -s);
        chart
            .draw_series([
                PathElement::new(vec![(ax, ay), (bx, by)], blue.stroke_width(1)),
                PathElement::new(vec![h1, (bx, by), h2], blue.stroke_width(1)),
            ])
            .map_err(|e| e.to_string())?;
    }
    Ok(())
}

/// Draws every plot of a finished experiment from its results directory:
/// `curve.png/.svg` from `episodes.csv` (+ `summary.json` for the measure and
/// method order), and `policy-<label>.png/.svg` from each `policy-<label>.csv`
/// (with `map.csv` when present). Returns the files written.
pub fn plot_results(
    dir: &Path,
) -> Result<Vec<std::path::PathBuf>, crate::experiment::ExperimentError> {
    use crate::experiment::{files, results, runner, ExperimentError, Summary};
    // The plots are written into `dir`: a link there is not followed.
    files::check_folder(dir)?;
    let summary = Summary::read(&dir.join("summary.json"))?;
    let records = results::read_records(&dir.join("episodes.csv"))?;
    let curves = results::curves(&records, &summary.method_order, &summary.measure);
    let title = format!("{}: {}", summary.experiment, summary.title);
    let to_err = |e: PlotError| ExperimentError::Plot {
        path: e.path,
        message: e.message,
    };
    plot_curves(
        &dir.join("curve"),
        &title,
        &summary.measure.label(),
        &curves,
        !summary.measure.higher_is_better(),
    )
    .map_err(to_err)?;
    let mut written = vec![dir.join("curve.png"), dir.join("curve.svg")];
    let map_path = dir.join("map.csv");
    let map = if map_path.exists() {
        Some(runner::read_map(&map_path)?)
    } else {
        None
    };
    for label in &summary.method_order {
        let p = dir.join(format!("policy-{label}.csv"));
        if p.exists() {
            let points = runner::read_policy(&p)?;
            let t = format!(
                "{}: greedy policy of {label} after {} episodes (trial 0)",
                summary.experiment, summary.episodes
            );
            plot_policy(
                &dir.join(format!("policy-{label}")),
                &t,
                map.as_ref(),
                &points,
            )
            .map_err(to_err)?;
            written.push(dir.join(format!("policy-{label}.png")));
            written.push(dir.join(format!("policy-{label}.svg")));
        }
    }
    Ok(written)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::Bounds;

    #[test]
    fn curves_and_policy_render_valid_png_and_svg() {
        let dir = tempfile::tempdir().unwrap();
        let c = Curve {
            label: "a".into(),
            mean: vec![1.0, 2.0, 3.0],
            lo: vec![0.5, 1.5, 2.5],
            hi: vec![1.5, 2.5, 3.5],
        };
        plot_curves(&dir.path().join("curve"), "t", "y", &[c], false).unwrap();
        let png = std::fs::read(dir.path().join("curve.png")).unwrap();
        assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
        image::load_from_memory(&png).unwrap();
        let svg = std::fs::read_to_string(dir.path().join("curve.svg")).unwrap();
        assert!(
            svg.starts_with("<svg")
                && svg.contains("episode")
                && svg.trim_end().ends_with("</svg>")
        );
        let map = MapRaster {
            bounds: Bounds::new(vec![0.0, 0.0], vec![4.0, 2.0]),
            blocked: vec![vec![false, true], vec![false, false]],
            target: Some([3.0, 1.0, 4.0, 2.0]),
        };
        let pts = vec![
            PolicyPoint {
                x: 1.0,
                y: 0.5,
                action: Some(0),
                dx: Some(1.0),
                dy: Some(0.0),
            },
            PolicyPoint {
                x: 3.0,
                y: 0.5,
                action: None,
                dx: None,
                dy: None,
            },
        ];
        plot_policy(&dir.path().join("policy-a"), "p", Some(&map), &pts).unwrap();
        image::load_from_memory(&std::fs::read(dir.path().join("policy-a.png")).unwrap()).unwrap();
        let svg = std::fs::read_to_string(dir.path().join("policy-a.svg")).unwrap();
        // The target is drawn in its green; the arrow as polylines.
        assert!(
            svg.contains("#00AA3C") && svg.contains("<polyline"),
            "{svg}"
        );
    }
}
