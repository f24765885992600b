//! `guqin calibrate [SCORE] [--all]`: both hands calibrated by listening and touch, the library
//! written to the run folder and merged into the rig's current calibration.

use std::path::PathBuf;

use guqin_core::primitives::{PrimitiveLibrary, Store};
use orchestrator::drivers::calibrate::{Scope, calibrate, every_string_score};
use run::calibration::Budget;
use sim::world::WorldConfig;

use super::shared::{self, TwinRun};

#[derive(clap::Args)]
pub struct Args {
    /// The score whose (finger, string) pairs and harmonic strings are calibrated (with
    /// --all, only its tuning is used).
    #[arg(required_unless_present = "all")]
    score: Option<PathBuf>,
    /// Every (finger, string) of the right hand and every string's contact of the left, for
    /// a rig that plays many pieces (zheng diao unless a SCORE gives the tuning).
    #[arg(long)]
    all: bool,
    #[command(flatten)]
    run: TwinRun,
    /// Start from this library's offsets instead of the current calibration (or, with
    /// none, the visual estimate).
    #[arg(long)]
    start: Option<PathBuf>,
    /// Stop a (finger, string) once L_A is at most this.
    #[arg(long, default_value_t = Budget::default().threshold)]
    threshold: f64,
    /// Trial plucks per (finger, string) at most.
    #[arg(long, default_value_t = Budget::default().trials)]
    budget: usize,
    /// Calibrate the twin of --seed in simulated time, in one process (as `guqin simulate`
    /// plays), instead of on the local stack.
    #[arg(long, conflicts_with = "connect")]
    simulate: bool,
}

impl Args {
    pub fn run(self) -> anyhow::Result<()> {
        let opts = match &self.score {
            Some(path) => self.run.load(path, 1, "calibration")?,
            None => {
                let rig = shared::rig(self.run.rig_file.as_deref())?;
                self.run.options(every_string_score()?, rig, 1, "calibration")
            }
        };
        let out = opts.out.clone();
        let store = Store::default_location();
        let start = match self.start {
            Some(p) => Some(PrimitiveLibrary::load(&p, &opts.rig.name)?),
            None => store.current(&opts.rig.name, opts.twin())?.map(|(p, library)| {
                eprintln!("starting from the current calibration {}", p.display());
                library
            }),
        };
        let scope = if self.all { Scope::Everything } else { Scope::Score };
        let budget = Budget { threshold: self.threshold, trials: self.budget };
        let library = if self.simulate {
            let world = WorldConfig { seed: opts.seed, realism: opts.realism, ..WorldConfig::default() };
            orchestrator::drivers::simulated::calibrate(&opts, &world, start.as_ref(), budget, scope)?
        } else {
            calibrate(&opts, start.as_ref(), budget, scope, shared::cancel_on_interrupt()?)?
        };
        println!("finger  string  dy mm  dz mm    L_A  trials");
        for p in &library.pluck {
            println!(
                "{:<7} {:>6} {:>6.0} {:>6.0} {:>6.3} {:>7}",
                format!("{:?}", p.finger).to_lowercase(),
                p.string.number(),
                p.offset[1] * 1e3,
                p.offset[2] * 1e3,
                p.loss,
                p.trials
            );
        }
        if let Ok(table2) = std::fs::read_to_string(out.join("table2.md")) {
            print!("{table2}");
        }
        println!("primitives: {}", out.join("primitives.toml").display());
        let current = store.store(&library, opts.twin())?;
        println!("stored as the current calibration (guqin perform uses it): {}", current.display());
        Ok(())
    }
}
