//! Who may talk to the vehicle: the allow-list of ground-station addresses for `udpin:`
//! endpoints (`--allow CIDR`), a per-client token-bucket rate limit (`--client-rate`), a bound
//! on the client table, and the sanity gate that keeps absurd telemetry out of the predictor.

use std::collections::HashMap;
use std::net::{IpAddr, SocketAddr};

use serde::Serialize;
use ucavlink_dialect::MessageData;
use ucavlink_dialect::ucav::HEARTBEAT_DATA;

use super::GatewayError;
use super::vehicle_time::{TimeJump, VehicleTimeline};
use crate::estimate::VerticalState;

/// Learned `udpin:` clients served at most; a sender beyond it is refused (and counted) until
/// one expires, so a spoofed-port flood cannot grow the table.
pub const MAX_LEARNED_CLIENTS: usize = 64;
/// Token buckets kept at most (one per sender address); idle full ones are evicted first.
const MAX_BUCKETS: usize = 1024;

/// An address block `ADDR/PREFIX` (a bare address is a /32 or /128).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Cidr {
    network: IpAddr,
    prefix_len: u8,
}

impl Cidr {
    /// Parses `ADDR/BITS` (or a bare address, one host), IPv4 or IPv6.
    pub fn parse(spec: &str) -> Result<Self, GatewayError> {
        let fail = |why: &str| GatewayError::Config {
            file: "allow-list".to_string(),
            why: format!("{spec:?}: {why}"),
        };
        let (addr_text, prefix_text) = match spec.trim().split_once('/') {
            Some((a, p)) => (a, Some(p)),
            None => (spec.trim(), None),
        };
        let network: IpAddr = addr_text
            .parse()
            .map_err(|_| fail("not an IP address (want e.g. 192.168.1.0/24)"))?;
        let max_len = if network.is_ipv4() { 32 } else { 128 };
        let prefix_len = match prefix_text {
            None => max_len,
            Some(p) => p
                .parse::<u8>()
                .ok()
                .filter(|n| *n <= max_len)
                .ok_or_else(|| fail(&format!("prefix length must be 0..={max_len}")))?,
        };
        Ok(Self {
            network,
            prefix_len,
        })
    }

    /// Whether `ip` lies in this network.
    pub fn contains(&self, ip: IpAddr) -> bool {
        // An IPv4 peer on a dual-stack socket arrives as ::ffff:a.b.c.d.
        let ip = match ip {
            IpAddr::V6(v6) => v6.to_ipv4_mapped().map_or(ip, IpAddr::V4),
            v4 => v4,
        };
        let masked = |bits: u128, width: u32| {
            let keep = u32::from(self.prefix_len);
            if keep == 0 { 0 } else { bits >> (width - keep) }
        };
        match (self.network, ip) {
            (IpAddr::V4(n), IpAddr::V4(a)) => {
                masked(u32::from(n).into(), 32) == masked(u32::from(a).into(), 32)
            }
            (IpAddr::V6(n), IpAddr::V6(a)) => {
                masked(u128::from(n), 128) == masked(u128::from(a), 128)
            }
            _ => false,
        }
    }
}

/// What access control refused, for the statistics JSON.
#[derive(Debug, Clone, Copy, Default, Serialize, PartialEq, Eq)]
pub struct AccessReport {
    /// Datagrams from a `udpin:` sender outside the allow-list (never forwarded, never served).
    pub not_allowed_datagrams: u64,
    /// Uplink frames over a client's `--client-rate` (dropped at ingress).
    pub rate_limited_frames: u64,
    /// Datagrams from a new sender refused because the client table was full.
    pub client_table_full: u64,
    /// Telemetry samples kept from the predictor: not finite, out of range, or an absurd jump.
    pub rejected_samples: u64,
    /// Non-HEARTBEAT frames shed at the door of a nearly full link queue (both directions),
    /// keeping room for every peer's HEARTBEAT under a flood.
    pub load_shed_frames: u64,
}

/// One sender's token bucket: `rate` tokens a second, at most `burst` held.
#[derive(Debug, Clone, Copy)]
struct Bucket {
    tokens: f64,
    updated_s: f64,
}

/// The allow-list, the rate limit and their counts.
#[derive(Debug, Clone)]
pub struct AccessControl {
    allow: Vec<Cidr>,
    /// Which GCS endpoints are `udpin:` (the allow-list guards those only: a `udpout:` peer is
    /// named by the operator).
    guarded_endpoints: Vec<bool>,
    rate_fps: Option<f64>,
    burst: f64,
    buckets: HashMap<SocketAddr, Bucket>,
    /// What was refused so far, for `--stats`.
    pub report: AccessReport,
}

impl AccessControl {
    /// `allow` empty admits every address; `rate_fps` `None` is unlimited.
    pub fn new(allow: Vec<Cidr>, guarded_endpoints: Vec<bool>, rate_fps: Option<f64>) -> Self {
        let rate_fps = rate_fps.filter(|r| r.is_finite() && *r > 0.0);
        Self {
            allow,
            guarded_endpoints,
            // One second of traffic, so a ground station's start-up burst (parameter and
            // mission requests) passes.
            burst: rate_fps.map_or(0.0, |r| r.max(1.0)),
            rate_fps,
            buckets: HashMap::new(),
            report: AccessReport::default(),
        }
    }

    /// Whether a datagram from `addr` on GCS endpoint `endpoint` may enter at all.
    pub fn admit_datagram(&mut self, endpoint: usize, addr: SocketAddr) -> bool {
        let guarded = self
            .guarded_endpoints
            .get(endpoint)
            .copied()
            .unwrap_or(true);
        if !guarded || self.allow.is_empty() || self.allow.iter().any(|c| c.contains(addr.ip())) {
            return true;
        }
        self.report.not_allowed_datagrams += 1;
        false
    }

    /// Takes one frame's token from `addr`'s bucket; false (and counted) when it has none.
    pub fn admit_frame(&mut self, now_s: f64, addr: SocketAddr) -> bool {
        let Some(rate) = self.rate_fps else {
            return true;
        };
        if self.buckets.len() >= MAX_BUCKETS && !self.buckets.contains_key(&addr) {
            let burst = self.burst;
            // Buckets that have refilled carry no state worth keeping.
            self.buckets
                .retain(|_, b| b.tokens + rate * (now_s - b.updated_s) < burst);
            if self.buckets.len() >= MAX_BUCKETS {
                self.buckets.clear();
            }
        }
        let burst = self.burst;
        let bucket = self.buckets.entry(addr).or_insert(Bucket {
            tokens: burst,
            updated_s: now_s,
        });
        let elapsed_s = (now_s - bucket.updated_s).max(0.0);
        bucket.tokens = (bucket.tokens + rate * elapsed_s).min(burst);
        bucket.updated_s = now_s;
        if bucket.tokens >= 1.0 {
            bucket.tokens -= 1.0;
            true
        } else {
            self.report.rate_limited_frames += 1;
            false
        }
    }

    /// Whether a new learned client may join a table of `learned` clients.
    pub fn admit_new_client(&mut self, learned: usize) -> bool {
        if learned < MAX_LEARNED_CLIENTS {
            return true;
        }
        self.report.client_table_full += 1;
        false
    }
}

/// The share of a direction's queue only HEARTBEATs may fill (1/16), so a flood that fills
/// the queue does not starve the vehicle's or the ground stations' 1 Hz heartbeat.
pub fn sheds(queue_len: usize, queue_limit: usize, msgid: Option<u32>) -> bool {
    msgid != Some(HEARTBEAT_DATA::ID) && queue_len >= queue_limit - queue_limit / 16
}

/// Physical bounds a vehicle's vertical state stays within; beyond them a sample is a fault
/// (NaN, infinity, a unit error, a corrupted field) and is kept out of the predictor. A
/// timestamp that leaps ahead of the gateway's own clock is refused too (the learned model
/// would walk its grid across the leap), until enough samples agree it is a new time base.
#[derive(Debug, Clone, Copy)]
pub struct SampleGate {
    /// The last accepted sample: (vehicle time, state).
    last: Option<(f64, VerticalState)>,
    /// The one rule for vehicle-time jumps (docs/design.md, "Vehicle time").
    timeline: VehicleTimeline,
}

impl SampleGate {
    /// Altitude range, m MSL (deeper than the Dead Sea shore to above any air-breathing flight).
    const ALTITUDE_RANGE_M: (f64, f64) = (-1_000.0, 100_000.0);
    /// |climb| above this is no aircraft, m/s.
    const MAX_CLIMB_M_S: f64 = 1_000.0;
    /// |vertical acceleration| above this is no aircraft, m/s² (≈ 20 g).
    const MAX_ACCEL_M_S2: f64 = 200.0;
    /// Allowed altitude change beyond what MAX_CLIMB_M_S explains between two samples, m
    /// (GPS altitude steps, a barometer re-zero).
    const JUMP_SLACK_M: f64 = 100.0;

    /// A gate that has seen no sample yet.
    pub fn new() -> Self {
        Self {
            last: None,
            timeline: VehicleTimeline::default(),
        }
    }

    /// What the sample at vehicle time `time_s`, received at gateway time `now_s`, means:
    /// `None` when it must not feed the predictor, else how the vehicle's clock moved (a
    /// restart tells the predictor to start over). An accepted sample becomes the reference.
    pub fn accept(&mut self, now_s: f64, time_s: f64, state: &VerticalState) -> Option<TimeJump> {
        let finite = time_s.is_finite()
            && state.altitude_m.is_finite()
            && state.climb_m_s.is_finite()
            && state.accel_m_s2.is_finite();
        let in_range = finite
            && (Self::ALTITUDE_RANGE_M.0..=Self::ALTITUDE_RANGE_M.1).contains(&state.altitude_m)
            && state.climb_m_s.abs() <= Self::MAX_CLIMB_M_S
            && state.accel_m_s2.abs() <= Self::MAX_ACCEL_M_S2;
        if !in_range {
            return None;
        }
        let jump = self.timeline.observe(now_s, time_s);
        if !jump.accepted() {
            return None;
        }
        if let Some((t, prev)) = self.last
            && !jump.restarts()
        {
            let possible_m = Self::MAX_CLIMB_M_S * (time_s - t).abs() + Self::JUMP_SLACK_M;
            if (state.altitude_m - prev.altitude_m).abs() > possible_m {
                return None;
            }
        }
        self.last = Some((time_s, *state));
        Some(jump)
    }
}

impl Default for SampleGate {
    fn default() -> Self {
        Self::new()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gateway::vehicle_time::LEAP_CONFIRM_STAMPS;

    fn addr(text: &str) -> SocketAddr {
        text.parse().unwrap()
    }

    #[test]
    fn cidr_matches_its_block_only() {
        let lan = Cidr::parse("192.168.1.0/24").unwrap();
        assert!(lan.contains("192.168.1.77".parse().unwrap()));
        assert!(!lan.contains("192.168.2.1".parse().unwrap()));
        assert!(lan.contains("::ffff:192.168.1.5".parse().unwrap()));
        let host = Cidr::parse("127.0.0.1").unwrap();
        assert!(host.contains("127.0.0.1".parse().unwrap()));
        assert!(!host.contains("127.0.0.2".parse().unwrap()));
        assert!(
            Cidr::parse("0.0.0.0/0")
                .unwrap()
                .contains("8.8.8.8".parse().unwrap())
        );
        assert!(
            Cidr::parse("::1/128")
                .unwrap()
                .contains("::1".parse().unwrap())
        );
        for bad in ["10.0.0.0/33", "nonsense", "10.0.0.0/x", "::/129"] {
            assert!(Cidr::parse(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn allow_list_guards_udpin_endpoints_only() {
        let allow = vec![Cidr::parse("10.0.0.0/8").unwrap()];
        let mut access = AccessControl::new(allow, vec![true, false], None);
        assert!(access.admit_datagram(0, addr("10.1.2.3:5000")));
        assert!(!access.admit_datagram(0, addr("127.0.0.1:5000")));
        assert!(access.admit_datagram(1, addr("127.0.0.1:5000")));
        assert_eq!(access.report.not_allowed_datagrams, 1);
    }

    #[test]
    fn allow_list_and_rate_come_from_the_gateway_table_and_bad_blocks_are_named() {
        use crate::gateway::GatewayConfig;
        let text = "[gateway]\nvehicle = \"udpin:127.0.0.1:0\"\n\
                    allow = [\"127.0.0.1\", \"10.0.0.0/8\"]\nclient_rate_fps = 25.0\n";
        let config = GatewayConfig::from_toml_str(text, "g.toml").unwrap();
        let (cores, _) = config.resolve(0.0).unwrap();
        let core = &cores[0];
        assert_eq!(core.allow.len(), 2);
        assert!(core.allow[1].contains("10.9.8.7".parse().unwrap()));
        assert_eq!(core.client_rate_fps, Some(25.0));
        let bad = text.replace("10.0.0.0/8", "10.0.0.0/40");
        let err = GatewayConfig::from_toml_str(&bad, "g.toml")
            .unwrap()
            .resolve(0.0)
            .err()
            .unwrap();
        assert!(err.to_string().contains("10.0.0.0/40"), "{err}");
    }

    #[test]
    fn the_last_sixteenth_of_a_queue_is_kept_for_heartbeats() {
        assert!(!sheds(937, 1000, Some(33)));
        assert!(sheds(938, 1000, Some(33)));
        assert!(sheds(940, 1000, None));
        assert!(!sheds(999, 1000, Some(0)));
        // A one-frame queue is never shed (its full state is the link's own drop).
        assert!(!sheds(0, 1, Some(33)));
    }

    #[test]
    fn token_bucket_passes_the_rate_and_refuses_the_excess() {
        let mut access = AccessControl::new(Vec::new(), vec![true], Some(100.0));
        let flood = addr("127.0.0.1:9000");
        let calm = addr("127.0.0.1:9001");
        // 10 s of a 1000 frames/s flood: the burst (100) plus 100/s get through.
        let mut passed = 0u64;
        for i in 0..10_000 {
            if access.admit_frame(f64::from(i) * 1e-3, flood) {
                passed += 1;
            }
        }
        assert!((1_090..=1_101).contains(&passed), "{passed}");
        assert_eq!(access.report.rate_limited_frames, 10_000 - passed);
        // Another sender has its own bucket.
        assert!(access.admit_frame(10.0, calm));
    }

    #[test]
    fn sample_gate_rejects_non_finite_out_of_range_and_jumps() {
        let state = |h: f64, v: f64, a: f64| VerticalState {
            altitude_m: h,
            climb_m_s: v,
            accel_m_s2: a,
        };
        let mut gate = SampleGate::new();
        // (gateway time, vehicle time, state)
        assert!(gate.accept(0.0, 0.0, &state(8000.0, 10.0, 0.5)).is_some());
        assert!(gate.accept(0.1, 0.1, &state(f64::NAN, 10.0, 0.5)).is_none());
        assert!(
            gate.accept(0.1, 0.1, &state(8000.0, f64::INFINITY, 0.5))
                .is_none()
        );
        assert!(gate.accept(0.1, 0.1, &state(8000.0, 10.0, 1e6)).is_none());
        assert!(gate.accept(0.1, 0.1, &state(1e7, 10.0, 0.5)).is_none());
        // 50 km in 0.2 s: no aircraft.
        assert!(gate.accept(0.2, 0.2, &state(58_000.0, 10.0, 0.5)).is_none());
        assert!(gate.accept(0.2, 0.2, &state(8002.0, 10.0, 0.5)).is_some());
        // After a 60 s outage a large change is possible.
        assert!(
            gate.accept(60.2, 60.2, &state(20_000.0, 10.0, 0.5))
                .is_some()
        );
    }

    #[test]
    fn sample_gate_refuses_a_clock_leap_until_a_new_time_base_is_confirmed() {
        let level = VerticalState {
            altitude_m: 1000.0,
            climb_m_s: 0.0,
            accel_m_s2: 0.0,
        };
        let mut gate = SampleGate::new();
        assert!(gate.accept(0.0, 0.0, &level).is_some());
        // One corrupted timestamp a day ahead: refused, the old base goes on.
        assert!(gate.accept(0.05, 86_400.0, &level).is_none());
        assert!(gate.accept(0.1, 0.1, &level).is_some());
        // A vehicle that really moved its clock: taken once enough samples agree.
        let taken: Vec<Option<TimeJump>> = (0..25)
            .map(|i| {
                let t = 0.15 + f64::from(i) * 0.05;
                gate.accept(t, 5_000.0 + t, &level)
            })
            .collect();
        let first = LEAP_CONFIRM_STAMPS as usize - 1;
        assert_eq!(taken.iter().position(Option::is_some), Some(first));
        assert_eq!(taken[first], Some(TimeJump::NewBase));
        assert!(
            taken[first + 1..]
                .iter()
                .all(|x| *x == Some(TimeJump::Continues))
        );
    }
}
