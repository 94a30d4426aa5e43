//! Per-frame costs of the wire layer: split + CRC check, decode, encode, the vertical rewrite,
//! signing and verification, and tlog reading. `cargo bench --bench proto`.
use std::hint::black_box;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use ucavlink::proto::rewrite::{FieldConventions, VerticalTarget, rewrite_vertical};
use ucavlink::proto::signing::{Signer, SigningKey, SigningVerifier};
use ucavlink::proto::{Chunk, Encoder, FrameView, check_crc, decode, split, ucav};
use ucavlink::replay::tlog::TlogReader;

const T0: f64 = 1_767_225_600.0;

fn gpi() -> ucav::MavMessage {
    ucav::MavMessage::GLOBAL_POSITION_INT(ucav::GLOBAL_POSITION_INT_DATA {
        time_boot_ms: 1000,
        lat: 473_977_420,
        lon: 85_455_940,
        alt: 8_000_500,
        relative_alt: 500,
        vx: 24_600,
        vy: -3,
        vz: 325,
        hdg: 9000,
    })
}

fn bench_wire(c: &mut Criterion) {
    let mut enc = Encoder::new(1, 1);
    let frames: Vec<Vec<u8>> = (0..10)
        .map(|i| {
            if i % 2 == 0 {
                enc.encode(&gpi())
            } else {
                enc.encode(&ucav::MavMessage::ATTITUDE(ucav::ATTITUDE_DATA {
                    roll: 0.1,
                    pitch: 0.05 * i as f32,
                    ..Default::default()
                }))
            }
        })
        .collect();
    let datagram = frames.concat();

    let mut g = c.benchmark_group("wire");
    g.throughput(Throughput::Elements(frames.len() as u64));
    g.bench_function("split+check_crc, 10 frames", |b| {
        b.iter(|| {
            let mut valid = 0;
            for chunk in split(black_box(&datagram)) {
                if let Chunk::Frame(f) = chunk {
                    valid += usize::from(check_crc(&f) == ucavlink::proto::CrcCheck::Valid);
                }
            }
            valid
        })
    });
    g.throughput(Throughput::Elements(1));
    let one = &frames[0];
    g.bench_function("decode GLOBAL_POSITION_INT", |b| {
        b.iter(|| decode(&FrameView::new(black_box(one)).unwrap()))
    });
    g.bench_function("encode GLOBAL_POSITION_INT", |b| {
        b.iter(|| enc.encode(black_box(&gpi())))
    });
    let target = VerticalTarget {
        altitude_m: 8012.5,
        climb_m_s: 3.25,
        conventions: FieldConventions {
            local_origin_altitude_m: Some(7900.0),
            vfr_hud_alt_offset_m: Some(0.0),
            ..FieldConventions::default()
        },
    };
    g.bench_function("rewrite_vertical", |b| {
        b.iter(|| rewrite_vertical(&FrameView::new(black_box(one)).unwrap(), &target, None))
    });
    let key = SigningKey::from_passphrase("bench");
    let mut signer = Signer::new(key.clone(), 1);
    g.bench_function("rewrite_vertical + sign", |b| {
        b.iter(|| {
            rewrite_vertical(
                &FrameView::new(black_box(one)).unwrap(),
                &target,
                Some((&mut signer, T0)),
            )
        })
    });
    let signed: Vec<Vec<u8>> = (0..100_000)
        .map(|i| enc.encode_signed(&gpi(), &mut signer, T0 + i as f64))
        .collect();
    let mut verifier = SigningVerifier::new(key);
    let mut next = signed.iter().cycle();
    g.bench_function("verify signed (accept or replay)", |b| {
        b.iter(|| {
            let f = next.next().unwrap();
            verifier.verify(&FrameView::new(f).unwrap(), T0).is_ok()
        })
    });
    g.finish();
}

fn bench_tlog(c: &mut Criterion) {
    // Committed with the repository: a missing file is an error, not a skipped bench.
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/data/arducopter-flight-v1.tlog"
    );
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{path}: {e}"));
    let mut g = c.benchmark_group("tlog");
    g.throughput(Throughput::Bytes(bytes.len() as u64));
    g.sample_size(20);
    g.bench_function(
        "read arducopter-flight-v1.tlog (2.7 MB, 75k records)",
        |b| {
            b.iter(|| {
                let mut r = TlogReader::new(black_box(bytes.as_slice()), "bench");
                let mut n = 0u64;
                while let Ok(Some(_)) = r.next_record() {
                    n += 1;
                }
                n
            })
        },
    );
    g.finish();
}

criterion_group! {
    name = benches;
    // No plots: the machines have no fonts for criterion's plotters backend.
    config = Criterion::default().without_plots();
    targets = bench_wire, bench_tlog
}
criterion_main!(benches);
