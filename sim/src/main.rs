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
    /// Write one frame of the twin's camera as a frame folder (color.png, depth.png,
    /// camera.json, as a lab records from its own camera) with the instrument's true placement
    /// beside it (truth.json, as geometry.json is written), for `guqin vision`.
    Frame {
        /// The folder to write.
        out: std::path::PathBuf,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let done = match &cli.command {
        Some(Offline::Render(args)) => render(&cli, args),
        Some(Offline::Frame { out }) => frame(&cli, out).map(|()| ExitCode::SUCCESS),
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

fn frame(cli: &Cli, out: &std::path::Path) -> anyhow::Result<()> {
    let rig = Rig::load_or_default(cli.node.rig_file.as_deref())?;
    let truth = sim::world::true_geometry(&rig, &cli.twin.config());
    let frame = sim::camera::render(
        &rig.camera,
        &rig.guqin.model,
        &truth,
        &mut cli.twin.imaging(),
        guqin_core::clock::Stamp::default(),
    )?;
    guqin_core::frame_folder::write(out, &frame)?;
    std::fs::write(out.join("truth.json"), serde_json::to_vec_pretty(&truth)?)?;
    println!("{}: the twin's camera, seed {}", out.display(), cli.twin.seed);
    Ok(())
}
