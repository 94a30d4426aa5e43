//! MAVLink on the wire: frame views over raw bytes and the datagram splitter, CRC checks,
//! MAVLink 2 signing, the rewriting of altitude/climb fields, encoding of emitted messages.
//! Framing is ours (the `mavlink` crate's connections hide sources, drop unknown ids and
//! re-sequence); the crate supplies CRC extras, payload (de)serialisation and the CRC function.
//!
//! CONTRACT (owned by the proto work; other modules rely on these):
//! - `FrameView<'a>` over one raw v1/v2 frame: `version()`, `payload_len()`, `incompat_flags()`,
//!   `compat_flags()`, `seq()`, `sysid()`, `compid()`, `msgid()`, `payload()`, `crc()`,
//!   `signature()`, `is_signed()`, `bytes()`; `FrameView::new(bytes)` checks the framing;
//! - `split(datagram) -> Split<'_>` (an iterator of `Chunk<'_>`) with
//!   `Chunk::{Frame, Garbage, Truncated}`; a `Chunk::Frame` may still carry a bad CRC (a
//!   corrupted frame the caller counts and drops): ask `check_crc`;
//! - `check_crc(&FrameView) -> CrcCheck::{Valid, Invalid, UnknownId}` (ucav + ardupilotmega ids);
//! - `decode(&FrameView) -> Option<ucavlink_dialect::ucav::MavMessage>` and
//!   `decode_ardupilot(&FrameView) -> Option<mavlink::dialects::ardupilotmega::MavMessage>` (CRC-valid
//!   frames only);
//! - `Encoder { sysid, compid, seq }` with `encode(&msg) -> Vec<u8>` (v2), `encode_v1`,
//!   `encode_signed(&msg, &mut Signer, unix_time_s)`;
//! - `signing::{SigningKey, SigningVerifier, Signer}`;
//! - message ids as the dialect spells them, `ucav::UCAV_STATE_DATA::ID` and so on (trait
//!   `MessageData`; the ucav ids are 43000..=43003); never write the ids as literals;
//! - `rewrite::rewrite_vertical(&FrameView, &VerticalTarget, Option<(&mut Signer, f64)>)
//!   -> Option<Vec<u8>>`.

pub mod imu;
pub mod rewrite;
pub mod setpoint;
pub mod signing;
pub mod timesync;

use std::sync::OnceLock;

use mavlink::{MavlinkVersion, Message};
pub use ucavlink_dialect::ucav;

/// Start byte of a MAVLink 1 frame.
pub const STX_V1: u8 = 0xFE;
/// Start byte of a MAVLink 2 frame.
pub const STX_V2: u8 = 0xFD;
/// MAVLink 1 header length including the start byte.
pub const V1_HEADER_LEN: usize = 6;
/// MAVLink 2 header length including the start byte.
pub const V2_HEADER_LEN: usize = 10;
/// Checksum length.
pub const CRC_LEN: usize = 2;
/// MAVLink 2 signature block: link id (1), timestamp (6), signature (6).
pub const SIGNATURE_LEN: usize = 13;
/// The only incompatibility flag MAVLink 2 defines: the frame is signed.
pub const IFLAG_SIGNED: u8 = 0x01;
/// The longest possible frame (signed v2 with a 255-byte payload).
pub const MAX_FRAME_LEN: usize = V2_HEADER_LEN + 255 + CRC_LEN + SIGNATURE_LEN;

/// MAVLink protocol version of a frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Version {
    /// MAVLink 1 (start byte 0xFE).
    V1,
    /// MAVLink 2 (start byte 0xFD).
    V2,
}

impl Version {
    /// Header length in bytes, start byte included.
    pub fn header_len(self) -> usize {
        match self {
            Version::V1 => V1_HEADER_LEN,
            Version::V2 => V2_HEADER_LEN,
        }
    }

    fn to_crate(self) -> MavlinkVersion {
        match self {
            Version::V1 => MavlinkVersion::V1,
            Version::V2 => MavlinkVersion::V2,
        }
    }
}

/// Why some bytes are not exactly one frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    /// The first byte is not a MAVLink start byte.
    #[error("no MAVLink start byte (0xFE/0xFD) at offset 0")]
    NoStartByte,
    /// The buffer ends before the frame does.
    #[error("frame truncated: {have} bytes of {needed}")]
    Truncated {
        /// Bytes the frame needs.
        needed: usize,
        /// Bytes the buffer holds.
        have: usize,
    },
    /// The buffer holds more than one whole frame.
    #[error("{extra} bytes after the end of the frame")]
    TrailingBytes {
        /// Bytes after the end of the frame.
        extra: usize,
    },
}

/// The result of checking a frame's checksum against the known dialects.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum CrcCheck {
    /// The CRC matches.
    Valid,
    /// The CRC does not match: a corrupted frame.
    Invalid,
    /// The message id is in neither the ucav nor the ardupilotmega dialect: no CRC extra.
    UnknownId,
}

/// A thin view over the bytes of one v1 or v2 frame (start byte to the end of the CRC, or of
/// the signature when signed). Nothing is decoded until a field is asked for. Two views are
/// equal when their bytes are.
#[derive(Clone, Copy, Debug)]
pub struct FrameView<'a> {
    bytes: &'a [u8],
    version: Version,
    /// The CRC check already made by `split`, so `check_crc` need not repeat it.
    checked: Option<CrcCheck>,
}

impl PartialEq for FrameView<'_> {
    fn eq(&self, other: &Self) -> bool {
        self.bytes == other.bytes
    }
}
impl Eq for FrameView<'_> {}

/// Length of the frame starting at `bytes[0]` from its header, or what is missing.
pub fn frame_len(bytes: &[u8]) -> Result<(Version, usize), FrameError> {
    let version = match bytes.first() {
        Some(&STX_V1) => Version::V1,
        Some(&STX_V2) => Version::V2,
        _ => return Err(FrameError::NoStartByte),
    };
    let header_len = version.header_len();
    if bytes.len() < 3 {
        return Err(FrameError::Truncated {
            needed: header_len + CRC_LEN,
            have: bytes.len(),
        });
    }
    let payload_len = bytes[1] as usize;
    let signed = version == Version::V2 && bytes[2] & IFLAG_SIGNED != 0;
    let len = header_len + payload_len + CRC_LEN + if signed { SIGNATURE_LEN } else { 0 };
    Ok((version, len))
}

impl<'a> FrameView<'a> {
    /// A view over `bytes`, which must hold exactly one frame.
    pub fn new(bytes: &'a [u8]) -> Result<Self, FrameError> {
        let (view, rest) = Self::parse_prefix(bytes)?;
        if !rest.is_empty() {
            return Err(FrameError::TrailingBytes { extra: rest.len() });
        }
        Ok(view)
    }

    /// A view over a frame whose checksum was checked (valid or of an unknown id) when it
    /// entered this process and whose bytes are unchanged since: [`check_crc`] then answers
    /// without recomputing it (a held frame would otherwise be checked again at its release
    /// and again when decoded). A frame a link corrupted is not one of them.
    pub fn checked_before(bytes: &'a [u8]) -> Result<Self, FrameError> {
        let view = Self::new(bytes)?;
        let check = match crc_extra(view.msgid()) {
            Some(_) => CrcCheck::Valid,
            None => CrcCheck::UnknownId,
        };
        Ok(FrameView {
            checked: Some(check),
            ..view
        })
    }

    /// The frame at the start of `bytes` and the bytes after it.
    pub fn parse_prefix(bytes: &'a [u8]) -> Result<(Self, &'a [u8]), FrameError> {
        let (version, len) = frame_len(bytes)?;
        if bytes.len() < len {
            return Err(FrameError::Truncated {
                needed: len,
                have: bytes.len(),
            });
        }
        let (frame, rest) = bytes.split_at(len);
        Ok((
            FrameView {
                bytes: frame,
                version,
                checked: None,
            },
            rest,
        ))
    }

    /// MAVLink version of the frame.
    pub fn version(&self) -> Version {
        self.version
    }
    /// The payload length field (v2 payloads may be truncated of trailing zeros).
    pub fn payload_len(&self) -> usize {
        self.bytes[1] as usize
    }
    /// MAVLink 2 incompatibility flags (0 for MAVLink 1).
    pub fn incompat_flags(&self) -> u8 {
        match self.version {
            Version::V1 => 0,
            Version::V2 => self.bytes[2],
        }
    }
    /// MAVLink 2 compatibility flags (0 for MAVLink 1).
    pub fn compat_flags(&self) -> u8 {
        match self.version {
            Version::V1 => 0,
            Version::V2 => self.bytes[3],
        }
    }
    /// Sequence number.
    pub fn seq(&self) -> u8 {
        match self.version {
            Version::V1 => self.bytes[2],
            Version::V2 => self.bytes[4],
        }
    }
    /// Sender's MAVLink system id.
    pub fn sysid(&self) -> u8 {
        match self.version {
            Version::V1 => self.bytes[3],
            Version::V2 => self.bytes[5],
        }
    }
    /// Sender's MAVLink component id.
    pub fn compid(&self) -> u8 {
        match self.version {
            Version::V1 => self.bytes[4],
            Version::V2 => self.bytes[6],
        }
    }
    /// Message id.
    pub fn msgid(&self) -> u32 {
        match self.version {
            Version::V1 => self.bytes[5] as u32,
            Version::V2 => u32::from_le_bytes([self.bytes[7], self.bytes[8], self.bytes[9], 0]),
        }
    }
    /// Header length in bytes, start byte included.
    pub fn header_len(&self) -> usize {
        self.version.header_len()
    }
    /// The payload bytes, as sent (MAVLink 2 may trim trailing zeros).
    pub fn payload(&self) -> &'a [u8] {
        let start = self.header_len();
        &self.bytes[start..start + self.payload_len()]
    }
    /// The checksum as sent.
    pub fn crc(&self) -> u16 {
        let at = self.header_len() + self.payload_len();
        u16::from_le_bytes([self.bytes[at], self.bytes[at + 1]])
    }
    /// Whether the frame carries a MAVLink 2 signature.
    pub fn is_signed(&self) -> bool {
        self.incompat_flags() & IFLAG_SIGNED != 0
    }
    /// The 13-byte signature block (link id, 48-bit timestamp, 48-bit signature) when signed.
    pub fn signature(&self) -> Option<&'a [u8]> {
        if self.is_signed() {
            Some(&self.bytes[self.bytes.len() - SIGNATURE_LEN..])
        } else {
            None
        }
    }
    /// The frame exactly as received.
    pub fn bytes(&self) -> &'a [u8] {
        self.bytes
    }
    /// The bytes the checksum covers (after the start byte, up to the end of the payload).
    pub fn crc_input(&self) -> &'a [u8] {
        &self.bytes[1..self.header_len() + self.payload_len()]
    }
}

/// CRC extras of every id of the ucav dialect (common + ucav) and of ardupilotmega, the set the
/// gateway and the tlog reader know. Index = message id (all known ids are below 65536).
fn crc_extra_table() -> &'static [Option<u8>] {
    static TABLE: OnceLock<Vec<Option<u8>>> = OnceLock::new();
    TABLE.get_or_init(|| {
        (0..=u16::MAX as u32)
            .map(|id| {
                if ucav::MavMessage::default_message_from_id(id).is_some() {
                    Some(ucav::MavMessage::extra_crc(id))
                } else if mavlink::dialects::ardupilotmega::MavMessage::default_message_from_id(id)
                    .is_some()
                {
                    Some(mavlink::dialects::ardupilotmega::MavMessage::extra_crc(id))
                } else {
                    None
                }
            })
            .collect()
    })
}

/// The CRC extra byte of a message id, when some dialect we know defines it.
pub fn crc_extra(msgid: u32) -> Option<u8> {
    crc_extra_table().get(msgid as usize).copied().flatten()
}

/// The MAVLink checksum (CRC-16/MCRF4XX: reflected polynomial 0x8408, initial 0xFFFF) of
/// `crc_input` followed by the CRC extra byte. A plain byte-table loop: every frame is encoded
/// by the built-in vehicle and checked on arrival and on the ground side, and the generic
/// `crc-any` digest behind `mavlink::calculate_crc` took about twice the instructions per frame
/// (callgrind, the 100 s paper flight: checksums were 17 % of the flight's instructions).
pub fn frame_crc(crc_input: &[u8], extra: u8) -> u16 {
    let step = |crc: u16, byte: u8| (crc >> 8) ^ CRC_TABLE[usize::from((crc as u8) ^ byte)];
    step(crc_input.iter().fold(0xFFFF, |crc, &b| step(crc, b)), extra)
}

/// CRC-16/MCRF4XX of every byte value, for [`frame_crc`].
static CRC_TABLE: [u16; 256] = {
    let mut table = [0u16; 256];
    let mut i = 0;
    while i < 256 {
        let mut crc = i as u16;
        let mut bit = 0;
        while bit < 8 {
            crc = if crc & 1 != 0 {
                (crc >> 1) ^ 0x8408
            } else {
                crc >> 1
            };
            bit += 1;
        }
        table[i] = crc;
        i += 1;
    }
    table
};

fn compute_crc_check(frame: &FrameView) -> CrcCheck {
    match crc_extra(frame.msgid()) {
        None => CrcCheck::UnknownId,
        Some(extra) if frame_crc(frame.crc_input(), extra) == frame.crc() => CrcCheck::Valid,
        Some(_) => CrcCheck::Invalid,
    }
}

/// Checks the frame's checksum with the CRC extra of its message id.
///
/// A view made by [`split`] or [`FrameView::checked_before`] answers from what it carries.
pub fn check_crc(frame: &FrameView) -> CrcCheck {
    frame.checked.unwrap_or_else(|| compute_crc_check(frame))
}

/// Recomputes the checksum of a complete frame in `bytes` (after editing its header or payload).
/// Returns false (and leaves the bytes alone) when the framing is broken or the id is unknown.
pub fn fix_crc(bytes: &mut [u8]) -> bool {
    let Ok(view) = FrameView::new(bytes) else {
        return false;
    };
    let Some(extra) = crc_extra(view.msgid()) else {
        return false;
    };
    let at = view.header_len() + view.payload_len();
    let crc = frame_crc(view.crc_input(), extra);
    bytes[at..at + CRC_LEN].copy_from_slice(&crc.to_le_bytes());
    true
}

/// Decodes a CRC-valid frame with the ucav dialect (common + ucav).
pub fn decode(frame: &FrameView) -> Option<ucav::MavMessage> {
    if check_crc(frame) != CrcCheck::Valid {
        return None;
    }
    ucav::MavMessage::parse(frame.version.to_crate(), frame.msgid(), frame.payload()).ok()
}

/// Decodes a CRC-valid frame with ArduPilot's dialect (real vehicles' logs: AHRS, HWSTATUS, ...).
pub fn decode_ardupilot(frame: &FrameView) -> Option<mavlink::dialects::ardupilotmega::MavMessage> {
    if check_crc(frame) != CrcCheck::Valid {
        return None;
    }
    mavlink::dialects::ardupilotmega::MavMessage::parse(
        frame.version.to_crate(),
        frame.msgid(),
        frame.payload(),
    )
    .ok()
}

/// A piece of a datagram (or of any byte stream held in memory).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Chunk<'a> {
    /// One complete frame (its CRC is valid, or its id is unknown, or it is a corrupted frame
    /// that no valid frame overlaps: `check_crc` tells which).
    Frame(FrameView<'a>),
    /// Bytes that start no frame.
    Garbage(&'a [u8]),
    /// A frame cut off by the end of the input (a truncated datagram, or the end of a buffer).
    Truncated(&'a [u8]),
}

/// Splits a datagram into frames, garbage and a truncated tail. See [`Split`].
pub fn split(datagram: &[u8]) -> Split<'_> {
    Split {
        data: datagram,
        pos: 0,
        pending: None,
        valid_scan: None,
    }
}

/// Iterator over the [`Chunk`]s of a byte slice. Allocates nothing.
///
/// Resynchronisation rule: a start byte whose frame would be truncated, has a bad CRC or an
/// unknown id is only taken as a frame when no CRC-valid frame of a known id starts inside it;
/// otherwise it is one garbage byte and the scan goes on at the next byte. So a 0xFE/0xFD inside
/// noise never swallows a following valid frame, and unknown ids and corrupted frames that stand
/// alone still come out as frames (forwarded byte-exact, or counted as CRC failures).
#[derive(Clone, Debug)]
pub struct Split<'a> {
    data: &'a [u8],
    pos: usize,
    pending: Option<(usize, Chunk<'a>)>,
    /// Cache of `next_valid_from`: (scanned from, first CRC-valid known frame at or after it).
    valid_scan: Option<(usize, Option<usize>)>,
}

enum Candidate<'a> {
    Accept(FrameView<'a>),
    Reject,
    Truncated,
}

impl<'a> Split<'a> {
    /// Offset of the next chunk in the input.
    pub fn position(&self) -> usize {
        self.pos
    }

    /// Is there a complete, CRC-valid frame of a known id at `at`?
    fn valid_at(&self, at: usize) -> bool {
        match FrameView::parse_prefix(&self.data[at..]) {
            Ok((view, _)) => {
                (view.version == Version::V1 || view.incompat_flags() & !IFLAG_SIGNED == 0)
                    && compute_crc_check(&view) == CrcCheck::Valid
            }
            Err(_) => false,
        }
    }

    /// First offset ≥ `from` where a CRC-valid frame of a known id starts. Queries come with
    /// non-decreasing `from`, so with the cache every offset is tested at most once.
    fn next_valid_from(&mut self, from: usize) -> Option<usize> {
        if let Some((scanned_from, found)) = self.valid_scan
            && scanned_from <= from
        {
            match found {
                None => return None,
                Some(at) if at >= from => return Some(at),
                Some(_) => {}
            }
        }
        let found = (from..self.data.len())
            .filter(|&i| matches!(self.data[i], STX_V1 | STX_V2))
            .find(|&i| self.valid_at(i));
        self.valid_scan = Some((from, found));
        found
    }

    fn classify(&mut self, at: usize) -> Candidate<'a> {
        let data: &'a [u8] = self.data;
        let (view, _) = match FrameView::parse_prefix(&data[at..]) {
            Ok(parsed) => parsed,
            Err(FrameError::Truncated { .. }) => {
                return if self.next_valid_from(at + 1).is_some() {
                    Candidate::Reject
                } else {
                    Candidate::Truncated
                };
            }
            Err(_) => return Candidate::Reject,
        };
        if view.version == Version::V2 && view.incompat_flags() & !IFLAG_SIGNED != 0 {
            return Candidate::Reject;
        }
        let check = compute_crc_check(&view);
        if check != CrcCheck::Valid {
            let end = at + view.bytes.len();
            if self.next_valid_from(at + 1).is_some_and(|v| v < end) {
                return Candidate::Reject;
            }
        }
        Candidate::Accept(FrameView {
            checked: Some(check),
            ..view
        })
    }
}

impl<'a> Iterator for Split<'a> {
    type Item = Chunk<'a>;

    fn next(&mut self) -> Option<Chunk<'a>> {
        if let Some((end, chunk)) = self.pending.take() {
            self.pos = end;
            return Some(chunk);
        }
        let data = self.data;
        let start = self.pos;
        if start >= data.len() {
            return None;
        }
        let mut at = start;
        loop {
            let Some(offset) = data[at..]
                .iter()
                .position(|b| matches!(*b, STX_V1 | STX_V2))
            else {
                self.pos = data.len();
                return Some(Chunk::Garbage(&data[start..]));
            };
            at += offset;
            let (end, chunk) = match self.classify(at) {
                Candidate::Reject => {
                    at += 1;
                    continue;
                }
                Candidate::Accept(view) => (at + view.bytes.len(), Chunk::Frame(view)),
                Candidate::Truncated => (data.len(), Chunk::Truncated(&data[at..])),
            };
            if at > start {
                self.pending = Some((end, chunk));
                self.pos = at;
                return Some(Chunk::Garbage(&data[start..at]));
            }
            self.pos = end;
            return Some(chunk);
        }
    }
}

/// Encodes messages as frames from one (sysid, compid), numbering them with its own sequence.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Encoder {
    /// System id the frames are sent as.
    pub sysid: u8,
    /// Component id the frames are sent as.
    pub compid: u8,
    /// Sequence number of the next frame.
    pub seq: u8,
}

/// Why a message could not be encoded.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum EncodeError {
    /// A message id above 255 asked for as MAVLink 1.
    #[error("message id {msgid} does not fit a MAVLink 1 frame (ids above 255 need MAVLink 2)")]
    IdTooLargeForV1 {
        /// The message id.
        msgid: u32,
    },
    /// A message id no known dialect defines.
    #[error("message id {msgid} is in no dialect we know: no CRC extra")]
    UnknownId {
        /// The message id.
        msgid: u32,
    },
}

impl Encoder {
    /// An encoder sending as (`sysid`, `compid`), sequence starting at 0.
    pub fn new(sysid: u8, compid: u8) -> Self {
        Encoder {
            sysid,
            compid,
            seq: 0,
        }
    }

    fn next_seq(&mut self) -> u8 {
        let seq = self.seq;
        self.seq = self.seq.wrapping_add(1);
        seq
    }

    /// A MAVLink 2 frame (payload truncated of trailing zeros, as the protocol wants).
    pub fn encode<M: Message>(&mut self, msg: &M) -> Vec<u8> {
        let mut out = Vec::with_capacity(V2_HEADER_LEN + 64);
        self.encode_into(msg, &mut out);
        out
    }

    /// Appends a MAVLink 2 frame to `out`.
    pub fn encode_into<M: Message>(&mut self, msg: &M, out: &mut Vec<u8>) {
        let seq = self.next_seq();
        push_v2(out, self.sysid, self.compid, seq, 0, msg);
    }

    /// A MAVLink 1 frame (for ground stations or logs that speak only v1).
    pub fn encode_v1<M: Message>(&mut self, msg: &M) -> Result<Vec<u8>, EncodeError> {
        let msgid = msg.message_id();
        if msgid > u8::MAX as u32 {
            return Err(EncodeError::IdTooLargeForV1 { msgid });
        }
        let mut payload = [0u8; 255];
        let len = msg.ser(MavlinkVersion::V1, &mut payload);
        let mut out = Vec::with_capacity(V1_HEADER_LEN + len + CRC_LEN);
        out.extend_from_slice(&[
            STX_V1,
            len as u8,
            self.next_seq(),
            self.sysid,
            self.compid,
            msgid as u8,
        ]);
        out.extend_from_slice(&payload[..len]);
        let crc = frame_crc(&out[1..], M::extra_crc(msgid));
        out.extend_from_slice(&crc.to_le_bytes());
        Ok(out)
    }

    /// A signed MAVLink 2 frame; `unix_time_s` feeds the signer's timestamp.
    pub fn encode_signed<M: Message>(
        &mut self,
        msg: &M,
        signer: &mut signing::Signer,
        unix_time_s: f64,
    ) -> Vec<u8> {
        let mut out = Vec::with_capacity(V2_HEADER_LEN + 64 + SIGNATURE_LEN);
        let seq = self.next_seq();
        push_v2(&mut out, self.sysid, self.compid, seq, IFLAG_SIGNED, msg);
        out.extend_from_slice(&[0u8; SIGNATURE_LEN]);
        signer.write_signature(&mut out, unix_time_s);
        out
    }
}

/// Appends header, payload and CRC of a v2 frame (no signature block).
fn push_v2<M: Message>(out: &mut Vec<u8>, sysid: u8, compid: u8, seq: u8, incompat: u8, msg: &M) {
    let mut payload = [0u8; 255];
    let len = msg.ser(MavlinkVersion::V2, &mut payload);
    let msgid = msg.message_id().to_le_bytes();
    let start = out.len();
    out.extend_from_slice(&[
        STX_V2, len as u8, incompat, 0, seq, sysid, compid, msgid[0], msgid[1], msgid[2],
    ]);
    out.extend_from_slice(&payload[..len]);
    let crc = frame_crc(&out[start + 1..], M::extra_crc(msg.message_id()));
    out.extend_from_slice(&crc.to_le_bytes());
}

#[cfg(test)]
mod tests;
