//! What a run leaves behind: `metrics.json` (DESIGN.md section 9), the Table-I rows printed for
//! the operator, and `report.html` with the figures of every trial.

use std::path::Path;

use audio::eval::TrialMetrics;
use guqin_core::primitives::Calibration;

use crate::folder::RunFolder;
use crate::records::{RecordError, TrialEvents};

/// What the operator should know when plucks were skipped or went unheard: how many, the
/// likely cause, and the command that fixes it. Nothing when every event sounded.
pub fn diagnosis(trials: &[TrialMetrics], calibration: &Calibration, score: &Path) -> Vec<String> {
    let mut out = Vec::new();
    let score = score.display();
    let calibrate = match calibration {
        Calibration::Nominal => format!(
            "nothing is calibrated for this rig: `guqin calibrate {score}` (or `guqin calibrate --all` for every \
             string and finger) stores a calibration that guqin perform then uses"
        ),
        Calibration::Given(p) | Calibration::Current(p) => format!(
            "the calibration in use ({}) does not fit this rig as it is now: `guqin calibrate {score}` again, or \
             perform with --recalibrate",
            p.display()
        ),
    };
    for t in trials {
        // A stroke skipped for its own arm (`executor::Unsettled`) is not the tactile gate's.
        let unsettled = |reason: &str| reason.starts_with("arm not settled") || reason.starts_with("no measurement");
        let (other, tactile): (Vec<_>, Vec<_>) = t.gated_out_reasons.iter().partition(|(r, _)| unsettled(r));
        let count = |v: &[(&String, &usize)]| v.iter().map(|(_, n)| **n).sum::<usize>();
        if !tactile.is_empty() {
            out.push(format!(
                "trial {}: {} of {} plucks gated out: the left hand had no contact in the tactile band by the \
                 stroke ({}). Likely cause: the left hand's contact height is off; {calibrate}.",
                t.trial,
                count(&tactile),
                t.events,
                tactile.iter().map(|(r, n)| format!("{r}: {n}")).collect::<Vec<_>>().join("; ")
            ));
        }
        if !other.is_empty() {
            out.push(format!(
                "trial {}: {} plucks skipped, the arm not where it was commanded: {}.",
                t.trial,
                count(&other),
                other.iter().map(|(r, n)| format!("{r}: {n}")).collect::<Vec<_>>().join("; ")
            ));
        }
        let unheard = t.unmatched.saturating_sub(t.gated_out);
        if unheard > 0 {
            out.push(format!(
                "trial {}: {unheard} of {} plucks went unheard: a pluck that did not sound (the finger passed \
                 over its string, or too lightly). Likely cause: the right hand's pluck offsets; {calibrate}.",
                t.trial, t.events
            ));
        }
    }
    out
}

fn opt(v: Option<f64>, digits: usize) -> String {
    v.map_or_else(|| "-".to_owned(), |x| format!("{x:.digits$}"))
}

/// The paper's Table I, one row per trial.
pub fn table(trials: &[TrialMetrics]) -> String {
    let mut out =
        String::from("trial   C   M   W   E  RMSE_t ms  MAE_IOI ms  pitch MAE c   S_evt  full  gated  safety\n");
    for t in trials {
        out += &format!(
            "{:>5} {:>3} {:>3} {:>3} {:>3} {:>10} {:>11} {:>12} {:>7.3}  {:>4} {:>6} {:>7}\n",
            t.trial,
            t.correct,
            t.unmatched,
            t.wrong,
            t.extra,
            opt(t.rmse_t_ms, 1),
            opt(t.mae_ioi_ms, 1),
            opt(t.pitch_mae_cents, 1),
            t.s_evt,
            if t.full_phrase_success { "yes" } else { "no" },
            t.gated_out,
            t.safety_violations
        );
    }
    for t in trials {
        if let Some((n, p50, p95)) = t.onset_error_spread() {
            out += &format!(
                "trial {}: onset errors |heard - reference| over {n} events: {p50:.1} ms (p50) / {p95:.1} ms (p95)\n",
                t.trial
            );
        }
        if let Some(l) = &t.audio_event_latency_ms {
            out += &format!(
                "trial {}: {} acoustic events reached the orchestrator {:.0} ms (p50) / {:.0} ms (p99) / {:.0} ms (max) after their onsets\n",
                t.trial, l.count, l.p50, l.p99, l.max
            );
        }
        if let (Some(g), Some(r)) = (&t.gate_latency_ms, &t.query_rtt_ms) {
            out += &format!(
                "trial {}: tactile gate, decision to open gate {:.2} ms (p50) / {:.2} ms (p99) over {} gates; raw query round trip {:.2} / {:.2} ms\n",
                t.trial, g.p50, g.p99, g.count, r.p50, r.p99
            );
        }
    }
    out
}

/// `report.html` in the run folder: Table I (one row per trial) and, per trial, the sound, the
/// per-event outcome and the tactile trace, after the schedule's timeline; read from the
/// folder's `schedule.json`, `trial-N.wav` and `trial-N-events.json`.
pub fn write_html(
    folder: &RunFolder,
    rig: &guqin_core::rig::Rig,
    trials: &[TrialMetrics],
) -> Result<std::path::PathBuf, RecordError> {
    let schedule = folder.schedule()?;
    let esc = |s: &str| s.replace('&', "&amp;").replace('<', "&lt;");
    let mut figures = vec![(
        "timeline".to_owned(),
        "Schedule timeline".to_owned(),
        timeline_svg(&schedule).replacen("<svg ", "<svg id=\"timeline\" ", 1),
    )];
    let commanded: Vec<f64> = schedule.events.iter().map(|e| e.t_k).collect();
    let windows: Vec<(f64, f64)> =
        schedule.events.iter().filter_map(|e| e.contact.map(|c| (c.on_s, c.off_s))).collect();
    for t in trials {
        let events: TrialEvents = crate::records::read(&folder.trial_events(t.trial), "trial's events")?;
        let heard: Vec<f64> = events.heard.iter().map(|h| h.t).collect();
        let wav_path = folder.trial_wav(t.trial);
        let wav = guqin_core::wav::read_mono(&wav_path)
            .map_err(|e| RecordError::Content { path: wav_path.display().to_string(), message: e.to_string() })?;
        let start = events.wav_start_s.unwrap_or(0.0);
        let id = |kind: &str| format!("{kind}-{}", t.trial);
        figures.push((
            id("sound"),
            format!("Trial {}: sound", t.trial),
            crate::figures::sound(&id("sound"), &wav.samples, wav.rate, start, &commanded, &heard),
        ));
        if !t.voice.is_empty() {
            figures.push((
                id("voice"),
                format!("Trial {}: the left hand's ornaments", t.trial),
                crate::figures::voice(&id("voice"), &t.voice, &wav.samples, wav.rate, start),
            ));
        }
        figures.push((
            id("outcome"),
            format!("Trial {}: events", t.trial),
            crate::figures::outcomes(&id("outcome"), &t.per_event),
        ));
        let trace = &events.tactile;
        let g = &rig.gating;
        figures.push((
            id("tactile"),
            format!("Trial {}: tactile", t.trial),
            crate::figures::tactile(
                &id("tactile"),
                trace,
                (g.force_min, g.force_max),
                g.contact_threshold,
                &windows,
                &heard,
            ),
        ));
    }
    let head = [
        "trial",
        "C",
        "M",
        "W",
        "E",
        "RMSE_t ms",
        "MAE_IOI ms",
        "pitch MAE cents",
        "S_evt",
        "full phrase",
        "gated out",
        "safety",
    ];
    let mut rows = format!("<tr>{}</tr>\n", head.iter().map(|h| format!("<th>{h}</th>")).collect::<String>());
    for t in trials {
        let cells = [
            t.trial.to_string(),
            t.correct.to_string(),
            t.unmatched.to_string(),
            t.wrong.to_string(),
            t.extra.to_string(),
            opt(t.rmse_t_ms, 1),
            opt(t.mae_ioi_ms, 1),
            opt(t.pitch_mae_cents, 1),
            format!("{:.3}", t.s_evt),
            (if t.full_phrase_success { "yes" } else { "no" }).to_owned(),
            t.gated_out.to_string(),
            t.safety_violations.to_string(),
        ];
        rows += &format!("<tr>{}</tr>\n", cells.iter().map(|c| format!("<td>{c}</td>")).collect::<String>());
    }
    let body: String = figures
        .iter()
        .map(|(id, caption, svg)| {
            format!("<figure data-figure=\"{id}\">\n{svg}<figcaption>{}</figcaption>\n</figure>\n", esc(caption))
        })
        .collect();
    let html = format!(
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>{title}</title>\n\
         <style>body{{font-family:sans-serif;margin:2em}}table{{border-collapse:collapse}}td,th{{border:1px solid #ccc;padding:2px 8px;text-align:right}}figure{{margin:2em 0}}</style>\n\
         </head><body data-figures=\"{n}\">\n<h1>{title}</h1>\n<p>{mode}, kappa {kappa:.3}, schedule {id}</p>\n<h2>Table I</h2>\n<table>\n{rows}</table>\n{body}\n\
         <script>\n// Marks the page with the figures that laid out with a size (checked by the tests).\n\
         const drawn = [...document.querySelectorAll('figure svg')].filter(s => s.getBoundingClientRect().width > 0);\n\
         document.body.dataset.rendered = drawn.map(s => s.id).join(' ');\n</script>\n</body></html>\n",
        title = esc(&schedule.title),
        n = figures.len(),
        mode = esc(&schedule.rig),
        kappa = schedule.kappa,
        id = schedule.id,
    );
    let path = folder.report_html();
    std::fs::write(&path, html).map_err(|source| RecordError::Io { path: path.display().to_string(), source })?;
    Ok(path)
}

/// A timeline of the schedule in the spirit of the paper's Fig. 3: the right hand's phases,
/// the left hand's contact windows, the tactile gate of each harmonic pluck (contact on to
/// t_K) and every onset, on one time axis (seconds after T0).
pub fn timeline_svg(s: &guqin_core::protocol::Schedule) -> String {
    use guqin_core::protocol::{Phase, PhaseSpan};
    let (t0, t1) = (s.right.start_s.min(s.left.start_s), s.duration_s);
    let (left_margin, width, row) = (110.0, 1400.0, 34.0);
    let x = |t: f64| left_margin + (t - t0) / (t1 - t0).max(1e-9) * width;
    let color = |p: Phase| match p {
        Phase::Hover => "#c8d7e8",
        Phase::PrePluck => "#7fa6d1",
        Phase::Pluck => "#1f4e8c",
        Phase::Retract => "#a9c1dd",
        Phase::Approach => "#f3d3a6",
        Phase::Touch | Phase::Press => "#e08a2c",
        Phase::Hold => "#b35c00",
        Phase::Release => "#f0c089",
        Phase::Idle => "#dddddd",
    };
    let mut out = format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{}\" height=\"{}\" font-family=\"sans-serif\" font-size=\"12\">\n\
         <rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n<text x=\"10\" y=\"18\" font-size=\"14\">{} (kappa {:.2})</text>\n",
        left_margin + width + 20.0,
        6.0 * row + 40.0,
        s.title.replace('&', "&amp;").replace('<', "&lt;"),
        s.kappa
    );
    let bars = |out: &mut String, y: f64, label: &str, phases: &[PhaseSpan]| {
        *out += &format!("<text x=\"10\" y=\"{}\">{label}</text>\n", y + row * 0.6);
        for p in phases {
            *out += &format!(
                "<rect x=\"{:.1}\" y=\"{y:.1}\" width=\"{:.1}\" height=\"{:.1}\" fill=\"{}\"><title>event {} {:?} {:.3}-{:.3} s</title></rect>\n",
                x(p.start_s),
                (x(p.end_s) - x(p.start_s)).max(0.5),
                row * 0.8,
                color(p.phase),
                p.event,
                p.phase,
                p.start_s,
                p.end_s
            );
        }
    };
    bars(&mut out, 30.0, "right hand", &s.right.phases);
    bars(&mut out, 30.0 + row, "left hand", &s.left.phases);
    let gate_y = 30.0 + 2.0 * row;
    out += &format!("<text x=\"10\" y=\"{}\">tactile gate</text>\n", gate_y + row * 0.6);
    for e in &s.events {
        if let (guqin_core::Articulation::Harmonic { .. }, Some(c)) = (e.articulation, e.contact) {
            out += &format!(
                "<rect x=\"{:.1}\" y=\"{gate_y:.1}\" width=\"{:.1}\" height=\"{:.1}\" fill=\"#3a9a4a\"><title>event {}: gate from contact {:.3} s to t_K {:.3} s</title></rect>\n",
                x(c.on_s),
                (x(e.t_k) - x(c.on_s)).max(0.5),
                row * 0.8,
                e.index,
                c.on_s,
                e.t_k
            );
        }
    }
    let onset_y = 30.0 + 3.0 * row;
    out += &format!("<text x=\"10\" y=\"{}\">onsets t_K</text>\n", onset_y + row * 0.6);
    for e in &s.events {
        out += &format!(
            "<line x1=\"{0:.1}\" x2=\"{0:.1}\" y1=\"30\" y2=\"{1:.1}\" stroke=\"#c0392b\" stroke-width=\"1\"/><text x=\"{0:.1}\" y=\"{2:.1}\" text-anchor=\"middle\">{3}</text>\n",
            x(e.t_k),
            onset_y + row * 0.8,
            onset_y + row * 0.6,
            e.string
        );
    }
    let axis_y = 30.0 + 4.0 * row + 10.0;
    let step = if t1 - t0 > 10.0 { 2.0 } else { 0.5 };
    let mut t = (t0 / step).ceil() * step;
    while t <= t1 {
        out += &format!(
            "<line x1=\"{0:.1}\" x2=\"{0:.1}\" y1=\"{axis_y}\" y2=\"{1}\" stroke=\"black\"/><text x=\"{0:.1}\" y=\"{2}\" text-anchor=\"middle\">{t:.1}</text>\n",
            x(t),
            axis_y + 5.0,
            axis_y + 18.0
        );
        t += step;
    }
    out += &format!("<text x=\"{}\" y=\"{}\">s after T0</text>\n</svg>\n", left_margin + width - 60.0, axis_y + 34.0);
    out
}
