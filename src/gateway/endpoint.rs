//! Endpoint specifications in mavlink-router / MAVProxy style (`udpout:HOST:PORT`,
//! `udpin:ADDR:PORT`) and the vehicle side (`sim:NAME`, an external vehicle endpoint, or
//! `tlog:FILE`, a captured log played as the vehicle).

use std::fmt;
use std::net::{SocketAddr, ToSocketAddrs};
use std::path::PathBuf;

use super::GatewayError;

/// One UDP endpoint of the gateway.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum UdpEndpoint {
    /// Send to a fixed, listening peer (the gateway's own socket binds an ephemeral port).
    Out(SocketAddr),
    /// Listen on this address; every peer that has sent is served.
    In(SocketAddr),
}

impl UdpEndpoint {
    /// Parses `udpout:HOST:PORT` or `udpin:ADDR:PORT` (host names are resolved once, here).
    pub fn parse(spec: &str) -> Result<Self, GatewayError> {
        let bad = |why: &str| GatewayError::Endpoint {
            spec: spec.to_string(),
            why: why.to_string(),
        };
        let (kind, rest) = spec
            .split_once(':')
            .ok_or_else(|| bad("expected udpout:HOST:PORT or udpin:ADDR:PORT"))?;
        let out = match kind {
            "udpout" | "udp-out" => true,
            "udpin" | "udp-in" => false,
            other => {
                return Err(bad(&format!(
                    "unknown endpoint kind {other:?} (expected udpout or udpin)"
                )));
            }
        };
        let addr = rest
            .to_socket_addrs()
            .map_err(|e| bad(&format!("cannot resolve {rest:?}: {e}")))?
            .next()
            .ok_or_else(|| bad(&format!("{rest:?} resolves to no address")))?;
        Ok(if out { Self::Out(addr) } else { Self::In(addr) })
    }

    /// The address the gateway's socket binds for this endpoint.
    pub fn bind_addr(&self) -> SocketAddr {
        match *self {
            Self::In(addr) => addr,
            Self::Out(peer) if peer.is_ipv4() => SocketAddr::from(([0, 0, 0, 0], 0)),
            Self::Out(_) => SocketAddr::from(([0u16; 8], 0)),
        }
    }
}

impl fmt::Display for UdpEndpoint {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Out(a) => write!(f, "udpout:{a}"),
            Self::In(a) => write!(f, "udpin:{a}"),
        }
    }
}

/// Where the vehicle is.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum VehicleSpec {
    /// The built-in simulated UCAV with this airframe (name or TOML path).
    Sim(String),
    /// An external MAVLink vehicle (SITL, a real autopilot behind a radio bridge).
    External(UdpEndpoint),
    /// A captured log whose vehicle frames the gateway plays as an external vehicle's.
    Tlog(PathBuf),
}

impl VehicleSpec {
    /// Parses a `--vehicle` specification, or says why it is refused.
    pub fn parse(spec: &str) -> Result<Self, GatewayError> {
        if let Some(path) = spec.strip_prefix("tlog:") {
            if path.is_empty() {
                return Err(GatewayError::Endpoint {
                    spec: spec.to_string(),
                    why: "tlog: needs a file, e.g. tlog:flight.tlog".to_string(),
                });
            }
            return Ok(Self::Tlog(PathBuf::from(path)));
        }
        match spec.strip_prefix("sim:") {
            Some("") => Err(GatewayError::Endpoint {
                spec: spec.to_string(),
                why: "sim: needs an airframe name or file, e.g. sim:ucav-a".to_string(),
            }),
            Some(name) => Ok(Self::Sim(name.to_string())),
            None => UdpEndpoint::parse(spec).map(Self::External),
        }
    }
}

impl Default for VehicleSpec {
    fn default() -> Self {
        Self::Sim("ucav-a".to_string())
    }
}

impl fmt::Display for VehicleSpec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Sim(name) => write!(f, "sim:{name}"),
            Self::External(e) => e.fmt(f),
            Self::Tlog(path) => write!(f, "tlog:{}", path.display()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_both_kinds_and_rejects_others() {
        assert_eq!(
            UdpEndpoint::parse("udpout:127.0.0.1:14550").unwrap(),
            UdpEndpoint::Out("127.0.0.1:14550".parse().unwrap())
        );
        let e = UdpEndpoint::parse("udpin:0.0.0.0:14551").unwrap();
        assert_eq!(e, UdpEndpoint::In("0.0.0.0:14551".parse().unwrap()));
        assert_eq!(e.bind_addr(), "0.0.0.0:14551".parse().unwrap());
        assert_eq!(e.to_string(), "udpin:0.0.0.0:14551");
        assert!(UdpEndpoint::parse("tcp:127.0.0.1:5760").is_err());
        assert!(UdpEndpoint::parse("udpout:127.0.0.1").is_err());
        assert!(UdpEndpoint::parse("nonsense").is_err());
    }

    #[test]
    fn vehicle_spec() {
        assert_eq!(
            VehicleSpec::parse("sim:ucav-b").unwrap(),
            VehicleSpec::Sim("ucav-b".into())
        );
        assert!(matches!(
            VehicleSpec::parse("udpin:127.0.0.1:14560").unwrap(),
            VehicleSpec::External(UdpEndpoint::In(_))
        ));
        assert!(VehicleSpec::parse("sim:").is_err());
        let log = VehicleSpec::parse("tlog:data/x.tlog").unwrap();
        assert_eq!(log, VehicleSpec::Tlog(PathBuf::from("data/x.tlog")));
        assert_eq!(log.to_string(), "tlog:data/x.tlog");
        assert!(VehicleSpec::parse("tlog:").is_err());
    }
}
