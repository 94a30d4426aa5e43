//! The tlog reader on arbitrary files: no panic, every byte in a record or counted as skipped.
#![no_main]
use libfuzzer_sys::fuzz_target;
use ucavlink::replay::tlog::TlogReader;

fuzz_target!(|data: &[u8]| {
    let mut reader = TlogReader::new(data, "fuzz");
    let mut in_records = 0u64;
    while let Ok(Some(record)) = reader.next_record() {
        in_records += 8 + record.frame.bytes().len() as u64;
    }
    let stats = reader.stats();
    assert_eq!(stats.bytes_read, data.len() as u64);
    assert_eq!(in_records + stats.skipped_bytes(), data.len() as u64);
});
