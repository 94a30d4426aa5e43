//! ucavlink — a MAVLink flight-link emulator with delay-compensated telemetry.
//!
//! Module map (docs/design.md, "Module map"). The core is sans-IO: plain, synchronous,
//! deterministic code fed with time and bytes; only `gateway`'s shell touches sockets and clocks.
//!
//! - [`sim`] — the simulated UCAV of the paper's Eq. 1: ISA atmosphere, parametric aerodynamics,
//!   actuator (servo, backlash, dead zone), control augmentation system, trim, RK4, scenarios.
//! - [`link`] — link impairments: delay processes (constant, hold, linear, uniform, normal,
//!   random walk, distance, trace), loss, duplicate, corrupt, rate limit, and the per-direction
//!   ordered release queue; the offline delayed-measurement stream (docs/design.md, "The link").
//! - [`estimate`] — predictors behind one interface: none, cv, ca, smith, adaptive-smith, the
//!   causal RBF observer-predictor `rbf` (Eqs. 24, 33, 34, 36), `learned` (the default: an
//!   identified discrete-time model forecast over the delay, guarded by a hindcast) and the
//!   non-causal `paper` form (docs/design.md, "Estimation").
//! - [`offline`] — the offline experiment: truth + delayed stream + every predictor on one
//!   flight, scoring, `trace.csv` / `summary.json` output and PNG plots.
//! - [`proto`] — MAVLink wire handling: frame views and the datagram splitter, CRC, signing,
//!   the rewriting of altitude/climb fields, the ucav dialect messages (docs/design.md, "MAVLink").
//! - [`autopilot`] — the built-in vehicle's MAVLink behaviour: heartbeat, streams, commands,
//!   parameters, pilot commands, fed time and frames (sans-IO).
//! - [`gateway`] — the UDP gateway: a sans-IO routing core, a formation of cores, access
//!   control, statistics, tlog recording, and a thin tokio shell.
//! - [`replay`] — tlog reading and writing, the choice of altitude/climb sources, offline replay
//!   and scoring of captured logs, the hindcast guard, paced live replay.
//! - [`sweep`] — Monte Carlo campaigns: airframe × link × seed in parallel, shards, merge.

#![warn(missing_docs)]

pub mod autopilot;
pub mod estimate;
pub mod gateway;
pub mod link;
pub mod offline;
pub mod proto;
pub mod replay;
pub mod sim;
pub mod sweep;

/// Standard gravity, m/s² (docs/design.md, "The simulated vehicle").
pub const G0_M_S2: f64 = 9.80665;
/// Degrees to radians the way the paper converts them (57.3; docs/design.md, "Files and commands").
pub const DEG_PER_RAD_PAPER: f64 = 57.3;
