//! The digital twin: arm controllers, strings, tactile sensor, camera and microphone, so the
//! whole system runs and is tested without hardware. Physics here is pure; `main.rs` puts it on
//! the bus in real time.

pub mod camera;
pub mod render;
pub mod reverb;
pub mod servo;
pub mod speaker;
pub mod strings;
pub mod world;
