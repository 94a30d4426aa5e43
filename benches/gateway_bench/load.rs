//! The UDP load generator and the sink that scores what arrives: paced MAVLink 2 frames carrying
//! a sequence number and their send time, so loss, reordering and latency are measured per frame.

use std::net::{SocketAddr, UdpSocket};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread;
use std::time::Duration;

use mavlink::Message;
use mavlink::dialects::ardupilotmega::MavMessage;

use crate::clock::{monotonic_ns, set_timer_slack_ns, sleep_until_ns};

/// MEMORY_VECT (249): 36 payload bytes nobody interprets, known to every dialect, so the gateway
/// checks its CRC and forwards it without rewriting it.
const LOAD_MSG_ID: u32 = 249;
const LOAD_PAYLOAD_LEN: usize = 36;
/// The load generator's system id: the sink ignores the gateway's own traffic (other sysids).
pub const LOAD_SYSID: u8 = 77;
const V2_HEADER_LEN: usize = 10;
pub const LOAD_FRAME_LEN: usize = V2_HEADER_LEN + LOAD_PAYLOAD_LEN + 2;

/// One MAVLink 2 frame with `seq` and `sent_ns` in the payload's value bytes.
pub fn encode_load_frame(run_id: u16, seq: u64, sent_ns: u64, out: &mut [u8; LOAD_FRAME_LEN]) {
    out.fill(0);
    out[0] = 0xFD;
    out[1] = LOAD_PAYLOAD_LEN as u8;
    out[4] = seq as u8;
    out[5] = LOAD_SYSID;
    out[6] = 1;
    out[7..10].copy_from_slice(&LOAD_MSG_ID.to_le_bytes()[..3]);
    // MEMORY_VECT wire order: address u16 (the run id), ver u8, type u8, value[32].
    out[V2_HEADER_LEN..V2_HEADER_LEN + 2].copy_from_slice(&run_id.to_le_bytes());
    out[V2_HEADER_LEN + 4..V2_HEADER_LEN + 12].copy_from_slice(&seq.to_le_bytes());
    out[V2_HEADER_LEN + 12..V2_HEADER_LEN + 20].copy_from_slice(&sent_ns.to_le_bytes());
    let crc = mavlink::calculate_crc(
        &out[1..V2_HEADER_LEN + LOAD_PAYLOAD_LEN],
        MavMessage::extra_crc(LOAD_MSG_ID),
    );
    out[V2_HEADER_LEN + LOAD_PAYLOAD_LEN..].copy_from_slice(&crc.to_le_bytes());
}

/// Walks the frames of one datagram and yields `(run_id, seq, sent_ns)` of each load frame in it;
/// returns how many frames of any kind it held.
pub fn decode_load_frames(datagram: &[u8], mut each: impl FnMut(u16, u64, u64)) -> u64 {
    let mut frames = 0;
    let mut at = 0;
    while at < datagram.len() {
        let rest = &datagram[at..];
        let frame_len = match rest[0] {
            0xFD if rest.len() >= V2_HEADER_LEN => {
                let signed = rest[2] & 1 != 0;
                V2_HEADER_LEN + rest[1] as usize + 2 + if signed { 13 } else { 0 }
            }
            0xFE if rest.len() >= 6 => 6 + rest[1] as usize + 2,
            _ => {
                at += 1;
                continue;
            }
        };
        if rest.len() < frame_len {
            return frames;
        }
        frames += 1;
        let msg_id = u32::from_le_bytes([rest[7], rest[8], rest[9], 0]);
        if rest[0] == 0xFD && rest[5] == LOAD_SYSID && msg_id == LOAD_MSG_ID && rest[1] >= 20 {
            let p = &rest[V2_HEADER_LEN..];
            let run_id = u16::from_le_bytes([p[0], p[1]]);
            let seq = u64::from_le_bytes(p[4..12].try_into().unwrap_or_default());
            let sent_ns = u64::from_le_bytes(p[12..20].try_into().unwrap_or_default());
            each(run_id, seq, sent_ns);
        }
        at += frame_len;
    }
    frames
}

/// What one paced run sends.
#[derive(Clone, Copy, Debug)]
pub struct LoadSpec {
    pub rate_per_s: f64,
    pub duration_s: f64,
}

impl LoadSpec {
    pub fn frame_count(&self) -> u64 {
        (self.rate_per_s * self.duration_s).round() as u64
    }
}

/// Sends `spec.frame_count()` frames to `target` at the given rate, in small bursts (one every
/// 100 µs at most) so the pacing costs no busy-waiting. Returns the achieved send rate.
pub fn send_paced(socket: &UdpSocket, target: SocketAddr, run_id: u16, spec: LoadSpec) -> f64 {
    set_timer_slack_ns(1);
    let count = spec.frame_count();
    let interval_ns = 1e9 / spec.rate_per_s;
    let tick_ns = (interval_ns as u64).max(100_000);
    let start_ns = monotonic_ns();
    let mut frame = [0u8; LOAD_FRAME_LEN];
    let mut seq = 0;
    let mut wake_ns = start_ns;
    while seq < count {
        let now_ns = monotonic_ns();
        let due = (((now_ns - start_ns) as f64 / interval_ns) as u64 + 1).min(count);
        while seq < due {
            encode_load_frame(run_id, seq, monotonic_ns(), &mut frame);
            // A full socket buffer (ENOBUFS/EAGAIN) is loss at the sender: count it as such.
            let _ = socket.send_to(&frame, target);
            seq += 1;
        }
        wake_ns += tick_ns;
        sleep_until_ns(wake_ns);
    }
    let elapsed_s = (monotonic_ns() - start_ns) as f64 / 1e9;
    count as f64 / elapsed_s.max(1e-9)
}

const SINK_BUFFER_BYTES: i32 = 32 << 20;

/// What the sink saw of one run.
#[derive(Clone, Debug, Default)]
pub struct SinkReport {
    /// Load frames of this run, duplicates included.
    pub received: u64,
    pub unique: u64,
    /// Frames that arrived after a frame sent later than them.
    pub reordered: u64,
    /// Every frame in the datagrams, the target's own traffic included.
    pub all_frames: u64,
    pub latencies_ns: Vec<u64>,
}

/// The receiving side of every run against one target: a bound socket with large buffers.
pub struct Sink {
    socket: UdpSocket,
}

/// A run in progress: a thread scoring the frames of one run id.
pub struct SinkRun {
    stop: Arc<AtomicBool>,
    handle: thread::JoinHandle<SinkReport>,
}

impl Sink {
    pub fn bind() -> std::io::Result<Self> {
        let socket = UdpSocket::bind("127.0.0.1:0")?;
        // Room for the bursts a variable delay releases (~8 k small datagrams per 32 MiB).
        crate::clock::force_socket_buffers(&socket, SINK_BUFFER_BYTES);
        socket.set_read_timeout(Some(Duration::from_millis(20)))?;
        Ok(Self { socket })
    }

    pub fn addr(&self) -> SocketAddr {
        self.socket
            .local_addr()
            .unwrap_or_else(|_| SocketAddr::from(([127, 0, 0, 1], 0)))
    }

    /// Starts scoring frames of `run_id`; `expected` frames size the bookkeeping.
    pub fn start_run(&self, run_id: u16, expected: u64) -> std::io::Result<SinkRun> {
        let socket = self.socket.try_clone()?;
        let stop = Arc::new(AtomicBool::new(false));
        let stop_flag = stop.clone();
        let handle = thread::spawn(move || receive_until(&socket, &stop_flag, run_id, expected));
        Ok(SinkRun { stop, handle })
    }
}

impl SinkRun {
    /// Waits `drain` for stragglers, then stops and returns the report.
    pub fn finish(self, drain: Duration) -> SinkReport {
        thread::sleep(drain);
        self.stop.store(true, Ordering::Relaxed);
        self.handle.join().unwrap_or_default()
    }
}

fn receive_until(socket: &UdpSocket, stop: &AtomicBool, run_id: u16, expected: u64) -> SinkReport {
    set_timer_slack_ns(1);
    let mut report = SinkReport {
        latencies_ns: Vec::with_capacity(expected as usize),
        ..SinkReport::default()
    };
    let mut seen = vec![false; expected as usize];
    let mut highest: Option<u64> = None;
    let mut buf = [0u8; 65536];
    while !stop.load(Ordering::Relaxed) {
        let Ok(n) = socket.recv(&mut buf) else {
            continue;
        };
        let now_ns = monotonic_ns();
        report.all_frames += decode_load_frames(&buf[..n], |run, seq, sent_ns| {
            if run != run_id {
                return;
            }
            report.received += 1;
            if let Some(slot) = seen.get_mut(seq as usize)
                && !*slot
            {
                *slot = true;
                report.unique += 1;
                report.latencies_ns.push(now_ns.saturating_sub(sent_ns));
            }
            match highest {
                Some(h) if seq < h => report.reordered += 1,
                _ => highest = Some(seq),
            }
        });
    }
    report
}

/// A UDP socket on 127.0.0.1:0 with 4 MiB buffers (SO_*BUFFORCE as root, past rmem_max).
pub fn bind_loopback_large_buffers() -> std::io::Result<UdpSocket> {
    bind_loopback_large_buffers_at(SocketAddr::from(([127, 0, 0, 1], 0)))
}

pub fn bind_loopback_large_buffers_at(addr: SocketAddr) -> std::io::Result<UdpSocket> {
    let socket = UdpSocket::bind(addr)?;
    crate::clock::force_socket_buffers(&socket, 4 << 20);
    Ok(socket)
}

/// Percentile (0–100) of a sample, nearest rank; `None` when empty.
pub fn percentile(sorted: &[u64], pct: f64) -> Option<u64> {
    if sorted.is_empty() {
        return None;
    }
    let rank = ((pct / 100.0) * sorted.len() as f64).ceil() as usize;
    Some(sorted[rank.clamp(1, sorted.len()) - 1])
}
