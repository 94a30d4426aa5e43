//! `ucavlink tlog info LOG [--json]`: what a tlog holds (message counts by ArduPilot dialect
//! name, duration, sources) and what the reader had to skip (noise, bad CRCs, truncation).
use std::path::PathBuf;

use anyhow::Context;
use ucavlink::replay::tlog::{TlogSummary, summarize};

#[derive(clap::Args, Debug, Default)]
pub struct TlogArgs {
    #[command(subcommand)]
    pub command: Option<TlogCommand>,
}

#[derive(clap::Subcommand, Debug)]
pub enum TlogCommand {
    /// Message counts, duration, system/component ids and skipped bytes of a tlog.
    Info {
        /// The tlog file.
        log: PathBuf,
        /// Print JSON instead of a table.
        #[arg(long)]
        json: bool,
    },
}

pub fn run(args: TlogArgs) -> anyhow::Result<()> {
    match args.command {
        None => anyhow::bail!("`ucavlink tlog` needs a subcommand: `ucavlink tlog info LOG`"),
        Some(TlogCommand::Info { log, json }) => {
            let summary = summarize(&log)?;
            if json {
                let text = serde_json::to_string_pretty(&summary).context("encoding JSON")?;
                println!("{text}");
            } else {
                print!("{}", render(&summary));
            }
            Ok(())
        }
    }
}

fn render(s: &TlogSummary) -> String {
    use std::fmt::Write;
    let mut out = String::new();
    let st = &s.stats;
    let _ = writeln!(out, "{}: {} bytes", s.path, s.file_bytes);
    let _ = writeln!(
        out,
        "records: {} ({} MAVLink 1, {} MAVLink 2, {} signed, {} of unknown ids)",
        st.records, s.v1_records, s.v2_records, s.signed_records, st.unknown_id_records
    );
    let _ = writeln!(
        out,
        "duration: {:.1} s ({:.1} min), {} to {}",
        s.duration_s,
        s.duration_s / 60.0,
        s.first_timestamp_us.map_or_else(|| "-".into(), utc),
        s.last_timestamp_us.map_or_else(|| "-".into(), utc),
    );
    let _ = writeln!(
        out,
        "skipped: {} bad bytes (noise), {} bad-CRC frames ({} bytes), {} bytes of a truncated \
         last record",
        st.bad_bytes, st.bad_crc_frames, st.bad_crc_bytes, st.truncated_bytes
    );
    if st.timestamps_backwards + st.timestamp_jumps > 0 {
        let _ = writeln!(
            out,
            "timestamps: {} steps backwards, {} jumps of more than an hour",
            st.timestamps_backwards, st.timestamp_jumps
        );
    }
    let _ = writeln!(out, "sources (sysid/compid: records):");
    for src in &s.sources {
        let _ = writeln!(
            out,
            "  {:>3}/{:<3} {:>8}",
            src.sysid, src.compid, src.records
        );
    }
    let _ = writeln!(out, "messages:");
    let mut by_count: Vec<_> = s.messages.iter().collect();
    by_count.sort_by(|a, b| b.1.cmp(a.1).then(a.0.cmp(b.0)));
    for (name, n) in by_count {
        let _ = writeln!(out, "  {name:<28} {n:>8}");
    }
    out
}

/// A tlog timestamp (µs since the Unix epoch) as `YYYY-MM-DD HH:MM:SS UTC`.
fn utc(timestamp_us: u64) -> String {
    let secs = timestamp_us / 1_000_000;
    let (days, rem) = ((secs / 86_400) as i64, secs % 86_400);
    // Civil date from days since 1970-01-01 (H. Hinnant's algorithm).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!(
        "{year:04}-{month:02}-{day:02} {:02}:{:02}:{:02} UTC",
        rem / 3600,
        rem / 60 % 60,
        rem % 60
    )
}

#[cfg(test)]
mod tests {
    #[test]
    fn utc_dates() {
        assert_eq!(super::utc(0), "1970-01-01 00:00:00 UTC");
        // 2015-07-05 00:26:43 UTC: the first record of the ArduCopter log.
        assert_eq!(super::utc(1_436_056_003_484_195), "2015-07-05 00:26:43 UTC");
        assert_eq!(super::utc(951_782_400_000_000), "2000-02-29 00:00:00 UTC");
    }
}
