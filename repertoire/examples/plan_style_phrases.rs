//! Thirty phrases written in the style of real pieces (synthetic: harmonics at many hui, stopped
//! notes anywhere up to the longyin, note values down to 1/8 beat, chords where asked), imported
//! as `guqin import` does and planned as `guqin plan --auto-kappa` does: one line per phrase
//! (its notes, the kappa the plan needed, or the refusal), then the share planned and the kappa
//! distribution.
//!
//!     cargo run -p repertoire --example plan_style_phrases [-- --chords] [--write DIR] [--rig-file FILE]

use guqin_core::geometry::GuqinGeometry;
use guqin_core::instrument::Tuning;
use guqin_core::protocol::CompileRequest;
use guqin_core::rig::Rig;
use guqin_core::score::parse_score;
use repertoire::synthetic::{Style, phrase_xml};
use repertoire::{Key, Options, import, musicxml};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let chords = args.iter().any(|a| a == "--chords");
    // `--write DIR`: each phrase's score TOML there too, for `guqin plan` by hand.
    let write = args.iter().position(|a| a == "--write").and_then(|i| args.get(i + 1)).map(std::path::PathBuf::from);
    // `--rig-file FILE`: another rig (slower contact primitives, say).
    let rig_file = args.iter().position(|a| a == "--rig-file").and_then(|i| args.get(i + 1)).map(std::path::Path::new);
    let rig = Rig::load_or_default(rig_file).expect("the rig");
    let geometry = GuqinGeometry::nominal(&rig.guqin.model, rig.guqin.pose);
    let key = Key::parse("F").expect("a key");
    let options = Options { key: Some(key), bpm: Some(60.0), ..Options::default() };
    let (mut kappas, mut refusals) = (Vec::new(), Vec::new());
    for seed in 1..=30u64 {
        let notes = 8 + (seed as usize % 5) * 8;
        let style = Style { chords: if chords { 0.05 } else { 0.0 }, ..Style::qin(notes) };
        let xml = phrase_xml(&style, &Tuning::zheng_diao(), key, seed);
        let piece = musicxml::parse(&xml).expect("a synthetic phrase reads");
        let imported = import(&piece, &format!("style-{seed}"), "synthetic", &options).expect("it imports");
        let score = parse_score(&imported.toml, "style.toml").expect("it checks");
        if let Some(dir) = &write {
            std::fs::create_dir_all(dir)
                .and_then(|()| std::fs::write(dir.join(format!("style-{seed}.toml")), &imported.toml))
                .expect("writing");
        }
        let started = std::time::Instant::now();
        let req = CompileRequest { score, rig: rig.clone(), geometry: geometry.clone() };
        let result =
            planner::feasible(&req).map(|r| (r.score.kappa, r.rig.contact.approach_s / req.rig.contact.approach_s));
        let head = format!(
            "phrase {seed:2}: {:2} events ({} chords, {:2} harmonics, {:2} stopped)",
            imported.events, imported.chords, imported.harmonics, imported.stopped
        );
        match result {
            Ok((kappa, slowdown)) => {
                let slower =
                    if slowdown > 1.0 { format!(", contact primitives {slowdown:.2}x slower") } else { String::new() };
                println!("{head}: plans at kappa {kappa:.3}{slower} ({:.1} s)", started.elapsed().as_secs_f64());
                kappas.push(kappa);
            }
            Err(e) => {
                println!("{head}: refused: {e}");
                refusals.push(e.to_string());
            }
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
