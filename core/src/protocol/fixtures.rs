//! Small schedules for the tests of every node that takes one (feature `fixtures`, enabled by
//! those crates' dev-dependencies), so each test says only what its case changes.

use crate::instrument::{Articulation, StringId, Tuning};
use crate::protocol::{ArmTrajectory, Bound, Phase, PhaseSpan, Schedule, ScheduledEvent, Side};
use crate::score::Finger;

/// Event `index` plucked on `string` at `t_k` s by the middle finger, sounding its nominal pitch.
pub fn event(index: usize, string: u8, articulation: Articulation, t_k: f64) -> ScheduledEvent {
    let string = StringId::new(string).expect("a string of the qin");
    ScheduledEvent {
        index,
        string,
        articulation,
        ornaments: Default::default(),
        score_finger: Finger::Middle,
        finger: Finger::Middle,
        t_k,
        expected_f0: Tuning::default().pitch(string, articulation),
        contact: None,
        binding: Bound::Score,
        binding_limit: None,
        right_branch: None,
        left_branch: None,
        clearance_m: None,
        with: None,
    }
}

/// An arm holding still at the zero pose at 1 kHz for `samples` samples from `start_s`.
pub fn still(side: Side, start_s: f64, samples: usize) -> ArmTrajectory {
    ArmTrajectory { side, rate_hz: 1000.0, start_s, latency_s: 0.0, q: vec![[0.0; 6]; samples], phases: Vec::new() }
}

/// `events` with both arms holding still from `start_s` to `duration_s`, the right arm's pluck
/// phase of each event the 50 ms before its onset: a schedule the intake takes.
pub fn schedule(events: Vec<ScheduledEvent>, start_s: f64, duration_s: f64) -> Schedule {
    let samples = ((duration_s - start_s) * 1000.0).round() as usize + 1;
    let mut right = still(Side::Right, start_s, samples);
    right.phases = events
        .iter()
        .map(|e| PhaseSpan {
            event: e.index,
            phase: Phase::Pluck,
            start_s: (e.t_k - 0.05).max(start_s),
            end_s: e.t_k,
            finger: Some(e.finger),
            with: None,
        })
        .collect();
    Schedule {
        id: 1,
        version: 1,
        title: "fixture".into(),
        rig: "default".into(),
        tuning: Tuning::default(),
        kappa: 1.0,
        events,
        right,
        left: still(Side::Left, start_s, samples),
        duration_s,
        clearance: None,
        streamed: None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_fixture_schedule_is_one_the_intake_takes() {
        let events = (1..=3).map(|i| event(i, i as u8, Articulation::Open, i as f64 * 0.5)).collect();
        assert_eq!(schedule(events, -0.1, 2.0).validate(), Ok(()));
    }
}
