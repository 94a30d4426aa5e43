//! Per-packet impairments (docs/design.md, "The link"): Bernoulli and Gilbert–Elliott loss,
//! duplicate, corrupt and rate limit. Each is one small type implementing [`Impairment`]; a
//! direction applies them in the order its profile lists them, the way smoltcp's FaultInjector
//! wraps a device.

use serde::{Deserialize, Serialize};

use super::LinkError;
use super::delay::KeyCheck;
use super::rng::LinkRng;

/// Why a packet never left a direction.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum DropReason {
    /// A loss model (Bernoulli or Gilbert–Elliott) dropped it.
    Loss,
    /// The direction's queue held `queue_limit` packets already.
    QueueFull,
    /// The rate limiter's byte queue was full.
    Rate,
}

/// A packet on its way through a direction's impairments.
#[derive(Debug, Clone, PartialEq)]
pub struct InFlight {
    /// The frame's bytes.
    pub frame: Vec<u8>,
    /// The earliest time it may start its propagation delay (a rate limiter pushes it later).
    pub ready_s: f64,
    /// Whether an impairment changed its bytes (so a checksum made before is stale).
    pub corrupted: bool,
}

/// What an impairment did to one packet.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// Unchanged; on to the next stage.
    Pass,
    /// Dropped, for this reason.
    Drop(DropReason),
    /// Keep it and send a copy right after it (the copy meets the later impairments too).
    Duplicate,
    /// The frame's bytes were changed.
    Corrupted,
}

/// One impairment stage.
pub trait Impairment: Send {
    /// Applies this stage to `packet` at `now_s` (s), possibly changing it.
    fn apply(&mut self, now_s: f64, packet: &mut InFlight) -> Verdict;
}

/// An impairment as written in a profile: `{ kind = "bernoulli", p = 0.01, seed = 7 }`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum ImpairmentConfig {
    /// Each packet lost independently with probability `p`.
    Bernoulli {
        /// Loss probability per packet.
        p: f64,
        /// Seed of the draws.
        seed: u64,
    },
    /// Two-state loss: good → bad with probability `p`, bad → good with `r` per packet (mean
    /// bad run 1/r packets); loss probability `loss_bad` (default 1) and `loss_good` (default 0).
    GilbertElliott {
        /// Probability of good → bad per packet.
        p: f64,
        /// Probability of bad → good per packet.
        r: f64,
        /// Loss probability in the bad state.
        #[serde(default = "certain")]
        loss_bad: f64,
        /// Loss probability in the good state.
        #[serde(default)]
        loss_good: f64,
        /// Seed of the draws.
        seed: u64,
    },
    /// Each packet sent twice with probability `p`.
    Duplicate {
        /// Duplication probability per packet.
        p: f64,
        /// Seed of the draws.
        seed: u64,
    },
    /// One byte of the frame flipped with probability `p`, inside the MAVLink payload or CRC
    /// when the frame is MAVLink, so the receiver sees a CRC failure.
    Corrupt {
        /// Corruption probability per packet.
        p: f64,
        /// Seed of the draws.
        seed: u64,
    },
    /// A serial link of `bytes_per_s` with a transmit queue of `queue_bytes`: a packet waits
    /// for the ones before it, and is dropped when the queue cannot take it.
    Rate {
        /// The line rate, bytes/s.
        bytes_per_s: f64,
        /// The transmit queue's capacity, bytes.
        #[serde(alias = "queue")]
        queue_bytes: u64,
    },
}

fn certain() -> f64 {
    1.0
}

impl ImpairmentConfig {
    /// Checks every number, naming `prefix.key` and `origin` on error.
    pub fn validate(&self, origin: &str, prefix: &str) -> Result<(), LinkError> {
        let c = KeyCheck::new(origin, prefix);
        match self {
            Self::Bernoulli { p, .. } | Self::Duplicate { p, .. } | Self::Corrupt { p, .. } => {
                c.probability("p", *p)
            }
            Self::GilbertElliott {
                p,
                r,
                loss_bad,
                loss_good,
                ..
            } => {
                c.probability("p", *p)?;
                c.probability("r", *r)?;
                c.probability("loss_bad", *loss_bad)?;
                c.probability("loss_good", *loss_good)
            }
            Self::Rate {
                bytes_per_s,
                queue_bytes,
            } => {
                c.positive("bytes_per_s", *bytes_per_s)?;
                if *queue_bytes == 0 {
                    return Err(c.fail("queue_bytes", "must be at least 1".to_string()));
                }
                Ok(())
            }
        }
    }

    /// The stage, its seed shifted by `seed_offset` (wrapping).
    pub fn build(&self, seed_offset: u64) -> Box<dyn Impairment> {
        let rng = |seed: &u64| LinkRng::new(seed.wrapping_add(seed_offset));
        match self {
            Self::Bernoulli { p, seed } => Box::new(RandomVerdict {
                p: *p,
                verdict: Verdict::Drop(DropReason::Loss),
                rng: rng(seed),
            }),
            Self::GilbertElliott {
                p,
                r,
                loss_bad,
                loss_good,
                seed,
            } => Box::new(GilbertElliottLoss {
                p_good_to_bad: *p,
                r_bad_to_good: *r,
                loss_bad: *loss_bad,
                loss_good: *loss_good,
                in_bad_state: false,
                rng: rng(seed),
            }),
            Self::Duplicate { p, seed } => Box::new(RandomVerdict {
                p: *p,
                verdict: Verdict::Duplicate,
                rng: rng(seed),
            }),
            Self::Corrupt { p, seed } => Box::new(Corrupt {
                p: *p,
                rng: rng(seed),
            }),
            Self::Rate {
                bytes_per_s,
                queue_bytes,
            } => Box::new(RateLimit {
                bytes_per_s: *bytes_per_s,
                queue_bytes: *queue_bytes as f64,
                busy_until_s: f64::NEG_INFINITY,
            }),
        }
    }
}

/// Independent loss (`bernoulli`) or duplication (`duplicate`): `verdict` with probability `p`.
#[derive(Debug, Clone)]
pub struct RandomVerdict {
    p: f64,
    verdict: Verdict,
    rng: LinkRng,
}

impl Impairment for RandomVerdict {
    fn apply(&mut self, _now_s: f64, _packet: &mut InFlight) -> Verdict {
        if self.rng.chance(self.p) {
            self.verdict
        } else {
            Verdict::Pass
        }
    }
}

/// Bursty loss: a two-state Markov chain stepped once per packet, then the state's loss draw.
#[derive(Debug, Clone)]
pub struct GilbertElliottLoss {
    p_good_to_bad: f64,
    r_bad_to_good: f64,
    loss_bad: f64,
    loss_good: f64,
    in_bad_state: bool,
    rng: LinkRng,
}

impl Impairment for GilbertElliottLoss {
    fn apply(&mut self, _now_s: f64, _packet: &mut InFlight) -> Verdict {
        let leave = if self.in_bad_state {
            self.r_bad_to_good
        } else {
            self.p_good_to_bad
        };
        if self.rng.chance(leave) {
            self.in_bad_state = !self.in_bad_state;
        }
        let loss = if self.in_bad_state {
            self.loss_bad
        } else {
            self.loss_good
        };
        if self.rng.chance(loss) {
            Verdict::Drop(DropReason::Loss)
        } else {
            Verdict::Pass
        }
    }
}

/// Flips one byte of a packet with probability p (see [`ImpairmentConfig::Corrupt`]).
#[derive(Debug, Clone)]
pub struct Corrupt {
    p: f64,
    rng: LinkRng,
}

/// The byte range a flip must hit for a MAVLink receiver to see a CRC failure rather than a
/// lost start byte or a wrong length: payload and CRC (not the signature, which has its own
/// check). Anything not recognisably MAVLink may be hit anywhere.
fn crc_covered_range(frame: &[u8]) -> std::ops::Range<usize> {
    let header_len = match frame.first() {
        Some(0xFD) => 10,
        Some(0xFE) => 6,
        _ => return 0..frame.len(),
    };
    match frame.get(1) {
        Some(&payload_len) if frame.len() > header_len => {
            header_len..frame.len().min(header_len + usize::from(payload_len) + 2)
        }
        _ => 0..frame.len(),
    }
}

/// Flips exactly one byte (XOR with a non-zero mask) in the CRC-covered part of `frame`.
pub fn flip_one_byte(frame: &mut [u8], rng: &mut LinkRng) -> bool {
    let range = crc_covered_range(frame);
    if range.is_empty() {
        return false;
    }
    let index = range.start + rng.below(range.len());
    let mask = 1 + rng.below(255) as u8;
    frame[index] ^= mask;
    true
}

impl Impairment for Corrupt {
    fn apply(&mut self, _now_s: f64, packet: &mut InFlight) -> Verdict {
        if self.rng.chance(self.p) && flip_one_byte(&mut packet.frame, &mut self.rng) {
            Verdict::Corrupted
        } else {
            Verdict::Pass
        }
    }
}

/// A serialising link: packets leave one after another at `bytes_per_s`.
#[derive(Debug, Clone)]
pub struct RateLimit {
    bytes_per_s: f64,
    queue_bytes: f64,
    /// When the last accepted packet finishes transmitting.
    busy_until_s: f64,
}

impl Impairment for RateLimit {
    fn apply(&mut self, _now_s: f64, packet: &mut InFlight) -> Verdict {
        let start_s = packet.ready_s;
        let backlog_bytes = (self.busy_until_s - start_s).max(0.0) * self.bytes_per_s;
        let len = packet.frame.len() as f64;
        if backlog_bytes + len > self.queue_bytes {
            return Verdict::Drop(DropReason::Rate);
        }
        let departure_s = self.busy_until_s.max(start_s) + len / self.bytes_per_s;
        self.busy_until_s = departure_s;
        packet.ready_s = departure_s;
        Verdict::Pass
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(config: &ImpairmentConfig, packets: usize) -> Vec<Verdict> {
        let mut stage = config.build(0);
        (0..packets)
            .map(|k| {
                let mut packet = InFlight {
                    frame: vec![0xAA; 20],
                    ready_s: k as f64 * 1e-3,
                    corrupted: false,
                };
                stage.apply(packet.ready_s, &mut packet)
            })
            .collect()
    }

    fn lost(verdicts: &[Verdict]) -> Vec<bool> {
        verdicts
            .iter()
            .map(|v| *v == Verdict::Drop(DropReason::Loss))
            .collect()
    }

    #[test]
    fn bernoulli_loss_rate_converges_to_p() {
        for p in [0.01, 0.1, 0.5] {
            let losses = lost(&run(&ImpairmentConfig::Bernoulli { p, seed: 21 }, 400_000));
            let rate = losses.iter().filter(|&&l| l).count() as f64 / losses.len() as f64;
            // 4 standard errors of a binomial proportion.
            let tolerance = 4.0 * (p * (1.0 - p) / losses.len() as f64).sqrt();
            assert!((rate - p).abs() < tolerance, "p {p}: rate {rate}");
        }
    }

    #[test]
    fn same_seed_same_losses_other_seed_other_losses() {
        let config = |seed| ImpairmentConfig::Bernoulli { p: 0.2, seed };
        assert_eq!(run(&config(5), 10_000), run(&config(5), 10_000));
        assert_ne!(run(&config(5), 10_000), run(&config(6), 10_000));
    }

    #[test]
    fn gilbert_elliott_losses_come_in_bursts_of_mean_one_over_r() {
        let (p, r) = (0.02, 0.25);
        let config = ImpairmentConfig::GilbertElliott {
            p,
            r,
            loss_bad: 1.0,
            loss_good: 0.0,
            seed: 3,
        };
        let losses = lost(&run(&config, 1_000_000));
        let mut bursts = Vec::new();
        let mut current = 0usize;
        for &l in &losses {
            if l {
                current += 1;
            } else if current > 0 {
                bursts.push(current);
                current = 0;
            }
        }
        let mean_burst = bursts.iter().sum::<usize>() as f64 / bursts.len() as f64;
        assert!(
            (mean_burst - 1.0 / r).abs() / (1.0 / r) < 0.03,
            "mean burst {mean_burst}"
        );
        let rate = losses.iter().filter(|&&l| l).count() as f64 / losses.len() as f64;
        let stationary = p / (p + r);
        assert!(
            (rate - stationary).abs() / stationary < 0.03,
            "rate {rate} vs {stationary}"
        );
        // Bursty: the same loss rate from Bernoulli would give bursts of 1/(1 − rate) ≈ 1.08.
        assert!(mean_burst > 3.0);
    }

    #[test]
    fn gilbert_elliott_good_state_losses() {
        // Never entering the bad state: it is Bernoulli with loss_good.
        let config = ImpairmentConfig::GilbertElliott {
            p: 0.0,
            r: 0.5,
            loss_bad: 1.0,
            loss_good: 0.1,
            seed: 9,
        };
        let losses = lost(&run(&config, 200_000));
        let rate = losses.iter().filter(|&&l| l).count() as f64 / losses.len() as f64;
        assert!((rate - 0.1).abs() < 0.003, "rate {rate}");
    }

    /// A MAVLink 2 frame: header (10), payload, CRC (2), optional signature (13).
    fn mavlink2_frame(payload_len: u8, signed: bool) -> Vec<u8> {
        let mut frame = vec![0xFD, payload_len, u8::from(signed), 0, 7, 1, 1, 0, 0, 0];
        frame.extend((0..payload_len).map(|k| k.wrapping_mul(37)));
        frame.extend([0x12, 0x34]);
        if signed {
            frame.extend([0x5A; 13]);
        }
        frame
    }

    #[test]
    fn corrupt_flips_exactly_one_byte_inside_payload_or_crc() {
        let mut rng = LinkRng::new(17);
        for (frame, covered) in [
            (mavlink2_frame(30, false), 10..42),
            (mavlink2_frame(30, true), 10..42),
            (mavlink2_frame(0, false), 10..12),
            (
                vec![0xFE, 9, 0, 1, 1, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 0xAB, 0xCD],
                6..17,
            ),
            (vec![1, 2, 3, 4, 5], 0..5),
        ] {
            for _ in 0..500 {
                let mut corrupted = frame.clone();
                assert!(flip_one_byte(&mut corrupted, &mut rng));
                let changed: Vec<usize> = (0..frame.len())
                    .filter(|&i| frame[i] != corrupted[i])
                    .collect();
                assert_eq!(changed.len(), 1, "{frame:?}");
                assert!(
                    covered.contains(&changed[0]),
                    "byte {} of {frame:?}",
                    changed[0]
                );
            }
        }
        assert!(!flip_one_byte(&mut [], &mut rng));
    }

    #[test]
    fn corrupt_stage_reports_what_it_changed() {
        let mut stage = ImpairmentConfig::Corrupt { p: 0.3, seed: 2 }.build(0);
        let mut corrupted = 0;
        for _ in 0..10_000 {
            let original = mavlink2_frame(20, false);
            let mut packet = InFlight {
                frame: original.clone(),
                ready_s: 0.0,
                corrupted: false,
            };
            let verdict = stage.apply(0.0, &mut packet);
            assert_eq!(verdict == Verdict::Corrupted, packet.frame != original);
            corrupted += usize::from(verdict == Verdict::Corrupted);
        }
        assert!((2_800..3_200).contains(&corrupted), "{corrupted}");
    }

    #[test]
    fn rate_limit_serialises_and_drops_beyond_its_queue() {
        let mut stage = ImpairmentConfig::Rate {
            bytes_per_s: 1000.0,
            queue_bytes: 500,
        }
        .build(0);
        let verdicts: Vec<(Verdict, f64)> = (0..8)
            .map(|_| {
                let mut packet = InFlight {
                    frame: vec![0; 100],
                    ready_s: 0.0,
                    corrupted: false,
                };
                (stage.apply(0.0, &mut packet), packet.ready_s)
            })
            .collect();
        for (k, &(verdict, ready_s)) in verdicts.iter().enumerate() {
            if k < 5 {
                assert_eq!(verdict, Verdict::Pass);
                assert!(
                    (ready_s - 0.1 * (k + 1) as f64).abs() < 1e-12,
                    "packet {k}: {ready_s}"
                );
            } else {
                assert_eq!(verdict, Verdict::Drop(DropReason::Rate));
            }
        }
        // Once the backlog drains, packets pass again, each 0.1 s of transmission.
        let mut packet = InFlight {
            frame: vec![0; 100],
            ready_s: 0.45,
            corrupted: false,
        };
        assert_eq!(stage.apply(0.45, &mut packet), Verdict::Pass);
        assert!((packet.ready_s - 0.6).abs() < 1e-12);
    }
}
