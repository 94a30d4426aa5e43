//! MAVLink 2 message signing: the shared key, a signer for what the gateway emits or rewrites,
//! and a verifier for uplink frames (per-stream timestamps, replay window, counted rejections).
//! Time comes in as an argument (Unix seconds); nothing here reads a clock.

use std::collections::HashMap;
use std::path::Path;

use sha2::{Digest, Sha256};

use super::{CrcCheck, FrameView, IFLAG_SIGNED, SIGNATURE_LEN, Version, crc_extra, frame_crc};

/// Signing timestamps count 10 µs units since 2015-01-01 00:00:00 UTC (the MAVLink epoch).
const MAVLINK_EPOCH_UNIX_S: f64 = 1_420_070_400.0;
/// A new stream may start at most one minute behind the newest timestamp seen (MAVLink spec).
pub const DEFAULT_REPLAY_WINDOW_S: f64 = 60.0;
/// Signature timestamps are 48 bits.
const TIMESTAMP_MASK: u64 = (1 << 48) - 1;

/// Converts Unix seconds to a signing timestamp (10 µs since 2015); 0 when not representable.
pub fn signing_timestamp(unix_time_s: f64) -> u64 {
    let units = (unix_time_s - MAVLINK_EPOCH_UNIX_S) * 1e5;
    if units.is_finite() && units > 0.0 {
        (units as u64).min(TIMESTAMP_MASK)
    } else {
        0
    }
}

/// Errors loading a key.
#[derive(Debug, thiserror::Error)]
pub enum SigningKeyError {
    /// The key file cannot be read.
    #[error("cannot read signing key file {path}")]
    Read {
        /// The key file.
        path: String,
        /// The underlying io error.
        source: std::io::Error,
    },
    /// The key file is neither 32 raw bytes nor 64 hex digits.
    #[error("signing key file {path} holds {len} bytes: expected 32 raw bytes or 64 hex digits")]
    Format {
        /// The key file.
        path: String,
        /// Its length, bytes.
        len: usize,
    },
    /// A hex key that is not 64 hex digits.
    #[error("signing key is not 64 hex digits")]
    Hex,
}

/// The 32-byte secret shared by ground stations and the gateway.
#[derive(Clone, PartialEq, Eq)]
pub struct SigningKey([u8; 32]);

impl std::fmt::Debug for SigningKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("SigningKey(..)")
    }
}

impl SigningKey {
    /// The key of these 32 bytes.
    pub fn from_bytes(bytes: [u8; 32]) -> Self {
        SigningKey(bytes)
    }

    /// SHA-256 of the passphrase, as MAVProxy's `signing setup PASSPHRASE` derives it.
    pub fn from_passphrase(passphrase: &str) -> Self {
        SigningKey(Sha256::digest(passphrase.as_bytes()).into())
    }

    /// 64 hex digits (surrounding whitespace ignored).
    pub fn from_hex(text: &str) -> Result<Self, SigningKeyError> {
        let text = text.trim();
        if text.len() != 64 || !text.is_ascii() {
            return Err(SigningKeyError::Hex);
        }
        let mut key = [0u8; 32];
        for (i, byte) in key.iter_mut().enumerate() {
            *byte = u8::from_str_radix(&text[2 * i..2 * i + 2], 16)
                .map_err(|_| SigningKeyError::Hex)?;
        }
        Ok(SigningKey(key))
    }

    /// A key file: exactly 32 raw bytes, or 64 hex digits (a trailing newline is fine).
    pub fn from_file(path: &Path) -> Result<Self, SigningKeyError> {
        let shown = path.display().to_string();
        let bytes = std::fs::read(path).map_err(|source| SigningKeyError::Read {
            path: shown.clone(),
            source,
        })?;
        if let Ok(raw) = <[u8; 32]>::try_from(bytes.as_slice()) {
            return Ok(SigningKey(raw));
        }
        std::str::from_utf8(&bytes)
            .ok()
            .and_then(|text| Self::from_hex(text).ok())
            .ok_or(SigningKeyError::Format {
                path: shown,
                len: bytes.len(),
            })
    }

    /// The key's 32 bytes.
    pub fn as_bytes(&self) -> &[u8; 32] {
        &self.0
    }

    /// The 6-byte signature of a signed frame: SHA-256 over key, then the frame from its start
    /// byte through link id and timestamp (everything but the signature itself), first 6 bytes.
    pub fn signature_of(&self, frame_without_signature_value: &[u8]) -> [u8; 6] {
        let mut hasher = Sha256::new();
        hasher.update(self.0);
        hasher.update(frame_without_signature_value);
        let digest = hasher.finalize();
        let mut out = [0u8; 6];
        out.copy_from_slice(&digest[..6]);
        out
    }
}

/// Why a frame could not be signed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum SignError {
    /// The frame is MAVLink 1.
    #[error("MAVLink 1 frames cannot be signed")]
    V1,
    /// The frame's message id is in no known dialect.
    #[error("message id {msgid} is unknown: its CRC cannot be recomputed for the signed flag")]
    UnknownId {
        /// The message id.
        msgid: u32,
    },
}

/// Signs frames for one link id with strictly increasing timestamps.
#[derive(Clone, Debug)]
pub struct Signer {
    key: SigningKey,
    link_id: u8,
    last_timestamp: u64,
}

impl Signer {
    /// A signer with `key` on link `link_id`.
    pub fn new(key: SigningKey, link_id: u8) -> Self {
        Signer {
            key,
            link_id,
            last_timestamp: 0,
        }
    }

    /// The link id put in every signature.
    pub fn link_id(&self) -> u8 {
        self.link_id
    }

    /// The next timestamp: the time given, but always above the previous one.
    fn next_timestamp(&mut self, unix_time_s: f64) -> u64 {
        let ts = signing_timestamp(unix_time_s).max(self.last_timestamp + 1) & TIMESTAMP_MASK;
        self.last_timestamp = ts;
        ts
    }

    /// Fills the last 13 bytes of `frame` (a v2 frame with the signed flag, CRC already right)
    /// with link id, timestamp and signature.
    pub(crate) fn write_signature(&mut self, frame: &mut [u8], unix_time_s: f64) {
        let ts = self.next_timestamp(unix_time_s).to_le_bytes();
        let sig_at = frame.len() - SIGNATURE_LEN;
        frame[sig_at] = self.link_id;
        frame[sig_at + 1..sig_at + 7].copy_from_slice(&ts[..6]);
        let signature = self.key.signature_of(&frame[..sig_at + 7]);
        frame[sig_at + 7..].copy_from_slice(&signature);
    }

    /// A signed copy of a v2 frame (signed or not): sets the signed flag, recomputes the CRC,
    /// and appends a fresh signature block.
    pub fn sign(&mut self, frame: &FrameView, unix_time_s: f64) -> Result<Vec<u8>, SignError> {
        if frame.version() != Version::V2 {
            return Err(SignError::V1);
        }
        let extra = crc_extra(frame.msgid()).ok_or(SignError::UnknownId {
            msgid: frame.msgid(),
        })?;
        let body_len = frame.header_len() + frame.payload_len();
        let mut out = Vec::with_capacity(body_len + 2 + SIGNATURE_LEN);
        out.extend_from_slice(&frame.bytes()[..body_len]);
        out[2] |= IFLAG_SIGNED;
        let crc = frame_crc(&out[1..], extra);
        out.extend_from_slice(&crc.to_le_bytes());
        out.extend_from_slice(&[0u8; SIGNATURE_LEN]);
        self.write_signature(&mut out, unix_time_s);
        Ok(out)
    }
}

/// Why an uplink frame was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, thiserror::Error)]
pub enum Rejection {
    /// The frame carries no signature.
    #[error("unsigned frame (or MAVLink 1)")]
    Unsigned,
    /// The signature does not match the key.
    #[error("signature does not match the key")]
    BadSignature,
    /// The timestamp is not newer than the stream's last one.
    #[error("timestamp not newer than the stream's last one (replayed)")]
    Replayed,
    /// A new stream's timestamp is older than the replay window.
    #[error("new stream's timestamp is older than the replay window")]
    Stale,
}

/// What a verifier has seen, per outcome.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct VerifyCounts {
    /// Frames accepted.
    pub accepted: u64,
    /// Frames refused as unsigned.
    pub unsigned: u64,
    /// Frames refused for a bad signature.
    pub bad_signature: u64,
    /// Frames refused as replayed.
    pub replayed: u64,
    /// Frames refused as stale.
    pub stale: u64,
}

/// Checks signed frames: the key, then per (sysid, compid, link id) strictly increasing
/// timestamps; a stream seen for the first time may lag the newest time by the replay window.
#[derive(Clone, Debug)]
pub struct SigningVerifier {
    key: SigningKey,
    streams: HashMap<(u8, u8, u8), u64>,
    newest_timestamp: u64,
    window: u64,
    counts: VerifyCounts,
}

impl SigningVerifier {
    /// A verifier of `key` with the default replay window.
    pub fn new(key: SigningKey) -> Self {
        Self::with_window(key, DEFAULT_REPLAY_WINDOW_S)
    }

    /// A verifier of `key` accepting a new stream whose timestamp lags the newest by at most
    /// `replay_window_s` seconds.
    pub fn with_window(key: SigningKey, replay_window_s: f64) -> Self {
        SigningVerifier {
            key,
            streams: HashMap::new(),
            newest_timestamp: 0,
            window: (replay_window_s.max(0.0) * 1e5) as u64,
            counts: VerifyCounts::default(),
        }
    }

    /// The counts so far.
    pub fn counts(&self) -> VerifyCounts {
        self.counts
    }

    /// Accepts or rejects one frame at `unix_time_s` (the receiver's time), counting the outcome.
    pub fn verify(&mut self, frame: &FrameView, unix_time_s: f64) -> Result<(), Rejection> {
        let result = self.check(frame, unix_time_s);
        let counter = match result {
            Ok(()) => &mut self.counts.accepted,
            Err(Rejection::Unsigned) => &mut self.counts.unsigned,
            Err(Rejection::BadSignature) => &mut self.counts.bad_signature,
            Err(Rejection::Replayed) => &mut self.counts.replayed,
            Err(Rejection::Stale) => &mut self.counts.stale,
        };
        *counter += 1;
        result
    }

    fn check(&mut self, frame: &FrameView, unix_time_s: f64) -> Result<(), Rejection> {
        let Some(block) = frame.signature() else {
            return Err(Rejection::Unsigned);
        };
        // A signature over a frame whose CRC is wrong is still a broken frame.
        if super::check_crc(frame) == CrcCheck::Invalid {
            return Err(Rejection::BadSignature);
        }
        let bytes = frame.bytes();
        let sig_at = bytes.len() - 6;
        if self.key.signature_of(&bytes[..sig_at]) != bytes[sig_at..] {
            return Err(Rejection::BadSignature);
        }
        let link_id = block[0];
        let mut ts = [0u8; 8];
        ts[..6].copy_from_slice(&block[1..7]);
        let timestamp = u64::from_le_bytes(ts);
        self.newest_timestamp = self.newest_timestamp.max(signing_timestamp(unix_time_s));
        let stream = (frame.sysid(), frame.compid(), link_id);
        match self.streams.get(&stream) {
            Some(&last) if timestamp <= last => return Err(Rejection::Replayed),
            None if timestamp + self.window < self.newest_timestamp => {
                return Err(Rejection::Stale);
            }
            _ => {}
        }
        self.streams.insert(stream, timestamp);
        self.newest_timestamp = self.newest_timestamp.max(timestamp);
        Ok(())
    }
}
