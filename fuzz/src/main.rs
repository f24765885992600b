//! guqin-fuzz: runs one fuzz target (or all) for a time budget over its corpus in
//! fuzz/corpus/<target>/; exits 1 with the shrunk input if a target panics.
//!
//!     cargo run --release -p fuzz --bin guqin-fuzz -- all --seconds 60

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use clap::Parser;
use fuzz::{Target, fuzz};

#[derive(Parser)]
#[command(
    about = "Fuzz the score parser, the message decoders, the WAV reader, the schedule intake and both arms' protocols"
)]
struct Cli {
    /// A target, or all of them one after another.
    #[arg(value_parser = clap::builder::PossibleValuesParser::new(Target::ALL.map(Target::name).into_iter().chain(["all"])))]
    target: String,
    /// Time budget per target, s.
    #[arg(long, default_value_t = 60)]
    seconds: u64,
    #[arg(long, default_value = concat!(env!("CARGO_MANIFEST_DIR"), "/corpus"))]
    corpus: PathBuf,
    #[arg(long, default_value_t = 1)]
    seed: u64,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    // Panics are the findings: keep their messages out of the way of the report.
    std::panic::set_hook(Box::new(|_| {}));
    let targets: Vec<Target> =
        Target::ALL.into_iter().filter(|t| cli.target == "all" || t.name() == cli.target).collect();
    for target in targets {
        let corpus = match target.corpus(&cli.corpus) {
            Ok(c) => c,
            Err(e) => {
                eprintln!("{}: cannot read the corpus in {}: {e}", target.name(), cli.corpus.display());
                return ExitCode::from(2);
            }
        };
        match fuzz(target, &corpus, Duration::from_secs(cli.seconds), cli.seed) {
            Ok(r) => println!(
                "{}: {} inputs{} in {:.1} s from {} seeds, no panic",
                target.name(),
                r.inputs,
                r.taken.map(|n| format!(" ({n} taken and stepped, the others refused)")).unwrap_or_default(),
                r.elapsed.as_secs_f64(),
                corpus.len()
            ),
            Err(e) => {
                eprintln!("{}: {e}", target.name());
                return ExitCode::FAILURE;
            }
        }
    }
    ExitCode::SUCCESS
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_target_is_a_value_of_the_command_line_and_nothing_else_is() {
        for name in Target::ALL.map(Target::name).into_iter().chain(["all"]) {
            assert_eq!(Cli::try_parse_from(["guqin-fuzz", name]).map(|c| c.target).ok().as_deref(), Some(name));
        }
        assert!(Cli::try_parse_from(["guqin-fuzz", "no-such-target"]).is_err());
    }
}
