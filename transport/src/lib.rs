//! The bus every node talks on: a Zenoh session opened from command-line endpoints, typed
//! put / subscribe / query over the keys and messages of `guqin_core::protocol`, the node's
//! liveliness token, and the client that keeps a node on the orchestrator's performance clock.

mod bus;
mod clock_client;

pub use bus::{AliveEvent, AliveWatch, Bus, BusArgs, BusError, Inbox, Incoming, Served};
pub use clock_client::ClockClient;

/// A callback subscription; dropping it undeclares it.
pub type Subscription = zenoh::pubsub::Subscriber<()>;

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
    let _ = tracing_subscriber::fmt().with_env_filter(filter).with_writer(std::io::stderr).try_init();
}
