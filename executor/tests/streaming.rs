//! An executor on a real bus (in this process, on a loopback port of its own) taking a schedule
//! streamed in windows: it plays to the end when every window comes ahead of the clock, and
//! stops safely, naming the window, when one is lost.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use executor::{Backend, Executor, Measured, Role};
use guqin_core::clock::{Clock, Epoch, MonotonicClock, PerformanceClock, Span, Stamp};
use guqin_core::instrument::Articulation;
use guqin_core::protocol::streaming::WINDOW_S;
use guqin_core::protocol::*;
use guqin_core::rig::Rig;
use guqin_core::robot::JointVector;
use guqin_core::score::Extended;
use transport::{Bus, BusArgs};

/// A joint controller that is where it was last sent, at once.
#[derive(Default)]
struct Exact(Option<Measured>);

impl Backend for Exact {
    fn send(&mut self, t: Stamp, q: &JointVector, _: Extended) -> anyhow::Result<()> {
        self.0 = Some(Measured { t, q: *q });
        Ok(())
    }
    fn measured(&self) -> Option<Measured> {
        self.0
    }
}

/// The plan's commands as they are.
struct Follow;

impl Role for Follow {
    fn start(&mut self, _: &Schedule, _: Epoch) {}
    fn command(&mut self, _: f64, planned: JointVector, _: &ArmTrajectory, _: Option<Measured>) -> JointVector {
        planned
    }
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

/// Six open-string events half a second apart, 4 s of trajectory per arm.
fn schedule() -> Schedule {
    let events = (1..=6).map(|i| fixtures::event(i, 5, Articulation::Open, i as f64 * 0.5)).collect();
    fixtures::schedule(events, -0.5, 3.5)
}

/// The right arm's executor on its own bus, the orchestrator's side on another: the head taken,
/// the run started with ticks of the clock, and the windows `put` admits put a lookahead ahead.
/// Returns the arm's events of the run.
fn play(put: impl Fn(&ScheduleWindow) -> bool) -> Vec<ArmEventKind> {
    let hub = format!("tcp/127.0.0.1:{}", free_port());
    let arm_bus = Arc::new(
        Bus::open(Node::ArmRight, &BusArgs { rig: "default".into(), listen: vec![hub.clone()], ..BusArgs::default() })
            .unwrap(),
    );
    let bus = Arc::new(
        Bus::open(Node::Orchestrator, &BusArgs { rig: "default".into(), connect: vec![hub], ..BusArgs::default() })
            .unwrap(),
    );
    let stop = Arc::new(AtomicBool::new(false));
    let model = Rig::default_rig().unwrap().arm_model(Side::Right).unwrap();
    let arm = {
        let (bus, stop) = (arm_bus.clone(), stop.clone());
        std::thread::spawn(move || {
            let clock = PerformanceClock::new(Arc::new(MonotonicClock));
            let mut backend = Exact::default();
            let mut exec = Executor { side: Side::Right, bus, clock, model, backend: &mut backend, stop };
            exec.run(&mut Follow)
        })
    };
    let keys = bus.keys().clone();
    let acks = bus.subscribe::<ScheduleAck>(&keys.ack_all()).unwrap();
    let events: Arc<Mutex<Vec<ArmEventKind>>> = Arc::default();
    let e = events.clone();
    let _events =
        bus.on::<ArmEvent, _>(&keys.arm_event(Side::Right), move |ev, _| e.lock().unwrap().push(ev.kind)).unwrap();
    let (head, windows) = schedule().windows(WINDOW_S);
    let until = Instant::now() + Duration::from_secs(10);
    while acks.recv_timeout(Duration::from_millis(200)).is_none_or(|a| a.window.is_some()) {
        assert!(Instant::now() < until, "the head acknowledged");
        bus.put_reliable(&keys.schedule(), &head).unwrap();
    }
    let ticking = Arc::new(AtomicBool::new(true));
    let ticks = {
        let (bus, ticking) = (bus.clone(), ticking.clone());
        std::thread::spawn(move || {
            for seq in 0.. {
                if !ticking.load(Ordering::Relaxed) {
                    break;
                }
                let _ = bus.put(&bus.keys().clock_tick(), &ClockTick { seq, t_ns: MonotonicClock.now() });
                std::thread::sleep(Duration::from_millis(20));
            }
        })
    };
    let epoch = Epoch(MonotonicClock.now() + Span::from_secs(1.0));
    let start = PerformStart { run_id: "1-1".into(), schedule_id: head.id, epoch_ns: epoch.0 };
    bus.put_reliable(&keys.perform_start(), &start).unwrap();
    let mut windows = windows.into_iter().peekable();
    let done = |events: &[ArmEventKind]| {
        events.iter().any(|k| matches!(k, ArmEventKind::Finished | ArmEventKind::Retracted { .. }))
    };
    let until = Instant::now() + Duration::from_secs(15);
    while !done(&events.lock().unwrap()) && Instant::now() < until {
        let t = epoch.since(MonotonicClock.now());
        while let Some(w) = windows.next_if(|w| w.put_at(&head) <= t) {
            if put(&w) {
                bus.put_reliable(&keys.schedule_window(), &ScheduleWindow { run_id: start.run_id.clone(), ..w })
                    .unwrap();
            }
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    std::thread::sleep(Duration::from_millis(300));
    ticking.store(false, Ordering::Relaxed);
    stop.store(true, Ordering::Relaxed);
    ticks.join().unwrap();
    arm.join().unwrap().unwrap();
    events.lock().unwrap().clone()
}

#[test]
fn an_arm_given_every_window_ahead_of_the_clock_plays_its_trajectory_to_the_end() {
    let kinds = play(|_| true);
    assert!(kinds.iter().any(|k| matches!(k, ArmEventKind::Finished)), "{kinds:?}");
    assert!(!kinds.iter().any(|k| matches!(k, ArmEventKind::SafetyStop { .. })), "{kinds:?}");
    let plucks = kinds.iter().filter(|k| matches!(k, ArmEventKind::Phase { phase: Phase::Pluck })).count();
    assert_eq!(plucks, 6, "every event's pluck phase entered: {kinds:?}");
}

/// The reason of the run's safety stop, once the arm has retracted and not finished.
fn stopped(kinds: &[ArmEventKind]) -> String {
    assert!(!kinds.iter().any(|k| matches!(k, ArmEventKind::Finished)), "{kinds:?}");
    assert!(kinds.iter().any(|k| matches!(k, ArmEventKind::Retracted { .. })), "{kinds:?}");
    let reason = kinds.iter().find_map(|k| match k {
        ArmEventKind::SafetyStop { reason } => Some(reason.clone()),
        _ => None,
    });
    reason.unwrap_or_else(|| panic!("a safety stop: {kinds:?}"))
}

#[test]
fn a_lost_last_window_stops_the_arm_where_the_schedule_runs_out() {
    let reason = stopped(&play(|w| w.index < 9));
    assert!(
        reason.starts_with("the schedule ran out at 1.75") && reason.ends_with("window 9 has not come"),
        "{reason}"
    );
}

#[test]
fn a_window_lost_between_and_never_put_again_stops_the_arm_where_the_schedule_runs_out() {
    // Window 10 came where 9 was due: left for 9's re-put, not refused; 9 never came.
    let reason = stopped(&play(|w| w.index != 9));
    assert_eq!(reason, "the schedule ran out at 1.750 s: window 9 has not come");
}
