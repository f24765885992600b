//! The files a run leaves, as types: every writer and every reader goes through these
//! (DESIGN.md section 9 has `metrics.json`).

use std::path::Path;

use audio::eval::TrialMetrics;
use guqin_core::clock::{Epoch, Stamp};
use guqin_core::geometry::{GeometryAccuracy, GuqinGeometry};
use guqin_core::instrument::StringId;
use guqin_core::primitives::{ContactCalibration, PluckCalibration};
use guqin_core::protocol::{
    AcousticEvent, AcousticKind, ArmEvent, ArmEventKind, ExcitationKind, Side, TactileSample, TruthExcitation,
};
use guqin_core::score::Finger;
use serde::{Deserialize, Serialize, de::DeserializeOwned};

use crate::recalibration::Queue;

/// A file of the run folder that could not be read or written.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    #[error("{path}: {source}")]
    Io { path: String, source: std::io::Error },
    #[error("{path}: not a {what}: {source}")]
    Format { path: String, what: &'static str, source: serde_json::Error },
    #[error("{path}: {message}")]
    Content { path: String, message: String },
}

/// Reads the JSON record `what` at `path`.
pub fn read<T: DeserializeOwned>(path: &Path, what: &'static str) -> Result<T, RecordError> {
    let shown = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|source| RecordError::Io { path: shown.clone(), source })?;
    serde_json::from_slice(&bytes).map_err(|source| RecordError::Format { path: shown, what, source })
}

/// Writes `record` at `path` as pretty JSON.
pub fn write<T: Serialize>(path: &Path, record: &T) -> Result<(), RecordError> {
    let shown = path.display().to_string();
    let bytes = serde_json::to_vec_pretty(record).map_err(|source| RecordError::Format {
        path: shown.clone(),
        what: "record",
        source,
    })?;
    std::fs::write(path, bytes).map_err(|source| RecordError::Io { path: shown, source })
}

/// The whole of `metrics.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Metrics {
    /// The score file played.
    pub score: String,
    /// Its techniques in one phrase, e.g. "harmonic".
    pub mode: String,
    pub trials: Vec<TrialMetrics>,
    pub summary: Summary,
    /// Vision's geometry against the twin's truth (absent on a rig).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub vision: Option<GeometryAccuracy>,
    /// What was recalibrated between trials (`guqin perform --recalibrate`).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub recalibrations: Vec<Recalibration>,
    /// The primitive library the run played with, when not the rig's nominal primitives.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub calibration: Option<String>,
}

/// Over all trials: the share of events correct and how many trials played the whole phrase.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    pub event_correctness: f64,
    pub full_phrase_success: String,
}

impl Summary {
    pub fn of(trials: &[TrialMetrics]) -> Summary {
        let events: usize = trials.iter().map(|t| t.events).sum();
        let correct: usize = trials.iter().map(|t| t.correct).sum();
        let full = trials.iter().filter(|t| t.full_phrase_success).count();
        Summary {
            event_correctness: if events == 0 { 0.0 } else { correct as f64 / events as f64 },
            full_phrase_success: format!("{full}/{}", trials.len()),
        }
    }
}

/// One recalibration between trials (metrics.json `recalibrations`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Recalibration {
    pub after_trial: usize,
    pub queued: Queue,
    pub plucks: Vec<PluckCalibration>,
    pub contacts: Vec<ContactCalibration>,
}

/// Everything that happened in a trial, times in seconds after T0 (`trial-N-events.json`):
/// what the audio node heard, what the arms did, what the strings really did (on the twin), the
/// left hand's tactile stream.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrialEvents {
    pub heard: Vec<HeardEvent>,
    pub arms: Vec<ArmRecord>,
    pub truth: Vec<TruthRecord>,
    /// (s, raw units).
    pub tactile: Vec<(f64, f64)>,
    /// Performance time of the first sample of `trial-N.wav`.
    pub wav_start_s: Option<f64>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HeardEvent {
    pub t: f64,
    #[serde(default)]
    pub kind: AcousticKind,
    pub string: Option<StringId>,
    pub f0_hz: f64,
    pub confidence: f64,
    pub loudness_dbfs: f64,
    pub snr_db: f64,
    /// When the orchestrator received it.
    pub received: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ArmRecord {
    pub t: f64,
    pub side: Side,
    pub event: Option<usize>,
    pub kind: ArmEventKind,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TruthRecord {
    pub t: f64,
    pub string: StringId,
    pub kind: ExcitationKind,
    pub f0_hz: f64,
    pub depth_m: f64,
}

impl TrialEvents {
    /// The record of a trial whose T0 is `epoch`; `heard` with the instant each arrived.
    pub fn of(
        epoch: Epoch,
        heard: &[(AcousticEvent, Stamp)],
        arms: &[ArmEvent],
        truth: &[TruthExcitation],
        tactile: &[TactileSample],
        wav_start: Option<Stamp>,
    ) -> TrialEvents {
        let s = |at: Stamp| epoch.since(at);
        TrialEvents {
            heard: heard
                .iter()
                .map(|(a, at)| HeardEvent {
                    t: s(a.t_on_ns),
                    kind: a.kind,
                    string: a.string,
                    f0_hz: a.f0_hz,
                    confidence: a.confidence,
                    loudness_dbfs: a.loudness_dbfs,
                    snr_db: a.snr_db,
                    received: s(*at),
                })
                .collect(),
            arms: arms
                .iter()
                .map(|e| ArmRecord { t: s(e.t_ns), side: e.side, event: e.event, kind: e.kind.clone() })
                .collect(),
            truth: truth
                .iter()
                .map(|e| TruthRecord {
                    t: s(e.t_ns),
                    string: e.string,
                    kind: e.kind,
                    f0_hz: e.f0_hz,
                    depth_m: e.depth_m,
                })
                .collect(),
            tactile: tactile.iter().map(|x| (s(x.t_ns), x.force)).collect(),
            wav_start_s: wav_start.map(s),
        }
    }
}

/// Why a run stopped before its end (`abort.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Abort {
    pub trial: usize,
    pub reason: String,
    /// The node that went away, if one did.
    pub node: Option<String>,
    /// When, s after T0.
    pub t: f64,
}

/// One trial pluck of a calibration (`calibration.json`, and its figure).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrialPluck {
    pub finger: Finger,
    pub string: StringId,
    pub trial: usize,
    pub offset_mm: [f64; 2],
    pub loss: f64,
    pub accepted: bool,
    pub heard: Vec<AcousticEvent>,
    pub wav: String,
    /// The recording's envelope, peak per 10 ms (Fig. 6b's waveform per state).
    pub envelope: Vec<f32>,
}

/// One string's left-hand calibration, a row of Table II (`table2.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ContactRow {
    pub finger: Finger,
    pub string: StringId,
    pub height_mm: f64,
    /// The offset across the string the touch was moved by (0 where it felt the string where
    /// aimed).
    #[serde(default)]
    pub across_mm: f64,
    /// Median and standard deviation of the tactile reading through the hold at that height.
    pub tactile_median: f64,
    pub tactile_sd: f64,
    /// The shortest hold that left the harmonic, ms, and the octave over the fundamental then.
    pub hold_ms: Option<f64>,
    pub octave_db: Option<f64>,
    pub trials: usize,
}

/// Table II as markdown.
pub fn table2_markdown(rows: &[ContactRow]) -> String {
    let mut out = String::from(
        "| finger | string | contact height (mm) | across (mm) | tactile (tared) | shortest harmonic hold (ms) | octave over fundamental (dB) | trials |\n|---|---|---|---|---|---|---|---|\n",
    );
    for r in rows {
        let opt = |v: Option<f64>| v.map_or_else(|| "none".to_owned(), |x| format!("{x:.0}"));
        out += &format!(
            "| {:?} | {} | {:+.1} | {:+.1} | {:.1} ± {:.1} | {} | {} | {} |\n",
            r.finger,
            r.string.number(),
            r.height_mm,
            r.across_mm,
            r.tactile_median,
            r.tactile_sd,
            opt(r.hold_ms),
            r.octave_db.map_or_else(|| "-".to_owned(), |d| format!("{d:+.1}")),
            r.trials
        );
    }
    out
}

/// `geometry.json`: what vision found, with each string's local frame (t along it, r across the
/// board towards the player, n the board's normal).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VisionRecord {
    #[serde(flatten)]
    pub geometry: GuqinGeometry,
    pub frames: Vec<StringFrameRecord>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StringFrameRecord {
    pub string: u8,
    pub t: [f64; 3],
    pub r: [f64; 3],
    pub n: [f64; 3],
}

impl VisionRecord {
    pub fn of(geometry: &GuqinGeometry) -> VisionRecord {
        let frames = StringId::all()
            .map(|s| {
                let f = geometry.frame(s);
                StringFrameRecord { string: s.number(), t: f.t.into(), r: f.r.into(), n: f.n.into() }
            })
            .collect();
        VisionRecord { geometry: geometry.clone(), frames }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use audio::eval::{Heard, Reference, evaluate};
    use guqin_core::protocol::Phase;

    fn round_trip<T: Serialize + DeserializeOwned + PartialEq + std::fmt::Debug>(record: &T) {
        let text = serde_json::to_string_pretty(record).unwrap();
        assert_eq!(&serde_json::from_str::<T>(&text).unwrap(), record, "{text}");
    }

    fn metrics() -> Metrics {
        let s3 = StringId::new(3).unwrap();
        let refs = [Reference { t: 0.0, string: s3, f0: 130.8, slide: false }];
        let trial = evaluate(1, &refs, &[Heard { t: 0.01, string: Some(s3), f0: 131.0, slide: false }]);
        Metrics {
            score: "scores/x.toml".into(),
            mode: "open".into(),
            summary: Summary::of(std::slice::from_ref(&trial)),
            trials: vec![trial],
            vision: None,
            recalibrations: vec![Recalibration {
                after_trial: 1,
                queued: Queue { plucks: vec![(Finger::Index, s3)], contacts: vec![s3] },
                plucks: vec![PluckCalibration {
                    finger: Finger::Index,
                    string: s3,
                    offset: [0.0, 0.0, 0.001],
                    loss: 0.1,
                    trials: 2,
                }],
                contacts: Vec::new(),
            }],
            calibration: Some("calibration/default-twin-seed-1.toml".into()),
        }
    }

    #[test]
    fn metrics_json_round_trips_through_its_type() {
        let m = metrics();
        assert_eq!(m.summary, Summary { event_correctness: 1.0, full_phrase_success: "1/1".into() });
        round_trip(&m);
        // The fields a reader of DESIGN.md section 9 looks for, by name.
        let v: serde_json::Value = serde_json::to_value(&m).unwrap();
        assert_eq!(v["trials"][0]["correct"], 1);
        assert_eq!(v["summary"]["full_phrase_success"], "1/1");
    }

    #[test]
    fn trial_events_round_trip_with_times_after_t0() {
        let epoch = Epoch(Stamp(5_000_000_000));
        let heard = AcousticEvent {
            kind: AcousticKind::Onset,
            t_on_ns: epoch.at(0.25),
            string: StringId::new(5).ok(),
            f0_hz: 98.0,
            confidence: 0.9,
            loudness_dbfs: -20.0,
            snr_db: 30.0,
        };
        let arm = ArmEvent {
            side: Side::Right,
            t_ns: epoch.0,
            event: Some(1),
            kind: ArmEventKind::Phase { phase: Phase::Pluck },
        };
        let tactile = TactileSample { t_ns: epoch.at(0.001), raw: 12.0, force: 11.0, contact: true };
        let e = TrialEvents::of(epoch, &[(heard, epoch.at(0.4))], &[arm], &[], &[tactile], Some(epoch.at(-1.0)));
        assert_eq!(
            (e.heard[0].t, e.heard[0].received, e.tactile[0], e.wav_start_s),
            (0.25, 0.4, (0.001, 11.0), Some(-1.0))
        );
        round_trip(&e);
        round_trip(&Abort { trial: 2, reason: "arm-right went away".into(), node: Some("arm-right".into()), t: 3.5 });
    }

    #[test]
    fn calibration_records_round_trip() {
        let s2 = StringId::new(2).unwrap();
        round_trip(&TrialPluck {
            finger: Finger::Middle,
            string: s2,
            trial: 1,
            offset_mm: [0.0, -1.0],
            loss: 0.3,
            accepted: true,
            heard: Vec::new(),
            wav: "calibration/x.wav".into(),
            envelope: vec![0.5, 0.25],
        });
        let row = ContactRow {
            finger: Finger::Index,
            string: s2,
            height_mm: -1.5,
            across_mm: 0.0,
            tactile_median: 12.0,
            tactile_sd: 0.5,
            hold_ms: Some(100.0),
            octave_db: None,
            trials: 4,
        };
        round_trip(&row);
        assert!(table2_markdown(&[row]).contains("| Index | 2 | -1.5 | +0.0 | 12.0 ± 0.5 | 100 | - | 4 |"));
    }

    #[test]
    fn the_vision_record_round_trips_with_a_frame_per_string() {
        let rig = guqin_core::rig::Rig::default_rig().unwrap();
        let g = GuqinGeometry::nominal(&rig.guqin.model, rig.guqin.pose);
        let v = VisionRecord::of(&g);
        assert_eq!(v.frames.len(), 7);
        let t = v.frames[3].t;
        assert_eq!(v.frames[3].string, 4);
        assert!(t[0] > 0.99 && t[1] == 0.0, "string 4 runs along the guqin's x axis, rising to the yueshan: {t:?}");
        round_trip(&v);
    }
}
