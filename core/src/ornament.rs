//! The left hand's voice on a stopped note after (or into) its pluck: an approach from below or
//! above (chuo, zhu), vibrato (yin, nao) and slides to new positions that sound new notes
//! without a pluck (shang, xia), as the stopping finger's position along the string over time.
//! Pure: the planner moves the fingertip along it, the twin sounds it, the analysis and the
//! evaluation compare what was heard with the pitch contour it gives.

use serde::{Deserialize, Serialize};

use crate::instrument::HuiPosition;

/// A slide into the note at its pluck.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Approach {
    pub kind: ApproachKind,
    /// How far from the note it starts, cents (positive).
    pub cents: f64,
    /// How long it takes to reach the note from the pluck, s.
    pub dur: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ApproachKind {
    /// 绰: from below.
    Chuo,
    /// 注: from above.
    Zhu,
}

impl ApproachKind {
    /// A whole tone, reached in 0.15 s.
    pub fn default(self) -> Approach {
        Approach { kind: self, cents: 200.0, dur: 0.15 }
    }
}

/// The name the score format writes (`approach = "chuo"`).
impl std::fmt::Display for ApproachKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            ApproachKind::Chuo => "chuo",
            ApproachKind::Zhu => "zhu",
        })
    }
}

/// The stopping finger swaying about its position.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Vibrato {
    pub kind: VibratoKind,
    /// Peak-to-peak width of the pitch's swing, cents.
    pub width: f64,
    /// Cycles a second.
    pub rate: f64,
    /// When it starts, s after the pluck. It sways in whole cycles until the note's first slide
    /// or its end, so the finger comes back to the note's position.
    pub start: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum VibratoKind {
    /// 吟: small and even.
    Yin,
    /// 猱: wider and heavier.
    Nao,
}

impl VibratoKind {
    /// Yin 30 cents wide at 5 Hz, nao 80 cents at 3 Hz, both from 0.15 s after the pluck.
    pub fn default(self) -> Vibrato {
        match self {
            VibratoKind::Yin => Vibrato { kind: self, width: 30.0, rate: 5.0, start: 0.15 },
            VibratoKind::Nao => Vibrato { kind: self, width: 80.0, rate: 3.0, start: 0.15 },
        }
    }
}

/// The name the score format writes (`vibrato = "yin"`).
impl std::fmt::Display for VibratoKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            VibratoKind::Yin => "yin",
            VibratoKind::Nao => "nao",
        })
    }
}

/// A slide after the pluck to a new position, sounding its note without a new pluck
/// (上 shang up in pitch, towards the yueshan; 下 xia down).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Slide {
    pub to: HuiPosition,
    /// When it starts, s after the pluck.
    pub at: f64,
    /// How long it takes, s.
    pub dur: f64,
}

impl Slide {
    /// When the new note is reached, s after the pluck.
    pub fn reached(&self) -> f64 {
        self.at + self.dur
    }
}

/// Everything the left hand does with one stopped note besides holding it.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Ornaments {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub approach: Option<Approach>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub vibrato: Option<Vibrato>,
    /// In time order, none overlapping another.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub slides: Vec<Slide>,
}

/// Why a note's ornaments cannot be played as written.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum OrnamentError {
    #[error("{0} must be a positive number, got {1}")]
    NotPositive(&'static str, f64),
    #[error("{what} at {t:.3} s is past the note's end ({ioi:.3} s after its pluck)")]
    PastTheNote { what: &'static str, t: f64, ioi: f64 },
    #[error("a slide at {at:.3} s starts before the one before it ends ({end:.3} s)")]
    Overlap { at: f64, end: f64 },
    #[error("a slide at {at:.3} s starts before the approach ends ({end:.3} s)")]
    DuringApproach { at: f64, end: f64 },
    #[error("the slide at {at:.3} s goes nowhere: it is at hui {to} already")]
    Nowhere { at: f64, to: f64 },
    #[error("the {kind} starts {cents} cents from the note, past the longyin")]
    PastTheLongyin { kind: &'static str, cents: f64 },
    #[error("the vibrato starts at {start:.3} s, before the approach ends ({end:.3} s)")]
    VibratoDuringApproach { start: f64, end: f64 },
}

/// Smooth 0 -> 1 with zero velocity and acceleration at both ends (the minimum-jerk profile).
fn ease(s: f64) -> f64 {
    let s = s.clamp(0.0, 1.0);
    s * s * s * (10.0 + s * (-15.0 + 6.0 * s))
}

impl Ornaments {
    pub fn is_empty(&self) -> bool {
        self.approach.is_none() && self.vibrato.is_none() && self.slides.is_empty()
    }

    /// The ornaments of a performance `kappa` times as slow as the score: every time scaled,
    /// the vibrato's rate with them; widths and positions unchanged.
    pub fn scaled(&self, kappa: f64) -> Ornaments {
        Ornaments {
            approach: self.approach.map(|a| Approach { dur: a.dur * kappa, ..a }),
            vibrato: self.vibrato.map(|v| Vibrato { rate: v.rate / kappa, start: v.start * kappa, ..v }),
            slides: self.slides.iter().map(|s| Slide { at: s.at * kappa, dur: s.dur * kappa, ..*s }).collect(),
        }
    }

    /// When the left hand's last move along the string ends, s after the pluck (0 if none).
    pub fn moves_until(&self, held: f64) -> f64 {
        let approach = self.approach.map_or(0.0, |a| a.dur);
        let slides = self.slides.last().map_or(0.0, Slide::reached);
        let vibrato = self.vibrato_window(held).map_or(0.0, |w| w.1);
        approach.max(slides).max(vibrato)
    }

    /// Checks the ornaments of a note stopped at sounding fraction `at` that lasts `ioi` s.
    pub fn check(&self, at: f64, ioi: f64) -> Result<(), OrnamentError> {
        let positive =
            |name, v: f64| if v.is_finite() && v > 0.0 { Ok(()) } else { Err(OrnamentError::NotPositive(name, v)) };
        let within = |what, t: f64| {
            if t.is_finite() && t >= 0.0 && t <= ioi + 1e-9 {
                Ok(())
            } else {
                Err(OrnamentError::PastTheNote { what, t, ioi })
            }
        };
        let mut free = 0.0;
        if let Some(a) = &self.approach {
            positive("the approach's cents", a.cents)?;
            positive("the approach's dur", a.dur)?;
            within("the approach's end", a.dur)?;
            if a.kind == ApproachKind::Chuo && at * cents_to_length(a.cents) >= 1.0 {
                return Err(OrnamentError::PastTheLongyin { kind: "chuo", cents: a.cents });
            }
            free = a.dur;
        }
        if let Some(v) = &self.vibrato {
            positive("the vibrato's width", v.width)?;
            positive("the vibrato's rate", v.rate)?;
            within("the vibrato's start", v.start)?;
            if v.start < free - 1e-9 {
                return Err(OrnamentError::VibratoDuringApproach { start: v.start, end: free });
            }
        }
        let mut from = at;
        let mut end = free;
        for s in &self.slides {
            positive("a slide's dur", s.dur)?;
            within("a slide's end", s.reached())?;
            if s.at < end - 1e-9 {
                return Err(if self.slides.first() == Some(s) && self.approach.is_some() {
                    OrnamentError::DuringApproach { at: s.at, end }
                } else {
                    OrnamentError::Overlap { at: s.at, end }
                });
            }
            if (s.to.fraction() - from).abs() < 1e-9 {
                return Err(OrnamentError::Nowhere { at: s.at, to: s.to.value() });
            }
            from = s.to.fraction();
            end = s.reached();
        }
        Ok(())
    }

    /// The sounding fraction under the stopping finger `t` s after the pluck, for a note stopped
    /// at `at` that lasts `ioi` s (before the pluck: where the approach starts).
    pub fn fraction(&self, at: f64, ioi: f64, t: f64) -> f64 {
        let mut x = at;
        if let Some(a) = &self.approach {
            let from = self.approach_start(at).unwrap_or(at);
            if t < a.dur {
                return from + (at - from) * ease(t / a.dur);
            }
        }
        for s in &self.slides {
            if t < s.at {
                break;
            }
            let to = s.to.fraction();
            if t < s.reached() {
                return x + (to - x) * ease((t - s.at) / s.dur);
            }
            x = to;
        }
        match self.vibrato_span(ioi, t) {
            // The pitch sways by a sine of the width (the length by its inverse), eased in over
            // its first cycle and out over its last, so the finger starts and stops at rest.
            Some((v, phase, cycles)) => {
                let ramp = cycles.min(3.0) / 3.0;
                let envelope = ease(phase / ramp) * ease((cycles - phase) / ramp);
                let swing = v.width / 2.0 * envelope * (2.0 * std::f64::consts::PI * phase).sin();
                x * cents_to_length(-swing)
            }
            None => x,
        }
    }

    /// Where the finger ends, for a note stopped at `at`: the last slide's place, or its own.
    pub fn end_fraction(&self, at: f64) -> f64 {
        self.slides.last().map_or(at, |s| s.to.fraction())
    }

    /// Where the approach starts, as a sounding fraction.
    pub fn approach_start(&self, at: f64) -> Option<f64> {
        self.approach.map(|a| match a.kind {
            ApproachKind::Chuo => at * cents_to_length(a.cents),
            ApproachKind::Zhu => at / cents_to_length(a.cents),
        })
    }

    /// The vibrato swaying at `t`, its phase in cycles and its cycles; `None` outside them.
    fn vibrato_span(&self, ioi: f64, t: f64) -> Option<(Vibrato, f64, f64)> {
        let (v, (start, end)) = (self.vibrato?, self.vibrato_window(ioi)?);
        (t >= start && t < end).then_some((v, (t - start) * v.rate, (end - start) * v.rate))
    }

    /// When the vibrato must have stopped: at the first slide, or at `note_end`.
    fn vibrato_end(&self, note_end: f64) -> f64 {
        self.slides.iter().map(|s| s.at).filter(|a| self.vibrato.is_some_and(|v| *a > v.start)).fold(note_end, f64::min)
    }

    /// The whole cycles of vibrato in a note of `ioi` s: (start, end) s after the pluck.
    pub fn vibrato_window(&self, ioi: f64) -> Option<(f64, f64)> {
        let v = self.vibrato?;
        // Whole cycles, a hair's breadth under a whole number counted whole: the same window
        // whichever way the note's length was summed.
        let cycles = ((self.vibrato_end(ioi) - v.start) * v.rate + 1e-6).floor();
        (cycles >= 1.0).then(|| (v.start, v.start + cycles / v.rate))
    }
}

/// The factor on the sounding length that lowers the pitch by `cents`.
pub fn cents_to_length(cents: f64) -> f64 {
    2f64.powf(cents / 1200.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hui(x: f64) -> HuiPosition {
        HuiPosition::new(x).unwrap()
    }

    const IOI: f64 = 1.2;

    fn cents_at(o: &Ornaments, at: f64, t: f64) -> f64 {
        1200.0 * (at / o.fraction(at, IOI, t)).log2()
    }

    #[test]
    fn a_slide_glides_smoothly_from_its_note_to_the_next_and_holds_there() {
        let at = hui(10.0).fraction();
        let o = Ornaments { slides: vec![Slide { to: hui(9.0), at: 0.4, dur: 0.2 }], ..Ornaments::default() };
        assert_eq!(o.check(at, 1.0), Ok(()));
        assert_eq!(o.fraction(at, IOI, 0.39), at);
        assert!((o.fraction(at, IOI, 0.5) - (at + hui(9.0).fraction()) / 2.0).abs() < 1e-12, "halfway at half time");
        assert!((o.fraction(at, IOI, 0.6) - hui(9.0).fraction()).abs() < 1e-12);
        assert_eq!(o.fraction(at, IOI, 0.9), hui(9.0).fraction());
        // 3/4 to 2/3 of the length: a whole tone (204 cents) up.
        assert!((cents_at(&o, at, 0.9) - 203.9).abs() < 0.1);
    }

    #[test]
    fn chuo_rises_into_the_note_and_zhu_falls_into_it() {
        let at = hui(9.0).fraction();
        let chuo = Ornaments { approach: Some(ApproachKind::Chuo.default()), ..Ornaments::default() };
        let zhu = Ornaments { approach: Some(ApproachKind::Zhu.default()), ..Ornaments::default() };
        assert!((cents_at(&chuo, at, 0.0) + 200.0).abs() < 1e-9 && (cents_at(&zhu, at, 0.0) - 200.0).abs() < 1e-9);
        for t in [0.15, 0.5] {
            assert!(cents_at(&chuo, at, t).abs() < 1e-9 && cents_at(&zhu, at, t).abs() < 1e-9);
        }
    }

    #[test]
    fn vibrato_sways_its_width_at_its_rate_in_whole_cycles() {
        let at = hui(7.9).fraction();
        let o = Ornaments { vibrato: Some(VibratoKind::Nao.default()), ..Ornaments::default() };
        // 0.15 s + whole cycles of 1/3 s in a note of 1.2 s: three cycles, to 1.15 s.
        assert_eq!(o.vibrato_window(1.2), Some((0.15, 0.15 + 3.0 / 3.0)));
        // Eased in over the first cycle and out over the last: the middle one swings the width.
        let peak = 0.15 + 1.25 / 3.0;
        assert!((cents_at(&o, at, peak) - 40.0).abs() < 1e-9, "{}", cents_at(&o, at, peak));
        assert!((cents_at(&o, at, peak + 0.5 / 3.0) + 40.0).abs() < 1e-9);
        assert!(cents_at(&o, at, 0.15 + 0.25 / 3.0).abs() < 40.0 * 0.2, "still easing in");
        assert_eq!(o.fraction(at, IOI, 1.16), at);
        assert_eq!(o.fraction(at, IOI, 0.1), at);
    }

    #[test]
    fn ornaments_that_do_not_fit_the_note_are_refused_by_what_is_wrong() {
        let at = hui(10.0).fraction();
        let slide = |at, dur, to| Slide { to: hui(to), at, dur };
        let o = |slides| Ornaments { slides, ..Ornaments::default() };
        assert!(matches!(o(vec![slide(0.9, 0.2, 9.0)]).check(at, 1.0), Err(OrnamentError::PastTheNote { .. })));
        assert!(matches!(
            o(vec![slide(0.2, 0.2, 9.0), slide(0.3, 0.1, 8.0)]).check(at, 1.0),
            Err(OrnamentError::Overlap { .. })
        ));
        assert!(matches!(o(vec![slide(0.2, 0.2, 10.0)]).check(at, 1.0), Err(OrnamentError::Nowhere { .. })));
        assert!(matches!(o(vec![slide(0.2, 0.0, 9.0)]).check(at, 1.0), Err(OrnamentError::NotPositive(..))));
        let far = Ornaments {
            approach: Some(Approach { kind: ApproachKind::Chuo, cents: 700.0, dur: 0.1 }),
            ..Ornaments::default()
        };
        assert!(matches!(far.check(hui(13.5).fraction(), 1.0), Err(OrnamentError::PastTheLongyin { .. })));
    }
}
