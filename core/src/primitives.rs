//! The primitive library: what calibration measured on one rig, per (finger, string): the
//! offset of the right hand's pluck in the string frame, and the left hand's contact height and
//! harmonic hold. One TOML file, with the rig, the date and, on the twin, the seed.

use std::path::Path;

use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::instrument::StringId;
use crate::protocol::Side;
use crate::score::Finger;

#[derive(Debug, Error)]
pub enum LibraryError {
    #[error("cannot read primitive library {path}: {source}")]
    Io { path: String, source: std::io::Error },
    #[error("primitive library {path}: {message}")]
    Parse { path: String, message: String },
    #[error("primitive library {path} was calibrated on rig {found:?}, not {want:?}")]
    OtherRig { path: String, found: String, want: String },
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct PrimitiveLibrary {
    /// The rig it was calibrated on.
    pub rig: String,
    /// When, RFC 3339 (UTC).
    pub date: String,
    /// The twin's seed, when calibrated on the twin.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seed: Option<u64>,
    #[serde(default)]
    pub pluck: Vec<PluckCalibration>,
    #[serde(default)]
    pub contact: Vec<ContactCalibration>,
    /// Each arm's command-to-motion delay as the calibration's trials measured it: what the
    /// schedule compensates in place of the rig file's `timing.actuator_latency_s`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub delay: Option<MeasuredDelay>,
}

/// Each arm's command-to-motion delay, s: the median over a calibration's trials of what its
/// executor measured (none where the arm moved too little to tell).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct MeasuredDelay {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub left_s: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub right_s: Option<f64>,
}

impl MeasuredDelay {
    /// The median of each arm's measurements (left, right), s; None when neither arm has one.
    pub fn median_of(measured: &[[Option<f64>; 2]]) -> Option<MeasuredDelay> {
        let side = |k: usize| {
            let mut v: Vec<f64> = measured.iter().filter_map(|m| m[k]).collect();
            v.sort_by(f64::total_cmp);
            (!v.is_empty()).then(|| v[v.len() / 2])
        };
        let d = MeasuredDelay { left_s: side(0), right_s: side(1) };
        (d.left_s.is_some() || d.right_s.is_some()).then_some(d)
    }
}

/// The right hand's pluck of one string with one finger.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PluckCalibration {
    pub finger: Finger,
    pub string: StringId,
    /// Added to every waypoint of the pluck primitive, (dx, dy, dz) in the string frame, metres.
    pub offset: [f64; 3],
    /// The acoustic loss L_A at the accepted offset and the trial plucks it took.
    pub loss: f64,
    pub trials: usize,
}

/// The left hand's contact on one string with one finger.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ContactCalibration {
    pub finger: Finger,
    pub string: StringId,
    /// Added to the touch and press depth along the string frame's n, metres.
    pub height: f64,
    /// Added to the touch and press across the string, along the string frame's r, metres: where
    /// the tactile sensor found the string when the fingertip missed it beside its line.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub across: f64,
    /// The shortest hold after the pluck that leaves the harmonic, s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hold_s: Option<f64>,
}

fn is_zero(x: &f64) -> bool {
    *x == 0.0
}

impl PrimitiveLibrary {
    /// The library at `path`, checked against the rig it is used on.
    pub fn load(path: &Path, rig: &str) -> Result<Self, LibraryError> {
        let shown = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| LibraryError::Io { path: shown.clone(), source })?;
        let lib: PrimitiveLibrary =
            toml::from_str(&text).map_err(|e| LibraryError::Parse { path: shown.clone(), message: e.to_string() })?;
        if lib.rig != rig {
            return Err(LibraryError::OtherRig { path: shown, found: lib.rig, want: rig.to_owned() });
        }
        Ok(lib)
    }

    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("a library serialises")
    }

    /// The pluck offset for (finger, string), zero where nothing was calibrated.
    pub fn pluck_offset(&self, finger: Finger, string: StringId) -> [f64; 3] {
        self.pluck.iter().find(|p| p.finger == finger && p.string == string).map_or([0.0; 3], |p| p.offset)
    }

    /// The arm's measured command-to-motion delay, s, where the library has one.
    pub fn delay_s(&self, side: Side) -> Option<f64> {
        self.delay.and_then(|d| if side == Side::Left { d.left_s } else { d.right_s })
    }

    pub fn contact(&self, finger: Finger, string: StringId) -> Option<&ContactCalibration> {
        self.contact.iter().find(|c| c.finger == finger && c.string == string)
    }

    /// Sets the pluck calibration of its (finger, string), replacing an earlier one.
    pub fn set_pluck(&mut self, p: PluckCalibration) {
        self.pluck.retain(|q| (q.finger, q.string) != (p.finger, p.string));
        self.pluck.push(p);
    }

    /// Sets the contact calibration of its (finger, string), replacing an earlier one.
    pub fn set_contact(&mut self, c: ContactCalibration) {
        self.contact.retain(|d| (d.finger, d.string) != (c.finger, c.string));
        self.contact.push(c);
    }

    /// This library with `newer`'s entries over its own (per (finger, string)), dated as
    /// `newer`.
    pub fn merged(mut self, newer: &PrimitiveLibrary) -> PrimitiveLibrary {
        for p in &newer.pluck {
            self.set_pluck(p.clone());
        }
        for c in &newer.contact {
            self.set_contact(c.clone());
        }
        let delay = newer.delay.or(self.delay);
        PrimitiveLibrary { rig: newer.rig.clone(), date: newer.date.clone(), seed: newer.seed, delay, ..self }
    }
}

/// Which calibration a run plays with.
#[derive(Debug, Clone, PartialEq)]
pub enum Calibration {
    /// The rig's nominal primitives: nothing calibrated.
    Nominal,
    /// A library given by path (`--primitives`).
    Given(std::path::PathBuf),
    /// The current calibration of the rig (or of the twin of a seed), from the store.
    Current(std::path::PathBuf),
}

impl Calibration {
    /// The library file played with; None for the nominal primitives.
    pub fn library(&self) -> Option<&Path> {
        match self {
            Calibration::Nominal => None,
            Calibration::Given(p) | Calibration::Current(p) => Some(p),
        }
    }
}

/// Where each rig's current calibration is kept, one library per rig, and on the twin one per
/// seed (the twin of each seed has its own registration errors, as each real rig has its own):
/// `DIR/<rig>.toml`, `DIR/<rig>-twin-seed-<seed>.toml`. `guqin calibrate` merges what it
/// measured into it; `guqin perform` and the experiments play with it.
#[derive(Debug, Clone, PartialEq)]
pub struct Store {
    pub dir: std::path::PathBuf,
}

/// Which twin a calibration is of: its seed and its realism profile (`ideal`, `lab`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TwinOf {
    pub seed: u64,
    pub profile: &'static str,
}

impl std::fmt::Display for TwinOf {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.profile {
            "ideal" => write!(f, "the twin of seed {}", self.seed),
            p => write!(f, "the {p} twin of seed {}", self.seed),
        }
    }
}

/// The variable that moves the store (tests, several users of one host).
pub const STATE_DIR_VAR: &str = "GUQIN_STATE_DIR";

impl Store {
    /// `$GUQIN_STATE_DIR/calibration`, else `$XDG_STATE_HOME/guqin/calibration`, else
    /// `~/.local/state/guqin/calibration`.
    pub fn default_location() -> Store {
        let var = |v: &str| std::env::var_os(v).filter(|s| !s.is_empty()).map(std::path::PathBuf::from);
        let state = var(STATE_DIR_VAR)
            .or_else(|| var("XDG_STATE_HOME").map(|d| d.join("guqin")))
            .or_else(|| var("HOME").map(|h| h.join(".local/state/guqin")))
            .unwrap_or_else(|| std::path::PathBuf::from(".guqin-state"));
        Store { dir: state.join("calibration") }
    }

    /// The file of `rig`'s current calibration; on `twin`, of that twin.
    pub fn path(&self, rig: &str, twin: Option<TwinOf>) -> std::path::PathBuf {
        match twin {
            Some(TwinOf { seed, profile: "ideal" }) => self.dir.join(format!("{rig}-twin-seed-{seed}.toml")),
            Some(TwinOf { seed, profile }) => self.dir.join(format!("{rig}-twin-{profile}-seed-{seed}.toml")),
            None => self.dir.join(format!("{rig}.toml")),
        }
    }

    /// The current calibration, if there is one.
    pub fn current(
        &self,
        rig: &str,
        twin: Option<TwinOf>,
    ) -> Result<Option<(std::path::PathBuf, PrimitiveLibrary)>, LibraryError> {
        let path = self.path(rig, twin);
        if !path.exists() {
            return Ok(None);
        }
        PrimitiveLibrary::load(&path, rig).map(|lib| Some((path, lib)))
    }

    /// Merges `library` into the current calibration of its rig (and seed, on the twin) and
    /// writes it; the file written.
    pub fn store(&self, library: &PrimitiveLibrary, twin: Option<TwinOf>) -> Result<std::path::PathBuf, LibraryError> {
        let merged = match self.current(&library.rig, twin)? {
            Some((_, current)) => current.merged(library),
            None => library.clone(),
        };
        let path = self.path(&library.rig, twin);
        let shown = path.display().to_string();
        std::fs::create_dir_all(&self.dir)
            .and_then(|()| std::fs::write(&path, merged.to_toml()))
            .map_err(|source| LibraryError::Io { path: shown, source })?;
        Ok(path)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_library_round_trips_and_is_refused_on_another_rig() {
        let s3 = StringId::new(3).unwrap();
        let lib = PrimitiveLibrary {
            rig: "default".into(),
            date: "2026-12-13T23:00:00Z".into(),
            seed: Some(4),
            pluck: vec![PluckCalibration {
                finger: Finger::Index,
                string: s3,
                offset: [0.0, 0.001, -0.001],
                loss: 0.2,
                trials: 5,
            }],
            contact: vec![ContactCalibration {
                finger: Finger::Index,
                string: s3,
                height: -0.0005,
                across: 0.002,
                hold_s: Some(0.08),
            }],
            delay: MeasuredDelay::median_of(&[[Some(0.029), Some(0.028)], [Some(0.030), None], [Some(0.031), None]]),
        };
        assert_eq!(lib.delay_s(Side::Left), Some(0.030));
        assert_eq!(lib.delay_s(Side::Right), Some(0.028));
        let dir = std::env::temp_dir().join(format!("guqin-lib-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("primitives.toml");
        std::fs::write(&path, lib.to_toml()).unwrap();
        let back = PrimitiveLibrary::load(&path, "default").unwrap();
        assert_eq!(back, lib);
        assert_eq!(back.pluck_offset(Finger::Index, s3), [0.0, 0.001, -0.001]);
        assert_eq!(back.pluck_offset(Finger::Middle, s3), [0.0; 3]);
        let mut again = back.clone();
        again.set_pluck(PluckCalibration { finger: Finger::Index, string: s3, offset: [0.0; 3], loss: 0.1, trials: 2 });
        again.set_pluck(PluckCalibration {
            finger: Finger::Middle,
            string: s3,
            offset: [0.0, 0.0, 0.002],
            loss: 0.1,
            trials: 2,
        });
        again.set_contact(ContactCalibration {
            finger: Finger::Index,
            string: s3,
            height: 0.0,
            across: 0.0,
            hold_s: None,
        });
        assert_eq!((again.pluck.len(), again.contact.len()), (2, 1));
        assert_eq!(again.pluck_offset(Finger::Index, s3), [0.0; 3], "replaced");
        assert_eq!(again.contact(Finger::Index, s3).map(|c| c.height), Some(0.0));
        assert!(matches!(PrimitiveLibrary::load(&path, "lab-2"), Err(LibraryError::OtherRig { .. })));
        std::fs::write(&path, "rig = \"default\"\ndate = 3\n").unwrap();
        assert!(matches!(PrimitiveLibrary::load(&path, "default"), Err(LibraryError::Parse { .. })));
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn a_calibration_is_stored_per_rig_and_twin_seed_and_merged_with_what_was_there() {
        let store = Store { dir: std::env::temp_dir().join(format!("guqin-store-{}", std::process::id())) };
        let (s3, s4) = (StringId::new(3).unwrap(), StringId::new(4).unwrap());
        let pluck = |string, dz| PluckCalibration {
            finger: Finger::Index,
            string,
            offset: [0.0, 0.0, dz],
            loss: 0.1,
            trials: 3,
        };
        let lib = |date: &str, pluck: Vec<PluckCalibration>| PrimitiveLibrary {
            rig: "default".into(),
            date: date.into(),
            seed: Some(2),
            pluck,
            contact: Vec::new(),
            delay: (date == "first").then_some(MeasuredDelay { left_s: Some(0.03), right_s: None }),
        };
        let twin = |seed, profile| Some(TwinOf { seed, profile });
        assert!(store.current("default", twin(2, "ideal")).unwrap().is_none(), "nothing yet");
        store.store(&lib("first", vec![pluck(s3, 0.001), pluck(s4, 0.002)]), twin(2, "ideal")).unwrap();
        let path = store.store(&lib("second", vec![pluck(s3, -0.001)]), twin(2, "ideal")).unwrap();
        let (found, current) = store.current("default", twin(2, "ideal")).unwrap().unwrap();
        assert_eq!(found, path);
        assert_eq!(current.date, "second");
        assert_eq!(current.pluck_offset(Finger::Index, s3), [0.0, 0.0, -0.001], "the newer one");
        assert_eq!(current.pluck_offset(Finger::Index, s4), [0.0, 0.0, 0.002], "kept");
        assert_eq!(current.delay_s(Side::Left), Some(0.03), "the delay measured before, kept");
        assert!(store.current("default", twin(3, "ideal")).unwrap().is_none(), "another seed's twin");
        assert!(store.current("default", twin(2, "lab")).unwrap().is_none(), "the same seed on another profile");
        assert!(store.current("default", None).unwrap().is_none(), "the real rig");
        std::fs::remove_dir_all(&store.dir).ok();
    }
}
