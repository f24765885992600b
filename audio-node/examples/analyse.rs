//! Times the analysis on WAV files and prints what it found, as JSON on stdout: for each file
//! the best of `--repeat` runs (seconds) and every detection (onset s, string, f0 Hz). Used by
//! bench/audio.sh beside librosa.
//!
//!     cargo run --release --example analyse -p audio-node -- --score S.toml [--repeat 20] A.wav B.wav

use std::path::PathBuf;
use std::time::Instant;

use audio::analysis::{Analyzer, Listening};

fn main() -> anyhow::Result<()> {
    let mut args = std::env::args().skip(1);
    let (mut score, mut repeat, mut files) = (None, 20usize, Vec::new());
    while let Some(a) = args.next() {
        match a.as_str() {
            "--score" => score = args.next().map(PathBuf::from),
            "--repeat" => repeat = args.next().unwrap_or_default().parse()?,
            _ => files.push(PathBuf::from(a)),
        }
    }
    let score = guqin_core::score::load_score(&score.ok_or_else(|| anyhow::anyhow!("--score SCORE is required"))?)?;
    let cands = Listening::of_score(&score);
    let mut out = Vec::new();
    for f in &files {
        let samples = audio::source::load_wav(f)?;
        let mut best = f64::INFINITY;
        let mut detections = Vec::new();
        for _ in 0..repeat.max(1) {
            let t = Instant::now();
            detections = Analyzer::analyse(cands.clone(), &samples);
            best = best.min(t.elapsed().as_secs_f64());
        }
        let events: Vec<_> = detections
            .iter()
            .map(|d| serde_json::json!({ "t": d.onset_s(), "string": d.string.map(|s| s.number()), "f0": d.f0, "confidence": d.confidence }))
            .collect();
        out.push(serde_json::json!({ "file": f, "seconds": best, "audio_s": samples.len() as f64 / 48_000.0, "events": events }));
    }
    println!("{}", serde_json::to_string(&out)?);
    Ok(())
}
