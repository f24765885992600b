//! `guqin simulate`: a performance in simulated time (the `simulate` library: the executors'
//! roles, the twin, the audio node's listening and the scoring in one process), written to a run
//! folder as `guqin perform` writes one; and the twin in simulated time as a `Stage` that
//! calibration plays its trial plucks on.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;
use guqin_core::geometry::GuqinGeometry;
use guqin_core::primitives::PrimitiveLibrary;
use guqin_core::protocol::{CompileRequest, Schedule, encode};
use guqin_core::rig::Rig;
use guqin_core::score::Score;
use run::RunFolder;
use run::calibration::Budget;
use sim::world::WorldConfig;
use simulate::{Sighted, Simulation};

use crate::drivers::calibrate::{Scope, calibrate_on};
use crate::drivers::perform::Performance;
use crate::session::{PerformOptions, PlanRefused, Stage, TrialOutcome, keep_trial, say_accuracy, write_vision};

pub struct SimulateOptions {
    pub score: Score,
    pub rig: Rig,
    pub trials: usize,
    /// The twin's departures from the rig, from its seed.
    pub world: WorldConfig,
    pub out: PathBuf,
    /// Play this schedule as it is instead of planning the score.
    pub schedule: Option<Schedule>,
    /// Slow the score (kappa, the primitives) just enough for the arms on the instrument
    /// vision found, as `--auto-kappa` does on the nominal one.
    pub auto_kappa: bool,
    /// Say what vision found and how each trial went, on stderr.
    pub verbose: bool,
}

/// How fast a simulated performance ran.
#[derive(Debug, Clone, Copy)]
pub struct Speed {
    /// Simulated time, from the twin's start to the end of the last trial's window, s.
    pub simulated_s: f64,
    /// Wall-clock time of the trials (vision and planning not counted), s.
    pub wall_s: f64,
}

impl Speed {
    /// Simulated seconds per wall-clock second.
    pub fn real_time_factor(&self) -> f64 {
        self.simulated_s / self.wall_s
    }
}

/// A simulated performance: what it measured, the schedule it played (at the kappa `kappa`),
/// and how fast it ran.
pub struct Simulated {
    pub performance: Performance,
    pub schedule: Schedule,
    pub kappa: f64,
    pub speed: Speed,
}

/// The twin of `world` in simulated time, its instrument located by vision, its run folder at
/// `out`.
pub struct SimulatedStage {
    sim: Simulation,
    geometry: GuqinGeometry,
    out: PathBuf,
}

impl SimulatedStage {
    /// Brings up the twin and locates its instrument (geometry.json and the overlay written).
    pub fn open(rig: &Rig, world: &WorldConfig, out: PathBuf) -> anyhow::Result<(SimulatedStage, Sighted)> {
        std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
        let mut sim = Simulation::new(rig, world)?;
        let sighted = sim.locate()?;
        write_vision(&RunFolder::new(&out), &sighted.geometry, sighted.overlay.as_ref())?;
        Ok((SimulatedStage { sim, geometry: sighted.geometry.clone(), out }, sighted))
    }

    /// Simulated time so far, s.
    pub fn elapsed_s(&self) -> f64 {
        self.sim.elapsed().secs()
    }
}

impl Stage for SimulatedStage {
    fn prepare(&mut self, score: &Score, rig: &Rig) -> anyhow::Result<Schedule> {
        let req = CompileRequest { score: score.clone(), rig: rig.clone(), geometry: self.geometry.clone() };
        Ok(planner::compile(&req).map_err(PlanRefused::from)?)
    }

    fn trial(&mut self, schedule: &Schedule, trial: usize, _label: &str, file: &str) -> anyhow::Result<TrialOutcome> {
        let t = self.sim.trial(schedule, trial)?;
        keep_trial(&self.out, file, t.metrics, &t.captured, &t.truth, &t.tactile, t.wav_start, t.audio)
    }
}

/// Locates the instrument on the twin's camera, plans the score for it (or takes the given
/// schedule) and plays every trial in simulated time; the run folder gets what `guqin perform`
/// writes but the session recording.
pub fn simulate(opts: &SimulateOptions) -> anyhow::Result<Simulated> {
    // The twin's strings tuned to the score's tuning, as a player tunes the qin for a piece.
    let world = WorldConfig { tuning: opts.score.tuning, ..opts.world.clone() };
    let (mut stage, sighted) = SimulatedStage::open(&opts.rig, &world, opts.out.clone())?;
    if opts.verbose {
        say_accuracy(&sighted.accuracy);
    }
    let (mut score, mut rig) = (opts.score.clone(), opts.rig.clone());
    if opts.auto_kappa && opts.schedule.is_none() {
        let said = crate::commands::auto_kappa_on(&mut score, &mut rig, sighted.geometry.clone())
            .map_err(PlanRefused::from)?;
        for line in said.iter().filter(|_| opts.verbose) {
            eprintln!("{line}");
        }
    }
    let schedule = match &opts.schedule {
        Some(s) => s.clone(),
        None => stage.prepare(&score, &rig)?,
    };
    std::fs::write(RunFolder::new(&opts.out).schedule_file(), encode(&schedule))?;
    let started = Instant::now();
    let mut trials = Vec::new();
    for trial in 1..=opts.trials {
        let label = format!("trial {trial}/{}", opts.trials);
        let m = stage.trial(&schedule, trial, &label, &format!("trial-{trial}"))?.metrics;
        if opts.verbose {
            eprintln!(
                "{label}: {} of {} events correct ({:.1} s simulated so far in {:.2} s)",
                m.correct,
                m.events,
                stage.elapsed_s(),
                started.elapsed().as_secs_f64()
            );
            let ms = |d: Option<f64>| d.map_or("-".to_owned(), |d| format!("{d:.1} ms"));
            eprintln!(
                "{label}: command-to-motion delay as the executors measured it: left {}, right {} (the schedule assumed {:.1} and {:.1} ms)",
                ms(m.delay_ms[0]),
                ms(m.delay_ms[1]),
                schedule.left.latency_s * 1e3,
                schedule.right.latency_s * 1e3
            );
        }
        trials.push(m);
    }
    let speed = Speed { simulated_s: stage.elapsed_s(), wall_s: started.elapsed().as_secs_f64() };
    let performance = Performance { trials, vision: Some(sighted.accuracy), recalibrations: Vec::new() };
    Ok(Simulated { performance, schedule, kappa: score.kappa, speed })
}

/// `calibrate::calibrate` on the twin of `world` in simulated time: the same trial plucks and
/// touches, searches and files, in one process.
pub fn calibrate(
    opts: &PerformOptions,
    world: &WorldConfig,
    start: Option<&PrimitiveLibrary>,
    budget: Budget,
    scope: Scope,
) -> anyhow::Result<PrimitiveLibrary> {
    let (mut stage, sighted) = SimulatedStage::open(&opts.rig, world, opts.out.clone())?;
    say_accuracy(&sighted.accuracy);
    calibrate_on(&mut stage, opts, start, budget, scope)
}
