//! `guqin eval --score SCORE TRIAL.wav...`: Table-I metrics of recordings against a reference
//! recording, or against the score's own timing.

use std::path::PathBuf;

use orchestrator::commands;

#[derive(clap::Args)]
pub struct Args {
    #[arg(long)]
    score: PathBuf,
    #[arg(long)]
    reference: Option<PathBuf>,
    #[arg(required = true)]
    trials: Vec<PathBuf>,
    #[arg(long)]
    json: bool,
}

impl Args {
    pub fn run(self) -> anyhow::Result<()> {
        let score = super::shared::score(&self.score)?;
        let results = commands::eval(&score, self.reference.as_deref(), &self.trials)?;
        if self.json {
            println!("{}", serde_json::to_string(&results)?);
        } else {
            print!("{}", run::report::table(&results));
        }
        Ok(())
    }
}
