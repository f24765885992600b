//! vision-node: takes a frame from its source (the bus's `vision/frame`, or a frame folder),
//! locates the instrument, publishes `vision/geometry` and serves it and the frame's debug
//! overlay (`vision/overlay`) to whoever asks, late joiners included.

use std::path::PathBuf;
use std::sync::atomic::Ordering;
use std::time::Duration;

use clap::Parser;
use guqin_core::protocol::{Node, VisionOverlay};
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
    let geometry_queries = bus.serve(&keys.vision_geometry_service())?;
    let overlay_queries = bus.serve(&keys.vision_overlay())?;
    let mut geometry = None;
    let mut overlay = None;
    // Why there is no geometry, once a frame has been looked at; until then queries go unanswered.
    let mut why: Option<String> = None;
    while !stop.load(Ordering::Relaxed) {
        if geometry.is_none() {
            match source.frame() {
                Ok(frame) => {
                    let found = vision::locate(&frame, &rig);
                    let drawn = match &found {
                        Ok(l) => vision::overlay::draw(&frame.color_png, Ok(l)),
                        Err(e) => vision::overlay::draw(&frame.color_png, Err(&e.to_string())),
                    };
                    overlay = drawn
                        .map(|png| VisionOverlay { t_ns: frame.t_ns, png })
                        .map_err(|e| tracing::warn!(error = %e, "no overlay"))
                        .ok();
                    match found {
                        Ok(l) => {
                            bus.put(&keys.vision_geometry(), &l.geometry)?;
                            let u = l.geometry.uncertainty.unwrap_or_default();
                            tracing::info!(pose_deg = u.pose_deg, "instrument located");
                            geometry = Some(l.geometry);
                        }
                        Err(e) => {
                            tracing::warn!(error = %e, "the instrument is not in this frame");
                            why = Some(e.to_string());
                        }
                    }
                }
                Err(e) => tracing::debug!(error = %e, "no frame"),
            }
        }
        if let Some(q) = geometry_queries.recv_timeout(Duration::from_millis(50)) {
            match (&geometry, &why) {
                (Some(g), _) => q.reply(g)?,
                (None, Some(why)) => q.reply_err(&format!("the instrument was not found: {why}"))?,
                (None, None) => {}
            }
        }
        if let Some(q) = overlay_queries.recv_timeout(Duration::ZERO) {
            match &overlay {
                Some(o) => q.reply_binary(o)?,
                None => q.reply_err("no frame looked at yet")?,
            }
        }
    }
    Ok(())
}
