//! ucavlink — a MAVLink flight-link emulator with delay-compensated telemetry.
//!
//! Module map (the core is sans-IO: plain, synchronous, deterministic code fed with time and
//! bytes; only `gateway` touches sockets and clocks):
//!
//! - [`sim`] — the simulated UCAV of the paper's Eq. 1: ISA atmosphere, parametric aerodynamics,
//!   actuator (servo, backlash, dead zone), control augmentation system, trim, RK4, scenarios.
//! - [`link`] — link impairments: delay processes (constant, hold, linear, uniform, normal,
//!   random walk, distance, trace), loss, duplicate, corrupt, rate limit, and the per-direction
//!   ordered release queue; the offline delayed-measurement stream (SPEC 3).
//! - [`estimate`] — predictors behind one interface: none, cv, ca, smith, adaptive-smith, the
//!   causal RBF observer-predictor (Eqs. 24, 33, 34, 36) and the non-causal `paper` form.
//! - [`offline`] — the offline experiment: truth + delayed stream + every predictor on one
//!   flight, scoring, `trace.csv` / `summary.json` output and PNG plots.
//! - [`proto`] — MAVLink wire handling: frame views and the datagram splitter, CRC, signing,
//!   the rewriting of altitude/climb fields, the ucav dialect messages.
//! - [`autopilot`] — the built-in vehicle's MAVLink behaviour: heartbeat, streams, commands,
//!   parameters, pilot commands, fed time and frames (sans-IO).
//! - [`gateway`] — the UDP gateway: a sans-IO routing core plus a thin tokio shell.
//! - [`replay`] — tlog reading and writing, offline replay and scoring of captured logs.
//! - [`sweep`] — Monte Carlo campaigns: airframe × link × seed in parallel, shards, merge.

pub mod autopilot;
pub mod estimate;
pub mod gateway;
pub mod link;
pub mod offline;
pub mod proto;
pub mod replay;
pub mod sim;
pub mod sweep;

/// Standard gravity, m/s² (SPEC 2).
pub const G0_M_S2: f64 = 9.80665;
/// Degrees to radians the way the paper converts them (SPEC 6: 57.3).
pub const DEG_PER_RAD_PAPER: f64 = 57.3;
