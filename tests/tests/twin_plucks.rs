//! A wrong plan sounds wrong in the twin: a stroke 3 mm too shallow is silent, and one 8 mm off
//! sideways sounds the neighbouring string instead.

use guqin_core::geometry::GuqinGeometry;
use guqin_core::instrument::StringId;
use guqin_core::protocol::{CompileRequest, ExcitationKind, Side};
use guqin_core::rig::Rig;
use guqin_core::score::parse_score;
use sim::world::{World, WorldConfig};

/// Plays string 4 once with the pluck primitive moved by (dy, dz); the strings it plucked and
/// the RMS of the sound around the onset.
fn pluck_with_offset(dy: f64, dz: f64) -> (Vec<StringId>, f64) {
    let mut rig = Rig::default_rig().unwrap();
    for p in [&mut rig.pluck.hover, &mut rig.pluck.pre_pluck, &mut rig.pluck.pluck, &mut rig.pluck.retract] {
        p[1] += dy;
        p[2] += dz;
    }
    let score = parse_score("[[event]]\nstring = 4\nioi = 1.0\nfinger = \"index\"\n", "one.toml").unwrap();
    let geometry = GuqinGeometry::nominal(&rig.guqin.model, rig.guqin.pose);
    let schedule = planner::compile(&CompileRequest { score, rig: rig.clone(), geometry }).unwrap();
    // The exact instrument of the rig file, so the offsets are the only error.
    let cfg = WorldConfig { pose_mm: 0.0, pose_deg: 0.0, height_mm: 0.0, registration_mm: 0.0, ..WorldConfig::default() };
    let mut world = World::new(&rig, &cfg).unwrap();
    let lead = 2.0;
    let traj = schedule.trajectory(Side::Right);
    let (mut plucked, mut audio) = (Vec::new(), Vec::new());
    while world.time() < lead + 1.0 {
        let t = world.time() - lead;
        let finger = traj.phase_at(t + traj.latency_s).and_then(|p| p.finger);
        world.command(Side::Right, world.time(), traj.sample(t).unwrap(), finger);
        let out = world.step();
        plucked.extend(out.excitations.iter().filter(|e| e.kind == ExcitationKind::Pluck).map(|e| e.string));
        if t > -0.05 && t < 0.3 {
            audio.extend_from_slice(out.samples);
        }
    }
    let rms = (audio.iter().map(|x| x * x).sum::<f64>() / audio.len() as f64).sqrt();
    (plucked, rms)
}

fn s(n: u8) -> StringId {
    StringId::new(n).unwrap()
}

#[test]
fn the_nominal_stroke_plucks_its_string() {
    let (plucked, rms) = pluck_with_offset(0.0, 0.0);
    assert_eq!(plucked, vec![s(4)]);
    assert!(rms > 0.01, "{rms}");
}

#[test]
fn a_stroke_3_mm_too_shallow_is_silent() {
    let (plucked, rms) = pluck_with_offset(0.0, 0.003);
    assert!(plucked.is_empty(), "{plucked:?}");
    assert!(rms < 0.002, "only the noise floor: {rms}");
}

#[test]
fn a_stroke_8_mm_off_sideways_sounds_the_neighbour() {
    // +y is towards the player: string 5.
    let (plucked, _) = pluck_with_offset(0.008, 0.0);
    assert_eq!(plucked, vec![s(5)]);
    let (plucked, _) = pluck_with_offset(-0.008, 0.0);
    assert_eq!(plucked, vec![s(3)]);
}
