//! `guqin monitor`: every message under guqin/{rig}/** as readable JSON.

use std::time::Duration;

use transport::BusArgs;

#[derive(clap::Args)]
pub struct Args {
    #[command(flatten)]
    bus: BusArgs,
    /// Stop after this many seconds.
    #[arg(long)]
    duration: Option<f64>,
    /// Leave out keys starting with these (relative to guqin/{rig}/), e.g. audio/pcm.
    #[arg(long)]
    skip: Vec<String>,
}

impl Args {
    pub fn run(self) -> anyhow::Result<()> {
        orchestrator::commands::monitor(&self.bus, self.duration.map(Duration::from_secs_f64), &self.skip)
    }
}
