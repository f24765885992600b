//! The offline commands (plan, eval, monitor, deploy): what runs without a session. Uses no
//! other layer of the orchestrator; the drivers plan and score with it.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::Context;
use audio::analysis::{Analyzer, Listening};
use audio::eval::{Heard, Reference, TrialMetrics, evaluate};
use guqin_core::geometry::GuqinGeometry;
use guqin_core::protocol::codec::{peek, split_binary};
use guqin_core::protocol::{CompileRequest, Schedule};
use guqin_core::rig::Rig;
use guqin_core::score::Score;
use transport::{Bus, BusArgs};

/// Compiles against the rig's nominal geometry.
pub fn plan(score: &Score, rig: &Rig) -> Result<Schedule, planner::PlanError> {
    let geometry = GuqinGeometry::nominal(&rig.guqin.model, rig.guqin.pose);
    planner::compile(&CompileRequest { score: score.clone(), rig: rig.clone(), geometry })
}

/// What each gap needs, planned against the rig's nominal geometry, as `plan` plans.
pub fn needs(score: &Score, rig: &Rig) -> Result<Vec<planner::timing::GapNeed>, planner::PlanError> {
    let geometry = GuqinGeometry::nominal(&rig.guqin.model, rig.guqin.pose);
    planner::needs(&CompileRequest { score: score.clone(), rig: rig.clone(), geometry })
}

/// `--auto-kappa`: stretches the score's timing to the smallest feasible kappa when the score
/// is too fast for the arms (planned against the rig's nominal geometry), and slows the left
/// hand's approach and release where its wrist needs it; a feasible score keeps its own tempo.
/// Returns what it changed, a line each, for the operator.
pub fn auto_kappa(score: &mut Score, rig: &mut Rig) -> Result<Vec<String>, planner::PlanError> {
    let geometry = GuqinGeometry::nominal(&rig.guqin.model, rig.guqin.pose);
    auto_kappa_on(score, rig, geometry)
}

/// `auto_kappa` planned against `geometry` (what vision measured, where it has looked already).
pub fn auto_kappa_on(
    score: &mut Score,
    rig: &mut Rig,
    geometry: GuqinGeometry,
) -> Result<Vec<String>, planner::PlanError> {
    let mut feasible = planner::feasible(&CompileRequest { score: score.clone(), rig: rig.clone(), geometry })?;
    if feasible.score.kappa > score.kappa {
        // The margin's kappa is searched from too: feasibility is not monotone in kappa (a
        // stretch moves where a joint's velocity limit binds), 1.02 times a feasible kappa
        // can leave a stroke without a trajectory.
        feasible.score.kappa *= AUTO_KAPPA_MARGIN;
        feasible = planner::feasible(&feasible)?;
    }
    let (needed, contact) = (feasible.score.kappa, feasible.rig.contact);
    let mut said = Vec::new();
    if needed > score.kappa {
        said.push(format!("auto-kappa: kappa {needed:.3} (the score's {:.3} is too fast for the arms)", score.kappa));
        score.kappa = needed;
    } else {
        said.push(format!("auto-kappa: the score's kappa {:.3} is feasible", score.kappa));
    }
    if contact != rig.contact {
        said.push(format!(
            "auto-kappa: the left hand's approach {:.3} s and release {:.3} s (the rig's {:.3} s and {:.3} s are too fast for its wrist here)",
            contact.approach_s, contact.release_s, rig.contact.approach_s, rig.contact.release_s
        ));
        rig.contact = contact;
    }
    let pluck = feasible.rig.pluck;
    if pluck.stroke_s != rig.pluck.stroke_s {
        said.push(format!(
            "auto-kappa: the right hand's stroke {:.3} s (the rig's {:.3} s is too fast for the arm's joints here), \
             its descend and retract slowed as much",
            pluck.stroke_s, rig.pluck.stroke_s
        ));
    }
    if pluck.u != rig.pluck.u {
        said.push(format!(
            "auto-kappa: the right hand plucks at {:.3} of the string (the rig's {:.3} brings the arms together here)",
            pluck.u, rig.pluck.u
        ));
    }
    rig.pluck = pluck;
    Ok(said)
}

/// What `--auto-kappa` adds to the kappa it finds: a run plans against the geometry vision
/// measures, a little off the nominal one the search plans against (and the plan of a search on
/// the measured one differs from its search by numerical noise) (a phrase found feasible at
/// kappa 4.813 on the nominal instrument needed 4.842 on the twin's measured one).
const AUTO_KAPPA_MARGIN: f64 = 1.02;

/// The per-event summary table of `guqin plan`.
pub fn plan_table(s: &Schedule) -> String {
    let branch = |b: Option<u8>| b.map_or("-".to_owned(), |b| b.to_string());
    let mut out =
        String::from("event string mode      hui   finger (score)   t_K s  branch R/L  clearance mm  binding\n");
    let hui = |a: guqin_core::Articulation| match a {
        guqin_core::Articulation::Open => "-".to_owned(),
        guqin_core::Articulation::Harmonic { hui } => hui.to_string(),
        guqin_core::Articulation::Stopped { hui } => format!("{}", hui.value()),
    };
    for e in &s.events {
        out += &format!(
            "{:>5} {:>6} {:<9} {:>4}   {:<6} ({:<6}) {:>7.3}  {:>10}  {:>12}  {}\n",
            e.index,
            e.string.to_string(),
            e.articulation.mode_name(),
            hui(e.articulation),
            e.finger.name(),
            e.score_finger.name(),
            e.t_k,
            format!("{}/{}", branch(e.right_branch), branch(e.left_branch)),
            e.clearance_m.map_or("-".to_owned(), |c| format!("{:.1}", c * 1e3)),
            e.binding_limit.map_or(e.binding.to_string(), |l| format!("{} ({l})", e.binding))
        );
        if !e.ornaments.is_empty() {
            out += &format!("{:>5} {}\n", "~", ornaments_line(&e.ornaments));
        }
        // A chord's other string, in the same stroke.
        if let Some(w) = e.with {
            out += &format!(
                "{:>5} {:>6} {:<9} {:>4}   {:<6} ({:<6})\n",
                "+",
                w.string.to_string(),
                w.articulation.mode_name(),
                hui(w.articulation),
                w.finger.name(),
                w.score_finger.map_or("-", |f| f.name())
            );
        }
    }
    out += &format!("duration {:.2} s (motion, from T0), schedule id {}\n", s.duration_s, s.id);
    if let Some(c) = &s.clearance {
        out += &format!(
            "closest approach {:.1} mm: {} and {} at {:.3} s (no collision; within position, velocity, acceleration limits)\n",
            c.distance_m * 1e3,
            c.bodies[0],
            c.bodies[1],
            c.t_s
        );
    }
    out
}

/// How many of the most time-limited events `guqin plan` names.
pub const MOST_LIMITED: usize = 10;

/// The tempo a plan reached and its most time-limited events: kappa against the score's own,
/// then the `MOST_LIMITED` gaps whose need takes the largest share of what the score gives them,
/// each with the arm and what sets its need (a joint's velocity or acceleration limit along its
/// travel, or the fixed intervals of its primitives).
pub fn tempo_table(kappa: f64, written_kappa: f64, needs: &[planner::timing::GapNeed]) -> String {
    let mut out = if kappa > written_kappa + 1e-9 {
        format!("tempo: kappa {kappa:.3}, {:.2}x slower than the score's {written_kappa:.3}\n", kappa / written_kappa)
    } else {
        format!("tempo: kappa {kappa:.3}, the score's own\n")
    };
    let mut ranked: Vec<&planner::timing::GapNeed> = needs.iter().collect();
    ranked.sort_by(|a, b| (b.need.need_s / b.given_s).total_cmp(&(a.need.need_s / a.given_s)));
    if ranked.is_empty() {
        return out;
    }
    let shown = ranked.len().min(MOST_LIMITED);
    out += &format!("the {shown} most time-limited events (what the arms need of the gap to the next):\n");
    out += "event  arm    need s  given s  share  limited by\n";
    for g in ranked.into_iter().take(shown) {
        let n = &g.need;
        let arm = match n.bound {
            guqin_core::protocol::Bound::LeftArm => "left",
            _ => "right",
        };
        let by = match n.limit {
            Some(l) if n.travel_s >= n.fixed_s => format!("{l} (travel {:.3} s, fixed {:.3} s)", n.travel_s, n.fixed_s),
            _ => format!("fixed intervals {:.3} s (travel {:.3} s)", n.fixed_s, n.travel_s),
        };
        out += &format!(
            "{:>5}  {:<5} {:>7.3}  {:>7.3}  {:>4.0} %  {by}\n",
            g.event,
            arm,
            n.need_s,
            g.given_s,
            100.0 * n.need_s / g.given_s
        );
    }
    out
}

/// What the left hand does with a note, in performance time after its pluck: `chuo from 200 c
/// in 0.150 s; slide to hui 9 at +0.500 s in 0.150 s; yin 30 c at 5.00 Hz from +0.150 s`.
fn ornaments_line(o: &guqin_core::ornament::Ornaments) -> String {
    let approach = o.approach.iter().map(|a| format!("{} from {:.0} c in {:.3} s", a.kind, a.cents, a.dur));
    let slides = o.slides.iter().map(|s| format!("slide to hui {} at +{:.3} s in {:.3} s", s.to.value(), s.at, s.dur));
    let vibrato =
        o.vibrato.iter().map(|v| format!("{} {:.0} c at {:.2} Hz from +{:.3} s", v.kind, v.width, v.rate, v.start));
    approach.chain(slides).chain(vibrato).collect::<Vec<_>>().join("; ")
}

/// The twin's ideal performance of `score_file` (no robots), its strings detuned as the twin
/// of `seed`: a reference template, written to `wav` by `sim-world render` from `bins`.
pub fn render_reference(bins: &Path, score_file: &Path, seed: u64, wav: &Path) -> anyhow::Result<()> {
    let sim = bins.join("sim-world");
    let out = std::process::Command::new(&sim)
        .args(["render", &score_file.to_string_lossy(), "--out", &wav.to_string_lossy(), "--seed", &seed.to_string()])
        .output()
        .with_context(|| format!("running {}", sim.display()))?;
    if !out.status.success() {
        anyhow::bail!("sim-world render: {}", String::from_utf8_lossy(&out.stderr).trim());
    }
    Ok(())
}

/// Table-I metrics of each trial recording against a reference recording, or against the
/// score's ideal timing when there is none.
pub fn eval(score: &Score, reference: Option<&Path>, trials: &[PathBuf]) -> anyhow::Result<Vec<TrialMetrics>> {
    let cands = Listening::of_score(score);
    // What was heard in a recording, and how loud each was.
    let listen = |p: &Path| -> anyhow::Result<(Vec<Heard>, Vec<f64>)> {
        let samples = audio::source::load_wav(p)?;
        Ok(Analyzer::analyse(cands.clone(), &samples)
            .iter()
            .map(|d| (Heard { t: d.onset_s(), string: d.string, f0: d.f0, slide: d.slide }, d.loudness_dbfs))
            .unzip())
    };
    let (refs, reference_db): (Vec<Reference>, Vec<f64>) = match reference {
        Some(r) => {
            let (heard, db) = listen(r)?;
            heard
                .into_iter()
                .zip(db)
                .filter_map(|(h, db)| Some((Reference { t: h.t, string: h.string?, f0: h.f0, slide: false }, db)))
                .unzip()
        }
        None => score
            .ideal_onsets()
            .into_iter()
            .zip(&score.events)
            .map(|(t, e)| {
                (
                    Reference { t, string: e.string, f0: score.tuning.pitch(e.string, e.articulation), slide: false },
                    f64::NAN,
                )
            })
            .unzip(),
    };
    trials
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let (heard, db) = listen(p)?;
            let mut m = evaluate(i + 1, &refs, &heard);
            if reference.is_some() {
                m.level_mae_db = audio::eval::level_mae(&refs, &reference_db, &heard, &db);
            }
            Ok(m)
        })
        .collect()
}

/// At most 400 characters of `text`.
fn shorten(text: &str) -> String {
    match text.char_indices().nth(400) {
        Some((cut, _)) => format!("{}...", &text[..cut]),
        None => text.to_owned(),
    }
}

/// Prints every sample under `guqin/{rig}/**`: key, size and the decoded JSON (the header of a
/// binary frame).
pub fn monitor(args: &BusArgs, duration: Option<Duration>, skip: &[String]) -> anyhow::Result<()> {
    let bus = Bus::observer(args).context("opening the bus")?;
    let keys = bus.keys().clone();
    let sub = bus.subscribe_raw(&keys.all(), 65_536)?;
    // A late joiner: the current schedule, if a performance holds one.
    if let Ok(bytes) = bus.query_bytes(&keys.schedule(), Vec::new(), Duration::from_millis(500)) {
        println!("schedule (current) [{} B] {}", bytes.len(), shorten(&String::from_utf8_lossy(&bytes)));
    }
    let stop = transport::shutdown_flag();
    let end = duration.map(|d| Instant::now() + d);
    while !stop.load(std::sync::atomic::Ordering::Relaxed) && end.is_none_or(|e| Instant::now() < e) {
        let Ok(Some(s)) = sub.recv_timeout(Duration::from_millis(100)) else { continue };
        let key = keys.relative(s.key_expr().as_str()).to_owned();
        if skip.iter().any(|k| key.starts_with(k.as_str())) {
            continue;
        }
        let bytes = s.payload().to_bytes();
        let text = match split_binary(&bytes) {
            Ok((header, payload)) => format!("{} + {} bytes", String::from_utf8_lossy(header), payload.len()),
            Err(_) => match peek(&bytes) {
                Ok(_) => String::from_utf8_lossy(&bytes).into_owned(),
                Err(e) => format!("(undecodable: {e})"),
            },
        };
        println!("{key} [{} B] {}", bytes.len(), shorten(&text));
    }
    Ok(())
}

/// Writes a deployment's Zenoh configuration to `out`: `router.json5` (users from
/// `credentials.txt` beside it, the rig's access control) and `<role>.json5` per host role,
/// reaching the router at `router`; with `tls`, the certificates in that folder. With
/// `new_credentials`, `credentials.txt` too. Returns the files written.
pub fn deploy(
    keys: &guqin_core::protocol::Keys,
    router: &[String],
    listen: &[String],
    tls: Option<&Path>,
    new_credentials: bool,
    out: &Path,
) -> anyhow::Result<Vec<std::path::PathBuf>> {
    use transport::deploy::{Role, Tls, host_config, router_config};
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let tls = tls.map(|d| Tls { ca: d.join("ca.pem"), cert: d.join("router.pem"), key: d.join("router-key.pem") });
    let router_header = "The router: every host connects to it. Generated by `guqin deploy`.\nguqin router --config router.json5 --credentials credentials.txt\n(or: zenohd -c router.json5, run in this folder)";
    let mut files = vec![(
        out.join("router.json5"),
        router_header.to_owned(),
        router_config(keys, listen, Path::new("credentials.txt"), tls.as_ref()),
    )];
    for role in Role::ALL {
        let nodes: Vec<&str> = role.nodes().iter().map(|n| n.binary()).collect();
        let start: Vec<String> = nodes
            .iter()
            .filter(|b| **b != "guqin")
            .map(|b| format!("{b} --rig {} --config {}.json5 --credentials credentials.txt", keys.rig(), role.name()))
            .collect();
        let header = format!(
            "Host role {}: {}. Generated by `guqin deploy`.\n{}",
            role.name(),
            nodes.join(", "),
            start.join("\n")
        );
        files.push((out.join(format!("{}.json5", role.name())), header, host_config(router, tls.as_ref())));
    }
    let mut written = Vec::new();
    for (path, header, config) in files {
        let comment: String = header.lines().map(|l| format!("// {l}\n")).collect();
        std::fs::write(&path, comment + &serde_json::to_string_pretty(&config)? + "\n")
            .with_context(|| format!("writing {}", path.display()))?;
        written.push(path);
    }
    if new_credentials {
        let path = out.join("credentials.txt");
        std::fs::write(&path, transport::deploy::new_credentials(&transport::deploy::users())?)?;
        written.push(path);
    }
    Ok(written)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn timeline_shows_every_onset_and_the_gate_of_every_harmonic() {
        let score = guqin_core::score::load_score(
            &std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scores/cang-hai-xiao-h7.toml"),
        )
        .unwrap();
        let rig = guqin_core::rig::Rig::default_rig().unwrap();
        let s = plan(&score, &rig).unwrap();
        let svg = run::report::timeline_svg(&s);
        assert!(svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"));
        assert_eq!(svg.matches("stroke=\"#c0392b\"").count(), s.events.len(), "one onset line per event");
        let harmonics = s.events.iter().filter(|e| e.articulation.mode_name() == "harmonic").count();
        assert!(harmonics > 0);
        assert_eq!(svg.matches("fill=\"#3a9a4a\"").count(), harmonics, "one gate interval per harmonic pluck");
        assert_eq!(svg.matches("<rect").count(), 1 + s.right.phases.len() + s.left.phases.len() + harmonics);
    }

    #[test]
    fn the_tempo_table_ranks_the_gaps_by_their_share_and_names_what_limits_each() {
        use guqin_core::protocol::{Bound, JointLimit, Quantity};
        use planner::timing::{GapNeed, Need};
        let need = |event, given_s, need_s, bound, travel_s, limit| GapNeed {
            event,
            given_s,
            need: Need { need_s, bound, fixed_s: need_s - travel_s, travel_s, limit },
        };
        let joint4 = Some(JointLimit { joint: 4, quantity: Quantity::Velocity });
        let needs = [
            need(1, 1.0, 0.3, Bound::RightArm, 0.0, None),
            need(2, 1.0, 0.9, Bound::RightArm, 0.6, joint4),
            need(3, 0.5, 0.4, Bound::LeftArm, 0.1, None),
        ];
        let table = tempo_table(1.45, 1.0, &needs);
        let rows: Vec<&str> = table.lines().skip(3).collect();
        assert!(table.starts_with("tempo: kappa 1.450, 1.45x slower than the score's 1.000"), "{table}");
        assert!(rows[0].starts_with("    2  right") && rows[0].contains("joint 4 velocity (travel 0.600 s"), "{table}");
        assert!(rows[1].starts_with("    3  left") && rows[1].contains("80 %  fixed intervals 0.300 s"), "{table}");
        assert!(rows[2].starts_with("    1  right"), "{table}");
        assert!(tempo_table(1.0, 1.0, &[]).starts_with("tempo: kappa 1.000, the score's own"));
    }

    #[test]
    fn the_plan_table_says_what_the_left_hand_does_with_each_ornamented_note() {
        use guqin_core::ornament::{ApproachKind, Ornaments, Slide, VibratoKind};
        let o = Ornaments {
            approach: Some(ApproachKind::Chuo.default()),
            vibrato: Some(guqin_core::ornament::Vibrato { start: 0.4, ..VibratoKind::Yin.default() }),
            slides: vec![Slide { to: guqin_core::instrument::HuiPosition::new(9.0).unwrap(), at: 0.2, dur: 0.15 }],
        };
        assert_eq!(
            ornaments_line(&o),
            "chuo from 200 c in 0.150 s; slide to hui 9 at +0.200 s in 0.150 s; yin 30 c at 5.00 Hz from +0.400 s"
        );
    }
}
