//! What plays in a session: each command that performs (perform, calibrate and recalibrate,
//! the experiments, the repertoire, replay, simulated time). May use `session`, `view` and
//! `commands`; nothing below uses a driver.

pub mod calibrate;
pub mod experiment;
pub mod perform;
pub mod recalibrate;
pub mod repertoire;
pub mod replay;
pub mod simulated;
