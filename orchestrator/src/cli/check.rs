//! `guqin check SCORE`: the score parses and is valid, or the first error with its place.

use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    score: PathBuf,
}

impl Args {
    pub fn run(self) -> anyhow::Result<()> {
        let s = super::shared::score(&self.score)?;
        println!(
            "{}: ok, {} events, {:.1} s, {}",
            self.score.display(),
            s.events.len(),
            s.duration() * s.kappa,
            s.mode_summary()
        );
        Ok(())
    }
}
