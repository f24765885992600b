//! Reading and writing recordings: WAV files (hound), mono or stereo, 16/24/32-bit integer or
//! float, at 48 kHz; stereo is mixed to mono.

use std::path::Path;

use thiserror::Error;

/// The system's audio rate.
pub const SAMPLE_RATE: u32 = 48_000;

#[derive(Debug, Error)]
pub enum WavError {
    #[error("{path}: {message}")]
    Read { path: String, message: String },
    #[error("{path}: {rate} Hz recordings are not supported yet (48000 Hz only)")]
    Rate { path: String, rate: u32 },
    #[error("{path}: {channels} channels (mono or stereo only)")]
    Channels { path: String, channels: u16 },
    #[error("{path}: cannot write: {message}")]
    Write { path: String, message: String },
}

/// Samples of a recording as mono f32 at 48 kHz, full scale 1.
pub fn read_mono(path: &Path) -> Result<Vec<f32>, WavError> {
    let shown = path.display().to_string();
    let err = |e: hound::Error| WavError::Read { path: shown.clone(), message: e.to_string() };
    let mut r = hound::WavReader::open(path).map_err(err)?;
    let spec = r.spec();
    if spec.sample_rate != SAMPLE_RATE {
        return Err(WavError::Rate { path: shown, rate: spec.sample_rate });
    }
    if !(1..=2).contains(&spec.channels) {
        return Err(WavError::Channels { path: shown, channels: spec.channels });
    }
    let interleaved: Vec<f32> = match spec.sample_format {
        hound::SampleFormat::Float => r.samples::<f32>().collect::<Result<_, _>>().map_err(err)?,
        hound::SampleFormat::Int => {
            let scale = 1.0 / (1u64 << (spec.bits_per_sample - 1)) as f32;
            r.samples::<i32>().map(|s| s.map(|v| v as f32 * scale)).collect::<Result<_, _>>().map_err(err)?
        }
    };
    let ch = usize::from(spec.channels);
    Ok(interleaved.chunks(ch).map(|c| c.iter().sum::<f32>() / ch as f32).collect())
}

/// A sample (full scale 1) as 16-bit PCM, clipped.
pub fn to_pcm16(x: f64) -> i16 {
    (x * 32767.0).round().clamp(-32768.0, 32767.0) as i16
}

/// Writes 16-bit mono PCM at 48 kHz.
pub fn write_mono_i16(path: &Path, samples: &[i16]) -> Result<(), WavError> {
    let shown = path.display().to_string();
    let err = |e: hound::Error| WavError::Write { path: shown.clone(), message: e.to_string() };
    let spec = hound::WavSpec { channels: 1, sample_rate: SAMPLE_RATE, bits_per_sample: 16, sample_format: hound::SampleFormat::Int };
    let mut w = hound::WavWriter::create(path, spec).map_err(err)?;
    for s in samples {
        w.write_sample(*s).map_err(err)?;
    }
    w.finalize().map_err(err)
}
