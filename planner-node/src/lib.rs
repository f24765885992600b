//! The planner: score + rig + geometry -> a bimanual schedule (paper section III-C). Pure; the
//! node's `main.rs` serves it on `plan/compile`.

pub mod fingers;
pub mod ik;
pub mod timing;
pub mod trajectory;

use guqin_core::protocol::{CompileRequest, Schedule, Side};
use guqin_core::rig::RigError;
use thiserror::Error;

#[derive(Debug, Error)]
pub enum PlanError {
    #[error("event {event}: no finger of the right hand can play string {string}")]
    NoFinger { event: usize, string: u8 },
    #[error("event {event}: the {side} arm cannot reach its {what} target")]
    Unreachable { event: usize, side: Side, what: &'static str },
    #[error("event {event}: the {side} arm would exceed joint {joint}'s velocity limit ({speed:.2} > {limit:.2} rad/s)")]
    TooFast { event: usize, side: Side, joint: usize, speed: f64, limit: f64 },
    #[error("input is not finite: {0}")]
    NotFinite(&'static str),
    #[error(transparent)]
    Rig(#[from] RigError),
}

impl PlanError {
    /// The event the error is about, if any.
    pub fn event(&self) -> Option<usize> {
        match self {
            PlanError::NoFinger { event, .. } | PlanError::Unreachable { event, .. } | PlanError::TooFast { event, .. } => Some(*event),
            _ => None,
        }
    }
}

/// Compiles a score into a schedule.
pub fn compile(req: &CompileRequest) -> Result<Schedule, PlanError> {
    let CompileRequest { score, rig, geometry } = req;
    let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
    if !score.events.iter().all(|e| e.ioi.is_finite()) || !score.kappa.is_finite() {
        return Err(PlanError::NotFinite("score timing"));
    }
    if !geometry.strings.iter().all(|l| finite(l.yueshan.coords.as_slice()) && finite(l.longyin.coords.as_slice()))
        || !geometry.hui.iter().all(|h| finite(h.coords.as_slice()))
    {
        return Err(PlanError::NotFinite("instrument geometry"));
    }
    let fingers = fingers::assign(&score.events, rig.hand(Side::Right)?, &rig.planner)?;
    let onsets = timing::onsets(score, rig);
    let right = trajectory::right_arm(rig, geometry, score, &fingers, &onsets)?;
    let left = trajectory::left_arm(rig, geometry, score, &onsets)?;
    let events = timing::scheduled_events(score, rig, &fingers, &onsets);
    let duration_s = right.end_s().max(left.end_s());
    let id = schedule_id(req);
    Ok(Schedule {
        id,
        version: 1,
        title: score.title.clone(),
        rig: rig.name.clone(),
        tuning: score.tuning,
        kappa: score.kappa,
        events,
        right,
        left,
        duration_s,
        min_clearance_m: None,
    })
}

/// A stable id for the same request (FNV-1a of its JSON).
fn schedule_id(req: &CompileRequest) -> u64 {
    guqin_core::protocol::encode(req)
        .iter()
        .fold(0xcbf2_9ce4_8422_2325u64, |h, b| (h ^ u64::from(*b)).wrapping_mul(0x100_0000_01b3))
}
