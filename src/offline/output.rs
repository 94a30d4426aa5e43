//! The files an offline run leaves in its output directory (docs/design.md "Files and commands"): `trace.csv`,
//! `summary.json`, and PNG plots laid out like the paper's Figures 3–7.
use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::estimate::{PredictorKind, VerticalState};
use crate::offline::plot::{self, PALETTE, Panel, Series};
use crate::offline::result::ExperimentResult;
use crate::offline::score::StateErrors;
use crate::sim::StepResponse;

/// Why an output file could not be written.
#[derive(Debug, thiserror::Error)]
pub enum OutputError {
    /// Writing the file failed.
    #[error("cannot write {path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The underlying io error.
        source: std::io::Error,
    },
    /// Encoding the JSON failed.
    #[error("cannot encode {path}: {source}")]
    Json {
        /// The file.
        path: String,
        /// serde_json's reason.
        source: serde_json::Error,
    },
    /// Drawing a figure failed.
    #[error(transparent)]
    Plot(#[from] plot::PlotError),
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> OutputError + '_ {
    move |source| OutputError::Io {
        path: path.display().to_string(),
        source,
    }
}

/// Creates `dir` (and parents) for the outputs.
pub fn prepare_dir(dir: &Path) -> Result<(), OutputError> {
    std::fs::create_dir_all(dir).map_err(io_err(dir))
}

/// `trace.csv`: `t,u,tau,true_H,…,delayed_ay`, then `<predictor>_H,_Vy,_ay` per predictor.
pub fn write_trace_csv(path: &Path, result: &ExperimentResult) -> Result<(), OutputError> {
    let file = File::create(path).map_err(io_err(path))?;
    let mut w = BufWriter::new(file);
    let mut header = String::from("t,u,tau,true_H,true_Vy,true_ay,delayed_H,delayed_Vy,delayed_ay");
    for kind in &result.predictors {
        let n = kind.name();
        header.push_str(&format!(",{n}_H,{n}_Vy,{n}_ay"));
    }
    writeln!(w, "{header}").map_err(io_err(path))?;
    let tr = &result.trace;
    let mut line = String::with_capacity(512);
    let push3 = |line: &mut String, s: &VerticalState| {
        line.push_str(&format!(
            ",{},{},{}",
            s.altitude_m, s.climb_m_s, s.accel_m_s2
        ));
    };
    for row in 0..tr.t_s.len() {
        line.clear();
        line.push_str(&format!(
            "{},{},{}",
            tr.t_s[row], tr.command_m_s2[row], tr.delay_s[row]
        ));
        push3(&mut line, &tr.truth[row]);
        push3(&mut line, &tr.delayed[row]);
        for p in &tr.predictions {
            push3(&mut line, &p[row]);
        }
        writeln!(w, "{line}").map_err(io_err(path))?;
    }
    w.flush().map_err(io_err(path))
}

/// The step-response figures stored in summary.json.
#[derive(Debug, Clone, Serialize)]
pub struct StepSummary {
    /// Time from 10 % to 90 % of the commanded step, s.
    pub rise_time_s: f64,
    /// Overshoot past the commanded step, percent of the step.
    pub overshoot_pct: f64,
    /// max − min of the acceleration over the last part of the run, m/s².
    pub chatter_p2p_m_s2: f64,
    /// The commanded acceleration step, m/s².
    pub step_m_s2: f64,
}

impl From<&StepResponse> for StepSummary {
    fn from(s: &StepResponse) -> Self {
        StepSummary {
            rise_time_s: s.rise_time_s,
            overshoot_pct: s.overshoot_pct,
            chatter_p2p_m_s2: s.chatter_peak_to_peak_m_s2,
            step_m_s2: s.step_m_s2,
        }
    }
}

#[derive(Debug, Serialize)]
struct PredictorInfo {
    causal: bool,
    /// Relative RMS improvement over the raw delayed stream per state, in percent.
    improvement_vs_none_pct: BTreeMap<&'static str, f64>,
}

/// summary.json in the docs/design.md "Files and commands" schema, plus descriptive extras (`link`, `seed`, `predictors`,
/// `best_causal`, `warnings`) that readers of the schema may ignore.
#[derive(Debug, Serialize)]
pub struct Summary {
    /// Airframe name.
    pub airframe: String,
    /// Scenario name.
    pub scenario: String,
    /// Link profile name.
    pub link: String,
    /// Random seed of the flight.
    pub seed: u64,
    /// Flight length, s.
    pub duration_s: f64,
    /// Integration step, s.
    pub dt_s: f64,
    /// Start of the scoring window, s.
    pub window_start_s: f64,
    /// The step-response figures, when the scenario is a step.
    pub step_response: Option<StepSummary>,
    /// Error statistics per predictor name (`none` always present).
    pub errors: BTreeMap<String, StateErrors>,
    predictors: BTreeMap<String, PredictorInfo>,
    /// The causal predictor with the lowest acceleration RMS error, if any.
    pub best_causal: Option<String>,
    /// Estimator traps found at load, for the user to read.
    pub warnings: Vec<String>,
}

fn improvement_pct(base: &StateErrors, other: &StateErrors) -> BTreeMap<&'static str, f64> {
    let names = ["H", "Vy", "ay"];
    let (b, o) = (base.as_array(), other.as_array());
    names
        .iter()
        .zip(b.iter().zip(o.iter()))
        .map(|(n, (b, o))| (*n, 100.0 * (1.0 - o.rms / b.rms)))
        .collect()
}

impl Summary {
    /// The summary of `result`, flown with `seed`, with its step response if any.
    pub fn new(result: &ExperimentResult, seed: u64, step: Option<&StepResponse>) -> Self {
        let mut errors = BTreeMap::new();
        errors.insert(
            PredictorKind::None.name().to_string(),
            result.delayed_errors,
        );
        let mut predictors = BTreeMap::new();
        for (kind, e) in result.predictors.iter().zip(&result.errors) {
            errors.insert(kind.name().to_string(), *e);
            predictors.insert(
                kind.name().to_string(),
                PredictorInfo {
                    causal: kind.is_causal(),
                    improvement_vs_none_pct: improvement_pct(&result.delayed_errors, e),
                },
            );
        }
        Summary {
            airframe: result.airframe.clone(),
            scenario: result.scenario.clone(),
            link: result.link.clone(),
            seed,
            duration_s: result.duration_s,
            dt_s: result.dt_s,
            window_start_s: result.window_start_s,
            step_response: step.map(StepSummary::from),
            errors,
            predictors,
            best_causal: result.best_causal().map(|k| k.name().to_string()),
            warnings: result.warnings.clone(),
        }
    }
}

/// Writes any serialisable value as pretty JSON.
pub fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<(), OutputError> {
    let file = File::create(path).map_err(io_err(path))?;
    let mut w = BufWriter::new(file);
    serde_json::to_writer_pretty(&mut w, value).map_err(|source| OutputError::Json {
        path: path.display().to_string(),
        source,
    })?;
    writeln!(w).map_err(io_err(path))?;
    w.flush().map_err(io_err(path))
}

/// The error table as aligned text, for the terminal.
pub fn error_table(result: &ExperimentResult) -> String {
    let mut out = format!(
        "RMS error for t >= {} s ({}, {}, link {})\n{:<16} {:>12} {:>12} {:>12}  causal\n",
        result.window_start_s,
        result.airframe,
        result.scenario,
        result.link,
        "predictor",
        "H [m]",
        "Vy [m/s]",
        "ay [m/s2]"
    );
    let mut row = |name: &str, e: &StateErrors, causal: bool| {
        out.push_str(&format!(
            "{:<16} {:>12.5} {:>12.5} {:>12.5}  {}\n",
            name,
            e.altitude_m.rms,
            e.climb_m_s.rms,
            e.accel_m_s2.rms,
            if causal {
                "yes"
            } else {
                "NO (uses undelayed data)"
            }
        ));
    };
    if result.errors_of(PredictorKind::None).is_none() {
        row("none", &result.delayed_errors, true);
    }
    for (kind, e) in result.predictors.iter().zip(&result.errors) {
        row(kind.name(), e, kind.is_causal());
    }
    out
}

const MAX_PLOT_POINTS: usize = 4000;
const ZOOM_START_S: f64 = 20.0;
const ZOOM_LENGTH_S: f64 = 10.0;

/// One colour per predictor, the same in every plot.
pub fn color_of(kind: PredictorKind) -> plotters::style::RGBColor {
    const COLORS: [usize; 10] = [8, 2, 3, 4, 5, 6, 1, 9, 7, 0];
    let i = PredictorKind::ALL
        .iter()
        .position(|k| *k == kind)
        .unwrap_or(0);
    PALETTE[COLORS[i % COLORS.len()]]
}

/// RMS of `errors` over the trailing `window_s` at each sample (a running sum of squares).
pub fn rolling_rms(errors: &[(f64, f64)], window_s: f64) -> Vec<(f64, f64)> {
    let mut out = Vec::with_capacity(errors.len());
    let mut sum_sq = 0.0;
    let mut first = 0;
    for (i, &(t, e)) in errors.iter().enumerate() {
        sum_sq += e * e;
        while errors[first].0 < t - window_s {
            sum_sq -= errors[first].1 * errors[first].1;
            first += 1;
        }
        let n = (i + 1 - first) as f64;
        out.push((t, (sum_sq.max(0.0) / n).sqrt()));
    }
    out
}

/// Picks one state out of a `VerticalState`.
type Pick = fn(&VerticalState) -> f64;

const PICKS: [(&str, &str, Pick); 3] = [
    ("Altitude H", "H [m]", |s| s.altitude_m),
    ("Climb rate V_y", "V_y [m/s]", |s| s.climb_m_s),
    ("Vertical acceleration a_y", "a_y [m/s²]", |s| s.accel_m_s2),
];

/// `step_response.png`: the a_y step responses of `steps` (paper Fig. 3).
pub fn write_step_plot(dir: &Path, steps: &[StepResponse]) -> Result<PathBuf, OutputError> {
    let path = dir.join("step_response.png");
    let series = steps
        .iter()
        .enumerate()
        .map(|(i, s)| {
            Series::new(
                format!(
                    "{}: rise {:.2} s, overshoot {:.1} %",
                    s.airframe, s.rise_time_s, s.overshoot_pct
                ),
                plot::decimate(
                    s.trace_time_s
                        .iter()
                        .copied()
                        .zip(s.trace_accel_m_s2.iter().copied())
                        .collect(),
                    MAX_PLOT_POINTS,
                ),
                PALETTE[(i + 1) % PALETTE.len()],
            )
            .thick()
        })
        .collect();
    let step_m_s2 = steps.first().map_or(0.0, |s| s.step_m_s2);
    plot::stacked_chart(
        &path,
        &format!("{step_m_s2} m/s² step response with the CAS (paper Fig. 3)"),
        "t [s]",
        &[Panel::new("a_y", "a_y [m/s²]", series)],
        1200,
    )?;
    Ok(path)
}

/// The PNGs of one run; returns the paths written.
pub fn write_plots(
    dir: &Path,
    result: &ExperimentResult,
    steps: &[StepResponse],
) -> Result<Vec<PathBuf>, OutputError> {
    let tr = &result.trace;
    let mut written = Vec::new();
    let title = format!(
        "{} — {} scenario, {} link",
        result.airframe, result.scenario, result.link
    );

    if !steps.is_empty() {
        written.push(write_step_plot(dir, steps)?);
    }

    let path = dir.join("delay.png");
    let delay: Vec<(f64, f64)> = tr
        .t_s
        .iter()
        .copied()
        .zip(tr.delay_s.iter().copied())
        .collect();
    plot::stacked_chart(
        &path,
        &format!("Round-trip delay τ_d (paper Fig. 4) — {title}"),
        "t [s]",
        &[Panel::new(
            "τ_d(t)",
            "delay [s]",
            vec![Series::new(
                "tau_d",
                plot::decimate(delay, MAX_PLOT_POINTS),
                PALETTE[2],
            )],
        )],
        1200,
    )?;
    written.push(path);

    // Predicted vs true (paper Figs. 5/6) over a 10 s window, where the curves can be told
    // apart: truth thick black, delayed grey, predictors in their colours.
    let path = dir.join("states.png");
    let zoom_start_s = ZOOM_START_S.min((result.duration_s - ZOOM_LENGTH_S).max(0.0));
    let in_zoom = |t: f64| t >= zoom_start_s && t <= zoom_start_s + ZOOM_LENGTH_S;
    let zoomed = |values: &[VerticalState], pick: fn(&VerticalState) -> f64| {
        tr.t_s
            .iter()
            .zip(values)
            .filter(|(t, _)| in_zoom(**t))
            .map(|(t, v)| (*t, pick(v)))
            .collect::<Vec<_>>()
    };
    let panels: Vec<Panel> = PICKS
        .iter()
        .map(|(name, unit, pick)| {
            let mut series = vec![
                Series::new("true", zoomed(&tr.truth, *pick), PALETTE[0]).thick(),
                Series::new(
                    "delayed",
                    zoomed(&tr.delayed, *pick),
                    color_of(PredictorKind::None),
                ),
            ];
            for (i, kind) in result.predictors.iter().enumerate() {
                if *kind != PredictorKind::None {
                    series.push(Series::new(
                        kind.name(),
                        zoomed(&tr.predictions[i], *pick),
                        color_of(*kind),
                    ));
                }
            }
            Panel::new(*name, *unit, series)
        })
        .collect();
    plot::stacked_chart(
        &path,
        &format!(
            "Predicted vs true, {zoom_start_s}–{} s — {title}",
            zoom_start_s + ZOOM_LENGTH_S
        ),
        "t [s]",
        &panels,
        1400,
    )?;
    written.push(path);

    // Errors (paper Fig. 6): 1 s rolling RMS of estimate minus truth on a log scale, so the raw
    // delayed stream and predictors orders of magnitude better fit on one chart.
    let path = dir.join("errors.png");
    let rolling = |values: &[VerticalState], pick: fn(&VerticalState) -> f64| {
        let errors: Vec<(f64, f64)> = tr
            .t_s
            .iter()
            .zip(values.iter().zip(&tr.truth))
            .filter(|(t, _)| **t >= result.window_start_s)
            .map(|(t, (v, truth))| (*t, pick(v) - pick(truth)))
            .collect();
        plot::decimate(rolling_rms(&errors, 1.0), MAX_PLOT_POINTS)
    };
    let panels: Vec<Panel> = PICKS
        .iter()
        .map(|(name, unit, pick)| {
            let mut series = vec![
                Series::new(
                    "delayed (none)",
                    rolling(&tr.delayed, *pick),
                    color_of(PredictorKind::None),
                )
                .thick(),
            ];
            for (i, kind) in result.predictors.iter().enumerate() {
                if *kind != PredictorKind::None {
                    series.push(Series::new(
                        kind.name(),
                        rolling(&tr.predictions[i], *pick),
                        color_of(*kind),
                    ));
                }
            }
            Panel::new(format!("{name}: 1 s rolling RMS error"), *unit, series).log10()
        })
        .collect();
    plot::stacked_chart(
        &path,
        &format!("Prediction errors — {title}"),
        "t [s]",
        &panels,
        1400,
    )?;
    written.push(path);

    // f̂ and ĝ of the learned predictors (paper Fig. 7).
    let mut fg_panels = Vec::new();
    for (i, kind) in result.predictors.iter().enumerate() {
        let d = &tr.diagnostics[i];
        if d.iter()
            .all(|x| !x.f_hat.is_finite() && !x.g_hat.is_finite())
        {
            continue;
        }
        let pts = |pick: fn(&crate::estimate::PredictorDiagnostics) -> f64| {
            plot::decimate(
                tr.t_s.iter().zip(d).map(|(t, x)| (*t, pick(x))).collect(),
                MAX_PLOT_POINTS,
            )
        };
        fg_panels.push(Panel::new(
            format!("{}: learned f̂(x̂) and ĝ(x̂)", kind.name()),
            "f̂ [m/s³], ĝ [1/s]",
            vec![
                Series::new("f_hat", pts(|x| x.f_hat), PALETTE[1]),
                Series::new("g_hat", pts(|x| x.g_hat), PALETTE[2]),
            ],
        ));
    }
    if !fg_panels.is_empty() {
        let path = dir.join("learned_model.png");
        plot::stacked_chart(
            &path,
            &format!("Learned dynamics (paper Fig. 7) — {title}"),
            "t [s]",
            &fg_panels,
            1400,
        )?;
        written.push(path);
    }
    Ok(written)
}
