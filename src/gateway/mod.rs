//! The UDP gateway between ground stations and a vehicle: a sans-IO routing core
//! (`GatewayCore`: clients, link directions, vehicle, signing, compensation) and a thin shell
//! whose one event-loop thread owns the sockets and a precise release timer (docs/design.md,
//! "Data flow"; also "The engine", "The link" and "MAVLink"). This file holds the `[gateway]`
//! configuration and its defaults.
//!
//! - [`core`] — `GatewayCore`, fed `(now, peer, datagram)`, polled for `Transmit`s and deadlines.
//! - [`access`] — who may talk to the vehicle: `--allow CIDR`, the per-client rate limit, the
//!   client-table bound, and the sanity gate that keeps absurd telemetry out of the predictor.
//! - [`clients`] — the ground-station table (`udpout:` fixed, `udpin:` learned, expiry, moves).
//! - [`compensate`] — samples from the delayed downlink, commands from the uplink, the predictor.
//! - [`endpoint`] — `udpout:`/`udpin:`/`sim:`/`tlog:` specifications.
//! - [`formation`] — `Formation`: one core per built-in vehicle behind the same endpoints
//!   (`--count N`), routing by target system.
//! - [`shell`] — the event loop: epoll, a timerfd release timer, batched receive and send.
//! - [`poller`] — epoll over the sockets, the timerfd and the stop signals.
//! - [`udp`] — `recvmmsg`/`sendmmsg` batches and the kernel's receive-drop counter.
//! - [`tlog_source`] — `--vehicle tlog:FILE`: a captured log played as the vehicle.
//! - [`pilot`] — the virtual pilot (`--pilot paper`, and the scenario `sim` flies).
//! - [`samples`] — decoded standard telemetry → samples for the predictor (never UCAV_STATE).
//! - [`truth`] — the truth tap and the shown-error score (scoring only).
//! - [`vehicle_time`] — the one rule for vehicle-clock jumps, and the vehicle-clock estimate.
//! - [`vehicles`] — building the built-in vehicles (one, or a formation's members).
//! - [`stats`] — counters and the `--stats` JSON report.
//! - [`tlog`] — `--tlog DIR`: the ground side and the vehicle side as two .tlog files.
//! - [`validate`] — range checks of the numeric options, so a bad value is an error, not a panic.

pub mod access;
pub mod clients;
pub mod compensate;
pub mod core;
pub mod endpoint;
pub mod formation;
pub mod pilot;
pub mod poller;
pub mod samples;
pub mod shell;
pub mod stats;
pub mod tlog;
pub mod tlog_source;
pub mod truth;
pub mod udp;
pub mod validate;
pub mod vehicle_time;
pub mod vehicles;

use std::path::{Path, PathBuf};

use serde::Deserialize;

pub use self::core::{CoreOptions, GatewayCore, Peer, Transmit, VehicleSetup};
pub use endpoint::{UdpEndpoint, VehicleSpec};
pub use formation::Formation;
pub use pilot::PilotPlan;
pub use shell::{ShellOptions, run};
pub use stats::GatewayReport;

use crate::estimate::{EstimatorConfig, PredictorKind};
use crate::link::LinkProfile;
use crate::proto::signing::SigningKey;
use crate::sim::SensorConfig;

/// A learned `udpin:` client silent this long is dropped (MAVProxy and QGC send HEARTBEAT at
/// 1 Hz; a script that only listens must send something at least this often).
pub const DEFAULT_CLIENT_TIMEOUT_S: f64 = 30.0;
/// Default GCS endpoints (docs/design.md, "Files and commands").
pub const DEFAULT_GCS: [&str; 2] = ["udpout:127.0.0.1:14550", "udpin:0.0.0.0:14551"];
/// SO_RCVBUF asked for on every socket (the default holds ~256 small datagrams).
pub const DEFAULT_RCVBUF_BYTES: usize = 8 << 20;

/// Why the gateway could not be configured, started or run.
#[derive(Debug, thiserror::Error)]
pub enum GatewayError {
    /// An endpoint specification that does not parse.
    #[error("endpoint {spec:?}: {why}")]
    Endpoint {
        /// The specification as given.
        spec: String,
        /// What is wrong with it.
        why: String,
    },
    /// A predictor that needs future data, named.
    #[error(
        "predictor {0:?} is not causal (it needs the undelayed state, which a ground station \
         never has): the gateway refuses it; use it in `ucavlink sim` only"
    )]
    NonCausalPredictor(String),
    /// A predictor name no predictor has.
    #[error("unknown predictor {0:?} (the gateway's: {names})", names = causal_predictor_names())]
    UnknownPredictor(String),
    /// `--compare` names the shown predictor or one predictor twice.
    #[error("--compare {name:?}: {why}")]
    Compare {
        /// The predictor name as given.
        name: String,
        /// What is wrong with it.
        why: String,
    },
    /// An invalid option or configuration file.
    #[error("gateway config {file}: {why}")]
    Config {
        /// The file, or where the option came from.
        file: String,
        /// What is wrong.
        why: String,
    },
    /// The link profile is invalid.
    #[error("link")]
    Link(#[from] crate::link::LinkError),
    /// The estimator could not be set up.
    #[error("estimator")]
    Estimate(#[from] crate::estimate::EstimateError),
    /// The built-in vehicle's simulation failed.
    #[error("built-in vehicle")]
    Sim(#[from] crate::sim::SimError),
    /// The built-in vehicle's autopilot failed.
    #[error("built-in vehicle")]
    Autopilot(#[from] crate::autopilot::AutopilotError),
    /// The signing key could not be read.
    #[error("signing key")]
    SigningKey(#[from] crate::proto::signing::SigningKeyError),
    // The sources stay out of the messages: anyhow prints the chain.
    /// A socket or file operation failed.
    #[error("{what}")]
    Io {
        /// What was being done.
        what: String,
        /// The underlying io error.
        #[source]
        source: std::io::Error,
    },
}

impl GatewayError {
    /// An io error while doing `what`.
    pub fn io(what: impl Into<String>, source: std::io::Error) -> Self {
        Self::Io {
            what: what.into(),
            source,
        }
    }
}

/// `--pilot`: who flies the built-in vehicle when no ground station does.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum PilotKind {
    /// No virtual pilot.
    #[default]
    None,
    /// The paper's command u(t) = 3 sin(0.25 t) + 3 sin(0.01 t) as UCAV_ACCEL_COMMAND at 50 Hz,
    /// sent from the ground side through the uplink.
    Paper,
}

/// Every option of `ucavlink gateway`, as the CLI and the `[gateway]` table of `--config`
/// give them (strings resolved by [`GatewayConfig::resolve`]).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GatewayConfig {
    /// Ground-station endpoints (`--gcs`).
    pub gcs: Vec<String>,
    /// `sim:NAME` or an external endpoint; several (a TOML list, or `--vehicle` repeated) for
    /// a formation of built-in vehicles.
    #[serde(deserialize_with = "one_or_many")]
    pub vehicle: Vec<String>,
    /// `--count N`: every `vehicle` N times (sysids 1, 2, … in order).
    pub count: usize,
    /// `--speed X`: a `tlog:` vehicle plays at the log's pace × X.
    pub speed: f64,
    /// Link profile (built-in name or TOML file).
    pub link: String,
    /// Predictor name; `None` is the default causal predictor.
    pub predictor: Option<String>,
    /// `--compare a,b`: causal predictors run beside the shown one, each reported in its own
    /// UCAV_PREDICTION (named in its `predictor` field); they rewrite nothing.
    pub compare: Vec<String>,
    /// Estimator parameters (built-in name or TOML file); `None` is the built-in default.
    pub estimator: Option<String>,
    /// Whether to rewrite the telemetry the ground stations see with the predictor's present state.
    pub compensate: bool,
    /// Who flies the built-in vehicle when no ground station does.
    pub pilot: PilotKind,
    /// File holding the MAVLink 2 signing key.
    pub signing_key: Option<PathBuf>,
    /// Passphrase the MAVLink 2 signing key is derived from.
    pub signing_passphrase: Option<String>,
    /// Where to write the statistics report as JSON on exit.
    pub stats: Option<PathBuf>,
    /// After binding, the bound addresses of every endpoint are written here (JSON).
    pub ready_file: Option<PathBuf>,
    /// Stop after this long, s; `None` runs until a signal.
    pub duration_s: Option<f64>,
    /// Seed of the link impairments and sensor noise.
    pub seed: u64,
    /// Directory to record the session's tlogs in.
    pub tlog: Option<PathBuf>,
    /// A learned ground station silent this long is dropped, s.
    pub client_timeout_s: f64,
    /// Rate of the prediction messages sent to the ground stations, Hz.
    pub prediction_rate_hz: f64,
    /// Rate of UCAV_LINK_STATUS sent to the ground stations, Hz.
    pub link_status_rate_hz: f64,
    /// Interval between statistics lines in the log, s.
    pub stats_log_interval_s: f64,
    /// Socket receive buffer size asked of the kernel, bytes.
    pub rcvbuf_bytes: usize,
    /// Address blocks (`10.0.0.0/8`, `127.0.0.1`) a `udpin:` ground station must be in;
    /// empty admits any.
    pub allow: Vec<String>,
    /// Uplink frames/s one ground station may send (token bucket, 1 s burst); `None`: no limit.
    pub client_rate_fps: Option<f64>,
    /// Telemetry older than this is stale and prediction holds; `None`: round trip + 1 s.
    pub stale_horizon_s: Option<f64>,
    /// How far this host's Unix clock may be from true time when it is synchronised, s;
    /// `None`: not trusted (docs/design.md, "Vehicle time").
    pub unix_clock_error_s: Option<f64>,
    /// Sensors of the built-in vehicles, `ideal` or `realistic`; `None`: each airframe's own
    /// `[sensors]` table (docs/design.md, "Sensors").
    pub sensors: Option<String>,
}

impl Default for GatewayConfig {
    fn default() -> Self {
        Self {
            gcs: DEFAULT_GCS.iter().map(|s| s.to_string()).collect(),
            vehicle: vec!["sim:ucav-a".to_string()],
            count: 1,
            speed: 1.0,
            link: "paper".to_string(),
            predictor: None,
            compare: Vec::new(),
            estimator: None,
            compensate: true,
            pilot: PilotKind::None,
            signing_key: None,
            signing_passphrase: None,
            stats: None,
            ready_file: None,
            duration_s: None,
            seed: 0,
            tlog: None,
            client_timeout_s: DEFAULT_CLIENT_TIMEOUT_S,
            prediction_rate_hz: 10.0,
            link_status_rate_hz: 2.0,
            stats_log_interval_s: 10.0,
            rcvbuf_bytes: DEFAULT_RCVBUF_BYTES,
            allow: Vec::new(),
            client_rate_fps: None,
            stale_horizon_s: None,
            unix_clock_error_s: None,
            sensors: None,
        }
    }
}

/// The causal predictors' names, comma-separated (what the gateway accepts).
fn causal_predictor_names() -> String {
    let causal = PredictorKind::ALL.into_iter().filter(|k| k.is_causal());
    causal.map(|k| k.name()).collect::<Vec<_>>().join(", ")
}

/// A string or a list of strings (`vehicle = "sim:ucav-a"` or `vehicle = ["sim:ucav-a", ...]`).
fn one_or_many<'de, D: serde::Deserializer<'de>>(d: D) -> Result<Vec<String>, D::Error> {
    #[derive(Deserialize)]
    #[serde(untagged)]
    enum OneOrMany {
        One(String),
        Many(Vec<String>),
    }
    Ok(match OneOrMany::deserialize(d)? {
        OneOrMany::One(s) => vec![s],
        OneOrMany::Many(v) => v,
    })
}

/// The most vehicles one gateway serves: sysids 1..=254 (255 is the ground stations').
pub const MAX_VEHICLES: usize = 254;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ConfigFile {
    gateway: GatewayConfig,
}

impl GatewayConfig {
    /// Reads the `[gateway]` table of a TOML file; unknown keys are errors naming the file.
    pub fn load(path: &Path) -> Result<Self, GatewayError> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| GatewayError::io(format!("reading {}", path.display()), e))?;
        Self::from_toml_str(&text, &path.display().to_string())
    }

    /// Reads a `[gateway]` table from `text`; `origin` names it in errors.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, GatewayError> {
        toml::from_str::<ConfigFile>(text)
            .map(|f| f.gateway)
            .map_err(|e| GatewayError::Config {
                file: origin.to_string(),
                why: e.to_string(),
            })
    }

    /// The predictor this config runs (refusing non-causal ones).
    pub fn predictor_kind(&self) -> Result<PredictorKind, GatewayError> {
        let kind = match &self.predictor {
            None => PredictorKind::default_causal(),
            Some(name) => PredictorKind::parse(name)
                .map_err(|_| GatewayError::UnknownPredictor(name.clone()))?,
        };
        if !kind.is_causal() {
            return Err(GatewayError::NonCausalPredictor(kind.name().to_string()));
        }
        Ok(kind)
    }

    /// The compared predictors, in order: each causal, none twice, none the shown one.
    pub fn compare_kinds(&self) -> Result<Vec<PredictorKind>, GatewayError> {
        let shown = self.predictor_kind()?;
        let mut kinds: Vec<PredictorKind> = Vec::with_capacity(self.compare.len());
        for name in &self.compare {
            let kind = PredictorKind::parse(name)
                .map_err(|_| GatewayError::UnknownPredictor(name.clone()))?;
            if !kind.is_causal() {
                return Err(GatewayError::NonCausalPredictor(kind.name().to_string()));
            }
            let repeated = if kind == shown {
                Some("it is the shown predictor (--predictor), reported already")
            } else if kinds.contains(&kind) {
                Some("listed twice")
            } else {
                None
            };
            if let Some(why) = repeated {
                return Err(GatewayError::Compare {
                    name: name.clone(),
                    why: why.to_string(),
                });
            }
            kinds.push(kind);
        }
        Ok(kinds)
    }

    /// The `sensors` override of the airframes' own sensors, if any.
    pub fn sensor_override(&self) -> Result<Option<SensorConfig>, GatewayError> {
        self.sensors
            .as_deref()
            .map(SensorConfig::parse_mode)
            .transpose()
            .map_err(GatewayError::from)
    }

    /// The signing key given by file or passphrase, if any.
    pub fn signing_key(&self) -> Result<Option<SigningKey>, GatewayError> {
        match (&self.signing_key, &self.signing_passphrase) {
            (Some(_), Some(_)) => Err(GatewayError::Config {
                file: "command line".to_string(),
                why: "give --signing-key or --signing-passphrase, not both".to_string(),
            }),
            (Some(file), None) => Ok(Some(SigningKey::from_file(file)?)),
            (None, Some(phrase)) => Ok(Some(SigningKey::from_passphrase(phrase))),
            (None, None) => Ok(None),
        }
    }

    /// The vehicles this config serves, in sysid order: every `vehicle` spec `count` times.
    /// An external vehicle must be the only one.
    pub fn vehicle_specs(&self) -> Result<Vec<VehicleSpec>, GatewayError> {
        let fail = |why: String| GatewayError::Config {
            file: "options".to_string(),
            why,
        };
        let specs = self
            .vehicle
            .iter()
            .map(|s| VehicleSpec::parse(s))
            .collect::<Result<Vec<_>, _>>()?;
        let total = specs.len().saturating_mul(self.count);
        if total == 0 {
            return Err(fail(format!(
                "no vehicle: vehicle = {:?}, count = {}",
                self.vehicle, self.count
            )));
        }
        if total > MAX_VEHICLES {
            return Err(fail(format!(
                "{total} vehicles: at most {MAX_VEHICLES} (sysids 1..={MAX_VEHICLES})"
            )));
        }
        if total > 1
            && let Some(e) = specs.iter().find(|s| !matches!(s, VehicleSpec::Sim(_)))
        {
            return Err(fail(format!(
                "external vehicle {e} with {total} vehicles: an external vehicle must be the \
                 only one (--count and a repeated --vehicle serve built-in sim: vehicles)"
            )));
        }
        let mut all = Vec::with_capacity(total);
        for spec in specs {
            all.extend(std::iter::repeat_n(spec, self.count));
        }
        Ok(all)
    }

    /// Loads everything the names refer to: one core's options per vehicle, and the shell's.
    /// Vehicle k (sysid k) draws its link from seeds `seed + 2(k−1)` (uplink) and
    /// `seed + 2(k−1) + 1` (downlink), so no two vehicles share a delay sequence.
    pub fn resolve(
        &self,
        unix_time_at_zero_s: f64,
    ) -> Result<(Vec<CoreOptions>, ShellOptions), GatewayError> {
        validate::check_numbers(self)?;
        let gcs = self
            .gcs
            .iter()
            .map(|s| UdpEndpoint::parse(s))
            .collect::<Result<Vec<_>, _>>()?;
        let specs = self.vehicle_specs()?;
        let link = LinkProfile::load(&self.link)?;
        let predictor = self.predictor_kind()?;
        let compare = self.compare_kinds()?;
        let estimator = match &self.estimator {
            Some(name) => EstimatorConfig::load(name)?,
            None => EstimatorConfig::default(),
        };
        let signing_key = self.signing_key()?;
        let sensor_override = self.sensor_override()?;
        let allow = self
            .allow
            .iter()
            .map(|c| access::Cidr::parse(c))
            .collect::<Result<Vec<_>, _>>()?;
        let mut cores = Vec::with_capacity(specs.len());
        for (index, spec) in specs.iter().enumerate() {
            let sysid = u8::try_from(index + 1).unwrap_or(u8::MAX);
            let vehicle = match spec {
                VehicleSpec::Sim(name) => {
                    let mut autopilot = self::core::builtin_member(
                        name,
                        sysid,
                        self::core::formation_boot_offset_s(index),
                        unix_time_at_zero_s,
                    )?;
                    // Seeded like the link; each sysid draws its own noise from the seed.
                    let sensors = sensor_override.unwrap_or(*autopilot.airframe().sensors());
                    autopilot.set_sensors(sensors, self.seed)?;
                    VehicleSetup::Builtin(Box::new(autopilot))
                }
                VehicleSpec::External(UdpEndpoint::Out(addr)) => {
                    VehicleSetup::External { fixed: Some(*addr) }
                }
                VehicleSpec::External(UdpEndpoint::In(_)) | VehicleSpec::Tlog(_) => {
                    VehicleSetup::External { fixed: None }
                }
            };
            let mut core = CoreOptions::new(gcs.clone(), vehicle, link.clone());
            core.seed = self.seed.wrapping_add(2 * index as u64);
            core.predictor = predictor;
            core.compare.clone_from(&compare);
            core.estimator = estimator.clone();
            core.compensate = self.compensate;
            core.pilot = match self.pilot {
                PilotKind::None => PilotPlan::None,
                PilotKind::Paper => PilotPlan::Live(crate::sim::Scenario::load("paper")?),
            };
            core.signing_key = signing_key.clone();
            core.unix_time_at_zero_s = unix_time_at_zero_s;
            core.client_timeout_s = self.client_timeout_s;
            core.prediction_rate_hz = self.prediction_rate_hz;
            core.link_status_rate_hz = self.link_status_rate_hz;
            core.stats_log_interval_s = self.stats_log_interval_s;
            core.allow = allow.clone();
            core.client_rate_fps = self.client_rate_fps;
            core.stale_horizon_s = self.stale_horizon_s;
            core.ground_unix_error_s = self.unix_clock_error_s;
            if index > 0 {
                // One log line per event, not one per vehicle: the first vehicle logs the
                // ground stations and its link; every vehicle's figures are in `--stats`.
                core.log_ground_stations = false;
                core.stats_log_interval_s = 0.0;
            }
            cores.push(core);
        }
        let shell = ShellOptions {
            gcs,
            vehicle: specs.iter().find_map(|s| match s {
                VehicleSpec::External(e) => Some(*e),
                _ => None,
            }),
            vehicle_log: specs.iter().find_map(|s| match s {
                VehicleSpec::Tlog(path) => Some((path.clone(), self.speed)),
                _ => None,
            }),
            stats_file: self.stats.clone(),
            ready_file: self.ready_file.clone(),
            duration_s: self.duration_s,
            rcvbuf_bytes: self.rcvbuf_bytes,
            tlog_dir: self.tlog.clone(),
            unix_time_at_zero_s,
            timed_release: link.max_round_trip_s() > 0.0
                || specs.iter().any(|s| matches!(s, VehicleSpec::Tlog(_))),
        };
        Ok((cores, shell))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn toml_config_with_unknown_key_is_refused() {
        let ok = GatewayConfig::from_toml_str(
            "[gateway]\ngcs = [\"udpin:127.0.0.1:0\"]\npilot = \"paper\"\nseed = 7\n",
            "t.toml",
        )
        .unwrap();
        assert_eq!(ok.gcs, vec!["udpin:127.0.0.1:0".to_string()]);
        assert_eq!(ok.pilot, PilotKind::Paper);
        assert_eq!(ok.seed, 7);
        assert_eq!(ok.link, "paper");
        let err = GatewayConfig::from_toml_str("[gateway]\nlnk = \"paper\"\n", "t.toml")
            .unwrap_err()
            .to_string();
        assert!(err.contains("t.toml") && err.contains("lnk"), "{err}");
    }

    /// The 50 Hz interval of every built-in vehicle `config` resolves to.
    fn altitude_intervals_s(config: &GatewayConfig) -> Vec<Option<f64>> {
        let (cores, _) = config.resolve(0.0).unwrap();
        cores
            .iter()
            .map(|core| match &core.vehicle {
                VehicleSetup::Builtin(ap) => {
                    ap.stream_interval_s(crate::autopilot::StreamKind::Altitude)
                }
                VehicleSetup::External { .. } => panic!("built-in vehicles only"),
            })
            .collect()
    }

    #[test]
    fn only_a_link_that_holds_frames_or_a_played_log_asks_for_a_timed_release() {
        let timed = |link: &str, vehicle: &str| {
            let config = GatewayConfig {
                gcs: vec!["udpin:127.0.0.1:0".to_string()],
                vehicle: vec![vehicle.to_string()],
                link: link.to_string(),
                ..GatewayConfig::default()
            };
            config.resolve(0.0).unwrap().1.timed_release
        };
        assert!(!timed("zero", "udpin:127.0.0.1:0"));
        assert!(!timed("zero", "sim:ucav-a"));
        assert!(timed("paper", "udpin:127.0.0.1:0"));
        let log = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/data/arducopter-flight-v1.tlog"
        );
        assert!(timed("zero", &format!("tlog:{log}")));
    }

    #[test]
    fn sensors_key_picks_ideal_or_realistic_for_every_builtin_vehicle() {
        let ideal = GatewayConfig::from_toml_str(
            "[gateway]\ngcs = [\"udpin:127.0.0.1:0\"]\nsensors = \"ideal\"\ncount = 2\n",
            "t.toml",
        )
        .unwrap();
        assert_eq!(ideal.sensor_override().unwrap(), Some(SensorConfig::Ideal));
        assert_eq!(altitude_intervals_s(&ideal), vec![Some(0.001); 2]);
        let realistic = GatewayConfig {
            gcs: vec!["udpin:127.0.0.1:0".to_string()],
            sensors: Some("realistic".to_string()),
            ..GatewayConfig::default()
        };
        assert_eq!(altitude_intervals_s(&realistic), vec![Some(0.02)]);
        // No key: the airframe's own table (realistic for the built-ins).
        let default = GatewayConfig {
            sensors: None,
            ..realistic.clone()
        };
        assert_eq!(default.sensor_override().unwrap(), None);
        assert_eq!(altitude_intervals_s(&default), vec![Some(0.02)]);
        let bad = GatewayConfig {
            sensors: Some("perfect".to_string()),
            ..realistic
        };
        let msg = format!("{:#}", anyhow::Error::from(bad.resolve(0.0).err().unwrap()));
        assert!(msg.contains("perfect"), "{msg}");
    }

    #[test]
    fn paper_predictor_is_refused_with_a_reason() {
        let cfg = GatewayConfig {
            predictor: Some("paper".to_string()),
            ..GatewayConfig::default()
        };
        let err = cfg.predictor_kind().unwrap_err().to_string();
        assert!(err.contains("not causal"), "{err}");
        assert!(
            GatewayConfig::default()
                .predictor_kind()
                .unwrap()
                .is_causal()
        );
    }
}
