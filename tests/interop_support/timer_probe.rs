//! What the machine does to a thread that only sleeps, measured beside a timing test or bench:
//! one thread per CPU, pinned to it, sleeping to absolute 1 ms deadlines one real-time priority
//! above the gateway's event loop (where the process may), records how late it wakes. A
//! hypervisor that takes a CPU away, or the kernel busy on it, makes these late as well as the
//! gateway; a gateway loop that waits on something of its own does not, since they pre-empt it.
//! Shared by `tests/gateway_datapath.rs` and `benches/gateway_bench` (included by path).

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;

/// The probes' real-time priority: one above the gateway loop's SCHED_FIFO 1.
const PROBE_PRIORITY: i32 = 2;
const PERIOD_NS: i64 = 1_000_000;

/// Running timer probes; [`TimerProbes::stop_worst_lateness_s`] ends them.
pub struct TimerProbes {
    done: Arc<AtomicBool>,
    threads: Vec<JoinHandle<i64>>,
}

fn now_ns() -> i64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: writes one timespec we own.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec * 1_000_000_000 + ts.tv_nsec
}

fn probe(cpu: usize, done: &AtomicBool) -> i64 {
    // SAFETY: affinity, scheduler and timer slack of the calling thread, with values we own;
    // a refusal leaves the thread as it was, which is then what is measured.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        libc::CPU_SET(cpu, &mut set);
        libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set);
        let param = libc::sched_param {
            sched_priority: PROBE_PRIORITY,
        };
        libc::sched_setscheduler(0, libc::SCHED_FIFO, &param);
        libc::prctl(libc::PR_SET_TIMERSLACK, 1 as libc::c_ulong, 0, 0, 0);
    }
    let mut worst_ns = 0;
    let mut due_ns = now_ns();
    while !done.load(Ordering::Relaxed) {
        due_ns += PERIOD_NS;
        let due = libc::timespec {
            tv_sec: due_ns / 1_000_000_000,
            tv_nsec: due_ns % 1_000_000_000,
        };
        // SAFETY: reads one timespec we own; TIMER_ABSTIME writes no remainder.
        unsafe {
            libc::clock_nanosleep(
                libc::CLOCK_MONOTONIC,
                libc::TIMER_ABSTIME,
                &due,
                std::ptr::null_mut(),
            )
        };
        let late_ns = now_ns() - due_ns;
        worst_ns = worst_ns.max(late_ns);
        // After a long hiccup, go on from now rather than run to catch up.
        if late_ns > PERIOD_NS {
            due_ns = now_ns();
        }
    }
    worst_ns
}

impl TimerProbes {
    /// One probe per CPU this process may use.
    pub fn start() -> Self {
        let cpus = std::thread::available_parallelism().map_or(1, |n| n.get());
        let done = Arc::new(AtomicBool::new(false));
        let threads = (0..cpus)
            .map(|cpu| {
                let done = done.clone();
                std::thread::spawn(move || probe(cpu, &done))
            })
            .collect();
        Self { done, threads }
    }

    /// Stops the probes; each CPU's worst lateness, s.
    fn stop(self) -> Vec<f64> {
        self.done.store(true, Ordering::Relaxed);
        self.threads
            .into_iter()
            .map(|t| t.join().unwrap_or(0) as f64 * 1e-9)
            .collect()
    }

    /// Stops the probes; the latest any of them woke, s.
    pub fn stop_worst_lateness_s(self) -> f64 {
        self.stop().into_iter().fold(0.0, f64::max)
    }

    /// Stops the probes; the sum over the CPUs of each one's worst lateness, s: what hiccups
    /// can add to a thread that runs on one CPU, then the other (one hiccup on each).
    #[allow(dead_code)] // the stall test's; the bench reports the maximum
    pub fn stop_summed_worst_lateness_s(self) -> f64 {
        self.stop().into_iter().sum()
    }
}
