//! `Formation`: several `GatewayCore`s, one per built-in vehicle (sysids 1..N), behind the
//! same ground-station endpoints. Each vehicle keeps its own link state, predictor and pilot;
//! the formation routes what ground stations send as mavlink-router does (by target_system,
//! broadcasts to all) and merges what the cores release. Sans-IO like the core it wraps.

use std::collections::HashMap;

use ucavlink_dialect::Message;

use super::GatewayError;
use super::core::{CoreOptions, GatewayCore, Peer, Transmit};
use super::stats::{DirectionReport, GatewayReport, ShownError, VehicleReport};
use crate::link::stats::DelayHistogram;
use crate::proto::{self, Chunk, CrcCheck};

/// Where one frame from a ground station goes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Route {
    /// Every vehicle: a broadcast (no target, target 0) or an id the gateway cannot decode.
    All,
    /// The vehicle at this index.
    One(usize),
    /// Counted by the first vehicle only: garbage, truncated frames, bad CRCs (none of these
    /// is forwarded, and counting them once keeps the totals honest).
    CountOnce,
    /// Addressed to a system no vehicle here has: dropped (mavlink-router does the same).
    Nowhere,
}

/// Several gateway cores, one per built-in vehicle, behind the same ground-station endpoints.
pub struct Formation {
    cores: Vec<GatewayCore>,
    /// sysid → index in `cores`.
    by_sysid: HashMap<u8, usize>,
    /// Per core, the part of the current datagram routed to it (reused buffers).
    routed: Vec<Vec<u8>>,
    unroutable_frames: u64,
    ground_frames_received: u64,
    /// Per core, its `next_deadline_s` and `next_release_s` (∞ for none), refreshed after
    /// every call into it: a core changes only when called, and asking 50 cores anew on every
    /// wake-up was the gateway's largest cost after the kernel's.
    deadline_s: Vec<f64>,
    release_s: Vec<f64>,
    /// No core before this index has a transmit waiting.
    transmit_from: usize,
}

impl Formation {
    /// One core per vehicle; their system ids must differ.
    pub fn new(options: Vec<CoreOptions>) -> Result<Self, GatewayError> {
        let cores = options
            .into_iter()
            .map(GatewayCore::new)
            .collect::<Result<Vec<_>, _>>()?;
        Self::from_cores(cores)
    }

    /// A formation of `cores`, or why they cannot share endpoints.
    pub fn from_cores(cores: Vec<GatewayCore>) -> Result<Self, GatewayError> {
        let config_error = |why: String| GatewayError::Config {
            file: "options".to_string(),
            why,
        };
        if cores.is_empty() {
            return Err(config_error("no vehicle to serve".to_string()));
        }
        let mut by_sysid = HashMap::new();
        for (index, core) in cores.iter().enumerate() {
            if by_sysid.insert(core.vehicle_sysid(), index).is_some() {
                return Err(config_error(format!(
                    "two vehicles with system id {}",
                    core.vehicle_sysid()
                )));
            }
        }
        let n = cores.len();
        let mut formation = Self {
            routed: vec![Vec::new(); n],
            cores,
            by_sysid,
            unroutable_frames: 0,
            ground_frames_received: 0,
            deadline_s: vec![f64::INFINITY; n],
            release_s: vec![f64::INFINITY; n],
            transmit_from: 0,
        };
        (0..n).for_each(|i| formation.called(i));
        Ok(formation)
    }

    /// Core `index` was called: its timers may have moved and it may have transmits.
    fn called(&mut self, index: usize) {
        let core = &self.cores[index];
        self.deadline_s[index] = core.next_deadline_s().unwrap_or(f64::INFINITY);
        self.release_s[index] = core.next_release_s().unwrap_or(f64::INFINITY);
        self.transmit_from = self.transmit_from.min(index);
    }

    /// The cores, one per vehicle.
    pub fn cores(&self) -> &[GatewayCore] {
        &self.cores
    }

    /// A datagram from a ground station or the (single, external) vehicle.
    pub fn handle_datagram(&mut self, received_s: f64, from: Peer, datagram: &[u8]) {
        match from {
            Peer::Gcs { .. } if self.cores.len() > 1 => {
                self.route_gcs_datagram(received_s, from, datagram)
            }
            // One vehicle takes everything as it is; only a one-vehicle formation has an
            // external vehicle (its core says so otherwise).
            _ => {
                self.cores[0].handle_datagram(received_s, from, datagram);
                self.called(0);
            }
        }
    }

    /// Splits a ground station's datagram by target system and hands every core its part.
    /// Every core is handed its part, even an empty one: each must know the station is there
    /// to send it its own vehicle's telemetry.
    fn route_gcs_datagram(&mut self, received_s: f64, from: Peer, datagram: &[u8]) {
        for part in &mut self.routed {
            part.clear();
        }
        for chunk in proto::split(datagram) {
            let (route, bytes) = match chunk {
                Chunk::Frame(f) => {
                    self.ground_frames_received += 1;
                    (self.route_of(&f), f.bytes())
                }
                Chunk::Garbage(g) => (Route::CountOnce, g),
                Chunk::Truncated(t) => (Route::CountOnce, t),
            };
            match route {
                Route::All => self.routed.iter_mut().for_each(|p| p.extend(bytes)),
                Route::One(i) => self.routed[i].extend(bytes),
                Route::CountOnce => self.routed[0].extend(bytes),
                Route::Nowhere => self.unroutable_frames += 1,
            }
        }
        for (core, part) in self.cores.iter_mut().zip(&self.routed) {
            core.handle_datagram(received_s, from, part);
        }
        (0..self.cores.len()).for_each(|i| self.called(i));
    }

    fn route_of(&self, frame: &proto::FrameView) -> Route {
        match proto::check_crc(frame) {
            CrcCheck::Invalid => return Route::CountOnce,
            CrcCheck::UnknownId => return Route::All,
            CrcCheck::Valid => {}
        }
        match proto::decode(frame).and_then(|m| m.target_system_id()) {
            None | Some(0) => Route::All,
            Some(sysid) => self
                .by_sysid
                .get(&sysid)
                .map_or(Route::Nowhere, |&i| Route::One(i)),
        }
    }

    /// Runs what is due in every core.
    pub fn handle_timeout(&mut self, now_s: f64) {
        for index in self.due_at(now_s) {
            self.handle_timeout_of(index, now_s);
        }
    }

    /// The vehicles (indices into [`cores`](Self::cores)) with something due at `now_s`: a
    /// vehicle with nothing due is left alone (50 vehicles wake the loop far more often than
    /// any one of them needs, and one vehicle's loop wakes for every datagram).
    pub fn due_at(&self, now_s: f64) -> Vec<usize> {
        (0..self.cores.len())
            .filter(|&i| self.deadline_s[i] <= now_s)
            .collect()
    }

    /// Runs what is due for one vehicle. The shell goes through [`due_at`](Self::due_at) one
    /// vehicle at a time and sends what each released before the next runs, so one vehicle's
    /// frames do not wait for the other 49 vehicles' simulation.
    pub fn handle_timeout_of(&mut self, index: usize, now_s: f64) {
        if let Some(core) = self.cores.get_mut(index) {
            core.handle_timeout(now_s);
            self.called(index);
        }
    }

    /// Releases the one frame due first at `now_s` among all vehicles' links, if any.
    pub fn release_next(&mut self, now_s: f64) -> bool {
        let first = self
            .release_s
            .iter()
            .enumerate()
            .filter(|(_, t)| **t <= now_s)
            .min_by(|a, b| a.1.total_cmp(b.1))
            .map(|(i, _)| i);
        let Some(i) = first else {
            return false;
        };
        let released = self.cores[i].release_next(now_s);
        self.called(i);
        released
    }

    /// The next datagram to send, from the cores in order.
    pub fn poll_transmit(&mut self) -> Option<Transmit> {
        while let Some(core) = self.cores.get_mut(self.transmit_from) {
            if let Some(t) = core.poll_transmit() {
                return Some(t);
            }
            self.transmit_from += 1;
        }
        None
    }

    /// Keeps up to `capacity` vehicle-side frames of every core for the tlog recorder.
    pub fn enable_vehicle_tap(&mut self, capacity: usize) {
        for core in &mut self.cores {
            core.enable_vehicle_tap(capacity);
        }
    }

    /// The next vehicle-side frame (gateway time s, frame) of any core.
    pub fn poll_vehicle_frame(&mut self) -> Option<(f64, Vec<u8>)> {
        self.cores
            .iter_mut()
            .find_map(GatewayCore::poll_vehicle_frame)
    }

    /// The earliest time any core needs to be driven again, s.
    pub fn next_deadline_s(&self) -> Option<f64> {
        self.deadline_s
            .iter()
            .copied()
            .filter(|t| t.is_finite())
            .min_by(f64::total_cmp)
    }

    /// One vehicle: its core's report. Several: the totals (delays merged, per-datagram counts
    /// once, per-frame counts summed), plus each vehicle's own report under `vehicles`.
    pub fn report(&self) -> GatewayReport {
        if let [only] = self.cores.as_slice() {
            return only.report();
        }
        let reports: Vec<GatewayReport> = self.cores.iter().map(GatewayCore::report).collect();
        let (mut up_delay, mut down_delay) = (DelayHistogram::default(), DelayHistogram::default());
        for core in &self.cores {
            let (up, down) = core.delay_histograms();
            up_delay.merge(up);
            down_delay.merge(down);
        }
        let mut total = reports[0].clone();
        total.uplink = DirectionReport::merged(reports.iter().map(|r| &r.uplink), &up_delay);
        total.downlink = DirectionReport::merged(reports.iter().map(|r| &r.downlink), &down_delay);
        // Every core is handed every datagram (a part of it): count datagrams once.
        total.uplink.datagrams_in = reports[0].uplink.datagrams_in;
        for r in &reports[1..] {
            total.elapsed_s = total.elapsed_s.max(r.elapsed_s);
            total.clients = total.clients.max(r.clients);
            total.predictions_emitted += r.predictions_emitted;
            total.link_status_emitted += r.link_status_emitted;
            total.pilot_commands_sent += r.pilot_commands_sent;
            let (a, b) = (&mut total.access, &r.access);
            a.rate_limited_frames += b.rate_limited_frames;
            a.rejected_samples += b.rejected_samples;
            a.load_shed_frames += b.load_shed_frames;
            // Per datagram: the same in every core.
            a.not_allowed_datagrams = a.not_allowed_datagrams.max(b.not_allowed_datagrams);
            a.client_table_full = a.client_table_full.max(b.client_table_full);
            total.ground.frames_sent += r.ground.frames_sent;
            total.ground.vehicle_tap_overflowed += r.ground.vehicle_tap_overflowed;
        }
        total.ground.frames_received = self.ground_frames_received;
        total.shown_error = ShownError::combined(reports.iter().filter_map(|r| r.shown_error));
        total.unroutable_frames = self.unroutable_frames;
        total.vehicles = self
            .cores
            .iter()
            .zip(reports)
            .map(|(core, report)| VehicleReport {
                sysid: core.vehicle_sysid(),
                report,
            })
            .collect();
        total
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gateway::{GatewayConfig, PilotKind};
    use crate::proto::{Encoder, FrameView};
    use std::net::SocketAddr;
    use ucavlink_dialect::ucav::{self, MavMessage};

    const GCS: &str = "127.0.0.1:14550";

    fn config(count: usize, link: &str) -> GatewayConfig {
        GatewayConfig {
            gcs: vec![format!("udpout:{GCS}")],
            vehicle: vec!["sim:ucav-a".to_string()],
            count,
            link: link.to_string(),
            pilot: PilotKind::Paper,
            ..GatewayConfig::default()
        }
    }

    fn formation(count: usize, link: &str) -> Formation {
        let mut c = config(count, link);
        // The paper pilot's commands would count among the uplink frames.
        if link == "zero" {
            c.pilot = PilotKind::None;
        }
        let (cores, _) = c.resolve(1.7e9).unwrap();
        Formation::new(cores).unwrap()
    }

    /// Runs the fake clock from deadline to deadline up to `until_s`, collecting transmits.
    fn run_until(f: &mut Formation, until_s: f64, out: &mut Vec<Transmit>) {
        while let Some(t) = f.next_deadline_s().filter(|t| *t <= until_s) {
            f.handle_timeout(t);
            out.extend(std::iter::from_fn(|| f.poll_transmit()));
        }
    }

    /// (sysid, compid, message) of every frame sent to ground stations.
    fn decoded(out: &[Transmit]) -> Vec<(u8, u8, MavMessage)> {
        out.iter()
            .flat_map(|t| {
                proto::split(&t.bytes)
                    .filter_map(|c| match c {
                        Chunk::Frame(f) => proto::decode(&f).map(|m| (f.sysid(), f.compid(), m)),
                        _ => None,
                    })
                    .collect::<Vec<_>>()
            })
            .collect()
    }

    fn from_gcs(f: &mut Formation, t_s: f64, msg: &MavMessage) {
        let mut enc = Encoder::new(255, 190);
        let from = Peer::Gcs {
            endpoint: 0,
            addr: GCS.parse::<SocketAddr>().unwrap(),
        };
        f.handle_datagram(t_s, from, &enc.encode(msg));
    }

    #[test]
    fn every_vehicle_has_its_own_sysid_position_and_prediction() {
        let mut f = formation(3, "paper");
        let mut out = Vec::new();
        run_until(&mut f, 4.0, &mut out);
        let frames = decoded(&out);
        for sysid in 1..=3u8 {
            let heartbeats = frames
                .iter()
                .filter(|(s, c, m)| *s == sysid && *c == 1 && matches!(m, MavMessage::HEARTBEAT(_)))
                .count();
            // 1 Hz, the first at boot, behind a downlink delay of at most 0.6 s.
            assert!((4..=5).contains(&heartbeats), "sysid {sysid}: {heartbeats}");
            let predictions = frames
                .iter()
                .filter(|(s, c, m)| {
                    *s == sysid
                        && *c == crate::gateway::core::GATEWAY_COMPID
                        && matches!(m, MavMessage::UCAV_PREDICTION(d) if d.target_system == sysid)
                })
                .count();
            assert!(predictions > 20, "sysid {sysid}: {predictions} predictions");
        }
        let latitude = |sysid: u8| {
            frames.iter().find_map(|(s, _, m)| match m {
                MavMessage::GLOBAL_POSITION_INT(d) if *s == sysid => Some(f64::from(d.lat)),
                _ => None,
            })
        };
        // Members start 300 m apart (about 26 980 units of 1e-7°).
        let (l1, l2, l3) = (
            latitude(1).unwrap(),
            latitude(2).unwrap(),
            latitude(3).unwrap(),
        );
        assert!((l2 - l1 - 26_980.0).abs() < 100.0 && (l3 - l2 - 26_980.0).abs() < 100.0);
        // Each vehicle's link runs on its own seed: the delays differ.
        let r = f.report();
        assert_eq!(r.vehicles.len(), 3);
        let delays: Vec<_> = r.vehicles.iter().map(|v| v.report.downlink.delay).collect();
        assert!(
            delays[0] != delays[1] && delays[1] != delays[2],
            "{delays:?}"
        );
    }

    /// Members boot a few ms apart (it spreads their 50 Hz streams over the period); each
    /// core must still map its vehicle's clock (time since its boot) to gateway time. On a
    /// zero-delay link the newest sample's age at each 10 Hz UCAV_PREDICTION is then exactly
    /// (−boot offset) mod 20 ms; a core that ignored the offset would report 20 ms.
    #[test]
    fn staggered_boots_keep_each_vehicles_clock() {
        let mut f = formation(3, "zero");
        let mut out = Vec::new();
        run_until(&mut f, 2.0, &mut out);
        for (index, sysid) in (1..=3u8).enumerate() {
            let offset_s = crate::gateway::core::formation_boot_offset_s(index);
            let expected_s = (-offset_s).rem_euclid(0.02);
            let ages: Vec<f64> = decoded(&out)
                .into_iter()
                .filter_map(|(s, _, m)| match m {
                    MavMessage::UCAV_PREDICTION(p) if s == sysid => Some(f64::from(p.sample_age_s)),
                    _ => None,
                })
                .skip(2)
                .collect();
            assert!(ages.len() > 10, "sysid {sysid}: {ages:?}");
            assert!(
                ages.iter().all(|a| (a - expected_s).abs() < 1.5e-3),
                "sysid {sysid}, boot offset {offset_s}: ages {ages:?}, want {expected_s}"
            );
        }
    }

    #[test]
    fn frames_go_to_their_target_system_broadcasts_to_all_unknown_targets_nowhere() {
        let mut f = formation(3, "zero");
        let mut out = Vec::new();
        run_until(&mut f, 1.0, &mut out);
        let params_from = |out: &[Transmit]| {
            let mut sysids: Vec<u8> = decoded(out)
                .into_iter()
                .filter(|(_, _, m)| matches!(m, MavMessage::PARAM_VALUE(_)))
                .map(|(s, _, _)| s)
                .collect();
            sysids.dedup();
            sysids
        };
        let request = |target_system: u8| {
            MavMessage::PARAM_REQUEST_LIST(ucav::PARAM_REQUEST_LIST_DATA {
                target_system,
                target_component: 0,
            })
        };
        from_gcs(&mut f, 1.0, &request(2));
        let out: Vec<_> = std::iter::from_fn(|| f.poll_transmit()).collect();
        assert_eq!(params_from(&out), vec![2]);
        from_gcs(&mut f, 1.1, &request(0));
        let out: Vec<_> = std::iter::from_fn(|| f.poll_transmit()).collect();
        assert_eq!(params_from(&out), vec![1, 2, 3]);
        from_gcs(&mut f, 1.2, &request(9));
        let out: Vec<_> = std::iter::from_fn(|| f.poll_transmit()).collect();
        assert!(params_from(&out).is_empty());
        let r = f.report();
        assert_eq!(r.unroutable_frames, 1);
        // Three datagrams, counted once however many vehicles were handed a part.
        assert_eq!(r.uplink.datagrams_in, 3);
        assert_eq!(r.ground.frames_received, 3);
        // One frame for vehicle 2, three copies of the broadcast.
        assert_eq!(r.uplink.frames_in, 4);
        let per_vehicle: Vec<u64> = r
            .vehicles
            .iter()
            .map(|v| v.report.uplink.frames_in)
            .collect();
        assert_eq!(per_vehicle, vec![1, 2, 1]);
    }

    #[test]
    fn bad_frames_are_counted_once_and_reach_no_vehicle() {
        let mut f = formation(2, "zero");
        let mut enc = Encoder::new(255, 190);
        let mut frame = enc.encode(&MavMessage::HEARTBEAT(ucav::HEARTBEAT_DATA::default()));
        let last = frame.len() - 1;
        frame[last] ^= 0xff;
        let mut datagram = b"junk".to_vec();
        datagram.extend(&frame);
        let from = Peer::Gcs {
            endpoint: 0,
            addr: GCS.parse().unwrap(),
        };
        f.handle_datagram(0.5, from, &datagram);
        let r = f.report();
        assert_eq!(r.uplink.crc_failures, 1);
        assert_eq!(r.uplink.garbage_bytes, 4);
        assert_eq!(r.uplink.frames_in, 0);
        assert!(FrameView::new(&frame).is_ok());
    }

    #[test]
    fn totals_are_the_sum_of_the_vehicles() {
        let mut f = formation(4, "paper");
        let mut out = Vec::new();
        run_until(&mut f, 3.5, &mut out);
        let r = f.report();
        let sum =
            |get: fn(&GatewayReport) -> u64| r.vehicles.iter().map(|v| get(&v.report)).sum::<u64>();
        assert_eq!(r.downlink.frames_in, sum(|v| v.downlink.frames_in));
        assert_eq!(r.downlink.frames_out, sum(|v| v.downlink.frames_out));
        assert_eq!(r.pilot_commands_sent, sum(|v| v.pilot_commands_sent));
        assert_eq!(r.downlink.delay.count, sum(|v| v.downlink.delay.count));
        assert_eq!(
            r.ground.frames_sent as usize,
            out.iter()
                .map(|t| proto::split(&t.bytes).count())
                .sum::<usize>()
        );
        assert!(
            r.pilot_commands_sent >= 4 * 170,
            "{}",
            r.pilot_commands_sent
        );
    }

    #[test]
    fn formation_options_are_checked() {
        let err = |c: GatewayConfig| c.resolve(0.0).err().unwrap().to_string();
        assert!(err(config(0, "zero")).contains("no vehicle"));
        assert!(err(config(255, "zero")).contains("at most 254"));
        let external = GatewayConfig {
            vehicle: vec!["udpin:127.0.0.1:0".to_string()],
            ..config(2, "zero")
        };
        assert!(err(external).contains("must be the only one"));
        let listed = GatewayConfig::from_toml_str(
            "[gateway]\nvehicle = [\"sim:ucav-a\", \"sim:ucav-b\"]\ncount = 2\n",
            "f.toml",
        )
        .unwrap();
        let specs: Vec<String> = listed
            .vehicle_specs()
            .unwrap()
            .iter()
            .map(|s| s.to_string())
            .collect();
        assert_eq!(
            specs,
            ["sim:ucav-a", "sim:ucav-a", "sim:ucav-b", "sim:ucav-b"]
        );
        let (cores, _) = listed.resolve(0.0).unwrap();
        let f = Formation::new(cores).unwrap();
        let sysids: Vec<u8> = f.cores().iter().map(GatewayCore::vehicle_sysid).collect();
        assert_eq!(sysids, [1, 2, 3, 4]);
    }
}
