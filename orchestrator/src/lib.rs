//! The operator's side, in layers that depend downwards only (the command line, `src/cli/`, is
//! the binary's and sits above them all):
//!
//! - `drivers`: what plays in a session (perform, calibrate, recalibrate, the experiments,
//!   the repertoire, replay, simulated time); uses `session`, `view` and `commands`.
//! - `commands`: the offline commands (plan, eval, monitor, deploy); no session.
//! - `session`: the stack, the bus, the schedule's windows, the recording and the trials on the
//!   performance clock; uses `view` to feed the live view.
//! - `view`: the live view (the Foxglove server and its scene); uses none of the others.
//!
//! The run's files, report and figures are the `run` library's.

pub mod commands;
pub mod drivers;
pub mod session;
pub mod view;
