//! Time per 1280x720 RGB-D frame (goal: under 50 ms on one core): the whole of `locate`
//! (PNG decoding, board plane and outline, strings, hui, the guqin frame), and the PNG decoding
//! alone, on twin frames of perturbed instruments. OpenCV is held to one thread.

use criterion::{Criterion, criterion_group, criterion_main};
use guqin_core::protocol::RgbdFrame;
use guqin_core::rig::Rig;

fn frames(rig: &Rig) -> Vec<RgbdFrame> {
    (1..=3)
        .map(|seed| {
            let world = sim::world::World::new(rig, &sim::world::WorldConfig { seed, ..Default::default() }).unwrap();
            sim::camera::render(
                &rig.camera,
                &rig.guqin.model,
                world.geometry(),
                &mut sim::camera::Imaging::new(seed, sim::realism::Realism::Ideal),
                guqin_core::clock::Stamp::default(),
            )
            .unwrap()
        })
        .collect()
}

fn bench(c: &mut Criterion) {
    opencv::core::set_num_threads(1).unwrap();
    let rig = Rig::default_rig().unwrap();
    let frames = frames(&rig);
    let mut i = 0;
    c.bench_function("locate one 1280x720 frame", |b| {
        b.iter(|| {
            i = (i + 1) % frames.len();
            vision::locate(&frames[i], &rig).unwrap()
        })
    });
    c.bench_function("decode its two PNGs", |b| {
        b.iter(|| {
            let f = &frames[i];
            (vision::decode_color(&f.color_png).unwrap(), vision::decode_depth(&f.depth_png).unwrap())
        })
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(30);
    targets = bench
}
criterion_main!(benches);
