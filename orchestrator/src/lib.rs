//! The operator's side: the local stack launcher, the performance run, the offline commands
//! and the run report. `main.rs` maps the command line onto these.

pub mod calibrate;
pub mod commands;
pub mod experiment;
pub mod figures;
pub mod perform;
pub mod recalibrate;
pub mod record;
pub mod replay;
pub mod report;
pub mod stack;
