//! Small raster plots written as PNG: line charts (loss curves, learning curves) and
//! histograms. Self-contained: a 3x5 pixel font for the axis numbers, no system fonts.

use std::path::Path;

/// An RGB image.
pub struct Canvas {
    w: usize,
    h: usize,
    px: Vec<u8>,
}

/// A colour.
pub type Rgb = [u8; 3];

/// Distinct series colours.
pub const PALETTE: [Rgb; 6] = [
    [31, 119, 180],
    [214, 39, 40],
    [44, 160, 44],
    [255, 127, 14],
    [148, 103, 189],
    [90, 90, 90],
];

const GLYPHS: &[(char, [u8; 5])] = &[
    ('0', [7, 5, 5, 5, 7]),
    ('1', [2, 6, 2, 2, 7]),
    ('2', [7, 1, 7, 4, 7]),
    ('3', [7, 1, 3, 1, 7]),
    ('4', [5, 5, 7, 1, 1]),
    ('5', [7, 4, 7, 1, 7]),
    ('6', [7, 4, 7, 5, 7]),
    ('7', [7, 1, 1, 2, 2]),
    ('8', [7, 5, 7, 5, 7]),
    ('9', [7, 5, 7, 1, 7]),
    ('.', [0, 0, 0, 0, 2]),
    ('-', [0, 0, 7, 0, 0]),
    ('e', [0, 7, 7, 4, 7]),
    ('+', [0, 2, 7, 2, 0]),
];

impl Canvas {
    /// A white canvas.
    pub fn new(w: usize, h: usize) -> Self {
        Canvas {
            w,
            h,
            px: vec![255; w * h * 3],
        }
    }

    /// Sets one pixel (ignored outside the canvas).
    pub fn set(&mut self, x: i64, y: i64, c: Rgb) {
        if x >= 0 && y >= 0 && (x as usize) < self.w && (y as usize) < self.h {
            let i = (y as usize * self.w + x as usize) * 3;
            self.px[i..i + 3].copy_from_slice(&c);
        }
    }

    /// A straight line (Bresenham).
    pub fn line(&mut self, (x0, y0): (i64, i64), (x1, y1): (i64, i64), c: Rgb) {
        let (dx, dy) = ((x1 - x0).abs(), -(y1 - y0).abs());
        let (sx, sy) = (if x0 < x1 { 1 } else { -1 }, if y0 < y1 { 1 } else { -1 });
        let (mut x, mut y, mut err) = (x0, y0, dx + dy);
        loop {
            self.set(x, y, c);
            if x == x1 && y == y1 {
                break;
            }
            let e2 = 2 * err;
            if e2 >= dy {
                err += dy;
                x += sx;
            }
            if e2 <= dx {
                err += dx;
                y += sy;
            }
        }
    }

    /// A filled rectangle.
    pub fn rect(&mut self, x0: i64, y0: i64, x1: i64, y1: i64, c: Rgb) {
        for y in y0.min(y1)..=y0.max(y1) {
            for x in x0.min(x1)..=x0.max(x1) {
                self.set(x, y, c);
            }
        }
    }

    /// Text in the 3x5 font at scale 2, top-left at (x, y); unknown characters are blank.
    pub fn text(&mut self, x: i64, y: i64, s: &str, c: Rgb) {
        for (k, ch) in s.chars().enumerate() {
            if let Some((_, rows)) = GLYPHS.iter().find(|(g, _)| *g == ch) {
                for (r, bits) in rows.iter().enumerate() {
                    for b in 0..3 {
                        if bits & (4 >> b) != 0 {
                            let (px, py) = (x + k as i64 * 8 + b * 2, y + r as i64 * 2);
                            self.rect(px, py, px + 1, py + 1, c);
                        }
                    }
                }
            }
        }
    }

    /// Encodes as PNG and writes atomically.
    pub fn save(&self, path: &Path) -> std::io::Result<()> {
        let mut bytes = Vec::new();
        {
            let mut enc = png::Encoder::new(&mut bytes, self.w as u32, self.h as u32);
            enc.set_color(png::ColorType::Rgb);
            enc.set_depth(png::BitDepth::Eight);
            let mut wr = enc.write_header().map_err(std::io::Error::other)?;
            wr.write_image_data(&self.px)
                .map_err(std::io::Error::other)?;
        }
        crate::export::write_atomic(path, &bytes)
    }
}

fn label(v: f64) -> String {
    if v == 0.0 {
        "0".into()
    } else if v.abs() >= 1e4 || v.abs() < 1e-2 {
        format!("{v:.1e}")
    } else if v.abs() >= 100.0 {
        format!("{v:.0}")
    } else {
        format!("{v:.2}")
    }
}

/// Axes of a chart: data ranges and the pixel frame.
pub struct Frame {
    x0: f64,
    x1: f64,
    y0: f64,
    y1: f64,
    log_y: bool,
    left: i64,
    top: i64,
    right: i64,
    bottom: i64,
}

impl Frame {
    fn ty(&self, y: f64) -> f64 {
        if self.log_y {
            y.max(1e-30).log10()
        } else {
            y
        }
    }

    /// Pixel of a data point.
    pub fn at(&self, x: f64, y: f64) -> (i64, i64) {
        let fx = (x - self.x0) / (self.x1 - self.x0).max(1e-300);
        let (a, b) = (self.ty(self.y0), self.ty(self.y1));
        let fy = (self.ty(y) - a) / (b - a).max(1e-300);
        (
            self.left + (fx * (self.right - self.left) as f64).round() as i64,
            self.bottom - (fy * (self.bottom - self.top) as f64).round() as i64,
        )
    }

    /// Draws the frame and the tick labels.
    pub fn draw(&self, c: &mut Canvas) {
        let grey = [160, 160, 160];
        c.line(
            (self.left, self.bottom),
            (self.right, self.bottom),
            [0, 0, 0],
        );
        c.line((self.left, self.top), (self.left, self.bottom), [0, 0, 0]);
        for i in 0..=4 {
            let fx = self.x0 + (self.x1 - self.x0) * i as f64 / 4.0;
            let (px, _) = self.at(fx, self.y0);
            c.line((px, self.bottom), (px, self.bottom + 4), [0, 0, 0]);
            c.text(px - 12, self.bottom + 8, &label(fx), [0, 0, 0]);
            let (a, b) = (self.ty(self.y0), self.ty(self.y1));
            let t = a + (b - a) * i as f64 / 4.0;
            let fy = if self.log_y { 10f64.powf(t) } else { t };
            let (_, py) = self.at(self.x0, fy);
            c.line((self.left - 4, py), (self.left, py), [0, 0, 0]);
            if i > 0 {
                c.line((self.left + 1, py), (self.right, py), grey);
            }
            c.text(4, py - 5, &label(fy), [0, 0, 0]);
        }
    }
}

/// One series of a line chart.
pub struct Series<'a> {
    /// Points in x order.
    pub points: &'a [(f64, f64)],
    /// Colour.
    pub color: Rgb,
}

/// A line chart of several series; `log_y` for losses.
pub fn line_chart(series: &[Series], log_y: bool, path: &Path) -> std::io::Result<()> {
    let (w, h) = (800usize, 480usize);
    let mut c = Canvas::new(w, h);
    let pts = series
        .iter()
        .flat_map(|s| s.points.iter())
        .filter(|p| p.0.is_finite() && p.1.is_finite());
    let pts: Vec<(f64, f64)> = pts.filter(|p| !log_y || p.1 > 0.0).copied().collect();
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for (x, y) in &pts {
        x0 = x0.min(*x);
        x1 = x1.max(*x);
        y0 = y0.min(*y);
        y1 = y1.max(*y);
    }
    if pts.is_empty() {
        (x0, x1, y0, y1) = (0.0, 1.0, 0.1, 1.0);
    }
    if y1 <= y0 {
        y1 = y0 + y0.abs().max(1e-6);
    }
    if x1 <= x0 {
        x1 = x0 + 1.0;
    }
    let f = Frame {
        x0,
        x1,
        y0,
        y1,
        log_y,
        left: 90,
        top: 20,
        right: w as i64 - 20,
        bottom: h as i64 - 40,
    };
    f.draw(&mut c);
    for s in series {
        let good: Vec<&(f64, f64)> = s
            .points
            .iter()
            .filter(|p| p.0.is_finite() && p.1.is_finite() && (!log_y || p.1 > 0.0))
            .collect();
        for win in good.windows(2) {
            c.line(f.at(win[0].0, win[0].1), f.at(win[1].0, win[1].1), s.color);
        }
        if good.len() == 1 {
            let (px, py) = f.at(good[0].0, good[0].1);
            c.rect(px - 2, py - 2, px + 2, py + 2, s.color);
        }
    }
    c.save(path)
}

/// A histogram of `values` in `bins` bins.
pub fn histogram(values: &[f32], bins: usize, color: Rgb, path: &Path) -> std::io::Result<()> {
    let finite: Vec<f64> = values
        .iter()
        .filter(|v| v.is_finite())
        .map(|v| *v as f64)
        .collect();
    let (lo, hi) = finite
        .iter()
        .fold((f64::MAX, f64::MIN), |(a, b), v| (a.min(*v), b.max(*v)));
    let (lo, hi) = if finite.is_empty() {
        (0.0, 1.0)
    } else if hi > lo {
        (lo, hi)
    } else {
        (lo - 0.5, lo + 0.5)
    };
    let mut counts = vec![0usize; bins.max(1)];
    for v in &finite {
        let i = (((v - lo) / (hi - lo)) * bins as f64) as usize;
        counts[i.min(bins - 1)] += 1;
    }
    let (w, h) = (640usize, 400usize);
    let mut c = Canvas::new(w, h);
    let top = *counts.iter().max().unwrap_or(&1) as f64;
    let f = Frame {
        x0: lo,
        x1: hi,
        y0: 0.0,
        y1: top.max(1.0),
        log_y: false,
        left: 90,
        top: 20,
        right: w as i64 - 20,
        bottom: h as i64 - 40,
    };
    for (i, n) in counts.iter().enumerate() {
        let a = lo + (hi - lo) * i as f64 / bins as f64;
        let b = lo + (hi - lo) * (i + 1) as f64 / bins as f64;
        let (px0, py) = f.at(a, *n as f64);
        let (px1, pb) = f.at(b, 0.0);
        if *n > 0 {
            c.rect(px0, py, px1 - 1, pb, color);
        }
    }
    f.draw(&mut c);
    c.save(path)
}

/// The training and validation loss curves of a run (log scale).
pub fn loss_png(history: &[crate::train::HistoryRow], path: &Path) -> std::io::Result<()> {
    let train: Vec<(f64, f64)> = history
        .iter()
        .map(|h| (h.step as f64, h.train_loss))
        .collect();
    // Smooth the noisy per-batch loss with a trailing mean of 25 steps.
    let smooth: Vec<(f64, f64)> = (0..train.len())
        .map(|i| {
            let lo = i.saturating_sub(24);
            let m = train[lo..=i].iter().map(|p| p.1).sum::<f64>() / (i + 1 - lo) as f64;
            (train[i].0, m)
        })
        .collect();
    let val: Vec<(f64, f64)> = history
        .iter()
        .filter_map(|h| h.val_loss.map(|v| (h.step as f64, v)))
        .collect();
    line_chart(
        &[
            Series {
                points: &smooth,
                color: PALETTE[0],
            },
            Series {
                points: &val,
                color: PALETTE[1],
            },
        ],
        true,
        path,
    )
}

/// A blue-white-red colour for `t` in [0, 1].
pub fn diverging(t: f64) -> Rgb {
    let t = t.clamp(0.0, 1.0);
    let lerp = |a: f64, b: f64, u: f64| (a + (b - a) * u).round() as u8;
    if t < 0.5 {
        let u = t / 0.5;
        [
            lerp(49.0, 247.0, u),
            lerp(54.0, 247.0, u),
            lerp(149.0, 247.0, u),
        ]
    } else {
        let u = (t - 0.5) / 0.5;
        [
            lerp(247.0, 165.0, u),
            lerp(247.0, 0.0, u),
            lerp(247.0, 38.0, u),
        ]
    }
}

/// Heat maps side by side (one per grid, rows top to bottom), on one colour scale from
/// the smallest to the largest finite value of all of them.
pub fn heatmaps(grids: &[Vec<Vec<f64>>], path: &Path) -> std::io::Result<()> {
    let finite = grids.iter().flatten().flatten().filter(|v| v.is_finite());
    let (lo, hi) = finite.fold((f64::MAX, f64::MIN), |(a, b), v| (a.min(*v), b.max(*v)));
    let (lo, hi) = if hi > lo {
        (lo, hi)
    } else {
        (lo - 1.0, lo + 1.0)
    };
    let cell = 24i64;
    let rows = grids.iter().map(|g| g.len()).max().unwrap_or(1) as i64;
    let cols = grids
        .iter()
        .map(|g| g.first().map_or(0, |r| r.len()))
        .max()
        .unwrap_or(1) as i64;
    let gap = 20;
    let w = (grids.len() as i64 * (cols * cell + gap) + gap) as usize;
    let h = (rows * cell + 2 * gap + 30) as usize;
    let mut c = Canvas::new(w, h);
    for (g, grid) in grids.iter().enumerate() {
        let x0 = gap + g as i64 * (cols * cell + gap);
        for (r, row) in grid.iter().enumerate() {
            for (k, v) in row.iter().enumerate() {
                let color = if v.is_finite() {
                    diverging((v - lo) / (hi - lo))
                } else {
                    [200, 200, 200]
                };
                let (px, py) = (x0 + k as i64 * cell, gap + r as i64 * cell);
                c.rect(px, py, px + cell - 2, py + cell - 2, color);
            }
        }
    }
    c.text(gap, h as i64 - 24, &label(lo), [0, 0, 0]);
    c.text(w as i64 / 2, h as i64 - 24, &label(hi), [0, 0, 0]);
    c.rect(
        gap + 70,
        h as i64 - 22,
        gap + 80,
        h as i64 - 14,
        diverging(0.0),
    );
    c.rect(
        w as i64 / 2 + 70,
        h as i64 - 22,
        w as i64 / 2 + 80,
        h as i64 - 14,
        diverging(1.0),
    );
    c.save(path)
}
