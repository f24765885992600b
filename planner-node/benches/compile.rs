//! Planner benchmarks: a full compile of the 25-event benchmark phrase (both arms, every stage),
//! synthetic phrases of 100 / 1,000 / 5,000 events, the phrase of every technique and a
//! 2,000-event piece of it (chords among them), and closed-form IK calls per arm.
//!
//!     cargo bench -p planner-node --bench compile

use std::hint::black_box;

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use guqin_core::geometry::GuqinGeometry;
use guqin_core::protocol::{CompileRequest, Side};
use guqin_core::rig::Rig;
use guqin_core::score::load_score;
use planner::analytic::Kinematics;

fn request(file: &str) -> CompileRequest {
    let score = load_score(&std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scores").join(file)).unwrap();
    let rig = Rig::default_rig().unwrap();
    let geometry = GuqinGeometry::nominal(&rig.guqin.model, rig.guqin.pose);
    CompileRequest { score, rig, geometry }
}

/// A phrase repeated to `n` events.
fn repeated(mut req: CompileRequest, n: usize) -> CompileRequest {
    let base = req.score.events.clone();
    req.score.events = (0..n)
        .map(|i| {
            let mut e = base[i % base.len()].clone();
            e.index = i + 1;
            e
        })
        .collect();
    req
}

fn benches(c: &mut Criterion) {
    for f in ["cang-hai-xiao-open.toml", "cang-hai-xiao-h7.toml"] {
        let req = request(f);
        c.bench_function(&format!("compile {f}"), |b| b.iter(|| planner::compile(black_box(&req)).unwrap()));
    }
    // With the Elfin's acceleration limit below what the strokes' reference needs (53.3 rad/s^2
    // at the peak), clarabel solves the strokes' QPs with their limits active.
    let mut req = request("cang-hai-xiao-open.toml");
    req.rig.right.accel_limit = 50.0;
    c.bench_function("compile cang-hai-xiao-open.toml, right arm limited to 50 rad/s^2", |b| {
        b.iter(|| planner::compile(black_box(&req)).unwrap())
    });
    let mut g = c.benchmark_group("compile synthetic");
    g.sample_size(10);
    for n in [100, 1_000, 5_000] {
        let req = repeated(request("cang-hai-xiao-h7.toml"), n);
        g.throughput(Throughput::Elements(n as u64));
        g.bench_with_input(BenchmarkId::from_parameter(n), &req, |b, r| {
            b.iter(|| planner::compile(black_box(r)).unwrap())
        });
    }
    g.finish();
    // The phrase of every technique (4 chords among its 20 events, a run of 0.125 s notes,
    // stopped notes past hui 13 and at hui 2-5) at the kappa and primitives auto-kappa finds,
    // and repeated to a 2,000-event piece.
    let techniques = planner::feasible(&request("techniques.toml")).unwrap();
    c.bench_function("compile techniques.toml (20 events, 4 chords)", |b| {
        b.iter(|| planner::compile(black_box(&techniques)).unwrap())
    });
    let mut g = c.benchmark_group("compile with chords");
    g.sample_size(10);
    let piece = repeated(techniques, 2_000);
    g.throughput(Throughput::Elements(2_000));
    g.bench_with_input(BenchmarkId::from_parameter(2_000), &piece, |b, r| {
        b.iter(|| planner::compile(black_box(r)).unwrap())
    });
    g.finish();
    let rig = Rig::default_rig().unwrap();
    let mut g = c.benchmark_group("closed-form IK");
    for side in [Side::Right, Side::Left] {
        let model = rig.arm_model(side).unwrap();
        let kin = Kinematics::of(&model).unwrap();
        let target = model.fk(&[0.3, -1.0, 1.2, -0.4, 1.1, 0.5]);
        g.throughput(Throughput::Elements(1));
        g.bench_function(model.name.clone(), |b| b.iter(|| kin.branches(black_box(&target))));
    }
    g.finish();
}

criterion_group!(planner_benches, benches);
criterion_main!(planner_benches);
