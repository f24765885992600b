//! arm-left: the left-hand executor (UR5 + Linker L20). Approach -> Touch -> Hold -> Release for
//! harmonics, Press -> Hold -> Release for stopped notes; publishes its tactile stream and
//! answers the right arm's gate once contact is validated (`executor::touch`).

use std::sync::Arc;
use std::time::Duration;

use anyhow::Context;
use clap::Parser;
use executor::robot::{Driver, RobotArgs, RobotBackend, TwinHand};
use executor::touch::{Touch, Toucher};
use executor::{Backend, BusLink, Executor, SimBackend};
use guqin_core::protocol::{Node, Ping, Side};
use transport::{ClockClient, NodeArgs, NodeStart};

#[derive(Parser)]
#[command(about = "Left-arm executor: touches and presses, answers the tactile gate")]
struct Cli {
    #[command(flatten)]
    node: NodeArgs,
    #[command(flatten)]
    robot: RobotArgs,
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    if cli.robot.serve_read_only()? {
        return Ok(());
    }
    let NodeStart { bus, rig, stop } = transport::start(Node::ArmLeft, &cli.node)?;
    let clock = ClockClient::spawn(bus.clone(), Duration::from_millis(250)).clock();
    let link = Arc::new(BusLink { bus: bus.clone(), side: Side::Left, clock: clock.clone() });
    let touch = Touch::new(link.clone(), rig.gating);
    // The hand's tactile sensor, read with the twin's measurements, goes out as the tactile stream.
    let tactile = {
        let (bus, touch) = (bus.clone(), touch.clone());
        move |m: &guqin_core::protocol::ArmMeasurement| {
            if let Some(sample) = touch.on_measurement(m)
                && let Err(e) = bus.put(&bus.keys().tactile(), &sample)
            {
                tracing::warn!(error = %e, "tactile sample not sent");
            }
        }
    };
    let mut backend: Box<dyn Backend> = match cli.robot.url(rig.left.controller.as_deref())? {
        Some(url) => {
            let up = Duration::from_secs_f64(rig.waits.nodes_up_s);
            let driver = Driver::connect_within(url, up).with_context(|| format!("the left arm at {url}"))?;
            let hand = TwinHand::new(bus.clone(), Side::Left, tactile)?;
            Box::new(RobotBackend { driver, hand, clock: clock.clone() })
        }
        None => Box::new(SimBackend::new(bus.clone(), Side::Left, tactile)?),
    };
    let gates = {
        let (bus, stop, touch) = (bus.clone(), stop.clone(), touch.clone());
        std::thread::spawn(move || touch.serve_gates(&bus, &stop))
    };
    // The yardstick of the gate: a query answered at once, between the same two processes.
    let _ping = bus.answer::<Ping, Ping, _>(&bus.keys().gate_ping(), |p| p)?;
    let mut role = Toucher::new(touch, rig.gating.eps_arm);
    let model = rig.arm_model(Side::Left)?;
    Executor { side: Side::Left, bus, clock, model, backend: backend.as_mut(), stop }.run(&mut role)?;
    gates.join().ok().context("the gate thread panicked")?
}
