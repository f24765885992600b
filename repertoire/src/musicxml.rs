//! MusicXML (partwise 3.0-4.x, `.xml`/`.musicxml`, and compressed `.mxl`) read as the written
//! events of a melody: pitch, length in quarter notes, harmonic mark, chord partner, and the
//! GuqinJZP tablature fields where the file has them.

use std::io::Read;
use std::path::Path;

use guqin_core::ornament::{ApproachKind, VibratoKind};
use guqin_core::score::Finger;
use roxmltree::{Document, Node};
use thiserror::Error;

/// Where a note is written: its measure (as the file numbers it) and beat (1-based, in the
/// measure's beat unit).
#[derive(Debug, Clone, PartialEq)]
pub struct Place {
    pub measure: String,
    pub beat: f64,
}

impl std::fmt::Display for Place {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "measure {}, beat {}", self.measure, trim(self.beat))
    }
}

/// An equal-tempered pitch in MIDI numbering (C4 = 60) as MusicXML spells it with sharps:
/// step, alter, octave.
pub(crate) fn spelling(midi: i64) -> (&'static str, i64, i64) {
    const STEPS: [(&str, i64); 12] = [
        ("C", 0),
        ("C", 1),
        ("D", 0),
        ("D", 1),
        ("E", 0),
        ("F", 0),
        ("F", 1),
        ("G", 0),
        ("G", 1),
        ("A", 0),
        ("A", 1),
        ("B", 0),
    ];
    let (step, alter) = STEPS[midi.rem_euclid(12) as usize];
    (step, alter, midi.div_euclid(12) - 1)
}

/// A number with at most three decimals and no trailing zeros.
pub(crate) fn trim(x: f64) -> String {
    let s = format!("{x:.3}");
    s.trim_end_matches('0').trim_end_matches('.').to_owned()
}

#[derive(Debug, Error, Clone, PartialEq)]
pub enum MusicXmlError {
    #[error("cannot read the file: {0}")]
    Io(String),
    #[error("not a MusicXML archive (.mxl): {0}")]
    Archive(String),
    #[error("not XML: {0}")]
    NotXml(String),
    #[error("not MusicXML: the document is <{0}>, not <score-partwise>")]
    NotMusicXml(String),
    #[error("a timewise MusicXML score (<score-timewise>): convert it to partwise")]
    Timewise,
    #[error("the score has no notes")]
    NoNotes,
    #[error("{place}: {what}")]
    BadNote { place: Place, what: String },
    #[error("{place}: a chord of three or more notes (the hand plucks at most two strings at once)")]
    ChordOfThree { place: Place },
}

/// The left hand's part of a GuqinJZP tablature field.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JzpMode {
    Open,
    Harmonic,
    Stopped,
}

/// What a GuqinJZP `<other-technical>` says of a note: the player's string, position, mode,
/// right-hand finger and the left hand's ornaments, where given.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Jzp {
    pub string: Option<u8>,
    /// hui.fen: `hui=7;fen=6` is 7.6.
    pub hui: Option<f64>,
    pub mode: Option<JzpMode>,
    pub finger: Option<Finger>,
    /// `special=绰|注`: the left hand slides into the note.
    pub approach: Option<ApproachKind>,
    /// `move_finger=吟|猱`: it sways about it.
    pub vibrato: Option<VibratoKind>,
    /// `move_finger=上|下|进|退|复`: a move after the pluck the score format has no form for
    /// yet as written (the note it reaches is written as a note of its own), as written.
    pub other_move: Option<char>,
}

impl Jzp {
    /// Parses `GuqinJZP@0.2;form=simple;hui_finger=散音;xian_finger=勾;xian=3` (or `@0.3`);
    /// `None` for any other text. Unknown keys are ignored, as the profile grows.
    pub fn parse(text: &str) -> Option<(Self, Option<String>)> {
        let rest = text.trim().strip_prefix("GuqinJZP@")?;
        let mut jzp = Jzp::default();
        let (mut hui, mut fen, mut eid) = (None, None, None);
        for field in rest.split(';').skip(1) {
            let Some((k, v)) = field.split_once('=') else { continue };
            let v = v.trim();
            match k.trim() {
                "xian" => jzp.string = v.parse().ok(),
                "hui" => hui = v.parse::<f64>().ok(),
                "fen" => fen = v.parse::<f64>().ok(),
                "eid" => eid = Some(v.to_owned()),
                "hui_finger" => {
                    jzp.mode = match v {
                        "散音" => Some(JzpMode::Open),
                        "泛音" => Some(JzpMode::Harmonic),
                        "按音" => Some(JzpMode::Stopped),
                        _ => None,
                    }
                }
                "special" => {
                    jzp.approach = match v {
                        "绰" => Some(ApproachKind::Chuo),
                        "注" => Some(ApproachKind::Zhu),
                        _ => None,
                    }
                }
                "move_finger" => match v {
                    "吟" => jzp.vibrato = Some(VibratoKind::Yin),
                    "猱" => jzp.vibrato = Some(VibratoKind::Nao),
                    _ => jzp.other_move = v.chars().next(),
                },
                "xian_finger" => {
                    jzp.finger = match v {
                        "挑" | "抹" => Some(Finger::Index),
                        "勾" | "剔" => Some(Finger::Middle),
                        "打" | "摘" => Some(Finger::Ring),
                        "托" | "擘" => Some(Finger::Thumb),
                        _ => None,
                    }
                }
                _ => {}
            }
        }
        jzp.hui = hui.map(|h| h + fen.unwrap_or(0.0) / 10.0);
        Some((jzp, eid))
    }
}

/// One written note of the melody.
#[derive(Debug, Clone, PartialEq)]
pub struct WrittenNote {
    /// Semitones, MIDI numbering (C4 = 60), as written (with any `<alter>`).
    pub midi: f64,
    /// Spelled as written, e.g. `Bb3`.
    pub spelled: String,
    /// `<staccato/>` (the Guqin Dataset's harmonic mark) on the note.
    pub staccato: bool,
    /// MusicXML's own `<harmonic/>`.
    pub harmonic: bool,
    pub jzp: Jzp,
    pub place: Place,
}

/// A sounding event: a note (and the chord's second note), held for `quarters` quarter notes
/// until the next event (ties joined, following rests added).
#[derive(Debug, Clone, PartialEq)]
pub struct WrittenEvent {
    pub note: WrittenNote,
    pub with: Option<WrittenNote>,
    pub quarters: f64,
}

/// What a MusicXML file says of its melody (the first part, its first staff and voice).
#[derive(Debug, Clone, PartialEq)]
pub struct Piece {
    pub title: Option<String>,
    /// Quarter notes a minute, from the first `<sound tempo>`.
    pub tempo: Option<f64>,
    pub events: Vec<WrittenEvent>,
}

/// Reads a `.xml`, `.musicxml` or `.mxl` file.
pub fn read(path: &Path) -> Result<Piece, MusicXmlError> {
    let bytes = std::fs::read(path).map_err(|e| MusicXmlError::Io(e.to_string()))?;
    let text = if bytes.starts_with(b"PK\x03\x04") { unpack_mxl(&bytes)? } else { decode(bytes)? };
    parse(&text)
}

fn decode(bytes: Vec<u8>) -> Result<String, MusicXmlError> {
    String::from_utf8(bytes).map_err(|e| MusicXmlError::NotXml(format!("not UTF-8 text ({e})")))
}

/// The root score of a compressed MusicXML archive: the one META-INF/container.xml names, or its
/// first `.xml`/`.musicxml` file outside META-INF.
fn unpack_mxl(bytes: &[u8]) -> Result<String, MusicXmlError> {
    let archive_error = |e: zip::result::ZipError| MusicXmlError::Archive(e.to_string());
    let mut zip = zip::ZipArchive::new(std::io::Cursor::new(bytes)).map_err(archive_error)?;
    let entry = |zip: &mut zip::ZipArchive<_>, name: &str| -> Result<String, MusicXmlError> {
        let mut f = zip.by_name(name).map_err(archive_error)?;
        let mut buf = Vec::new();
        f.read_to_end(&mut buf).map_err(|e| MusicXmlError::Archive(e.to_string()))?;
        decode(buf)
    };
    let root = match entry(&mut zip, "META-INF/container.xml") {
        Ok(container) => Document::parse(&container).ok().and_then(|d| {
            d.descendants().find(|n| n.has_tag_name("rootfile"))?.attribute("full-path").map(str::to_owned)
        }),
        Err(_) => None,
    };
    let root = root
        .or_else(|| {
            zip.file_names()
                .filter(|n| !n.starts_with("META-INF/") && (n.ends_with(".xml") || n.ends_with(".musicxml")))
                .min()
                .map(str::to_owned)
        })
        .ok_or_else(|| MusicXmlError::Archive("it holds no score".into()))?;
    entry(&mut zip, &root)
}

/// A staff-1 note before ties, rests and chords are joined into events.
struct Raw {
    note: Option<WrittenNote>,
    quarters: f64,
    chord: bool,
    tie_stop: bool,
    id: Option<String>,
}

/// Reads MusicXML text.
pub fn parse(text: &str) -> Result<Piece, MusicXmlError> {
    let doc = Document::parse(text).map_err(|e| MusicXmlError::NotXml(e.to_string()))?;
    let root = doc.root_element();
    match root.tag_name().name() {
        "score-partwise" => {}
        "score-timewise" => return Err(MusicXmlError::Timewise),
        other => return Err(MusicXmlError::NotMusicXml(other.to_owned())),
    }
    let title = root
        .descendants()
        .find(|n| n.has_tag_name("work-title") || n.has_tag_name("movement-title"))
        .and_then(|n| n.text())
        .map(|t| t.trim().to_owned())
        .filter(|t| !t.is_empty());
    let part = root.children().find(|n| n.has_tag_name("part")).ok_or(MusicXmlError::NoNotes)?;

    let (mut divisions, mut beat_type, mut tempo) = (1.0, 4.0, None);
    let mut raws: Vec<Raw> = Vec::new();
    let mut tablature: Vec<(Jzp, Option<String>)> = Vec::new();
    let mut voice: Option<String> = None;
    for measure in part.children().filter(|n| n.has_tag_name("measure")) {
        let number = measure.attribute("number").unwrap_or("?").to_owned();
        // Where in the measure the next note starts, and where the last one started (a chord's
        // note is written where the note it joins is).
        let (mut offset, mut onset) = (0.0, 0.0);
        for el in measure.descendants() {
            if el.has_tag_name("sound")
                && tempo.is_none()
                && let Some(t) = el.attribute("tempo").and_then(|t| t.parse::<f64>().ok()).filter(|t| *t > 0.0)
            {
                tempo = Some(t);
            }
        }
        for el in measure.children().filter(Node::is_element) {
            match el.tag_name().name() {
                "attributes" => {
                    if let Some(d) = child_number(el, "divisions").filter(|d| *d > 0.0) {
                        divisions = d;
                    }
                    if let Some(bt) =
                        el.children().find(|n| n.has_tag_name("time")).and_then(|t| child_number(t, "beat-type"))
                    {
                        beat_type = bt;
                    }
                }
                "note" => {
                    let chord = el.children().any(|n| n.has_tag_name("chord"));
                    let at = if chord { onset } else { offset };
                    let place = Place { measure: number.clone(), beat: 1.0 + at * beat_type / 4.0 };
                    let bad = |what: &str| MusicXmlError::BadNote { place: place.clone(), what: what.to_owned() };
                    if el.children().any(|n| n.has_tag_name("grace") || n.has_tag_name("cue")) {
                        continue;
                    }
                    let staff = child_text(el, "staff").unwrap_or("1").trim().to_owned();
                    let other_technical = el
                        .descendants()
                        .filter(|n| n.has_tag_name("other-technical"))
                        .find_map(|n| n.text().and_then(Jzp::parse));
                    if staff != "1" {
                        if let Some(t) = other_technical {
                            tablature.push(t);
                        }
                        continue;
                    }
                    let v = child_text(el, "voice").unwrap_or("1").trim().to_owned();
                    if voice.get_or_insert_with(|| v.clone()) != &v {
                        continue;
                    }
                    let quarters = match child_number(el, "duration") {
                        Some(d) if d >= 0.0 => d / divisions,
                        Some(_) => return Err(bad("a negative <duration>")),
                        None => return Err(bad("a note without <duration>")),
                    };
                    let note = if el.children().any(|n| n.has_tag_name("rest")) {
                        None
                    } else {
                        let pitch = el
                            .children()
                            .find(|n| n.has_tag_name("pitch"))
                            .ok_or_else(|| bad("a note with no <pitch>"))?;
                        let step = child_text(pitch, "step").map(str::trim).unwrap_or("");
                        let natural = match step {
                            "C" => 0.0,
                            "D" => 2.0,
                            "E" => 4.0,
                            "F" => 5.0,
                            "G" => 7.0,
                            "A" => 9.0,
                            "B" => 11.0,
                            _ => return Err(bad(&format!("a pitch step {step:?}"))),
                        };
                        let alter = child_number(pitch, "alter").unwrap_or(0.0);
                        let octave = child_number(pitch, "octave").ok_or_else(|| bad("a pitch with no <octave>"))?;
                        let accidental = match alter {
                            0.0 => String::new(),
                            -1.0 => "b".into(),
                            1.0 => "#".into(),
                            a => format!("{a:+}"),
                        };
                        let (jzp, _) = other_technical.unwrap_or_default();
                        Some(WrittenNote {
                            midi: natural + alter + 12.0 * (octave + 1.0),
                            spelled: format!("{step}{accidental}{octave}"),
                            staccato: el.descendants().any(|n| n.has_tag_name("staccato")),
                            harmonic: el.descendants().any(|n| n.has_tag_name("harmonic")),
                            jzp,
                            place: place.clone(),
                        })
                    };
                    let tie_stop = el
                        .children()
                        .filter(|n| n.has_tag_name("tie"))
                        .chain(el.descendants().filter(|n| n.has_tag_name("tied")))
                        .any(|n| n.attribute("type") == Some("stop"));
                    if !chord {
                        onset = offset;
                        offset += quarters;
                    }
                    raws.push(Raw { note, quarters, chord, tie_stop, id: el.attribute("id").map(str::to_owned) });
                }
                _ => {}
            }
        }
    }
    link_tablature(&mut raws, tablature);
    let events = join(raws)?;
    if events.is_empty() {
        return Err(MusicXmlError::NoNotes);
    }
    Ok(Piece { title, tempo, events })
}

/// GuqinJZP's second staff: each tablature note goes to the staff-1 note whose `id` is its `eid`,
/// or else to the next sounding staff-1 note in order.
fn link_tablature(raws: &mut [Raw], tablature: Vec<(Jzp, Option<String>)>) {
    let mut sounding = raws.iter_mut().filter(|r| r.note.is_some() && !r.tie_stop).collect::<Vec<_>>();
    let mut next = 0;
    for (jzp, eid) in tablature {
        let at = eid.and_then(|e| sounding.iter().position(|r| r.id.as_deref() == Some(e.as_str()))).unwrap_or(next);
        if let Some(note) = sounding.get_mut(at).and_then(|r| r.note.as_mut()) {
            note.jzp = jzp;
        }
        next = at + 1;
    }
}

/// Ties, rests and chords into sounding events.
fn join(raws: Vec<Raw>) -> Result<Vec<WrittenEvent>, MusicXmlError> {
    let mut events: Vec<WrittenEvent> = Vec::new();
    for raw in raws {
        match (raw.note, events.last_mut()) {
            // A rest lengthens the previous event; a leading rest is silence before the piece.
            (None, Some(last)) if !raw.chord => last.quarters += raw.quarters,
            (None, _) => {}
            (Some(note), Some(last)) if raw.chord => {
                if last.with.is_some() {
                    return Err(MusicXmlError::ChordOfThree { place: note.place });
                }
                if !(raw.tie_stop && last.note.midi == note.midi) {
                    last.with = Some(note);
                }
            }
            (Some(note), Some(last)) if raw.tie_stop && last.note.midi == note.midi => last.quarters += raw.quarters,
            (Some(note), _) => events.push(WrittenEvent { note, with: None, quarters: raw.quarters }),
        }
    }
    Ok(events)
}

fn child_text<'a>(node: Node<'a, '_>, name: &str) -> Option<&'a str> {
    node.children().find(|n| n.has_tag_name(name)).and_then(|n| n.text())
}

fn child_number(node: Node, name: &str) -> Option<f64> {
    child_text(node, name).and_then(|t| t.trim().parse().ok())
}
