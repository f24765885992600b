//! The run folder: where each file of a run lives, named in one place.

use std::path::{Path, PathBuf};

use guqin_core::protocol::Schedule;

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
}
