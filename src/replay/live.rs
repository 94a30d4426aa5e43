//! Live replay pacing, sans-IO: the log's downlink frames between two offsets enter the
//! emulated downlink at their log times and leave byte-exact at their release times, mapped to
//! wall-clock seconds since the replay started at the log's pace × speed. The shell
//! (`ucavlink replay --to`) owns the socket and the clock; this owns the schedule.

use crate::link::{Direction, DirectionStats, LinkProfile};
use crate::replay::score::{LoadedLog, ReplayError};

/// The schedule of one live replay.
pub struct LivePacer {
    /// (log time, frame), in log order, within the window.
    frames: Vec<(f64, Vec<u8>)>,
    next: usize,
    direction: Direction,
    speed: f64,
    start_s: f64,
}

impl LivePacer {
    /// Frames of `log` that go down the link (not from a ground station), from `start_s` to
    /// `end_s` (log seconds from its first record), through `link`'s downlink. The link's
    /// delays are in log time: at speed X a person sees the flight, delays included, X times
    /// faster.
    pub fn for_log(
        log: &LoadedLog,
        link: &LinkProfile,
        seed: u64,
        speed: f64,
        start_s: f64,
        end_s: Option<f64>,
    ) -> Result<Self, ReplayError> {
        let frames = log
            .records
            .iter()
            .filter(|r| log.is_downlink(r))
            .map(|r| (r.t_s, r.frame.clone()))
            .collect();
        Self::new(
            frames,
            Direction::new(&link.downlink, seed)?,
            speed,
            start_s,
            end_s,
        )
    }

    /// A pacer over `frames` (log time, bytes) in log order.
    pub fn new(
        frames: Vec<(f64, Vec<u8>)>,
        direction: Direction,
        speed: f64,
        start_s: f64,
        end_s: Option<f64>,
    ) -> Result<Self, ReplayError> {
        if !(speed.is_finite() && speed > 0.0) {
            return Err(ReplayError::Invalid(format!(
                "--speed {speed}: must be a positive number"
            )));
        }
        let end_s = end_s.unwrap_or(f64::INFINITY);
        if !(start_s.is_finite() && start_s >= 0.0 && end_s > start_s) {
            return Err(ReplayError::Invalid(format!(
                "--start {start_s} / --end {end_s}: need 0 ≤ start < end"
            )));
        }
        let frames: Vec<_> = frames
            .into_iter()
            .filter(|(t, _)| *t >= start_s && *t < end_s)
            .collect();
        Ok(Self {
            frames,
            next: 0,
            direction,
            speed,
            start_s,
        })
    }

    /// Frames in the window (what is sent when the link drops nothing).
    pub fn window_frames(&self) -> usize {
        self.frames.len()
    }

    fn log_time(&self, wall_s: f64) -> f64 {
        self.start_s + wall_s * self.speed
    }

    fn wall_time(&self, log_s: f64) -> f64 {
        (log_s - self.start_s) / self.speed
    }

    /// Everything due by `wall_s` (seconds since the replay started), in release order.
    pub fn poll(&mut self, wall_s: f64, out: &mut Vec<Vec<u8>>) {
        let now = self.log_time(wall_s);
        while let Some((t, _)) = self.frames.get(self.next) {
            if *t > now {
                break;
            }
            let t = *t;
            let frame = std::mem::take(&mut self.frames[self.next].1);
            self.direction.push(t, frame, self.next as u32);
            self.next += 1;
        }
        while let Some(released) = self.direction.pop_due(now) {
            out.push(released.frame);
        }
    }

    /// When something next happens (a frame enters or leaves the link), wall seconds; None
    /// when the replay is over.
    pub fn next_deadline_s(&self) -> Option<f64> {
        let entry = self.frames.get(self.next).map(|(t, _)| *t);
        let release = self.direction.next_release_s();
        let next = match (entry, release) {
            (Some(a), Some(b)) => a.min(b),
            (a, b) => a.or(b)?,
        };
        Some(self.wall_time(next).max(0.0))
    }

    pub fn is_done(&self) -> bool {
        self.next_deadline_s().is_none()
    }

    pub fn link_stats(&self) -> &DirectionStats {
        self.direction.stats()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::link::delay::ConstantDelay;

    fn pacer(delay_s: f64, speed: f64, start: f64, end: Option<f64>) -> LivePacer {
        let frames = (0..10).map(|i| (i as f64, vec![i as u8])).collect();
        let direction =
            Direction::from_parts(Box::new(ConstantDelay { delay_s }), Vec::new(), false, 100);
        LivePacer::new(frames, direction, speed, start, end).unwrap()
    }

    /// Runs a pacer on a fake clock that jumps to each deadline; returns (wall time, frame).
    fn drive(mut p: LivePacer) -> Vec<(f64, u8)> {
        let mut sent = Vec::new();
        let mut out = Vec::new();
        while let Some(at) = p.next_deadline_s() {
            p.poll(at, &mut out);
            sent.extend(out.drain(..).map(|f| (at, f[0])));
        }
        sent
    }

    #[test]
    fn frames_leave_at_log_pace_times_speed_after_the_delay() {
        // Frames at log 0..9 s, 0.5 s delay, speed 2: frame i leaves at (i + 0.5) / 2 wall s.
        let sent = drive(pacer(0.5, 2.0, 0.0, None));
        assert_eq!(sent.len(), 10);
        for (i, (at, f)) in sent.iter().enumerate() {
            assert_eq!(*f as usize, i);
            assert!((at - (i as f64 + 0.5) / 2.0).abs() < 1e-12, "{at}");
        }
    }

    #[test]
    fn start_and_end_cut_the_window_and_time_starts_at_start() {
        let p = pacer(0.0, 1.0, 3.0, Some(6.0));
        assert_eq!(p.window_frames(), 3);
        let sent = drive(p);
        let got: Vec<(f64, u8)> = sent;
        assert_eq!(got, vec![(0.0, 3), (1.0, 4), (2.0, 5)]);
    }

    #[test]
    fn nothing_is_sent_early_and_late_polls_catch_up_in_order() {
        let mut p = pacer(1.0, 10.0, 0.0, None);
        let mut out = Vec::new();
        p.poll(0.05, &mut out); // log 0.5 s: frame 0 entered, due at 1.0
        assert!(out.is_empty());
        assert!((p.next_deadline_s().unwrap() - 0.1).abs() < 1e-12);
        p.poll(0.5, &mut out); // log 5 s: frames 0..4 due
        assert_eq!(out, (0..5).map(|i| vec![i as u8]).collect::<Vec<_>>());
    }

    #[test]
    fn bad_speed_or_window_is_refused() {
        let d = || {
            Direction::from_parts(
                Box::new(ConstantDelay { delay_s: 0.0 }),
                Vec::new(),
                false,
                10,
            )
        };
        assert!(LivePacer::new(Vec::new(), d(), 0.0, 0.0, None).is_err());
        assert!(LivePacer::new(Vec::new(), d(), f64::NAN, 0.0, None).is_err());
        assert!(LivePacer::new(Vec::new(), d(), 1.0, 5.0, Some(2.0)).is_err());
    }
}
