//! What the Foxglove 3D panel draws, built from the rig and the located instrument: the guqin
//! (body, strings, hui) and the hands' fingertips on `/scene`; both arms as a URDF whose links
//! are the `/tf` frames and whose joints are the `/joint_states` names (on `/robot_description`,
//! where the app's 3D panel looks for a robot); the events as markers on the strings on `/markers` (commanded and heard as they
//! happen, and once a trial is scored correct green, wrong orange, missed red).

use std::fmt::Write as _;

use audio::eval::{EventOutcome, Outcome};
use foxglove::schemas::{
    Color, CubePrimitive, Duration, LinePrimitive, Point3, Pose, Quaternion, SceneEntity, SceneEntityDeletion,
    SceneUpdate, SpherePrimitive, TextPrimitive, Timestamp, Vector3, scene_entity_deletion,
};
use guqin_core::clock::Stamp;
use guqin_core::geometry::{GuqinGeometry, GuqinModel};
use guqin_core::instrument::{Articulation, StringId};
use guqin_core::protocol::{ScheduledEvent, Side};
use guqin_core::rig::Rig;
use guqin_core::robot::ArmModel;
use guqin_core::score::Extended;
use nalgebra::{Isometry3, UnitQuaternion, Vector3 as V3};

/// Outcome colours of the markers (the README's legend).
pub const CORRECT: Color = rgba(0.15, 0.75, 0.2, 1.0);
pub const WRONG: Color = rgba(1.0, 0.55, 0.0, 1.0);
pub const MISSED: Color = rgba(0.9, 0.1, 0.1, 1.0);
/// A pluck as the right arm strikes, and a note as the audio node hears it.
pub const COMMANDED: Color = rgba(1.0, 1.0, 1.0, 0.9);
pub const HEARD: Color = rgba(0.25, 0.6, 1.0, 0.9);
/// How long a commanded or heard marker stays up, ns.
const FLASH_NS: u32 = 400_000_000;
/// Marker diameter, and how far above the string it sits, m.
const MARKER_M: f64 = 0.012;
const ABOVE_M: f64 = 0.008;

const fn rgba(r: f64, g: f64, b: f64, a: f64) -> Color {
    Color { r, g, b, a }
}

/// The `/tf` frame of an arm's base, and of the link a joint of its chain moves.
pub fn base_frame(side: Side) -> String {
    format!("{side}_base")
}

pub fn link_frame(side: Side, joint: &str) -> String {
    format!("{side}_{joint}")
}

pub fn time(at: Stamp) -> Timestamp {
    let t = at.0.max(0);
    Timestamp::new((t / 1_000_000_000) as u32, (t % 1_000_000_000) as u32)
}

pub fn quaternion(q: &UnitQuaternion<f64>) -> Quaternion {
    Quaternion { x: q.i, y: q.j, z: q.k, w: q.w }
}

fn point(p: nalgebra::Point3<f64>) -> Point3 {
    Point3 { x: p.x, y: p.y, z: p.z }
}

fn at_point(p: nalgebra::Point3<f64>) -> Pose {
    Pose {
        position: Some(Vector3 { x: p.x, y: p.y, z: p.z }),
        orientation: Some(quaternion(&UnitQuaternion::identity())),
    }
}

fn sphere(p: nalgebra::Point3<f64>, diameter: f64, color: Color) -> SpherePrimitive {
    SpherePrimitive {
        pose: Some(at_point(p)),
        size: Some(Vector3 { x: diameter, y: diameter, z: diameter }),
        color: Some(color),
    }
}

/// The guqin body as a board, each string as a line and each hui as a pearl, in the world frame.
pub fn instrument(g: &GuqinGeometry, m: &GuqinModel, at: Stamp) -> SceneEntity {
    let world = g.world_from_guqin.iso();
    let strings = g
        .strings
        .iter()
        .map(|s| LinePrimitive {
            pose: Some(at_point(nalgebra::Point3::origin())),
            thickness: 0.0015,
            points: vec![point(world * s.yueshan), point(world * s.longyin)],
            color: Some(rgba(0.9, 0.85, 0.7, 1.0)),
            ..LinePrimitive::default()
        })
        .collect();
    let (x0, x1) = (m.board_x[0], m.board_x[1]);
    let centre = world * nalgebra::Point3::new((x0 + x1) / 2.0, 0.0, -m.board_thickness / 2.0);
    let body = CubePrimitive {
        pose: Some(Pose { orientation: Some(quaternion(&world.rotation)), ..at_point(centre) }),
        size: Some(Vector3 { x: x1 - x0, y: m.board_width, z: m.board_thickness }),
        color: Some(rgba(0.45, 0.27, 0.15, 1.0)),
    };
    let hui = g.hui.iter().map(|h| sphere(world * h, 0.006, rgba(0.95, 0.95, 0.9, 1.0))).collect();
    SceneEntity {
        timestamp: Some(time(at)),
        frame_id: "world".into(),
        id: "guqin".into(),
        cubes: vec![body],
        lines: strings,
        spheres: hui,
        ..SceneEntity::default()
    }
}

/// Each hand's fingertips in its working posture, on its arm's last `/tf` frame (so that they
/// follow the arm); `arms` are the rig's arm models.
pub fn fingertips(rig: &Rig, arms: &[(Side, ArmModel)], at: Stamp) -> anyhow::Result<Vec<SceneEntity>> {
    arms.iter()
        .map(|(side, model)| {
            let (side, hand) = (*side, rig.hand(*side)?);
            let flange = model.joints().last().map(|(name, _, _)| link_frame(side, name)).unwrap_or(base_frame(side));
            let spheres = hand
                .fingers
                .keys()
                .filter_map(|f| hand.tip_in_flange(*f, Extended::of([*f])))
                .map(|tip| sphere(tip, 2.0 * hand.tip_radius, rgba(0.95, 0.75, 0.6, 1.0)))
                .collect();
            Ok(SceneEntity {
                timestamp: Some(time(at)),
                frame_id: flange,
                id: format!("{side}_fingertips"),
                frame_locked: true,
                spheres,
                ..SceneEntity::default()
            })
        })
        .collect()
}

/// Where on the instrument a note of an event sounds, in the world: at its hui for a harmonic
/// or a stopped note, at the right hand's pluck point for an open string; a little above the
/// string so that the marker shows.
pub fn spot(g: &GuqinGeometry, rig: &Rig, string: StringId, articulation: &Articulation) -> nalgebra::Point3<f64> {
    let u = articulation.left_fraction().unwrap_or(rig.pluck.u);
    let world = g.world_from_guqin.iso();
    world * (g.string(string).at(u) + g.board_normal * ABOVE_M)
}

/// A labelled marker (a scored event) stays; one without a label flashes for `FLASH_NS`.
fn marker(id: String, spots: &[nalgebra::Point3<f64>], color: Color, label: Option<String>, at: Stamp) -> SceneEntity {
    let lifetime = if label.is_some() { None } else { Some(Duration::new(0, FLASH_NS)) };
    let texts = label
        .into_iter()
        .zip(spots.first())
        .map(|(text, p)| TextPrimitive {
            pose: Some(at_point(p + V3::z() * 0.015)),
            billboard: true,
            font_size: 0.015,
            scale_invariant: false,
            color: Some(color),
            text,
        })
        .collect();
    SceneEntity {
        timestamp: Some(time(at)),
        frame_id: "world".into(),
        id,
        lifetime,
        spheres: spots.iter().map(|p| sphere(*p, MARKER_M, color)).collect(),
        texts,
        ..SceneEntity::default()
    }
}

/// The strings an event plucks, marked as the right arm strikes.
pub fn commanded(g: &GuqinGeometry, rig: &Rig, event: &ScheduledEvent, at: Stamp) -> SceneUpdate {
    let spots: Vec<_> = event.notes().map(|(s, a, _)| spot(g, rig, s, &a)).collect();
    SceneUpdate { deletions: vec![], entities: vec![marker("commanded".into(), &spots, COMMANDED, None, at)] }
}

/// A note the audio node heard on `string`, at the pluck point (which of the string's
/// positions sounded it is for the scoring to say).
pub fn heard(g: &GuqinGeometry, rig: &Rig, string: StringId, at: Stamp) -> SceneUpdate {
    let p = spot(g, rig, string, &Articulation::Open);
    SceneUpdate { deletions: vec![], entities: vec![marker(format!("heard-{string}"), &[p], HEARD, None, at)] }
}

/// A scored trial: one marker per event (and per slide's note, at the position it slid to),
/// coloured by its outcome and labelled with its number, in place of the previous trial's.
pub fn outcomes(
    g: &GuqinGeometry,
    rig: &Rig,
    events: &[ScheduledEvent],
    outcomes: &[EventOutcome],
    at: Stamp,
) -> SceneUpdate {
    let entities = outcomes
        .iter()
        .filter_map(|o| {
            let e = events.iter().find(|e| e.index == o.index)?;
            let spots: Vec<_> = match o.slide {
                Some(n) => {
                    let to = e.ornaments.slides.get(n.checked_sub(1)?)?.to;
                    vec![spot(g, rig, e.string, &Articulation::Stopped { hui: to })]
                }
                None => e.notes().map(|(s, a, _)| spot(g, rig, s, &a)).collect(),
            };
            let color = match o.outcome {
                Outcome::Correct => CORRECT,
                Outcome::Wrong => WRONG,
                Outcome::Unmatched => MISSED,
            };
            let id = match o.slide {
                Some(n) => format!("event-{}-slide-{n}", o.index),
                None => format!("event-{}", o.index),
            };
            Some(marker(id, &spots, color, Some(o.index.to_string()), at))
        })
        .collect();
    SceneUpdate { deletions: vec![clear(at)], entities }
}

/// Removes every marker older than `at` (a new trial's or scoring's start).
pub fn clear(at: Stamp) -> SceneEntityDeletion {
    SceneEntityDeletion {
        timestamp: Some(time(at)),
        r#type: scene_entity_deletion::Type::All as i32,
        id: String::new(),
    }
}

/// Both arms of `rig` as one URDF: a `world` root, each arm's base where the rig puts it, each
/// link named as its `/tf` frame and each joint as its `/joint_states` entry. The links are
/// drawn as the capsules the planner checks for collisions (a cylinder from each joint to the
/// next, a ball at each joint), the hand as its palm and one rod to each fingertip.
pub fn urdf(rig: &Rig) -> anyhow::Result<String> {
    let mut xml = format!("<?xml version=\"1.0\"?>\n<robot name=\"{}\">\n  <link name=\"world\"/>\n", rig.name);
    for side in [Side::Right, Side::Left] {
        let (arm, model, hand) = (rig.arm(side), rig.arm_model(side)?, rig.hand(side)?);
        let colour = match side {
            Side::Right => "0.55 0.6 0.7 1",
            Side::Left => "0.7 0.62 0.5 1",
        };
        let joints: Vec<_> = model.joints().collect();
        let mut parent = base_frame(side);
        let mut moving = 0;
        let first = joints.first().map_or(V3::zeros(), |(_, o, _)| o.translation.vector);
        let mut visuals = segment(&first, arm.link_radius, colour);
        xml += &link(&parent, &visuals);
        xml += &joint(&format!("{side}_mount"), "world", &parent, &arm.base.iso(), None, None);
        for (i, (name, origin, axis)) in joints.iter().enumerate() {
            let child = link_frame(side, name);
            visuals = ball(arm.link_radius, colour);
            match joints.get(i + 1) {
                Some((_, next, _)) => visuals += &segment(&next.translation.vector, arm.link_radius, colour),
                None => {
                    let palm = V3::z() * hand.palm_length;
                    visuals += &segment(&palm, hand.palm_radius, colour);
                    for f in hand.fingers.keys() {
                        if let Some(tip) = hand.tip_in_flange(*f, Extended::of([*f])) {
                            visuals += &rod(&palm, &tip.coords, hand.tip_radius * 0.7, "0.95 0.75 0.6 1");
                        }
                    }
                }
            }
            xml += &link(&child, &visuals);
            let limit = axis.and_then(|_| model.limits.get(moving));
            moving += usize::from(axis.is_some());
            xml += &joint(&child, &parent, &child, origin, *axis, limit);
            parent = child;
        }
    }
    xml += "</robot>\n";
    Ok(xml)
}

fn link(name: &str, visuals: &str) -> String {
    format!("  <link name=\"{name}\">\n{visuals}  </link>\n")
}

fn joint(
    name: &str,
    parent: &str,
    child: &str,
    origin: &Isometry3<f64>,
    axis: Option<&nalgebra::Unit<V3<f64>>>,
    limit: Option<&guqin_core::robot::JointLimit>,
) -> String {
    let kind = if axis.is_some() { "revolute" } else { "fixed" };
    let mut xml = format!("  <joint name=\"{name}\" type=\"{kind}\">\n    {}\n", origin_xml(origin));
    let _ = writeln!(xml, "    <parent link=\"{parent}\"/>\n    <child link=\"{child}\"/>");
    if let Some(a) = axis {
        let _ = writeln!(xml, "    <axis xyz=\"{} {} {}\"/>", a.x, a.y, a.z);
    }
    if let Some(l) = limit {
        let _ = writeln!(
            xml,
            "    <limit lower=\"{}\" upper=\"{}\" effort=\"0\" velocity=\"{}\"/>",
            l.lower, l.upper, l.velocity
        );
    }
    xml + "  </joint>\n"
}

fn origin_xml(iso: &Isometry3<f64>) -> String {
    let t = iso.translation.vector;
    let (r, p, y) = iso.rotation.euler_angles();
    format!("<origin xyz=\"{} {} {}\" rpy=\"{r} {p} {y}\"/>", t.x, t.y, t.z)
}

fn visual(origin: &Isometry3<f64>, geometry: &str, colour: &str) -> String {
    format!(
        "    <visual>\n      {}\n      <geometry>{geometry}</geometry>\n      <material name=\"c{}\"><color rgba=\"{colour}\"/></material>\n    </visual>\n",
        origin_xml(origin),
        colour.replace([' ', '.'], "")
    )
}

fn ball(radius: f64, colour: &str) -> String {
    visual(&Isometry3::identity(), &format!("<sphere radius=\"{}\"/>", radius * 1.15), colour)
}

/// A cylinder from the frame's origin to `to`; nothing for a joint at the same place.
fn segment(to: &V3<f64>, radius: f64, colour: &str) -> String {
    rod(&V3::zeros(), to, radius, colour)
}

fn rod(from: &V3<f64>, to: &V3<f64>, radius: f64, colour: &str) -> String {
    let d = to - from;
    let length = d.norm();
    if length < 1e-4 {
        return String::new();
    }
    // URDF's cylinder runs along z about its origin.
    let turn = UnitQuaternion::rotation_between(&V3::z(), &d)
        .unwrap_or_else(|| UnitQuaternion::from_axis_angle(&V3::x_axis(), std::f64::consts::PI));
    let origin = Isometry3::from_parts((from + d / 2.0).into(), turn);
    visual(&origin, &format!("<cylinder radius=\"{radius}\" length=\"{length}\"/>"), colour)
}

#[cfg(test)]
mod tests {
    use super::*;
    use guqin_core::robot::ARM_DOF;

    #[test]
    fn the_urdf_moves_each_arm_as_its_own_model_does() {
        let rig = Rig::default_rig().unwrap();
        let xml = urdf(&rig).unwrap();
        for side in [Side::Right, Side::Left] {
            let model = rig.arm_model(side).unwrap();
            let last = model.joints().last().unwrap().0.to_owned();
            let served = ArmModel::from_urdf(&xml, &base_frame(side), &link_frame(side, &last)).unwrap();
            let names: Vec<String> = model.joint_names.iter().map(|j| link_frame(side, j)).collect();
            assert_eq!(served.joint_names, names);
            for k in 0..20 {
                let q: [f64; ARM_DOF] = std::array::from_fn(|j| ((k * 7 + j * 3) as f64 * 0.37).sin() * 2.5);
                let (a, b) = (model.link_frames(&q), served.link_frames(&q));
                assert_eq!(a.len(), b.len());
                for ((na, fa), (nb, fb)) in a.iter().zip(&b) {
                    assert_eq!(link_frame(side, na), *nb);
                    assert!((fa.to_homogeneous() - fb.to_homogeneous()).norm() < 1e-9, "{side} {na} at {q:?}");
                }
            }
            for (l, s) in model.limits.iter().zip(&served.limits) {
                assert_eq!((l.lower, l.upper, l.velocity), (s.lower, s.upper, s.velocity));
            }
        }
    }

    #[test]
    fn the_urdf_puts_each_arm_where_the_rig_does_and_draws_every_link() {
        let rig = Rig::default_rig().unwrap();
        let xml = urdf(&rig).unwrap();
        for side in [Side::Right, Side::Left] {
            let mount = ArmModel::from_urdf(&xml, "world", &base_frame(side));
            // The mount is a fixed joint: the chain has no moving joint, which a model refuses.
            assert!(mount.is_err());
            let base = rig.arm(side).base.iso();
            let expected = origin_xml(&base);
            assert!(xml.contains(&format!("<joint name=\"{side}_mount\" type=\"fixed\">\n    {expected}")), "{xml}");
        }
        // A cylinder for every link that reaches the next joint, a ball at every joint, and the
        // hands' palms and fingers.
        let balls = xml.matches("<sphere").count();
        let joints = [Side::Right, Side::Left].map(|s| rig.arm_model(s).unwrap().joints().count());
        assert_eq!(balls, joints.iter().sum::<usize>());
        let fingers: usize = [Side::Right, Side::Left].map(|s| rig.hand(s).unwrap().fingers.len()).iter().sum();
        assert!(xml.matches("<cylinder").count() >= fingers + 2 + 2 * 3, "{xml}");
    }

    #[test]
    fn a_scored_trial_marks_each_event_by_its_outcome_where_it_sounds() {
        let rig = Rig::default_rig().unwrap();
        let g = GuqinGeometry::nominal(&rig.guqin.model, rig.guqin.pose);
        use guqin_core::instrument::HuiPosition;
        use guqin_core::protocol::fixtures::event;
        let stopped = Articulation::Stopped { hui: HuiPosition::new(9.5).unwrap() };
        let events = &[
            event(1, 5, Articulation::Open, 1.0),
            event(2, 7, Articulation::Harmonic { hui: 7 }, 2.0),
            event(3, 2, stopped, 3.0),
        ];
        let outcome = |i: usize, outcome: Outcome| EventOutcome {
            index: events[i].index,
            string: events[i].string,
            outcome,
            wrong_by: None,
            onset_error_ms: None,
            pitch_error_cents: None,
            slide: None,
        };
        let scored = [outcome(0, Outcome::Correct), outcome(1, Outcome::Wrong), outcome(2, Outcome::Unmatched)];
        let update = outcomes(&g, &rig, events, &scored, Stamp(5));
        assert_eq!(update.deletions.len(), 1, "the previous trial's markers go");
        let colours: Vec<Color> = update.entities.iter().map(|e| e.spheres[0].color.unwrap()).collect();
        assert_eq!(colours, [CORRECT, WRONG, MISSED]);
        for (e, entity) in events.iter().zip(&update.entities) {
            assert!(entity.lifetime.is_none(), "a scored marker stays until the next trial");
            assert_eq!(entity.texts[0].text, e.index.to_string());
            let (s, a, _) = e.notes().next().unwrap();
            let p = entity.spheres[0].pose.unwrap().position.unwrap();
            let on = spot(&g, &rig, s, &a);
            assert!((p.x - on.x).abs() + (p.y - on.y).abs() + (p.z - on.z).abs() < 1e-12);
            // On the string it sounds, just above it.
            let string = g.string(s);
            let world = g.world_from_guqin.iso();
            let (a0, a1) = (world * string.yueshan, world * string.longyin);
            let along = (on - a0).dot(&(a1 - a0)) / (a1 - a0).norm_squared();
            let off = (on - (a0 + (a1 - a0) * along)).norm();
            assert!((0.0..1.0).contains(&along) && (off - ABOVE_M).abs() < 1e-5, "{along} {off}");
        }
    }

    #[test]
    fn a_heard_note_flashes_on_its_string() {
        let rig = Rig::default_rig().unwrap();
        let g = GuqinGeometry::nominal(&rig.guqin.model, rig.guqin.pose);
        let s = StringId::new(3).unwrap();
        let update = heard(&g, &rig, s, Stamp(1));
        let e = &update.entities[0];
        assert_eq!((e.id.as_str(), e.spheres[0].color), ("heard-3", Some(HEARD)));
        assert_eq!(e.lifetime, Some(Duration::new(0, FLASH_NS)));
    }

    #[test]
    fn the_fingertips_ride_on_each_arms_last_frame() {
        let rig = Rig::default_rig().unwrap();
        let arms = [Side::Right, Side::Left].map(|s| (s, rig.arm_model(s).unwrap()));
        let tips = fingertips(&rig, &arms, Stamp(0)).unwrap();
        for (side, e) in [Side::Right, Side::Left].into_iter().zip(&tips) {
            let model = rig.arm_model(side).unwrap();
            let last = model.link_frames(&[0.0; ARM_DOF]).last().unwrap().0.to_owned();
            assert_eq!(e.frame_id, link_frame(side, &last));
            assert!(e.frame_locked);
            assert_eq!(e.spheres.len(), rig.hand(side).unwrap().fingers.len());
        }
    }
}
