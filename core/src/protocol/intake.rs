//! What a node checks of a schedule before it acknowledges it: a schedule from the wire is
//! refused with its reason here, never found wanting in a 1 kHz loop.

use super::keys::Side;
use super::messages::{ArmTrajectory, Phase, PhaseSpan, Schedule, ScheduleAck, ScheduledEvent, Streamed};
use super::node::Node;
use crate::robot::JointVector;

/// Servo rates a trajectory may have, Hz: a slower one holds a sample for over a second, a faster
/// one leaves no time between ticks.
pub const RATE_HZ: std::ops::RangeInclusive<f64> = 1.0..=100_000.0;
/// The longest trajectory an executor streams, s (a whole piece is well under this).
pub const MAX_DURATION_S: f64 = 4.0 * 3600.0;
/// Rounding a phase may have past its trajectory's ends, s.
const EDGE_S: f64 = 1e-6;

/// Why a schedule is refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum InvalidSchedule {
    #[error("the schedule has no events")]
    NoEvents,
    #[error("event {position} has index {index}: events are numbered 1, 2, ... in order")]
    EventIndex { position: usize, index: usize },
    #[error("event {event}'s pluck onset t_K is {t_k}")]
    EventTime { event: usize, t_k: f64 },
    #[error("event {event}'s onset t_K {t_k} s comes before event {previous}'s")]
    EventOrder { event: usize, previous: usize, t_k: f64 },
    #[error("event {event} has no pluck phase on the right arm")]
    NoPluck { event: usize },
    #[error("the {side} arm's trajectory: {problem}")]
    Trajectory { side: Side, problem: TrajectoryProblem },
}

/// What is wrong with one arm's trajectory.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TrajectoryProblem {
    #[error("it is labelled as the {0} arm's")]
    Side(Side),
    #[error("it has no samples")]
    Empty,
    #[error("its rate is {0} Hz (allowed {lo}..={hi})", lo = RATE_HZ.start(), hi = RATE_HZ.end())]
    Rate(f64),
    #[error("its start time is {0} s")]
    Start(f64),
    #[error("its latency is {0} s")]
    Latency(f64),
    #[error("it lasts {0:.0} s (at most {MAX_DURATION_S} s)")]
    Duration(f64),
    #[error("sample {sample} joint {joint} is {value}")]
    Sample { sample: usize, joint: usize, value: f64 },
    #[error("phase {position} ({phase} of event {event}) spans {start_s} s to {end_s} s")]
    PhaseSpan { position: usize, event: usize, phase: &'static str, start_s: f64, end_s: f64 },
    #[error("phase {position} ({phase} of event {event}) starts before the phase ahead of it")]
    PhaseOrder { position: usize, event: usize, phase: &'static str },
    #[error("phase {position} ({phase} of event {event}) lies outside the trajectory ({from:.3} s to {to:.3} s)")]
    PhaseOutside { position: usize, event: usize, phase: &'static str, from: f64, to: f64 },
    #[error("phase {position} ({phase}) is of event {event}, which the schedule does not have")]
    PhaseEvent { position: usize, event: usize, phase: &'static str },
}

impl ScheduleAck {
    /// `node`'s answer to `schedule`: taken if it is valid, refused with the reason otherwise.
    pub fn of(node: Node, schedule: &Schedule) -> Self {
        let refused = schedule.validate().err().map(|e| e.to_string());
        ScheduleAck { node, schedule_id: schedule.id, window: None, refused }
    }
}

impl Schedule {
    /// Every check an executor relies on: events numbered in order with finite onsets, each
    /// plucked by the right arm; per arm a non-empty trajectory of finite samples at a rate in
    /// `RATE_HZ`, with finite phases in order, inside it, of the schedule's events. A streamed
    /// schedule's head is checked for what it holds, its phases against the whole trajectory.
    pub fn validate(&self) -> Result<(), InvalidSchedule> {
        if self.streamed.map_or(self.events.len(), |s| s.events) == 0 {
            return Err(InvalidSchedule::NoEvents);
        }
        check_events(&self.events, None)?;
        for side in [Side::Right, Side::Left] {
            check_trajectory(self.trajectory(side), side, self.streamed, self.events.len())
                .map_err(|problem| InvalidSchedule::Trajectory { side, problem })?;
        }
        for e in &self.events {
            if !self.right.phases.iter().any(|p| p.event == e.index && p.phase == Phase::Pluck) {
                return Err(InvalidSchedule::NoPluck { event: e.index });
            }
        }
        Ok(())
    }
}

/// Events numbered on from `previous` (or from 1), with finite onsets in order.
pub(super) fn check_events(
    events: &[ScheduledEvent],
    previous: Option<&ScheduledEvent>,
) -> Result<(), InvalidSchedule> {
    let first = previous.map_or(1, |p| p.index + 1);
    let mut previous = previous;
    for (k, e) in events.iter().enumerate() {
        let position = first + k;
        if e.index != position {
            return Err(InvalidSchedule::EventIndex { position, index: e.index });
        }
        if !e.t_k.is_finite() {
            return Err(InvalidSchedule::EventTime { event: e.index, t_k: e.t_k });
        }
        if let Some(p) = previous
            && e.t_k < p.t_k
        {
            return Err(InvalidSchedule::EventOrder { event: e.index, previous: p.index, t_k: e.t_k });
        }
        previous = Some(e);
    }
    Ok(())
}

fn check_trajectory(
    traj: &ArmTrajectory,
    side: Side,
    streamed: Option<Streamed>,
    events: usize,
) -> Result<(), TrajectoryProblem> {
    use TrajectoryProblem as P;
    if traj.side != side {
        return Err(P::Side(traj.side));
    }
    if traj.q.is_empty() {
        return Err(P::Empty);
    }
    if !RATE_HZ.contains(&traj.rate_hz) {
        return Err(P::Rate(traj.rate_hz));
    }
    if !traj.start_s.is_finite() {
        return Err(P::Start(traj.start_s));
    }
    if !(traj.latency_s.is_finite() && traj.latency_s >= 0.0) {
        return Err(P::Latency(traj.latency_s));
    }
    let extent = arm_extent(traj, 0, streamed);
    let duration = extent.1 - extent.0;
    if duration > MAX_DURATION_S {
        return Err(P::Duration(duration));
    }
    check_samples(&traj.q, 0)?;
    check_phases(&traj.phases, f64::NEG_INFINITY, extent, events, traj.latency_s)
}

/// Finite samples; `first` is the index of the first in the whole trajectory.
pub(super) fn check_samples(q: &[JointVector], first: usize) -> Result<(), TrajectoryProblem> {
    for (k, q) in q.iter().enumerate() {
        if let Some(joint) = q.iter().position(|v| !v.is_finite()) {
            return Err(TrajectoryProblem::Sample { sample: first + k, joint: joint + 1, value: q[joint] });
        }
    }
    Ok(())
}

/// The arm time (s after T0) the whole of `traj` spans, of which `forgotten` samples at the front
/// are no longer held and the rest may be still to come (`streamed`).
pub(super) fn arm_extent(traj: &ArmTrajectory, forgotten: usize, streamed: Option<Streamed>) -> (f64, f64) {
    let start = traj.start_s - forgotten as f64 / traj.rate_hz;
    let samples = streamed.map_or(forgotten + traj.q.len(), |s| s.samples(traj.side));
    let end = start + samples.saturating_sub(1) as f64 / traj.rate_hz;
    (start, end)
}

/// Finite phases in order after one starting at `ahead`, inside `extent` (in command time; phases
/// are in arm time: the arm is where sample k puts it `latency_s` after it is sent), of events
/// 1..=`events`.
pub(super) fn check_phases(
    phases: &[PhaseSpan],
    ahead: f64,
    extent: (f64, f64),
    events: usize,
    latency_s: f64,
) -> Result<(), TrajectoryProblem> {
    use TrajectoryProblem as P;
    let (from, to) = (extent.0 + latency_s - EDGE_S, extent.1 + latency_s + EDGE_S);
    let mut ahead = ahead;
    for (position, p) in phases.iter().enumerate() {
        let (position, event, phase) = (position + 1, p.event, p.phase.name());
        if !(p.start_s.is_finite() && p.end_s.is_finite() && p.start_s <= p.end_s) {
            return Err(P::PhaseSpan { position, event, phase, start_s: p.start_s, end_s: p.end_s });
        }
        if p.start_s < ahead {
            return Err(P::PhaseOrder { position, event, phase });
        }
        if p.start_s < from || p.end_s > to {
            return Err(P::PhaseOutside { position, event, phase, from, to });
        }
        if p.event == 0 || p.event > events {
            return Err(P::PhaseEvent { position, event, phase });
        }
        ahead = p.start_s;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::instrument::Articulation;
    use crate::protocol::fixtures;
    use crate::protocol::messages::{ArmTrajectory, PhaseSpan};
    use crate::score::Finger;

    fn trajectory(side: Side, event: usize) -> ArmTrajectory {
        let phase = if side == Side::Right { Phase::Pluck } else { Phase::Touch };
        ArmTrajectory {
            side,
            rate_hz: 100.0,
            start_s: -1.0,
            latency_s: 0.01,
            q: vec![[0.0; 6]; 201],
            phases: vec![PhaseSpan {
                event,
                phase,
                start_s: 0.0,
                end_s: 0.1,
                finger: Some(Finger::Middle),
                with: None,
            }],
        }
    }

    /// One open-string event plucked at 0.05 s, 2 s of trajectory per arm.
    fn schedule() -> Schedule {
        let mut s = fixtures::schedule(vec![fixtures::event(1, 5, Articulation::Open, 0.05)], 0.0, 1.0);
        (s.id, s.right, s.left) = (7, trajectory(Side::Right, 1), trajectory(Side::Left, 1));
        s
    }

    fn refusal(edit: impl FnOnce(&mut Schedule)) -> String {
        let mut s = schedule();
        edit(&mut s);
        s.validate().expect_err("refused").to_string()
    }

    #[test]
    fn a_well_formed_schedule_is_taken() {
        assert_eq!(schedule().validate(), Ok(()));
    }

    #[test]
    fn an_empty_trajectory_a_nan_sample_or_a_zero_rate_is_refused_naming_it() {
        assert_eq!(refusal(|s| s.left.q.clear()), "the left arm's trajectory: it has no samples");
        assert_eq!(refusal(|s| s.right.q[40][2] = f64::NAN), "the right arm's trajectory: sample 40 joint 3 is NaN");
        assert!(refusal(|s| s.right.rate_hz = 0.0).starts_with("the right arm's trajectory: its rate is 0 Hz"));
        assert!(refusal(|s| s.left.rate_hz = f64::INFINITY).contains("its rate is inf Hz"));
    }

    #[test]
    fn a_nan_sent_over_the_wire_arrives_to_be_refused() {
        let mut s = schedule();
        s.left.q[3][0] = f64::NAN;
        s.right.rate_hz = f64::INFINITY;
        let received: Schedule = crate::protocol::decode(&crate::protocol::encode(&s)).expect("decodes");
        assert!(received.left.q[3][0].is_nan() && received.right.rate_hz.is_nan());
        assert!(received.validate().is_err());
    }

    #[test]
    fn phases_must_be_finite_in_order_inside_the_trajectory_and_of_the_events() {
        assert!(
            refusal(|s| s.right.phases[0].end_s = f64::NAN).contains("phase 1 (pluck of event 1) spans 0 s to NaN s")
        );
        assert!(refusal(|s| s.right.phases[0].end_s = 5.0).contains("lies outside the trajectory"));
        assert!(refusal(|s| s.left.phases[0].event = 2).contains("of event 2, which the schedule does not have"));
        let order = refusal(|s| {
            let mut early = s.right.phases[0];
            early.start_s = -0.5;
            early.phase = Phase::Retract;
            s.right.phases.push(early);
        });
        assert!(order.contains("phase 2 (retract of event 1) starts before the phase ahead of it"), "{order}");
    }

    #[test]
    fn events_must_be_numbered_timed_and_plucked() {
        assert_eq!(refusal(|s| s.events.clear()), "the schedule has no events");
        assert!(refusal(|s| s.events[0].index = 3).contains("event 1 has index 3"));
        assert!(refusal(|s| s.events[0].t_k = f64::NAN).contains("t_K is NaN"));
        assert_eq!(refusal(|s| s.right.phases[0].phase = Phase::Hover), "event 1 has no pluck phase on the right arm");
        assert!(refusal(|s| s.left.side = Side::Right).contains("it is labelled as the right arm's"));
    }
}
