//! `guqin keys`: the rig's key-expressions.

#[derive(clap::Args)]
pub struct Args {
    #[arg(long, default_value = "default")]
    rig: String,
    /// Only the expression that covers the whole rig.
    #[arg(long)]
    all: bool,
}

impl Args {
    pub fn run(self) -> anyhow::Result<()> {
        let keys = guqin_core::protocol::Keys::new(&self.rig)?;
        if self.all {
            println!("{}", keys.all());
        } else {
            for (name, key) in keys.table() {
                println!("{name:<22} {key}");
            }
        }
        Ok(())
    }
}
