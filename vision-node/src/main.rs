//! vision-node: takes a frame from its source (the bus's `vision/frame`, or a frame folder),
//! locates the instrument, and publishes and serves `vision/geometry`.

use std::path::PathBuf;
use std::sync::atomic::Ordering;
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
    let keys = bus.keys().clone();
    let mut source: Box<dyn FrameSource> = match &cli.frames {
        Some(dir) => Box::new(FileSource::new(dir)),
        None => Box::new(BusSource::new(bus.clone(), Duration::from_secs(2))),
    };
    tracing::info!("frames from {}", source.describe());
    let served = bus.serve(&keys.vision_geometry())?;
    let mut geometry = None;
    let mut why = String::from("no frame yet");
    while !stop.load(Ordering::Relaxed) {
        if geometry.is_none() {
            match source.frame().map_err(anyhow::Error::from).and_then(|f| Ok(vision::locate(&f, &rig)?)) {
                Ok(g) => {
                    bus.put(&keys.vision_geometry(), &g)?;
                    tracing::info!("instrument located");
                    geometry = Some(g);
                }
                Err(e) => {
                    tracing::warn!(error = %e, "no geometry from this frame");
                    why = format!("{e:#}");
                }
            }
        }
        if let Some(q) = served.recv_timeout(Duration::from_millis(100)) {
            match &geometry {
                Some(g) => q.reply(g)?,
                None => q.reply_err(&format!("the instrument has not been located: {why}"))?,
            }
        }
    }
    Ok(())
}
