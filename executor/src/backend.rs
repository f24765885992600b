//! The hardware an executor drives. `SimBackend` talks to the twin's controller over the bus;
//! `robot::RobotBackend` drives a real arm's controller on its own protocol.

use std::sync::{Arc, Mutex};

use guqin_core::clock::Stamp;
use guqin_core::protocol::{ArmCommand, ArmMeasurement, Side};
use guqin_core::robot::JointVector;
use guqin_core::score::Extended;
use transport::Bus;

pub trait Backend {
    /// Sends one joint setpoint (for the instant `t`) with the fingers the hand extends.
    fn send(&mut self, t: Stamp, q: &JointVector, fingers: Extended) -> anyhow::Result<()>;
    /// The latest joint measurement.
    fn measured(&self) -> Option<Measured>;
    /// What stopped the arm (a lost connection, a controller fault, a protective stop), once
    /// something has: the arm then takes no more commands.
    fn fault(&self) -> Option<String> {
        None
    }
}

/// Measured joints and the performance-clock instant they were measured at.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measured {
    pub t: Stamp,
    pub q: JointVector,
}

/// The twin's joint controller, on `sim/arm/{side}/cmd` and `sim/arm/{side}/meas`.
pub struct SimBackend {
    bus: Arc<Bus>,
    side: Side,
    seq: u64,
    latest: Arc<Mutex<Option<ArmMeasurement>>>,
    _meas: transport::Subscription,
}

impl SimBackend {
    /// `on_measurement` runs for every measurement (the left hand republishes its tactile
    /// reading from it); keep it quick.
    pub fn new(
        bus: Arc<Bus>,
        side: Side,
        on_measurement: impl Fn(&ArmMeasurement) + Send + Sync + 'static,
    ) -> anyhow::Result<Self> {
        let latest: Arc<Mutex<Option<ArmMeasurement>>> = Arc::default();
        let l = latest.clone();
        let sub = bus.on::<ArmMeasurement, _>(&bus.keys().sim_arm_meas(side), move |m, _| {
            on_measurement(&m);
            *crate::link::lock(&l) = Some(m);
        })?;
        Ok(SimBackend { bus, side, seq: 0, latest, _meas: sub })
    }
}

impl Backend for SimBackend {
    fn send(&mut self, t: Stamp, q: &JointVector, fingers: Extended) -> anyhow::Result<()> {
        self.seq += 1;
        let cmd = ArmCommand::new(self.side, self.seq, t, *q, fingers);
        self.bus.put(&self.bus.keys().sim_arm_cmd(self.side), &cmd)?;
        Ok(())
    }
    fn measured(&self) -> Option<Measured> {
        crate::link::lock(&self.latest).as_ref().map(|m| Measured { t: m.t_ns, q: m.q })
    }
}
