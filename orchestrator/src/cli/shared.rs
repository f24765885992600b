//! What several commands take or do alike: loading a score and a rig, the twin run's arguments,
//! the calibration a run plays with, Ctrl-C.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use anyhow::Context;
use guqin_core::primitives::{Calibration, PrimitiveLibrary, Store, TwinOf};
use guqin_core::rig::Rig;
use guqin_core::score::{Score, load_score};
use orchestrator::commands;
use orchestrator::session::PerformOptions;
use run::RunFolder;
use sim::realism::Realism;

use super::Refused;

/// The score at `path`, or its refusal (FILE:LINE:COL: message).
pub fn score(path: &Path) -> anyhow::Result<Score> {
    load_score(path).map_err(|e| Refused(e.to_string()).into())
}

pub fn rig(path: Option<&Path>) -> anyhow::Result<Rig> {
    Ok(Rig::load_or_default(path)?)
}

/// The score (slowed to a feasible kappa with `--auto-kappa`) and the rig.
pub fn score_and_rig(path: &Path, rig_file: Option<&Path>, auto_kappa: bool) -> anyhow::Result<(Score, Rig)> {
    let mut score = score(path)?;
    let mut rig = rig(rig_file)?;
    if auto_kappa {
        let said =
            commands::auto_kappa(&mut score, &mut rig).map_err(|e| Refused(format!("{}: {e}", path.display())))?;
        for line in said {
            eprintln!("{line}");
        }
    }
    Ok((score, rig))
}

/// A flag set by Ctrl-C, for the long-running commands to stop cleanly.
pub fn cancel_on_interrupt() -> anyhow::Result<Arc<AtomicBool>> {
    let cancel = Arc::new(AtomicBool::new(false));
    let c = cancel.clone();
    ctrlc::set_handler(move || c.store(true, std::sync::atomic::Ordering::SeqCst))?;
    Ok(cancel)
}

/// Puts the calibration a run plays with into its rig and says which: the library at `path`
/// (`--primitives`), the rig's nominal primitives (`--nominal`), else the current calibration of
/// the rig (of the twin of the run's seed, on the twin) if `guqin calibrate` stored one.
pub fn use_calibration(opts: &mut PerformOptions, path: Option<&Path>, nominal: bool) -> anyhow::Result<Calibration> {
    let twin = opts.twin();
    calibrate_rig(&mut opts.rig, twin, path, nominal)
}

/// `use_calibration` for `rig`, on `twin` (None: a rig of hardware).
pub fn calibrate_rig(
    rig: &mut Rig,
    twin: Option<TwinOf>,
    path: Option<&Path>,
    nominal: bool,
) -> anyhow::Result<Calibration> {
    let store = Store::default_location();
    let (calibration, library) = match (path, nominal) {
        (Some(p), _) => (Calibration::Given(p.to_owned()), Some(PrimitiveLibrary::load(p, &rig.name)?)),
        (None, true) => (Calibration::Nominal, None),
        (None, false) => match store.current(&rig.name, twin)? {
            Some((p, library)) => (Calibration::Current(p), Some(library)),
            None => (Calibration::Nominal, None),
        },
    };
    let whose = twin.map_or(format!("rig {}", rig.name), |t| format!("rig {} on {t}", rig.name));
    match (&calibration, &library) {
        (Calibration::Given(p) | Calibration::Current(p), Some(l)) => eprintln!(
            "primitives: {} (calibrated {} on rig {}{}: {} plucks, {} contacts; {})",
            p.display(),
            l.date,
            l.rig,
            l.seed.map_or(String::new(), |s| format!(", twin seed {s}")),
            l.pluck.len(),
            l.contact.len(),
            if matches!(calibration, Calibration::Given(_)) {
                "--primitives".to_owned()
            } else {
                format!("the current calibration of {whose}")
            }
        ),
        _ if nominal => eprintln!("primitives: the rig's nominal ones (--nominal)"),
        _ => eprintln!(
            "primitives: the rig's nominal ones (no calibration of {whose} in {}: `guqin calibrate` stores one)",
            store.dir.display()
        ),
    }
    rig.primitives = library;
    Ok(calibration)
}

/// Where and how a twin run goes: the arguments calibration and the experiments share.
#[derive(clap::Args)]
pub struct TwinRun {
    /// Seed of the twin's perturbations and noise.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// How hard the twin is (`ideal`, or `lab` with a rig's imperfections).
    #[arg(long, value_enum, default_value_t = Realism::default())]
    pub realism: Realism,
    /// Output folder (default runs/<command>-<time>).
    #[arg(long)]
    pub out: Option<PathBuf>,
    #[arg(long)]
    pub rig_file: Option<PathBuf>,
    /// Join nodes already running at this Zenoh endpoint instead of launching them.
    #[arg(long)]
    pub connect: Option<String>,
    /// How long each node may take to come up, s (default: the rig's waits.nodes_up_s).
    #[arg(long)]
    pub node_timeout: Option<u64>,
    /// Where the node binaries are (default: beside guqin).
    #[arg(long)]
    pub bin_dir: Option<PathBuf>,
}

impl TwinRun {
    /// The score at `path` on the run's rig, `trials` trials of it.
    pub fn load(self, path: &Path, trials: usize, name: &str) -> anyhow::Result<PerformOptions> {
        let (score, rig) = score_and_rig(path, self.rig_file.as_deref(), false)?;
        Ok(self.options(score, rig, trials, name))
    }

    /// The run's options: `trials` of `score` on `rig`, into `out` or runs/<name>-<time>.
    pub fn options(self, score: Score, rig: Rig, trials: usize, name: &str) -> PerformOptions {
        let out = self.out.unwrap_or_else(|| RunFolder::default_for(Path::new(name)).root);
        let opts = PerformOptions::on_twin(
            score,
            rig,
            trials,
            self.seed,
            out,
            self.connect,
            self.node_timeout.map(Duration::from_secs),
        );
        PerformOptions { bin_dir: self.bin_dir, realism: self.realism, ..opts }
    }
}

/// A compiled schedule from a file; whether it is fit to play is for the nodes to say.
pub fn load_schedule(path: &Path) -> anyhow::Result<guqin_core::protocol::Schedule> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    guqin_core::protocol::decode(&bytes).with_context(|| format!("{}: not a schedule", path.display()))
}

/// What the commands that play a score take alike: the score, its trials, the twin's seed, the
/// run folder, the rig, the kappa and the primitives.
#[derive(clap::Args)]
pub struct Play {
    pub score: PathBuf,
    #[arg(long, default_value_t = 1)]
    pub trials: usize,
    /// Seed of the twin's perturbations and noise.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// How hard the twin is (`ideal`, or `lab` with a rig's imperfections).
    #[arg(long, value_enum, default_value_t = Realism::default())]
    pub realism: Realism,
    /// Run folder (default runs/<score>-<time>).
    #[arg(long)]
    pub out: Option<PathBuf>,
    #[arg(long)]
    pub rig_file: Option<PathBuf>,
    /// Slow the whole phrase (kappa) just enough for the arms, if the score is too fast.
    #[arg(long)]
    pub auto_kappa: bool,
    /// Play with this primitive library (TOML) instead of the rig's current calibration.
    #[arg(long, conflicts_with = "nominal")]
    pub primitives: Option<PathBuf>,
    /// Play with the rig's nominal primitives, not its current calibration.
    #[arg(long)]
    pub nominal: bool,
}

impl Play {
    /// The twin this run plays on.
    pub fn twin(&self) -> TwinOf {
        TwinOf { seed: self.seed, profile: self.realism.name() }
    }

    /// The run folder: `--out`, else runs/<score>-<time>.
    pub fn folder(&self) -> RunFolder {
        RunFolder::new(self.out.clone().unwrap_or_else(|| RunFolder::default_for(&self.score).root))
    }
}

/// Writes `performance`'s metrics.json and report.html to `folder` and prints its Table-I rows
/// and what went wrong; returns the report's path.
pub fn conclude(
    play: &Play,
    performance: &orchestrator::drivers::perform::Performance,
    rig: &Rig,
    mode: &str,
    calibration: &Calibration,
    folder: &RunFolder,
) -> anyhow::Result<PathBuf> {
    let used = calibration.library().map(|p| p.display().to_string());
    let html = performance.write(folder, rig, &play.score.display().to_string(), mode, used)?;
    print!("{}", run::report::table(&performance.trials));
    for line in run::report::diagnosis(&performance.trials, calibration, &play.score) {
        println!("{line}");
    }
    Ok(html)
}
