//! SVG figures of a trial in the spirit of the paper's: the sound (spectrogram and short-time RMS
//! with the commanded onsets dashed), each event's outcome with its onset and pitch errors, and
//! the left hand's tactile trace with the acoustic onsets, and the ornamented notes' contours.
//! Each is a standalone `<svg>`.

use audio::eval::{EventOutcome, Outcome};
use audio::spectrum::Spectrum;
use audio::voice::VoiceScore;
use base64::Engine;

/// Spectrogram frame, hop and the highest frequency shown.
const FRAME: usize = 4096;
const HOP_S: f64 = 0.01;
const MAX_HZ: f64 = 1200.0;
/// Dynamic range of the spectrogram and the RMS plot, dB.
const RANGE_DB: f32 = 70.0;

/// A plotting area: data ranges mapped onto a pixel box, with its frame and tick labels.
struct Axes {
    x: (f64, f64),
    y: (f64, f64),
    left: f64,
    top: f64,
    width: f64,
    height: f64,
}

impl Axes {
    fn px(&self, x: f64) -> f64 {
        self.left + (x - self.x.0) / (self.x.1 - self.x.0).max(1e-12) * self.width
    }
    fn py(&self, y: f64) -> f64 {
        self.top + self.height - (y - self.y.0) / (self.y.1 - self.y.0).max(1e-12) * self.height
    }

    /// The box, ticks on both axes and their labels.
    fn frame(&self, out: &mut String, x_label: &str, y_label: &str) {
        *out += &format!(
            "<rect x=\"{}\" y=\"{}\" width=\"{}\" height=\"{}\" fill=\"none\" stroke=\"#333\"/>\n",
            self.left, self.top, self.width, self.height
        );
        for v in ticks(self.x) {
            let x = self.px(v);
            *out += &format!(
                "<line x1=\"{x:.1}\" x2=\"{x:.1}\" y1=\"{0}\" y2=\"{1}\" stroke=\"#333\"/><text x=\"{x:.1}\" y=\"{2}\" text-anchor=\"middle\">{3}</text>\n",
                self.top + self.height,
                self.top + self.height + 4.0,
                self.top + self.height + 16.0,
                label(v)
            );
        }
        for v in ticks(self.y) {
            let y = self.py(v);
            *out += &format!(
                "<line x1=\"{0}\" x2=\"{1}\" y1=\"{y:.1}\" y2=\"{y:.1}\" stroke=\"#333\"/><text x=\"{2}\" y=\"{3:.1}\" text-anchor=\"end\">{4}</text>\n",
                self.left - 4.0,
                self.left,
                self.left - 6.0,
                y + 4.0,
                label(v)
            );
        }
        *out += &format!(
            "<text x=\"{}\" y=\"{}\" text-anchor=\"middle\">{x_label}</text><text x=\"12\" y=\"{}\" transform=\"rotate(-90 12 {})\" text-anchor=\"middle\">{y_label}</text>\n",
            self.left + self.width / 2.0,
            self.top + self.height + 32.0,
            self.top + self.height / 2.0,
            self.top + self.height / 2.0
        );
    }

    /// Vertical lines across the area at `xs` (dashed, or solid).
    fn marks(&self, out: &mut String, xs: &[f64], color: &str, dashed: bool, label: &str) {
        let dash = if dashed { " stroke-dasharray=\"4 3\"" } else { "" };
        for &x in xs.iter().filter(|x| **x >= self.x.0 && **x <= self.x.1) {
            *out += &format!(
                "<line class=\"{label}\" x1=\"{0:.1}\" x2=\"{0:.1}\" y1=\"{1}\" y2=\"{2}\" stroke=\"{color}\"{dash}/>\n",
                self.px(x),
                self.top,
                self.top + self.height
            );
        }
    }

    fn polyline(&self, out: &mut String, points: impl Iterator<Item = (f64, f64)>, color: &str) {
        let pts: Vec<String> =
            points.map(|(x, y)| format!("{:.1},{:.1}", self.px(x), self.py(y.clamp(self.y.0, self.y.1)))).collect();
        *out +=
            &format!("<polyline fill=\"none\" stroke=\"{color}\" stroke-width=\"1\" points=\"{}\"/>\n", pts.join(" "));
    }
}

/// A tick's value as written: no digits of floating-point noise.
fn label(v: f64) -> String {
    ((v * 1e6).round() / 1e6 + 0.0).to_string()
}

/// Round tick values over a range, about six of them.
fn ticks((a, b): (f64, f64)) -> Vec<f64> {
    let raw = (b - a).abs() / 6.0;
    if !(raw.is_finite() && raw > 0.0) {
        return Vec::new();
    }
    let mag = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 5.0, 10.0].iter().map(|m| m * mag).find(|s| *s >= raw).unwrap_or(10.0 * mag);
    let mut v = (a / step).ceil() * step;
    let mut out = Vec::new();
    while v <= b + 1e-9 {
        // Rounded onto the step (and never -0).
        out.push((v / step).round() * step + 0.0);
        v += step;
    }
    out
}

fn svg(id: &str, width: f64, height: f64, title: &str, body: &str) -> String {
    format!(
        "<svg id=\"{id}\" xmlns=\"http://www.w3.org/2000/svg\" width=\"{width}\" height=\"{height}\" font-family=\"sans-serif\" font-size=\"11\">\n\
         <rect width=\"100%\" height=\"100%\" fill=\"white\"/><text x=\"10\" y=\"16\" font-size=\"13\">{title}</text>\n{body}</svg>\n"
    )
}

/// Spectrogram (0 to 1.2 kHz) over short-time RMS, both on the trial's time axis (s after T0,
/// the recording starting at `start_s`), the commanded onsets dashed red, the heard ones green.
pub fn sound(id: &str, samples: &[f32], rate: u32, start_s: f64, commanded: &[f64], heard: &[f64]) -> String {
    let hop = ((HOP_S * f64::from(rate)) as usize).max(1);
    let frames = samples.len().saturating_sub(FRAME) / hop + 1;
    let bins = ((MAX_HZ / f64::from(rate) * FRAME as f64) as usize).max(2);
    let mut spectrum = Spectrum::new(FRAME, FRAME);
    let mut mags = Vec::new();
    let mut db = vec![0f32; frames * bins];
    for f in 0..frames {
        let at = f * hop;
        spectrum.magnitudes(&samples[at..(at + FRAME).min(samples.len())], bins, &mut mags);
        for (b, m) in mags.iter().enumerate() {
            db[f * bins + b] = 20.0 * (m + 1e-9).log10();
        }
    }
    let top = db.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let (end_s, width) = (start_s + samples.len() as f64 / f64::from(rate), 1200.0);
    let spec = Axes { x: (start_s, end_s), y: (0.0, MAX_HZ), left: 60.0, top: 30.0, width, height: 220.0 };
    let mut body = String::new();
    // The spectrogram as an image: one column per frame, one row per bin, highest at the top.
    let image = png_gray(frames, bins, |x, y| {
        let v = db[x * bins + (bins - 1 - y)];
        (((v - (top - RANGE_DB)) / RANGE_DB).clamp(0.0, 1.0) * 255.0) as u8
    });
    // Frames are centred FRAME/2 samples after their start.
    let centre = FRAME as f64 / 2.0 / f64::from(rate);
    body += &format!(
        "<image x=\"{:.1}\" y=\"{}\" width=\"{:.1}\" height=\"{}\" preserveAspectRatio=\"none\" href=\"data:image/png;base64,{image}\"/>\n",
        spec.px(start_s + centre),
        spec.top,
        spec.px(start_s + centre + frames as f64 * HOP_S) - spec.px(start_s + centre),
        spec.height
    );
    spec.marks(&mut body, commanded, "#e74c3c", true, "commanded");
    spec.frame(&mut body, "", "Hz");
    let rms_axes = Axes { x: spec.x, y: (-f64::from(RANGE_DB), 0.0), left: 60.0, top: 290.0, width, height: 120.0 };
    let window = hop.max(1);
    let rms = samples.chunks(window).enumerate().map(|(i, c)| {
        let r = (c.iter().map(|x| x * x).sum::<f32>() / c.len() as f32).sqrt();
        (start_s + (i as f64 + 0.5) * window as f64 / f64::from(rate), f64::from(20.0 * (r + 1e-9).log10()))
    });
    rms_axes.polyline(&mut body, rms, "#2c3e50");
    rms_axes.marks(&mut body, commanded, "#e74c3c", true, "commanded");
    rms_axes.marks(&mut body, heard, "#27ae60", false, "heard");
    rms_axes.frame(&mut body, "s after T0", "RMS dBFS");
    svg(
        id,
        width + 80.0,
        450.0,
        "Spectrogram and short-time RMS; commanded onsets dashed red, heard onsets green",
        &body,
    )
}

/// The left hand's ornamented notes, one panel each: the spectrogram about the note's
/// fundamental over its time, the intended contour dashed yellow and the heard one cyan.
pub fn voice(id: &str, notes: &[VoiceScore], samples: &[f32], rate: u32, start_s: f64) -> String {
    const PER_ROW: usize = 3;
    const FFT: usize = 4 * FRAME;
    let (w, h, gap) = (330.0, 160.0, 60.0);
    let mut spectrum = Spectrum::new(FRAME, FFT);
    let mut mags = Vec::new();
    let mut body = String::new();
    for (n, note) in notes.iter().enumerate() {
        let (Some(first), Some(last)) = (note.contour.first(), note.contour.last()) else { continue };
        let meant = note.contour.iter().map(|c| c.1);
        let (lo, hi) = meant.clone().fold((f64::INFINITY, 0.0f64), |(a, b), f| (a.min(f), b.max(f)));
        let axes = Axes {
            x: (first.0, last.0),
            y: (lo / 1.08, hi * 1.08),
            left: 60.0 + (n % PER_ROW) as f64 * (w + gap),
            top: 40.0 + (n / PER_ROW) as f64 * (h + gap),
            width: w,
            height: h,
        };
        // Frames every HOP_S over the note, bins over the panel's band.
        let bin_hz = f64::from(rate) / FFT as f64;
        let (b0, b1) = ((axes.y.0 / bin_hz).floor() as usize, (axes.y.1 / bin_hz).ceil() as usize + 1);
        let times: Vec<f64> = (0..).map(|k| first.0 + k as f64 * HOP_S).take_while(|t| *t <= last.0).collect();
        let mut db = Vec::with_capacity(times.len() * (b1 - b0));
        for t in &times {
            let centre = ((t - start_s) * f64::from(rate)) as i64;
            let at = (centre - FRAME as i64 / 2).clamp(0, samples.len() as i64) as usize;
            spectrum.magnitudes(&samples[at..(at + FRAME).min(samples.len())], b1, &mut mags);
            mags.resize(b1, 0.0);
            db.extend(mags[b0..b1].iter().map(|m| 20.0 * (m + 1e-9).log10()));
        }
        let rows = b1 - b0;
        let top = db.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        let image = png_gray(times.len(), rows, |x, y| {
            let v = db[x * rows + (rows - 1 - y)];
            (((v - (top - RANGE_DB)) / RANGE_DB).clamp(0.0, 1.0) * 255.0) as u8
        });
        body += &format!(
            "<image x=\"{:.1}\" y=\"{:.1}\" width=\"{w}\" height=\"{:.1}\" preserveAspectRatio=\"none\" href=\"data:image/png;base64,{image}\"/>\n",
            axes.left,
            axes.py(b1 as f64 * bin_hz),
            axes.py(b0 as f64 * bin_hz) - axes.py(b1 as f64 * bin_hz),
        );
        body += &format!(
            "<clipPath id=\"{id}-clip-{n}\"><rect x=\"{}\" y=\"{}\" width=\"{w}\" height=\"{h}\"/></clipPath><g clip-path=\"url(#{id}-clip-{n})\">\n",
            axes.left, axes.top
        );
        let pts = |v: &mut dyn Iterator<Item = (f64, f64)>| {
            v.map(|(x, y)| format!("{:.1},{:.1}", axes.px(x), axes.py(y))).collect::<Vec<_>>().join(" ")
        };
        body += &format!(
            "<polyline class=\"intended\" fill=\"none\" stroke=\"#f1c40f\" stroke-width=\"1.5\" stroke-dasharray=\"5 3\" points=\"{}\"/>\n",
            pts(&mut note.contour.iter().map(|c| (c.0, c.1)))
        );
        // The heard contour, broken where the note was not heard.
        for run in note.contour.split(|c| c.2.is_none()).filter(|r| !r.is_empty()) {
            body += &format!(
                "<polyline class=\"heard\" fill=\"none\" stroke=\"#00e5ff\" stroke-width=\"1.5\" points=\"{}\"/>\n",
                pts(&mut run.iter().filter_map(|c| c.2.map(|f| (c.0, f))))
            );
        }
        body += "</g>\n";
        axes.frame(&mut body, "s after T0", "Hz");
        let rms = note.contour_rms_cents.map_or("masked or not heard".to_owned(), |c| format!("contour {c:.1} c rms"));
        body += &format!(
            "<text x=\"{}\" y=\"{}\">event {}: {} ({rms})</text>\n",
            axes.left,
            axes.top - 6.0,
            note.index,
            note.techniques.join(", ")
        );
    }
    let rows = notes.len().div_ceil(PER_ROW).max(1) as f64;
    svg(
        id,
        60.0 + PER_ROW as f64 * (w + gap),
        40.0 + rows * (h + gap),
        "The left hand's ornaments: intended contour dashed yellow, heard cyan, over the spectrogram (dark: loud)",
        &body,
    )
}

/// Each event's outcome (colour) with its onset error (ms) and pitch error (cents); a note an
/// event's slide reaches beside it, its error that of the slide's arrival.
pub fn outcomes(id: &str, per_event: &[EventOutcome]) -> String {
    let n = per_event.len().max(1) as f64;
    let limit = |f: fn(&EventOutcome) -> Option<f64>, floor: f64| {
        per_event.iter().filter_map(f).map(f64::abs).fold(floor, f64::max) * 1.1
    };
    let onset_max = limit(|e| e.onset_error_ms, 5.0);
    let pitch_max = limit(|e| e.pitch_error_cents, 10.0);
    let width = 1000.0;
    let onset = Axes { x: (0.5, n + 0.5), y: (-onset_max, onset_max), left: 70.0, top: 50.0, width, height: 150.0 };
    let pitch = Axes { x: (0.5, n + 0.5), y: (-pitch_max, pitch_max), left: 70.0, top: 250.0, width, height: 150.0 };
    let mut body = String::from("<text x=\"70\" y=\"36\">");
    for (name, color) in [("correct", "#27ae60"), ("wrong string or note", "#e67e22"), ("unmatched", "#c0392b")] {
        body += &format!("<tspan fill=\"{color}\">&#9632; {name} </tspan>");
    }
    body += "</text>\n";
    let bar_w = width / n * 0.6;
    for e in per_event {
        let color = match e.outcome {
            Outcome::Correct => "#27ae60",
            Outcome::Wrong => "#e67e22",
            Outcome::Unmatched => "#c0392b",
        };
        let x = e.index as f64 + if e.slide.is_some() { 0.3 } else { 0.0 };
        let what = e.slide.map_or(String::new(), |k| format!(", slide {k}"));
        for (axes, value) in [(&onset, e.onset_error_ms), (&pitch, e.pitch_error_cents)] {
            match value {
                Some(v) => {
                    let (y0, y1) = (axes.py(0.0), axes.py(v));
                    body += &format!(
                        "<rect class=\"event\" x=\"{:.1}\" y=\"{:.1}\" width=\"{bar_w:.1}\" height=\"{:.1}\" fill=\"{color}\"><title>event {} ({}{what}): {v:.2}</title></rect>\n",
                        axes.px(x) - bar_w / 2.0,
                        y0.min(y1),
                        (y1 - y0).abs().max(1.0),
                        e.index,
                        e.string
                    );
                }
                None => {
                    body += &format!(
                        "<text class=\"event\" x=\"{:.1}\" y=\"{:.1}\" fill=\"{color}\" text-anchor=\"middle\">&#215;</text>\n",
                        axes.px(x),
                        axes.py(0.0) + 4.0
                    );
                }
            }
        }
    }
    onset.frame(&mut body, "", "onset error ms");
    pitch.frame(&mut body, "event", "pitch error cents");
    svg(id, width + 100.0, 440.0, "Per-event outcome, onset error and pitch error", &body)
}

/// The tactile trace (raw units) with the validation band [F_min, F_max], the contact
/// threshold, the commanded contact windows shaded and the acoustic onsets.
pub fn tactile(
    id: &str,
    trace: &[(f64, f64)],
    band: (f64, f64),
    threshold: f64,
    windows: &[(f64, f64)],
    heard: &[f64],
) -> String {
    let (t0, t1) = trace.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), (t, _)| (a.min(*t), b.max(*t)));
    let (t0, t1) = if t0.is_finite() { (t0, t1) } else { (0.0, 1.0) };
    let top = trace.iter().map(|(_, v)| *v).fold(band.1, f64::max) * 1.15;
    let width = 1200.0;
    let axes = Axes { x: (t0, t1), y: (0.0, top), left: 60.0, top: 30.0, width, height: 200.0 };
    let mut body = String::new();
    for &(on, off) in windows {
        body += &format!(
            "<rect x=\"{:.1}\" y=\"{}\" width=\"{:.1}\" height=\"{}\" fill=\"#fdebd0\"/>\n",
            axes.px(on),
            axes.top,
            (axes.px(off) - axes.px(on)).max(0.5),
            axes.height
        );
    }
    body += &format!(
        "<rect x=\"{}\" y=\"{:.1}\" width=\"{}\" height=\"{:.1}\" fill=\"#d5f5e3\" opacity=\"0.6\"/>\n",
        axes.left,
        axes.py(band.1),
        axes.width,
        axes.py(band.0) - axes.py(band.1)
    );
    let y = axes.py(threshold);
    body += &format!(
        "<line x1=\"{}\" x2=\"{}\" y1=\"{y:.1}\" y2=\"{y:.1}\" stroke=\"#7f8c8d\" stroke-dasharray=\"2 2\"/>\n",
        axes.left,
        axes.left + width
    );
    axes.polyline(&mut body, trace.iter().copied(), "#8e44ad");
    axes.marks(&mut body, heard, "#27ae60", false, "heard");
    axes.frame(&mut body, "s after T0", "tactile raw");
    svg(
        id,
        width + 80.0,
        270.0,
        "Left-hand tactile trace: contact windows shaded, validation band green, acoustic onsets",
        &body,
    )
}

/// A grayscale PNG, base64, from a pixel function (x, y) -> 0..255.
fn png_gray(width: usize, height: usize, pixel: impl Fn(usize, usize) -> u8) -> String {
    let mut bytes = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut bytes, width.max(1) as u32, height.max(1) as u32);
        enc.set_color(png::ColorType::Grayscale);
        enc.set_depth(png::BitDepth::Eight);
        let mut data = vec![0u8; width.max(1) * height.max(1)];
        for y in 0..height {
            for x in 0..width {
                data[y * width + x] = 255 - pixel(x, y);
            }
        }
        let mut w = enc.write_header().expect("PNG header into memory");
        w.write_image_data(&data).expect("PNG data into memory");
    }
    base64::engine::general_purpose::STANDARD.encode(bytes)
}

/// The calibration's offset trajectory (the paper's Fig. 6a): per (finger, string), dy and dz
/// of every trial pluck, with its loss L_A; kept trials filled.
pub fn calibration(trials: &[crate::records::TrialPluck]) -> String {
    let mut groups: Vec<(String, Vec<&crate::records::TrialPluck>)> = Vec::new();
    for t in trials {
        let name = format!("string {} {:?}", t.string.number(), t.finger);
        match groups.iter_mut().find(|(n, _)| *n == name) {
            Some((_, g)) => g.push(t),
            None => groups.push((name, vec![t])),
        }
    }
    let (w, h) = (300.0, 160.0);
    let mut body = String::new();
    for (i, (name, g)) in groups.iter().enumerate() {
        let (left, top) = (70.0 + (i % 3) as f64 * (w + 80.0), 50.0 + (i / 3) as f64 * (h + 80.0 + WAVE_H));
        let n = g.len() as f64;
        let reach = g.iter().flat_map(|t| t.offset_mm).map(f64::abs).fold(2.0, f64::max) + 0.5;
        // One scale for the pair's waveforms, so a quiet state looks quiet.
        let peak = g.iter().flat_map(|t| t.envelope.iter().copied()).fold(1e-3, f32::max);
        let axes = Axes { x: (0.5, n + 0.5), y: (-reach, reach), left, top, width: w, height: h };
        body += &format!("<text x=\"{left:.0}\" y=\"{:.0}\">{name}</text>\n", top - 10.0);
        for (series, color) in [(0, "#2980b9"), (1, "#e67e22")] {
            let pts: Vec<String> = g
                .iter()
                .map(|t| format!("{:.1},{:.1}", axes.px(t.trial as f64), axes.py(t.offset_mm[series])))
                .collect();
            body += &format!("<polyline points=\"{}\" fill=\"none\" stroke=\"{color}\"/>\n", pts.join(" "));
            for t in g {
                let fill = if t.accepted { color } else { "white" };
                body += &format!(
                    "<circle class=\"trial\" cx=\"{:.1}\" cy=\"{:.1}\" r=\"4\" fill=\"{fill}\" stroke=\"{color}\"><title>trial {}: dy {:+.0} dz {:+.0} mm, L_A {:.3}</title></circle>\n",
                    axes.px(t.trial as f64),
                    axes.py(t.offset_mm[series]),
                    t.trial,
                    t.offset_mm[0],
                    t.offset_mm[1],
                    t.loss
                );
            }
        }
        for t in g {
            body += &format!(
                "<text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"middle\" font-size=\"10\">{:.2}</text>\n",
                axes.px(t.trial as f64),
                top + h + 30.0,
                t.loss
            );
            body += &waveform(
                &t.envelope,
                peak,
                [axes.px(t.trial as f64 - 0.45), top + h + 40.0, w / n * 0.9, WAVE_H],
                if t.accepted { "#27ae60" } else { "#999" },
            );
        }
        axes.frame(&mut body, "trial (L_A below, then the sound of each state)", "offset mm");
    }
    let rows = groups.len().div_ceil(3).max(1) as f64;
    let caption =
        "Calibration offsets per trial: dy blue, dz orange; kept trials filled; below, each trial's sound (kept green)";
    svg("calibration", 3.0 * (w + 80.0) + 40.0, rows * (h + 80.0 + WAVE_H) + 40.0, caption, &body)
}

/// Height of a trial's waveform strip in the calibration figure.
const WAVE_H: f64 = 40.0;

/// An envelope (peak per interval) drawn as a symmetric filled strip in the box [left, top,
/// width, height], `peak` filling its height.
fn waveform(envelope: &[f32], peak: f32, [left, top, width, height]: [f64; 4], color: &str) -> String {
    let n = envelope.len().max(1);
    let mid = top + height / 2.0;
    let at = |i: usize, v: f32, sign: f64| {
        format!("{:.1},{:.1}", left + width * i as f64 / n as f64, mid - sign * f64::from(v / peak) * height / 2.0)
    };
    let upper = envelope.iter().enumerate().map(|(i, v)| at(i, *v, 1.0));
    let lower = envelope.iter().enumerate().rev().map(|(i, v)| at(i, *v, -1.0));
    let pts: Vec<String> = upper.chain(lower).collect();
    format!("<polygon class=\"waveform\" points=\"{}\" fill=\"{color}\" stroke=\"none\"/>\n", pts.join(" "))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_calibration_figure_draws_every_trial_and_its_sound() {
        let s = guqin_core::instrument::StringId::new(2).unwrap();
        let trial = |k: usize, dz: f64, loss: f64, accepted: bool, amp: f32| crate::records::TrialPluck {
            finger: guqin_core::score::Finger::Middle,
            string: s,
            trial: k,
            offset_mm: [0.0, dz],
            loss,
            accepted,
            heard: Vec::new(),
            wav: format!("t{k}.wav"),
            envelope: vec![0.0, amp, amp / 2.0, amp / 4.0],
        };
        let svg = calibration(&[
            trial(1, 2.0, 0.8, true, 0.05),
            trial(2, 1.0, 0.1, true, 0.2),
            trial(3, 0.0, 0.2, false, 0.3),
        ]);
        assert_eq!(svg.matches("class=\"trial\"").count(), 6, "dy and dz per trial");
        assert_eq!(svg.matches("class=\"waveform\"").count(), 3);
        assert_eq!(svg.matches("fill=\"#27ae60\"").count(), 2, "kept states in green");
    }

    #[test]
    fn the_sound_figure_marks_every_commanded_and_heard_onset() {
        let rate = 48_000;
        // Two decaying 110 Hz plucks at 0.5 s and 1.5 s.
        let samples: Vec<f32> = (0..rate * 2)
            .map(|i| {
                let t = i as f32 / rate as f32;
                [0.5f32, 1.5]
                    .iter()
                    .filter(|t0| t >= **t0)
                    .map(|t0| (-(t - t0) * 3.0).exp() * (2.0 * std::f32::consts::PI * 110.0 * t).sin())
                    .sum()
            })
            .collect();
        let s = sound("s", &samples, rate as u32, -0.2, &[0.3, 1.3], &[0.31, 1.31]);
        assert!(s.starts_with("<svg id=\"s\"") && s.contains("data:image/png;base64,"));
        assert_eq!(s.matches("class=\"commanded\"").count(), 4, "each commanded onset on both panels");
        assert_eq!(s.matches("class=\"heard\"").count(), 2);
    }

    #[test]
    fn ticks_are_round() {
        assert_eq!(ticks((-1.5, 21.0)), vec![0.0, 5.0, 10.0, 15.0, 20.0]);
    }
}
