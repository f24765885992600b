//! `guqin experiment table1 | transfer | hold-sweep`: the paper's experiments (section IV).

use std::path::PathBuf;

use clap::Subcommand;
use orchestrator::experiment;
use run::ExperimentFolder;
use run::calibration::Budget;
use run::experiments::{benchmark_modes, table1_markdown};

use super::Refused;
use super::shared::{self, TwinRun};

#[derive(Subcommand)]
pub enum Experiment {
    /// Table I: both benchmark modes (open, H7), N trials each, fixed primitives, no
    /// recalibration between trials; table1.md, table1.json and fig5-<mode>.svg in --out, each
    /// mode's run folder (metrics.json, report.html) beside them.
    Table1 {
        #[arg(long, default_value_t = 5)]
        trials: usize,
        #[command(flatten)]
        run: TwinRun,
        /// Play with this primitive library (TOML) instead of the rig's current calibration.
        #[arg(long, conflicts_with = "nominal")]
        primitives: Option<PathBuf>,
        /// Play with the rig's nominal primitives, not its current calibration.
        #[arg(long)]
        nominal: bool,
        /// Calibrate each mode's phrase first (from --primitives, if given), then play its
        /// trials with that library (MODE/calibration/primitives.toml).
        #[arg(long)]
        calibrate: bool,
        /// Where the benchmark scores are.
        #[arg(long, default_value = "scores")]
        scores: PathBuf,
    },
    /// Hand transfer (Q3): the open phrase with another right hand, swapped by rig
    /// configuration only, at the kappa it needs; transfer.md and transfer.json in --out.
    Transfer {
        /// The right hand: a hand of the rig (its name or the end of it, e.g. l20).
        #[arg(long)]
        right_hand: String,
        #[arg(long, default_value_t = 1)]
        trials: usize,
        #[arg(long, default_value = "scores/cang-hai-xiao-open.toml")]
        score: PathBuf,
        #[command(flatten)]
        run: TwinRun,
    },
    /// The harmonic hold sweep (Fig. 7a): the phrase with harmonics played once per commanded
    /// hold; hold-sweep.md, hold-sweep.json and hold-sweep.html (tactile traces) in --out.
    HoldSweep {
        /// Commanded holds after the pluck, ms.
        #[arg(long, value_delimiter = ',', default_value = "1,100,150")]
        holds: Vec<f64>,
        #[arg(long, default_value = "scores/cang-hai-xiao-h7.toml")]
        score: PathBuf,
        #[command(flatten)]
        run: TwinRun,
    },
}

impl Experiment {
    pub fn run(self) -> anyhow::Result<()> {
        match self {
            Experiment::Table1 { trials, run, primitives, nominal, calibrate, scores } => {
                let rig = shared::rig(run.rig_file.as_deref())?;
                let modes = benchmark_modes(&scores);
                let first = shared::score(&modes[0].score)?;
                let mut base = run.options(first, rig, trials, "table1");
                shared::use_calibration(&mut base, primitives.as_deref(), nominal)?;
                let out = ExperimentFolder::new(&base.out);
                let cancel = shared::cancel_on_interrupt()?;
                let table = experiment::table1(&base, &modes, calibrate.then(Budget::default), cancel)?;
                let pairs: Vec<_> = modes.iter().zip(&table.modes).collect();
                print!("{}", table1_markdown(&pairs));
                println!("table 1: {} and {}", out.table1_md().display(), out.table1_json().display());
            }
            Experiment::Transfer { right_hand, trials, score, run } => {
                let mut base = run.load(&score, trials, "transfer")?;
                let rig = &mut base.rig;
                let hand =
                    rig.hands.keys().find(|k| **k == right_hand || k.ends_with(&format!("-{right_hand}"))).cloned();
                let Some(hand) = hand else {
                    let have = rig.hands.keys().cloned().collect::<Vec<_>>().join(", ");
                    return Err(Refused(format!("the rig has no hand {right_hand:?} (it has {have})")).into());
                };
                eprintln!("transfer: right hand {} -> {hand} (rig configuration only)", rig.right.hand);
                rig.right.hand = hand;
                let out = ExperimentFolder::new(&base.out);
                experiment::transfer(&base, shared::cancel_on_interrupt()?)?;
                print!("{}", std::fs::read_to_string(out.transfer_md())?);
            }
            Experiment::HoldSweep { holds, score, run } => {
                let base = run.load(&score, 1, "hold-sweep")?;
                let out = ExperimentFolder::new(&base.out);
                experiment::hold_sweep(&base, &holds, shared::cancel_on_interrupt()?)?;
                print!("{}", std::fs::read_to_string(out.hold_sweep_md())?);
                println!("hold sweep: {}", out.hold_sweep_html().display());
            }
        }
        Ok(())
    }
}
