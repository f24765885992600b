//! Test sound for the left hand's ornaments: one stopped note and a string whose f0 follows a
//! known contour.

use std::f64::consts::PI;

use guqin_core::instrument::{Articulation, HuiPosition};
use guqin_core::ornament::{Ornaments, Slide};
use guqin_core::protocol::{ContactWindow, Schedule, ScheduledEvent, fixtures};

pub const RATE: f64 = 48_000.0;

/// String 5 stopped at hui 10, plucked at 0.5 s and held 1.5 s, with `ornaments`.
pub fn stopped_note(ornaments: Ornaments) -> Schedule {
    let hui = HuiPosition::new(10.0).unwrap();
    let e = ScheduledEvent {
        ornaments,
        contact: Some(ContactWindow { on_s: 0.4, off_s: 2.0 }),
        ..fixtures::event(1, 5, Articulation::Stopped { hui }, 0.5)
    };
    fixtures::schedule(vec![e], 0.0, 2.5)
}

/// `stopped_note` sliding to hui 9 0.5 s after its pluck, in 0.15 s (from 4/3 to 3/2 of the
/// open pitch).
pub fn sliding_note() -> Schedule {
    let slide = Slide { to: HuiPosition::new(9.0).unwrap(), at: 0.5, dur: 0.15 };
    stopped_note(Ornaments { slides: vec![slide], ..Default::default() })
}

/// 2.5 s of a decaying string (six partials) plucked at 0.5 s, its f0 following `f0(t)`.
pub fn string(f0: impl Fn(f64) -> f64) -> Vec<f32> {
    let mut phase = 0.0;
    (0..(2.5 * RATE) as usize)
        .map(|i| {
            let t = i as f64 / RATE;
            if t < 0.5 {
                return 0.0;
            }
            phase += 2.0 * PI * f0(t) / RATE;
            let v: f64 = (1..=6).map(|k| (k as f64 * phase).sin() / k as f64).sum();
            (0.2 * v * (-(t - 0.5)).exp()) as f32
        })
        .collect()
}
