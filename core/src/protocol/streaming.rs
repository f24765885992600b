//! A schedule in windows: the head every node takes before a performance, then each window of
//! events and trajectory samples put ahead of the clock, so that no message grows with the
//! piece; and the schedule as a node holds it while they arrive, the part already played
//! forgotten.

use super::intake::{self, InvalidSchedule};
use super::keys::Side;
use super::messages::{ArmTrajectory, Phase, Schedule, ScheduleWindow, ScheduledEvent, Streamed, TrajectoryPart};
use crate::robot::JointVector;

/// Command time one window holds, s: both arms' samples at 1 kHz are about 60 KB of JSON.
pub const WINDOW_S: f64 = 0.25;
/// An event (with all its phases) goes out in the window this long before its first phase is
/// commanded: a role looks ahead of the phase it is in (the gate is asked before the stroke).
pub const EVENT_LEAD_S: f64 = 1.0;
/// A window is put this long before its first sample is commanded, s: the arms hold two seconds
/// of schedule ahead of the clock while the links hold.
pub const LOOKAHEAD_S: f64 = 2.0;
/// A window not yet acknowledged by every node is put again this often until then (the rig's
/// `waits.window_ack_s`), s: a put the link lost (or an acknowledgement it lost) costs a
/// quarter of a second, not the run.
pub const REPUT_S: f64 = 0.25;
/// What a node holding a streamed schedule keeps behind the command time, s: the lift-off of
/// the event under way and the approach of a held contact are looked up behind it.
pub const KEEP_BEHIND_S: f64 = 10.0;

impl ScheduleWindow {
    /// When the window is put: `LOOKAHEAD_S` before its first sample is commanded, s after T0.
    pub fn put_at(&self, head: &Schedule) -> f64 {
        self.starts_at(head) - LOOKAHEAD_S
    }

    /// Command time of the window's first sample, s after T0.
    pub fn starts_at(&self, head: &Schedule) -> f64 {
        [Side::Right, Side::Left]
            .map(|s| {
                let t = head.trajectory(s);
                t.start_s + self.part(s).first as f64 / t.rate_hz
            })
            .into_iter()
            .fold(f64::INFINITY, f64::min)
    }
}

/// Why a window is refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum InvalidWindow {
    #[error("window {index} of schedule {found} came with no schedule held")]
    NoHead { index: u32, found: u64 },
    #[error("window {index} is of schedule {found}, not of schedule {held}")]
    Schedule { index: u32, found: u64, held: u64 },
    #[error("window {index} came where window {expected} was due")]
    OutOfTurn { index: u32, expected: u32 },
    #[error("window {index}: the schedule has {windows} windows after its head")]
    PastTheEnd { index: u32, windows: u32 },
    #[error("window {index}'s {side} samples start at {first}, where sample {expected} was due")]
    Gap { index: u32, side: Side, first: usize, expected: usize },
    #[error("window {index}: {problem}")]
    Content { index: u32, problem: InvalidSchedule },
}

impl Schedule {
    /// The head and the windows after it: each window holds `window_s` of command time of
    /// both arms' samples; an event and all its phases go out in the window `EVENT_LEAD_S`
    /// before its first phase is commanded. The head (window 0) says how much follows.
    pub fn windows(&self, window_s: f64) -> (Schedule, Vec<ScheduleWindow>) {
        // Both arms have samples in the head: the later start opens the grid.
        let t0 = self.right.start_s.max(self.left.start_s);
        let window_of = |t: f64| ((t - t0) / window_s).floor().max(0.0) as u32;
        // An event is due when its first phase on either arm is commanded, ahead by the lead;
        // an event never goes out after a later one.
        let need = |e: &ScheduledEvent| {
            [&self.right, &self.left]
                .iter()
                .flat_map(|t| t.phases.iter().filter(|p| p.event == e.index).map(|p| p.start_s - t.latency_s))
                .fold(e.t_k, f64::min)
                - EVENT_LEAD_S
        };
        let mut event_window: Vec<u32> = self.events.iter().map(|e| window_of(need(e))).collect();
        for i in (0..event_window.len().saturating_sub(1)).rev() {
            event_window[i] = event_window[i].min(event_window[i + 1]);
        }
        // A phase goes with its event, and never before the phase ahead of it on its arm; an
        // event goes with its pluck (which an out-of-order phase ahead may hold back).
        let phase_windows = |t: &ArmTrajectory, event_window: &[u32]| -> Vec<u32> {
            let mut at = 0;
            t.phases
                .iter()
                .map(|p| {
                    let own = p.event.checked_sub(1).and_then(|i| event_window.get(i)).copied().unwrap_or(0);
                    at = at.max(own);
                    at
                })
                .collect()
        };
        let (right_p, left_p) = loop {
            let right_p = phase_windows(&self.right, &event_window);
            let mut held_back = false;
            for (p, w) in self.right.phases.iter().zip(&right_p) {
                let own = p.event.checked_sub(1).and_then(|i| event_window.get_mut(i));
                if let Some(own) = own.filter(|own| p.phase == Phase::Pluck && **own < *w) {
                    *own = *w;
                    held_back = true;
                }
            }
            if !held_back {
                break (right_p, phase_windows(&self.left, &event_window));
            }
            for i in 1..event_window.len() {
                event_window[i] = event_window[i].max(event_window[i - 1]);
            }
        };
        let sample_windows = |t: &ArmTrajectory| -> Vec<u32> {
            (0..t.q.len()).map(|k| window_of(t.start_s + k as f64 / t.rate_hz)).collect()
        };
        let (right_w, left_w) = (sample_windows(&self.right), sample_windows(&self.left));
        let last = [right_w.last(), left_w.last(), event_window.last(), right_p.last(), left_p.last()]
            .into_iter()
            .flatten()
            .copied()
            .max()
            .unwrap_or(0);
        let part = |t: &ArmTrajectory, samples: &[u32], phases: &[u32], w: u32| {
            let first = samples.partition_point(|x| *x < w);
            let end = samples.partition_point(|x| *x <= w);
            let phases = t.phases.iter().zip(phases).filter(|(_, pw)| **pw == w).map(|(p, _)| *p).collect();
            TrajectoryPart { first, q: t.q[first..end].to_vec(), phases }
        };
        let events_of = |w: u32| -> Vec<ScheduledEvent> {
            self.events.iter().zip(&event_window).filter(|(_, ew)| **ew == w).map(|(e, _)| e.clone()).collect()
        };
        let window = |w: u32| ScheduleWindow {
            schedule_id: self.id,
            run_id: String::new(),
            index: w,
            events: events_of(w),
            right: part(&self.right, &right_w, &right_p, w),
            left: part(&self.left, &left_w, &left_p, w),
        };
        let first = window(0);
        let trajectory = |t: &ArmTrajectory, p: TrajectoryPart| ArmTrajectory { q: p.q, phases: p.phases, ..t.clone() };
        let head = Schedule {
            events: first.events,
            right: trajectory(&self.right, first.right),
            left: trajectory(&self.left, first.left),
            streamed: Some(Streamed {
                windows: last,
                events: self.events.len(),
                right_samples: self.right.q.len(),
                left_samples: self.left.q.len(),
            }),
            ..self.clone()
        };
        (head, (1..=last).map(window).collect())
    }
}

/// A schedule as a node holds it while its windows arrive: what has come so far, less the
/// samples and phases played long ago.
#[derive(Debug, Clone, PartialEq)]
pub struct Streaming {
    schedule: Schedule,
    /// Windows held after the head.
    held: u32,
    /// Samples forgotten from the front of each arm's trajectory (right, left).
    forgotten: [usize; 2],
    /// Each arm's first sample: where it rests before and after the performance.
    home: [JointVector; 2],
    /// The start of each arm's last phase held, forgotten or not (right, left).
    last_phase_s: [f64; 2],
}

fn arm(side: Side) -> usize {
    usize::from(side == Side::Left)
}

impl Streaming {
    /// Holds a validated schedule: a head, or a whole schedule (which nothing follows).
    pub fn new(schedule: Schedule) -> Streaming {
        let home = [Side::Right, Side::Left].map(|s| schedule.trajectory(s).q.first().copied().unwrap_or_default());
        let last_phase_s = [Side::Right, Side::Left]
            .map(|s| schedule.trajectory(s).phases.last().map_or(f64::NEG_INFINITY, |p| p.start_s));
        Streaming { schedule, held: 0, forgotten: [0; 2], home, last_phase_s }
    }

    pub fn schedule(&self) -> &Schedule {
        &self.schedule
    }

    /// Where `side` rests before and after the performance.
    pub fn home(&self, side: Side) -> JointVector {
        self.home[arm(side)]
    }

    /// Whether every window has come.
    pub fn complete(&self) -> bool {
        self.schedule.streamed.is_none_or(|s| self.held == s.windows)
    }

    /// Windows held after the head.
    pub fn held(&self) -> u32 {
        self.held
    }

    /// Whether `w` is held already: put again because an acknowledgement was lost, or streamed
    /// again for the schedule's next trial. It is acknowledged as taken, and changes nothing.
    pub fn holds(&self, w: &ScheduleWindow) -> bool {
        w.schedule_id == self.schedule.id && w.index >= 1 && w.index <= self.held
    }

    /// Adds the next window, if it is the next and its content is valid (the checks of
    /// `Schedule::validate`, on what it adds); otherwise the schedule stays as it was.
    pub fn append(&mut self, w: ScheduleWindow) -> Result<(), InvalidWindow> {
        let (index, s) = (w.index, &self.schedule);
        if w.schedule_id != s.id {
            return Err(InvalidWindow::Schedule { index, found: w.schedule_id, held: s.id });
        }
        let windows = s.streamed.map_or(0, |st| st.windows);
        if index > windows {
            return Err(InvalidWindow::PastTheEnd { index, windows });
        }
        if index != self.held + 1 {
            return Err(InvalidWindow::OutOfTurn { index, expected: self.held + 1 });
        }
        for side in [Side::Right, Side::Left] {
            let expected = self.forgotten[arm(side)] + s.trajectory(side).q.len();
            let first = w.part(side).first;
            if first != expected {
                return Err(InvalidWindow::Gap { index, side, first, expected });
            }
        }
        let content = |problem| InvalidWindow::Content { index, problem };
        intake::check_events(&w.events, s.events.last()).map_err(content)?;
        let events = s.events.len() + w.events.len();
        for side in [Side::Right, Side::Left] {
            let traj = s.trajectory(side);
            let part = w.part(side);
            let trajectory = |problem| content(InvalidSchedule::Trajectory { side, problem });
            intake::check_samples(&part.q, part.first).map_err(trajectory)?;
            let extent = intake::arm_extent(traj, self.forgotten[arm(side)], s.streamed);
            let ahead = self.last_phase_s[arm(side)];
            intake::check_phases(&part.phases, ahead, extent, events, traj.latency_s).map_err(trajectory)?;
        }
        for e in &w.events {
            if !w.right.phases.iter().any(|p| p.event == e.index && p.phase == Phase::Pluck) {
                return Err(content(InvalidSchedule::NoPluck { event: e.index }));
            }
        }
        let s = &mut self.schedule;
        s.events.extend(w.events);
        for (k, traj, part) in [(0, &mut s.right, w.right), (1, &mut s.left, w.left)] {
            if let Some(p) = part.phases.last() {
                self.last_phase_s[k] = p.start_s;
            }
            traj.q.extend(part.q);
            traj.phases.extend(part.phases);
        }
        self.held = index;
        Ok(())
    }

    /// Forgets the samples commanded before `t_s` (s after T0) and the phases that ended
    /// before it, keeping at least one sample per arm; a trajectory's start moves with its first
    /// sample held.
    pub fn forget_before(&mut self, t_s: f64) {
        for side in [Side::Right, Side::Left] {
            let traj = match side {
                Side::Right => &mut self.schedule.right,
                Side::Left => &mut self.schedule.left,
            };
            let k =
                (((t_s - traj.start_s) * traj.rate_hz).floor().max(0.0) as usize).min(traj.q.len().saturating_sub(1));
            if k > 0 {
                traj.q.drain(..k);
                self.forgotten[arm(side)] += k;
                traj.start_s += k as f64 / traj.rate_hz;
            }
            let arm_t = t_s + traj.latency_s;
            traj.phases.retain(|p| p.end_s >= arm_t);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::instrument::Articulation;
    use crate::protocol::{encode, fixtures};

    /// Twenty open-string events half a second apart, 12 s of trajectory per arm at 1 kHz whose
    /// joints move (so their JSON is as long as a plan's).
    fn piece() -> Schedule {
        let events =
            (1..=20).map(|i| fixtures::event(i, (i % 7 + 1) as u8, Articulation::Open, i as f64 * 0.5)).collect();
        let mut s = fixtures::schedule(events, -1.5, 10.5);
        for traj in [&mut s.right, &mut s.left] {
            for (k, q) in traj.q.iter_mut().enumerate() {
                *q = std::array::from_fn(|j| (k as f64 * 1e-3 + j as f64).sin() * 1.234_567_890_123);
            }
        }
        s
    }

    fn streamed(s: &Schedule) -> (Streaming, Vec<ScheduleWindow>) {
        let (head, windows) = s.windows(WINDOW_S);
        assert_eq!(head.validate(), Ok(()), "the head is a schedule the intake takes");
        (Streaming::new(head), windows)
    }

    #[test]
    fn a_schedule_streamed_in_windows_is_the_schedule_again() {
        let s = piece();
        let (mut held, windows) = streamed(&s);
        assert!(windows.len() >= 40, "{} windows", windows.len());
        assert!(!held.complete());
        for w in windows {
            held.append(w).unwrap();
        }
        assert!(held.complete());
        assert_eq!(Schedule { streamed: None, ..held.schedule().clone() }, s);
    }

    #[test]
    fn no_window_and_no_head_grows_with_the_piece() {
        let s = piece();
        let (head, windows) = s.windows(WINDOW_S);
        let whole = encode(&s).len();
        let largest = windows.iter().map(|w| encode(w).len()).max().unwrap();
        assert!(
            encode(&head).len() < 100_000 && largest < 100_000,
            "head {} B, largest window {largest} B",
            encode(&head).len()
        );
        assert!(whole > 10 * largest, "the whole schedule is {whole} B");
    }

    #[test]
    fn every_event_arrives_a_lead_ahead_of_its_first_phase() {
        let s = piece();
        let (head, windows) = s.windows(WINDOW_S);
        for w in &windows {
            let sent = w.starts_at(&head);
            for e in &w.events {
                let first = s.right.phases.iter().find(|p| p.event == e.index).unwrap().start_s;
                assert!(first - sent >= EVENT_LEAD_S - 1e-9, "event {} sent at {sent} s for {first} s", e.index);
            }
        }
    }

    #[test]
    fn a_window_held_is_known_as_held_and_one_not_yet_come_or_of_another_schedule_is_not() {
        let s = piece();
        let (mut held, windows) = streamed(&s);
        assert!(!held.holds(&windows[0]));
        held.append(windows[0].clone()).unwrap();
        held.append(windows[1].clone()).unwrap();
        assert!(held.holds(&windows[0]) && held.holds(&windows[1]));
        assert!(!held.holds(&windows[2]));
        assert!(!held.holds(&ScheduleWindow { schedule_id: 9, ..windows[0].clone() }));
    }

    #[test]
    fn a_window_out_of_turn_of_another_schedule_or_with_a_bad_sample_is_refused_and_changes_nothing() {
        let s = piece();
        let (mut held, windows) = streamed(&s);
        let before = held.clone();
        let refused = |held: &mut Streaming, w: ScheduleWindow| held.append(w).unwrap_err().to_string();
        assert_eq!(refused(&mut held, windows[1].clone()), "window 2 came where window 1 was due");
        let other = ScheduleWindow { schedule_id: 9, ..windows[0].clone() };
        assert_eq!(refused(&mut held, other), "window 1 is of schedule 9, not of schedule 1");
        let mut bad = windows[0].clone();
        bad.left.q[3][4] = f64::NAN;
        let first = bad.left.first;
        let said = refused(&mut held, bad);
        assert_eq!(said, format!("window 1: the left arm's trajectory: sample {} joint 5 is NaN", first + 3));
        let mut shifted = windows[0].clone();
        shifted.right.first += 1;
        assert!(refused(&mut held, shifted).contains("right samples start at"));
        assert_eq!(held, before);
    }

    #[test]
    fn forgetting_what_was_played_keeps_every_command_ahead_and_the_stream_going() {
        let s = piece();
        let (mut held, windows) = streamed(&s);
        let mut windows = windows.into_iter();
        for w in windows.by_ref().take(30) {
            held.append(w).unwrap();
        }
        let held_q = held.schedule().right.q.len();
        held.forget_before(4.0);
        assert!(held.schedule().right.q.len() < held_q - 5000, "samples before 4 s forgotten");
        assert!(held.schedule().right.phases.iter().all(|p| p.end_s >= 4.0));
        for t in [4.0, 4.5005, 5.2] {
            let (a, b) = (held.schedule().right.sample(t).unwrap(), s.right.sample(t).unwrap());
            assert!(a.iter().zip(&b).all(|(x, y)| (x - y).abs() < 1e-9), "at {t} s");
        }
        for w in windows {
            held.append(w).unwrap();
        }
        assert!(held.complete());
        assert_eq!(held.home(Side::Left), s.left.q[0]);
        let end = s.right.end_s();
        assert_eq!(held.schedule().right.sample(end), s.right.sample(end));
    }
}
