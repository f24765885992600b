//! arm-right: the right-hand executor (Elfin 3 + Wuji hand). Hover -> Pre-pluck -> Pluck ->
//! Retract for every event; before a harmonic pluck it asks the left arm's tactile gate
//! (`executor::pluck`).

use std::sync::Arc;
use std::time::Duration;

use anyhow::Context;
use clap::Parser;
use executor::pluck::Plucker;
use executor::robot::{Driver, RobotArgs, RobotBackend, TwinHand};
use executor::{Backend, BusLink, Executor, SimBackend};
use guqin_core::protocol::{Node, Side};
use transport::{ClockClient, NodeArgs, NodeStart};

#[derive(Parser)]
#[command(about = "Right-arm executor: plucks, gated by the left hand's contact for harmonics")]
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
    let NodeStart { bus, rig, stop } = transport::start(Node::ArmRight, &cli.node)?;
    let clock = ClockClient::spawn(bus.clone(), Duration::from_millis(250)).clock();
    let link = Arc::new(BusLink { bus: bus.clone(), side: Side::Right, clock: clock.clone() });
    let mut role = Plucker::new(link, rig.gating.eps_arm, &rig.waits);
    let mut backend: Box<dyn Backend> = match cli.robot.url(rig.right.controller.as_deref())? {
        Some(url) => {
            let up = Duration::from_secs_f64(rig.waits.nodes_up_s);
            let driver = Driver::connect_within(url, up).with_context(|| format!("the right arm at {url}"))?;
            let hand = TwinHand::new(bus.clone(), Side::Right, |_| {})?;
            Box::new(RobotBackend { driver, hand, clock: clock.clone() })
        }
        None => Box::new(SimBackend::new(bus.clone(), Side::Right, |_| {})?),
    };
    let model = rig.arm_model(Side::Right)?;
    let mut exec = Executor { side: Side::Right, bus, clock, model, backend: backend.as_mut(), stop };
    exec.run(&mut role)
}
