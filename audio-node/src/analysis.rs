//! Acoustic event detection, streaming and offline from the same code: spectral-flux onsets on
//! a log-magnitude spectrogram with adaptive peak picking, then per onset the string whose
//! expected pitch best explains the new spectral energy, its f0 from the harmonic peaks,
//! loudness and SNR (the paper's z^A, eq. 12).

use std::collections::VecDeque;

use guqin_core::instrument::{Articulation, StringId, Tuning, cents};

use crate::glide::{self, Glide};
use crate::spectrum::Spectrum;

pub use guqin_core::wav::SAMPLE_RATE;
const ONSET_FFT: usize = 1024;
const HOP: usize = 240; // 5 ms
const PITCH_FFT: usize = 5760; // 120 ms
const PITCH_PAD: usize = 4;
/// What sounded just before an onset: a short window, so a note that began shortly before
/// counts fully (a long Hann window would all but ignore its newest part).
const BEFORE_LEN: usize = 2048;
/// A pluck's new energy is at least this share of the loudest string sounding after it.
const MIN_NEW_SHARE: f32 = 0.25;
/// The pitch window starts this long after the onset, when the attack and a harmonic touch's
/// damping have settled, s.
const PITCH_DELAY_S: f64 = 0.015;
const FLUX_MIN_HZ: f32 = 40.0;
const FLUX_MAX_HZ: f32 = 6000.0;
/// Peak picking: local maximum over [-PRE, +POST] hops, above the local mean by DELTA.
const PEAK_PRE: usize = 6;
const PEAK_POST: usize = 3;
const MEAN_PRE: usize = 20;
const FLUX_DELTA: f32 = 0.08;
const MIN_GAP_HOPS: usize = 10; // 50 ms
/// One string heard again this soon after its own onset is that pluck's aftermath, not a new
/// pluck: a fingertip's follow-through that damps and releases the string shifts its spectrum
/// into a second onset (seen 90 ms after a low string's pluck). A hand plucks one string again
/// no faster than every 0.4 s.
const REPLUCK_SAMPLES: u64 = SAMPLE_RATE as u64 * 15 / 100; // 150 ms
const HARMONICS: usize = 6;
/// Harmonics that locate f0.
const PITCH_HARMONICS: usize = 8;
/// Largest inharmonicity coefficient B a fit may find (silk and metal-nylon strings: ~1e-4).
const MAX_STIFFNESS: f64 = 1e-3;
/// A detection whose f0 is further than this from its candidate's expected pitch is unknown.
pub const TOLERANCE_CENTS: f64 = 60.0;
/// Lag range of the periodicity measure around the period of the estimated f0.
const PERIOD_SEARCH_CENTS: f64 = 30.0;
/// Loudness is the RMS over this many samples (20 ms) around the largest sample in the first
/// 50 ms after the onset.
const LOUDNESS_SEARCH: usize = 2400;
const LOUDNESS_WINDOW: usize = 960;
/// A pluck adds energy: the sound just after it is louder than just before it. A fingertip
/// landing on a ringing string, lifting off a pressed one, or moving a pressed one along it
/// changes the pitch the string rings at (the flux of a new spectrum) without adding any: the
/// press and the release absorb most of it, the slide keeps it. An onset after which the sound
/// is not this much louder than before it, on the string heard last or at its pitch (what still
/// rings), is such a change of what rings, not a pluck.
const PLUCK_RISE_DB: f64 = 1.0;
/// A second string at one onset must reach this fraction of the first one's evidence.
const SECOND_STRING_RATIO: f32 = 0.3;
/// A chord's second string, where the score plays one, needs this fraction of the first's
/// evidence on partials of its own.
const CHORD_SECOND_RATIO: f32 = 0.1;
/// The upper string of an octave chord is heard where the lower string's own partials (the odd
/// ones) carry on average less than this share of the shared ones (the upper string adds to the
/// even ones only). In the twin an octave chord's share was 0.51-1.09 and a single open string's
/// 0.49-3.5 (median 1.13, over the open benchmark phrase's ten seeds): the level tells them
/// apart only in part, and an octave's upper string that sounds may go unheard.
const CHORD_UPPER_SHARE_MAX: f32 = 1.0;
/// Hops of flux and noise floor forgotten at once, once nothing looks at them (a minute's
/// worth is 12,000): the analysis' state stays bounded over a piece of any length.
const FORGET_HOPS: usize = 2000;
/// Samples kept behind the analysis point.
const HISTORY: usize = 3 * SAMPLE_RATE as usize;
/// A slide's reading is given this much sound either side of its span, s (the contour's window
/// reaches half its width beyond each frame).
const GLIDE_PAD_S: f64 = crate::contour::FOLLOW_WINDOW_S / 2.0 + 0.01;

/// A pitch the analysis may attribute to a string.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Candidate {
    pub string: StringId,
    pub f0: f64,
}

/// The pitches a performance can produce: each string with the articulations the score uses on
/// it (paper: the string whose expected pitch for the event's articulation is nearest), and the
/// open tone of each string the score touches or stops, which sounds when the left hand misses
/// (heard as that string's open note: the evaluation's wrong note). An open tone that another
/// string's intended note already sounds is left out: by pitch alone the two are one candidate,
/// and the score's own is kept.
pub fn candidates(tuning: &Tuning, played: impl IntoIterator<Item = (StringId, Articulation)>) -> Vec<Candidate> {
    let mut out: Vec<Candidate> = Vec::new();
    let mut opens = Vec::new();
    for (s, a) in played {
        let f0 = tuning.pitch(s, a);
        if !out.iter().any(|c| c.string == s && cents(c.f0, f0).abs() < 1.0) {
            out.push(Candidate { string: s, f0 });
        }
        if a != Articulation::Open {
            opens.push(Candidate { string: s, f0: tuning.open(s) });
        }
    }
    for o in opens {
        if !out.iter().any(|c| cents(c.f0, o.f0).abs() < PITCH_ALIKE_CENTS) {
            out.push(o);
        }
    }
    out
}

/// The candidate the score plays at an onset is heard there if its evidence is at least this
/// share of the strongest candidate's.
const SCHEDULED_SHARE: f32 = 0.7;

/// Two candidates this close in pitch cannot be told apart by it.
const PITCH_ALIKE_CENTS: f64 = 30.0;

/// What the analysis listens for in a performance: the candidates, and each event of the score
/// with its onset (s after the first event) and intended pitch. Where two candidates sound the
/// same pitch (string 4 stopped at hui 10 and string 6 open, 2 cents apart in zheng diao), the
/// audio cannot tell them apart, and the one the score plays at that moment is heard. The
/// moments are aligned on the first pluck heard, as the evaluation aligns them.
///
/// The right hand may brush a string the score never plays: the open tones of those strings
/// (`brushed`) are listened for as a second string at an onset, never as the event itself.
///
/// A note the left hand slides into (chuo, zhu) reaches its pitch only after the approach:
/// `settles` holds those events' onsets (as `events`) and how long their approach lasts, and
/// the pitch is heard after it.
///
/// A note the left hand reaches by sliding has no onset: `glides` are the score's slides, each
/// listened for as the ringing string's pitch changing to a new note.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Listening {
    pub candidates: Vec<Candidate>,
    pub events: Vec<(f64, Candidate)>,
    pub brushed: Vec<Candidate>,
    pub settles: Vec<(f64, f64)>,
    pub glides: Vec<Glide>,
}

impl Listening {
    /// For a score's (or a schedule's) events: string, articulation and onset (s), in order.
    pub fn of(tuning: &Tuning, played: impl IntoIterator<Item = (StringId, Articulation, f64)>) -> Listening {
        let played: Vec<(StringId, Articulation, f64)> = played.into_iter().collect();
        let t0 = played.first().map_or(0.0, |p| p.2);
        let events =
            played.iter().map(|&(string, a, t)| (t - t0, Candidate { string, f0: tuning.pitch(string, a) })).collect();
        let candidates = candidates(tuning, played.iter().map(|p| (p.0, p.1)));
        let brushed = StringId::all()
            .filter(|s| candidates.iter().all(|c| c.string != *s))
            .map(|s| Candidate { string: s, f0: tuning.open(s) })
            .filter(|o| candidates.iter().all(|c| cents(c.f0, o.f0).abs() >= PITCH_ALIKE_CENTS))
            .collect();
        Listening { candidates, events, brushed, settles: Vec::new(), glides: Vec::new() }
    }

    /// For a schedule's notes (a chord's two strings at its onset) at their t_K.
    pub fn of_schedule(schedule: &guqin_core::protocol::Schedule) -> Listening {
        let l = Listening::of(
            &schedule.tuning,
            schedule.events.iter().flat_map(|e| e.notes().map(|(s, a, _)| (s, a, e.t_k))),
        );
        let t0 = schedule.events.first().map_or(0.0, |e| e.t_k);
        let l = l.settling(schedule.events.iter().filter_map(|e| e.ornaments.approach.map(|a| (e.t_k - t0, a.dur))));
        Listening { glides: Glide::of_schedule(schedule), ..l }
    }

    /// For a score played at its own timing.
    pub fn of_score(score: &guqin_core::score::Score) -> Listening {
        let onsets = score.ideal_onsets();
        let l = Listening::of(
            &score.tuning,
            score.events.iter().zip(&onsets).flat_map(|(e, t)| e.notes().map(move |(s, a)| (s, a, *t))),
        );
        let t0 = onsets.first().copied().unwrap_or(0.0);
        l.settling(
            score
                .events
                .iter()
                .zip(&onsets)
                .filter_map(|(e, t)| e.ornaments.approach.map(|a| (t - t0, a.dur * score.kappa))),
        )
    }

    fn settling(self, settles: impl IntoIterator<Item = (f64, f64)>) -> Listening {
        Listening { settles: settles.into_iter().collect(), ..self }
    }
}

impl From<Vec<Candidate>> for Listening {
    /// Candidates with no score to follow.
    fn from(candidates: Vec<Candidate>) -> Listening {
        Listening { candidates, ..Listening::default() }
    }
}

/// A pitch-alike choice looks at the score's events this close to the onset heard, s (the
/// evaluation's matching window).
const FOLLOW_WINDOW_S: f64 = 0.25;

/// One detected acoustic event.
#[derive(Debug, Clone, PartialEq)]
pub struct Detection {
    /// Onset, in samples from the start of the stream; for a slide, its arrival.
    pub onset_sample: u64,
    /// A note reached by a slide, not plucked.
    pub slide: bool,
    pub string: Option<StringId>,
    pub f0: f64,
    pub confidence: f64,
    pub loudness_dbfs: f64,
    pub snr_db: f64,
}

impl Detection {
    pub fn onset_s(&self) -> f64 {
        self.onset_sample as f64 / f64::from(SAMPLE_RATE)
    }
}

/// Streaming analyser: push samples as they come, take detections as they are ready.
pub struct Analyzer {
    candidates: Vec<Candidate>,
    /// Events whose pitch is heard only after an approach: (score time, approach s).
    settles: Vec<(f64, f64)>,
    /// The score's slides, and the last of them this trial has been listened for.
    glides: Vec<Glide>,
    glided: Option<(f64, f64, usize)>,
    /// Open tones of strings the score never plays, heard only as a second string.
    brushed: Vec<Candidate>,
    /// The score's events (onset after the first, pitch), and the first pluck heard.
    events: Vec<(f64, Candidate)>,
    first_onset: Option<u64>,
    /// Samples from `base` on.
    buf: VecDeque<f32>,
    base: u64,
    onset_fft: Spectrum,
    pitch_fft: Spectrum,
    before_fft: Spectrum,
    prev_log: Vec<f32>,
    /// Spectral flux of each hop from `hop_base` on (the ones before are decided and forgotten).
    flux: Vec<f32>,
    hop_base: usize,
    /// Hops whose onset decision is made.
    checked: usize,
    last_onset_hop: Option<usize>,
    /// The onset and candidate of the last detection.
    last_heard: Option<(u64, Candidate)>,
    pending: VecDeque<u64>,
    /// The noise floor as known at each hop from `hop_base` on, dBFS, so an onset's SNR does
    /// not depend on how much of the stream came after it.
    floor_dbfs: Vec<f64>,
    mags: Vec<f32>,
}

impl Analyzer {
    pub fn new(listening: impl Into<Listening>) -> Self {
        let Listening { candidates, events, brushed, settles, glides } = listening.into();
        Analyzer {
            candidates,
            settles,
            glides,
            glided: None,
            brushed,
            events,
            first_onset: None,
            buf: VecDeque::new(),
            base: 0,
            onset_fft: Spectrum::new(ONSET_FFT, ONSET_FFT),
            pitch_fft: Spectrum::new(PITCH_FFT, PITCH_FFT * PITCH_PAD),
            before_fft: Spectrum::new(BEFORE_LEN, PITCH_FFT * PITCH_PAD),
            prev_log: Vec::new(),
            flux: Vec::new(),
            hop_base: 0,
            checked: 0,
            last_onset_hop: None,
            last_heard: None,
            pending: VecDeque::new(),
            floor_dbfs: Vec::new(),
            mags: Vec::new(),
        }
    }

    /// Listens for `listening` from now on (a streamed schedule's next window came), the
    /// stream's state kept.
    pub fn listen_for(&mut self, listening: impl Into<Listening>) {
        let Listening { candidates, events, brushed, settles, glides } = listening.into();
        (self.candidates, self.events, self.brushed, self.settles, self.glides) =
            (candidates, events, brushed, settles, glides);
    }

    /// Analyses a whole recording.
    pub fn analyse(listening: impl Into<Listening>, samples: &[f32]) -> Vec<Detection> {
        let mut a = Analyzer::new(listening);
        let mut out = a.push(samples);
        out.extend(a.finish());
        out
    }

    fn end(&self) -> u64 {
        self.base + self.buf.len() as u64
    }

    /// Whether candidate `c` would only be an overtone error: another candidate sits at an
    /// integer multiple n of it and `c`'s own partials (those not multiples of n) are all but
    /// missing. An octave apart: a harmonic at hui 7 has the partials of the note an octave
    /// below it but its odd ones. A string's open tone (its lowest pitch) against a harmonic of
    /// that string, at any multiple up to hui 1's eighth: the harmonic's node damps the open
    /// tone's own partials, if not all at once. That open tone's pitch is checked so whichever
    /// string it is a candidate of (string 3 stopped at hui 12.4 sounds string 6's open tone).
    fn overtone_error(&self, spec: &[f32], bin_hz: f64, c: &Candidate) -> bool {
        let open_of =
            |s: StringId| self.candidates.iter().filter(|o| o.string == s).map(|o| o.f0).fold(f64::MAX, f64::min);
        self.candidates.iter().any(|o| {
            let n = (o.f0 / c.f0).round();
            let (max_n, share_min) = if cents(c.f0, open_of(o.string)).abs() < PITCH_ALIKE_CENTS {
                (MAX_OVERTONE, OWN_SHARE_MIN_ON_STRING)
            } else {
                (2.0, OWN_SHARE_MIN)
            };
            (2.0..=max_n).contains(&n)
                && cents(o.f0, n * c.f0).abs() < 30.0
                && own_share(spec, bin_hz, c.f0, n as usize) < share_min
        })
    }

    /// The onset's time on the score's clock, aligned on the first pluck of the performance
    /// heard, and whether it is that first pluck (none heard yet, or well after the score's
    /// last event: the next trial).
    fn score_time(&self, onset: u64) -> (f64, bool) {
        let since = |first: u64| onset.saturating_sub(first) as f64 / f64::from(SAMPLE_RATE);
        let end = self.events.last().map_or(0.0, |e| e.0) + 2.0 * FOLLOW_WINDOW_S;
        match self.first_onset {
            Some(first) if since(first) <= end => (since(first), false),
            _ => (0.0, true),
        }
    }

    /// The event the score plays nearest to score time `t`, within `FOLLOW_WINDOW_S`, among
    /// those `which` admits.
    fn scheduled(&self, t: f64, which: impl Fn(&Candidate) -> bool) -> Option<Candidate> {
        self.events
            .iter()
            .filter(|(te, e)| (te - t).abs() <= FOLLOW_WINDOW_S && which(e))
            .min_by(|a, b| (a.0 - t).abs().total_cmp(&(b.0 - t).abs()))
            .map(|(_, e)| *e)
    }

    /// The other note of a chord the score plays at score time `t`, where `best` is one of its
    /// notes.
    fn chord_partner(&self, t: f64, best: Candidate) -> Option<Candidate> {
        let near = self.events.iter().filter(|(te, _)| (te - t).abs() <= FOLLOW_WINDOW_S);
        let at = near.clone().min_by(|a, b| (a.0 - t).abs().total_cmp(&(b.0 - t).abs()))?.0;
        let chord: Vec<Candidate> = near.filter(|(te, _)| *te == at).map(|(_, c)| *c).collect();
        (chord.len() == 2 && chord.iter().any(|c| c.string == best.string))
            .then(|| chord.into_iter().find(|c| c.string != best.string))
            .flatten()
    }

    /// Among the candidates that sound `best`'s pitch, the one the score plays nearest to score
    /// time `t`; `best` itself when the score plays no such pitch then (an extra or a wrong
    /// note).
    fn follow(&self, best: Candidate, t: f64) -> Candidate {
        let alike = |c: &Candidate| cents(c.f0, best.f0).abs() < PITCH_ALIKE_CENTS;
        self.scheduled(t, alike)
            .and_then(|e| self.candidates.iter().find(|c| c.string == e.string && alike(c)))
            .copied()
            .unwrap_or(best)
    }

    /// `len` samples from `start`; zeros outside what is held.
    fn window(&self, start: i64, len: usize) -> Vec<f32> {
        let mut out = vec![0.0; len];
        let (held_from, held_to) = (self.base as i64, self.end() as i64);
        let (a, b) = (start.max(held_from), (start + len as i64).min(held_to));
        if a < b {
            let src = self.buf.range((a - held_from) as usize..(b - held_from) as usize);
            out[(a - start) as usize..(b - start) as usize].iter_mut().zip(src).for_each(|(o, x)| *o = *x);
        }
        out
    }

    /// Adds samples (full scale 1) and returns the detections that became ready.
    pub fn push(&mut self, samples: &[f32]) -> Vec<Detection> {
        self.buf.extend(samples);
        self.run(false)
    }

    /// The stream has ended: analyse what is left.
    pub fn finish(&mut self) -> Vec<Detection> {
        self.run(true)
    }

    /// Hops analysed so far.
    fn hops(&self) -> usize {
        self.hop_base + self.flux.len()
    }

    fn run(&mut self, flush: bool) -> Vec<Detection> {
        while ((self.hops() * HOP + ONSET_FFT) as u64) <= self.end() {
            self.onset_frame();
        }
        self.pick_peaks(flush);
        let longest = self.settles.iter().map(|s| s.1).fold(0.0, f64::max);
        let ready_after = ((PITCH_DELAY_S + longest) * f64::from(SAMPLE_RATE)) as u64 + PITCH_FFT as u64;
        let mut out = Vec::new();
        while let Some(&onset) = self.pending.front() {
            if !flush && onset + ready_after > self.end() {
                break;
            }
            self.pending.pop_front();
            out.extend(self.describe(onset));
        }
        out.extend(self.glide(flush));
        // Keep enough history for the pitch windows still to come.
        let next_glide = self.first_onset.zip(self.next_glide()).map_or(u64::MAX, |(first, g)| {
            let (from, _) = g.span();
            (first as i64 + Self::samples(from - GLIDE_PAD_S)).max(0) as u64
        });
        let needed = self.pending.front().copied().unwrap_or(u64::MAX).min((self.checked * HOP) as u64).min(next_glide);
        let keep_from = needed.saturating_sub(PITCH_FFT as u64 * 2).min(self.end().saturating_sub(HISTORY as u64));
        let drop = keep_from.saturating_sub(self.base).min(self.buf.len() as u64);
        self.buf.drain(..drop as usize);
        self.base += drop;
        // Hops the peak picking and the onsets still pending no longer look at.
        let pending_hop = self.pending.front().map_or(usize::MAX, |o| *o as usize / HOP);
        let keep_hop = self.checked.saturating_sub(MEAN_PRE.max(PEAK_PRE)).min(pending_hop);
        let forget = keep_hop.saturating_sub(self.hop_base).min(self.flux.len().saturating_sub(1));
        if forget >= FORGET_HOPS {
            self.flux.drain(..forget);
            self.floor_dbfs.drain(..forget);
            self.hop_base += forget;
        }
        out
    }

    /// The first slide not yet listened for, in `Glide::order` after the last one (a streamed
    /// window adds slides after it, or ones already past).
    fn next_glide(&self) -> Option<&Glide> {
        let after = |g: &Glide| self.glided.is_some_and(|last| glide::before(g.order(), last).is_le());
        self.glides.get(self.glides.partition_point(after))
    }

    fn samples(s: f64) -> i64 {
        (s * f64::from(SAMPLE_RATE)).round() as i64
    }

    /// The slides of this trial whose reading the stream has passed (all of them at its end),
    /// each heard where its pitch changed to a new note.
    fn glide(&mut self, flush: bool) -> Vec<Detection> {
        let mut out = Vec::new();
        let Some(first) = self.first_onset else { return out };
        while let Some(g) = self.next_glide().cloned() {
            let (from, to) = g.span();
            let (start, end) =
                (first as i64 + Self::samples(from - GLIDE_PAD_S), first as i64 + Self::samples(to + GLIDE_PAD_S));
            if !flush && end > self.end() as i64 {
                break;
            }
            self.glided = Some(g.order());
            let x = self.window(start, (end - start) as usize);
            let x_t0 = (start - first as i64) as f64 / f64::from(SAMPLE_RATE);
            let Some(heard) = glide::hear(&g, &x, f64::from(SAMPLE_RATE), x_t0) else { continue };
            let at = first as i64 + Self::samples(heard.t);
            let loudness_dbfs = rms_db(&self.window(at - LOUDNESS_WINDOW as i64 / 2, LOUDNESS_WINDOW));
            let hop =
                (at.max(0) as usize / HOP).saturating_sub(self.hop_base).min(self.floor_dbfs.len().saturating_sub(1));
            out.push(Detection {
                onset_sample: at.max(0) as u64,
                slide: true,
                string: Some(g.string),
                f0: heard.f0,
                confidence: heard.heard_share,
                loudness_dbfs,
                snr_db: loudness_dbfs - self.floor_dbfs.get(hop).copied().unwrap_or(loudness_dbfs),
            });
        }
        out
    }

    fn onset_frame(&mut self) {
        let start = (self.hops() * HOP) as i64;
        let frame = self.window(start, ONSET_FFT);
        let mut mags = std::mem::take(&mut self.mags);
        let bin_hz = SAMPLE_RATE as f32 / ONSET_FFT as f32;
        let (lo, hi) = ((FLUX_MIN_HZ / bin_hz) as usize, (FLUX_MAX_HZ / bin_hz) as usize);
        self.onset_fft.magnitudes(&frame, hi, &mut mags);
        let log: Vec<f32> = mags[lo..hi].iter().map(|m| (1.0 + 1000.0 * m).ln()).collect();
        let flux = if self.prev_log.is_empty() {
            0.0
        } else {
            log.iter().zip(&self.prev_log).map(|(a, b)| (a - b).max(0.0)).sum::<f32>() / log.len() as f32
        };
        self.prev_log = log;
        self.mags = mags;
        self.flux.push(flux);
        // The noise floor: the quietest frame RMS seen, allowed to rise slowly.
        let rms = (frame.iter().map(|x| x * x).sum::<f32>() / frame.len() as f32).sqrt().max(1e-9);
        let db = 20.0 * f64::from(rms).log10();
        let floor = self.floor_dbfs.last().map_or(db, |f| db.min(f + 0.002));
        self.floor_dbfs.push(floor);
    }

    fn pick_peaks(&mut self, flush: bool) {
        let decided_until = if flush { self.hops() } else { self.hops().saturating_sub(PEAK_POST + 1) };
        let base = self.hop_base;
        while self.checked < decided_until {
            let n = self.checked;
            self.checked += 1;
            let f = self.flux[n - base];
            let lo = n.saturating_sub(PEAK_PRE).max(base);
            let hi = (n + PEAK_POST).min(self.hops() - 1);
            if self.flux[lo - base..=hi - base].iter().any(|x| *x > f) {
                continue;
            }
            let m_lo = n.saturating_sub(MEAN_PRE).max(base);
            let mean = self.flux[m_lo - base..=hi - base].iter().sum::<f32>() / (hi - m_lo + 1) as f32;
            if f < mean + FLUX_DELTA {
                continue;
            }
            if self.last_onset_hop.is_some_and(|l| n - l < MIN_GAP_HOPS) {
                continue;
            }
            self.last_onset_hop = Some(n);
            self.pending.push_back(self.refine(n));
        }
    }

    /// Sample of the attack: the flux frame `n` saw new energy in its newest part; find where
    /// the short-time energy rises, to the millisecond.
    fn refine(&self, n: usize) -> u64 {
        const BLOCK: usize = 48; // 1 ms
        let frame_end = (n * HOP + ONSET_FFT) as i64;
        let start = frame_end - (ONSET_FFT + 2 * HOP) as i64;
        let x = self.window(start, ONSET_FFT + 3 * HOP);
        // First difference removes the low-frequency ringing of earlier notes.
        let e: Vec<f32> = x
            .windows(2)
            .collect::<Vec<_>>()
            .chunks(BLOCK)
            .map(|c| c.iter().map(|w| (w[1] - w[0]).powi(2)).sum::<f32>())
            .collect();
        let before = e.iter().take(4).sum::<f32>() / 4.0;
        let peak = e.iter().copied().fold(0.0f32, f32::max);
        let level = before + 0.25 * (peak - before);
        let b = e.iter().position(|v| *v >= level).unwrap_or(0);
        (start + (b * BLOCK) as i64).max(0) as u64
    }

    /// The acoustic event starting at `onset`, with each string that the new energy shows.
    fn describe(&mut self, onset: u64) -> Vec<Detection> {
        let (t, _) = self.score_time(onset);
        let settle = self
            .settles
            .iter()
            .filter(|(te, _)| (te - t).abs() <= FOLLOW_WINDOW_S)
            .min_by(|a, b| (a.0 - t).abs().total_cmp(&(b.0 - t).abs()))
            .map_or(0.0, |s| s.1);
        let delay = ((PITCH_DELAY_S + settle) * f64::from(SAMPLE_RATE)) as i64;
        let after = self.window(onset as i64 + delay, PITCH_FFT);
        let before = self.window(onset as i64 - BEFORE_LEN as i64 - 48, BEFORE_LEN);
        let (mut spectrum, mut b) = (Vec::new(), Vec::new());
        self.pitch_fft.magnitudes(&after, usize::MAX, &mut spectrum);
        self.before_fft.magnitudes(&before, usize::MAX, &mut b);
        let rise: Vec<f32> = spectrum.iter().zip(&b).map(|(x, y)| (x - y).max(0.0)).collect();
        let bin_hz = f64::from(SAMPLE_RATE) / self.pitch_fft.fft_len() as f64;

        // Loudness: short-time RMS around the attack's peak.
        let attack = self.window(onset as i64, LOUDNESS_SEARCH);
        let peak = attack.iter().enumerate().max_by(|x, y| x.1.abs().total_cmp(&y.1.abs())).map_or(0, |p| p.0);
        let loudness_dbfs =
            rms_db(&self.window(onset as i64 + peak as i64 - LOUDNESS_WINDOW as i64 / 2, LOUDNESS_WINDOW));
        let hop = (onset as usize / HOP).saturating_sub(self.hop_base).min(self.floor_dbfs.len().saturating_sub(1));
        let snr_db = loudness_dbfs - self.floor_dbfs.get(hop).copied().unwrap_or(loudness_dbfs);
        // Levels just before and just after the onset over windows of one length (a shorter
        // after swings by 2 dB with the phase of a low string's period, as loud as a lift), the
        // after short enough that a pluck soon after a press does not count in the press's.
        let rise_db = rms_db(&self.window(onset as i64, BEFORE_LEN)) - rms_db(&before);
        let heard = Onset { sample: onset, after, spectrum, rise, bin_hz, loudness_dbfs, snr_db };

        // The score's own event at this onset is heard where the audio nearly agrees with it
        // (two strings within a few ms blur which of them the partials favour); it is never
        // taken for an overtone of another candidate (in a fast run the string still ringing
        // leaves an open tone's own partials little rise beside its harmonic's).
        let (t, first) = self.score_time(onset);
        let at = self.scheduled(t, |_| true);
        let is_at = |c: &Candidate| at.is_some_and(|e| c.string == e.string && cents(c.f0, e.f0).abs() < 1.0);
        let mut scored: Vec<(f32, Candidate)> = self
            .candidates
            .iter()
            .filter(|c| is_at(c) || !self.overtone_error(&heard.rise, bin_hz, c))
            .map(|c| (harmonic_evidence(&heard.rise, bin_hz, c.f0, &[]), *c))
            .collect();
        scored.sort_by(|x, y| y.0.total_cmp(&x.0));
        let Some(&(best_score, best)) = scored.first() else {
            return Vec::new();
        };
        let best = scored
            .iter()
            .find(|(_, c)| is_at(c))
            .filter(|(score, _)| *score >= SCHEDULED_SHARE * best_score)
            .map_or(best, |(_, c)| *c);
        // An onset whose new energy is small beside what already sounds is the flux of notes
        // still ringing (beats, decay), not a pluck.
        let loudest =
            self.candidates.iter().map(|c| harmonic_evidence(&heard.spectrum, bin_hz, c.f0, &[])).fold(0.0, f32::max);
        if best_score <= MIN_NEW_SHARE * loudest {
            return Vec::new();
        }
        if let Some((at, last)) = self.last_heard {
            // A change of what rings sounds a string the score does not play here as readily as
            // the one heard last: the left hand letting go of a stopped note leaves the shared
            // partials of whatever still rings to explain the new spectrum.
            let unplayed = !self.events.is_empty()
                && self
                    .scheduled(t, |c| c.string == best.string || cents(c.f0, best.f0).abs() < PITCH_ALIKE_CENTS)
                    .is_none();
            let changed = last.string == best.string || cents(last.f0, best.f0).abs() < PITCH_ALIKE_CENTS || unplayed;
            if (last.string == best.string && onset.saturating_sub(at) < REPLUCK_SAMPLES)
                || (changed && rise_db < PLUCK_RISE_DB)
            {
                return Vec::new();
            }
        }
        let best = self.follow(best, t);
        if first {
            self.first_onset = Some(onset);
            self.glided = None;
        }
        self.last_heard = Some((onset, best));
        let mut out = vec![heard.detection(best)];
        // A second string excited at the same onset (the paper's E): evidence of its own, on
        // harmonics the first string does not share (its note's, and its open tone's, which a
        // touch leaves ringing faintly).
        let open_of_best =
            self.candidates.iter().filter(|c| c.string == best.string).map(|c| c.f0).fold(best.f0, f64::min);
        // A chord the score plays here: its other string is heard on less evidence than an
        // unplanned one (the score says to listen for it).
        if let Some(other) = self.chord_partner(t, best) {
            let own = harmonic_evidence(&heard.rise, bin_hz, other.f0, &[best.f0, open_of_best]);
            let n = (other.f0 / best.f0).round();
            // The upper string of an octave (or a twelfth) has no partial of its own: it is heard
            // where the lower one's partials that it shares rose more than the others.
            let shares_every_partial = n >= 2.0 && cents(other.f0, n * best.f0).abs() < 30.0;
            let heard_it = if shares_every_partial {
                own_share(&heard.rise, bin_hz, best.f0, n as usize) < CHORD_UPPER_SHARE_MAX
            } else {
                own >= CHORD_SECOND_RATIO * best_score
            };
            if heard_it {
                out.push(heard.detection(other));
                return out;
            }
        }
        let brushed = self
            .brushed
            .iter()
            .filter(|c| !self.overtone_error(&heard.rise, bin_hz, c))
            .map(|c| (harmonic_evidence(&heard.rise, bin_hz, c.f0, &[]), *c));
        // The score's candidates first: a brushed string's open tone shares partials with
        // most notes.
        let mut brushed: Vec<(f32, Candidate)> = brushed.collect();
        brushed.sort_by(|x, y| y.0.total_cmp(&x.0));
        // The spectral peaks the first string's partials stand on (about its expected pitch and
        // the one heard: a drifted string or a stiff one's sharp upper partials sit off the
        // expected multiples, inside another candidate's window).
        let rise = &heard.rise;
        let taken: Vec<usize> = [best.f0, out[0].f0, open_of_best]
            .into_iter()
            .flat_map(|f0| (1..=HARMONICS).filter_map(move |h| peak_near(rise, bin_hz, f0 * h as f64, 30.0)))
            .map(|(k, _)| k)
            .collect();
        for &(score, c) in scored.iter().filter(|(_, c)| *c != best).chain(&brushed) {
            let own = harmonic_evidence_apart(&heard.rise, bin_hz, c.f0, &[best.f0, open_of_best], &taken);
            if score >= SECOND_STRING_RATIO * best_score
                && own >= SECOND_STRING_RATIO * best_score
                && c.string != best.string
            {
                out.push(heard.detection(c));
                break;
            }
        }
        out
    }
}

/// The RMS level of `x`, dBFS.
fn rms_db(x: &[f32]) -> f64 {
    20.0 * f64::from((x.iter().map(|v| v * v).sum::<f32>() / x.len() as f32).sqrt().max(1e-9)).log10()
}

/// What the analysis has of one onset.
struct Onset {
    sample: u64,
    /// The pitch window after the attack, its magnitude spectrum, and what rose against the
    /// window before the onset.
    after: Vec<f32>,
    spectrum: Vec<f32>,
    rise: Vec<f32>,
    bin_hz: f64,
    loudness_dbfs: f64,
    snr_db: f64,
}

impl Onset {
    /// The detection of candidate `c` at this onset: f0 from its partials, a label when f0 is
    /// within the tolerance of the candidate's expected pitch, confidence from periodicity.
    fn detection(&self, c: Candidate) -> Detection {
        let f0 = harmonic_f0(&self.spectrum, &self.rise, self.bin_hz, c.f0);
        let string = (cents(f0, c.f0).abs() <= TOLERANCE_CENTS).then_some(c.string);
        let confidence = periodicity(&self.after, f0, PERIOD_SEARCH_CENTS).clamp(0.0, 1.0);
        Detection {
            onset_sample: self.sample,
            slide: false,
            string,
            f0,
            confidence,
            loudness_dbfs: self.loudness_dbfs,
            snr_db: self.snr_db,
        }
    }
}

/// How periodic `x` is at the period of `f0`: the largest normalised square difference
/// function value (McLeod's NSDF, a YIN-class measure: 1 - NSDF is YIN's difference over the
/// energy) over lags within +-`tol_cents` of the period. 1 is perfectly periodic, about 0 noise.
fn periodicity(x: &[f32], f0: f64, tol_cents: f64) -> f64 {
    let r = 2f64.powf(tol_cents / 1200.0);
    let lag = |f: f64| f64::from(SAMPLE_RATE) / f;
    let (lo, hi) = (lag(f0 * r).floor().max(1.0) as usize, lag(f0 / r).ceil() as usize);
    if f0.is_nan() || f0 <= 0.0 || hi >= x.len() / 2 {
        return 0.0;
    }
    let w = x.len() - hi;
    let dot = |a: &[f32], b: &[f32]| -> f32 {
        // Eight lanes, so the reduction vectorises.
        let mut acc = [0.0f32; 8];
        for (ca, cb) in a.chunks_exact(8).zip(b.chunks_exact(8)) {
            for k in 0..8 {
                acc[k] += ca[k] * cb[k];
            }
        }
        let tail: f32 =
            a.chunks_exact(8).remainder().iter().zip(b.chunks_exact(8).remainder()).map(|(p, q)| p * q).sum();
        acc.iter().sum::<f32>() + tail
    };
    let head = &x[..w];
    let e0 = dot(head, head);
    (lo..=hi)
        .map(|tau| {
            let shifted = &x[tau..tau + w];
            let m = e0 + dot(shifted, shifted);
            if m > 0.0 { f64::from(2.0 * dot(head, shifted) / m) } else { 0.0 }
        })
        .fold(0.0, f64::max)
}

/// The strongest bin within +-`tol_cents` of `f`, if it is a true peak: a maximum on the edge
/// of the range is the skirt of a neighbouring partial, not a partial of its own.
fn peak_near(spec: &[f32], bin_hz: f64, f: f64, tol_cents: f64) -> Option<(usize, f32)> {
    let r = 2f64.powf(tol_cents / 1200.0);
    let lo = (((f / r) / bin_hz).floor() as usize).max(1);
    let hi = (((f * r) / bin_hz).ceil() as usize).min(spec.len().saturating_sub(2));
    let (k, m) = (lo..=hi).map(|k| (k, spec[k])).max_by(|a, b| a.1.total_cmp(&b.1))?;
    (spec[k - 1] < m && spec[k + 1] < m).then_some((k, m))
}

/// A candidate's partials that are not multiples of n must carry, each on average, at least
/// this share of those that are for it to be heard rather than the candidate n times above it
/// (n = 2: the odd partials 1, 3, 5 against 2, 4, 6).
const OWN_SHARE_MIN: f32 = 0.3;

/// A string's open tone against its harmonic: its own partials must be at least as strong.
/// Plucked open near the yueshan they are 2-4 times as strong (an ideal string plucked at
/// u = 0.08); touched at a node, the touch damps them, if more slowly the nearer the node is
/// to the end of the string (in the twin, at hui 1, they average a third of the shared ones).
const OWN_SHARE_MIN_ON_STRING: f32 = 1.0;

/// The highest multiple the overtone check looks for: hui 1's harmonic is the eighth partial.
const MAX_OVERTONE: f64 = 8.0;

/// The overtone check looks at a candidate's first partials (and one past the n-th): a stiff
/// string's upper partials run too sharp to be found at their multiple.
const OWN_SHARE_PARTIALS: usize = 6;

/// The mean of `f0`'s partials in `spec` that are not multiples of `n`, over the mean of those
/// that are, among its first `OWN_SHARE_PARTIALS` (or n + 1).
fn own_share(spec: &[f32], bin_hz: f64, f0: f64, n: usize) -> f32 {
    let (mut own, mut shared) = ((0.0f32, 0usize), (0.0f32, 0usize));
    for h in 1..=OWN_SHARE_PARTIALS.max(n + 1) {
        let m = peak_near(spec, bin_hz, f0 * h as f64, 30.0).map_or(0.0, |p| p.1);
        let slot = if h % n == 0 { &mut shared } else { &mut own };
        *slot = (slot.0 + m, slot.1 + 1);
    }
    let mean = |(sum, k): (f32, usize)| sum / k as f32;
    if shared.0 > 0.0 { mean(own) / mean(shared) } else { f32::INFINITY }
}

/// How much of `spec` the first harmonics of `f0` explain, leaving out harmonics that fall on
/// a harmonic of any fundamental in `exclude`: within 30 cents, or within the pitch window's
/// main lobe (the two make one peak there: string 3's 87.6 Hz and 91.1 Hz, string 2 stopped at
/// hui 10.8, 3.5 Hz apart).
fn harmonic_evidence(spec: &[f32], bin_hz: f64, f0: f64, exclude: &[f64]) -> f32 {
    harmonic_evidence_apart(spec, bin_hz, f0, exclude, &[])
}

/// [`harmonic_evidence`], also leaving out the peaks at the bins `taken` (another note's).
fn harmonic_evidence_apart(spec: &[f32], bin_hz: f64, f0: f64, exclude: &[f64], taken: &[usize]) -> f32 {
    // A Hann window's main lobe spans two bins of the unpadded transform either side.
    let main_lobe_hz = 2.0 * bin_hz * PITCH_PAD as f64;
    (1..=HARMONICS)
        .filter(|h| {
            let f = f0 * *h as f64;
            !exclude.iter().any(|e| {
                let k = (f / e).round().max(1.0);
                cents(f, k * e).abs() < 30.0 || (f - k * e).abs() < main_lobe_hz
            })
        })
        .filter_map(|h| peak_near(spec, bin_hz, f0 * h as f64, 30.0))
        .filter(|(k, _)| !taken.contains(k))
        .map(|(_, m)| m)
        .sum()
}

/// f0 from the harmonic peaks near `expected` in `spec`, each located by parabolic
/// interpolation of the log magnitude. Each harmonic's peak is weighted by the new energy it
/// carries (`rise`, so a partial still ringing from an earlier note counts little) times h (a
/// higher harmonic pins f0 more finely and sits further from other strings' partials). Partials
/// within 15 cents of the weighted median of f_h / h are kept, and f0 and the string's stiffness
/// B are fitted together to f_h = h f0 sqrt(1 + B h^2): a stiff string's upper partials run
/// sharp, and reading f0 off them unfitted would report the note sharp by cents.
fn harmonic_f0(spec: &[f32], rise: &[f32], bin_hz: f64, expected: f64) -> f64 {
    let mut est: Vec<(f64, f64, f64)> = (1..=PITCH_HARMONICS)
        .filter_map(|h| {
            let (k, m) = peak_near(spec, bin_hz, expected * h as f64, 45.0)?;
            let (l, c, r) = (spec[k - 1].max(1e-12).ln(), m.max(1e-12).ln(), spec[k + 1].max(1e-12).ln());
            let d = l - 2.0 * c + r;
            let offset = if d < 0.0 { 0.5 * (l - r) / d } else { 0.0 };
            let w = f64::from(rise[k]) * h as f64;
            (w > 0.0).then(|| ((k as f64 + f64::from(offset)) * bin_hz / h as f64, w, h as f64))
        })
        .collect();
    if est.is_empty() {
        return expected;
    }
    est.sort_by(|a, b| a.0.total_cmp(&b.0));
    let half = est.iter().map(|e| e.1).sum::<f64>() / 2.0;
    let mut acc = 0.0;
    let median = est.iter().find(|e| {
        acc += e.1;
        acc >= half
    });
    let median = median.map_or(est[est.len() - 1].0, |m| m.0);
    let near: Vec<&(f64, f64, f64)> = est.iter().filter(|e| cents(e.0, median).abs() <= 15.0).collect();
    let mean = near.iter().map(|e| e.0 * e.1).sum::<f64>() / near.iter().map(|e| e.1).sum::<f64>();
    // Weighted least squares of (f_h / h)^2 = f0^2 + f0^2 B h^2 over the kept partials.
    let sw: f64 = near.iter().map(|e| e.1).sum();
    let mx = near.iter().map(|e| e.1 * e.2 * e.2).sum::<f64>() / sw;
    let my = near.iter().map(|e| e.1 * e.0 * e.0).sum::<f64>() / sw;
    let sxx: f64 = near.iter().map(|e| e.1 * (e.2 * e.2 - mx).powi(2)).sum();
    let sxy: f64 = near.iter().map(|e| e.1 * (e.2 * e.2 - mx) * (e.0 * e.0 - my)).sum();
    if near.len() < 3 || sxx <= 0.0 {
        return mean;
    }
    let slope = sxy / sxx;
    let f0_sq = my - slope * mx;
    let stiffness = slope / f0_sq;
    // A fit outside what strings do (negative or huge B) is noise between two partials.
    if f0_sq > 0.0 && (0.0..=MAX_STIFFNESS).contains(&stiffness) { f0_sq.sqrt() } else { mean }
}

#[cfg(test)]
mod tests {
    use super::*;
    use guqin_core::instrument::hui_fraction;
    use guqin_core::rng::SeededRng;

    fn open_candidates() -> Vec<Candidate> {
        candidates(&Tuning::zheng_diao(), StringId::all().map(|s| (s, Articulation::Open)))
    }

    #[test]
    fn silence_and_noise_hold_no_event() {
        assert!(Analyzer::analyse(open_candidates(), &vec![0.0; 48_000]).is_empty());
        let mut r = SeededRng::new(3);
        let noise: Vec<f32> = (0..96_000).map(|_| (0.001 * r.normal()) as f32).collect();
        assert!(Analyzer::analyse(open_candidates(), &noise).is_empty());
        assert!(Analyzer::analyse(open_candidates(), &[]).is_empty());
        assert!(Analyzer::analyse(Vec::new(), &noise).is_empty(), "no candidates, no labels");
    }

    #[test]
    fn streaming_in_frames_gives_what_offline_gives() {
        // Two synthetic plucked tones (decaying harmonic series) on strings 4 and 6.
        let t = Tuning::zheng_diao();
        let mut x = vec![0.0f32; 96_000];
        for (start, f0) in [(10_000usize, t.0[3]), (50_000, t.0[5])] {
            for (i, v) in x[start..].iter_mut().enumerate() {
                let tt = i as f64 / 48_000.0;
                *v += (1..=8)
                    .map(|k| {
                        (2.0 * std::f64::consts::PI * f0 * k as f64 * tt).sin() * (-3.0 * tt).exp() * 0.1 / k as f64
                    })
                    .sum::<f64>() as f32;
            }
        }
        let offline = Analyzer::analyse(open_candidates(), &x);
        let mut a = Analyzer::new(open_candidates());
        let mut streamed: Vec<Detection> = x.chunks(480).flat_map(|c| a.push(c)).collect();
        streamed.extend(a.finish());
        assert_eq!(offline, streamed);
        let strings: Vec<u8> = offline.iter().filter_map(|d| d.string).map(|s| s.number()).collect();
        assert_eq!(strings, vec![4, 6]);
        assert!((offline[0].onset_sample as i64 - 10_000).abs() < 96, "onset within 2 ms");
        assert!(cents(offline[0].f0, t.0[3]).abs() < 3.0, "{}", offline[0].f0);
        assert!(offline.iter().all(|d| d.confidence > 0.9), "clean tones are periodic: {offline:?}");
    }

    /// Decaying harmonic tones (full scale 0.1) at `(start sample, f0)`.
    fn tones(len: usize, notes: &[(usize, f64)]) -> Vec<f32> {
        let mut x = vec![0.0f32; len];
        for &(start, f0) in notes {
            for (i, v) in x[start..].iter_mut().enumerate() {
                let tt = i as f64 / 48_000.0;
                *v += (1..=8)
                    .map(|k| {
                        (2.0 * std::f64::consts::PI * f0 * k as f64 * tt).sin() * (-3.0 * tt).exp() * 0.1 / k as f64
                    })
                    .sum::<f64>() as f32;
            }
        }
        x
    }

    #[test]
    fn the_state_of_a_long_stream_stays_bounded_and_every_onset_is_heard() {
        // Thirty seconds, a tone every half second on strings 1 to 7 in turn, each 0.45 s long.
        let t = Tuning::zheng_diao();
        let notes: Vec<(usize, usize)> = (0..60).map(|i| (12_000 + i * 24_000, i % 7)).collect();
        let mut x = vec![0.0f32; 31 * 48_000];
        for &(start, s) in &notes {
            for (i, v) in x[start..start + 21_600].iter_mut().enumerate() {
                let tt = i as f64 / 48_000.0;
                let tone = (1..=6).map(|k| (std::f64::consts::TAU * t.0[s] * k as f64 * tt).sin() / k as f64);
                *v += (tone.sum::<f64>() * (-3.0 * tt).exp() * 0.1) as f32;
            }
        }
        let mut a = Analyzer::new(open_candidates());
        let mut heard = Vec::new();
        let mut held_most = 0;
        for c in x.chunks(480) {
            heard.extend(a.push(c));
            held_most = held_most.max(a.flux.len() + a.floor_dbfs.len() + a.buf.len() / HOP);
        }
        heard.extend(a.finish());
        assert!(a.hops() > 3 * FORGET_HOPS, "{} hops", a.hops());
        assert!(held_most < 2 * (FORGET_HOPS + HISTORY / HOP + 100), "{held_most} hops held at most");
        let strings: Vec<usize> = heard.iter().filter_map(|d| d.string).map(|s| s.number() as usize - 1).collect();
        assert_eq!(strings, notes.iter().map(|n| n.1).collect::<Vec<_>>());
    }

    #[test]
    fn pitch_alike_strings_are_heard_as_the_score_plays_them() {
        // String 4 stopped at hui 10 (130.67 Hz) and string 6 open (130.81 Hz): 2 cents apart,
        // one pitch to the ear. The score says which string is next.
        let t = Tuning::zheng_diao();
        let (s4, s6) = (StringId::new(4).unwrap(), StringId::new(6).unwrap());
        let stopped = Articulation::Stopped { hui: guqin_core::instrument::HuiPosition::new(10.0).unwrap() };
        // One event a second.
        let score =
            [(s6, Articulation::Open, 0.0), (s4, stopped, 1.0), (s6, Articulation::Open, 2.0), (s4, stopped, 3.0)];
        let listening = Listening::of(&t, score);
        let heard = |notes: &[(usize, f64)]| -> Vec<u8> {
            Analyzer::analyse(listening.clone(), &tones(48_000 * 5, notes))
                .iter()
                .filter_map(|d| d.string)
                .map(|s| s.number())
                .collect()
        };
        let f = 130.74;
        assert_eq!(heard(&[(10_000, f), (58_000, f), (106_000, f), (154_000, f)]), vec![6, 4, 6, 4]);
        // The second event unheard: the others still heard on their own strings.
        assert_eq!(heard(&[(10_000, f), (106_000, f), (154_000, f)]), vec![6, 6, 4]);
        // Without the score the two cannot be told apart: one string for both.
        let alone = Analyzer::analyse(listening.candidates.clone(), &tones(48_000 * 5, &[(10_000, f), (58_000, f)]));
        assert_eq!(alone.iter().map(|d| d.string).collect::<Vec<_>>(), vec![alone[0].string; 2]);
    }

    #[test]
    fn a_neighbour_plucked_2_to_10_ms_after_the_string_is_one_extra() {
        let t = Tuning::zheng_diao();
        for lag_ms in [2usize, 4, 6, 8, 10] {
            for (a, b) in [(3usize, 4usize), (4, 5), (5, 6), (0, 1)] {
                let x = tones(48_000 * 2, &[(10_000, t.0[a]), (10_000 + 48 * lag_ms, t.0[b])]);
                let heard = Analyzer::analyse(open_candidates(), &x);
                let mut strings: Vec<u8> = heard.iter().filter_map(|d| d.string).map(|s| s.number()).collect();
                strings.sort_unstable();
                assert_eq!(
                    strings,
                    vec![a as u8 + 1, b as u8 + 1],
                    "strings {} then {} {lag_ms} ms later: {heard:?}",
                    a + 1,
                    b + 1
                );
                assert!(heard.iter().all(|d| d.onset_sample == heard[0].onset_sample), "one onset");
                // Scored against the intended first string: correct, and the neighbour one extra.
                let refs = [crate::eval::Reference {
                    t: 0.0,
                    string: StringId::new(a as u8 + 1).unwrap(),
                    f0: t.0[a],
                    slide: false,
                }];
                let h: Vec<crate::eval::Heard> = heard
                    .iter()
                    .map(|d| crate::eval::Heard { t: d.onset_s(), string: d.string, f0: d.f0, slide: false })
                    .collect();
                let m = crate::eval::evaluate(1, &refs, &h);
                assert_eq!(
                    (m.correct, m.unmatched, m.wrong, m.extra),
                    (1, 0, 0, 1),
                    "strings {} then {} {lag_ms} ms later",
                    a + 1,
                    b + 1
                );
            }
        }
    }

    #[test]
    fn a_harmonic_at_hui_1_to_5_is_heard_as_itself_and_its_string_plucked_open_as_the_open_tone() {
        // An ideal string plucked near the yueshan (partial k at sin(k pi u) / k^2); touched at
        // a node, the partials that are not multiples of n linger 30 dB down.
        let (t, u) = (Tuning::zheng_diao(), 0.08);
        let pluck = |f0: f64, n: usize, own: f64| -> Vec<f32> {
            (0..48_000)
                .map(|i| {
                    let tt = i as f64 / 48_000.0;
                    let x: f64 = (1..=40)
                        .filter(|k| f0 * *k as f64 <= 20_000.0)
                        .map(|k| {
                            let a = (k as f64 * std::f64::consts::PI * u).sin() / (k * k) as f64
                                * if k % n == 0 { 1.0 } else { own };
                            a * (2.0 * std::f64::consts::PI * f0 * k as f64 * tt).sin()
                        })
                        .sum();
                    let onset = if i < 4_800 { 0.0 } else { 1.0 };
                    (x * (-3.0 * tt).exp() * onset) as f32
                })
                .collect::<Vec<f32>>()
        };
        let normalised = |x: Vec<f32>| {
            let peak = x.iter().fold(0.0f32, |m, v| m.max(v.abs()));
            x.iter().map(|v| v * 0.3 / peak).collect::<Vec<f32>>()
        };
        for s in StringId::all() {
            for hui in 1..=5 {
                let harmonic = Articulation::Harmonic { hui };
                let n = (1.0 / hui_fraction(hui).unwrap()).round() as usize;
                let listening = candidates(&t, [(s, harmonic)]);
                let (open, intended) = (t.open(s), t.pitch(s, harmonic));
                for (sound, expected) in
                    [(pluck(open, n, 10f64.powf(-30.0 / 20.0)), intended), (pluck(open, n, 1.0), open)]
                {
                    let heard = Analyzer::analyse(listening.clone(), &normalised(sound));
                    assert_eq!(heard.len(), 1, "string {s} hui {hui}: {heard:?}");
                    assert!(
                        cents(heard[0].f0, expected).abs() < 50.0,
                        "string {s} hui {hui}: heard {} Hz for {expected} Hz",
                        heard[0].f0
                    );
                }
            }
        }
    }

    #[test]
    fn a_harmonic_is_not_taken_for_the_harmonic_an_octave_below() {
        // Recorded on the twin (seed 1, calibrated left hand, tactile about 11 raw): the hui-7
        // harmonics of strings 7 and 6, whose odd partials the touch is still damping in the
        // pitch window, as loud there as the harmonics of strings 2 and 1 an octave below
        // would be.
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/h7-strings-7-6.wav");
        let rec = guqin_core::wav::read_mono(&path).unwrap();
        let t = Tuning::zheng_diao();
        let harmonics = candidates(&t, StringId::all().map(|s| (s, Articulation::Harmonic { hui: 7 })));
        let heard = Analyzer::analyse(harmonics, &rec.samples);
        let strings: Vec<u8> = heard.iter().filter_map(|d| d.string).map(|s| s.number()).collect();
        assert_eq!(strings, vec![7, 6], "{heard:?}");
    }

    #[test]
    fn a_pluck_is_heard_once_through_its_follow_through() {
        // Recorded on the twin (seed 3, calibrated, open phrase trial 2, its first 10.4 s: events
        // 1-10): string 1 plucked at 9.53 s, the fingertip's follow-through damping and
        // releasing it 17 ms later, which the audio node heard as a second pluck of string 1
        // 90 ms after the first.
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/open-string-1-follow-through.wav");
        let rec = guqin_core::wav::read_mono(&path).unwrap();
        let open = candidates(&Tuning::zheng_diao(), StringId::all().map(|s| (s, Articulation::Open)));
        let heard = Analyzer::analyse(open, &rec.samples);
        let strings: Vec<u8> = heard.iter().filter_map(|d| d.string).map(|s| s.number()).collect();
        assert_eq!(strings, vec![7, 6, 5, 4, 3, 5, 4, 3, 2, 1], "{heard:?}");
    }

    #[test]
    fn a_slide_is_heard_as_a_note_of_its_own_at_its_arrival_and_never_as_an_onset() {
        let schedule = crate::synthetic::sliding_note();
        let meant = crate::glide::Meant::of(&schedule.events[0]).unwrap();
        // 20 ms behind the score, streamed in 10 ms blocks.
        let x = crate::synthetic::string(|t| meant.hz(t - 0.5 - 0.02));
        let mut a = Analyzer::new(Listening::of_schedule(&schedule));
        let mut heard: Vec<Detection> = x.chunks(480).flat_map(|c| a.push(c)).collect();
        heard.extend(a.finish());
        let onsets: Vec<&Detection> = heard.iter().filter(|d| !d.slide).collect();
        let slides: Vec<&Detection> = heard.iter().filter(|d| d.slide).collect();
        assert_eq!(onsets.len(), 1, "one pluck, no onset at the slide: {heard:?}");
        assert_eq!(slides.len(), 1, "{heard:?}");
        let (pluck, slide) = (onsets[0], slides[0]);
        assert!((pluck.onset_s() - 0.5).abs() < 0.003, "{pluck:?}");
        assert_eq!(slide.string, pluck.string);
        assert!(cents(slide.f0, meant.target(0)).abs() < 2.0, "{slide:?}");
        let late_ms = (slide.onset_s() - 0.5 - meant.arrives(0)) * 1e3;
        assert!((late_ms - 20.0).abs() <= 6.0, "arrived {late_ms} ms after the score's arrival");
    }

    #[test]
    fn periodicity_tells_a_tone_from_noise() {
        let tone: Vec<f32> =
            (0..5760).map(|i| (2.0 * std::f64::consts::PI * 98.0 * i as f64 / 48_000.0).sin() as f32).collect();
        assert!(periodicity(&tone, 98.0, 30.0) > 0.99);
        assert!(periodicity(&tone, 98.0 * 1.5, 30.0) < 0.5, "a fifth away is not its period");
        let mut r = SeededRng::new(9);
        let noise: Vec<f32> = (0..5760).map(|_| r.normal() as f32).collect();
        assert!(periodicity(&noise, 98.0, 30.0) < 0.2);
        assert_eq!(periodicity(&tone, 0.0, 30.0), 0.0);
        assert_eq!(periodicity(&tone[..100], 98.0, 30.0), 0.0, "a window shorter than two periods says nothing");
    }
}
