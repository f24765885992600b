//! The performance clock: one time base for the whole rig, owned by the orchestrator, and the
//! offset estimator every other node uses to follow it (min-RTT sampling, Cristian style).

use std::collections::VecDeque;
use std::sync::Arc;
use std::sync::atomic::{AtomicI64, Ordering};

use serde::{Deserialize, Serialize};

/// An instant of the performance clock (or of a host's monotonic clock), ns since its origin:
/// what every message is stamped with. On the wire it is the bare count of nanoseconds.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(transparent)]
pub struct Stamp(pub i64);

/// A length of time, ns (negative: earlier): how far one stamp is from another. Seconds and
/// nanoseconds convert here and nowhere else.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(transparent)]
pub struct Span(pub i64);

impl Span {
    pub const ZERO: Span = Span(0);

    /// `s` seconds (saturating at the ends of the clock; NaN is zero).
    pub fn from_secs(s: f64) -> Span {
        Span((s * 1e9) as i64)
    }

    pub const fn from_millis(ms: i64) -> Span {
        Span(ms * 1_000_000)
    }

    /// `n` samples at `rate` Hz, exact to the nanosecond below.
    pub fn of_samples(n: i64, rate: u32) -> Span {
        Span(n.saturating_mul(1_000_000_000) / i64::from(rate.max(1)))
    }

    pub fn secs(self) -> f64 {
        self.0 as f64 / 1e9
    }

    pub fn millis(self) -> f64 {
        self.0 as f64 / 1e6
    }

    /// As a wait for the host (none when negative).
    pub fn to_std(self) -> std::time::Duration {
        std::time::Duration::from_nanos(self.0.max(0) as u64)
    }
}

impl From<std::time::Duration> for Span {
    fn from(d: std::time::Duration) -> Span {
        Span(i64::try_from(d.as_nanos()).unwrap_or(i64::MAX))
    }
}

impl std::ops::Sub for Stamp {
    type Output = Span;
    fn sub(self, earlier: Stamp) -> Span {
        Span(self.0.saturating_sub(earlier.0))
    }
}

impl std::ops::Add<Span> for Stamp {
    type Output = Stamp;
    fn add(self, d: Span) -> Stamp {
        Stamp(self.0.saturating_add(d.0))
    }
}

impl std::ops::Sub<Span> for Stamp {
    type Output = Stamp;
    fn sub(self, d: Span) -> Stamp {
        Stamp(self.0.saturating_sub(d.0))
    }
}

impl std::ops::AddAssign<Span> for Stamp {
    fn add_assign(&mut self, d: Span) {
        *self = *self + d;
    }
}

impl std::ops::Add for Span {
    type Output = Span;
    fn add(self, d: Span) -> Span {
        Span(self.0.saturating_add(d.0))
    }
}

impl std::ops::Sub for Span {
    type Output = Span;
    fn sub(self, d: Span) -> Span {
        Span(self.0.saturating_sub(d.0))
    }
}

impl std::ops::AddAssign for Span {
    fn add_assign(&mut self, d: Span) {
        *self = *self + d;
    }
}

impl std::ops::Neg for Span {
    type Output = Span;
    fn neg(self) -> Span {
        Span(self.0.saturating_neg())
    }
}

impl std::ops::Mul<i64> for Span {
    type Output = Span;
    fn mul(self, k: i64) -> Span {
        Span(self.0.saturating_mul(k))
    }
}

impl std::ops::Div<i64> for Span {
    type Output = Span;
    fn div(self, k: i64) -> Span {
        Span(self.0 / k)
    }
}

/// T0 of a performance, an instant of the performance clock: times of the performance are
/// seconds after it (negative in the pre-roll), instants of the clock stamps.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Epoch(pub Stamp);

impl Epoch {
    /// The instant `t` s after T0 (saturating at the ends of the clock).
    pub fn at(self, t: f64) -> Stamp {
        self.0 + Span::from_secs(t)
    }

    /// How long after T0 the instant `t` is, s.
    pub fn since(self, t: Stamp) -> f64 {
        (t - self.0).secs()
    }
}

/// A monotonic time source. Everything that reads time takes one of these, so tests can drive
/// time by hand.
pub trait Clock: Send + Sync {
    fn now(&self) -> Stamp;
}

/// The host's monotonic clock (CLOCK_MONOTONIC: shared by every process on one machine, which
/// lets tests measure offset errors against the truth).
#[derive(Debug, Clone, Copy, Default)]
pub struct MonotonicClock;

impl Clock for MonotonicClock {
    fn now(&self) -> Stamp {
        let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
        // SAFETY: clock_gettime writes into the timespec we own; CLOCK_MONOTONIC always exists on Linux.
        unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
        Stamp(ts.tv_sec * 1_000_000_000 + ts.tv_nsec)
    }
}

/// A clock that moves only when told to.
#[derive(Debug, Clone, Default)]
pub struct ManualClock(Arc<AtomicI64>);

impl ManualClock {
    pub fn new(start: Stamp) -> Self {
        ManualClock(Arc::new(AtomicI64::new(start.0)))
    }
    pub fn advance(&self, d: Span) {
        self.0.fetch_add(d.0, Ordering::SeqCst);
    }
    pub fn set(&self, t: Stamp) {
        self.0.store(t.0, Ordering::SeqCst);
    }
}

impl Clock for ManualClock {
    fn now(&self) -> Stamp {
        Stamp(self.0.load(Ordering::SeqCst))
    }
}

/// One exchange with the clock server: sent at `t0`, answered with server time `ts`, received at
/// `t1` (t0 and t1 on the local clock).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SyncSample {
    pub t0: Stamp,
    pub ts: Stamp,
    pub t1: Stamp,
}

impl SyncSample {
    pub fn rtt(&self) -> Span {
        self.t1 - self.t0
    }
    /// Server minus local, assuming the reply came half-way through the round trip.
    pub fn offset(&self) -> Span {
        self.ts - (self.t0 + self.rtt() / 2)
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
    pub offset: Span,
    pub rtt: Span,
    /// Half the best round trip: the worst-case error of the offset.
    pub bound: Span,
    pub samples: usize,
}

impl OffsetEstimator {
    pub fn new(window: usize) -> Self {
        OffsetEstimator { window: window.max(1), samples: VecDeque::new() }
    }

    /// Adds a sample; samples with a negative round trip (a broken clock) are ignored.
    pub fn add(&mut self, s: SyncSample) {
        if s.rtt() < Span::ZERO {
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
            offset: best.offset(),
            rtt: best.rtt(),
            bound: best.rtt() / 2,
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
    pub fn set_offset(&self, offset: Span) {
        self.offset_ns.store(offset.0, Ordering::SeqCst);
    }
    pub fn offset(&self) -> Span {
        Span(self.offset_ns.load(Ordering::SeqCst))
    }
    pub fn local_now(&self) -> Stamp {
        self.local.now()
    }
}

impl Clock for PerformanceClock {
    fn now(&self) -> Stamp {
        self.local.now() + self.offset()
    }
}

/// How long a peer has been silent, counted in the watcher's own waking time: a watchdog whose
/// own loop did not run for a while (its host froze, which on a shared machine happens for
/// 100-250 ms at a time) counts at most `max_step` of that gap, so it does not blame the peer
/// for its own stall. A peer that is really gone is still found after `limit` of checks.
#[derive(Debug, Clone)]
pub struct Silence {
    limit: Span,
    max_step: Span,
    heard: Stamp,
    checked: Stamp,
    silent: Span,
}

impl Silence {
    /// A watch that starts at `now` as if the peer had just been heard.
    pub fn new(limit: Span, max_step: Span, now: Stamp) -> Self {
        Silence { limit, max_step, heard: now, checked: now, silent: Span::ZERO }
    }

    /// One check at `now`, the peer last heard at `heard`: the silence so far when it is over
    /// the limit.
    pub fn check(&mut self, now: Stamp, heard: Stamp) -> Option<Span> {
        let step = (now - self.checked).clamp(Span::ZERO, self.max_step);
        self.checked = now;
        if heard > self.heard {
            self.heard = heard;
            self.silent = (now - heard).clamp(Span::ZERO, step);
        } else {
            self.silent += step;
        }
        (self.silent > self.limit).then_some(self.silent)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: Span = Span::from_millis(1);

    #[test]
    fn times_of_a_performance_and_instants_of_the_clock_convert_through_its_epoch() {
        let t0 = Epoch(Stamp(5_000_000_000));
        assert_eq!(t0.at(-1.5), Stamp(3_500_000_000));
        assert_eq!(t0.since(Stamp(5_250_000_000)), 0.25);
        assert_eq!(t0.since(t0.at(12.345)), 12.345);
        assert_eq!(Epoch(Stamp(i64::MAX)).at(1.0), Stamp(i64::MAX), "saturating at the end of the clock");
        assert_eq!((Span::from_secs(0.001), Span(2_500_000).secs()), (MS, 0.0025));
    }

    #[test]
    fn stamps_and_spans_add_up_and_samples_count_exactly() {
        let t = Stamp(10);
        assert_eq!((t + MS) - t, MS);
        assert_eq!(t - MS, Stamp(10 - 1_000_000));
        assert_eq!(Span::of_samples(480, 48_000), Span::from_millis(10));
        assert_eq!(Span::of_samples(1, 48_000), Span(20_833), "rounded down to the nanosecond");
        assert_eq!(Span::from(std::time::Duration::from_millis(3)), MS * 3);
        assert_eq!((-MS).to_std(), std::time::Duration::ZERO, "no negative wait");
        assert_eq!(serde_json::to_string(&t).unwrap(), "10", "a bare count of ns on the wire");
    }

    /// A server whose clock is `offset` ahead, reached through asymmetric delays.
    fn exchange(local: &ManualClock, offset: i64, up: i64, down: i64) -> SyncSample {
        let t0 = local.now();
        local.advance(Span(up));
        let ts = local.now() + Span(offset);
        local.advance(Span(down));
        SyncSample { t0, ts, t1: local.now() }
    }

    #[test]
    fn min_rtt_sample_wins_and_error_stays_within_half_rtt() {
        let local = ManualClock::new(Stamp(1_000));
        let mut est = OffsetEstimator::new(16);
        let offset = 5_000_000_123;
        for (up, down) in [(900_000, 100_000), (40_000, 60_000), (300_000, 300_000), (2_000_000, 10)] {
            est.add(exchange(&local, offset, up, down));
        }
        let e = est.estimate().unwrap();
        assert_eq!(e.rtt, Span(100_000));
        assert!((e.offset.0 - offset).abs() <= e.bound.0);
        assert_eq!(e.offset.0 - offset, -10_000, "asymmetry of the best sample shows as its error");
    }

    #[test]
    fn window_forgets_old_samples_and_rejects_broken_ones() {
        let local = ManualClock::new(Stamp(0));
        let mut est = OffsetEstimator::new(2);
        assert!(est.estimate().is_none());
        est.add(exchange(&local, 10, 1, 1));
        est.add(exchange(&local, 10, 50, 50));
        est.add(exchange(&local, 10, 60, 60));
        assert_eq!(est.estimate().unwrap().rtt, Span(100));
        est.add(SyncSample { t0: Stamp(10), ts: Stamp(0), t1: Stamp(5) });
        assert_eq!(est.estimate().unwrap().samples, 2);
    }

    #[test]
    fn performance_clock_applies_the_offset() {
        let local = ManualClock::new(Stamp(100));
        let pc = PerformanceClock::new(Arc::new(local.clone()));
        pc.set_offset(Span(-40));
        assert_eq!(pc.now(), Stamp(60));
        local.advance(Span(10));
        assert_eq!(pc.now(), Stamp(70));
        let m = MonotonicClock;
        let a = m.now();
        assert!(m.now() >= a && a > Stamp(0));
    }

    #[test]
    fn silence_counts_the_watchers_waking_time_only() {
        let at = |ms: i64| Stamp(0) + MS * ms;
        // Checked every 25 ms, a peer heard last at 0 is silent past 200 ms at 225 ms.
        let mut s = Silence::new(MS * 200, MS * 50, at(0));
        let first = (1..=20).map(|k| at(k * 25)).find(|t| s.check(*t, at(0)).is_some());
        assert_eq!(first, Some(at(225)));
        // The watcher itself stalls for 240 ms right after a message: that gap counts 50 ms, and
        // the peer heard again on waking is not silent at all.
        let mut s = Silence::new(MS * 200, MS * 50, at(0));
        assert_eq!(s.check(at(10), at(10)), None);
        assert_eq!(s.check(at(250), at(10)), None);
        assert_eq!(s.check(at(260), at(255)), None);
        // But a peer that stays silent after the stall is found 150 ms of checks later.
        let mut s = Silence::new(MS * 200, MS * 50, at(0));
        assert_eq!(s.check(at(240), at(0)), None);
        let found = (1..=20).map(|k| at(240 + k * 25)).find(|t| s.check(*t, at(0)).is_some());
        assert_eq!(found, Some(at(240 + 175)));
    }
}
