//! The paper's evaluation protocol (DESIGN.md section 6): align the first detection to the
//! reference start, match monotonically one-to-one within 0.25 s, count C / M / W / E, and
//! compute RMSE_t, MAE_IOI, pitch MAE and S_evt. A note the left hand reaches by sliding is an
//! event too, heard by its pitch change: slides are matched with slides, onsets with onsets.

use guqin_core::instrument::{StringId, cents};
use guqin_core::protocol::Schedule;

use crate::glide::Meant;
use serde::{Deserialize, Serialize};

pub const MATCH_WINDOW_S: f64 = 0.25;
/// A matched detection sounds the event's note when its f0 is within this of the intended pitch.
pub const NOTE_TOLERANCE_CENTS: f64 = 50.0;

/// What should have sounded.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reference {
    /// When the note should begin: its pluck, or where a slide should arrive at it.
    pub t: f64,
    pub string: StringId,
    /// The intended pitch, Hz.
    pub f0: f64,
    /// Reached by a slide, not plucked.
    pub slide: bool,
}

/// What was heard.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Heard {
    pub t: f64,
    pub string: Option<StringId>,
    pub f0: f64,
    /// A pitch change without an onset: a slide's arrival.
    pub slide: bool,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Outcome {
    Correct,
    Unmatched,
    Wrong,
}

/// Why a matched event is wrong.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum WrongBy {
    /// Another string, or none the analysis could name, sounded.
    String,
    /// The right string sounded another note (an open tone for a harmonic or a stopped note).
    Note,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EventOutcome {
    pub index: usize,
    pub string: StringId,
    pub outcome: Outcome,
    /// For a wrong event: whether the string or the note was wrong.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub wrong_by: Option<WrongBy>,
    pub onset_error_ms: Option<f64>,
    /// The heard f0 against the intended pitch, for every matched event heard on its string.
    pub pitch_error_cents: Option<f64>,
    /// For a note reached by sliding: which of the event's slides, from 1 (its time is the
    /// slide's arrival).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub slide: Option<usize>,
}

/// How a detection sounds a reference event: None when correct (DESIGN.md section 6: the right
/// string and the right note), else what was wrong.
pub fn judge(r: &Reference, h: &Heard) -> Option<WrongBy> {
    if h.string != Some(r.string) {
        Some(WrongBy::String)
    } else if cents(h.f0, r.f0).abs() > NOTE_TOLERANCE_CENTS {
        Some(WrongBy::Note)
    } else {
        None
    }
}

/// One row of the paper's Table I, plus the per-event outcomes (metrics.json `trials[]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrialMetrics {
    pub trial: usize,
    pub events: usize,
    pub correct: usize,
    pub unmatched: usize,
    pub wrong: usize,
    pub extra: usize,
    pub rmse_t_ms: Option<f64>,
    pub mae_ioi_ms: Option<f64>,
    pub pitch_mae_cents: Option<f64>,
    pub s_evt: f64,
    pub full_phrase_success: bool,
    pub gated_out: usize,
    /// Why the gated-out plucks were skipped, each reason with its count (live runs).
    #[serde(default, skip_serializing_if = "std::collections::BTreeMap::is_empty")]
    pub gated_out_reasons: std::collections::BTreeMap<String, usize>,
    pub safety_violations: usize,
    /// How late the audio node's events arrived after their acoustic onset (live runs only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub audio_event_latency_ms: Option<Latency>,
    /// Tactile gating (live runs with harmonics): from the left arm's decision to the right arm
    /// holding the open gate, and a raw query round trip between the same two processes.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gate_latency_ms: Option<Latency>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub query_rtt_ms: Option<Latency>,
    /// Each arm's command-to-motion delay (left, right), ms, as its executor measured it from
    /// its commands and the joints measured back; none where the arm moved too little to tell.
    #[serde(default, skip_serializing_if = "unmeasured")]
    pub delay_ms: [Option<f64>; 2],
    pub per_event: Vec<EventOutcome>,
    /// When the extra detections (those matched to no event) were heard, seconds on the
    /// reference's time line (after the first-onset alignment).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub extra_at_s: Vec<f64>,
    /// Against a reference recording: the mean loudness difference of the correct events, dB
    /// (what the right hand's calibration weighs beside pitch; not one of the paper's columns).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub level_mae_db: Option<f64>,
    /// The left hand's ornamented notes as heard, where the trial's sound was kept with it.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub voice: Vec<crate::voice::VoiceScore>,
}

fn unmeasured(delay_ms: &[Option<f64>; 2]) -> bool {
    delay_ms.iter().all(Option::is_none)
}

/// A latency distribution, ms.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Latency {
    pub count: usize,
    pub p50: f64,
    pub p99: f64,
    pub max: f64,
}

impl Latency {
    /// Nearest-rank percentiles of `samples_ms`; None when there are none.
    pub fn of(samples_ms: &[f64]) -> Option<Latency> {
        let v = sorted(samples_ms);
        (!v.is_empty()).then(|| Latency {
            count: v.len(),
            p50: rank(&v, 0.5),
            p99: rank(&v, 0.99),
            max: v[v.len() - 1],
        })
    }
}

fn sorted(samples: &[f64]) -> Vec<f64> {
    let mut v = samples.to_vec();
    v.sort_by(f64::total_cmp);
    v
}

/// The nearest-rank `p` percentile of sorted, non-empty `v`.
fn rank(v: &[f64], p: f64) -> f64 {
    v[((p * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1]
}

impl TrialMetrics {
    /// The size of the matched events' onset errors, |heard - reference|: (count, p50, p95), ms.
    pub fn onset_error_spread(&self) -> Option<(usize, f64, f64)> {
        let v = sorted(&self.per_event.iter().filter_map(|e| e.onset_error_ms.map(f64::abs)).collect::<Vec<_>>());
        (!v.is_empty()).then(|| (v.len(), rank(&v, 0.5), rank(&v, 0.95)))
    }
}

/// S_evt = 10 * 2C / (N + A), the event-level F1 on a 10-point scale.
pub fn s_evt(correct: usize, events: usize, accepted: usize) -> f64 {
    if events + accepted == 0 { 0.0 } else { 10.0 * 2.0 * correct as f64 / (events + accepted) as f64 }
}

/// Monotonic one-to-one matching that maximises the number of matched pairs, then the number
/// of correct ones, then closeness in time. Returns (reference index, heard index) pairs.
pub fn match_events(refs: &[Reference], heard: &[Heard], window: f64) -> Vec<(usize, usize)> {
    #[derive(Clone, Copy, PartialEq, PartialOrd)]
    struct Score(usize, usize, f64);
    let (n, m) = (refs.len(), heard.len());
    let mut dp = vec![vec![Score(0, 0, 0.0); m + 1]; n + 1];
    let mut step = vec![vec![0u8; m + 1]; n + 1]; // 1 skip ref, 2 skip heard, 3 match
    for i in 0..=n {
        for j in 0..=m {
            if i == 0 && j == 0 {
                continue;
            }
            let mut best = Score(0, 0, f64::NEG_INFINITY);
            let mut how = 0;
            if i > 0 && dp[i - 1][j] > best {
                best = dp[i - 1][j];
                how = 1;
            }
            if j > 0 && dp[i][j - 1] > best {
                best = dp[i][j - 1];
                how = 2;
            }
            if i > 0 && j > 0 {
                let dt = (heard[j - 1].t - refs[i - 1].t).abs();
                if dt <= window {
                    let p = dp[i - 1][j - 1];
                    let ok = usize::from(judge(&refs[i - 1], &heard[j - 1]).is_none());
                    let cand = Score(p.0 + 1, p.1 + ok, p.2 - dt);
                    if cand > best {
                        best = cand;
                        how = 3;
                    }
                }
            }
            dp[i][j] = best;
            step[i][j] = how;
        }
    }
    let (mut i, mut j) = (n, m);
    let mut pairs = Vec::new();
    while i > 0 || j > 0 {
        match step[i][j] {
            3 => {
                pairs.push((i - 1, j - 1));
                i -= 1;
                j -= 1;
            }
            1 => i -= 1,
            _ => j -= 1,
        }
    }
    pairs.reverse();
    pairs
}

/// `heard` on the references' time line: its first onset at their first (DESIGN.md section 6).
fn align(refs: &[Reference], heard: &[Heard]) -> Vec<Heard> {
    let shift = match (refs.iter().find(|r| !r.slide), heard.iter().find(|h| !h.slide)) {
        (Some(r), Some(h)) => r.t - h.t,
        _ => 0.0,
    };
    heard.iter().map(|h| Heard { t: h.t + shift, ..*h }).collect()
}

/// `match_events` of the onsets among themselves and of the slides among themselves (a slide
/// arrives when the next pluck may already sound: one order over both would lose one of them),
/// the pairs in reference order.
fn match_kinds(refs: &[Reference], heard: &[Heard]) -> Vec<(usize, usize)> {
    let mut pairs = Vec::new();
    for slide in [false, true] {
        let r: Vec<usize> = (0..refs.len()).filter(|&i| refs[i].slide == slide).collect();
        let mut h: Vec<usize> = (0..heard.len()).filter(|&j| heard[j].slide == slide).collect();
        h.sort_by(|a, b| heard[*a].t.total_cmp(&heard[*b].t));
        let (rr, hh): (Vec<Reference>, Vec<Heard>) =
            (r.iter().map(|&i| refs[i]).collect(), h.iter().map(|&j| heard[j]).collect());
        pairs.extend(match_events(&rr, &hh, MATCH_WINDOW_S).into_iter().map(|(i, j)| (r[i], h[j])));
    }
    pairs.sort_unstable();
    pairs
}

/// Scores one trial of a schedule: every note an event, a chord's two strings two events of the
/// same onset, each slide's note an event at its arrival (DESIGN.md section 6), each outcome
/// under the index of its score event.
pub fn evaluate_schedule(trial: usize, schedule: &Schedule, heard: &[Heard]) -> TrialMetrics {
    let mut notes: Vec<(usize, Option<usize>, Reference)> = schedule
        .events
        .iter()
        .flat_map(|e| {
            let plucked =
                e.notes().map(|(string, _, f0)| (e.index, None, Reference { t: e.t_k, string, f0, slide: false }));
            let slid = Meant::of(e).into_iter().flat_map(move |m| {
                (0..m.ornaments.slides.len()).map(move |k| {
                    let r = Reference { t: e.t_k + m.arrives(k), string: e.string, f0: m.target(k), slide: true };
                    (e.index, Some(k + 1), r)
                })
            });
            plucked.chain(slid)
        })
        .collect();
    // Within a chord, in string order, as the heard strings of one onset are matched.
    notes.sort_by(|a, b| a.2.t.total_cmp(&b.2.t).then(a.2.string.cmp(&b.2.string)));
    let refs: Vec<Reference> = notes.iter().map(|n| n.2).collect();
    let mut m = evaluate(trial, &refs, heard);
    for (outcome, (index, slide, _)) in m.per_event.iter_mut().zip(&notes) {
        (outcome.index, outcome.slide) = (*index, *slide);
    }
    m
}

/// Scores one trial against the reference.
pub fn evaluate(trial: usize, refs: &[Reference], heard: &[Heard]) -> TrialMetrics {
    let aligned = align(refs, heard);
    let mut pairs = match_kinds(refs, &aligned);
    // A chord's two strings (references of one onset) are matched by string: two strings heard
    // a moment apart in the other order swap.
    for k in 1..pairs.len() {
        let ((i, j), (i2, j2)) = (pairs[k - 1], pairs[k]);
        let by_string = |r: usize, h: usize| aligned[h].string == Some(refs[r].string);
        if refs[i].t == refs[i2].t
            && refs[i].slide == refs[i2].slide
            && !by_string(i, j)
            && by_string(i, j2)
            && by_string(i2, j)
        {
            pairs[k - 1].1 = j2;
            pairs[k].1 = j;
        }
    }
    let mut per_event: Vec<EventOutcome> = refs
        .iter()
        .enumerate()
        .map(|(i, r)| EventOutcome {
            index: i + 1,
            string: r.string,
            outcome: Outcome::Unmatched,
            wrong_by: None,
            onset_error_ms: None,
            pitch_error_cents: None,
            slide: None,
        })
        .collect();
    let (mut correct, mut wrong) = (0, 0);
    let mut sq = 0.0;
    let mut pitch = Vec::new();
    for &(i, j) in &pairs {
        let (r, h) = (refs[i], aligned[j]);
        let e = &mut per_event[i];
        e.onset_error_ms = Some((h.t - r.t) * 1e3);
        sq += (h.t - r.t).powi(2);
        if h.string == Some(r.string) {
            e.pitch_error_cents = Some(cents(h.f0, r.f0).abs());
        }
        match judge(&r, &h) {
            None => {
                correct += 1;
                e.outcome = Outcome::Correct;
                pitch.extend(e.pitch_error_cents);
            }
            Some(by) => {
                wrong += 1;
                e.outcome = Outcome::Wrong;
                e.wrong_by = Some(by);
            }
        }
    }
    let ioi: Vec<f64> = pairs
        .windows(2)
        .map(|w| {
            let (a, b) = (w[0], w[1]);
            ((aligned[b.1].t - aligned[a.1].t) - (refs[b.0].t - refs[a.0].t)).abs()
        })
        .collect();
    let mean = |v: &[f64]| (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64);
    let extra = heard.len() - pairs.len();
    let extra_at_s =
        aligned.iter().enumerate().filter(|(j, _)| pairs.iter().all(|p| p.1 != *j)).map(|(_, h)| h.t).collect();
    let n = refs.len();
    TrialMetrics {
        trial,
        events: n,
        correct,
        unmatched: n - pairs.len(),
        wrong,
        extra,
        rmse_t_ms: (!pairs.is_empty()).then(|| (sq / pairs.len() as f64).sqrt() * 1e3),
        mae_ioi_ms: mean(&ioi).map(|x| x * 1e3),
        pitch_mae_cents: mean(&pitch),
        s_evt: s_evt(correct, n, heard.len()),
        full_phrase_success: correct == n && extra == 0,
        gated_out: 0,
        gated_out_reasons: Default::default(),
        safety_violations: 0,
        audio_event_latency_ms: None,
        gate_latency_ms: None,
        query_rtt_ms: None,
        delay_ms: [None; 2],
        per_event,
        extra_at_s,
        level_mae_db: None,
        voice: Vec::new(),
    }
}

/// The mean loudness difference, dB, of the events of a trial scored as `m` that were correct,
/// `heard_db` and `reference_db` the loudness of each heard and each reference event (in the
/// order given to `evaluate`); None without a correct event.
pub fn level_mae(refs: &[Reference], reference_db: &[f64], heard: &[Heard], heard_db: &[f64]) -> Option<f64> {
    let d: Vec<f64> = match_kinds(refs, &align(refs, heard))
        .into_iter()
        .filter(|(i, j)| judge(&refs[*i], &heard[*j]).is_none())
        .map(|(i, j)| (heard_db[j] - reference_db[i]).abs())
        .collect();
    (!d.is_empty()).then(|| d.iter().sum::<f64>() / d.len() as f64)
}

/// Onset detection scored as `mir_eval.onset.f_measure` does: the largest one-to-one matching
/// of estimated to reference onsets within +-`window` s (inclusive), then precision, recall and
/// F1 (zero when either list is empty).
#[derive(Debug, Clone, PartialEq)]
pub struct OnsetScore {
    pub precision: f64,
    pub recall: f64,
    pub f_measure: f64,
    /// (reference index, estimate index) pairs.
    pub matched: Vec<(usize, usize)>,
}

/// mir_eval's onset window, s.
pub const ONSET_WINDOW_S: f64 = 0.05;

pub fn onset_f_measure(reference: &[f64], estimated: &[f64], window: f64) -> OnsetScore {
    // Maximum bipartite matching by augmenting paths (Kuhn); phrases are short.
    let near: Vec<Vec<usize>> = reference
        .iter()
        .map(|r| (0..estimated.len()).filter(|&j| (estimated[j] - r).abs() <= window).collect())
        .collect();
    let mut owner: Vec<Option<usize>> = vec![None; estimated.len()];
    fn augment(i: usize, near: &[Vec<usize>], seen: &mut [bool], owner: &mut [Option<usize>]) -> bool {
        for &j in &near[i] {
            if !seen[j] {
                seen[j] = true;
                if owner[j].is_none_or(|k| augment(k, near, seen, owner)) {
                    owner[j] = Some(i);
                    return true;
                }
            }
        }
        false
    }
    for i in 0..reference.len() {
        augment(i, &near, &mut vec![false; estimated.len()], &mut owner);
    }
    let mut matched: Vec<(usize, usize)> = owner.iter().enumerate().filter_map(|(j, i)| i.map(|i| (i, j))).collect();
    matched.sort_unstable();
    if reference.is_empty() || estimated.is_empty() {
        return OnsetScore { precision: 0.0, recall: 0.0, f_measure: 0.0, matched };
    }
    let precision = matched.len() as f64 / estimated.len() as f64;
    let recall = matched.len() as f64 / reference.len() as f64;
    let f_measure = if matched.is_empty() { 0.0 } else { 2.0 * precision * recall / (precision + recall) };
    OnsetScore { precision, recall, f_measure, matched }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn s(n: u8) -> StringId {
        StringId::new(n).unwrap()
    }

    #[test]
    fn table_one_check_vector() {
        // (C, M, W, E) -> S_evt, N = 25 (DESIGN.md section 6).
        let rows = [
            ((25, 0, 0, 0), 10.000),
            ((24, 1, 0, 0), 9.796),
            ((23, 0, 2, 1), 9.020),
            ((24, 0, 1, 0), 9.600),
            ((21, 2, 2, 0), 8.750),
            ((24, 1, 0, 1), 9.600),
            ((25, 0, 0, 1), 9.804),
        ];
        for ((c, m, w, e), want) in rows {
            // Build a trial with exactly these outcomes and score it through the matcher.
            let refs: Vec<Reference> = (0..25)
                .map(|i| Reference { t: i as f64, string: s(1 + (i % 7) as u8), f0: 100.0, slide: false })
                .collect();
            let mut heard = Vec::new();
            for (i, r) in refs.iter().enumerate() {
                if i < c {
                    heard.push(Heard { t: r.t, string: Some(r.string), f0: 100.0, slide: false });
                } else if i < c + w {
                    let other = s(1 + ((r.string.number() as usize) % 7) as u8);
                    heard.push(Heard { t: r.t, string: Some(other), f0: 100.0, slide: false });
                }
            }
            assert_eq!(heard.len(), c + w);
            for k in 0..e {
                heard.push(Heard { t: 24.0 + 0.6 + 0.1 * k as f64, string: Some(s(1)), f0: 100.0, slide: false });
            }
            let t = evaluate(1, &refs, &heard);
            assert_eq!((t.correct, t.unmatched, t.wrong, t.extra), (c, m, w, e));
            assert_eq!(t.extra_at_s.len(), e, "when each extra was heard");
            assert!((t.s_evt - want).abs() < 5e-4, "{:?}: {} vs {want}", (c, m, w, e), t.s_evt);
            assert_eq!(t.full_phrase_success, c == 25 && e == 0);
        }
    }

    /// `synthetic::sliding_note` with string 3 plucked open as its slide arrives,
    /// scored with its pluck, its slide heard `slide` (s after the pluck, Hz) and string 3 heard
    /// 5 ms after its pluck.
    fn sliding_trial(slide: Option<(f64, f64)>) -> TrialMetrics {
        let mut schedule = crate::synthetic::sliding_note();
        schedule.events.push(fixtures_open(2, 3, 1.1));
        let e = &schedule.events[0];
        let mut heard = vec![Heard { t: e.t_k, string: Some(e.string), f0: e.expected_f0, slide: false }];
        heard.push(Heard { t: 1.105, string: Some(s(3)), f0: schedule.events[1].expected_f0, slide: false });
        heard.extend(slide.map(|(t, f0)| Heard { t: e.t_k + t, string: Some(e.string), f0, slide: true }));
        evaluate_schedule(1, &schedule, &heard)
    }

    fn fixtures_open(index: usize, string: u8, t: f64) -> guqin_core::protocol::ScheduledEvent {
        guqin_core::protocol::fixtures::event(index, string, guqin_core::instrument::Articulation::Open, t)
    }

    #[test]
    fn a_slide_s_note_is_an_event_of_its_own_matched_only_by_a_slide() {
        let target = {
            let e = &crate::synthetic::sliding_note().events[0];
            crate::glide::Meant::of(e).unwrap().target(0)
        };
        // Heard arriving 10 ms late, after string 3's onset: matched all the same.
        let arrives = Meant::of(&crate::synthetic::sliding_note().events[0]).unwrap().arrives(0);
        let m = sliding_trial(Some((arrives + 0.01, target)));
        assert_eq!((m.events, m.correct, m.extra), (3, 3, 0), "{m:?}");
        let slid = m.per_event.iter().find(|o| o.slide == Some(1)).unwrap();
        assert_eq!(slid.index, 1, "under its score event");
        assert!((slid.onset_error_ms.unwrap() - 10.0).abs() < 1e-6, "{slid:?}");
        // Not heard: one unmatched, the pluck's onset no stand-in for it.
        let m = sliding_trial(None);
        assert_eq!((m.events, m.correct, m.unmatched, m.extra), (3, 2, 1, 0), "{m:?}");
        assert_eq!(m.per_event.iter().find(|o| o.outcome == Outcome::Unmatched).unwrap().slide, Some(1));
        // Slid to the wrong note: wrong by note.
        let m = sliding_trial(Some((arrives, target * 1.1)));
        assert_eq!((m.correct, m.wrong), (2, 1), "{m:?}");
        assert_eq!(m.per_event.iter().find(|o| o.outcome == Outcome::Wrong).unwrap().wrong_by, Some(WrongBy::Note));
    }

    /// String 5 at 0 s, a chord of strings 1 and 6 at 1 s, string 3 at 2 s; each heard `heard`
    /// (string, s after its event) plus what the chord is heard as, scored.
    fn chord_trial(chord: &[(u8, f64)]) -> TrialMetrics {
        use guqin_core::instrument::Articulation;
        use guqin_core::protocol::{ScheduledChordNote, fixtures};
        let mut with = fixtures::event(2, 1, Articulation::Open, 1.0);
        with.with = Some(ScheduledChordNote {
            string: s(6),
            articulation: Articulation::Open,
            score_finger: None,
            finger: guqin_core::score::Finger::Middle,
            expected_f0: 130.8,
        });
        let events =
            vec![fixtures::event(1, 5, Articulation::Open, 0.0), with, fixtures::event(3, 3, Articulation::Open, 2.0)];
        let schedule = fixtures::schedule(events, 0.0, 3.0);
        let f0 = |n: u8| {
            let e = schedule.events.iter().flat_map(|e| e.notes()).find(|(string, _, _)| *string == s(n));
            e.map_or(100.0, |(_, _, f0)| f0)
        };
        let mut heard = vec![Heard { t: 0.0, string: Some(s(5)), f0: f0(5), slide: false }];
        heard.extend(chord.iter().map(|&(n, dt)| Heard { t: 1.0 + dt, string: Some(s(n)), f0: f0(n), slide: false }));
        heard.push(Heard { t: 2.0, string: Some(s(3)), f0: f0(3), slide: false });
        heard.sort_by(|a, b| a.t.total_cmp(&b.t));
        evaluate_schedule(1, &schedule, &heard)
    }

    #[test]
    fn a_chords_strings_are_scored_as_events_of_one_onset_matched_by_string() {
        let counts = |m: &TrialMetrics| (m.events, m.correct, m.unmatched, m.wrong, m.extra);
        assert_eq!(counts(&chord_trial(&[(1, 0.0), (6, 0.002)])), (4, 4, 0, 0, 0), "both strings heard");
        assert_eq!(counts(&chord_trial(&[(6, 0.0), (1, 0.003)])), (4, 4, 0, 0, 0), "heard in the other order");
        let missing = chord_trial(&[(6, 0.0)]);
        assert_eq!(counts(&missing), (4, 3, 1, 0, 0), "one string missing");
        let lost: Vec<(usize, u8, Outcome)> =
            missing.per_event.iter().map(|e| (e.index, e.string.number(), e.outcome)).collect();
        assert!(lost.contains(&(2, 1, Outcome::Unmatched)) && lost.contains(&(2, 6, Outcome::Correct)), "{lost:?}");
        assert_eq!(counts(&chord_trial(&[(1, 0.0), (6, 0.002), (4, 0.004)])), (4, 4, 0, 0, 1), "a third string");
        assert!(!chord_trial(&[(1, 0.0), (6, 0.002), (4, 0.004)]).full_phrase_success);
    }

    #[test]
    fn the_right_string_sounding_the_wrong_note_is_wrong_by_note() {
        let open = 146.83;
        // Event 1 a harmonic at hui 7 (the octave), event 2 stopped at hui 9 (a fifth), event 3
        // stopped 40 cents sharp of its note: the first two heard as the open string.
        let refs = [(0.0, 2.0 * open), (1.0, 1.5 * open), (2.0, 1.5 * open)].map(|(t, f0)| Reference {
            t,
            string: s(7),
            f0,
            slide: false,
        });
        let sharp = 1.5 * open * 2f64.powf(40.0 / 1200.0);
        let heard =
            [(0.0, open), (1.0, open), (2.0, sharp)].map(|(t, f0)| Heard { t, string: Some(s(7)), f0, slide: false });
        let m = evaluate(1, &refs, &heard);
        assert_eq!((m.correct, m.unmatched, m.wrong, m.extra), (1, 0, 2, 0), "{m:?}");
        let by: Vec<Option<WrongBy>> = m.per_event.iter().map(|e| e.wrong_by).collect();
        assert_eq!(by, [Some(WrongBy::Note), Some(WrongBy::Note), None]);
        assert!((m.per_event[0].pitch_error_cents.unwrap() - 1200.0).abs() < 1e-9);
        assert!((m.pitch_mae_cents.unwrap() - 40.0).abs() < 1e-9, "the pitch MAE is over the correct events");
        // Another string is wrong by string.
        let m = evaluate(1, &refs[..1], &[Heard { t: 0.0, string: Some(s(6)), f0: 2.0 * open, slide: false }]);
        assert_eq!(m.per_event[0].wrong_by, Some(WrongBy::String));
        let json = serde_json::to_value(&m.per_event[0]).unwrap();
        assert_eq!(json["wrong_by"], "string");
    }

    #[test]
    fn the_level_error_is_taken_over_the_correct_events_after_alignment() {
        let refs: Vec<Reference> =
            (0..3).map(|i| Reference { t: i as f64, string: s(3 + i as u8), f0: 100.0, slide: false }).collect();
        // Heard 1 s late; the second event on the wrong string (left out), the others 2 and
        // 4 dB quieter.
        let heard: Vec<Heard> = [3u8, 6, 5]
            .iter()
            .enumerate()
            .map(|(i, n)| Heard { t: i as f64 + 1.0, string: Some(s(*n)), f0: 100.0, slide: false })
            .collect();
        let mae = level_mae(&refs, &[-20.0, -20.0, -20.0], &heard, &[-22.0, -30.0, -24.0]).unwrap();
        assert!((mae - 3.0).abs() < 1e-12, "{mae}");
        assert_eq!(level_mae(&refs, &[-20.0; 3], &[], &[]), None);
    }

    #[test]
    fn alignment_timing_and_pitch_errors() {
        let refs: Vec<Reference> =
            (0..4).map(|i| Reference { t: i as f64 * 0.5, string: s(3), f0: 100.0, slide: false }).collect();
        // Heard 2 s late overall, with +10 ms on the third onset and 10 cents sharp.
        let sharp = 100.0 * 2f64.powf(10.0 / 1200.0);
        let heard: Vec<Heard> = (0..4)
            .map(|i| Heard {
                t: 2.0 + i as f64 * 0.5 + if i == 2 { 0.01 } else { 0.0 },
                string: Some(s(3)),
                f0: sharp,
                slide: false,
            })
            .collect();
        let t = evaluate(1, &refs, &heard);
        assert_eq!(t.correct, 4);
        assert!((t.rmse_t_ms.unwrap() - 5.0).abs() < 1e-6, "sqrt(100/4) = 5 ms");
        assert!((t.mae_ioi_ms.unwrap() - 20.0 / 3.0).abs() < 1e-6);
        assert!((t.pitch_mae_cents.unwrap() - 10.0).abs() < 1e-9);
        assert_eq!(t.per_event[2].onset_error_ms.map(|x| x.round()), Some(10.0));
    }

    #[test]
    fn latency_percentiles_by_nearest_rank() {
        let l = Latency::of(&(1..=100).rev().map(f64::from).collect::<Vec<_>>()).unwrap();
        assert_eq!((l.count, l.p50, l.p99, l.max), (100, 50.0, 99.0, 100.0));
        assert_eq!(Latency::of(&[7.0]).unwrap().p99, 7.0);
        assert!(Latency::of(&[]).is_none());
    }

    #[test]
    fn onset_f_measure_as_mir_eval() {
        // mir_eval.onset.f_measure([0.1, 0.5, 1.0], [0.12, 0.48, 0.52, 2.0], window=0.05)
        // = (F 0.5714, P 0.5, R 0.6667): one estimate per reference, 0.05 inclusive.
        let s = onset_f_measure(&[0.1, 0.5, 1.0], &[0.12, 0.48, 0.52, 2.0], 0.05);
        assert_eq!(s.matched.len(), 2);
        assert!((s.precision - 0.5).abs() < 1e-12 && (s.recall - 2.0 / 3.0).abs() < 1e-12);
        assert!((s.f_measure - 4.0 / 7.0).abs() < 1e-12);
        // Greedy nearest-first would give one match here; the maximum matching gives two.
        assert_eq!(onset_f_measure(&[1.0, 1.06], &[1.03, 1.1], 0.05).matched, vec![(0, 0), (1, 1)]);
        assert_eq!(onset_f_measure(&[], &[1.0], 0.05).f_measure, 0.0);
        assert_eq!(onset_f_measure(&[0.5], &[0.56], 0.05).f_measure, 0.0, "outside the window");
    }

    #[test]
    fn matching_is_monotonic_and_windowed() {
        let refs = [0.0, 1.0, 2.0].map(|t| Reference { t, string: s(1), f0: 1.0, slide: false });
        let heard = [0.0, 2.1, 1.9, 5.0].map(|t| Heard { t, string: Some(s(1)), f0: 1.0, slide: false });
        let pairs = match_events(&refs, &heard, 0.25);
        assert!(pairs.windows(2).all(|w| w[0].0 < w[1].0 && w[0].1 < w[1].1));
        assert_eq!(pairs.len(), 2, "one of 2.1/1.9 can match 2.0, nothing near 1.0: {pairs:?}");
        let t = evaluate(1, &refs, &[]);
        assert_eq!((t.correct, t.unmatched, t.extra), (0, 3, 0));
        assert_eq!(t.s_evt, 0.0);
    }
}
