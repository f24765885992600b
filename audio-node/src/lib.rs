//! The system's ear: where PCM comes from (microphone, twin, WAV), acoustic event detection
//! (onset, string, f0, loudness, SNR), the notes reached by sliding, the pitch contour of the left hand's ornaments, and the
//! paper's evaluation, used alike by the streaming
//! audio node and by `guqin eval`.

pub mod analysis;
pub mod contour;
pub mod eval;
pub mod glide;
pub mod listener;
#[cfg(feature = "live")]
pub mod node;
pub mod resample;
pub mod source;
pub mod spectrum;
#[cfg(test)]
mod synthetic;
pub mod voice;
