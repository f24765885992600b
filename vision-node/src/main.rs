//! vision-node: asks the camera source for a frame, locates the instrument, and publishes and
//! serves `vision/geometry`.

use std::sync::atomic::Ordering;
use std::time::Duration;

use clap::Parser;
use guqin_core::protocol::{BinaryMessage, FrameRequest, Node, RgbdFrame, encode};
use transport::{NodeArgs, NodeStart};

#[derive(Parser)]
#[command(about = "Vision node: RGB-D frames to guqin pose, strings and hui")]
struct Cli {
    #[command(flatten)]
    node: NodeArgs,
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    let NodeStart { bus, rig, stop } = transport::start(Node::Vision, &cli.node)?;
    let keys = bus.keys().clone();
    let served = bus.serve(&keys.vision_geometry())?;
    let mut geometry = None;
    while !stop.load(Ordering::Relaxed) {
        if geometry.is_none() {
            match bus.query_bytes(&keys.vision_frame(), encode(&FrameRequest {}), Duration::from_secs(2)) {
                Ok(bytes) => match RgbdFrame::from_bytes(&bytes).map_err(anyhow::Error::from).and_then(|f| Ok(vision::locate(&f, &rig)?)) {
                    Ok(g) => {
                        bus.put(&keys.vision_geometry(), &g)?;
                        tracing::info!("instrument located");
                        geometry = Some(g);
                    }
                    Err(e) => tracing::warn!(error = %e, "frame rejected"),
                },
                Err(e) => tracing::debug!(error = %e, "no frame yet"),
            }
        }
        if let Some(q) = served.recv_timeout(Duration::from_millis(100)) {
            match &geometry {
                Some(g) => q.reply(g)?,
                None => q.reply_err("the instrument has not been located yet")?,
            }
        }
    }
    Ok(())
}
