//! The analysis on recordings of performances with injected faults (a miss, a wrong string or
//! note, and a second string plucked 2-10 ms after the first), each scored against what the score
//! asked for. Two sources: the twin's reference render, and one the project did not synthesise,
//! real instrument samples (the FluidR3 General MIDI sound font's koto, rendered by fluidsynth
//! at exact pitches through pitch bend, with its reverb and chorus, and a noise floor).

use std::path::{Path, PathBuf};
use std::process::Command;

use audio::analysis::{Analyzer, Listening};
use audio::eval::{Heard, Reference, TrialMetrics, evaluate};
use guqin_core::instrument::{Articulation, HuiPosition, StringId, Tuning};
use guqin_core::rig::Rig;
use guqin_core::rng::SeededRng;
use guqin_core::score::{Event, Finger, Score};

const SOUND_FONT: &str = "/usr/share/sounds/sf2/FluidR3_GM.sf2";
/// General MIDI program 108, koto (0-based).
const KOTO: u8 = 107;
const IOI_S: f64 = 1.0;
/// The first note, s into the recording.
const FIRST_S: f64 = 0.5;

fn s(n: u8) -> StringId {
    StringId::new(n).unwrap()
}

fn harmonic(hui: u8) -> Articulation {
    Articulation::Harmonic { hui }
}

fn stopped(hui: f64) -> Articulation {
    Articulation::Stopped { hui: HuiPosition::new(hui).unwrap() }
}

/// One trial's faults (never at the first event, on which the evaluation aligns): the event not
/// played; the event played as another (string,
/// articulation); the event followed, `ms` later, by another string.
struct Faults {
    miss: usize,
    wrong: (usize, (StringId, Articulation)),
    double: (usize, (StringId, Articulation), f64),
}

/// A phrase of the score and three faulted trials of it.
struct Phrase {
    name: &'static str,
    events: Vec<(StringId, Articulation)>,
    faults: [Faults; 3],
}

fn phrases() -> Vec<Phrase> {
    let open = Articulation::Open;
    vec![
        Phrase {
            // String 4 stopped at hui 10 and string 6 open: one pitch, 2 cents apart.
            name: "pitch-alike strings",
            events: (0..6).map(|k| if k % 2 == 0 { (s(6), open) } else { (s(4), stopped(10.0)) }).collect(),
            faults: [
                Faults { miss: 1, wrong: (2, (s(4), open)), double: (4, (s(4), open), 2.0) },
                Faults { miss: 4, wrong: (3, (s(4), open)), double: (5, (s(5), open), 6.0) },
                Faults { miss: 5, wrong: (1, (s(4), open)), double: (2, (s(4), open), 10.0) },
            ],
        },
        Phrase {
            // Harmonics whose neighbour sounds open instead.
            name: "harmonics and their open neighbours",
            events: vec![
                (s(3), harmonic(7)),
                (s(4), harmonic(7)),
                (s(5), harmonic(5)),
                (s(4), harmonic(4)),
                (s(3), harmonic(7)),
                (s(5), harmonic(7)),
            ],
            faults: [
                Faults { miss: 1, wrong: (2, (s(4), open)), double: (4, (s(4), open), 2.0) },
                Faults { miss: 3, wrong: (5, (s(4), open)), double: (1, (s(5), open), 6.0) },
                Faults { miss: 2, wrong: (1, (s(3), open)), double: (5, (s(4), open), 10.0) },
            ],
        },
        Phrase {
            // Neighbouring open strings, one plucked just after another.
            name: "open strings",
            events: [1, 2, 3, 4, 5, 6, 7, 6, 5].map(|n| (s(n), open)).to_vec(),
            faults: [
                Faults { miss: 2, wrong: (4, (s(4), open)), double: (6, (s(6), open), 2.0) },
                Faults { miss: 7, wrong: (1, (s(3), open)), double: (3, (s(5), open), 6.0) },
                Faults { miss: 5, wrong: (8, (s(6), open)), double: (2, (s(2), open), 10.0) },
            ],
        },
        Phrase {
            // Near the yueshan: harmonics at hui 1-5 and stopped notes, the open string instead.
            name: "string 4 near the yueshan",
            events: vec![
                (s(4), harmonic(1)),
                (s(4), harmonic(2)),
                (s(4), harmonic(3)),
                (s(4), harmonic(4)),
                (s(4), harmonic(5)),
                (s(4), stopped(3.0)),
                (s(4), stopped(5.0)),
            ],
            faults: [
                Faults { miss: 1, wrong: (3, (s(4), open)), double: (5, (s(5), open), 2.0) },
                Faults { miss: 4, wrong: (2, (s(4), open)), double: (6, (s(3), open), 6.0) },
                Faults { miss: 6, wrong: (5, (s(4), open)), double: (1, (s(5), open), 10.0) },
            ],
        },
    ]
}

/// A variable-length quantity of a MIDI file.
fn vlq(mut v: u32, out: &mut Vec<u8>) {
    let mut bytes = vec![(v & 0x7f) as u8];
    v >>= 7;
    while v > 0 {
        bytes.push((v & 0x7f) as u8 | 0x80);
        v >>= 7;
    }
    out.extend(bytes.iter().rev());
}

/// A one-track MIDI file (1 ms ticks) of `notes` (onset s, pitch Hz, duration s), each on a
/// channel of its own in turn, bent to its exact pitch (the default bend range, +-2 semitones).
fn midi(notes: &[(f64, f64, f64)]) -> Vec<u8> {
    let channels: Vec<u8> = (0..16).filter(|c| *c != 9).collect();
    let mut events: Vec<(u32, Vec<u8>)> = vec![(0, vec![0xff, 0x51, 0x03, 0x0f, 0x42, 0x40])];
    events.extend(channels.iter().map(|c| (0, vec![0xc0 | c, KOTO])));
    for (i, &(t, f0, dur)) in notes.iter().enumerate() {
        let c = channels[i % channels.len()];
        let key = 69.0 + 12.0 * (f0 / 440.0).log2();
        let n = key.round();
        let bend = (8192.0 + (key - n) / 2.0 * 8192.0).round().clamp(0.0, 16383.0) as u16;
        let tick = (t * 1e3).round() as u32;
        events.push((tick, vec![0xe0 | c, (bend & 0x7f) as u8, (bend >> 7) as u8]));
        events.push((tick, vec![0x90 | c, n as u8, 100]));
        events.push((((t + dur) * 1e3).round() as u32, vec![0x80 | c, n as u8, 0]));
    }
    events.sort_by_key(|e| e.0);
    let mut track = Vec::new();
    let mut at = 0;
    for (tick, bytes) in events {
        vlq(tick - at, &mut track);
        track.extend(bytes);
        at = tick;
    }
    track.extend([0x00, 0xff, 0x2f, 0x00]);
    let mut file = b"MThd".to_vec();
    file.extend([0, 0, 0, 6, 0, 0, 0, 1, 0x03, 0xe8]);
    file.extend(b"MTrk");
    file.extend((track.len() as u32).to_be_bytes());
    file.extend(track);
    file
}

/// A scratch folder of this test (`system_tests::tempdir`), removed when dropped.
struct Scratch(PathBuf);

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// A performance: what was played, (onset s, string, articulation), in time order.
type Played = Vec<(f64, StringId, Articulation)>;

#[derive(Debug, Clone, Copy)]
enum Source {
    Twin,
    Koto,
}

/// The twin's reference render of the performance (its first note at `FIRST_S`), with its
/// noise floor at -60 dBFS, and each brushed string rendered on its own (a brushed string is
/// no event of the performance: the left hand does not leave its note for it) at its time.
fn twin(tuning: &Tuning, played: &Played, brushed: &Played, seed: u64) -> Vec<f32> {
    let rig = Rig::default_rig().unwrap();
    let render = |notes: &[(f64, StringId, Articulation)], seed: u64| {
        let events = notes
            .iter()
            .enumerate()
            .map(|(i, &(t, string, articulation))| {
                let ioi = notes.get(i + 1).map_or(IOI_S, |next| next.0 - t);
                Event {
                    index: i + 1,
                    string,
                    ioi,
                    finger: Finger::Index,
                    articulation,
                    with: None,
                    ornaments: Default::default(),
                }
            })
            .collect();
        let score = Score { title: "performed".into(), tuning: *tuning, kappa: 1.0, events };
        sim::render::ideal(&score, &rig, tuning.0, -60.0, seed).samples
    };
    let mut audio = render(played, seed);
    for (k, note) in brushed.iter().enumerate() {
        // Its render starts `FIRST_S` before its note, as the performance's does.
        let at = ((note.0 - played[0].0) * 48_000.0).round() as usize;
        for (i, x) in render(&[*note], seed + 1 + k as u64).iter().enumerate() {
            if let Some(y) = audio.get_mut(at + i) {
                *y += x;
            }
        }
    }
    audio.iter().map(|x| *x as f32).collect()
}

/// The performance played on koto samples by fluidsynth at 48 kHz, with a noise floor at
/// -60 dBFS.
fn koto(dir: &Path, name: &str, tuning: &Tuning, played: &Played, seed: u64) -> Vec<f32> {
    let notes: Vec<(f64, f64, f64)> = played.iter().map(|&(t, s, a)| (t, tuning.pitch(s, a), 1.5)).collect();
    let (mid, wav) = (dir.join(format!("{name}.mid")), dir.join(format!("{name}.wav")));
    std::fs::write(&mid, midi(&notes)).unwrap();
    let out = Command::new("fluidsynth")
        .args(["-n", "-i", "-q", "-r", "48000", "-g", "0.5", "-T", "wav", "-O", "s16", "-F"])
        .arg(&wav)
        .arg(SOUND_FONT)
        .arg(&mid)
        .output()
        .expect("fluidsynth (make test installs it)");
    assert!(out.status.success(), "fluidsynth: {}", String::from_utf8_lossy(&out.stderr));
    let mut rng = SeededRng::new(seed);
    let noise = 10f64.powf(-60.0 / 20.0) * 3f64.sqrt();
    guqin_core::wav::read_mono(&wav).unwrap().samples.iter().map(|x| x + (rng.symmetric(noise)) as f32).collect()
}

/// Plays the phrase (with `faults`, if any) from `source`, listens to it as the score has it,
/// and scores it.
fn trial(
    dir: &Path,
    source: Source,
    tuning: &Tuning,
    phrase: &Phrase,
    faults: Option<&Faults>,
    seed: u64,
) -> TrialMetrics {
    let onsets: Vec<f64> = (0..phrase.events.len()).map(|i| FIRST_S + i as f64 * IOI_S).collect();
    let (mut played, mut brushed): (Played, Played) = (Vec::new(), Vec::new());
    for (i, (&(string, articulation), &t)) in phrase.events.iter().zip(&onsets).enumerate() {
        let mut note = (t, string, articulation);
        if let Some(f) = faults {
            if f.miss == i {
                continue;
            }
            if f.wrong.0 == i {
                note = (t, f.wrong.1.0, f.wrong.1.1);
            }
            if f.double.0 == i {
                let (s, a) = f.double.1;
                brushed.push((t + f.double.2 / 1e3, s, a));
            }
        }
        played.push(note);
    }
    let audio = match source {
        Source::Twin => twin(tuning, &played, &brushed, seed),
        Source::Koto => {
            played.extend(brushed);
            played.sort_by(|a, b| a.0.total_cmp(&b.0));
            koto(dir, &format!("{}-{seed}", phrase.name.replace(' ', "-")), tuning, &played, seed)
        }
    };
    let score = phrase.events.iter().zip(&onsets).map(|(&(s, a), &t)| (s, a, t));
    let heard: Vec<Heard> = Analyzer::analyse(Listening::of(tuning, score), &audio)
        .iter()
        .map(|d| Heard { t: d.onset_s(), string: d.string, f0: d.f0, slide: d.slide })
        .collect();
    let refs: Vec<Reference> = phrase
        .events
        .iter()
        .zip(&onsets)
        .map(|(&(string, a), &t)| Reference { t, string, f0: tuning.pitch(string, a), slide: false })
        .collect();
    evaluate(1, &refs, &heard)
}

/// Every phrase clean and in its three faulted trials from `source`: the trials whose
/// (C, M, W, E) is not what was played.
fn misjudged(source: Source) -> Vec<String> {
    let tuning = Tuning::zheng_diao();
    let dir = Scratch(system_tests::tempdir(&format!("{source:?}-recordings")));
    let mut failures = Vec::new();
    let mut trials = 0;
    for (p, phrase) in phrases().iter().enumerate() {
        let n = phrase.events.len();
        let clean = std::iter::once((None, (n, 0, 0, 0)));
        let faulted = phrase.faults.iter().map(|f| (Some(f), (n - 2, 1, 1, 1)));
        for (k, (faults, expected)) in clean.chain(faulted).enumerate() {
            let m = trial(&dir.0, source, &tuning, phrase, faults, (10 * p + k) as u64);
            let got = (m.correct, m.unmatched, m.wrong, m.extra);
            eprintln!("{source:?}: {} trial {k}: (C, M, W, E) {got:?}, played {expected:?}", phrase.name);
            trials += 1;
            if got != expected {
                failures.push(format!("{} trial {k}: {got:?} for {expected:?}: {:?}", phrase.name, m.per_event));
            }
        }
    }
    eprintln!("{source:?}: {} of {trials} trials exact", trials - failures.len());
    failures
}

#[test]
fn real_instrument_samples_with_misses_wrong_strings_and_double_plucks_are_scored_exactly() {
    let failures = misjudged(Source::Koto);
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn the_twin_with_misses_wrong_strings_and_double_plucks_is_scored_exactly() {
    let failures = misjudged(Source::Twin);
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}
