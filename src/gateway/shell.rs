//! The gateway's IO shell: binds the UDP sockets (large SO_RCVBUF), receives with tokio tasks,
//! and runs the cores (`Formation`: one `GatewayCore` per vehicle) on one dedicated thread that sleeps until the core's next deadline
//! with 1 ns timer slack and sends what it releases, in order, on non-blocking sockets.
//! tokio's own timers are ~1 ms coarse (SPEC 3); this thread is what keeps releases on time.

use std::collections::BTreeMap;
use std::net::{SocketAddr, UdpSocket};
use std::path::PathBuf;
use std::sync::{Arc, mpsc};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use serde::Serialize;
use socket2::{Domain, Protocol, Socket, Type};
use tracing::{debug, info, warn};

use crate::link::stats::DelayHistogram;

use super::core::Peer;
use super::endpoint::UdpEndpoint;
use super::formation::Formation;
use super::ingress::{INGRESS_LIMIT_DATAGRAMS, IngressBudget};
use super::stats::GatewayReport;
use super::tlog::{TlogRecorder, TlogSide};
use super::{GatewayConfig, GatewayError};

/// The last stretch before a deadline is slept with clock_nanosleep, not a channel wait.
const FINAL_SLEEP: Duration = Duration::from_micros(500);

/// Frames released together for one ground station are packed into datagrams of at most this
/// many bytes (under a 1500-byte MTU with IP and UDP headers: no fragmentation).
const COALESCE_BYTES: usize = 1400;

/// Frames released before what they produced is sent (see [`release_due`]).
const RELEASE_BATCH: usize = 32;

/// Largest datagram the receivers accept (UDP's limit).
const MAX_DATAGRAM: usize = 65_536;

/// Vehicle frames the core holds for the vehicle tlog between two drains (drained after every
/// core call, so only a burst larger than this in one datagram could overflow it).
const VEHICLE_TAP_CAPACITY: usize = 65_536;

/// What the shell needs beyond the core.
#[derive(Debug, Clone)]
pub struct ShellOptions {
    pub gcs: Vec<UdpEndpoint>,
    /// The external vehicle's endpoint; `None` for the built-in vehicle.
    pub vehicle: Option<UdpEndpoint>,
    pub stats_file: Option<PathBuf>,
    pub ready_file: Option<PathBuf>,
    pub duration_s: Option<f64>,
    pub rcvbuf_bytes: usize,
    /// `--tlog DIR`: record what the ground stations saw and sent, and what the vehicle sent.
    pub tlog_dir: Option<PathBuf>,
    /// Unix time at gateway time 0 (tlog timestamps).
    pub unix_time_at_zero_s: f64,
}

/// What the release thread is told.
enum Event {
    Datagram {
        socket: usize,
        from: SocketAddr,
        bytes: Vec<u8>,
        at: Instant,
    },
    Stop,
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
    Ok(socket.into())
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

/// Puts the calling (release) thread in SCHED_FIFO at the lowest real-time priority when the
/// process may (root or CAP_SYS_NICE). On a busy machine a thread that wakes on time still
/// queues behind other processes for a core: measured here at 10k frames/s, release error
/// p99 fell from 26 ms to 0.5 ms with it. The thread sleeps between releases, so it cannot
/// starve the machine. `UCAVLINK_NO_REALTIME=1` turns it off.
fn realtime_priority() {
    if std::env::var_os("UCAVLINK_NO_REALTIME").is_some() {
        return;
    }
    let param = libc::sched_param { sched_priority: 1 };
    // SAFETY: sched_setscheduler on the calling thread (pid 0) with a valid parameter.
    let ok = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) } == 0;
    debug!(ok, "SCHED_FIFO for the release thread");
}

fn run_core(
    mut core: Formation,
    shell: &ShellOptions,
    vehicle_spec: String,
) -> Result<GatewayReport, GatewayError> {
    let mut endpoints: Vec<UdpEndpoint> = shell.gcs.clone();
    endpoints.extend(shell.vehicle);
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
    let n_gcs = shell.gcs.len();
    let senders = sockets
        .iter()
        .map(|s| {
            s.try_clone()
                .map_err(|e| GatewayError::io("cloning a socket", e))
        })
        .collect::<Result<Vec<_>, _>>()?;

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
    let (tx, rx) = mpsc::sync_channel::<Event>(INGRESS_LIMIT_DATAGRAMS);
    let budget = Arc::new(IngressBudget::default());
    let release_budget = Arc::clone(&budget);
    let start = Instant::now();
    let unix0 = shell.unix_time_at_zero_s;
    let stats_log_interval = Duration::from_secs(10);
    let release_thread = std::thread::Builder::new()
        .name("ucavlink-release".to_string())
        .spawn(move || {
            let out = Outbound {
                sockets: senders,
                n_gcs,
                start,
                release_error: DelayHistogram::default(),
                release_error_by_vehicle,
                send_failures: 0,
                tlog,
                vehicle_tlog,
                sent_copies: None,
                unix_time_at_zero_s: unix0,
            };
            release_loop(core, start, out, rx, stats_log_interval, &release_budget)
        })
        .map_err(|e| GatewayError::io("starting the release thread", e))?;
    // Written after the thread is up so a test never talks to a gateway not yet serving.
    if let Some(path) = &shell.ready_file {
        write_atomically(path, &serde_json::to_vec_pretty(&ready).unwrap_or_default())?;
    }

    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(|e| GatewayError::io("starting tokio", e))?;
    let duration = shell.duration_s.map(Duration::from_secs_f64);
    let receive_result: Result<(), GatewayError> = runtime.block_on(async {
        for (index, socket) in sockets.into_iter().enumerate() {
            let socket = tokio::net::UdpSocket::from_std(socket)
                .map_err(|e| GatewayError::io("registering a socket with tokio", e))?;
            let tx = tx.clone();
            tokio::spawn(receive(index, socket, tx, Arc::clone(&budget)));
        }
        wait_for_stop(duration).await;
        Ok(())
    });
    let _ = tx.send(Event::Stop);
    drop(runtime);
    receive_result?;
    let mut report = release_thread
        .join()
        .map_err(|_| GatewayError::io("release thread", std::io::Error::other("panicked")))?;
    report.ingress_dropped_datagrams = budget.dropped_datagrams();
    info!(
        elapsed_s = format_args!("{:.1}", report.elapsed_s),
        up_in = report.uplink.frames_in,
        down_in = report.downlink.frames_in,
        "gateway stopped"
    );
    if let Some(path) = &shell.stats_file {
        let json = serde_json::to_vec_pretty(&report)
            .map_err(|e| GatewayError::io("serialising statistics", std::io::Error::other(e)))?;
        write_atomically(path, &json)?;
    }
    Ok(report)
}

async fn receive(
    index: usize,
    socket: tokio::net::UdpSocket,
    tx: mpsc::SyncSender<Event>,
    budget: Arc<IngressBudget>,
) {
    let mut buf = vec![0u8; MAX_DATAGRAM];
    loop {
        match socket.recv_from(&mut buf).await {
            Ok((n, from)) => {
                if !budget.try_reserve(n) {
                    continue;
                }
                let event = Event::Datagram {
                    socket: index,
                    from,
                    bytes: buf[..n].to_vec(),
                    at: Instant::now(),
                };
                match tx.try_send(event) {
                    Ok(()) => {}
                    Err(mpsc::TrySendError::Full(_)) => {
                        budget.release(n);
                        budget.count_drop();
                    }
                    Err(mpsc::TrySendError::Disconnected(_)) => return,
                }
            }
            // ICMP errors from an absent peer surface here on some kernels: not fatal.
            Err(e) => debug!(socket = index, error = %e, "receive error"),
        }
    }
}

async fn wait_for_stop(duration: Option<Duration>) {
    let duration_elapsed = async {
        match duration {
            Some(d) => tokio::time::sleep(d).await,
            None => std::future::pending::<()>().await,
        }
    };
    #[cfg(unix)]
    let terminate = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(_) => std::future::pending::<()>().await,
        }
    };
    #[cfg(not(unix))]
    let terminate = std::future::pending::<()>();
    tokio::select! {
        _ = tokio::signal::ctrl_c() => info!("Ctrl-C: shutting down"),
        _ = terminate => info!("SIGTERM: shutting down"),
        _ = duration_elapsed => info!("--duration reached: shutting down"),
    }
}

fn release_loop(
    mut core: Formation,
    start: Instant,
    mut out: Outbound,
    rx: mpsc::Receiver<Event>,
    stats_log_interval: Duration,
    budget: &IngressBudget,
) -> GatewayReport {
    let n_gcs = out.n_gcs;
    tighten_timer_slack();
    realtime_priority();
    let secs = |at: Instant| at.saturating_duration_since(start).as_secs_f64();
    let mut wake_error = DelayHistogram::default();
    let mut next_log = start + stats_log_interval;
    let mut stopping = false;
    while !stopping {
        let deadline = core
            .next_deadline_s()
            .map(|deadline_s| start + Duration::from_secs_f64(deadline_s.max(0.0)));
        let first = match deadline {
            Some(d) if d <= Instant::now() => rx.try_recv().ok(),
            Some(d) => {
                let t = d.saturating_duration_since(Instant::now());
                // Wait for datagrams until just before the deadline, then sleep the rest with
                // clock_nanosleep: a datagram arriving meanwhile waits at most FINAL_SLEEP and
                // keeps its receive timestamp.
                let event = if t > FINAL_SLEEP {
                    match rx.recv_timeout(t - FINAL_SLEEP) {
                        Ok(e) => Some(e),
                        Err(mpsc::RecvTimeoutError::Timeout) => None,
                        Err(mpsc::RecvTimeoutError::Disconnected) => break,
                    }
                } else {
                    None
                };
                if event.is_none() {
                    sleep_until(d);
                    let late = Instant::now().saturating_duration_since(d);
                    wake_error.record_s(late.as_secs_f64());
                }
                event
            }
            None => match rx.recv() {
                Ok(e) => Some(e),
                Err(_) => break,
            },
        };
        // What is due goes out first; datagrams that came during the final sleep keep their
        // receive time, so handing them over a few µs later costs them nothing.
        release_due(&mut core, &mut out, secs(Instant::now()));
        // Everything already waiting goes in before the timers run.
        for event in first
            .into_iter()
            .chain(std::iter::from_fn(|| rx.try_recv().ok()))
        {
            match event {
                Event::Datagram {
                    socket,
                    from,
                    bytes,
                    at,
                } => {
                    budget.release(bytes.len());
                    let peer = if socket < n_gcs {
                        out.record(secs(at), &bytes);
                        Peer::Gcs {
                            endpoint: socket,
                            addr: from,
                        }
                    } else {
                        Peer::Vehicle(from)
                    };
                    core.handle_datagram(secs(at), peer, &bytes);
                    out.flush(&mut core);
                }
                Event::Stop => stopping = true,
            }
        }
        let now_s = secs(Instant::now());
        release_due(&mut core, &mut out, now_s);
        // One vehicle at a time, each at the time it runs, with what fell due meanwhile sent
        // first: in a formation the vehicles' work would otherwise delay each other's frames.
        for index in core.due_at(now_s) {
            let now_s = secs(Instant::now());
            release_due(&mut core, &mut out, now_s);
            core.handle_timeout_of(index, now_s);
            out.flush(&mut core);
        }
        if Instant::now() >= next_log {
            next_log += stats_log_interval;
            let s = out.release_error.summary();
            let w = wake_error.summary();
            info!(
                count = s.count,
                p50_us = format_args!("{:.1}", s.p50_s * 1e6),
                p99_us = format_args!("{:.1}", s.p99_s * 1e6),
                wake_p50_us = format_args!("{:.1}", w.p50_s * 1e6),
                wake_p99_us = format_args!("{:.1}", w.p99_s * 1e6),
                send_failures = out.send_failures,
                "release error (actual − requested)"
            );
        }
    }
    out.record_vehicle(&mut core);
    let mut report = core.report();
    report.release_error = Some(out.release_error.summary());
    for vehicle in &mut report.vehicles {
        vehicle.report.release_error = out
            .release_error_by_vehicle
            .get(&vehicle.sysid)
            .map(DelayHistogram::summary);
    }
    report.timer_wake_error = Some(wake_error.summary());
    report.send_failures = out.send_failures;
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
    report
}

/// Sleeps until `deadline` on CLOCK_MONOTONIC (the clock `Instant` reads on Linux) with an
/// absolute clock_nanosleep, which with 1 ns timer slack wakes within tens of µs.
fn sleep_until(deadline: Instant) {
    let left = deadline.saturating_duration_since(Instant::now());
    if left.is_zero() {
        return;
    }
    let mut now = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes one timespec we own.
    if unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut now) } != 0 {
        std::thread::sleep(left);
        return;
    }
    let total_ns = now.tv_nsec as u128 + left.as_nanos();
    let target = libc::timespec {
        tv_sec: now.tv_sec + (total_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (total_ns % 1_000_000_000) as libc::c_long,
    };
    loop {
        // SAFETY: clock_nanosleep reads `target`; no remainder is asked for with TIMER_ABSTIME.
        let rc = unsafe {
            libc::clock_nanosleep(
                libc::CLOCK_MONOTONIC,
                libc::TIMER_ABSTIME,
                &target,
                std::ptr::null_mut(),
            )
        };
        if rc != libc::EINTR {
            return;
        }
    }
}

/// The release thread's sending side: the sockets and what sending measured.
struct Outbound {
    sockets: Vec<UdpSocket>,
    n_gcs: usize,
    start: Instant,
    release_error: DelayHistogram,
    /// With several vehicles, each one's release error too (empty for one vehicle).
    release_error_by_vehicle: BTreeMap<u8, DelayHistogram>,
    send_failures: u64,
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

    /// Sends everything the core released, recording each frame's lateness. Frames released
    /// together for one ground station share datagrams of up to [`COALESCE_BYTES`] (MAVLink
    /// over UDP allows several frames per datagram; ArduPilot sends so, and QGroundControl,
    /// MAVProxy, pymavlink and MAVSDK parse every frame of a datagram): a burst (a backlog the
    /// link releases at once when its delay drops) then costs the kernel a few datagrams, not
    /// one per frame. Frames for the vehicle go one per datagram, as they came.
    fn flush(&mut self, core: &mut Formation) {
        self.record_vehicle(core);
        // One datagram being filled per ground station (a few stations at most).
        let mut open: Vec<(Peer, Vec<u8>, Vec<SentFrame>)> = Vec::new();
        while let Some(t) = core.poll_transmit() {
            let frame = (t.requested_s, t.vehicle_sysid);
            if matches!(t.dest, Peer::Vehicle(_)) {
                self.send(t.dest, &t.bytes, &[frame]);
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
                self.send(*dest, datagram, frames);
                datagram.clear();
                frames.clear();
            }
            datagram.extend_from_slice(&t.bytes);
            frames.push(frame);
        }
        for (dest, datagram, frames) in open {
            self.send(dest, &datagram, &frames);
        }
    }

    /// One datagram holding `frames` to `dest`.
    fn send(&mut self, dest: Peer, datagram: &[u8], frames: &[SentFrame]) {
        let (socket, addr) = match dest {
            Peer::Gcs { endpoint, addr } => (&self.sockets[endpoint], addr),
            Peer::Vehicle(addr) => (&self.sockets[self.n_gcs], addr),
        };
        match socket.send_to(datagram, addr) {
            Ok(_) => {
                let sent_s = self.start.elapsed().as_secs_f64();
                for &(requested_s, vehicle_sysid) in frames {
                    self.release_error.record_s(sent_s - requested_s);
                    if let Some(h) = self.release_error_by_vehicle.get_mut(&vehicle_sysid) {
                        h.record_s(sent_s - requested_s);
                    }
                }
                if matches!(dest, Peer::Gcs { .. }) {
                    self.record_sent(sent_s, dest, datagram);
                }
            }
            Err(e) => {
                self.send_failures += frames.len() as u64;
                debug!(%addr, error = %e, "send failed");
            }
        }
    }
}

/// A frame inside a datagram: when the core wanted it sent, and whose link it left.
type SentFrame = (f64, u8);

/// Releases everything due at `now_s` and sends it, flushing every [`RELEASE_BATCH`] frames so
/// the first of a long burst does not wait for the last to be processed.
fn release_due(core: &mut Formation, out: &mut Outbound, now_s: f64) {
    let mut batch = 0;
    while core.release_next(now_s) {
        batch += 1;
        if batch == RELEASE_BATCH {
            out.flush(core);
            batch = 0;
        }
    }
    out.flush(core);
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
            n_gcs: 2,
            start: Instant::now(),
            release_error: DelayHistogram::default(),
            release_error_by_vehicle: BTreeMap::new(),
            send_failures: 0,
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
