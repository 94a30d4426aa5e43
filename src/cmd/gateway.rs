//! `ucavlink gateway`: the UDP gateway between ground stations and a vehicle (the main job).
//! Flags override the `[gateway]` table of `--config FILE`, which overrides the defaults.
use std::path::PathBuf;

use anyhow::Context;
use clap::ValueEnum;

use ucavlink::gateway::{self, GatewayConfig, PilotKind};

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum OnOff {
    On,
    Off,
}

#[derive(clap::Args, Debug, Default)]
pub struct GatewayArgs {
    /// TOML file with a [gateway] table holding the same options (flags win).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Ground-station endpoint, repeatable: udpout:HOST:PORT (send to a listening GCS) or
    /// udpin:ADDR:PORT (serve every client that sends). Default: udpout:127.0.0.1:14550 and
    /// udpin:0.0.0.0:14551.
    #[arg(long = "gcs", value_name = "ENDPOINT")]
    pub gcs: Vec<String>,
    /// The vehicle: sim:NAME (built-in UCAV, e.g. sim:ucav-a), udpout:H:P / udpin:A:P, or
    /// tlog:FILE (a captured log's vehicle frames, played at its pace × --speed; what ground
    /// stations send the vehicle is dropped and counted). Repeat sim: for several built-in
    /// vehicles (sysids 1, 2, … in order).
    #[arg(long = "vehicle", value_name = "SPEC")]
    pub vehicle: Vec<String>,
    /// Serve every --vehicle this many times: `--vehicle sim:ucav-a --count 50` is a formation
    /// of 50 built-in UCAVs, sysids 1..50, each with its own link state and predictor.
    #[arg(long, value_name = "N")]
    pub count: Option<usize>,
    /// With --vehicle tlog:FILE: play the log at its own pace times this.
    #[arg(long, value_name = "X")]
    pub speed: Option<f64>,
    /// Link profile: a built-in name (paper, zero, ...) or a TOML file.
    #[arg(long, value_name = "NAME|FILE")]
    pub link: Option<String>,
    /// Predictor for compensation (causal only; default: the best causal one).
    #[arg(long, value_name = "NAME")]
    pub predictor: Option<String>,
    /// Causal predictors run beside the shown one, comma-separated (`--compare cv,smith`):
    /// each sends its own UCAV_PREDICTION, named in its `predictor` field; none rewrites.
    #[arg(long, value_name = "A,B,...", value_delimiter = ',')]
    pub compare: Vec<String>,
    /// Estimator parameters: built-in name or TOML file.
    #[arg(long, value_name = "NAME|FILE")]
    pub estimator: Option<String>,
    /// Rewrite altitude/climb with the predicted present state (on) or forward untouched (off).
    #[arg(long, value_enum)]
    pub compensate: Option<OnOff>,
    /// A ground-side virtual pilot: `paper` flies u(t) = 3 sin(0.25t) + 3 sin(0.01t).
    #[arg(long, value_enum)]
    pub pilot: Option<PilotKind>,
    /// MAVLink 2 signing key file (32 bytes raw, or 64 hex digits).
    #[arg(long, value_name = "FILE", conflicts_with = "signing_passphrase")]
    pub signing_key: Option<PathBuf>,
    /// MAVLink 2 signing passphrase (key = SHA-256 of it, as MAVProxy does).
    #[arg(long, value_name = "TEXT")]
    pub signing_passphrase: Option<String>,
    /// Write the statistics as JSON here on exit.
    #[arg(long, value_name = "FILE")]
    pub stats: Option<PathBuf>,
    /// After binding, write the actual bound addresses of every endpoint here (JSON).
    #[arg(long, value_name = "FILE")]
    pub ready_file: Option<PathBuf>,
    /// Exit after this many seconds.
    #[arg(long, value_name = "S")]
    pub duration: Option<f64>,
    /// Seed of every random element of the link.
    #[arg(long, value_name = "N")]
    pub seed: Option<u64>,
    /// Record the session as two tlogs: DIR/ucavlink-<unix time>-ground.tlog (what the ground
    /// stations received, compensated, and sent) and DIR/ucavlink-<unix time>-vehicle.tlog (what
    /// the vehicle sent, before the emulated link).
    #[arg(long, value_name = "DIR")]
    pub tlog: Option<PathBuf>,
    /// Idle time after which a udpin: client is dropped, s.
    #[arg(long, value_name = "S")]
    pub client_timeout: Option<f64>,
    /// Admit udpin: ground stations from this address block only (ADDR or ADDR/PREFIX),
    /// repeatable; refused senders are counted in the statistics.
    #[arg(long = "allow", value_name = "CIDR")]
    pub allow: Vec<String>,
    /// Uplink frames/s one ground station may send (token bucket); the excess is counted.
    #[arg(long, value_name = "FRAMES_PER_S")]
    pub client_rate: Option<f64>,
    /// Telemetry older than this is stale: prediction holds (default: round trip + 1 s), s.
    #[arg(long, value_name = "S")]
    pub stale_horizon: Option<f64>,
    /// This host's Unix clock is synchronised (NTP, GPS) to within S seconds: behind a link
    /// the gateway does not emulate, an external vehicle's SYSTEM_TIME then measures each
    /// sample's age (default: not trusted, TIMESYNC is used).
    #[arg(long, value_name = "S")]
    pub unix_clock_error: Option<f64>,
    /// Sensors of the built-in vehicles: `ideal` (exact values at every 1 ms step) or
    /// `realistic` (the default noise); without it each airframe's `[sensors]` table.
    #[arg(long, value_name = "MODE", value_parser = ["ideal", "realistic"])]
    pub sensors: Option<String>,
    /// Log debug detail (each refused frame, each send failure).
    #[arg(long, short)]
    pub verbose: bool,
}

impl GatewayArgs {
    /// The configuration these flags describe: defaults, then `--config`, then the flags.
    pub fn to_config(&self) -> anyhow::Result<GatewayConfig> {
        let mut c = match &self.config {
            Some(path) => GatewayConfig::load(path)?,
            None => GatewayConfig::default(),
        };
        if !self.gcs.is_empty() {
            c.gcs = self.gcs.clone();
        }
        let set = |dst: &mut String, src: &Option<String>| {
            if let Some(v) = src {
                dst.clone_from(v);
            }
        };
        if !self.vehicle.is_empty() {
            c.vehicle = self.vehicle.clone();
        }
        if let Some(n) = self.count {
            c.count = n;
        }
        if let Some(x) = self.speed {
            c.speed = x;
        }
        set(&mut c.link, &self.link);
        if self.predictor.is_some() {
            c.predictor.clone_from(&self.predictor);
        }
        if !self.compare.is_empty() {
            c.compare = self.compare.clone();
        }
        if self.estimator.is_some() {
            c.estimator.clone_from(&self.estimator);
        }
        if let Some(v) = self.compensate {
            c.compensate = v == OnOff::On;
        }
        if let Some(p) = self.pilot {
            c.pilot = p;
        }
        if self.signing_key.is_some() || self.signing_passphrase.is_some() {
            c.signing_key.clone_from(&self.signing_key);
            c.signing_passphrase.clone_from(&self.signing_passphrase);
        }
        for (dst, src) in [
            (&mut c.stats, &self.stats),
            (&mut c.ready_file, &self.ready_file),
            (&mut c.tlog, &self.tlog),
        ] {
            if src.is_some() {
                dst.clone_from(src);
            }
        }
        if self.duration.is_some() {
            c.duration_s = self.duration;
        }
        if let Some(s) = self.seed {
            c.seed = s;
        }
        if !self.allow.is_empty() {
            c.allow = self.allow.clone();
        }
        if self.client_rate.is_some() {
            c.client_rate_fps = self.client_rate;
        }
        if self.stale_horizon.is_some() {
            c.stale_horizon_s = self.stale_horizon;
        }
        if self.unix_clock_error.is_some() {
            c.unix_clock_error_s = self.unix_clock_error;
        }
        if self.sensors.is_some() {
            c.sensors.clone_from(&self.sensors);
        }
        if let Some(t) = self.client_timeout {
            c.client_timeout_s = t;
        }
        Ok(c)
    }
}

pub fn run(args: GatewayArgs) -> anyhow::Result<()> {
    let level = if args.verbose {
        tracing::Level::DEBUG
    } else {
        tracing::Level::INFO
    };
    let _ = tracing_subscriber::fmt()
        .with_max_level(level)
        .with_writer(std::io::stderr)
        .try_init();
    let config = args.to_config()?;
    let report = gateway::run(&config).context("ucavlink gateway")?;
    if let Some(e) = &report.shown_error {
        tracing::info!(
            compensated_altitude_rms_m = format_args!("{:.3}", e.compensated_altitude_rms_m),
            delayed_altitude_rms_m = format_args!("{:.3}", e.delayed_altitude_rms_m),
            compensated_climb_rms_m_s = format_args!("{:.3}", e.compensated_climb_rms_m_s),
            delayed_climb_rms_m_s = format_args!("{:.3}", e.delayed_climb_rms_m_s),
            "shown altitude/climb error against the built-in vehicle's truth"
        );
    }
    Ok(())
}

#[cfg(test)]
mod sensors_flag_tests {
    use super::*;
    use clap::Parser as _;

    #[derive(clap::Parser)]
    struct Cli {
        #[command(flatten)]
        args: GatewayArgs,
    }

    fn sensors(flags: &[&str]) -> Result<Option<String>, clap::Error> {
        let cli = Cli::try_parse_from(std::iter::once("gateway").chain(flags.iter().copied()))?;
        Ok(cli.args.to_config().expect("no config file").sensors)
    }

    #[test]
    fn sensors_flag_takes_ideal_or_realistic_only() {
        assert_eq!(sensors(&[]).unwrap(), None);
        assert_eq!(
            sensors(&["--sensors", "ideal"]).unwrap().as_deref(),
            Some("ideal")
        );
        assert_eq!(
            sensors(&["--sensors", "realistic"]).unwrap().as_deref(),
            Some("realistic")
        );
        let err = sensors(&["--sensors", "perfect"]).unwrap_err().to_string();
        assert!(err.contains("perfect"), "{err}");
    }
}

#[cfg(test)]
mod compare_flag_tests {
    use super::*;
    use clap::Parser as _;
    use ucavlink::gateway::{GatewayCore, GatewayError};
    use ucavlink::proto::{self, FrameView, ucav};

    #[derive(clap::Parser)]
    struct Cli {
        #[command(flatten)]
        args: GatewayArgs,
    }

    fn config(flags: &[&str]) -> GatewayConfig {
        let cli = Cli::try_parse_from(
            ["gateway", "--gcs", "udpout:127.0.0.1:9"]
                .into_iter()
                .chain(flags.iter().copied()),
        )
        .expect("flags parse");
        cli.args.to_config().expect("no config file")
    }

    /// The predictor field of every UCAV_PREDICTION of the first `until_s` seconds of the
    /// gateway these flags make, on a virtual clock.
    fn predictors_reported(flags: &[&str], until_s: f64) -> Vec<ucav::UcavPredictor> {
        let (mut cores, _) = config(flags).resolve(0.0).expect("config resolves");
        let mut core = GatewayCore::new(cores.remove(0)).expect("core");
        let mut named = Vec::new();
        while let Some(t) = core.next_deadline_s().filter(|&t| t <= until_s) {
            core.handle_timeout(t);
            while let Some(transmit) = core.poll_transmit() {
                let Ok(frame) = FrameView::new(&transmit.bytes) else {
                    continue;
                };
                if let Some(ucav::MavMessage::UCAV_PREDICTION(p)) = proto::decode(&frame) {
                    named.push(p.predictor);
                }
            }
        }
        named
    }

    #[test]
    fn each_compared_predictor_reports_under_its_own_name() {
        use ucav::UcavPredictor::*;
        let named = predictors_reported(&["--compare", "cv,adaptive-smith", "--link", "zero"], 3.0);
        assert!(named.len() >= 30, "{} predictions", named.len());
        // Every round: the shown (default) predictor, then the compared ones in order.
        for round in named.chunks(3) {
            assert_eq!(
                round,
                [
                    UCAV_PREDICTOR_LEARNED,
                    UCAV_PREDICTOR_CV,
                    UCAV_PREDICTOR_ADAPTIVE_SMITH
                ]
            );
        }
        // Without --compare only the shown one reports.
        let alone = predictors_reported(&["--predictor", "smith", "--link", "zero"], 3.0);
        assert!(!alone.is_empty() && alone.iter().all(|p| *p == UCAV_PREDICTOR_SMITH));
    }

    #[test]
    fn bad_compare_names_are_refused_clearly() {
        let err = |flags: &[&str]| config(flags).compare_kinds().unwrap_err();
        let unknown = err(&["--compare", "cv,kalman"]);
        assert!(matches!(&unknown, GatewayError::UnknownPredictor(n) if n == "kalman"));
        // The message lists what would be accepted.
        assert!(unknown.to_string().contains("adaptive-smith"), "{unknown}");
        assert!(matches!(
            err(&["--compare", "paper"]),
            GatewayError::NonCausalPredictor(_)
        ));
        let twice = err(&["--compare", "cv,ca,cv"]);
        assert!(twice.to_string().contains("twice"), "{twice}");
        let shown = err(&["--predictor", "cv", "--compare", "cv"]);
        assert!(shown.to_string().contains("shown"), "{shown}");
        assert_eq!(
            config(&["--compare", "CV,smith"]).compare_kinds().unwrap(),
            [
                ucavlink::estimate::PredictorKind::Cv,
                ucavlink::estimate::PredictorKind::Smith
            ]
        );
    }
}
