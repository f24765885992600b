//! `guqin deploy`: the Zenoh configuration of a multi-host deployment.

use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    #[arg(long, default_value = "default")]
    rig: String,
    /// Where the hosts reach the router.
    #[arg(long, default_value = "tcp/10.0.0.1:7447")]
    router: Vec<String>,
    /// Where the router listens.
    #[arg(long, default_value = "tcp/0.0.0.0:7447")]
    listen: Vec<String>,
    /// TLS on every link with DIR/ca.pem, DIR/router.pem and DIR/router-key.pem (use tls/
    /// endpoints in --router and --listen).
    #[arg(long, value_name = "DIR")]
    tls: Option<PathBuf>,
    /// Also write OUT/credentials.txt with a fresh random password per node and the monitor.
    #[arg(long)]
    new_credentials: bool,
    #[arg(long, default_value = "config")]
    out: PathBuf,
}

impl Args {
    pub fn run(self) -> anyhow::Result<()> {
        let keys = guqin_core::protocol::Keys::new(&self.rig)?;
        let written = orchestrator::commands::deploy(
            &keys,
            &self.router,
            &self.listen,
            self.tls.as_deref(),
            self.new_credentials,
            &self.out,
        )?;
        for path in written {
            println!("wrote {}", path.display());
        }
        Ok(())
    }
}
