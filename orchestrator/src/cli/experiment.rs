//! `guqin experiment table1 | transfer | hold-sweep`: the paper's experiments (section IV);
//! `guqin experiment repertoire`: the repertoire benchmark.

use std::path::{Path, PathBuf};
use std::time::Duration;

use clap::Subcommand;
use guqin_core::primitives::{Store, TwinOf};
use orchestrator::drivers::calibrate::Scope;
use orchestrator::drivers::experiment;
use orchestrator::drivers::repertoire::{ImportRules, Live, RepertoireFolder, RepertoireOptions};
use orchestrator::session::PerformOptions;
use repertoire::{Key, Options, TuningLine, TuningTable};
use run::ExperimentFolder;
use run::RunFolder;
use run::calibration::Budget;
use run::experiments::{benchmark_modes, table1_markdown};
use sim::realism::Realism;
use sim::world::WorldConfig;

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
    /// The repertoire benchmark: score TOML and MusicXML files (or folders of them), each phrase
    /// imported as `guqin import` does, planned at the kappa it needs (--auto-kappa) and played
    /// on the twin in simulated time (or --live over Zenoh) into OUT/phrases/NNN-NAME/ (the run
    /// folder `guqin perform` writes); repertoire.md, repertoire.json and repertoire.html in --out.
    Repertoire(Box<RepertoireArgs>),
}

#[derive(clap::Args)]
pub struct RepertoireArgs {
    /// Score TOML and MusicXML files (.xml, .musicxml, .mxl), or folders of them.
    #[arg(required = true)]
    inputs: Vec<PathBuf>,
    /// The tuning of every MusicXML piece, as `guqin import --tuning` takes it.
    #[arg(long)]
    tuning: Option<String>,
    /// A CSV of `piece name,tuning line` rows, looked up by file stem (or the stem before `_N`).
    #[arg(long)]
    tuning_table: Option<PathBuf>,
    /// Movable-do: written C sounds this key.
    #[arg(long)]
    key: Option<String>,
    /// Quarter notes a minute (default: the file's tempo, else 60).
    #[arg(long)]
    bpm: Option<f64>,
    /// Refuse a phrase at its first note that cannot be played, instead of leaving such notes
    /// out (as the import does by default, each named).
    #[arg(long)]
    strict: bool,
    /// Seed of the twin every phrase plays on.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Phrases played at once.
    #[arg(long, default_value_t = 1)]
    jobs: usize,
    /// Output folder (default runs/repertoire-<time>).
    #[arg(long)]
    out: Option<PathBuf>,
    #[arg(long)]
    rig_file: Option<PathBuf>,
    /// Play with this primitive library (TOML) instead of the rig's current calibration.
    #[arg(long, conflicts_with = "nominal")]
    primitives: Option<PathBuf>,
    /// Play with the rig's nominal primitives, not its current calibration.
    #[arg(long)]
    nominal: bool,
    /// Registration error bound of each arm's base on the twin, per axis, mm (simulated
    /// time; a live twin has its default).
    #[arg(long, default_value_t = sim::world::WorldConfig::default().registration_mm, conflicts_with = "live")]
    registration_mm: f64,
    /// Play each phrase live over Zenoh on a local stack of the twin (as `guqin perform`),
    /// instead of in simulated time.
    #[arg(long)]
    live: bool,
    /// With --live: how long each node may take to come up, s (default: the rig's waits.nodes_up_s).
    #[arg(long)]
    node_timeout: Option<u64>,
    /// With --live: where the node binaries are (default: beside guqin).
    #[arg(long)]
    bin_dir: Option<PathBuf>,
}

impl RepertoireArgs {
    fn run(self) -> anyhow::Result<()> {
        let refuse = |e: String| anyhow::Error::from(Refused(e));
        let line = self.tuning.as_deref().map(TuningLine::parse).transpose().map_err(|e| refuse(e.to_string()))?;
        let table =
            self.tuning_table.as_deref().map(TuningTable::load).transpose().map_err(|e| refuse(e.to_string()))?;
        let key = self.key.as_deref().map(Key::parse).transpose().map_err(|e| refuse(e.to_string()))?;
        let extensions = [&repertoire::MUSICXML[..], &["toml"]].concat();
        let files = repertoire::files_with(&self.inputs, &extensions)?;
        if files.is_empty() {
            return Err(refuse("no score TOML or MusicXML files in the inputs".into()));
        }
        let mut rig = shared::rig(self.rig_file.as_deref())?;
        // The repertoire plays on the ideal twin of its seed.
        let twin = TwinOf { seed: self.seed, profile: Realism::Ideal.name() };
        let calibration = shared::calibrate_rig(&mut rig, Some(twin), self.primitives.as_deref(), self.nominal)?;
        let out = self.out.unwrap_or_else(|| RunFolder::default_for(Path::new("repertoire")).root);
        let world = WorldConfig { seed: self.seed, registration_mm: self.registration_mm, ..WorldConfig::default() };
        let calibration = match calibration.library() {
            Some(p) => p.display().to_string(),
            None if self.nominal => "the rig's nominal primitives".to_owned(),
            // The twin's registration error leaves every harmonic gated out uncalibrated.
            None => {
                eprintln!("no calibration of {twin}: calibrating every string first");
                let score = orchestrator::drivers::calibrate::every_string_score()?;
                let opts =
                    PerformOptions::on_twin(score, rig.clone(), 1, self.seed, out.join("calibration"), None, None);
                let library = orchestrator::drivers::simulated::calibrate(
                    &opts,
                    &world,
                    None,
                    Budget::default(),
                    Scope::Everything,
                )?;
                let stored = Store::default_location().store(&library, Some(twin))?;
                eprintln!("stored as the current calibration of {twin}: {}", stored.display());
                rig.primitives = Some(library);
                stored.display().to_string()
            }
        };
        let base = Options { bpm: self.bpm, strict: self.strict, ..Options::default() };
        let opts = RepertoireOptions {
            files,
            import: ImportRules { line, table, key, base },
            rig,
            calibration,
            world,
            jobs: self.jobs,
            out: out.clone(),
            live: self
                .live
                .then(|| -> anyhow::Result<Live> {
                    let node_timeout = self.node_timeout.map(Duration::from_secs);
                    Ok(Live { bin_dir: self.bin_dir.clone(), node_timeout, cancel: shared::cancel_on_interrupt()? })
                })
                .transpose()?,
        };
        let report = orchestrator::drivers::repertoire::repertoire(&opts)?;
        let folder = RepertoireFolder(out);
        println!("{}", report.headline());
        println!(
            "repertoire: {}, {} and {}",
            folder.markdown().display(),
            folder.json().display(),
            folder.html().display()
        );
        if report.overall.played == 0 {
            return Err(refuse(format!("no phrase played (each row of {} says why)", folder.markdown().display())));
        }
        Ok(())
    }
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
            Experiment::Repertoire(args) => args.run()?,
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
