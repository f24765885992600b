//! A sounding note's pitch over time, its f0 every `HOP_S`, two ways. `follow`, for a note among
//! others: its partials demodulated by the phase of the contour the score means, the heard
//! pitch read from how far their phase runs ahead of it (what the listening scores the left
//! hand's ornaments with). `track`, for a string sounding alone: the lag that best repeats the
//! signal over a window of a few periods (the difference function of YIN) near the expected
//! pitch, refined between samples, so that a glide is followed sample-accurately (what the
//! twin's own tests measure its strings with). Pure.

use std::f64::consts::PI;

use guqin_core::instrument::cents;
use realfft::num_complex::Complex64;

/// One f0 every this many seconds.
pub const HOP_S: f64 = 0.005;
/// The window holds this many periods of the expected pitch.
const PERIODS: f64 = 1.5;
/// The lag is searched this far either side of the expected pitch, cents.
const SEARCH_CENTS: f64 = 350.0;
/// A frame whose best lag leaves more than this share of its energy unrepeated is not pitched.
const APERIODIC_MAX: f64 = 0.25;

/// The f0 at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pitch {
    /// Seconds from the first sample.
    pub t: f64,
    pub f0_hz: f64,
    /// Share of the window's energy the period leaves unexplained (0: a perfect repetition).
    pub aperiodicity: f64,
}

/// The f0 of `x` (mono at `rate` Hz) at every `HOP_S` from `from_s` to `to_s`, searched near
/// `expected(t)` Hz. Frames without a clear period near it are left out.
pub fn track(x: &[f32], rate: f64, from_s: f64, to_s: f64, expected: impl Fn(f64) -> f64) -> Vec<Pitch> {
    let mut out = Vec::new();
    let steps = ((to_s - from_s) / HOP_S).floor().max(-1.0) as i64;
    for k in 0..=steps {
        let t = from_s + k as f64 * HOP_S;
        if let Some(p) = pitch_at(x, rate, t, expected(t)) {
            out.push(p);
        }
    }
    out
}

/// The f0 near `expected_hz` of the window of `x` centred on `t` s.
pub fn pitch_at(x: &[f32], rate: f64, t: f64, expected_hz: f64) -> Option<Pitch> {
    if !(expected_hz.is_finite() && expected_hz > 0.0) {
        return None;
    }
    let period = rate / expected_hz;
    let spread = 2f64.powf(SEARCH_CENTS / 1200.0);
    let (lo, hi) = ((period / spread).floor().max(2.0) as usize, (period * spread).ceil() as usize + 1);
    let w = (PERIODS * period).ceil() as usize;
    let centre = (t * rate).round() as i64;
    let reach = (w + hi).div_ceil(2) as i64 + 1;
    let (first, last) = (centre - reach, centre + reach);
    if first < 0 || last as usize >= x.len() {
        return None;
    }
    // Each lag compares two windows whose midpoint is t, so a glide is measured where it is.
    let diff = |lag: usize| -> f64 {
        let a = (centre - ((w + lag) / 2) as i64) as usize;
        x[a..a + w].iter().zip(&x[a + lag..a + lag + w]).map(|(p, q)| f64::from(p - q).powi(2)).sum()
    };
    let a = (centre - (w / 2) as i64) as usize;
    let energy: f64 = x[a..a + w].iter().map(|v| f64::from(*v).powi(2)).sum();
    if energy <= 1e-18 {
        return None;
    }
    let (best, d) = (lo..=hi).map(|lag| (lag, diff(lag))).min_by(|a, b| a.1.total_cmp(&b.1))?;
    if best == lo || best == hi {
        // At the edge of the search: the period is not there.
        return None;
    }
    let aperiodicity = d / (2.0 * energy);
    if aperiodicity > APERIODIC_MAX {
        return None;
    }
    // The minimum between samples: a parabola through the best lag and its neighbours.
    let (a, b, c) = (diff(best - 1), d, diff(best + 1));
    let den = a - 2.0 * b + c;
    let shift = if den > 0.0 { (0.5 * (a - c) / den).clamp(-0.5, 0.5) } else { 0.0 };
    Some(Pitch { t, f0_hz: rate / (best as f64 + shift), aperiodicity })
}

/// `follow`'s window (Blackman-Harris, its main lobe 4 / this wide either side, its side lobes
/// under -92 dB), s: another string's partial beating inside the main lobe would sway the
/// phase read by as much as the beat is fast, so the lobe is kept narrow, and the window short
/// enough for a slide's or a vibrato's departures to be followed.
pub const FOLLOW_WINDOW_S: f64 = 0.1;
/// `follow` reads the phase's advance over this span, s (its departures from the intended
/// contour must stay under 1 / (2 k span) Hz on partial k).
const FOLLOW_SPAN_S: f64 = 0.01;
/// Another note's partial within this many window-widths' reciprocal (Hz) of one of the note's
/// leaks through the window's main lobe enough to sway its phase (30 Hz away: -65 dB).
const BESIDE: f64 = 4.0;
/// `follow` demodulates again around what it heard this many times, so that what the window
/// smoothed of a large departure (a slide late, a sway the score did not ask for) is taken up.
const FOLLOW_PASSES: usize = 3;
/// The partials `follow` demodulates.
const FOLLOW_PARTIALS: usize = 6;
/// A frame whose partials near the intended contour hold less than this share of the window's
/// energy is not the note's (it has died, or another string drowns it).
const FOLLOW_SHARE_MIN: f64 = 0.1;
/// Another note's partial beside one of the note's is taken out before the note is followed:
/// estimated as a slowly changing amplitude at a fixed frequency through this window
/// (Blackman-Harris), long, so that its main lobe (4 / this wide either side) holds the other
/// partial and none of the note's, which lie further off or move with the contour.
const TAKE_OUT_WINDOW_S: f64 = 0.5;
/// The estimate runs on the signal turned down by the other partial and summed in blocks this
/// long (a box whose response is flat near the partial), every `TAKE_OUT_HOP_BLOCKS` blocks.
const TAKE_OUT_BLOCK_S: f64 = 0.001;
const TAKE_OUT_HOP_BLOCKS: usize = 5;
/// The other notes' partials considered, from the first.
const TAKE_OUT_PARTIALS: usize = 16;
/// A string may be this share off the pitch the score gives it (30 cents), and the partials
/// taken out are sought that far about their nominal frequencies.
const OUT_OF_TUNE: f64 = 0.018;
/// Where the note's partial comes within the estimate's main lobe of the other's, the estimate
/// holds both: there the other is carried on as what a string ringing freely does (one
/// frequency, an exponential decay), fitted to its estimate over this long beside the stretch.
const TAKE_OUT_MODEL_S: f64 = 1.0;
/// ...where the fit leaves no more than this share of the estimate's amplitude (RMS) unexplained.
const FREE_MISFIT: f64 = 0.1;
/// How many times each one's frequency is refined from its estimate's phase before it is taken
/// out: the score gives the other string's nominal pitch, and it may be off it, and inharmonic.
const TAKE_OUT_REFINE: usize = 2;

/// Whether a note at `other` Hz leaves `follow` no partial of a note at `note` Hz to read: each
/// of its partials lies so near one of the other's that taking that one out takes it too (a
/// unison, or an octave below it).
pub fn masks(other: f64, note: f64) -> bool {
    (1..=FOLLOW_PARTIALS).all(|k| {
        (1..=TAKE_OUT_PARTIALS).any(|j| (k as f64 * note - j as f64 * other).abs() < BESIDE / TAKE_OUT_WINDOW_S)
    })
}

/// The f0 of a note plucked at `pluck_s` and meant to follow `intended(t)` Hz, every `HOP_S`
/// from `from_s` to `to_s`:
/// each of its first partials is demodulated by the intended contour's own phase, so that only
/// the heard pitch's departure from it is left (a few Hz, read from the phase's advance), and
/// the partials of other strings ringing, which do not follow the contour, average out over
/// the window. Another note's partial beside one of the note's (`others`: from when and until
/// when, s, and at what fundamental, Hz, something else may be ringing) would sway its phase
/// with their beat: it is taken out first (`Cleaned`), and where the note's partial came so
/// near it that the estimate held both and no free string's could take its place, the note's
/// partials beside it are not read. Frames where the note is not there are left out.
pub fn follow(
    x: &[f32],
    rate: f64,
    pluck_s: f64,
    (from_s, to_s): (f64, f64),
    intended: impl Fn(f64) -> f64,
    others: &[(f64, f64, f64)],
) -> Vec<Pitch> {
    let clean = Cleaned::of(x, rate, pluck_s, (from_s, to_s), &intended, others);
    let mut heard = demodulated(&clean, rate, from_s, to_s, &intended);
    for _ in 1..FOLLOW_PASSES {
        if heard.is_empty() {
            break;
        }
        // What was heard, as a ratio to what was meant: linear between frames, held beyond.
        let ratio: Vec<(f64, f64)> = heard.iter().map(|p| (p.t, p.f0_hz / intended(p.t))).collect();
        let around = |t: f64| {
            let i = ratio.partition_point(|r| r.0 <= t);
            let r = match (i.checked_sub(1).map(|j| ratio[j]), ratio.get(i)) {
                (Some(a), Some(b)) => a.1 + (b.1 - a.1) * (t - a.0) / (b.0 - a.0),
                (Some(a), None) => a.1,
                (None, b) => b.map_or(1.0, |b| b.1),
            };
            intended(t) * r
        };
        heard = demodulated(&clean, rate, from_s, to_s, &around);
    }
    heard
}

/// The stretch of a signal a note is followed over, with the other notes' partials that lie
/// beside the note's taken out.
struct Cleaned {
    /// The signal's samples from `first` on.
    x: Vec<f32>,
    first: i64,
    /// Where a partial was taken out by an estimate that held the note's too (no free string's
    /// could take its place): from, until (s) and Hz.
    unsure: Vec<(f64, f64, f64)>,
}

impl Cleaned {
    /// `x` about `span` (s), without each partial of `others` that comes beside one of the
    /// note's (plucked at `pluck` s, meant to follow `intended`) there.
    fn of(
        x: &[f32],
        rate: f64,
        pluck: f64,
        span: (f64, f64),
        intended: &dyn Fn(f64) -> f64,
        others: &[(f64, f64, f64)],
    ) -> Self {
        let reach = ((FOLLOW_WINDOW_S + FOLLOW_SPAN_S + TAKE_OUT_WINDOW_S) * rate / 2.0).ceil() as i64 + 1;
        // Before the note, far enough back for a model of what rings into it.
        let back = reach + ((FOLLOW_WINDOW_S + TAKE_OUT_WINDOW_S + TAKE_OUT_MODEL_S) * rate).ceil() as i64;
        let first = ((span.0 * rate).floor() as i64 - back).max(0);
        let last = ((span.1 * rate).ceil() as i64 + reach).min(x.len() as i64 - 1);
        let mut clean = Cleaned { x: Vec::new(), first, unsure: Vec::new() };
        if last < first {
            return clean;
        }
        clean.x = x[first as usize..=last as usize].to_vec();
        let steps = ((span.1 - pluck) / HOP_S).floor().max(-1.0) as i64;
        let note: Vec<(f64, f64)> = (0..=steps).map(|k| pluck + k as f64 * HOP_S).map(|t| (t, intended(t))).collect();
        // When one of the note's partials is within `within` Hz of `hz`.
        let near = |hz: f64, within: f64, n: &(f64, f64)| {
            (1..=FOLLOW_PARTIALS).any(|k| (k as f64 * n.1 - hz).abs() < within && k as f64 * n.1 < 0.45 * rate)
        };
        for &(a, b, f) in others {
            for j in 1..=TAKE_OUT_PARTIALS {
                let hz = j as f64 * f;
                // The other string may be a few cents off its pitch, and inharmonic.
                let off = OUT_OF_TUNE * hz;
                let during = |n: &&(f64, f64)| a <= n.0 && n.0 < b && n.0 >= span.0;
                if !note.iter().filter(during).any(|n| near(hz, BESIDE / FOLLOW_WINDOW_S + off, n)) {
                    continue;
                }
                // Where another note with a partial inside the estimate's reach begins or ends
                // (the two beat there and not beyond): a free string's model is fitted between.
                let mut edges: Vec<f64> = others
                    .iter()
                    .filter(|o| {
                        (1..=TAKE_OUT_PARTIALS).any(|i| (i as f64 * o.2 - hz).abs() < BESIDE / TAKE_OUT_WINDOW_S + off)
                    })
                    .flat_map(|o| [o.0, o.1])
                    .filter(|t| t.is_finite())
                    .collect();
                edges.sort_by(f64::total_cmp);
                // The note's pluck is broadband: an estimate through it holds the note too.
                let close: Vec<f64> = std::iter::once(pluck)
                    .chain(note.iter().filter(|n| near(hz, BESIDE / TAKE_OUT_WINDOW_S + off, n)).map(|n| n.0))
                    .collect();
                if let Some((hz, unmodelled)) = clean.take_out(rate, (a, b), hz, &close, &edges) {
                    clean.unsure.extend(unmodelled.into_iter().map(|(from, until)| (from, until, hz)));
                }
            }
        }
        clean
    }

    /// Takes out the partial near `hz` that sounds from `during.0` until `during.1` s: its
    /// amplitude and phase through `TAKE_OUT_WINDOW_S` about each instant, its frequency
    /// refined from how its phase runs. About the instants `close` (s), where the note's partial
    /// lies within that estimate's reach, the partial is carried on as a free string's from
    /// beside them. The frequency taken out and the stretches (s) where that could not be done
    /// and the estimate holds the note's partial too; none where the partial sounds too briefly
    /// here to be estimated.
    fn take_out(
        &mut self,
        rate: f64,
        during: (f64, f64),
        hz: f64,
        close: &[f64],
        edges: &[f64],
    ) -> Option<(f64, Vec<(f64, f64)>)> {
        let block = (TAKE_OUT_BLOCK_S * rate).round().max(1.0) as usize;
        let len = self.x.len() as i64;
        let n0 = ((during.0 * rate).ceil() as i64 - self.first).clamp(0, len) as usize;
        let n1 = ((during.1 * rate).floor().min(1e15) as i64 - self.first).clamp(0, len) as usize;
        let blocks = n1.saturating_sub(n0) / block;
        let half = (TAKE_OUT_WINDOW_S / TAKE_OUT_BLOCK_S / 2.0).round() as usize;
        if blocks < 2 * TAKE_OUT_HOP_BLOCKS + 1 {
            return None;
        }
        let window = blackman_harris(half);
        // The partial's phase `i` samples from n0, and its advance per sample, as rotators
        // (a rotator is exact enough over a block).
        let phase = |hz: f64, i: usize| {
            let (sin, cos) = (2.0 * PI * (hz * i as f64 / rate).fract()).sin_cos();
            (cos, sin)
        };
        // The partial's complex amplitude (at the phase of `hz` counted from n0) at the centre of
        // every `TAKE_OUT_HOP_BLOCKS`-th block.
        let estimate = |hz: f64| -> Vec<(f64, (f64, f64))> {
            let step = phase(hz, 1);
            let sums: Vec<(f64, f64)> = (0..blocks)
                .map(|m| {
                    let (mut re, mut im) = (0.0, 0.0);
                    let mut p = phase(hz, m * block);
                    for n in n0 + m * block..n0 + (m + 1) * block {
                        let v = f64::from(self.x[n]);
                        (re, im) = (re + v * p.0, im - v * p.1);
                        p = (p.0 * step.0 - p.1 * step.1, p.0 * step.1 + p.1 * step.0);
                    }
                    (re, im)
                })
                .collect();
            (0..blocks)
                .step_by(TAKE_OUT_HOP_BLOCKS)
                .map(|m| {
                    let (lo, hi) = (m.saturating_sub(half), (m + half).min(blocks - 1));
                    let (mut re, mut im, mut norm) = (0.0, 0.0, 0.0);
                    for (i, s) in sums.iter().enumerate().take(hi + 1).skip(lo) {
                        let w = window[i + half - m];
                        (re, im, norm) = (re + w * s.0, im + w * s.1, norm + w);
                    }
                    let scale = 2.0 / (norm * block as f64);
                    (n0 as f64 + (m as f64 + 0.5) * block as f64, (re * scale, im * scale))
                })
                .collect()
        };
        // No further than the string can be off its pitch: beyond, the estimate has found
        // another partial (the note's, louder).
        let (nominal, off) = (hz, OUT_OF_TUNE * hz + 1.0);
        // Which estimates hold nothing of the note's partial: none beside it through their
        // window, and their window not cut short by more than half a side by where the partial
        // begins or ends here (a window cut short lets partials further off in).
        let seconds = |i: f64| (i + self.first as f64) / rate;
        let edge = TAKE_OUT_WINDOW_S * rate / 4.0;
        let clear = |at: f64| {
            if at - (n0 as f64) < edge || (n1 as f64) - at < edge {
                return false;
            }
            let t = seconds(at);
            let i = close.partition_point(|c| *c < t - TAKE_OUT_WINDOW_S / 2.0);
            close.get(i).is_none_or(|c| *c > t + TAKE_OUT_WINDOW_S / 2.0)
        };
        let mut hz = hz;
        for _ in 0..TAKE_OUT_REFINE {
            let e = estimate(hz);
            let both = |w: &&[(f64, (f64, f64))]| clear(w[0].0) && clear(w[1].0);
            let pairs: Vec<&[(f64, (f64, f64))]> = e.windows(2).filter(both).collect();
            let pairs = if pairs.is_empty() { e.windows(2).collect() } else { pairs };
            let (re, im) = pairs.iter().fold((0.0, 0.0), |(re, im), w| {
                let (a, b) = (w[0].1, w[1].1);
                (re + a.0 * b.0 + a.1 * b.1, im + a.0 * b.1 - a.1 * b.0)
            });
            hz = (hz + im.atan2(re) / (2.0 * PI) * rate / (e[1].0 - e[0].0)).clamp(nominal - off, nominal + off);
        }
        let mut e = estimate(hz);
        let step = phase(hz, 1);
        let clean: Vec<bool> = e.iter().map(|p| clear(p.0)).collect();
        let mut unmodelled = Vec::new();
        let mut i = 0;
        while i < e.len() {
            if clean[i] {
                i += 1;
                continue;
            }
            let run = i..(i..e.len()).find(|&k| clean[k]).unwrap_or(e.len());
            let reach = (TAKE_OUT_MODEL_S / (TAKE_OUT_HOP_BLOCKS as f64 * TAKE_OUT_BLOCK_S)).round() as usize;
            // Beside the run, no further than the window's reach from another note's beginning
            // or end.
            let (starts, ends) = (seconds(e[run.start].0), seconds(e[run.end - 1].0));
            let since =
                edges.iter().rev().find(|t| **t < starts).map_or(f64::NEG_INFINITY, |t| t + TAKE_OUT_WINDOW_S / 2.0);
            let until = edges.iter().find(|t| **t > ends).map_or(f64::INFINITY, |t| t - TAKE_OUT_WINDOW_S / 2.0);
            let within = |k: &usize| (since..=until).contains(&seconds(e[*k].0));
            let side = |r: std::ops::Range<usize>| {
                let k: Vec<usize> = r.filter(within).collect();
                k.first().map_or(0..0, |a| *a..k[k.len() - 1] + 1)
            };
            let before = side(run.start.saturating_sub(reach)..run.start);
            let after = side(run.end..(run.end + reach).min(e.len()));
            // Failing that, beside the run however near another note's edge.
            let near_edge = [run.start.saturating_sub(reach)..run.start, run.end..(run.end + reach).min(e.len())];
            // What rings in the run, the note's partial with the other's where they meet: a
            // model's error is weighed against the louder of that and what it was fitted to.
            let within_run =
                (e[run.clone()].iter().map(|p| p.1.0 * p.1.0 + p.1.1 * p.1.1).sum::<f64>() / run.len() as f64).sqrt();
            let model = [before, after].into_iter().chain(near_edge).find_map(|side| free(&e[side], within_run));
            match model {
                Some(m) => {
                    for p in &mut e[run.clone()] {
                        p.1 = m(p.0);
                    }
                }
                None => unmodelled.push((seconds(e[run.start].0), seconds(e[run.end - 1].0))),
            }
            i = run.end;
        }
        let (mut k, mut p) = (0, (1.0, 0.0));
        for n in n0..n1 {
            if (n - n0).is_multiple_of(block) {
                p = phase(hz, n - n0);
            }
            let at = n as f64;
            while k + 2 < e.len() && e[k + 1].0 <= at {
                k += 1;
            }
            let (a, b) = (e[k], e[k + 1]);
            let s = ((at - a.0) / (b.0 - a.0)).clamp(0.0, 1.0);
            let (re, im) = (a.1.0 + s * (b.1.0 - a.1.0), a.1.1 + s * (b.1.1 - a.1.1));
            self.x[n] -= (re * p.0 - im * p.1) as f32;
            p = (p.0 * step.0 - p.1 * step.1, p.0 * step.1 + p.1 * step.0);
        }
        Some((hz, unmodelled))
    }
}

/// What rings freely through `estimates` (where, in samples, evenly spaced, and the complex
/// amplitude there): one partial (one frequency, an exponential decay: least squares on the log
/// of the amplitude and on the phase, weighted by the amplitude) or, where that leaves too much
/// unexplained, two beating inside the estimate's window (two strings' partials a few Hz apart:
/// Prony's linear prediction), as the complex amplitude at any sample. None for too few
/// estimates, or where neither fits within `FREE_MISFIT`.
fn free(estimates: &[(f64, (f64, f64))], against: f64) -> Option<impl Fn(f64) -> (f64, f64) + use<>> {
    const FEWEST: usize = 10;
    if estimates.len() < FEWEST {
        return None;
    }
    let (origin, spacing) = (estimates[0].0, estimates[1].0 - estimates[0].0);
    let c: Vec<Complex64> = estimates.iter().map(|&(_, (re, im))| Complex64::new(re, im)).collect();
    // Components (amplitude at the first estimate, growth per estimate's spacing, complex).
    let held = (c.iter().map(|v| v.norm_sqr()).sum::<f64>() / c.len() as f64).sqrt();
    let misfit = |parts: &[(Complex64, Complex64)]| {
        let at = |n: f64| parts.iter().map(|(a, s)| a * (s * n).exp()).sum::<Complex64>();
        let missed: f64 = c.iter().enumerate().map(|(n, v)| (v - at(n as f64)).norm_sqr()).sum();
        (missed / c.len() as f64).sqrt() / held.max(against)
    };
    let (parts, m) = [one_partial(&c), two_partials(&c)]
        .into_iter()
        .flatten()
        .map(|p| {
            let m = misfit(&p);
            (p, m)
        })
        .min_by(|a, b| a.1.total_cmp(&b.1))?;
    // Two partials cancelling each other to fit would part on the way out of the window.
    let loudest = c.iter().map(|v| v.norm()).fold(0.0, f64::max);
    let within = |v: f64, bound: f64| v.is_finite() && v <= bound;
    if !within(m, FREE_MISFIT) || parts.iter().any(|(a, _)| !within(a.norm(), 2.0 * loudest)) {
        return None;
    }
    // Carried back before what it was fitted to, a decay grows: no louder than it was heard.
    Some(move |at: f64| {
        let n = (at - origin) / spacing;
        let v = parts.iter().map(|(a, s)| a * (s * n).exp()).sum::<Complex64>();
        let v = if v.norm() > 2.0 * loudest { v * (2.0 * loudest / v.norm()) } else { v };
        (v.re, v.im)
    })
}

/// The one decaying partial that fits `c` best, as `free`'s components.
fn one_partial(c: &[Complex64]) -> Option<Vec<(Complex64, Complex64)>> {
    let (mut phase, mut last): (f64, Option<f64>) = (0.0, None);
    let points: Vec<(f64, f64, f64, f64)> = c
        .iter()
        .enumerate()
        .map(|(n, v)| {
            let angle = v.arg();
            // Unwrapped: a free partial's phase here turns slowly.
            phase = match last {
                None => angle,
                Some(was) => phase + (angle - was + PI).rem_euclid(2.0 * PI) - PI,
            };
            last = Some(angle);
            (n as f64, v.norm().max(1e-30).ln(), phase, v.norm())
        })
        .collect();
    let line = |y: fn(&(f64, f64, f64, f64)) -> f64| {
        let (mut sw, mut st, mut sy, mut stt, mut sty) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for p in &points {
            let (w, t, v) = (p.3, p.0, y(p));
            (sw, st, sy, stt, sty) = (sw + w, st + w * t, sy + w * v, stt + w * t * t, sty + w * t * v);
        }
        let det = sw * stt - st * st;
        (det > 0.0).then(|| {
            let slope = (sw * sty - st * sy) / det;
            ((sy - slope * st) / sw, slope)
        })
    };
    let (level, decay) = line(|p| p.1)?;
    let (start, turn) = line(|p| p.2)?;
    // A free string does not grow louder.
    Some(vec![(Complex64::from_polar(level.exp(), start), Complex64::new(decay.min(0.0), turn))])
}

/// The two decaying partials that fit `c` best (Prony: the linear prediction
/// c[n] = p c[n-1] + q c[n-2] in least squares, its roots the partials' growth per step, then
/// their amplitudes in least squares), as `free`'s components.
fn two_partials(c: &[Complex64]) -> Option<Vec<(Complex64, Complex64)>> {
    // Least squares of two complex unknowns: the normal equations, by Cramer's rule.
    let solve = |rows: &mut dyn Iterator<Item = ([Complex64; 2], Complex64)>| {
        let (mut g, mut r) = ([[Complex64::new(0.0, 0.0); 2]; 2], [Complex64::new(0.0, 0.0); 2]);
        for (u, y) in rows {
            for i in 0..2 {
                for j in 0..2 {
                    g[i][j] += u[i].conj() * u[j];
                }
                r[i] += u[i].conj() * y;
            }
        }
        let det = g[0][0] * g[1][1] - g[0][1] * g[1][0];
        (det.norm() > 1e-30 * (g[0][0].norm() * g[1][1].norm()).max(1e-300))
            .then(|| [(r[0] * g[1][1] - g[0][1] * r[1]) / det, (g[0][0] * r[1] - g[1][0] * r[0]) / det])
    };
    let [p, q] = solve(&mut (2..c.len()).map(|n| ([c[n - 1], c[n - 2]], c[n])))?;
    let root = (p * p + 4.0 * q).sqrt();
    // Neither grows louder.
    let z = [(p + root) / 2.0, (p - root) / 2.0].map(|z| if z.norm() > 1.0 { z / z.norm() } else { z });
    if z.iter().any(|z| z.norm() < 1e-6) {
        return None;
    }
    let s = z.map(|z| z.ln());
    let [a, b] =
        solve(&mut c.iter().enumerate().map(|(n, v)| ([(s[0] * n as f64).exp(), (s[1] * n as f64).exp()], *v)))?;
    Some(vec![(a, s[0]), (b, s[1])])
}

/// One pass of `follow`: the departures from `intended` in `clean`.
fn demodulated(clean: &Cleaned, rate: f64, from_s: f64, to_s: f64, intended: &dyn Fn(f64) -> f64) -> Vec<Pitch> {
    let x = &clean.x;
    let half = (FOLLOW_WINDOW_S * rate / 2.0).round() as i64;
    let lead = half + (FOLLOW_SPAN_S * rate / 2.0).round() as i64 + 1;
    let first = ((from_s * rate).floor() as i64 - lead).max(clean.first);
    let last = ((to_s * rate).ceil() as i64 + lead).min(clean.first + x.len() as i64 - 1);
    if last <= first + 2 * lead {
        return Vec::new();
    }
    let at = |n: i64| f64::from(x[(n - clean.first) as usize]);
    // Each partial of the signal turned down by the intended phase, sample by sample from
    // `first`: what follows the intended contour is left near 0 Hz.
    let len = (last - first + 1) as usize;
    let mut base = vec![vec![(0.0, 0.0); len]; FOLLOW_PARTIALS];
    let mut cycles = 0.0f64;
    for i in 0..len {
        let n = first + i as i64;
        let turn = -2.0 * std::f64::consts::PI * cycles;
        let (step, mut p) = ((turn.cos(), turn.sin()), (1.0, 0.0));
        let v = at(n);
        for b in &mut base {
            p = (p.0 * step.0 - p.1 * step.1, p.0 * step.1 + p.1 * step.0);
            b[i] = (v * p.0, v * p.1);
        }
        cycles = (cycles + intended(n as f64 / rate) / rate).fract();
    }
    let window = blackman_harris(half as usize);
    let norm: f64 = window.iter().sum();
    // Partial k (from 1) of the window centred on index c, demodulated.
    let baseband = |c: i64, k: usize| -> (f64, f64) {
        let b = &base[k - 1][(c - half) as usize..=(c + half) as usize];
        let (re, im) = b.iter().zip(&window).fold((0.0, 0.0), |(re, im), (v, w)| (re + w * v.0, im + w * v.1));
        (re / norm, im / norm)
    };
    let span = (FOLLOW_SPAN_S * rate / 2.0).round() as i64;
    let mut out = Vec::new();
    let steps = ((to_s - from_s) / HOP_S).floor().max(-1.0) as i64;
    for step in 0..=steps {
        let t = from_s + step as f64 * HOP_S;
        let c = (t * rate).round() as i64 - first;
        if c - span - half < 0 || c + span + half >= len as i64 {
            continue;
        }
        let f = intended(t);
        let energy = (-half..=half).zip(&window).map(|(d, w)| w * at(first + c + d).powi(2)).sum::<f64>() / norm;
        if !(f.is_finite() && f > 0.0) || energy <= 1e-18 {
            continue;
        }
        let (mut held, mut sum, mut weights) = (0.0, 0.0, 0.0);
        for k in (1..=FOLLOW_PARTIALS).filter(|k| (*k as f64 * f) < 0.45 * rate) {
            let (a, b) = (baseband(c - span, k), baseband(c + span, k));
            let power = (a.0 * a.0 + a.1 * a.1 + b.0 * b.0 + b.1 * b.1) / 2.0;
            held += 2.0 * power;
            // So near a partial whose estimate held the note's too that it went out with it:
            // not read there.
            let unsure = |o: &&(f64, f64, f64)| o.0 <= t && t < o.1;
            if clean.unsure.iter().filter(unsure).any(|o| (k as f64 * f - o.2).abs() < BESIDE / TAKE_OUT_WINDOW_S) {
                continue;
            }
            // The phase advanced over the span beyond the intended one, in cycles of partial k.
            let (re, im) = (b.0 * a.0 + b.1 * a.1, b.1 * a.0 - b.0 * a.1);
            let departure = im.atan2(re) / (2.0 * std::f64::consts::PI) / (2.0 * span as f64 / rate) / k as f64;
            sum += power * departure;
            weights += power;
        }
        let share = held / energy;
        // A note whose every partial lies beside another's (a unison with a string still
        // ringing) is masked: left out, as a note not heard is.
        if weights <= 0.0 || share < FOLLOW_SHARE_MIN {
            continue;
        }
        out.push(Pitch { t, f0_hz: f + sum / weights, aperiodicity: 1.0 - share.min(1.0) });
    }
    out
}

/// The 4-term Blackman-Harris window of `2 half + 1` samples (side lobes under -92 dB).
fn blackman_harris(half: usize) -> Vec<f64> {
    (0..=2 * half)
        .map(|n| {
            let a = 2.0 * PI * n as f64 / (2 * half) as f64;
            0.35875 - 0.48829 * a.cos() + 0.14128 * (2.0 * a).cos() - 0.01168 * (3.0 * a).cos()
        })
        .collect()
}

/// The swing of a contour about its mean, in cents of `reference`: the sine (and a constant)
/// that fits it best in least squares, its rate searched from `rates.0` to `rates.1` Hz, as
/// (rate Hz, peak-to-peak width cents). A fit rather than a count of crossings, so that frames
/// left out or a noisy frame do not add or drop a cycle.
pub fn vibrato(contour: &[Pitch], reference: f64, rates: (f64, f64)) -> Option<(f64, f64)> {
    if contour.len() < 8 || !(rates.0 > 0.0 && rates.1 >= rates.0) {
        return None;
    }
    let c: Vec<(f64, f64)> = contour.iter().map(|p| (p.t, cents(p.f0_hz, reference))).collect();
    let n = c.len() as f64;
    let mean = c.iter().map(|p| p.1).sum::<f64>() / n;
    let fit = |rate: f64| -> (f64, f64) {
        // The normal equations of a sin + b cos on the mean-removed contour.
        let w = 2.0 * std::f64::consts::PI * rate;
        let (mut ss, mut cc, mut sc, mut ys, mut yc) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for (t, y) in &c {
            let (sn, cs) = (w * t).sin_cos();
            let y = y - mean;
            (ss, cc, sc, ys, yc) = (ss + sn * sn, cc + cs * cs, sc + sn * cs, ys + y * sn, yc + y * cs);
        }
        let det = ss * cc - sc * sc;
        if det.abs() < 1e-12 {
            return (0.0, 0.0);
        }
        let (a, b) = ((ys * cc - yc * sc) / det, (yc * ss - ys * sc) / det);
        // The share of the swing's energy the sine explains, and its amplitude.
        (a * ys + b * yc, a.hypot(b))
    };
    let steps = ((rates.1 - rates.0) / 0.01).ceil() as usize;
    let (rate, (_, amplitude)) =
        (0..=steps).map(|k| rates.0 + k as f64 * 0.01).map(|r| (r, fit(r))).max_by(|a, b| a.1.0.total_cmp(&b.1.0))?;
    Some((rate, 2.0 * amplitude))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    const RATE: f64 = 48_000.0;

    /// Six decaying partials whose f0 follows `f0(t)`, integrated in phase sample by sample.
    fn synth(secs: f64, f0: impl Fn(f64) -> f64) -> Vec<f32> {
        let mut phase = 0.0;
        (0..(secs * RATE) as usize)
            .map(|i| {
                let t = i as f64 / RATE;
                phase += 2.0 * PI * f0(t) / RATE;
                let v: f64 = (1..=6).map(|k| (k as f64 * phase).sin() / k as f64).sum();
                (0.2 * v * (-t).exp()) as f32
            })
            .collect()
    }

    #[test]
    fn a_known_glide_is_followed_within_a_few_cents_at_every_instant() {
        // Hui 10 to hui 9 of a 110 Hz string in 0.15 s (minimum jerk), held either side.
        let (a, b) = (110.0 * 4.0 / 3.0, 110.0 * 1.5);
        let ease = |s: f64| {
            let s = s.clamp(0.0, 1.0);
            s * s * s * (10.0 + s * (-15.0 + 6.0 * s))
        };
        let f0 = move |t: f64| a + (b - a) * ease((t - 0.3) / 0.15);
        let x = synth(0.8, f0);
        let contour = track(&x, RATE, 0.05, 0.75, f0);
        assert!(contour.len() >= 139, "{} of 141 frames pitched", contour.len());
        let (worst, when) = contour
            .iter()
            .map(|p| (cents(p.f0_hz, f0(p.t)).abs(), p.t))
            .fold((0.0, 0.0), |a, b| if b.0 > a.0 { b } else { a });
        eprintln!("worst {worst:.2} cents at {when:.3} s");
        assert!(worst < 5.0, "worst {worst:.2} cents at {when:.3} s");
    }

    #[test]
    fn vibrato_rate_and_width_are_measured() {
        let f0 = |t: f64| 200.0 * 2f64.powf(25.0 / 1200.0 * (2.0 * PI * 5.0 * t).sin());
        let x = synth(1.2, f0);
        let contour = track(&x, RATE, 0.1, 1.1, |_| 200.0);
        let (rate, width) = vibrato(&contour, 200.0, (2.5, 10.0)).unwrap();
        assert!((rate - 5.0).abs() < 0.1, "rate {rate}");
        assert!((width - 50.0).abs() < 2.0, "width {width}");
    }

    /// The worst error of `contour` against `truth`, cents, and when.
    fn worst(contour: &[Pitch], truth: impl Fn(f64) -> f64) -> (f64, f64) {
        contour
            .iter()
            .map(|p| (cents(p.f0_hz, truth(p.t)).abs(), p.t))
            .fold((0.0, 0.0), |a, b| if b.0 > a.0 { b } else { a })
    }

    #[test]
    fn followed_against_what_was_meant_the_heard_pitch_is_measured_not_the_intended() {
        // Meant: hui 10 to hui 9 of a 110 Hz string at 0.3 s in 0.15 s. Heard: 30 ms late,
        // 15 cents sharp, with a 5 Hz sway of 20 cents the score did not ask for.
        let (a, b) = (110.0 * 4.0 / 3.0, 110.0 * 1.5);
        let glide = move |t: f64, at: f64| {
            let s = ((t - at) / 0.15).clamp(0.0, 1.0);
            a + (b - a) * s * s * s * (10.0 + s * (-15.0 + 6.0 * s))
        };
        let meant = move |t: f64| glide(t, 0.3);
        let heard = move |t: f64| glide(t, 0.33) * 2f64.powf((15.0 + 10.0 * (2.0 * PI * 5.0 * t).sin()) / 1200.0);
        let x = synth(0.9, heard);
        let contour = follow(&x, RATE, 0.0, (0.05, 0.8), meant, &[]);
        assert!(contour.len() >= 148, "{} of 151 frames", contour.len());
        let (worst, when) = worst(&contour, heard);
        assert!(worst < 3.0, "worst {worst:.2} cents at {when:.3} s");
    }

    #[test]
    fn another_string_ringing_louder_is_not_followed() {
        // The note glides from 146.7 to 165 Hz; the open string below it (130.8 Hz, twice as
        // loud) rings through, its partials among the glide's.
        let meant = |t: f64| 146.7 * 2f64.powf(200.0 / 1200.0 * ((t - 0.3) / 0.2).clamp(0.0, 1.0));
        let note = synth(1.0, meant);
        let other = synth(1.0, |_| 130.8);
        let x: Vec<f32> = note.iter().zip(&other).map(|(a, b)| a + 2.0 * b).collect();
        let contour = follow(&x, RATE, 0.0, (0.05, 0.9), meant, &[(0.0, 1.0, 130.8)]);
        assert!(contour.len() >= 150, "{} of 171 frames", contour.len());
        let (worst, when) = worst(&contour, meant);
        assert!(worst < 5.0, "worst {worst:.2} cents at {when:.3} s");
    }

    /// A string plucked at `start` s ringing freely at `f0` Hz: `count` partials, inharmonic as
    /// the twin's are, the higher decaying faster.
    fn ringing(secs: f64, start: f64, f0: f64, count: usize) -> Vec<f32> {
        (0..(secs * RATE) as usize)
            .map(|i| {
                let t = i as f64 / RATE - start;
                if t < 0.0 {
                    return 0.0;
                }
                let v: f64 = (1..=count)
                    .map(|k| {
                        let (k, hz) = (k as f64, k as f64 * f0 * (1.0 + 4e-5 * (k * k) as f64).sqrt());
                        (2.0 * PI * hz * t + k).sin() / k * (-(0.6 + 0.002 * hz) * t).exp()
                    })
                    .sum();
                0.2 * v as f32
            })
            .collect()
    }

    /// `note` begun `start` s into the signal.
    fn plucked_at(start: f64, note: Vec<f32>) -> Vec<f32> {
        std::iter::repeat_n(0.0, (start * RATE) as usize).chain(note).collect()
    }

    /// `contour` heard over at least 220 of its 241 frames, within 1 cent RMS of `truth` and 5
    /// cents at worst.
    fn within_a_cent_rms(contour: &[Pitch], truth: impl Fn(f64) -> f64 + Copy) {
        assert!(contour.len() >= 220, "{} of 241 frames", contour.len());
        let (rms, (worst, when)) = (rms(contour, truth), worst(contour, truth));
        eprintln!("rms {rms:.2}, worst {worst:.2} cents at {when:.3} s over {} frames", contour.len());
        assert!(rms < 1.0 && worst < 5.0, "rms {rms:.2}, worst {worst:.2} cents at {when:.3} s");
    }

    /// The RMS error of `contour` against `truth`, cents.
    fn rms(contour: &[Pitch], truth: impl Fn(f64) -> f64) -> f64 {
        let sum: f64 = contour.iter().map(|p| cents(p.f0_hz, truth(p.t)).powi(2)).sum();
        (sum / contour.len() as f64).sqrt()
    }

    #[test]
    fn strings_ringing_beside_every_partial_are_taken_out_before_the_note_is_followed() {
        // A yin on 176.4 Hz, plucked at 1 s, under strings 7 and 5 (148.1 and 111.1 Hz, a few
        // cents off the pitch the score gives them, twice as loud, eight partials each, plucked
        // before it): each of the note's first five partials lies within 40 Hz of one of
        // theirs, its sixth beats with string 7's seventh.
        let meant = |t: f64| 176.4 * 2f64.powf(10.0 / 1200.0 * (2.0 * PI * 5.5 * (t - 1.0)).sin());
        let note = plucked_at(1.0, synth(1.5, |t| meant(t + 1.0)));
        let (seven, five) = (ringing(2.5, 0.2, 148.1 * 1.004, 8), ringing(2.5, 0.6, 111.1 * 0.997, 8));
        let x: Vec<f32> = (0..note.len()).map(|i| note[i] + 2.0 * (seven[i] + five[i])).collect();
        let others = [(0.2, f64::INFINITY, 148.1), (0.6, f64::INFINITY, 111.1)];
        let contour = follow(&x, RATE, 1.0, (1.1, 2.3), meant, &others);
        within_a_cent_rms(&contour, meant);
    }

    #[test]
    fn a_note_reaching_unison_with_a_string_ringing_is_heard_through_it() {
        // A chuo from a whole tone below into 130.8 Hz (0.25 s), plucked at 2 s, while the
        // string at that pitch, plucked a second and a half before, rings on as loud.
        let (from, to) = (130.8 * 2f64.powf(-200.0 / 1200.0), 130.8);
        let meant = move |t: f64| {
            let s = ((t - 2.0) / 0.25).clamp(0.0, 1.0);
            from + (to - from) * s * s * s * (10.0 + s * (-15.0 + 6.0 * s))
        };
        let note = plucked_at(2.0, synth(1.5, |t| meant(t + 2.0)));
        let other = ringing(3.5, 0.5, 130.8 * 1.001, 8);
        let x: Vec<f32> = (0..note.len()).map(|i| note[i] + other[i]).collect();
        let contour = follow(&x, RATE, 2.0, (2.1, 3.3), meant, &[(0.5, f64::INFINITY, 130.8)]);
        within_a_cent_rms(&contour, meant);
    }

    #[test]
    fn silence_and_noise_have_no_pitch() {
        let silent = vec![0.0f32; 48_000];
        assert!(track(&silent, RATE, 0.1, 0.9, |_| 200.0).is_empty());
        let mut rng = guqin_core::rng::SeededRng::new(7);
        let noise: Vec<f32> = (0..48_000).map(|_| (rng.uniform() - 0.5) as f32).collect();
        assert!(track(&noise, RATE, 0.1, 0.9, |_| 200.0).len() < 5);
    }
}
