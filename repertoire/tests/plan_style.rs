//! The style set (thirty phrases written in the style of real pieces: two-string chords,
//! harmonics at many hui, stopped notes anywhere up to the longyin, note values down to 1/8 beat)
//! plans with `--auto-kappa`'s search, at least 90% of it, and every phrase that does not is
//! refused naming its event.

use guqin_core::geometry::GuqinGeometry;
use guqin_core::protocol::CompileRequest;
use guqin_core::rig::Rig;
use guqin_core::score::parse_score;

#[test]
fn at_least_nine_in_ten_style_phrases_plan_and_the_rest_are_refused_naming_the_event() {
    let rig = Rig::default_rig().unwrap();
    let geometry = GuqinGeometry::nominal(&rig.guqin.model, rig.guqin.pose);
    let mut planned = Vec::new();
    for (n, imported) in repertoire::synthetic::style_set(true).iter().enumerate() {
        let score = parse_score(&imported.toml, "style.toml").unwrap();
        let req = CompileRequest { score, rig: rig.clone(), geometry: geometry.clone() };
        match planner::feasible(&req) {
            Ok(slowed) => {
                planner::compile(&slowed).unwrap();
                planned.push(slowed.score.kappa);
            }
            Err(e) => {
                eprintln!("phrase {}: {e}", n + 1);
                assert!(e.event().is_some(), "phrase {}: the refusal names no event: {e}", n + 1);
            }
        }
    }
    eprintln!("{} of 30 plan, kappas {planned:.3?}", planned.len());
    assert!(planned.len() >= 27, "{} of 30 plan", planned.len());
}
