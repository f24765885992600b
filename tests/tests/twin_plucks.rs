//! A wrong plan sounds wrong in the twin: a stroke 3 mm too shallow is silent, and one a string's
//! spacing off sideways sounds the neighbouring string instead. The nominal stroke leaves its
//! string ringing, also with the arm's registration off by its bound.

use guqin_core::geometry::GuqinGeometry;
use guqin_core::instrument::StringId;
use guqin_core::protocol::{CompileRequest, ExcitationKind, Side};
use guqin_core::rig::Rig;
use guqin_core::score::parse_score;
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
    let score = parse_score("[[event]]\nstring = 4\nioi = 1.0\nfinger = \"index\"\n", "one.toml").unwrap();
    let geometry = GuqinGeometry::nominal(&rig.guqin.model, rig.guqin.pose);
    let schedule = planner::compile(&CompileRequest { score, rig: rig.clone(), geometry }).unwrap();
    // The exact instrument of the rig file, so the offsets are the only error.
    let cfg =
        WorldConfig { pose_mm: 0.0, pose_deg: 0.0, height_mm: 0.0, registration_mm: 0.0, ..WorldConfig::default() };
    let mut world = World::new(&rig, &cfg).unwrap();
    let lead = 2.0;
    let traj = schedule.trajectory(Side::Right);
    let (mut excitations, mut audio) = (Vec::new(), Vec::new());
    while world.time() < lead + 1.0 {
        let t = world.time() - lead;
        let finger = traj.phase_at(t + traj.latency_s).and_then(|p| p.finger);
        world.command(Side::Right, world.time(), traj.sample(t).unwrap(), finger);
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
    // The registration bound of the default twin (2 mm), against the stroke and with it.
    for dy in [-0.002, 0.0, 0.002] {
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
