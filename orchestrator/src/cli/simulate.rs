//! `guqin simulate SCORE`: the score played on the twin in simulated time, in one process and as
//! fast as the machine allows; the run folder, the Table-I rows and what went wrong as `guqin
//! perform` gives them, and how much faster than real time it ran.

use std::path::PathBuf;

use orchestrator::drivers::simulated::{SimulateOptions, simulate};
use sim::world::WorldConfig;

use super::shared;

#[derive(clap::Args)]
pub struct Args {
    #[command(flatten)]
    play: shared::Play,
    /// Registration error bound of each arm's base on the twin, per axis, mm (what hand-eye
    /// calibration leaves; 0 for a twin whose arms stand exactly where the rig says).
    #[arg(long, default_value_t = WorldConfig::default().registration_mm)]
    registration_mm: f64,
    /// Play this compiled schedule (schedule.json of `guqin plan --out`) as it is.
    #[arg(long)]
    schedule: Option<PathBuf>,
}

impl Args {
    pub fn run(self) -> anyhow::Result<()> {
        let play = &self.play;
        // --auto-kappa searches on the instrument vision finds on the twin, in `simulate`.
        let (score, mut rig) = shared::score_and_rig(&play.score, play.rig_file.as_deref(), false)?;
        let folder = play.folder();
        let calibration = shared::calibrate_rig(&mut rig, Some(play.twin()), play.primitives.as_deref(), play.nominal)?;
        let opts = SimulateOptions {
            score,
            rig,
            trials: play.trials,
            world: WorldConfig {
                seed: play.seed,
                registration_mm: self.registration_mm,
                realism: play.realism,
                ..WorldConfig::default()
            },
            out: folder.root.clone(),
            schedule: self.schedule.as_deref().map(shared::load_schedule).transpose()?,
            auto_kappa: play.auto_kappa,
            verbose: true,
        };
        let simulated = simulate(&opts).map_err(|e| super::refusal_of(&play.score, e))?;
        let (performance, speed) = (simulated.performance, simulated.speed);
        let html = shared::conclude(play, &performance, &opts.rig, opts.score.mode_summary(), &calibration, &folder)?;
        println!(
            "simulated {:.1} s in {:.2} s ({:.1}x real time)",
            speed.simulated_s,
            speed.wall_s,
            speed.real_time_factor()
        );
        println!("report: {} and {}", folder.metrics().display(), html.display());
        Ok(())
    }
}
