//! `guqin experiment`: the paper's experiments as commands. `table1` plays both benchmark
//! modes (open strings, seventh-hui harmonics) for N trials each with fixed primitives and no
//! recalibration between trials, and writes Table I (markdown and JSON) and the per-event
//! outcome grid (the paper's Fig. 5). `hold-sweep` commands harmonic holds of different lengths
//! and shows the tactile trace and what sounded (the paper's Fig. 7a). `transfer` swaps the
//! right hand by rig configuration alone and measures how the schedule stretched (the paper's
//! Q3).

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use audio::eval::{Outcome, TrialMetrics};
use serde::Serialize;

use crate::perform::perform;
use crate::session::PerformOptions;
use run::calibration::Budget;
use run::{RunFolder, report};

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

/// What Table I says about one mode: every trial's recording scored against the reference
/// template by the paper's protocol (first onsets aligned, pitch against the template's), and
/// the live metrics against the schedule beside them.
#[derive(Debug, Serialize)]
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
#[derive(Debug, Serialize)]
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
        |f: fn(&TrialMetrics) -> Option<f64>| run::stats::mean_sd(&trials.iter().filter_map(f).collect::<Vec<_>>());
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
        full_phrase_success: run::records::Summary::of(trials).full_phrase_success,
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

/// Runs Table I: each mode in its own run folder under `out` (a full `guqin perform` run with
/// its report, and the reference template `reference.wav`), then `table1.md`, `table1.json` and
/// `fig5-<mode>.svg` in `out`, every trial scored against the template. With `calibrate`, each
/// mode's phrase is calibrated first (from the rig's library, if it has one; into the mode's
/// `calibration/` folder) and its trials played with that library, fixed.
pub fn table1(
    base: &PerformOptions,
    modes: &[Mode],
    calibrate: Option<Budget>,
    cancel: Arc<AtomicBool>,
) -> anyhow::Result<Vec<ModeResult>> {
    let mut results = Vec::new();
    for mode in modes {
        let score =
            guqin_core::score::load_score(&mode.score).map_err(|e| anyhow::anyhow!("{}: {e}", mode.score.display()))?;
        let out = base.out.join(mode.name.to_lowercase());
        let mut opts = PerformOptions { score: score.clone(), out: out.clone(), ..base.clone() };
        if let Some(budget) = calibrate {
            eprintln!("experiment table1: calibrating the {} phrase", mode.name);
            let calibration = PerformOptions { out: out.join("calibration"), trials: 1, ..opts.clone() };
            std::fs::create_dir_all(&calibration.out)?;
            let library = crate::calibrate::calibrate(
                &calibration,
                opts.rig.primitives.as_ref(),
                budget,
                crate::calibrate::Scope::Score,
                cancel.clone(),
            )?;
            opts.rig.primitives = Some(library);
        }
        eprintln!("experiment table1: {} mode, {} trials, {}", mode.name, base.trials, mode.score.display());
        let performance = perform(&opts, cancel.clone())?;
        let folder = RunFolder::new(&out);
        run::records::write(
            &folder.metrics(),
            &performance.metrics(&mode.score.display().to_string(), score.mode_summary(), None),
        )?;
        let live = performance.trials;
        report::write_html(&folder, &base.rig, &live)?;
        // The reference template: the twin's ideal performance, its strings as the twin's.
        let reference = out.join("reference.wav");
        crate::commands::render_reference(
            &crate::stack::bin_dir(base.bin_dir.as_deref())?,
            &mode.score,
            base.seed,
            &reference,
        )?;
        let wavs: Vec<PathBuf> = (1..=base.trials).map(|t| out.join(format!("trial-{t}.wav"))).collect();
        let trials = crate::commands::eval(&score, Some(&reference), &wavs)?;
        std::fs::write(base.out.join(format!("fig5-{}.svg", mode.name.to_lowercase())), outcome_grid(mode, &trials))?;
        results.push(ModeResult {
            mode: mode.name.to_owned(),
            score: mode.score.display().to_string(),
            reference: reference.display().to_string(),
            average: average(&trials),
            trials,
            live,
        });
    }
    let pairs: Vec<(&Mode, &ModeResult)> = modes.iter().zip(&results).collect();
    std::fs::write(base.out.join("table1.md"), table1_markdown(&pairs))?;
    std::fs::write(
        base.out.join("table1.json"),
        serde_json::to_vec_pretty(&serde_json::json!({ "modes": &results }))?,
    )?;
    Ok(results)
}

/// One commanded hold of the sweep: every event's outcome and the pitch it sounded against the
/// harmonic's.
#[derive(Debug, Serialize)]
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

/// Plays `base.score` (harmonics) once per commanded hold in one session; writes
/// `hold-sweep.md`, `hold-sweep.json` and `hold-sweep.html` (a tactile trace per hold, contact
/// windows shaded, onsets marked) to `base.out`.
pub fn hold_sweep(base: &PerformOptions, holds_ms: &[f64], cancel: Arc<AtomicBool>) -> anyhow::Result<Vec<HoldResult>> {
    let mut session = crate::session::Session::open(base, cancel)?;
    let mut results = Vec::new();
    let mut figures = String::new();
    for (k, &ms) in holds_ms.iter().enumerate() {
        let mut rig = base.rig.clone();
        // The sweep commands holds outside eq. 10's window on purpose (1 ms: the open tone).
        rig.contact.hold_s = ms / 1e3;
        rig.contact.hold_min_s = rig.contact.hold_min_s.min(rig.contact.hold_s);
        rig.contact.hold_max_s = rig.contact.hold_max_s.max(rig.contact.hold_s);
        let schedule = session.prepare(&base.score, &rig)?;
        let out = session.trial(&schedule, k + 1, &format!("hold {ms} ms"), &format!("hold-{ms}ms"))?;
        let octave =
            audio::spectrum::octave_over_fundamental(&schedule, &base.score.tuning, &out.audio, out.audio_start_s);
        let windows: Vec<(f64, f64)> =
            schedule.events.iter().filter_map(|e| e.contact.map(|c| (c.on_s, c.off_s))).collect();
        let heard: Vec<f64> = out.heard.iter().map(|h| guqin_core::clock::ns_to_secs(h.t_on_ns)).collect();
        let g = &base.rig.gating;
        let id = format!("hold-{k}");
        figures +=
            &format!("<h3>commanded hold {ms} ms: {}/{} correct</h3>\n", out.metrics.correct, out.metrics.events);
        figures += &run::figures::tactile(
            &id,
            &out.tactile,
            (g.force_min, g.force_max),
            g.contact_threshold,
            &windows,
            &heard,
        );
        results.push(HoldResult {
            hold_ms: ms,
            events: out.metrics.events,
            correct: out.metrics.correct,
            octave_over_fundamental_db: octave,
        });
    }
    session.finish()?;
    let mut md = String::from(
        "| commanded hold (ms) | correct (pitch) | octave over fundamental, dB (min / median / max) | harmonics left |\n|---|---|---|---|\n",
    );
    for r in &results {
        let mut v = r.octave_over_fundamental_db.clone();
        v.sort_by(f64::total_cmp);
        let (lo, mid, hi) = (
            v.first().copied().unwrap_or(f64::NAN),
            v.get(v.len() / 2).copied().unwrap_or(f64::NAN),
            v.last().copied().unwrap_or(f64::NAN),
        );
        let left = v.iter().filter(|d| **d > audio::spectrum::HARMONIC_DB).count();
        md += &format!(
            "| {} | {}/{} | {lo:.1} / {mid:.1} / {hi:.1} | {left}/{} |\n",
            r.hold_ms,
            r.correct,
            r.events,
            v.len()
        );
    }
    std::fs::write(base.out.join("hold-sweep.md"), &md)?;
    std::fs::write(base.out.join("hold-sweep.json"), serde_json::to_vec_pretty(&results)?)?;
    std::fs::write(
        base.out.join("hold-sweep.html"),
        format!("<!doctype html><meta charset=\"utf-8\"><title>hold sweep</title><body>\n{figures}</body>\n"),
    )?;
    Ok(results)
}

/// How a phrase played with another right hand relates to the score's own timing.
#[derive(Debug, Serialize)]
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

/// Plays `base.score` with `base.rig` (its right hand already swapped) at the kappa the hand
/// needs; writes `transfer.md` and `transfer.json` to `base.out`.
pub fn transfer(base: &PerformOptions, cancel: Arc<AtomicBool>) -> anyhow::Result<Transfer> {
    let reference = base.score.ideal_onsets();
    let mut score = base.score.clone();
    crate::commands::auto_kappa(&mut score, &base.rig)?;
    let run = base.out.join("run");
    let opts = PerformOptions { score: score.clone(), out: run.clone(), ..base.clone() };
    let performance = perform(&opts, cancel)?;
    run::records::write(&RunFolder::new(&run).metrics(), &performance.metrics("transfer", score.mode_summary(), None))?;
    let trials = performance.trials;
    let schedule: guqin_core::protocol::Schedule =
        guqin_core::protocol::decode(&std::fs::read(run.join("schedule.json"))?)?;
    let mut points = Vec::new();
    let mut in_order = true;
    for t in &trials {
        let heard: Vec<(f64, f64)> = t
            .per_event
            .iter()
            .filter(|e| e.outcome == Outcome::Correct)
            .filter_map(|e| Some((reference[e.index - 1], schedule.events[e.index - 1].t_k + e.onset_error_ms? / 1e3)))
            .collect();
        in_order &= heard.windows(2).all(|w| w[1].1 > w[0].1);
        points.extend(heard);
    }
    let (a, b, r2, rmse) =
        run::stats::affine_fit(&points).ok_or_else(|| anyhow::anyhow!("fewer than two correct events: no fit"))?;
    let result = Transfer {
        right_hand: base.rig.right.hand.clone(),
        kappa: score.kappa,
        accepted: trials.iter().map(|t| t.correct).sum(),
        events: trials.iter().map(|t| t.events).sum(),
        in_order,
        a,
        b,
        r2,
        residual_rmse_ms: rmse * 1e3,
        trials,
    };
    let md = format!(
        "| right hand | kappa | accepted | in reference order | a | b (s) | R^2 | residual RMSE (ms) |\n|---|---|---|---|---|---|---|---|\n| {} | {:.3} | {}/{} | {} | {:.4} | {:.3} | {:.5} | {:.2} |\n",
        result.right_hand,
        result.kappa,
        result.accepted,
        result.events,
        if result.in_order { "yes" } else { "no" },
        result.a,
        result.b,
        result.r2,
        result.residual_rmse_ms
    );
    std::fs::write(base.out.join("transfer.md"), md)?;
    std::fs::write(base.out.join("transfer.json"), serde_json::to_vec_pretty(&result)?)?;
    Ok(result)
}

#[cfg(test)]
mod tests {
    use super::*;
    use audio::eval::{Heard, Reference, evaluate};
    use guqin_core::instrument::StringId;

    fn trial(n: usize, miss: bool) -> TrialMetrics {
        let s = StringId::new(3).unwrap();
        let refs: Vec<Reference> = (0..5).map(|i| Reference { t: i as f64, string: s, f0: 220.0 }).collect();
        let heard: Vec<Heard> =
            refs.iter().skip(usize::from(miss)).map(|r| Heard { t: r.t + 0.004, string: Some(s), f0: 221.0 }).collect();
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
}
