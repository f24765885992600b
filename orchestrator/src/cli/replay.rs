//! `guqin replay RUN/session.mcap`: a recorded run republished on the bus.

use std::path::PathBuf;

use orchestrator::drivers::replay::{ReplayOptions, replay};
use transport::BusArgs;

#[derive(clap::Args)]
pub struct Args {
    file: PathBuf,
    #[command(flatten)]
    bus: BusArgs,
    /// Pace against the recording (1 real time, 0 as fast as possible).
    #[arg(long, default_value_t = 1.0)]
    speed: f64,
    /// Also write each trial's replayed audio here as trial-N.wav, for `guqin eval`.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Serve the replay to the Foxglove app (a Foxglove WebSocket server) at ADDR:PORT.
    #[arg(long, num_args = 0..=1, default_missing_value = orchestrator::view::server::DEFAULT_ADDR, value_name = "ADDR:PORT")]
    foxglove: Option<std::net::SocketAddr>,
}

impl Args {
    pub fn run(self) -> anyhow::Result<()> {
        let bus = self.bus;
        let opts = ReplayOptions {
            session: self.file,
            rig: bus.rig,
            connect: bus.connect,
            listen: bus.listen,
            speed: self.speed,
            out: self.out,
            foxglove: self.foxglove,
        };
        let done = replay(&opts)?;
        println!("replayed {} messages from {}", done.messages, opts.session.display());
        for w in &done.wavs {
            println!("wrote {}", w.display());
        }
        Ok(())
    }
}
