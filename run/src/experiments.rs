//! The experiments as records (`table1.json`, `hold-sweep.json`, `transfer.json`), Table I and Fig. 5.

use std::path::{Path, PathBuf};

use audio::eval::{Outcome, TrialMetrics};
use serde::{Deserialize, Serialize};

use crate::records::Summary;

/// One benchmark mode: its name in Table I, the trial prefix, the score file.
pub struct Mode {
    pub name: &'static str,
    pub prefix: &'static str,
    pub score: PathBuf,
}

/// The benchmark phrase in both modes, from the scores folder.
pub fn benchmark_modes(scores: &Path) -> [Mode; 2] {
    [
        Mode { name: "Open", prefix: "O", score: scores.join("cang-hai-xiao-open.toml") },
        Mode { name: "H7", prefix: "H", score: scores.join("cang-hai-xiao-h7.toml") },
    ]
}

/// The whole of `table1.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Table1 {
    pub modes: Vec<ModeResult>,
}

/// What Table I says about one mode: every trial's recording scored against the reference
/// template by the paper's protocol (first onsets aligned, pitch against the template's), and
/// the live metrics against the schedule beside them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModeResult {
    pub mode: String,
    pub score: String,
    pub reference: String,
    pub trials: Vec<TrialMetrics>,
    pub average: Average,
    pub live: Vec<TrialMetrics>,
}

/// The "Avg." row: correctness over every event, mean M/W/E per trial, mean and standard
/// deviation of the timing, pitch and S_evt columns over the trials that have them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Average {
    pub event_correctness: f64,
    pub unmatched: f64,
    pub wrong: f64,
    pub extra: f64,
    pub rmse_t_ms: Option<(f64, f64)>,
    pub mae_ioi_ms: Option<(f64, f64)>,
    pub pitch_mae_cents: Option<(f64, f64)>,
    pub s_evt: (f64, f64),
    pub full_phrase_success: String,
    pub level_mae_db: Option<(f64, f64)>,
}

pub fn average(trials: &[TrialMetrics]) -> Average {
    let n = trials.len().max(1) as f64;
    let col =
        |f: fn(&TrialMetrics) -> Option<f64>| crate::stats::mean_sd(&trials.iter().filter_map(f).collect::<Vec<_>>());
    let sum = |f: fn(&TrialMetrics) -> usize| trials.iter().map(f).sum::<usize>() as f64;
    Average {
        event_correctness: sum(|t| t.correct) / sum(|t| t.events).max(1.0),
        unmatched: sum(|t| t.unmatched) / n,
        wrong: sum(|t| t.wrong) / n,
        extra: sum(|t| t.extra) / n,
        rmse_t_ms: col(|t| t.rmse_t_ms),
        mae_ioi_ms: col(|t| t.mae_ioi_ms),
        pitch_mae_cents: col(|t| t.pitch_mae_cents),
        s_evt: col(|t| Some(t.s_evt)).unwrap_or((0.0, 0.0)),
        full_phrase_success: Summary::of(trials).full_phrase_success,
        level_mae_db: col(|t| t.level_mae_db),
    }
}

/// Table I as markdown, the paper's columns.
pub fn table1_markdown(modes: &[(&Mode, &ModeResult)]) -> String {
    let opt = |v: Option<f64>| v.map_or_else(|| "-".to_owned(), |x| format!("{x:.2}"));
    let pm = |v: Option<(f64, f64)>| v.map_or_else(|| "-".to_owned(), |(m, s)| format!("{m:.2} ± {s:.2}"));
    let mut out = String::from(
        "| Mode | Trial | Correct | M/W/E | RMSE_t (ms) | MAE_IOI (ms) | Pitch MAE (cent) | S_evt / 10 | Full phrase | Level MAE (dB) |\n|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for (mode, r) in modes {
        for t in &r.trials {
            out += &format!(
                "| {} | {}{} | {}/{} | {}/{}/{} | {} | {} | {} | {:.3} | {} | {} |\n",
                mode.name,
                mode.prefix,
                t.trial,
                t.correct,
                t.events,
                t.unmatched,
                t.wrong,
                t.extra,
                opt(t.rmse_t_ms),
                opt(t.mae_ioi_ms),
                opt(t.pitch_mae_cents),
                t.s_evt,
                if t.full_phrase_success { "yes" } else { "no" },
                opt(t.level_mae_db)
            );
        }
        let a = &r.average;
        out += &format!(
            "| **{} Avg.** | - | **{:.1} %** | {:.1}/{:.1}/{:.1} | {} | {} | {} | {} | {} | {} |\n",
            mode.name,
            a.event_correctness * 100.0,
            a.unmatched,
            a.wrong,
            a.extra,
            pm(a.rmse_t_ms),
            pm(a.mae_ioi_ms),
            pm(a.pitch_mae_cents),
            pm(Some(a.s_evt)),
            a.full_phrase_success,
            pm(a.level_mae_db)
        );
    }
    out
}

/// Every event of every trial as a cell coloured by its outcome (the paper's Fig. 5 rows), the
/// trial's extra detections beside it.
pub fn outcome_grid(mode: &Mode, trials: &[TrialMetrics]) -> String {
    let events = trials.iter().map(|t| t.per_event.len()).max().unwrap_or(0);
    let (cell, left, top) = (24.0, 60.0, 40.0);
    let width = left + cell * events as f64 + 90.0;
    let height = top + cell * trials.len() as f64 + 40.0;
    let mut body = format!(
        "<text x=\"{left}\" y=\"24\">{}: correct green, wrong string orange, unmatched red</text>\n",
        mode.name
    );
    for (row, t) in trials.iter().enumerate() {
        let y = top + cell * row as f64;
        body += &format!("<text x=\"10\" y=\"{:.0}\">{}{}</text>\n", y + 16.0, mode.prefix, t.trial);
        for e in &t.per_event {
            let color = match e.outcome {
                Outcome::Correct => "#27ae60",
                Outcome::Wrong => "#e67e22",
                Outcome::Unmatched => "#c0392b",
            };
            let x = left + cell * (e.index - 1) as f64;
            body += &format!(
                "<rect class=\"event\" x=\"{x:.0}\" y=\"{y:.0}\" width=\"{:.0}\" height=\"{:.0}\" fill=\"{color}\"><title>{}{} event {} (string {}): {:?}</title></rect>\n",
                cell - 2.0,
                cell - 2.0,
                mode.prefix,
                t.trial,
                e.index,
                e.string,
                e.outcome
            );
        }
        body += &format!(
            "<text x=\"{:.0}\" y=\"{:.0}\">E {}</text>\n",
            left + cell * events as f64 + 8.0,
            y + 16.0,
            t.extra
        );
    }
    for k in (1..=events).filter(|k| k % 5 == 0 || *k == 1) {
        body += &format!(
            "<text x=\"{:.0}\" y=\"{:.0}\" text-anchor=\"middle\">{k}</text>\n",
            left + cell * (k as f64 - 0.5),
            top + cell * trials.len() as f64 + 18.0
        );
    }
    format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{width:.0}\" height=\"{height:.0}\" font-family=\"sans-serif\" font-size=\"13\">\n{body}</svg>\n"
    )
}

/// One commanded hold of the sweep: every event's outcome and the pitch it sounded against the
/// harmonic's (`hold-sweep.json` is one per hold, in the order commanded).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HoldResult {
    pub hold_ms: f64,
    pub events: usize,
    pub correct: usize,
    /// Per event, the level of the octave over that of the open fundamental, dB, 0.2-0.5 s
    /// after the pluck: a harmonic leaves the octave (well above 0), an open tone the
    /// fundamental (below 0). The pitch tracker alone cannot tell them apart: the open string's
    /// octave partial is where the harmonic's pitch is.
    pub octave_over_fundamental_db: Vec<f64>,
}

/// How a phrase played with another right hand relates to the score's own timing
/// (`transfer.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Transfer {
    pub right_hand: String,
    /// The kappa the slower hand needed.
    pub kappa: f64,
    /// Correct events over all events, over the trials, and whether every trial's correct
    /// events sounded in the score's order.
    pub accepted: usize,
    pub events: usize,
    pub in_order: bool,
    /// t_hat = a t_ref + b over every correct event of every trial, with R^2 and the residuals'
    /// RMS.
    pub a: f64,
    pub b: f64,
    pub r2: f64,
    pub residual_rmse_ms: f64,
    pub trials: Vec<TrialMetrics>,
}

#[cfg(test)]
mod tests {
    use super::*;
    use audio::eval::{Heard, Reference, evaluate};
    use guqin_core::instrument::StringId;
    use serde::de::DeserializeOwned;

    fn round_trip<T: Serialize + DeserializeOwned + PartialEq + std::fmt::Debug>(record: &T) {
        let text = serde_json::to_string_pretty(record).unwrap();
        assert_eq!(&serde_json::from_str::<T>(&text).unwrap(), record, "{text}");
    }

    fn trial(n: usize, miss: bool) -> TrialMetrics {
        let s = StringId::new(3).unwrap();
        let refs: Vec<Reference> =
            (0..5).map(|i| Reference { t: i as f64, string: s, f0: 220.0, slide: false }).collect();
        let heard: Vec<Heard> = refs
            .iter()
            .skip(usize::from(miss))
            .map(|r| Heard { t: r.t + 0.004, string: Some(s), f0: 221.0, slide: false })
            .collect();
        evaluate(n, &refs, &heard)
    }

    #[test]
    fn the_average_row_and_the_markdown_follow_the_trials() {
        let trials = vec![trial(1, false), trial(2, true)];
        let a = average(&trials);
        assert!((a.event_correctness - 0.9).abs() < 1e-12, "{a:?}");
        assert!((a.unmatched - 0.5).abs() < 1e-12);
        assert_eq!(a.full_phrase_success, "1/2");
        let mode = Mode { name: "Open", prefix: "O", score: PathBuf::from("x.toml") };
        let r = ModeResult {
            mode: "Open".into(),
            score: "x.toml".into(),
            reference: "ref.wav".into(),
            average: a,
            trials,
            live: vec![],
        };
        let md = table1_markdown(&[(&mode, &r)]);
        assert!(md.contains("| Open | O1 | 5/5 | 0/0/0 |"), "{md}");
        assert!(md.contains("| Open | O2 | 4/5 | 1/0/0 |"), "{md}");
        assert!(md.contains("| **Open Avg.** | - | **90.0 %** | 0.5/0.0/0.0 |"), "{md}");
        let grid = outcome_grid(&mode, &r.trials);
        assert_eq!(grid.matches("class=\"event\"").count(), 10, "every event of every trial, the missed one red");
        assert!(grid.contains("#c0392b"));
    }

    #[test]
    fn table1_json_round_trips_through_its_type() {
        let trials = vec![trial(1, false), trial(2, true)];
        let table = Table1 {
            modes: vec![ModeResult {
                mode: "H7".into(),
                score: "scores/cang-hai-xiao-h7.toml".into(),
                reference: "h7/reference.wav".into(),
                average: average(&trials),
                live: vec![trial(1, true)],
                trials,
            }],
        };
        round_trip(&table);
        round_trip(&table.modes[0].average);
        // Without trials the optional columns are null in the file, and read back as none.
        round_trip(&average(&[]));
        // The nesting a reader of table1.json finds, by name.
        let v: serde_json::Value = serde_json::to_value(&table).unwrap();
        assert_eq!(v["modes"][0]["trials"][1]["correct"], 4);
        assert_eq!(v["modes"][0]["average"]["full_phrase_success"], "1/2");
    }

    #[test]
    fn hold_sweep_and_transfer_round_trip() {
        round_trip(&vec![
            HoldResult { hold_ms: 1.0, events: 5, correct: 5, octave_over_fundamental_db: vec![-24.5, -4.1] },
            HoldResult { hold_ms: 100.0, events: 5, correct: 5, octave_over_fundamental_db: vec![21.0, 42.8] },
        ]);
        round_trip(&Transfer {
            right_hand: "linker-l20".into(),
            kappa: 1.022,
            accepted: 9,
            events: 10,
            in_order: true,
            a: 1.0216,
            b: 0.0,
            r2: 0.99999,
            residual_rmse_ms: 0.23,
            trials: vec![trial(1, false), trial(2, true)],
        });
    }
}
