//! How hard the twin is. `ideal`: the twin as it always was (placement, registration, tuning
//! and servo errors drawn from the seed, every step continuous). `lab`: what a rig adds on top,
//! each imperfection drawn from the seed, its size and where the size comes from said beside it
//! (and in the twin chapter of the book).

/// The twin's realism profile. The command line's default is `lab`, a twin that stands for a
/// rig; the library's worlds (`WorldConfig::default`, `PerformOptions::on_twin`) are `ideal`,
/// exact, for the tests of the logic.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum Realism {
    /// The exact twin: no controller step, no jitter, a pluck released where the string leaves
    /// the fingertip's catch, an ideal tactile sensor and encoder.
    Ideal,
    /// The imperfections of a rig, as `Imperfections::lab` sizes them.
    #[default]
    Lab,
}

impl Realism {
    pub fn name(self) -> &'static str {
        match self {
            Realism::Ideal => "ideal",
            Realism::Lab => "lab",
        }
    }

    pub fn imperfections(self) -> Imperfections {
        match self {
            Realism::Ideal => Imperfections::default(),
            Realism::Lab => Imperfections::lab(),
        }
    }
}

/// The sizes of the `lab` imperfections (`ideal`: none).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Imperfections {
    /// Each arm's controller takes a new setpoint only at its control step (left, right), s.
    pub control_period_s: [f64; 2],
    /// Network between executor and controller: an extra delay per packet, exponential with
    /// this mean, s; and now and then (this probability) a packet late by up to `late_s`. The
    /// link is TCP: a late packet holds back the ones behind it.
    pub jitter_mean_s: f64,
    pub late_probability: f64,
    pub late_s: f64,
    /// Encoder resolution of each arm's joints (left, right), rad.
    pub encoder_rad: [f64; 2],
    /// The pluck: the string's stiffness carries it past the fingertip's catch before it slips
    /// off, by this much per millimetre of depth (mm/mm), with this relative spread from
    /// stroke to stroke (1 sigma).
    pub carry_per_depth: f64,
    pub carry_spread: f64,
    /// Tactile sensor: an offset that wanders (a random walk of this sigma per sqrt(s), raw
    /// units) and its white noise (raw units, 1 sigma; 0: the ideal twin's).
    pub tactile_walk: f64,
    pub tactile_noise: f64,
    /// A room around the instrument and microphone: (T60 s, wet share), when the run sets none.
    pub room: Option<(f64, f64)>,
    /// The arms' own noise at the microphone (servo whine, fans), dBFS RMS, added to the floor.
    pub machine_noise_dbfs: Option<f64>,
    /// Each arm base's registration error bound (`WorldConfig::registration_mm`) times this.
    pub registration_scale: f64,
    /// Each string's tuning moves through the session at a rate drawn within +- this, cents
    /// per minute.
    pub session_drift_cents_per_min: f64,
    /// The share of a plucked string's partials (amplitude) that sets a coinciding partial of
    /// every free string ringing (sympathetic resonance through the bridge).
    pub sympathy: f64,
    /// The fingertip's pad: each contact of the left hand and each stroke of the right takes up
    /// a different share of its depth, off by this (1 sigma), m.
    pub pad_sigma_m: f64,
    /// A pressed fingertip along a slide: its skin sticks to the string until the finger has
    /// moved this far past (times 0.5-1.5, drawn per slip), then slips to the finger, m.
    pub slide_slip_m: f64,
}

impl Default for Imperfections {
    fn default() -> Self {
        Imperfections {
            control_period_s: [0.0; 2],
            jitter_mean_s: 0.0,
            late_probability: 0.0,
            late_s: 0.0,
            encoder_rad: [0.0; 2],
            carry_per_depth: 0.0,
            carry_spread: 0.0,
            tactile_walk: 0.0,
            tactile_noise: 0.0,
            room: None,
            machine_noise_dbfs: None,
            registration_scale: 1.0,
            session_drift_cents_per_min: 0.0,
            sympathy: 0.0,
            pad_sigma_m: 0.0,
            slide_slip_m: 0.0,
        }
    }
}

impl Imperfections {
    pub fn lab() -> Self {
        Imperfections {
            // UR CB3: 125 Hz (UR's RTDE guide; servoj's t = 0.008). Elfin: the servo time of
            // Han's own TCP ROS driver, 10 ms (Han's protocol recommends > 15 ms; this project's
            // driver streams at 20).
            control_period_s: [0.008, 0.010],
            // A switched LAN with a non-real-time Linux host: 0.2 ms mean extra per packet and
            // one packet in 500 late by up to 8 ms (a CB3 step); URCL's set-up guide asks for a
            // real-time kernel because of such misses. The figures are of the order this
            // project measured on its own hosts (gate round trips 0.3 ms p50, stalls of tens of
            // ms under load), not a datasheet's.
            jitter_mean_s: 0.0002,
            late_probability: 0.002,
            late_s: 0.008,
            // Elfin: 131072 counts per motor turn, reduction 101 (Han's elfin_drivers.yaml):
            // 4.7e-7 rad. UR: no public figure; the same order is assumed.
            encoder_rad: [5e-7, 2.0 * std::f64::consts::PI / (131072.0 * 101.0)],
            // Measured harp plucks stick and then slip, with a release that varies from pluck
            // to pluck (Chadefaux, Le Carrou, Fabre, Daudet, "Experimentally based description
            // of harp plucking", JASA 131(1), 2012). Sizes here: a 1 mm deep stroke carries the
            // string 0.5 mm further, 30 % spread: a few ms of release spread at this rig's
            // stroke speeds. An assumption to be replaced by a measurement on the rig.
            carry_per_depth: 0.5,
            carry_spread: 0.3,
            // A force-sensing resistor drifts "< 5 % per log10(time)" under a constant load
            // (Interlink FSR 400 datasheet); unloaded, between touches, less. Here 0.05 units
            // per sqrt(s) (0.3 units over a 30 s phrase, against a contact threshold of 5), and
            // twice the ideal twin's 0.4 units of noise. An assumption of the right order.
            tactile_walk: 0.05,
            tactile_noise: 0.8,
            // A small lab room: T60 0.4 s (small rooms 0.3-0.6 s), a fifth of the sound
            // reverberant at a microphone 0.3-0.5 m away.
            room: Some((0.4, 0.2)),
            // The arms' fans and drives, -55 dBFS at the microphone: 5 dB over the ideal twin's
            // floor. An assumption.
            machine_noise_dbfs: Some(-55.0),
            // Eye-to-hand: the ideal twin's +-2 mm per axis doubled, +-4 mm, what a camera
            // calibrated to the arms by a handful of poses leaves. An assumption.
            registration_scale: 2.0,
            // Silk strings stretch and follow the room's humidity: a player retunes between
            // pieces. 0.3 cents a minute, 3 cents over ten: an assumption of the order.
            session_drift_cents_per_min: 0.3,
            // Undamped strings answer a plucked one's coinciding partials some 40 dB down (the
            // order of the sympathetic modes measured on the harp: Le Carrou, Gautier, Badeau,
            // "Sympathetic string modes in the concert harp", Acta Acustica 95, 2009).
            sympathy: 0.01,
            // A silicone fingertip pad compresses a little differently each time: 0.1 mm, an
            // assumption (0.5 tactile units of force, 0.6 dB of a pluck).
            pad_sigma_m: 0.0001,
            // Stick-slip of the pad along a slide: the stop point moves in steps of about
            // 0.8 mm (a few cents at the hui a slide passes), not smoothly. An assumption of the
            // order of a silicone pad's shear before it slips; to be measured on the rig.
            slide_slip_m: 0.0008,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_ideal_twin_has_none_of_the_labs_imperfections() {
        let (ideal, lab) = (Realism::Ideal.imperfections(), Realism::Lab.imperfections());
        let sizes = |i: &Imperfections| {
            [
                i.control_period_s[0],
                i.control_period_s[1],
                i.jitter_mean_s,
                i.late_probability,
                i.late_s,
                i.encoder_rad[0],
                i.encoder_rad[1],
                i.carry_per_depth,
                i.carry_spread,
                i.tactile_walk,
                i.tactile_noise,
                i.session_drift_cents_per_min,
                i.sympathy,
                i.pad_sigma_m,
                i.slide_slip_m,
            ]
        };
        assert!(sizes(&ideal).iter().all(|s| *s == 0.0), "{ideal:?}");
        assert!(sizes(&lab).iter().all(|s| *s > 0.0), "every imperfection sized on lab: {lab:?}");
        assert_eq!((ideal.room, ideal.machine_noise_dbfs, ideal.registration_scale), (None, None, 1.0));
        assert_eq!(Realism::default(), Realism::Lab, "the command line's default stands for a rig");
    }
}
