//! A small RGB canvas for the domains' pictures ([`super::LoadedDomain::frame`],
//! Gymnasium's `render_mode="rgb_array"` in the Python package).

pub(crate) const WHITE: [u8; 3] = [255, 255, 255];
pub(crate) const GOAL: [u8; 3] = [80, 180, 80];
pub(crate) const AGENT: [u8; 3] = [220, 40, 40];
pub(crate) const OBSTACLE: [u8; 3] = [40, 40, 40];
pub(crate) const GROUND: [u8; 3] = [170, 130, 80];

/// `w × h` RGB pixels, row-major from the top, white at first.
pub(crate) struct Canvas {
    w: usize,
    h: usize,
    px: Vec<u8>,
}

impl Canvas {
    pub(crate) fn new(w: usize, h: usize) -> Canvas {
        Canvas {
            w,
            h,
            px: vec![255; w * h * 3],
        }
    }
    pub(crate) fn put(&mut self, x: i64, y: i64, c: [u8; 3]) {
        if x >= 0 && y >= 0 && (x as usize) < self.w && (y as usize) < self.h {
            let i = (y as usize * self.w + x as usize) * 3;
            self.px[i..i + 3].copy_from_slice(&c);
        }
    }
    pub(crate) fn disc(&mut self, cx: f64, cy: f64, r: f64, c: [u8; 3]) {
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
    /// A thick segment from `a` to `b` (pixel coordinates), as discs of radius `r`.
    pub(crate) fn segment(&mut self, a: (f64, f64), b: (f64, f64), r: f64, c: [u8; 3]) {
        let n = ((b.0 - a.0).hypot(b.1 - a.1) / r.max(1.0)).ceil().max(1.0) as usize;
        for i in 0..=n {
            let t = i as f64 / n as f64;
            self.disc(a.0 + t * (b.0 - a.0), a.1 + t * (b.1 - a.1), r, c);
        }
    }
    /// Fills every pixel from `f(x, y)` at the pixel's centre in `[0, 1]²` (y up).
    pub(crate) fn fill(&mut self, f: impl Fn(f64, f64) -> [u8; 3]) {
        for py in 0..self.h {
            let y = 1.0 - (py as f64 + 0.5) / self.h as f64;
            for px in 0..self.w {
                let x = (px as f64 + 0.5) / self.w as f64;
                let c = f(x, y);
                self.put(px as i64, py as i64, c);
            }
        }
    }
    /// The pixels, `w × h × 3` bytes.
    pub(crate) fn into_pixels(self) -> Vec<u8> {
        self.px
    }
}
