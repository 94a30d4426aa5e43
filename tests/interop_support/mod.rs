//! Shared by the interop tests: the real `ucavlink gateway` as a child process (ephemeral
//! ports, read back from its ready file), the Python scripts of `tools/interop/`, and the skip
//! rule — without `UCAVLINK_PYTHON` (set by `tools/check`) every interop test passes with a
//! `UCAVLINK-SKIP:` notice, so plain `cargo test` works on a machine without the Python tools,
//! while `tools/check`, which installs them, fails on any such notice.
#![allow(dead_code)]

pub mod timer_probe;

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

use serde_json::Value;
use ucavlink::proto::{self, Chunk};
use ucavlink_dialect::ucav::MavMessage;

pub const SCRIPTS: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tools/interop");

/// The marker every skipped test prints, `UCAVLINK-SKIP: KIND: TEST: REASON`; `tools/check`
/// greps for it (KIND `python`: no `UCAVLINK_PYTHON`; `netns`: `unshare -n` refused).
pub const SKIP_MARKER: &str = "UCAVLINK-SKIP:";

/// Says that `test` skipped (or skipped part of itself) and why. The notice goes straight to
/// stderr: libtest captures `println!`/`eprintln!` of passing tests, which would hide it.
pub fn report_skip(kind: &str, test: &str, reason: &str) {
    let _ = writeln!(std::io::stderr(), "{SKIP_MARKER} {kind}: {test}: {reason}");
}

/// The venv interpreter, or `None` after reporting the skip.
pub fn python_or_skip(test: &str) -> Option<PathBuf> {
    match std::env::var_os("UCAVLINK_PYTHON") {
        Some(p) if !p.is_empty() => Some(PathBuf::from(p)),
        _ => {
            report_skip(
                "python",
                test,
                "UCAVLINK_PYTHON unset (tools/check sets it up)",
            );
            None
        }
    }
}

/// A fresh scratch directory under the system temp dir.
pub fn scratch_dir(tag: &str) -> PathBuf {
    static SEQ: AtomicU32 = AtomicU32::new(0);
    let n = SEQ.fetch_add(1, Ordering::Relaxed);
    let dir = std::env::temp_dir().join(format!("ucavlink-{tag}-{}-{n}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("creating a scratch directory");
    dir
}

/// A running `ucavlink gateway`; killed on drop if the test did not stop it.
pub struct Gateway {
    child: Option<Child>,
    pub ready: Value,
    pub dir: PathBuf,
    stats: PathBuf,
}

impl Gateway {
    /// Starts `ucavlink gateway ARGS --ready-file .. --stats ..` and waits for the ready file.
    /// `args` should bound the run with `--duration` so nothing outlives a failed test.
    pub fn start(tag: &str, args: &[&str]) -> Self {
        let dir = scratch_dir(tag);
        let ready_path = dir.join("ready.json");
        let stats = dir.join("stats.json");
        let log = std::fs::File::create(dir.join("gateway.log")).expect("gateway log file");
        let mut child = Command::new(env!("CARGO_BIN_EXE_ucavlink"))
            .arg("gateway")
            .args(args)
            .arg("--ready-file")
            .arg(&ready_path)
            .arg("--stats")
            .arg(&stats)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(log)
            .spawn()
            .expect("spawning ucavlink gateway");
        let deadline = Instant::now() + Duration::from_secs(30);
        let ready = loop {
            if let Some(v) = std::fs::read_to_string(&ready_path)
                .ok()
                .and_then(|t| serde_json::from_str::<Value>(&t).ok())
            {
                break v;
            }
            if let Ok(Some(status)) = child.try_wait() {
                panic!(
                    "ucavlink gateway {args:?} exited before it was ready ({status}):\n{}",
                    read_log(&dir)
                );
            }
            assert!(
                Instant::now() < deadline,
                "ucavlink gateway {args:?} wrote no ready file in 30 s:\n{}",
                read_log(&dir)
            );
            std::thread::sleep(Duration::from_millis(20));
        };
        Self {
            child: Some(child),
            ready,
            dir,
            stats,
        }
    }

    /// The bound address of the `index`-th `--gcs` endpoint, as `127.0.0.1:PORT`.
    pub fn gcs_addr(&self, index: usize) -> String {
        let local = self.ready["gcs"][index]["local"]
            .as_str()
            .unwrap_or_else(|| panic!("ready file without gcs[{index}].local: {}", self.ready));
        let port = local
            .rsplit(':')
            .next()
            .unwrap_or_else(|| panic!("no port in {local:?}"));
        format!("127.0.0.1:{port}")
    }

    /// Stops it with SIGINT (a clean shutdown writes the statistics) and returns them.
    pub fn stop(&mut self) -> Value {
        if let Some(mut child) = self.child.take() {
            // SAFETY: signalling our own child process by its pid.
            unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGINT) };
            // (a clean stop takes well under a second; a loaded CI host once took over 10 s)
            let deadline = Instant::now() + Duration::from_secs(30);
            while child.try_wait().ok().flatten().is_none() && Instant::now() < deadline {
                std::thread::sleep(Duration::from_millis(20));
            }
            let _ = child.kill();
            let _ = child.wait();
        }
        std::fs::read_to_string(&self.stats)
            .ok()
            .and_then(|t| serde_json::from_str(&t).ok())
            .unwrap_or_else(|| panic!("no statistics written:\n{}", read_log(&self.dir)))
    }
}

impl Drop for Gateway {
    fn drop(&mut self) {
        if let Some(mut child) = self.child.take() {
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

fn read_log(dir: &Path) -> String {
    let text = std::fs::read_to_string(dir.join("gateway.log")).unwrap_or_default();
    let start = text.len().saturating_sub(4000);
    text[text.floor_char_boundary(start)..].to_string()
}

/// Runs `tools/interop/SCRIPT ARGS` with the venv interpreter and returns its `RESULT` JSON;
/// panics with its output when it fails, times out, or prints no result.
pub fn run_script(python: &Path, script: &str, args: &[&str], timeout: Duration) -> Value {
    let mut child = Command::new(python)
        .arg(Path::new(SCRIPTS).join(script))
        .args(args)
        .current_dir(SCRIPTS)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("starting {script} with {python:?}: {e}"));
    let deadline = Instant::now() + timeout;
    while child.try_wait().ok().flatten().is_none() {
        if Instant::now() > deadline {
            let _ = child.kill();
            break;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let output = child.wait_with_output().expect("collecting script output");
    let stdout = String::from_utf8_lossy(&output.stdout);
    let stderr = String::from_utf8_lossy(&output.stderr);
    let result = stdout
        .lines()
        .rev()
        .find_map(|l| l.strip_prefix("RESULT "))
        .and_then(|j| serde_json::from_str::<Value>(j).ok());
    match result {
        Some(v) if output.status.success() && v["ok"] == Value::Bool(true) => v,
        _ => panic!(
            "{script} {args:?} failed ({}):\n--- stdout\n{stdout}\n--- stderr\n{stderr}",
            output.status
        ),
    }
}

/// Starts a gateway with `gateway_args`, runs `script` against it with `script_args` (where
/// `{gcs}` stands for the first ground-station endpoint's `127.0.0.1:PORT` and `{dir}` for the
/// gateway's scratch directory), stops the gateway; returns the script's result and the
/// gateway's statistics.
pub fn run_against_gateway(
    python: &Path,
    tag: &str,
    gateway_args: &[&str],
    script: &str,
    script_args: &[&str],
) -> (Value, Value) {
    let mut gw = Gateway::start(tag, gateway_args);
    let (gcs, dir) = (gw.gcs_addr(0), gw.dir.display().to_string());
    let args: Vec<String> = script_args
        .iter()
        .map(|a| a.replace("{gcs}", &gcs).replace("{dir}", &dir))
        .collect();
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let result = run_script(python, script, &args, Duration::from_secs(60));
    (result, gw.stop())
}

/// A number from a JSON path, or a panic naming the path and the document.
pub fn num(v: &Value, path: &[&str]) -> f64 {
    let mut at = v;
    for key in path {
        at = &at[*key];
    }
    at.as_f64()
        .unwrap_or_else(|| panic!("no number at {path:?} in {v}"))
}

/// Every decodable message in the datagrams arriving on `socket` before `until`, with
/// (sysid, compid); stops early when `keep_going` says so.
pub fn receive_until(
    socket: &std::net::UdpSocket,
    until: Instant,
    mut keep_going: impl FnMut(u8, u8, &MavMessage) -> bool,
) {
    let mut buf = [0u8; 2048];
    while Instant::now() < until {
        let left = until.saturating_duration_since(Instant::now());
        socket
            .set_read_timeout(Some(left.max(Duration::from_millis(1))))
            .unwrap();
        let Ok((n, _)) = socket.recv_from(&mut buf) else {
            continue;
        };
        for chunk in proto::split(&buf[..n]) {
            if let Chunk::Frame(f) = chunk
                && let Some(msg) = proto::decode(&f)
                && !keep_going(f.sysid(), f.compid(), &msg)
            {
                return;
            }
        }
    }
}
