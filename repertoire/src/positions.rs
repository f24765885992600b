//! Where a pitch can be played (every string, mode and position that sounds it in a tuning) and
//! the phrase's choice among them: the sequence of lowest cost, by dynamic programming.
//!
//! The cost of a sequence is the sum over its events of a cost of each choice and a cost of
//! each step from one event's choice to the next (first order: the steps are between
//! neighbours, so the dynamic program over the candidates is exact):
//! - each choice: open strings and (marked) harmonics cost nothing, a stopped note
//!   `STOPPED`, more the nearer the yueshan it lies (`NEAR_YUESHAN` per unit of fraction short
//!   of hui 5: the region where the left arm works beside the right hand's pluck point);
//! - each step: the right hand's string change (`RIGHT_STRING` per string), the left hand's
//!   travel along the string (`LEFT_ALONG` per unit of fraction) and across strings
//!   (`LEFT_ACROSS` per string) between two notes it stops or touches, and, where that travel
//!   at `LEFT_SPEED` needs more than the inter-onset interval gives, `LATE` per second short;
//! - a chord's two notes are one choice, on two strings at most `CHORD_SPAN` apart.

use guqin_core::instrument::{
    Articulation, HUI_COUNT, HuiPosition, StringId, Tuning, cents, harmonic_partial, hui_fraction,
};

/// How far a harmonic's partial (just intonation) may lie from an equal-tempered written pitch:
/// the fifth partial's major third is 13.7 cents flat of it.
pub const HARMONIC_TOLERANCE_CENTS: f64 = 15.0;
/// How close a stopped position's pitch is to the written one: positions are written with as
/// many decimals as this needs.
pub const STOPPED_TOLERANCE_CENTS: f64 = 0.5;
/// The stopped region: from hui 1 to a quarter tone short of the open pitch (hui ~13.8).
const STOPPED_MIN_FRACTION: f64 = 0.125;
const STOPPED_MAX_FRACTION: f64 = 0.972;

pub const STOPPED: f64 = 1.0;
pub const NEAR_YUESHAN: f64 = 12.0;
pub const RIGHT_STRING: f64 = 0.25;
pub const LEFT_ALONG: f64 = 6.0;
pub const LEFT_ACROSS: f64 = 0.3;
/// Fraction of the sounding length per second the left hand travels along the strings.
pub const LEFT_SPEED: f64 = 0.8;
pub const LATE: f64 = 40.0;
/// Strings a two-finger stroke spans at most (1 and 6: the octave chord of zheng diao).
pub const CHORD_SPAN: u8 = 5;

/// One way to sound a pitch.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Candidate {
    pub string: StringId,
    pub articulation: Articulation,
}

impl Candidate {
    fn left(&self) -> Option<f64> {
        self.articulation.left_fraction()
    }
    fn cost(&self) -> f64 {
        match self.articulation {
            Articulation::Stopped { hui } => {
                STOPPED + NEAR_YUESHAN * (hui_fraction(5).expect("hui 5") - hui.fraction()).max(0.0)
            }
            _ => 0.0,
        }
    }
}

/// Which kinds of position a note may take.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Sound {
    /// A harmonic, at a node whose partial is the pitch.
    Harmonic,
    /// Open or stopped.
    Plain,
}

/// Every candidate that sounds `hz` on the instrument in `tuning`.
pub fn candidates(hz: f64, tuning: &Tuning, sound: Sound) -> Vec<Candidate> {
    let mut out = Vec::new();
    for string in StringId::all() {
        let f0 = tuning.open(string);
        match sound {
            Sound::Harmonic => {
                for hui in 1..=HUI_COUNT as u8 {
                    let partial = f64::from(harmonic_partial(hui).expect("hui in range"));
                    if cents(f0 * partial, hz).abs() <= HARMONIC_TOLERANCE_CENTS {
                        out.push(Candidate { string, articulation: Articulation::Harmonic { hui } });
                    }
                }
            }
            Sound::Plain => {
                if cents(hz, f0).abs() <= STOPPED_TOLERANCE_CENTS {
                    out.push(Candidate { string, articulation: Articulation::Open });
                } else if let Some(hui) = stopped_at(f0 / hz, f0, hz) {
                    out.push(Candidate { string, articulation: Articulation::Stopped { hui } });
                }
            }
        }
    }
    out
}

/// The hui.fen position of fraction `x`, written with the fewest decimals that keep its pitch
/// within `STOPPED_TOLERANCE_CENTS` of `hz`.
fn stopped_at(x: f64, f0: f64, hz: f64) -> Option<HuiPosition> {
    if !(STOPPED_MIN_FRACTION..=STOPPED_MAX_FRACTION).contains(&x) {
        return None;
    }
    let k = (1..=HUI_COUNT as u8).rev().find(|k| hui_fraction(*k).is_ok_and(|f| f <= x))?;
    let lo = hui_fraction(k).ok()?;
    let hi = hui_fraction(k + 1).unwrap_or(1.0);
    let exact = f64::from(k) + (x - lo) / (hi - lo);
    (1..=4).find_map(|decimals| {
        let scale = 10f64.powi(decimals);
        let hui = HuiPosition::new((exact * scale).round() / scale).ok()?;
        (cents(f0 / hui.fraction(), hz).abs() <= STOPPED_TOLERANCE_CENTS).then_some(hui)
    })
}

/// One event's choice: a candidate, and the chord's second one.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Choice {
    pub note: Candidate,
    pub with: Option<Candidate>,
}

impl Choice {
    /// Where the left hand is for this choice (string, fraction).
    fn left(&self) -> Option<(u8, f64)> {
        [Some(self.note), self.with].into_iter().flatten().find_map(|c| c.left().map(|x| (c.string.number(), x)))
    }
    fn cost(&self) -> f64 {
        self.note.cost() + self.with.map_or(0.0, |w| w.cost())
    }
}

/// What the inference is given for one event: the candidates of its note (and of the chord's
/// second note), and the time to the next event in seconds.
#[derive(Debug, Clone, PartialEq)]
pub struct Slot {
    pub note: Vec<Candidate>,
    pub with: Option<Vec<Candidate>>,
    pub ioi: f64,
}

impl Slot {
    /// The choices of this event: each candidate, or each playable pair of a chord (two strings
    /// within the hand's span, at most one under the left hand).
    pub fn choices(&self) -> Vec<Choice> {
        match &self.with {
            None => self.note.iter().map(|&note| Choice { note, with: None }).collect(),
            Some(with) => self
                .note
                .iter()
                .flat_map(|&note| with.iter().map(move |&w| Choice { note, with: Some(w) }))
                .filter(|c| {
                    let w = c.with.expect("a chord");
                    w.string != c.note.string
                        && w.string.number().abs_diff(c.note.string.number()) <= CHORD_SPAN
                        && !(c.note.left().is_some() && w.left().is_some())
                })
                .collect(),
        }
    }
}

/// The cost of going from choice `a`, held for `ioi` seconds, to choice `b`.
pub fn step_cost(a: &Choice, ioi: f64, b: &Choice) -> f64 {
    let right = RIGHT_STRING * f64::from(a.note.string.number().abs_diff(b.note.string.number()));
    let left = match (a.left(), b.left()) {
        (Some((sa, xa)), Some((sb, xb))) => {
            let travel = (xa - xb).abs();
            let late = (travel / LEFT_SPEED - ioi).max(0.0);
            LEFT_ALONG * travel + LEFT_ACROSS * f64::from(sa.abs_diff(sb)) + LATE * late
        }
        _ => 0.0,
    };
    right + left
}

/// The total cost of a sequence of choices over `slots`.
pub fn sequence_cost(slots: &[Slot], choices: &[Choice]) -> f64 {
    let unary: f64 = choices.iter().map(Choice::cost).sum();
    let steps: f64 = choices.windows(2).zip(slots).map(|(w, s)| step_cost(&w[0], s.ioi, &w[1])).sum();
    unary + steps
}

/// The index of the first slot with no choice, if any.
pub fn unplayable(slots: &[Slot]) -> Option<usize> {
    slots.iter().position(|s| s.choices().is_empty())
}

/// The sequence of lowest cost (the first found among equals), or `None` if there are no events
/// or one has no choice. Linear in the number of events, quadratic in the choices of an event.
pub fn infer(slots: &[Slot]) -> Option<Vec<Choice>> {
    let choices: Vec<Vec<Choice>> = slots.iter().map(Slot::choices).collect();
    if choices.is_empty() || choices.iter().any(Vec::is_empty) {
        return None;
    }
    // best[i][j]: the lowest cost of events 0..=i ending in choice j; from[i][j] its predecessor.
    let mut best: Vec<f64> = choices[0].iter().map(Choice::cost).collect();
    let mut from: Vec<Vec<usize>> = Vec::with_capacity(slots.len());
    for i in 1..slots.len() {
        let (prev, here) = (&choices[i - 1], &choices[i]);
        let mut next = Vec::with_capacity(here.len());
        let mut back = Vec::with_capacity(here.len());
        for b in here {
            let (k, c) = prev
                .iter()
                .enumerate()
                .map(|(k, a)| (k, best[k] + step_cost(a, slots[i - 1].ioi, b)))
                .fold((0, f64::INFINITY), |acc, x| if x.1 < acc.1 { x } else { acc });
            next.push(c + b.cost());
            back.push(k);
        }
        best = next;
        from.push(back);
    }
    let mut j = (0..best.len()).fold(0, |acc, j| if best[j] < best[acc] { j } else { acc });
    let mut path = vec![choices[slots.len() - 1][j]];
    for i in (1..slots.len()).rev() {
        j = from[i - 1][j];
        path.push(choices[i - 1][j]);
    }
    path.reverse();
    Some(path)
}

#[cfg(test)]
mod tests {
    use super::*;
    use guqin_core::rng::SeededRng;

    fn midi_hz(m: f64) -> f64 {
        440.0 * 2f64.powf((m - 69.0) / 12.0)
    }

    #[test]
    fn a_pitch_has_its_open_stopped_and_harmonic_positions() {
        let t = Tuning::zheng_diao();
        // A2 (110 Hz): open string 5, stopped on strings 1-4.
        let c = candidates(110.0, &t, Sound::Plain);
        assert_eq!(c.iter().filter(|c| c.articulation == Articulation::Open).count(), 1);
        assert_eq!(c.len(), 5, "{c:?}");
        for cand in &c {
            assert!(cents(t.pitch(cand.string, cand.articulation), 110.0).abs() <= STOPPED_TOLERANCE_CENTS);
        }
        // G3 on string 1 (C2) is an equal-tempered twelfth up, 2 cents short of the just one at
        // hui 5 (1/3): a little past hui 5, towards hui 6, written to 0.5 cent.
        let g3 = candidates(midi_hz(55.0), &t, Sound::Plain);
        let on_1 = g3.iter().find(|c| c.string.number() == 1).unwrap();
        assert_eq!(on_1.articulation, Articulation::Stopped { hui: HuiPosition::new(5.006).unwrap() });
        // The octave harmonic of every string at hui 7; C3 also at hui 4 and 10 of no string (C1).
        let h = candidates(t.open(StringId::new(3).unwrap()) * 2.0, &t, Sound::Harmonic);
        assert!(h.contains(&Candidate {
            string: StringId::new(3).unwrap(),
            articulation: Articulation::Harmonic { hui: 7 }
        }));
        // The semitone above an open string lies past hui 13, with enough decimals for 0.5 cent.
        let semitone = candidates(t.open(StringId::new(1).unwrap()) * 2f64.powf(1.0 / 12.0), &t, Sound::Plain);
        let Articulation::Stopped { hui } = semitone[0].articulation else { panic!("{semitone:?}") };
        assert!(hui.value() > 13.5 && hui.value() < 13.6, "{hui:?}");
        assert!(candidates(20.0, &t, Sound::Plain).is_empty(), "below every open string");
    }

    fn brute_force(slots: &[Slot]) -> f64 {
        let choices: Vec<Vec<Choice>> = slots.iter().map(Slot::choices).collect();
        let mut best = f64::INFINITY;
        let mut idx = vec![0usize; slots.len()];
        loop {
            let seq: Vec<Choice> = idx.iter().zip(&choices).map(|(&i, c)| c[i]).collect();
            best = best.min(sequence_cost(slots, &seq));
            let mut k = 0;
            loop {
                if k == idx.len() {
                    return best;
                }
                idx[k] += 1;
                if idx[k] < choices[k].len() {
                    break;
                }
                idx[k] = 0;
                k += 1;
            }
        }
    }

    #[test]
    fn the_dynamic_program_equals_brute_force_on_200_random_short_phrases() {
        let t = Tuning::zheng_diao();
        let mut rng = SeededRng::new(21);
        let mut tested = 0;
        while tested < 200 {
            let n = 2 + (rng.next_u64() % 4) as usize;
            let slots: Vec<Slot> = (0..n)
                .map(|_| {
                    let hz = |rng: &mut SeededRng| midi_hz(36.0 + (rng.next_u64() % 30) as f64);
                    let sound = if rng.next_u64().is_multiple_of(5) { Sound::Harmonic } else { Sound::Plain };
                    let note = candidates(hz(&mut rng), &t, sound);
                    let with = rng.next_u64().is_multiple_of(6).then(|| candidates(hz(&mut rng), &t, Sound::Plain));
                    let ioi = [0.125, 0.25, 0.5, 1.0][(rng.next_u64() % 4) as usize];
                    Slot { note, with, ioi }
                })
                .collect();
            if unplayable(&slots).is_some() || slots.iter().map(|s| s.choices().len()).product::<usize>() > 200_000 {
                continue;
            }
            let path = infer(&slots).unwrap();
            let (dp, bf) = (sequence_cost(&slots, &path), brute_force(&slots));
            assert!((dp - bf).abs() < 1e-9, "phrase {tested}: dp {dp} vs brute force {bf}");
            tested += 1;
        }
    }

    #[test]
    fn a_run_stays_on_strings_near_each_other_and_prefers_open_strings() {
        let t = Tuning::zheng_diao();
        // C3 D3 (open strings 6 and 7), then E3 (stopped), at a quarter second each.
        let slots: Vec<Slot> = [48.0, 50.0, 52.0]
            .map(|m| Slot { note: candidates(midi_hz(m), &t, Sound::Plain), with: None, ioi: 0.25 })
            .to_vec();
        let path = infer(&slots).unwrap();
        assert_eq!(path[0].note.articulation, Articulation::Open);
        assert_eq!(path[1].note.articulation, Articulation::Open);
        let Articulation::Stopped { hui } = path[2].note.articulation else { panic!("{path:?}") };
        assert!(path[2].note.string.number() >= 6, "E3 near the hand's strings: {path:?}");
        assert!(hui.fraction() > hui_fraction(5).unwrap(), "away from the yueshan: {hui:?}");
    }

    #[test]
    fn a_chord_takes_two_strings_within_the_span_with_one_left_hand_note() {
        let t = Tuning::zheng_diao();
        // C2 + C3: strings 1 and 6 open (cuo in zheng diao).
        let slot = Slot {
            note: candidates(midi_hz(48.0), &t, Sound::Plain),
            with: Some(candidates(midi_hz(36.0), &t, Sound::Plain)),
            ioi: 1.0,
        };
        let path = infer(std::slice::from_ref(&slot)).unwrap();
        let c = path[0];
        assert_eq!((c.note.string.number(), c.with.unwrap().string.number()), (6, 1));
        assert!(slot.choices().iter().all(|c| c.note.string != c.with.unwrap().string));
        // Two notes that only one string can sound have no choice.
        let low = Slot {
            note: candidates(midi_hz(36.0), &t, Sound::Plain),
            with: Some(candidates(midi_hz(37.0), &t, Sound::Plain)),
            ioi: 1.0,
        };
        assert!(low.choices().is_empty());
    }
}
