//! `guqin experiment`: the paper's experiments as commands. `table1` plays both benchmark
//! modes (open strings, seventh-hui harmonics) for N trials each with fixed primitives and no
//! recalibration between trials, and writes Table I (markdown and JSON) and the per-event
//! outcome grid (the paper's Fig. 5). `hold-sweep` commands harmonic holds of different lengths
//! and shows the tactile trace and what sounded (the paper's Fig. 7a). `transfer` swaps the
//! right hand by rig configuration alone and measures how the schedule stretched (the paper's
//! Q3).

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use audio::eval::Outcome;
use run::experiments::{HoldResult, Mode, ModeResult, Table1, Transfer, average, outcome_grid, table1_markdown};

use crate::drivers::perform::perform;
use crate::session::PerformOptions;
use run::calibration::Budget;
use run::{ExperimentFolder, report};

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
) -> anyhow::Result<Table1> {
    let experiment = ExperimentFolder::new(&base.out);
    let mut results = Vec::new();
    for mode in modes {
        let score =
            guqin_core::score::load_score(&mode.score).map_err(|e| anyhow::anyhow!("{}: {e}", mode.score.display()))?;
        let folder = experiment.mode_run(mode.name);
        let out = folder.root.clone();
        let mut opts = PerformOptions { score: score.clone(), out: out.clone(), ..base.clone() };
        if let Some(budget) = calibrate {
            eprintln!("experiment table1: calibrating the {} phrase", mode.name);
            let calibration = PerformOptions { out: out.join("calibration"), trials: 1, ..opts.clone() };
            std::fs::create_dir_all(&calibration.out)?;
            let library = crate::drivers::calibrate::calibrate(
                &calibration,
                opts.rig.primitives.as_ref(),
                budget,
                crate::drivers::calibrate::Scope::Score,
                cancel.clone(),
            )?;
            opts.rig.primitives = Some(library);
        }
        eprintln!("experiment table1: {} mode, {} trials, {}", mode.name, base.trials, mode.score.display());
        let performance = perform(&opts, cancel.clone())?;
        run::records::write(
            &folder.metrics(),
            &performance.metrics(&mode.score.display().to_string(), score.mode_summary(), None),
        )?;
        let live = performance.trials;
        report::write_html(&folder, &base.rig, &live)?;
        // The reference template: the twin's ideal performance, its strings as the twin's.
        let reference = folder.reference_wav();
        crate::commands::render_reference(
            &crate::session::stack::bin_dir(base.bin_dir.as_deref())?,
            &mode.score,
            base.seed,
            &reference,
        )?;
        let wavs: Vec<PathBuf> = (1..=base.trials).map(|t| folder.trial_wav(t)).collect();
        let trials = crate::commands::eval(&score, Some(&reference), &wavs)?;
        std::fs::write(experiment.fig5(mode.name), outcome_grid(mode, &trials))?;
        results.push(ModeResult {
            mode: mode.name.to_owned(),
            score: mode.score.display().to_string(),
            reference: reference.display().to_string(),
            average: average(&trials),
            trials,
            live,
        });
    }
    let table = Table1 { modes: results };
    let pairs: Vec<(&Mode, &ModeResult)> = modes.iter().zip(&table.modes).collect();
    std::fs::write(experiment.table1_md(), table1_markdown(&pairs))?;
    run::records::write(&experiment.table1_json(), &table)?;
    Ok(table)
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
        let heard: Vec<f64> =
            out.heard.iter().map(|h| (h.t_on_ns - guqin_core::clock::Stamp::default()).secs()).collect();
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
    let experiment = ExperimentFolder::new(&base.out);
    std::fs::write(experiment.hold_sweep_md(), &md)?;
    run::records::write(&experiment.hold_sweep_json(), &results)?;
    std::fs::write(
        experiment.hold_sweep_html(),
        format!("<!doctype html><meta charset=\"utf-8\"><title>hold sweep</title><body>\n{figures}</body>\n"),
    )?;
    Ok(results)
}

/// Plays `base.score` with `base.rig` (its right hand already swapped) at the kappa the hand
/// needs; writes `transfer.md` and `transfer.json` to `base.out`.
pub fn transfer(base: &PerformOptions, cancel: Arc<AtomicBool>) -> anyhow::Result<Transfer> {
    let reference = base.score.ideal_onsets();
    let (mut score, mut rig) = (base.score.clone(), base.rig.clone());
    for line in crate::commands::auto_kappa(&mut score, &mut rig)? {
        eprintln!("{line}");
    }
    let experiment = ExperimentFolder::new(&base.out);
    let folder = experiment.transfer_run();
    let opts = PerformOptions { score: score.clone(), rig, out: folder.root.clone(), ..base.clone() };
    let performance = perform(&opts, cancel)?;
    run::records::write(&folder.metrics(), &performance.metrics("transfer", score.mode_summary(), None))?;
    let trials = performance.trials;
    let schedule = folder.schedule()?;
    let mut points = Vec::new();
    let mut in_order = true;
    for t in &trials {
        let heard: Vec<(f64, f64)> = t
            .per_event
            .iter()
            .filter(|e| e.outcome == Outcome::Correct && e.slide.is_none())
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
    std::fs::write(experiment.transfer_md(), md)?;
    run::records::write(&experiment.transfer_json(), &result)?;
    Ok(result)
}
