//! Rewriting the altitude and climb fields of the telemetry a ground station shows
//! (GLOBAL_POSITION_INT, VFR_HUD, LOCAL_POSITION_NED, ALTITUDE) with the predicted present
//! state: fields patched in the payload, every other byte kept, a new CRC, re-signed on request.

use ucavlink_dialect::MessageData;

use super::signing::Signer;
use super::{CRC_LEN, CrcCheck, FrameView, IFLAG_SIGNED, Version, check_crc, crc_extra, frame_crc};
use crate::proto::ucav::{
    ALTITUDE_DATA, GLOBAL_POSITION_INT_DATA, LOCAL_POSITION_NED_DATA, VFR_HUD_DATA,
};

/// Is this one of the messages `rewrite_vertical` changes?
pub fn is_vertical_message(msgid: u32) -> bool {
    matches!(
        msgid,
        LOCAL_POSITION_NED_DATA::ID
            | GLOBAL_POSITION_INT_DATA::ID
            | VFR_HUD_DATA::ID
            | ALTITUDE_DATA::ID
    )
}

/// The state written into the frames.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VerticalTarget {
    /// Altitude above mean sea level, m (GLOBAL_POSITION_INT.alt, ALTITUDE.altitude_amsl).
    pub altitude_m: f64,
    /// Climb rate, m/s, positive up (written positive down where the message says so).
    pub climb_m_s: f64,
    /// How this vehicle's other fields relate to those two.
    pub conventions: FieldConventions,
}

/// What each rewritten field means on this vehicle, learned from its own frames, so that a
/// field keeps its meaning (docs/design.md, "MAVLink"): a vehicle that sends VFR_HUD.alt
/// relative to home gets a relative altitude back, one whose climb field has the wrong sign
/// gets the wrong sign back.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct FieldConventions {
    /// MSL altitude of LOCAL_POSITION_NED's origin: z = −(altitude_m − origin), learned from
    /// pairs of the vehicle's frames (see [`local_origin_altitude_m`]). `None`: z is left as
    /// sent and only vz is rewritten.
    pub local_origin_altitude_m: Option<f64>,
    /// VFR_HUD.alt − GLOBAL_POSITION_INT.alt on this vehicle (0 where VFR_HUD is MSL, as
    /// MAVLink says). `None`: VFR_HUD.alt is left as sent and only its climb is rewritten.
    pub vfr_hud_alt_offset_m: Option<f64>,
    /// The vehicle's GLOBAL_POSITION_INT.vz, LOCAL_POSITION_NED.vz or VFR_HUD.climb runs
    /// with the opposite sign to its own altitude.
    pub global_vz_flipped: bool,
    /// The same for LOCAL_POSITION_NED.vz.
    pub local_vz_flipped: bool,
    /// The same for VFR_HUD.climb.
    pub vfr_hud_climb_flipped: bool,
}

/// The MSL altitude of the local NED origin from simultaneous GLOBAL_POSITION_INT.alt (mm) and
/// LOCAL_POSITION_NED.z (m, down).
pub fn local_origin_altitude_m(global_alt_mm: i32, local_z_m: f32) -> f64 {
    global_alt_mm as f64 / 1000.0 + local_z_m as f64
}

/// The payload length before extension fields, i.e. what every sender fills.
fn base_payload_len(msgid: u32) -> Option<usize> {
    match msgid {
        LOCAL_POSITION_NED_DATA::ID => Some(28),
        GLOBAL_POSITION_INT_DATA::ID => Some(28),
        VFR_HUD_DATA::ID => Some(20),
        ALTITUDE_DATA::ID => Some(32),
        _ => None,
    }
}

fn get_i32(p: &[u8], at: usize) -> i32 {
    i32::from_le_bytes([p[at], p[at + 1], p[at + 2], p[at + 3]])
}
fn get_f32(p: &[u8], at: usize) -> f32 {
    f32::from_le_bytes([p[at], p[at + 1], p[at + 2], p[at + 3]])
}
fn put_i32(p: &mut [u8], at: usize, v: i64) {
    let v = v.clamp(i32::MIN as i64, i32::MAX as i64) as i32;
    p[at..at + 4].copy_from_slice(&v.to_le_bytes());
}
fn put_i16(p: &mut [u8], at: usize, v: f64) {
    // `as` saturates at the i16 range.
    p[at..at + 2].copy_from_slice(&(v.round() as i16).to_le_bytes());
}
fn put_f32(p: &mut [u8], at: usize, v: f64) {
    p[at..at + 4].copy_from_slice(&(v as f32).to_le_bytes());
}

/// Patches the vertical fields of a full-length payload (offsets are the wire order: fields
/// sorted by type size, as the round-trip tests against the crate's decoder confirm).
fn patch_payload(msgid: u32, p: &mut [u8], target: &VerticalTarget) {
    let h = target.altitude_m;
    let conv = &target.conventions;
    let signed = |flipped: bool| {
        if flipped {
            -target.climb_m_s
        } else {
            target.climb_m_s
        }
    };
    match msgid {
        GLOBAL_POSITION_INT_DATA::ID => {
            // alt mm @12, relative_alt mm @16 (keeps its offset from alt), vz cm/s down @24.
            let old_alt = get_i32(p, 12) as i64;
            let old_rel = get_i32(p, 16) as i64;
            // Within the field's range first: a finite but absurd prediction (a ground
            // station commanding 1e30 m/s²) must saturate, not overflow the sum below.
            let new_alt = (h * 1000.0)
                .round()
                .clamp(f64::from(i32::MIN), f64::from(i32::MAX)) as i64;
            put_i32(p, 12, new_alt);
            put_i32(p, 16, old_rel + (new_alt - old_alt));
            put_i16(p, 24, -signed(conv.global_vz_flipped) * 100.0);
        }
        VFR_HUD_DATA::ID => {
            // alt m @8, climb m/s up @12.
            if let Some(offset) = conv.vfr_hud_alt_offset_m {
                put_f32(p, 8, h + offset);
            }
            put_f32(p, 12, signed(conv.vfr_hud_climb_flipped));
        }
        LOCAL_POSITION_NED_DATA::ID => {
            // z m down @12, vz m/s down @24.
            if let Some(origin) = conv.local_origin_altitude_m {
                put_f32(p, 12, -(h - origin));
            }
            put_f32(p, 24, -signed(conv.local_vz_flipped));
        }
        ALTITUDE_DATA::ID => {
            // monotonic @8, amsl @12, local @16, relative @20, terrain @24, bottom_clearance @28:
            // every altitude of the vehicle moves by the same shift as amsl; "unknown"
            // sentinels (terrain < -1000, clearance < 0) stay as they are.
            let old_amsl = get_f32(p, 12) as f64;
            put_f32(p, 12, h);
            if old_amsl.is_finite() {
                let shift = h - old_amsl;
                for at in [8, 16, 20] {
                    put_f32(p, at, get_f32(p, at) as f64 + shift);
                }
                let terrain = get_f32(p, 24) as f64;
                if terrain >= -1000.0 {
                    put_f32(p, 24, terrain + shift);
                }
                let clearance = get_f32(p, 28) as f64;
                if clearance >= 0.0 {
                    put_f32(p, 28, (clearance + shift).max(0.0));
                }
            }
        }
        _ => {}
    }
}

/// A copy of `frame` with its altitude/climb fields set to `target`, or `None` when the frame
/// is not one of the four messages, its CRC is not valid, or the target is not finite.
///
/// Kept: version, sequence, system and component ids, compat flags, every other payload byte.
/// A v2 payload is re-truncated of trailing zeros (at least one byte stays), as a sender
/// would; a v1 payload keeps its length. With `signer` (and the time for its timestamp) a v2
/// frame comes out signed; without, a frame that was signed comes out unsigned (its old
/// signature could not match the new bytes).
pub fn rewrite_vertical(
    frame: &FrameView,
    target: &VerticalTarget,
    signer: Option<(&mut Signer, f64)>,
) -> Option<Vec<u8>> {
    let msgid = frame.msgid();
    let base_len = base_payload_len(msgid)?;
    if !target.altitude_m.is_finite()
        || !target.climb_m_s.is_finite()
        || [
            target.conventions.local_origin_altitude_m,
            target.conventions.vfr_hud_alt_offset_m,
        ]
        .iter()
        .flatten()
        .any(|o| !o.is_finite())
        || check_crc(frame) != CrcCheck::Valid
    {
        return None;
    }
    let extra = crc_extra(msgid)?;
    let sent = frame.payload();
    let mut payload = [0u8; 255];
    payload[..sent.len()].copy_from_slice(sent);
    if frame.version() == Version::V1 && sent.len() < base_len {
        return None;
    }
    patch_payload(msgid, &mut payload, target);
    let len = match frame.version() {
        Version::V1 => sent.len(),
        Version::V2 => {
            let filled = sent.len().max(base_len);
            payload[..filled]
                .iter()
                .rposition(|&b| b != 0)
                .map_or(1, |last| last + 1)
        }
    };

    let header_len = frame.header_len();
    let mut out = Vec::with_capacity(header_len + len + CRC_LEN + super::SIGNATURE_LEN);
    out.extend_from_slice(&frame.bytes()[..header_len]);
    out[1] = len as u8;
    if frame.version() == Version::V2 {
        out[2] &= !IFLAG_SIGNED;
    }
    out.extend_from_slice(&payload[..len]);
    let crc = frame_crc(&out[1..], extra);
    out.extend_from_slice(&crc.to_le_bytes());

    match (signer, frame.version()) {
        (Some((signer, unix_time_s)), Version::V2) => {
            let unsigned = FrameView::new(&out).ok()?;
            signer.sign(&unsigned, unix_time_s).ok()
        }
        _ => Some(out),
    }
}
