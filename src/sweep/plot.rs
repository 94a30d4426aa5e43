//! The campaign's figures: per state, the distribution of the per-flight RMS error of every
//! predictor, as box plots (`rms_boxplot.png`, one box per airframe × link) and as empirical
//! CDFs (drawn as quantile curves) on a log scale (`rms_cdf_<state>.png`, one panel per airframe × link).
use std::path::{Path, PathBuf};

use plotters::prelude::*;

use super::SweepError;
use super::aggregate::RunRow;
use crate::estimate::PredictorKind;
use crate::offline::output::color_of;
use crate::offline::plot::{self, PALETTE, Panel, PlotError, Series};

const STATES: [(&str, &str, &str); 3] = [
    ("H", "altitude H", "RMS H [m]"),
    ("Vy", "climb rate V_y", "RMS V_y [m/s]"),
    ("ay", "vertical acceleration a_y", "RMS a_y [m/s²]"),
];

/// (airframe, link) groups and predictors in the order the rows give them.
fn keys(rows: &[RunRow]) -> (Vec<(String, String)>, Vec<PredictorKind>) {
    let mut groups: Vec<(String, String)> = Vec::new();
    let mut kinds = Vec::new();
    for r in rows {
        if !groups.iter().any(|(a, l)| *a == r.airframe && *l == r.link) {
            groups.push((r.airframe.clone(), r.link.clone()));
        }
        if !kinds.contains(&r.predictor) {
            kinds.push(r.predictor);
        }
    }
    (groups, kinds)
}

fn rms_values(
    rows: &[RunRow],
    group: &(String, String),
    kind: PredictorKind,
    state: usize,
) -> Vec<f64> {
    rows.iter()
        .filter(|r| r.predictor == kind && r.airframe == group.0 && r.link == group.1)
        .map(|r| r.errors.as_array()[state].rms)
        .collect()
}

/// `rms_cdf_<state>.png`: fraction of flights (x) whose RMS error is at most y (log scale).
fn write_cdfs(dir: &Path, rows: &[RunRow]) -> Result<Vec<PathBuf>, SweepError> {
    let (groups, kinds) = keys(rows);
    let mut written = Vec::new();
    for (state, (short, long, unit)) in STATES.iter().enumerate() {
        let panels: Vec<Panel> = groups
            .iter()
            .map(|group| {
                let series = kinds
                    .iter()
                    .map(|&kind| {
                        let mut v = rms_values(rows, group, kind, state);
                        v.sort_by(f64::total_cmp);
                        let n = v.len() as f64;
                        let points = v
                            .iter()
                            .enumerate()
                            .map(|(i, &e)| ((i + 1) as f64 / n, e))
                            .collect();
                        let s = Series::new(kind.name(), points, color_of(kind));
                        if kind == PredictorKind::None {
                            s.thick()
                        } else {
                            s
                        }
                    })
                    .collect();
                Panel::new(format!("{}, link {}", group.0, group.1), *unit, series).log10()
            })
            .collect();
        let path = dir.join(format!("rms_cdf_{short}.png"));
        plot::stacked_chart(
            &path,
            &format!("Per-flight RMS error of {long}: quantiles over flights (CDF, axes swapped)"),
            "fraction of flights with RMS error ≤ y",
            &panels,
            1200,
        )?;
        written.push(path);
    }
    Ok(written)
}

/// `rms_boxplot.png`: one panel per state; per predictor one box (quartiles, whiskers at 1.5
/// IQR) per airframe × link, on log10 of the RMS error.
fn write_boxplots(dir: &Path, rows: &[RunRow]) -> Result<PathBuf, SweepError> {
    let path = dir.join("rms_boxplot.png");
    draw_boxplots(&path, rows)?;
    Ok(path)
}

fn draw_boxplots(path: &Path, rows: &[RunRow]) -> Result<(), SweepError> {
    let shown = path.display().to_string();
    let err = |e: &dyn std::fmt::Display| PlotError::Draw {
        path: shown.clone(),
        message: e.to_string(),
    };
    plot::register_fonts();
    let (groups, kinds) = keys(rows);
    let names: Vec<&str> = kinds.iter().map(|k| k.name()).collect();
    let (width, panel_height) = (1400u32, 340u32);
    let root = BitMapBackend::new(path, (width, 60 + panel_height * 3)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let root = root
        .titled(
            "Per-flight RMS error by predictor (box: quartiles; whiskers: 1.5 IQR)",
            ("sans-serif", 26).into_font().style(FontStyle::Bold),
        )
        .map_err(|e| err(&e))?;
    let box_px = (((width - 200) / names.len().max(1) as u32) * 3 / 4 / groups.len().max(1) as u32)
        .clamp(4, 40);
    for (state, area) in root.split_evenly((3, 1)).iter().enumerate() {
        let (_, long, unit) = STATES[state];
        // log10 of the positive finite values; the rest cannot sit on a log axis.
        let boxes: Vec<(usize, usize, Vec<f64>)> = groups
            .iter()
            .enumerate()
            .flat_map(|(g, group)| {
                kinds
                    .iter()
                    .enumerate()
                    .map(move |(k, &kind)| (g, k, kind, group))
            })
            .map(|(g, k, kind, group)| {
                let logs = rms_values(rows, group, kind, state)
                    .into_iter()
                    .filter(|v| v.is_finite() && *v > 0.0)
                    .map(f64::log10)
                    .collect();
                (g, k, logs)
            })
            .filter(|(_, _, v): &(usize, usize, Vec<f64>)| !v.is_empty())
            .collect();
        let (lo, hi) = boxes
            .iter()
            .flat_map(|(_, _, v)| v.iter().copied())
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
                (lo.min(v), hi.max(v))
            });
        let (lo, hi) = if lo <= hi {
            (lo - 0.2, hi + 0.2)
        } else {
            (-1.0, 1.0)
        };
        let (plot_area, legend_area) = area.split_horizontally(width - 190);
        let mut chart = ChartBuilder::on(&plot_area)
            .caption(long, ("sans-serif", 20))
            .margin(8)
            .x_label_area_size(40)
            .y_label_area_size(80)
            .build_cartesian_2d(names[..].into_segmented(), lo as f32..hi as f32)
            .map_err(|e| err(&e))?;
        chart
            .configure_mesh()
            .y_desc(unit)
            .x_label_formatter(&|v: &SegmentValue<&&str>| match v {
                SegmentValue::Exact(n) | SegmentValue::CenterOf(n) => n.to_string(),
                SegmentValue::Last => String::new(),
            })
            .y_label_formatter(&|v: &f32| format!("1e{v:.1}"))
            .label_style(("sans-serif", 14))
            .light_line_style(RGBColor(235, 235, 235))
            .draw()
            .map_err(|e| err(&e))?;
        let n_groups = groups.len() as i32;
        for (g, k, logs) in &boxes {
            let color = PALETTE[(g + 1) % PALETTE.len()];
            let offset = (*g as i32 * 2 - (n_groups - 1)) * (box_px as i32 + 4) / 2;
            let quartiles = Quartiles::new(logs);
            chart
                .draw_series(std::iter::once(
                    Boxplot::new_vertical(SegmentValue::CenterOf(&names[*k]), &quartiles)
                        .width(box_px)
                        .whisker_width(0.6)
                        .style(color.stroke_width(2))
                        .offset(offset),
                ))
                .map_err(|e| err(&e))?;
        }
        for (g, (airframe, link)) in groups.iter().enumerate() {
            let y = 40 + 20 * g as i32;
            let color = PALETTE[(g + 1) % PALETTE.len()];
            legend_area
                .draw(&Rectangle::new([(5, y - 6), (30, y + 6)], color.filled()))
                .map_err(|e| err(&e))?;
            legend_area
                .draw(&Text::new(
                    format!("{airframe}, {link}"),
                    (36, y - 8),
                    ("sans-serif", 14).into_font(),
                ))
                .map_err(|e| err(&e))?;
        }
    }
    root.present().map_err(|e| err(&e))?;
    Ok(())
}

/// Every figure of a campaign; returns the paths written.
pub fn write_plots(dir: &Path, rows: &[RunRow]) -> Result<Vec<PathBuf>, SweepError> {
    if rows.is_empty() {
        return Ok(Vec::new());
    }
    let mut written = vec![write_boxplots(dir, rows)?];
    written.extend(write_cdfs(dir, rows)?);
    Ok(written)
}
