//! Building the built-in vehicles: one, or the members of a formation.

use crate::autopilot::{AutopilotConfig, SimAutopilot};
use crate::sim::Airframe;

use super::GatewayError;

/// The built-in vehicle with airframe `airframe` (name or file), booting at gateway time 0.
pub fn builtin_vehicle(
    airframe: &str,
    unix_time_at_zero_s: f64,
) -> Result<SimAutopilot, GatewayError> {
    builtin_member(airframe, 1, 0.0, unix_time_at_zero_s)
}

/// Member `sysid` of a formation of built-in vehicles: its own system id, starting
/// `FORMATION_SPACING_M` north of member `sysid − 1` (member 1 is [`builtin_vehicle`]), booting
/// `boot_time_s` after gateway time 0.
pub fn builtin_member(
    airframe: &str,
    sysid: u8,
    boot_time_s: f64,
    unix_time_at_zero_s: f64,
) -> Result<SimAutopilot, GatewayError> {
    let airframe = Airframe::load(airframe)?;
    let config = AutopilotConfig {
        boot_time_s,
        unix_time_at_boot_us: ((unix_time_at_zero_s + boot_time_s).max(0.0) * 1e6) as u64,
        ..AutopilotConfig::formation_member(sysid)
    };
    Ok(SimAutopilot::new(airframe, config)?)
}

/// The boot time of formation member number `index` (0-based), s: spread over one 50 Hz
/// telemetry period by the golden ratio, so N vehicles do not all emit in the same instant
/// (their streams would land on the release thread as one burst every 20 ms).
pub fn formation_boot_offset_s(index: usize) -> f64 {
    const TELEMETRY_PERIOD_S: f64 = 0.02;
    const GOLDEN: f64 = 0.618_033_988_749_895;
    (index as f64 * GOLDEN).fract() * TELEMETRY_PERIOD_S
}
