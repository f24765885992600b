//! Notes reached by sliding, heard in the stream: the pitch of a ringing string that changes to
//! a new note without an onset, found where the score slides and reported when it arrived.
//! Pure.

use guqin_core::instrument::{Articulation, StringId, cents};
use guqin_core::ornament::Ornaments;
use guqin_core::protocol::{Schedule, ScheduledEvent};

use crate::contour::{self, Pitch};

/// A heard pitch this far from the one before the slide is a new note (a vibrato's sway
/// stays under it; the nearest hui apart on one string are a semitone).
pub const STEP_MIN_CENTS: f64 = 50.0;
/// A slide's note begins where the pitch first stays within this of where it is held, as a
/// heard note sounds the note it is judged against (`eval::NOTE_TOLERANCE_CENTS`): its last
/// cents are the least certain, merged in a ringing unison over the contour's window...
pub const ARRIVED_CENTS: f64 = 50.0;
/// ...for this long, s.
pub const STAYS_S: f64 = 0.02;
/// The pitch has left its note once this far from it (half the smallest step between hui).
const LEFT_CENTS: f64 = 25.0;
/// The pitch before a slide is read over this long before it starts, s, and the note it
/// reaches over this long after it should arrive.
const BEFORE_S: f64 = 0.08;
const AFTER_S: f64 = 0.12;
/// Nothing is read this close to the pluck (its attack) or to the hand letting go, s.
pub const CLEAR_S: f64 = contour::FOLLOW_WINDOW_S / 2.0 + 0.02;
/// Another note is taken to ring on for this long after its pluck (unless its string is plucked
/// again), s.
const RINGS_S: f64 = 4.0;

/// The contour a stopped note's ornaments mean.
#[derive(Debug, Clone, PartialEq)]
pub struct Meant {
    /// The note's pitch at its written place, Hz, and that place as a sounding fraction.
    pub f0: f64,
    pub at: f64,
    /// How long the left hand holds it, s after the pluck.
    pub held: f64,
    pub ornaments: Ornaments,
}

impl Meant {
    /// A stopped event's, with the left hand's contact known.
    pub fn of(e: &ScheduledEvent) -> Option<Meant> {
        let at = match e.articulation {
            Articulation::Stopped { .. } => e.articulation.left_fraction()?,
            _ => return None,
        };
        let held = e.contact.map(|c| c.off_s - e.t_k)?;
        Some(Meant { f0: e.expected_f0, at, held, ornaments: e.ornaments.clone() })
    }

    /// The pitch meant `t` s after the pluck, Hz.
    pub fn hz(&self, t: f64) -> f64 {
        self.f0 * self.at / self.ornaments.fraction(self.at, self.held, t)
    }

    /// The pitch slide `k` (from 0) slides to, Hz.
    pub fn target(&self, k: usize) -> f64 {
        self.f0 * self.at / self.ornaments.slides[k].to.fraction()
    }

    /// `others` (from, until, Hz, s after the pluck) as slide `k`'s arrival is read through
    /// them: a string ringing in unison with the note it reaches (one that `contour::masks`
    /// it) cannot be told from it once it arrives, so, as for a pluck of two pitch-alike
    /// strings, the one the score plays is heard there from where the slide starts, its glide
    /// heard leaving the note before it merges.
    fn through_unison(&self, others: &[(f64, f64, f64)], k: usize) -> Vec<(f64, f64, f64)> {
        let (starts, target) = (self.ornaments.slides[k].at, self.target(k));
        others.iter().map(|&(a, b, f)| (a, if contour::masks(f, target) { b.min(starts) } else { b }, f)).collect()
    }

    /// When slide `k`'s note should begin, s after the pluck: where the meant pitch first comes
    /// within `ARRIVED_CENTS` of it (as a heard arrival is found), to the millisecond.
    pub fn arrives(&self, k: usize) -> f64 {
        let s = &self.ornaments.slides[k];
        let steps = (s.dur * 1e3).ceil() as usize;
        (0..=steps)
            .map(|i| s.at + (i as f64 * 1e-3).min(s.dur))
            .find(|t| cents(self.hz(*t), self.target(k)).abs() <= ARRIVED_CENTS)
            .unwrap_or(s.reached())
    }
}

/// One slide of the score, as the listening hears for it.
#[derive(Debug, Clone, PartialEq)]
pub struct Glide {
    /// The pluck of the note that slides, s on the listening's time line.
    pub pluck: f64,
    pub string: StringId,
    pub meant: Meant,
    /// Which of its slides, from 0.
    pub slide: usize,
    /// The note is read until this long after the pluck (its next slide, the hand letting go,
    /// the string plucked again).
    pub until: f64,
    /// What else may ring meanwhile: from, until (s after the pluck) and Hz.
    pub others: Vec<(f64, f64, f64)>,
}

impl Glide {
    /// Every slide of `schedule`'s stopped notes, plucks on the time line of its first event,
    /// in `order`.
    pub fn of_schedule(schedule: &Schedule) -> Vec<Glide> {
        let t0 = schedule.events.first().map_or(0.0, |e| e.t_k);
        let mut out: Vec<Glide> = schedule
            .events
            .iter()
            .enumerate()
            .filter(|(_, e)| !e.ornaments.slides.is_empty())
            .filter_map(|(i, e)| Some((i, e, Meant::of(e)?)))
            .flat_map(|(i, e, meant)| {
                let end = sounds_until(schedule, i, &meant) - CLEAR_S;
                let others: Vec<(f64, f64, f64)> =
                    ringing(schedule, e, e.t_k + end).into_iter().map(|(a, b, f)| (a - e.t_k, b - e.t_k, f)).collect();
                let slides = meant.ornaments.slides.clone();
                (0..slides.len()).map(move |k| {
                    let next = slides.get(k + 1).map_or(end, |n| n.at.min(end));
                    let others = meant.through_unison(&others, k);
                    Glide {
                        pluck: e.t_k - t0,
                        string: e.string,
                        meant: meant.clone(),
                        slide: k,
                        until: next.min(slides[k].reached() + AFTER_S),
                        others,
                    }
                })
            })
            .collect();
        out.sort_by(|a, b| before(a.order(), b.order()));
        out
    }

    /// Where it comes among the slides listened for: by when its reading ends, then its pluck
    /// and which of the note's slides it is.
    pub fn order(&self) -> (f64, f64, usize) {
        (self.span().1, self.pluck, self.slide)
    }

    /// What is read of the note, s on the listening's time line: from before the slide starts
    /// to `until`.
    pub fn span(&self) -> (f64, f64) {
        let s = &self.meant.ornaments.slides[self.slide];
        (self.pluck + (s.at - BEFORE_S).max(CLEAR_S), self.pluck + self.until)
    }
}

/// How long event `i` of `schedule` (meaning `meant`) sounds, s after its pluck: until the
/// hand lets go or its string is plucked again.
pub fn sounds_until(schedule: &Schedule, i: usize, meant: &Meant) -> f64 {
    let e = &schedule.events[i];
    schedule.events[i + 1..]
        .iter()
        .filter(|n| n.notes().any(|(s, ..)| s == e.string))
        .map(|n| n.t_k - e.t_k)
        .fold(meant.held, f64::min)
}

/// How two `Glide::order`s compare.
pub fn before(a: (f64, f64, usize), b: (f64, f64, usize)) -> std::cmp::Ordering {
    a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)).then(a.2.cmp(&b.2))
}

/// A slide as heard: when it arrived, at what pitch, and the share of its frames after the
/// arrival in which the note was heard.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Arrival {
    pub t: f64,
    pub f0: f64,
    pub heard_share: f64,
}

/// `g` heard in `x` (mono at `rate` Hz, its first sample at `x_t0` on the listening's time
/// line): its arrival where the pitch changed to a new note and stayed, none where it never
/// changed (the hand did not move) or the note is not heard after it (it died, or was let go).
pub fn hear(g: &Glide, x: &[f32], rate: f64, x_t0: f64) -> Option<Arrival> {
    let (from, to) = g.span();
    let s = &g.meant.ornaments.slides[g.slide];
    let since_pluck = |t: f64| t - g.pluck;
    // `x`'s time line.
    let others: Vec<(f64, f64, f64)> =
        g.others.iter().map(|&(a, b, f)| (a + g.pluck - x_t0, b + g.pluck - x_t0, f)).collect();
    let heard: Vec<Pitch> = contour::follow(
        x,
        rate,
        g.pluck - x_t0,
        (from - x_t0, to - x_t0),
        |t| g.meant.hz(since_pluck(t + x_t0)),
        &others,
    )
    .into_iter()
    .map(|p| Pitch { t: p.t + x_t0, ..p })
    .collect();
    let starts = g.pluck + s.at;
    let reached = g.pluck + s.reached();
    let mut before: Vec<f64> = heard.iter().filter(|p| p.t < starts).map(|p| p.f0_hz).collect();
    let mut after: Vec<f64> = heard.iter().filter(|p| p.t >= reached).map(|p| p.f0_hz).collect();
    let frames_after = ((to - reached) / contour::HOP_S).floor() as usize + 1;
    let held = median(&mut after)?;
    let was = median(&mut before).unwrap_or_else(|| g.meant.hz(s.at));
    if cents(held, was).abs() < STEP_MIN_CENTS {
        return None;
    }
    let moving: Vec<(f64, f64)> = heard.iter().filter(|p| p.t >= starts).map(|p| (p.t, p.f0_hz)).collect();
    let t = arrival(&moving, |f| cents(f, held).abs() <= ARRIVED_CENTS)?;
    // The pitch is heard leaving its note on the way (what a string still ringing at the note
    // slid to does not show).
    if !moving.iter().any(|&(at, f)| at < t && cents(f, was).abs() >= LEFT_CENTS) {
        return None;
    }
    Some(Arrival { t, f0: held, heard_share: (after.len() as f64 / frames_after as f64).min(1.0) })
}

/// The first of `frames` (time, Hz) from which the pitch stays `close` for `STAYS_S`.
pub fn arrival(frames: &[(f64, f64)], close: impl Fn(f64) -> bool) -> Option<f64> {
    (0..frames.len())
        .find(|&k| {
            let stay = frames[k..].iter().take_while(|p| p.0 - frames[k].0 <= STAYS_S);
            frames.len() - k > 1 && stay.clone().count() > 1 && stay.into_iter().all(|p| close(p.1))
        })
        .map(|k| frames[k].0)
}

/// What else may ring while `e` sounds until `end`: (from, until, Hz) of the other strings'
/// notes, each at its pitch until its first slide, at each slide's note from where it starts,
/// and open from where the left hand lets go, until its string is plucked again.
pub fn ringing(schedule: &Schedule, e: &ScheduledEvent, end: f64) -> Vec<(f64, f64, f64)> {
    let mut out = Vec::new();
    for o in schedule.events.iter().filter(|o| o.t_k < end && o.t_k > e.t_k - RINGS_S) {
        for (string, _, f) in o.notes().filter(|(s, ..)| *s != e.string) {
            let replaced = schedule
                .events
                .iter()
                .filter(|p| p.t_k > o.t_k && p.notes().any(|(s, ..)| s == string))
                .map(|p| p.t_k)
                .fold(f64::INFINITY, f64::min);
            let mut ring = |from: f64, until: f64, hz: f64| {
                if from < until.min(replaced) {
                    out.push((from, until.min(replaced), hz));
                }
            };
            let Some(meant) = Meant::of(o).filter(|_| o.string == string) else {
                ring(o.t_k, f64::INFINITY, f);
                continue;
            };
            let off = o.t_k + meant.held;
            let mut from = (o.t_k, f);
            for (k, s) in o.ornaments.slides.iter().enumerate() {
                ring(from.0, o.t_k + s.reached(), from.1);
                from = (o.t_k + s.at, meant.target(k));
            }
            ring(from.0, off, from.1);
            ring(off, f64::INFINITY, f * meant.at);
        }
    }
    out
}

/// The middle value of `v` (the upper of the two middle ones), `None` for none.
pub fn median(v: &mut [f64]) -> Option<f64> {
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synthetic::{RATE, sliding_note as schedule, string as synth};
    use guqin_core::instrument::Articulation;

    #[test]
    fn a_slide_heard_late_is_heard_arriving_late_at_its_note() {
        let s = schedule();
        let g = &Glide::of_schedule(&s)[0];
        assert_eq!(g.pluck, 0.0, "on the time line of the first event");
        // 25 ms behind the score; the stream's first sample is 0.5 s before the pluck.
        let x = synth(|t| g.meant.hz(t - 0.5 - 0.025));
        let a = hear(g, &x, RATE, -0.5).expect("heard");
        let meant_at = g.meant.arrives(0);
        assert!(meant_at > 0.55 && meant_at < 0.65, "within 50 cents before the glide's end: {meant_at}");
        let late_ms = (a.t - meant_at) * 1e3;
        assert!((late_ms - 25.0).abs() <= 5.0, "{late_ms} ms late");
        assert!(cents(a.f0, g.meant.target(0)).abs() < 2.0, "{a:?}");
        assert!(a.heard_share > 0.9, "{a:?}");
    }

    #[test]
    fn a_slide_into_unison_with_a_string_still_ringing_is_heard_arriving() {
        // Another string, plucked 0.4 s before, rings `ringing_cents` off the note slid to; the
        // sliding string is 20 cents sharp throughout and 15 ms behind the score.
        for ringing_cents in [-12.0, 0.0, 12.0] {
            let mut s = schedule();
            let target = Meant::of(&s.events[0]).unwrap().target(0) * 2f64.powf(20.0 / 1200.0);
            let rings = target * 2f64.powf(ringing_cents / 1200.0);
            let mut other = guqin_core::protocol::fixtures::event(1, 7, Articulation::Open, 0.1);
            other.expected_f0 = rings;
            s.events.insert(0, other);
            s.events[1].index = 2;
            let g = Glide::of_schedule(&s).remove(0);
            assert_eq!(g.pluck, 0.4);
            let sharp = 2f64.powf(20.0 / 1200.0);
            let mut x = synth(|t| g.meant.hz(t - 0.5 - 0.015) * sharp);
            let x_other = synth(|_| rings);
            // The other string plucked at 0.1 s: `synth` starts at 0.5 s.
            let lead = (0.4 * RATE) as usize;
            for (i, v) in x.iter_mut().enumerate() {
                *v += x_other.get(i + lead).copied().unwrap_or(0.0);
            }
            let a = hear(&g, &x, RATE, -0.1).expect("heard");
            let late_ms = (a.t - g.pluck - g.meant.arrives(0)) * 1e3;
            eprintln!("ringing {ringing_cents:+} c: arrived {late_ms:.1} ms late at {:+.1} c", cents(a.f0, target));
            assert!((late_ms - 15.0).abs() <= 10.0, "ringing {ringing_cents:+} c: {late_ms} ms late");
        }
    }

    #[test]
    fn a_note_whose_finger_never_moves_has_no_slide() {
        let s = schedule();
        let g = &Glide::of_schedule(&s)[0];
        let stays = g.meant.f0;
        assert_eq!(hear(g, &synth(|_| stays), RATE, -0.5), None);
    }

    #[test]
    fn a_note_let_go_before_its_slide_has_none() {
        let s = schedule();
        let g = &Glide::of_schedule(&s)[0];
        let x: Vec<f32> = synth(|t| g.meant.hz(t - 0.5))
            .into_iter()
            .enumerate()
            .map(|(i, v)| if i < 48_000 { v } else { 0.0 })
            .collect();
        assert_eq!(hear(g, &x, RATE, -0.5), None);
    }
}
