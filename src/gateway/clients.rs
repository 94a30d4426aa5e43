//! The ground-station client table: fixed `udpout:` peers, and the peers of each `udpin:`
//! endpoint, learned from what they send, expired when idle, followed when they change port.

use std::net::SocketAddr;

/// One ground-station peer the downlink is sent to.
#[derive(Debug, Clone, PartialEq)]
pub struct Client {
    /// Index of the gateway endpoint (socket) this peer talks to.
    pub endpoint: usize,
    /// The peer's address.
    pub addr: SocketAddr,
    /// Fixed `udpout:` peers never expire.
    pub fixed: bool,
    /// Gateway time the peer was last heard, s.
    pub last_heard_s: f64,
    /// Frames received from the peer.
    pub frames_heard: u64,
    /// MAVLink (sysid, compid) of the newest frame from this peer.
    pub mav_id: Option<(u8, u8)>,
}

/// A change to the table, reported so the shell can log it.
#[derive(Debug, Clone, PartialEq)]
pub enum ClientEvent {
    /// A new peer was heard.
    Joined(SocketAddr),
    /// The same ground station (same host and MAVLink id) reappeared on a new port.
    Moved {
        /// The old address.
        from: SocketAddr,
        /// The new address.
        to: SocketAddr,
    },
    /// A learned peer was not heard for the idle timeout and was dropped.
    Expired(SocketAddr),
}

/// The ground-station peers the downlink goes to: fixed ones and those learned from traffic.
#[derive(Debug, Clone)]
pub struct ClientTable {
    clients: Vec<Client>,
    idle_timeout_s: f64,
    /// A periodic sender silent this long that reappears on a new port is the same peer moved.
    moved_after_silence_s: f64,
}

impl ClientTable {
    /// An empty table whose learned peers expire after `idle_timeout_s` of silence.
    pub fn new(idle_timeout_s: f64) -> Self {
        Self {
            clients: Vec::new(),
            idle_timeout_s,
            moved_after_silence_s: 2.5_f64.min(idle_timeout_s),
        }
    }

    /// A fixed `udpout:` destination on endpoint `endpoint`.
    pub fn add_fixed(&mut self, endpoint: usize, addr: SocketAddr) {
        self.clients.push(Client {
            endpoint,
            addr,
            fixed: true,
            last_heard_s: f64::NEG_INFINITY,
            frames_heard: 0,
            mav_id: None,
        });
    }

    /// A datagram from `addr` on a `udpin:` endpoint (or a reply on a `udpout:` one).
    pub fn heard(
        &mut self,
        now_s: f64,
        endpoint: usize,
        addr: SocketAddr,
        mav_id: Option<(u8, u8)>,
    ) -> Option<ClientEvent> {
        if let Some(c) = self
            .clients
            .iter_mut()
            .find(|c| c.endpoint == endpoint && c.addr == addr)
        {
            c.last_heard_s = now_s;
            c.frames_heard += 1;
            c.mav_id = mav_id.or(c.mav_id);
            return None;
        }
        // Followed: a peer on the same host with the same MAVLink id that used to send
        // periodically and has gone silent is the same ground station on a new port (a restart
        // or a NAT rebinding). Two live stations on one host are both kept.
        let silence = self.moved_after_silence_s;
        let moved = self.clients.iter_mut().find(|c| {
            !c.fixed
                && c.endpoint == endpoint
                && c.addr.ip() == addr.ip()
                && mav_id.is_some()
                && c.mav_id == mav_id
                && c.frames_heard >= 2
                && now_s - c.last_heard_s > silence
        });
        if let Some(c) = moved {
            let from = c.addr;
            c.addr = addr;
            c.last_heard_s = now_s;
            c.frames_heard = 1;
            return Some(ClientEvent::Moved { from, to: addr });
        }
        self.clients.push(Client {
            endpoint,
            addr,
            fixed: false,
            last_heard_s: now_s,
            frames_heard: 1,
            mav_id,
        });
        Some(ClientEvent::Joined(addr))
    }

    /// Drops learned peers silent for longer than the idle timeout.
    pub fn expire(&mut self, now_s: f64) -> Vec<ClientEvent> {
        let timeout = self.idle_timeout_s;
        let mut events = Vec::new();
        self.clients.retain(|c| {
            let keep = c.fixed || now_s - c.last_heard_s <= timeout;
            if !keep {
                events.push(ClientEvent::Expired(c.addr));
            }
            keep
        });
        events
    }

    /// When the next learned peer would expire.
    pub fn next_expiry_s(&self) -> Option<f64> {
        self.clients
            .iter()
            .filter(|c| !c.fixed)
            .map(|c| c.last_heard_s + self.idle_timeout_s)
            .min_by(f64::total_cmp)
    }

    /// Every peer, fixed and learned.
    pub fn clients(&self) -> &[Client] {
        &self.clients
    }

    /// Number of learned (not fixed) peers.
    pub fn learned_count(&self) -> usize {
        self.clients.iter().filter(|c| !c.fixed).count()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn addr(port: u16) -> SocketAddr {
        SocketAddr::from(([127, 0, 0, 1], port))
    }

    #[test]
    fn two_clients_served_and_one_expiring_leaves_the_other() {
        let mut t = ClientTable::new(10.0);
        t.add_fixed(0, addr(14550));
        assert_eq!(
            t.heard(0.0, 1, addr(40000), Some((255, 190))),
            Some(ClientEvent::Joined(addr(40000)))
        );
        assert_eq!(
            t.heard(0.5, 1, addr(40001), Some((255, 190))),
            Some(ClientEvent::Joined(addr(40001)))
        );
        assert_eq!(t.clients().len(), 3);
        // Only the second keeps talking.
        for k in 1..=12 {
            t.heard(k as f64, 1, addr(40001), Some((255, 190)));
        }
        let gone = t.expire(12.0);
        assert_eq!(gone, vec![ClientEvent::Expired(addr(40000))]);
        let left: Vec<_> = t.clients().iter().map(|c| c.addr).collect();
        assert_eq!(left, vec![addr(14550), addr(40001)]);
        // Fixed peers never expire.
        assert!(
            t.expire(1e6)
                .iter()
                .all(|e| *e != ClientEvent::Expired(addr(14550)))
        );
    }

    #[test]
    fn port_change_is_followed() {
        let mut t = ClientTable::new(30.0);
        for k in 0..5 {
            t.heard(k as f64, 0, addr(40000), Some((255, 190)));
        }
        // Silent for 4 s, then the same station appears on a new port.
        let ev = t.heard(8.0, 0, addr(40500), Some((255, 190)));
        assert_eq!(
            ev,
            Some(ClientEvent::Moved {
                from: addr(40000),
                to: addr(40500)
            })
        );
        assert_eq!(t.clients().len(), 1);
        assert_eq!(t.clients()[0].addr, addr(40500));
    }

    #[test]
    fn live_station_on_same_host_is_not_taken_for_a_move() {
        let mut t = ClientTable::new(30.0);
        for k in 0..5 {
            t.heard(k as f64, 0, addr(40000), Some((255, 190)));
        }
        // A second station with the same MAVLink id while the first is still live.
        let ev = t.heard(4.5, 0, addr(40500), Some((255, 190)));
        assert_eq!(ev, Some(ClientEvent::Joined(addr(40500))));
        assert_eq!(t.clients().len(), 2);
        // A different id is never a move, however long the silence.
        let ev = t.heard(20.0, 0, addr(40600), Some((1, 1)));
        assert_eq!(ev, Some(ClientEvent::Joined(addr(40600))));
    }
}
