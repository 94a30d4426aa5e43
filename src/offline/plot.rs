//! PNG line charts for the offline tools (sim, replay, sweep): stacked panels sharing a time
//! axis, one legend per panel. Text uses the DejaVu Sans font compiled into the binary, so plots
//! render the same on a machine without fonts installed.
use std::path::Path;
use std::sync::Once;

use plotters::prelude::*;

/// A plot that could not be drawn or written.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// Drawing or writing the figure failed.
    #[error("plot {path}: {message}")]
    Draw {
        /// The figure's file.
        path: String,
        /// The plotting backend's reason.
        message: String,
    },
}

/// One line of a panel.
pub struct Series {
    /// Legend label.
    pub label: String,
    /// The (x, y) points, in drawing order.
    pub points: Vec<(f64, f64)>,
    /// Line colour.
    pub color: RGBColor,
    /// Thicker lines for the reference (truth) so overlaid predictions stay visible.
    pub width: u32,
}

impl Series {
    /// A thin line of `points`, labelled `label`.
    pub fn new(label: impl Into<String>, points: Vec<(f64, f64)>, color: RGBColor) -> Self {
        Series {
            label: label.into(),
            points,
            color,
            width: 1,
        }
    }

    /// The same line drawn thick (for the reference).
    pub fn thick(mut self) -> Self {
        self.width = 3;
        self
    }
}

/// One chart in a stacked figure.
pub struct Panel {
    /// Panel title.
    pub title: String,
    /// Y axis label.
    pub y_label: String,
    /// The lines drawn in the panel.
    pub series: Vec<Series>,
    /// Plot log10 of the values (non-positive values are left out), ticks labelled 1e-3 etc.:
    /// errors that differ by orders of magnitude stay readable side by side.
    pub log10: bool,
}

impl Panel {
    /// A linear-scale panel of `series`.
    pub fn new(title: impl Into<String>, y_label: impl Into<String>, series: Vec<Series>) -> Self {
        Panel {
            title: title.into(),
            y_label: y_label.into(),
            series,
            log10: false,
        }
    }

    /// The same panel on a log10 scale.
    pub fn log10(mut self) -> Self {
        self.log10 = true;
        self
    }

    fn transformed(&self, s: &Series) -> Vec<(f64, f64)> {
        if self.log10 {
            s.points
                .iter()
                .filter(|p| p.1 > 0.0)
                .map(|p| (p.0, p.1.log10()))
                .collect()
        } else {
            s.points.clone()
        }
    }
}

/// Width of the legend column right of each panel, pixels.
const LEGEND_WIDTH_PX: u32 = 190;

/// Distinct colours for up to ten series, in the order predictors are listed.
pub const PALETTE: [RGBColor; 10] = [
    RGBColor(0, 0, 0),
    RGBColor(214, 39, 40),
    RGBColor(31, 119, 180),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(23, 190, 207),
];

pub(crate) fn register_fonts() {
    static FONTS: Once = Once::new();
    FONTS.call_once(|| {
        // The bytes are a font shipped by the `dejavu` crate; failure would be a build defect.
        let _ = plotters::style::register_font(
            "sans-serif",
            FontStyle::Normal,
            dejavu::sans::regular(),
        );
        let _ = plotters::style::register_font("sans-serif", FontStyle::Bold, dejavu::sans::bold());
    });
}

fn finite_range(values: impl Iterator<Item = f64>) -> Option<(f64, f64)> {
    let mut lo = f64::INFINITY;
    let mut hi = f64::NEG_INFINITY;
    for v in values.filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if lo > hi {
        return None;
    }
    if hi - lo < 1e-12 {
        let pad = if lo.abs() > 1.0 {
            lo.abs() * 1e-3
        } else {
            1e-3
        };
        return Some((lo - pad, hi + pad));
    }
    let pad = (hi - lo) * 0.05;
    Some((lo - pad, hi + pad))
}

/// Draws `panels` stacked vertically over a shared x axis and writes a PNG of `width` pixels.
pub fn stacked_chart(
    path: &Path,
    figure_title: &str,
    x_label: &str,
    panels: &[Panel],
    width: u32,
) -> Result<(), PlotError> {
    register_fonts();
    let shown = path.display().to_string();
    let err = |e: &dyn std::fmt::Display| PlotError::Draw {
        path: shown.clone(),
        message: e.to_string(),
    };
    let panel_height = 300u32;
    let height = 60 + panel_height * panels.len().max(1) as u32;
    let root = BitMapBackend::new(path, (width, height)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let root = root
        .titled(
            figure_title,
            ("sans-serif", 26).into_font().style(FontStyle::Bold),
        )
        .map_err(|e| err(&e))?;
    let areas = root.split_evenly((panels.len().max(1), 1));
    let (x_min, x_max) = finite_range(
        panels
            .iter()
            .flat_map(|p| p.series.iter())
            .flat_map(|s| s.points.iter().map(|p| p.0)),
    )
    .unwrap_or((0.0, 1.0));
    for (panel, area) in panels.iter().zip(areas.iter()) {
        let lines: Vec<Vec<(f64, f64)>> =
            panel.series.iter().map(|s| panel.transformed(s)).collect();
        let (y_min, y_max) =
            finite_range(lines.iter().flat_map(|l| l.iter().map(|p| p.1))).unwrap_or((-1.0, 1.0));
        let (plot_area, legend_area) =
            area.split_horizontally(width.saturating_sub(LEGEND_WIDTH_PX));
        let mut chart = ChartBuilder::on(&plot_area)
            .caption(&panel.title, ("sans-serif", 20))
            .margin(8)
            .x_label_area_size(40)
            .y_label_area_size(80)
            .build_cartesian_2d(x_min..x_max, y_min..y_max)
            .map_err(|e| err(&e))?;
        let log10 = panel.log10;
        let y_fmt = move |v: &f64| {
            if log10 {
                format!("1e{v:.1}")
            } else {
                format!("{v}")
            }
        };
        chart
            .configure_mesh()
            .x_desc(x_label)
            .y_desc(panel.y_label.as_str())
            .y_label_formatter(&y_fmt)
            .label_style(("sans-serif", 14))
            .light_line_style(RGBColor(235, 235, 235))
            .draw()
            .map_err(|e| err(&e))?;
        for (s, line) in panel.series.iter().zip(lines) {
            let style = ShapeStyle::from(&s.color).stroke_width(s.width);
            chart
                .draw_series(LineSeries::new(
                    line.into_iter().filter(|p| p.1.is_finite()),
                    style,
                ))
                .map_err(|e| err(&e))?;
        }
        // The legend sits in its own column so it never hides data.
        for (i, s) in panel.series.iter().enumerate() {
            let y = 40 + 20 * i as i32;
            legend_area
                .draw(&PathElement::new(
                    vec![(5, y), (30, y)],
                    s.color.stroke_width(3),
                ))
                .map_err(|e| err(&e))?;
            legend_area
                .draw(&Text::new(
                    s.label.clone(),
                    (36, y - 8),
                    ("sans-serif", 14).into_font(),
                ))
                .map_err(|e| err(&e))?;
        }
    }
    root.present().map_err(|e| err(&e))?;
    Ok(())
}

/// Keeps at most `max_points` evenly spaced points: a 100 s, 1 kHz trace has 100k samples,
/// more than a 1400-pixel-wide chart can show.
pub fn decimate(points: Vec<(f64, f64)>, max_points: usize) -> Vec<(f64, f64)> {
    if points.len() <= max_points || max_points == 0 {
        return points;
    }
    let stride = points.len().div_ceil(max_points);
    points.into_iter().step_by(stride).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn writes_a_png_with_several_panels() {
        let dir = std::env::temp_dir().join(format!("ucavlink-plot-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("chart.png");
        let sine: Vec<(f64, f64)> = (0..500)
            .map(|i| (i as f64 * 0.01, (i as f64 * 0.01).sin()))
            .collect();
        let panels = [
            Panel::new(
                "sine",
                "y",
                vec![Series::new("sin", sine.clone(), PALETTE[1]).thick()],
            ),
            Panel::new(
                "with a NaN, log scale",
                "y",
                vec![Series::new(
                    "nan",
                    vec![(0.0, 1.0), (1.0, f64::NAN), (2.0, 3.0), (3.0, 0.0)],
                    PALETTE[2],
                )],
            )
            .log10(),
        ];
        stacked_chart(&path, "test", "t [s]", &panels, 800).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
        assert!(
            bytes.len() > 5_000,
            "a chart with text and lines is not tiny"
        );
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn decimate_keeps_ends_and_bound() {
        let pts: Vec<(f64, f64)> = (0..10_001).map(|i| (i as f64, 0.0)).collect();
        let d = decimate(pts, 1000);
        assert!(d.len() <= 1001);
        assert_eq!(d[0].0, 0.0);
    }
}
