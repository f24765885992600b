//! Where the ear's PCM comes from, behind one trait: a microphone (cpal, any rate, resampled),
//! the twin's `audio/pcm` stream, or a WAV file. Every source gives mono f32 at 48 kHz, each
//! block stamped with the performance-clock time of its first sample.

use std::path::Path;
#[cfg(feature = "live")]
use std::sync::mpsc;
use std::time::Duration;
#[cfg(feature = "live")]
use std::time::Instant;

#[cfg(feature = "live")]
use cpal::traits::{DeviceTrait, HostTrait, StreamTrait};
use guqin_core::clock::{Clock, Span, Stamp};
#[cfg(feature = "live")]
use guqin_core::protocol::PcmFrame;

use crate::analysis::SAMPLE_RATE;
use crate::resample::ResampleError;
#[cfg(feature = "live")]
use crate::resample::To48k;

/// A microphone that delivers nothing for this long has stalled.
const STALL: Duration = Duration::from_secs(3);

#[derive(Debug, thiserror::Error)]
pub enum SourceError {
    #[error("no audio input device: {0}")]
    NoDevice(String),
    #[error("audio input device {name:?} not found; available: {available}")]
    UnknownDevice { name: String, available: String },
    #[error("audio input {device}: {message}")]
    Device { device: String, message: String },
    #[error("audio input {device}: no samples for {} s", STALL.as_secs())]
    Stalled { device: String },
    #[error(transparent)]
    Wav(#[from] guqin_core::wav::WavError),
    #[error(transparent)]
    Resample(#[from] ResampleError),
    #[cfg(feature = "live")]
    #[error("subscribing to the twin's stream: {0}")]
    Bus(#[from] transport::BusError),
}

/// Samples at 48 kHz, the first one heard at `t` on the performance clock.
#[derive(Debug, Clone, PartialEq)]
pub struct Block {
    pub t: Stamp,
    pub samples: Vec<f32>,
}

/// What a source has now.
#[derive(Debug, PartialEq)]
pub enum Next {
    Block(Block),
    /// Nothing yet; ask again.
    Idle,
    /// The source is exhausted (end of file).
    End,
}

pub trait Source {
    /// Waits at most `wait` for the next block.
    fn next(&mut self, wait: Duration) -> Result<Next, SourceError>;
    /// One line saying what this source is.
    fn describe(&self) -> String;
}

/// A recording at 48 kHz, whatever its file's rate.
pub fn load_wav(path: &Path) -> Result<Vec<f32>, SourceError> {
    let rec = guqin_core::wav::read_mono(path)?;
    Ok(crate::resample::to_48k(rec.rate, &rec.samples)?)
}

/// A WAV file played out in real time, as if a microphone heard it from `start` on.
pub struct WavSource {
    name: String,
    samples: Vec<f32>,
    pos: usize,
    start: Stamp,
    clock: Box<dyn Clock>,
}

impl WavSource {
    const BLOCK: usize = 480;

    pub fn open(path: &Path, clock: impl Clock + 'static) -> Result<Self, SourceError> {
        let samples = load_wav(path)?;
        let start = clock.now();
        Ok(WavSource { name: path.display().to_string(), samples, pos: 0, start, clock: Box::new(clock) })
    }
}

impl Source for WavSource {
    fn next(&mut self, wait: Duration) -> Result<Next, SourceError> {
        if self.pos >= self.samples.len() {
            return Ok(Next::End);
        }
        let t = self.start + Span::of_samples(self.pos as i64, SAMPLE_RATE);
        let due = t + Span::of_samples(Self::BLOCK as i64, SAMPLE_RATE);
        let ahead = due - self.clock.now();
        if ahead > Span::ZERO {
            std::thread::sleep(ahead.to_std().min(wait));
            if due > self.clock.now() {
                return Ok(Next::Idle);
            }
        }
        let end = (self.pos + Self::BLOCK).min(self.samples.len());
        let samples = self.samples[self.pos..end].to_vec();
        self.pos = end;
        Ok(Next::Block(Block { t, samples }))
    }

    fn describe(&self) -> String {
        format!("WAV file {} ({:.1} s)", self.name, self.samples.len() as f64 / f64::from(SAMPLE_RATE))
    }
}

#[cfg(feature = "live")]
/// The twin's `audio/pcm` stream. A lost frame becomes silence, so sample times stay true.
pub struct TwinSource {
    rx: mpsc::Receiver<PcmFrame>,
    _subscription: transport::Subscription,
    next_sample: Option<u64>,
}

#[cfg(feature = "live")]
impl TwinSource {
    /// At most one second of silence stands in for lost frames.
    const MAX_GAP: u64 = SAMPLE_RATE as u64;

    pub fn subscribe(bus: &transport::Bus) -> Result<Self, SourceError> {
        let (tx, rx) = mpsc::channel::<PcmFrame>();
        let sub = bus.on_binary::<PcmFrame, _>(&bus.keys().audio_pcm(), move |f| {
            let _ = tx.send(f);
        })?;
        Ok(TwinSource { rx, _subscription: sub, next_sample: None })
    }
}

#[cfg(feature = "live")]
impl Source for TwinSource {
    fn next(&mut self, wait: Duration) -> Result<Next, SourceError> {
        let Ok(frame) = self.rx.recv_timeout(wait) else { return Ok(Next::Idle) };
        let h = frame.header;
        let expected = *self.next_sample.get_or_insert(h.start_sample);
        if h.start_sample < expected {
            return Ok(Next::Idle); // late duplicate or reordered frame
        }
        let gap = (h.start_sample - expected).min(Self::MAX_GAP);
        if gap > 0 {
            tracing::warn!(
                lost_samples = h.start_sample - expected,
                at_sample = expected,
                "audio/pcm frames lost; filled with silence"
            );
        }
        let mut samples = vec![0.0; gap as usize];
        samples.extend(frame.samples.iter().map(|s| guqin_core::wav::from_pcm16(*s)));
        self.next_sample = Some(h.start_sample + frame.samples.len() as u64);
        Ok(Next::Block(Block { t: h.t_ns - Span::of_samples(gap as i64, SAMPLE_RATE), samples }))
    }

    fn describe(&self) -> String {
        "the twin's audio/pcm stream".into()
    }
}

#[cfg(feature = "live")]
/// A capture device through cpal: the default input or one chosen by name, mixed to mono and
/// resampled to 48 kHz.
pub struct MicSource {
    device: String,
    rate: u32,
    channels: u16,
    rx: mpsc::Receiver<(Stamp, Vec<f32>)>,
    errors: mpsc::Receiver<String>,
    resampler: To48k,
    /// Performance time of the next resampled sample.
    next_t: Option<Stamp>,
    last_data: Instant,
    _stream: cpal::Stream,
}

#[cfg(feature = "live")]
impl MicSource {
    pub fn open(name: Option<&str>, clock: impl Clock + 'static) -> Result<Self, SourceError> {
        let host = cpal::default_host();
        let device = match name {
            None => host
                .default_input_device()
                .ok_or_else(|| SourceError::NoDevice("the audio host has no default input".into()))?,
            Some(name) => {
                let devices: Vec<cpal::Device> =
                    host.input_devices().map_err(|e| SourceError::NoDevice(e.to_string()))?.collect();
                let label = |d: &cpal::Device| d.description().map(|x| x.name().to_owned()).unwrap_or_default();
                let available = devices.iter().map(label).collect::<Vec<_>>().join(", ");
                devices
                    .into_iter()
                    .find(|d| label(d) == name)
                    .ok_or_else(|| SourceError::UnknownDevice { name: name.into(), available })?
            }
        };
        let label = device.description().map(|d| d.name().to_owned()).unwrap_or_else(|_| "default".into());
        let supported = device.default_input_config().map_err(|e| SourceError::NoDevice(format!("{label}: {e}")))?;
        let (rate, channels, format) = (supported.sample_rate(), supported.channels(), supported.sample_format());
        let config: cpal::StreamConfig = supported.into();
        let (tx, rx) = mpsc::channel();
        let (etx, errors) = mpsc::channel();
        let dev_err = |e: cpal::Error| SourceError::Device { device: label.clone(), message: e.to_string() };
        let stream = match format {
            cpal::SampleFormat::F32 => {
                build::<f32>(&device, config, channels, rate, clock, tx, etx).map_err(dev_err)?
            }
            cpal::SampleFormat::I16 => {
                build::<i16>(&device, config, channels, rate, clock, tx, etx).map_err(dev_err)?
            }
            cpal::SampleFormat::I32 => {
                build::<i32>(&device, config, channels, rate, clock, tx, etx).map_err(dev_err)?
            }
            other => {
                return Err(SourceError::Device {
                    device: label,
                    message: format!("unsupported sample format {other}"),
                });
            }
        };
        stream.play().map_err(|e| SourceError::Device { device: label.clone(), message: e.to_string() })?;
        Ok(MicSource {
            device: label,
            rate,
            channels,
            rx,
            errors,
            resampler: To48k::new(rate)?,
            next_t: None,
            last_data: Instant::now(),
            _stream: stream,
        })
    }
}

#[cfg(feature = "live")]
/// An input stream that sends each callback's samples, mixed to mono, with the performance
/// time of the first one (the callback's time less the capture latency and the block length).
fn build<T>(
    device: &cpal::Device,
    config: cpal::StreamConfig,
    channels: u16,
    rate: u32,
    clock: impl Clock + 'static,
    tx: mpsc::Sender<(Stamp, Vec<f32>)>,
    errors: mpsc::Sender<String>,
) -> Result<cpal::Stream, cpal::Error>
where
    T: cpal::SizedSample,
    f32: cpal::FromSample<T>,
{
    let ch = usize::from(channels.max(1));
    device.build_input_stream::<T, _, _>(
        config,
        move |data: &[T], info: &cpal::InputCallbackInfo| {
            let now = clock.now();
            let ts = info.timestamp();
            let latency = Span::from(ts.callback.duration_since(ts.capture));
            let mono: Vec<f32> = data
                .chunks(ch)
                .map(|c| c.iter().map(|s| <f32 as cpal::FromSample<T>>::from_sample_(*s)).sum::<f32>() / ch as f32)
                .collect();
            let _ = tx.send((now - latency - Span::of_samples(mono.len() as i64, rate), mono));
        },
        move |e| {
            let _ = errors.send(e.to_string());
        },
        None,
    )
}

#[cfg(feature = "live")]
impl Source for MicSource {
    fn next(&mut self, wait: Duration) -> Result<Next, SourceError> {
        if let Ok(message) = self.errors.try_recv() {
            return Err(SourceError::Device { device: self.device.clone(), message });
        }
        let Ok((heard, mono)) = self.rx.recv_timeout(wait) else {
            if self.last_data.elapsed() > STALL {
                return Err(SourceError::Stalled { device: self.device.clone() });
            }
            return Ok(Next::Idle);
        };
        self.last_data = Instant::now();
        // Stamps come from the first callback; later blocks follow the sample count, which the
        // device clock keeps better than callback times do.
        let t = *self.next_t.get_or_insert(heard);
        let samples = self.resampler.push(&mono)?;
        self.next_t = Some(t + Span::of_samples(samples.len() as i64, SAMPLE_RATE));
        Ok(Next::Block(Block { t, samples }))
    }

    fn describe(&self) -> String {
        format!(
            "audio input {:?} ({} Hz, {} channel{})",
            self.device,
            self.rate,
            self.channels,
            if self.channels == 1 { "" } else { "s" }
        )
    }
}
