//! `guqin perform`: a session (`session::Session`) on the stack, the schedule planned and handed
//! out, each trial played and scored; between trials, with `--recalibrate`, what a trial got
//! wrong is calibrated again and the score planned anew.

use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use audio::eval::TrialMetrics;
use guqin_core::geometry::GeometryAccuracy;
use guqin_core::primitives::PrimitiveLibrary;
use guqin_core::protocol::encode;
use guqin_core::rig::Rig;
use run::RunFolder;
use run::records::{Metrics, Recalibration, Summary};

use crate::session::{PerformOptions, Session};

/// What a performance measured: every trial, vision against the twin's truth, and the
/// recalibrations between trials.
pub struct Performance {
    pub trials: Vec<TrialMetrics>,
    pub vision: Option<GeometryAccuracy>,
    pub recalibrations: Vec<Recalibration>,
}

impl Performance {
    /// `metrics.json` of this performance of the score at `score` (`mode`: its techniques),
    /// played with the library at `calibration` (None: the rig's nominal primitives).
    pub fn metrics(&self, score: &str, mode: &str, calibration: Option<String>) -> Metrics {
        Metrics {
            score: score.to_owned(),
            mode: mode.to_owned(),
            trials: self.trials.clone(),
            summary: Summary::of(&self.trials),
            vision: self.vision,
            recalibrations: self.recalibrations.clone(),
            calibration,
        }
    }

    /// Writes `metrics.json` and `report.html` of this performance to `folder` (as `metrics`
    /// names them); returns the report's path.
    pub fn write(
        &self,
        folder: &RunFolder,
        rig: &Rig,
        score: &str,
        mode: &str,
        calibration: Option<String>,
    ) -> anyhow::Result<std::path::PathBuf> {
        run::records::write(&folder.metrics(), &self.metrics(score, mode, calibration))?;
        Ok(run::report::write_html(folder, rig, &self.trials)?)
    }
}

/// Runs the performance; returns the metrics of every trial.
pub fn perform(opts: &PerformOptions, cancel: Arc<AtomicBool>) -> anyhow::Result<Performance> {
    let mut session = Session::open(opts, cancel)?;
    // Where the instrument is now known, kappa is searched again on it: a slide or a stroke that
    // was within the joints' limits on the nominal instrument may not be on the located one.
    let (mut score, mut rig) = (opts.score.clone(), opts.rig.clone());
    if opts.auto_kappa && opts.schedule.is_none() {
        let changed = crate::commands::auto_kappa_on(&mut score, &mut rig, session.geometry.clone())
            .map_err(crate::session::PlanRefused::from)?;
        if score.kappa != opts.score.kappa || rig.contact != opts.rig.contact || rig.pluck != opts.rig.pluck {
            changed.iter().for_each(|l| eprintln!("on the located instrument, {l}"));
        }
    }
    let mut schedule = match &opts.schedule {
        Some(compiled) => session.hand_out(compiled.clone())?,
        None => session.prepare(&score, &rig)?,
    };
    let folder = RunFolder::new(&opts.out);
    std::fs::write(folder.schedule_file(), encode(&schedule))?;
    let (mut results, mut recalibrations) = (Vec::new(), Vec::new());
    let mut library = opts.rig.primitives.clone();
    for trial in 1..=opts.trials {
        let label = format!("trial {trial}/{}", opts.trials);
        let metrics = session.trial(&schedule, trial, &label, &format!("trial-{trial}"))?.metrics;
        let queue = run::recalibration::queue(&schedule.events, &metrics);
        results.push(metrics);
        let Some(budget) = opts.recalibrate.filter(|_| trial < opts.trials && !queue.is_empty()) else { continue };
        eprintln!("recalibrating before trial {}: {queue}", trial + 1);
        let start = library.take().unwrap_or_else(|| PrimitiveLibrary {
            rig: opts.rig.name.clone(),
            seed: Some(opts.seed),
            ..Default::default()
        });
        let (recalibrated, done) =
            crate::drivers::recalibrate::recalibrate(&mut session, opts, budget, start, trial, queue)?;
        std::fs::write(folder.primitives(), recalibrated.to_toml())?;
        let rig = Rig { primitives: Some(recalibrated.clone()), ..rig.clone() };
        schedule = session.prepare(&score, &rig)?;
        std::fs::write(folder.replanned_schedule(trial + 1), encode(&schedule))?;
        library = Some(recalibrated);
        recalibrations.push(done);
    }
    let vision = session.vision;
    session.finish()?;
    Ok(Performance { trials: results, vision, recalibrations })
}
