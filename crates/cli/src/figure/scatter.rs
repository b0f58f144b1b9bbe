//! Success against a continuous design variable (`study baseline-distance`: r = baseline /
//! distance): a point per condition with +- one standard error, coloured by group, an optional
//! shaded band (the paper's best range) and horizontal reference lines (the RGB baseline).

use std::path::Path;

use plotters::coord::Shift;
use plotters::prelude::*;

use super::{Chart, DrawResult, FONT, write};

/// One point: x, success rate and its standard error, the group it belongs to.
pub struct Point {
    pub x: f64,
    pub rate: f64,
    pub stderr: f64,
    pub group: usize,
}

/// A horizontal reference line for a group (RGB-DP at one distance).
pub struct Reference {
    pub rate: f64,
    pub group: usize,
}

pub struct Scatter<'a> {
    pub title: &'a str,
    pub x_desc: &'a str,
    pub points: &'a [Point],
    /// Group names and colours, by group index.
    pub groups: &'a [(String, RGBColor)],
    /// Shaded x interval, with its legend label.
    pub band: Option<(f64, f64, &'a str)>,
    pub references: &'a [Reference],
}

/// Writes `<stem>.png` and `<stem>.svg`.
pub fn success_scatter(stem: &Path, chart: &Scatter) -> anyhow::Result<()> {
    write(stem, (720, 400), chart)
}

impl Chart for Scatter<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult
    where
        DB::ErrorType: 'static,
    {
        let x_max = self.points.iter().map(|p| p.x).fold(0.01f64, f64::max) * 1.1;
        let mut chart = ChartBuilder::on(root)
            .caption(self.title, (FONT, 17))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(52)
            .build_cartesian_2d(0f64..x_max, 0f64..105.0)?;
        chart
            .configure_mesh()
            .x_desc(self.x_desc)
            .y_desc("success (%)")
            .x_label_formatter(&|x| format!("{x:.2}"))
            .y_label_formatter(&|y| format!("{y:.0}"))
            .label_style((FONT, 13))
            .axis_desc_style((FONT, 14))
            .draw()?;
        if let Some((lo, hi, label)) = self.band {
            chart
                .draw_series(std::iter::once(Rectangle::new(
                    [(lo, 0.0), (hi, 105.0)],
                    RGBColor(200, 200, 200).mix(0.4).filled(),
                )))?
                .label(label)
                .legend(|(x, y)| {
                    Rectangle::new([(x, y - 5), (x + 14, y + 5)], RGBColor(200, 200, 200).filled())
                });
        }
        for (g, (name, colour)) in self.groups.iter().enumerate() {
            let colour = *colour;
            for r in self.references.iter().filter(|r| r.group == g) {
                let y = 100.0 * r.rate;
                chart.draw_series(DashedLineSeries::new(
                    [(0.0, y), (x_max, y)],
                    6,
                    4,
                    colour.stroke_width(1),
                ))?;
            }
            let mine: Vec<&Point> = self.points.iter().filter(|p| p.group == g).collect();
            chart
                .draw_series(
                    mine.iter()
                        .map(|p| Circle::new((p.x, 100.0 * p.rate), 4, colour.filled())),
                )?
                .label(name.as_str())
                .legend(move |(x, y)| Circle::new((x + 7, y), 4, colour.filled()));
            chart.draw_series(mine.iter().map(|p| {
                let (y, e) = (100.0 * p.rate, 100.0 * p.stderr);
                ErrorBar::new_vertical(
                    p.x,
                    (y - e).max(0.0),
                    y,
                    (y + e).min(100.0),
                    colour.stroke_width(1),
                    6,
                )
            }))?;
        }
        chart
            .configure_series_labels()
            .label_font((FONT, 12))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()?;
        Ok(())
    }
}
