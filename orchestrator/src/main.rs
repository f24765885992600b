//! guqin: the operator's command line. check, plan, perform, eval, monitor.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use anyhow::Context;
use clap::{Parser, Subcommand};
use guqin_core::primitives::{Calibration, PrimitiveLibrary, Store};
use guqin_core::rig::Rig;
use guqin_core::score::{Score, load_score};
use orchestrator::calibrate::Scope;
use orchestrator::perform::perform;
use orchestrator::replay::{ReplayOptions, replay};
use orchestrator::session::{Listen, PerformOptions, PlanRefused, ScheduleRefused};
use orchestrator::{commands, experiment};
use run::calibration::Budget;
use run::{RunFolder, report};
use transport::BusArgs;

#[derive(Parser)]
#[command(name = "guqin", about = "Phrase-level robotic guqin performance", version)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Validate a score: exit 0, or 2 with FILE:LINE:COL: message.
    Check { score: PathBuf },
    /// Compile a score offline against the rig's nominal geometry.
    Plan {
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
    },
    /// Play a score: the local stack on loopback, or the nodes at --connect.
    Perform {
        score: PathBuf,
        #[arg(long, default_value_t = 1)]
        trials: usize,
        /// Seed of the twin's perturbations and noise.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Run folder (default runs/<score>-<time>).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Join nodes already running at this Zenoh endpoint instead of launching them.
        #[arg(long)]
        connect: Option<String>,
        /// Loopback port the local stack meets on (default: a free one), for monitors to join.
        #[arg(long)]
        port: Option<u16>,
        /// Where the node binaries are (default: beside guqin).
        #[arg(long)]
        bin_dir: Option<PathBuf>,
        #[arg(long)]
        rig_file: Option<PathBuf>,
        /// How long each node may take to come up, s.
        #[arg(long, default_value_t = 20)]
        node_timeout: u64,
        /// Slow the whole phrase (kappa) just enough for the arms, if the score is too fast.
        #[arg(long)]
        auto_kappa: bool,
        /// How the audio node hears the twin: its audio/pcm stream, or the default audio
        /// output and input (the twin on the speaker, the audio node on the microphone).
        #[arg(long, value_enum, default_value = "twin")]
        listen: Listen,
        /// Play with this primitive library (TOML) instead of the rig's current calibration.
        #[arg(long, conflicts_with = "nominal")]
        primitives: Option<PathBuf>,
        /// Play with the rig's nominal primitives, not its current calibration.
        #[arg(long)]
        nominal: bool,
        /// Join a deployment with this Zenoh configuration (e.g. config/operator.json5).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Log in to the deployment's router with this credentials file (lines user:password).
        #[arg(long)]
        credentials: Option<PathBuf>,
        /// Between trials, recalibrate every (finger, string) whose events ended unmatched,
        /// wrong or with an extra detection (threshold 0.1, 8 trial plucks each); the library
        /// as it stands is written to OUT/primitives.toml.
        #[arg(long)]
        recalibrate: bool,
        /// Play this compiled schedule (schedule.json of `guqin plan --out`) as it is, instead of
        /// planning the score; every node checks it before acknowledging it.
        #[arg(long, conflicts_with = "recalibrate")]
        schedule: Option<PathBuf>,
    },
    /// Table-I metrics of recordings against a reference recording (or the score's timing).
    Eval {
        #[arg(long)]
        score: PathBuf,
        #[arg(long)]
        reference: Option<PathBuf>,
        #[arg(required = true)]
        trials: Vec<PathBuf>,
        #[arg(long)]
        json: bool,
    },
    /// Print every message under guqin/{rig}/** as readable JSON.
    Monitor {
        #[command(flatten)]
        bus: BusArgs,
        /// Stop after this many seconds.
        #[arg(long)]
        duration: Option<f64>,
        /// Leave out keys starting with these (relative to guqin/{rig}/), e.g. audio/pcm.
        #[arg(long)]
        skip: Vec<String>,
    },
    /// Write the Zenoh configuration of a multi-host deployment: router.json5 (authentication,
    /// access control) and one file per host role (operator, sensing, arm-left, arm-right).
    Deploy {
        #[arg(long, default_value = "default")]
        rig: String,
        /// Where the hosts reach the router.
        #[arg(long, default_value = "tcp/10.0.0.1:7447")]
        router: Vec<String>,
        /// Where the router listens.
        #[arg(long, default_value = "tcp/0.0.0.0:7447")]
        listen: Vec<String>,
        /// TLS on every link with DIR/ca.pem, DIR/router.pem and DIR/router-key.pem (use tls/
        /// endpoints in --router and --listen).
        #[arg(long, value_name = "DIR")]
        tls: Option<PathBuf>,
        /// Also write OUT/credentials.txt with a fresh random password per node and the monitor.
        #[arg(long)]
        new_credentials: bool,
        #[arg(long, default_value = "config")]
        out: PathBuf,
    },
    /// Run the deployment's Zenoh router (instead of zenohd) until interrupted.
    Router {
        /// The router's configuration, e.g. config/router.json5.
        #[arg(long)]
        config: PathBuf,
        /// Listen here instead of the configuration's endpoints.
        #[arg(long)]
        listen: Vec<String>,
        /// The users file instead of the configuration's dictionary_file.
        #[arg(long)]
        credentials: Option<PathBuf>,
    },
    /// Print the rig's key-expressions (for z_sub, the Python client, ACL files).
    Keys {
        #[arg(long, default_value = "default")]
        rig: String,
        /// Only the expression that covers the whole rig.
        #[arg(long)]
        all: bool,
    },
    /// Both hands' calibration: trial plucks of every (finger, string) the score plays, offsets
    /// adjusted by listening, then the left hand's contact height and harmonic hold on every
    /// string it touches; writes OUT/primitives.toml for --primitives.
    Calibrate {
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
    },
    /// The paper's experiments.
    #[command(subcommand)]
    Experiment(Experiment),
    /// Write RUN/report.html again from the run folder (after editing the rig, say).
    Report {
        run: PathBuf,
        #[arg(long)]
        rig_file: Option<PathBuf>,
    },
    /// Republish a recorded run (RUN/session.mcap) on the bus, at its recorded pace.
    Replay {
        file: PathBuf,
        #[command(flatten)]
        bus: BusArgs,
        /// Pace against the recording (1 real time, 0 as fast as possible).
        #[arg(long, default_value_t = 1.0)]
        speed: f64,
        /// Also write each trial's replayed audio here as trial-N.wav, for `guqin eval`.
        #[arg(long)]
        out: Option<PathBuf>,
    },
}

/// Exit status for a refused input (score, plan).
const REFUSED: u8 = 2;

fn score_or_exit(path: &Path) -> Result<Score, ExitCode> {
    load_score(path).map_err(|e| {
        eprintln!("{e}");
        ExitCode::from(REFUSED)
    })
}

fn rig(path: Option<&Path>) -> anyhow::Result<Rig> {
    Ok(Rig::load_or_default(path)?)
}

/// The score (slowed to a feasible kappa with `--auto-kappa`) and the rig, or the refusal's
/// exit status.
fn score_and_rig(
    path: &Path,
    rig_file: Option<&Path>,
    auto_kappa: bool,
) -> anyhow::Result<Result<(Score, Rig), ExitCode>> {
    let mut score = match score_or_exit(path) {
        Ok(s) => s,
        Err(code) => return Ok(Err(code)),
    };
    let rig = rig(rig_file)?;
    if auto_kappa && let Err(e) = commands::auto_kappa(&mut score, &rig) {
        eprintln!("{}: {e}", path.display());
        return Ok(Err(ExitCode::from(REFUSED)));
    }
    Ok(Ok((score, rig)))
}

/// A flag set by Ctrl-C, for the long-running commands to stop cleanly.
/// A compiled schedule from a file; whether it is fit to play is for the nodes to say.
fn load_schedule(path: &Path) -> anyhow::Result<guqin_core::protocol::Schedule> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    guqin_core::protocol::decode(&bytes).with_context(|| format!("{}: not a schedule", path.display()))
}

fn cancel_on_interrupt() -> anyhow::Result<Arc<AtomicBool>> {
    let cancel = Arc::new(AtomicBool::new(false));
    let c = cancel.clone();
    ctrlc::set_handler(move || c.store(true, std::sync::atomic::Ordering::SeqCst))?;
    Ok(cancel)
}

/// Puts the calibration a run plays with into the rig and says which: the library at `path`
/// (`--primitives`), the rig's nominal primitives (`--nominal`), else the current calibration of
/// the rig (of the twin of `twin_seed`, on the twin) if `guqin calibrate` stored one.
fn use_calibration(
    rig: &mut Rig,
    path: Option<&Path>,
    nominal: bool,
    twin_seed: Option<u64>,
) -> anyhow::Result<Calibration> {
    let store = Store::default_location();
    let (calibration, library) = match (path, nominal) {
        (Some(p), _) => (Calibration::Given(p.to_owned()), Some(PrimitiveLibrary::load(p, &rig.name)?)),
        (None, true) => (Calibration::Nominal, None),
        (None, false) => match store.current(&rig.name, twin_seed)? {
            Some((p, library)) => (Calibration::Current(p), Some(library)),
            None => (Calibration::Nominal, None),
        },
    };
    let whose = twin_seed.map_or(format!("rig {}", rig.name), |s| format!("rig {} on the twin of seed {s}", rig.name));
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

fn run(cli: Cli) -> anyhow::Result<ExitCode> {
    match cli.command {
        Command::Check { score } => Ok(match score_or_exit(&score) {
            Ok(s) => {
                println!(
                    "{}: ok, {} events, {:.1} s, {}",
                    score.display(),
                    s.events.len(),
                    s.duration() * s.kappa,
                    s.mode_summary()
                );
                ExitCode::SUCCESS
            }
            Err(code) => code,
        }),
        Command::Plan { score, json, out, rig_file, auto_kappa } => {
            let (s, rig) = match score_and_rig(&score, rig_file.as_deref(), auto_kappa)? {
                Ok(loaded) => loaded,
                Err(code) => return Ok(code),
            };
            match commands::plan(&s, &rig) {
                Ok(schedule) => {
                    if let Some(dir) = out {
                        std::fs::create_dir_all(&dir)?;
                        std::fs::write(dir.join("schedule.json"), guqin_core::protocol::encode(&schedule))?;
                        std::fs::write(dir.join("timeline.svg"), report::timeline_svg(&schedule))?;
                    }
                    if json {
                        println!("{}", String::from_utf8(guqin_core::protocol::encode(&schedule))?);
                    } else {
                        print!("{}", commands::plan_table(&schedule));
                    }
                    Ok(ExitCode::SUCCESS)
                }
                Err(e) => {
                    eprintln!("{}: {e}", score.display());
                    Ok(ExitCode::from(REFUSED))
                }
            }
        }
        Command::Perform {
            score,
            trials,
            seed,
            out,
            connect,
            port,
            bin_dir,
            rig_file,
            node_timeout,
            auto_kappa,
            listen,
            primitives,
            recalibrate,
            config,
            credentials,
            schedule,
            nominal,
        } => {
            let (parsed, mut rig) = match score_and_rig(&score, rig_file.as_deref(), auto_kappa)? {
                Ok(loaded) => loaded,
                Err(code) => return Ok(code),
            };
            let twin_seed = (connect.is_none() && config.is_none()).then_some(seed);
            let calibration = use_calibration(&mut rig, primitives.as_deref(), nominal, twin_seed)?;
            let out = out.unwrap_or_else(|| RunFolder::default_for(&score).root);
            let opts = PerformOptions {
                score: parsed,
                rig,
                trials,
                seed,
                out: out.clone(),
                connect,
                zenoh_config: config,
                credentials,
                port,
                bin_dir,
                node_timeout: Duration::from_secs(node_timeout),
                listen,
                recalibrate: recalibrate.then(Budget::default),
                schedule: schedule.as_deref().map(load_schedule).transpose()?,
            };
            let cancel = cancel_on_interrupt()?;
            match perform(&opts, cancel) {
                Ok(performance) => {
                    let folder = RunFolder::new(&out);
                    let used = match &calibration {
                        Calibration::Given(p) | Calibration::Current(p) => Some(p.display().to_string()),
                        Calibration::Nominal => None,
                    };
                    let metrics = performance.metrics(&score.display().to_string(), opts.score.mode_summary(), used);
                    run::records::write(&folder.metrics(), &metrics)?;
                    print!("{}", report::table(&performance.trials));
                    for line in report::diagnosis(&performance.trials, &calibration, &score) {
                        println!("{line}");
                    }
                    let html = report::write_html(&folder, &opts.rig, &performance.trials)?;
                    println!("report: {} and {}", folder.metrics().display(), html.display());
                    Ok(ExitCode::SUCCESS)
                }
                Err(e)
                    if e.downcast_ref::<PlanRefused>().is_some() || e.downcast_ref::<ScheduleRefused>().is_some() =>
                {
                    eprintln!("{}: {e}", score.display());
                    Ok(ExitCode::from(REFUSED))
                }
                Err(e) => Err(e),
            }
        }
        Command::Eval { score, reference, trials, json } => {
            let s = match score_or_exit(&score) {
                Ok(s) => s,
                Err(code) => return Ok(code),
            };
            let results = commands::eval(&s, reference.as_deref(), &trials)?;
            if json {
                println!("{}", serde_json::to_string(&results)?);
            } else {
                print!("{}", report::table(&results));
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Monitor { bus, duration, skip } => {
            commands::monitor(&bus, duration.map(Duration::from_secs_f64), &skip)?;
            Ok(ExitCode::SUCCESS)
        }
        Command::Deploy { rig, router, listen, tls, new_credentials, out } => {
            for path in commands::deploy(
                &guqin_core::protocol::Keys::new(&rig)?,
                &router,
                &listen,
                tls.as_deref(),
                new_credentials,
                &out,
            )? {
                println!("wrote {}", path.display());
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Router { config, listen, credentials } => {
            let session = transport::deploy::open_router(&config, &listen, credentials.as_deref())
                .with_context(|| format!("starting the router from {}", config.display()))?;
            println!("router {} up ({}); Ctrl-C stops it", session.zid(), config.display());
            let stop = transport::shutdown_flag();
            while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                std::thread::sleep(Duration::from_millis(100));
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Keys { rig, all } => {
            let keys = guqin_core::protocol::Keys::new(&rig)?;
            if all {
                println!("{}", keys.all());
            } else {
                for (name, key) in keys.table() {
                    println!("{name:<22} {key}");
                }
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Report { run, rig_file } => {
            let rig = rig(rig_file.as_deref())?;
            let folder = RunFolder::new(run);
            let metrics = folder.read_metrics()?;
            println!("report: {}", report::write_html(&folder, &rig, &metrics.trials)?.display());
            Ok(ExitCode::SUCCESS)
        }
        Command::Replay { file, bus, speed, out } => {
            let opts =
                ReplayOptions { session: file, rig: bus.rig, connect: bus.connect, listen: bus.listen, speed, out };
            let done = replay(&opts)?;
            println!("replayed {} messages from {}", done.messages, opts.session.display());
            for w in &done.wavs {
                println!("wrote {}", w.display());
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Experiment(Experiment::Table1 { trials, run, primitives, nominal, calibrate, scores }) => {
            let mut rig = rig(run.rig_file.as_deref())?;
            let twin_seed = run.connect.is_none().then_some(run.seed);
            use_calibration(&mut rig, primitives.as_deref(), nominal, twin_seed)?;
            let modes = experiment::benchmark_modes(&scores);
            let first = guqin_core::score::load_score(&modes[0].score)
                .map_err(|e| anyhow::anyhow!("{}: {e}", modes[0].score.display()))?;
            let base = run.options(first, rig, trials, "table1");
            let out = base.out.clone();
            let cancel = cancel_on_interrupt()?;
            let results = experiment::table1(&base, &modes, calibrate.then(Budget::default), cancel)?;
            let pairs: Vec<_> = modes.iter().zip(&results).collect();
            print!("{}", experiment::table1_markdown(&pairs));
            println!("table 1: {} and {}", out.join("table1.md").display(), out.join("table1.json").display());
            Ok(ExitCode::SUCCESS)
        }
        Command::Experiment(Experiment::Transfer { right_hand, trials, score, run }) => {
            let mut base = match run.load(&score, trials, "transfer")? {
                Ok(o) => o,
                Err(code) => return Ok(code),
            };
            let rig = &mut base.rig;
            let hand = rig.hands.keys().find(|k| **k == right_hand || k.ends_with(&format!("-{right_hand}"))).cloned();
            let Some(hand) = hand else {
                eprintln!(
                    "the rig has no hand {right_hand:?} (it has {})",
                    rig.hands.keys().cloned().collect::<Vec<_>>().join(", ")
                );
                return Ok(ExitCode::from(REFUSED));
            };
            eprintln!("transfer: right hand {} -> {hand} (rig configuration only)", rig.right.hand);
            rig.right.hand = hand;
            let out = base.out.clone();
            experiment::transfer(&base, cancel_on_interrupt()?)?;
            print!("{}", std::fs::read_to_string(out.join("transfer.md"))?);
            Ok(ExitCode::SUCCESS)
        }
        Command::Experiment(Experiment::HoldSweep { holds, score, run }) => {
            let base = match run.load(&score, 1, "hold-sweep")? {
                Ok(o) => o,
                Err(code) => return Ok(code),
            };
            let out = base.out.clone();
            let cancel = cancel_on_interrupt()?;
            experiment::hold_sweep(&base, &holds, cancel)?;
            print!("{}", std::fs::read_to_string(out.join("hold-sweep.md"))?);
            println!("hold sweep: {}", out.join("hold-sweep.html").display());
            Ok(ExitCode::SUCCESS)
        }
        Command::Calibrate { score, all, run, start, threshold, budget } => {
            let loaded = match &score {
                Some(path) => run.load(path, 1, "calibration")?,
                None => {
                    let rig = rig(run.rig_file.as_deref())?;
                    Ok(run.options(orchestrator::calibrate::every_string_score()?, rig, 1, "calibration"))
                }
            };
            let opts = match loaded {
                Ok(o) => o,
                Err(code) => return Ok(code),
            };
            let out = opts.out.clone();
            let cancel = cancel_on_interrupt()?;
            let store = Store::default_location();
            let start = match start {
                Some(p) => Some(PrimitiveLibrary::load(&p, &opts.rig.name)?),
                None => store.current(&opts.rig.name, opts.twin_seed())?.map(|(p, library)| {
                    eprintln!("starting from the current calibration {}", p.display());
                    library
                }),
            };
            let scope = if all { Scope::Everything } else { Scope::Score };
            let budget = Budget { threshold, trials: budget };
            let library = orchestrator::calibrate::calibrate(&opts, start.as_ref(), budget, scope, cancel)?;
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
            let current = store.store(&library, opts.twin_seed())?;
            println!("stored as the current calibration (guqin perform uses it): {}", current.display());
            Ok(ExitCode::SUCCESS)
        }
    }
}

/// Where and how a twin run goes: the arguments calibration and the experiments share.
#[derive(clap::Args)]
struct TwinRun {
    /// Seed of the twin's perturbations and noise.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Output folder (default runs/<command>-<time>).
    #[arg(long)]
    out: Option<PathBuf>,
    #[arg(long)]
    rig_file: Option<PathBuf>,
    /// Join nodes already running at this Zenoh endpoint instead of launching them.
    #[arg(long)]
    connect: Option<String>,
    /// How long each node may take to come up, s.
    #[arg(long, default_value_t = 20)]
    node_timeout: u64,
    /// Where the node binaries are (default: beside guqin).
    #[arg(long)]
    bin_dir: Option<PathBuf>,
}

impl TwinRun {
    /// The score at `path` on the run's rig, `trials` trials of it; a bad score is its exit code.
    fn load(self, path: &Path, trials: usize, name: &str) -> anyhow::Result<Result<PerformOptions, ExitCode>> {
        Ok(score_and_rig(path, self.rig_file.as_deref(), false)?
            .map(|(score, rig)| self.options(score, rig, trials, name)))
    }

    /// The run's options: `trials` of `score` on `rig`, into `out` or runs/<name>-<time>.
    fn options(self, score: Score, rig: Rig, trials: usize, name: &str) -> PerformOptions {
        let out = self.out.unwrap_or_else(|| RunFolder::default_for(Path::new(name)).root);
        let opts = PerformOptions::on_twin(
            score,
            rig,
            trials,
            self.seed,
            out,
            self.connect,
            Duration::from_secs(self.node_timeout),
        );
        PerformOptions { bin_dir: self.bin_dir, ..opts }
    }
}

/// The paper's experiments (section IV).
#[derive(Subcommand)]
enum Experiment {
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

fn main() -> ExitCode {
    transport::init_logging();
    transport::panic_policy("guqin", false);
    match run(Cli::parse()) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
