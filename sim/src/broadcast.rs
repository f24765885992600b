//! What the twin says each step, stamped on the performance clock: the arms' encoder readings,
//! the ground truth, and the microphone's PCM frames. Pure: the live twin puts these messages on
//! the bus, a test or a run in simulated time reads them directly.

use guqin_core::clock::{Epoch, Span, Stamp};
use guqin_core::geometry::GuqinGeometry;
use guqin_core::protocol::{ArmCommand, ArmMeasurement, HandCommand, PcmFrame, PcmHeader, Side, TruthExcitation};
use guqin_core::robot::JointVector;

use crate::strings::SAMPLE_RATE;
use crate::world::{STEP_SAMPLES, World, arrival};

/// Steps of sound in one PCM frame (10 ms).
pub const FRAME_STEPS: u64 = 10;
/// The right arm's encoders are read every this many steps (500 Hz), the left arm's with its
/// tactile sensor every step.
const RIGHT_EVERY: u64 = 2;
/// The true geometry is told every this many steps (1 s).
const GEOMETRY_EVERY: u64 = 1000;
/// One step on the performance clock (exact, so stamps do not drift over a long run).
const STEP: Span = Span::from_millis(1);

/// What reaches the twin's arms: a setpoint on the bus, joints from a controller's own protocol
/// (stamped when they came), or the fingers of a hand apart from its arm.
#[derive(Debug, Clone)]
pub enum Arrival {
    Arm(ArmCommand),
    Joints { side: Side, t_ns: Stamp, q: JointVector },
    Hand(HandCommand),
}

/// The messages one step produced.
#[derive(Debug, Default)]
pub struct Outbox {
    /// The step's sound, full scale 1.
    pub sound: Vec<f64>,
    pub excitations: Vec<TruthExcitation>,
    pub measurements: Vec<ArmMeasurement>,
    /// A frame of the microphone, every `FRAME_STEPS` steps when PCM is published.
    pub pcm: Option<PcmFrame>,
    pub geometry: Option<GuqinGeometry>,
}

/// The twin's clock on the performance clock: step n ends `n + 1` ms after `epoch`.
pub struct Broadcast {
    epoch: Epoch,
    step: u64,
    /// Samples of the frame being filled, or none when the sound goes elsewhere (a loudspeaker).
    pcm: Option<Vec<i16>>,
}

impl Broadcast {
    pub fn new(epoch: Epoch, publish_pcm: bool) -> Broadcast {
        Broadcast { epoch, step: 0, pcm: publish_pcm.then(|| Vec::with_capacity(STEP_SAMPLES * FRAME_STEPS as usize)) }
    }

    /// The instant the next step ends, when its messages are due.
    pub fn due(&self) -> Stamp {
        self.epoch.0 + STEP * (self.step as i64 + 1)
    }

    /// Advances `world` one step: the commands received so far (with the instant each arrived)
    /// enter its servos first, at their arrival in twin time (`world::arrival`).
    pub fn step(&mut self, world: &mut World, commands: impl IntoIterator<Item = (Stamp, Arrival)>) -> Outbox {
        let twin_s = |at: Stamp| self.epoch.since(at);
        let now_s = world.time();
        for (received, c) in commands {
            let at = |stamp: Stamp| arrival(twin_s(stamp), twin_s(received), now_s);
            match c {
                Arrival::Arm(c) => world.command(c.side, at(c.t_ns), c.q, c.extended()),
                Arrival::Joints { side, t_ns, q } => world.command_joints(side, at(t_ns), q),
                Arrival::Hand(h) => world.command_hand(h.side, at(h.t_ns), h.extended()),
            }
        }
        let t_ns = self.due();
        let out = world.step();
        let mut outbox = Outbox { sound: out.samples.to_vec(), ..Outbox::default() };
        let tactile = out.tactile_raw;
        outbox.excitations = out
            .excitations
            .into_iter()
            .map(|e| TruthExcitation {
                t_ns: self.epoch.at(e.t),
                string: e.string,
                kind: e.kind,
                f0_hz: e.f0_hz,
                depth_m: e.depth_m,
            })
            .collect();
        let (q, finger) = world.measure(Side::Left);
        outbox.measurements.push(ArmMeasurement { side: Side::Left, t_ns, q, finger, tactile_raw: Some(tactile) });
        if self.step % RIGHT_EVERY == RIGHT_EVERY - 1 {
            let (q, finger) = world.measure(Side::Right);
            outbox.measurements.push(ArmMeasurement { side: Side::Right, t_ns, q, finger, tactile_raw: None });
        }
        if let Some(pcm) = &mut self.pcm {
            pcm.extend(outbox.sound.iter().map(|x| guqin_core::wav::to_pcm16(*x)));
        }
        self.step += 1;
        if self.step.is_multiple_of(FRAME_STEPS)
            && let Some(pcm) = &mut self.pcm
        {
            let start_sample = (self.step - FRAME_STEPS) * STEP_SAMPLES as u64;
            let header = PcmHeader {
                sample_rate: SAMPLE_RATE,
                start_sample,
                t_ns: self.epoch.0 + Span::of_samples(start_sample as i64, SAMPLE_RATE),
                count: pcm.len(),
            };
            outbox.pcm = Some(PcmFrame { header, samples: std::mem::take(pcm) });
        }
        if self.step.is_multiple_of(GEOMETRY_EVERY) {
            outbox.geometry = Some(world.geometry().clone());
        }
        outbox
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::WorldConfig;
    use guqin_core::rig::Rig;

    fn world() -> World {
        World::new(&Rig::default_rig().unwrap(), &WorldConfig::default()).unwrap()
    }

    #[test]
    fn a_pcm_frame_of_ten_steps_starts_where_the_last_ended_on_the_performance_clock() {
        let (mut w, epoch) = (world(), Epoch(Stamp(5_000_000_000)));
        let mut b = Broadcast::new(epoch, true);
        let frames: Vec<PcmFrame> = (0..30).filter_map(|_| b.step(&mut w, []).pcm).collect();
        assert_eq!(frames.len(), 3);
        for (k, f) in frames.iter().enumerate() {
            let start = k as u64 * FRAME_STEPS * STEP_SAMPLES as u64;
            assert_eq!((f.header.start_sample, f.header.count, f.samples.len()), (start, 480, 480));
            assert_eq!(f.header.t_ns, epoch.0 + Span::from_millis(10) * k as i64, "frame {k}");
        }
    }

    #[test]
    fn the_left_arm_is_read_every_step_with_its_tactile_sensor_and_the_right_every_second() {
        let (mut w, epoch) = (world(), Epoch::default());
        let mut b = Broadcast::new(epoch, false);
        let steps: Vec<Outbox> = (0..4).map(|_| b.step(&mut w, [])).collect();
        let sides = |o: &Outbox| o.measurements.iter().map(|m| (m.side, m.tactile_raw.is_some())).collect::<Vec<_>>();
        assert_eq!(sides(&steps[0]), [(Side::Left, true)]);
        assert_eq!(sides(&steps[1]), [(Side::Left, true), (Side::Right, false)]);
        assert_eq!(steps[3].measurements[1].t_ns, Stamp(4_000_000), "stamped at the end of the step");
        assert!(steps.iter().all(|o| o.pcm.is_none() && o.sound.len() == STEP_SAMPLES), "sound kept for a speaker");
    }

    #[test]
    fn a_command_enters_the_servo_and_the_arm_moves_towards_it() {
        let (mut w, epoch) = (world(), Epoch::default());
        let mut b = Broadcast::new(epoch, false);
        let (q0, _) = w.measure(Side::Right);
        let mut target = q0;
        target[0] += 0.05;
        let cmd = ArmCommand { side: Side::Right, seq: 0, t_ns: Stamp(0), q: target, finger: None, with: None };
        b.step(&mut w, [(Stamp(0), Arrival::Arm(cmd))]);
        for _ in 0..200 {
            b.step(&mut w, []);
        }
        let (q, _) = w.measure(Side::Right);
        assert!((q[0] - target[0]).abs() < 0.01, "{} towards {}", q[0], target[0]);
    }

    #[test]
    fn the_true_geometry_is_told_once_a_second() {
        let (mut w, epoch) = (world(), Epoch::default());
        let mut b = Broadcast::new(epoch, false);
        let told = (0..2000).filter(|_| b.step(&mut w, []).geometry.is_some()).count();
        assert_eq!(told, 2);
    }
}
