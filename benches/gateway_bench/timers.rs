//! Release-timer experiments with no sockets: packets enter at a fixed rate with a constant
//! delay; each scheduler wakes for every release and records how late it woke and in what order.
//! Compares a dedicated thread (clock_nanosleep, 1 ns slack), one tokio task with `sleep_until`
//! (one ordered queue) and a tokio task spawned per packet.

use std::sync::{Arc, Mutex, mpsc};
use std::thread;
use std::time::Duration;

use crate::clock::{monotonic_ns, set_timer_slack_ns, sleep_until_ns};
use crate::load::LoadSpec;

/// How late releases came and how many passed an earlier packet.
#[derive(Clone, Debug)]
pub struct TimerReport {
    pub scheduler: &'static str,
    pub delay_ms: f64,
    pub lateness_ns: Vec<u64>,
    pub reordered: u64,
}

/// Calls `enter(seq, release_ns)` for each packet of `spec`, paced like the load generator.
fn produce(spec: LoadSpec, delay_ns: u64, mut enter: impl FnMut(u64, u64)) {
    set_timer_slack_ns(1);
    let count = spec.frame_count();
    let interval_ns = 1e9 / spec.rate_per_s;
    let start_ns = monotonic_ns();
    let mut seq = 0;
    let mut wake_ns = start_ns;
    while seq < count {
        let due = (((monotonic_ns() - start_ns) as f64 / interval_ns) as u64 + 1).min(count);
        while seq < due {
            enter(seq, monotonic_ns() + delay_ns);
            seq += 1;
        }
        wake_ns += (interval_ns as u64).max(100_000);
        sleep_until_ns(wake_ns);
    }
}

fn score(scheduler: &'static str, delay_ns: u64, log: &[(u64, u64)]) -> TimerReport {
    let mut highest = None;
    let mut reordered = 0;
    for &(seq, _) in log {
        match highest {
            Some(h) if seq < h => reordered += 1,
            _ => highest = Some(seq),
        }
    }
    TimerReport {
        scheduler,
        delay_ms: delay_ns as f64 / 1e6,
        lateness_ns: log.iter().map(|&(_, late)| late).collect(),
        reordered,
    }
}

/// One thread sleeping with clock_nanosleep(TIMER_ABSTIME) until the head of a FIFO is due;
/// with `realtime`, in SCHED_FIFO (root only) so other processes' load cannot delay its wake-ups.
pub fn dedicated_thread(spec: LoadSpec, delay_ns: u64, realtime: bool) -> TimerReport {
    let (tx, rx) = mpsc::channel::<(u64, u64)>();
    let sleeper = thread::spawn(move || {
        set_timer_slack_ns(1);
        if realtime {
            crate::clock::set_realtime_priority(1);
        }
        let mut log = Vec::new();
        for (seq, release_ns) in rx {
            // The clock read is a vDSO call: a backlog drains without a syscall per packet.
            if release_ns > monotonic_ns() {
                sleep_until_ns(release_ns);
            }
            log.push((seq, monotonic_ns().saturating_sub(release_ns)));
        }
        log
    });
    produce(spec, delay_ns, |seq, release| {
        let _ = tx.send((seq, release));
    });
    drop(tx);
    let log = sleeper.join().unwrap_or_default();
    let name = if realtime {
        "thread+nanosleep+SCHED_FIFO"
    } else {
        "thread+clock_nanosleep"
    };
    score(name, delay_ns, &log)
}

fn tokio_runtime() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_time()
        .build()
        .expect("a tokio runtime")
}

fn instant_of(release_ns: u64, base_ns: u64, base: tokio::time::Instant) -> tokio::time::Instant {
    base + Duration::from_nanos(release_ns.saturating_sub(base_ns))
}

/// One tokio task draining an ordered queue with `sleep_until`.
pub fn tokio_one_queue(spec: LoadSpec, delay_ns: u64) -> TimerReport {
    let runtime = tokio_runtime();
    let (tx, mut rx) = tokio::sync::mpsc::unbounded_channel::<(u64, u64)>();
    let (base, base_ns) = (tokio::time::Instant::now(), monotonic_ns());
    let task = runtime.spawn(async move {
        let mut log = Vec::new();
        while let Some((seq, release_ns)) = rx.recv().await {
            tokio::time::sleep_until(instant_of(release_ns, base_ns, base)).await;
            log.push((seq, monotonic_ns().saturating_sub(release_ns)));
        }
        log
    });
    produce(spec, delay_ns, |seq, release| {
        let _ = tx.send((seq, release));
    });
    drop(tx);
    let log = runtime.block_on(task).unwrap_or_default();
    score("tokio sleep_until, 1 queue", delay_ns, &log)
}

/// A tokio task spawned per packet, each sleeping until its own release.
pub fn tokio_spawn_per_packet(spec: LoadSpec, delay_ns: u64) -> TimerReport {
    let runtime = tokio_runtime();
    let log = Arc::new(Mutex::new(Vec::new()));
    let (base, base_ns) = (tokio::time::Instant::now(), monotonic_ns());
    produce(spec, delay_ns, |seq, release_ns| {
        let log = log.clone();
        runtime.spawn(async move {
            tokio::time::sleep_until(instant_of(release_ns, base_ns, base)).await;
            let late = monotonic_ns().saturating_sub(release_ns);
            if let Ok(mut log) = log.lock() {
                log.push((seq, late));
            }
        });
    });
    thread::sleep(Duration::from_nanos(delay_ns) + Duration::from_millis(100));
    let log = log.lock().map(|l| l.clone()).unwrap_or_default();
    score("tokio spawn per packet", delay_ns, &log)
}
