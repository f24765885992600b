//! The vision node on the bus: a frame looked at until the instrument is found, its geometry
//! published once and served (with the debug overlay) to whoever asks, late joiners included.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard, PoisonError};
use std::time::Duration;

use guqin_core::geometry::GuqinGeometry;
use guqin_core::protocol::{RgbdFrame, VisionOverlay};
use guqin_core::rig::Rig;
use transport::{Bus, BusError};

use crate::source::FrameSource;

/// What one frame showed: the instrument's geometry or why it is not there, and the debug
/// overlay drawn on the frame.
pub struct Seen {
    found: Result<GuqinGeometry, String>,
    overlay: Option<VisionOverlay>,
}

impl Seen {
    /// Looks for the instrument in `frame` (the slow part: it runs off the query path).
    pub fn of(frame: &RgbdFrame, rig: &Rig) -> Seen {
        let found = crate::locate(frame, rig);
        let drawn = match &found {
            Ok(l) => crate::overlay::draw(&frame.color_png, Ok(l)),
            Err(e) => crate::overlay::draw(&frame.color_png, Err(&e.to_string())),
        };
        let overlay = drawn
            .map(|png| VisionOverlay { t_ns: frame.t_ns, png })
            .map_err(|e| tracing::warn!(error = %e, "no overlay"))
            .ok();
        Seen { found: found.map(|l| l.geometry).map_err(|e| e.to_string()), overlay }
    }
}

/// What the node has seen so far, pure: the geometry once found, the overlay of the last frame
/// looked at, and why the instrument was not found in it.
#[derive(Default)]
pub struct Sight {
    pub geometry: Option<GuqinGeometry>,
    pub overlay: Option<VisionOverlay>,
    why: Option<String>,
}

impl Sight {
    /// Takes in what a frame showed: the geometry it found, or why not.
    pub fn take(&mut self, seen: Seen) -> Result<&GuqinGeometry, &str> {
        self.overlay = seen.overlay;
        match seen.found {
            Ok(g) => Ok(self.geometry.insert(g)),
            Err(why) => Err(self.why.insert(why)),
        }
    }

    /// The answer to a geometry query: the geometry, why there is none, or nothing yet (no
    /// frame looked at: the query goes unanswered and the asker waits).
    pub fn answer(&self) -> Option<Result<&GuqinGeometry, String>> {
        match (&self.geometry, &self.why) {
            (Some(g), _) => Some(Ok(g)),
            (None, Some(why)) => Some(Err(format!("the instrument was not found: {why}"))),
            (None, None) => None,
        }
    }
}

/// Looks (on a thread of its own) and answers (at once, with what has been seen) until `stop`.
/// Looking at a frame can take longer than an asker waits, so a query never waits for it.
pub fn serve(
    bus: Arc<Bus>,
    rig: &Rig,
    mut source: Box<dyn FrameSource>,
    stop: Arc<AtomicBool>,
) -> Result<(), BusError> {
    let keys = bus.keys().clone();
    tracing::info!("frames from {}", source.describe());
    let geometry_queries = bus.serve(&keys.vision_geometry_service())?;
    let overlay_queries = bus.serve(&keys.vision_overlay())?;
    let sight = Mutex::new(Sight::default());
    let looking_failed = AtomicBool::new(false);
    std::thread::scope(|s| {
        let looking = s.spawn(|| {
            let looked = look_until_found(&bus, rig, source.as_mut(), &stop, &sight);
            looking_failed.store(looked.is_err(), Ordering::Relaxed);
            looked
        });
        while !stop.load(Ordering::Relaxed) && !looking_failed.load(Ordering::Relaxed) {
            if let Some(q) = geometry_queries.recv_timeout(Duration::from_millis(20)) {
                match lock(&sight).answer() {
                    Some(Ok(g)) => q.reply(g)?,
                    Some(Err(why)) => q.reply_err(&why)?,
                    None => {}
                }
            }
            if let Some(q) = overlay_queries.recv_timeout(Duration::ZERO) {
                match &lock(&sight).overlay {
                    Some(o) => q.reply_binary(o)?,
                    None => q.reply_err("no frame looked at yet")?,
                }
            }
        }
        stop.store(true, Ordering::Relaxed);
        looking.join().expect("the looking thread does not panic")
    })
}

fn lock(sight: &Mutex<Sight>) -> MutexGuard<'_, Sight> {
    sight.lock().unwrap_or_else(PoisonError::into_inner)
}

/// Takes frames from `source` until one shows the instrument, and publishes its geometry.
fn look_until_found(
    bus: &Bus,
    rig: &Rig,
    source: &mut dyn FrameSource,
    stop: &AtomicBool,
    sight: &Mutex<Sight>,
) -> Result<(), BusError> {
    while !stop.load(Ordering::Relaxed) {
        let frame = match source.frame() {
            Ok(frame) => frame,
            Err(e) => {
                tracing::debug!(error = %e, "no frame");
                std::thread::sleep(Duration::from_millis(50));
                continue;
            }
        };
        let seen = Seen::of(&frame, rig);
        match lock(sight).take(seen) {
            Ok(g) => {
                bus.put(&bus.keys().vision_geometry(), g)?;
                tracing::info!(pose_deg = g.uncertainty.unwrap_or_default().pose_deg, "instrument located");
                return Ok(());
            }
            Err(why) => tracing::warn!(error = %why, "the instrument is not in this frame"),
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use guqin_core::clock::Stamp;
    use guqin_core::instrument::StringId;

    fn frame(rig: &Rig, hidden: &[u8], t_ns: i64) -> RgbdFrame {
        let geometry = GuqinGeometry::nominal(&rig.guqin.model, rig.guqin.pose);
        let mut imaging = sim::camera::Imaging::new(3, sim::realism::Realism::Ideal);
        imaging.hidden = hidden.iter().map(|n| StringId::new(*n).unwrap()).collect();
        sim::camera::render(&rig.camera, &rig.guqin.model, &geometry, &mut imaging, Stamp(t_ns)).unwrap()
    }

    #[test]
    fn before_any_frame_a_query_is_left_waiting() {
        assert!(Sight::default().answer().is_none());
    }

    #[test]
    fn a_frame_without_the_instrument_is_answered_with_why_until_one_with_it() {
        let rig = Rig::default_rig().unwrap();
        let mut sight = Sight::default();
        assert!(sight.take(Seen::of(&frame(&rig, &[3], 5), &rig)).is_err());
        let why = sight.answer().expect("answered").expect_err("no geometry");
        assert!(why.starts_with("the instrument was not found: string 3 is seen over only"), "{why}");
        assert_eq!(sight.overlay.as_ref().map(|o| o.t_ns), Some(Stamp(5)), "the overlay shows the frame looked at");
        assert!(sight.take(Seen::of(&frame(&rig, &[], 9), &rig)).is_ok());
        assert!(matches!(sight.answer(), Some(Ok(_))), "found now");
        assert_eq!(sight.overlay.map(|o| o.t_ns), Some(Stamp(9)));
    }
}
