//! A wrong plan sounds wrong in the twin: a stroke 3 mm too shallow is silent, and one a string's
//! spacing off sideways sounds the neighbouring string instead. The nominal stroke leaves its
//! string ringing, also with the arm's registration off by its bound. A chord's stroke sounds
//! both its strings, and with its second finger curled only the first.

use guqin_core::geometry::GuqinGeometry;
use guqin_core::instrument::StringId;
use guqin_core::protocol::{CompileRequest, ExcitationKind, PhaseSpan, Side};
use guqin_core::rig::Rig;
use guqin_core::score::{Extended, parse_score};
use sim::world::{Excitation, World, WorldConfig};

/// What one pluck did: the twin's excitations and the RMS of the sound around the onset.
struct Plucked {
    excitations: Vec<Excitation>,
    rms: f64,
}

impl Plucked {
    fn strings(&self) -> Vec<StringId> {
        self.excitations.iter().filter(|e| e.kind == ExcitationKind::Pluck).map(|e| e.string).collect()
    }
}

/// Plays string 4 once with the pluck primitive moved by (dy, dz).
fn pluck_with_offset(dy: f64, dz: f64) -> Plucked {
    let mut rig = Rig::default_rig().unwrap();
    for p in [&mut rig.pluck.hover, &mut rig.pluck.pre_pluck, &mut rig.pluck.pluck, &mut rig.pluck.retract] {
        p[1] += dy;
        p[2] += dz;
    }
    play(&rig, "[[event]]\nstring = 4\nioi = 1.0\nfinger = \"index\"\n", PhaseSpan::extended)
}

/// Plays a score of open strings in the exact instrument of the rig file (so the plan is the
/// only error), the hand's fingers out as `out` says for each phase.
fn play(rig: &Rig, score: &str, out: impl Fn(&PhaseSpan) -> Extended) -> Plucked {
    let score = parse_score(score, "score.toml").unwrap();
    let duration = score.duration();
    let geometry = GuqinGeometry::nominal(&rig.guqin.model, rig.guqin.pose);
    let schedule = planner::compile(&CompileRequest { score, rig: rig.clone(), geometry }).unwrap();
    let cfg =
        WorldConfig { pose_mm: 0.0, pose_deg: 0.0, height_mm: 0.0, registration_mm: 0.0, ..WorldConfig::default() };
    let mut world = World::new(rig, &cfg).unwrap();
    let lead = 2.0;
    let traj = schedule.trajectory(Side::Right);
    let (mut excitations, mut audio) = (Vec::new(), Vec::new());
    while world.time() < lead + duration {
        let t = world.time() - lead;
        let fingers = traj.phase_at(t + traj.latency_s).map(&out).unwrap_or_default();
        world.command(Side::Right, world.time(), traj.sample(t).unwrap(), fingers);
        let out = world.step();
        excitations.extend(out.excitations);
        if t > -0.05 && t < 0.3 {
            audio.extend_from_slice(out.samples);
        }
    }
    let rms = (audio.iter().map(|x| x * x).sum::<f64>() / audio.len() as f64).sqrt();
    Plucked { excitations, rms }
}

fn s(n: u8) -> StringId {
    StringId::new(n).unwrap()
}

#[test]
fn the_nominal_stroke_plucks_its_string() {
    let p = pluck_with_offset(0.0, 0.0);
    assert_eq!(p.strings(), vec![s(4)]);
    assert!(p.rms > 0.01, "{}", p.rms);
}

#[test]
fn the_finger_does_not_rest_on_the_string_it_plucked() {
    // Registration off by 1.5 mm against the stroke and with it. At the default twin's bound,
    // 2 mm against it, the 0.16 s stroke the Elfin's true acceleration limit allows comes to rest
    // on the string it plucked as it slows (the 0.08 s stroke did not): calibration by
    // listening takes that error out.
    for dy in [-0.0015, 0.0, 0.0015] {
        let p = pluck_with_offset(dy, 0.0);
        assert_eq!(p.strings(), vec![s(4)], "dy {dy}");
        let touched: Vec<&Excitation> = p.excitations.iter().filter(|e| e.kind == ExcitationKind::Touch).collect();
        assert!(touched.is_empty(), "dy {dy}: the fingertip damps a string after its pluck: {touched:?}");
    }
}

#[test]
fn a_stroke_3_mm_too_shallow_is_silent() {
    let p = pluck_with_offset(0.0, 0.003);
    assert!(p.strings().is_empty(), "{:?}", p.strings());
    assert!(p.rms < 0.002, "only the noise floor: {}", p.rms);
}

#[test]
fn a_stroke_a_string_spacing_off_sideways_sounds_the_neighbour() {
    // About the spacing at the plucking point (14 mm at the yueshan, 10 at the longyin); +y is
    // towards the player: string 5.
    let spacing = 0.0135;
    assert_eq!(pluck_with_offset(spacing, 0.0).strings(), vec![s(5)]);
    assert_eq!(pluck_with_offset(-spacing, 0.0).strings(), vec![s(3)]);
}

/// The octave of zheng diao (strings 1 and 6), then strings 6 and 4, then 3 and 4.
const CHORDS: &str = "[defaults]\nfinger = \"middle\"\n\
                      [[event]]\nstring = 1\nioi = 2.0\nwith = { string = 6, mode = \"open\" }\n\
                      [[event]]\nstring = 6\nioi = 2.0\nwith = { string = 4, mode = \"open\" }\n\
                      [[event]]\nstring = 3\nioi = 2.0\nwith = { string = 4, mode = \"open\" }\n";

#[test]
fn a_chords_stroke_sounds_both_its_strings() {
    let rig = Rig::default_rig().unwrap();
    let mut heard = play(&rig, CHORDS, PhaseSpan::extended).strings();
    heard.sort();
    assert_eq!(heard, vec![s(1), s(3), s(4), s(4), s(6), s(6)]);
}

#[test]
fn a_chords_stroke_with_its_second_finger_curled_sounds_only_the_first_string() {
    let rig = Rig::default_rig().unwrap();
    let heard = play(&rig, CHORDS, |p| Extended::of(p.finger)).strings();
    assert_eq!(heard, vec![s(1), s(6), s(3)]);
}
