//! The bound on datagrams received but not yet handled by the core: the receive tasks reserve
//! each datagram's bytes here and drop (and count) what does not fit, so a flood faster than
//! the core can take it costs a bounded amount of memory.

use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};

/// Bytes of received datagrams waiting for the core, at most (≈ 1 s of a 10× flood of
/// 300-byte frames, far more than the core ever lags when it keeps up).
pub const INGRESS_LIMIT_BYTES: usize = 4 << 20;
/// Datagrams waiting for the core, at most.
pub const INGRESS_LIMIT_DATAGRAMS: usize = 16_384;

#[derive(Debug, Default)]
pub struct IngressBudget {
    queued_bytes: AtomicUsize,
    dropped_datagrams: AtomicU64,
}

impl IngressBudget {
    /// Reserves room for a datagram of `len` bytes; false (and counted) when the queue is full.
    pub fn try_reserve(&self, len: usize) -> bool {
        let before = self.queued_bytes.fetch_add(len, Ordering::AcqRel);
        if before + len > INGRESS_LIMIT_BYTES {
            self.queued_bytes.fetch_sub(len, Ordering::AcqRel);
            self.count_drop();
            return false;
        }
        true
    }

    /// The core took a datagram of `len` bytes.
    pub fn release(&self, len: usize) {
        self.queued_bytes.fetch_sub(len, Ordering::AcqRel);
    }

    /// A datagram dropped for lack of room.
    pub fn count_drop(&self) {
        self.dropped_datagrams.fetch_add(1, Ordering::Relaxed);
    }

    pub fn dropped_datagrams(&self) -> u64 {
        self.dropped_datagrams.load(Ordering::Relaxed)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn refuses_past_the_byte_limit_and_counts() {
        let budget = IngressBudget::default();
        let n = INGRESS_LIMIT_BYTES / 1000;
        for _ in 0..1000 {
            assert!(budget.try_reserve(n));
        }
        assert!(!budget.try_reserve(INGRESS_LIMIT_BYTES));
        assert_eq!(budget.dropped_datagrams(), 1);
        budget.release(n);
        assert!(budget.try_reserve(n));
    }
}
