//! The operator's side: the local stack launcher, the performance run and the offline
//! commands (the run's files, report and figures are the `run` library's). `main.rs` maps the
//! command line onto these.

pub mod calibrate;
pub mod commands;
pub mod experiment;
pub mod feed;
pub mod perform;
pub mod recalibrate;
pub mod record;
pub mod repertoire;
pub mod replay;
pub mod scene;
pub mod session;
pub mod simulated;
mod spool;
pub mod stack;
pub mod viewer;
