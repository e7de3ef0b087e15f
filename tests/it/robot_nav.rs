//! `robot-nav`: map loading (shipped and user maps), exact swept-disc collision,
//! the episode rules, starts, reproducibility, noise, and every bad-input error.

use std::path::{Path, PathBuf};

use emrl::env::robot_nav::collision::sweep_hits;
use emrl::env::robot_nav::{
    load_map, resolve_map, MapError, OccupancyGrid, Rect, RobotNav, RobotNavError, RobotNavParams,
    HIT_REWARD, STEP_REWARD,
};
use emrl::env::{EnvError, Environment};
use emrl::seed::rng_from_seed;
use rand::Rng as _;

// Actions.
const N: usize = 0;
const NE: usize = 1;
const E: usize = 2;
const S: usize = 4;
const W: usize = 6;

/// Writes a binary PGM whose cell `(ix, iy)` (iy = 0 at the bottom) has grey
/// value `value(ix, iy)`; the image's first row is the top (largest y).
fn write_pgm(path: &Path, w: usize, h: usize, value: impl Fn(usize, usize) -> u8) {
    let mut bytes = format!("P5\n{w} {h}\n255\n").into_bytes();
    for row in 0..h {
        for ix in 0..w {
            bytes.push(value(ix, h - 1 - row));
        }
    }
    std::fs::write(path, bytes).unwrap();
}

#[cfg(feature = "png")]
fn write_png(path: &Path, w: usize, h: usize, value: impl Fn(usize, usize) -> u8) {
    let mut img = image::GrayImage::new(w as u32, h as u32);
    for row in 0..h {
        for ix in 0..w {
            img.put_pixel(ix as u32, row as u32, image::Luma([value(ix, h - 1 - row)]));
        }
    }
    img.save(path).unwrap();
}

fn write_yaml(path: &Path, image: &str, extra: &str) {
    let text = format!(
        "image: {image}\nresolution: 0.1\norigin: [0.0, 0.0, 0.0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n{extra}"
    );
    std::fs::write(path, text).unwrap();
}

/// A 10 m × 6 m map at 0.1 m: free inside, with a one-cell wall at ix = 50
/// (x ∈ [5.0, 5.1]) for iy < 40 (y < 4), a 1 m × 1 m block [2, 3] × [4, 5], and
/// no border (free up to the map's edge). Target [8, 4] – [9.5, 5.5].
fn test_room(dir: &Path) -> PathBuf {
    write_pgm(&dir.join("room.pgm"), 100, 60, |ix, iy| {
        let wall = ix == 50 && iy < 40;
        let block = (20..30).contains(&ix) && (40..50).contains(&iy);
        if wall || block {
            0
        } else {
            254
        }
    });
    let yaml = dir.join("room.yaml");
    write_yaml(&yaml, "room.pgm", "target: [8.0, 4.0, 9.5, 5.5]\n");
    yaml
}

fn room_env(dir: &Path, f: impl FnOnce(&mut RobotNavParams)) -> RobotNav {
    let mut p = RobotNavParams {
        map: test_room(dir).display().to_string(),
        ..RobotNavParams::default()
    };
    f(&mut p);
    let mut env = p.build(1).unwrap();
    env.reset(Some(1));
    env
}

#[test]
fn shipped_maps_load_with_their_size_bounds_and_a_free_target() {
    for (name, target) in [
        ("s1", [16.0, 9.0, 18.0, 11.0]),
        ("s2", [13.5, 11.0, 15.5, 13.0]),
    ] {
        let map = resolve_map(name, None).unwrap();
        let g = &map.grid;
        assert_eq!((g.width(), g.height()), (200, 150), "{name}");
        assert_eq!(g.resolution(), 0.1);
        assert_eq!(g.origin(), [0.0, 0.0]);
        assert_eq!(map.target.unwrap().to_array(), target);
        let env = RobotNavParams {
            map: name.into(),
            ..RobotNavParams::default()
        }
        .build(0)
        .unwrap();
        assert_eq!(env.bounds().low, vec![0.0, 0.0]);
        assert!(
            (env.bounds().high[0] - 20.0).abs() < 1e-9
                && (env.bounds().high[1] - 15.0).abs() < 1e-9
        );
        assert_eq!(env.map_bounds(), g.extent());
        assert_eq!(env.target().to_array(), target);
        assert_eq!(env.num_actions(), 8);
        assert_eq!(env.time_limit(), Some(100));
        assert_eq!(env.name(), "robot-nav");
        // The whole target rectangle is free, with room for the robot at its centre.
        let t = env.target();
        let (cx0, cy0) = g.cell_of(t.xmin + 1e-6, t.ymin + 1e-6).unwrap();
        let (cx1, cy1) = g.cell_of(t.xmax - 1e-6, t.ymax - 1e-6).unwrap();
        for iy in cy0..=cy1 {
            for ix in cx0..=cx1 {
                assert!(
                    !g.is_occupied(ix, iy),
                    "{name}: target cell ({ix}, {iy}) occupied"
                );
            }
        }
        assert!(env
            .config()
            .fits((t.xmin + t.xmax) / 2.0, (t.ymin + t.ymax) / 2.0));
        // Between 40 % and 95 % of the map is free: obstacles exist, space too.
        let free = g.free_cells() as f64 / (200.0 * 150.0);
        assert!(free > 0.4 && free < 0.95, "{name}: free fraction {free}");
    }
    // Known features: S1's unknown outside corner, a block, open floor; S2's walls and gaps.
    let s1 = resolve_map("s1", None).unwrap().grid;
    let at = |g: &OccupancyGrid, x: f64, y: f64| {
        let (ix, iy) = g.cell_of(x, y).unwrap();
        g.is_occupied(ix, iy)
    };
    assert!(at(&s1, 0.05, 0.05)); // outside the stadium: unknown, an obstacle
    assert!(at(&s1, 0.35, 7.5)); // the stadium's wall
    assert!(at(&s1, 4.75, 4.0)); // block A
    assert!(!at(&s1, 2.0, 7.5));
    let s2 = resolve_map("s2", None).unwrap().grid;
    assert!(at(&s2, 6.1, 5.0)); // the left wall
    assert!(!at(&s2, 6.1, 13.0)); // its gap at the top
    assert!(at(&s2, 12.1, 10.0)); // the right wall
    assert!(!at(&s2, 12.1, 2.0)); // its gap at the bottom
}

#[test]
fn shipped_map_files_match_the_built_in_ones() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("maps");
    for name in ["s1", "s2"] {
        let from_file = load_map(&root.join(format!("{name}.yaml"))).unwrap();
        let built_in = resolve_map(name, None).unwrap();
        assert_eq!(from_file.grid, built_in.grid);
        assert_eq!(from_file.target, built_in.target);
    }
}

/// A user map, 30 × 20 cells, origin (−1.5, 2): an obstacle at the image's top-left
/// pixel, an unknown pixel, a free rest, a black bottom row.
#[cfg(feature = "png")]
fn user_value(ix: usize, iy: usize) -> u8 {
    match (ix, iy) {
        (0, 19) => 0,   // image row 0, column 0: the map's top-left cell
        (5, 10) => 205, // unknown
        (_, 0) => 10,   // dark: occupied
        _ => 250,
    }
}

#[test]
#[cfg(feature = "png")]
fn user_maps_load_from_pgm_and_png_with_negate_0_and_1() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::create_dir(dir.path().join("img")).unwrap();
    let mut grids = Vec::new();
    for (ext, negate) in [("pgm", 0), ("png", 0), ("pgm", 1), ("png", 1)] {
        let image = format!("img/user_{negate}.{ext}");
        let value = move |ix, iy| {
            if negate == 1 {
                255 - user_value(ix, iy)
            } else {
                user_value(ix, iy)
            }
        };
        let path = dir.path().join(&image);
        if ext == "pgm" {
            write_pgm(&path, 30, 20, value);
        } else {
            write_png(&path, 30, 20, value);
        }
        let yaml = dir.path().join(format!("user_{negate}_{ext}.yaml"));
        std::fs::write(
            &yaml,
            format!(
                "image: {image}\nresolution: 0.25\norigin: [-1.5, 2.0, 0.0]\nnegate: {negate}\noccupied_thresh: 0.65\nfree_thresh: 0.196\nmode: trinary\n"
            ),
        )
        .unwrap();
        let map = load_map(&yaml).unwrap();
        let g = map.grid;
        assert_eq!(
            (g.width(), g.height(), g.resolution(), g.origin()),
            (30, 20, 0.25, [-1.5, 2.0])
        );
        assert_eq!(g.extent().to_array(), [-1.5, 2.0, 6.0, 7.0]);
        assert!(g.is_occupied(0, 19), "top-left pixel is the top-left cell");
        assert!(!g.is_occupied(0, 18) && !g.is_occupied(29, 19));
        assert!(g.is_occupied(5, 10), "unknown counts as an obstacle");
        assert!((0..30).all(|ix| g.is_occupied(ix, 0)));
        assert_eq!(g.free_cells(), 30 * 19 - 2);
        assert_eq!(map.target, None);
        // The cell at world (-1.5 + 0.25·5 + 0.1, 2 + 0.25·10 + 0.1) is the unknown one.
        assert_eq!(g.cell_of(-0.15, 4.6), Some((5, 10)));
        grids.push(g);
    }
    assert!(grids.windows(2).all(|w| w[0] == w[1]));

    // A map without a target in its YAML builds when the parameter gives one.
    let p = RobotNavParams {
        map: dir.path().join("user_1_png.yaml").display().to_string(),
        target: Some([4.0, 5.0, 5.5, 6.5]),
        ..RobotNavParams::default()
    };
    let mut env = p.build(3).unwrap();
    let s = env.reset(None);
    assert!(env.bounds().contains(&s));
    // A relative map path is resolved against the given base.
    let p = RobotNavParams {
        map: "user_0_pgm.yaml".into(),
        target: Some([4.0, 5.0, 5.5, 6.5]),
        ..RobotNavParams::default()
    };
    assert!(p.check_relative_to(Some(dir.path())).is_ok());
}

#[test]
#[cfg(feature = "png")]
fn raw_and_scale_modes_follow_ros() {
    let dir = tempfile::tempdir().unwrap();
    // raw: the grey value is the occupancy in percent; > 100 is unknown.
    write_pgm(&dir.path().join("raw.pgm"), 4, 1, |ix, _| {
        [0, 10, 100, 255][ix]
    });
    let yaml = dir.path().join("raw.yaml");
    write_yaml(&yaml, "raw.pgm", "mode: raw\n");
    let g = load_map(&yaml).unwrap().grid;
    assert_eq!(
        (0..4).map(|ix| g.is_occupied(ix, 0)).collect::<Vec<_>>(),
        [false, false, true, true]
    );
    // scale with alpha: a transparent pixel is unknown even if white.
    // An opaque mid-grey (p ≈ 0.5, an intermediate occupancy in ROS) is an obstacle.
    let mut img = image::RgbaImage::new(3, 1);
    img.put_pixel(0, 0, image::Rgba([255, 255, 255, 255]));
    img.put_pixel(1, 0, image::Rgba([255, 255, 255, 0]));
    img.put_pixel(2, 0, image::Rgba([128, 128, 128, 255]));
    img.save(dir.path().join("scale.png")).unwrap();
    let yaml = dir.path().join("scale.yaml");
    write_yaml(&yaml, "scale.png", "mode: scale\n");
    let g = load_map(&yaml).unwrap().grid;
    assert_eq!(
        (0..3).map(|ix| g.is_occupied(ix, 0)).collect::<Vec<_>>(),
        [false, true, true]
    );
    // trinary with alpha: the alpha channel is averaged in (ROS), so opaque white
    // is free, opaque black occupied, and transparent white (shade 3/4) unknown.
    let mut img = image::RgbaImage::new(3, 1);
    img.put_pixel(0, 0, image::Rgba([255, 255, 255, 255]));
    img.put_pixel(1, 0, image::Rgba([0, 0, 0, 255]));
    img.put_pixel(2, 0, image::Rgba([255, 255, 255, 0]));
    img.save(dir.path().join("rgba.png")).unwrap();
    let yaml = dir.path().join("rgba.yaml");
    write_yaml(&yaml, "rgba.png", "mode: trinary\n");
    let g = load_map(&yaml).unwrap().grid;
    assert_eq!(
        (0..3).map(|ix| g.is_occupied(ix, 0)).collect::<Vec<_>>(),
        [false, true, true]
    );
}

/// A 4 m × 4 m free grid at 0.1 m with the given blocked cells.
fn grid_with(blocked: impl Fn(usize, usize) -> bool) -> OccupancyGrid {
    let (w, h) = (40, 40);
    let cells = (0..h)
        .flat_map(|iy| (0..w).map(move |ix| (ix, iy)))
        .map(|(ix, iy)| blocked(ix, iy))
        .collect();
    OccupancyGrid::from_cells(w, h, 0.1, [0.0, 0.0], cells)
}

#[test]
fn a_one_cell_wall_blocks_a_move_whose_end_points_are_free() {
    let g = grid_with(|ix, _| ix == 20); // wall x ∈ [2.0, 2.1]
    let (a, b) = ([1.45, 2.0], [2.45, 2.0]);
    assert!(
        !sweep_hits(&g, a, a, 0.2) && !sweep_hits(&g, b, b, 0.2),
        "end points are free"
    );
    assert!(sweep_hits(&g, a, b, 0.2), "the move jumps through the wall");
    assert!(sweep_hits(&g, b, a, 0.2), "and back");
    // A point robot too.
    assert!(sweep_hits(&g, a, b, 0.0));
    // Through the environment: the robot stays where it was.
    let dir = tempfile::tempdir().unwrap();
    let mut env = room_env(dir.path(), |_| {});
    env.set_state(&[4.5, 2.0]).unwrap(); // the room's wall is x ∈ [5.0, 5.1]
    let o = env.step(E).unwrap();
    assert_eq!(
        (o.reward, o.terminated, o.truncated),
        (HIT_REWARD, true, false)
    );
    assert_eq!(o.observation, vec![4.5, 2.0]);
    assert_eq!(env.step(E), Err(EnvError::NeedsReset));
}

#[test]
fn a_diagonal_clipping_a_corner_hits_and_a_near_miss_does_not() {
    let g = grid_with(|ix, iy| (20..30).contains(&ix) && (20..30).contains(&iy)); // block [2, 3]²
    let s = std::f64::consts::FRAC_1_SQRT_2;
    // SE along x + y = 3.75: passes the corner (2, 2) at 0.25/√2 ≈ 0.177 < 0.2.
    let (a, b) = ([1.5, 2.25], [1.5 + s, 2.25 - s]);
    assert!(
        !sweep_hits(&g, a, a, 0.2) && !sweep_hits(&g, b, b, 0.2),
        "end points are free"
    );
    assert!(sweep_hits(&g, a, b, 0.2), "the swept disc clips the corner");
    // Along x + y = 3.7: 0.3/√2 ≈ 0.212 > 0.2, a near miss.
    let (a, b) = ([1.5, 2.2], [1.5 + s, 2.2 - s]);
    assert!(!sweep_hits(&g, a, b, 0.2));
    assert!(sweep_hits(&g, a, b, 0.22), "but a larger robot touches");
    // Touching counts: an axis move at exactly the radius from the block's face.
    assert!(sweep_hits(&g, [1.0, 1.75], [2.5, 1.75], 0.25));
    assert!(!sweep_hits(&g, [1.0, 1.74], [2.5, 1.74], 0.25));
    // Through the environment: NE past the room block's corner (3, 4) (block [2, 3] × [4, 5]).
    let dir = tempfile::tempdir().unwrap();
    let mut env = room_env(dir.path(), |_| {});
    // Along y = x + 0.75: passes (3, 4) at 0.25/√2 ≈ 0.177; the end point is 0.21 from the block.
    assert!(env.config().fits(2.5 + s, 3.25 + s));
    env.set_state(&[2.5, 3.25]).unwrap();
    let o = env.step(NE).unwrap();
    assert_eq!((o.reward, o.terminated), (HIT_REWARD, true));
    assert_eq!(o.observation, vec![2.5, 3.25]);
    // Parallel along y = x + 0.65, 0.35/√2 ≈ 0.247 from the corner: free.
    env.reset(None);
    env.set_state(&[2.5, 3.15]).unwrap();
    let o = env.step(NE).unwrap();
    assert_eq!((o.reward, o.terminated), (STEP_REWARD, false));
    assert!(
        (o.observation[0] - (2.5 + s)).abs() < 1e-12
            && (o.observation[1] - (3.15 + s)).abs() < 1e-12
    );
}

#[test]
fn collision_agrees_with_a_dense_reference() {
    // Random moves on S1 against a brute-force reference: dense samples along the
    // segment, each tested against every occupied cell nearby with the point test.
    let g = resolve_map("s1", None).unwrap().grid;
    let mut rng = rng_from_seed(5);
    let r = 0.2;
    let mut hits = 0;
    let mut disagreements = 0;
    for _ in 0..400 {
        let a = [rng.gen_range(1.0..19.0), rng.gen_range(1.0..14.0)];
        let th: f64 = rng.gen_range(0.0..std::f64::consts::TAU);
        let b = [a[0] + th.cos(), a[1] + th.sin()];
        let exact = sweep_hits(&g, a, b, r);
        let mut min_d = f64::INFINITY;
        for i in 0..=400 {
            let t = i as f64 / 400.0;
            let (px, py) = (a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1]));
            let (cx, cy) = ((px / 0.1) as usize, (py / 0.1) as usize);
            for iy in cy.saturating_sub(4)..(cy + 5).min(g.height()) {
                for ix in cx.saturating_sub(4)..(cx + 5).min(g.width()) {
                    let c = g.cell_rect(ix, iy);
                    if !g.is_occupied(ix, iy) {
                        continue;
                    }
                    let dx = (c.xmin - px).max(0.0).max(px - c.xmax);
                    let dy = (c.ymin - py).max(0.0).max(py - c.ymax);
                    min_d = min_d.min((dx * dx + dy * dy).sqrt());
                }
            }
        }
        hits += usize::from(exact);
        // Sampling overestimates the distance by at most half a sample spacing.
        if exact != (min_d <= r) && (min_d - r).abs() > 0.002 {
            disagreements += 1;
        }
    }
    assert_eq!(disagreements, 0);
    assert!(hits > 20 && hits < 380, "a mix of hits and misses: {hits}");
}

#[test]
fn reaching_the_target_terminates_with_minus_one_at_the_end_point() {
    let dir = tempfile::tempdir().unwrap();
    let mut env = room_env(dir.path(), |_| {});
    env.set_state(&[8.5, 3.3]).unwrap(); // target [8, 9.5] × [4, 5.5]
    let o = env.step(N).unwrap();
    assert_eq!(
        (o.reward, o.terminated, o.truncated),
        (STEP_REWARD, true, false)
    );
    assert!((o.observation[0] - 8.5).abs() < 1e-12 && (o.observation[1] - 4.3).abs() < 1e-12);
    assert_eq!(env.step(N), Err(EnvError::NeedsReset));
    // Crossing the target mid-move does not count: 1 m moves from y = 3.7 over a
    // thin target band [4.0, 4.2] end at y = 4.7, outside it.
    let mut env = room_env(dir.path(), |p| p.target = Some([8.0, 4.0, 9.5, 4.2]));
    env.set_state(&[8.5, 3.7]).unwrap();
    let o = env.step(N).unwrap();
    assert_eq!((o.reward, o.terminated), (STEP_REWARD, false));
    // Starting inside the target is refused.
    assert!(matches!(
        env.set_state(&[8.5, 4.1]),
        Err(EnvError::InvalidState { .. })
    ));
}

#[test]
fn leaving_the_map_is_a_hit() {
    let dir = tempfile::tempdir().unwrap();
    let mut env = room_env(dir.path(), |_| {});
    env.set_state(&[0.5, 3.0]).unwrap(); // the room has no border wall
    let o = env.step(W).unwrap();
    assert_eq!((o.reward, o.terminated), (HIT_REWARD, true));
    assert_eq!(o.observation, vec![0.5, 3.0]);
    // The disc must stay inside: the centre staying on the map is not enough.
    env.reset(None);
    env.set_state(&[1.1, 3.0]).unwrap();
    let o = env.step(W).unwrap(); // ends at x = 0.1 < radius
    assert_eq!((o.reward, o.terminated), (HIT_REWARD, true));
    env.reset(None);
    env.set_state(&[3.0, 0.9]).unwrap();
    assert_eq!(env.step(S).unwrap().reward, HIT_REWARD);
    assert!(env.set_state(&[3.0, 0.1]).is_err() && env.set_state(&[-1.0, 3.0]).is_err());
}

#[test]
fn the_time_limit_truncates_at_step_100() {
    let dir = tempfile::tempdir().unwrap();
    let mut env = room_env(dir.path(), |_| {});
    env.set_state(&[2.0, 2.0]).unwrap();
    for t in 1..=100 {
        let o = env.step(if t % 2 == 1 { E } else { W }).unwrap();
        assert_eq!(o.reward, STEP_REWARD);
        assert!(!o.terminated);
        assert_eq!(o.truncated, t == 100, "step {t}");
        assert_eq!(env.steps(), t);
    }
    assert_eq!(env.step(E), Err(EnvError::NeedsReset));
    // A different limit.
    let mut env = room_env(dir.path(), |p| p.time_limit = 3);
    env.set_state(&[2.0, 2.0]).unwrap();
    assert!(
        !env.step(E).unwrap().truncated
            && !env.step(W).unwrap().truncated
            && env.step(E).unwrap().truncated
    );
    assert_eq!(env.time_limit(), Some(3));
    // Stepping before any reset fails.
    let mut fresh = RobotNavParams::default().build(0).unwrap();
    assert_eq!(fresh.step(0), Err(EnvError::NeedsReset));
    assert!(matches!(
        fresh.step(8),
        Err(EnvError::InvalidAction {
            action: 8,
            num_actions: 8
        })
    ));
}

/// Independent check that the disc fits: every occupied cell is farther than r.
fn fits_brute(g: &OccupancyGrid, x: f64, y: f64, r: f64) -> bool {
    let e = g.extent();
    if x - e.xmin <= r || e.xmax - x <= r || y - e.ymin <= r || e.ymax - y <= r {
        return false;
    }
    for iy in 0..g.height() {
        for ix in 0..g.width() {
            let c = g.cell_rect(ix, iy);
            let dx = (c.xmin - x).max(0.0).max(x - c.xmax);
            let dy = (c.ymin - y).max(0.0).max(y - c.ymax);
            if g.is_occupied(ix, iy) && dx * dx + dy * dy <= r * r {
                return false;
            }
        }
    }
    true
}

#[test]
fn starts_are_never_in_obstacles_or_the_target_and_are_uniform() {
    for name in ["s1", "s2"] {
        let mut env = RobotNavParams {
            map: name.into(),
            ..RobotNavParams::default()
        }
        .build(11)
        .unwrap();
        let g = env.grid().clone();
        let t = env.target();
        for k in 0..300u64 {
            let s = env.reset(if k % 2 == 0 { Some(k) } else { None });
            assert!(
                fits_brute(&g, s[0], s[1], 0.2),
                "{name}: start {s:?} touches an obstacle"
            );
            assert!(!t.contains(s[0], s[1]), "{name}: start {s:?} in the target");
        }
    }
    // Uniformity on the room: the valid region is known, so is the mean of x.
    let dir = tempfile::tempdir().unwrap();
    let mut env = room_env(dir.path(), |_| {});
    let n = 20000;
    let mut left = 0usize;
    let (mut fx, mut fy) = (0.0, 0.0);
    for _ in 0..n {
        let s = env.reset(None);
        assert!(!env.target().contains(s[0], s[1]));
        left += usize::from(s[0] < 5.0);
        // The position within its 0.1 m cell is uniform too (mean 1/2, sd 1/√12).
        fx += (s[0] / 0.1).fract();
        fy += (s[1] / 0.1).fract();
    }
    let tol = 4.0 / (12.0 * n as f64).sqrt();
    assert!(
        (fx / n as f64 - 0.5).abs() < tol && (fy / n as f64 - 0.5).abs() < tol,
        "in-cell means {fx}, {fy}"
    );
    // Reference: the valid area left of x = 5 over the whole valid area, on a fine lattice.
    let g = env.grid().clone();
    let t = env.target();
    let (mut la, mut all) = (0usize, 0usize);
    for j in 0..300 {
        for i in 0..500 {
            let (x, y) = ((i as f64 + 0.5) * 0.02, (j as f64 + 0.5) * 0.02);
            if env.config().fits(x, y) && !t.contains(x, y) {
                all += 1;
                la += usize::from(x < 5.0);
            }
        }
    }
    assert!(fits_brute(&g, 2.0, 2.0, 0.2));
    let p = la as f64 / all as f64;
    let phat = left as f64 / n as f64;
    let se = (p * (1.0 - p) / n as f64).sqrt();
    assert!(
        (phat - p).abs() < 4.0 * se,
        "left fraction {phat}, expected {p} ± {se}"
    );
}

#[test]
fn episodes_are_reproducible_from_a_seed() {
    let run = |seed: u64, noise: f64| {
        let p = RobotNavParams {
            map: "s2".into(),
            length_noise: noise,
            heading_noise: noise,
            ..RobotNavParams::default()
        };
        let mut env = p.build(seed).unwrap();
        let mut actions = rng_from_seed(99);
        let mut trace = Vec::new();
        for ep in 0..20 {
            let mut s = env.reset(if ep == 0 { Some(seed) } else { None });
            trace.extend_from_slice(&s);
            loop {
                let o = env.step(actions.gen_range(0..8)).unwrap();
                trace.push(o.reward);
                s = o.observation;
                trace.extend_from_slice(&s);
                if o.terminated || o.truncated {
                    break;
                }
            }
        }
        trace
    };
    for noise in [0.0, 0.1] {
        assert_eq!(run(7, noise), run(7, noise));
        assert_ne!(run(7, noise), run(8, noise));
    }
    // Clones continue identically.
    let mut a = RobotNavParams {
        length_noise: 0.1,
        ..RobotNavParams::default()
    }
    .build(4)
    .unwrap();
    a.reset(None);
    let mut b = a.clone();
    for k in 0..50 {
        let (oa, ob) = (a.step(k % 8), b.step(k % 8));
        assert_eq!(oa, ob);
        if oa.map(|o| o.terminated || o.truncated).unwrap_or(true) {
            assert_eq!(a.reset(None), b.reset(None));
        }
    }
}

#[test]
fn noise_statistics_match_the_parameters() {
    let dir = tempfile::tempdir().unwrap();
    let (sl, sh) = (0.1, 0.05);
    let mut env = room_env(dir.path(), |p| {
        p.length_noise = sl;
        p.heading_noise = sh;
        p.time_limit = 1_000_000;
    });
    let n = 4000;
    let (mut len, mut len2, mut th, mut th2) = (0.0, 0.0, 0.0, 0.0);
    for _ in 0..n {
        env.set_state(&[2.0, 2.0]).unwrap();
        let o = env.step(N).unwrap();
        assert!(!o.terminated);
        let (dx, dy) = (o.observation[0] - 2.0, o.observation[1] - 2.0);
        let l = (dx * dx + dy * dy).sqrt();
        let a = dy.atan2(dx) - std::f64::consts::FRAC_PI_2;
        len += l;
        len2 += l * l;
        th += a;
        th2 += a * a;
    }
    let nf = n as f64;
    let (ml, mh) = (len / nf, th / nf);
    let (vl, vh) = (len2 / nf - ml * ml, th2 / nf - mh * mh);
    assert!((ml - 1.0).abs() < 4.0 * sl / nf.sqrt(), "mean length {ml}");
    assert!(mh.abs() < 4.0 * sh / nf.sqrt(), "mean heading error {mh}");
    // The sample std's standard error is about σ/√(2n).
    assert!(
        (vl.sqrt() - sl).abs() < 4.0 * sl / (2.0 * nf).sqrt(),
        "length std {}",
        vl.sqrt()
    );
    assert!(
        (vh.sqrt() - sh).abs() < 4.0 * sh / (2.0 * nf).sqrt(),
        "heading std {}",
        vh.sqrt()
    );
    // Without noise every move is exactly 1 m, diagonals included.
    let mut env = room_env(dir.path(), |_| {});
    for a in 0..8 {
        env.set_state(&[2.0, 2.0]).unwrap();
        let o = env.step(a).unwrap();
        let (dx, dy) = (o.observation[0] - 2.0, o.observation[1] - 2.0);
        assert!(((dx * dx + dy * dy).sqrt() - 1.0).abs() < 1e-12);
        let h = emrl::env::robot_nav::action_heading(a);
        assert!(
            (dx - h.cos()).abs() < 1e-12 && (dy - h.sin()).abs() < 1e-12,
            "action {a}: ({dx}, {dy})"
        );
    }
}

/// Breadth-first search over N/E/S/W moves (the lattice start + Z², exact) with
/// the environment's own collision and target rules: can the robot reach the
/// target from `s` within the time limit?
fn reachable(env: &RobotNav, s: [f64; 2]) -> bool {
    let c = env.config();
    let mut seen = std::collections::HashSet::new();
    let mut frontier = vec![(0i32, 0i32)];
    seen.insert((0, 0));
    for _depth in 0..c.time_limit() {
        let mut next = Vec::new();
        for (i, j) in frontier {
            let a = [s[0] + f64::from(i), s[1] + f64::from(j)];
            for (di, dj) in [(0, 1), (1, 0), (0, -1), (-1, 0)] {
                let (ni, nj) = (i + di, j + dj);
                let b = [s[0] + f64::from(ni), s[1] + f64::from(nj)];
                if seen.contains(&(ni, nj)) || c.move_hits(a, b) {
                    continue;
                }
                if c.target().contains(b[0], b[1]) {
                    return true;
                }
                seen.insert((ni, nj));
                next.push((ni, nj));
            }
        }
        frontier = next;
    }
    false
}

#[test]
fn the_target_is_reachable_from_every_start_on_the_shipped_maps() {
    for name in ["s1", "s2"] {
        let mut env = RobotNavParams {
            map: name.into(),
            ..RobotNavParams::default()
        }
        .build(21)
        .unwrap();
        let n = 300;
        let starts: Vec<Vec<f64>> = (0..n).map(|_| env.reset(None)).collect();
        let stuck: Vec<&Vec<f64>> = starts
            .iter()
            .filter(|s| !reachable(&env, [s[0], s[1]]))
            .collect();
        assert!(
            stuck.is_empty(),
            "{name}: target unreachable from {} of {n} starts, e.g. {:?}",
            stuck.len(),
            stuck.first()
        );
    }
}

#[test]
fn s2_forces_a_detour() {
    // From the left room the straight line to the target crosses walls; the
    // shortest axis-move path is much longer than the straight distance.
    let env = RobotNavParams {
        map: "s2".into(),
        ..RobotNavParams::default()
    }
    .build(0)
    .unwrap();
    let c = env.config();
    let s = [2.5, 2.5];
    let t = env.target();
    let straight = ((t.xmin - s[0]).powi(2) + (t.ymin - s[1]).powi(2)).sqrt();
    // Shortest path length by BFS (as above, counting depth).
    let mut seen = std::collections::HashSet::from([(0i32, 0i32)]);
    let mut frontier = vec![(0i32, 0i32)];
    let mut depth = 0;
    'outer: loop {
        depth += 1;
        assert!(depth <= 100, "unreachable");
        let mut next = Vec::new();
        for (i, j) in frontier {
            for (di, dj) in [(0, 1), (1, 0), (0, -1), (-1, 0)] {
                let (ni, nj) = (i + di, j + dj);
                let a = [s[0] + f64::from(i), s[1] + f64::from(j)];
                let b = [s[0] + f64::from(ni), s[1] + f64::from(nj)];
                if !seen.insert((ni, nj)) || c.move_hits(a, b) {
                    continue;
                }
                if t.contains(b[0], b[1]) {
                    break 'outer;
                }
                next.push((ni, nj));
            }
        }
        frontier = next;
    }
    assert!(
        f64::from(depth) > 2.0 * straight,
        "path {depth} steps, straight line {straight:.1} m"
    );
}

// ---------- bad input ----------

fn map_err(r: Result<RobotNav, RobotNavError>) -> MapError {
    match r {
        Err(RobotNavError::Map(e)) => e,
        other => panic!("expected a map error, got {other:?}"),
    }
}

fn build_yaml(path: &Path) -> Result<RobotNav, RobotNavError> {
    RobotNavParams {
        map: path.display().to_string(),
        target: Some([1.0, 1.0, 2.0, 2.0]),
        ..RobotNavParams::default()
    }
    .build(0)
}

#[test]
fn bad_maps_give_errors_naming_the_file_and_field() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    write_pgm(&d.join("ok.pgm"), 40, 40, |_, _| 254);

    // Missing YAML.
    let e = map_err(build_yaml(&d.join("nope.yaml")));
    assert!(
        matches!(&e, MapError::Read { file, .. } if file.ends_with("nope.yaml")),
        "{e}"
    );
    // Missing image: the error names the image's path.
    let y = d.join("missing.yaml");
    write_yaml(&y, "gone.pgm", "");
    let e = map_err(build_yaml(&y));
    assert!(
        matches!(&e, MapError::ImageRead { file, image, message } if file.ends_with("missing.yaml") && image == "gone.pgm" && message.contains("gone.pgm")),
        "{e}"
    );
    // An image that is not an image, and one in a format other than PGM/PNG.
    std::fs::write(d.join("text.pgm"), b"this is not an image").unwrap();
    let y = d.join("text.yaml");
    write_yaml(&y, "text.pgm", "");
    let e = map_err(build_yaml(&y));
    assert!(
        matches!(&e, MapError::Image { file, image, .. } if file.ends_with("text.yaml") && image == "text.pgm"),
        "{e}"
    );
    std::fs::write(d.join("pic.gif"), b"GIF89a\x01\x00\x01\x00\x00\x00\x00;").unwrap();
    let y = d.join("gif.yaml");
    write_yaml(&y, "pic.gif", "");
    assert!(matches!(map_err(build_yaml(&y)), MapError::Image { .. }));
    // A truncated PGM.
    std::fs::write(d.join("short.pgm"), b"P5\n40 40\n255\n\x00\x00").unwrap();
    let y = d.join("short.yaml");
    write_yaml(&y, "short.pgm", "");
    assert!(matches!(map_err(build_yaml(&y)), MapError::Image { .. }));

    // Field errors: each names the file and the field.
    let field_case = |name: &str, body: &str, field: &str| {
        let y = d.join(format!("{name}.yaml"));
        std::fs::write(&y, body).unwrap();
        let e = map_err(build_yaml(&y));
        match &e {
            MapError::Field { file, field: f, .. } => {
                assert!(
                    file.ends_with(&format!("{name}.yaml")) && f == field,
                    "{name}: {e}"
                );
            }
            other => panic!("{name}: expected a field error, got {other}"),
        }
        let msg = e.to_string();
        assert!(
            msg.contains(&format!("{name}.yaml")) && msg.contains(field),
            "{msg}"
        );
    };
    let base = |res: &str, occ: &str, free: &str, negate: &str| {
        format!("image: ok.pgm\nresolution: {res}\norigin: [0.0, 0.0, 0.0]\nnegate: {negate}\noccupied_thresh: {occ}\nfree_thresh: {free}\n")
    };
    field_case("res0", &base("0", "0.65", "0.196", "0"), "resolution");
    field_case("resneg", &base("-0.1", "0.65", "0.196", "0"), "resolution");
    field_case("occ", &base("0.1", "1.5", "0.196", "0"), "occupied_thresh");
    field_case("free", &base("0.1", "0.65", "-0.1", "0"), "free_thresh");
    field_case("order", &base("0.1", "0.3", "0.5", "0"), "free_thresh");
    field_case("negate", &base("0.1", "0.65", "0.196", "2"), "negate");
    field_case(
        "mode",
        &format!("{}mode: fancy\n", base("0.1", "0.65", "0.196", "0")),
        "mode",
    );
    field_case("origin", "image: ok.pgm\nresolution: 0.1\norigin: [0.0, 0.0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n", "origin");
    field_case("yaw", "image: ok.pgm\nresolution: 0.1\norigin: [0.0, 0.0, 0.5]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n", "origin");
    // The YAML's own target: off the map, malformed.
    let y = d.join("tgt_off.yaml");
    write_yaml(&y, "ok.pgm", "target: [3.0, 3.0, 5.0, 5.0]\n");
    let e = RobotNavParams {
        map: y.display().to_string(),
        ..RobotNavParams::default()
    }
    .build(0)
    .unwrap_err();
    assert!(
        matches!(&e, RobotNavError::Map(MapError::Field { field, .. }) if field == "target"),
        "{e}"
    );
    let y = d.join("tgt_bad.yaml");
    write_yaml(&y, "ok.pgm", "target: [3.0, 3.0, 1.0]\n");
    let e = RobotNavParams {
        map: y.display().to_string(),
        ..RobotNavParams::default()
    }
    .build(0)
    .unwrap_err();
    assert!(
        e.to_string().contains("tgt_bad.yaml") && e.to_string().contains("target"),
        "{e}"
    );

    // A missing required field names it.
    let y = d.join("nores.yaml");
    std::fs::write(&y, "image: ok.pgm\norigin: [0.0, 0.0, 0.0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n").unwrap();
    let e = map_err(build_yaml(&y));
    assert!(
        matches!(&e, MapError::Field { field, .. } if field == "resolution")
            && e.to_string().contains("nores.yaml"),
        "{e}"
    );

    // No free cell: all black, and all unknown.
    for (name, v) in [("black", 0u8), ("grey", 205u8)] {
        write_pgm(&d.join(format!("{name}.pgm")), 10, 10, |_, _| v);
        let y = d.join(format!("{name}.yaml"));
        write_yaml(&y, &format!("{name}.pgm"), "");
        let e = map_err(build_yaml(&y));
        assert!(
            matches!(&e, MapError::NoFreeCell { file } if file.ends_with(&format!("{name}.yaml"))),
            "{e}"
        );
    }
}

#[test]
fn bad_targets_and_parameters_give_errors() {
    let dir = tempfile::tempdir().unwrap();
    let map = test_room(dir.path()).display().to_string();
    let with = |f: &dyn Fn(&mut RobotNavParams)| {
        let mut p = RobotNavParams {
            map: map.clone(),
            ..RobotNavParams::default()
        };
        f(&mut p);
        p.build(0)
    };
    let param_field = |r: Result<RobotNav, RobotNavError>| match r {
        Err(RobotNavError::Param(e)) => e.field,
        other => panic!("expected a parameter error, got {other:?}"),
    };
    // The room's block is [2, 3] × [4, 5].
    assert_eq!(
        param_field(with(&|p| p.target = Some([2.2, 4.2, 2.8, 4.8]))),
        "target"
    ); // in the block
    assert_eq!(
        param_field(with(&|p| p.target = Some([9.0, 5.0, 11.0, 6.0]))),
        "target"
    ); // off the map
    assert_eq!(
        param_field(with(&|p| p.target = Some([3.0, 3.0, 2.0, 4.0]))),
        "target"
    ); // inverted
    assert_eq!(
        param_field(with(&|p| p.target = Some([f64::NAN, 3.0, 2.0, 4.0]))),
        "target"
    );
    let e = with(&|p| p.target = Some([2.2, 4.2, 2.8, 4.8])).unwrap_err();
    assert!(e.to_string().contains("obstacle"), "{e}");
    // A target partly over an obstacle is fine when the robot fits in it.
    assert!(with(&|p| p.target = Some([1.0, 4.0, 2.5, 5.0])).is_ok());
    assert_eq!(param_field(with(&|p| p.radius = -0.1)), "radius");
    assert_eq!(param_field(with(&|p| p.radius = 5.0)), "radius"); // fits nowhere
    assert_eq!(
        param_field(with(&|p| p.length_noise = -1.0)),
        "length_noise"
    );
    assert_eq!(
        param_field(with(&|p| p.heading_noise = f64::INFINITY)),
        "heading_noise"
    );
    assert_eq!(param_field(with(&|p| p.time_limit = 0)), "time_limit");
    assert_eq!(param_field(with(&|p| p.map = String::new())), "map");
    // A map without a target and no target parameter.
    write_pgm(&dir.path().join("plain.pgm"), 40, 40, |_, _| 254);
    write_yaml(&dir.path().join("plain.yaml"), "plain.pgm", "");
    assert_eq!(
        param_field(with(
            &|p| p.map = dir.path().join("plain.yaml").display().to_string()
        )),
        "target"
    );
    // A target in an obstacle given by the map's YAML names the file.
    write_yaml(
        &dir.path().join("room_bad.yaml"),
        "room.pgm",
        "target: [2.2, 4.2, 2.8, 4.8]\n",
    );
    let e = with(&|p| p.map = dir.path().join("room_bad.yaml").display().to_string()).unwrap_err();
    assert!(
        matches!(&e, RobotNavError::Map(MapError::Field { file, field, .. }) if file.ends_with("room_bad.yaml") && field == "target"),
        "{e}"
    );
    // Unknown parameter keys are refused; defaults are the spec's.
    assert!(toml::from_str::<RobotNavParams>("radius = 0.3\nnoise = 1.0\n").is_err());
    let p: RobotNavParams =
        toml::from_str("map = \"s2\"\ntarget = [13.0, 11.0, 15.0, 13.0]\n").unwrap();
    assert_eq!(
        (p.radius, p.length_noise, p.heading_noise, p.time_limit),
        (0.2, 0.0, 0.0, 100)
    );
    assert_eq!(p.target, Some([13.0, 11.0, 15.0, 13.0]));
    assert_eq!(RobotNavParams::default().map, "s1");
    // set_state refuses a state in an obstacle, and the wrong length.
    let mut env = with(&|_| {}).unwrap();
    env.reset(None);
    assert!(matches!(
        env.set_state(&[2.5, 4.5]),
        Err(EnvError::InvalidState { .. })
    ));
    assert!(matches!(
        env.set_state(&[2.5]),
        Err(EnvError::InvalidState { .. })
    ));
    // Unused import guard: Rect round-trips.
    assert_eq!(
        Rect::from_array([1.0, 2.0, 3.0, 4.0]).to_array(),
        [1.0, 2.0, 3.0, 4.0]
    );
}

#[test]
fn the_environment_is_send_and_clone_and_boxable() {
    fn assert_send_clone<T: Send + Clone + 'static>() {}
    assert_send_clone::<RobotNav>();
    let mut boxed: Box<dyn Environment> = Box::new(RobotNavParams::default().build(0).unwrap());
    let s = boxed.reset(Some(0));
    assert!(boxed.bounds().contains(&s));
}
