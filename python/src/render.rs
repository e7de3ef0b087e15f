//! Simple RGB frames of the 2-D domains (for Gymnasium's `render_mode="rgb_array"`):
//! Puddle World (puddles, goal corner, agent), Mountain Car (the hill, the flag,
//! the car) and robot navigation (the map's obstacles, the target, the robot).

use emrl::env::mountain_car::{GOAL_POSITION, MAX_POSITION, MIN_POSITION};
use emrl::env::puddle_world::{in_goal, puddle_penalty};
use emrl::env::DomainSpec;

const WHITE: [u8; 3] = [255, 255, 255];
const GOAL: [u8; 3] = [80, 180, 80];
const AGENT: [u8; 3] = [220, 40, 40];
const OBSTACLE: [u8; 3] = [40, 40, 40];
const GROUND: [u8; 3] = [170, 130, 80];

struct Canvas {
    w: usize,
    h: usize,
    px: Vec<u8>,
}

impl Canvas {
    fn new(w: usize, h: usize) -> Canvas {
        Canvas {
            w,
            h,
            px: vec![255; w * h * 3],
        }
    }
    fn put(&mut self, x: i64, y: i64, c: [u8; 3]) {
        if x >= 0 && y >= 0 && (x as usize) < self.w && (y as usize) < self.h {
            let i = (y as usize * self.w + x as usize) * 3;
            self.px[i..i + 3].copy_from_slice(&c);
        }
    }
    fn disc(&mut self, cx: f64, cy: f64, r: f64, c: [u8; 3]) {
        let r = r.max(2.0);
        let (x0, x1) = ((cx - r).floor() as i64, (cx + r).ceil() as i64);
        let (y0, y1) = ((cy - r).floor() as i64, (cy + r).ceil() as i64);
        for y in y0..=y1 {
            for x in x0..=x1 {
                let (dx, dy) = (x as f64 + 0.5 - cx, y as f64 + 0.5 - cy);
                if dx * dx + dy * dy <= r * r {
                    self.put(x, y, c);
                }
            }
        }
    }
    /// Fills every pixel from `f(x, y)` at the pixel's centre in `[0, 1]²` (y up).
    fn fill(&mut self, f: impl Fn(f64, f64) -> [u8; 3]) {
        for py in 0..self.h {
            let y = 1.0 - (py as f64 + 0.5) / self.h as f64;
            for px in 0..self.w {
                let x = (px as f64 + 0.5) / self.w as f64;
                let c = f(x, y);
                self.put(px as i64, py as i64, c);
            }
        }
    }
}

/// The frame of `spec` at `state`, `width × height × 3` bytes, row-major from the top.
pub fn frame(spec: &DomainSpec, state: &[f64], w: usize, h: usize) -> Result<Vec<u8>, String> {
    let mut c = Canvas::new(w, h);
    match spec {
        DomainSpec::PuddleWorld(_) => {
            c.fill(|x, y| {
                if in_goal(x, y) {
                    GOAL
                } else {
                    let p = puddle_penalty(x, y);
                    if p < 0.0 {
                        // deeper puddles darker (penalty up to -400 · 0.1 = -40)
                        let t = (p.abs() / 40.0).clamp(0.0, 1.0);
                        let g = (200.0 - 120.0 * t) as u8;
                        [g / 2, g, 255]
                    } else {
                        WHITE
                    }
                }
            });
            let (x, y) = (state[0], state[1]);
            c.disc(
                x * w as f64,
                (1.0 - y) * h as f64,
                w.min(h) as f64 / 60.0,
                AGENT,
            );
        }
        DomainSpec::MountainCar(_) => {
            let span = MAX_POSITION - MIN_POSITION;
            // the track y = sin(3x) / 3 (Gymnasium's drawing), mapped to 10%..80% of the height
            let height_of = |pos: f64| (3.0 * pos).sin() * 0.45 + 0.55;
            let to_px = |pos: f64| (pos - MIN_POSITION) / span * w as f64;
            let to_py = |v: f64| (1.0 - (0.1 + 0.7 * v)) * h as f64;
            c.fill(|x, y| {
                let pos = MIN_POSITION + x * span;
                if (y - 0.1) / 0.7 < height_of(pos) {
                    GROUND
                } else {
                    WHITE
                }
            });
            // the flag at the goal
            let gx = to_px(GOAL_POSITION) as i64;
            let gy = to_py(height_of(GOAL_POSITION)) as i64;
            let pole = (h / 10).max(4) as i64;
            for dy in 0..pole {
                c.put(gx, gy - dy, OBSTACLE);
            }
            for dy in 0..pole / 3 {
                for dx in 1..=pole / 2 {
                    c.put(gx + dx, gy - pole + dy, GOAL);
                }
            }
            let pos = state[0];
            c.disc(
                to_px(pos),
                to_py(height_of(pos)) - w.min(h) as f64 / 50.0,
                w.min(h) as f64 / 40.0,
                AGENT,
            );
        }
        DomainSpec::RobotNav(p) => {
            let cfg = p.check().map_err(|e| e.to_string())?;
            let ext = cfg.map_bounds();
            let (ew, eh) = (ext.xmax - ext.xmin, ext.ymax - ext.ymin);
            let grid = cfg.grid();
            let target = cfg.target();
            c.fill(|x, y| {
                let (mx, my) = (ext.xmin + x * ew, ext.ymin + y * eh);
                match grid.cell_of(mx, my) {
                    Some((ix, iy)) if grid.is_occupied(ix, iy) => OBSTACLE,
                    None => OBSTACLE,
                    _ if target.contains(mx, my) => GOAL,
                    _ => WHITE,
                }
            });
            let (x, y) = (state[0], state[1]);
            let r = cfg.radius() / ew * w as f64;
            c.disc(
                (x - ext.xmin) / ew * w as f64,
                (1.0 - (y - ext.ymin) / eh) * h as f64,
                r,
                AGENT,
            );
        }
        DomainSpec::BoyanChain(_) => {
            return Err("boyan-chain has no picture (render is for the 2-D domains)".into())
        }
    }
    Ok(c.px)
}
