//! planner-node: serves the planner on `plan/compile`.

use std::sync::atomic::Ordering;
use std::time::Duration;

use clap::Parser;
use guqin_core::protocol::{CompileRequest, Node, PlanFailure, encode};
use transport::{NodeArgs, NodeStart};

#[derive(Parser)]
#[command(about = "Planner node: compiles scores into bimanual schedules on plan/compile")]
struct Cli {
    #[command(flatten)]
    node: NodeArgs,
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    let NodeStart { bus, rig: _, stop } = transport::start(Node::Planner, &cli.node)?;
    let served = bus.serve(&bus.keys().plan_compile())?;
    tracing::info!("planner ready");
    while !stop.load(Ordering::Relaxed) {
        let Some(q) = served.recv_timeout(Duration::from_millis(100)) else { continue };
        let failure =
            |event, message: String| String::from_utf8(encode(&PlanFailure { event, message })).expect("JSON is UTF-8");
        match q.request::<CompileRequest>() {
            Err(e) => {
                served.count_bad(q.key(), &e);
                q.reply_err(&failure(None, format!("undecodable compile request: {e}")))?;
            }
            Ok(req) => match planner::compile(&req) {
                Ok(schedule) => {
                    tracing::info!(id = schedule.id, events = schedule.events.len(), "compiled");
                    q.reply(&schedule)?;
                }
                Err(e) => {
                    tracing::warn!(error = %e, "refused");
                    q.reply_err(&failure(e.event(), e.to_string()))?;
                }
            },
        }
    }
    Ok(())
}
