//! The score format (DESIGN.md section 9): TOML in, an ordered list of events out, and every
//! refusal located as `FILE:LINE:COL: message`.

use std::ops::Range;
use std::path::Path;

use serde::{Deserialize, Serialize};
use thiserror::Error;
use toml::Spanned;

use crate::instrument::{Articulation, HuiPosition, InstrumentError, StringId, Tuning};
use crate::ornament::{Approach, ApproachKind, OrnamentError, Ornaments, Slide, Vibrato, VibratoKind};

/// How long a slide takes where the score does not say, s.
pub const DEFAULT_SLIDE_S: f64 = 0.15;

/// A right- or left-hand finger, as the score names it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Finger {
    Thumb,
    Index,
    Middle,
    Ring,
}

impl Finger {
    pub const ALL: [Finger; 4] = [Finger::Thumb, Finger::Index, Finger::Middle, Finger::Ring];
    pub fn name(self) -> &'static str {
        match self {
            Finger::Thumb => "thumb",
            Finger::Index => "index",
            Finger::Middle => "middle",
            Finger::Ring => "ring",
        }
    }
    pub fn from_name(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|f| f.name() == s)
    }
    fn bit(self) -> u8 {
        1 << self as u8
    }
}

/// The fingers a hand has out: one for a single pluck or a touch, two for a chord's stroke;
/// the others are curled back.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash)]
pub struct Extended(u8);

impl Extended {
    pub const NONE: Extended = Extended(0);
    pub fn of(fingers: impl IntoIterator<Item = Finger>) -> Self {
        Extended(fingers.into_iter().fold(0, |b, f| b | f.bit()))
    }
    pub fn contains(self, f: Finger) -> bool {
        self.0 & f.bit() != 0
    }
    /// The fingers out, thumb first.
    pub fn iter(self) -> impl Iterator<Item = Finger> {
        Finger::ALL.into_iter().filter(move |f| self.contains(*f))
    }
}

impl From<Option<Finger>> for Extended {
    fn from(f: Option<Finger>) -> Self {
        Extended::of(f)
    }
}

impl From<Finger> for Extended {
    fn from(f: Finger) -> Self {
        Extended::of([f])
    }
}

impl std::fmt::Display for Finger {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// One musical event e_i = (s_i, xi_i, tau_i, f_i_ref, m_i) (paper eq. 1).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Event {
    /// 1-based position in the phrase.
    pub index: usize,
    pub string: StringId,
    /// Inter-onset interval to the next event, seconds (last event: its sounding duration).
    pub ioi: f64,
    pub finger: Finger,
    #[serde(flatten)]
    pub articulation: Articulation,
    /// The second string of a chord (cuo and the other two-string strokes), sounded in the same
    /// stroke; at most one of the two is under the left hand.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub with: Option<ChordNote>,
    /// What the left hand does with a stopped note besides holding it: an approach, vibrato,
    /// slides to new notes.
    #[serde(default, skip_serializing_if = "Ornaments::is_empty")]
    pub ornaments: Ornaments,
}

/// The second note of a chord.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ChordNote {
    pub string: StringId,
    /// The finger the score asks for; the planner's choice where absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub finger: Option<Finger>,
    #[serde(flatten)]
    pub articulation: Articulation,
}

impl Event {
    /// Where the left hand acts for this event (the chord's note under it, if that one), as a
    /// fraction of the sounding length; `None` when every string sounds open.
    pub fn left_fraction(&self) -> Option<f64> {
        self.left_note().and_then(|(_, a)| a.left_fraction())
    }
    /// The note the left hand touches or stops (the chord's other note when this event's own
    /// string sounds open); `None` when every string sounds open.
    pub fn left_note(&self) -> Option<(StringId, Articulation)> {
        let touched = |s: StringId, a: Articulation| a.left_fraction().map(|_| (s, a));
        touched(self.string, self.articulation).or_else(|| self.with.and_then(|w| touched(w.string, w.articulation)))
    }
    /// The strings this event sounds with their articulations: its own, then a chord's other.
    pub fn notes(&self) -> impl Iterator<Item = (StringId, Articulation)> + '_ {
        std::iter::once((self.string, self.articulation)).chain(self.with.map(|w| (w.string, w.articulation)))
    }
    /// Whether this event is held by the left hand's stop until the next onset.
    pub fn stopped(&self) -> bool {
        let stopped = |a: &Articulation| matches!(a, Articulation::Stopped { .. });
        stopped(&self.articulation) || self.with.is_some_and(|w| stopped(&w.articulation))
    }
}

/// A validated score.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Score {
    pub title: String,
    pub tuning: Tuning,
    pub kappa: f64,
    pub events: Vec<Event>,
}

impl Score {
    /// Where the left hand is on the strings, as a fraction of the sounding length, while the
    /// right hand comes to pluck event `i`: at the event's own contact, at the previous event's
    /// (a stopped note held until this onset, or a touch it is leaving) and at the next event's
    /// (which it is on its way to); the nearest the yueshan.
    pub fn left_during_pluck(&self, i: usize) -> Option<f64> {
        let previous = i.checked_sub(1).map(|p| &self.events[p]);
        [previous, Some(&self.events[i]), self.events.get(i + 1)]
            .into_iter()
            .flatten()
            .filter_map(Event::left_fraction)
            .reduce(f64::min)
    }

    /// Total duration, the sum of the inter-onset intervals (unscaled).
    pub fn duration(&self) -> f64 {
        self.events.iter().map(|e| e.ioi).sum()
    }
    /// "open", "harmonic", "stopped", or "mixed" (the `mode` field of metrics.json).
    pub fn mode_summary(&self) -> &'static str {
        let mut modes = self.events.iter().map(|e| e.articulation.mode_name());
        match modes.next() {
            Some(first) if modes.all(|m| m == first) => first,
            Some(_) => "mixed",
            None => "open",
        }
    }
    /// Ideal pluck onsets from the score alone: t_0 = 0, t_{i+1} = t_i + kappa * ioi_i.
    pub fn ideal_onsets(&self) -> Vec<f64> {
        let mut t = 0.0;
        self.events
            .iter()
            .map(|e| {
                let now = t;
                t += self.kappa * e.ioi;
                now
            })
            .collect()
    }
}

/// What is wrong with a score.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum ScoreErrorKind {
    #[error("{0}")]
    Syntax(String),
    #[error("cannot read the file: {0}")]
    Io(String),
    #[error("missing field `{0}`")]
    MissingField(&'static str),
    #[error("{0}")]
    Instrument(#[from] InstrumentError),
    #[error("string must be a whole number 1..7, got {0}")]
    StringNotWhole(f64),
    #[error("ioi must be a positive number of seconds, got {0}")]
    NonPositiveIoi(f64),
    #[error("kappa must be positive, got {0}")]
    NonPositiveKappa(f64),
    #[error("unknown finger {0:?} (thumb, index, middle or ring)")]
    UnknownFinger(String),
    #[error("unknown mode {0:?} (open, harmonic or stopped)")]
    UnknownMode(String),
    #[error("a {0} note needs `hui` (1 <= hui < 14, the longyin)")]
    HuiRequired(&'static str),
    #[error("the score has no [[event]]")]
    NoEvents,
    #[error("a chord of two notes on one string (string {0}): a chord sounds two strings")]
    ChordOnOneString(u8),
    #[error("a chord with both strings under the left hand: at most one of its notes is harmonic or stopped")]
    ChordBothLeft,
    #[error("unknown approach {0:?} (chuo, from below, or zhu, from above)")]
    UnknownApproach(String),
    #[error("unknown vibrato {0:?} (yin or nao)")]
    UnknownVibrato(String),
    #[error("{0} needs a stopped note; this event is {1}")]
    OrnamentNotStopped(&'static str, &'static str),
    #[error("{0}")]
    Ornament(#[from] OrnamentError),
}

/// A refusal, located in the file it came from.
#[derive(Debug, Error, Clone, PartialEq)]
#[error("{file}:{line}:{col}: {kind}")]
pub struct ScoreError {
    pub file: String,
    pub line: usize,
    pub col: usize,
    pub kind: ScoreErrorKind,
}

/// A number that may be written as integer or float in TOML.
#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(untagged)]
enum Number {
    Int(i64),
    Float(f64),
}

impl Number {
    fn value(self) -> f64 {
        match self {
            Number::Int(i) => i as f64,
            Number::Float(f) => f,
        }
    }
}

#[derive(Debug, Deserialize)]
#[serde(untagged)]
enum RawTuning {
    Name(String),
    Hz(Vec<Number>),
}

#[derive(Debug, Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RawDefaults {
    finger: Option<Spanned<String>>,
    mode: Option<Spanned<String>>,
    hui: Option<Spanned<Number>>,
    ioi: Option<Spanned<Number>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawEvent {
    string: Option<Spanned<Number>>,
    ioi: Option<Spanned<Number>>,
    finger: Option<Spanned<String>>,
    mode: Option<Spanned<String>>,
    hui: Option<Spanned<Number>>,
    with: Option<Spanned<RawChordNote>>,
    approach: Option<Spanned<RawOrnament<RawApproach>>>,
    vibrato: Option<Spanned<RawOrnament<RawVibrato>>>,
    #[serde(default)]
    slide: Vec<Spanned<RawSlide>>,
}

/// An ornament by its name alone (its defaults), or as a table.
#[derive(Debug, Deserialize)]
#[serde(untagged)]
enum RawOrnament<T> {
    Name(String),
    Table(T),
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawApproach {
    kind: String,
    cents: Option<Number>,
    dur: Option<Number>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawVibrato {
    kind: String,
    width: Option<Number>,
    rate: Option<Number>,
    start: Option<Number>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSlide {
    to: Option<Spanned<Number>>,
    at: Option<Number>,
    dur: Option<Number>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawChordNote {
    string: Option<Spanned<Number>>,
    finger: Option<Spanned<String>>,
    mode: Option<Spanned<String>>,
    hui: Option<Spanned<Number>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawScore {
    title: Option<String>,
    tuning: Option<Spanned<RawTuning>>,
    kappa: Option<Spanned<Number>>,
    #[serde(default)]
    defaults: RawDefaults,
    #[serde(default)]
    event: Vec<Spanned<RawEvent>>,
}

/// Reads and validates a score file.
pub fn load_score(path: &Path) -> Result<Score, ScoreError> {
    let file = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|e| ScoreError {
        file: file.clone(),
        line: 1,
        col: 1,
        kind: ScoreErrorKind::Io(e.to_string()),
    })?;
    parse_score(&text, &file)
}

/// Validates score text; `file` names it in errors.
pub fn parse_score(text: &str, file: &str) -> Result<Score, ScoreError> {
    let at = |span: Range<usize>, kind: ScoreErrorKind| {
        let (line, col) = line_col(text, span.start);
        ScoreError { file: file.to_owned(), line, col, kind }
    };
    let raw: RawScore = toml::from_str(text)
        .map_err(|e| at(e.span().unwrap_or(0..0), ScoreErrorKind::Syntax(e.message().trim().to_owned())))?;

    let tuning = match raw.tuning {
        None => Tuning::zheng_diao(),
        Some(t) => {
            let span = t.span();
            match t.into_inner() {
                RawTuning::Name(n) => Tuning::from_name(&n),
                RawTuning::Hz(hz) => Tuning::from_hz(&hz.into_iter().map(Number::value).collect::<Vec<_>>()),
            }
            .map_err(|e| at(span, e.into()))?
        }
    };
    let kappa = match raw.kappa {
        None => 1.0,
        Some(k) => {
            let v = k.get_ref().value();
            if !(v.is_finite() && v > 0.0) {
                return Err(at(k.span(), ScoreErrorKind::NonPositiveKappa(v)));
            }
            v
        }
    };
    if raw.event.is_empty() {
        return Err(at(0..0, ScoreErrorKind::NoEvents));
    }

    let d = &raw.defaults;
    let string_id = |string: &Spanned<Number>| {
        let v = string.get_ref().value();
        if v.fract() != 0.0 {
            return Err(at(string.span(), ScoreErrorKind::StringNotWhole(v)));
        }
        u8::try_from(v as i64)
            .map_err(|_| InstrumentError::StringOutOfRange(v as i64))
            .and_then(StringId::new)
            .map_err(|e| at(string.span(), e.into()))
    };
    let finger_named = |finger: &Spanned<String>| {
        Finger::from_name(finger.get_ref())
            .ok_or_else(|| at(finger.span(), ScoreErrorKind::UnknownFinger(finger.get_ref().clone())))
    };
    let articulation_of = |mode: Option<&Spanned<String>>, hui: Option<&Spanned<Number>>, table: Range<usize>| {
        let hui_at = |name: &'static str| {
            let h = hui.ok_or_else(|| at(table.clone(), ScoreErrorKind::HuiRequired(name)))?;
            let pos = HuiPosition::new(h.get_ref().value()).map_err(|e| at(h.span(), e.into()))?;
            Ok::<_, ScoreError>((pos, h.span()))
        };
        Ok(match mode.map(|m| m.get_ref().as_str()).unwrap_or("open") {
            "open" => Articulation::Open,
            "harmonic" => {
                let (pos, span) = hui_at("harmonic")?;
                let whole =
                    pos.whole().ok_or_else(|| at(span, InstrumentError::FractionalHarmonic(pos.value()).into()))?;
                Articulation::Harmonic { hui: whole }
            }
            "stopped" => Articulation::Stopped { hui: hui_at("stopped")?.0 },
            other => {
                let m = mode.expect("a named mode came from the file");
                return Err(at(m.span(), ScoreErrorKind::UnknownMode(other.to_owned())));
            }
        })
    };
    let mut events = Vec::with_capacity(raw.event.len());
    for (i, spanned) in raw.event.into_iter().enumerate() {
        let table_span = spanned.span();
        let ev = spanned.into_inner();
        let missing = |name| at(table_span.clone(), ScoreErrorKind::MissingField(name));

        let string = string_id(ev.string.as_ref().ok_or_else(|| missing("string"))?)?;

        let ioi = ev.ioi.as_ref().or(d.ioi.as_ref()).ok_or_else(|| missing("ioi"))?;
        let ioi_val = ioi.get_ref().value();
        if !(ioi_val.is_finite() && ioi_val > 0.0) {
            return Err(at(ioi.span(), ScoreErrorKind::NonPositiveIoi(ioi_val)));
        }

        let finger = ev.finger.as_ref().or(d.finger.as_ref()).ok_or_else(|| missing("finger"))?;
        let finger = finger_named(finger)?;
        let articulation = articulation_of(
            ev.mode.as_ref().or(d.mode.as_ref()),
            ev.hui.as_ref().or(d.hui.as_ref()),
            table_span.clone(),
        )?;
        let with = match ev.with {
            None => None,
            Some(w) => {
                let w_span = w.span();
                let w = w.into_inner();
                let chord_string =
                    w.string.as_ref().ok_or_else(|| at(w_span.clone(), ScoreErrorKind::MissingField("string")))?;
                let note = ChordNote {
                    string: string_id(chord_string)?,
                    finger: w.finger.as_ref().map(finger_named).transpose()?,
                    // The chord's note takes no defaults: open unless it says otherwise.
                    articulation: articulation_of(w.mode.as_ref(), w.hui.as_ref(), w_span.clone())?,
                };
                if note.string == string {
                    return Err(at(chord_string.span(), ScoreErrorKind::ChordOnOneString(string.number())));
                }
                if articulation.left_fraction().is_some() && note.articulation.left_fraction().is_some() {
                    return Err(at(w_span, ScoreErrorKind::ChordBothLeft));
                }
                Some(note)
            }
        };
        let ornaments = Ornaments {
            approach: match ev.approach {
                None => None,
                Some(a) => {
                    let span = a.span();
                    let (kind, cents, dur) = match a.into_inner() {
                        RawOrnament::Name(n) => (n, None, None),
                        RawOrnament::Table(t) => (t.kind, t.cents, t.dur),
                    };
                    let d = match kind.as_str() {
                        "chuo" => ApproachKind::Chuo.default(),
                        "zhu" => ApproachKind::Zhu.default(),
                        _ => return Err(at(span, ScoreErrorKind::UnknownApproach(kind))),
                    };
                    Some(Approach {
                        cents: cents.map_or(d.cents, Number::value),
                        dur: dur.map_or(d.dur, Number::value),
                        ..d
                    })
                }
            },
            vibrato: match ev.vibrato {
                None => None,
                Some(v) => {
                    let span = v.span();
                    let (kind, width, rate, start) = match v.into_inner() {
                        RawOrnament::Name(n) => (n, None, None, None),
                        RawOrnament::Table(t) => (t.kind, t.width, t.rate, t.start),
                    };
                    let d = match kind.as_str() {
                        "yin" => VibratoKind::Yin.default(),
                        "nao" => VibratoKind::Nao.default(),
                        _ => return Err(at(span, ScoreErrorKind::UnknownVibrato(kind))),
                    };
                    Some(Vibrato {
                        width: width.map_or(d.width, Number::value),
                        rate: rate.map_or(d.rate, Number::value),
                        start: start.map_or(d.start, Number::value),
                        ..d
                    })
                }
            },
            slides: ev
                .slide
                .iter()
                .map(|sl| {
                    let table = sl.span();
                    let sl = sl.get_ref();
                    let to = sl.to.as_ref().ok_or_else(|| at(table.clone(), ScoreErrorKind::MissingField("to")))?;
                    Ok(Slide {
                        to: HuiPosition::new(to.get_ref().value()).map_err(|e| at(to.span(), e.into()))?,
                        at: sl.at.ok_or_else(|| at(table.clone(), ScoreErrorKind::MissingField("at")))?.value(),
                        dur: sl.dur.map_or(DEFAULT_SLIDE_S, Number::value),
                    })
                })
                .collect::<Result<_, ScoreError>>()?,
        };
        if !ornaments.is_empty() {
            let what = if ornaments.approach.is_some() {
                "an approach"
            } else if ornaments.vibrato.is_some() {
                "vibrato"
            } else {
                "a slide"
            };
            let Articulation::Stopped { hui } = articulation else {
                return Err(at(table_span, ScoreErrorKind::OrnamentNotStopped(what, articulation.mode_name())));
            };
            if with.is_some() {
                return Err(at(table_span, ScoreErrorKind::OrnamentNotStopped(what, "a chord")));
            }
            ornaments.check(hui.fraction(), ioi_val).map_err(|e| at(table_span.clone(), e.into()))?;
        }
        events.push(Event { index: i + 1, string, ioi: ioi_val, finger, articulation, with, ornaments });
    }

    Ok(Score { title: raw.title.unwrap_or_else(|| file.to_owned()), tuning, kappa, events })
}

/// 1-based line and column (in characters) of a byte offset.
fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let offset = offset.min(text.len());
    let before = &text[..offset];
    let line = before.matches('\n').count() + 1;
    let line_start = before.rfind('\n').map_or(0, |p| p + 1);
    (line, before[line_start..].chars().count() + 1)
}

#[cfg(test)]
mod tests {
    use super::*;

    const HEAD: &str = "title = \"t\"\n[defaults]\nfinger = \"index\"\n";

    fn err(body: &str) -> ScoreError {
        parse_score(&format!("{HEAD}{body}"), "s.toml").unwrap_err()
    }

    #[test]
    fn benchmark_scores_parse() {
        for name in ["cang-hai-xiao-open.toml", "cang-hai-xiao-h7.toml"] {
            let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scores").join(name);
            let s = load_score(&path).unwrap();
            assert_eq!(s.events.len(), 25);
            assert!((s.duration() - 22.0).abs() < 1e-9);
            let middle: Vec<usize> = s.events.iter().filter(|e| e.finger == Finger::Middle).map(|e| e.index).collect();
            assert_eq!(middle, vec![6, 7, 8, 9, 10]);
            assert_eq!(s.events[0].string.number(), 7);
        }
        let h7 = load_score(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../scores/cang-hai-xiao-h7.toml")).unwrap();
        assert!(h7.events.iter().all(|e| e.articulation == Articulation::Harmonic { hui: 7 }));
        assert_eq!(h7.mode_summary(), "harmonic");
    }

    #[test]
    fn a_stopped_note_past_hui_13_runs_to_the_longyin() {
        let s = parse_score(
            &format!("{HEAD}[[event]]\nstring = 1\nioi = 0.5\nmode = \"stopped\"\nhui = 13.55\n"),
            "s.toml",
        )
        .unwrap();
        let x = s.events[0].articulation.left_fraction().unwrap();
        assert!((x - (0.875 + 0.55 * 0.125)).abs() < 1e-12, "{x}");
        let e = err("[[event]]\nstring = 1\nioi = 0.5\nmode = \"harmonic\"\nhui = 13.5\n");
        assert!(e.to_string().contains("node position"), "a harmonic needs a node: {e}");
    }

    #[test]
    fn a_chord_sounds_a_second_string_in_the_same_event() {
        let s = parse_score(
            &format!(
                "{HEAD}mode = \"stopped\"\nhui = 9\n[[event]]\nstring = 6\nioi = 1\nmode = \"open\"\n\
                 with = {{ string = 1, finger = \"thumb\", mode = \"harmonic\", hui = 7 }}\n[[event]]\nstring = 4\nioi = 1\n\
                 with = {{ string = 2 }}\n"
            ),
            "s.toml",
        );
        let s = s.unwrap();
        let w = s.events[0].with.unwrap();
        // The chord's note takes no defaults: open unless it says so.
        assert_eq!((w.string.number(), w.finger), (1, Some(Finger::Thumb)));
        assert_eq!(w.articulation, Articulation::Harmonic { hui: 7 });
        assert_eq!(s.events[0].left_fraction(), Some(0.5), "the chord's harmonic touch");
        assert!(!s.events[0].stopped());
        assert_eq!(s.events[1].with.unwrap().articulation, Articulation::Open, "no defaults");
        assert_eq!(s.events[1].left_fraction(), Some(2.0 / 3.0), "the stopped string's contact at hui 9");
        assert!(s.events[1].stopped());
        let json = serde_json::to_string(&s).unwrap();
        assert_eq!(serde_json::from_str::<Score>(&json).unwrap(), s);
    }

    #[test]
    fn the_left_hand_during_a_pluck_is_where_it_comes_from_or_goes_to() {
        let s = parse_score(
            &format!(
                "{HEAD}[[event]]\nstring = 7\nioi = 1\nmode = \"harmonic\"\nhui = 1\n[[event]]\nstring = 7\nioi = 1\n\
                 [[event]]\nstring = 6\nioi = 1\n[[event]]\nstring = 5\nioi = 1\n[[event]]\nstring = 4\nioi = 1\n\
                 mode = \"stopped\"\nhui = 9\n"
            ),
            "s.toml",
        )
        .unwrap();
        let during: Vec<Option<f64>> = (0..5).map(|i| s.left_during_pluck(i)).collect();
        // Leaving hui 1 at the second event; free at the third; on its way to hui 9 at the fourth.
        assert_eq!(during, vec![Some(0.125), Some(0.125), None, Some(2.0 / 3.0), Some(2.0 / 3.0)]);
    }

    #[test]
    fn chords_are_refused_on_one_string_and_with_two_left_hand_notes() {
        let e = err("[[event]]\nstring = 3\nioi = 1\nwith = { string = 3 }\n");
        assert_eq!((e.line, e.col), (7, 19), "{e}");
        assert_eq!(e.kind, ScoreErrorKind::ChordOnOneString(3));
        let e = err(
            "[[event]]\nstring = 3\nioi = 1\nmode = \"harmonic\"\nhui = 7\nwith = { string = 5, mode = \"stopped\", hui = 9 }\n",
        );
        assert_eq!((e.line, &e.kind), (9, &ScoreErrorKind::ChordBothLeft), "{e}");
        let e = err("[[event]]\nstring = 3\nioi = 1\nwith = { mode = \"open\" }\n");
        assert_eq!(e.kind, ScoreErrorKind::MissingField("string"), "{e}");
        let e =
            err("[[event]]\nstring = 3\nioi = 1\nwith = { string = 5, hui = 9, mode = \"stopped\", velocity = 1 }\n");
        assert!(e.to_string().contains("velocity"), "{e}");
    }

    #[test]
    fn a_stopped_note_takes_an_approach_vibrato_and_slides_with_their_defaults() {
        let s = parse_score(
            "[[event]]\nstring = 5\nioi = 1.2\nfinger = \"index\"\nmode = \"stopped\"\nhui = 10\napproach = \"chuo\"\n\
             vibrato = { kind = \"nao\", width = 60 }\n\
             [[event.slide]]\nto = 9\nat = 0.6\n[[event.slide]]\nto = 10\nat = 0.9\ndur = 0.2\n",
            "o.toml",
        )
        .unwrap();
        let o = &s.events[0].ornaments;
        assert_eq!(o.approach, Some(ApproachKind::Chuo.default()));
        assert_eq!(o.vibrato, Some(Vibrato { width: 60.0, ..VibratoKind::Nao.default() }));
        let slides: Vec<(f64, f64, f64)> = o.slides.iter().map(|s| (s.to.value(), s.at, s.dur)).collect();
        assert_eq!(slides, [(9.0, 0.6, DEFAULT_SLIDE_S), (10.0, 0.9, 0.2)]);
        let plain = parse_score("[[event]]\nstring = 5\nioi = 1\nfinger = \"index\"\n", "p.toml").unwrap();
        assert!(plain.events[0].ornaments.is_empty());
    }

    #[test]
    fn ornaments_off_a_stopped_note_or_past_it_are_refused_where_they_are() {
        let head = "[[event]]\nstring = 5\nioi = 1\nfinger = \"index\"\n";
        let e = err(&format!("{head}vibrato = \"yin\"\n"));
        assert_eq!(e.to_string(), "s.toml:4:1: vibrato needs a stopped note; this event is open");
        let e = err(&format!("{head}mode = \"stopped\"\nhui = 9\napproach = \"slide\"\n"));
        assert!(e.to_string().starts_with("s.toml:10:12: unknown approach \"slide\""), "{e}");
        let e = err(&format!("{head}mode = \"stopped\"\nhui = 9\n[[event.slide]]\nto = 14\nat = 0.2\n"));
        assert!(e.to_string().starts_with("s.toml:11:6: hui 14 is not between"), "{e}");
        let e = err(&format!("{head}mode = \"stopped\"\nhui = 9\n[[event.slide]]\nto = 8\nat = 0.95\n"));
        assert!(
            e.to_string().contains("a slide's end at 1.100 s is past the note's end (1.000 s after its pluck)"),
            "{e}"
        );
        let e = err(&format!("{head}mode = \"stopped\"\nhui = 9\n[[event.slide]]\nat = 0.2\n"));
        assert!(e.to_string().starts_with("s.toml:10:1: missing field `to`"), "{e}");
    }

    #[test]
    fn errors_point_at_the_offending_value() {
        let e = err("[[event]]\nstring = 8\nioi = 0.5\n");
        assert_eq!((e.line, e.col), (5, 10));
        assert!(e.to_string().starts_with("s.toml:5:10: string 8"), "{e}");

        let e = err("[[event]]\nstring = 1\nioi = 0.5\nmode = \"stopped\"\nhui = 14\n");
        assert_eq!((e.line, e.col), (8, 7));
        assert!(matches!(e.kind, ScoreErrorKind::Instrument(InstrumentError::HuiOutOfRange(_))));

        let e = err("[[event]]\nstring = 1\nioi = 0.5\nmode = \"harmonic\"\nhui = 7.6\n");
        assert_eq!((e.line, e.col), (8, 7));
        assert!(e.to_string().contains("node position"));

        let e = err("[[event]]\nstring = 1\nioi = 0\n");
        assert_eq!((e.line, e.col), (6, 7));
        assert!(matches!(e.kind, ScoreErrorKind::NonPositiveIoi(_)));
        let e = err("[[event]]\nstring = 1\nioi = -0.2\n");
        assert_eq!((e.line, e.col), (6, 7));

        let e = err("[[event]]\nstring = 1\nioi = 0.5\nfinger = \"pinky\"\n");
        assert_eq!((e.line, e.col), (7, 10));
        assert!(matches!(e.kind, ScoreErrorKind::UnknownFinger(_)));

        let e = err("[[event]]\nstring = 1\nioi = 0.5\nmode = \"tremolo\"\n");
        assert_eq!((e.line, e.col), (7, 8));
        assert!(matches!(e.kind, ScoreErrorKind::UnknownMode(_)));
    }

    #[test]
    fn missing_fields_point_at_the_event() {
        // The first event lacks its ioi: the error names that event's [[event]] line.
        let e = err("[[event]]\nstring = 1\n\n[[event]]\nioi = 0.5\n");
        assert!(matches!(e.kind, ScoreErrorKind::MissingField("ioi")), "{e}");
        assert_eq!((e.line, e.col), (4, 1));
        let e = err("[[event]]\nstring = 1\nioi = 1\n[[event]]\nioi = 0.5\n");
        assert!(matches!(e.kind, ScoreErrorKind::MissingField("string")), "{e}");
        assert_eq!(e.line, 7);
        let e = err("[[event]]\nstring = 1\nioi = 1\nmode = \"harmonic\"\n");
        assert!(matches!(e.kind, ScoreErrorKind::HuiRequired("harmonic")), "{e}");
    }

    #[test]
    fn syntax_errors_and_duplicate_keys_are_located() {
        let e = err("[[event]]\nstring = 1\nstring = 2\nioi = 1\n");
        assert_eq!(e.line, 6, "{e}");
        assert!(e.to_string().to_lowercase().contains("duplicate"), "{e}");

        let e = parse_score("this is not toml at all", "x.toml").unwrap_err();
        assert!(matches!(e.kind, ScoreErrorKind::Syntax(_)));
        assert_eq!(e.line, 1);

        let e = err("[[event]]\nstring = 1\nioi = 1\nvelocity = 3\n");
        assert_eq!(e.line, 7, "{e}");
        assert!(e.to_string().contains("velocity"));
    }

    #[test]
    fn stopped_notes_take_hui_fen_and_defaults_apply() {
        let s = parse_score(
            &format!("{HEAD}mode = \"stopped\"\nhui = 9\n[[event]]\nstring = 7\nioi = 1\nhui = 7.6\n[[event]]\nstring = 6\nioi = 2\nmode = \"open\"\n"),
            "s.toml",
        )
        .unwrap();
        assert_eq!(s.events[0].articulation, Articulation::Stopped { hui: HuiPosition::new(7.6).unwrap() });
        assert_eq!(s.events[1].articulation, Articulation::Open);
        assert_eq!(s.ideal_onsets(), vec![0.0, 1.0]);
        assert_eq!(s.mode_summary(), "mixed");
    }

    #[test]
    fn explicit_tuning_and_kappa() {
        let s = parse_score(
            "tuning = [65, 73.4, 87.3, 98, 110, 130.8, 146.8]\nkappa = 1.5\n[[event]]\nstring = 1\nioi = 1\nfinger = \"thumb\"\n",
            "s.toml",
        )
        .unwrap();
        assert_eq!(s.tuning.0[0], 65.0);
        assert_eq!(s.ideal_onsets(), vec![0.0]);
        assert_eq!(s.kappa, 1.5);
        let e =
            parse_score("tuning = [1, 2]\n[[event]]\nstring = 1\nioi = 1\nfinger = \"thumb\"\n", "s.toml").unwrap_err();
        assert_eq!((e.line, e.col), (1, 10));
        let e = parse_score("kappa = 0\n[[event]]\nstring = 1\nioi = 1\nfinger = \"thumb\"\n", "s.toml").unwrap_err();
        assert_eq!((e.line, e.col), (1, 9));
        let e = parse_score("title = \"x\"\n", "s.toml").unwrap_err();
        assert_eq!(e.kind, ScoreErrorKind::NoEvents);
    }
}
