//! `guqin report RUN`: report.html written again from the run folder.

use std::path::PathBuf;

use run::RunFolder;

#[derive(clap::Args)]
pub struct Args {
    run: PathBuf,
    #[arg(long)]
    rig_file: Option<PathBuf>,
}

impl Args {
    pub fn run(self) -> anyhow::Result<()> {
        let rig = super::shared::rig(self.rig_file.as_deref())?;
        let folder = RunFolder::new(self.run);
        let metrics = folder.read_metrics()?;
        println!("report: {}", run::report::write_html(&folder, &rig, &metrics.trials)?.display());
        Ok(())
    }
}
