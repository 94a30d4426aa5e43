//! Memory bounds of the parsers that take outside bytes (issue 6): the datagram splitter
//! allocates nothing, and the tlog reader's allocations do not grow with the noise it skips.
//! A counting global allocator (this test binary only) measures it.
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use ucavlink::proto::{Chunk, Encoder, check_crc, split, ucav};
use ucavlink::replay::tlog::TlogReader;

struct Counting;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);
static LIVE_BYTES: AtomicUsize = AtomicUsize::new(0);
static PEAK_BYTES: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::SeqCst);
        let live = LIVE_BYTES.fetch_add(layout.size(), Ordering::SeqCst) + layout.size();
        PEAK_BYTES.fetch_max(live, Ordering::SeqCst);
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        LIVE_BYTES.fetch_sub(layout.size(), Ordering::SeqCst);
        // SAFETY: `ptr` came from `alloc` above with this layout.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// Deterministic noise rich in start bytes (the splitter's worst case).
fn noise(len: usize) -> Vec<u8> {
    let mut state: u64 = 0x9E37_79B9_7F4A_7C15;
    (0..len)
        .map(|_| {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            match state >> 62 {
                0 => 0xFD,
                1 => 0xFE,
                _ => (state >> 40) as u8,
            }
        })
        .collect()
}

// One test function: the counters are global, and tests in one binary run in parallel.
#[test]
fn parsers_allocate_independently_of_garbage() {
    let mut enc = Encoder::new(1, 1);
    let frame = enc.encode(&ucav::MavMessage::HEARTBEAT(ucav::HEARTBEAT_DATA::default()));
    let mut datagram = noise(1 << 20);
    datagram.extend_from_slice(&frame);
    // Warm the CRC-extra table (allocated once per process).
    let _ = split(&frame).count();

    let before = ALLOCATIONS.load(Ordering::SeqCst);
    let mut frames = 0;
    let mut covered = 0;
    for chunk in split(&datagram) {
        covered += match chunk {
            Chunk::Frame(f) => {
                let _ = check_crc(&f);
                frames += usize::from(f.bytes() == frame.as_slice());
                f.bytes().len()
            }
            Chunk::Garbage(g) | Chunk::Truncated(g) => g.len(),
        };
    }
    assert_eq!(
        ALLOCATIONS.load(Ordering::SeqCst) - before,
        0,
        "split allocates"
    );
    assert_eq!(covered, datagram.len());
    assert_eq!(frames, 1, "the frame after 1 MiB of noise is found");

    // The tlog reader over 8 MiB of noise: the peak of live memory stays near its buffer.
    let log = noise(8 << 20);
    let base = LIVE_BYTES.load(Ordering::SeqCst);
    PEAK_BYTES.store(base, Ordering::SeqCst);
    let mut reader = TlogReader::new(log.as_slice(), "noise");
    while reader.next_record().expect("memory source").is_some() {}
    let peak = PEAK_BYTES.load(Ordering::SeqCst) - base;
    let stats = reader.stats();
    assert_eq!(stats.bytes_read, log.len() as u64);
    println!(
        "tlog reader over {} MiB of noise: peak {} KiB above the input, {} records",
        log.len() >> 20,
        peak >> 10,
        stats.records
    );
    assert!(peak < 512 * 1024, "peak {peak} bytes");
}
