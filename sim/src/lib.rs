//! The digital twin: arm controllers, strings, tactile sensor, camera and microphone, so the
//! whole system runs and is tested without hardware. Physics and what it says each step are
//! pure; `node` puts them on the bus in real time.

pub mod broadcast;
pub mod camera;
pub mod compression;
pub mod controllers;
pub mod node;
pub mod realism;
pub mod render;
pub mod reverb;
pub mod servo;
pub mod speaker;
pub mod strings;
pub mod world;
