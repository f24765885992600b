//! `guqin router`: the deployment's Zenoh router, until interrupted.

use std::path::PathBuf;
use std::time::Duration;

use anyhow::Context;

#[derive(clap::Args)]
pub struct Args {
    /// The router's configuration, e.g. config/router.json5.
    #[arg(long)]
    config: PathBuf,
    /// Listen here instead of the configuration's endpoints.
    #[arg(long)]
    listen: Vec<String>,
    /// The users file instead of the configuration's dictionary_file.
    #[arg(long)]
    credentials: Option<PathBuf>,
}

impl Args {
    pub fn run(self) -> anyhow::Result<()> {
        let session = transport::deploy::open_router(&self.config, &self.listen, self.credentials.as_deref())
            .with_context(|| format!("starting the router from {}", self.config.display()))?;
        println!("router {} up ({}); Ctrl-C stops it", session.zid(), self.config.display());
        let stop = transport::shutdown_flag();
        while !stop.load(std::sync::atomic::Ordering::Relaxed) {
            std::thread::sleep(Duration::from_millis(100));
        }
        Ok(())
    }
}
