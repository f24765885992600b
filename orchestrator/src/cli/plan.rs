//! `guqin plan SCORE`: the schedule compiled offline against the rig's nominal geometry, as a
//! table, JSON, or files (schedule.json, timeline.svg).

use std::path::PathBuf;

use orchestrator::commands;

use super::{Refused, shared};

#[derive(clap::Args)]
pub struct Args {
    score: PathBuf,
    #[arg(long)]
    json: bool,
    #[arg(long)]
    out: Option<PathBuf>,
    #[arg(long)]
    rig_file: Option<PathBuf>,
    /// Slow the whole phrase (kappa) just enough for the arms, if the score is too fast.
    #[arg(long)]
    auto_kappa: bool,
}

impl Args {
    pub fn run(self) -> anyhow::Result<()> {
        let written_kappa = shared::score(&self.score)?.kappa;
        let (score, rig) = shared::score_and_rig(&self.score, self.rig_file.as_deref(), self.auto_kappa)?;
        let schedule = commands::plan(&score, &rig).map_err(|e| Refused(format!("{}: {e}", self.score.display())))?;
        if let Some(dir) = self.out {
            std::fs::create_dir_all(&dir)?;
            std::fs::write(dir.join("schedule.json"), guqin_core::protocol::encode(&schedule))?;
            std::fs::write(dir.join("timeline.svg"), run::report::timeline_svg(&schedule))?;
        }
        if self.json {
            println!("{}", String::from_utf8(guqin_core::protocol::encode(&schedule))?);
        } else {
            print!("{}", commands::plan_table(&schedule));
            let needs = commands::needs(&score, &rig).map_err(|e| Refused(format!("{}: {e}", self.score.display())))?;
            print!("{}", commands::tempo_table(score.kappa, written_kappa, &needs));
        }
        Ok(())
    }
}
