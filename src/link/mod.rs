//! The emulated link (docs/design.md, "The link"): delay processes, loss, duplicate, corrupt, rate
//! limit, composed per direction, and the ordered release queue the gateway drains. Sans-IO: time
//! is an input.
//!
//! CONTRACT (owned by the link work; other modules rely on these):
//! - `trait DelayProcess: Send { fn delay_s(&mut self, t_s: f64) -> f64; fn max_delay_s(&self)
//!    -> f64; fn observe_range_m(&mut self, _range_m: f64) {} fn peek_delay_s(&self, _t_s: f64)
//!    -> Option<f64> { None } }` (peek: the delay now without drawing, where that is possible).
//! - `LinkProfile::load(name_or_path) -> Result<LinkProfile, LinkError>` (built-ins `paper`,
//!   `zero`, `wsn`, `lossy`: `LinkProfile::builtin_names()`), `LinkProfile::from_toml_str(text,
//!   origin, base_dir)`, fields `name`, `description`, `origin`, `uplink: DirectionConfig`,
//!   `downlink: DirectionConfig`; `profile.round_trip_delay(seed_offset) -> Result<Box<dyn
//!   DelayProcess>, LinkError>` (sum of both directions' delays, for the offline form) and
//!   `profile.max_round_trip_s() -> f64`.
//! - `DelayedStream<const N: usize>` — the offline ȳ(t) = y(s_eff(t)) rule: `new(delay)`,
//!   `push(t_s, [f64; N])`, `delayed(t_s) -> DelayedSample<N> { sample_time_s, values, delay_s }`
//!   (`delay_s` = τ_d(t); the sample's age is `t − sample_time_s`). Ask `delayed` at every
//!   simulation step: s_eff is a running maximum over the steps asked.
//! - `Direction` — one direction of the gateway: `Direction::new(&DirectionConfig, seed_offset)
//!   -> Result<Direction, LinkError>` (seeds shifted exactly as `round_trip_delay` shifts them),
//!   `push(now_s, frame: Vec<u8>, tag: u32) -> PushOutcome` (`Queued { copies, release_s }` or
//!   `Dropped(DropReason)`), `pop_due(now_s) -> Option<Released>` (`Released { frame, tag,
//!   entered_s, requested_release_s }`), `next_release_s() -> Option<f64>`,
//!   `current_delay_s(now_s)`, `observe_range_m(m)`, `queue_len()`, `stats() -> &DirectionStats`
//!   (serde::Serialize: frames/bytes in/out, `dropped.{loss,queue_full,rate}`, duplicated,
//!   corrupted, queue_len/peak, `delay` as `{count, mean_s, p50_s, p90_s, p99_s, max_s}`).
//! - `DelayHistogram` (`record_s`, `quantile_s`, `summary`) is reusable, e.g. for the gateway's
//!   release error.
//!
//! Files: [`rng`] (SplitMix64 and the draws built on it), [`delay`] (the delay processes),
//! [`impair`] (loss, duplicate, corrupt, rate limit), [`direction`] (the release queue and its
//! statistics), [`stats`] (the delay histogram), [`stream`] (the offline delayed stream),
//! [`profile`] (TOML profiles and the built-ins in `configs/links/`).

use std::path::PathBuf;

pub mod delay;
pub mod direction;
pub mod impair;
pub mod profile;
pub mod rng;
pub mod stats;
pub mod stream;

pub use delay::{DelayConfig, DelayProcess};
pub use direction::{
    DEFAULT_QUEUE_LIMIT, Direction, DirectionConfig, DirectionStats, DropCounts, PushOutcome,
    Released,
};
pub use impair::{DropReason, Impairment, ImpairmentConfig};
pub use profile::LinkProfile;
pub use stats::{DelayHistogram, DelaySummary};
pub use stream::{DelayedSample, DelayedStream};

/// Everything that can go wrong building a link from outside input.
#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    /// The TOML did not parse or did not fit the schema (the message names the key).
    #[error("link profile {origin}: {message}")]
    Parse {
        /// The profile (built-in name or file).
        origin: String,
        /// The parser's message.
        message: String,
    },
    /// A value is out of range.
    #[error("link profile {origin}: key `{key}` {message}")]
    Invalid {
        /// The profile (built-in name or file).
        origin: String,
        /// The key, dotted (`uplink.delay.max_s`).
        key: String,
        /// What is wrong with its value.
        message: String,
    },
    /// A link name that is neither a built-in profile nor a file.
    #[error("unknown link `{name}`: not a built-in ({builtins}) and no such file")]
    Unknown {
        /// The name given.
        name: String,
        /// The built-in names, comma-separated.
        builtins: String,
    },
    /// A profile or trace file that cannot be read.
    #[error("reading {}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating system's error.
        source: std::io::Error,
    },
    /// A malformed row of a delay trace CSV.
    #[error("delay trace {}, line {line}: {message}", file.display())]
    Trace {
        /// The trace file.
        file: PathBuf,
        /// The line, from 1.
        line: usize,
        /// What is wrong with it.
        message: String,
    },
}
