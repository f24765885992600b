//! The performance clock: one time base for the whole rig, owned by the orchestrator, and the
//! offset estimator every other node uses to follow it (min-RTT sampling, Cristian style).

use std::collections::VecDeque;
use std::sync::Arc;
use std::sync::atomic::{AtomicI64, Ordering};

/// Seconds as the clock's nanoseconds (saturating at its ends), and back: the one pair of
/// conversions between the two units times are kept in.
pub fn secs_to_ns(s: f64) -> i64 {
    (s * 1e9) as i64
}

pub fn ns_to_secs(ns: i64) -> f64 {
    ns as f64 / 1e9
}

/// T0 of a performance, an instant of the performance clock (ns): times of the performance
/// are seconds after it (negative in the pre-roll), instants of the clock nanoseconds.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Epoch(pub i64);

impl Epoch {
    /// The instant `t` s after T0 (saturating at the ends of the clock).
    pub fn at(self, t: f64) -> i64 {
        self.0.saturating_add(secs_to_ns(t))
    }

    /// How long after T0 the instant `t_ns` is, s.
    pub fn since(self, t_ns: i64) -> f64 {
        ns_to_secs(t_ns.saturating_sub(self.0))
    }
}

/// A monotonic time source in nanoseconds. Everything that reads time takes one of these, so
/// tests can drive time by hand.
pub trait Clock: Send + Sync {
    fn now_ns(&self) -> i64;
}

/// The host's monotonic clock (CLOCK_MONOTONIC: shared by every process on one machine, which
/// lets tests measure offset errors against the truth).
#[derive(Debug, Clone, Copy, Default)]
pub struct MonotonicClock;

impl Clock for MonotonicClock {
    fn now_ns(&self) -> i64 {
        let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
        // SAFETY: clock_gettime writes into the timespec we own; CLOCK_MONOTONIC always exists on Linux.
        unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
        ts.tv_sec * 1_000_000_000 + ts.tv_nsec
    }
}

/// A clock that moves only when told to.
#[derive(Debug, Clone, Default)]
pub struct ManualClock(Arc<AtomicI64>);

impl ManualClock {
    pub fn new(start_ns: i64) -> Self {
        ManualClock(Arc::new(AtomicI64::new(start_ns)))
    }
    pub fn advance(&self, ns: i64) {
        self.0.fetch_add(ns, Ordering::SeqCst);
    }
    pub fn set(&self, ns: i64) {
        self.0.store(ns, Ordering::SeqCst);
    }
}

impl Clock for ManualClock {
    fn now_ns(&self) -> i64 {
        self.0.load(Ordering::SeqCst)
    }
}

/// One exchange with the clock server: sent at `t0`, answered with server time `ts`, received at
/// `t1` (t0 and t1 on the local clock).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SyncSample {
    pub t0: i64,
    pub ts: i64,
    pub t1: i64,
}

impl SyncSample {
    pub fn rtt(&self) -> i64 {
        self.t1 - self.t0
    }
    /// Server minus local, assuming the reply came half-way through the round trip.
    pub fn offset(&self) -> i64 {
        self.ts - (self.t0 + (self.t1 - self.t0) / 2)
    }
}

/// Offset estimate: the sample with the smallest round trip among the last `window` samples, whose
/// error is bounded by half that round trip.
#[derive(Debug, Clone)]
pub struct OffsetEstimator {
    window: usize,
    samples: VecDeque<SyncSample>,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OffsetEstimate {
    pub offset_ns: i64,
    pub rtt_ns: i64,
    /// Half the best round trip: the worst-case error of the offset.
    pub bound_ns: i64,
    pub samples: usize,
}

impl OffsetEstimator {
    pub fn new(window: usize) -> Self {
        OffsetEstimator { window: window.max(1), samples: VecDeque::new() }
    }

    /// Adds a sample; samples with a negative round trip (a broken clock) are ignored.
    pub fn add(&mut self, s: SyncSample) {
        if s.rtt() < 0 {
            return;
        }
        if self.samples.len() == self.window {
            self.samples.pop_front();
        }
        self.samples.push_back(s);
    }

    pub fn estimate(&self) -> Option<OffsetEstimate> {
        let best = self.samples.iter().min_by_key(|s| s.rtt())?;
        Some(OffsetEstimate {
            offset_ns: best.offset(),
            rtt_ns: best.rtt(),
            bound_ns: best.rtt() / 2,
            samples: self.samples.len(),
        })
    }
}

/// The performance clock as a node sees it: its local clock plus an offset that a sync client
/// keeps up to date.
#[derive(Clone)]
pub struct PerformanceClock {
    local: Arc<dyn Clock>,
    offset_ns: Arc<AtomicI64>,
}

impl PerformanceClock {
    pub fn new(local: Arc<dyn Clock>) -> Self {
        PerformanceClock { local, offset_ns: Arc::new(AtomicI64::new(0)) }
    }
    pub fn local(&self) -> &Arc<dyn Clock> {
        &self.local
    }
    pub fn set_offset(&self, offset_ns: i64) {
        self.offset_ns.store(offset_ns, Ordering::SeqCst);
    }
    pub fn offset_ns(&self) -> i64 {
        self.offset_ns.load(Ordering::SeqCst)
    }
    pub fn local_ns(&self) -> i64 {
        self.local.now_ns()
    }
}

impl Clock for PerformanceClock {
    fn now_ns(&self) -> i64 {
        self.local.now_ns() + self.offset_ns()
    }
}

/// How long a peer has been silent, counted in the watcher's own waking time: a watchdog whose
/// own loop did not run for a while (its host froze, which on a shared machine happens for
/// 100-250 ms at a time) counts at most `max_step_ns` of that gap, so it does not blame the
/// peer for its own stall. A peer that is really gone is still found after `limit_ns` of checks.
#[derive(Debug, Clone)]
pub struct Silence {
    limit_ns: i64,
    max_step_ns: i64,
    heard_ns: i64,
    checked_ns: i64,
    silent_ns: i64,
}

impl Silence {
    /// A watch that starts at `now_ns` as if the peer had just been heard.
    pub fn new(limit_ns: i64, max_step_ns: i64, now_ns: i64) -> Self {
        Silence { limit_ns, max_step_ns, heard_ns: now_ns, checked_ns: now_ns, silent_ns: 0 }
    }

    /// One check at `now_ns`, the peer last heard at `heard_ns`: the silence so far when it is
    /// over the limit.
    pub fn check(&mut self, now_ns: i64, heard_ns: i64) -> Option<i64> {
        let step = (now_ns - self.checked_ns).clamp(0, self.max_step_ns);
        self.checked_ns = now_ns;
        if heard_ns > self.heard_ns {
            self.heard_ns = heard_ns;
            self.silent_ns = (now_ns - heard_ns).clamp(0, step);
        } else {
            self.silent_ns += step;
        }
        (self.silent_ns > self.limit_ns).then_some(self.silent_ns)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn times_of_a_performance_and_instants_of_the_clock_convert_through_its_epoch() {
        let t0 = Epoch(5_000_000_000);
        assert_eq!(t0.at(-1.5), 3_500_000_000);
        assert_eq!(t0.since(5_250_000_000), 0.25);
        assert_eq!(t0.since(t0.at(12.345)), 12.345);
        assert_eq!(Epoch(i64::MAX).at(1.0), i64::MAX, "saturating at the end of the clock");
        assert_eq!((secs_to_ns(0.001), ns_to_secs(2_500_000)), (1_000_000, 0.0025));
    }

    /// A server whose clock is `offset` ahead, reached through asymmetric delays.
    fn exchange(local: &ManualClock, offset: i64, up: i64, down: i64) -> SyncSample {
        let t0 = local.now_ns();
        local.advance(up);
        let ts = local.now_ns() + offset;
        local.advance(down);
        SyncSample { t0, ts, t1: local.now_ns() }
    }

    #[test]
    fn min_rtt_sample_wins_and_error_stays_within_half_rtt() {
        let local = ManualClock::new(1_000);
        let mut est = OffsetEstimator::new(16);
        let offset = 5_000_000_123;
        for (up, down) in [(900_000, 100_000), (40_000, 60_000), (300_000, 300_000), (2_000_000, 10)] {
            est.add(exchange(&local, offset, up, down));
        }
        let e = est.estimate().unwrap();
        assert_eq!(e.rtt_ns, 100_000);
        assert!((e.offset_ns - offset).abs() <= e.bound_ns);
        assert_eq!(e.offset_ns - offset, -10_000, "asymmetry of the best sample shows as its error");
    }

    #[test]
    fn window_forgets_old_samples_and_rejects_broken_ones() {
        let local = ManualClock::new(0);
        let mut est = OffsetEstimator::new(2);
        assert!(est.estimate().is_none());
        est.add(exchange(&local, 10, 1, 1));
        est.add(exchange(&local, 10, 50, 50));
        est.add(exchange(&local, 10, 60, 60));
        assert_eq!(est.estimate().unwrap().rtt_ns, 100);
        est.add(SyncSample { t0: 10, ts: 0, t1: 5 });
        assert_eq!(est.estimate().unwrap().samples, 2);
    }

    #[test]
    fn performance_clock_applies_the_offset() {
        let local = ManualClock::new(100);
        let pc = PerformanceClock::new(Arc::new(local.clone()));
        pc.set_offset(-40);
        assert_eq!(pc.now_ns(), 60);
        local.advance(10);
        assert_eq!(pc.now_ns(), 70);
        let m = MonotonicClock;
        let a = m.now_ns();
        assert!(m.now_ns() >= a && a > 0);
    }

    #[test]
    fn silence_counts_the_watchers_waking_time_only() {
        const MS: i64 = 1_000_000;
        // Checked every 25 ms, a peer heard last at 0 is silent past 200 ms at 225 ms.
        let mut s = Silence::new(200 * MS, 50 * MS, 0);
        let first = (1..=20).map(|k| k * 25 * MS).find(|t| s.check(*t, 0).is_some());
        assert_eq!(first, Some(225 * MS));
        // The watcher itself stalls for 240 ms right after a message: that gap counts 50 ms, and
        // the peer heard again on waking is not silent at all.
        let mut s = Silence::new(200 * MS, 50 * MS, 0);
        assert_eq!(s.check(10 * MS, 10 * MS), None);
        assert_eq!(s.check(250 * MS, 10 * MS), None);
        assert_eq!(s.check(260 * MS, 255 * MS), None);
        // But a peer that stays silent after the stall is found 150 ms of checks later.
        let mut s = Silence::new(200 * MS, 50 * MS, 0);
        assert_eq!(s.check(240 * MS, 0), None);
        let found = (1..=20).map(|k| 240 * MS + k * 25 * MS).find(|t| s.check(*t, 0).is_some());
        assert_eq!(found, Some(240 * MS + 175 * MS));
    }
}
