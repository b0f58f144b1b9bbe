//! Every figure the project writes, in one style: an embedded DejaVu Sans (nothing read from the
//! system), a title, labelled axes with ticks, a legend or direct labels, one colour per method.
//! Charts are written as PNG (what reports show) and SVG beside it (the same figure, scalable).

use std::error::Error;
use std::path::Path;
use std::sync::Once;

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::FontStyle;

mod scatter;
pub use scatter::{Point, Reference, Scatter, success_scatter};

/// Method colours, the same in every chart: expert, StereoPolicy-DP, RGB-DP, then others.
pub const PALETTE: [RGBColor; 9] = [
    RGBColor(120, 120, 120),
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(188, 189, 34),
];

const FONT: &str = "sans-serif";

/// The colour of a policy's encoder variant in every chart.
pub fn method_colour(variant: sp_policy::encoder::EncoderVariant) -> RGBColor {
    use sp_policy::encoder::EncoderVariant;
    match variant {
        EncoderVariant::Stereo => PALETTE[1],
        EncoderVariant::Rgb => PALETTE[2],
        EncoderVariant::MultiView => PALETTE[3],
        EncoderVariant::Rgbd => PALETTE[4],
        EncoderVariant::Rgbd3dda => PALETTE[8],
        EncoderVariant::StateOnly => PALETTE[5],
        EncoderVariant::PcdPointnet => PALETTE[6],
        EncoderVariant::PcdDp3 => PALETTE[7],
    }
}

fn register_font() {
    static FONT_ONCE: Once = Once::new();
    FONT_ONCE.call_once(|| {
        if plotters::style::register_font(FONT, FontStyle::Normal, dejavu::sans::regular()).is_err() {
            unreachable!("the embedded DejaVu Sans parses");
        }
    });
}

type DrawResult = Result<(), Box<dyn Error>>;

/// A chart that draws itself on any plotters backend.
trait Chart {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult
    where
        DB::ErrorType: 'static;
}

/// Draws `chart` on a `size` canvas and writes it as `<stem>.png` and `<stem>.svg`, atomically.
fn write(stem: &Path, size: (u32, u32), chart: &impl Chart) -> anyhow::Result<()> {
    register_font();
    let mut rgb = vec![255u8; (size.0 * size.1 * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, size).into_drawing_area();
        root.fill(&WHITE).map_err(|e| anyhow::anyhow!("{e}"))?;
        chart
            .draw(&root)
            .map_err(|e| anyhow::anyhow!("drawing {}: {e}", stem.display()))?;
        root.present().map_err(|e| anyhow::anyhow!("{e}"))?;
    }
    let image = sp_data::Image {
        width: size.0 as usize,
        height: size.1 as usize,
        rgb,
    };
    image.write_png(&stem.with_extension("png"))?;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, size).into_drawing_area();
        root.fill(&WHITE).map_err(|e| anyhow::anyhow!("{e}"))?;
        chart
            .draw(&root)
            .map_err(|e| anyhow::anyhow!("drawing {}: {e}", stem.display()))?;
        root.present().map_err(|e| anyhow::anyhow!("{e}"))?;
    }
    sp_io::write_bytes_atomically(&stem.with_extension("svg"), svg.as_bytes())?;
    Ok(())
}

/// One bar of a success chart: a rate in [0, 1] and its standard error.
#[derive(Debug, Clone)]
pub struct Bar {
    pub label: String,
    pub rate: f64,
    pub stderr: f64,
    pub colour: RGBColor,
    /// The rate of each run the bar averages (training seeds), drawn as dots; empty: none.
    pub runs: Vec<f64>,
}

/// Success rates as bars with +- one standard error, each labelled with its value.
pub fn success_bars(stem: &Path, title: &str, bars: &[Bar]) -> anyhow::Result<()> {
    // each bar as wide as its longest label needs at the label font (about 7.5 px a character)
    let longest = bars.iter().map(|b| b.label.chars().count()).max().unwrap_or(0);
    let per_bar = (longest as u32 * 15 / 2 + 12).max(120);
    // and the title whole at the caption font (about 9 px a character)
    let title_width = title.chars().count() as u32 * 9 + 40;
    let width = (140 + per_bar * bars.len() as u32).max(360).max(title_width);
    write(stem, (width, 360), &Bars { title, bars })
}

struct Bars<'a> {
    title: &'a str,
    bars: &'a [Bar],
}

impl Chart for Bars<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult
    where
        DB::ErrorType: 'static,
    {
        let Self { title, bars } = *self;
        let n = bars.len().max(1);
        let mut chart = ChartBuilder::on(root)
            .caption(title, (FONT, 17))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(52)
            .build_cartesian_2d(-0.5f64..n as f64 - 0.5, 0f64..110.0)?;
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_labels(n)
            .x_label_formatter(&|x| {
                let i = x.round();
                if (x - i).abs() < 1e-6 && i >= 0.0 {
                    bars.get(i as usize).map_or(String::new(), |b| b.label.clone())
                } else {
                    String::new()
                }
            })
            .y_desc("success (%)")
            .y_labels(6)
            .y_label_formatter(&|y| format!("{y:.0}"))
            .label_style((FONT, 13))
            .axis_desc_style((FONT, 14))
            .draw()?;
        for (i, bar) in bars.iter().enumerate() {
            let x = i as f64;
            let (value, err) = (100.0 * bar.rate, 100.0 * bar.stderr);
            chart.draw_series([Rectangle::new(
                [(x - 0.32, 0.0), (x + 0.32, value)],
                bar.colour.filled(),
            )])?;
            let (lo, hi) = ((value - err).max(0.0), (value + err).min(100.0));
            chart.draw_series([ErrorBar::new_vertical(
                x,
                lo,
                value,
                hi,
                BLACK.stroke_width(2),
                12,
            )])?;
            // the runs side by side across the bar's middle half
            let spacing = 0.36 / bar.runs.len().max(1) as f64;
            chart.draw_series(bar.runs.iter().enumerate().map(|(j, run)| {
                let dx = (j as f64 - (bar.runs.len() as f64 - 1.0) / 2.0) * spacing;
                Circle::new((x + dx, 100.0 * run), 4, ShapeStyle::from(&BLACK).stroke_width(2))
            }))?;
            // the value above the error bar and above every run's dot
            let top = bar.runs.iter().fold(hi, |top, run| top.max(100.0 * run));
            chart.draw_series([Text::new(
                format!("{value:.0}% ± {err:.0}"),
                (x - 0.3, (top + 9.0).min(108.0)),
                (FONT, 13),
            )])?;
        }
        Ok(())
    }
}

/// One line of a curve chart.
#[derive(Debug, Clone)]
pub struct Series {
    pub label: String,
    /// (x, y); y must be positive on a log axis.
    pub points: Vec<(f64, f64)>,
    pub colour: RGBColor,
    /// Drawn as markers (validation, evaluations) rather than a line.
    pub markers: bool,
}

impl Series {
    /// A per-step training loss as a line: the mean of each of at most 200 equal bins of steps,
    /// at the bin's last step (raw per-step losses are too noisy to read).
    pub fn binned_loss(label: impl Into<String>, losses: &[f32], colour: RGBColor) -> Self {
        let bin = losses.len().div_ceil(200).max(1);
        let points = losses
            .chunks(bin)
            .enumerate()
            .map(|(i, chunk)| {
                let mean = chunk.iter().map(|&v| v as f64).sum::<f64>() / chunk.len() as f64;
                ((i * bin + chunk.len()) as f64, mean)
            })
            .collect();
        Self {
            label: label.into(),
            points,
            colour,
            markers: false,
        }
    }

    /// One marker: a validation loss after `step` steps.
    pub fn marker(label: impl Into<String>, step: usize, value: f64, colour: RGBColor) -> Self {
        Self {
            label: label.into(),
            points: vec![(step as f64, value)],
            colour,
            markers: true,
        }
    }
}

/// Curves on a log y axis (losses), with a legend.
pub fn log_curves(
    stem: &Path,
    title: &str,
    x_desc: &str,
    y_desc: &str,
    series: &[Series],
) -> anyhow::Result<()> {
    let chart = LogCurves {
        title,
        x_desc,
        y_desc,
        series,
    };
    write(stem, (640, 400), &chart)
}

struct LogCurves<'a> {
    title: &'a str,
    x_desc: &'a str,
    y_desc: &'a str,
    series: &'a [Series],
}

impl Chart for LogCurves<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult
    where
        DB::ErrorType: 'static,
    {
        let Self {
            title,
            x_desc,
            y_desc,
            series,
        } = *self;
        let finite = || {
            series
                .iter()
                .flat_map(|s| s.points.iter())
                .filter(|(x, y)| x.is_finite() && y.is_finite() && *y > 0.0)
        };
        let x_max = finite().map(|p| p.0).fold(1.0f64, f64::max);
        let (y_lo, y_hi) = finite().fold((f64::INFINITY, 0f64), |(lo, hi), p| (lo.min(p.1), hi.max(p.1)));
        let (y_lo, y_hi) = if y_lo.is_finite() {
            (y_lo * 0.8, (y_hi * 1.25).max(y_lo * 2.0))
        } else {
            (1e-3, 1.0)
        };
        let mut chart = ChartBuilder::on(root)
            .caption(title, (FONT, 17))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(64)
            .build_cartesian_2d(0f64..x_max, (y_lo..y_hi).log_scale())?;
        chart
            .configure_mesh()
            .x_desc(x_desc)
            .y_desc(y_desc)
            .y_label_formatter(&|y| format!("{y:.0e}"))
            .x_label_formatter(&|x| format!("{x:.0}"))
            .label_style((FONT, 13))
            .axis_desc_style((FONT, 14))
            .draw()?;
        for s in series {
            let colour = s.colour;
            let points = s
                .points
                .iter()
                .copied()
                .filter(|(_, y)| *y > 0.0 && y.is_finite());
            let drawn = if s.markers {
                chart.draw_series(points.map(|p| Circle::new(p, 4, colour.filled())))?
            } else {
                chart.draw_series(LineSeries::new(points, colour.stroke_width(2)))?
            };
            let markers = s.markers;
            drawn.label(s.label.clone()).legend(move |(x, y)| {
                if markers {
                    Circle::new((x + 8, y), 4, colour.filled()).into_dyn()
                } else {
                    PathElement::new(vec![(x, y), (x + 16, y)], colour.stroke_width(2)).into_dyn()
                }
            });
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .label_font((FONT, 13))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()?;
        Ok(())
    }
}

/// Success rate at each evaluation step, with +- one standard error (`train --eval-every`).
pub fn success_curve(
    stem: &Path,
    title: &str,
    points: &[(f64, f64, f64)],
    colour: RGBColor,
) -> anyhow::Result<()> {
    let chart = SuccessCurve {
        title,
        points,
        colour,
    };
    write(stem, (640, 360), &chart)
}

struct SuccessCurve<'a> {
    title: &'a str,
    /// (step, rate, stderr)
    points: &'a [(f64, f64, f64)],
    colour: RGBColor,
}

impl Chart for SuccessCurve<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult
    where
        DB::ErrorType: 'static,
    {
        let Self {
            title,
            points,
            colour,
        } = *self;
        let x_max = points.iter().map(|p| p.0).fold(1.0f64, f64::max) * 1.05;
        let mut chart = ChartBuilder::on(root)
            .caption(title, (FONT, 17))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(52)
            .build_cartesian_2d(0f64..x_max, 0f64..105.0)?;
        chart
            .configure_mesh()
            .x_desc("training step")
            .y_desc("success (%)")
            .x_label_formatter(&|x| format!("{x:.0}"))
            .y_label_formatter(&|y| format!("{y:.0}"))
            .label_style((FONT, 13))
            .axis_desc_style((FONT, 14))
            .draw()?;
        let pct = |p: &(f64, f64, f64)| (p.0, 100.0 * p.1, 100.0 * p.2);
        chart.draw_series(LineSeries::new(
            points.iter().map(pct).map(|(x, y, _)| (x, y)),
            colour.stroke_width(2),
        ))?;
        chart.draw_series(points.iter().map(pct).map(|(x, y, e)| {
            ErrorBar::new_vertical(
                x,
                (y - e).max(0.0),
                y,
                (y + e).min(100.0),
                colour.stroke_width(2),
                10,
            )
        }))?;
        Ok(())
    }
}

/// Writes `lines` of text in bands above the rows of `rows` (each an image, all the same
/// width), stacked: a labelled contact sheet.
pub fn labelled_rows(rows: &[(String, sp_data::Image)]) -> anyhow::Result<sp_data::Image> {
    register_font();
    const BAND: usize = 18;
    let width = rows.iter().map(|(_, r)| r.width).max().unwrap_or(0);
    let height: usize = rows.iter().map(|(_, r)| BAND + r.height).sum();
    let mut rgb = vec![255u8; width * height * 3];
    let mut y0 = 0;
    for (_, row) in rows {
        y0 += BAND;
        for y in 0..row.height {
            let dst = ((y0 + y) * width) * 3;
            rgb[dst..dst + row.width * 3]
                .copy_from_slice(&row.rgb[y * row.width * 3..(y + 1) * row.width * 3]);
        }
        y0 += row.height;
    }
    {
        let root = BitMapBackend::with_buffer(&mut rgb, (width as u32, height as u32)).into_drawing_area();
        let mut y0 = 0;
        for (label, row) in rows {
            root.draw(&Text::new(label.clone(), (4, y0 as i32 + 2), (FONT, 13)))
                .map_err(|e| anyhow::anyhow!("{e}"))?;
            y0 += BAND + row.height;
        }
        root.present().map_err(|e| anyhow::anyhow!("{e}"))?;
    }
    Ok(sp_data::Image { width, height, rgb })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn charts_write_png_and_svg_with_their_text() {
        let dir = std::env::temp_dir().join(format!("sp-figure-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap_or_else(|e| panic!("{e}"));
        let bars = [
            Bar {
                label: "StereoPolicy-DP".into(),
                rate: 0.9,
                stderr: 0.04,
                colour: PALETTE[1],
                runs: vec![0.86, 0.94],
            },
            Bar {
                label: "RGB-DP".into(),
                rate: 0.5,
                stderr: 0.07,
                colour: PALETTE[2],
                runs: Vec::new(),
            },
        ];
        success_bars(&dir.join("success"), "reach: success over 50 seeds", &bars)
            .unwrap_or_else(|e| panic!("{e}"));
        let svg = std::fs::read_to_string(dir.join("success.svg")).unwrap_or_else(|e| panic!("{e}"));
        for text in [
            "reach: success over 50 seeds",
            "StereoPolicy-DP",
            "RGB-DP",
            "success (%)",
            "90% ± 4",
        ] {
            assert!(svg.contains(text), "the SVG lacks {text:?}");
        }
        let png = std::fs::read(dir.join("success.png")).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(&png[1..4], b"PNG");
        // A long title widens the chart instead of running off its edge.
        let title = "hang, 5 training seeds per method, 50 report seeds each, DDPM-100";
        success_bars(&dir.join("long"), title, &bars).unwrap_or_else(|e| panic!("{e}"));
        let png = std::fs::read(dir.join("long.png")).unwrap_or_else(|e| panic!("{e}"));
        let width = u32::from_be_bytes([png[16], png[17], png[18], png[19]]);
        assert!(
            width >= title.len() as u32 * 9,
            "{width} px for a title of {} characters",
            title.len()
        );
        let loss = Series {
            label: "training".into(),
            points: (1..100).map(|i| (i as f64, 1.0 / i as f64)).collect(),
            colour: PALETTE[1],
            markers: false,
        };
        log_curves(&dir.join("loss"), "loss", "step", "MSE", &[loss]).unwrap_or_else(|e| panic!("{e}"));
        let svg = std::fs::read_to_string(dir.join("loss.svg")).unwrap_or_else(|e| panic!("{e}"));
        assert!(svg.contains("training") && svg.contains("MSE"));
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn labelled_rows_stack_bands_and_rows() {
        let row = sp_data::Image {
            width: 60,
            height: 10,
            rgb: vec![0; 60 * 10 * 3],
        };
        let sheet = labelled_rows(&[("seed 1".into(), row.clone()), ("seed 2".into(), row)])
            .unwrap_or_else(|e| panic!("{e}"));
        assert_eq!((sheet.width, sheet.height), (60, 2 * (18 + 10)));
        // The band holds dark text pixels; the row below it is the row's own black.
        let band_dark = (0..18 * 60).filter(|&p| sheet.rgb[3 * p] < 128).count();
        assert!(band_dark > 0, "the label is drawn");
        assert_eq!(sheet.rgb[3 * (18 * 60 + 5)], 0);
    }
}
