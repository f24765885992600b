//! The guqin as a musical instrument: tuning, hui positions, the pitch of every articulation.

use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Number of strings on a guqin.
pub const STRING_COUNT: usize = 7;
/// Number of hui (position markers) along the player-side edge.
pub const HUI_COUNT: usize = 13;

/// Hui positions as (numerator, denominator) of the sounding length, measured from the yueshan.
const HUI_RATIOS: [(u32, u32); HUI_COUNT] =
    [(1, 8), (1, 6), (1, 5), (1, 4), (1, 3), (2, 5), (1, 2), (3, 5), (2, 3), (3, 4), (4, 5), (5, 6), (7, 8)];

/// A string number, 1 (lowest, farthest from the player) to 7 (highest, nearest).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(try_from = "u8", into = "u8")]
pub struct StringId(u8);

impl StringId {
    pub fn new(n: u8) -> Result<Self, InstrumentError> {
        if (1..=STRING_COUNT as u8).contains(&n) {
            Ok(Self(n))
        } else {
            Err(InstrumentError::StringOutOfRange(n.into()))
        }
    }
    /// The string number, 1..=7.
    pub fn number(self) -> u8 {
        self.0
    }
    /// Zero-based index, 0..7, for arrays indexed by string.
    pub fn index(self) -> usize {
        usize::from(self.0 - 1)
    }
    pub fn all() -> impl Iterator<Item = StringId> {
        (1..=STRING_COUNT as u8).map(StringId)
    }
}

impl TryFrom<u8> for StringId {
    type Error = InstrumentError;
    fn try_from(n: u8) -> Result<Self, Self::Error> {
        Self::new(n)
    }
}

impl From<StringId> for u8 {
    fn from(s: StringId) -> u8 {
        s.0
    }
}

impl std::fmt::Display for StringId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}", self.0)
    }
}

#[derive(Debug, Error, Clone, PartialEq)]
pub enum InstrumentError {
    #[error("string {0} does not exist (strings are 1..7)")]
    StringOutOfRange(i64),
    #[error("hui {0} is not between hui 1 and the longyin (1 <= hui < 14; 13.x runs past hui 13 towards it)")]
    HuiOutOfRange(f64),
    #[error("a harmonic needs a node position: hui {0} is not a whole hui")]
    FractionalHarmonic(f64),
    #[error("tuning needs 7 positive frequencies in Hz, got {0}")]
    BadTuning(String),
    #[error(
        "unknown tuning {0:?} (known: zheng-diao, manjiao, ruibin, mangong, qiliang, a name by the strings it \
         raises or lowers such as 紧五弦 or 慢一三六, or a list of 7 frequencies in Hz)"
    )]
    UnknownTuning(String),
}

/// The fraction of the sounding length, from the yueshan, at whole hui `k` (1..=13).
pub fn hui_fraction(k: u8) -> Result<f64, InstrumentError> {
    let (n, d) = hui_ratio(k)?;
    Ok(f64::from(n) / f64::from(d))
}

fn hui_ratio(k: u8) -> Result<(u32, u32), InstrumentError> {
    k.checked_sub(1)
        .and_then(|i| HUI_RATIOS.get(usize::from(i)).copied())
        .ok_or(InstrumentError::HuiOutOfRange(k.into()))
}

/// The partial a harmonic touched at whole hui `k` sounds (2 = octave at hui 7).
pub fn harmonic_partial(k: u8) -> Result<u32, InstrumentError> {
    Ok(hui_ratio(k)?.1)
}

/// Where positions end: the longyin, one "hui" past hui 13 in hui.fen notation (exclusive: a
/// finger there stops nothing).
pub const LONGYIN_HUI: f64 = 14.0;

/// A position along the string in hui.fen notation: 7.6 is 6/10 of the way from hui 7 to hui 8,
/// 13.5 half-way from hui 13 to the longyin.
#[derive(Debug, Clone, Copy, PartialEq, PartialOrd, Serialize, Deserialize)]
#[serde(try_from = "f64", into = "f64")]
pub struct HuiPosition(f64);

impl HuiPosition {
    pub fn new(x: f64) -> Result<Self, InstrumentError> {
        if x.is_finite() && (1.0..LONGYIN_HUI).contains(&x) {
            Ok(Self(x))
        } else {
            Err(InstrumentError::HuiOutOfRange(x))
        }
    }
    pub fn value(self) -> f64 {
        self.0
    }
    /// Whether this is a whole hui (a node position, where a harmonic can be touched).
    pub fn whole(self) -> Option<u8> {
        (self.0.fract() == 0.0).then_some(self.0 as u8)
    }
    /// Fraction of the sounding length from the yueshan, interpolating linearly between hui
    /// (and past hui 13 between it and the longyin, the whole length).
    pub fn fraction(self) -> f64 {
        let k = self.0.floor() as u8;
        let lo = hui_fraction(k).expect("range checked at construction");
        let hi = hui_fraction(k + 1).unwrap_or(1.0);
        lo + self.0.fract() * (hi - lo)
    }
}

impl TryFrom<f64> for HuiPosition {
    type Error = InstrumentError;
    fn try_from(x: f64) -> Result<Self, Self::Error> {
        Self::new(x)
    }
}

impl From<HuiPosition> for f64 {
    fn from(h: HuiPosition) -> f64 {
        h.0
    }
}

/// How a note is produced: the paper's m_i, with the hui it needs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "mode", rename_all = "lowercase")]
pub enum Articulation {
    /// m = 0: the open string.
    Open,
    /// m = 1: a light touch at a node while plucking; `hui` is a whole hui.
    Harmonic { hui: u8 },
    /// m = 2: the string pressed to the board at `hui` (hui.fen).
    Stopped { hui: HuiPosition },
}

impl Articulation {
    /// The paper's mode number m_i.
    pub fn mode_number(&self) -> u8 {
        match self {
            Articulation::Open => 0,
            Articulation::Harmonic { .. } => 1,
            Articulation::Stopped { .. } => 2,
        }
    }
    pub fn mode_name(&self) -> &'static str {
        match self {
            Articulation::Open => "open",
            Articulation::Harmonic { .. } => "harmonic",
            Articulation::Stopped { .. } => "stopped",
        }
    }
    /// Where the left hand acts, as a fraction of the sounding length; `None` for open strings.
    pub fn left_fraction(&self) -> Option<f64> {
        match *self {
            Articulation::Open => None,
            Articulation::Harmonic { hui } => hui_fraction(hui).ok(),
            Articulation::Stopped { hui } => Some(hui.fraction()),
        }
    }
}

/// Open-string fundamentals in Hz, strings 1..7.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Tuning(pub [f64; STRING_COUNT]);

impl Tuning {
    /// Zheng diao, C2 D2 F2 G2 A2 C3 D3 in 12-TET with A4 = 440 Hz.
    pub fn zheng_diao() -> Self {
        const SEMITONES_FROM_A4: [i32; STRING_COUNT] = [-33, -31, -28, -26, -24, -21, -19];
        Tuning(SEMITONES_FROM_A4.map(|n| 440.0 * 2f64.powf(f64::from(n) / 12.0)))
    }

    /// A tuning by name: a pinyin name (`zheng-diao`, `manjiao`, `ruibin`, `mangong`,
    /// `qiliang`), or the Chinese name by the strings raised (紧) or lowered (慢) a semitone from
    /// zheng diao, with or without 定弦/调 (正调, 慢三弦, 紧五弦定弦, 紧二五弦, 慢一三六).
    pub fn from_name(name: &str) -> Result<Self, InstrumentError> {
        let unknown = || InstrumentError::UnknownTuning(name.to_owned());
        let shifts: &[(i32, &[u8])] = match name.trim() {
            "zheng-diao" | "zhengdiao" => &[],
            "manjiao" | "manjiao-diao" => &[(-1, &[3])],
            "ruibin" | "ruibin-diao" => &[(1, &[5])],
            "mangong" | "mangong-diao" => &[(-1, &[1, 3, 6])],
            "qiliang" | "qiliang-diao" => &[(1, &[2, 5])],
            chinese => return Self::from_chinese_name(chinese).ok_or_else(unknown),
        };
        Ok(Self::zheng_diao_shifted(shifts))
    }

    /// Zheng diao with the listed strings raised (+1) or lowered (-1) a semitone.
    fn zheng_diao_shifted(shifts: &[(i32, &[u8])]) -> Self {
        let mut t = Self::zheng_diao();
        for (semitones, strings) in shifts {
            for s in *strings {
                t.0[usize::from(s - 1)] *= 2f64.powf(f64::from(*semitones) / 12.0);
            }
        }
        t
    }

    fn from_chinese_name(name: &str) -> Option<Self> {
        let core = name.trim_end_matches("定弦").trim_end_matches('调').trim_end_matches('弦');
        if core == "正" {
            return Some(Self::zheng_diao());
        }
        let mut shifts: Vec<(i32, Vec<u8>)> = Vec::new();
        for c in core.chars() {
            match (c, "一二三四五六七".chars().position(|n| n == c)) {
                ('紧', _) => shifts.push((1, Vec::new())),
                ('慢', _) => shifts.push((-1, Vec::new())),
                ('弦', _) => {}
                (_, Some(i)) => shifts.last_mut()?.1.push(i as u8 + 1),
                _ => return None,
            }
        }
        if shifts.is_empty() || shifts.iter().any(|(_, s)| s.is_empty()) {
            return None;
        }
        let borrowed: Vec<(i32, &[u8])> = shifts.iter().map(|(d, s)| (*d, s.as_slice())).collect();
        Some(Self::zheng_diao_shifted(&borrowed))
    }

    pub fn from_hz(hz: &[f64]) -> Result<Self, InstrumentError> {
        let arr: [f64; STRING_COUNT] =
            hz.try_into().map_err(|_| InstrumentError::BadTuning(format!("{} values", hz.len())))?;
        if let Some(bad) = arr.iter().find(|f| !(f.is_finite() && **f > 0.0)) {
            return Err(InstrumentError::BadTuning(format!("{bad} Hz")));
        }
        Ok(Tuning(arr))
    }

    pub fn open(&self, s: StringId) -> f64 {
        self.0[s.index()]
    }

    /// The fundamental that sounds when string `s` is played with articulation `a`.
    pub fn pitch(&self, s: StringId, a: Articulation) -> f64 {
        let f0 = self.open(s);
        match a {
            Articulation::Open => f0,
            Articulation::Harmonic { hui } => {
                f0 * f64::from(harmonic_partial(hui).expect("articulation hui validated"))
            }
            Articulation::Stopped { hui } => f0 / hui.fraction(),
        }
    }
}

impl Default for Tuning {
    fn default() -> Self {
        Self::zheng_diao()
    }
}

/// Distance between two frequencies in cents (positive when `f` is above `reference`).
pub fn cents(f: f64, reference: f64) -> f64 {
    1200.0 * (f / reference).log2()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zheng_diao_matches_design_table() {
        let t = Tuning::zheng_diao();
        let expected = [65.41, 73.42, 87.31, 98.00, 110.00, 130.81, 146.83];
        for (f, e) in t.0.iter().zip(expected) {
            assert!((f - e).abs() < 0.006, "{f} vs {e}");
        }
    }

    #[test]
    fn hui_fractions_and_partials() {
        let fr: Vec<f64> = (1..=13).map(|k| hui_fraction(k).unwrap()).collect();
        assert_eq!(fr[0], 0.125);
        assert_eq!(fr[6], 0.5);
        assert_eq!(fr[12], 0.875);
        assert!(fr.windows(2).all(|w| w[0] < w[1]), "hui increase away from the yueshan");
        let partials: Vec<u32> = (1..=13).map(|k| harmonic_partial(k).unwrap()).collect();
        assert_eq!(partials, vec![8, 6, 5, 4, 3, 5, 2, 5, 3, 4, 5, 6, 8]);
        assert!(hui_fraction(0).is_err() && hui_fraction(14).is_err());
    }

    #[test]
    fn pitch_of_each_articulation() {
        let t = Tuning::zheng_diao();
        let s7 = StringId::new(7).unwrap();
        assert_eq!(t.pitch(s7, Articulation::Open), t.open(s7));
        let h7 = t.pitch(s7, Articulation::Harmonic { hui: 7 });
        assert!((cents(h7, t.open(s7)) - 1200.0).abs() < 1e-9);
        let h5 = t.pitch(s7, Articulation::Harmonic { hui: 5 });
        assert!((h5 / t.open(s7) - 3.0).abs() < 1e-12);
        let stopped = t.pitch(s7, Articulation::Stopped { hui: HuiPosition::new(7.6).unwrap() });
        assert!((stopped - t.open(s7) / 0.56).abs() < 1e-9);
        // Stopped at a whole hui sounds the same as the open string over that fraction.
        let st9 = t.pitch(s7, Articulation::Stopped { hui: HuiPosition::new(9.0).unwrap() });
        assert!((st9 - t.open(s7) * 1.5).abs() < 1e-9);
    }

    #[test]
    fn hui_fen_interpolates_between_neighbours() {
        let h = HuiPosition::new(7.6).unwrap();
        assert!((h.fraction() - 0.56).abs() < 1e-12);
        assert_eq!(HuiPosition::new(13.0).unwrap().fraction(), 0.875);
        // Past hui 13 towards the longyin: the semitone above the open string is near 13.55.
        assert_eq!(HuiPosition::new(13.5).unwrap().fraction(), 0.9375);
        let semitone = HuiPosition::new(13.0 + (2f64.powf(-1.0 / 12.0) - 0.875) / 0.125).unwrap();
        let (s1, t) = (StringId::new(1).unwrap(), Tuning::zheng_diao());
        assert!((cents(t.pitch(s1, Articulation::Stopped { hui: semitone }), t.open(s1)) - 100.0).abs() < 1e-6);
        assert!(HuiPosition::new(LONGYIN_HUI).is_err() && HuiPosition::new(13.99).is_ok());
        assert_eq!(HuiPosition::new(7.0).unwrap().whole(), Some(7));
        assert_eq!(h.whole(), None);
        assert!(HuiPosition::new(0.9).is_err());
        assert!(HuiPosition::new(f64::NAN).is_err());
    }

    #[test]
    fn tunings_by_name_raise_or_lower_strings_of_zheng_diao() {
        let semitones = |t: Tuning| -> Vec<i64> {
            let z = Tuning::zheng_diao();
            t.0.iter().zip(z.0).map(|(f, z)| (cents(*f, z) / 100.0).round() as i64).collect()
        };
        let by = |name| semitones(Tuning::from_name(name).unwrap());
        assert_eq!(by("zheng-diao"), vec![0; 7]);
        assert_eq!(by("正调定弦"), vec![0; 7]);
        assert_eq!(by("manjiao"), vec![0, 0, -1, 0, 0, 0, 0]);
        assert_eq!(by("慢三弦定弦"), by("manjiao"));
        assert_eq!(by("ruibin"), vec![0, 0, 0, 0, 1, 0, 0]);
        assert_eq!(by("紧五弦"), by("ruibin"));
        assert_eq!(by("紧二五弦"), vec![0, 1, 0, 0, 1, 0, 0]);
        assert_eq!(by("qiliang"), by("紧二五弦"));
        assert_eq!(by("慢一三六"), vec![-1, 0, -1, 0, 0, -1, 0]);
        assert_eq!(by("mangong"), by("慢一三六定弦"));
        assert_eq!(by("慢三六弦"), vec![0, 0, -1, 0, 0, -1, 0]);
        // Manjiao's third string is E2 (82.41 Hz).
        assert!((Tuning::from_name("manjiao").unwrap().0[2] - 82.41).abs() < 0.01);
        for bad in ["huang-zhong", "紧", "慢八弦", "正调二", ""] {
            assert!(matches!(Tuning::from_name(bad), Err(InstrumentError::UnknownTuning(_))), "{bad}");
        }
    }

    #[test]
    fn explicit_tuning_is_checked() {
        assert!(Tuning::from_hz(&[65.0; 7]).is_ok());
        assert!(Tuning::from_hz(&[65.0; 6]).is_err());
        assert!(Tuning::from_hz(&[65.0, 0.0, 1.0, 1.0, 1.0, 1.0, 1.0]).is_err());
        assert!(Tuning::from_name("huang-zhong").is_err());
    }

    #[test]
    fn string_ids_are_range_checked() {
        assert!(StringId::new(0).is_err());
        assert!(StringId::new(8).is_err());
        assert_eq!(StringId::all().count(), 7);
        let json = serde_json::to_string(&StringId::new(3).unwrap()).unwrap();
        assert_eq!(json, "3");
        assert!(serde_json::from_str::<StringId>("9").is_err());
    }
}
