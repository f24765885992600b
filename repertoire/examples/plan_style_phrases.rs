//! The style set (`repertoire::synthetic::style_set`: thirty phrases written in the style of
//! real pieces) planned as `guqin plan --auto-kappa` does: one line per phrase (its notes, the
//! kappa the plan needed, or the refusal), then the share planned and the kappa distribution.
//!
//!     cargo run -p repertoire --example plan_style_phrases [-- --chords] [--write DIR] [--rig-file FILE]

use guqin_core::geometry::GuqinGeometry;
use guqin_core::protocol::CompileRequest;
use guqin_core::rig::Rig;
use guqin_core::score::parse_score;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let value = |flag: &str| args.iter().position(|a| a == flag).and_then(|i| args.get(i + 1));
    let chords = args.iter().any(|a| a == "--chords");
    // `--write DIR`: each phrase's score TOML there too, for `guqin plan` by hand.
    let write = value("--write").map(std::path::PathBuf::from);
    let rig = Rig::load_or_default(value("--rig-file").map(std::path::Path::new)).expect("the rig");
    let geometry = GuqinGeometry::nominal(&rig.guqin.model, rig.guqin.pose);
    let mut kappas = Vec::new();
    for (n, imported) in repertoire::synthetic::style_set(chords).iter().enumerate() {
        let score = parse_score(&imported.toml, "style.toml").expect("it checks");
        if let Some(dir) = &write {
            std::fs::create_dir_all(dir)
                .and_then(|()| std::fs::write(dir.join(format!("style-{}.toml", n + 1)), &imported.toml))
                .expect("writing");
        }
        let started = std::time::Instant::now();
        let req = CompileRequest { score, rig: rig.clone(), geometry: geometry.clone() };
        let head = format!(
            "phrase {:2}: {:2} events ({} chords, {:2} harmonics, {:2} stopped)",
            n + 1,
            imported.events,
            imported.chords,
            imported.harmonics,
            imported.stopped
        );
        match planner::feasible(&req) {
            Ok(slowed) => {
                let slowdown = slowed.rig.contact.approach_s / req.rig.contact.approach_s;
                let mut slower =
                    if slowdown > 1.0 { format!(", contact primitives {slowdown:.2}x slower") } else { String::new() };
                let stroke = slowed.rig.pluck.stroke_s / req.rig.pluck.stroke_s;
                if stroke > 1.0 {
                    slower += &format!(", pluck {stroke:.2}x slower");
                }
                if slowed.rig.pluck.u != req.rig.pluck.u {
                    slower += &format!(", plucked at {:.3} of the string", slowed.rig.pluck.u);
                }
                let kappa = slowed.score.kappa;
                println!("{head}: plans at kappa {kappa:.3}{slower} ({:.1} s)", started.elapsed().as_secs_f64());
                kappas.push(kappa);
            }
            Err(e) => println!("{head}: refused: {e}"),
        }
    }
    kappas.sort_by(f64::total_cmp);
    let q = |p: f64| kappas.get(((kappas.len() as f64 - 1.0) * p).round() as usize).copied().unwrap_or(f64::NAN);
    println!(
        "{} of 30 plan; kappa min {:.3}, median {:.3}, p90 {:.3}, max {:.3}; at kappa 1: {}",
        kappas.len(),
        q(0.0),
        q(0.5),
        q(0.9),
        q(1.0),
        kappas.iter().filter(|k| **k <= 1.0).count()
    );
}
