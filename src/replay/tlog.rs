//! tlog files (docs/design.md, "Files and commands"): each record is a big-endian u64 of
//! microseconds since the Unix epoch, then one raw MAVLink v1/v2 frame. The reader survives what
//! real logs hold (noise between records, bad CRCs, unknown ids, a cut-off last record, jumping
//! clocks) and counts what it skipped; the writer is buffered and reports its errors; `summarize`
//! is `tlog info`.

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::{self, BufWriter, Read, Write};
use std::path::Path;

use mavlink::Message;

use crate::proto::{
    CrcCheck, FrameError, FrameView, IFLAG_SIGNED, MAX_FRAME_LEN, Version, check_crc, ucav,
};

/// Bytes of the timestamp that starts every record.
pub const TIMESTAMP_LEN: usize = 8;
/// The longest record.
pub const MAX_RECORD_LEN: usize = TIMESTAMP_LEN + MAX_FRAME_LEN;
/// A doubtful record (bad CRC, unknown id) is believed only when its timestamp is this close to
/// the last good one: pymavlink's `mavlogfile.scan_timestamp` uses the same three days.
pub const PLAUSIBLE_TIMESTAMP_WINDOW_US: u64 = 3 * 24 * 3600 * 1_000_000;
/// A forward step larger than this is counted as a timestamp jump.
pub const TIMESTAMP_JUMP_US: u64 = 3600 * 1_000_000;

/// Room kept in the read buffer: the current record plus one more to look inside it.
const LOOKAHEAD: usize = 2 * MAX_RECORD_LEN;
const READ_CHUNK: usize = 64 * 1024;

/// Errors of tlog files, naming the file.
#[derive(Debug, thiserror::Error)]
pub enum TlogError {
    /// The file cannot be opened.
    #[error("cannot open tlog {path}")]
    Open {
        /// The file.
        path: String,
        /// The underlying io error.
        source: io::Error,
    },
    /// Reading the file failed.
    #[error("reading tlog {path} at byte {offset}")]
    Read {
        /// The file.
        path: String,
        /// Byte offset where the read failed.
        offset: u64,
        /// The underlying io error.
        source: io::Error,
    },
    /// The file cannot be created.
    #[error("cannot create tlog {path}")]
    Create {
        /// The file.
        path: String,
        /// The underlying io error.
        source: io::Error,
    },
    /// Writing the file failed.
    #[error("writing tlog {path}")]
    Write {
        /// The file.
        path: String,
        /// The underlying io error.
        source: io::Error,
    },
    /// The file has no record.
    #[error("{path} is empty: no tlog records")]
    Empty {
        /// The file.
        path: String,
    },
    /// The file holds bytes but no MAVLink record.
    #[error(
        "{path} is not a tlog: no MAVLink record in {bytes} bytes \
         ({bad_bytes} unparseable, {truncated_bytes} in a truncated record)"
    )]
    NotATlog {
        /// The file.
        path: String,
        /// File size, bytes.
        bytes: u64,
        /// Bytes that did not parse as a record.
        bad_bytes: u64,
        /// Bytes in a record cut short by the end of the file.
        truncated_bytes: u64,
    },
}

/// What a reader passed and skipped.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct TlogStats {
    /// Bytes consumed from the source.
    pub bytes_read: u64,
    /// Records returned (CRC-valid or of an unknown id).
    pub records: u64,
    /// Of those, records whose message id no dialect of ours knows (CRC unchecked).
    pub unknown_id_records: u64,
    /// Complete records whose frame has a bad CRC (skipped, as pymavlink's BAD_DATA).
    pub bad_crc_frames: u64,
    /// Frame bytes of those records (their timestamps not included, as pymavlink counts).
    pub bad_crc_bytes: u64,
    /// Bytes that belong to no record (radio noise, broken records), skipped while resyncing.
    pub bad_bytes: u64,
    /// Bytes of a record cut off by the end of the file.
    pub truncated_bytes: u64,
    /// Records whose timestamp is older than the previous one.
    pub timestamps_backwards: u64,
    /// Records whose timestamp is more than an hour after the previous one.
    pub timestamp_jumps: u64,
}

impl TlogStats {
    /// Every byte that did not end up in a returned record.
    pub fn skipped_bytes(&self) -> u64 {
        self.bad_bytes
            + self.bad_crc_bytes
            + self.bad_crc_frames * TIMESTAMP_LEN as u64
            + self.truncated_bytes
    }
}

/// One record, owned.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct TlogRecord {
    /// The record's timestamp, µs since the Unix epoch.
    pub timestamp_us: u64,
    /// The frame exactly as logged.
    pub frame: Vec<u8>,
    /// `Valid` or `UnknownId` (bad-CRC frames are skipped and counted).
    pub crc: CrcCheck,
}

impl TlogRecord {
    /// A view over the frame (always whole: the reader returned it).
    pub fn view(&self) -> Result<FrameView<'_>, FrameError> {
        FrameView::new(&self.frame)
    }
}

/// One record, borrowed from the reader's buffer.
#[derive(Clone, Copy, Debug)]
pub struct RecordRef<'a> {
    /// The record's timestamp, µs since the Unix epoch.
    pub timestamp_us: u64,
    /// The frame, borrowed from the reader's buffer.
    pub frame: FrameView<'a>,
    /// `Valid` or `UnknownId` (bad-CRC frames are skipped and counted).
    pub crc: CrcCheck,
}

/// What sits at one offset of the input.
enum Candidate {
    /// A complete frame with a valid CRC after the timestamp.
    Valid { len: usize, ts: u64 },
    /// A complete frame with a bad CRC or an unknown id.
    Doubtful {
        len: usize,
        ts: u64,
        check: CrcCheck,
    },
    /// A start byte whose frame runs past the end of the input.
    Truncated,
    /// No frame after the timestamp.
    Nothing,
}

fn timestamp_at(bytes: &[u8]) -> u64 {
    let mut ts = [0u8; 8];
    ts.copy_from_slice(&bytes[..TIMESTAMP_LEN]);
    u64::from_be_bytes(ts)
}

/// Classifies the record that would start at `bytes[0]`.
fn candidate(bytes: &[u8]) -> Candidate {
    if bytes.len() <= TIMESTAMP_LEN {
        return if bytes.is_empty() {
            Candidate::Nothing
        } else {
            Candidate::Truncated
        };
    }
    let frame = &bytes[TIMESTAMP_LEN..];
    let ts = timestamp_at(bytes);
    match FrameView::parse_prefix(frame) {
        Ok((view, _)) => {
            if view.version() == Version::V2 && view.incompat_flags() & !IFLAG_SIGNED != 0 {
                return Candidate::Nothing;
            }
            let len = TIMESTAMP_LEN + view.bytes().len();
            match check_crc(&view) {
                CrcCheck::Valid => Candidate::Valid { len, ts },
                check => Candidate::Doubtful { len, ts, check },
            }
        }
        Err(FrameError::Truncated { .. }) => Candidate::Truncated,
        Err(_) => Candidate::Nothing,
    }
}

/// Reads records from any byte source. Allocates a bounded buffer (a read chunk plus two
/// records), however much noise the input holds; never panics on input.
///
/// Resynchronisation: at each offset the reader expects a record. A CRC-valid frame after the
/// timestamp is taken (inside noise only with a plausible timestamp or a good record after it). A
/// frame with a bad CRC or an unknown id is taken (and, for a bad CRC, counted and skipped) when
/// its timestamp is within three days of the last good one (at the start of the file: when a good
/// record or the end follows it) and no CRC-valid record starts inside it; anything else is one bad
/// byte, and the scan moves on by one byte.
pub struct TlogReader<R> {
    source: R,
    name: String,
    buf: Vec<u8>,
    start: usize,
    /// File offset of `buf[start]`.
    offset: u64,
    eof: bool,
    last_timestamp_us: Option<u64>,
    /// (file offsets scanned from, to; first CRC-valid record in that range): every offset is
    /// tested at most once while looking inside doubtful records.
    valid_scan: Option<(u64, u64, Option<u64>)>,
    /// The last byte was skipped as noise (the reader is resynchronising).
    in_noise: bool,
    stats: TlogStats,
}

impl TlogReader<io::BufReader<File>> {
    /// Opens a tlog file.
    pub fn open(path: &Path) -> Result<Self, TlogError> {
        let file = File::open(path).map_err(|source| TlogError::Open {
            path: path.display().to_string(),
            source,
        })?;
        Ok(Self::new(
            io::BufReader::new(file),
            path.display().to_string(),
        ))
    }
}

impl<R: Read> TlogReader<R> {
    /// A reader over `source`; `name` names it in errors.
    pub fn new(source: R, name: impl Into<String>) -> Self {
        TlogReader {
            source,
            name: name.into(),
            buf: Vec::with_capacity(READ_CHUNK + LOOKAHEAD),
            start: 0,
            offset: 0,
            eof: false,
            last_timestamp_us: None,
            valid_scan: None,
            in_noise: false,
            stats: TlogStats::default(),
        }
    }

    /// What the reader has seen so far.
    pub fn stats(&self) -> TlogStats {
        self.stats
    }

    /// Name given at creation (the path for files).
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Makes `buf[start..]` hold at least `want` bytes unless the source ends first.
    fn fill(&mut self, want: usize) -> Result<(), TlogError> {
        while self.buf.len() - self.start < want && !self.eof {
            if self.start > 0 {
                self.buf.drain(..self.start);
                self.start = 0;
            }
            let old_len = self.buf.len();
            self.buf.resize(old_len + READ_CHUNK, 0);
            match self.source.read(&mut self.buf[old_len..]) {
                Ok(0) => {
                    self.buf.truncate(old_len);
                    self.eof = true;
                }
                Ok(n) => self.buf.truncate(old_len + n),
                Err(e) if e.kind() == io::ErrorKind::Interrupted => self.buf.truncate(old_len),
                Err(source) => {
                    self.buf.truncate(old_len);
                    return Err(TlogError::Read {
                        path: self.name.clone(),
                        offset: self.offset + (self.buf.len() - self.start) as u64,
                        source,
                    });
                }
            }
        }
        Ok(())
    }

    fn advance(&mut self, n: usize) {
        self.start += n;
        self.offset += n as u64;
        self.stats.bytes_read += n as u64;
    }

    /// Is there a record with a CRC-valid frame at `rel` bytes from the current offset?
    /// (Only looks at what is buffered: callers keep `LOOKAHEAD` bytes filled.)
    fn valid_at(&self, rel: usize) -> bool {
        matches!(
            candidate(&self.buf[self.start + rel..]),
            Candidate::Valid { .. }
        )
    }

    /// First offset in `from_rel..to_rel` (relative, within the buffer) where a CRC-valid
    /// record starts.
    fn next_valid_in(&mut self, from_rel: usize, to_rel: usize) -> Option<usize> {
        let to_rel = to_rel.min(self.buf.len() - self.start);
        let (from, to) = (self.offset + from_rel as u64, self.offset + to_rel as u64);
        let mut scan_from = from;
        if let Some((cached_from, cached_to, found)) = self.valid_scan
            && cached_from <= from
        {
            match found {
                Some(at) if at >= from => return (at < to).then(|| (at - self.offset) as usize),
                Some(_) => {}
                None if to <= cached_to => return None,
                None => scan_from = cached_to.max(from),
            }
        }
        let found = (scan_from..to).find(|&at| self.valid_at((at - self.offset) as usize));
        let cached_from = match self.valid_scan {
            Some((cached_from, _, None)) if scan_from != from => cached_from,
            _ => from,
        };
        self.valid_scan = Some((cached_from, to, found));
        found.map(|at| (at - self.offset) as usize)
    }

    fn plausible(&self, ts: u64) -> bool {
        self.last_timestamp_us
            .is_some_and(|last| last.abs_diff(ts) <= PLAUSIBLE_TIMESTAMP_WINDOW_US)
    }

    fn note_timestamp(&mut self, ts: u64) {
        if let Some(last) = self.last_timestamp_us {
            if ts < last {
                self.stats.timestamps_backwards += 1;
            } else if ts - last > TIMESTAMP_JUMP_US {
                self.stats.timestamp_jumps += 1;
            }
        }
        self.last_timestamp_us = Some(ts);
    }

    /// Moves to the next record to return: `Some((timestamp, record length, crc))` with the
    /// record at `buf[start..]`, or `None` at the end.
    fn seek_record(&mut self) -> Result<Option<(u64, usize, CrcCheck)>, TlogError> {
        loop {
            self.fill(LOOKAHEAD)?;
            let avail = self.buf.len() - self.start;
            if avail == 0 {
                return Ok(None);
            }
            let here = candidate(&self.buf[self.start..]);
            match here {
                // Right after a record, a CRC-valid frame is the next record whatever its
                // timestamp says. Inside noise, where CRC-valid frames also occur by chance
                // (one start byte in 2^16 or so), it must also have a plausible timestamp or
                // be followed by another good record (or the end).
                Candidate::Valid { len, ts }
                    if !self.in_noise
                        || self.plausible(ts)
                        || len == avail
                        || self.valid_at(len) =>
                {
                    self.in_noise = false;
                    self.note_timestamp(ts);
                    return Ok(Some((ts, len, CrcCheck::Valid)));
                }
                Candidate::Valid { .. } => {}
                Candidate::Doubtful { len, ts, check } => {
                    let believed = if self.last_timestamp_us.is_some() {
                        self.plausible(ts)
                    } else {
                        len == avail || self.valid_at(len)
                    };
                    if believed && self.next_valid_in(1, len).is_none() {
                        self.in_noise = false;
                        if check == CrcCheck::UnknownId {
                            self.note_timestamp(ts);
                            return Ok(Some((ts, len, check)));
                        }
                        self.stats.bad_crc_frames += 1;
                        self.stats.bad_crc_bytes += (len - TIMESTAMP_LEN) as u64;
                        self.advance(len);
                        continue;
                    }
                }
                Candidate::Truncated => {
                    // The file ends inside this record unless a good record starts later.
                    if self.eof && self.next_valid_in(1, avail).is_none() {
                        self.stats.truncated_bytes += avail as u64;
                        self.advance(avail);
                        return Ok(None);
                    }
                }
                Candidate::Nothing => {}
            }
            self.stats.bad_bytes += 1;
            self.in_noise = true;
            self.advance(1);
        }
    }

    /// The next record, borrowed from the reader's buffer (no allocation).
    pub fn next_record(&mut self) -> Result<Option<RecordRef<'_>>, TlogError> {
        let Some((timestamp_us, len, crc)) = self.seek_record()? else {
            return Ok(None);
        };
        let at = self.start;
        self.advance(len);
        match crc {
            CrcCheck::Valid => self.stats.records += 1,
            _ => {
                self.stats.records += 1;
                self.stats.unknown_id_records += 1;
            }
        }
        let frame_bytes = &self.buf[at + TIMESTAMP_LEN..at + len];
        match FrameView::new(frame_bytes) {
            Ok(frame) => Ok(Some(RecordRef {
                timestamp_us,
                frame,
                crc,
            })),
            // `seek_record` only stops at whole frames; this arm cannot be reached.
            Err(_) => Ok(None),
        }
    }
}

impl<R: Read> Iterator for TlogReader<R> {
    type Item = Result<TlogRecord, TlogError>;

    fn next(&mut self) -> Option<Self::Item> {
        match self.next_record() {
            Ok(Some(r)) => Some(Ok(TlogRecord {
                timestamp_us: r.timestamp_us,
                frame: r.frame.bytes().to_vec(),
                crc: r.crc,
            })),
            Ok(None) => None,
            Err(e) => Some(Err(e)),
        }
    }
}

/// Writes records. Buffered; `finish` flushes and returns any error (dropping flushes too, but
/// can only ignore errors: call `finish`).
pub struct TlogWriter<W: Write> {
    out: Option<BufWriter<W>>,
    name: String,
    records: u64,
}

impl TlogWriter<File> {
    /// Creates (truncates) a tlog file.
    pub fn create(path: &Path) -> Result<Self, TlogError> {
        let file = File::create(path).map_err(|source| TlogError::Create {
            path: path.display().to_string(),
            source,
        })?;
        Ok(Self::new(file, path.display().to_string()))
    }
}

impl<W: Write> TlogWriter<W> {
    /// A writer into `sink`; `name` names it in errors.
    pub fn new(sink: W, name: impl Into<String>) -> Self {
        TlogWriter {
            out: Some(BufWriter::with_capacity(64 * 1024, sink)),
            name: name.into(),
            records: 0,
        }
    }

    fn error(&self, source: io::Error) -> TlogError {
        TlogError::Write {
            path: self.name.clone(),
            source,
        }
    }

    /// Appends one record: the timestamp (µs since the Unix epoch) and the frame as given.
    pub fn write(&mut self, timestamp_us: u64, frame: &[u8]) -> Result<(), TlogError> {
        let Some(out) = self.out.as_mut() else {
            return Err(self.error(io::Error::other("writer already finished")));
        };
        let result = out
            .write_all(&timestamp_us.to_be_bytes())
            .and_then(|()| out.write_all(frame));
        result.map_err(|e| self.error(e))?;
        self.records += 1;
        Ok(())
    }

    /// Records written so far.
    pub fn records(&self) -> u64 {
        self.records
    }

    /// Writes out the buffered records.
    pub fn flush(&mut self) -> Result<(), TlogError> {
        match self.out.as_mut() {
            Some(out) => out.flush().map_err(|e| self.error(e)),
            None => Ok(()),
        }
    }

    /// Flushes everything and returns the sink.
    pub fn finish(mut self) -> Result<W, TlogError> {
        let Some(out) = self.out.take() else {
            return Err(self.error(io::Error::other("writer already finished")));
        };
        out.into_inner().map_err(|e| {
            let source = io::Error::new(e.error().kind(), e.error().to_string());
            self.error(source)
        })
    }
}

impl<W: Write> Drop for TlogWriter<W> {
    fn drop(&mut self) {
        if let Some(out) = self.out.as_mut() {
            // Best effort; `finish` is the way to see the error.
            let _ = out.flush();
        }
    }
}

/// The message name of an id: ArduPilot's dialect first (real logs), then ucav's own.
pub fn message_name(msgid: u32) -> String {
    mavlink::dialects::ardupilotmega::MavMessage::default_message_from_id(msgid)
        .map(|m| m.message_name())
        .or_else(|| ucav::MavMessage::default_message_from_id(msgid).map(|m| m.message_name()))
        .map_or_else(|| format!("UNKNOWN_{msgid}"), str::to_owned)
}

/// One (sysid, compid) seen in a log.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize)]
pub struct Source {
    /// MAVLink system id.
    pub sysid: u8,
    /// MAVLink component id.
    pub compid: u8,
    /// Records it sent.
    pub records: u64,
}

/// What `ucavlink tlog info` shows.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct TlogSummary {
    /// The file.
    pub path: String,
    /// File size, bytes.
    pub file_bytes: u64,
    /// Records by message name (CRC-valid ones, and `UNKNOWN_<id>` for unknown ids).
    pub messages: BTreeMap<String, u64>,
    /// MAVLink 1 records.
    pub v1_records: u64,
    /// MAVLink 2 records.
    pub v2_records: u64,
    /// Signed MAVLink 2 records.
    pub signed_records: u64,
    /// Timestamp of the first record, µs since the Unix epoch.
    pub first_timestamp_us: Option<u64>,
    /// Timestamp of the last record, µs since the Unix epoch.
    pub last_timestamp_us: Option<u64>,
    /// Last minus first timestamp, s.
    pub duration_s: f64,
    /// Every (sysid, compid) seen, with its record count.
    pub sources: Vec<Source>,
    /// The reader's byte and record counts.
    pub stats: TlogStats,
}

/// Reads a whole tlog and summarises it. An empty file or one with no record is an error that
/// says so (with the counts of what was read).
pub fn summarize(path: &Path) -> Result<TlogSummary, TlogError> {
    let shown = path.display().to_string();
    let mut reader = TlogReader::open(path)?;
    let mut by_id: HashMap<u32, u64> = HashMap::new();
    let mut sources: BTreeMap<(u8, u8), u64> = BTreeMap::new();
    let (mut v1, mut v2, mut signed) = (0, 0, 0);
    let (mut first, mut last) = (None, None);
    while let Some(record) = reader.next_record()? {
        let frame = record.frame;
        *by_id.entry(frame.msgid()).or_default() += 1;
        *sources.entry((frame.sysid(), frame.compid())).or_default() += 1;
        match frame.version() {
            Version::V1 => v1 += 1,
            Version::V2 => v2 += 1,
        }
        signed += u64::from(frame.is_signed());
        first.get_or_insert(record.timestamp_us);
        last = Some(record.timestamp_us);
    }
    let stats = reader.stats();
    if stats.bytes_read == 0 {
        return Err(TlogError::Empty { path: shown });
    }
    if stats.records == 0 {
        return Err(TlogError::NotATlog {
            path: shown,
            bytes: stats.bytes_read,
            bad_bytes: stats.bad_bytes + stats.bad_crc_bytes,
            truncated_bytes: stats.truncated_bytes,
        });
    }
    let mut messages = BTreeMap::new();
    for (id, n) in by_id {
        *messages.entry(message_name(id)).or_default() += n;
    }
    let duration_s = match (first, last) {
        (Some(a), Some(b)) => (b as f64 - a as f64) / 1e6,
        _ => 0.0,
    };
    Ok(TlogSummary {
        path: shown,
        file_bytes: stats.bytes_read,
        messages,
        v1_records: v1,
        v2_records: v2,
        signed_records: signed,
        first_timestamp_us: first,
        last_timestamp_us: last,
        duration_s,
        sources: sources
            .into_iter()
            .map(|((sysid, compid), records)| Source {
                sysid,
                compid,
                records,
            })
            .collect(),
        stats,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::proto::Encoder;

    const T0_US: u64 = 1_436_056_003_484_195;

    fn frames() -> Vec<Vec<u8>> {
        let mut enc = Encoder::new(1, 1);
        let hb = ucav::MavMessage::HEARTBEAT(ucav::HEARTBEAT_DATA::default());
        let gpi = ucav::MavMessage::GLOBAL_POSITION_INT(ucav::GLOBAL_POSITION_INT_DATA {
            alt: 123_000,
            ..Default::default()
        });
        vec![
            enc.encode(&hb),
            enc.encode_v1(&gpi).unwrap(),
            enc.encode(&gpi),
            enc.encode_v1(&hb).unwrap(),
        ]
    }

    fn log_of(records: &[(u64, &[u8])]) -> Vec<u8> {
        let mut w = TlogWriter::new(Vec::new(), "memory");
        for (ts, f) in records {
            w.write(*ts, f).unwrap();
        }
        w.finish().unwrap()
    }

    fn read_all(bytes: &[u8]) -> (Vec<TlogRecord>, TlogStats) {
        let mut r = TlogReader::new(bytes, "memory");
        let records = r.by_ref().collect::<Result<Vec<_>, _>>().unwrap();
        (records, r.stats())
    }

    #[test]
    fn write_then_read_gives_the_same_records() {
        let fs = frames();
        let recs: Vec<(u64, &[u8])> = fs
            .iter()
            .enumerate()
            .map(|(i, f)| (T0_US + i as u64 * 20_000, f.as_slice()))
            .collect();
        let (read, stats) = read_all(&log_of(&recs));
        assert_eq!(read.len(), 4);
        for (r, (ts, f)) in read.iter().zip(&recs) {
            assert_eq!(
                (r.timestamp_us, r.frame.as_slice(), r.crc),
                (*ts, *f, CrcCheck::Valid)
            );
        }
        assert_eq!(stats.skipped_bytes(), 0);
        assert_eq!(stats.records, 4);
    }

    #[test]
    fn noise_between_records_is_skipped_and_counted() {
        let fs = frames();
        let mut log = log_of(&[(T0_US, &fs[0])]);
        // Noise with start bytes and a plausible-looking timestamp prefix in it.
        let noise = [0xFE, 0x05, 0x00, 0x05, 0x1A, 0xFD, 0x30, 0x11, 0x22];
        log.extend_from_slice(&noise);
        log.extend(log_of(&[(T0_US + 1, &fs[1]), (T0_US + 2, &fs[2])]));
        let (read, stats) = read_all(&log);
        assert_eq!(read.len(), 3);
        assert_eq!(read[1].frame, fs[1]);
        assert_eq!(stats.bad_bytes, noise.len() as u64);
    }

    #[test]
    fn bad_crc_unknown_id_truncation_and_clock_jumps() {
        let fs = frames();
        let mut corrupt = fs[1].clone();
        corrupt[8] ^= 0x55;
        let unknown = [0xFD, 2, 0, 0, 0, 9, 9, 0x21, 0x43, 0x65, 7, 7, 0xAA, 0xBB];
        let mut log = log_of(&[
            (T0_US, &fs[0]),
            (T0_US + 10, &corrupt),
            (T0_US + 20, &unknown),
            (T0_US - 5_000_000, &fs[2]),             // backwards
            (T0_US + 2 * TIMESTAMP_JUMP_US, &fs[3]), // jump
        ]);
        let tail = log_of(&[(T0_US + 2 * TIMESTAMP_JUMP_US + 1, &fs[2])]);
        log.extend_from_slice(&tail[..tail.len() - 4]);
        let (read, stats) = read_all(&log);
        let crcs: Vec<_> = read.iter().map(|r| r.crc).collect();
        assert_eq!(
            crcs,
            [
                CrcCheck::Valid,
                CrcCheck::UnknownId,
                CrcCheck::Valid,
                CrcCheck::Valid
            ]
        );
        assert_eq!(read[1].frame, unknown);
        assert_eq!(
            (stats.bad_crc_frames, stats.bad_crc_bytes),
            (1, corrupt.len() as u64)
        );
        assert_eq!(stats.truncated_bytes, tail.len() as u64 - 4);
        assert_eq!((stats.timestamps_backwards, stats.timestamp_jumps), (1, 1));
        assert_eq!(stats.bad_bytes, 0);
        assert_eq!(stats.bytes_read, log.len() as u64);
    }

    #[test]
    fn a_chance_frame_inside_noise_needs_a_plausible_timestamp() {
        let fs = frames();
        let mut log = log_of(&[(T0_US, &fs[0])]);
        let mut noise = b"zz".to_vec();
        noise.extend(log_of(&[(0x1122_3344_5566_7788, &fs[2])]));
        noise.extend_from_slice(b"zz");
        log.extend_from_slice(&noise);
        log.extend(log_of(&[(T0_US + 1, &fs[1])]));
        let (read, stats) = read_all(&log);
        let times: Vec<_> = read.iter().map(|r| r.timestamp_us).collect();
        assert_eq!(times, [T0_US, T0_US + 1]);
        assert_eq!(stats.bad_bytes, noise.len() as u64);
        // Right after a good record the same frame is a record (a clock jump, counted).
        let mut log = log_of(&[(T0_US, &fs[0]), (0x1122_3344_5566_7788, &fs[2])]);
        log.extend(log_of(&[(T0_US + 1, &fs[1])]));
        let (read, stats) = read_all(&log);
        assert_eq!(read.len(), 3);
        assert_eq!((stats.timestamp_jumps, stats.timestamps_backwards), (1, 1));
    }

    #[test]
    fn a_broken_record_does_not_swallow_the_next_one() {
        let fs = frames();
        // A record cut short (the radio lost the rest), then a good record.
        let cut = log_of(&[(T0_US + 1, &fs[2])]);
        let mut log = log_of(&[(T0_US, &fs[0])]);
        log.extend_from_slice(&cut[..cut.len() - 5]);
        log.extend(log_of(&[(T0_US + 2, &fs[1])]));
        let (read, stats) = read_all(&log);
        assert_eq!(read.len(), 2);
        assert_eq!(read[1].frame, fs[1]);
        assert_eq!(stats.skipped_bytes(), cut.len() as u64 - 5);
    }

    #[test]
    fn writer_reports_errors() {
        struct Full;
        impl Write for Full {
            fn write(&mut self, _: &[u8]) -> io::Result<usize> {
                Err(io::Error::new(io::ErrorKind::StorageFull, "disk full"))
            }
            fn flush(&mut self) -> io::Result<()> {
                Ok(())
            }
        }
        let mut w = TlogWriter::new(Full, "full.tlog");
        w.write(T0_US, &frames()[0]).unwrap(); // buffered
        let err = w.finish().err().expect("flush fails");
        assert!(err.to_string().contains("full.tlog"), "{err}");
    }

    #[test]
    fn reader_buffer_stays_bounded_on_long_noise() {
        let noise: Vec<u8> = (0..3_000_000u32)
            .map(|i| if i % 7 == 0 { 0xFE } else { (i * 31) as u8 })
            .collect();
        let mut r = TlogReader::new(noise.as_slice(), "noise");
        assert!(r.next_record().unwrap().is_none());
        assert!(r.buf.capacity() <= 4 * (READ_CHUNK + LOOKAHEAD));
        let s = r.stats();
        assert_eq!(
            s.bad_bytes + s.truncated_bytes + s.bad_crc_bytes + 8 * s.bad_crc_frames,
            3_000_000
        );
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig { cases: 256, ..Default::default() })]
        #[test]
        fn reader_never_panics_and_accounts_for_every_byte(data in proptest::collection::vec(proptest::prelude::any::<u8>(), 0..2000)) {
            let mut r = TlogReader::new(data.as_slice(), "fuzz");
            let mut in_records = 0u64;
            while let Some(rec) = r.next_record().unwrap() {
                in_records += (TIMESTAMP_LEN + rec.frame.bytes().len()) as u64;
            }
            let s = r.stats();
            proptest::prop_assert_eq!(s.bytes_read, data.len() as u64);
            proptest::prop_assert_eq!(in_records + s.skipped_bytes(), data.len() as u64);
        }
    }
}
