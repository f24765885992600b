//! The pure half of calibration by listening (paper section III-D, eq. 12-13): the acoustic
//! loss of a trial pluck against the reference tone, the coordinate search over the pluck
//! offset, a calibration's budget, and the resting tactile reading of a touch. The trials
//! themselves are played by the orchestrator's calibrator.

use guqin_core::instrument::StringId;
use guqin_core::protocol::AcousticEvent;
use serde::Serialize;

/// L_A's weights: a wrong or missing string costs 1; pitch per 50 cents and loudness per 10 dB
/// cost 1, each capped at 1.
const W_S: f64 = 1.0;
const CENTS_PER_UNIT: f64 = 50.0;
const DB_PER_UNIT: f64 = 10.0;
/// An onset this much later (or earlier) than the reference's, s, costs 1 (capped at 1): a pluck
/// the string drags on sounds late, and within a phrase a late note is a wrong note in time.
const LATE_PER_UNIT_S: f64 = 0.1;
/// Each further detection (two strings sounding, E) costs this.
const W_EXTRA: f64 = 1.0;
/// The loss of a pluck nobody heard: every term in full.
const SILENT: f64 = W_S + 3.0;
/// One offset step, metres.
pub const STEP_M: f64 = 0.001;
/// A search's neighbours in (dy, dz) steps, in the order tried: deeper, shallower, then across.
const NEIGHBOURS: [[i32; 2]; 4] = [[0, -1], [0, 1], [1, 0], [-1, 0]];
/// A step is kept only when it lowers L_A by more than this (0.3 dB, or 1.5 cents): the same
/// pluck measures up to 0.25 dB apart from one trial to the next, and a search that follows
/// that noise wanders off sideways (the onset moves 5 ms per mm across) or deeper.
const MIN_GAIN: f64 = 0.03;
/// A pluck heard this much later than the reference's (beyond the listener's own lateness) was
/// dragged, s: more than a stroke's spread of release (a few ms) and than the onset's move per
/// millimetre across (5 ms).
const DRAGGED_S: f64 = 0.02;
/// How many steps across a dragged pluck's search looks, either way.
const DRAG_REACH: i32 = 3;

/// What a pluck should sound like: the reference template's pitch and loudness, and how long
/// after the ideal pluck's instant the listener places its onset (the listener's own lateness,
/// which a trial pluck's is measured beyond).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Tone {
    pub f0_hz: f64,
    pub loudness_dbfs: f64,
    pub heard_after_s: f64,
}

/// How late the first of `heard` sounded for a pluck due at `onset_s` (the same clock), beyond
/// the listener's own lateness on the reference, s.
pub fn lateness(reference: Tone, onset_s: f64, heard: &[AcousticEvent]) -> Option<f64> {
    heard.first().map(|h| h.t_on_ns.0 as f64 * 1e-9 - onset_s - reference.heard_after_s)
}

/// The acoustic loss of one trial pluck of `string` due at `onset_s` (paper eq. 12, and its
/// timing): what was heard against the reference tone. Nothing heard costs every term in full.
pub fn loss(string: StringId, reference: Tone, onset_s: f64, heard: &[AcousticEvent]) -> f64 {
    let Some(first) = heard.first() else { return SILENT };
    let cents = 1200.0 * (first.f0_hz / reference.f0_hz).log2();
    let label = if first.string == Some(string) { 0.0 } else { W_S };
    let late = lateness(reference, onset_s, heard).unwrap_or(0.0);
    label
        + (cents.abs() / CENTS_PER_UNIT).min(1.0)
        + ((first.loudness_dbfs - reference.loudness_dbfs).abs() / DB_PER_UNIT).min(1.0)
        + (late.abs() / LATE_PER_UNIT_S).min(1.0)
        + W_EXTRA * (heard.len() - 1) as f64
}

/// The coordinate search over (dy, dz) in whole steps: from the current best, the neighbours in
/// turn, depth first (deeper, then shallower: depth decides whether and how loud a string
/// sounds), then across, but across only while the best does not sound the right string alone
/// (L_A of 1 or more) or sounds it late (more than `DRAGGED_S`: the string is carried to the
/// stroke's end and let go only when the finger lifts, which no depth cures but a stroke that
/// ends further past the string does); a neighbour that lowers the loss becomes the best and the
/// search goes on from it. Silence is a plateau no step lowers, so from a silent best a silent
/// step deeper is kept too: a finger that passes over its string has to go down until it
/// catches it.
#[derive(Debug, Clone)]
pub struct Search {
    start: [i32; 2],
    tried: Vec<([i32; 2], f64)>,
    best: Option<([i32; 2], f64)>,
    /// Whether the best was heard dragged.
    dragged: bool,
    threshold: f64,
    budget: usize,
}

impl Search {
    /// A search from `start` (in steps).
    pub fn new(start: [i32; 2], threshold: f64, budget: usize) -> Self {
        Search { start, tried: Vec::new(), best: None, dragged: false, threshold, budget }
    }

    /// The next offset to try, in steps, or None when done.
    pub fn next(&self) -> Option<[i32; 2]> {
        if self.tried.len() >= self.budget {
            return None;
        }
        let Some((at, l)) = self.best else { return Some(self.start) };
        if l <= self.threshold {
            return None;
        }
        // Across only while the right string does not sound alone, or sounds dragged: loudness
        // is depth's to set, and a step across moves the onset by 5 ms per mm.
        // Dragged, the loss does not change until the stroke ends clear of the string's carry:
        // up to `DRAG_REACH` steps either way, the way the stroke goes first.
        let far = (2..=DRAG_REACH).map(|k| [k, 0]).chain((2..=DRAG_REACH).map(|k| [-k, 0]));
        let steps: Vec<[i32; 2]> = match (l >= W_S, self.dragged) {
            (_, true) => NEIGHBOURS.into_iter().chain(far).collect(),
            (true, false) => NEIGHBOURS.to_vec(),
            (false, false) => NEIGHBOURS[..2].to_vec(),
        };
        steps.iter().map(|d| [at[0] + d[0], at[1] + d[1]]).find(|c| self.tried.iter().all(|(t, _)| t != c))
    }

    /// The loss of a trial at `at` and how late it was heard (`lateness`, none when unheard);
    /// kept as the best only if it is lower by more than MIN_GAIN.
    pub fn report(&mut self, at: [i32; 2], loss: f64, late_s: Option<f64>) -> bool {
        self.tried.push((at, loss));
        let better =
            self.best.is_none_or(|(b_at, b)| loss < b - MIN_GAIN || (loss == SILENT && b == SILENT && at[1] < b_at[1]));
        if better {
            self.best = Some((at, loss));
            self.dragged = late_s.is_some_and(|l| l > DRAGGED_S);
        }
        better
    }

    pub fn best(&self) -> Option<([i32; 2], f64)> {
        self.best
    }
    pub fn trials(&self) -> usize {
        self.tried.len()
    }
}

/// The coarse steps across the string for a touch the tactile sensor did not feel, mm from
/// where it was tried, nearest first: 2 mm apart, less than the width over which the fingertip
/// meets a string, so none is stepped over; 6 mm at most, under half the strings' spacing at the hui
/// (10-14 mm), so the string found is the one nearest to where the touch was aimed.
const ACROSS_COARSE_MM: [i32; 6] = [2, -2, 4, -4, 6, -6];
/// The most 1 mm steps from the first contact to either of its edges.
const ACROSS_EDGE_MM: i32 = 10;

/// The left hand's search across its string. Beside the string's line the fingertip meets
/// nothing at any height (an arm's registration error of a few millimetres puts it there), so a
/// touch that felt nothing steps across, nearest first, until it feels the string; from the
/// first touch that felt it, the search finds where the contact begins and ends in 1 mm steps
/// and settles in the middle. In mm from where the touch was first tried (0).
#[derive(Debug, Clone)]
pub struct Across {
    tried: Vec<(i32, bool)>,
}

impl Across {
    /// A search from a first touch that felt the string (`felt`) or not.
    pub fn new(felt: bool) -> Self {
        Across { tried: vec![(0, felt)] }
    }

    fn felt(&self, at: i32) -> Option<bool> {
        self.tried.iter().find(|(a, _)| *a == at).map(|(_, f)| *f)
    }

    /// The contact's edges: the furthest felt offsets either way from the first one felt, each
    /// with the offset beyond it still to try (None once that one felt nothing or is too far).
    fn edges(&self, hit: i32) -> [(i32, Option<i32>); 2] {
        [1, -1].map(|dir| {
            let mut edge = hit;
            while self.felt(edge + dir) == Some(true) {
                edge += dir;
            }
            let beyond = edge + dir;
            let open = self.felt(beyond).is_none() && (beyond - hit).abs() <= ACROSS_EDGE_MM;
            (edge, open.then_some(beyond))
        })
    }

    fn hit(&self) -> Option<i32> {
        self.tried.iter().find(|(_, f)| *f).map(|(a, _)| *a)
    }

    /// The next offset to try, mm, or None when done.
    pub fn next(&self) -> Option<i32> {
        match self.hit() {
            None => ACROSS_COARSE_MM.into_iter().find(|a| self.felt(*a).is_none()),
            Some(hit) => self.edges(hit).into_iter().find_map(|(_, beyond)| beyond),
        }
    }

    /// Whether the touch at `at` mm felt the string.
    pub fn report(&mut self, at: i32, felt: bool) {
        self.tried.push((at, felt));
    }

    /// The middle of the contact found, mm; None if no step felt the string.
    pub fn found(&self) -> Option<f64> {
        let [(hi, _), (lo, _)] = self.edges(self.hit()?);
        Some(f64::from(hi + lo) / 2.0)
    }

    /// The touches tried, the first one included.
    pub fn trials(&self) -> usize {
        self.tried.len()
    }
}

/// Median and standard deviation of the readings inside the contact window (its middle half,
/// past the landing and before the release).
pub fn resting(trace: &[(f64, f64)], on: f64, off: f64) -> Option<(f64, f64)> {
    let (a, b) = (on + 0.25 * (off - on), off - 0.25 * (off - on));
    let mut v: Vec<f64> = trace.iter().filter(|(t, _)| *t >= a && *t <= b).map(|(_, x)| *x).collect();
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let mean = v.iter().sum::<f64>() / v.len() as f64;
    let sd = (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / v.len() as f64).sqrt();
    Some((v[v.len() / 2], sd))
}

/// How far a calibration goes: it stops below the loss `threshold` or after `trials` trial
/// plucks per (finger, string).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Budget {
    pub threshold: f64,
    pub trials: usize,
}

impl Default for Budget {
    /// L_A 0.1: the right string and pitch, within 1 dB of the reference's loudness (a 1 mm
    /// step in depth moves a pluck by 1-2 dB).
    fn default() -> Self {
        Budget { threshold: 0.1, trials: 12 }
    }
}

/// The current time as RFC 3339 UTC, to the second.
pub fn now_rfc3339() -> String {
    rfc3339(std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_secs()) as i64)
}

fn rfc3339(secs: i64) -> String {
    let (days, rem) = (secs.div_euclid(86_400), secs.rem_euclid(86_400));
    // Civil date from days since 1970-01-01 (Howard Hinnant's algorithm).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!("{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}Z", rem / 3600, rem % 3600 / 60, rem % 60)
}

#[cfg(test)]
mod tests {
    use super::*;
    use guqin_core::clock::Stamp;

    /// Runs an across search against a string felt from `lo` to `hi` mm: (middle, trials).
    fn across_against(lo: i32, hi: i32) -> (Option<f64>, usize) {
        let mut search = Across::new((lo..=hi).contains(&0));
        while let Some(at) = search.next() {
            search.report(at, (lo..=hi).contains(&at));
        }
        (search.found(), search.trials())
    }

    #[test]
    fn a_touch_beside_its_string_steps_across_and_settles_in_the_middle_of_the_contact() {
        // A fingertip 5 mm beside the string's line, meeting it over +-4 mm: felt from 1 to 9.
        assert_eq!(across_against(1, 9), (Some(5.0), 11));
        assert_eq!(across_against(-9, -1).0, Some(-5.0));
        // Felt only at a coarse step's far side: the edges are found in 1 mm steps either way.
        assert_eq!(across_against(4, 11).0, Some(7.5));
        // Felt where aimed, near the contact's edge: centred all the same.
        assert_eq!(across_against(-3, 5), (Some(1.0), 11));
        // Nothing within reach: no offset is made up.
        assert_eq!(across_against(20, 28), (None, 7));
    }

    fn heard(string: u8, f0: f64, db: f64) -> AcousticEvent {
        AcousticEvent {
            t_on_ns: Stamp::default(),
            kind: guqin_core::protocol::AcousticKind::Onset,
            string: StringId::new(string).ok(),
            f0_hz: f0,
            confidence: 1.0,
            loudness_dbfs: db,
            snr_db: 40.0,
        }
    }

    #[test]
    fn the_loss_weighs_string_pitch_loudness_timing_and_extra_detections() {
        let s = StringId::new(3).unwrap();
        // The listener hears the reference 11 ms after its instant; the trial pluck is due at 1 s.
        let r = Tone { f0_hz: 200.0, loudness_dbfs: -20.0, heard_after_s: 0.011 };
        let at = |ms: i64, mut h: AcousticEvent| {
            h.t_on_ns = Stamp::default() + guqin_core::clock::Span::from_millis(1011 + ms);
            h
        };
        assert!(loss(s, r, 1.0, &[at(0, heard(3, 200.0, -20.0))]).abs() < 1e-9);
        let cents_25 = 200.0 * 2f64.powf(25.0 / 1200.0);
        assert!((loss(s, r, 1.0, &[at(0, heard(3, cents_25, -25.0))]) - 1.0).abs() < 1e-9, "half a unit each");
        assert!((loss(s, r, 1.0, &[at(0, heard(4, 200.0, -20.0))]) - 1.0).abs() < 1e-9);
        assert!((loss(s, r, 1.0, &[at(0, heard(3, 200.0, -20.0)), heard(4, 230.0, -30.0)]) - 1.0).abs() < 1e-9);
        // 50 ms late costs half a unit, a pluck dragged 200 ms one unit at most.
        assert!((loss(s, r, 1.0, &[at(50, heard(3, 200.0, -20.0))]) - 0.5).abs() < 1e-9);
        assert!((lateness(r, 1.0, &[at(50, heard(3, 200.0, -20.0))]).unwrap() - 0.05).abs() < 1e-9);
        assert!((loss(s, r, 1.0, &[at(200, heard(3, 200.0, -20.0))]) - 1.0).abs() < 1e-9);
        assert_eq!(loss(s, r, 1.0, &[]), 4.0);
    }

    #[test]
    fn the_search_keeps_only_steps_that_lower_the_loss_and_stops() {
        // A bowl with its minimum at (2, -1) steps; off dy = 2 the neighbouring string sounds.
        let bowl = |a: [i32; 2]| if a[0] == 2 { 0.0 } else { 1.0 + 0.2 * f64::from((a[0] - 2).abs()) } + f64::from((a[1] + 1).pow(2)) * 0.1;
        let mut s = Search::new([0, 0], 0.05, 30);
        while let Some(at) = s.next() {
            s.report(at, bowl(at), Some(0.0));
        }
        assert_eq!(s.best(), Some(([2, -1], 0.0)));
        // Within budget, and it stops as soon as the threshold is met.
        assert!(s.trials() <= 12, "{}", s.trials());
        let mut short = Search::new([5, 5], 0.0, 3);
        while let Some(at) = short.next() {
            short.report(at, bowl(at), Some(0.0));
        }
        assert_eq!(short.trials(), 3);
        // A step that lowers the loss by no more than a trial's noise is not taken.
        let mut flat = Search::new([0, 0], 0.0, 30);
        while let Some(at) = flat.next() {
            flat.report(at, 0.3 - 0.02 * f64::from(at[1].abs() + at[0].abs()), Some(0.0));
        }
        assert_eq!(flat.best(), Some(([0, 0], 0.3)));
        assert_eq!(flat.trials(), 3, "the start, deeper and shallower");
        // The right string, only louder across: the search stays on its line.
        let mut right = Search::new([0, 0], 0.0, 30);
        while let Some(at) = right.next() {
            assert_eq!(at[0], 0, "a step across for loudness");
            right.report(at, 0.5 - 0.1 * f64::from(at[0]) + 0.05 * f64::from(at[1].abs()), Some(0.0));
        }
    }

    #[test]
    fn a_dragged_pluck_of_the_right_string_is_moved_across_until_it_is_let_go_in_time() {
        // The right string everywhere; heard 90 ms late below dy = +2 steps, on time from there.
        let late = |a: [i32; 2]| if a[0] < 2 { 0.09 } else { 0.0 };
        let trial = |a: [i32; 2]| 0.1 + (late(a) / LATE_PER_UNIT_S).min(1.0) + 0.02 * f64::from(a[1].abs());
        let mut s = Search::new([0, 0], 0.15, 20);
        while let Some(at) = s.next() {
            s.report(at, trial(at), Some(late(at)));
        }
        assert_eq!(s.best().map(|b| b.0), Some([2, 0]));
        // On time, the same search stays on its line.
        let mut on_time = Search::new([0, 0], 0.0, 20);
        while let Some(at) = on_time.next() {
            assert_eq!(at[0], 0, "a step across for an on-time pluck");
            on_time.report(at, 0.3 + 0.05 * f64::from(at[1].abs()) - 0.1 * f64::from(at[0]), Some(0.0));
        }
    }

    #[test]
    fn from_silence_the_search_goes_deeper_until_the_string_is_caught() {
        // Silent above dz = +1 step; below it the bowl's floor at dz = 0.
        let heard = |a: [i32; 2]| if a[1] > 1 { SILENT } else { 0.05 * f64::from(a[1].abs() + a[0].abs()) };
        let mut s = Search::new([0, 4], 0.01, 10);
        let mut path = Vec::new();
        while let Some(at) = s.next() {
            path.push(at);
            s.report(at, heard(at), None);
        }
        assert_eq!(path, [[0, 4], [0, 3], [0, 2], [0, 1], [0, 0]]);
        assert_eq!(s.best(), Some(([0, 0], 0.0)));
    }

    #[test]
    fn the_resting_reading_is_taken_in_the_middle_of_the_contact() {
        // Landing and release spikes at the window's ends are left out.
        let trace: Vec<(f64, f64)> = (0..100)
            .map(|i| (f64::from(i) * 0.01, if !(10..=90).contains(&i) { 40.0 } else { 12.0 + f64::from(i % 2) }))
            .collect();
        let (median, sd) = resting(&trace, 0.0, 0.99).unwrap();
        assert!((12.0..=13.0).contains(&median) && sd < 0.6, "{median} {sd}");
        assert!(resting(&trace, 5.0, 6.0).is_none());
    }

    #[test]
    fn dates_are_rfc3339_utc() {
        assert_eq!(rfc3339(0), "1970-01-01T00:00:00Z");
        assert_eq!(rfc3339(951_782_400 + 3_723), "2000-02-29T01:02:03Z");
    }
}
