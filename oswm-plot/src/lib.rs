//! PNG plots through plotters: line charts (loss curves, learning curves), histograms and
//! heat maps, each with a title, labelled axes and a legend. Text is DejaVu Sans, embedded
//! by the `dejavu` crate and registered once with plotters' ab_glyph renderer, so a plot
//! looks the same on every machine and needs no system font. Every chart is rendered
//! into a buffer, encoded as PNG and written atomically: a failed plot leaves no
//! half-written file behind.

use plotters::coord::ranged1d::ValueFormatter;
use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::Path;
use std::sync::OnceLock;

/// A colour.
pub type Rgb = [u8; 3];

/// Distinct series colours (matplotlib's first five, then grey).
pub const PALETTE: [Rgb; 6] = [
    [31, 119, 180],
    [214, 39, 40],
    [44, 160, 44],
    [255, 127, 14],
    [148, 103, 189],
    [90, 90, 90],
];

/// The font family every text of a chart uses (registered from the embedded bytes).
const FONT: &str = "sans-serif";
/// Title, axis-label and tick/legend text heights, in pixels.
const TITLE_PX: u32 = 22;
const LABEL_PX: u32 = 16;
const TICK_PX: u32 = 13;

/// What a chart says about itself: its title and what its axes hold (with units).
#[derive(Debug, Clone, Copy)]
pub struct Labels<'a> {
    /// Title, above the plot.
    pub title: &'a str,
    /// What the x axis holds, with its unit.
    pub x: &'a str,
    /// What the y axis holds, with its unit.
    pub y: &'a str,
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

fn rgb(c: Rgb) -> RGBColor {
    RGBColor(c[0], c[1], c[2])
}

/// Any plotters failure as an I/O error (what a caller reports with the path).
fn io_err(e: impl std::fmt::Display) -> std::io::Error {
    std::io::Error::other(format!("drawing the plot: {e}"))
}

/// Registers the embedded font once per process.
fn register_font() -> std::io::Result<()> {
    static DONE: OnceLock<Result<(), String>> = OnceLock::new();
    DONE.get_or_init(|| {
        plotters::style::register_font(FONT, FontStyle::Normal, dejavu::sans::regular())
            .map_err(|_| "the embedded DejaVu Sans font does not parse".to_string())
    })
    .clone()
    .map_err(std::io::Error::other)
}

/// Renders `draw` on a white `w` x `h` canvas and writes it to `path` as PNG, atomically.
fn render(
    (w, h): (u32, u32),
    path: &Path,
    draw: impl FnOnce(&DrawingArea<BitMapBackend, Shift>) -> std::io::Result<()>,
) -> std::io::Result<()> {
    register_font()?;
    let mut px = vec![255u8; (w * h * 3) as usize]; // [h, w, 3] RGB
    {
        let root = BitMapBackend::with_buffer(&mut px, (w, h)).into_drawing_area();
        draw(&root)?;
        root.present().map_err(io_err)?;
    }
    let mut bytes = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut bytes, w, h);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut wr = enc.write_header().map_err(std::io::Error::other)?;
        wr.write_image_data(&px).map_err(std::io::Error::other)?;
    }
    oswm_files::write_atomic(path, &bytes)
}

/// A tick label on an axis spanning `span`: short, in scientific notation where plain
/// digits would not be.
fn tick(v: f64, span: f64) -> String {
    // A tick at zero computed as a sum of steps lands a rounding error away from it.
    if v.abs() < 1e-9 * span.abs() {
        "0".into()
    } else if v.abs() >= 1e5 || v.abs() < 1e-2 {
        format!("{v:.1e}")
    } else if v.abs() >= 100.0 {
        format!("{v:.0}")
    } else {
        let s = format!("{v:.3}");
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    }
}

/// Ticks of a log axis over `(lo, hi)` (both > 0): 1, 2 and 5 times each power of ten
/// inside it, or, where fewer than three of those fall inside, round linear steps.
fn log_ticks((lo, hi): (f64, f64)) -> Vec<f64> {
    let mut ticks = Vec::new();
    for k in (lo.log10().floor() as i32)..=(hi.log10().ceil() as i32) {
        for m in [1.0, 2.0, 5.0] {
            let v = m * 10f64.powi(k);
            if v >= lo && v <= hi {
                ticks.push(v);
            }
        }
    }
    if ticks.len() >= 3 {
        return ticks;
    }
    // A round step (1, 2 or 5 times a power of ten) giving about five ticks.
    let raw = (hi - lo) / 5.0;
    let p = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 5.0, 10.0]
        .iter()
        .map(|m| m * p)
        .find(|s| *s >= raw)
        .unwrap_or(10.0 * p);
    let first = (lo / step).ceil() as i64;
    let last = (hi / step).floor() as i64;
    (first..=last).map(|i| i as f64 * step).collect()
}

/// `(lo, hi)` widened where it is empty or a single value, so an axis has extent.
fn extent((lo, hi): (f64, f64), log: bool) -> (f64, f64) {
    if lo > hi {
        return if log { (0.1, 1.0) } else { (0.0, 1.0) };
    }
    if hi > lo {
        return (lo, hi);
    }
    if log {
        (lo / 2.0, lo * 2.0)
    } else {
        let d = lo.abs().max(1e-6);
        (lo - d / 2.0, lo + d / 2.0)
    }
}

/// A line chart of several series; `log_y` for losses (points with y <= 0 are left out
/// there, as are non-finite points everywhere; the log axis is ticked at 1, 2 and 5 times
/// the powers of ten inside it, or at round linear steps where its data span too little
/// of a decade for three of those).
pub fn line_chart(
    labels: &Labels,
    series: &[Series],
    log_y: bool,
    path: &Path,
) -> std::io::Result<()> {
    let keep = |p: &&(f64, f64)| p.0.is_finite() && p.1.is_finite() && (!log_y || p.1 > 0.0);
    let all = || series.iter().flat_map(|s| s.points.iter()).filter(keep);
    let fold = |a: (f64, f64), v: f64| (a.0.min(v), a.1.max(v));
    let xs = extent(all().map(|p| p.0).fold((f64::MAX, f64::MIN), fold), false);
    let ys = extent(all().map(|p| p.1).fold((f64::MAX, f64::MIN), fold), log_y);
    render((860, 520), path, |root| {
        let mut b = ChartBuilder::on(root);
        b.caption(labels.title, (FONT, TITLE_PX))
            .margin(12)
            .x_label_area_size(48)
            .y_label_area_size(72);
        if log_y {
            let ticks = log_ticks(ys);
            let mut chart = b
                .build_cartesian_2d(xs.0..xs.1, (ys.0..ys.1).log_scale().with_key_points(ticks))
                .map_err(io_err)?;
            mesh(&mut chart, labels)?;
            lines(&mut chart, series, &keep)?;
            legend(&mut chart, series)
        } else {
            let mut chart = b
                .build_cartesian_2d(xs.0..xs.1, ys.0..ys.1)
                .map_err(io_err)?;
            mesh(&mut chart, labels)?;
            lines(&mut chart, series, &keep)?;
            legend(&mut chart, series)
        }
    })
}

/// The axes: ticks, grid and the two axis labels.
fn mesh<'a, Y>(
    chart: &mut ChartContext<'a, BitMapBackend<'a>, Cartesian2d<RangedCoordf64, Y>>,
    labels: &Labels,
) -> std::io::Result<()>
where
    Y: Ranged<ValueType = f64> + ValueFormatter<f64>,
{
    let (xr, yr) = (chart.x_range(), chart.y_range());
    let (x_span, y_span) = (xr.end - xr.start, yr.end - yr.start);
    chart
        .configure_mesh()
        .x_desc(labels.x)
        .y_desc(labels.y)
        .axis_desc_style((FONT, LABEL_PX))
        .label_style((FONT, TICK_PX))
        .x_label_formatter(&|v| tick(*v, x_span))
        .y_label_formatter(&|v| tick(*v, y_span))
        .light_line_style(RGBColor(235, 235, 235))
        .draw()
        .map_err(io_err)
}

/// Each series as a line of its colour (a lone point as a small square).
fn lines<'a, Y>(
    chart: &mut ChartContext<'a, BitMapBackend<'a>, Cartesian2d<RangedCoordf64, Y>>,
    series: &[Series],
    keep: &dyn Fn(&&(f64, f64)) -> bool,
) -> std::io::Result<()>
where
    Y: Ranged<ValueType = f64>,
{
    for s in series {
        let color = rgb(s.color);
        let pts: Vec<(f64, f64)> = s.points.iter().filter(keep).copied().collect();
        let style = ShapeStyle::from(color).stroke_width(2);
        let drawn = if pts.len() == 1 {
            chart.draw_series(std::iter::once(Rectangle::new(
                [pts[0], pts[0]],
                style.filled(),
            )))
        } else {
            chart.draw_series(LineSeries::new(pts, style))
        }
        .map_err(io_err)?;
        if !s.name.is_empty() {
            drawn.label(s.name).legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 22, y)], color.stroke_width(3))
            });
        }
    }
    Ok(())
}

/// The legend box in the upper right, when any series has a name.
fn legend<'a, Y>(
    chart: &mut ChartContext<'a, BitMapBackend<'a>, Cartesian2d<RangedCoordf64, Y>>,
    series: &[Series],
) -> std::io::Result<()>
where
    Y: Ranged<ValueType = f64>,
{
    if series.iter().all(|s| s.name.is_empty()) {
        return Ok(());
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .label_font((FONT, TICK_PX))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(io_err)
}

/// A histogram of `values` in `bins` bins (the y axis counts values; non-finite values
/// are left out).
pub fn histogram(
    labels: &Labels,
    values: &[f32],
    (bins, color): (usize, Rgb),
    path: &Path,
) -> std::io::Result<()> {
    let bins = bins.max(1);
    let finite: Vec<f64> = values
        .iter()
        .filter(|v| v.is_finite())
        .map(|v| *v as f64)
        .collect();
    let range = finite
        .iter()
        .fold((f64::MAX, f64::MIN), |(a, b), v| (a.min(*v), b.max(*v)));
    let (lo, hi) = extent(range, false);
    let mut counts = vec![0usize; bins];
    for v in &finite {
        let i = (((v - lo) / (hi - lo)) * bins as f64) as usize;
        counts[i.min(bins - 1)] += 1;
    }
    let top = counts.iter().copied().max().unwrap_or(0).max(1) as f64 * 1.05;
    render((700, 440), path, |root| {
        let mut chart = ChartBuilder::on(root)
            .caption(labels.title, (FONT, TITLE_PX))
            .margin(12)
            .x_label_area_size(48)
            .y_label_area_size(72)
            .build_cartesian_2d(lo..hi, 0.0..top)
            .map_err(io_err)?;
        mesh(&mut chart, labels)?;
        let width = (hi - lo) / bins as f64;
        let fill = rgb(color).filled();
        chart
            .draw_series(
                counts
                    .iter()
                    .enumerate()
                    .filter(|c| *c.1 > 0)
                    .map(|(i, n)| {
                        let a = lo + width * i as f64;
                        Rectangle::new([(a, 0.0), (a + width * 0.96, *n as f64)], fill)
                    }),
            )
            .map_err(io_err)?;
        Ok(())
    })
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

/// The colour of cells without a value.
const NO_VALUE: Rgb = [200, 200, 200];

/// Heat maps side by side (one per grid, rows top to bottom, each with its name), on one
/// colour scale from the smallest to the largest finite value of all of them, shown by a
/// colour bar whose axis is labelled `labels.y`; `labels.x` says what a map's cells are.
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
    let range = finite.fold((f64::MAX, f64::MIN), |(a, b), v| (a.min(*v), b.max(*v)));
    let (lo, hi) = if range.1 > range.0 {
        range
    } else if range.0 <= range.1 {
        (range.0 - 1.0, range.0 + 1.0)
    } else {
        (0.0, 1.0)
    };
    let rows = grids.iter().map(|g| g.1.len()).max().unwrap_or(1).max(1);
    let cols = grids
        .iter()
        .map(|g| g.1.first().map_or(0, |r| r.len()))
        .max()
        .unwrap_or(1)
        .max(1);
    let cell = 26u32;
    let panel = (cols as u32 * cell + 24, rows as u32 * cell + 40);
    let w = (grids.len().max(1) as u32 * panel.0 + 24).max(720);
    let h = 50 + panel.1 + 40 + 90;
    render((w, h), path, |root| {
        let root = root
            .titled(labels.title, (FONT, TITLE_PX))
            .map_err(io_err)?;
        let (maps, below) = root.split_vertically(panel.1 + 40);
        let (maps, note) = maps.split_vertically(panel.1);
        for (area, (name, grid)) in maps.split_evenly((1, grids.len().max(1))).iter().zip(grids) {
            let mut chart = ChartBuilder::on(area)
                .caption(*name, (FONT, LABEL_PX))
                .margin(8)
                .build_cartesian_2d(0..cols, 0..rows)
                .map_err(io_err)?;
            let cells = grid.iter().enumerate().flat_map(|(r, row)| {
                row.iter().enumerate().map(move |(k, v)| {
                    let c = if v.is_finite() {
                        diverging((v - lo) / (hi - lo))
                    } else {
                        NO_VALUE
                    };
                    // Row 0 at the top: the chart's y grows upwards.
                    let y = rows - 1 - r;
                    Rectangle::new([(k, y + 1), (k + 1, y)], rgb(c).filled())
                })
            });
            chart.draw_series(cells).map_err(io_err)?;
        }
        note.draw_text(labels.x, &(FONT, TICK_PX).into_text_style(&note), (24, 8))
            .map_err(io_err)?;
        let mut bar = ChartBuilder::on(&below)
            .margin_left(80)
            .margin_right(80)
            .margin_bottom(8)
            .x_label_area_size(52)
            .build_cartesian_2d(lo..hi, 0.0..1.0)
            .map_err(io_err)?;
        bar.configure_mesh()
            .disable_y_axis()
            .disable_mesh()
            .x_desc(labels.y)
            .axis_desc_style((FONT, LABEL_PX))
            .label_style((FONT, TICK_PX))
            .x_label_formatter(&|v| tick(*v, hi - lo))
            .draw()
            .map_err(io_err)?;
        let steps = 200;
        bar.draw_series((0..steps).map(|i| {
            let (a, b) = (i as f64 / steps as f64, (i + 1) as f64 / steps as f64);
            Rectangle::new(
                [(lo + (hi - lo) * a, 0.0), (lo + (hi - lo) * b, 1.0)],
                rgb(diverging(a)).filled(),
            )
        }))
        .map_err(io_err)?;
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// (width, RGB pixels) of a PNG file.
    fn decode(path: &Path) -> (usize, Vec<u8>) {
        let file = std::io::BufReader::new(std::fs::File::open(path).unwrap());
        let mut r = png::Decoder::new(file).read_info().unwrap();
        let mut buf = vec![0; r.output_buffer_size().unwrap()];
        let info = r.next_frame(&mut buf).unwrap();
        (info.width as usize, buf[..info.buffer_size()].to_vec())
    }

    /// Dark (text or line) pixels in columns `x0..x1`, rows `y0..y1`.
    fn dark(img: &(usize, Vec<u8>), (x0, x1): (usize, usize), (y0, y1): (usize, usize)) -> usize {
        let (w, px) = img;
        (y0..y1)
            .flat_map(|y| (x0..x1).map(move |x| (x, y)))
            .filter(|(x, y)| {
                let p = &px[(y * w + x) * 3..(y * w + x) * 3 + 3];
                p.iter().map(|v| *v as u32).sum::<u32>() < 200
            })
            .count()
    }

    /// The labels of the charts whose text the test does not look at.
    const LABELS: Labels = Labels {
        title: "a chart",
        x: "x (m)",
        y: "y (s)",
    };

    fn temp_dir(name: &str) -> std::path::PathBuf {
        let dir = std::env::temp_dir().join(format!("oswm-plot-{name}-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    #[test]
    fn a_line_chart_has_its_title_axis_labels_and_legend() {
        let dir = temp_dir("line");
        let pts: Vec<(f64, f64)> = (0..50)
            .map(|i| (i as f64, 1.5 + (i as f64 / 5.0).sin()))
            .collect();
        let series = |name| {
            [Series {
                name,
                points: &pts,
                color: PALETTE[1],
            }]
        };
        let labelled = Labels {
            title: "Title of the chart",
            x: "x axis (s)",
            y: "y axis (m)",
        };
        let bare = Labels {
            title: "",
            x: "",
            y: "",
        };
        for log_y in [false, true] {
            let (a, b) = (dir.join("a.png"), dir.join("b.png"));
            line_chart(&labelled, &series("a series"), log_y, &a).unwrap();
            line_chart(&bare, &series(""), log_y, &b).unwrap();
            let (a, b) = (decode(&a), decode(&b));
            // Title band, x-label band, y-label band: text exactly where labels were given.
            for (xs, ys) in [
                ((300, 560), (5, 32)),
                ((300, 560), (488, 515)),
                ((0, 28), (150, 370)),
            ] {
                assert!(dark(&a, xs, ys) > 30, "no text in {xs:?} x {ys:?}");
                assert_eq!(
                    dark(&b, xs, ys),
                    0,
                    "text in {xs:?} x {ys:?} without labels"
                );
            }
            // The legend's box, swatch and name sit in the top-right corner of the plot.
            let corner = ((700, 848), (40, 80));
            assert!(dark(&a, corner.0, corner.1) > 60);
            assert!(dark(&b, corner.0, corner.1) < 10);
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_tick_a_rounding_error_from_zero_reads_0_and_small_values_stay() {
        assert_eq!(tick(-2.8e-17, 0.6), "0");
        assert_eq!(tick(0.0, 1.0), "0");
        // On an axis of tiny values a tiny tick is a value, not zero.
        assert_eq!(tick(2.0e-13, 1.0e-12), "2.0e-13");
        assert_eq!(tick(0.25, 1.0), "0.25");
    }

    #[test]
    fn a_log_chart_within_one_decade_still_has_y_ticks() {
        let dir = temp_dir("decade");
        let pts: Vec<(f64, f64)> = (0..20).map(|i| (i as f64, 0.6 - 0.01 * i as f64)).collect();
        let series = [Series {
            name: "",
            points: &pts,
            color: PALETTE[0],
        }];
        let path = dir.join("d.png");
        line_chart(&LABELS, &series, true, &path).unwrap();
        // Tick labels sit between the y-axis label and the axis.
        let img = decode(&path);
        assert!(dark(&img, (40, 80), (60, 440)) > 100, "no y tick labels");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn series_are_drawn_in_their_colours_and_non_finite_points_are_left_out() {
        let dir = temp_dir("colours");
        let pts: Vec<(f64, f64)> = vec![(0.0, 1.0), (1.0, f64::NAN), (2.0, 2.0), (3.0, 0.0)];
        let path = dir.join("c.png");
        let series = [Series {
            name: "s",
            points: &pts,
            color: PALETTE[2],
        }];
        // On a log axis the point at y = 0 is dropped; the NaN everywhere.
        line_chart(&LABELS, &series, true, &path).unwrap();
        let (w, px) = decode(&path);
        let green = px.chunks(3).filter(|p| p == &PALETTE[2].as_slice()).count();
        assert!(
            green > 200,
            "{green} pixels of the series' colour ({w} wide)"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_histogram_counts_its_values_in_bars() {
        let dir = temp_dir("hist");
        let path = dir.join("h.png");
        // Every value in the lowest of 4 bins but one in the highest: the first bar is
        // tall, the last one short, the middle two absent.
        let mut values = vec![0.0f32; 99];
        values.push(1.0);
        values.push(f32::NAN);
        histogram(&LABELS, &values, (4, PALETTE[0]), &path).unwrap();
        let (w, px) = decode(&path);
        let h = px.len() / 3 / w;
        let column = |x: usize| {
            (0..h)
                .filter(|y| px[(y * w + x) * 3..(y * w + x) * 3 + 3] == PALETTE[0])
                .count()
        };
        // The plot spans about x = 84..688: bins of ~150 px.
        let (first, middle, last) = (column(150), column(380), column(640));
        assert!(first > 250, "first bar {first} px tall");
        assert_eq!(middle, 0);
        assert!((1..10).contains(&last), "last bar {last} px tall");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn heat_maps_share_one_colour_scale_and_grey_out_missing_cells() {
        let dir = temp_dir("heat");
        let path = dir.join("m.png");
        let lowest = vec![vec![-1.0, f64::NAN]];
        let highest = vec![vec![1.0, 1.0]];
        heatmaps(&LABELS, &[("a", lowest), ("b", highest)], &path).unwrap();
        let (_, px) = decode(&path);
        let pixels = |c: Rgb| px.chunks(3).filter(|p| *p == c.as_slice()).count();
        let (low, high, grey) = (
            pixels(diverging(0.0)),
            pixels(diverging(1.0)),
            pixels(NO_VALUE),
        );
        // One grey cell of some thousand pixels; one lowest cell (and the colour bar's
        // end); the two highest cells of the second map, as large.
        assert!(grey > 1000, "{grey} grey pixels");
        assert_eq!((low as f64 / grey as f64).round(), 1.0, "{low} vs {grey}");
        assert_eq!((high as f64 / grey as f64).round(), 2.0, "{high} vs {grey}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_plot_that_cannot_be_written_is_an_error_and_leaves_nothing() {
        let dir = temp_dir("unwritable");
        let path = dir.join("no-such-folder").join("p.png");
        assert!(histogram(&LABELS, &[1.0], (4, PALETTE[0]), &path).is_err());
        assert!(!dir.join("no-such-folder").exists());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
