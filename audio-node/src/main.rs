//! audio-node: hears the twin's `audio/pcm` stream, a microphone or a WAV file, and publishes
//! every acoustic event on `audio/event`, with the string candidates of the current schedule.

use audio::node::ListenArgs;
use clap::Parser;
use guqin_core::protocol::Node;
use transport::{NodeArgs, NodeStart};

#[derive(Parser)]
#[command(about = "Audio node: PCM in, acoustic events (onset, string, f0, loudness, SNR) out")]
struct Cli {
    #[command(flatten)]
    node: NodeArgs,
    #[command(flatten)]
    listen: ListenArgs,
}

fn main() -> std::process::ExitCode {
    match run(Cli::parse()) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("audio-node: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn run(cli: Cli) -> anyhow::Result<()> {
    let NodeStart { bus, rig: _, stop } = transport::start(Node::Audio, &cli.node)?;
    Ok(audio::node::serve(bus, &cli.listen, stop)?)
}
