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
    pub delay: DelayConfig,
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
    pub loss: u64,
    pub queue_full: u64,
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
    pub bytes_in: u64,
    pub bytes_out: u64,
    pub dropped: DropCounts,
    pub duplicated: u64,
    pub corrupted: u64,
    /// Packets waiting now, and the most ever waiting.
    pub queue_len: usize,
    pub queue_peak: usize,
    /// Requested delay of each queued packet (release − entry: propagation, rate limit and
    /// FIFO hold together).
    pub delay: DelayHistogram,
}

/// A packet released by [`Direction::pop_due`].
#[derive(Debug, Clone, PartialEq)]
pub struct Released {
    pub frame: Vec<u8>,
    pub tag: u32,
    pub entered_s: f64,
    /// When it was due; the caller's lateness is its release time minus this.
    pub requested_release_s: f64,
}

/// What [`Direction::push`] did with a packet.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PushOutcome {
    /// `copies` (2 when duplicated) are queued; the first is due at `release_s`.
    Queued { copies: usize, release_s: f64 },
    /// Nothing was queued; the first reason met.
    Dropped(DropReason),
}

#[derive(Debug)]
struct Queued {
    release_s: f64,
    /// Push order: ties in release time leave in the order they came.
    seq: u64,
    entered_s: f64,
    tag: u32,
    frame: Vec<u8>,
}

impl Queued {
    fn key(&self) -> (f64, u64) {
        (self.release_s, self.seq)
    }
}

impl PartialEq for Queued {
    fn eq(&self, other: &Self) -> bool {
        self.cmp(other) == Ordering::Equal
    }
}
impl Eq for Queued {}
impl PartialOrd for Queued {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for Queued {
    fn cmp(&self, other: &Self) -> Ordering {
        let (a_release, a_seq) = self.key();
        let (b_release, b_seq) = other.key();
        a_release.total_cmp(&b_release).then(a_seq.cmp(&b_seq))
    }
}

/// FIFO keeps release times non-decreasing, so a deque is already ordered; reorder mode needs
/// a heap keyed by (release, seq).
#[derive(Debug)]
enum ReleaseQueue {
    Fifo(VecDeque<Queued>),
    Reorder(BinaryHeap<Reverse<Queued>>),
}

impl ReleaseQueue {
    fn len(&self) -> usize {
        match self {
            Self::Fifo(queue) => queue.len(),
            Self::Reorder(heap) => heap.len(),
        }
    }
    fn push(&mut self, item: Queued) {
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
    fn pop(&mut self) -> Option<Queued> {
        match self {
            Self::Fifo(queue) => queue.pop_front(),
            Self::Reorder(heap) => heap.pop().map(|Reverse(q)| q),
        }
    }
}

/// One direction: `push` packets as they arrive, `pop_due` them when their time comes.
pub struct Direction {
    delay: Box<dyn DelayProcess>,
    impairments: Vec<Box<dyn Impairment>>,
    queue: ReleaseQueue,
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

impl std::fmt::Debug for Direction {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Direction")
            .field("impairments", &self.impairments.len())
            .field("reorder", &self.reorder)
            .field("queue_limit", &self.queue_limit)
            .field("stats", &self.stats)
            .finish_non_exhaustive()
    }
}

impl Direction {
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
    /// sequence of a seed does not depend on what the loss models decide.
    pub fn push(&mut self, now_s: f64, frame: Vec<u8>, tag: u32) -> PushOutcome {
        self.stats.frames_in += 1;
        self.stats.bytes_in += frame.len() as u64;
        let delay_s = self.delay.delay_s(now_s);
        self.last_delay_s = delay_s;

        let mut batch = std::mem::take(&mut self.batch);
        batch.clear();
        batch.push(InFlight {
            frame,
            ready_s: now_s,
        });
        let mut first_drop = None;
        for impairment in &mut self.impairments {
            let mut index = 0;
            while index < batch.len() {
                match impairment.apply(now_s, &mut batch[index]) {
                    Verdict::Pass => index += 1,
                    Verdict::Corrupted => {
                        self.stats.corrupted += 1;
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
                // A radio link does not reorder (SPEC 3).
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
    pub fn pop_due(&mut self, now_s: f64) -> Option<Released> {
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

    pub fn queue_len(&self) -> usize {
        self.queue.len()
    }

    pub fn queue_limit(&self) -> usize {
        self.queue_limit
    }

    pub fn stats(&self) -> &DirectionStats {
        &self.stats
    }
}
