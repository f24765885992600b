//! Monitoring for recalibration (paper section III-D): after a trial, the (finger, string)
//! pairs whose events ended unmatched or wrong or drew an extra detection, queued for
//! recalibration in the interval before the next trial.

use std::fmt;

use audio::eval::{Outcome, TrialMetrics};
use guqin_core::instrument::{Articulation, StringId};
use guqin_core::protocol::ScheduledEvent;
use guqin_core::score::Finger;
use serde::{Deserialize, Serialize};

/// What one trial asks to recalibrate.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Queue {
    /// Right-hand plucks, (finger, string), each once.
    pub plucks: Vec<(Finger, StringId)>,
    /// Strings whose harmonic went wrong: the left hand's contact on them.
    pub contacts: Vec<StringId>,
}

impl Queue {
    pub fn is_empty(&self) -> bool {
        self.plucks.is_empty() && self.contacts.is_empty()
    }
}

impl fmt::Display for Queue {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let plucks: Vec<String> =
            self.plucks.iter().map(|(finger, s)| format!("string {} {}", s.number(), finger.name())).collect();
        let contacts: Vec<String> = self.contacts.iter().map(|s| format!("string {} left hand", s.number())).collect();
        write!(f, "{}", [plucks, contacts].concat().join(", "))
    }
}

/// The queue of a trial of `events` scored as `m`: every event not correct, and for each extra
/// detection the event nearest in time to it (the pluck that sounded twice or caught a
/// neighbour).
pub fn queue(events: &[ScheduledEvent], m: &TrialMetrics) -> Queue {
    let mut failed: Vec<usize> =
        m.per_event.iter().filter(|e| e.outcome != Outcome::Correct).map(|e| e.index - 1).collect();
    for t in &m.extra_at_s {
        let nearest = events.iter().enumerate().min_by(|a, b| (a.1.t_k - t).abs().total_cmp(&(b.1.t_k - t).abs()));
        failed.extend(nearest.map(|(i, _)| i));
    }
    let mut q = Queue::default();
    for e in failed.iter().filter_map(|i| events.get(*i)) {
        q.plucks.push((e.finger, e.string));
        if matches!(e.articulation, Articulation::Harmonic { .. }) {
            q.contacts.push(e.string);
        }
    }
    q.plucks.sort();
    q.plucks.dedup();
    q.contacts.sort();
    q.contacts.dedup();
    q
}

#[cfg(test)]
mod tests {
    use super::*;
    use audio::eval::{Heard, Reference, evaluate};
    use guqin_core::protocol::{Bound, ContactWindow};

    fn event(i: usize, string: u8, finger: Finger, harmonic: bool) -> ScheduledEvent {
        let string = StringId::new(string).unwrap();
        ScheduledEvent {
            index: i + 1,
            string,
            articulation: if harmonic { Articulation::Harmonic { hui: 7 } } else { Articulation::Open },
            ornaments: Default::default(),
            score_finger: finger,
            finger,
            t_k: i as f64,
            expected_f0: 100.0,
            contact: harmonic.then_some(ContactWindow { on_s: i as f64 - 0.05, off_s: i as f64 + 0.1 }),
            binding: Bound::Score,
            binding_limit: None,
            right_branch: None,
            left_branch: None,
            clearance_m: None,
            with: None,
        }
    }

    #[test]
    fn unmatched_wrong_and_extra_events_queue_their_finger_and_string_once() {
        let events = vec![
            event(0, 1, Finger::Middle, false),
            event(1, 2, Finger::Index, false),
            event(2, 3, Finger::Middle, true),
            event(3, 1, Finger::Middle, false),
            event(4, 5, Finger::Index, false),
        ];
        let refs: Vec<Reference> =
            events.iter().map(|e| Reference { t: e.t_k, string: e.string, f0: 100.0, slide: false }).collect();
        let heard = |i: usize, s: u8| Heard { t: i as f64, string: StringId::new(s).ok(), f0: 100.0, slide: false };
        // Event 2 wrong (string 4 heard), event 3 missed, event 4 missed too (the same pair as
        // event 1, queued once), event 5 sounded twice; event 1 correct.
        let h = vec![heard(0, 1), heard(1, 4), Heard { t: 4.0, ..heard(4, 5) }, Heard { t: 4.6, ..heard(4, 6) }];
        let m = evaluate(1, &refs, &h);
        assert_eq!((m.correct, m.wrong, m.unmatched, m.extra), (2, 1, 2, 1), "{m:?}");
        let q = queue(&events, &m);
        let s = |n| StringId::new(n).unwrap();
        assert_eq!(
            q.plucks,
            [(Finger::Index, s(2)), (Finger::Index, s(5)), (Finger::Middle, s(1)), (Finger::Middle, s(3))]
        );
        assert_eq!(q.contacts, [s(3)]);
        assert_eq!(
            q.to_string(),
            "string 2 index, string 5 index, string 1 middle, string 3 middle, string 3 left hand"
        );
        let all: Vec<Heard> =
            refs.iter().map(|r| Heard { t: r.t, string: Some(r.string), f0: 100.0, slide: false }).collect();
        assert!(queue(&events, &evaluate(2, &refs, &all)).is_empty(), "a clean trial queues nothing");
    }
}
