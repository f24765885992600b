//! sim-world: the digital twin on the bus. Plays the arms' controllers, the strings, the tactile
//! sensor, the camera and the microphone in real time on the performance clock.

use std::process::ExitCode;

use clap::Parser;
use guqin_core::protocol::Node;
use guqin_core::rig::Rig;
use sim::node::TwinArgs;
use sim::render::RenderArgs;
use transport::{NodeArgs, NodeStart};

#[derive(Parser)]
#[command(about = "Digital twin of the guqin rig: arms, strings, tactile sensor, camera, microphone")]
struct Cli {
    #[command(subcommand)]
    command: Option<Offline>,
    #[command(flatten)]
    node: NodeArgs,
    #[command(flatten)]
    twin: TwinArgs,
}

#[derive(clap::Subcommand)]
enum Offline {
    /// Render an ideal performance of a score (no robots) to a WAV file: a reference template.
    Render(RenderArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let done = match &cli.command {
        Some(Offline::Render(args)) => render(&cli, args),
        None => serve(&cli).map(|()| ExitCode::SUCCESS),
    };
    done.unwrap_or_else(|e| {
        eprintln!("error: {e:#}");
        ExitCode::FAILURE
    })
}

fn serve(cli: &Cli) -> anyhow::Result<()> {
    let NodeStart { bus, rig, stop } = transport::start(Node::Sim, &cli.node)?;
    Ok(sim::node::serve(bus, &rig, &cli.twin, stop)?)
}

/// A malformed score is refused with its located error and status 2, as `guqin` does.
fn render(cli: &Cli, args: &RenderArgs) -> anyhow::Result<ExitCode> {
    let rig = Rig::load_or_default(cli.node.rig_file.as_deref())?;
    let score = match guqin_core::score::load_score(&args.score) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("{e}");
            return Ok(ExitCode::from(2));
        }
    };
    let seconds = sim::render::write(&score, &rig, args, cli.twin.drift_cents)?;
    println!("{}: {seconds:.1} s of ideal performance", args.out.display());
    Ok(ExitCode::SUCCESS)
}
