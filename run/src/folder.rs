//! The run folder and an experiment's folder: where each file lives, named in one place.

use std::path::{Path, PathBuf};

use guqin_core::protocol::Schedule;

use crate::experiments::{HoldResult, Table1, Transfer};
use crate::records::{self, Metrics, RecordError};

/// A run folder (`guqin perform --out`, `runs/<score>-<time>` by default).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunFolder {
    pub root: PathBuf,
}

impl RunFolder {
    pub fn new(root: impl Into<PathBuf>) -> Self {
        RunFolder { root: root.into() }
    }

    /// `runs/<score stem>-<unix seconds>`.
    pub fn default_for(score: &Path) -> Self {
        let stem = score.file_stem().map_or("run".into(), |s| s.to_string_lossy().into_owned());
        let secs = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_secs());
        RunFolder::new(PathBuf::from("runs").join(format!("{stem}-{secs}")))
    }

    fn file(&self, name: &str) -> PathBuf {
        self.root.join(name)
    }

    pub fn metrics(&self) -> PathBuf {
        self.file("metrics.json")
    }
    pub fn schedule_file(&self) -> PathBuf {
        self.file("schedule.json")
    }
    /// The schedule planned again before trial `trial` (after a recalibration).
    pub fn replanned_schedule(&self, trial: usize) -> PathBuf {
        self.file(&format!("schedule-{trial}.json"))
    }
    /// What trial `trial` recorded: `trial-N.wav`.
    pub fn trial_wav(&self, trial: usize) -> PathBuf {
        self.file(&format!("trial-{trial}.wav"))
    }
    /// What happened in trial `trial`: `trial-N-events.json`.
    pub fn trial_events(&self, trial: usize) -> PathBuf {
        self.file(&format!("trial-{trial}-events.json"))
    }
    pub fn report_html(&self) -> PathBuf {
        self.file("report.html")
    }
    pub fn abort(&self) -> PathBuf {
        self.file("abort.json")
    }
    pub fn session_mcap(&self) -> PathBuf {
        self.file("session.mcap")
    }
    pub fn logs(&self) -> PathBuf {
        self.file("logs")
    }
    /// The primitive library a calibration (or recalibration) leaves.
    pub fn primitives(&self) -> PathBuf {
        self.file("primitives.toml")
    }
    /// What vision found (`VisionRecord`).
    pub fn geometry(&self) -> PathBuf {
        self.file("geometry.json")
    }
    /// The frame vision looked at, with what it found drawn on it.
    pub fn vision_overlay(&self) -> PathBuf {
        self.file("vision-overlay.png")
    }
    /// The reference template a Table I mode's trials are scored against.
    pub fn reference_wav(&self) -> PathBuf {
        self.file("reference.wav")
    }

    /// `metrics.json`, read through its type.
    pub fn read_metrics(&self) -> Result<Metrics, RecordError> {
        records::read(&self.metrics(), "metrics.json")
    }

    /// The schedule the run played (`schedule.json`).
    pub fn schedule(&self) -> Result<Schedule, RecordError> {
        let path = self.schedule_file();
        let shown = path.display().to_string();
        let bytes = std::fs::read(&path).map_err(|source| RecordError::Io { path: shown.clone(), source })?;
        guqin_core::protocol::decode(&bytes).map_err(|e| RecordError::Content { path: shown, message: e.to_string() })
    }
}

/// An experiment's folder (`guqin experiment ... --out`): its tables and figures, and the run
/// folders it played in.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ExperimentFolder {
    pub root: PathBuf,
}

impl ExperimentFolder {
    pub fn new(root: impl Into<PathBuf>) -> Self {
        ExperimentFolder { root: root.into() }
    }

    fn file(&self, name: &str) -> PathBuf {
        self.root.join(name)
    }

    /// Where Table I played the mode `mode` (its name lower-cased: `open/`, `h7/`).
    pub fn mode_run(&self, mode: &str) -> RunFolder {
        RunFolder::new(self.file(&mode.to_lowercase()))
    }
    pub fn table1_md(&self) -> PathBuf {
        self.file("table1.md")
    }
    pub fn table1_json(&self) -> PathBuf {
        self.file("table1.json")
    }
    /// The mode's outcome grid (the paper's Fig. 5): `fig5-<mode>.svg`.
    pub fn fig5(&self, mode: &str) -> PathBuf {
        self.file(&format!("fig5-{}.svg", mode.to_lowercase()))
    }
    pub fn hold_sweep_md(&self) -> PathBuf {
        self.file("hold-sweep.md")
    }
    pub fn hold_sweep_json(&self) -> PathBuf {
        self.file("hold-sweep.json")
    }
    pub fn hold_sweep_html(&self) -> PathBuf {
        self.file("hold-sweep.html")
    }
    /// Where the transfer experiment played.
    pub fn transfer_run(&self) -> RunFolder {
        RunFolder::new(self.file("run"))
    }
    pub fn transfer_md(&self) -> PathBuf {
        self.file("transfer.md")
    }
    pub fn transfer_json(&self) -> PathBuf {
        self.file("transfer.json")
    }

    /// `table1.json`, read through its type.
    pub fn read_table1(&self) -> Result<Table1, RecordError> {
        records::read(&self.table1_json(), "table1.json")
    }
    /// `hold-sweep.json`, read through its type: a result per hold, in the order commanded.
    pub fn read_hold_sweep(&self) -> Result<Vec<HoldResult>, RecordError> {
        records::read(&self.hold_sweep_json(), "hold-sweep.json")
    }
    /// `transfer.json`, read through its type.
    pub fn read_transfer(&self) -> Result<Transfer, RecordError> {
        records::read(&self.transfer_json(), "transfer.json")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_file_has_its_one_name() {
        let f = RunFolder::new("runs/x");
        assert_eq!(f.metrics(), Path::new("runs/x/metrics.json"));
        assert_eq!(f.trial_events(3), Path::new("runs/x/trial-3-events.json"));
        assert_eq!(f.trial_wav(3), Path::new("runs/x/trial-3.wav"));
        assert_eq!(f.replanned_schedule(2), Path::new("runs/x/schedule-2.json"));
        assert!(RunFolder::default_for(Path::new("scores/a-b.toml")).root.to_string_lossy().starts_with("runs/a-b-"));
        let missing = RunFolder::new("/nonexistent/run").read_metrics().unwrap_err().to_string();
        assert!(missing.starts_with("/nonexistent/run/metrics.json: "), "{missing}");
    }

    #[test]
    fn each_experiment_file_has_its_one_name() {
        let e = ExperimentFolder::new("runs/t");
        assert_eq!(e.mode_run("H7").reference_wav(), Path::new("runs/t/h7/reference.wav"));
        assert_eq!(e.fig5("Open"), Path::new("runs/t/fig5-open.svg"));
        assert_eq!(e.table1_json(), Path::new("runs/t/table1.json"));
        assert_eq!(e.transfer_run().metrics(), Path::new("runs/t/run/metrics.json"));
        let missing = ExperimentFolder::new("/nonexistent/t").read_hold_sweep().unwrap_err().to_string();
        assert!(missing.starts_with("/nonexistent/t/hold-sweep.json: "), "{missing}");
    }
}
