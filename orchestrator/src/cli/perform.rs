//! `guqin perform SCORE`: the score played on the local stack (the twin) or on the nodes at
//! `--connect`; metrics.json and report.html in the run folder, the Table-I rows and what went
//! wrong printed.

use std::path::PathBuf;
use std::time::Duration;

use orchestrator::drivers::perform::perform;
use orchestrator::session::{Arms, Listen, PerformOptions};
use run::calibration::Budget;

use super::shared;

#[derive(clap::Args)]
pub struct Args {
    #[command(flatten)]
    play: shared::Play,
    /// Join nodes already running at this Zenoh endpoint instead of launching them.
    #[arg(long)]
    connect: Option<String>,
    /// Loopback port the local stack meets on (default: a free one), for monitors to join.
    #[arg(long)]
    port: Option<u16>,
    /// Where the node binaries are (default: beside guqin).
    #[arg(long)]
    bin_dir: Option<PathBuf>,
    /// How long each node may take to come up, s (default: the rig's waits.nodes_up_s).
    #[arg(long)]
    node_timeout: Option<u64>,
    /// How the audio node hears the twin: its audio/pcm stream, or the default audio
    /// output and input (the twin on the speaker, the audio node on the microphone).
    #[arg(long, value_enum, default_value = "twin")]
    listen: Listen,
    /// How the executors reach the twin's arms: setpoints on the bus, or their real drivers
    /// against the twin speaking each controller's protocol (UR RTDE and external control,
    /// Han's Elfin protocol) on a loopback address it picks and prints.
    #[arg(long, value_enum, default_value = "bus")]
    arms: Arms,
    /// Join a deployment with this Zenoh configuration (e.g. config/operator.json5).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Log in to the deployment's router with this credentials file (lines user:password).
    #[arg(long)]
    credentials: Option<PathBuf>,
    /// Between trials, recalibrate every (finger, string) whose events ended unmatched,
    /// wrong or with an extra detection (threshold 0.1, 8 trial plucks each); the library
    /// as it stands is written to OUT/primitives.toml.
    #[arg(long)]
    recalibrate: bool,
    /// Play this compiled schedule (schedule.json of `guqin plan --out`) as it is, instead of
    /// planning the score; every node checks it before acknowledging it.
    #[arg(long, conflicts_with = "recalibrate")]
    schedule: Option<PathBuf>,
    /// Serve the performance live to the Foxglove app (a Foxglove WebSocket server) at
    /// ADDR:PORT; open foxglove/guqin-layout.json in the app.
    #[arg(long, num_args = 0..=1, default_missing_value = orchestrator::view::server::DEFAULT_ADDR, value_name = "ADDR:PORT")]
    foxglove: Option<std::net::SocketAddr>,
    /// Publish the performance on ROS 2 topics in rmw_zenoh's format (joint states, TF, the
    /// robot, the log, the events) through the ROS 2 router at --ros2-router.
    #[arg(long)]
    ros2: bool,
    #[command(flatten)]
    ros2_settings: ros2_bridge::Settings,
}

impl Args {
    pub fn run(self) -> anyhow::Result<()> {
        let play = &self.play;
        let (score, rig) = shared::score_and_rig(&play.score, play.rig_file.as_deref(), play.auto_kappa)?;
        let folder = play.folder();
        let mut opts = PerformOptions {
            score,
            rig,
            trials: play.trials,
            seed: play.seed,
            out: folder.root.clone(),
            connect: self.connect,
            zenoh_config: self.config,
            credentials: self.credentials,
            port: self.port,
            bin_dir: self.bin_dir,
            node_timeout: self.node_timeout.map(Duration::from_secs),
            listen: self.listen,
            arms: self.arms,
            recalibrate: self.recalibrate.then(Budget::default),
            schedule: self.schedule.as_deref().map(shared::load_schedule).transpose()?,
            auto_kappa: play.auto_kappa,
            foxglove: self.foxglove,
            ros2: self.ros2.then_some(self.ros2_settings),
            realism: play.realism,
        };
        let calibration = shared::use_calibration(&mut opts, play.primitives.as_deref(), play.nominal)?;
        let performance =
            perform(&opts, shared::cancel_on_interrupt()?).map_err(|e| super::refusal_of(&play.score, e))?;
        let html = shared::conclude(play, &performance, &opts.rig, opts.score.mode_summary(), &calibration, &folder)?;
        println!("report: {} and {}", folder.metrics().display(), html.display());
        Ok(())
    }
}
