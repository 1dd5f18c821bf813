#![cfg(feature = "torch")]
#![allow(clippy::unwrap_used, missing_docs)]
use binpick_seg2d::image::Image;
use binpick_seg2d::net::NetSegmenter;
use binpick_seg2d::polar::{Channels, products};
use binpick_seg2d::segment::{Frame, Segmenter};
use binpick_synth::generate::{Preset, SynthConfig, build_frame};
use binpick_synth::model::Model;
use binpick_synth::render::render;
use std::sync::Arc;
use std::time::Instant;

fn frame(preset: Preset, models: Vec<Arc<Model>>, w: usize, h: usize) -> (Image, Channels) {
    let mut cfg = SynthConfig::new(preset, models).unwrap();
    cfg.width = w;
    cfg.height = h;
    let r = render(&build_frame(&cfg, 0).unwrap().scene, &cfg.render);
    let img = |v: &Vec<f32>| Image::new(w, h, v.iter().map(|x| x * 255.0).collect()).unwrap();
    let ch = Channels {
        i0: img(&r.channels[0]),
        i45: img(&r.channels[1]),
        i90: img(&r.channels[2]),
        i135: img(&r.channels[3]),
    };
    let mean: Vec<f32> = (0..w * h)
        .map(|i| 0.25 * (ch.i0.data[i] + ch.i45.data[i] + ch.i90.data[i] + ch.i135.data[i]))
        .collect();
    (Image::new(w, h, mean).unwrap(), ch)
}

#[test]
fn prof() {
    let models = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures/models");
    for (name, preset) in [
        ("parts-intensity", Preset::Parts),
        ("transparent-polarized", Preset::TransparentSpoofs),
    ] {
        let seg = NetSegmenter::load(models.join(format!("{name}.safetensors"))).unwrap();
        let meshes = if preset == Preset::Parts {
            vec![binpick_benches::fandisk_model().unwrap()]
        } else {
            vec![]
        };
        let (intensity, ch) = frame(preset, meshes, 1024, 1024);
        let f = Frame {
            intensity: &intensity,
            polar: Some(&ch),
            cloud: None,
        };
        let t = Instant::now();
        let _ = products(&ch).unwrap();
        eprintln!("{name} products {:?}", t.elapsed());
        for _ in 0..4 {
            let t = Instant::now();
            let n = seg.segment(&f).unwrap().len();
            eprintln!("{name} total {:?} ({n})", t.elapsed());
        }
    }
}

#[test]
fn grouped() {
    use binpick_seg2d::net::tch::{self, Device, Kind, Tensor};
    tch::manual_seed(1);
    for (c, s) in [
        (3i64, 1024i64),
        (16, 512),
        (16, 256),
        (32, 128),
        (64, 64),
        (128, 32),
    ] {
        let co = if c == 3 { 16 } else { c };
        let stride = if c == 3 { 2 } else { 1 };
        let xs: Vec<Tensor> = (0..3)
            .map(|_| Tensor::randn([1, c, s, s], (Kind::Float, Device::Cpu)))
            .collect();
        let ws: Vec<Tensor> = (0..3)
            .map(|_| Tensor::randn([co, c, 3, 3], (Kind::Float, Device::Cpu)))
            .collect();
        let xg = Tensor::cat(&xs, 1);
        let wg = Tensor::cat(&ws, 0);
        let run_sep = || {
            for i in 0..3 {
                let _ = xs[i].conv2d(&ws[i], None::<Tensor>, [stride, stride], [1, 1], [1, 1], 1);
            }
        };
        let run_grp = || {
            let _ = xg.conv2d(&wg, None::<Tensor>, [stride, stride], [1, 1], [1, 1], 3);
        };
        run_sep();
        run_grp();
        let t = Instant::now();
        for _ in 0..5 {
            run_sep();
        }
        let a = t.elapsed() / 5;
        let t = Instant::now();
        for _ in 0..5 {
            run_grp();
        }
        let b = t.elapsed() / 5;
        let xcl = xg.permute([0, 2, 3, 1]).contiguous().permute([0, 3, 1, 2]);
        let run_cl = || {
            let _ = xcl.conv2d(&wg, None::<Tensor>, [stride, stride], [1, 1], [1, 1], 3);
        };
        run_cl();
        let t = Instant::now();
        for _ in 0..5 {
            run_cl();
        }
        let d = t.elapsed() / 5;
        eprintln!("c {c} s {s}: separate {a:?} grouped {b:?} grouped-cl {d:?}");
    }
}
