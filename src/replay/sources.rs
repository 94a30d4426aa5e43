//! Which altitude, climb and vertical-acceleration fields of a captured log to believe: every
//! candidate field the vehicle sent (GLOBAL_POSITION_INT, VFR_HUD, LOCAL_POSITION_NED, AHRS2,
//! ALTITUDE, UCAV_STATE), its rate, and a cross-check of each climb field against the numerical
//! derivative of each altitude field (correlation and regression), so no contradicting field is
//! used silently.

use serde::Serialize;

use mavlink::dialects::ardupilotmega::AHRS2_DATA;
use ucavlink_dialect::MessageData;

use crate::estimate::history::{TimeOrdered, count_at_or_before};
use crate::proto::ucav::{
    ALTITUDE_DATA, GLOBAL_POSITION_INT_DATA, LOCAL_POSITION_NED_DATA, UCAV_STATE_DATA, VFR_HUD_DATA,
};
use crate::proto::{self, FrameView, ucav};

/// A candidate needs this many samples to be judged at all.
pub const MIN_SAMPLES: usize = 20;
/// A climb field agrees with an altitude's derivative when their correlation is at least this…
pub const MIN_AGREEMENT_CORRELATION: f64 = 0.5;
/// …and the regression slope of the field on the derivative lies in this range (sign and size).
pub const AGREEMENT_SLOPE_RANGE: (f64, f64) = (0.5, 2.0);
/// Rates within this factor count as equal when ranking candidates (then priority decides).
const RATE_TIE_FACTOR: f64 = 1.25;

/// What a field measures.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Quantity {
    /// Altitude, m.
    Altitude,
    /// Climb rate, m/s.
    Climb,
    /// Vertical acceleration, m/s².
    Accel,
}

/// One field of one message, converted to SI, positive up.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Field {
    /// `UCAV_STATE.altitude_m`, m.
    UcavAltitude,
    /// `UCAV_STATE.climb_m_s`, m/s.
    UcavClimb,
    /// `UCAV_STATE.accel_m_s2`, m/s².
    UcavAccel,
    /// `GLOBAL_POSITION_INT.alt` (mm AMSL), as m.
    GlobalAlt,
    /// `GLOBAL_POSITION_INT.relative_alt` (mm above home), as m.
    GlobalRelativeAlt,
    /// `GLOBAL_POSITION_INT.vz` (cm/s down), as m/s up.
    GlobalVz,
    /// `LOCAL_POSITION_NED.z` (m down), as m up.
    LocalZ,
    /// `LOCAL_POSITION_NED.vz` (m/s down), as m/s up.
    LocalVz,
    /// `VFR_HUD.alt`, m.
    VfrAlt,
    /// `VFR_HUD.climb`, m/s.
    VfrClimb,
    /// `AHRS2.altitude`, m.
    Ahrs2Altitude,
    /// `ALTITUDE.altitude_amsl`, m.
    AltitudeAmsl,
    /// `ALTITUDE.altitude_local`, m.
    AltitudeLocal,
}

impl Field {
    /// Every field, in order of preference at equal rate (float before integer units, the
    /// autopilot's fused estimate before display copies).
    pub const ALL: [Field; 13] = [
        Field::UcavAltitude,
        Field::UcavClimb,
        Field::UcavAccel,
        Field::GlobalAlt,
        Field::GlobalRelativeAlt,
        Field::GlobalVz,
        Field::LocalZ,
        Field::LocalVz,
        Field::VfrAlt,
        Field::VfrClimb,
        Field::Ahrs2Altitude,
        Field::AltitudeAmsl,
        Field::AltitudeLocal,
    ];

    /// The field as `MESSAGE.field`, for reports.
    pub fn name(self) -> &'static str {
        match self {
            Field::UcavAltitude => "UCAV_STATE.altitude_m",
            Field::UcavClimb => "UCAV_STATE.climb_m_s",
            Field::UcavAccel => "UCAV_STATE.accel_m_s2",
            Field::GlobalAlt => "GLOBAL_POSITION_INT.alt",
            Field::GlobalRelativeAlt => "GLOBAL_POSITION_INT.relative_alt",
            Field::GlobalVz => "GLOBAL_POSITION_INT.vz",
            Field::LocalZ => "LOCAL_POSITION_NED.z",
            Field::LocalVz => "LOCAL_POSITION_NED.vz",
            Field::VfrAlt => "VFR_HUD.alt",
            Field::VfrClimb => "VFR_HUD.climb",
            Field::Ahrs2Altitude => "AHRS2.altitude",
            Field::AltitudeAmsl => "ALTITUDE.altitude_amsl",
            Field::AltitudeLocal => "ALTITUDE.altitude_local",
        }
    }

    /// What the field measures.
    pub fn quantity(self) -> Quantity {
        match self {
            Field::UcavClimb | Field::GlobalVz | Field::LocalVz | Field::VfrClimb => {
                Quantity::Climb
            }
            Field::UcavAccel => Quantity::Accel,
            _ => Quantity::Altitude,
        }
    }

    /// The message that carries it.
    pub fn msgid(self) -> u32 {
        match self {
            Field::UcavAltitude | Field::UcavClimb | Field::UcavAccel => UCAV_STATE_DATA::ID,
            Field::GlobalAlt | Field::GlobalRelativeAlt | Field::GlobalVz => {
                GLOBAL_POSITION_INT_DATA::ID
            }
            Field::LocalZ | Field::LocalVz => LOCAL_POSITION_NED_DATA::ID,
            Field::VfrAlt | Field::VfrClimb => VFR_HUD_DATA::ID,
            Field::Ahrs2Altitude => AHRS2_DATA::ID,
            Field::AltitudeAmsl | Field::AltitudeLocal => ALTITUDE_DATA::ID,
        }
    }

    fn priority(self) -> usize {
        Field::ALL
            .iter()
            .position(|&f| f == self)
            .unwrap_or(usize::MAX)
    }
}

/// Is `msgid` a message some [`Field`] comes from?
pub fn carries_fields(msgid: u32) -> bool {
    matches!(
        msgid,
        GLOBAL_POSITION_INT_DATA::ID
            | LOCAL_POSITION_NED_DATA::ID
            | VFR_HUD_DATA::ID
            | ALTITUDE_DATA::ID
            | AHRS2_DATA::ID
            | UCAV_STATE_DATA::ID
    )
}

/// The fields a CRC-valid frame carries, SI and positive up (at most three per message).
pub fn extract(frame: &FrameView) -> Vec<(Field, f64)> {
    let msgid = frame.msgid();
    if !carries_fields(msgid) {
        return Vec::new();
    }
    if msgid == AHRS2_DATA::ID {
        use mavlink::dialects::ardupilotmega::MavMessage as Apm;
        return match proto::decode_ardupilot(frame) {
            Some(Apm::AHRS2(d)) => vec![(Field::Ahrs2Altitude, f64::from(d.altitude))],
            _ => Vec::new(),
        };
    }
    let mut out = match proto::decode(frame) {
        Some(ucav::MavMessage::GLOBAL_POSITION_INT(d)) => vec![
            (Field::GlobalAlt, f64::from(d.alt) * 1e-3),
            (Field::GlobalRelativeAlt, f64::from(d.relative_alt) * 1e-3),
            (Field::GlobalVz, -f64::from(d.vz) * 1e-2),
        ],
        Some(ucav::MavMessage::LOCAL_POSITION_NED(d)) => vec![
            (Field::LocalZ, -f64::from(d.z)),
            (Field::LocalVz, -f64::from(d.vz)),
        ],
        Some(ucav::MavMessage::VFR_HUD(d)) => vec![
            (Field::VfrAlt, f64::from(d.alt)),
            (Field::VfrClimb, f64::from(d.climb)),
        ],
        Some(ucav::MavMessage::ALTITUDE(d)) => vec![
            (Field::AltitudeAmsl, f64::from(d.altitude_amsl)),
            (Field::AltitudeLocal, f64::from(d.altitude_local)),
        ],
        Some(ucav::MavMessage::UCAV_STATE(d)) => vec![
            (Field::UcavAltitude, f64::from(d.altitude_m)),
            (Field::UcavClimb, f64::from(d.climb_m_s)),
            (Field::UcavAccel, f64::from(d.accel_m_s2)),
        ],
        _ => Vec::new(),
    };
    out.retain(|(_, v)| v.is_finite());
    out
}

impl TimeOrdered for Series {
    fn len(&self) -> usize {
        self.t_s.len()
    }
    fn time_s(&self, i: usize) -> f64 {
        self.t_s[i]
    }
}

/// The samples of one field: log time (s from the log's first record), value, and the index of
/// the record that carried it.
#[derive(Debug, Clone)]
pub struct Series {
    /// The field sampled.
    pub field: Field,
    /// Sample times, s from the log's first record, increasing.
    pub t_s: Vec<f64>,
    /// Sample values in SI units, positive up.
    pub values: Vec<f64>,
    /// Index of the record that carried each sample.
    pub records: Vec<usize>,
}

impl Series {
    /// An empty series of `field`.
    pub fn new(field: Field) -> Self {
        Self {
            field,
            t_s: Vec::new(),
            values: Vec::new(),
            records: Vec::new(),
        }
    }

    /// Appends a sample; a time not after the last one replaces it (the newest value wins).
    pub fn push(&mut self, t_s: f64, value: f64, record: usize) {
        if let Some(&last) = self.t_s.last()
            && t_s <= last
        {
            let i = self.t_s.len() - 1;
            self.values[i] = value;
            self.records[i] = record;
            return;
        }
        self.t_s.push(t_s);
        self.values.push(value);
        self.records.push(record);
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.t_s.len()
    }

    /// Whether the series has no sample.
    pub fn is_empty(&self) -> bool {
        self.t_s.is_empty()
    }

    /// Samples per second over the span.
    pub fn rate_hz(&self) -> f64 {
        match (self.t_s.first(), self.t_s.last()) {
            (Some(a), Some(b)) if b > a => (self.len() - 1) as f64 / (b - a),
            _ => 0.0,
        }
    }

    /// The median interval between samples, s.
    pub fn median_interval_s(&self) -> f64 {
        let mut d: Vec<f64> = self.t_s.windows(2).map(|w| w[1] - w[0]).collect();
        if d.is_empty() {
            return f64::INFINITY;
        }
        d.sort_by(f64::total_cmp);
        d[d.len() / 2]
    }

    fn std_dev(&self) -> f64 {
        let n = self.len() as f64;
        let mean = self.values.iter().sum::<f64>() / n;
        (self.values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n).sqrt()
    }

    /// Linear interpolation at `t_s`; None outside the span or across a gap longer than
    /// `max_gap_s`.
    pub fn at(&self, t_s: f64, max_gap_s: f64) -> Option<f64> {
        let upper = count_at_or_before(self, t_s);
        if upper == 0 {
            return None;
        }
        let (t0, v0) = (self.t_s[upper - 1], self.values[upper - 1]);
        if t0 == t_s {
            return Some(v0);
        }
        let (&t1, &v1) = (self.t_s.get(upper)?, self.values.get(upper)?);
        if t1 - t0 > max_gap_s {
            return None;
        }
        Some(v0 + (v1 - v0) * (t_s - t0) / (t1 - t0))
    }

    /// The newest sample at or before `t_s` (no interpolation: across a step of the field's
    /// reference, interpolation would invent values on neither side).
    pub fn latest_at(&self, t_s: f64) -> Option<f64> {
        self.latest_sample_at(t_s).map(|(_, v)| v)
    }

    /// The newest sample at or before `t_s`: (its time, its value).
    pub fn latest_sample_at(&self, t_s: f64) -> Option<(f64, f64)> {
        let i = count_at_or_before(self, t_s).checked_sub(1)?;
        Some((self.t_s[i], self.values[i]))
    }

    /// Central-difference derivative at the inner samples (pairs over gaps left out).
    pub fn derivative(&self, max_gap_s: f64) -> Series {
        let mut d = Series::new(self.field);
        for i in 1..self.len().saturating_sub(1) {
            let dt = self.t_s[i + 1] - self.t_s[i - 1];
            if dt > 0.0 && dt <= 2.0 * max_gap_s {
                let slope = (self.values[i + 1] - self.values[i - 1]) / dt;
                d.push(self.t_s[i], slope, self.records[i]);
            }
        }
        d
    }

    /// The smoothed derivative a log's truth uses: at each sample, the least-squares slope of
    /// the samples within `window_s / 2` either side. Centred, so it does not lag (a trailing
    /// window would lag by half its width, and a predictor of the present would be scored
    /// against the past); offline, the samples after an instant are known.
    pub fn centred_slope(&self, window_s: f64) -> Series {
        let mut out = Series::new(self.field);
        let (mut first, mut last) = (0, 0);
        for i in 0..self.len() {
            let t = self.t_s[i];
            while self.t_s[first] < t - 0.5 * window_s {
                first += 1;
            }
            while last + 1 < self.len() && self.t_s[last + 1] <= t + 0.5 * window_s {
                last += 1;
            }
            let slope = if last > first {
                least_squares_slope(&self.t_s[first..=last], &self.values[first..=last])
            } else {
                0.0
            };
            out.push(t, slope, self.records[i]);
        }
        out
    }
}

fn least_squares_slope(t: &[f64], v: &[f64]) -> f64 {
    let n = t.len() as f64;
    let (mt, mv) = (t.iter().sum::<f64>() / n, v.iter().sum::<f64>() / n);
    let (mut stv, mut stt) = (0.0, 0.0);
    for (a, b) in t.iter().zip(v) {
        stv += (a - mt) * (b - mv);
        stt += (a - mt) * (a - mt);
    }
    if stt > 0.0 { stv / stt } else { 0.0 }
}

/// How one series compares with a reference: `other ≈ slope · reference + intercept`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Comparison {
    /// Number of paired samples compared.
    pub samples: usize,
    /// Pearson correlation of the two series.
    pub correlation: f64,
    /// Least-squares slope of the other series on the reference.
    pub slope: f64,
    /// RMS of other − reference.
    pub rms_difference: f64,
}

impl Comparison {
    /// Whether the series agree: enough samples, high correlation, slope near 1.
    pub fn agrees(&self) -> bool {
        self.samples >= MIN_SAMPLES
            && self.correlation >= MIN_AGREEMENT_CORRELATION
            && (AGREEMENT_SLOPE_RANGE.0..=AGREEMENT_SLOPE_RANGE.1).contains(&self.slope)
    }

    /// Why it does not agree, in words.
    pub fn verdict(&self) -> String {
        if self.samples < MIN_SAMPLES {
            format!("too few overlapping samples ({})", self.samples)
        } else if self.agrees() {
            format!(
                "agrees (r = {:.2}, slope {:.2})",
                self.correlation, self.slope
            )
        } else if self.correlation <= -MIN_AGREEMENT_CORRELATION && self.slope < 0.0 {
            format!(
                "OPPOSITE SIGN (r = {:.2}, slope {:.2})",
                self.correlation, self.slope
            )
        } else if self.correlation < MIN_AGREEMENT_CORRELATION {
            format!("uncorrelated (r = {:.2})", self.correlation)
        } else {
            format!(
                "wrong size (slope {:.2}, r = {:.2})",
                self.slope, self.correlation
            )
        }
    }
}

/// Compares `other` (interpolated) with `reference` at the reference's sample times.
pub fn compare(reference: &Series, other: &Series, max_gap_s: f64) -> Comparison {
    let pairs: Vec<(f64, f64)> = reference
        .t_s
        .iter()
        .zip(&reference.values)
        .filter_map(|(&t, &x)| other.at(t, max_gap_s).map(|y| (x, y)))
        .collect();
    let n = pairs.len();
    if n < 2 {
        return Comparison {
            samples: n,
            correlation: f64::NAN,
            slope: f64::NAN,
            rms_difference: f64::NAN,
        };
    }
    let nf = n as f64;
    let mx = pairs.iter().map(|p| p.0).sum::<f64>() / nf;
    let my = pairs.iter().map(|p| p.1).sum::<f64>() / nf;
    let (mut sxy, mut sxx, mut syy, mut sdd) = (0.0, 0.0, 0.0, 0.0);
    for (x, y) in &pairs {
        sxy += (x - mx) * (y - my);
        sxx += (x - mx) * (x - mx);
        syy += (y - my) * (y - my);
        sdd += (y - x) * (y - x);
    }
    let denom = (sxx * syy).sqrt();
    Comparison {
        samples: n,
        correlation: if denom > 0.0 { sxy / denom } else { 0.0 },
        slope: if sxx > 0.0 { sxy / sxx } else { 0.0 },
        rms_difference: (sdd / nf).sqrt(),
    }
}

/// One candidate field as the report shows it.
#[derive(Debug, Clone, Serialize)]
pub struct CandidateReport {
    /// The field as `MESSAGE.field`.
    pub field: &'static str,
    /// What it measures.
    pub quantity: Quantity,
    /// Number of samples in the log.
    pub samples: usize,
    /// Mean sample rate over its span, Hz.
    pub rate_hz: f64,
    /// Why it cannot be used at all (too few samples, constant), if so.
    pub unusable: Option<String>,
}

/// One cross-check: a climb field (or a second altitude's derivative) against an altitude's
/// numerical derivative.
#[derive(Debug, Clone, Serialize)]
pub struct CheckReport {
    /// The altitude field whose central-difference derivative is the reference.
    pub derivative_of: &'static str,
    /// The field checked (or the derivative of a second altitude).
    pub field: String,
    /// How it compares with the reference derivative.
    #[serde(flatten)]
    pub comparison: Comparison,
    /// Whether it agrees with the reference.
    pub agrees: bool,
    /// The outcome in words.
    pub verdict: String,
}

/// What was chosen, and why.
#[derive(Debug, Clone, Serialize)]
pub struct SourceReport {
    /// The altitude field chosen.
    pub altitude: &'static str,
    /// A field name, or `derivative of <altitude field>` when no climb field agrees.
    pub climb: String,
    /// `UCAV_STATE.accel_m_s2`, or `trailing slope of <climb> over <w> s`.
    pub accel: String,
    /// The window of the smoothed derivative that gives the acceleration, s.
    pub accel_window_s: f64,
    /// Interpolation is not done across gaps longer than this, s.
    pub max_gap_s: f64,
    /// Every candidate field seen in the log.
    pub candidates: Vec<CandidateReport>,
    /// The cross-checks made.
    pub checks: Vec<CheckReport>,
    /// The disagreements in words (fields not used because of them).
    pub disagreements: Vec<String>,
}

/// The chosen series.
#[derive(Debug, Clone)]
pub struct ChosenSources {
    /// The altitude series, m.
    pub altitude: Series,
    /// The climb-rate series, m/s.
    pub climb: Series,
    /// The vertical-acceleration series, m/s².
    pub accel: Series,
    /// What was chosen, and why.
    pub report: SourceReport,
}

/// Why no usable sources were found in a log.
#[derive(Debug, thiserror::Error)]
pub enum SourceError {
    /// No altitude field with enough varying samples; lists what was seen.
    #[error(
        "no usable altitude field: the vehicle sent none of GLOBAL_POSITION_INT, VFR_HUD, \
         LOCAL_POSITION_NED, AHRS2, ALTITUDE, UCAV_STATE with at least {MIN_SAMPLES} varying \
         samples ({0})"
    )]
    NoAltitude(String),
}

/// Ranks by the number of samples (rate times the part of the log covered), bucketed on a log
/// scale so near-equal counts fall back to the priority order.
fn rank_key(s: &Series) -> (i64, usize) {
    let bucket = ((s.len().max(1) as f64).ln() / RATE_TIE_FACTOR.ln()).floor() as i64;
    (-bucket, s.field.priority())
}

/// Chooses the altitude, climb and acceleration sources among `series` (one per field).
pub fn choose(series: Vec<Series>) -> Result<ChosenSources, SourceError> {
    let mut candidates = Vec::new();
    let mut usable: Vec<Series> = Vec::new();
    for s in series {
        let unusable = if s.len() < MIN_SAMPLES {
            Some(format!("only {} samples", s.len()))
        } else if s.std_dev() < 1e-6 {
            Some("constant".to_string())
        } else {
            None
        };
        candidates.push(CandidateReport {
            field: s.field.name(),
            quantity: s.field.quantity(),
            samples: s.len(),
            rate_hz: s.rate_hz(),
            unusable: unusable.clone(),
        });
        if unusable.is_none() {
            usable.push(s);
        }
    }
    let mut altitudes: Vec<&Series> = usable
        .iter()
        .filter(|s| s.field.quantity() == Quantity::Altitude)
        .collect();
    let mut climbs: Vec<&Series> = usable
        .iter()
        .filter(|s| s.field.quantity() == Quantity::Climb)
        .collect();
    altitudes.sort_by_key(|s| rank_key(s));
    climbs.sort_by_key(|s| rank_key(s));
    if altitudes.is_empty() {
        let seen: Vec<String> = candidates
            .iter()
            .map(|c| format!("{}: {} samples", c.field, c.samples))
            .collect();
        return Err(SourceError::NoAltitude(if seen.is_empty() {
            "no candidate field at all".to_string()
        } else {
            seen.join(", ")
        }));
    }
    // Gaps: a few of the slowest chosen source's intervals, at least 2 s.
    let slowest_interval = altitudes
        .iter()
        .chain(&climbs)
        .map(|s| s.median_interval_s())
        .fold(0.0, f64::max);
    let max_gap_s = (5.0 * slowest_interval).max(2.0);

    let derivatives: Vec<Series> = altitudes.iter().map(|a| a.derivative(max_gap_s)).collect();
    let mut checks = Vec::new();
    // agreement[i][j]: climb j agrees with altitude i's derivative.
    let mut agreement = vec![vec![false; climbs.len()]; altitudes.len()];
    for (i, (a, d)) in altitudes.iter().zip(&derivatives).enumerate() {
        for (j, c) in climbs.iter().enumerate() {
            let comparison = compare(d, c, max_gap_s);
            agreement[i][j] = comparison.agrees();
            checks.push(CheckReport {
                derivative_of: a.field.name(),
                field: c.field.name().to_string(),
                agrees: comparison.agrees(),
                verdict: comparison.verdict(),
                comparison,
            });
        }
        for (k, other) in derivatives.iter().enumerate().skip(i + 1) {
            let comparison = compare(d, other, max_gap_s);
            checks.push(CheckReport {
                derivative_of: a.field.name(),
                field: format!("d/dt {}", altitudes[k].field.name()),
                agrees: comparison.agrees(),
                verdict: comparison.verdict(),
                comparison,
            });
        }
    }
    let mut disagreements: Vec<String> = checks
        .iter()
        .filter(|c| !c.agrees)
        .map(|c| {
            format!(
                "{} vs the derivative of {}: {}",
                c.field, c.derivative_of, c.verdict
            )
        })
        .collect();

    // The altitude the most other fields agree with (a consensus, so one odd altitude cannot
    // win on rate alone) that some climb field agrees with; the best agreeing climb (same
    // message first: one frame then carries a consistent pair).
    // Support: the overlapping samples of every agreeing check (a field that agrees over a
    // short stretch counts for that stretch only).
    let mut support = vec![0usize; altitudes.len()];
    for c in checks.iter().filter(|c| c.agrees) {
        for (i, a) in altitudes.iter().enumerate() {
            if c.derivative_of == a.field.name() || c.field == format!("d/dt {}", a.field.name()) {
                support[i] += c.comparison.samples;
            }
        }
    }
    let support_bucket =
        |i: usize| ((support[i].max(1) as f64).ln() / RATE_TIE_FACTOR.ln()).floor() as i64;
    let mut order: Vec<usize> = (0..altitudes.len()).collect();
    order.sort_by_key(|&i| (std::cmp::Reverse(support_bucket(i)), rank_key(altitudes[i])));
    let mut chosen: Option<(usize, Option<usize>)> = None;
    for i in order.iter().copied() {
        let mut agreeing: Vec<usize> = (0..climbs.len()).filter(|&j| agreement[i][j]).collect();
        agreeing.sort_by_key(|&j| {
            let same_message = climbs[j].field.msgid() == altitudes[i].field.msgid();
            (!same_message, rank_key(climbs[j]))
        });
        if let Some(&j) = agreeing.first() {
            chosen = Some((i, Some(j)));
            break;
        }
    }
    let (alt_index, climb_index) = chosen.unwrap_or((order[0], None));
    for (i, a) in altitudes.iter().enumerate() {
        if i != alt_index {
            disagreements.push(format!(
                "{} not used as the altitude: agreement over {} samples against {} for {}",
                a.field.name(),
                support[i],
                support[alt_index],
                altitudes[alt_index].field.name()
            ));
        }
    }
    let altitude = altitudes[alt_index].clone();
    for (j, c) in climbs.iter().enumerate() {
        if climb_index != Some(j) && !agreement[alt_index][j] {
            disagreements.push(format!(
                "{} not used: it does not agree with the derivative of {}",
                c.field.name(),
                altitude.field.name()
            ));
        }
    }
    let (climb, climb_name) = match climb_index {
        Some(j) => (climbs[j].clone(), climbs[j].field.name().to_string()),
        None => {
            if !climbs.is_empty() {
                disagreements.push(format!(
                    "no climb field agrees with any altitude's derivative: climb is the \
                     derivative of {}",
                    altitude.field.name()
                ));
            }
            (
                altitude.centred_slope(2.0 * altitude.median_interval_s().max(0.05)),
                format!("derivative of {}", altitude.field.name()),
            )
        }
    };
    let ucav_accel = usable
        .iter()
        .find(|s| s.field == Field::UcavAccel && climb.field == Field::UcavClimb)
        .cloned();
    let accel_window_s = (4.0 * climb.median_interval_s()).clamp(0.1, 2.0);
    let (accel, accel_name) = match ucav_accel {
        Some(a) => (a, Field::UcavAccel.name().to_string()),
        None => (
            climb.centred_slope(accel_window_s),
            format!("centred least-squares slope of {climb_name} over {accel_window_s:.2} s"),
        ),
    };
    Ok(ChosenSources {
        report: SourceReport {
            altitude: altitude.field.name(),
            climb: climb_name,
            accel: accel_name,
            accel_window_s,
            max_gap_s,
            candidates,
            checks,
            disagreements,
        },
        altitude,
        climb,
        accel,
    })
}

impl SourceReport {
    /// The report as lines for the terminal.
    pub fn text(&self) -> String {
        let mut out = String::from("sources (samples, rate):\n");
        for c in &self.candidates {
            out.push_str(&format!(
                "  {:<34} {:>7} {:>7.2} Hz{}\n",
                c.field,
                c.samples,
                c.rate_hz,
                c.unusable
                    .as_ref()
                    .map_or(String::new(), |u| format!("  unusable: {u}"))
            ));
        }
        out.push_str("cross-checks (field vs central-difference derivative of an altitude):\n");
        for c in &self.checks {
            out.push_str(&format!(
                "  {:<34} vs d/dt {:<34} {}\n",
                c.field, c.derivative_of, c.verdict
            ));
        }
        out.push_str(&format!(
            "chosen: altitude {}, climb {}, a_y {}\n",
            self.altitude, self.climb, self.accel
        ));
        for d in &self.disagreements {
            out.push_str(&format!("  disagreement: {d}\n"));
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn series(field: Field, rate_hz: f64, duration_s: f64, f: impl Fn(f64) -> f64) -> Series {
        let mut s = Series::new(field);
        let n = (duration_s * rate_hz) as usize;
        for i in 0..n {
            let t = i as f64 / rate_hz;
            s.push(t, f(t), i);
        }
        s
    }

    #[test]
    fn a_climb_field_of_the_wrong_sign_is_reported_and_not_used() {
        let h = |t: f64| 100.0 + 10.0 * (0.3 * t).sin();
        let v = |t: f64| 3.0 * (0.3 * t).cos();
        let chosen = choose(vec![
            series(Field::GlobalAlt, 4.0, 100.0, h),
            series(Field::GlobalVz, 4.0, 100.0, move |t| -v(t)),
            series(Field::VfrClimb, 4.0, 100.0, v),
        ])
        .unwrap();
        assert_eq!(chosen.report.altitude, "GLOBAL_POSITION_INT.alt");
        assert_eq!(chosen.report.climb, "VFR_HUD.climb");
        assert!(
            chosen
                .report
                .disagreements
                .iter()
                .any(|d| d.contains("GLOBAL_POSITION_INT.vz") && d.contains("OPPOSITE SIGN")),
            "{:?}",
            chosen.report.disagreements
        );
        // The acceleration is the derivative of the climb, −0.9 sin(0.3 t), with no lag (a
        // centred window).
        let t = 50.0;
        let a = chosen.accel.at(t, 1.0).unwrap();
        let expected = -0.9 * (0.3 * t).sin();
        assert!((a - expected).abs() < 0.02, "{a} vs {expected}");
    }

    #[test]
    fn without_an_agreeing_climb_field_the_altitude_derivative_is_used() {
        let h = |t: f64| 50.0 + 2.0 * t;
        let chosen = choose(vec![
            series(Field::VfrAlt, 2.0, 60.0, h),
            // Ten times too large.
            series(Field::VfrClimb, 2.0, 60.0, |t| 20.0 + (t * 0.5).sin()),
        ])
        .unwrap();
        assert_eq!(chosen.report.climb, "derivative of VFR_HUD.alt");
        let v = chosen.climb.at(30.0, 5.0).unwrap();
        assert!((v - 2.0).abs() < 1e-9, "{v}");
        assert!(!chosen.report.disagreements.is_empty());
    }

    #[test]
    fn the_faster_source_wins_and_constant_fields_are_unusable() {
        let h = |t: f64| 10.0 * (0.2 * t).sin();
        let v = |t: f64| 2.0 * (0.2 * t).cos();
        let chosen = choose(vec![
            series(Field::GlobalAlt, 2.0, 100.0, h),
            series(Field::GlobalVz, 2.0, 100.0, v),
            series(Field::LocalZ, 10.0, 100.0, h),
            series(Field::LocalVz, 10.0, 100.0, v),
            series(Field::Ahrs2Altitude, 10.0, 100.0, |_| 0.0),
        ])
        .unwrap();
        assert_eq!(chosen.report.altitude, "LOCAL_POSITION_NED.z");
        assert_eq!(chosen.report.climb, "LOCAL_POSITION_NED.vz");
        let ahrs = chosen
            .report
            .candidates
            .iter()
            .find(|c| c.field == "AHRS2.altitude")
            .unwrap();
        assert_eq!(ahrs.unusable.as_deref(), Some("constant"));
    }

    #[test]
    fn no_altitude_is_an_error() {
        let err = choose(vec![series(Field::VfrClimb, 2.0, 60.0, |t| t)])
            .err()
            .unwrap();
        assert!(err.to_string().contains("no usable altitude"), "{err}");
    }

    #[test]
    fn interpolation_stops_at_gaps() {
        let mut s = Series::new(Field::GlobalAlt);
        s.push(0.0, 0.0, 0);
        s.push(1.0, 1.0, 1);
        s.push(10.0, 10.0, 2);
        assert_eq!(s.at(0.5, 2.0), Some(0.5));
        assert_eq!(s.at(5.0, 2.0), None);
        assert_eq!(s.at(10.0, 2.0), Some(10.0));
        assert_eq!(s.at(-1.0, 2.0), None);
    }
}
