//! The twin's right arm as an Elfin controller on Han's command protocol (port 10003): one
//! message handled at a time and every one answered, start-up, state reads, MoveJ, and servo
//! streaming that ends when no PushServoJ comes for two periods. A command past a joint's speed
//! limit is a drive fault (10003 over-velocity); past a joint limit, 30002.

use std::io::{Read, Write};
use std::net::{IpAddr, SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use elfin_driver::protocol::{self, FSM_DISABLED, FSM_MOVING, FSM_READY, Reply, Request, code, number};
use guqin_core::robot::min_jerk;
use guqin_core::robot::{ARM_DOF, ArmModel, JointVector};

use super::{SpeedGuard, TwinArm, lock};

const POLL: Duration = Duration::from_millis(10);
/// StartServo's servo time must lie within this, s (Han's TCP ROS driver's bounds).
const SERVO_TIME_S: (f64, f64) = (0.001, 0.2);

/// How often the controller looks for a missed period.
const WATCH_EVERY: Duration = Duration::from_micros(500);

struct Servoing {
    period: Duration,
    lookahead_s: f64,
    last: Instant,
    guard: SpeedGuard,
}

#[derive(Default)]
struct Status {
    electrified: bool,
    master: bool,
    enabled: bool,
    error_code: i32,
    error_axis: i32,
    servo: Option<Servoing>,
    override_ratio: f64,
}

impl Status {
    fn fsm(&self, moving: bool) -> i32 {
        if !self.enabled || self.error_code != 0 {
            FSM_DISABLED
        } else if self.servo.is_some() || moving {
            FSM_MOVING
        } else {
            FSM_READY
        }
    }
}

struct Shared {
    arm: Arc<dyn TwinArm>,
    model: ArmModel,
    status: Mutex<Status>,
    /// Bumped to end the MoveJ under way.
    motion: Arc<AtomicU64>,
    moving: Arc<AtomicBool>,
    stop: Arc<AtomicBool>,
}

pub struct ElfinController {
    threads: Vec<JoinHandle<()>>,
    pub addr: SocketAddr,
}

impl ElfinController {
    /// Serves on `host:port`; the arm starts powered off.
    pub fn serve(
        host: IpAddr,
        port: u16,
        arm: Arc<dyn TwinArm>,
        model: ArmModel,
        stop: Arc<AtomicBool>,
    ) -> std::io::Result<ElfinController> {
        let l = TcpListener::bind((host, port))
            .map_err(|e| std::io::Error::new(e.kind(), format!("Elfin controller on {host}:{port}: {e}")))?;
        l.set_nonblocking(true)?;
        let addr = l.local_addr()?;
        let shared = Arc::new(Shared {
            arm,
            model,
            status: Mutex::new(Status { override_ratio: 1.0, ..Status::default() }),
            motion: Arc::default(),
            moving: Arc::default(),
            stop,
        });
        let watchdog = {
            let shared = shared.clone();
            std::thread::spawn(move || {
                let mut ran = Instant::now();
                while !shared.stop.load(Ordering::Relaxed) {
                    // The controller the twin stands in for does not stall with this host: time
                    // the watchdog itself did not run (the whole host froze) is not the sender's.
                    let now = Instant::now();
                    let frozen = now.duration_since(ran).saturating_sub(WATCH_EVERY * 4);
                    ran = now;
                    let mut s = lock(&shared.status);
                    if let Some(sv) = s.servo.as_mut() {
                        sv.last += frozen;
                    }
                    if let Some(sv) = &s.servo
                        && sv.last.elapsed() > sv.period * 2
                    {
                        let ms = sv.last.elapsed().as_secs_f64() * 1e3;
                        tracing::warn!("Elfin controller: no PushServoJ for {ms:.1} ms (two periods): servo mode off");
                        s.servo = None;
                        shared.arm.halt();
                    }
                    drop(s);
                    std::thread::sleep(WATCH_EVERY);
                }
            })
        };
        let acceptor = std::thread::spawn(move || {
            let mut sessions: Vec<JoinHandle<()>> = Vec::new();
            while !shared.stop.load(Ordering::Relaxed) {
                match l.accept() {
                    Ok((s, _)) if s.set_nonblocking(false).is_ok() => {
                        let shared = shared.clone();
                        sessions.push(std::thread::spawn(move || session(s, &shared)));
                    }
                    Ok(_) => {}
                    Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => std::thread::sleep(POLL),
                    Err(e) => tracing::warn!(error = %e, "Elfin controller: accept failed"),
                }
                sessions.retain(|h| !h.is_finished());
            }
            for h in sessions {
                let _ = h.join();
            }
        });
        tracing::info!(%addr, "twin's Elfin controller serving");
        Ok(ElfinController { threads: vec![watchdog, acceptor], addr })
    }

    pub fn join(self) {
        for t in self.threads {
            let _ = t.join();
        }
    }
}

fn session(mut stream: TcpStream, shared: &Shared) {
    let _ = stream.set_nodelay(true);
    let _ = stream.set_read_timeout(Some(POLL * 10));
    let mut buf = Vec::new();
    let mut chunk = [0u8; 2048];
    while !shared.stop.load(Ordering::Relaxed) {
        match stream.read(&mut chunk) {
            Ok(0) => return,
            Ok(n) => buf.extend(&chunk[..n]),
            Err(e) if matches!(e.kind(), std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut) => continue,
            Err(_) => return,
        }
        let answer = match protocol::take_messages(&mut buf) {
            // One message at a time: of several sent together the first is handled and the rest
            // dropped (HANS-EN 1.1).
            Ok(messages) => match messages.first() {
                Some(m) => {
                    if messages.len() > 1 {
                        tracing::warn!(
                            dropped = messages.len() - 1,
                            "Elfin controller: messages sent together; the rest dropped"
                        );
                    }
                    match Request::parse(m) {
                        Ok(r) => handle(shared, &r),
                        Err(_) => Reply::Fail { name: "errorcmd".into(), code: code::FORMAT },
                    }
                }
                None => continue,
            },
            Err(_) => Reply::Fail { name: "errorcmd".into(), code: code::FORMAT },
        };
        if stream.write_all(answer.encode().as_bytes()).is_err() {
            return;
        }
    }
}

fn ok(name: &str, values: Vec<String>) -> Reply {
    Reply::Ok { name: name.into(), values }
}

fn fail(name: &str, code: i32) -> Reply {
    Reply::Fail { name: name.into(), code }
}

fn flag(b: bool) -> String {
    u8::from(b).to_string()
}

/// Joints in degrees from `params[from..from + 6]`, checked against the limits.
fn joints(shared: &Shared, params: &[String], from: usize) -> Result<JointVector, i32> {
    let deg: Vec<f64> = params
        .get(from..from + ARM_DOF)
        .ok_or(code::PARAMETER)?
        .iter()
        .map(|p| p.parse().map_err(|_| code::PARAMETER))
        .collect::<Result<_, _>>()?;
    let q: JointVector = std::array::from_fn(|j| deg[j].to_radians());
    let inside = shared.model.limits.iter().zip(q).all(|(l, x)| x.is_finite() && (l.lower..=l.upper).contains(&x));
    if inside { Ok(q) } else { Err(code::OVER_JOINT_LIMIT) }
}

fn fault(shared: &Shared, s: &mut Status, code: i32, axis: i32) {
    tracing::warn!(code, meaning = protocol::code::meaning(code), "Elfin controller: fault; the arm stops");
    s.error_code = code;
    s.error_axis = axis;
    s.servo = None;
    shared.motion.fetch_add(1, Ordering::SeqCst);
    shared.moving.store(false, Ordering::SeqCst);
    shared.arm.halt();
}

fn handle(shared: &Shared, r: &Request) -> Reply {
    let name = r.name.as_str();
    let moving = shared.moving.load(Ordering::SeqCst);
    let mut s = lock(&shared.status);
    let (q, _) = shared.arm.truth();
    match name {
        "Electrify" => {
            s.electrified = true;
            ok(name, vec![])
        }
        "BlackOut" => {
            *s = Status { override_ratio: s.override_ratio, ..Status::default() };
            shared.arm.halt();
            ok(name, vec![])
        }
        "StartMaster" if !s.electrified => fail(name, code::MASTER),
        "StartMaster" => {
            s.master = true;
            ok(name, vec![])
        }
        "CloseMaster" => {
            s.master = false;
            s.enabled = false;
            s.servo = None;
            ok(name, vec![])
        }
        "GrpEnable" | "GrpPowerOn" if !s.master => fail(name, code::MASTER),
        "GrpEnable" | "GrpPowerOn" => {
            s.enabled = true;
            ok(name, vec![])
        }
        "GrpDisable" | "GrpPowerOff" => {
            s.enabled = false;
            s.servo = None;
            shared.arm.halt();
            ok(name, vec![])
        }
        "GrpReset" => {
            s.error_code = 0;
            s.error_axis = 0;
            ok(name, vec![])
        }
        "GrpStop" => {
            s.servo = None;
            shared.motion.fetch_add(1, Ordering::SeqCst);
            shared.moving.store(false, Ordering::SeqCst);
            shared.arm.halt();
            ok(name, vec![])
        }
        "GrpInterrupt" | "GrpContinue" => ok(name, vec![]),
        "ReadCurFSM" => ok(name, vec![s.fsm(moving).to_string()]),
        "ReadMoveState" => {
            let state = if s.error_code != 0 {
                1025
            } else if moving || s.servo.is_some() {
                code::IN_MOTION
            } else {
                0
            };
            ok(name, vec![state.to_string()])
        }
        "ReadRobotState" => ok(
            name,
            vec![
                flag(moving || s.servo.is_some()),
                flag(s.enabled),
                flag(s.error_code != 0),
                s.error_code.to_string(),
                s.error_axis.to_string(),
                flag(s.enabled),
                "0".into(),
                "0".into(),
                "0".into(),
                flag(s.electrified),
                "1".into(),
                flag(!moving),
                flag(!moving),
            ],
        ),
        "ReadActPos" => {
            let flange = shared.model.fk(&q);
            let t = flange.translation.vector * 1e3;
            let (rx, ry, rz) = flange.rotation.euler_angles();
            let mut v: Vec<String> = q.iter().map(|x| number(x.to_degrees())).collect();
            v.extend([t.x, t.y, t.z, rx.to_degrees(), ry.to_degrees(), rz.to_degrees()].map(number));
            v.extend(std::iter::repeat_n(number(0.0), 12));
            ok(name, v)
        }
        "ReadActACS" | "ReadAcsActualPos" => ok(name, q.iter().map(|x| number(x.to_degrees())).collect()),
        "SetOverride" => match r.params.get(1).and_then(|p| p.parse::<f64>().ok()) {
            Some(x) if (0.01..=1.0).contains(&x) => {
                s.override_ratio = x;
                ok(name, vec![])
            }
            _ => fail(name, code::PARAMETER),
        },
        "ReadOverride" => ok(name, vec![number(s.override_ratio)]),
        "MoveJ" | "WayPoint" => {
            if !s.enabled || s.error_code != 0 {
                return fail(name, code::INVALID_COMMAND);
            }
            if moving || s.servo.is_some() {
                return fail(name, code::IN_MOTION);
            }
            // MoveJ,0,J1..J6; WayPoint,0,X..Rz,J1..J6,...
            match joints(shared, &r.params, if name == "MoveJ" { 1 } else { 7 }) {
                Ok(target) => {
                    move_joints(shared, q, target, s.override_ratio);
                    ok(name, vec![])
                }
                Err(c) => fail(name, c),
            }
        }
        "StartServo" => {
            let t = r.params.get(1).and_then(|p| p.parse::<f64>().ok());
            let l = r.params.get(2).and_then(|p| p.parse::<f64>().ok());
            match (t, l) {
                _ if !s.enabled || s.error_code != 0 => fail(name, code::INVALID_COMMAND),
                _ if moving => fail(name, code::IN_MOTION),
                (Some(t), Some(l)) if (SERVO_TIME_S.0..=SERVO_TIME_S.1).contains(&t) && (0.0..=1.0).contains(&l) => {
                    let guard = SpeedGuard::new(shared.model.limits, q);
                    s.servo = Some(Servoing {
                        period: Duration::from_secs_f64(t),
                        lookahead_s: l,
                        last: Instant::now(),
                        guard,
                    });
                    ok(name, vec![])
                }
                _ => fail(name, code::PARAMETER),
            }
        }
        "PushServoJ" => {
            let target = joints(shared, &r.params, 1);
            let Some(sv) = s.servo.as_mut() else { return fail(name, code::NOT_SERVOING) };
            let (period, lookahead) = (sv.period.as_secs_f64(), sv.lookahead_s);
            match target.map(|q| (q, sv.guard.take(q, period, lookahead))) {
                Ok((q, Ok(_))) => {
                    sv.last = Instant::now();
                    shared.arm.command(q);
                    ok(name, vec![])
                }
                Ok((_, Err(over))) => {
                    tracing::warn!("Elfin controller: {over}");
                    fault(shared, &mut s, code::OVER_VELOCITY, over.joint as i32);
                    fail(name, code::OVER_VELOCITY)
                }
                Err(code::OVER_JOINT_LIMIT) => {
                    fault(shared, &mut s, code::OVER_JOINT_LIMIT, 0);
                    fail(name, code::OVER_JOINT_LIMIT)
                }
                Err(c) => fail(name, c),
            }
        }
        _ => fail(name, code::INVALID_COMMAND),
    }
}

/// A joint move the controller plans itself: min-jerk, no joint above half its speed limit
/// (scaled by the override), streamed to the servo every millisecond.
fn move_joints(shared: &Shared, from: JointVector, to: JointVector, ratio: f64) {
    let me = shared.motion.fetch_add(1, Ordering::SeqCst) + 1;
    let duration = (0..ARM_DOF)
        .map(|j| (to[j] - from[j]).abs() * 1.875 / (0.5 * shared.model.limits[j].velocity * ratio))
        .fold(0.1, f64::max);
    shared.moving.store(true, Ordering::SeqCst);
    let (arm, motion, moving, stop) =
        (shared.arm.clone(), shared.motion.clone(), shared.moving.clone(), shared.stop.clone());
    std::thread::spawn(move || {
        let started = Instant::now();
        loop {
            if motion.load(Ordering::SeqCst) != me || stop.load(Ordering::Relaxed) {
                return;
            }
            let s = min_jerk((started.elapsed().as_secs_f64() / duration).min(1.0));
            arm.command(std::array::from_fn(|j| from[j] + (to[j] - from[j]) * s));
            if s >= 1.0 {
                break;
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        if motion.load(Ordering::SeqCst) == me {
            moving.store(false, Ordering::SeqCst);
        }
    });
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::controllers::Standalone;
    use elfin_driver::{ElfinArm, ElfinConfig};
    use guqin_core::protocol::Side;
    use guqin_core::rig::Rig;

    fn controller() -> (ElfinController, Arc<Standalone>, Arc<AtomicBool>) {
        let rig = Rig::default_rig().unwrap();
        let world = crate::world::World::new(&rig, &crate::world::WorldConfig::default()).unwrap();
        let arm = Arc::new(Standalone { world: Arc::new(Mutex::new(world)), side: Side::Right });
        let stop = Arc::new(AtomicBool::new(false));
        let model = rig.arm_model(Side::Right).unwrap();
        let c = ElfinController::serve(
            crate::controllers::tests::loopback(),
            protocol::PORT,
            arm.clone(),
            model,
            stop.clone(),
        )
        .unwrap();
        (c, arm, stop)
    }

    #[test]
    fn the_driver_starts_the_arm_and_streams_a_motion_it_follows() {
        let (c, arm, stop) = controller();
        let elfin = ElfinArm::connect(&ElfinConfig::new(c.addr.ip(), c.addr.port())).unwrap();
        let home = arm.truth().0;
        let started = Instant::now();
        while started.elapsed() < Duration::from_millis(300) {
            let mut q = home;
            q[0] += 0.3 * started.elapsed().as_secs_f64();
            elfin.set_target(q);
            std::thread::sleep(Duration::from_millis(2));
        }
        assert!(elfin.fault().is_none(), "{:?}", elfin.fault());
        {
            let mut w = lock(&arm.world);
            for _ in 0..200 {
                w.step();
            }
        }
        let moved = arm.truth().0[0] - home[0];
        assert!(moved > 0.06, "joint 1 moved {moved} rad");
        let read = elfin.state().unwrap().0.q;
        assert!((read[1] - home[1]).abs() < 1e-5, "ReadActPos gives the joints first, in degrees");
        drop(elfin);
        stop.store(true, Ordering::Relaxed);
        c.join();
    }

    #[test]
    fn misuse_is_answered_with_its_error_code_and_servo_mode_ends_after_two_missed_periods() {
        let (c, _arm, stop) = controller();
        let mut s = TcpStream::connect(c.addr).unwrap();
        let mut ask = |m: &str| {
            s.write_all(m.as_bytes()).unwrap();
            let mut buf = Vec::new();
            let mut chunk = [0u8; 512];
            while !buf.contains(&b';') {
                let n = s.read(&mut chunk).unwrap();
                buf.extend(&chunk[..n]);
            }
            String::from_utf8(buf).unwrap()
        };
        assert_eq!(ask("StartMaster,;"), "StartMaster,Fail,20000,;", "no master before power");
        assert_eq!(ask("Fly,0,;"), "Fly,Fail,1010,;");
        assert_eq!(ask("Electrify,;"), "Electrify,OK,;");
        assert_eq!(ask("StartMaster,;"), "StartMaster,OK,;");
        assert_eq!(ask("GrpEnable,0,;"), "GrpEnable,OK,;");
        assert_eq!(ask("ReadCurFSM,0,;"), "ReadCurFSM,OK,33,;");
        assert_eq!(ask("PushServoJ,0,0,0,0,0,0,0,;"), "PushServoJ,Fail,40014,;", "no servo started");
        assert_eq!(ask("StartServo,0,0.01,0.05,;"), "StartServo,OK,;");
        std::thread::sleep(Duration::from_millis(40));
        assert_eq!(ask("PushServoJ,0,0,0,0,0,0,0,;"), "PushServoJ,Fail,40014,;", "ended after two periods");
        assert_eq!(ask("MoveJ,0,0,0,500,0,0,0,;"), "MoveJ,Fail,30002,;", "joint 3 past its limit");
        assert_eq!(ask("Électrify,;"), "errorcmd,Fail,1012,;");
        let long = "x".repeat(protocol::MAX_MESSAGE + 10);
        assert_eq!(ask(&long), "errorcmd,Fail,1012,;", "no ';' in 4 KB");
        assert_eq!(ask("ReadCurFSM,0,;"), "ReadCurFSM,OK,33,;", "still serving, ready");
        stop.store(true, Ordering::Relaxed);
        c.join();
    }
}
