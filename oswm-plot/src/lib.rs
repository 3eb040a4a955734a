//! Small raster plots written as PNG: line charts (loss curves, learning curves),
//! histograms and heat maps, each with a title, labelled axes and a legend. Self-contained:
//! text is drawn from an 8x8 bitmap font (`font8x8`), no system fonts.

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

/// Rows of a character's 8x8 bitmap, bit 0 the leftmost pixel.
fn glyph(ch: char) -> [u8; 8] {
    let i = ch as usize;
    if i < 128 {
        font8x8::legacy::BASIC_LEGACY[i]
    } else {
        [0; 8]
    }
}

/// Pixel width of `s` in the font at `scale`.
fn text_width(s: &str, scale: i64) -> i64 {
    s.chars().count() as i64 * 8 * scale
}

/// What a chart says about itself: its title and what its axes hold (with units).
#[derive(Debug, Clone, Copy)]
pub struct Labels<'a> {
    /// Title, above the plot.
    pub title: &'a str,
    /// The x axis, below it.
    pub x: &'a str,
    /// The y axis, up its left side.
    pub y: &'a str,
}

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

    /// Text in the 8x8 font magnified `scale` times, top-left at (x, y); characters
    /// outside ASCII are blank.
    pub fn text(&mut self, x: i64, y: i64, s: &str, c: Rgb, scale: i64) {
        for (k, ch) in s.chars().enumerate() {
            let rows = glyph(ch);
            for (r, bits) in rows.iter().enumerate() {
                for b in 0..8 {
                    if bits & (1 << b) != 0 {
                        let (px, py) = (x + (k as i64 * 8 + b) * scale, y + r as i64 * scale);
                        self.rect(px, py, px + scale - 1, py + scale - 1, c);
                    }
                }
            }
        }
    }

    /// A title centred on `mid` at the top: double size where it fits the canvas.
    pub fn title(&mut self, mid: i64, s: &str) {
        let scale = if text_width(s, 2) <= self.w as i64 - 16 {
            2
        } else {
            1
        };
        let x = (mid - text_width(s, scale) / 2).max(8);
        self.text(x, 10 + 4 * (2 - scale), s, [0, 0, 0], scale);
    }

    /// Text turned a quarter anticlockwise (reading upwards), its first character's
    /// bottom-left at (x, y): for a y-axis label.
    pub fn text_up(&mut self, x: i64, y: i64, s: &str, c: Rgb) {
        for (k, ch) in s.chars().enumerate() {
            for (r, bits) in glyph(ch).iter().enumerate() {
                for b in 0..8 {
                    if bits & (1 << b) != 0 {
                        self.set(x + r as i64, y - (k as i64 * 8 + b), c);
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
        oswm_files::write_atomic(path, &bytes)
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

    /// A frame for a `w` x `h` canvas with room for the title, the axis labels and the
    /// tick numbers.
    fn new(w: usize, h: usize, (x0, x1): (f64, f64), (y0, y1): (f64, f64), log_y: bool) -> Self {
        Frame {
            x0,
            x1,
            y0,
            y1,
            log_y,
            left: 96,
            top: 44,
            right: w as i64 - 24,
            bottom: h as i64 - 52,
        }
    }

    /// The title, the axis labels and a legend of `(name, colour)` in the top-right
    /// corner of the plot area (none when no series has a name).
    fn annotate(&self, c: &mut Canvas, labels: &Labels, legend: &[(&str, Rgb)]) {
        let black = [0, 0, 0];
        let mid = (self.left + self.right) / 2;
        c.text(
            mid - text_width(labels.title, 2) / 2,
            10,
            labels.title,
            black,
            2,
        );
        c.text(
            mid - text_width(labels.x, 1) / 2,
            self.bottom + 28,
            labels.x,
            black,
            1,
        );
        let ymid = (self.top + self.bottom) / 2;
        c.text_up(8, ymid + text_width(labels.y, 1) / 2, labels.y, black);
        let named: Vec<&(&str, Rgb)> = legend.iter().filter(|(n, _)| !n.is_empty()).collect();
        if named.is_empty() {
            return;
        }
        let wide = named
            .iter()
            .map(|(n, _)| text_width(n, 1))
            .max()
            .unwrap_or(0);
        let (x1, y0) = (self.right - 8, self.top + 8);
        let x0 = x1 - wide - 36;
        let y1 = y0 + 14 * named.len() as i64 + 6;
        c.rect(x0, y0, x1, y1, [255, 255, 255]);
        for (x, y) in [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]
            .windows(2)
            .map(|w| (w[0], w[1]))
        {
            c.line(x, y, [120, 120, 120]);
        }
        c.line((x0, y1), (x0, y0), [120, 120, 120]);
        for (k, (name, color)) in named.iter().enumerate() {
            let y = y0 + 6 + 14 * k as i64;
            c.rect(x0 + 6, y + 2, x0 + 24, y + 5, *color);
            c.text(x0 + 30, y, name, black, 1);
        }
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
            let t = label(fx);
            c.text(
                px - text_width(&t, 1) / 2,
                self.bottom + 8,
                &t,
                [0, 0, 0],
                1,
            );
            let (a, b) = (self.ty(self.y0), self.ty(self.y1));
            let t = a + (b - a) * i as f64 / 4.0;
            let fy = if self.log_y { 10f64.powf(t) } else { t };
            let (_, py) = self.at(self.x0, fy);
            c.line((self.left - 4, py), (self.left, py), [0, 0, 0]);
            if i > 0 {
                c.line((self.left + 1, py), (self.right, py), grey);
            }
            let t = label(fy);
            c.text(self.left - 8 - text_width(&t, 1), py - 4, &t, [0, 0, 0], 1);
        }
    }
}

/// One series of a line chart.
pub struct Series<'a> {
    /// Its name in the legend (empty: not listed).
    pub name: &'a str,
    /// Points in x order.
    pub points: &'a [(f64, f64)],
    /// Colour.
    pub color: Rgb,
}

/// A line chart of several series; `log_y` for losses.
pub fn line_chart(
    labels: &Labels,
    series: &[Series],
    log_y: bool,
    path: &Path,
) -> std::io::Result<()> {
    let (w, h) = (860usize, 520usize);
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
    let f = Frame::new(w, h, (x0, x1), (y0, y1), log_y);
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
    let legend: Vec<(&str, Rgb)> = series.iter().map(|s| (s.name, s.color)).collect();
    f.annotate(&mut c, labels, &legend);
    c.save(path)
}

/// A histogram of `values` in `bins` bins (the y axis counts values).
pub fn histogram(
    labels: &Labels,
    values: &[f32],
    (bins, color): (usize, Rgb),
    path: &Path,
) -> std::io::Result<()> {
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
    let (w, h) = (700usize, 440usize);
    let mut c = Canvas::new(w, h);
    let top = *counts.iter().max().unwrap_or(&1) as f64;
    let f = Frame::new(w, h, (lo, hi), (0.0, top.max(1.0)), false);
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
    f.annotate(&mut c, labels, &[]);
    c.save(path)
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

/// Heat maps side by side (one per grid, rows top to bottom, each with its title), on
/// one colour scale from the smallest to the largest finite value of all of them, shown
/// by a labelled colour bar.
pub fn heatmaps(
    labels: &Labels,
    grids: &[(&str, Vec<Vec<f64>>)],
    path: &Path,
) -> std::io::Result<()> {
    let finite = grids
        .iter()
        .flat_map(|g| g.1.iter())
        .flatten()
        .filter(|v| v.is_finite());
    let (lo, hi) = finite.fold((f64::MAX, f64::MIN), |(a, b), v| (a.min(*v), b.max(*v)));
    let (lo, hi) = if hi > lo {
        (lo, hi)
    } else {
        (lo - 1.0, lo + 1.0)
    };
    let cell = 24i64;
    let rows = grids.iter().map(|g| g.1.len()).max().unwrap_or(1) as i64;
    let cols = grids
        .iter()
        .map(|g| g.1.first().map_or(0, |r| r.len()))
        .max()
        .unwrap_or(1) as i64;
    let gap = 24;
    let top = 64;
    let w = (grids.len() as i64 * (cols * cell + gap) + gap).max(420) as usize;
    let h = (top + rows * cell + 96) as usize;
    let mut c = Canvas::new(w, h);
    let black = [0, 0, 0];
    c.text(
        w as i64 / 2 - text_width(labels.title, 2) / 2,
        10,
        labels.title,
        black,
        2,
    );
    for (g, (name, grid)) in grids.iter().enumerate() {
        let x0 = gap + g as i64 * (cols * cell + gap);
        c.text(x0, top - 14, name, black, 1);
        for (r, row) in grid.iter().enumerate() {
            for (k, v) in row.iter().enumerate() {
                let color = if v.is_finite() {
                    diverging((v - lo) / (hi - lo))
                } else {
                    [200, 200, 200]
                };
                let (px, py) = (x0 + k as i64 * cell, top + r as i64 * cell);
                c.rect(px, py, px + cell - 2, py + cell - 2, color);
            }
        }
    }
    let below = top + rows * cell + 10;
    c.text(gap, below, labels.x, black, 1);
    // The colour bar: the scale of every map, grey for cells without a value.
    let (bx0, bx1, by) = (gap + 8 * 8, w as i64 - gap - 8 * 8, below + 30);
    for x in bx0..=bx1 {
        let t = (x - bx0) as f64 / (bx1 - bx0).max(1) as f64;
        c.rect(x, by, x, by + 12, diverging(t));
    }
    let (tl, th) = (label(lo), label(hi));
    c.text(bx0 - 8 - text_width(&tl, 1), by + 2, &tl, black, 1);
    c.text(bx1 + 8, by + 2, &th, black, 1);
    c.text(
        w as i64 / 2 - text_width(labels.y, 1) / 2,
        by + 20,
        labels.y,
        black,
        1,
    );
    c.save(path)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn decode(path: &Path) -> (usize, Vec<u8>) {
        let dec = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(path).unwrap()));
        let mut r = dec.read_info().unwrap();
        let mut buf = vec![0; r.output_buffer_size().unwrap()];
        let info = r.next_frame(&mut buf).unwrap();
        (info.width as usize, buf[..info.buffer_size()].to_vec())
    }

    /// Pixels of colour `c` in rows `y0..y1`, columns `x0..x1`.
    fn count(
        img: &(usize, Vec<u8>),
        (x0, x1): (usize, usize),
        (y0, y1): (usize, usize),
        c: Rgb,
    ) -> usize {
        let (w, px) = img;
        (y0..y1)
            .flat_map(|y| (x0..x1).map(move |x| (x, y)))
            .filter(|(x, y)| px[(y * w + x) * 3..(y * w + x) * 3 + 3] == c)
            .count()
    }

    #[test]
    fn a_line_chart_has_its_title_axis_labels_and_legend() {
        let dir = std::env::temp_dir().join(format!("oswm-plot-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let pts: Vec<(f64, f64)> = (0..50)
            .map(|i| (i as f64, 1.0 + (i as f64).sin()))
            .collect();
        let series = |name| {
            [Series {
                name,
                points: &pts,
                color: PALETTE[1],
            }]
        };
        let labelled = Labels {
            title: "Title",
            x: "x axis (s)",
            y: "y axis (m)",
        };
        let bare = Labels {
            title: "",
            x: "",
            y: "",
        };
        let a = dir.join("a.png");
        let b = dir.join("b.png");
        line_chart(&labelled, &series("a series"), false, &a).unwrap();
        line_chart(&bare, &series(""), false, &b).unwrap();
        let (a, b) = (decode(&a), decode(&b));
        let black = [0, 0, 0];
        // Title band, x-label band, y-label band: text where labels were given.
        for (xs, ys) in [
            ((0, 860), (0, 40)),
            ((0, 860), (490, 520)),
            ((0, 24), (44, 468)),
        ] {
            assert!(count(&a, xs, ys, black) > 20, "no text in {xs:?} x {ys:?}");
            assert_eq!(
                count(&b, xs, ys, black),
                0,
                "text in {xs:?} x {ys:?} without labels"
            );
        }
        // The legend's swatch and name sit in the top-right corner of the plot area.
        let corner = ((560, 836), (44, 80));
        assert!(count(&a, corner.0, corner.1, black) > 20);
        assert!(count(&b, corner.0, corner.1, black) == 0);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
