//! The datagram splitter and everything the gateway does with outside frames: CRC check,
//! decode (both dialects), signature verification, the vertical rewrite.
#![no_main]
use libfuzzer_sys::fuzz_target;
use ucavlink::proto::rewrite::{VerticalTarget, rewrite_vertical};
use ucavlink::proto::signing::{SigningKey, SigningVerifier};
use ucavlink::proto::{Chunk, CrcCheck, FrameView, check_crc, decode, decode_ardupilot, split};

fuzz_target!(|data: &[u8]| {
    let mut verifier = SigningVerifier::new(SigningKey::from_passphrase("fuzz"));
    let target = VerticalTarget {
        altitude_m: 8000.0,
        climb_m_s: -2.5,
        local_origin_altitude_m: Some(7900.0),
    };
    let mut covered = 0;
    for chunk in split(data) {
        let bytes = match chunk {
            Chunk::Frame(frame) => {
                let check = check_crc(&frame);
                let _ = decode(&frame);
                let _ = decode_ardupilot(&frame);
                let _ = verifier.verify(&frame, 1.77e9);
                if let Some(out) = rewrite_vertical(&frame, &target, None) {
                    assert_eq!(check, CrcCheck::Valid);
                    let view = FrameView::new(&out).expect("a rewritten frame is one frame");
                    assert_eq!(check_crc(&view), CrcCheck::Valid);
                    assert_eq!(
                        (view.seq(), view.sysid(), view.compid(), view.msgid()),
                        (frame.seq(), frame.sysid(), frame.compid(), frame.msgid())
                    );
                }
                frame.bytes()
            }
            Chunk::Garbage(g) | Chunk::Truncated(g) => g,
        };
        // Chunks tile the input byte-exact.
        assert_eq!(&data[covered..covered + bytes.len()], bytes);
        covered += bytes.len();
    }
    assert_eq!(covered, data.len());
});
