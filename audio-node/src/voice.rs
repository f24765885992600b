//! The left hand's voice scored: each ornamented note's heard pitch contour against the one its
//! ornaments mean, whether and when each slide reached its note, and the vibrato's rate and
//! width against the score's (DESIGN.md section 6, ornaments). Pure.

use guqin_core::instrument::cents;
use guqin_core::ornament::Ornaments;
use guqin_core::protocol::{Schedule, ScheduledEvent};
use serde::{Deserialize, Serialize};

use crate::contour::{self, Pitch};
use crate::glide::{self, Meant, median, ringing};

/// A slide has reached its note once the heard pitch is this close to it.
pub const REACHED_CENTS: f64 = 20.0;
/// What a note's voice is held to: a slide arrives within this of the intended contour, ms...
pub const ON_TIME_MS: f64 = 30.0;
/// ...the contour's error stays under this RMS, cents...
pub const CONTOUR_RMS_MAX_CENTS: f64 = 15.0;
/// ...a vibrato sways within this of the score's rate, Hz, and this share of the intended width.
pub const VIBRATO_RATE_TOLERANCE_HZ: f64 = 0.5;
pub const VIBRATO_WIDTH_TOLERANCE: f64 = 0.3;
/// The contour is scored from this long after the pluck (the attack's noise, and a window of
/// `follow`'s that reaches back before the pluck)...
const ATTACK_S: f64 = contour::FOLLOW_WINDOW_S / 2.0 + 0.02;
/// ...to this long before the left hand lets go or the string is plucked again.
const RELEASE_S: f64 = contour::FOLLOW_WINDOW_S / 2.0 + 0.02;

/// One ornamented note, as heard (metrics.json `trials[].voice[]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VoiceScore {
    /// The event's index in the score.
    pub index: usize,
    /// What the left hand did, in order: chuo or zhu, shang or xia per slide, yin or nao.
    pub techniques: Vec<String>,
    /// The note's pitch error: the median of heard against intended pitch over its frames with
    /// a pitch before its first slide, cents (what a mistuned string or a finger off its place
    /// gives every frame alike).
    pub offset_cents: Option<f64>,
    /// The contour's error: heard against intended pitch less `offset_cents`, RMS over the
    /// note's frames with a pitch, cents.
    pub contour_rms_cents: Option<f64>,
    /// The largest of those errors, cents.
    pub contour_max_cents: Option<f64>,
    /// The share of the note's frames in which its pitch was heard.
    pub heard_share: f64,
    pub slides: Vec<SlideScore>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub vibrato: Option<VibratoScore>,
    /// Every frame: seconds on the trial's time line, intended Hz, heard Hz (none where the note
    /// was not heard). What the report draws.
    pub contour: Vec<(f64, f64, Option<f64>)>,
}

/// Where a note's voice falls short of what it is held to.
#[derive(Debug, Clone, PartialEq)]
pub enum Shortfall {
    /// The contour's error over `CONTOUR_RMS_MAX_CENTS`.
    Contour {
        rms_cents: f64,
    },
    /// A slide heard after it began that never reached its note.
    SlideMissed {
        to_hui: f64,
    },
    /// A slide that arrived more than `ON_TIME_MS` off the intended contour.
    SlideOffTime {
        to_hui: f64,
        late_ms: f64,
    },
    /// A vibrato whose rate or width is off the score's (or not measured).
    VibratoRate {
        heard_hz: Option<f64>,
        score_hz: f64,
    },
    VibratoWidth {
        heard_cents: Option<f64>,
        intended_cents: Option<f64>,
    },
}

impl VoiceScore {
    /// Every bound this note misses. What was masked or not heard is not judged.
    pub fn shortfalls(&self) -> Vec<Shortfall> {
        let mut out = Vec::new();
        if let Some(rms) = self.contour_rms_cents.filter(|r| *r >= CONTOUR_RMS_MAX_CENTS) {
            out.push(Shortfall::Contour { rms_cents: rms });
        }
        for s in &self.slides {
            match (s.reached, s.late_ms) {
                (Some(false), _) => out.push(Shortfall::SlideMissed { to_hui: s.to_hui }),
                (Some(true), Some(late)) if late.abs() > ON_TIME_MS => {
                    out.push(Shortfall::SlideOffTime { to_hui: s.to_hui, late_ms: late })
                }
                _ => {}
            }
        }
        if let Some(v) = &self.vibrato {
            if !v.rate_hz.is_some_and(|r| (r - v.score_rate_hz).abs() <= VIBRATO_RATE_TOLERANCE_HZ) {
                out.push(Shortfall::VibratoRate { heard_hz: v.rate_hz, score_hz: v.score_rate_hz });
            }
            let within = v
                .width_cents
                .zip(v.intended_width_cents)
                .is_some_and(|(w, i)| (w / i - 1.0).abs() <= VIBRATO_WIDTH_TOLERANCE);
            if !within {
                out.push(Shortfall::VibratoWidth {
                    heard_cents: v.width_cents,
                    intended_cents: v.intended_width_cents,
                });
            }
        }
        out
    }
}

/// One slide of a note.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SlideScore {
    /// The hui it slides to, and the note's pitch there, Hz.
    pub to_hui: f64,
    pub target_hz: f64,
    /// Whether the heard pitch came within `REACHED_CENTS` of it (less the note's offset)
    /// before the next move; none where the note was not heard after the slide began (masked
    /// by a string ringing in unison, or died).
    pub reached: Option<bool>,
    /// When it arrived against when the intended contour does (within `REACHED_CENTS` and
    /// staying), ms (positive: late).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub late_ms: Option<f64>,
    /// The median pitch error while it is held there, cents (the offset included).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub held_cents: Option<f64>,
}

/// A note's vibrato, heard and meant.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VibratoScore {
    pub rate_hz: Option<f64>,
    pub width_cents: Option<f64>,
    /// The score's (in performance time).
    pub score_rate_hz: f64,
    pub score_width_cents: f64,
    /// The intended contour's width, measured as the heard one is (its swing eases in and out,
    /// so it measures narrower than the score's width): what `width_cents` is judged against.
    pub intended_width_cents: Option<f64>,
}

/// Every ornamented stopped note of `schedule` as heard in `x` (mono at `rate` Hz), whose first
/// sample lies `t0` s after T0.
pub fn score(schedule: &Schedule, x: &[f32], rate: f64, t0: f64) -> Vec<VoiceScore> {
    let events = &schedule.events;
    events
        .iter()
        .enumerate()
        .filter(|(_, e)| !e.ornaments.is_empty())
        .filter_map(|(i, e)| {
            let meant = Meant::of(e)?;
            let (u, held) = (meant.at, meant.held);
            // The note ends where the hand lets go or its string is plucked again.
            let end = e.t_k + glide::sounds_until(schedule, i, &meant) - RELEASE_S;
            let intended = |t: f64| meant.hz(t - e.t_k);
            let others: Vec<(f64, f64, f64)> =
                ringing(schedule, e, end).into_iter().map(|(a, b, f)| (a - t0, b - t0, f)).collect();
            let (from, to) = (e.t_k + ATTACK_S, end);
            // Another pluck's attack is broadband: the note is not heard through it.
            let plucks: Vec<f64> = events
                .iter()
                .filter(|o| o.index != e.index && o.t_k > from - ATTACK_S && o.t_k < to + ATTACK_S)
                .map(|o| o.t_k)
                .collect();
            let attacked = |t: f64| plucks.iter().any(|p| (t - p).abs() < ATTACK_S);
            let heard: Vec<Pitch> =
                contour::follow(x, rate, e.t_k - t0, (from - t0, to - t0), |t| intended(t + t0), &others)
                    .into_iter()
                    .map(|p| Pitch { t: p.t + t0, ..p })
                    .filter(|p| !attacked(p.t))
                    .collect();
            Some(judge(e, u, held, (from, to), &intended, &heard))
        })
        .collect()
}

/// `heard` (on the trial's time line) against what `e`'s ornaments mean over `span`.
fn judge(
    e: &ScheduledEvent,
    u: f64,
    held: f64,
    span: (f64, f64),
    intended: &dyn Fn(f64) -> f64,
    heard: &[Pitch],
) -> VoiceScore {
    let o = &e.ornaments;
    let frames = ((span.1 - span.0) / contour::HOP_S).floor().max(-1.0) as i64 + 1;
    let mut contour: Vec<(f64, f64, Option<f64>)> =
        (0..frames).map(|k| span.0 + k as f64 * contour::HOP_S).map(|t| (t, intended(t), None)).collect();
    // The heard frames lie on the same grid from span.0.
    for p in heard {
        let k = ((p.t - span.0) / contour::HOP_S).round();
        if let Some(c) = contour.get_mut(k as usize).filter(|c| k >= 0.0 && (c.0 - p.t).abs() < 1e-9) {
            c.2 = Some(p.f0_hz);
        }
    }
    let mut errors: Vec<f64> = contour.iter().filter_map(|(_, i, h)| h.map(|h| cents(h, *i))).collect();
    let heard_share = if contour.is_empty() { 0.0 } else { errors.len() as f64 / contour.len() as f64 };
    // The note's own pitch, where it stands at its written place: before its first slide.
    let before = e.ornaments.slides.first().map_or(f64::INFINITY, |s| e.t_k + s.at);
    let mut standing: Vec<f64> =
        contour.iter().filter(|c| c.0 < before).filter_map(|(_, i, h)| h.map(|h| cents(h, *i))).collect();
    let offset = median(&mut standing).or_else(|| median(&mut errors.clone()));
    errors.iter_mut().for_each(|e| *e -= offset.unwrap_or(0.0));
    let rms = (!errors.is_empty()).then(|| (errors.iter().map(|e| e * e).sum::<f64>() / errors.len() as f64).sqrt());
    let max = errors.iter().map(|e| e.abs()).reduce(f64::max);
    VoiceScore {
        index: e.index,
        techniques: techniques(o, u),
        offset_cents: offset,
        contour_rms_cents: rms,
        contour_max_cents: max,
        heard_share,
        slides: slides(e, u, span.1, offset.unwrap_or(0.0), intended, heard),
        vibrato: vibrato(o, e.t_k, held, intended, heard),
        contour,
    }
}

fn techniques(o: &Ornaments, u: f64) -> Vec<String> {
    let mut names: Vec<String> = o.approach.iter().map(|a| a.kind.to_string()).collect();
    let mut at = u;
    for s in &o.slides {
        // Towards the yueshan the sounding length shortens and the pitch rises.
        names.push((if s.to.fraction() < at { "shang" } else { "xia" }).to_owned());
        at = s.to.fraction();
    }
    names.extend(o.vibrato.iter().map(|v| v.kind.to_string()));
    names
}

/// Each slide of `e` as `heard` against `intended`, the note `offset` cents off throughout.
fn slides(
    e: &ScheduledEvent,
    u: f64,
    end: f64,
    offset: f64,
    intended: &dyn Fn(f64) -> f64,
    heard: &[Pitch],
) -> Vec<SlideScore> {
    let slides = &e.ornaments.slides;
    slides
        .iter()
        .enumerate()
        .map(|(i, s)| {
            let target = e.expected_f0 * u / s.to.fraction();
            let until = slides.get(i + 1).map_or(end, |n| e.t_k + n.at);
            let after: Vec<&Pitch> = heard.iter().filter(|p| p.t >= e.t_k + s.at && p.t < until).collect();
            let close = |f: f64| (cents(f, target) - offset).abs() <= REACHED_CENTS;
            let arrival = |frames: &[(f64, f64)]| glide::arrival(frames, close);
            let heard_after: Vec<(f64, f64)> = after.iter().map(|p| (p.t, p.f0_hz)).collect();
            // The intended contour on the same frames, offset alike.
            let meant: Vec<(f64, f64)> =
                heard_after.iter().map(|p| (p.0, intended(p.0) * 2f64.powf(offset / 1200.0))).collect();
            let (heard_at, meant_at) = (arrival(&heard_after), arrival(&meant));
            let mut held: Vec<f64> =
                after.iter().filter(|p| p.t >= e.t_k + s.reached()).map(|p| cents(p.f0_hz, target)).collect();
            SlideScore {
                to_hui: s.to.value(),
                target_hz: target,
                reached: if heard_at.is_some() {
                    Some(true)
                } else {
                    after.iter().any(|p| p.t >= e.t_k + s.reached()).then_some(false)
                },
                late_ms: heard_at.zip(meant_at).map(|(h, m)| (h - m) * 1e3),
                held_cents: median(&mut held),
            }
        })
        .collect()
}

fn vibrato(o: &Ornaments, t_k: f64, held: f64, intended: &dyn Fn(f64) -> f64, heard: &[Pitch]) -> Option<VibratoScore> {
    let (v, (start, end)) = (o.vibrato?, o.vibrato_window(held)?);
    let within: Vec<Pitch> = heard.iter().filter(|p| p.t >= t_k + start && p.t < t_k + end).copied().collect();
    let meant: Vec<Pitch> = within.iter().map(|p| Pitch { f0_hz: intended(p.t), ..*p }).collect();
    let reference = within.first().map(|p| intended(p.t))?;
    // Searched from half to twice the score's rate.
    let rates = (v.rate / 2.0, v.rate * 2.0);
    let heard = contour::vibrato(&within, reference, rates);
    Some(VibratoScore {
        rate_hz: heard.map(|h| h.0),
        width_cents: heard.map(|h| h.1),
        score_rate_hz: v.rate,
        score_width_cents: v.width,
        intended_width_cents: contour::vibrato(&meant, reference, rates).map(|m| m.1),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synthetic::{RATE, stopped_note as schedule, string as synth};
    use guqin_core::instrument::HuiPosition;
    use guqin_core::ornament::{Slide, Vibrato, VibratoKind};

    /// What `schedule`'s only event means at `t`, Hz.
    fn meant(s: &Schedule) -> impl Fn(f64) -> f64 + '_ {
        let (e, m) = (&s.events[0], Meant::of(&s.events[0]).unwrap());
        move |t| m.hz(t - e.t_k)
    }

    #[test]
    fn a_slide_heard_late_and_sharp_is_scored_late_sharp_and_reached() {
        let slide = Slide { to: HuiPosition::new(9.0).unwrap(), at: 0.5, dur: 0.15 };
        let s = schedule(Ornaments { slides: vec![slide], ..Default::default() });
        let meant = meant(&s);
        // 15 ms behind the score and 10 cents sharp throughout.
        let x = synth(|t| meant(t - 0.015) * 2f64.powf(10.0 / 1200.0));
        let v = &score(&s, &x, RATE, 0.0)[0];
        assert_eq!(v.techniques, ["shang"]);
        assert!((v.offset_cents.unwrap() - 10.0).abs() < 1.0, "{v:?}");
        assert!(v.heard_share > 0.95, "{}", v.heard_share);
        // Behind the score, the glide itself is off the intended contour: as much as measured.
        let truth: Vec<f64> = v.contour.iter().map(|c| cents(meant(c.0 - 0.015), c.1)).collect();
        let true_rms = (truth.iter().map(|e| e * e).sum::<f64>() / truth.len() as f64).sqrt();
        let rms = v.contour_rms_cents.unwrap();
        assert!((rms - true_rms).abs() < 1.0, "{rms} against {true_rms}");
        let slid = &v.slides[0];
        assert_eq!(slid.reached, Some(true));
        let late = slid.late_ms.unwrap();
        assert!((late - 15.0).abs() <= 5.0, "{late} ms");
        assert!((slid.held_cents.unwrap() - 10.0).abs() < 1.0, "{slid:?}");
        assert_eq!(v.shortfalls(), [], "on time, and the offset is the pitch error's, not the contour's");
    }

    #[test]
    fn a_slide_that_never_moves_is_not_reached_and_its_contour_error_shows_it() {
        let slide = Slide { to: HuiPosition::new(9.0).unwrap(), at: 0.5, dur: 0.15 };
        let s = schedule(Ornaments { slides: vec![slide], ..Default::default() });
        let e = &s.events[0];
        let stays = e.expected_f0;
        let v = &score(&s, &synth(|_| stays), RATE, 0.0)[0];
        assert_eq!(v.slides[0].reached, Some(false), "{v:?}");
        assert!(v.contour_rms_cents.unwrap() > 50.0, "{v:?}");
        let short = v.shortfalls();
        assert!(matches!(short[..], [Shortfall::Contour { .. }, Shortfall::SlideMissed { to_hui: 9.0 }]), "{short:?}");
    }

    #[test]
    fn a_vibrato_is_measured_at_its_rate_and_width() {
        let vibrato = Vibrato { width: 60.0, rate: 4.0, ..VibratoKind::Nao.default() };
        let s = schedule(Ornaments { vibrato: Some(vibrato), ..Default::default() });
        let meant = meant(&s);
        let x = synth(|t| meant(t - 0.01));
        let v = &score(&s, &x, RATE, 0.0)[0];
        assert_eq!(v.techniques, ["nao"]);
        let heard = v.vibrato.as_ref().unwrap();
        assert!((heard.rate_hz.unwrap() - 4.0).abs() < 0.1, "{heard:?}");
        let (w, i) = (heard.width_cents.unwrap(), heard.intended_width_cents.unwrap());
        assert!((w / i - 1.0).abs() < 0.1, "{heard:?}");
        assert!(v.contour_rms_cents.unwrap() < 5.0, "{v:?}");
    }
}
