//! `--tlog DIR`: records a gateway session as two tlogs, as MAVProxy writes them — each frame as a
//! big-endian u64 of µs since the Unix epoch followed by the raw frame
//! (docs/design.md, "Files and commands"): the ground side (`ucavlink-<unix>-ground.tlog`) and the
//! vehicle side (`ucavlink-<unix>-vehicle.tlog`).

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use crate::proto::{self, Chunk};

use super::GatewayError;

/// Which side of the gateway a tlog records.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TlogSide {
    /// What the ground stations received (compensated) and sent.
    Ground,
    /// What the vehicle sent, as it reached the gateway, before the emulated link.
    Vehicle,
}

impl TlogSide {
    fn name(self) -> &'static str {
        match self {
            Self::Ground => "ground",
            Self::Vehicle => "vehicle",
        }
    }
}

/// Records a session as a ground-side and a vehicle-side tlog.
pub struct TlogRecorder {
    path: PathBuf,
    out: BufWriter<File>,
    frames: u64,
}

impl TlogRecorder {
    /// Creates `DIR/ucavlink-<unix seconds>-<side>.tlog` (and DIR).
    pub fn create(dir: &Path, unix_time_s: f64, side: TlogSide) -> Result<Self, GatewayError> {
        std::fs::create_dir_all(dir)
            .map_err(|e| GatewayError::io(format!("creating {}", dir.display()), e))?;
        let path = dir.join(format!(
            "ucavlink-{}-{}.tlog",
            unix_time_s as u64,
            side.name()
        ));
        let file = File::create(&path)
            .map_err(|e| GatewayError::io(format!("creating {}", path.display()), e))?;
        Ok(Self {
            path,
            out: BufWriter::new(file),
            frames: 0,
        })
    }

    /// The directory the tlogs are written to.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Records every complete frame of `datagram` at `unix_time_s`.
    pub fn record(&mut self, unix_time_s: f64, datagram: &[u8]) -> Result<(), GatewayError> {
        let stamp = ((unix_time_s.max(0.0) * 1e6) as u64).to_be_bytes();
        for chunk in proto::split(datagram) {
            if let Chunk::Frame(f) = chunk {
                self.out
                    .write_all(&stamp)
                    .and_then(|()| self.out.write_all(f.bytes()))
                    .map_err(|e| GatewayError::io(format!("writing {}", self.path.display()), e))?;
                self.frames += 1;
            }
        }
        Ok(())
    }

    /// Flushes the file; returns how many frames it holds.
    pub fn finish(mut self) -> Result<u64, GatewayError> {
        self.out
            .flush()
            .map_err(|e| GatewayError::io(format!("writing {}", self.path.display()), e))?;
        Ok(self.frames)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::proto::Encoder;
    use ucavlink_dialect::ucav::{HEARTBEAT_DATA, MavMessage};

    #[test]
    fn records_stamped_frames() {
        let dir = std::env::temp_dir().join(format!("ucavlink-tlog-test-{}", std::process::id()));
        let mut rec = TlogRecorder::create(&dir, 1.7e9, TlogSide::Vehicle).unwrap();
        assert!(rec.path().ends_with("ucavlink-1700000000-vehicle.tlog"));
        let frame = Encoder::new(1, 1).encode(&MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()));
        rec.record(1.7e9 + 0.25, &frame).unwrap();
        let path = rec.path().to_path_buf();
        assert_eq!(rec.finish().unwrap(), 1);
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(bytes.len(), 8 + frame.len());
        let stamp = u64::from_be_bytes(bytes[..8].try_into().unwrap());
        assert_eq!(stamp, 1_700_000_000_250_000);
        assert_eq!(&bytes[8..], frame.as_slice());
        let _ = std::fs::remove_dir_all(&dir);
    }
}
