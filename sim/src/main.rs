//! sim-world: the digital twin on the bus. Plays the arms' controllers, the strings, the tactile
//! sensor, the camera and the microphone in real time on the performance clock.

use std::sync::atomic::Ordering;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use anyhow::Context;
use clap::Parser;
use guqin_core::clock::{Clock, Epoch};
use guqin_core::protocol::*;
use guqin_core::rig::Rig;
use sim::servo::ServoParams;
use sim::strings::SAMPLE_RATE;
use sim::world::{STEP_SAMPLES, World, WorldConfig};
use transport::{ClockClient, NodeArgs, NodeStart};

#[derive(Parser)]
#[command(about = "Digital twin of the guqin rig: arms, strings, tactile sensor, camera, microphone")]
struct Cli {
    #[command(subcommand)]
    command: Option<Offline>,
    #[command(flatten)]
    node: NodeArgs,
    /// Seed of every perturbation and noise source.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Controller transport latency, ms.
    #[arg(long, default_value_t = 3.0)]
    latency_ms: f64,
    /// Servo lag time constant, ms.
    #[arg(long, default_value_t = 20.0)]
    lag_ms: f64,
    /// Per-string tuning drift bound, cents.
    #[arg(long, default_value_t = 25.0)]
    drift_cents: f64,
    /// Instrument placement error bound in the table plane, mm.
    #[arg(long, default_value_t = 20.0)]
    pose_mm: f64,
    /// Instrument yaw error bound, degrees.
    #[arg(long, default_value_t = 3.0)]
    pose_deg: f64,
    /// String height error bound, mm.
    #[arg(long, default_value_t = 1.5)]
    height_mm: f64,
    /// Registration error bound of each arm's base, per axis, mm (what hand-eye calibration
    /// leaves and listening has to take out).
    #[arg(long, default_value_t = 2.0)]
    registration_mm: f64,
    /// Put the instrument in a room with this reverberation time, s (default: none).
    #[arg(long)]
    room_t60: Option<f64>,
    /// Share of reverberant sound at the microphone, with --room-t60.
    #[arg(long, default_value_t = 0.3)]
    room_wet: f64,
    /// The camera does not see this string (as if a hand or a cloth covered it); repeatable.
    #[arg(long, value_name = "STRING", value_parser = clap::value_parser!(u8).range(1..=7))]
    hide_string: Vec<u8>,
    /// Play the instrument's sound on the default audio output instead of publishing it on
    /// audio/pcm (the audio node then listens through a real input: `--source mic`).
    #[arg(long)]
    speaker: bool,
}

#[derive(clap::Subcommand)]
enum Offline {
    /// Render an ideal performance of a score (no robots) to a WAV file: a reference template.
    Render {
        score: std::path::PathBuf,
        #[arg(long)]
        out: std::path::PathBuf,
        /// Detune the strings as the twin of this seed is (default: the score's tuning).
        #[arg(long)]
        seed: Option<u64>,
        /// Also write the ground truth (every pluck: time s, string, sounding f0 Hz) as JSON.
        #[arg(long)]
        truth: Option<std::path::PathBuf>,
    },
}

const FRAME_STEPS: u64 = 10; // 10 ms of audio per PCM frame
/// Behind the clock (its host stalled), the twin pauses this long per 1 ms step as it catches
/// up, at most ten times real time: the nodes stalled with it then resend their streams before
/// the world has run past them (`sim::world::arrival`). A step takes about 5 us. Through a
/// loudspeaker, its primed queue plays on while the twin catches up (`sim::speaker`).
const CATCH_UP_PAUSE: Duration = Duration::from_micros(100);

fn main() -> std::process::ExitCode {
    match run(Cli::parse()) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn run(cli: Cli) -> anyhow::Result<std::process::ExitCode> {
    if let Some(Offline::Render { score, out, seed, truth }) = &cli.command {
        let rig = Rig::load_or_default(cli.node.rig_file.as_deref())?;
        let score = match guqin_core::score::load_score(score) {
            Ok(s) => s,
            Err(e) => {
                eprintln!("{e}");
                return Ok(std::process::ExitCode::from(2));
            }
        };
        let tuning = sim::render::tuning_for(&score, *seed, cli.drift_cents);
        let rendered = sim::render::ideal(&score, &rig, tuning, WorldConfig::default().noise_dbfs, seed.unwrap_or(0));
        let pcm: Vec<i16> = rendered.samples.iter().map(|x| guqin_core::wav::to_pcm16(*x)).collect();
        guqin_core::wav::write_mono_i16(out, &pcm)?;
        if let Some(path) = truth {
            let plucks: Vec<_> = rendered
                .plucks
                .iter()
                .map(|(t, s, f0)| serde_json::json!({ "t": t, "string": s.number(), "f0": f0 }))
                .collect();
            std::fs::write(path, serde_json::to_vec_pretty(&plucks)?)
                .with_context(|| format!("writing {}", path.display()))?;
        }
        println!("{}: {:.1} s of ideal performance", out.display(), pcm.len() as f64 / f64::from(SAMPLE_RATE));
        return Ok(std::process::ExitCode::SUCCESS);
    }
    serve(&cli)?;
    Ok(std::process::ExitCode::SUCCESS)
}

fn serve(cli: &Cli) -> anyhow::Result<()> {
    let NodeStart { bus, rig, stop } = transport::start(Node::Sim, &cli.node)?;
    let cfg = WorldConfig {
        seed: cli.seed,
        servo: ServoParams { latency_s: cli.latency_ms / 1e3, tau_s: cli.lag_ms / 1e3, ..ServoParams::default() },
        drift_cents: cli.drift_cents,
        pose_mm: cli.pose_mm,
        pose_deg: cli.pose_deg,
        height_mm: cli.height_mm,
        registration_mm: cli.registration_mm,
        room: cli.room_t60.map(|t| (t, cli.room_wet)),
        ..WorldConfig::default()
    };
    let world = Arc::new(Mutex::new(World::new(&rig, &cfg)?));
    let keys = bus.keys().clone();
    let sync = ClockClient::spawn(bus.clone(), Duration::from_millis(250));
    if !sync.wait_synced(Duration::from_secs(10)) {
        tracing::warn!("no performance clock yet; running on the local clock until it answers");
    }
    let clock = sync.clock();

    // Commands arrive on Zenoh threads; they enter the physics at the next step with their
    // arrival time (`sim::world::arrival`).
    let inbox: Arc<Mutex<Vec<(i64, ArmCommand)>>> = Arc::default();
    let _cmd_subs = [Side::Left, Side::Right].map(|side| {
        let (inbox, clock) = (inbox.clone(), clock.clone());
        bus.on::<ArmCommand, _>(&keys.sim_arm_cmd(side), move |c, _| {
            inbox.lock().expect("inbox").push((clock.now_ns(), c));
        })
    });

    let camera = {
        let (bus, world, stop) = (bus.clone(), world.clone(), stop.clone());
        let (cam, model, clock) = (rig.camera, rig.guqin.model.clone(), clock.clone());
        let mut imaging = sim::camera::Imaging::new(cli.seed);
        imaging.hidden =
            cli.hide_string.iter().filter_map(|n| guqin_core::instrument::StringId::new(*n).ok()).collect();
        std::thread::spawn(move || -> anyhow::Result<()> {
            let served = bus.serve(&bus.keys().vision_frame())?;
            while !stop.load(Ordering::Relaxed) {
                if let Some(q) = served.recv_timeout(Duration::from_millis(100)) {
                    let geometry = world.lock().expect("world").geometry().clone();
                    match sim::camera::render(&cam, &model, &geometry, &mut imaging, clock.now_ns()) {
                        Ok(frame) => q.reply_binary(&frame)?,
                        Err(e) => q.reply_err(&e.to_string())?,
                    }
                }
            }
            Ok(())
        })
    };

    let mut speaker = cli.speaker.then(sim::speaker::Speaker::open).transpose()?;
    tracing::info!(seed = cli.seed, tuning = ?world.lock().expect("world").tuning_hz(), "twin running");
    let t0 = clock.now_ns();
    let mut pcm = Vec::with_capacity(STEP_SAMPLES * FRAME_STEPS as usize);
    let mut step: u64 = 0;
    while !stop.load(Ordering::Relaxed) {
        let due = t0 + (step as i64 + 1) * 1_000_000;
        let wait = due - clock.now_ns();
        std::thread::sleep(if wait > 0 { Duration::from_nanos(wait as u64) } else { CATCH_UP_PAUSE });
        let mut w = world.lock().expect("world");
        let (twin_s, now_s) = (|ns: i64| Epoch(t0).since(ns), w.time());
        for (received, c) in inbox.lock().expect("inbox").drain(..) {
            w.command(c.side, sim::world::arrival(twin_s(c.t_ns), twin_s(received), now_s), c.q, c.finger);
        }
        let out = w.step();
        match &mut speaker {
            Some(s) => s.play(out.samples),
            None => pcm.extend(out.samples.iter().map(|x| guqin_core::wav::to_pcm16(*x))),
        }
        let tactile = out.tactile_raw;
        for e in out.excitations {
            let t_ns = Epoch(t0).at(e.t);
            let msg = TruthExcitation { t_ns, string: e.string, kind: e.kind, f0_hz: e.f0_hz, depth_m: e.depth_m };
            bus.put(&keys.sim_truth_excitation(), &msg)?;
        }
        let t_ns = t0 + (step as i64 + 1) * 1_000_000;
        let (q, finger) = w.measure(Side::Left);
        let left = ArmMeasurement { side: Side::Left, t_ns, q, finger, tactile_raw: Some(tactile) };
        bus.put(&keys.sim_arm_meas(Side::Left), &left)?;
        if step % 2 == 1 {
            let (q, finger) = w.measure(Side::Right);
            let right = ArmMeasurement { side: Side::Right, t_ns, q, finger, tactile_raw: None };
            bus.put(&keys.sim_arm_meas(Side::Right), &right)?;
        }
        drop(w);
        step += 1;
        if step.is_multiple_of(FRAME_STEPS) && speaker.is_none() {
            let start_sample = (step - FRAME_STEPS) * STEP_SAMPLES as u64;
            let header = PcmHeader {
                sample_rate: SAMPLE_RATE,
                start_sample,
                t_ns: t0 + (start_sample as i64 * 1_000_000_000) / i64::from(SAMPLE_RATE),
                count: pcm.len(),
            };
            bus.put_binary(&keys.audio_pcm(), &PcmFrame { header, samples: std::mem::take(&mut pcm) })?;
        }
        if step.is_multiple_of(1000) {
            let g = world.lock().expect("world").geometry().clone();
            bus.put(&keys.sim_truth_geometry(), &g)?;
        }
    }
    camera.join().map_err(|_| anyhow::anyhow!("camera thread panicked"))??;
    tracing::info!("twin stopped");
    Ok(())
}
