//! vision-node: takes a frame from its source (the bus's `vision/frame`, or a frame folder),
//! locates the instrument, publishes `vision/geometry` and serves it and the frame's debug
//! overlay (`vision/overlay`) to whoever asks, late joiners included.

use std::path::PathBuf;
use std::time::Duration;

use clap::Parser;
use guqin_core::protocol::Node;
use transport::{NodeArgs, NodeStart};
use vision::source::{BusSource, FileSource, FrameSource};

#[derive(Parser)]
#[command(about = "Vision node: RGB-D frames to guqin pose, strings and hui")]
struct Cli {
    #[command(flatten)]
    node: NodeArgs,
    /// A recorded frame folder (color.png, depth.png in mm, camera.json) instead of the bus's
    /// vision/frame.
    #[arg(long)]
    frames: Option<PathBuf>,
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    let NodeStart { bus, rig, stop } = transport::start(Node::Vision, &cli.node)?;
    let source: Box<dyn FrameSource> = match &cli.frames {
        Some(dir) => Box::new(FileSource::new(dir)),
        None => Box::new(BusSource::new(bus.clone(), Duration::from_secs_f64(rig.waits.frame_s))),
    };
    Ok(vision::node::serve(bus, &rig, source, stop)?)
}
