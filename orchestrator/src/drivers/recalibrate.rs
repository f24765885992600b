//! Recalibration between trials (paper section III-D): what `run::recalibration::queue` found
//! wanting in a trial, calibrated again in the interval before the next one.

use guqin_core::primitives::PrimitiveLibrary;
use run::recalibration::Queue;
use run::records::Recalibration;

use crate::drivers::calibrate::Calibrator;
use crate::session::{PerformOptions, Session};
use run::calibration::Budget;

/// Recalibrates what `queue` holds, in `session`, starting from `library`; returns the library
/// with the new calibrations in place, and what was done.
pub fn recalibrate(
    session: &mut Session,
    opts: &PerformOptions,
    budget: Budget,
    mut library: PrimitiveLibrary,
    after_trial: usize,
    queue: Queue,
) -> anyhow::Result<(PrimitiveLibrary, Recalibration)> {
    let mut cal = Calibrator::new(session, opts, budget, &format!("recalibration-{after_trial}"))?;
    let mut done = Recalibration { after_trial, queued: queue.clone(), plucks: Vec::new(), contacts: Vec::new() };
    for (finger, string) in queue.plucks {
        let p = cal.pluck(&library, finger, string)?;
        library.set_pluck(p.clone());
        done.plucks.push(p);
    }
    for string in queue.contacts {
        let c = cal.contact(&library, string)?;
        library.set_contact(c.clone());
        done.contacts.push(c);
    }
    library.date = run::calibration::now_rfc3339();
    Ok((library, done))
}
