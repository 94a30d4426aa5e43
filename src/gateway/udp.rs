//! Batched UDP for the gateway's event loop: `recvmmsg` into reused buffers (with the kernel's
//! count of datagrams it dropped for a full receive buffer, `SO_RXQ_OVFL`) and `sendmmsg` of
//! queued datagrams. Plain non-blocking syscalls; the loop decides when to call them.

use std::net::{Ipv4Addr, Ipv6Addr, SocketAddr, SocketAddrV4, SocketAddrV6, UdpSocket};
use std::os::fd::AsRawFd;

/// Datagrams one `recvmmsg` takes at most (a burst at 200k frames/s is ~20 per 100 µs).
pub const RECV_BATCH: usize = 64;
/// Bytes per receive slot: a MAVLink datagram is at most a few frames of ≤ 280 bytes, and a
/// datagram larger than the slot is cut (MSG_TRUNC: counted, not parsed).
pub const RECV_SLOT_BYTES: usize = 4096;
/// Datagrams one `sendmmsg` sends at most.
pub const SEND_BATCH: usize = 64;

/// `SO_RXQ_OVFL` (asm-generic/socket.h): the kernel tags each datagram with the number of
/// datagrams it dropped on the socket so far.
const SO_RXQ_OVFL: libc::c_int = 40;
/// Room for one `SO_RXQ_OVFL` control message (a u32) per datagram.
const CONTROL_BYTES: usize = 32;

/// Asks the kernel to report its receive-buffer drops with each datagram (best effort).
pub fn enable_drop_counter(socket: &UdpSocket) {
    let one: libc::c_int = 1;
    // SAFETY: setsockopt reads one c_int we own, on a socket we own.
    let _ = unsafe {
        libc::setsockopt(
            socket.as_raw_fd(),
            libc::SOL_SOCKET,
            SO_RXQ_OVFL,
            (&one as *const libc::c_int).cast(),
            std::mem::size_of::<libc::c_int>() as libc::socklen_t,
        )
    };
}

/// One received datagram, borrowed from a [`RecvBatch`].
pub struct Received<'a> {
    /// The sender's address.
    pub from: SocketAddr,
    /// The datagram's payload.
    pub bytes: &'a [u8],
}

/// Reused buffers for `recvmmsg` on any socket.
pub struct RecvBatch {
    data: Vec<u8>,
    control: Vec<u8>,
    names: Vec<libc::sockaddr_storage>,
    /// Lengths of the datagrams of the last call.
    lens: Vec<usize>,
    /// Datagrams longer than a slot, cut (seen in the last call).
    pub truncated: u64,
}

impl Default for RecvBatch {
    fn default() -> Self {
        Self::new()
    }
}

impl RecvBatch {
    /// An empty batch with its buffers allocated.
    pub fn new() -> Self {
        // SAFETY: sockaddr_storage, iovec and mmsghdr are plain C structs; all-zero is valid.
        let zero_name: libc::sockaddr_storage = unsafe { std::mem::zeroed() };
        Self {
            data: vec![0; RECV_BATCH * RECV_SLOT_BYTES],
            control: vec![0; RECV_BATCH * CONTROL_BYTES],
            names: vec![zero_name; RECV_BATCH],
            lens: Vec::with_capacity(RECV_BATCH),
            truncated: 0,
        }
    }

    /// Receives what is waiting on `socket` (at most [`RECV_BATCH`] datagrams, never blocking).
    /// Returns how many came, and the kernel's drop counter of the socket if it told one.
    pub fn recv(&mut self, socket: &UdpSocket) -> std::io::Result<(usize, Option<u32>)> {
        // The headers point into `self`: built per call on the stack (no allocation), so the
        // batch holds no raw pointers between calls.
        // SAFETY: iovec and mmsghdr are plain C structs; all-zero is valid for both.
        let mut iovecs: [libc::iovec; RECV_BATCH] = unsafe { std::mem::zeroed() };
        let mut headers: [libc::mmsghdr; RECV_BATCH] = unsafe { std::mem::zeroed() };
        self.lens.clear();
        for (i, (iov, h)) in iovecs.iter_mut().zip(headers.iter_mut()).enumerate() {
            iov.iov_base = self.data[i * RECV_SLOT_BYTES..].as_mut_ptr().cast();
            iov.iov_len = RECV_SLOT_BYTES;
            let hdr = &mut h.msg_hdr;
            hdr.msg_name = (&mut self.names[i] as *mut libc::sockaddr_storage).cast();
            hdr.msg_namelen = std::mem::size_of::<libc::sockaddr_storage>() as libc::socklen_t;
            hdr.msg_iov = iov;
            hdr.msg_iovlen = 1;
            hdr.msg_control = self.control[i * CONTROL_BYTES..].as_mut_ptr().cast();
            hdr.msg_controllen = CONTROL_BYTES as _;
        }
        // SAFETY: `headers` holds RECV_BATCH valid mmsghdrs whose buffers live in `self`.
        let n = unsafe {
            libc::recvmmsg(
                socket.as_raw_fd(),
                headers.as_mut_ptr(),
                RECV_BATCH as libc::c_uint,
                libc::MSG_DONTWAIT,
                std::ptr::null_mut(),
            )
        };
        if n < 0 {
            return Err(std::io::Error::last_os_error());
        }
        let mut drops = None;
        for hdr in &headers[..n as usize] {
            if hdr.msg_hdr.msg_flags & libc::MSG_TRUNC != 0 {
                self.truncated += 1;
            }
            drops = drop_counter(&hdr.msg_hdr).or(drops);
            self.lens.push((hdr.msg_len as usize).min(RECV_SLOT_BYTES));
        }
        Ok((self.lens.len(), drops))
    }

    /// The `i`-th datagram of the last call (`None` past its end or for an unknown family).
    pub fn get(&self, i: usize) -> Option<Received<'_>> {
        let len = *self.lens.get(i)?;
        let from = to_socket_addr(&self.names[i])?;
        Some(Received {
            from,
            bytes: &self.data[i * RECV_SLOT_BYTES..i * RECV_SLOT_BYTES + len],
        })
    }
}

/// The `SO_RXQ_OVFL` counter in a received message's control data.
fn drop_counter(hdr: &libc::msghdr) -> Option<u32> {
    // SAFETY: the CMSG macros walk the control buffer the kernel filled within msg_controllen.
    unsafe {
        let mut cmsg = libc::CMSG_FIRSTHDR(hdr);
        while !cmsg.is_null() {
            if (*cmsg).cmsg_level == libc::SOL_SOCKET && (*cmsg).cmsg_type == SO_RXQ_OVFL {
                return Some(std::ptr::read_unaligned(
                    libc::CMSG_DATA(cmsg).cast::<u32>(),
                ));
            }
            cmsg = libc::CMSG_NXTHDR(hdr, cmsg);
        }
    }
    None
}

fn to_socket_addr(storage: &libc::sockaddr_storage) -> Option<SocketAddr> {
    match storage.ss_family as libc::c_int {
        libc::AF_INET => {
            // SAFETY: the family says the storage holds a sockaddr_in.
            let a =
                unsafe { &*(storage as *const libc::sockaddr_storage).cast::<libc::sockaddr_in>() };
            let ip = Ipv4Addr::from(u32::from_be(a.sin_addr.s_addr));
            Some(SocketAddrV4::new(ip, u16::from_be(a.sin_port)).into())
        }
        libc::AF_INET6 => {
            // SAFETY: the family says the storage holds a sockaddr_in6.
            let a = unsafe {
                &*(storage as *const libc::sockaddr_storage).cast::<libc::sockaddr_in6>()
            };
            let ip = Ipv6Addr::from(a.sin6_addr.s6_addr);
            Some(
                SocketAddrV6::new(
                    ip,
                    u16::from_be(a.sin6_port),
                    a.sin6_flowinfo,
                    a.sin6_scope_id,
                )
                .into(),
            )
        }
        _ => None,
    }
}

fn to_storage(addr: SocketAddr) -> (libc::sockaddr_storage, libc::socklen_t) {
    // SAFETY: all-zero sockaddr_storage is valid; we write one sockaddr_in(6) into its start.
    let mut storage: libc::sockaddr_storage = unsafe { std::mem::zeroed() };
    let len = match addr {
        SocketAddr::V4(a) => {
            let sin = libc::sockaddr_in {
                sin_family: libc::AF_INET as libc::sa_family_t,
                sin_port: a.port().to_be(),
                sin_addr: libc::in_addr {
                    s_addr: u32::from(*a.ip()).to_be(),
                },
                sin_zero: [0; 8],
            };
            // SAFETY: sockaddr_storage is larger than and aligned for sockaddr_in.
            unsafe { std::ptr::write((&mut storage as *mut libc::sockaddr_storage).cast(), sin) };
            std::mem::size_of::<libc::sockaddr_in>()
        }
        SocketAddr::V6(a) => {
            let sin6 = libc::sockaddr_in6 {
                sin6_family: libc::AF_INET6 as libc::sa_family_t,
                sin6_port: a.port().to_be(),
                sin6_flowinfo: a.flowinfo(),
                sin6_addr: libc::in6_addr {
                    s6_addr: a.ip().octets(),
                },
                sin6_scope_id: a.scope_id(),
            };
            // SAFETY: sockaddr_storage is larger than and aligned for sockaddr_in6.
            unsafe { std::ptr::write((&mut storage as *mut libc::sockaddr_storage).cast(), sin6) };
            std::mem::size_of::<libc::sockaddr_in6>()
        }
    };
    (storage, len as libc::socklen_t)
}

/// Datagrams queued for one socket, sent together by `sendmmsg`; each carries a tag `T`
/// (what the sender wants back once the datagram is sent or refused).
pub struct SendQueue<T> {
    /// The datagrams' bytes, back to back; `spans` cuts them.
    data: Vec<u8>,
    spans: Vec<(usize, usize, SocketAddr, T)>,
}

impl<T> Default for SendQueue<T> {
    fn default() -> Self {
        Self {
            data: Vec::new(),
            spans: Vec::new(),
        }
    }
}

/// One datagram's fate in [`SendQueue::send`].
#[derive(Debug)]
pub enum Sent<'a> {
    /// Sent.
    Ok,
    /// Refused by the kernel (full buffer, unreachable peer): skipped, the rest still go.
    Refused(&'a std::io::Error),
}

impl<T> SendQueue<T> {
    /// Queues one datagram to `to`.
    pub fn push(&mut self, to: SocketAddr, datagram: &[u8], tag: T) {
        let start = self.data.len();
        self.data.extend_from_slice(datagram);
        self.spans.push((start, datagram.len(), to, tag));
    }

    /// Whether nothing is queued.
    pub fn is_empty(&self) -> bool {
        self.spans.is_empty()
    }

    /// Number of datagrams queued.
    pub fn len(&self) -> usize {
        self.spans.len()
    }

    /// Sends every queued datagram on `socket` in order, [`SEND_BATCH`] per syscall, tells
    /// `each` what became of every one (with its tag and bytes), and empties the queue.
    pub fn send(&mut self, socket: &UdpSocket, mut each: impl FnMut(&T, &[u8], Sent<'_>)) {
        let mut names = Vec::with_capacity(SEND_BATCH);
        let mut iovecs = Vec::with_capacity(SEND_BATCH);
        let mut headers: Vec<libc::mmsghdr> = Vec::with_capacity(SEND_BATCH);
        let spans = std::mem::take(&mut self.spans);
        let mut spans = spans.into_iter().peekable();
        while spans.peek().is_some() {
            let chunk: Vec<_> = spans.by_ref().take(SEND_BATCH).collect();
            let mut at = 0;
            while at < chunk.len() {
                names.clear();
                iovecs.clear();
                headers.clear();
                for &(start, len, to, _) in &chunk[at..] {
                    names.push(to_storage(to));
                    iovecs.push(libc::iovec {
                        iov_base: self.data[start..].as_mut_ptr().cast(),
                        iov_len: len,
                    });
                }
                for i in 0..names.len() {
                    // SAFETY: an all-zero msghdr is valid; its pointers outlive the call below.
                    let mut hdr: libc::msghdr = unsafe { std::mem::zeroed() };
                    hdr.msg_name = (&mut names[i].0 as *mut libc::sockaddr_storage).cast();
                    hdr.msg_namelen = names[i].1;
                    hdr.msg_iov = &mut iovecs[i];
                    hdr.msg_iovlen = 1;
                    headers.push(libc::mmsghdr {
                        msg_hdr: hdr,
                        msg_len: 0,
                    });
                }
                // SAFETY: `headers` holds valid mmsghdrs over buffers we own.
                let n = unsafe {
                    libc::sendmmsg(
                        socket.as_raw_fd(),
                        headers.as_mut_ptr(),
                        headers.len() as libc::c_uint,
                        libc::MSG_DONTWAIT,
                    )
                };
                // sendmmsg stops at the first refused datagram: it fails alone, the rest go on.
                let sent = n.max(0) as usize;
                for _ in 0..sent {
                    let (start, len, _, tag) = &chunk[at];
                    each(tag, &self.data[*start..start + len], Sent::Ok);
                    at += 1;
                }
                if sent < names.len() {
                    let error = std::io::Error::last_os_error();
                    let (start, len, _, tag) = &chunk[at];
                    each(tag, &self.data[*start..start + len], Sent::Refused(&error));
                    at += 1;
                }
            }
        }
        self.data.clear();
    }
}
#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_batch_goes_out_and_comes_back_in_order_with_senders() {
        let rx = UdpSocket::bind("127.0.0.1:0").unwrap();
        let tx = UdpSocket::bind("127.0.0.1:0").unwrap();
        enable_drop_counter(&rx);
        let to = rx.local_addr().unwrap();
        let mut queue = SendQueue::default();
        for i in 0..100u8 {
            queue.push(to, &vec![i; usize::from(i) + 1], i);
        }
        let mut told = Vec::new();
        queue.send(&tx, |tag, bytes, sent| {
            assert!(matches!(sent, Sent::Ok), "{sent:?}");
            assert_eq!(bytes.len(), usize::from(*tag) + 1);
            told.push(*tag);
        });
        assert_eq!(told, (0..100).collect::<Vec<u8>>());
        assert!(queue.is_empty());
        let mut batch = RecvBatch::new();
        let mut got = Vec::new();
        while got.len() < 100 {
            let (n, _) = batch.recv(&rx).unwrap();
            assert!(n <= RECV_BATCH);
            for i in 0..n {
                let r = batch.get(i).unwrap();
                assert_eq!(r.from, tx.local_addr().unwrap());
                got.push(r.bytes.to_vec());
            }
        }
        for (i, d) in got.iter().enumerate() {
            assert_eq!(d, &vec![i as u8; i + 1]);
        }
        // Nothing left: a non-blocking receive says so instead of waiting.
        let err = batch.recv(&rx).unwrap_err();
        assert_eq!(err.kind(), std::io::ErrorKind::WouldBlock);
    }

    #[test]
    fn the_kernel_drop_counter_counts_what_a_full_buffer_refused() {
        let rx = socket2::Socket::new(socket2::Domain::IPV4, socket2::Type::DGRAM, None).unwrap();
        rx.set_recv_buffer_size(4096).unwrap();
        rx.bind(&SocketAddr::from(([127, 0, 0, 1], 0)).into())
            .unwrap();
        let rx: UdpSocket = rx.into();
        enable_drop_counter(&rx);
        let tx = UdpSocket::bind("127.0.0.1:0").unwrap();
        let to = rx.local_addr().unwrap();
        for _ in 0..2000 {
            let _ = tx.send_to(&[0u8; 200], to);
        }
        let mut batch = RecvBatch::new();
        // What was queued before the first drop carries no counter; drain it.
        while batch.recv(&rx).is_ok() {}
        tx.send_to(&[0u8; 200], to).unwrap();
        let (n, drops) = batch.recv(&rx).unwrap();
        assert_eq!(n, 1);
        // A 4 KiB buffer (the kernel doubles it) holds far fewer than 2000 datagrams.
        assert!(drops.is_some_and(|d| d > 1000), "{drops:?}");
    }

    #[test]
    fn addresses_round_trip_both_families() {
        for a in ["127.0.0.1:14550", "[::1]:14551", "10.1.2.3:0"] {
            let addr: SocketAddr = a.parse().unwrap();
            let (storage, _) = to_storage(addr);
            assert_eq!(to_socket_addr(&storage), Some(addr));
        }
    }
}
