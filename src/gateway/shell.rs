//! The gateway's IO shell: one event-loop thread owns the UDP sockets, the cores (`Formation`:
//! one `GatewayCore` per vehicle) and a precise release timer. It waits in `epoll` for a
//! socket, the `timerfd` armed at the cores' next deadline, or a stop signal; receives in
//! `recvmmsg` batches, feeds the cores, and sends what they release with `sendmmsg`. No
//! datagram crosses between threads, so nothing on the data path waits for another thread
//! (docs/design.md, "The link").

use std::collections::BTreeMap;
use std::net::{SocketAddr, UdpSocket};
use std::os::fd::AsRawFd;
use std::path::PathBuf;
use std::time::{SystemTime, UNIX_EPOCH};

use serde::Serialize;
use socket2::{Domain, Protocol, Socket, Type};
use tracing::{debug, info, warn};

use crate::link::stats::DelayHistogram;

use super::core::Peer;
use super::endpoint::UdpEndpoint;
use super::formation::Formation;
use super::poller::{MAX_SOCKETS, Poller, monotonic_ns};
use super::stats::GatewayReport;
use super::tlog::{TlogRecorder, TlogSide};
use super::tlog_source::{TLOG_VEHICLE_ADDR, TlogVehicle, TlogVehicleReport};
use super::udp::{RecvBatch, SendQueue, Sent, enable_drop_counter};
use super::{GatewayConfig, GatewayError};

/// Frames released together for one ground station are packed into datagrams of at most this
/// many bytes (under a 1500-byte MTU with IP and UDP headers: no fragmentation).
const COALESCE_BYTES: usize = 1400;

/// Frames released before what they produced is sent (see [`EventLoop::release_due`]).
const RELEASE_BATCH: usize = 32;

/// Vehicle frames the core holds for the vehicle tlog between two drains (drained after every
/// core call, so only a burst larger than this in one datagram could overflow it).
const VEHICLE_TAP_CAPACITY: usize = 65_536;

/// Between two vehicles' simulation steps (a formation's, or the predictor's work), the loop
/// looks at the sockets again once this long has passed since it last did, so a datagram
/// that arrives meanwhile is forwarded after at most one vehicle's step, not all of them.
const INGRESS_RECHECK_NS: u64 = 50_000;

/// How often the loop logs its release error.
const STATS_LOG_INTERVAL_NS: u64 = 10_000_000_000;

/// What the shell needs beyond the core.
#[derive(Debug, Clone)]
pub struct ShellOptions {
    /// The ground-station endpoints.
    pub gcs: Vec<UdpEndpoint>,
    /// The external vehicle's endpoint; `None` for the built-in vehicle or a log.
    pub vehicle: Option<UdpEndpoint>,
    /// `--vehicle tlog:FILE`: the log to play as the vehicle, and `--speed`.
    pub vehicle_log: Option<(PathBuf, f64)>,
    /// Where to write the statistics JSON at exit.
    pub stats_file: Option<PathBuf>,
    /// A file written once the sockets are bound (for scripts that wait on it).
    pub ready_file: Option<PathBuf>,
    /// Stop after this long, s (None: until a signal).
    pub duration_s: Option<f64>,
    /// Each socket's receive buffer, bytes.
    pub rcvbuf_bytes: usize,
    /// `--tlog DIR`: record what the ground stations saw and sent, and what the vehicle sent.
    pub tlog_dir: Option<PathBuf>,
    /// Unix time at gateway time 0 (tlog timestamps).
    pub unix_time_at_zero_s: f64,
    /// Frames are held and released at a time (a link that delays them, or a log played at
    /// its pace): the loop then runs in real time (see [`realtime_priority`]).
    pub timed_release: bool,
}

#[derive(Serialize)]
struct BoundEndpoint {
    spec: String,
    local: String,
}

/// `--ready-file`: the actual bound addresses (port 0 resolved), written once all are bound.
#[derive(Serialize)]
struct ReadyFile {
    pid: u32,
    gcs: Vec<BoundEndpoint>,
    vehicle: BoundEndpoint,
}

/// `--stats`: the cores' report, and the log source's when the vehicle is a log.
#[derive(Serialize)]
struct StatsFile<'a> {
    #[serde(flatten)]
    report: &'a GatewayReport,
    #[serde(skip_serializing_if = "Option::is_none")]
    vehicle_log: Option<TlogVehicleReport>,
}

/// Runs the gateway until Ctrl-C, SIGTERM or `duration_s`; returns (and writes) its statistics.
pub fn run(config: &GatewayConfig) -> Result<GatewayReport, GatewayError> {
    let unix_now_s = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64());
    let (core_options, shell) = config.resolve(unix_now_s)?;
    let vehicles = core_options.len();
    let core = Formation::new(core_options)?;
    let spec = match vehicles {
        1 => config.vehicle.join(","),
        n => format!(
            "{} ({n} vehicles, sysids 1..={n})",
            config.vehicle.join(",")
        ),
    };
    run_core(core, &shell, spec)
}

fn bind(endpoint: &UdpEndpoint, rcvbuf_bytes: usize) -> Result<UdpSocket, GatewayError> {
    let addr = endpoint.bind_addr();
    let what = |e: std::io::Error| GatewayError::io(format!("binding {endpoint} ({addr})"), e);
    let socket =
        Socket::new(Domain::for_address(addr), Type::DGRAM, Some(Protocol::UDP)).map_err(what)?;
    // Best effort: the kernel caps it at net.core.rmem_max.
    if let Err(e) = socket.set_recv_buffer_size(rcvbuf_bytes) {
        debug!(error = %e, "SO_RCVBUF not raised");
    }
    let _ = socket.set_send_buffer_size(rcvbuf_bytes);
    socket.bind(&addr.into()).map_err(what)?;
    socket.set_nonblocking(true).map_err(what)?;
    let socket: UdpSocket = socket.into();
    enable_drop_counter(&socket);
    Ok(socket)
}

/// Asks the kernel to fire this thread's timers within 1 ns of their time instead of the
/// default 50 µs slack.
fn tighten_timer_slack() {
    // SAFETY: prctl(PR_SET_TIMERSLACK) takes plain integers and only affects this thread.
    let rc = unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, 1 as libc::c_ulong, 0, 0, 0) };
    if rc != 0 {
        debug!("PR_SET_TIMERSLACK refused");
    }
}

/// Puts the calling (event-loop) thread in SCHED_FIFO at the lowest real-time priority when
/// the process may (root or CAP_SYS_NICE): on a busy machine a thread that wakes on time
/// still queues behind other processes for a core. The loop blocks in `epoll` between events
/// and waits on no other thread, so it can neither starve the machine nor spin on a lock a
/// normal-priority thread holds. Only for a timed release: a real-time thread pre-empts
/// whatever runs at each datagram, a context switch a plain forwarder does not pay (1.3–1.9x
/// its CPU per frame at 10k frames/s, docs/benchmarks.md), and a link that delays nothing has
/// no release to keep on time. `UCAVLINK_NO_REALTIME=1` turns it off.
fn realtime_priority() {
    if std::env::var_os("UCAVLINK_NO_REALTIME").is_some() {
        return;
    }
    let param = libc::sched_param { sched_priority: 1 };
    // SAFETY: sched_setscheduler on the calling thread (pid 0) with a valid parameter.
    let ok = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) } == 0;
    debug!(ok, "SCHED_FIFO for the event loop");
}

fn run_core(
    mut core: Formation,
    shell: &ShellOptions,
    vehicle_spec: String,
) -> Result<GatewayReport, GatewayError> {
    let log_source = match &shell.vehicle_log {
        Some((path, speed)) => {
            let log = TlogVehicle::open(path, *speed)?;
            info!(file = %path.display(), speed, frames = log.report(path).vehicle_frames,
                "vehicle: a log, played at its own pace × speed");
            Some((path.clone(), log))
        }
        None => None,
    };
    let mut endpoints: Vec<UdpEndpoint> = shell.gcs.clone();
    endpoints.extend(shell.vehicle);
    if endpoints.len() > MAX_SOCKETS {
        return Err(GatewayError::Config {
            file: "options".to_string(),
            why: format!("{} endpoints: at most {MAX_SOCKETS}", endpoints.len()),
        });
    }
    let sockets = endpoints
        .iter()
        .map(|e| bind(e, shell.rcvbuf_bytes))
        .collect::<Result<Vec<_>, _>>()?;
    let local = |s: &UdpSocket| {
        s.local_addr()
            .map_or_else(|_| "?".to_string(), |a| a.to_string())
    };
    let ready = ReadyFile {
        pid: std::process::id(),
        gcs: shell
            .gcs
            .iter()
            .zip(&sockets)
            .map(|(e, s)| BoundEndpoint {
                spec: e.to_string(),
                local: local(s),
            })
            .collect(),
        vehicle: BoundEndpoint {
            spec: vehicle_spec,
            local: sockets
                .get(shell.gcs.len())
                .map_or_else(|| "in-process".to_string(), local),
        },
    };
    for e in &ready.gcs {
        info!(endpoint = %e.spec, local = %e.local, "ground-station endpoint bound");
    }
    info!(vehicle = %ready.vehicle.spec, local = %ready.vehicle.local, "vehicle");

    let (tlog, vehicle_tlog) = match &shell.tlog_dir {
        Some(dir) => {
            let unix0 = shell.unix_time_at_zero_s;
            let ground = TlogRecorder::create(dir, unix0, TlogSide::Ground)?;
            let vehicle = TlogRecorder::create(dir, unix0, TlogSide::Vehicle)?;
            info!(
                ground = %ground.path().display(),
                vehicle = %vehicle.path().display(),
                "recording the ground stations' and the vehicle's traffic"
            );
            core.enable_vehicle_tap(VEHICLE_TAP_CAPACITY);
            (Some(ground), Some(vehicle))
        }
        None => (None, None),
    };
    let release_error_by_vehicle: BTreeMap<u8, DelayHistogram> = match core.cores() {
        [_] => BTreeMap::new(),
        cores => cores
            .iter()
            .map(|c| (c.vehicle_sysid(), DelayHistogram::default()))
            .collect(),
    };
    let fds: Vec<_> = sockets.iter().map(AsRawFd::as_raw_fd).collect();
    let poller = Poller::new(&fds).map_err(|e| GatewayError::io("setting up epoll", e))?;
    // Before the ready file: a signal from then on stops the gateway cleanly.
    poller.catch_stop_signals();
    let start_ns = monotonic_ns();
    let n_sockets = sockets.len();
    let event_loop = EventLoop {
        core,
        poller,
        recv: RecvBatch::new(),
        out: Outbound {
            queues: (0..n_sockets).map(|_| SendQueue::default()).collect(),
            sockets,
            n_gcs: shell.gcs.len(),
            start_ns,
            release_error: DelayHistogram::default(),
            release_error_by_vehicle,
            send_failures: 0,
            vehicle_log_dropped: 0,
            tlog,
            vehicle_tlog,
            sent_copies: None,
            unix_time_at_zero_s: shell.unix_time_at_zero_s,
        },
        start_ns,
        timed_release: shell.timed_release,
        stop_at_ns: shell
            .duration_s
            .map(|d| start_ns.saturating_add((d.max(0.0) * 1e9) as u64)),
        log_source,
        kernel_drops: vec![0; n_sockets],
        last_receive_ns: start_ns,
        wake_error: DelayHistogram::default(),
        next_log_ns: start_ns + STATS_LOG_INTERVAL_NS,
    };
    let thread = std::thread::Builder::new()
        .name("ucavlink-gateway".to_string())
        .spawn(move || event_loop.run())
        .map_err(|e| GatewayError::io("starting the event loop", e))?;
    // Datagrams sent before the loop runs wait in the sockets' buffers.
    if let Some(path) = &shell.ready_file {
        write_atomically(path, &serde_json::to_vec_pretty(&ready).unwrap_or_default())?;
    }
    let (report, log_report) = thread
        .join()
        .map_err(|_| GatewayError::io("event loop", std::io::Error::other("panicked")))?;
    info!(
        elapsed_s = format_args!("{:.1}", report.elapsed_s),
        up_in = report.uplink.frames_in,
        down_in = report.downlink.frames_in,
        "gateway stopped"
    );
    if let Some(path) = &shell.stats_file {
        let file = StatsFile {
            report: &report,
            vehicle_log: log_report,
        };
        let json = serde_json::to_vec_pretty(&file)
            .map_err(|e| GatewayError::io("serialising statistics", std::io::Error::other(e)))?;
        write_atomically(path, &json)?;
    }
    Ok(report)
}

/// The one thread of the data path.
struct EventLoop {
    core: Formation,
    poller: Poller,
    recv: RecvBatch,
    out: Outbound,
    start_ns: u64,
    stop_at_ns: Option<u64>,
    /// Run in real time ([`ShellOptions::timed_release`]).
    timed_release: bool,
    log_source: Option<(PathBuf, TlogVehicle)>,
    /// Per socket, the kernel's receive-buffer drop counter as last seen.
    kernel_drops: Vec<u32>,
    last_receive_ns: u64,
    wake_error: DelayHistogram,
    next_log_ns: u64,
}

impl EventLoop {
    fn secs(&self, ns: u64) -> f64 {
        ns.saturating_sub(self.start_ns) as f64 * 1e-9
    }

    fn now_s(&self) -> f64 {
        self.secs(monotonic_ns())
    }

    fn to_ns(&self, t_s: f64) -> u64 {
        self.start_ns
            .saturating_add((t_s.max(0.0) * 1e9).min(u64::MAX as f64 / 2.0) as u64)
    }

    fn run(mut self) -> (GatewayReport, Option<TlogVehicleReport>) {
        tighten_timer_slack();
        if self.timed_release {
            realtime_priority();
        }
        let all_sockets = (1u64 << self.out.sockets.len()) - 1;
        loop {
            let now_ns = monotonic_ns();
            if self.stop_at_ns.is_some_and(|t| now_ns >= t) {
                info!("--duration reached: shutting down");
                break;
            }
            let core_deadline = self.core.next_deadline_s().map(|t| self.to_ns(t));
            let log_due = self
                .log_source
                .as_ref()
                .and_then(|(_, l)| l.next_due_s())
                .map(|t| self.to_ns(t));
            let deadline = [
                core_deadline,
                log_due,
                self.stop_at_ns,
                Some(self.next_log_ns),
            ]
            .into_iter()
            .flatten()
            .min();
            let due_now = deadline.is_some_and(|d| d <= now_ns);
            if !due_now && let Err(e) = self.poller.arm(deadline) {
                warn!(error = %e, "release timer");
            }
            let ready = match self.poller.wait(!due_now) {
                Ok(r) => r,
                Err(e) => {
                    warn!(error = %e, "epoll_wait failed: stopping");
                    break;
                }
            };
            match ready.signal {
                Some(libc::SIGINT) => {
                    info!("Ctrl-C: shutting down");
                    break;
                }
                Some(_) => {
                    info!("SIGTERM: shutting down");
                    break;
                }
                None => {}
            }
            if ready.timer
                && let Some(d) = core_deadline.filter(|_| !due_now)
            {
                self.wake_error
                    .record_s(monotonic_ns().saturating_sub(d) as f64 * 1e-9);
            }
            // What is due goes out first; then what came in, then the vehicles.
            self.release_due(self.now_s());
            self.receive(ready.sockets & all_sockets);
            self.feed_log();
            self.release_due(self.now_s());
            self.run_vehicles(all_sockets);
            if monotonic_ns() >= self.next_log_ns {
                self.next_log_ns += STATS_LOG_INTERVAL_NS;
                self.log_release_error();
            }
        }
        self.finish()
    }

    /// One `recvmmsg` batch from each socket in `mask`, handed to the core, then sent what
    /// that released (so frames released together share datagrams).
    fn receive(&mut self, mask: u64) {
        if mask == 0 {
            return;
        }
        for index in 0..self.out.sockets.len() {
            if mask & (1 << index) == 0 {
                continue;
            }
            let (n, drops) = match self.recv.recv(&self.out.sockets[index]) {
                Ok(r) => r,
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => continue,
                // ICMP errors from an absent peer surface here on some kernels: not fatal.
                Err(e) => {
                    debug!(socket = index, error = %e, "receive error");
                    continue;
                }
            };
            if let Some(d) = drops {
                self.kernel_drops[index] = d;
            }
            let at_s = self.now_s();
            for i in 0..n {
                let Some(datagram) = self.recv.get(i) else {
                    continue;
                };
                let peer = if index < self.out.n_gcs {
                    self.out.record(at_s, datagram.bytes);
                    Peer::Gcs {
                        endpoint: index,
                        addr: datagram.from,
                    }
                } else {
                    Peer::Vehicle(datagram.from)
                };
                self.core.handle_datagram(at_s, peer, datagram.bytes);
            }
            self.out.flush(&mut self.core);
        }
        self.last_receive_ns = monotonic_ns();
    }

    /// The log's frames due now, as the external vehicle's datagrams.
    fn feed_log(&mut self) {
        let now_s = self.now_s();
        let Some((_, log)) = self.log_source.as_mut() else {
            return;
        };
        let mut fed = false;
        while let Some(frame) = log.pop_due(now_s) {
            self.core
                .handle_datagram(now_s, Peer::Vehicle(TLOG_VEHICLE_ADDR), frame);
            fed = true;
        }
        if fed {
            self.out.flush(&mut self.core);
        }
    }

    /// Runs the vehicles with something due, one at a time, each at the time it runs, with
    /// what fell due meanwhile sent and what arrived meanwhile taken first: one vehicle's
    /// simulation or predictor does not hold up the others' frames, nor forwarded ones.
    fn run_vehicles(&mut self, all_sockets: u64) {
        let now_s = self.now_s();
        for index in self.core.due_at(now_s) {
            if monotonic_ns().saturating_sub(self.last_receive_ns) > INGRESS_RECHECK_NS {
                let waiting = self.poller.wait(false).map_or(0, |r| r.sockets);
                self.receive(waiting & all_sockets);
            }
            let now_s = self.now_s();
            self.release_due(now_s);
            self.core.handle_timeout_of(index, now_s);
            self.out.flush(&mut self.core);
        }
    }

    /// Releases everything due at `now_s` and sends it, flushing every [`RELEASE_BATCH`]
    /// frames so the first of a long burst does not wait for the last to be processed.
    fn release_due(&mut self, now_s: f64) {
        let mut batch = 0;
        while self.core.release_next(now_s) {
            batch += 1;
            if batch == RELEASE_BATCH {
                self.out.flush(&mut self.core);
                batch = 0;
            }
        }
        self.out.flush(&mut self.core);
    }

    fn log_release_error(&self) {
        let s = self.out.release_error.summary();
        let w = self.wake_error.summary();
        info!(
            count = s.count,
            p50_us = format_args!("{:.1}", s.p50_s * 1e6),
            p99_us = format_args!("{:.1}", s.p99_s * 1e6),
            wake_p50_us = format_args!("{:.1}", w.p50_s * 1e6),
            wake_p99_us = format_args!("{:.1}", w.p99_s * 1e6),
            send_failures = self.out.send_failures,
            "release error (actual − requested)"
        );
    }

    fn finish(mut self) -> (GatewayReport, Option<TlogVehicleReport>) {
        self.out.record_vehicle(&mut self.core);
        let mut report = self.core.report();
        let out = &mut self.out;
        report.release_error = Some(out.release_error.summary());
        for vehicle in &mut report.vehicles {
            vehicle.report.release_error = out
                .release_error_by_vehicle
                .get(&vehicle.sysid)
                .map(DelayHistogram::summary);
        }
        report.timer_wake_error = Some(self.wake_error.summary());
        report.send_failures = out.send_failures;
        report.ingress_dropped_datagrams = self.kernel_drops.iter().map(|&d| u64::from(d)).sum();
        for rec in [out.tlog.take(), out.vehicle_tlog.take()]
            .into_iter()
            .flatten()
        {
            let path = rec.path().display().to_string();
            match rec.finish() {
                Ok(frames) => info!(file = %path, frames, "tlog written"),
                Err(e) => warn!(error = %e, "tlog incomplete"),
            }
        }
        let log_report = self.log_source.as_mut().map(|(path, log)| {
            log.uplink_dropped = out.vehicle_log_dropped;
            log.report(path)
        });
        (report, log_report)
    }
}

/// A frame inside a datagram: when the core wanted it sent, and whose link it left.
type SentFrame = (f64, u8);

/// What a queued datagram carries back: who it is for, and its frames.
type DatagramTag = (Peer, Vec<SentFrame>);

/// The sending side: the sockets, one send queue each, and what sending measured.
struct Outbound {
    sockets: Vec<UdpSocket>,
    queues: Vec<SendQueue<DatagramTag>>,
    n_gcs: usize,
    start_ns: u64,
    release_error: DelayHistogram,
    /// With several vehicles, each one's release error too (empty for one vehicle).
    release_error_by_vehicle: BTreeMap<u8, DelayHistogram>,
    send_failures: u64,
    /// Frames for the vehicle when the vehicle is a log: nowhere to go.
    vehicle_log_dropped: u64,
    tlog: Option<TlogRecorder>,
    vehicle_tlog: Option<TlogRecorder>,
    /// The last datagram sent to ground stations and who got it: the copies of one frame to
    /// several stations are recorded once, a frame the link duplicated twice.
    sent_copies: Option<(Vec<u8>, Vec<Peer>)>,
    unix_time_at_zero_s: f64,
}

impl Outbound {
    /// Records a ground station's datagram (sent or received) at gateway time `t_s`.
    fn record(&mut self, t_s: f64, datagram: &[u8]) {
        record_into(&mut self.tlog, self.unix_time_at_zero_s + t_s, datagram);
    }

    /// Records a datagram sent to `dest` unless it is another station's copy of the last one.
    fn record_sent(&mut self, t_s: f64, dest: Peer, datagram: &[u8]) {
        if self.tlog.is_none() {
            return;
        }
        if let Some((last, peers)) = self.sent_copies.as_mut()
            && last.as_slice() == datagram
            && !peers.contains(&dest)
        {
            peers.push(dest);
            return;
        }
        self.sent_copies = Some((datagram.to_vec(), vec![dest]));
        self.record(t_s, datagram);
    }

    /// Moves the vehicle frames the core tapped into the vehicle tlog.
    fn record_vehicle(&mut self, core: &mut Formation) {
        while let Some((t_s, frame)) = core.poll_vehicle_frame() {
            record_into(
                &mut self.vehicle_tlog,
                self.unix_time_at_zero_s + t_s,
                &frame,
            );
        }
    }

    /// The socket a destination is reached through (`None`: a log vehicle, no socket).
    fn socket_of(&self, dest: Peer) -> Option<(usize, SocketAddr)> {
        match dest {
            Peer::Gcs { endpoint, addr } => Some((endpoint, addr)),
            Peer::Vehicle(addr) if self.sockets.len() > self.n_gcs => Some((self.n_gcs, addr)),
            Peer::Vehicle(_) => None,
        }
    }

    /// Sends everything the core released, recording each frame's lateness. Frames released
    /// together for one ground station share datagrams of up to [`COALESCE_BYTES`] (MAVLink
    /// over UDP allows several frames per datagram; ArduPilot sends so, and QGroundControl,
    /// MAVProxy, pymavlink and MAVSDK parse every frame of a datagram): a burst then costs the
    /// kernel a few datagrams, not one per frame. Frames for the vehicle go one per datagram,
    /// as they came. All of it leaves in one `sendmmsg` per socket.
    fn flush(&mut self, core: &mut Formation) {
        self.record_vehicle(core);
        // One datagram being filled per ground station (a few stations at most).
        let mut open: Vec<(Peer, Vec<u8>, Vec<SentFrame>)> = Vec::new();
        let mut queued = false;
        while let Some(t) = core.poll_transmit() {
            let frame = (t.requested_s, t.vehicle_sysid);
            if matches!(t.dest, Peer::Vehicle(_)) {
                queued |= self.queue(t.dest, &t.bytes, vec![frame]);
                continue;
            }
            let at = match open.iter().position(|(dest, _, _)| *dest == t.dest) {
                Some(at) => at,
                None => {
                    open.push((t.dest, Vec::new(), Vec::new()));
                    open.len() - 1
                }
            };
            let (dest, datagram, frames) = &mut open[at];
            if !datagram.is_empty() && datagram.len() + t.bytes.len() > COALESCE_BYTES {
                let dest = *dest;
                let frames = std::mem::take(frames);
                queued |= self.queue(dest, &open[at].1, frames);
                open[at].1.clear();
            }
            let (_, datagram, frames) = &mut open[at];
            datagram.extend_from_slice(&t.bytes);
            frames.push(frame);
        }
        for (dest, datagram, frames) in open {
            queued |= self.queue(dest, &datagram, frames);
        }
        if queued {
            self.send_queued();
        }
    }

    /// Queues one datagram for its socket; false when it has none (a log vehicle: dropped).
    fn queue(&mut self, dest: Peer, datagram: &[u8], frames: Vec<SentFrame>) -> bool {
        match self.socket_of(dest) {
            Some((socket, addr)) => {
                self.queues[socket].push(addr, datagram, (dest, frames));
                true
            }
            None => {
                self.vehicle_log_dropped += frames.len() as u64;
                false
            }
        }
    }

    fn send_queued(&mut self) {
        let mut queues = std::mem::take(&mut self.queues);
        for (socket, queue) in queues.iter_mut().enumerate() {
            if queue.is_empty() {
                continue;
            }
            let mut sent: Vec<(Peer, Vec<u8>)> = Vec::new();
            let mut failures = 0u64;
            let sent_s = monotonic_ns().saturating_sub(self.start_ns) as f64 * 1e-9;
            queue.send(
                &self.sockets[socket],
                |(dest, frames), datagram, outcome| match outcome {
                    Sent::Ok => {
                        for &(requested_s, vehicle_sysid) in frames {
                            self.release_error.record_s(sent_s - requested_s);
                            if let Some(h) = self.release_error_by_vehicle.get_mut(&vehicle_sysid) {
                                h.record_s(sent_s - requested_s);
                            }
                        }
                        if matches!(dest, Peer::Gcs { .. }) && self.tlog.is_some() {
                            sent.push((*dest, datagram.to_vec()));
                        }
                    }
                    Sent::Refused(e) => {
                        failures += frames.len() as u64;
                        debug!(?dest, error = %e, "send failed");
                    }
                },
            );
            self.send_failures += failures;
            for (dest, datagram) in sent {
                self.record_sent(sent_s, dest, &datagram);
            }
        }
        self.queues = queues;
    }
}

/// Writes to a recorder; a write error stops that recording (said once), not the gateway.
fn record_into(rec: &mut Option<TlogRecorder>, unix_time_s: f64, datagram: &[u8]) {
    if let Some(r) = rec.as_mut()
        && let Err(e) = r.record(unix_time_s, datagram)
    {
        warn!(error = %e, "tlog recording stopped");
        *rec = None;
    }
}

fn write_atomically(path: &std::path::Path, bytes: &[u8]) -> Result<(), GatewayError> {
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, bytes)
        .and_then(|()| std::fs::rename(&tmp, path))
        .map_err(|e| GatewayError::io(format!("writing {}", path.display()), e))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::proto::Encoder;
    use crate::replay::tlog::TlogReader;
    use ucavlink_dialect::ucav::{HEARTBEAT_DATA, MavMessage};

    #[test]
    fn copies_to_several_stations_are_recorded_once_link_duplicates_twice() {
        let dir = std::env::temp_dir().join(format!("ucavlink-shell-test-{}", std::process::id()));
        let mut out = Outbound {
            sockets: Vec::new(),
            queues: Vec::new(),
            n_gcs: 2,
            start_ns: monotonic_ns(),
            release_error: DelayHistogram::default(),
            release_error_by_vehicle: BTreeMap::new(),
            send_failures: 0,
            vehicle_log_dropped: 0,
            tlog: Some(TlogRecorder::create(&dir, 1.7e9, TlogSide::Ground).unwrap()),
            vehicle_tlog: None,
            sent_copies: None,
            unix_time_at_zero_s: 1.7e9,
        };
        let peer = |port: u16| Peer::Gcs {
            endpoint: 0,
            addr: SocketAddr::from(([127, 0, 0, 1], port)),
        };
        let mut enc = Encoder::new(1, 1);
        let first = enc.encode(&MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()));
        let second = enc.encode(&MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()));
        // `first` to two stations, then the link's duplicate of it to both, then `second`.
        for (t, dest, bytes) in [
            (1.0, peer(1), &first),
            (1.0, peer(2), &first),
            (1.1, peer(1), &first),
            (1.1, peer(2), &first),
            (1.2, peer(1), &second),
            (1.2, peer(2), &second),
        ] {
            out.record_sent(t, dest, bytes);
        }
        let rec = out.tlog.take().unwrap();
        let path = rec.path().to_path_buf();
        assert_eq!(rec.finish().unwrap(), 3);
        let frames: Vec<Vec<u8>> = TlogReader::open(&path)
            .unwrap()
            .map(|r| r.unwrap().frame)
            .collect();
        assert_eq!(frames, vec![first.clone(), first, second]);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
