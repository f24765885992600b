//! A repertoire run as files: one row per phrase (what it asks of the rig, the kappa it played
//! at, its Table-I row, or why it did not play), totals per piece and overall, and how often each
//! technique's notes went wrong; `repertoire.json`, `repertoire.md` and `repertoire.html`.

use std::collections::BTreeMap;
use std::fmt::Write as _;

use audio::eval::{Outcome, TrialMetrics};
use guqin_core::instrument::Articulation;
use guqin_core::protocol::Schedule;
use guqin_core::score::Score;
use serde::{Deserialize, Serialize};

/// What a phrase asks of the rig: its notes (a chord's two count two), chords, harmonics and
/// stopped notes.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Asks {
    pub notes: usize,
    pub chords: usize,
    pub harmonics: usize,
    pub stopped: usize,
}

impl Asks {
    pub fn of(score: &Score) -> Asks {
        let notes = || score.events.iter().flat_map(|e| e.notes());
        Asks {
            notes: notes().count(),
            chords: score.events.iter().filter(|e| e.with.is_some()).count(),
            harmonics: notes().filter(|(_, a)| matches!(a, Articulation::Harmonic { .. })).count(),
            stopped: notes().filter(|(_, a)| matches!(a, Articulation::Stopped { .. })).count(),
        }
    }
}

/// The technique a note is counted under: a chord's either string `chord`, else `open`,
/// `harmonic hui N` or `stopped`.
pub fn technique(chord: bool, articulation: Articulation) -> String {
    match (chord, articulation) {
        (true, _) => "chord".into(),
        (false, Articulation::Open) => "open".into(),
        (false, Articulation::Harmonic { hui }) => format!("harmonic hui {hui}"),
        (false, Articulation::Stopped { .. }) => "stopped".into(),
    }
}

/// Each scored note of a trial of `schedule` by technique: (notes, correct). A note reached by
/// sliding counts under `slide`.
pub fn by_technique(schedule: &Schedule, metrics: &TrialMetrics) -> BTreeMap<String, (usize, usize)> {
    let mut counts: BTreeMap<String, (usize, usize)> = BTreeMap::new();
    for o in &metrics.per_event {
        let Some(e) = schedule.events.iter().find(|e| e.index == o.index) else { continue };
        let articulation = match e.with {
            Some(w) if w.string == o.string => w.articulation,
            _ => e.articulation,
        };
        let name = if o.slide.is_some() { "slide".into() } else { technique(e.with.is_some(), articulation) };
        let c = counts.entry(name).or_default();
        c.0 += 1;
        c.1 += usize::from(o.outcome == Outcome::Correct);
    }
    counts
}

/// How a played phrase went (its run folder holds the whole metrics.json).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Played {
    /// The phrase's run folder, relative to the repertoire's.
    pub run: String,
    pub events: usize,
    pub correct: usize,
    pub unmatched: usize,
    pub wrong: usize,
    pub extra: usize,
    pub gated_out: usize,
    pub s_evt: f64,
    pub full_phrase_success: bool,
    pub rmse_t_ms: Option<f64>,
    pub pitch_mae_cents: Option<f64>,
    /// Notes and correct notes by technique.
    pub techniques: BTreeMap<String, (usize, usize)>,
}

impl Played {
    pub fn of(run: String, schedule: &Schedule, m: &TrialMetrics) -> Played {
        Played {
            run,
            events: m.events,
            correct: m.correct,
            unmatched: m.unmatched,
            wrong: m.wrong,
            extra: m.extra,
            gated_out: m.gated_out,
            s_evt: m.s_evt,
            full_phrase_success: m.full_phrase_success,
            rmse_t_ms: m.rmse_t_ms,
            pitch_mae_cents: m.pitch_mae_cents,
            techniques: by_technique(schedule, m),
        }
    }
}

/// Where a phrase stopped short of playing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Stage {
    /// The score or the MusicXML did not come in.
    Import,
    /// The planner refused it (with the event and the bound).
    Plan,
    /// The run failed.
    Run,
}

/// One phrase of the repertoire (repertoire.json `phrases`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Phrase {
    pub file: String,
    pub piece: String,
    pub asks: Asks,
    /// The kappa it played at.
    pub kappa: Option<f64>,
    pub played: Option<Played>,
    /// Why it did not play.
    pub refused: Option<(Stage, String)>,
}

/// The totals of some phrases (a piece's, or all of them).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Totals {
    pub name: String,
    pub phrases: usize,
    pub played: usize,
    pub events: usize,
    pub correct: usize,
    pub full_phrase_success: usize,
}

impl Totals {
    fn of<'a>(name: &str, phrases: impl IntoIterator<Item = &'a Phrase>) -> Totals {
        let mut t = Totals { name: name.to_owned(), ..Totals::default() };
        for p in phrases {
            t.phrases += 1;
            if let Some(r) = &p.played {
                t.played += 1;
                t.events += r.events;
                t.correct += r.correct;
                t.full_phrase_success += usize::from(r.full_phrase_success);
            }
        }
        t
    }

    /// Correct events of the events played, percent.
    pub fn correct_percent(&self) -> f64 {
        if self.events == 0 { 0.0 } else { 100.0 * self.correct as f64 / self.events as f64 }
    }
}

/// One technique's notes over the repertoire.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TechniqueRow {
    pub technique: String,
    pub notes: usize,
    pub correct: usize,
}

impl TechniqueRow {
    pub fn wrong_share(&self) -> f64 {
        if self.notes == 0 { 0.0 } else { (self.notes - self.correct) as f64 / self.notes as f64 }
    }
}

/// `repertoire.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Repertoire {
    pub seed: u64,
    /// The primitives it played with.
    pub calibration: String,
    pub phrases: Vec<Phrase>,
    pub pieces: Vec<Totals>,
    pub overall: Totals,
    /// Techniques, the most often wrong first.
    pub techniques: Vec<TechniqueRow>,
}

impl Repertoire {
    pub fn of(seed: u64, calibration: String, phrases: Vec<Phrase>) -> Repertoire {
        let mut names: Vec<&str> = phrases.iter().map(|p| p.piece.as_str()).collect();
        names.dedup();
        let mut seen = std::collections::BTreeSet::new();
        names.retain(|n| seen.insert(*n));
        let pieces = names.iter().map(|n| Totals::of(n, phrases.iter().filter(|p| p.piece == *n))).collect();
        let mut techniques: BTreeMap<String, (usize, usize)> = BTreeMap::new();
        for (t, (n, c)) in phrases.iter().filter_map(|p| p.played.as_ref()).flat_map(|r| &r.techniques) {
            let e = techniques.entry(t.clone()).or_default();
            e.0 += n;
            e.1 += c;
        }
        let mut techniques: Vec<TechniqueRow> = techniques
            .into_iter()
            .map(|(technique, (notes, correct))| TechniqueRow { technique, notes, correct })
            .collect();
        techniques.sort_by(|a, b| b.wrong_share().total_cmp(&a.wrong_share()).then(b.notes.cmp(&a.notes)));
        Repertoire { seed, calibration, overall: Totals::of("all", &phrases), pieces, phrases, techniques }
    }

    /// The one-line summary a lab would quote.
    pub fn headline(&self) -> String {
        let o = &self.overall;
        format!(
            "{} pieces, {} phrases ({} played): {} of {} events correct ({:.1}%), {} full phrases",
            self.pieces.len(),
            o.phrases,
            o.played,
            o.correct,
            o.events,
            o.correct_percent(),
            o.full_phrase_success
        )
    }

    /// `repertoire.md`.
    pub fn markdown(&self) -> String {
        let ms = |v: Option<f64>| v.map_or("-".to_owned(), |v| format!("{v:.1}"));
        let mut s = format!("# Repertoire\n\n{} (seed {}, {}).\n\n", self.headline(), self.seed, self.calibration);
        s += "| phrase | notes | chords | harmonics | stopped | kappa | C | M | W | E | S_evt | full | RMSE_t ms | pitch MAE c |\n";
        s += "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n";
        for p in &self.phrases {
            let a = p.asks;
            let kappa = p.kappa.map_or("-".to_owned(), |k| format!("{k:.3}"));
            let _ =
                write!(s, "| {} | {} | {} | {} | {} | {kappa} |", p.file, a.notes, a.chords, a.harmonics, a.stopped);
            match (&p.played, &p.refused) {
                (Some(r), _) => {
                    let full = if r.full_phrase_success { "yes" } else { "no" };
                    let _ = writeln!(
                        s,
                        " {} | {} | {} | {} | {:.3} | {full} | {} | {} |",
                        r.correct,
                        r.unmatched,
                        r.wrong,
                        r.extra,
                        r.s_evt,
                        ms(r.rmse_t_ms),
                        ms(r.pitch_mae_cents)
                    );
                }
                (None, Some((stage, reason))) => {
                    let reason = reason.replace('|', "/");
                    let _ = writeln!(s, " {stage:?} refused: {reason} ||||||||");
                }
                (None, None) => s += " ||||||||\n",
            }
        }
        s += "\n## Totals\n\n| piece | phrases | played | events | correct | % | full phrases |\n|---|---|---|---|---|---|---|\n";
        for t in self.pieces.iter().chain([&self.overall]) {
            let _ = writeln!(
                s,
                "| {} | {} | {} | {} | {} | {:.1} | {} |",
                t.name,
                t.phrases,
                t.played,
                t.events,
                t.correct,
                t.correct_percent(),
                t.full_phrase_success
            );
        }
        s += "\n## By technique (most often wrong first)\n\n| technique | notes | correct | not correct |\n|---|---|---|---|\n";
        for t in &self.techniques {
            let _ = writeln!(s, "| {} | {} | {} | {:.1}% |", t.technique, t.notes, t.correct, 100.0 * t.wrong_share());
        }
        s
    }

    /// `repertoire.html`: the tables, and a bar per technique of its share of notes not correct.
    pub fn html(&self) -> String {
        let (bar_h, width, label_w) = (22.0, 640.0, 150.0);
        let height = bar_h * self.techniques.len() as f64 + 30.0;
        let mut svg = format!(
            "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{width}\" height=\"{height}\" font-family=\"sans-serif\" font-size=\"12\">"
        );
        for (k, t) in self.techniques.iter().enumerate() {
            let y = 10.0 + bar_h * k as f64;
            let w = (width - label_w - 120.0) * t.wrong_share();
            let _ = write!(
                svg,
                "<text x=\"{}\" y=\"{}\" text-anchor=\"end\">{}</text><rect x=\"{label_w}\" y=\"{y}\" width=\"{w:.1}\" height=\"{}\" fill=\"#d9534f\"/>\
                 <text x=\"{:.1}\" y=\"{}\">{:.1}% of {}</text>",
                label_w - 6.0,
                y + 15.0,
                escape(&t.technique),
                bar_h - 6.0,
                label_w + w + 6.0,
                y + 15.0,
                100.0 * t.wrong_share(),
                t.notes
            );
        }
        svg += "</svg>";
        format!(
            "<!doctype html><html><head><meta charset=\"utf-8\"><title>Repertoire</title></head><body>\
             <h1>Repertoire</h1><p>{}</p><h2>Notes not correct, by technique</h2>{svg}<pre>{}</pre></body></html>\n",
            escape(&self.headline()),
            escape(&self.markdown())
        )
    }
}

fn escape(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;")
}

#[cfg(test)]
mod tests {
    use super::*;
    use audio::eval::EventOutcome;
    use guqin_core::instrument::StringId;
    use guqin_core::protocol::{ScheduledChordNote, fixtures};
    use guqin_core::score::Finger;

    fn outcome(index: usize, string: u8, outcome: Outcome) -> EventOutcome {
        EventOutcome {
            index,
            string: StringId::new(string).unwrap(),
            outcome,
            wrong_by: None,
            onset_error_ms: None,
            pitch_error_cents: None,
            slide: None,
        }
    }

    #[test]
    fn each_note_is_counted_under_its_technique_a_chords_two_under_chord() {
        let mut chord = fixtures::event(2, 1, Articulation::Open, 1.0);
        chord.with = Some(ScheduledChordNote {
            string: StringId::new(6).unwrap(),
            articulation: Articulation::Open,
            score_finger: Some(Finger::Middle),
            finger: Finger::Middle,
            expected_f0: 130.0,
        });
        let events = vec![fixtures::event(1, 5, Articulation::Harmonic { hui: 7 }, 0.0), chord];
        let schedule = fixtures::schedule(events, 0.0, 2.0);
        let metrics = TrialMetrics {
            per_event: vec![
                outcome(1, 5, Outcome::Correct),
                outcome(2, 1, Outcome::Correct),
                outcome(2, 6, Outcome::Unmatched),
            ],
            ..audio::eval::evaluate_schedule(1, &schedule, &[])
        };
        let t = by_technique(&schedule, &metrics);
        assert_eq!(t.get("harmonic hui 7"), Some(&(1, 1)));
        assert_eq!(t.get("chord"), Some(&(2, 1)));
        assert_eq!(t.len(), 2);
    }

    #[test]
    fn totals_add_up_per_piece_and_overall_and_the_most_often_wrong_technique_comes_first() {
        let played = |correct, techniques: &[(&str, (usize, usize))]| Played {
            run: "r".into(),
            events: 10,
            correct,
            unmatched: 10 - correct,
            wrong: 0,
            extra: 0,
            gated_out: 0,
            s_evt: 0.0,
            full_phrase_success: correct == 10,
            rmse_t_ms: None,
            pitch_mae_cents: None,
            techniques: techniques.iter().map(|(k, v)| ((*k).to_owned(), *v)).collect(),
        };
        let phrase = |file: &str, piece: &str, played: Option<Played>| Phrase {
            file: file.into(),
            piece: piece.into(),
            asks: Asks::default(),
            kappa: Some(1.0),
            refused: played.is_none().then(|| (Stage::Plan, "event 3: too fast".to_owned())),
            played,
        };
        let r = Repertoire::of(
            1,
            "nominal".into(),
            vec![
                phrase("a_1", "a", Some(played(10, &[("open", (10, 10))]))),
                phrase("a_2", "a", Some(played(8, &[("open", (6, 6)), ("chord", (4, 2))]))),
                phrase("b_1", "b", None),
            ],
        );
        assert_eq!(r.pieces.len(), 2);
        assert_eq!((r.pieces[0].phrases, r.pieces[0].events, r.pieces[0].correct), (2, 20, 18));
        assert_eq!((r.overall.phrases, r.overall.played, r.overall.full_phrase_success), (3, 2, 1));
        assert_eq!(r.techniques[0].technique, "chord");
        assert_eq!((r.techniques[1].notes, r.techniques[1].correct), (16, 16));
        let md = r.markdown();
        assert!(md.contains("| b_1 |") && md.contains("Plan refused: event 3: too fast"), "{md}");
        assert!(r.headline().starts_with("2 pieces, 3 phrases (2 played): 18 of 20 events correct (90.0%)"));
    }
}
