//! What a run leaves behind: `metrics.json` (DESIGN.md section 9) and the Table-I rows printed
//! for the operator.

use std::path::Path;

use audio::eval::TrialMetrics;
use serde::Serialize;

#[derive(Debug, Serialize)]
pub struct Summary {
    pub event_correctness: f64,
    pub full_phrase_success: String,
}

#[derive(Debug, Serialize)]
pub struct MetricsFile<'a> {
    pub score: &'a str,
    pub mode: &'a str,
    pub trials: &'a [TrialMetrics],
    pub summary: Summary,
}

pub fn summary(trials: &[TrialMetrics]) -> Summary {
    let events: usize = trials.iter().map(|t| t.events).sum();
    let correct: usize = trials.iter().map(|t| t.correct).sum();
    let full = trials.iter().filter(|t| t.full_phrase_success).count();
    Summary {
        event_correctness: if events == 0 { 0.0 } else { correct as f64 / events as f64 },
        full_phrase_success: format!("{full}/{}", trials.len()),
    }
}

pub fn write_metrics(path: &Path, score: &str, mode: &str, trials: &[TrialMetrics]) -> anyhow::Result<()> {
    let file = MetricsFile { score, mode, trials, summary: summary(trials) };
    std::fs::write(path, serde_json::to_vec_pretty(&file)?)?;
    Ok(())
}

fn opt(v: Option<f64>, digits: usize) -> String {
    v.map_or_else(|| "-".to_owned(), |x| format!("{x:.digits$}"))
}

/// The paper's Table I, one row per trial.
pub fn table(trials: &[TrialMetrics]) -> String {
    let mut out = String::from("trial   C   M   W   E  RMSE_t ms  MAE_IOI ms  pitch MAE c   S_evt  full  gated  safety\n");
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
        if let Some(l) = &t.audio_event_latency_ms {
            out += &format!("trial {}: {} acoustic events reached the orchestrator {:.0} ms (p50) / {:.0} ms (p99) / {:.0} ms (max) after their onsets\n", t.trial, l.count, l.p50, l.p99, l.max);
        }
    }
    out
}
