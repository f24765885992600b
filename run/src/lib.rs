//! A run as files: the run folder and its typed records (`metrics.json`,
//! `trial-N-events.json`, calibration and recalibration), the experiments' folder and records
//! (`table1.json`, `hold-sweep.json`, `transfer.json`), the pure scoring around them (a
//! trial's metrics from what it captured, the calibration search and its loss, the recalibration
//! queue, statistics), and the report and figures drawn from them. No transport:
//! `guqin report` and `guqin eval` need nothing else.

pub mod calibration;
pub mod experiments;
pub mod figures;
pub mod folder;
pub mod recalibration;
pub mod records;
pub mod repertoire;
pub mod report;
pub mod scoring;
pub mod stats;

pub use folder::{ExperimentFolder, RunFolder};
pub use records::{Metrics, RecordError, TrialEvents};
