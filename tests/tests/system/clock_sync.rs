//! The performance clock over Zenoh: a node's offset estimate against the orchestrator's clock,
//! measured against the truth. On one machine both use CLOCK_MONOTONIC, so the true offset is 0
//! and the estimate is its own error.

use std::net::TcpListener;
use std::sync::Arc;
use std::time::Duration;

use guqin_core::clock::MonotonicClock;
use guqin_core::protocol::Node;
use transport::{Bus, BusArgs, ClockClient};

#[test]
fn offset_estimate_on_loopback_stays_within_its_bound() {
    let port = TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let ep = format!("tcp/127.0.0.1:{port}");
    let args = |listen: bool| BusArgs {
        rig: format!("clocktest{}", std::process::id()),
        connect: if listen { vec![] } else { vec![ep.clone()] },
        listen: if listen { vec![ep.clone()] } else { vec![] },
        ..BusArgs::default()
    };
    let server = Bus::open(Node::Orchestrator, &args(true)).unwrap();
    let _clock = transport::serve_clock(&server, MonotonicClock).unwrap();
    let client = Arc::new(Bus::open(Node::ArmLeft, &args(false)).unwrap());
    let sync = ClockClient::spawn(client, Duration::from_millis(20));
    assert!(sync.wait_synced(Duration::from_secs(10)), "no clock sync within 10 s");
    // Let it re-estimate for a while, sampling the error as it goes.
    let mut worst = 0i64;
    for _ in 0..20 {
        std::thread::sleep(Duration::from_millis(50));
        let e = sync.estimate().unwrap();
        worst = worst.max(e.offset.0.abs());
    }
    let e = sync.estimate().unwrap();
    eprintln!(
        "clock offset error: now {} us, worst {} us, best RTT {} us over {} samples",
        e.offset.0 / 1000,
        worst / 1000,
        e.rtt.0 / 1000,
        e.samples
    );
    // The min-RTT estimate can be wrong by at most half its round trip.
    assert!(e.offset.0.abs() <= e.bound.0, "offset error {} ns beyond its bound {} ns", e.offset.0, e.bound.0);
}

#[test]
fn a_queryable_slower_than_the_timeout_is_a_timeout_and_its_refusal_a_refusal() {
    use guqin_core::geometry::GuqinGeometry;
    use guqin_core::protocol::FrameRequest;
    let port = TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let ep = format!("tcp/127.0.0.1:{port}");
    let rig = format!("slowtest{}", std::process::id());
    let server =
        Bus::open(Node::Vision, &BusArgs { rig: rig.clone(), listen: vec![ep.clone()], ..BusArgs::default() }).unwrap();
    let client = Bus::open(Node::Orchestrator, &BusArgs { rig, connect: vec![ep], ..BusArgs::default() }).unwrap();
    let key = server.keys().vision_geometry_service();
    let served = server.serve(&key).unwrap();
    let answering = std::thread::spawn(move || {
        // The first query is answered too late, the second refused at once.
        let slow = served.recv_timeout(Duration::from_secs(10)).expect("a query");
        std::thread::sleep(Duration::from_millis(1500));
        drop(slow);
        let refused = served.recv_timeout(Duration::from_secs(10)).expect("a second query");
        refused.reply_err("the instrument was not found").unwrap();
    });
    std::thread::sleep(Duration::from_millis(500));
    let slow = client.query::<FrameRequest, GuqinGeometry>(&key, &FrameRequest {}, Duration::from_millis(500));
    assert!(matches!(slow, Err(transport::BusError::Timeout { .. })), "{slow:?}");
    std::thread::sleep(Duration::from_millis(1200));
    let refused = client.query::<FrameRequest, GuqinGeometry>(&key, &FrameRequest {}, Duration::from_secs(2));
    assert!(
        matches!(&refused, Err(transport::BusError::Refused { message, .. }) if message == "the instrument was not found"),
        "{refused:?}"
    );
    answering.join().unwrap();
}
