//! Criterion benchmarks of the whole pick (`Pipeline::pick`: bin pass-through, depth segmenter,
//! closest instance, crop, SOR, registration with its checks, grasp planning) on rendered bins of
//! 8 fandisk parts at 640 x 480 and at 2 MP (1920 x 1080), frames made by binpick-synth in the
//! benchmark's setup. Run: `cargo bench -p binpick-benches --bench pick`.
#![allow(clippy::unwrap_used, missing_docs)]

use binpick::pipeline::{Frame, Pipeline};
use binpick_synth::dataset::{frame_dir, write_dataset};
use binpick_synth::generate::{Preset, SynthConfig};
use criterion::{Criterion, criterion_group, criterion_main};

fn pick(c: &mut Criterion) {
    let mut g = c.benchmark_group("pick");
    g.sample_size(10);
    for (w, h) in [(640usize, 480usize), (1920, 1080)] {
        let dir = std::env::temp_dir().join(format!("binpick-bench-pick-{w}x{h}"));
        let _ = std::fs::remove_dir_all(&dir);
        let mut cfg = SynthConfig::new(
            Preset::Parts,
            vec![binpick_benches::fandisk_model().unwrap()],
        )
        .unwrap();
        cfg.width = w;
        cfg.height = h;
        cfg.objects = 8;
        cfg.seed = 3;
        write_dataset(&dir, &cfg, 1, &mut |_, _| {}).unwrap();
        let cell = binpick::cell::Cell::load(dir.join("cell.toml")).unwrap();
        let pipe = Pipeline::from_cell(&cell).unwrap();
        let frame = Frame::load(frame_dir(&dir, 0)).unwrap();
        let r = pipe.pick(&frame).unwrap();
        eprintln!("pick {w}x{h}: {} stages {:?}", r.status, r.stages_ms);
        g.bench_function(format!("pick_{w}x{h}_8_fandisk"), |b| {
            b.iter(|| pipe.pick(&frame).unwrap())
        });
    }
    g.finish();
}

criterion_group!(benches, pick);
criterion_main!(benches);
