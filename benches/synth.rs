//! Criterion benchmarks of binpick-synth: rendering a 1024 x 768 frame of 30 fandisk parts
//! (plastic and metal-like) and of the transparent-spoofs preset (refraction, more rays per
//! pixel), and dropping the 30-part pile with rapier3d.
//! Run: `cargo bench -p binpick-benches --bench synth`.
#![allow(clippy::unwrap_used, missing_docs)]

use binpick_synth::generate::{Preset, SynthConfig, build_frame};
use binpick_synth::render::render;
use criterion::{Criterion, criterion_group, criterion_main};

fn synth(c: &mut Criterion) {
    let mut g = c.benchmark_group("synth");
    g.sample_size(10);
    let mut parts = SynthConfig::new(
        Preset::Parts,
        vec![binpick_benches::fandisk_model().unwrap()],
    )
    .unwrap();
    parts.width = 1024;
    parts.height = 768;
    parts.objects = 30;
    let fs = build_frame(&parts, 0).unwrap();
    g.bench_function("render_1024x768_30_parts", |b| {
        b.iter(|| render(&fs.scene, &parts.render))
    });
    let mut glass = SynthConfig::new(Preset::TransparentSpoofs, vec![]).unwrap();
    glass.width = 1024;
    glass.height = 768;
    glass.objects = 30;
    let fs = build_frame(&glass, 0).unwrap();
    g.bench_function("render_1024x768_30_transparent", |b| {
        b.iter(|| render(&fs.scene, &glass.render))
    });
    g.bench_function("pile_30_parts", |b| {
        b.iter(|| build_frame(&parts, 0).unwrap())
    });
    g.finish();
}

criterion_group!(benches, synth);
criterion_main!(benches);
