//! The system tests, one test binary (one link of the whole stack's dependencies): the pipeline
//! offline and in simulated time, the whole stack as processes on loopback and across network
//! namespaces, the real files and devices it meets, and the docs. Which may run beside which is
//! `.config/nextest.toml`'s to say.

mod access;
mod arms;
mod clock_sync;
mod docs;
mod faulted_recordings;
mod faults;
mod hosts;
mod import;
mod import_corpus;
mod microphone;
mod offline_pipeline;
mod ros2;
mod simulate;
mod stack;
mod twin_plucks;
mod vision;
