//! The bus every node talks on: a Zenoh session opened from command-line endpoints, typed
//! put / subscribe / query over the keys and messages of `guqin_core::protocol`, the node's
//! liveliness token, and the client that keeps a node on the orchestrator's performance clock.

mod bus;
mod clock_client;
pub mod deploy;

pub use bus::{AliveEvent, AliveWatch, Bus, BusArgs, BusError, Inbox, Incoming, Served};
pub use clock_client::ClockClient;

/// A callback subscription; dropping it undeclares it.
pub type Subscription = zenoh::pubsub::Subscriber<()>;
/// A callback queryable; dropping it undeclares it.
pub type Answering = zenoh::query::Queryable<()>;

/// Serves the performance clock on `clock/sync` from `clock`.
pub fn serve_clock(bus: &Bus, clock: impl guqin_core::clock::Clock + 'static) -> Result<Answering, BusError> {
    use guqin_core::protocol::{ClockSyncReply, ClockSyncRequest};
    bus.answer(&bus.keys().clock_sync(), move |r: ClockSyncRequest| ClockSyncReply {
        client_ns: r.client_ns,
        server_ns: clock.now(),
    })
}

use std::sync::Arc;
use std::sync::atomic::AtomicBool;

/// A flag that turns true on SIGINT or SIGTERM, so a node's loop can end and close its session.
pub fn shutdown_flag() -> Arc<AtomicBool> {
    let flag = Arc::new(AtomicBool::new(false));
    let f = flag.clone();
    // A second handler cannot be installed; the first one's flag is still set on a signal.
    let _ = ctrlc::set_handler(move || f.store(true, std::sync::atomic::Ordering::SeqCst));
    flag
}

/// Logs to stderr, filtered by RUST_LOG (default: info).
pub fn init_logging() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info,zenoh=warn"));
    // Colour only on a terminal: node logs go to files, read by people and by tests.
    let ansi = std::io::IsTerminal::is_terminal(&std::io::stderr());
    let _ = tracing_subscriber::fmt().with_env_filter(filter).with_writer(std::io::stderr).with_ansi(ansi).try_init();
}

/// What every node binary takes on its command line: where the rig's bus is, and the rig file.
#[derive(Debug, Clone, clap::Args)]
pub struct NodeArgs {
    #[command(flatten)]
    pub bus: BusArgs,
    /// Rig file (default: the shipped rigs/default.toml).
    #[arg(long)]
    pub rig_file: Option<std::path::PathBuf>,
}

/// A node's start-up: logging, the stop flag (SIGINT / SIGTERM), its rig, its session.
pub struct NodeStart {
    pub bus: Arc<Bus>,
    pub rig: guqin_core::rig::Rig,
    pub stop: Arc<AtomicBool>,
}

/// Every node's answer to a panic, in any of its threads: the message and where, in its log,
/// then exit with status 101 at once. The process's end is the arm's safe state: its command
/// stream stops (a controller holds the last setpoint), its liveliness token goes, and the
/// peer arm and the orchestrator stop the run on that. `guqin` instead unwinds (`exit` false),
/// so that the stack it launched is stopped on the way out.
pub fn panic_policy(node: &'static str, exit: bool) {
    let default = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        let message = info
            .payload()
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| info.payload().downcast_ref::<String>().cloned())
            .unwrap_or_else(|| "(no message)".into());
        let at = info.location().map(|l| format!("{}:{}", l.file(), l.line())).unwrap_or_default();
        let thread = std::thread::current().name().unwrap_or("unnamed").to_owned();
        tracing::error!(%thread, %at, "{node} panicked: {message}");
        if exit {
            std::process::exit(101);
        }
        default(info);
    }));
}

pub fn start(node: guqin_core::protocol::Node, args: &NodeArgs) -> Result<NodeStart, StartError> {
    init_logging();
    panic_policy(node.name(), true);
    let stop = shutdown_flag();
    let rig = guqin_core::rig::Rig::load_or_default(args.rig_file.as_deref())?;
    let bus = Arc::new(Bus::open(node, &args.bus).map_err(|source| StartError::Bus { node, source })?);
    Ok(NodeStart { bus, rig, stop })
}

#[derive(Debug, thiserror::Error)]
pub enum StartError {
    #[error(transparent)]
    Rig(#[from] guqin_core::rig::RigError),
    #[error("{node}: opening the bus: {source}")]
    Bus { node: guqin_core::protocol::Node, source: BusError },
}
