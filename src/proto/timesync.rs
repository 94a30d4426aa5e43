//! The vehicle's clock and the link's delays when nobody announces them: [`LinkClock`] sends
//! TIMESYNC requests, reads the replies, SYSTEM_TIME and every vehicle timestamp on the
//! downlink, and estimates the clock offset and one-way delays with an error bound
//! (docs/design.md, "Vehicle time").

use std::collections::VecDeque;

use ucavlink_dialect::ucav::{MavMessage, TIMESYNC_DATA};

use super::imu::{SampleClock, unix_minus_boot_s, usec_to_boot_s};
use crate::gateway::vehicle_time::VehicleTimeline;

/// How an estimate was made, in order of preference.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum ClockMethod {
    /// The vehicle's Unix time (SYSTEM_TIME) against a trusted ground Unix clock: every
    /// sample's age is measured directly.
    SystemTime,
    /// TIMESYNC round trips: the offset from the fastest exchange in the window, the unknown
    /// asymmetry of its two legs bounded by ±RTT/2.
    Timesync,
    /// The minimum over a window of (arrival − vehicle time): the offset absorbs the link's
    /// minimum downlink delay, so delays read low by exactly that minimum.
    MinFilter,
}

/// The vehicle clock and the link's delays as last estimated.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ClockEstimate {
    /// How the estimate was made.
    pub method: ClockMethod,
    /// Vehicle boot clock − ground clock, s (for MinFilter: the true value − the minimum delay).
    pub vehicle_minus_ground_s: f64,
    /// The newest vehicle sample's age on arrival, s (for MinFilter: its delay above the
    /// minimum).
    pub downlink_delay_s: f64,
    /// The newest TIMESYNC request's time to the vehicle, s, when exchanges were made.
    pub uplink_delay_s: Option<f64>,
    /// Bound on the error of the three figures above, s. MinFilter's one-sided bias (the
    /// unknown minimum delay, ≥ 0) comes on top of it: see [`ClockEstimate::downlink_delay_range_s`].
    pub error_bound_s: f64,
}

impl ClockEstimate {
    /// The interval the newest sample's true downlink delay lies in, s.
    pub fn downlink_delay_range_s(&self) -> (f64, f64) {
        let low = (self.downlink_delay_s - self.error_bound_s).max(0.0);
        match self.method {
            ClockMethod::MinFilter => (low, f64::INFINITY),
            _ => (low, self.downlink_delay_s + self.error_bound_s),
        }
    }
}

/// Settings of [`LinkClock`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LinkClockConfig {
    /// The vehicle TIMESYNC requests are addressed to (0: broadcast).
    pub vehicle_sysid: u8,
    /// Interval between TIMESYNC requests, s.
    pub request_period_s: f64,
    /// Exchanges the fastest one is chosen from.
    pub timesync_window: usize,
    /// Span of the minimum filter over vehicle timestamps, s.
    pub min_filter_window_s: f64,
    /// How far ground and vehicle Unix clocks may disagree, s; None: the ground's Unix clock is
    /// not trusted and SYSTEM_TIME gives no delays.
    pub unix_clock_error_s: Option<f64>,
    /// The largest relative rate error of the vehicle clock allowed for in the bound.
    pub max_drift: f64,
}

impl Default for LinkClockConfig {
    fn default() -> Self {
        Self {
            vehicle_sysid: 0,
            request_period_s: 1.0,
            timesync_window: 10,
            min_filter_window_s: 10.0,
            unix_clock_error_s: None,
            max_drift: 100e-6,
        }
    }
}

/// Outstanding requests remembered to match replies (older ones are taken as lost).
const MAX_OUTSTANDING: usize = 16;

/// One TIMESYNC round trip, ground clock (s) at both ends and the vehicle clock in between.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Exchange {
    sent_s: f64,
    received_s: f64,
    vehicle_s: f64,
}

impl Exchange {
    fn round_trip_s(&self) -> f64 {
        self.received_s - self.sent_s
    }
}

/// A vehicle timestamp as it arrived: ground arrival, vehicle time, the stamp's resolution.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Stamp {
    arrival_s: f64,
    vehicle_s: f64,
    resolution_s: f64,
}

/// Sans-IO estimator of the vehicle clock and the link delays: polled for TIMESYNC requests,
/// fed every downlink message with the ground's monotonic and Unix times.
#[derive(Clone, Debug)]
pub struct LinkClock {
    config: LinkClockConfig,
    next_request_s: Option<f64>,
    outstanding: VecDeque<i64>,
    exchanges: VecDeque<Exchange>,
    /// (arrival, arrival − vehicle time − max_drift · arrival), increasing values: the front
    /// is the stamp that bounds the offset from below most tightly (see `stamps_lower_s`).
    min_window: VecDeque<(f64, f64)>,
    unix_minus_boot_s: Option<f64>,
    /// Ground Unix − ground monotonic at the last message, s.
    ground_unix_minus_now_s: Option<f64>,
    /// When SYSTEM_TIME last set `unix_minus_boot_s`, ground clock.
    system_time_at_s: Option<f64>,
    newest: Option<Stamp>,
    timeline: VehicleTimeline,
    last_now_s: f64,
}

impl LinkClock {
    /// A clock estimator with `config` that has seen nothing yet.
    pub fn new(config: LinkClockConfig) -> Self {
        Self {
            config,
            next_request_s: None,
            outstanding: VecDeque::new(),
            exchanges: VecDeque::new(),
            min_window: VecDeque::new(),
            unix_minus_boot_s: None,
            ground_unix_minus_now_s: None,
            system_time_at_s: None,
            newest: None,
            timeline: VehicleTimeline::default(),
            last_now_s: 0.0,
        }
    }

    /// A TIMESYNC request (tc1 = 0, ts1 = ground time in ns) when one is due.
    pub fn poll_request(&mut self, ground_now_s: f64) -> Option<MavMessage> {
        if self.next_request_s.is_some_and(|t| ground_now_s < t) || !ground_now_s.is_finite() {
            return None;
        }
        self.next_request_s = Some(ground_now_s + self.config.request_period_s);
        let ts1 = (ground_now_s * 1e9).round() as i64;
        if self.outstanding.len() == MAX_OUTSTANDING {
            self.outstanding.pop_front();
        }
        self.outstanding.push_back(ts1);
        Some(MavMessage::TIMESYNC(TIMESYNC_DATA {
            tc1: 0,
            ts1,
            target_system: self.config.vehicle_sysid,
            target_component: 0,
        }))
    }

    /// When the next request is due (ground clock), for the caller's timer.
    pub fn poll_timeout(&self) -> Option<f64> {
        self.next_request_s
    }

    /// Feeds one downlink message as it arrived at `ground_now_s` (monotonic) and
    /// `ground_unix_s` (the ground's Unix clock at the same instant).
    pub fn on_message(&mut self, ground_now_s: f64, ground_unix_s: f64, msg: &MavMessage) {
        if !ground_now_s.is_finite() {
            return;
        }
        self.last_now_s = ground_now_s;
        if ground_unix_s.is_finite() {
            self.ground_unix_minus_now_s = Some(ground_unix_s - ground_now_s);
        }
        let Some((vehicle_s, resolution_s)) = self.vehicle_time(msg) else {
            return;
        };
        // The one rule for a jumping vehicle clock (docs/design.md, "Vehicle time"): a leapt
        // stamp is refused, a reboot or a new time base drops what the old clock measured.
        let jump = self.timeline.observe(ground_now_s, vehicle_s);
        if !jump.accepted() {
            return;
        }
        if jump.restarts() {
            self.reset_vehicle_clock();
        }
        if let MavMessage::SYSTEM_TIME(d) = msg
            && let Some(offset_s) = unix_minus_boot_s(d)
        {
            self.unix_minus_boot_s = Some(offset_s);
            self.system_time_at_s = Some(ground_now_s);
        }
        let stamp = Stamp {
            arrival_s: ground_now_s,
            vehicle_s,
            resolution_s,
        };
        if self.newest.is_none_or(|n| vehicle_s >= n.vehicle_s) {
            self.newest = Some(stamp);
        }
        // Keyed so that the drift allowance since arrival ages every stamp alike.
        let key_s = ground_now_s - vehicle_s - self.config.max_drift * ground_now_s;
        self.push_min(ground_now_s, key_s);
        if let MavMessage::TIMESYNC(d) = msg {
            self.on_reply(ground_now_s, d);
        }
    }

    /// The vehicle boot time a message carries and its resolution, s.
    fn vehicle_time(&self, msg: &MavMessage) -> Option<(f64, f64)> {
        let ms = |t: u32| Some((f64::from(t) * 1e-3, 1e-3));
        let usec = |t: u64| match usec_to_boot_s(t, self.unix_minus_boot_s) {
            (t_s, SampleClock::Boot) => Some((t_s, 1e-6)),
            (_, SampleClock::Unix) => None,
        };
        match msg {
            MavMessage::ATTITUDE(d) => ms(d.time_boot_ms),
            MavMessage::ATTITUDE_QUATERNION(d) => ms(d.time_boot_ms),
            MavMessage::GLOBAL_POSITION_INT(d) => ms(d.time_boot_ms),
            MavMessage::LOCAL_POSITION_NED(d) => ms(d.time_boot_ms),
            MavMessage::SCALED_IMU(d) => ms(d.time_boot_ms),
            MavMessage::SCALED_IMU2(d) => ms(d.time_boot_ms),
            MavMessage::SCALED_IMU3(d) => ms(d.time_boot_ms),
            MavMessage::SCALED_PRESSURE(d) => ms(d.time_boot_ms),
            MavMessage::SYSTEM_TIME(d) => ms(d.time_boot_ms),
            MavMessage::HIGHRES_IMU(d) => usec(d.time_usec),
            MavMessage::RAW_IMU(d) => usec(d.time_usec),
            MavMessage::ALTITUDE(d) => usec(d.time_usec),
            MavMessage::UCAV_STATE(d) => usec(d.time_usec),
            // A reply stamps tc1; a request of the vehicle's own stamps ts1.
            MavMessage::TIMESYNC(d) => {
                let ns = if d.tc1 != 0 { d.tc1 } else { d.ts1 };
                (ns > 0).then_some((ns as f64 * 1e-9, 1e-9))
            }
            _ => None,
        }
    }

    fn on_reply(&mut self, ground_now_s: f64, d: &TIMESYNC_DATA) {
        // Replies to other ground stations' requests carry their ts1, not ours.
        let Some(at) = self.outstanding.iter().position(|&ts1| ts1 == d.ts1) else {
            return;
        };
        if d.tc1 == 0 {
            return;
        }
        self.outstanding.remove(at);
        let exchange = Exchange {
            sent_s: d.ts1 as f64 * 1e-9,
            received_s: ground_now_s,
            vehicle_s: d.tc1 as f64 * 1e-9,
        };
        if exchange.round_trip_s() < 0.0 {
            return;
        }
        if self.exchanges.len() >= self.config.timesync_window.max(1) {
            self.exchanges.pop_front();
        }
        self.exchanges.push_back(exchange);
    }

    fn push_min(&mut self, arrival_s: f64, value_s: f64) {
        while self.min_window.back().is_some_and(|&(_, v)| v >= value_s) {
            self.min_window.pop_back();
        }
        self.min_window.push_back((arrival_s, value_s));
        let oldest_s = arrival_s - self.config.min_filter_window_s;
        while self.min_window.front().is_some_and(|&(t, _)| t < oldest_s) {
            self.min_window.pop_front();
        }
    }

    /// The vehicle rebooted (or took a new time base): what its old clock measured goes.
    fn reset_vehicle_clock(&mut self) {
        self.exchanges.clear();
        self.min_window.clear();
        self.unix_minus_boot_s = None;
        self.system_time_at_s = None;
        self.newest = None;
    }

    /// The offset and its error bound by each method, in order of preference.
    fn offset(&self) -> Option<(ClockMethod, f64, f64)> {
        let drift = self.config.max_drift;
        if let (Some(err_s), Some(umb), Some(gumn), Some(at_s)) = (
            self.config.unix_clock_error_s,
            self.unix_minus_boot_s,
            self.ground_unix_minus_now_s,
            self.system_time_at_s,
        ) {
            // time_boot_ms is whole milliseconds; the boot clock drifts from Unix time after.
            let bound_s = err_s + 1e-3 + drift * (self.last_now_s - at_s);
            return Some((ClockMethod::SystemTime, gumn - umb, bound_s));
        }
        let lower_from_stamps_s = self.stamps_lower_s();
        if let Some((lower_s, upper_s)) = self.exchange_bounds_s() {
            // Every downlink stamp bounds the offset from below too (nothing arrives before it
            // is sent): the fastest one in the window narrows a link whose two legs differ
            // (docs/design.md, "Vehicle time").
            let lower_s = lower_from_stamps_s.map_or(lower_s, |l| l.max(lower_s));
            if lower_s <= upper_s {
                let bound_s = 0.5 * (upper_s - lower_s);
                return Some((ClockMethod::Timesync, 0.5 * (lower_s + upper_s), bound_s));
            }
            // Bounds that cross: a clock drifting faster than allowed. The fastest exchange
            // alone, with its own ±RTT/2.
            let best = self
                .exchanges
                .iter()
                .min_by(|a, b| a.round_trip_s().total_cmp(&b.round_trip_s()))?;
            let offset_s = best.vehicle_s - 0.5 * (best.sent_s + best.received_s);
            let bound_s = 0.5 * best.round_trip_s() + drift * (self.last_now_s - best.sent_s);
            return Some((ClockMethod::Timesync, offset_s, bound_s));
        }
        // Stamps from up to a window ago, each aged by up to the drift allowance, and the
        // clock's own drift since: the one-sided bias (the unseen minimum delay) comes on top.
        let bound_s = 2.0 * drift * self.config.min_filter_window_s;
        Some((ClockMethod::MinFilter, lower_from_stamps_s?, bound_s))
    }

    /// The tightest lower bound on the offset now that the window's downlink stamps give: each
    /// says offset ≥ vehicle − arrival, less the drift allowance since it arrived.
    fn stamps_lower_s(&self) -> Option<f64> {
        let &(_, key_s) = self.min_window.front()?;
        Some(-key_s - self.config.max_drift * self.last_now_s)
    }

    /// The offset lies in [tc1 − received, tc1 − sent] of every exchange, widened by the
    /// drift allowance since: the intersection over the window, (lower, upper).
    fn exchange_bounds_s(&self) -> Option<(f64, f64)> {
        let drift = self.config.max_drift;
        let now_s = self.last_now_s;
        let mut bounds: Option<(f64, f64)> = None;
        for e in &self.exchanges {
            let lower_s = e.vehicle_s - e.received_s - drift * (now_s - e.received_s).max(0.0);
            let upper_s = e.vehicle_s - e.sent_s + drift * (now_s - e.sent_s).max(0.0);
            bounds = Some(match bounds {
                None => (lower_s, upper_s),
                Some((l, u)) => (l.max(lower_s), u.min(upper_s)),
            });
        }
        bounds
    }

    /// The current estimate, once some method has data.
    pub fn estimate(&self) -> Option<ClockEstimate> {
        let (method, offset_s, bound_s) = self.offset()?;
        let newest = self.newest?;
        let downlink_delay_s = newest.arrival_s - (newest.vehicle_s - offset_s);
        let uplink_delay_s = self
            .exchanges
            .back()
            .map(|e| (e.vehicle_s - offset_s) - e.sent_s);
        Some(ClockEstimate {
            method,
            vehicle_minus_ground_s: offset_s,
            downlink_delay_s,
            uplink_delay_s,
            error_bound_s: bound_s + newest.resolution_s,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::cmp::Reverse;
    use std::collections::BinaryHeap;
    use ucavlink_dialect::ucav::{SYSTEM_TIME_DATA, UCAV_STATE_DATA};

    const UNIX_AT_GROUND_ZERO_S: f64 = 1_766_100_000.0;

    /// A vehicle behind an asymmetric jittery link, on a clock with an offset and a drift.
    struct Sim {
        offset_s: f64,
        drift: f64,
        uplink_s: f64,
        downlink_s: f64,
        jitter_s: f64,
        rng: u64,
        /// Downlink messages in flight: (arrival ns, seq) → (message, true delay).
        queue: BinaryHeap<Reverse<(i64, u64)>>,
        in_flight: Vec<Option<(MavMessage, f64)>>,
        answers_timesync: bool,
        sends_system_time: bool,
        vehicle_unix_error_s: f64,
    }

    impl Sim {
        fn new() -> Self {
            Sim {
                offset_s: 1234.5,
                drift: 50e-6,
                uplink_s: 0.030,
                downlink_s: 0.120,
                jitter_s: 0.020,
                rng: 0x9E37_79B9_7F4A_7C15,
                queue: BinaryHeap::new(),
                in_flight: Vec::new(),
                answers_timesync: true,
                sends_system_time: false,
                vehicle_unix_error_s: 0.002,
            }
        }

        /// Vehicle boot clock at ground time `g`.
        fn vehicle_s(&self, g: f64) -> f64 {
            self.offset_s + g * (1.0 + self.drift)
        }

        fn jitter(&mut self) -> f64 {
            self.rng ^= self.rng << 13;
            self.rng ^= self.rng >> 7;
            self.rng ^= self.rng << 17;
            (self.rng >> 11) as f64 / (1u64 << 53) as f64 * self.jitter_s
        }

        fn send_down(&mut self, g: f64, msg: MavMessage) {
            let delay_s = self.downlink_s + self.jitter();
            let seq = self.in_flight.len() as u64;
            self.in_flight.push(Some((msg, delay_s)));
            let arrival_ns = ((g + delay_s) * 1e9).round() as i64;
            self.queue.push(Reverse((arrival_ns, seq)));
        }

        /// The vehicle's side at ground time `g` (1 ms steps): a request from the ground, and
        /// its own telemetry.
        fn vehicle_step(&mut self, step_ms: u64, request: Option<MavMessage>) {
            let g = step_ms as f64 * 1e-3;
            if let Some(MavMessage::TIMESYNC(req)) = request
                && self.answers_timesync
            {
                let at_vehicle_g = g + self.uplink_s + self.jitter();
                let reply = MavMessage::TIMESYNC(TIMESYNC_DATA {
                    tc1: (self.vehicle_s(at_vehicle_g) * 1e9) as i64,
                    ts1: req.ts1,
                    ..Default::default()
                });
                // Sent from the vehicle when the request reached it.
                self.send_down(at_vehicle_g, reply);
            }
            if step_ms.is_multiple_of(20) {
                let state = MavMessage::UCAV_STATE(UCAV_STATE_DATA {
                    time_usec: (self.vehicle_s(g) * 1e6) as u64,
                    ..Default::default()
                });
                self.send_down(g, state);
            }
            // Off the 20 ms telemetry grid: its ms-floored stamp never ties a UCAV_STATE's.
            if self.sends_system_time && step_ms % 1000 == 510 {
                let unix_s = UNIX_AT_GROUND_ZERO_S + g + self.vehicle_unix_error_s;
                let st = MavMessage::SYSTEM_TIME(SYSTEM_TIME_DATA {
                    time_unix_usec: (unix_s * 1e6) as u64,
                    time_boot_ms: (self.vehicle_s(g) * 1e3) as u32,
                });
                self.send_down(g, st);
            }
        }

        /// Messages arriving by ground time `g`, with their true delays.
        fn arrivals(&mut self, g: f64) -> Vec<(f64, MavMessage, f64)> {
            let mut out = Vec::new();
            while let Some(&Reverse((ns, seq))) = self.queue.peek() {
                let arrival_s = ns as f64 * 1e-9;
                if arrival_s > g {
                    break;
                }
                self.queue.pop();
                if let Some((msg, delay_s)) = self.in_flight[seq as usize].take() {
                    out.push((arrival_s, msg, delay_s));
                }
            }
            out
        }
    }

    /// What `run` checks after an arrival: the estimate, at which ground time, the true delay
    /// of the newest sample (by vehicle time) and of the message just arrived.
    struct Arrival<'a> {
        sim: &'a Sim,
        g: f64,
        estimate: ClockEstimate,
        newest_delay_s: f64,
        delay_s: f64,
    }

    /// Runs `seconds` of link, checking after every arrival; returns the last estimate.
    fn run(
        sim: &mut Sim,
        clock: &mut LinkClock,
        seconds: u64,
        trusted_unix: bool,
        mut check: impl FnMut(Arrival),
    ) -> Option<ClockEstimate> {
        let mut newest_vehicle_s = f64::MIN;
        let mut newest_delay_s = 0.0;
        for step in 0..seconds * 1000 {
            let g = step as f64 * 1e-3;
            let request = clock.poll_request(g);
            sim.vehicle_step(step, request);
            for (arrival_s, msg, delay_s) in sim.arrivals(g) {
                let unix_s = if trusted_unix {
                    UNIX_AT_GROUND_ZERO_S + arrival_s
                } else {
                    f64::NAN
                };
                clock.on_message(arrival_s, unix_s, &msg);
                let vehicle_s = sim.vehicle_s(arrival_s - delay_s);
                if vehicle_s >= newest_vehicle_s {
                    (newest_vehicle_s, newest_delay_s) = (vehicle_s, delay_s);
                }
                if let Some(estimate) = clock.estimate() {
                    check(Arrival {
                        sim,
                        g: arrival_s,
                        estimate,
                        newest_delay_s,
                        delay_s,
                    });
                }
            }
        }
        clock.estimate()
    }

    fn offset_error_s(sim: &Sim, g: f64, e: &ClockEstimate) -> f64 {
        e.vehicle_minus_ground_s - (sim.vehicle_s(g) - g)
    }

    /// The offset and the newest sample's delay are both within the reported bound.
    fn assert_within_bound(a: &Arrival) {
        let (e, bound) = (&a.estimate, a.estimate.error_bound_s);
        let offset_error = offset_error_s(a.sim, a.g, e);
        assert!(
            offset_error.abs() <= bound,
            "offset {offset_error} > {bound}"
        );
        let delay_error = e.downlink_delay_s - a.newest_delay_s;
        assert!(delay_error.abs() <= bound, "delay {delay_error} > {bound}");
    }

    #[test]
    fn requests_at_one_hertz() {
        let mut clock = LinkClock::new(LinkClockConfig {
            vehicle_sysid: 7,
            ..LinkClockConfig::default()
        });
        let Some(MavMessage::TIMESYNC(req)) = clock.poll_request(2.5) else {
            panic!("the first poll sends");
        };
        assert_eq!((req.tc1, req.ts1, req.target_system), (0, 2_500_000_000, 7));
        assert_eq!(clock.poll_request(3.2), None);
        assert_eq!(clock.poll_timeout(), Some(3.5));
        assert!(clock.poll_request(3.5).is_some());
        assert_eq!(clock.estimate(), None, "nothing heard yet");
    }

    #[test]
    fn timesync_error_stays_within_its_bound() {
        let mut sim = Sim::new();
        let mut clock = LinkClock::new(LinkClockConfig::default());
        let mut checked = 0;
        let last = run(&mut sim, &mut clock, 30, false, |a| {
            let e = &a.estimate;
            if e.method != ClockMethod::Timesync {
                return;
            }
            checked += 1;
            assert_within_bound(&a);
            let (low, high) = e.downlink_delay_range_s();
            assert!(low <= a.newest_delay_s && a.newest_delay_s <= high);
            let up = e.uplink_delay_s.expect("exchanges made");
            let bound = e.error_bound_s + a.sim.jitter_s;
            assert!((up - a.sim.uplink_s).abs() <= bound, "{up}");
        })
        .unwrap();
        assert!(checked > 1000, "{checked} checks");
        assert_eq!(last.method, ClockMethod::Timesync);
        // Half the fastest round trip: ≥ (30 + 120) / 2 ms, and close to it after 30 tries.
        assert!(last.error_bound_s >= 0.075 && last.error_bound_s < 0.085);
        // The 30/120 asymmetry biases the offset by (30 − 120)/2 ms, within the bound.
        let bias = offset_error_s(&sim, 30.0, &last);
        assert!((bias + 0.045).abs() < 0.01, "{bias}");
    }

    #[test]
    fn min_filter_bias_is_the_minimum_delay() {
        let mut sim = Sim::new();
        sim.answers_timesync = false;
        let mut clock = LinkClock::new(LinkClockConfig::default());
        let window_s = LinkClockConfig::default().min_filter_window_s;
        let mut delays: VecDeque<(f64, f64)> = VecDeque::new();
        let mut checked = 0;
        run(&mut sim, &mut clock, 25, false, |a| {
            let e = a.estimate;
            assert_eq!(e.method, ClockMethod::MinFilter);
            assert_eq!(e.uplink_delay_s, None);
            delays.push_back((a.g, a.delay_s));
            while delays.front().is_some_and(|&(t, _)| t < a.g - window_s) {
                delays.pop_front();
            }
            let min_delay_s = delays.iter().map(|d| d.1).fold(f64::MAX, f64::min);
            let bias = offset_error_s(a.sim, a.g, &e);
            assert!(
                (bias + min_delay_s).abs() <= e.error_bound_s,
                "bias {bias} vs minimum delay {min_delay_s}"
            );
            // Delays read low by that minimum: the true delay is inside the range.
            let (low, high) = e.downlink_delay_range_s();
            assert!(low <= a.newest_delay_s - min_delay_s + 1e-9 && high == f64::INFINITY);
            checked += 1;
        });
        assert!(checked > 1000);
    }

    #[test]
    fn system_time_is_preferred_when_the_ground_clock_is_trusted() {
        let mut sim = Sim::new();
        sim.sends_system_time = true;
        let mut trusted = LinkClock::new(LinkClockConfig {
            unix_clock_error_s: Some(0.005),
            ..LinkClockConfig::default()
        });
        let mut checked = 0;
        let last = run(&mut sim, &mut trusted, 20, true, |a| {
            if a.estimate.method == ClockMethod::SystemTime {
                checked += 1;
                assert_within_bound(&a);
            }
        })
        .unwrap();
        assert!(checked > 500);
        assert_eq!(last.method, ClockMethod::SystemTime);
        assert!(
            last.error_bound_s < 0.01,
            "far tighter than TIMESYNC's RTT/2"
        );
        // Not trusted: the same flight falls back to TIMESYNC.
        let mut sim = Sim::new();
        sim.sends_system_time = true;
        let mut untrusted = LinkClock::new(LinkClockConfig::default());
        let last = run(&mut sim, &mut untrusted, 5, true, |_| {}).unwrap();
        assert_eq!(last.method, ClockMethod::Timesync);
    }

    #[test]
    fn replies_to_other_requests_are_not_exchanges() {
        let mut clock = LinkClock::new(LinkClockConfig::default());
        clock.poll_request(1.0);
        let reply = |ts1| {
            MavMessage::TIMESYNC(TIMESYNC_DATA {
                tc1: 5_000_000_000,
                ts1,
                ..Default::default()
            })
        };
        clock.on_message(1.2, f64::NAN, &reply(999));
        let e = clock.estimate().unwrap();
        assert_eq!(e.method, ClockMethod::MinFilter, "only a timestamp");
        let ours = reply(1_000_000_000);
        clock.on_message(1.2, f64::NAN, &ours);
        let e = clock.estimate().unwrap();
        assert_eq!(e.method, ClockMethod::Timesync);
        // The middle of [5 − 1.2, 5 − 1.0], widened by 0.2 s of drift allowance.
        assert!((e.vehicle_minus_ground_s - (5.0 - 1.1)).abs() < 1e-4);
        assert!(
            (e.error_bound_s - 0.1).abs() < 1e-4,
            "RTT / 2 and a little drift"
        );
        // The same reply twice is one exchange.
        clock.on_message(1.3, f64::NAN, &ours);
        assert!((clock.estimate().unwrap().vehicle_minus_ground_s - 3.9).abs() < 1e-4);
    }

    #[test]
    fn a_lone_leapt_stamp_is_refused() {
        let mut clock = LinkClock::new(LinkClockConfig::default());
        let state = |vehicle_s: f64| {
            MavMessage::UCAV_STATE(UCAV_STATE_DATA {
                time_usec: (vehicle_s * 1e6) as u64,
                ..Default::default()
            })
        };
        clock.on_message(1.0, f64::NAN, &state(100.0));
        clock.on_message(1.02, f64::NAN, &state(100.01));
        let before = clock.estimate().unwrap();
        // A corrupted or foreign stamp a day ahead changes nothing.
        clock.on_message(1.04, f64::NAN, &state(86_500.0));
        let after = clock.estimate().unwrap();
        // Only the drift allowance of 20 ms moves it.
        let moved_s = after.vehicle_minus_ground_s - before.vehicle_minus_ground_s;
        assert!(moved_s.abs() < 1e-5, "{moved_s}");
        // 99 s, less the drift allowance since that stamp.
        assert!((after.vehicle_minus_ground_s - 99.0).abs() < 1e-5);
    }

    #[test]
    fn a_reboot_resets() {
        let mut sim = Sim::new();
        let mut clock = LinkClock::new(LinkClockConfig::default());
        let before = run(&mut sim, &mut clock, 5, false, |_| {}).unwrap();
        assert_eq!(before.method, ClockMethod::Timesync);
        // The vehicle reboots: its clock restarts near 0 and it stops answering TIMESYNC.
        sim.offset_s = -4.0;
        sim.answers_timesync = false;
        let mut after = None;
        for step in 5000..7000u64 {
            let g = step as f64 * 1e-3;
            let request = clock.poll_request(g);
            sim.vehicle_step(step, request);
            for (arrival_s, msg, delay_s) in sim.arrivals(g) {
                // Messages sent before the reboot are still in flight; skip their checks.
                clock.on_message(arrival_s, f64::NAN, &msg);
                if sim.vehicle_s(arrival_s - delay_s) < 10.0 {
                    after = clock.estimate();
                }
            }
        }
        let after = after.expect("an estimate on the new clock");
        assert_eq!(
            after.method,
            ClockMethod::MinFilter,
            "old exchanges dropped"
        );
        let bias = offset_error_s(&sim, 7.0, &after);
        assert!(
            bias < 0.0 && bias > -(sim.downlink_s + sim.jitter_s),
            "{bias}"
        );
    }
}
