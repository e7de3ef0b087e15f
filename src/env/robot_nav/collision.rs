//! Exact collision of a disc swept along a segment with an occupancy grid.
//!
//! The robot (a disc of radius `r`) moving straight from `a` to `b` touches an
//! obstacle cell iff the distance from the segment `ab` to the cell's square is
//! `<= r` (the swept disc is the segment's `r`-neighbourhood). Leaving the map is
//! hitting too: the disc must stay strictly inside the map's extent. Only the
//! cells in the segment's bounding box grown by `r` are visited, so a 1 m move at
//! 0.1 m resolution looks at no more than 15 × 15 cells and never allocates.

use super::map::{OccupancyGrid, Rect};

/// Squared distance from a point to a closed rectangle (0 inside).
#[inline]
pub fn point_rect_dist2(px: f64, py: f64, r: &Rect) -> f64 {
    let dx = (r.xmin - px).max(0.0).max(px - r.xmax);
    let dy = (r.ymin - py).max(0.0).max(py - r.ymax);
    dx * dx + dy * dy
}

/// Squared distance from a point to the segment `a b` (a point if `a == b`).
#[inline]
pub fn point_segment_dist2(px: f64, py: f64, a: [f64; 2], b: [f64; 2]) -> f64 {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let len2 = dx * dx + dy * dy;
    let t = if len2 > 0.0 {
        (((px - a[0]) * dx + (py - a[1]) * dy) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let (qx, qy) = (a[0] + t * dx - px, a[1] + t * dy - py);
    qx * qx + qy * qy
}

/// Whether the segment `a b` meets the closed rectangle (Liang–Barsky clipping).
#[inline]
pub fn segment_meets_rect(a: [f64; 2], b: [f64; 2], r: &Rect) -> bool {
    let (mut t0, mut t1) = (0.0_f64, 1.0_f64);
    for (p, d, lo, hi) in [
        (a[0], b[0] - a[0], r.xmin, r.xmax),
        (a[1], b[1] - a[1], r.ymin, r.ymax),
    ] {
        if d == 0.0 {
            if p < lo || p > hi {
                return false;
            }
        } else {
            let (mut ta, mut tb) = ((lo - p) / d, (hi - p) / d);
            if ta > tb {
                std::mem::swap(&mut ta, &mut tb);
            }
            t0 = t0.max(ta);
            t1 = t1.min(tb);
            if t0 > t1 {
                return false;
            }
        }
    }
    true
}

/// Squared distance between the segment `a b` and a closed rectangle. For two
/// disjoint convex sets in the plane the closest pair has a vertex of one of
/// them, so it is the least of the end points' distances to the rectangle and
/// the corners' distances to the segment.
pub fn segment_rect_dist2(a: [f64; 2], b: [f64; 2], r: &Rect) -> f64 {
    if segment_meets_rect(a, b, r) {
        return 0.0;
    }
    let mut d = point_rect_dist2(a[0], a[1], r).min(point_rect_dist2(b[0], b[1], r));
    for (cx, cy) in [
        (r.xmin, r.ymin),
        (r.xmax, r.ymin),
        (r.xmin, r.ymax),
        (r.xmax, r.ymax),
    ] {
        d = d.min(point_segment_dist2(cx, cy, a, b));
    }
    d
}

/// Whether a disc of `radius` swept from `a` to `b` touches an obstacle cell of
/// `grid` or reaches the map's edge (distance `<= radius` counts as touching).
/// With `a == b` this is the static test "the robot does not fit at `a`".
pub fn sweep_hits(grid: &OccupancyGrid, a: [f64; 2], b: [f64; 2], radius: f64) -> bool {
    if !(a.iter().chain(b.iter()).all(|v| v.is_finite())) {
        return true;
    }
    let ext = grid.extent();
    let (xlo, xhi) = (a[0].min(b[0]), a[0].max(b[0]));
    let (ylo, yhi) = (a[1].min(b[1]), a[1].max(b[1]));
    // The map's edge: the swept disc's extreme points lie at the end points ± radius.
    if xlo - ext.xmin <= radius
        || ext.xmax - xhi <= radius
        || ylo - ext.ymin <= radius
        || ext.ymax - yhi <= radius
    {
        return true;
    }
    let res = grid.resolution();
    let [ox, oy] = grid.origin();
    let r2 = radius * radius;
    // Cells whose squares meet the bounding box grown by the radius (clamped to
    // the grid; all of it lies inside the map here).
    let cell = |v: f64, o: f64, n: usize| (((v - o) / res).floor().max(0.0) as usize).min(n - 1);
    let (ix0, ix1) = (
        cell(xlo - radius, ox, grid.width()),
        cell(xhi + radius, ox, grid.width()),
    );
    let (iy0, iy1) = (
        cell(ylo - radius, oy, grid.height()),
        cell(yhi + radius, oy, grid.height()),
    );
    for iy in iy0..=iy1 {
        for ix in ix0..=ix1 {
            if grid.is_occupied(ix, iy) && segment_rect_dist2(a, b, &grid.cell_rect(ix, iy)) <= r2 {
                return true;
            }
        }
    }
    false
}

#[cfg(test)]
mod tests {
    use super::*;

    fn unit() -> Rect {
        Rect {
            xmin: 0.0,
            ymin: 0.0,
            xmax: 1.0,
            ymax: 1.0,
        }
    }

    #[test]
    fn segment_rect_distance_closed_forms() {
        let r = unit();
        // Crossing the square: 0.
        assert_eq!(segment_rect_dist2([-1.0, 0.5], [2.0, 0.5], &r), 0.0);
        // Parallel above it at height 1.5: 0.5².
        assert!((segment_rect_dist2([-1.0, 1.5], [2.0, 1.5], &r) - 0.25).abs() < 1e-12);
        // Passing a corner diagonally: the line x + y = 2.5 is (2.5 - 2)/√2 from (1, 1).
        let d = segment_rect_dist2([2.5, 0.0], [0.0, 2.5], &r).sqrt();
        assert!((d - 0.5 / 2f64.sqrt()).abs() < 1e-12, "{d}");
        // End point nearest: segment ending at (3, 0.5) from (5, 0.5) is 2 away.
        assert!((segment_rect_dist2([5.0, 0.5], [3.0, 0.5], &r) - 4.0).abs() < 1e-12);
        // Degenerate segment inside.
        assert_eq!(segment_rect_dist2([0.5, 0.5], [0.5, 0.5], &r), 0.0);
        // Agreement with a dense sampling of the segment and the square's boundary.
        let cases = [
            ([-0.7, 2.1], [1.9, 1.3]),
            ([1.2, -0.4], [2.2, 0.9]),
            ([-2.0, -1.0], [-0.5, 3.0]),
        ];
        for (a, b) in cases {
            let exact = segment_rect_dist2(a, b, &r);
            let mut dense = f64::INFINITY;
            for i in 0..=2000 {
                let t = i as f64 / 2000.0;
                let (px, py) = (a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1]));
                dense = dense.min(point_rect_dist2(px, py, &r));
            }
            assert!(
                exact <= dense + 1e-12 && dense - exact < 1e-5,
                "{a:?}->{b:?}: exact {exact}, dense {dense}"
            );
        }
    }
}
