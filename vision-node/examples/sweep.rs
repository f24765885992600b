//! Vision over many twin seeds: `cargo run --release -p vision-node --example sweep -- ideal|lab
//! FIRST LAST` locates the perturbed instrument of every seed through that camera and prints,
//! per seed, the errors against the truth or the refusal, then how many were within the bounds
//! (strings 0.5 mm RMS, hui 1.0 mm, pose 0.3 deg), refused, or returned outside them, with the
//! errors' median, 95th percentile and largest.

use guqin_core::clock::Stamp;
use guqin_core::rig::Rig;

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [look, first, last] = args.as_slice() else {
        anyhow::bail!("usage: sweep ideal|lab FIRST LAST");
    };
    let look = match look.as_str() {
        "ideal" => sim::camera::Look::ideal(),
        "lab" => sim::camera::Look::lab(),
        other => anyhow::bail!("unknown look {other:?}: ideal or lab"),
    };
    let rig = Rig::default_rig()?;
    let (mut within, mut refused, mut outside) = (0, 0, 0);
    let mut errors: [Vec<f64>; 3] = Default::default();
    for seed in first.parse::<u64>()?..=last.parse::<u64>()? {
        let world = sim::world::World::new(&rig, &sim::world::WorldConfig { seed, ..Default::default() })?;
        let truth = world.geometry();
        let mut imaging = sim::camera::Imaging::with_look(seed, look);
        let frame = sim::camera::render(&rig.camera, &rig.guqin.model, truth, &mut imaging, Stamp(0))?;
        match vision::locate(&frame, &rig) {
            Ok(found) => {
                let a = found.geometry.accuracy(truth);
                let ok = a.string_rms_mm <= 0.5 && a.hui_max_mm <= 1.0 && a.pose_deg <= 0.3;
                println!(
                    "seed {seed:>5}: strings {:.3} mm rms, hui {:.3} mm, pose {:.4} deg{}",
                    a.string_rms_mm,
                    a.hui_max_mm,
                    a.pose_deg,
                    if ok { "" } else { "  OUTSIDE THE BOUNDS" }
                );
                if ok {
                    within += 1
                } else {
                    outside += 1
                }
                for (e, v) in errors.iter_mut().zip([a.string_rms_mm, a.hui_max_mm, a.pose_deg]) {
                    e.push(v);
                }
            }
            Err(e) => {
                println!("seed {seed:>5}: refused: {e}");
                refused += 1;
            }
        }
    }
    println!("{within} within the bounds, {refused} refused, {outside} returned outside them");
    for (name, mut e) in ["strings mm rms", "hui mm", "pose deg"].into_iter().zip(errors) {
        e.sort_by(f64::total_cmp);
        if let Some(max) = e.last() {
            let at = |q: f64| e[((e.len() - 1) as f64 * q).round() as usize];
            println!("{name}: median {:.3}, p95 {:.3}, largest {max:.3}", at(0.5), at(0.95));
        }
    }
    Ok(())
}
