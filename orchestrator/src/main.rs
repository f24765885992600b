//! guqin: the operator's command line (check, plan, perform, eval, calibrate, the experiments,
//! the deployment's tools). Each command is a module of `cli`.

mod cli;

use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    transport::init_logging();
    transport::panic_policy("guqin", false);
    cli::Cli::parse().run()
}
