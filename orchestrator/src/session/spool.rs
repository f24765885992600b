//! What streams in over a performance, spooled to unlinked files so that a whole piece is not
//! held in memory: the audio (each trial's recording cut from it by performance time) and the
//! tactile trace (read back once the trial has ended, for its record).

use std::collections::BTreeMap;
use std::fs::File;
use std::io::Write;
use std::os::unix::fs::FileExt;
use std::sync::{Arc, Mutex};

use guqin_core::clock::Stamp;
use guqin_core::protocol::{PcmFrame, TactileSample};

/// A file in the system's temporary folder, removed from the folder at once: it goes with the
/// process, however that ends.
fn unlinked(tag: &str) -> std::io::Result<File> {
    static COUNT: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let n = COUNT.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let path = std::env::temp_dir().join(format!("guqin-{tag}-{}-{n}", std::process::id()));
    let file = File::options().read(true).write(true).create_new(true).open(&path)?;
    std::fs::remove_file(&path)?;
    Ok(file)
}

/// Every frame's samples on disk, indexed in memory by the time of its first sample (24 bytes
/// a frame: about 140 KB an hour of 10-ms frames). Cloned handles share the spool.
#[derive(Clone)]
pub(crate) struct PcmBuffer(Arc<Mutex<Spool>>);

struct Spool {
    file: File,
    len: u64,
    /// Time of a frame's first sample -> its byte offset and sample count.
    index: BTreeMap<Stamp, (u64, usize)>,
}

impl PcmBuffer {
    pub(crate) fn new() -> std::io::Result<PcmBuffer> {
        let file = unlinked("pcm")?;
        Ok(PcmBuffer(Arc::new(Mutex::new(Spool { file, len: 0, index: BTreeMap::new() }))))
    }

    /// Appends a frame; one the disk does not take is left out of the recording, said once.
    pub(crate) fn insert(&self, frame: PcmFrame) {
        let mut spool = self.0.lock().expect("pcm");
        let bytes: Vec<u8> = frame.samples.iter().flat_map(|s| s.to_le_bytes()).collect();
        let offset = spool.len;
        match spool.file.write_all(&bytes) {
            Ok(()) => {
                spool.len += bytes.len() as u64;
                spool.index.insert(frame.header.t_ns, (offset, frame.samples.len()));
            }
            Err(e) => tracing::warn!(error = %e, "an audio frame could not be spooled; the recording has a gap"),
        }
    }

    /// Audio between two performance times, as one buffer, with the time of its first sample.
    pub(crate) fn recording(&self, from: Stamp, to: Stamp) -> std::io::Result<(Stamp, Vec<i16>)> {
        let spool = self.0.lock().expect("pcm");
        let start = spool.index.range(from..to).next().map_or(from, |(t, _)| *t);
        let mut out = Vec::new();
        let mut bytes = Vec::new();
        for &(offset, n) in spool.index.range(from..to).map(|(_, f)| f) {
            bytes.resize(2 * n, 0);
            spool.file.read_exact_at(&mut bytes, offset)?;
            out.extend(bytes.chunks_exact(2).map(|b| i16::from_le_bytes([b[0], b[1]])));
        }
        Ok((start, out))
    }
}

/// A trial's tactile samples, 17 bytes each on disk (time, raw reading, contact).
pub(crate) struct TactileTrace {
    file: File,
    samples: u64,
}

const TACTILE_BYTES: usize = 25;

impl TactileTrace {
    pub(crate) fn new() -> std::io::Result<TactileTrace> {
        Ok(TactileTrace { file: unlinked("tactile")?, samples: 0 })
    }

    /// Forgets what the last trial kept.
    pub(crate) fn clear(&mut self) -> std::io::Result<()> {
        self.samples = 0;
        self.file.set_len(0)
    }

    /// Appends samples; ones the disk does not take are left out of the trace, said once.
    pub(crate) fn extend(&mut self, samples: impl IntoIterator<Item = TactileSample>) {
        let mut bytes = Vec::new();
        let mut n = 0;
        for s in samples {
            bytes.extend(s.t_ns.0.to_le_bytes());
            bytes.extend(s.raw.to_le_bytes());
            bytes.extend(s.force.to_le_bytes());
            bytes.push(u8::from(s.contact));
            n += 1;
        }
        match self.file.write_all_at(&bytes, self.samples * TACTILE_BYTES as u64) {
            Ok(()) => self.samples += n,
            Err(e) => tracing::warn!(error = %e, "tactile samples could not be spooled; the trace has a gap"),
        }
    }

    /// Every sample kept, in the order they came.
    pub(crate) fn read(&self) -> std::io::Result<Vec<TactileSample>> {
        let mut bytes = vec![0; self.samples as usize * TACTILE_BYTES];
        self.file.read_exact_at(&mut bytes, 0)?;
        let word = |b: &[u8]| <[u8; 8]>::try_from(b).expect("8 bytes");
        Ok(bytes
            .chunks_exact(TACTILE_BYTES)
            .map(|b| TactileSample {
                t_ns: Stamp(i64::from_le_bytes(word(&b[..8]))),
                raw: f64::from_le_bytes(word(&b[8..16])),
                force: f64::from_le_bytes(word(&b[16..24])),
                contact: b[24] != 0,
            })
            .collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use guqin_core::protocol::PcmHeader;

    fn frame(t_ns: i64, samples: Vec<i16>) -> PcmFrame {
        let header = PcmHeader { sample_rate: 48_000, start_sample: 0, t_ns: Stamp(t_ns), count: samples.len() };
        PcmFrame { header, samples }
    }

    #[test]
    fn a_recording_is_the_frames_of_its_window_in_time_order_whatever_order_they_came_in() {
        let pcm = PcmBuffer::new().unwrap();
        pcm.insert(frame(20, vec![5, 6]));
        pcm.insert(frame(0, vec![1, 2]));
        pcm.insert(frame(10, vec![3, -4]));
        pcm.insert(frame(30, vec![7]));
        assert_eq!(pcm.recording(Stamp(0), Stamp(30)).unwrap(), (Stamp(0), vec![1, 2, 3, -4, 5, 6]));
        assert_eq!(pcm.recording(Stamp(5), Stamp(100)).unwrap(), (Stamp(10), vec![3, -4, 5, 6, 7]));
        assert_eq!(pcm.recording(Stamp(40), Stamp(50)).unwrap(), (Stamp(40), vec![]));
    }

    #[test]
    fn a_tactile_trace_reads_back_as_it_came_and_starts_empty_after_a_clear() {
        let mut trace = TactileTrace::new().unwrap();
        let sample = |t: i64, raw: f64, contact: bool| TactileSample { t_ns: Stamp(t), raw, force: raw - 1.0, contact };
        trace.extend([sample(1, 0.5, false), sample(2, -1.25, true)]);
        trace.extend([sample(3, 1e9, true)]);
        assert_eq!(trace.read().unwrap(), [sample(1, 0.5, false), sample(2, -1.25, true), sample(3, 1e9, true)]);
        trace.clear().unwrap();
        trace.extend([sample(4, 2.0, false)]);
        assert_eq!(trace.read().unwrap(), [sample(4, 2.0, false)]);
    }

    #[test]
    fn the_spool_leaves_no_file_behind() {
        let before = std::fs::read_dir(std::env::temp_dir()).unwrap().count();
        let pcm = PcmBuffer::new().unwrap();
        pcm.insert(frame(0, vec![1; 480]));
        let prefix = format!("guqin-pcm-{}-", std::process::id());
        let left = std::fs::read_dir(std::env::temp_dir())
            .unwrap()
            .filter(|e| e.as_ref().unwrap().file_name().to_string_lossy().starts_with(&prefix))
            .count();
        assert_eq!(left, 0, "the spool is unlinked as it is made ({before} entries before)");
        assert_eq!(pcm.recording(Stamp(0), Stamp(1)).unwrap().1.len(), 480);
    }
}
