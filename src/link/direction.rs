//! One direction of the emulated link as the gateway runs it: impairments in profile order,
//! then the delay, then one ordered release queue (FIFO, or by release time when `reorder`),
//! bounded by `queue_limit`, with the direction's statistics.

use std::cmp::{Ordering, Reverse};
use std::collections::{BinaryHeap, VecDeque};

use serde::{Deserialize, Serialize};

use super::LinkError;
use super::delay::{DelayConfig, DelayProcess, KeyCheck};
use super::impair::{DropReason, Impairment, ImpairmentConfig, InFlight, Verdict};
use super::stats::DelayHistogram;

/// A direction's queue bound when the profile gives none: 0.6 s of a 400k frames/s flood.
pub const DEFAULT_QUEUE_LIMIT: usize = 262_144;

fn default_queue_limit() -> usize {
    DEFAULT_QUEUE_LIMIT
}

/// `[uplink]` / `[downlink]` of a link profile.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DirectionConfig {
    /// The propagation delay process.
    pub delay: DelayConfig,
    /// The impairments, applied in this order before the delay.
    #[serde(default)]
    pub impairments: Vec<ImpairmentConfig>,
    /// Let packets overtake each other when a later one gets a shorter delay.
    #[serde(default)]
    pub reorder: bool,
    /// Packets held at most; one more is dropped and counted as `queue_full`.
    #[serde(default = "default_queue_limit")]
    pub queue_limit: usize,
}

impl DirectionConfig {
    /// No delay, no impairment.
    pub fn transparent() -> Self {
        Self {
            delay: DelayConfig::Constant { delay_s: 0.0 },
            impairments: Vec::new(),
            reorder: false,
            queue_limit: DEFAULT_QUEUE_LIMIT,
        }
    }

    /// Checks the section `section` (`uplink`, `downlink`) of the profile `origin`.
    pub fn validate(&self, origin: &str, section: &str) -> Result<(), LinkError> {
        self.delay.validate(origin, &format!("{section}.delay"))?;
        for (index, impairment) in self.impairments.iter().enumerate() {
            impairment.validate(origin, &format!("{section}.impairments[{index}]"))?;
        }
        if self.queue_limit == 0 {
            let message = "must be at least 1".to_string();
            return Err(KeyCheck::new(origin, section).fail("queue_limit", message));
        }
        Ok(())
    }
}

/// Drops by reason.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct DropCounts {
    /// Lost by a loss model.
    pub loss: u64,
    /// Refused by a full queue.
    pub queue_full: u64,
    /// Refused by a rate limiter.
    pub rate: u64,
}

impl DropCounts {
    fn count(&mut self, reason: DropReason) {
        match reason {
            DropReason::Loss => self.loss += 1,
            DropReason::QueueFull => self.queue_full += 1,
            DropReason::Rate => self.rate += 1,
        }
    }
    /// Every drop, whatever the reason.
    pub fn total(&self) -> u64 {
        self.loss + self.queue_full + self.rate
    }
}

/// What one direction did, for `UCAV_LINK_STATUS`, periodic logs and `--stats`.
#[derive(Debug, Clone, Default, Serialize)]
pub struct DirectionStats {
    /// Packets pushed (before impairments).
    pub frames_in: u64,
    /// Packets released (duplicates included).
    pub frames_out: u64,
    /// Bytes pushed.
    pub bytes_in: u64,
    /// Bytes released (duplicates included).
    pub bytes_out: u64,
    /// Packets dropped, by reason.
    pub dropped: DropCounts,
    /// Packets duplicated.
    pub duplicated: u64,
    /// Packets whose bytes were corrupted.
    pub corrupted: u64,
    /// Packets waiting now, and the most ever waiting.
    pub queue_len: usize,
    /// The most packets ever waiting.
    pub queue_peak: usize,
    /// Requested delay of each queued packet (release − entry: propagation, rate limit and
    /// FIFO hold together).
    pub delay: DelayHistogram,
}

/// A packet released by [`Direction::pop_due`].
#[derive(Debug, Clone, PartialEq)]
pub struct Released<O = u32> {
    /// The frame's bytes, as impaired.
    pub frame: Vec<u8>,
    /// Where the packet came from, as the caller tagged it at `push`.
    pub tag: O,
    /// When it was pushed, s.
    pub entered_s: f64,
    /// When it was due; the caller's lateness is its release time minus this.
    pub requested_release_s: f64,
    /// Whether the link corrupted its bytes: a checksum checked before it entered is stale.
    pub corrupted: bool,
}

/// What [`Direction::push`] did with a packet.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PushOutcome {
    /// `copies` (2 when duplicated) are queued; the first is due at `release_s`.
    Queued {
        /// Copies queued: 1, or 2 when duplicated.
        copies: usize,
        /// When the first copy is due, s.
        release_s: f64,
    },
    /// Nothing was queued; the first reason met.
    Dropped(DropReason),
}

#[derive(Debug)]
struct Queued<O> {
    release_s: f64,
    /// Push order: ties in release time leave in the order they came.
    seq: u64,
    entered_s: f64,
    tag: O,
    frame: Vec<u8>,
    corrupted: bool,
}

impl<O> Queued<O> {
    fn key(&self) -> (f64, u64) {
        (self.release_s, self.seq)
    }
}

impl<O> PartialEq for Queued<O> {
    fn eq(&self, other: &Self) -> bool {
        self.cmp(other) == Ordering::Equal
    }
}
impl<O> Eq for Queued<O> {}
impl<O> PartialOrd for Queued<O> {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}
impl<O> Ord for Queued<O> {
    fn cmp(&self, other: &Self) -> Ordering {
        let (a_release, a_seq) = self.key();
        let (b_release, b_seq) = other.key();
        a_release.total_cmp(&b_release).then(a_seq.cmp(&b_seq))
    }
}

/// FIFO keeps release times non-decreasing, so a deque is already ordered; reorder mode needs
/// a heap keyed by (release, seq).
#[derive(Debug)]
enum ReleaseQueue<O> {
    Fifo(VecDeque<Queued<O>>),
    Reorder(BinaryHeap<Reverse<Queued<O>>>),
}

impl<O> ReleaseQueue<O> {
    fn len(&self) -> usize {
        match self {
            Self::Fifo(queue) => queue.len(),
            Self::Reorder(heap) => heap.len(),
        }
    }
    fn push(&mut self, item: Queued<O>) {
        match self {
            Self::Fifo(queue) => queue.push_back(item),
            Self::Reorder(heap) => heap.push(Reverse(item)),
        }
    }
    fn next_release_s(&self) -> Option<f64> {
        match self {
            Self::Fifo(queue) => queue.front().map(|q| q.release_s),
            Self::Reorder(heap) => heap.peek().map(|Reverse(q)| q.release_s),
        }
    }
    fn pop(&mut self) -> Option<Queued<O>> {
        match self {
            Self::Fifo(queue) => queue.pop_front(),
            Self::Reorder(heap) => heap.pop().map(|Reverse(q)| q),
        }
    }
}

/// One direction: `push` packets as they arrive, `pop_due` them when their time comes. `O` is
/// the caller's record of where each packet came from, handed back on release.
pub struct Direction<O = u32> {
    delay: Box<dyn DelayProcess>,
    impairments: Vec<Box<dyn Impairment>>,
    queue: ReleaseQueue<O>,
    queue_limit: usize,
    reorder: bool,
    last_release_s: f64,
    /// The propagation delay the last packet drew, for `current_delay_s` of drawing processes.
    last_delay_s: f64,
    next_seq: u64,
    stats: DirectionStats,
    /// Reused per push: the packet and any duplicates on their way through the impairments.
    batch: Vec<InFlight>,
}

impl<O> std::fmt::Debug for Direction<O> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Direction")
            .field("impairments", &self.impairments.len())
            .field("reorder", &self.reorder)
            .field("queue_limit", &self.queue_limit)
            .field("stats", &self.stats)
            .finish_non_exhaustive()
    }
}

impl<O: Copy> Direction<O> {
    /// Builds the direction; every seed in `config` is shifted by `seed_offset` (wrapping).
    pub fn new(config: &DirectionConfig, seed_offset: u64) -> Result<Self, LinkError> {
        let delay = config.delay.build(seed_offset)?;
        let impairments = config
            .impairments
            .iter()
            .map(|i| i.build(seed_offset))
            .collect();
        Ok(Self::from_parts(
            delay,
            impairments,
            config.reorder,
            config.queue_limit,
        ))
    }

    /// A direction from already-built parts (tests, custom processes).
    pub fn from_parts(
        delay: Box<dyn DelayProcess>,
        impairments: Vec<Box<dyn Impairment>>,
        reorder: bool,
        queue_limit: usize,
    ) -> Self {
        let queue = if reorder {
            ReleaseQueue::Reorder(BinaryHeap::new())
        } else {
            ReleaseQueue::Fifo(VecDeque::new())
        };
        Self {
            delay,
            impairments,
            queue,
            queue_limit: queue_limit.max(1),
            reorder,
            last_release_s: f64::NEG_INFINITY,
            last_delay_s: 0.0,
            next_seq: 0,
            stats: DirectionStats::default(),
            batch: Vec::with_capacity(2),
        }
    }

    /// A packet enters at `now_s`. The delay is drawn first, for every packet, so the delay
    /// sequence of a seed does not depend on what the loss models or the queue bound decide.
    pub fn push(&mut self, now_s: f64, frame: Vec<u8>, tag: O) -> PushOutcome {
        self.stats.frames_in += 1;
        self.stats.bytes_in += frame.len() as u64;
        let delay_s = self.delay.delay_s(now_s);
        self.last_delay_s = delay_s;
        if self.queue.len() >= self.queue_limit {
            // Full at the door: refused before the impairments (a rate limiter must not count
            // it as sent), and cheaply, since this is the flood path.
            self.stats.dropped.count(DropReason::QueueFull);
            return PushOutcome::Dropped(DropReason::QueueFull);
        }

        let mut batch = std::mem::take(&mut self.batch);
        batch.clear();
        batch.push(InFlight {
            frame,
            ready_s: now_s,
            corrupted: false,
        });
        let mut first_drop = None;
        for impairment in &mut self.impairments {
            let mut index = 0;
            while index < batch.len() {
                match impairment.apply(now_s, &mut batch[index]) {
                    Verdict::Pass => index += 1,
                    Verdict::Corrupted => {
                        self.stats.corrupted += 1;
                        batch[index].corrupted = true;
                        index += 1;
                    }
                    Verdict::Duplicate => {
                        self.stats.duplicated += 1;
                        let copy = batch[index].clone();
                        batch.insert(index + 1, copy);
                        index += 2;
                    }
                    Verdict::Drop(reason) => {
                        self.stats.dropped.count(reason);
                        first_drop.get_or_insert(reason);
                        batch.remove(index);
                    }
                }
            }
        }

        let mut queued: Option<(usize, f64)> = None;
        for packet in batch.drain(..) {
            if self.queue.len() >= self.queue_limit {
                self.stats.dropped.count(DropReason::QueueFull);
                first_drop.get_or_insert(DropReason::QueueFull);
                continue;
            }
            let mut release_s = packet.ready_s + delay_s;
            if !self.reorder {
                // A radio link does not reorder (docs/design.md, "The link").
                release_s = release_s.max(self.last_release_s);
            }
            self.last_release_s = self.last_release_s.max(release_s);
            self.stats.delay.record_s(release_s - now_s);
            self.queue.push(Queued {
                release_s,
                seq: self.next_seq,
                entered_s: now_s,
                tag,
                frame: packet.frame,
                corrupted: packet.corrupted,
            });
            self.next_seq += 1;
            let (copies, first_release_s) = queued.unwrap_or((0, release_s));
            queued = Some((copies + 1, first_release_s));
        }
        self.batch = batch;
        self.stats.queue_len = self.queue.len();
        self.stats.queue_peak = self.stats.queue_peak.max(self.stats.queue_len);
        match queued {
            Some((copies, release_s)) => PushOutcome::Queued { copies, release_s },
            // Only drops empty a batch, so a reason was recorded.
            None => PushOutcome::Dropped(first_drop.unwrap_or(DropReason::Loss)),
        }
    }

    /// The next packet due at or before `now_s`, if any.
    pub fn pop_due(&mut self, now_s: f64) -> Option<Released<O>> {
        if self.queue.next_release_s()? > now_s {
            return None;
        }
        let item = self.queue.pop()?;
        self.stats.frames_out += 1;
        self.stats.bytes_out += item.frame.len() as u64;
        self.stats.queue_len = self.queue.len();
        Some(Released {
            frame: item.frame,
            tag: item.tag,
            entered_s: item.entered_s,
            requested_release_s: item.release_s,
            corrupted: item.corrupted,
        })
    }

    /// When the earliest queued packet is due (the shell's next timer).
    pub fn next_release_s(&self) -> Option<f64> {
        self.queue.next_release_s()
    }

    /// The propagation delay a packet entering now gets, without drawing for processes that
    /// draw per packet (those report the last packet's).
    pub fn current_delay_s(&self, now_s: f64) -> f64 {
        self.delay.peek_delay_s(now_s).unwrap_or(self.last_delay_s)
    }

    /// Upper bound on the propagation delay.
    pub fn max_delay_s(&self) -> f64 {
        self.delay.max_delay_s()
    }

    /// Feeds the vehicle's range to a range-dependent delay.
    pub fn observe_range_m(&mut self, range_m: f64) {
        self.delay.observe_range_m(range_m);
    }

    /// Packets waiting now.
    pub fn queue_len(&self) -> usize {
        self.queue.len()
    }

    /// The most packets that may wait.
    pub fn queue_limit(&self) -> usize {
        self.queue_limit
    }

    /// What this direction has done so far.
    pub fn stats(&self) -> &DirectionStats {
        &self.stats
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::link::LinkProfile;
    use crate::link::delay::{ConstantDelay, KnotDelay, KnotShape};

    /// A delay swinging between 0 and 0.5 s every 50 ms: later packets often get shorter delays.
    fn swinging_delay() -> Box<dyn DelayProcess> {
        Box::new(KnotDelay::new(KnotShape::Linear, 0.5, 0.05, 99))
    }

    /// Pushes one packet per ms for `duration_s` and drains everything; returns the releases
    /// and the delay each packet drew.
    fn run_through(direction: &mut Direction, duration_s: f64) -> Vec<(f64, Released)> {
        let mut released = Vec::new();
        let steps = (duration_s * 1000.0) as u32;
        for k in 0..steps + 2000 {
            let now_s = f64::from(k) * 1e-3;
            if k < steps {
                direction.push(now_s, k.to_le_bytes().to_vec(), k);
            }
            while let Some(r) = direction.pop_due(now_s) {
                released.push((now_s, r));
            }
        }
        released
    }

    #[test]
    fn fifo_never_reorders_under_a_varying_delay() {
        let mut direction = Direction::from_parts(swinging_delay(), Vec::new(), false, 1 << 20);
        let released = run_through(&mut direction, 10.0);
        assert_eq!(released.len(), 10_000);
        let mut probe = swinging_delay();
        let mut held = 0;
        for pair in released.windows(2) {
            assert!(
                pair[1].1.tag > pair[0].1.tag,
                "tag {} after {}",
                pair[1].1.tag,
                pair[0].1.tag
            );
            assert!(pair[1].1.requested_release_s >= pair[0].1.requested_release_s);
        }
        for (popped_at_s, r) in &released {
            let own_release_s = r.entered_s + probe.delay_s(r.entered_s);
            assert!(r.requested_release_s >= own_release_s - 1e-12);
            assert!(*popped_at_s >= r.requested_release_s);
            held += usize::from(r.requested_release_s > own_release_s + 1e-9);
        }
        // The delay falls fast enough that FIFO really held packets back.
        assert!(held > 1000, "held {held}");
        assert_eq!(direction.stats().frames_out, 10_000);
    }

    #[test]
    fn reorder_mode_lets_packets_pass() {
        let mut direction = Direction::from_parts(swinging_delay(), Vec::new(), true, 1 << 20);
        let released = run_through(&mut direction, 10.0);
        assert_eq!(released.len(), 10_000);
        let inversions = released
            .windows(2)
            .filter(|p| p[1].1.tag < p[0].1.tag)
            .count();
        assert!(inversions > 100, "inversions {inversions}");
        let mut probe = swinging_delay();
        for (_, r) in &released {
            let own_release_s = r.entered_s + probe.delay_s(r.entered_s);
            assert_eq!(r.requested_release_s, own_release_s);
        }
        assert!(
            released
                .windows(2)
                .all(|p| p[1].1.requested_release_s >= p[0].1.requested_release_s)
        );
    }

    #[test]
    fn a_direction_can_move_to_the_timer_thread() {
        fn assert_send<T: Send>() {}
        assert_send::<Direction>();
    }

    #[test]
    fn nothing_leaves_before_its_time() {
        let delay = Box::new(ConstantDelay { delay_s: 0.25 });
        let mut direction = Direction::from_parts(delay, Vec::new(), false, 16);
        assert_eq!(
            direction.push(1.0, vec![1, 2, 3], 7),
            PushOutcome::Queued {
                copies: 1,
                release_s: 1.25
            }
        );
        assert_eq!(direction.next_release_s(), Some(1.25));
        assert!(direction.pop_due(1.249_999).is_none());
        let released = direction.pop_due(1.25).unwrap();
        assert_eq!(
            released,
            Released {
                frame: vec![1, 2, 3],
                tag: 7,
                entered_s: 1.0,
                requested_release_s: 1.25,
                corrupted: false,
            }
        );
        assert_eq!(direction.next_release_s(), None);
        assert_eq!(direction.current_delay_s(5.0), 0.25);
    }

    #[test]
    fn queue_limit_holds_under_a_flood() {
        let delay = Box::new(ConstantDelay { delay_s: 1.0 });
        let mut direction = Direction::from_parts(delay, Vec::new(), false, 100);
        let mut peak = 0;
        for k in 0..100_000u32 {
            let now_s = f64::from(k) * 1e-5; // 100k packets/s for 1 s
            let outcome = direction.push(now_s, vec![0; 40], k);
            if k >= 100 {
                assert_eq!(outcome, PushOutcome::Dropped(DropReason::QueueFull));
            }
            while direction.pop_due(now_s).is_some() {}
            peak = peak.max(direction.queue_len());
        }
        assert_eq!(peak, 100);
        let stats = direction.stats();
        assert_eq!(stats.dropped.queue_full, 99_900);
        assert_eq!(stats.queue_peak, 100);
        // After the first batch drains, the queue accepts again.
        while direction.pop_due(10.0).is_some() {}
        assert!(matches!(
            direction.push(10.0, vec![0], 0),
            PushOutcome::Queued { .. }
        ));
    }

    fn direction_of(impairments: Vec<ImpairmentConfig>, seed_offset: u64) -> Direction {
        let config = DirectionConfig {
            impairments,
            ..DirectionConfig::transparent()
        };
        Direction::new(&config, seed_offset).unwrap()
    }

    /// A released packet says whether the link changed its bytes, so a receiver that checked
    /// the checksum before the link need not check it again unless it was corrupted.
    #[test]
    fn a_released_packet_says_whether_the_link_corrupted_it() {
        let mut encoder = crate::proto::Encoder::new(1, 1);
        let frame = encoder.encode(&crate::proto::ucav::MavMessage::HEARTBEAT(
            crate::proto::ucav::HEARTBEAT_DATA::default(),
        ));
        let mut direction = direction_of(vec![ImpairmentConfig::Corrupt { p: 0.5, seed: 9 }], 0);
        for k in 0..400 {
            direction.push(k as f64 * 1e-3, frame.clone(), k);
        }
        let mut corrupted = 0;
        while let Some(released) = direction.pop_due(10.0) {
            assert_eq!(
                released.corrupted,
                released.frame != frame,
                "packet {}",
                released.tag
            );
            corrupted += usize::from(released.corrupted);
        }
        assert!((150..250).contains(&corrupted), "{corrupted} of 400");
        assert_eq!(direction.stats().corrupted, corrupted as u64);
    }

    #[test]
    fn a_packet_refused_at_a_full_queue_costs_no_rate_budget() {
        let rate = ImpairmentConfig::Rate {
            bytes_per_s: 1000.0,
            queue_bytes: 10_000,
        };
        let config = DirectionConfig {
            impairments: vec![rate],
            queue_limit: 1,
            ..DirectionConfig::transparent()
        };
        let mut direction = Direction::new(&config, 0).unwrap();
        assert_eq!(
            direction.push(0.0, vec![0; 100], 0),
            PushOutcome::Queued {
                copies: 1,
                release_s: 0.1
            }
        );
        assert_eq!(
            direction.push(0.0, vec![0; 100], 1),
            PushOutcome::Dropped(DropReason::QueueFull)
        );
        assert_eq!(direction.pop_due(0.1).map(|r| r.tag), Some(0));
        let outcome = direction.push(0.1, vec![0; 100], 2);
        assert!(
            matches!(outcome, PushOutcome::Queued { release_s, .. } if (release_s - 0.2).abs() < 1e-12)
        );
        assert_eq!(
            direction.stats().dropped,
            DropCounts {
                loss: 0,
                queue_full: 1,
                rate: 0
            }
        );
    }

    #[test]
    fn duplicates_are_queued_and_counted() {
        let mut direction = direction_of(vec![ImpairmentConfig::Duplicate { p: 1.0, seed: 1 }], 0);
        assert_eq!(
            direction.push(0.0, vec![9], 3),
            PushOutcome::Queued {
                copies: 2,
                release_s: 0.0
            }
        );
        let first = direction.pop_due(0.0).unwrap();
        let second = direction.pop_due(0.0).unwrap();
        assert_eq!((first.frame, first.tag), (second.frame, second.tag));
        assert_eq!(direction.stats().duplicated, 1);
        assert_eq!(direction.stats().frames_out, 2);
    }

    #[test]
    fn impairments_apply_in_config_order() {
        // Loss first: a lost packet is never duplicated. Duplicate first: both copies meet the
        // loss independently.
        let loss = ImpairmentConfig::Bernoulli { p: 0.5, seed: 4 };
        let duplicate = ImpairmentConfig::Duplicate { p: 1.0, seed: 5 };
        let mut loss_first = direction_of(vec![loss.clone(), duplicate.clone()], 0);
        let mut duplicate_first = direction_of(vec![duplicate, loss], 0);
        for k in 0..10_000 {
            loss_first.push(0.0, vec![1], k);
            duplicate_first.push(0.0, vec![1], k);
        }
        let (a, b) = (loss_first.stats(), duplicate_first.stats());
        assert_eq!(a.duplicated, 10_000 - a.dropped.loss);
        assert_eq!(b.duplicated, 10_000);
        assert!(
            (b.dropped.loss as f64 - 10_000.0).abs() < 400.0,
            "{}",
            b.dropped.loss
        );
        assert_eq!(loss_first.queue_len() as u64, 2 * (10_000 - a.dropped.loss));
    }

    /// Everything a run produces that a seed should fix.
    fn outcome_of(seed_offset: u64) -> (Vec<(u32, Vec<u8>, u64)>, String) {
        let profile = LinkProfile::load("lossy").unwrap();
        let mut direction = Direction::new(&profile.downlink, seed_offset).unwrap();
        let mut released = Vec::new();
        for k in 0..20_000u32 {
            let now_s = f64::from(k) * 1e-3;
            direction.push(
                now_s,
                vec![0xFD, 4, 0, 0, 0, 1, 1, 0, 0, 0, 1, 2, 3, 4, 5, 6],
                k,
            );
            while let Some(r) = direction.pop_due(now_s) {
                released.push((r.tag, r.frame, r.requested_release_s.to_bits()));
            }
        }
        (released, serde_json::to_string(direction.stats()).unwrap())
    }

    #[test]
    fn same_seed_same_run() {
        let (released, stats) = outcome_of(0);
        assert_eq!((released.clone(), stats.clone()), outcome_of(0));
        assert_ne!(released, outcome_of(1).0);
        let stats: serde_json::Value = serde_json::from_str(&stats).unwrap();
        // The lossy profile's 5 % loss, 1 % duplicate and 1 % corrupt all happened.
        assert!(stats["dropped"]["loss"].as_u64().unwrap() > 800);
        assert!(stats["duplicated"].as_u64().unwrap() > 100);
        assert!(stats["corrupted"].as_u64().unwrap() > 100);
    }

    #[test]
    fn stats_give_delay_percentiles() {
        let mut direction = Direction::from_parts(swinging_delay(), Vec::new(), true, 1 << 20);
        run_through(&mut direction, 20.0);
        let summary = direction.stats().delay.summary();
        assert_eq!(summary.count, 20_000);
        // A linear interpolation of uniform knots on [0, 0.5]: median near 0.25.
        assert!((summary.p50_s - 0.25).abs() < 0.03, "{summary:?}");
        assert!(summary.p90_s > summary.p50_s && summary.p99_s >= summary.p90_s);
        assert!(summary.max_s <= 0.5 && summary.p99_s <= summary.max_s);
        let json = serde_json::to_value(direction.stats()).unwrap();
        assert!(json["delay"]["p99_s"].is_f64());
        assert_eq!(json["frames_in"], 20_000);
    }

    mod properties {
        use proptest::prelude::*;

        use super::*;

        fn time() -> impl Strategy<Value = f64> {
            prop_oneof![8 => 0.0..5.0f64, 1 => Just(f64::NAN), 1 => -1e9..1e9f64]
        }

        proptest! {
            #![proptest_config(ProptestConfig::with_cases(300))]

            /// Whatever the times and sizes, the queue bound holds and every packet is
            /// accounted for: in + duplicated = out + dropped + still queued.
            #[test]
            fn packets_are_conserved_and_the_bound_holds(
                reorder in any::<bool>(),
                seed in any::<u64>(),
                steps in proptest::collection::vec((time(), 0usize..300, any::<bool>()), 1..400),
            ) {
                let profile = LinkProfile::load("lossy").unwrap();
                let mut config = profile.downlink.clone();
                config.reorder = reorder;
                config.queue_limit = 50;
                config.impairments.push(ImpairmentConfig::Rate { bytes_per_s: 20_000.0, queue_bytes: 4_000 });
                let mut direction = Direction::new(&config, seed).unwrap();
                for (k, (now_s, len, pop)) in steps.into_iter().enumerate() {
                    direction.push(now_s, vec![0xFD; len], k as u32);
                    if pop {
                        while direction.pop_due(now_s).is_some() {}
                    }
                    prop_assert!(direction.queue_len() <= 50);
                    let stats = direction.stats();
                    prop_assert_eq!(
                        stats.frames_in + stats.duplicated,
                        stats.frames_out + stats.dropped.total() + direction.queue_len() as u64
                    );
                }
                while direction.pop_due(f64::INFINITY).is_some() {}
                prop_assert_eq!(direction.queue_len(), 0);
            }
        }
    }
}
