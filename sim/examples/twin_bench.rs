//! Benchmark of the twin (run by bench/twin.sh): synthesis speed of seven ringing strings, the
//! whole 1 ms physics step, and the camera's render time per frame.

use std::time::Instant;

use guqin_core::geometry::GuqinGeometry;
use guqin_core::protocol::Side;
use guqin_core::rig::Rig;
use guqin_core::score::Finger;
use sim::camera::{Imaging, render};
use sim::strings::{Instrument, SAMPLE_RATE};
use sim::world::{World, WorldConfig};

fn main() {
    let rig = Rig::default_rig().unwrap();
    // Seven strings plucked every 0.5 s, so every string always rings with all its partials.
    let seconds = 20.0;
    let mut inst = Instrument::new(guqin_core::Tuning::zheng_diao().0);
    let mut buf = vec![0.0; SAMPLE_RATE as usize / 2];
    let t = Instant::now();
    for _ in 0..(seconds * 2.0) as usize {
        for s in &mut inst.strings {
            s.pluck(0.08, 0.1);
        }
        inst.render(&mut buf);
    }
    let synth = seconds / t.elapsed().as_secs_f64();
    println!("synthesis, 7 strings ringing: {synth:.0}x real time on one core");

    let mut world = World::new(&rig, &WorldConfig::default()).unwrap();
    let steps = 10_000;
    let t = Instant::now();
    for k in 0..steps {
        for side in [Side::Left, Side::Right] {
            world.command(side, k as f64 * 1e-3, rig.arm(side).home, Finger::Index.into());
        }
        world.step();
    }
    let physics = steps as f64 * 1e-3 / t.elapsed().as_secs_f64();
    println!("whole twin step (servos, fingertips, contacts, audio): {physics:.0}x real time");

    let g = GuqinGeometry::nominal(&rig.guqin.model, rig.guqin.pose);
    let mut imaging = Imaging::new(1, sim::realism::Realism::Ideal);
    let frames = 5;
    let t = Instant::now();
    for _ in 0..frames {
        render(&rig.camera, &rig.guqin.model, &g, &mut imaging, guqin_core::clock::Stamp::default()).unwrap();
    }
    println!(
        "camera frame 1280x720 (render, blur, noise, two PNGs): {:.0} ms",
        t.elapsed().as_secs_f64() * 1e3 / frames as f64
    );
}
