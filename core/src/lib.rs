//! The shared vocabulary of the guqin performance system: the instrument, the score, the rig and
//! its robots, the bus protocol and the performance clock. Pure logic, no transport.

pub mod clock;
pub mod frame_folder;
pub mod geometry;
pub mod instrument;
pub mod ornament;
pub mod primitives;
pub mod protocol;
pub mod rig;
pub mod rng;
pub mod robot;
pub mod score;
pub mod wav;

pub use instrument::{Articulation, HuiPosition, StringId, Tuning};
pub use score::{Event, Finger, Score};
