//! Temporary MAVLink framing for the autopilot (parse one raw v1/v2 frame with its CRC, encode
//! v2 frames) until `proto`'s `FrameView`/`check_crc`/`Encoder` land; then this file goes.

use ucavlink_dialect::ucav::MavMessage;
use ucavlink_dialect::{MAVLinkV2MessageRaw, MavHeader, MavlinkVersion, Message, calculate_crc};

const STX_V1: u8 = 0xFE;
const STX_V2: u8 = 0xFD;
const V1_HEADER_LEN: usize = 6;
const V2_HEADER_LEN: usize = 10;
const CRC_LEN: usize = 2;
const SIGNATURE_LEN: usize = 13;
const IFLAG_SIGNED: u8 = 0x01;

/// One raw frame whose framing and length are consistent.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Frame<'a> {
    pub version: MavlinkVersion,
    pub sysid: u8,
    pub compid: u8,
    pub msgid: u32,
    pub payload: &'a [u8],
    /// Header and payload bytes the CRC covers (without the start byte).
    crc_span: &'a [u8],
    crc: u16,
}

/// Why a frame was not usable.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum FrameError {
    /// Not a start byte, wrong length, or trailing bytes.
    Malformed,
    /// The message id is not in the dialect (its CRC cannot be checked).
    UnknownId(u32),
    BadCrc,
}

impl<'a> Frame<'a> {
    /// Reads exactly one frame; `bytes` must hold nothing else.
    pub fn parse(bytes: &'a [u8]) -> Result<Frame<'a>, FrameError> {
        let (&stx, _) = bytes.split_first().ok_or(FrameError::Malformed)?;
        let frame = match stx {
            STX_V1 if bytes.len() >= V1_HEADER_LEN + CRC_LEN => {
                let payload_len = bytes[1] as usize;
                let end = V1_HEADER_LEN + payload_len;
                if bytes.len() != end + CRC_LEN {
                    return Err(FrameError::Malformed);
                }
                Frame {
                    version: MavlinkVersion::V1,
                    sysid: bytes[3],
                    compid: bytes[4],
                    msgid: u32::from(bytes[5]),
                    payload: &bytes[V1_HEADER_LEN..end],
                    crc_span: &bytes[1..end],
                    crc: u16::from_le_bytes([bytes[end], bytes[end + 1]]),
                }
            }
            STX_V2 if bytes.len() >= V2_HEADER_LEN + CRC_LEN => {
                let payload_len = bytes[1] as usize;
                let end = V2_HEADER_LEN + payload_len;
                let signature_len = if bytes[2] & IFLAG_SIGNED != 0 {
                    SIGNATURE_LEN
                } else {
                    0
                };
                if bytes.len() != end + CRC_LEN + signature_len {
                    return Err(FrameError::Malformed);
                }
                Frame {
                    version: MavlinkVersion::V2,
                    sysid: bytes[5],
                    compid: bytes[6],
                    msgid: u32::from_le_bytes([bytes[7], bytes[8], bytes[9], 0]),
                    payload: &bytes[V2_HEADER_LEN..end],
                    crc_span: &bytes[1..end],
                    crc: u16::from_le_bytes([bytes[end], bytes[end + 1]]),
                }
            }
            _ => return Err(FrameError::Malformed),
        };
        if MavMessage::default_message_from_id(frame.msgid).is_none() {
            return Err(FrameError::UnknownId(frame.msgid));
        }
        if calculate_crc(frame.crc_span, MavMessage::extra_crc(frame.msgid)) != frame.crc {
            return Err(FrameError::BadCrc);
        }
        Ok(frame)
    }

    /// The decoded message, or `None` when the payload does not decode (e.g. an enum value
    /// the dialect does not know).
    pub fn decode(&self) -> Option<MavMessage> {
        MavMessage::parse(self.version, self.msgid, self.payload).ok()
    }
}

/// Encodes MAVLink 2 frames from one component, counting the sequence number.
#[derive(Debug, Clone)]
pub(crate) struct Encoder {
    pub sysid: u8,
    pub compid: u8,
    pub seq: u8,
}

impl Encoder {
    fn next_header(&mut self) -> MavHeader {
        let header = MavHeader {
            system_id: u32::from(self.sysid),
            component_id: self.compid,
            sequence: self.seq,
        };
        self.seq = self.seq.wrapping_add(1);
        header
    }

    pub fn encode(&mut self, message: &MavMessage) -> Vec<u8> {
        let mut raw = MAVLinkV2MessageRaw::new();
        raw.serialize_message(self.next_header(), message);
        raw.raw_bytes().to_vec()
    }

    /// Encodes `msgid` with a payload written by hand (MAVLink 2 trims trailing zeros).
    pub fn encode_raw(&mut self, msgid: u32, payload: &[u8]) -> Vec<u8> {
        let header = self.next_header();
        let mut len = payload.len().min(255);
        while len > 1 && payload[len - 1] == 0 {
            len -= 1;
        }
        let mut bytes = Vec::with_capacity(V2_HEADER_LEN + len + CRC_LEN);
        bytes.extend_from_slice(&[
            STX_V2,
            len as u8,
            0,
            0,
            header.sequence,
            self.sysid,
            self.compid,
        ]);
        bytes.extend_from_slice(&msgid.to_le_bytes()[..3]);
        bytes.extend_from_slice(&payload[..len]);
        let crc = calculate_crc(&bytes[1..], MavMessage::extra_crc(msgid));
        bytes.extend_from_slice(&crc.to_le_bytes());
        bytes
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ucavlink_dialect::ucav::{PARAM_REQUEST_LIST_DATA, PARAM_VALUE_DATA};

    #[test]
    fn encode_then_parse_round_trips() {
        let mut encoder = Encoder {
            sysid: 7,
            compid: 3,
            seq: 255,
        };
        let msg = MavMessage::PARAM_REQUEST_LIST(PARAM_REQUEST_LIST_DATA {
            target_system: 1,
            target_component: 1,
        });
        let bytes = encoder.encode(&msg);
        assert_eq!(encoder.seq, 0);
        let frame = Frame::parse(&bytes).unwrap();
        assert_eq!((frame.sysid, frame.compid), (7, 3));
        assert_eq!(frame.decode(), Some(msg));

        let mut corrupt = bytes.clone();
        let last = corrupt.len() - 3;
        corrupt[last] ^= 0x40;
        assert_eq!(Frame::parse(&corrupt).unwrap_err(), FrameError::BadCrc);
        assert_eq!(
            Frame::parse(&bytes[..bytes.len() - 1]).unwrap_err(),
            FrameError::Malformed
        );
    }

    #[test]
    fn raw_encoding_matches_the_library() {
        let data = PARAM_VALUE_DATA {
            param_value: 1.5,
            param_count: 3,
            param_index: 0,
            param_id: "CAS_KQ".into(),
            param_type: ucavlink_dialect::ucav::MavParamType::MAV_PARAM_TYPE_REAL32,
        };
        let mut a = Encoder {
            sysid: 1,
            compid: 1,
            seq: 9,
        };
        let mut b = a.clone();
        let via_library = a.encode(&MavMessage::PARAM_VALUE(data.clone()));
        let frame = Frame::parse(&via_library).unwrap();
        let by_hand = b.encode_raw(frame.msgid, frame.payload);
        assert_eq!(via_library, by_hand);
    }
}
