//! What the load goes through: bare loopback, the plain forwarder, or `ucavlink gateway` with a
//! given link, each started as a child process that reports its bound address in a ready file.

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::Mutex;
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

use serde_json::Value;

use crate::clock::{ProcUsage, proc_usage};

/// The link the gateway runs in a benchmark.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LinkChoice {
    /// No delay, no impairment: the gateway's own forwarding cost.
    Zero,
    /// The paper's link (hold, 0.6 s round trip).
    Paper,
    /// `constant` delay of [`crate::CONSTANT_DELAY_MS`] each way, FIFO.
    Constant,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TargetKind {
    Direct,
    Forwarder,
    /// mavlink-router (C++), when `UCAVLINK_MAVLINK_ROUTER` names its `mavlink-routerd`.
    MavlinkRouter,
    Gateway(LinkChoice),
    /// The same with compensation on (the predictor runs on the ground side of the link).
    GatewayCompensated(LinkChoice),
    /// The gateway with its built-in vehicle at default rates, no load.
    BuiltInVehicle,
    /// `--vehicle sim:ucav-a --count N --pilot paper`: a formation at default rates.
    Formation {
        vehicles: usize,
        link: LinkChoice,
    },
}

impl TargetKind {
    /// The longest one-way delay the target adds on purpose (for draining a run).
    pub fn max_delay(&self) -> Duration {
        match self {
            Self::Gateway(LinkChoice::Paper) | Self::GatewayCompensated(LinkChoice::Paper) => {
                Duration::from_millis(700)
            }
            Self::Gateway(LinkChoice::Constant)
            | Self::GatewayCompensated(LinkChoice::Constant) => {
                Duration::from_secs_f64(crate::CONSTANT_DELAY_MS / 1e3)
            }
            _ => Duration::ZERO,
        }
    }
}

/// A running target: where to send load, and the process to measure.
pub struct Target {
    pub name: String,
    pub ingress: SocketAddr,
    child: Mutex<Option<Child>>,
    pid: Option<u32>,
    stats_file: Option<PathBuf>,
    scratch: PathBuf,
}

static SCRATCH_SEQ: AtomicU32 = AtomicU32::new(0);

fn scratch_dir() -> std::io::Result<PathBuf> {
    let n = SCRATCH_SEQ.fetch_add(1, Ordering::Relaxed);
    let dir = std::env::temp_dir().join(format!("ucavlink-bench-{}-{n}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    Ok(dir)
}

fn other(msg: String) -> std::io::Error {
    std::io::Error::other(msg)
}

/// Waits for `path` to hold JSON (the child writes it once its sockets are bound).
fn wait_ready(path: &Path, child: &mut Child, what: &str) -> std::io::Result<Value> {
    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        if let Ok(text) = std::fs::read_to_string(path)
            && let Ok(v) = serde_json::from_str::<Value>(&text)
        {
            return Ok(v);
        }
        if let Some(status) = child.try_wait()? {
            return Err(other(format!(
                "{what} exited before it was ready: {status}"
            )));
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            return Err(other(format!(
                "{what} wrote no ready file {path:?} in 20 s"
            )));
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// The first socket address (port ≠ 0) under a key whose path mentions `key`.
pub fn find_addr(v: &Value, key: &str, path_has_key: bool) -> Option<SocketAddr> {
    match v {
        Value::String(s) if path_has_key => {
            let bare = s.rsplit_once("udpin:").map_or(s.as_str(), |(_, a)| a);
            bare.parse::<SocketAddr>().ok().filter(|a| a.port() != 0)
        }
        Value::Object(map) => map.iter().find_map(|(k, inner)| {
            find_addr(inner, key, path_has_key || k.to_lowercase().contains(key))
        }),
        Value::Array(items) => items.iter().find_map(|i| find_addr(i, key, path_has_key)),
        _ => None,
    }
}

impl Target {
    pub fn start(kind: TargetKind, sink: SocketAddr) -> std::io::Result<Self> {
        let scratch = scratch_dir()?;
        let ready = scratch.join("ready.json");
        match kind {
            TargetKind::Direct => Ok(Self {
                name: "loopback (no hop)".into(),
                ingress: sink,
                child: Mutex::new(None),
                pid: None,
                stats_file: None,
                scratch,
            }),
            TargetKind::Forwarder => {
                let exe = std::env::current_exe()?;
                let mut child = Command::new(exe)
                    .args(["--forwarder", "127.0.0.1:0", &sink.to_string()])
                    .arg(&ready)
                    .stdin(Stdio::null())
                    .spawn()?;
                let v = wait_ready(&ready, &mut child, "forwarder")?;
                let ingress = find_addr(&v, "listen", false)
                    .ok_or_else(|| other(format!("forwarder ready file without address: {v}")))?;
                Ok(Self::spawned(
                    "tokio forwarder",
                    ingress,
                    child,
                    None,
                    scratch,
                ))
            }
            TargetKind::MavlinkRouter => {
                let exe = mavlink_router()
                    .ok_or_else(|| other("UCAVLINK_MAVLINK_ROUTER is not set".into()))?;
                // It writes no ready file: take a free port, hand it over, and wait until a
                // socket is bound to it.
                let port = std::net::UdpSocket::bind("127.0.0.1:0")?
                    .local_addr()?
                    .port();
                let ingress = SocketAddr::from(([127, 0, 0, 1], port));
                let mut child = Command::new(exe)
                    .args(["-t", "0", "-d", &scratch.display().to_string()])
                    .args(["-c", &scratch.join("none.conf").display().to_string()])
                    .args(["-e", &sink.to_string(), &ingress.to_string()])
                    .stdin(Stdio::null())
                    .stderr(Stdio::null())
                    .spawn()?;
                let deadline = Instant::now() + Duration::from_secs(10);
                while std::net::UdpSocket::bind(ingress).is_ok() {
                    if child.try_wait()?.is_some() || Instant::now() > deadline {
                        let _ = child.kill();
                        return Err(other(format!("mavlink-routerd did not bind {ingress}")));
                    }
                    std::thread::sleep(Duration::from_millis(20));
                }
                Ok(Self::spawned(
                    "mavlink-router",
                    ingress,
                    child,
                    None,
                    scratch,
                ))
            }
            TargetKind::Gateway(link) | TargetKind::GatewayCompensated(link) => {
                let compensate = matches!(kind, TargetKind::GatewayCompensated(_));
                let link_arg = link_argument(link, &scratch)?;
                let args = [
                    "--vehicle",
                    "udpin:127.0.0.1:0",
                    "--link",
                    &link_arg,
                    "--compensate",
                    if compensate { "on" } else { "off" },
                ];
                let name = match link {
                    LinkChoice::Zero => "gateway, zero delay",
                    LinkChoice::Paper => "gateway, paper link",
                    LinkChoice::Constant => "gateway, constant delay",
                };
                let name = if compensate {
                    format!("{name}, compensated")
                } else {
                    name.to_string()
                };
                Self::gateway(&name, &args, sink, scratch, true)
            }
            TargetKind::Formation { vehicles, link } => {
                let link_arg = link_argument(link, &scratch)?;
                let count = vehicles.to_string();
                let args = [
                    "--vehicle",
                    "sim:ucav-a",
                    "--count",
                    &count,
                    "--pilot",
                    "paper",
                    "--link",
                    &link_arg,
                ];
                let name = format!("gateway, {vehicles} built-in vehicles");
                Self::gateway(&name, &args, sink, scratch, false)
            }
            TargetKind::BuiltInVehicle => Self::gateway(
                "gateway, built-in vehicle",
                &["--vehicle", "sim:ucav-a"],
                sink,
                scratch,
                false,
            ),
        }
    }

    /// `ucavlink gateway ARGS --gcs udpout:SINK`; load goes to its vehicle endpoint when
    /// `vehicle_ingress`, else nowhere (the sink address stands in).
    fn gateway(
        name: &str,
        args: &[&str],
        sink: SocketAddr,
        scratch: PathBuf,
        vehicle_ingress: bool,
    ) -> std::io::Result<Self> {
        let ready = scratch.join("ready.json");
        let stats = scratch.join("stats.json");
        let mut child = Command::new(env!("CARGO_BIN_EXE_ucavlink"))
            .arg("gateway")
            .args(args)
            .arg("--gcs")
            .arg(format!("udpout:{sink}"))
            .arg("--ready-file")
            .arg(&ready)
            .arg("--stats")
            .arg(&stats)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .spawn()?;
        let v = wait_ready(&ready, &mut child, "ucavlink gateway")?;
        let ingress = if vehicle_ingress {
            find_addr(&v, "vehicle", false).ok_or_else(|| {
                other(format!("gateway ready file without a vehicle address: {v}"))
            })?
        } else {
            sink
        };
        Ok(Self::spawned(name, ingress, child, Some(stats), scratch))
    }

    /// A target that is the child process `child`, taking load at `ingress`.
    fn spawned(
        name: &str,
        ingress: SocketAddr,
        child: Child,
        stats_file: Option<PathBuf>,
        scratch: PathBuf,
    ) -> Self {
        Self {
            name: name.into(),
            ingress,
            pid: Some(child.id()),
            child: Mutex::new(Some(child)),
            stats_file,
            scratch,
        }
    }

    /// CPU time and peak RSS of the target process so far (`None` for bare loopback).
    pub fn usage(&self) -> Option<ProcUsage> {
        self.pid.and_then(proc_usage)
    }

    /// Stops the process with SIGINT (a clean shutdown writes `--stats`) and reads the stats.
    pub fn stop_and_read_stats(&self) -> Value {
        let Ok(mut guard) = self.child.lock() else {
            return Value::Null;
        };
        if let Some(mut child) = guard.take() {
            // SAFETY: signalling our own child by its pid.
            unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGINT) };
            let deadline = Instant::now() + Duration::from_secs(10);
            while child.try_wait().ok().flatten().is_none() && Instant::now() < deadline {
                std::thread::sleep(Duration::from_millis(20));
            }
            let _ = child.kill();
            let _ = child.wait();
        }
        self.stats_file
            .as_ref()
            .and_then(|p| std::fs::read_to_string(p).ok())
            .and_then(|t| serde_json::from_str(&t).ok())
            .unwrap_or(Value::Null)
    }
}

impl Drop for Target {
    fn drop(&mut self) {
        if let Ok(mut guard) = self.child.lock()
            && let Some(mut child) = guard.take()
        {
            let _ = child.kill();
            let _ = child.wait();
        }
        let _ = std::fs::remove_dir_all(&self.scratch);
    }
}

/// `UCAVLINK_MAVLINK_ROUTER`: a `mavlink-routerd` binary to compare with (built from
/// mavlink-router's source; see docs/benchmarks.md), or `None`.
pub fn mavlink_router() -> Option<PathBuf> {
    std::env::var_os("UCAVLINK_MAVLINK_ROUTER")
        .map(PathBuf::from)
        .filter(|p| p.is_file())
}

/// The `--link` argument for a choice: a built-in name, or a TOML file written to `dir`.
fn link_argument(link: LinkChoice, dir: &Path) -> std::io::Result<String> {
    let toml = match link {
        LinkChoice::Paper => return Ok("paper".into()),
        LinkChoice::Zero => return Ok("zero".into()),
        LinkChoice::Constant => format!(
            "[link]\nname = \"constant\"\ndescription = \"benchmark: constant delay each way, FIFO\"\n\
             [uplink]\ndelay = {{ kind = \"constant\", delay_s = {d} }}\n\
             [downlink]\ndelay = {{ kind = \"constant\", delay_s = {d} }}\n",
            d = crate::CONSTANT_DELAY_MS / 1e3
        ),
    };
    let path = dir.join("link.toml");
    std::fs::write(&path, toml)?;
    Ok(path.display().to_string())
}

/// Release error p50/p99/max in µs from the gateway's stats JSON (`None` when it reports
/// none): the first object under a key mentioning "release" with p50 and p99 fields.
pub fn release_error_summary(stats: &Value) -> Option<(f64, f64, f64)> {
    fn walk(v: &Value, under_release: bool) -> Option<(f64, f64, f64)> {
        let map = v.as_object()?;
        if under_release {
            let field = |names: &[&str]| {
                names.iter().find_map(|n| {
                    map.get(*n)
                        .and_then(Value::as_f64)
                        .map(|x| (n.to_string(), x))
                })
            };
            if let (Some((n50, p50)), Some((_, p99))) = (
                field(&["p50_us", "p50_s", "p50"]),
                field(&["p99_us", "p99_s", "p99"]),
            ) {
                let scale = if n50.ends_with("_s") { 1e6 } else { 1.0 };
                let max = field(&["max_us", "max_s", "max"]).map_or(f64::NAN, |(_, m)| m);
                return Some((p50 * scale, p99 * scale, max * scale));
            }
        }
        map.iter()
            .find_map(|(k, inner)| walk(inner, under_release || k.contains("release")))
    }
    walk(stats, false)
}
