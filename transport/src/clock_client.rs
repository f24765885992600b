//! Keeps a node's `PerformanceClock` on the orchestrator's clock: a burst of `clock/sync`
//! queries at start, then one every `period`, min-RTT over a sliding window.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;

use guqin_core::clock::{Clock, MonotonicClock, OffsetEstimate, OffsetEstimator, PerformanceClock, Span, SyncSample};
use guqin_core::protocol::{ClockSyncReply, ClockSyncRequest};

use crate::Bus;

pub struct ClockClient {
    clock: PerformanceClock,
    estimate: Arc<std::sync::Mutex<Option<OffsetEstimate>>>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl ClockClient {
    /// Starts syncing on its own thread.
    pub fn spawn(bus: Arc<Bus>, period: Duration) -> ClockClient {
        let clock = PerformanceClock::new(Arc::new(MonotonicClock));
        let estimate = Arc::new(std::sync::Mutex::new(None));
        let stop = Arc::new(AtomicBool::new(false));
        let thread = {
            let (clock, estimate, stop) = (clock.clone(), estimate.clone(), stop.clone());
            std::thread::Builder::new()
                .name("clock-sync".into())
                .spawn(move || {
                    let key = bus.keys().clock_sync();
                    let mut est = OffsetEstimator::new(32);
                    let mut n = 0u64;
                    while !stop.load(Ordering::Relaxed) {
                        let t0 = clock.local_now();
                        let req = ClockSyncRequest { client_ns: t0 };
                        if let Ok(r) = bus.query::<_, ClockSyncReply>(&key, &req, Duration::from_millis(500)) {
                            let t1 = clock.local_now();
                            if r.client_ns == t0 {
                                est.add(SyncSample { t0, ts: r.server_ns, t1 });
                                if let Some(e) = est.estimate() {
                                    clock.set_offset(e.offset);
                                    *estimate.lock().expect("estimate lock") = Some(e);
                                }
                            }
                        }
                        n += 1;
                        // A burst at start, then a steady trickle.
                        std::thread::sleep(if n < 16 { Duration::from_millis(5) } else { period });
                    }
                })
                .expect("spawn clock-sync thread")
        };
        ClockClient { clock, estimate, stop, thread: Some(thread) }
    }

    pub fn clock(&self) -> PerformanceClock {
        self.clock.clone()
    }

    /// The current estimate, once at least one exchange succeeded.
    pub fn estimate(&self) -> Option<OffsetEstimate> {
        *self.estimate.lock().expect("estimate lock")
    }

    /// Blocks until synced or `timeout` passes; whether it synced.
    pub fn wait_synced(&self, timeout: Duration) -> bool {
        let end = MonotonicClock.now() + Span::from(timeout);
        while MonotonicClock.now() < end {
            if self.estimate().is_some_and(|e| e.samples >= 4) {
                return true;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        false
    }
}

impl Drop for ClockClient {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}
