//! `guqin simulate SCORE`: the score played on the twin in simulated time, in one process and as
//! fast as the machine allows; the run folder, the Table-I rows and what went wrong as `guqin
//! perform` gives them, and how much faster than real time it ran.

use std::path::PathBuf;

use orchestrator::simulated::{SimulateOptions, simulate};
use run::{RunFolder, report};
use sim::world::WorldConfig;

use super::shared;

#[derive(clap::Args)]
pub struct Args {
    score: PathBuf,
    #[arg(long, default_value_t = 1)]
    trials: usize,
    /// Seed of the twin's perturbations and noise (the twin `guqin perform --seed` plays on).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Run folder (default runs/<score>-<time>).
    #[arg(long)]
    out: Option<PathBuf>,
    #[arg(long)]
    rig_file: Option<PathBuf>,
    /// Slow the whole phrase (kappa) just enough for the arms, if the score is too fast.
    #[arg(long)]
    auto_kappa: bool,
    /// Play with this primitive library (TOML) instead of the rig's current calibration.
    #[arg(long, conflicts_with = "nominal")]
    primitives: Option<PathBuf>,
    /// Play with the rig's nominal primitives, not its current calibration.
    #[arg(long)]
    nominal: bool,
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
        let (score, mut rig) = shared::score_and_rig(&self.score, self.rig_file.as_deref(), self.auto_kappa)?;
        let folder = RunFolder::new(self.out.unwrap_or_else(|| RunFolder::default_for(&self.score).root));
        let calibration = shared::calibrate_rig(&mut rig, Some(self.seed), self.primitives.as_deref(), self.nominal)?;
        let opts = SimulateOptions {
            score,
            rig,
            trials: self.trials,
            world: WorldConfig { seed: self.seed, registration_mm: self.registration_mm, ..WorldConfig::default() },
            out: folder.root.clone(),
            schedule: self.schedule.as_deref().map(shared::load_schedule).transpose()?,
            verbose: true,
        };
        let simulated = simulate(&opts).map_err(|e| super::refusal_of(&self.score, e))?;
        let (performance, speed) = (simulated.performance, simulated.speed);
        let used = calibration.library().map(|p| p.display().to_string());
        let (score, mode) = (self.score.display().to_string(), opts.score.mode_summary());
        let html = performance.write(&folder, &opts.rig, &score, mode, used)?;
        print!("{}", report::table(&performance.trials));
        for line in report::diagnosis(&performance.trials, &calibration, &self.score) {
            println!("{line}");
        }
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
