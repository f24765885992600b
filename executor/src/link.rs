//! What an arm's role says to and asks of the rest of the rig: the bus on a rig (`BusLink`),
//! a recorder in a test.

use std::sync::{Arc, Mutex, MutexGuard, PoisonError};
use std::time::Duration;

use guqin_core::clock::{Clock, PerformanceClock, Span, Stamp};
use guqin_core::protocol::{ArmEvent, ArmEventKind, GateReply, GateRequest, Ping, Side};
use transport::Bus;

/// The rig as one arm's role sees it.
pub trait Link: Send + Sync {
    /// Now on the performance clock.
    fn now(&self) -> Stamp;
    /// Puts an arm event at `t` (about `event`, if any); a failure to send is logged, not fatal:
    /// the performance goes on.
    fn report(&self, t: Stamp, event: Option<usize>, kind: ArmEventKind);
    /// Asks the left hand's tactile gate about a harmonic pluck; `answered` is called once, on
    /// whichever thread the answer comes, with the reply or why the gate stays shut. The bus
    /// waits for it (up to `timeout`) on a thread of its own; a run in simulated time answers
    /// it when the twin's tactile stream tells.
    fn ask_gate(&self, request: GateRequest, timeout: Duration, answered: GateAnswer);
    /// One raw query round trip to the left arm (the gate's yardstick).
    fn ping(&self, seq: u64) -> Option<Span>;
}

/// What is done with the gate's answer: the reply, or why the gate stays shut.
pub type GateAnswer = Box<dyn FnOnce(Result<GateReply, String>) + Send>;

/// A lock whose holder panicking does not take the safety path down with it: the data is what
/// the holder left, which for the gates and the tactile window is still the best knowledge.
pub fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(PoisonError::into_inner)
}

/// Puts an arm event of `side` at `t`, logging a failure to send.
pub fn report(bus: &Bus, side: Side, t: Stamp, event: Option<usize>, kind: ArmEventKind) {
    if let Err(e) = bus.put(&bus.keys().arm_event(side), &ArmEvent { side, t_ns: t, event, kind }) {
        tracing::warn!(error = %e, "arm event not sent");
    }
}

/// One arm on the bus, on the performance clock.
pub struct BusLink {
    pub bus: Arc<Bus>,
    pub side: Side,
    pub clock: PerformanceClock,
}

impl Link for BusLink {
    fn now(&self) -> Stamp {
        self.clock.now()
    }

    fn report(&self, t: Stamp, event: Option<usize>, kind: ArmEventKind) {
        report(&self.bus, self.side, t, event, kind)
    }

    fn ask_gate(&self, request: GateRequest, timeout: Duration, answered: GateAnswer) {
        let bus = self.bus.clone();
        std::thread::spawn(move || {
            let key = bus.keys().gate_harmonic(request.event);
            answered(bus.query::<_, GateReply>(&key, &request, timeout).map_err(|e| e.to_string()))
        });
    }

    fn ping(&self, seq: u64) -> Option<Span> {
        let sent = self.clock.now();
        self.bus.query::<_, Ping>(&self.bus.keys().gate_ping(), &Ping { seq }, Duration::from_millis(500)).ok()?;
        Some(self.clock.now() - sent)
    }
}

/// A link that keeps what it is told, for tests of the roles.
#[cfg(test)]
pub(crate) mod recording {
    use super::*;

    /// Answers every gate request with `answer` after `delay`.
    pub struct Recorded {
        pub clock: guqin_core::clock::ManualClock,
        pub events: Mutex<Vec<(Option<usize>, ArmEventKind)>>,
        pub answer: Mutex<Result<GateReply, String>>,
        pub delay: Duration,
    }

    impl Recorded {
        pub fn new(answer: Result<GateReply, String>, delay: Duration) -> Arc<Self> {
            Arc::new(Recorded {
                clock: guqin_core::clock::ManualClock::new(Stamp(0)),
                events: Mutex::default(),
                answer: Mutex::new(answer),
                delay,
            })
        }

        pub fn kinds(&self) -> Vec<(Option<usize>, ArmEventKind)> {
            lock(&self.events).clone()
        }
    }

    /// A schedule of one event on string 5 plucked at 0.15 s with `articulation`; each arm
    /// holds still for 0.4 s from -0.1 s at 1 kHz (`fixtures::schedule`).
    pub fn one_event(articulation: guqin_core::instrument::Articulation) -> guqin_core::protocol::Schedule {
        use guqin_core::protocol::fixtures;
        fixtures::schedule(vec![fixtures::event(1, 5, articulation, 0.15)], -0.1, 0.3)
    }

    impl Link for Recorded {
        fn now(&self) -> Stamp {
            self.clock.now()
        }
        fn report(&self, _: Stamp, event: Option<usize>, kind: ArmEventKind) {
            lock(&self.events).push((event, kind));
        }
        fn ask_gate(&self, _: GateRequest, _: Duration, answered: GateAnswer) {
            let (answer, delay) = (lock(&self.answer).clone(), self.delay);
            std::thread::spawn(move || {
                std::thread::sleep(delay);
                answered(answer)
            });
        }
        fn ping(&self, _: u64) -> Option<Span> {
            None
        }
    }
}
