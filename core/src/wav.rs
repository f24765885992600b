//! Reading and writing recordings: WAV files (hound), mono or stereo, 8/16/24/32-bit integer or
//! 32-bit float, at the file's rate; stereo is mixed to mono (the audio library resamples).

use std::path::Path;

use thiserror::Error;

/// The system's audio rate.
pub const SAMPLE_RATE: u32 = 48_000;

#[derive(Debug, Error)]
pub enum WavError {
    #[error("{path}: {message}")]
    Read { path: String, message: String },
    #[error("{path}: unsupported sample format: {bits}-bit {format}")]
    Format { path: String, bits: u16, format: &'static str },
    #[error("{path}: {channels} channels (mono or stereo only)")]
    Channels { path: String, channels: u16 },
    #[error("{path}: cannot write: {message}")]
    Write { path: String, message: String },
}

/// A recording mixed to mono, full scale 1, at its own rate.
#[derive(Debug, Clone, PartialEq)]
pub struct Recording {
    pub rate: u32,
    pub samples: Vec<f32>,
}

/// Reads a WAV file; a truncated or corrupt file is an error, never a short read.
pub fn read_mono(path: &Path) -> Result<Recording, WavError> {
    let shown = path.display().to_string();
    let file = std::fs::File::open(path).map_err(|e| WavError::Read { path: shown.clone(), message: e.to_string() })?;
    decode_mono(std::io::BufReader::new(file), shown)
}

/// A WAV file's bytes, as `read_mono` reads a file (`name` in its errors).
pub fn parse_mono(bytes: &[u8], name: &str) -> Result<Recording, WavError> {
    decode_mono(std::io::Cursor::new(bytes), name.to_owned())
}

fn decode_mono(reader: impl std::io::Read, shown: String) -> Result<Recording, WavError> {
    let err = |e: hound::Error| WavError::Read { path: shown.clone(), message: e.to_string() };
    let mut r = hound::WavReader::new(reader).map_err(err)?;
    let spec = r.spec();
    if !(1..=2).contains(&spec.channels) {
        return Err(WavError::Channels { path: shown, channels: spec.channels });
    }
    let supported = match spec.sample_format {
        hound::SampleFormat::Float => spec.bits_per_sample == 32,
        hound::SampleFormat::Int => (8..=32).contains(&spec.bits_per_sample),
    };
    if !supported {
        let format = if spec.sample_format == hound::SampleFormat::Float { "float" } else { "integer" };
        return Err(WavError::Format { path: shown, bits: spec.bits_per_sample, format });
    }
    let interleaved: Vec<f32> = match spec.sample_format {
        hound::SampleFormat::Float => r.samples::<f32>().collect::<Result<_, _>>().map_err(err)?,
        hound::SampleFormat::Int => {
            let scale = 1.0 / (1u64 << (spec.bits_per_sample - 1)) as f32;
            r.samples::<i32>().map(|s| s.map(|v| v as f32 * scale)).collect::<Result<_, _>>().map_err(err)?
        }
    };
    let ch = usize::from(spec.channels);
    let samples = interleaved.chunks(ch).map(|c| c.iter().sum::<f32>() / ch as f32).collect();
    Ok(Recording { rate: spec.sample_rate, samples })
}

/// A sample (full scale 1) as 16-bit PCM, clipped.
pub fn to_pcm16(x: f64) -> i16 {
    (x * 32767.0).round().clamp(-32768.0, 32767.0) as i16
}

/// A 16-bit PCM sample at full scale 1 (as a WAV reader reads it).
pub fn from_pcm16(x: i16) -> f32 {
    f32::from(x) / 32768.0
}

/// Writes 16-bit mono PCM at 48 kHz.
pub fn write_mono_i16(path: &Path, samples: &[i16]) -> Result<(), WavError> {
    let shown = path.display().to_string();
    let err = |e: hound::Error| WavError::Write { path: shown.clone(), message: e.to_string() };
    let spec = hound::WavSpec {
        channels: 1,
        sample_rate: SAMPLE_RATE,
        bits_per_sample: 16,
        sample_format: hound::SampleFormat::Int,
    };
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

    fn write(
        path: &Path,
        spec: hound::WavSpec,
        frames: usize,
        f: impl Fn(&mut hound::WavWriter<std::io::BufWriter<std::fs::File>>, usize),
    ) {
        let mut w = hound::WavWriter::create(path, spec).unwrap();
        for i in 0..frames {
            f(&mut w, i);
        }
        w.finalize().unwrap();
    }

    #[test]
    fn reads_16_and_24_bit_int_float_mono_and_stereo() {
        let p = tmp("formats.wav");
        let int = |bits, channels| hound::WavSpec {
            channels,
            sample_rate: SAMPLE_RATE,
            bits_per_sample: bits,
            sample_format: hound::SampleFormat::Int,
        };
        write(&p, int(16, 1), 10, |w, i| w.write_sample(if i == 3 { 16384i16 } else { 0 }).unwrap());
        assert_eq!(read_mono(&p).unwrap().samples[3], 0.5);
        write(&p, int(24, 2), 10, |w, _| {
            w.write_sample(1 << 22).unwrap();
            w.write_sample(0).unwrap();
        });
        let x = read_mono(&p).unwrap().samples;
        assert_eq!((x.len(), x[0]), (10, 0.25), "stereo is mixed to mono");
        let float = hound::WavSpec {
            channels: 1,
            sample_rate: SAMPLE_RATE,
            bits_per_sample: 32,
            sample_format: hound::SampleFormat::Float,
        };
        write(&p, float, 4, |w, _| w.write_sample(-0.75f32).unwrap());
        assert_eq!(read_mono(&p).unwrap().samples, vec![-0.75; 4]);
        std::fs::remove_file(&p).ok();
    }

    #[test]
    fn bad_recordings_are_clear_errors() {
        let p = tmp("bad.wav");
        std::fs::write(&p, b"RIFF\x10\x00\x00\x00WAVEjunkjunk").unwrap();
        let e = read_mono(&p).unwrap_err().to_string();
        assert!(e.starts_with(&p.display().to_string()), "{e}");

        let spec = hound::WavSpec {
            channels: 1,
            sample_rate: SAMPLE_RATE,
            bits_per_sample: 16,
            sample_format: hound::SampleFormat::Int,
        };
        write(&p, spec, 1000, |w, _| w.write_sample(1i16).unwrap());
        let bytes = std::fs::read(&p).unwrap();
        std::fs::write(&p, &bytes[..bytes.len() - 701]).unwrap();
        assert!(read_mono(&p).is_err(), "a truncated file is refused, not read short");

        write(&p, hound::WavSpec { sample_rate: 44_100, ..spec }, 10, |w, _| w.write_sample(0i16).unwrap());
        assert_eq!(read_mono(&p).unwrap().rate, 44_100, "the file's rate is kept for the resampler");
        write(&p, hound::WavSpec { channels: 3, ..spec }, 10, |w, _| {
            for _ in 0..3 {
                w.write_sample(0i16).unwrap();
            }
        });
        assert!(matches!(read_mono(&p), Err(WavError::Channels { channels: 3, .. })));
        assert!(read_mono(Path::new("/nonexistent/x.wav")).is_err());

        // 64-bit float: a well-formed header this reader does not take.
        let mut f64_wav = b"RIFF\x2c\x00\x00\x00WAVEfmt \x10\x00\x00\x00\x03\x00\x01\x00".to_vec();
        f64_wav.extend(48_000u32.to_le_bytes());
        f64_wav.extend((48_000u32 * 8).to_le_bytes());
        f64_wav.extend([8, 0, 64, 0]);
        f64_wav.extend(b"data\x08\x00\x00\x00");
        f64_wav.extend(0.5f64.to_le_bytes());
        std::fs::write(&p, &f64_wav).unwrap();
        let e = read_mono(&p).unwrap_err().to_string();
        assert!(e.starts_with(&p.display().to_string()) && e.contains("bits per sample"), "{e}");

        write(&p, spec, 0, |_, _| {});
        assert!(read_mono(&p).unwrap().samples.is_empty(), "an empty recording is empty, not an error");
        std::fs::remove_file(&p).ok();
    }
}
