//! The schedule target: plans of the corpus's scores, mutated field by field (non-finite and
//! extreme numbers, cut or emptied trajectories, phases moved, swapped, dropped or pointed at
//! other events, events renumbered or retimed), each given to `Schedule::validate` and, when it
//! is taken, to the streaming in windows and the executor's stepping over both arms. A schedule
//! that validates must stream in windows that are all taken, and step from its first tick to its
//! last with a finite command at each.

use executor::{Measured, Proprioception, Stepping, lift_off};
use guqin_core::clock::{Epoch, Stamp};
use guqin_core::geometry::GuqinGeometry;
use guqin_core::protocol::streaming::WINDOW_S;
use guqin_core::protocol::{ArmTrajectory, CompileRequest, Phase, Schedule, Side, Streaming};
use guqin_core::rig::Rig;
use proptest::prelude::*;

/// Ticks stepped from each place a run starts at (the first sample, a place in the middle, the
/// end): a whole plan is 20 000 ticks or more, and a servo rate pushed to 100 kHz makes millions.
const TICKS: usize = 1_000;

/// The plans the mutations start from: each corpus score compiled on the default rig.
pub fn seeds(scores: &[Vec<u8>]) -> Result<Vec<Schedule>, String> {
    let rig = Rig::default_rig().map_err(|e| e.to_string())?;
    let geometry = GuqinGeometry::nominal(&rig.guqin.model, rig.guqin.pose);
    scores
        .iter()
        .map(|bytes| {
            let score = guqin_core::score::parse_score(&String::from_utf8_lossy(bytes), "seed.toml")
                .map_err(|e| e.to_string())?;
            let req = CompileRequest { score, rig: rig.clone(), geometry: geometry.clone() };
            planner::compile(&req).map_err(|e| format!("a seed does not plan: {e}"))
        })
        .collect()
}

/// One change to a schedule; indices are taken modulo the length they index.
#[derive(Debug, Clone)]
pub enum Edit {
    Sample { left: bool, at: usize, joint: usize, value: f64 },
    Cut { left: bool, len: usize },
    Rate { left: bool, value: f64 },
    Start { left: bool, value: f64 },
    Latency { left: bool, value: f64 },
    PhaseStart { left: bool, at: usize, value: f64 },
    PhaseEnd { left: bool, at: usize, value: f64 },
    PhaseEvent { left: bool, at: usize, event: usize },
    PhaseKind { left: bool, at: usize, pluck: bool },
    SwapPhases { left: bool, a: usize, b: usize },
    DropPhase { left: bool, at: usize },
    DropEvent { at: usize },
    EventIndex { at: usize, index: usize },
    EventTime { at: usize, value: f64 },
    Relabel { left: bool },
}

/// Numbers that break things: non-finite, zero, signed, tiny, huge, and ordinary ones.
fn number() -> impl Strategy<Value = f64> {
    prop_oneof![
        Just(f64::NAN),
        Just(f64::INFINITY),
        Just(f64::NEG_INFINITY),
        Just(0.0),
        Just(-0.0),
        Just(f64::MIN_POSITIVE),
        Just(f64::MAX),
        Just(f64::MIN),
        Just(1e-12),
        Just(1e12),
        -1e4..1e4f64,
        -5.0..30.0f64,
    ]
}

pub fn edit() -> impl Strategy<Value = Edit> {
    let at = any::<usize>;
    prop_oneof![
        (any::<bool>(), at(), 0usize..6, number()).prop_map(|(left, at, joint, value)| Edit::Sample {
            left,
            at,
            joint,
            value
        }),
        (any::<bool>(), 0usize..4).prop_map(|(left, len)| Edit::Cut { left, len }),
        (any::<bool>(), prop_oneof![number(), 0.5..200_000.0f64]).prop_map(|(left, value)| Edit::Rate { left, value }),
        (any::<bool>(), number()).prop_map(|(left, value)| Edit::Start { left, value }),
        (any::<bool>(), number()).prop_map(|(left, value)| Edit::Latency { left, value }),
        (any::<bool>(), at(), number()).prop_map(|(left, at, value)| Edit::PhaseStart { left, at, value }),
        (any::<bool>(), at(), number()).prop_map(|(left, at, value)| Edit::PhaseEnd { left, at, value }),
        (any::<bool>(), at(), 0usize..40).prop_map(|(left, at, event)| Edit::PhaseEvent { left, at, event }),
        (any::<bool>(), at(), any::<bool>()).prop_map(|(left, at, pluck)| Edit::PhaseKind { left, at, pluck }),
        (any::<bool>(), at(), at()).prop_map(|(left, a, b)| Edit::SwapPhases { left, a, b }),
        (any::<bool>(), at()).prop_map(|(left, at)| Edit::DropPhase { left, at }),
        at().prop_map(|at| Edit::DropEvent { at }),
        (at(), 0usize..40).prop_map(|(at, index)| Edit::EventIndex { at, index }),
        (at(), number()).prop_map(|(at, value)| Edit::EventTime { at, value }),
        any::<bool>().prop_map(|left| Edit::Relabel { left }),
    ]
}

fn arm(s: &mut Schedule, left: bool) -> &mut ArmTrajectory {
    if left { &mut s.left } else { &mut s.right }
}

/// `len` of 0 is an empty trajectory, 1 a single sample, 2 and 3 cut at a half and a tenth.
fn cut_to(n: usize, len: usize) -> usize {
    match len {
        0 => 0,
        1 => n.min(1),
        2 => n / 2,
        _ => n / 10,
    }
}

pub fn apply(mut s: Schedule, edits: &[Edit]) -> Schedule {
    for e in edits {
        match *e {
            Edit::Sample { left, at, joint, value } => {
                let q = &mut arm(&mut s, left).q;
                if !q.is_empty() {
                    let n = q.len();
                    q[at % n][joint] = value;
                }
            }
            Edit::Cut { left, len } => {
                let q = &mut arm(&mut s, left).q;
                q.truncate(cut_to(q.len(), len));
            }
            Edit::Rate { left, value } => arm(&mut s, left).rate_hz = value,
            Edit::Start { left, value } => arm(&mut s, left).start_s = value,
            Edit::Latency { left, value } => arm(&mut s, left).latency_s = value,
            Edit::PhaseStart { left, at, value } => phase(&mut s, left, at, |p| p.start_s = value),
            Edit::PhaseEnd { left, at, value } => phase(&mut s, left, at, |p| p.end_s = value),
            Edit::PhaseEvent { left, at, event } => phase(&mut s, left, at, |p| p.event = event),
            Edit::PhaseKind { left, at, pluck } => {
                phase(&mut s, left, at, |p| p.phase = if pluck { Phase::Pluck } else { Phase::Hover })
            }
            Edit::SwapPhases { left, a, b } => {
                let phases = &mut arm(&mut s, left).phases;
                if !phases.is_empty() {
                    let n = phases.len();
                    phases.swap(a % n, b % n);
                }
            }
            Edit::DropPhase { left, at } => {
                let phases = &mut arm(&mut s, left).phases;
                if !phases.is_empty() {
                    let n = phases.len();
                    phases.remove(at % n);
                }
            }
            Edit::DropEvent { at } if !s.events.is_empty() => {
                let n = s.events.len();
                s.events.remove(at % n);
            }
            Edit::EventIndex { at, index } if !s.events.is_empty() => {
                let n = s.events.len();
                s.events[at % n].index = index;
            }
            Edit::EventTime { at, value } if !s.events.is_empty() => {
                let n = s.events.len();
                s.events[at % n].t_k = value;
            }
            Edit::Relabel { left } => {
                let t = arm(&mut s, left);
                t.side = t.side.other();
            }
            _ => {}
        }
    }
    s
}

fn phase(s: &mut Schedule, left: bool, at: usize, change: impl FnOnce(&mut guqin_core::protocol::PhaseSpan)) {
    let phases = &mut arm(s, left).phases;
    if !phases.is_empty() {
        let n = phases.len();
        change(&mut phases[at % n]);
    }
}

/// Validates `s`; if it is taken (true), steps both arms over it from `epoch`, as the executor
/// would, judging each event's settling on the command itself. Panics where an executor would.
pub fn intake(s: &Schedule, epoch: Epoch, middle: f64) -> bool {
    if s.validate().is_err() {
        return false;
    }
    // What the intake takes streams in windows that every node takes, and is itself again.
    let (head, windows) = s.windows(WINDOW_S);
    assert_eq!(head.validate(), Ok(()), "the head of a valid schedule is valid");
    let mut held = Streaming::new(head);
    for w in windows {
        let index = w.index;
        held.append(w).unwrap_or_else(|e| panic!("window {index} of a valid schedule is taken: {e}"));
    }
    assert!(held.complete() && held.schedule().events == s.events, "streamed, it is the schedule again");
    for side in [Side::Right, Side::Left] {
        let traj = s.trajectory(side);
        let mut settled = Proprioception::new(0.05);
        settled.start(epoch);
        let at = |t: f64| epoch.at(t);
        let stretch_s = TICKS as f64 / traj.rate_hz;
        let middle_s = traj.start_s + (traj.end_s() - traj.start_s) * middle;
        for from in [Stamp(i64::MIN), at(middle_s), at(traj.end_s() - stretch_s)] {
            let mut stepping = Stepping::new(traj, epoch, from);
            for _ in 0..TICKS {
                if stepping.due(traj).is_none() {
                    break;
                }
                let step = stepping.step(traj).expect("a validated trajectory steps to its end");
                assert!(step.planned.iter().all(|v| v.is_finite()), "a finite command at {} s", step.t);
                lift_off(traj, step.t + traj.latency_s);
                if let Some(event) = step.progress.event.filter(|_| step.progress.phase != Phase::Idle) {
                    let measured = Measured { t: step.due, q: step.planned };
                    let _ = settled.verdict(event, traj, step.t, Some(measured));
                }
            }
        }
    }
    true
}

/// One input: a schedule as it arrives, the epoch it is started at, and where in it (a
/// fraction of its length) a start arriving late joins it.
pub type Input = (Schedule, Epoch, f64);

/// The schedules the runner feeds: a seed, a few edits, an epoch, a place to join at.
pub fn inputs(seeds: Vec<Schedule>) -> impl Strategy<Value = Input> {
    let n = seeds.len();
    let epoch = prop_oneof![Just(0i64), Just(i64::MAX), Just(i64::MIN), any::<i64>(), 0..10_000_000_000i64];
    (0..n, prop::collection::vec(edit(), 0..6), epoch, 0.0..1.0f64)
        .prop_map(move |(i, edits, epoch, middle)| (apply(seeds[i].clone(), &edits), Epoch(Stamp(epoch)), middle))
}
