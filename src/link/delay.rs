//! Delay processes (docs/design.md, "The link"): what one direction's delay is at a given time.
//! Each is seeded and deterministic; `hold`, `linear`, `constant`, `trace` and `distance` are pure
//! functions of time and range, the random ones (`uniform`, `normal`, `random_walk`) draw as they
//! are asked.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::LinkError;
use super::rng::{LinkRng, SplitMix64};
use crate::estimate::history::TimeCursor;

/// The largest delay bound a profile may have: anything longer is a typo (ms for s, ...), and
/// an infinite bound would make the history and queue bounds meaningless.
pub const MAX_DELAY_BOUND_S: f64 = 86_400.0;

/// One direction's delay as a function of the time a packet enters it.
pub trait DelayProcess: Send {
    /// The delay, in seconds, of a packet entering at `t_s`. Random processes draw here.
    fn delay_s(&mut self, t_s: f64) -> f64;
    /// An upper bound on every value `delay_s` can return.
    fn max_delay_s(&self) -> f64;
    /// The vehicle's range from the ground station, for range-dependent delays.
    fn observe_range_m(&mut self, _range_m: f64) {}
    /// The delay a packet entering at `t_s` would see, when it can be told without drawing
    /// (so asking does not change a seeded run). `None` for processes that draw per packet.
    fn peek_delay_s(&self, _t_s: f64) -> Option<f64> {
        None
    }
}

/// A delay process as written in a link profile: `delay = { kind = "hold", max_s = 0.6, ... }`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum DelayConfig {
    /// The same delay always.
    Constant {
        /// The delay, s.
        delay_s: f64,
    },
    /// The paper's Fig. 4: knot j holds `max_s·U_j` over `[j·hold_s, (j+1)·hold_s)`.
    Hold {
        /// The largest delay, s.
        max_s: f64,
        /// How long each knot holds, s.
        hold_s: f64,
        /// Seed of the knot draws.
        seed: u64,
    },
    /// Piecewise linear between the `hold` knots, knot j at `t = j·hold_s`.
    Linear {
        /// The largest delay, s.
        max_s: f64,
        /// Spacing of the knots, s.
        hold_s: f64,
        /// Seed of the knot draws.
        seed: u64,
    },
    /// An independent uniform draw on `[min_s, max_s)` each time it is asked: per packet in a
    /// direction, per step in the offline stream.
    Uniform {
        /// The smallest delay, s.
        min_s: f64,
        /// The delay's upper bound (not reached), s.
        max_s: f64,
        /// Seed of the draws.
        seed: u64,
    },
    /// netem-like jitter: `mean_s + jitter_s·z`, z an AR(1) standard normal with lag-one
    /// correlation `correlation` between draws (stationary spread stays `jitter_s`, unlike netem's
    /// blend which shrinks it), clipped to `[0, mean_s + 4·jitter_s]`.
    Normal {
        /// The mean delay, s.
        mean_s: f64,
        /// The delay's standard deviation, s.
        jitter_s: f64,
        /// Lag-one correlation of consecutive draws, in [0, 1).
        #[serde(default)]
        correlation: f64,
        /// Seed of the draws.
        seed: u64,
    },
    /// Every `interval_s` the delay takes a normal step of spread `step_s`, reflected into
    /// `[min_s, max_s]`; linear between steps.
    RandomWalk {
        /// The delay at t = 0, s.
        start_s: f64,
        /// The smallest delay, s.
        min_s: f64,
        /// The largest delay, s.
        max_s: f64,
        /// Standard deviation of one step, s.
        step_s: f64,
        /// Time between steps, s.
        interval_s: f64,
        /// Seed of the steps.
        seed: u64,
    },
    /// `base_s + s_per_km·range`, the range clipped to `max_range_km` (so the delay is bounded);
    /// the range starts at `initial_range_km` until the vehicle reports one.
    Distance {
        /// The delay at zero range, s.
        base_s: f64,
        /// Added delay per km of range, s/km.
        s_per_km: f64,
        /// The range the delay stops growing at, km.
        max_range_km: f64,
        /// The range assumed until the vehicle reports one, km.
        #[serde(default)]
        initial_range_km: f64,
    },
    /// CSV `t_s,delay_s` (header line allowed), linearly interpolated, held at the ends or
    /// repeated with period `last t − first t` when `loop = true`. A relative `file` is relative
    /// to the profile file.
    Trace {
        /// The CSV file (relative to the profile file).
        file: PathBuf,
        /// Repeat the trace instead of holding its last delay.
        #[serde(rename = "loop", default)]
        looped: bool,
    },
}

/// Checks the numbers of one config table, naming `prefix.key` and the file on error.
pub(crate) struct KeyCheck<'a> {
    origin: &'a str,
    prefix: &'a str,
}

impl<'a> KeyCheck<'a> {
    pub(crate) fn new(origin: &'a str, prefix: &'a str) -> Self {
        Self { origin, prefix }
    }

    pub(crate) fn fail(&self, name: &str, message: String) -> LinkError {
        let key = if name.is_empty() {
            self.prefix.to_string()
        } else {
            format!("{}.{name}", self.prefix)
        };
        LinkError::Invalid {
            origin: self.origin.to_string(),
            key,
            message,
        }
    }

    /// `value` must be finite and satisfy `ok` (described by `want`).
    pub(crate) fn require(
        &self,
        name: &str,
        value: f64,
        ok: bool,
        want: &str,
    ) -> Result<(), LinkError> {
        if value.is_finite() && ok {
            Ok(())
        } else {
            Err(self.fail(name, format!("is {value}, must be {want}")))
        }
    }

    pub(crate) fn non_negative(&self, name: &str, value: f64) -> Result<(), LinkError> {
        self.require(name, value, value >= 0.0, "finite and >= 0")
    }

    pub(crate) fn positive(&self, name: &str, value: f64) -> Result<(), LinkError> {
        self.require(name, value, value > 0.0, "finite and > 0")
    }

    pub(crate) fn probability(&self, name: &str, value: f64) -> Result<(), LinkError> {
        self.require(name, value, (0.0..=1.0).contains(&value), "in [0, 1]")
    }

    /// `value` must lie in `[low, high]`; `range` says so in words.
    pub(crate) fn within(
        &self,
        name: &str,
        value: f64,
        low: f64,
        high: f64,
        range: &str,
    ) -> Result<(), LinkError> {
        self.require(name, value, value >= low && value <= high, range)
    }
}

impl DelayConfig {
    /// Checks every number, naming `prefix.key` and `origin` (the file) on error; reads a trace
    /// file once so a bad one fails at load.
    pub fn validate(&self, origin: &str, prefix: &str) -> Result<(), LinkError> {
        let c = KeyCheck::new(origin, prefix);
        self.validate_fields(&c)?;
        let bound_s = self.build(0)?.max_delay_s();
        c.within(
            "",
            bound_s,
            0.0,
            MAX_DELAY_BOUND_S,
            "at most one day (its delay bound)",
        )
    }

    fn validate_fields(&self, c: &KeyCheck) -> Result<(), LinkError> {
        match self {
            Self::Constant { delay_s } => c.non_negative("delay_s", *delay_s),
            Self::Hold { max_s, hold_s, .. } | Self::Linear { max_s, hold_s, .. } => {
                c.non_negative("max_s", *max_s)?;
                c.positive("hold_s", *hold_s)
            }
            Self::Uniform { min_s, max_s, .. } => {
                c.non_negative("min_s", *min_s)?;
                c.within("max_s", *max_s, *min_s, f64::MAX, "finite and >= min_s")
            }
            Self::Normal {
                mean_s,
                jitter_s,
                correlation,
                ..
            } => {
                c.non_negative("mean_s", *mean_s)?;
                c.non_negative("jitter_s", *jitter_s)?;
                c.within("correlation", *correlation, 0.0, 0.999_999, "in [0, 1)")
            }
            Self::RandomWalk {
                start_s,
                min_s,
                max_s,
                step_s,
                interval_s,
                ..
            } => {
                c.non_negative("min_s", *min_s)?;
                c.within("max_s", *max_s, *min_s, f64::MAX, "finite and >= min_s")?;
                c.within("start_s", *start_s, *min_s, *max_s, "in [min_s, max_s]")?;
                c.non_negative("step_s", *step_s)?;
                c.positive("interval_s", *interval_s)
            }
            Self::Distance {
                base_s,
                s_per_km,
                max_range_km,
                initial_range_km,
            } => {
                c.non_negative("base_s", *base_s)?;
                c.non_negative("s_per_km", *s_per_km)?;
                c.non_negative("max_range_km", *max_range_km)?;
                c.non_negative("initial_range_km", *initial_range_km)
            }
            Self::Trace { file, looped } => TraceDelay::load(file, *looped).map(|_| ()),
        }
    }

    /// Makes a relative trace path relative to `base_dir` (the profile file's directory).
    pub(crate) fn resolve_paths(&mut self, base_dir: &Path) {
        if let Self::Trace { file, .. } = self
            && file.is_relative()
        {
            *file = base_dir.join(&*file);
        }
    }

    /// An upper bound on the delay, without building the process (reads a trace file).
    pub fn max_delay_s(&self) -> Result<f64, LinkError> {
        Ok(self.build(0)?.max_delay_s())
    }

    /// The process, its seed shifted by `seed_offset` (wrapping), so one profile gives distinct
    /// but reproducible runs.
    pub fn build(&self, seed_offset: u64) -> Result<Box<dyn DelayProcess>, LinkError> {
        let seeded = |seed: &u64| seed.wrapping_add(seed_offset);
        Ok(match self {
            Self::Constant { delay_s } => Box::new(ConstantDelay { delay_s: *delay_s }),
            Self::Hold {
                max_s,
                hold_s,
                seed,
            } => Box::new(KnotDelay::new(
                KnotShape::Hold,
                *max_s,
                *hold_s,
                seeded(seed),
            )),
            Self::Linear {
                max_s,
                hold_s,
                seed,
            } => Box::new(KnotDelay::new(
                KnotShape::Linear,
                *max_s,
                *hold_s,
                seeded(seed),
            )),
            Self::Uniform { min_s, max_s, seed } => Box::new(UniformDelay {
                min_s: *min_s,
                max_s: *max_s,
                rng: LinkRng::new(seeded(seed)),
            }),
            Self::Normal {
                mean_s,
                jitter_s,
                correlation,
                seed,
            } => Box::new(NormalDelay {
                mean_s: *mean_s,
                jitter_s: *jitter_s,
                correlation: *correlation,
                deviate: None,
                rng: LinkRng::new(seeded(seed)),
            }),
            Self::RandomWalk {
                start_s,
                min_s,
                max_s,
                step_s,
                interval_s,
                seed,
            } => Box::new(RandomWalkDelay {
                min_s: *min_s,
                max_s: *max_s,
                step_s: *step_s,
                interval_s: *interval_s,
                knot_index: 0,
                knot_s: *start_s,
                next_knot_s: None,
                rng: LinkRng::new(seeded(seed)),
            }),
            Self::Distance {
                base_s,
                s_per_km,
                max_range_km,
                initial_range_km,
            } => Box::new(DistanceDelay {
                base_s: *base_s,
                s_per_km: *s_per_km,
                max_range_km: *max_range_km,
                range_km: initial_range_km.min(*max_range_km),
            }),
            Self::Trace { file, looped } => Box::new(TraceDelay::load(file, *looped)?),
        })
    }
}

/// `delay_s` fixed.
#[derive(Debug, Clone)]
pub struct ConstantDelay {
    /// The delay, s.
    pub delay_s: f64,
}

impl DelayProcess for ConstantDelay {
    fn delay_s(&mut self, _t_s: f64) -> f64 {
        self.delay_s
    }
    fn max_delay_s(&self) -> f64 {
        self.delay_s
    }
    fn peek_delay_s(&self, _t_s: f64) -> Option<f64> {
        Some(self.delay_s)
    }
}

/// Where `t_s` falls on a grid of `interval_s` steps, in steps: 0 before the start (and for
/// NaN), and at most 2⁵³ so that absurd times keep an exact, finite step index.
fn step_position(t_s: f64, interval_s: f64) -> f64 {
    const LAST_EXACT_STEP: f64 = (1u64 << 53) as f64;
    let position = t_s / interval_s;
    if position.is_nan() {
        0.0
    } else {
        position.clamp(0.0, LAST_EXACT_STEP)
    }
}

/// The knot sequence shared by `hold` and `linear`: knot j is `max_s·U_j` at `t = j·hold_s`.
#[derive(Debug, Clone)]
struct Knots {
    max_s: f64,
    hold_s: f64,
    seed: u64,
}

impl Knots {
    /// The knot index covering `t_s` and the fraction of the way to the next knot; times
    /// before 0 use knot 0.
    fn locate(&self, t_s: f64) -> (u64, f64) {
        let position = step_position(t_s, self.hold_s);
        let index = position.floor();
        (index as u64, position - index)
    }

    fn value_s(&self, index: u64) -> f64 {
        self.max_s * SplitMix64::unit_at(self.seed, index)
    }
}

/// How the value between two knots is formed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum KnotShape {
    /// `hold` (docs/design.md, "The link"; paper Fig. 4): knot j's value over the whole interval.
    Hold,
    /// `linear` (docs/design.md, "The link"): straight lines between knots.
    Linear,
}

/// The `hold` and `linear` processes: a pure function of time.
#[derive(Debug, Clone)]
pub struct KnotDelay {
    knots: Knots,
    shape: KnotShape,
}

impl KnotDelay {
    /// Knots of `max_s·U_j` (s) every `hold_s` (s), held or interpolated as `shape` says.
    pub fn new(shape: KnotShape, max_s: f64, hold_s: f64, seed: u64) -> Self {
        Self {
            knots: Knots {
                max_s,
                hold_s,
                seed,
            },
            shape,
        }
    }

    fn at(&self, t_s: f64) -> f64 {
        let (index, fraction) = self.knots.locate(t_s);
        let from = self.knots.value_s(index);
        match self.shape {
            KnotShape::Hold => from,
            KnotShape::Linear => {
                let to = self.knots.value_s(index.saturating_add(1));
                from + (to - from) * fraction
            }
        }
    }
}

impl DelayProcess for KnotDelay {
    fn delay_s(&mut self, t_s: f64) -> f64 {
        self.at(t_s)
    }
    fn max_delay_s(&self) -> f64 {
        self.knots.max_s
    }
    fn peek_delay_s(&self, t_s: f64) -> Option<f64> {
        Some(self.at(t_s))
    }
}

/// Independent uniform draws per packet.
#[derive(Debug, Clone)]
pub struct UniformDelay {
    min_s: f64,
    max_s: f64,
    rng: LinkRng,
}

impl DelayProcess for UniformDelay {
    fn delay_s(&mut self, _t_s: f64) -> f64 {
        self.rng.uniform(self.min_s, self.max_s)
    }
    fn max_delay_s(&self) -> f64 {
        self.max_s
    }
}

/// Correlated normal jitter (see [`DelayConfig::Normal`]).
#[derive(Debug, Clone)]
pub struct NormalDelay {
    mean_s: f64,
    jitter_s: f64,
    correlation: f64,
    /// The previous standard deviate of the AR(1) sequence.
    deviate: Option<f64>,
    rng: LinkRng,
}

impl DelayProcess for NormalDelay {
    fn delay_s(&mut self, _t_s: f64) -> f64 {
        let fresh = self.rng.standard_normal();
        let z = match self.deviate {
            // AR(1) with unit stationary variance.
            Some(previous) => {
                self.correlation * previous + (1.0 - self.correlation.powi(2)).sqrt() * fresh
            }
            None => fresh,
        };
        self.deviate = Some(z);
        (self.mean_s + self.jitter_s * z).clamp(0.0, self.max_delay_s())
    }
    fn max_delay_s(&self) -> f64 {
        self.mean_s + 4.0 * self.jitter_s
    }
}

/// The most steps a random walk draws to catch up with one asked time.
const MAX_CATCH_UP_STEPS: u64 = 1_000_000;

/// Reflected random walk in time (see [`DelayConfig::RandomWalk`]). Walks forward as time is
/// asked for; a time earlier than the current step is answered from the current step.
#[derive(Debug, Clone)]
pub struct RandomWalkDelay {
    min_s: f64,
    max_s: f64,
    step_s: f64,
    interval_s: f64,
    /// The walk's value at `knot_index·interval_s` is `knot_s`; the next is drawn lazily.
    knot_index: u64,
    knot_s: f64,
    next_knot_s: Option<f64>,
    rng: LinkRng,
}

impl RandomWalkDelay {
    fn draw_next(&mut self) -> f64 {
        let width = self.max_s - self.min_s;
        let mut value = self.knot_s + self.step_s * self.rng.standard_normal();
        if width <= 0.0 {
            return self.min_s;
        }
        // Reflect at the bounds; a step can overshoot by several widths, so fold repeatedly.
        for _ in 0..64 {
            if value < self.min_s {
                value = 2.0 * self.min_s - value;
            } else if value > self.max_s {
                value = 2.0 * self.max_s - value;
            } else {
                break;
            }
        }
        value.clamp(self.min_s, self.max_s)
    }
}

impl DelayProcess for RandomWalkDelay {
    fn delay_s(&mut self, t_s: f64) -> f64 {
        let position = step_position(t_s, self.interval_s);
        let target_index = position.floor() as u64;
        if target_index - self.knot_index.min(target_index) > MAX_CATCH_UP_STEPS {
            // A jump far ahead (a clock step, a bad timestamp): the walk resumes from where it
            // was rather than drawing millions of steps.
            self.knot_index = target_index - 1;
        }
        while self.knot_index < target_index {
            let next = match self.next_knot_s.take() {
                Some(next) => next,
                None => self.draw_next(),
            };
            self.knot_s = next;
            self.knot_index += 1;
        }
        let next = match self.next_knot_s {
            Some(next) => next,
            None => {
                let next = self.draw_next();
                self.next_knot_s = Some(next);
                next
            }
        };
        let fraction = (position - self.knot_index as f64).clamp(0.0, 1.0);
        self.knot_s + (next - self.knot_s) * fraction
    }
    fn max_delay_s(&self) -> f64 {
        self.max_s
    }
    /// Known without drawing while `t_s` lies in the current step and its end is drawn.
    fn peek_delay_s(&self, t_s: f64) -> Option<f64> {
        let position = step_position(t_s, self.interval_s);
        let next = self.next_knot_s?;
        let fraction = position - self.knot_index as f64;
        (0.0..1.0)
            .contains(&fraction)
            .then_some(self.knot_s + (next - self.knot_s) * fraction)
    }
}

/// Delay growing with the vehicle's range (the paper: WSN delay varies with flight distance).
#[derive(Debug, Clone)]
pub struct DistanceDelay {
    base_s: f64,
    s_per_km: f64,
    max_range_km: f64,
    range_km: f64,
}

impl DistanceDelay {
    fn now_s(&self) -> f64 {
        self.base_s + self.s_per_km * self.range_km
    }
}

impl DelayProcess for DistanceDelay {
    fn delay_s(&mut self, _t_s: f64) -> f64 {
        self.now_s()
    }
    fn max_delay_s(&self) -> f64 {
        self.base_s + self.s_per_km * self.max_range_km
    }
    fn observe_range_m(&mut self, range_m: f64) {
        // A non-finite range (bad telemetry) keeps the last good one.
        if range_m.is_finite() {
            self.range_km = (range_m.abs() / 1000.0).min(self.max_range_km);
        }
    }
    fn peek_delay_s(&self, _t_s: f64) -> Option<f64> {
        Some(self.now_s())
    }
}

/// A recorded delay trace, linearly interpolated.
#[derive(Debug, Clone)]
pub struct TraceDelay {
    /// `(t_s, delay_s)`, t strictly increasing, at least one row.
    points: Vec<(f64, f64)>,
    looped: bool,
    max_s: f64,
    /// Where the last `delay_s` was found in the points (times mostly increase).
    cursor: TimeCursor,
}

impl TraceDelay {
    /// Reads `file`; a malformed row is an error naming the file and the line.
    pub fn load(file: &Path, looped: bool) -> Result<Self, LinkError> {
        let text = std::fs::read_to_string(file).map_err(|source| LinkError::Io {
            path: file.to_path_buf(),
            source,
        })?;
        Self::parse(&text, file, looped)
    }

    /// Parses CSV text; `file` only names the source in errors.
    pub fn parse(text: &str, file: &Path, looped: bool) -> Result<Self, LinkError> {
        let error = |line: usize, message: String| LinkError::Trace {
            file: file.to_path_buf(),
            line,
            message,
        };
        let mut points: Vec<(f64, f64)> = Vec::new();
        let mut seen_content = false;
        for (index, raw) in text.lines().enumerate() {
            let line_no = index + 1;
            let line = raw.trim();
            if line.is_empty() || line.starts_with('#') {
                continue;
            }
            let first_content = !seen_content;
            seen_content = true;
            let fields: Vec<&str> = line.split(',').map(str::trim).collect();
            let parsed: Option<Vec<f64>> = fields.iter().map(|f| f.parse::<f64>().ok()).collect();
            let numbers = match parsed {
                Some(numbers) => numbers,
                // The first line may be a header such as `t_s,delay_s`.
                None if first_content && fields.len() == 2 => continue,
                None => return Err(error(line_no, format!("not two numbers: `{line}`"))),
            };
            let [t_s, delay_s] = numbers[..] else {
                return Err(error(
                    line_no,
                    format!("want 2 fields t_s,delay_s, got {}", numbers.len()),
                ));
            };
            if !t_s.is_finite() || !delay_s.is_finite() || delay_s < 0.0 {
                return Err(error(
                    line_no,
                    format!("t_s {t_s} and delay_s {delay_s} must be finite, delay_s >= 0"),
                ));
            }
            if let Some(&(previous_t_s, _)) = points.last()
                && t_s <= previous_t_s
            {
                return Err(error(
                    line_no,
                    format!("t_s {t_s} is not after the previous row's {previous_t_s}"),
                ));
            }
            points.push((t_s, delay_s));
        }
        let Some(&(first_t_s, _)) = points.first() else {
            return Err(error(0, "no data rows".to_string()));
        };
        if looped && points.len() < 2 {
            return Err(error(
                0,
                format!("loop = true needs at least 2 rows (first at t_s {first_t_s})"),
            ));
        }
        let max_s = points.iter().map(|&(_, d)| d).fold(0.0, f64::max);
        Ok(Self {
            points,
            looped,
            max_s,
            cursor: TimeCursor::new(),
        })
    }

    /// The delay at `t_s`, searched from `cursor` (moved to where it was found).
    fn at(&self, t_s: f64, cursor: &mut TimeCursor) -> f64 {
        let (first_t_s, first_delay_s) = self.points[0];
        let (last_t_s, last_delay_s) = self.points[self.points.len() - 1];
        let mut t = t_s;
        if self.looped && t > last_t_s {
            t = first_t_s + (t - first_t_s).rem_euclid(last_t_s - first_t_s);
        }
        if t <= first_t_s || !t.is_finite() {
            return first_delay_s;
        }
        if t >= last_t_s {
            return last_delay_s;
        }
        // First row strictly after t; it exists and is not row 0 given the checks above.
        let upper = cursor.count_at_or_before(&self.points[..], t);
        let (t0, d0) = self.points[upper - 1];
        let (t1, d1) = self.points[upper];
        d0 + (d1 - d0) * (t - t0) / (t1 - t0)
    }
}

impl DelayProcess for TraceDelay {
    fn delay_s(&mut self, t_s: f64) -> f64 {
        let mut cursor = self.cursor;
        let delay_s = self.at(t_s, &mut cursor);
        self.cursor = cursor;
        delay_s
    }
    fn max_delay_s(&self) -> f64 {
        self.max_s
    }
    fn peek_delay_s(&self, t_s: f64) -> Option<f64> {
        let mut cursor = self.cursor;
        Some(self.at(t_s, &mut cursor))
    }
}

/// Several delays in series: the round trip τ_d = τ_up + τ_down (paper Eq. 3).
pub struct SumDelay {
    parts: Vec<Box<dyn DelayProcess>>,
}

impl SumDelay {
    /// The sum of `parts`' delays.
    pub fn new(parts: Vec<Box<dyn DelayProcess>>) -> Self {
        Self { parts }
    }
}

impl DelayProcess for SumDelay {
    fn delay_s(&mut self, t_s: f64) -> f64 {
        self.parts.iter_mut().map(|p| p.delay_s(t_s)).sum()
    }
    fn max_delay_s(&self) -> f64 {
        self.parts.iter().map(|p| p.max_delay_s()).sum()
    }
    fn observe_range_m(&mut self, range_m: f64) {
        for part in &mut self.parts {
            part.observe_range_m(range_m);
        }
    }
    fn peek_delay_s(&self, t_s: f64) -> Option<f64> {
        self.parts.iter().map(|p| p.peek_delay_s(t_s)).sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The reference implementation's first five knots for seed 12345, max 0.6 s.
    const REFERENCE_KNOTS_S: [f64; 5] = [
        0.07984780119685637,
        0.12288998001699547,
        0.07172554980546927,
        0.1056706843469767,
        0.3041281293044736,
    ];

    fn paper_hold() -> Box<dyn DelayProcess> {
        DelayConfig::Hold {
            max_s: 0.6,
            hold_s: 0.5,
            seed: 12345,
        }
        .build(0)
        .unwrap()
    }

    #[test]
    fn hold_matches_reference_knots_bit_for_bit() {
        let mut hold = paper_hold();
        for (j, &knot_s) in REFERENCE_KNOTS_S.iter().enumerate() {
            let start_s = j as f64 * 0.5;
            for t_s in [start_s, start_s + 0.25, start_s + 0.499] {
                assert_eq!(hold.delay_s(t_s).to_bits(), knot_s.to_bits(), "t = {t_s}");
            }
        }
        assert_eq!(hold.delay_s(-3.0), REFERENCE_KNOTS_S[0]);
        assert_eq!(hold.max_delay_s(), 0.6);
    }

    #[test]
    fn hold_is_a_pure_function_of_time() {
        let mut hold = paper_hold();
        let forward: Vec<f64> = (0..400).map(|k| hold.delay_s(k as f64 * 0.01)).collect();
        let backward: Vec<f64> = (0..400)
            .rev()
            .map(|k| hold.delay_s(k as f64 * 0.01))
            .collect();
        assert!(forward.iter().eq(backward.iter().rev()));
        assert_eq!(hold.peek_delay_s(1.2), Some(REFERENCE_KNOTS_S[2]));
    }

    #[test]
    fn linear_joins_the_hold_knots() {
        let config = DelayConfig::Linear {
            max_s: 0.6,
            hold_s: 0.5,
            seed: 12345,
        };
        let mut linear = config.build(0).unwrap();
        for j in 0..4 {
            let (here, next) = (REFERENCE_KNOTS_S[j], REFERENCE_KNOTS_S[j + 1]);
            let t_s = j as f64 * 0.5;
            assert!((linear.delay_s(t_s) - here).abs() < 1e-15);
            assert!((linear.delay_s(t_s + 0.125) - (0.75 * here + 0.25 * next)).abs() < 1e-15);
        }
    }

    #[test]
    fn seed_offset_shifts_every_seed() {
        let config = DelayConfig::Hold {
            max_s: 0.6,
            hold_s: 0.5,
            seed: 12340,
        };
        let mut shifted = config.build(5).unwrap();
        let mut reference = paper_hold();
        for k in 0..20 {
            let t_s = k as f64 * 0.3;
            assert_eq!(shifted.delay_s(t_s), reference.delay_s(t_s));
        }
    }

    #[test]
    fn uniform_stays_in_range_and_repeats_with_its_seed() {
        let config = DelayConfig::Uniform {
            min_s: 0.1,
            max_s: 0.3,
            seed: 4,
        };
        let (mut a, mut b) = (config.build(0).unwrap(), config.build(0).unwrap());
        let draws: Vec<f64> = (0..50_000).map(|k| a.delay_s(k as f64)).collect();
        assert!(draws.iter().all(|d| (0.1..0.3).contains(d)));
        let mean = draws.iter().sum::<f64>() / draws.len() as f64;
        assert!((mean - 0.2).abs() < 0.002, "mean {mean}");
        assert!(
            draws
                .iter()
                .enumerate()
                .all(|(k, &d)| b.delay_s(k as f64) == d)
        );
    }

    #[test]
    fn normal_has_its_mean_spread_and_correlation() {
        let config = DelayConfig::Normal {
            mean_s: 0.2,
            jitter_s: 0.02,
            correlation: 0.8,
            seed: 11,
        };
        let mut normal = config.build(0).unwrap();
        let n = 200_000;
        let d: Vec<f64> = (0..n).map(|k| normal.delay_s(k as f64 * 1e-3)).collect();
        let mean = d.iter().sum::<f64>() / n as f64;
        let var = d.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64;
        let lag1 = d
            .windows(2)
            .map(|w| (w[0] - mean) * (w[1] - mean))
            .sum::<f64>()
            / (n - 1) as f64;
        assert!((mean - 0.2).abs() < 1e-3, "mean {mean}");
        assert!((var.sqrt() - 0.02).abs() < 1e-3, "std {}", var.sqrt());
        assert!(
            (lag1 / var - 0.8).abs() < 0.01,
            "correlation {}",
            lag1 / var
        );
        assert!(d.iter().all(|&x| (0.0..=normal.max_delay_s()).contains(&x)));
    }

    #[test]
    fn normal_clips_at_zero() {
        let config = DelayConfig::Normal {
            mean_s: 0.0,
            jitter_s: 0.01,
            correlation: 0.0,
            seed: 1,
        };
        let mut normal = config.build(0).unwrap();
        let d: Vec<f64> = (0..10_000).map(|k| normal.delay_s(k as f64)).collect();
        assert!(d.iter().all(|&x| x >= 0.0));
        let zeros = d.iter().filter(|&&x| x == 0.0).count();
        assert!((4_500..5_500).contains(&zeros), "{zeros} clipped of 10000");
    }

    #[test]
    fn random_walk_is_bounded_continuous_and_seeded() {
        let config = DelayConfig::RandomWalk {
            start_s: 0.1,
            min_s: 0.05,
            max_s: 0.3,
            step_s: 0.05,
            interval_s: 0.1,
            seed: 8,
        };
        let (mut a, mut b) = (config.build(0).unwrap(), config.build(0).unwrap());
        let d: Vec<f64> = (0..100_000).map(|k| a.delay_s(k as f64 * 1e-3)).collect();
        assert_eq!(d[0], 0.1);
        assert!(d.iter().all(|x| (0.05..=0.3).contains(x)));
        // Linear between steps: at most one reflected step (≤ the range) per 100 samples.
        assert!(
            d.windows(2)
                .all(|w| (w[1] - w[0]).abs() <= 0.25 / 100.0 + 1e-12)
        );
        let spread =
            d.iter().cloned().fold(f64::MIN, f64::max) - d.iter().cloned().fold(f64::MAX, f64::min);
        assert!(spread > 0.15, "the walk explores its range: {spread}");
        assert!(
            d.iter()
                .enumerate()
                .all(|(k, &x)| b.delay_s(k as f64 * 1e-3) == x)
        );
    }

    #[test]
    fn distance_follows_the_range() {
        let config = DelayConfig::Distance {
            base_s: 0.01,
            s_per_km: 0.002,
            max_range_km: 100.0,
            initial_range_km: 5.0,
        };
        let mut distance = config.build(0).unwrap();
        assert!((distance.delay_s(0.0) - 0.02).abs() < 1e-15);
        distance.observe_range_m(40_000.0);
        assert!((distance.delay_s(1.0) - 0.09).abs() < 1e-15);
        distance.observe_range_m(1e9);
        assert!((distance.delay_s(2.0) - 0.21).abs() < 1e-15);
        distance.observe_range_m(f64::NAN);
        assert!((distance.delay_s(3.0) - 0.21).abs() < 1e-15);
        assert!((distance.max_delay_s() - 0.21).abs() < 1e-15);
    }

    const TRACE: &str = "t_s,delay_s\n0,0.1\n1,0.3\n\n# a comment\n3, 0.2\n";

    #[test]
    fn trace_interpolates_linearly_and_holds_its_ends() {
        let mut trace = TraceDelay::parse(TRACE, Path::new("t.csv"), false).unwrap();
        let cases = [
            (-1.0, 0.1),
            (0.0, 0.1),
            (0.5, 0.2),
            (1.0, 0.3),
            (2.0, 0.25),
            (3.0, 0.2),
            (9.0, 0.2),
        ];
        // Forward, then backward (the search remembers its place), and peeking.
        for (t_s, expected) in cases.into_iter().chain(cases.into_iter().rev()) {
            assert!((trace.delay_s(t_s) - expected).abs() < 1e-15, "t = {t_s}");
            assert!((trace.peek_delay_s(t_s).unwrap() - expected).abs() < 1e-15);
        }
        assert_eq!(trace.max_delay_s(), 0.3);
    }

    #[test]
    fn trace_loops_with_its_span() {
        let mut trace = TraceDelay::parse(TRACE, Path::new("t.csv"), true).unwrap();
        assert!((trace.delay_s(3.5) - 0.2).abs() < 1e-15);
        assert!((trace.delay_s(3.0 * 7.0 + 2.0) - 0.25).abs() < 1e-12);
    }

    #[test]
    fn malformed_trace_rows_name_file_and_line() {
        let cases = [
            ("t_s,delay_s\n0,0.1\n1,oops\n", 3),
            ("0,0.1\n1,0.2,7\n", 2),
            ("0,0.1\n0,0.2\n", 2),
            ("0,0.1\n1,-0.2\n", 2),
            ("0,0.1\nnan,0.2\n", 2),
            ("t_s,delay_s\n", 0),
        ];
        for (text, line) in cases {
            let error = TraceDelay::parse(text, Path::new("delays.csv"), false).unwrap_err();
            match &error {
                LinkError::Trace {
                    file, line: got, ..
                } => {
                    assert_eq!(file, Path::new("delays.csv"));
                    assert_eq!(*got, line, "{text:?}: {error}");
                }
                other => panic!("{text:?}: {other}"),
            }
            assert!(error.to_string().contains("delays.csv"));
        }
    }

    #[test]
    fn sum_adds_the_parts() {
        let mut sum = SumDelay::new(vec![
            Box::new(ConstantDelay { delay_s: 0.05 }),
            paper_hold(),
        ]);
        assert!((sum.delay_s(1.1) - (0.05 + REFERENCE_KNOTS_S[2])).abs() < 1e-15);
        assert!((sum.max_delay_s() - 0.65).abs() < 1e-15);
        assert_eq!(sum.peek_delay_s(1.1), Some(0.05 + REFERENCE_KNOTS_S[2]));
    }

    #[test]
    fn out_of_range_numbers_name_their_key() {
        let bad = [
            DelayConfig::Constant { delay_s: -1.0 },
            DelayConfig::Hold {
                max_s: 0.6,
                hold_s: 0.0,
                seed: 1,
            },
            DelayConfig::Normal {
                mean_s: 0.1,
                jitter_s: 0.01,
                correlation: 1.0,
                seed: 1,
            },
            DelayConfig::Uniform {
                min_s: 0.3,
                max_s: 0.1,
                seed: 1,
            },
        ];
        let keys = ["delay_s", "hold_s", "correlation", "max_s"];
        for (config, key) in bad.iter().zip(keys) {
            let message = config
                .validate("f.toml", "uplink.delay")
                .unwrap_err()
                .to_string();
            assert!(
                message.contains(&format!("uplink.delay.{key}")),
                "{message}"
            );
            assert!(message.contains("f.toml"), "{message}");
        }
    }

    mod properties {
        use proptest::prelude::*;

        use super::*;

        /// Any number TOML can hold, weighted towards the edges.
        fn number() -> impl Strategy<Value = f64> {
            prop_oneof![
                -2.0..2.0f64,
                0.0..1e6f64,
                Just(0.0),
                Just(1e308),
                Just(f64::NAN),
                Just(f64::INFINITY),
                Just(-1e-300),
            ]
        }

        fn config() -> impl Strategy<Value = DelayConfig> {
            let (n, seed) = (number, any::<u64>);
            prop_oneof![
                n().prop_map(|delay_s| DelayConfig::Constant { delay_s }),
                (n(), n(), seed()).prop_map(|(max_s, hold_s, seed)| DelayConfig::Hold {
                    max_s,
                    hold_s,
                    seed
                }),
                (n(), n(), seed()).prop_map(|(max_s, hold_s, seed)| DelayConfig::Linear {
                    max_s,
                    hold_s,
                    seed
                }),
                (n(), n(), seed()).prop_map(|(min_s, max_s, seed)| DelayConfig::Uniform {
                    min_s,
                    max_s,
                    seed
                }),
                (n(), n(), n(), seed()).prop_map(|(mean_s, jitter_s, correlation, seed)| {
                    DelayConfig::Normal {
                        mean_s,
                        jitter_s,
                        correlation,
                        seed,
                    }
                }),
                (n(), n(), n(), n(), n(), seed()).prop_map(
                    |(start_s, min_s, max_s, step_s, interval_s, seed)| {
                        DelayConfig::RandomWalk {
                            start_s,
                            min_s,
                            max_s,
                            step_s,
                            interval_s,
                            seed,
                        }
                    }
                ),
                (n(), n(), n(), n()).prop_map(
                    |(base_s, s_per_km, max_range_km, initial_range_km)| {
                        DelayConfig::Distance {
                            base_s,
                            s_per_km,
                            max_range_km,
                            initial_range_km,
                        }
                    }
                ),
            ]
        }

        proptest! {
            #![proptest_config(ProptestConfig::with_cases(2000))]

            /// A config that validates gives delays in [0, bound] at any time and range, and
            /// one that does not is an error, never a panic.
            #[test]
            fn validated_delays_stay_within_their_bound(
                config in config(),
                times in proptest::collection::vec(number(), 1..40),
                range_m in number(),
            ) {
                if config.validate("prop.toml", "downlink.delay").is_ok() {
                    let mut process = config.build(0).unwrap();
                    let bound_s = process.max_delay_s();
                    prop_assert!(bound_s.is_finite() && bound_s >= 0.0);
                    process.observe_range_m(range_m);
                    for t_s in times {
                        let d = process.delay_s(t_s);
                        prop_assert!((0.0..=bound_s).contains(&d), "{config:?} at {t_s}: {d}");
                    }
                }
            }
        }
    }
}
