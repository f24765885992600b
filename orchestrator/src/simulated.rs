//! `guqin simulate`: a performance in simulated time (the `simulate` library: the executors'
//! roles, the twin, the audio node's listening and the scoring in one process), written to a run
//! folder as `guqin perform` writes one.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;
use guqin_core::protocol::{CompileRequest, PlanFailure, Schedule, encode};
use guqin_core::rig::Rig;
use guqin_core::score::Score;
use run::RunFolder;
use run::records::TrialEvents;
use sim::world::WorldConfig;
use simulate::Simulation;

use crate::perform::Performance;
use crate::session::{PlanRefused, say_accuracy, write_vision};

pub struct SimulateOptions {
    pub score: Score,
    pub rig: Rig,
    pub trials: usize,
    /// The twin's departures from the rig, from its seed.
    pub world: WorldConfig,
    pub out: PathBuf,
    /// Play this schedule as it is instead of planning the score.
    pub schedule: Option<Schedule>,
    /// Say what vision found and how each trial went, on stderr.
    pub verbose: bool,
}

/// A simulated performance: what it measured, the schedule it played, and how fast it ran.
pub struct Simulated {
    pub performance: Performance,
    pub schedule: Schedule,
    pub speed: Speed,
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

/// Locates the instrument on the twin's camera, plans the score for it (or takes the given
/// schedule) and plays every trial in simulated time; the run folder gets what `guqin perform`
/// writes but the session recording.
pub fn simulate(opts: &SimulateOptions) -> anyhow::Result<Simulated> {
    std::fs::create_dir_all(&opts.out).with_context(|| format!("creating {}", opts.out.display()))?;
    let folder = RunFolder::new(&opts.out);
    let mut sim = Simulation::new(&opts.rig, &opts.world)?;
    let sighted = sim.locate()?;
    write_vision(&folder, &sighted.geometry, sighted.overlay.as_ref())?;
    if opts.verbose {
        say_accuracy(&sighted.accuracy);
    }
    let schedule = match &opts.schedule {
        Some(s) => s.clone(),
        None => {
            let req = CompileRequest { score: opts.score.clone(), rig: opts.rig.clone(), geometry: sighted.geometry };
            planner::compile(&req).map_err(|e| PlanRefused(PlanFailure { event: e.event(), message: e.to_string() }))?
        }
    };
    std::fs::write(folder.schedule_file(), encode(&schedule))?;
    let started = Instant::now();
    let mut trials = Vec::new();
    for trial in 1..=opts.trials {
        let t = sim.trial(&schedule, trial)?;
        let m = &t.metrics;
        if opts.verbose {
            eprintln!(
                "trial {trial}/{}: {} of {} events correct ({:.1} s simulated so far in {:.2} s)",
                opts.trials,
                m.correct,
                m.events,
                sim.elapsed().secs(),
                started.elapsed().as_secs_f64()
            );
        }
        let c = &t.captured;
        let record = TrialEvents::of(c.epoch, &c.heard, &c.arm_events, &t.truth, &t.tactile, Some(t.wav_start));
        run::records::write(&folder.trial_events(trial), &record)?;
        guqin_core::wav::write_mono_i16(&folder.trial_wav(trial), &t.audio)?;
        trials.push(t.metrics);
    }
    let speed = Speed { simulated_s: sim.elapsed().secs(), wall_s: started.elapsed().as_secs_f64() };
    let performance = Performance { trials, vision: Some(sighted.accuracy), recalibrations: Vec::new() };
    Ok(Simulated { performance, schedule, speed })
}
