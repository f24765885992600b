//! The command line: one module per command, each owning its arguments and a `run`; a refused
//! input (score, plan, schedule) is one error, `Refused`, mapped to exit status 2 here.

mod calibrate;
mod check;
mod deploy;
mod eval;
mod experiment;
mod import;
mod keys;
mod monitor;
mod perform;
mod plan;
#[cfg(test)]
mod reference;
mod replay;
mod report;
mod router;
mod shared;
mod simulate;
mod vision;

use std::process::ExitCode;

use clap::{Parser, Subcommand};
use orchestrator::session::{PlanRefused, ScheduleRefused};

#[derive(Parser)]
#[command(name = "guqin", about = "Phrase-level robotic guqin performance", version)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Validate a score: exit 0, or 2 with FILE:LINE:COL: message.
    Check(check::Args),
    /// MusicXML pieces into score TOML: pitches in the tuning, positions inferred, one file per input.
    Import(import::Args),
    /// Compile a score offline against the rig's nominal geometry.
    Plan(plan::Args),
    /// Play a score: the local stack on loopback, or the nodes at --connect.
    Perform(Box<perform::Args>),
    /// Play a score on the twin in simulated time, in one process, as fast as the machine allows.
    Simulate(simulate::Args),
    /// Locate the instrument in one recorded RGB-D frame folder, without a bus: geometry.json
    /// and the overlay.
    Vision(vision::Args),
    /// Table-I metrics of recordings against a reference recording (or the score's timing).
    Eval(eval::Args),
    /// Print every message under guqin/{rig}/** as readable JSON.
    Monitor(monitor::Args),
    /// Write the Zenoh configuration of a multi-host deployment: router.json5 (authentication,
    /// access control) and one file per host role (operator, sensing, arm-left, arm-right).
    Deploy(deploy::Args),
    /// Run the deployment's Zenoh router (instead of zenohd) until interrupted.
    Router(router::Args),
    /// Print the rig's key-expressions (for z_sub, the Python client, ACL files).
    Keys(keys::Args),
    /// Both hands' calibration: trial plucks of every (finger, string) the score plays (or, with
    /// --all, every one), offsets adjusted by listening, then the left hand's contact height and
    /// harmonic hold on every string it touches; stored as the rig's current calibration.
    Calibrate(calibrate::Args),
    /// The paper's experiments.
    #[command(subcommand)]
    Experiment(experiment::Experiment),
    /// Write RUN/report.html again from the run folder (after editing the rig, say).
    Report(report::Args),
    /// Republish a recorded run (RUN/session.mcap) on the bus, at its recorded pace.
    Replay(replay::Args),
}

/// An input the system will not take: the message says which and why (exit status 2).
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct Refused(pub String);

/// Exit status for a refused input.
const REFUSED: u8 = 2;

impl Cli {
    pub fn run(self) -> ExitCode {
        let result = match self.command {
            Command::Check(a) => a.run(),
            Command::Import(a) => a.run(),
            Command::Plan(a) => a.run(),
            Command::Perform(a) => a.run(),
            Command::Simulate(a) => a.run(),
            Command::Vision(a) => a.run(),
            Command::Eval(a) => a.run(),
            Command::Monitor(a) => a.run(),
            Command::Deploy(a) => a.run(),
            Command::Router(a) => a.run(),
            Command::Keys(a) => a.run(),
            Command::Calibrate(a) => a.run(),
            Command::Experiment(e) => e.run(),
            Command::Report(a) => a.run(),
            Command::Replay(a) => a.run(),
        };
        match result {
            Ok(()) => ExitCode::SUCCESS,
            Err(e) if e.downcast_ref::<Refused>().is_some() => {
                eprintln!("{e}");
                ExitCode::from(REFUSED)
            }
            Err(e) => {
                eprintln!("error: {e:#}");
                ExitCode::FAILURE
            }
        }
    }
}

/// A planner's or a node's refusal of `score`'s plan as `Refused`, naming the score; other
/// errors as they are.
fn refusal_of(score: &std::path::Path, e: anyhow::Error) -> anyhow::Error {
    if e.downcast_ref::<PlanRefused>().is_some() || e.downcast_ref::<ScheduleRefused>().is_some() {
        Refused(format!("{}: {e}", score.display())).into()
    } else {
        e
    }
}
