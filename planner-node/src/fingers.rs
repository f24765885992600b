//! Working-finger assignment (paper eq. 6-7), solved exactly by dynamic programming over the
//! strokes each event can take: one finger on its string, or for a chord two fingers whose tips
//! span its two strings.

use guqin_core::rig::{HandModel, PlannerWeights};
use guqin_core::score::{Event, Extended, Finger};

use crate::PlanError;

/// The right hand's fingers for one event: the one that plucks the event's string and, for a
/// chord, the one that plucks its other string in the same stroke.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Stroke {
    pub finger: Finger,
    pub with: Option<Finger>,
}

impl Stroke {
    pub fn one(finger: Finger) -> Self {
        Stroke { finger, with: None }
    }
    pub fn extended(self) -> Extended {
        Extended::of(std::iter::once(self.finger).chain(self.with))
    }
}

/// The paper's C_ref + C_tr for a whole assignment, over pairs as well as single fingers:
/// C_ref counts each finger that is not the score's, the switch cost each finger a stroke puts
/// out that the previous stroke did not have out, and the jump the main strings' distance.
pub fn cost(events: &[Event], strokes: &[Stroke], w: &PlannerWeights) -> f64 {
    let c_ref: f64 = events.iter().zip(strokes).map(|(e, s)| reference_cost(e, *s, w)).sum();
    let c_tr: f64 = events
        .windows(2)
        .zip(strokes.windows(2))
        .map(|(e, s)| switch_cost(s[0], s[1], w) + jump_cost(&e[0], &e[1], w))
        .sum();
    c_ref + c_tr
}

fn reference_cost(e: &Event, s: Stroke, w: &PlannerWeights) -> f64 {
    let main = if s.finger != e.finger { w.w_r } else { 0.0 };
    let with = match (e.with.and_then(|c| c.finger), s.with) {
        (Some(asked), Some(got)) if asked != got => w.w_r,
        _ => 0.0,
    };
    main + with
}

fn switch_cost(from: Stroke, to: Stroke, w: &PlannerWeights) -> f64 {
    let out = from.extended();
    let new = std::iter::once(to.finger).chain(to.with).filter(|f| !out.contains(*f)).count();
    w.w_s * new as f64
}

fn jump_cost(from: &Event, to: &Event, w: &PlannerWeights) -> f64 {
    w.w_d * f64::from(to.string.number().abs_diff(from.string.number()))
}

/// The strokes that can play `e`: each finger that reaches its string; for a chord `apart`
/// metres wide at the pluck point, each ordered pair of fingers reaching the two strings whose
/// tips are at least that far apart.
fn feasible(hand: &HandModel, e: &Event, apart: Option<f64>) -> Vec<Stroke> {
    let plays = |f: &Finger, s: u8| hand.fingers.get(f).is_some_and(|m| m.strings.contains(&s));
    let mains = hand.fingers.keys().filter(|f| plays(f, e.string.number()));
    match (e.with, apart) {
        (Some(c), Some(apart)) => mains
            .flat_map(|f| {
                hand.fingers
                    .keys()
                    .filter(move |g| *g != f && plays(g, c.string.number()))
                    .filter(move |g| hand.span(*f, **g).is_some_and(|l| l >= apart))
                    .map(move |g| Stroke { finger: *f, with: Some(*g) })
            })
            .collect(),
        _ => mains.map(|f| Stroke::one(*f)).collect(),
    }
}

/// The assignment minimising `cost`, ties broken towards the score's fingering; `apart[i]` is
/// how far apart event i's two strings are at its pluck point (None for a single note).
pub fn assign(
    events: &[Event],
    apart: &[Option<f64>],
    hand: &HandModel,
    w: &PlannerWeights,
) -> Result<Vec<Stroke>, PlanError> {
    let layers: Vec<Vec<Stroke>> = events
        .iter()
        .zip(apart)
        .map(|(e, a)| {
            let f = feasible(hand, e, *a);
            match (f.is_empty(), e.with, a) {
                (false, ..) => Ok(f),
                (true, Some(c), Some(apart_m)) if !feasible(hand, e, None).is_empty() => Err(PlanError::Span {
                    event: e.index,
                    string: e.string.number(),
                    with: c.string.number(),
                    apart_m: *apart_m,
                    widest_m: widest(hand),
                }),
                _ => Err(PlanError::NoFinger { event: e.index, string: e.string.number() }),
            }
        })
        .collect::<Result<_, _>>()?;
    if events.is_empty() {
        return Ok(Vec::new());
    }
    // best[i][k]: least cost of events 0..=i with event i on layers[i][k]; from[i][k]: argmin.
    let mut best: Vec<Vec<f64>> = vec![layers[0].iter().map(|s| reference_cost(&events[0], *s, w)).collect()];
    let mut from: Vec<Vec<usize>> = vec![vec![0; layers[0].len()]];
    for i in 1..events.len() {
        let jump = jump_cost(&events[i - 1], &events[i], w);
        let (mut b, mut fr) = (Vec::new(), Vec::new());
        for s in &layers[i] {
            let (arg, c) = layers[i - 1]
                .iter()
                .enumerate()
                .map(|(k, p)| (k, best[i - 1][k] + switch_cost(*p, *s, w)))
                .min_by(|a, b| a.1.total_cmp(&b.1))
                .expect("layers are non-empty");
            b.push(c + jump + reference_cost(&events[i], *s, w));
            fr.push(arg);
        }
        best.push(b);
        from.push(fr);
    }
    let last = events.len() - 1;
    let mut k = (0..layers[last].len()).min_by(|a, b| best[last][*a].total_cmp(&best[last][*b])).expect("non-empty");
    let mut out = vec![Stroke::one(Finger::Index); events.len()];
    for i in (0..events.len()).rev() {
        out[i] = layers[i][k];
        k = from[i][k];
    }
    Ok(out)
}

/// The widest span of two fingers of the hand, metres.
fn widest(hand: &HandModel) -> f64 {
    let fingers: Vec<Finger> = hand.fingers.keys().copied().collect();
    fingers.iter().flat_map(|a| fingers.iter().filter_map(|b| hand.span(*a, *b))).fold(0.0, f64::max)
}

#[cfg(test)]
mod tests {
    use super::*;
    use guqin_core::instrument::{Articulation, StringId};
    use guqin_core::protocol::Side;
    use guqin_core::rig::Rig;
    use guqin_core::rng::SeededRng;
    use guqin_core::score::ChordNote;

    /// Strings this far apart, centre to centre, at the pluck point of the default rig.
    const SPACING_M: f64 = 0.0137;

    fn apart(events: &[Event]) -> Vec<Option<f64>> {
        events
            .iter()
            .map(|e| e.with.map(|c| SPACING_M * f64::from(c.string.number().abs_diff(e.string.number()))))
            .collect()
    }

    fn brute(events: &[Event], hand: &HandModel, w: &PlannerWeights) -> f64 {
        let layers: Vec<Vec<Stroke>> = events.iter().zip(apart(events)).map(|(e, a)| feasible(hand, e, a)).collect();
        let mut best = f64::INFINITY;
        let mut idx = vec![0usize; events.len()];
        loop {
            let pick: Vec<Stroke> = idx.iter().zip(&layers).map(|(i, l)| l[*i]).collect();
            best = best.min(cost(events, &pick, w));
            let mut d = 0;
            loop {
                if d == idx.len() {
                    return best;
                }
                idx[d] += 1;
                if idx[d] < layers[d].len() {
                    break;
                }
                idx[d] = 0;
                d += 1;
            }
        }
    }

    fn string(rng: &mut SeededRng) -> StringId {
        StringId::new(1 + (rng.next_u64() % 7) as u8).unwrap()
    }

    #[test]
    fn dynamic_programming_matches_brute_force_on_random_phrases_with_chords() {
        let rig = Rig::default_rig().unwrap();
        let hand = rig.hand(Side::Right).unwrap();
        let mut rng = SeededRng::new(11);
        let mut chords = 0;
        for trial in 0..200 {
            let n = 1 + (rng.next_u64() % 7) as usize;
            let events: Vec<Event> = (0..n)
                .map(|i| {
                    let s = string(&mut rng);
                    // A third of the notes are chords within the hand's span.
                    let with = rng
                        .next_u64()
                        .is_multiple_of(3)
                        .then(|| string(&mut rng))
                        .filter(|w| *w != s && w.number().abs_diff(s.number()) <= 5)
                        .map(|w| ChordNote {
                            string: w,
                            finger: rng
                                .next_u64()
                                .is_multiple_of(2)
                                .then(|| Finger::ALL[(rng.next_u64() % 4) as usize]),
                            articulation: Articulation::Open,
                        });
                    chords += usize::from(with.is_some());
                    Event {
                        index: i + 1,
                        string: s,
                        ioi: 0.5,
                        finger: Finger::ALL[(rng.next_u64() % 4) as usize],
                        articulation: Articulation::Open,
                        with,
                        ornaments: Default::default(),
                    }
                })
                .collect();
            let w =
                PlannerWeights { w_r: rng.uniform() * 2.0, w_s: rng.uniform(), w_d: rng.uniform() * 0.3, lambda: 0.0 };
            let got = assign(&events, &apart(&events), hand, &w).unwrap();
            for ((e, s), a) in events.iter().zip(&got).zip(apart(&events)) {
                assert!(feasible(hand, e, a).contains(s));
                assert_eq!(s.with.is_some(), e.with.is_some(), "a chord takes two fingers, a note one");
            }
            let dp = cost(&events, &got, &w);
            let bf = brute(&events, hand, &w);
            assert!((dp - bf).abs() < 1e-9, "trial {trial}: dp {dp} vs brute force {bf}");
        }
        assert!(chords > 100, "{chords} chords");
    }

    #[test]
    fn a_chord_wider_than_any_two_fingers_is_refused_naming_the_event_and_the_spans() {
        let rig = Rig::default_rig().unwrap();
        let hand = rig.hand(Side::Right).unwrap();
        let w = rig.planner;
        let chord = |s: u8, with: u8| Event {
            index: 2,
            string: StringId::new(s).unwrap(),
            ioi: 1.0,
            finger: Finger::Middle,
            articulation: Articulation::Open,
            with: Some(ChordNote {
                string: StringId::new(with).unwrap(),
                finger: None,
                articulation: Articulation::Open,
            }),
            ornaments: Default::default(),
        };
        // The octave of zheng diao, strings 1 and 6, takes the thumb and the ring finger.
        let octave = [chord(1, 6)];
        let s = assign(&octave, &apart(&octave), hand, &w).unwrap();
        assert_eq!(s, [Stroke { finger: Finger::Ring, with: Some(Finger::Thumb) }]);
        let wide = [chord(1, 7)];
        let err = assign(&wide, &apart(&wide), hand, &w).unwrap_err();
        assert!(matches!(err, PlanError::Span { event: 2, string: 1, with: 7, .. }), "{err}");
        eprintln!("{err}");
    }
}
