//! The event loop's waiting: one `epoll` over the sockets, a `timerfd` armed at the next
//! deadline (an hrtimer: it fires on time without the slack `epoll_wait`'s own timeout has),
//! and an `eventfd` that SIGINT/SIGTERM write, so a signal wakes the loop like any event.

use std::os::fd::{AsRawFd, FromRawFd, OwnedFd, RawFd};
use std::sync::atomic::{AtomicI32, Ordering};

/// What woke the loop (several at once are possible).
#[derive(Debug, Default, Clone, Copy)]
pub struct Ready {
    /// Bit i: socket i is readable (at most 64 sockets are watched).
    pub sockets: u64,
    /// The deadline timer fired.
    pub timer: bool,
    /// SIGINT (2) or SIGTERM (15) arrived.
    pub signal: Option<i32>,
}

const TOKEN_TIMER: u64 = u64::MAX;
const TOKEN_SIGNAL: u64 = u64::MAX - 1;
/// Sockets the poller can watch (bits of [`Ready::sockets`]).
pub const MAX_SOCKETS: usize = 64;

/// The eventfd the signal handler writes to (−1: none), and the last signal caught.
static SIGNAL_FD: AtomicI32 = AtomicI32::new(-1);
static LAST_SIGNAL: AtomicI32 = AtomicI32::new(0);

extern "C" fn on_signal(signal: libc::c_int) {
    LAST_SIGNAL.store(signal, Ordering::SeqCst);
    let fd = SIGNAL_FD.load(Ordering::SeqCst);
    if fd >= 0 {
        // SAFETY: write(2) is async-signal-safe; 8 bytes from a local u64 to an eventfd.
        let one: u64 = 1;
        let _ = unsafe { libc::write(fd, (&one as *const u64).cast(), 8) };
    }
}

/// The event loop's wait: epoll over the sockets, a timerfd and a signal eventfd.
pub struct Poller {
    epoll: OwnedFd,
    timer: OwnedFd,
    signal: OwnedFd,
    /// The absolute CLOCK_MONOTONIC time the timer is armed for (ns), to skip re-arming.
    armed_ns: Option<u64>,
    events: Vec<libc::epoll_event>,
}

fn check(rc: libc::c_int, what: &str) -> std::io::Result<libc::c_int> {
    if rc < 0 {
        let e = std::io::Error::last_os_error();
        return Err(std::io::Error::new(e.kind(), format!("{what}: {e}")));
    }
    Ok(rc)
}

/// Nanoseconds on CLOCK_MONOTONIC (the clock the timer and `Instant` use on Linux).
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes one timespec we own; CLOCK_MONOTONIC always exists.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

impl Poller {
    /// Watches `sockets` (readable), the timer and the stop signals.
    pub fn new(sockets: &[RawFd]) -> std::io::Result<Self> {
        if sockets.len() > MAX_SOCKETS {
            return Err(std::io::Error::other(format!(
                "{} sockets: at most {MAX_SOCKETS}",
                sockets.len()
            )));
        }
        // SAFETY: plain fd-creating syscalls; each result is checked before it is owned.
        let (epoll, timer, signal) = unsafe {
            let epoll = check(libc::epoll_create1(libc::EPOLL_CLOEXEC), "epoll_create1")?;
            let epoll = OwnedFd::from_raw_fd(epoll);
            let timer = check(
                libc::timerfd_create(
                    libc::CLOCK_MONOTONIC,
                    libc::TFD_NONBLOCK | libc::TFD_CLOEXEC,
                ),
                "timerfd_create",
            )?;
            let timer = OwnedFd::from_raw_fd(timer);
            let signal = check(
                libc::eventfd(0, libc::EFD_NONBLOCK | libc::EFD_CLOEXEC),
                "eventfd",
            )?;
            (epoll, timer, OwnedFd::from_raw_fd(signal))
        };
        let poller = Self {
            epoll,
            timer,
            signal,
            armed_ns: None,
            events: Vec::with_capacity(MAX_SOCKETS + 2),
        };
        for (i, fd) in sockets.iter().enumerate() {
            poller.add(*fd, i as u64)?;
        }
        poller.add(poller.timer.as_raw_fd(), TOKEN_TIMER)?;
        poller.add(poller.signal.as_raw_fd(), TOKEN_SIGNAL)?;
        Ok(poller)
    }

    fn add(&self, fd: RawFd, token: u64) -> std::io::Result<()> {
        let mut event = libc::epoll_event {
            events: libc::EPOLLIN as u32,
            u64: token,
        };
        // SAFETY: epoll_ctl reads one epoll_event we own.
        let rc =
            unsafe { libc::epoll_ctl(self.epoll.as_raw_fd(), libc::EPOLL_CTL_ADD, fd, &mut event) };
        check(rc, "epoll_ctl").map(|_| ())
    }

    /// Routes SIGINT and SIGTERM to this poller (the last poller created gets them).
    pub fn catch_stop_signals(&self) {
        SIGNAL_FD.store(self.signal.as_raw_fd(), Ordering::SeqCst);
        for signal in [libc::SIGINT, libc::SIGTERM] {
            // SAFETY: installs a handler that only does async-signal-safe work.
            unsafe {
                let mut action: libc::sigaction = std::mem::zeroed();
                action.sa_sigaction = on_signal as *const () as libc::sighandler_t;
                action.sa_flags = libc::SA_RESTART;
                libc::sigemptyset(&mut action.sa_mask);
                libc::sigaction(signal, &action, std::ptr::null_mut());
            }
        }
    }

    /// Arms the timer for `deadline_ns` (absolute CLOCK_MONOTONIC), or disarms it.
    pub fn arm(&mut self, deadline_ns: Option<u64>) -> std::io::Result<()> {
        if deadline_ns == self.armed_ns {
            return Ok(());
        }
        // 0 disarms a timerfd: a deadline at 0 is long past, so 1 ns does the same job.
        let ns = deadline_ns.map_or(0, |d| d.max(1));
        let spec = libc::itimerspec {
            it_interval: libc::timespec {
                tv_sec: 0,
                tv_nsec: 0,
            },
            it_value: libc::timespec {
                tv_sec: (ns / 1_000_000_000) as libc::time_t,
                tv_nsec: (ns % 1_000_000_000) as libc::c_long,
            },
        };
        // SAFETY: timerfd_settime reads one itimerspec we own.
        let rc = unsafe {
            libc::timerfd_settime(
                self.timer.as_raw_fd(),
                libc::TFD_TIMER_ABSTIME,
                &spec,
                std::ptr::null_mut(),
            )
        };
        check(rc, "timerfd_settime")?;
        self.armed_ns = deadline_ns;
        Ok(())
    }

    /// Waits for a socket, the timer or a signal; `block` false only looks.
    pub fn wait(&mut self, block: bool) -> std::io::Result<Ready> {
        self.events.clear();
        let capacity = self.events.capacity();
        // SAFETY: epoll_wait writes at most `capacity` events into the vector's spare room.
        let n = unsafe {
            libc::epoll_wait(
                self.epoll.as_raw_fd(),
                self.events.as_mut_ptr(),
                capacity as libc::c_int,
                if block { -1 } else { 0 },
            )
        };
        if n < 0 {
            let e = std::io::Error::last_os_error();
            if e.kind() == std::io::ErrorKind::Interrupted {
                return Ok(Ready::default());
            }
            return Err(e);
        }
        // SAFETY: the kernel initialised the first n events.
        unsafe { self.events.set_len(n as usize) };
        let mut ready = Ready::default();
        for event in &self.events {
            match event.u64 {
                TOKEN_TIMER => ready.timer = true,
                TOKEN_SIGNAL => {}
                i => ready.sockets |= 1 << i,
            }
        }
        if ready.timer {
            // Reading clears the expiry; the timer is one-shot, so it must be armed again.
            drain(self.timer.as_raw_fd());
            self.armed_ns = None;
        }
        let signal = LAST_SIGNAL.swap(0, Ordering::SeqCst);
        if signal != 0 {
            drain(self.signal.as_raw_fd());
            ready.signal = Some(signal);
        }
        Ok(ready)
    }
}

impl Drop for Poller {
    fn drop(&mut self) {
        // A signal after this must not write to a closed (or reused) descriptor.
        let _ = SIGNAL_FD.compare_exchange(
            self.signal.as_raw_fd(),
            -1,
            Ordering::SeqCst,
            Ordering::SeqCst,
        );
    }
}

fn drain(fd: RawFd) {
    let mut value = 0u64;
    // SAFETY: reads 8 bytes into a local u64 from a non-blocking timerfd/eventfd.
    let _ = unsafe { libc::read(fd, (&mut value as *mut u64).cast(), 8) };
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::net::UdpSocket;

    #[test]
    fn the_timer_fires_at_its_deadline_not_before() {
        let mut poller = Poller::new(&[]).unwrap();
        let start = monotonic_ns();
        let deadline = start + 20_000_000;
        poller.arm(Some(deadline)).unwrap();
        loop {
            let ready = poller.wait(true).unwrap();
            if ready.timer {
                break;
            }
        }
        assert!(monotonic_ns() >= deadline);
        // One-shot: nothing more is pending.
        assert!(!poller.wait(false).unwrap().timer);
    }

    #[test]
    fn a_readable_socket_is_reported_by_its_index() {
        let a = UdpSocket::bind("127.0.0.1:0").unwrap();
        let b = UdpSocket::bind("127.0.0.1:0").unwrap();
        let mut poller = Poller::new(&[a.as_raw_fd(), b.as_raw_fd()]).unwrap();
        assert_eq!(poller.wait(false).unwrap().sockets, 0);
        UdpSocket::bind("127.0.0.1:0")
            .unwrap()
            .send_to(b"x", b.local_addr().unwrap())
            .unwrap();
        let ready = poller.wait(true).unwrap();
        assert_eq!(ready.sockets, 0b10);
    }
}
