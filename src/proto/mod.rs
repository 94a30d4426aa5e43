//! MAVLink on the wire: frame views over raw bytes and the datagram splitter, CRC checks,
//! MAVLink 2 signing, the rewriting of altitude/climb fields, encoding of emitted messages.
//!
//! CONTRACT (owned by the proto work; other modules rely on these):
//! - `FrameView<'a>` over one raw v1/v2 frame: `version()`, `seq()`, `sysid()`, `compid()`,
//!   `msgid()`, `payload()`, `is_signed()`, `bytes()`;
//! - `split(datagram) -> impl Iterator<Item = Chunk<'_>>` with `Chunk::{Frame, Garbage, Truncated}`;
//! - `check_crc(&FrameView) -> CrcCheck::{Valid, Invalid, UnknownId}`;
//! - `decode(&FrameView) -> Option<ucavlink_dialect::ucav::MavMessage>` and
//!   `decode_ardupilot(&FrameView) -> Option<mavlink::ardupilotmega::MavMessage>`;
//! - `Encoder { sysid, compid, seq }` with `encode(&msg) -> Vec<u8>` (v2) and signing support;
//! - `signing::{SigningKey, SigningVerifier, Signer}`;
//! - `rewrite::rewrite_vertical(frame_bytes, altitude_m, climb_m_s) -> Option<Vec<u8>>`.
