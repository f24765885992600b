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

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp(name: &str) -> std::path::PathBuf {
        std::env::temp_dir().join(format!("guqin-wav-{}-{name}", std::process::id()))
    }

    fn write(path: &Path, spec: hound::WavSpec, frames: usize, f: impl Fn(&mut hound::WavWriter<std::io::BufWriter<std::fs::File>>, usize)) {
        let mut w = hound::WavWriter::create(path, spec).unwrap();
        for i in 0..frames {
            f(&mut w, i);
        }
        w.finalize().unwrap();
    }

    #[test]
    fn reads_16_and_24_bit_int_float_mono_and_stereo() {
        let p = tmp("formats.wav");
        let int = |bits, channels| hound::WavSpec { channels, sample_rate: SAMPLE_RATE, bits_per_sample: bits, sample_format: hound::SampleFormat::Int };
        write(&p, int(16, 1), 10, |w, i| w.write_sample(if i == 3 { 16384i16 } else { 0 }).unwrap());
        assert_eq!(read_mono(&p).unwrap()[3], 0.5);
        write(&p, int(24, 2), 10, |w, _| {
            w.write_sample(1 << 22).unwrap();
            w.write_sample(0).unwrap();
        });
        let x = read_mono(&p).unwrap();
        assert_eq!((x.len(), x[0]), (10, 0.25), "stereo is mixed to mono");
        let float = hound::WavSpec { channels: 1, sample_rate: SAMPLE_RATE, bits_per_sample: 32, sample_format: hound::SampleFormat::Float };
        write(&p, float, 4, |w, _| w.write_sample(-0.75f32).unwrap());
        assert_eq!(read_mono(&p).unwrap(), vec![-0.75; 4]);
        std::fs::remove_file(&p).ok();
    }

    #[test]
    fn bad_recordings_are_clear_errors() {
        let p = tmp("bad.wav");
        std::fs::write(&p, b"RIFF\x10\x00\x00\x00WAVEjunkjunk").unwrap();
        let e = read_mono(&p).unwrap_err().to_string();
        assert!(e.starts_with(&p.display().to_string()), "{e}");

        let spec = hound::WavSpec { channels: 1, sample_rate: SAMPLE_RATE, bits_per_sample: 16, sample_format: hound::SampleFormat::Int };
        write(&p, spec, 1000, |w, _| w.write_sample(1i16).unwrap());
        let bytes = std::fs::read(&p).unwrap();
        std::fs::write(&p, &bytes[..bytes.len() - 701]).unwrap();
        assert!(read_mono(&p).is_err(), "a truncated file is refused, not read short");

        write(&p, hound::WavSpec { sample_rate: 44_100, ..spec }, 10, |w, _| w.write_sample(0i16).unwrap());
        assert!(matches!(read_mono(&p), Err(WavError::Rate { rate: 44_100, .. })));
        write(&p, hound::WavSpec { channels: 3, ..spec }, 10, |w, _| {
            for _ in 0..3 {
                w.write_sample(0i16).unwrap();
            }
        });
        assert!(matches!(read_mono(&p), Err(WavError::Channels { channels: 3, .. })));
        assert!(read_mono(Path::new("/nonexistent/x.wav")).is_err());
        std::fs::remove_file(&p).ok();
    }
}
