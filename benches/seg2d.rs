//! Criterion benchmarks of seg2d: the polarization products of a 2048 x 2448 mosaic (the
//! IMX250MZR's size) by quarter, bilinear (OpenCV-rounded) and exact bilinear demosaicing.
//! The mosaic is made in code: a smooth scene of varying DoLP and AoLP through ideal polarizers.
//! Run: `cargo bench -p binpick-benches --bench seg2d`.
#![allow(clippy::unwrap_used, missing_docs)]

use binpick_image::image::Image;
use binpick_image::polar::{Demosaic, Layout, demosaic, products};
use criterion::{Criterion, criterion_group, criterion_main};

fn mosaic(w: usize, h: usize) -> Image {
    let layout = Layout::default();
    let data = (0..h)
        .flat_map(|y| (0..w).map(move |x| (x, y)))
        .map(|(x, y)| {
            let (u, v) = (x as f64 / w as f64, y as f64 / h as f64);
            let s0 = 100.0 + 80.0 * (6.0 * u).sin() * (4.0 * v).cos();
            let (p, phi) = (0.5 + 0.4 * (3.0 * v).sin(), std::f64::consts::PI * u);
            let theta = (layout.grid[y % 2][x % 2] as f64).to_radians();
            (s0 / 2.0 * (1.0 + p * (2.0 * (theta - phi)).cos())).round() as f32
        })
        .collect();
    Image::new(w, h, data).unwrap()
}

fn polar(c: &mut Criterion) {
    let raw = mosaic(2448, 2048);
    let layout = Layout::default();
    let mut g = c.benchmark_group("seg2d");
    g.sample_size(10);
    for (name, m) in [
        ("quarter", Demosaic::Quarter),
        ("bilinear", Demosaic::Bilinear),
        ("bilinear_exact", Demosaic::BilinearExact),
    ] {
        g.bench_function(format!("polar_{name}_2448x2048"), |b| {
            b.iter(|| products(&demosaic(&raw, &layout, m).unwrap()).unwrap())
        });
    }
    g.finish();
}

criterion_group!(benches, polar, preprocess, depth);
criterion_main!(benches);

fn preprocess(c: &mut Criterion) {
    use binpick_image::preprocess::{Clahe, Nlm, clahe, nlm};
    // A 1024 x 1024 16-bit image: smooth structure plus deterministic noise.
    let mut s = 0x2545_F491_4F6C_DD1Du64;
    let data = (0..1024 * 1024)
        .map(|i| {
            let (x, y) = ((i % 1024) as f64, (i / 1024) as f64);
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            let noise = (s % 4001) as f64 - 2000.0;
            (30000.0 + 20000.0 * (x / 60.0).sin() * (y / 45.0).cos() + noise)
                .clamp(0.0, 65535.0)
                .round() as f32
        })
        .collect();
    let img = Image::new(1024, 1024, data).unwrap();
    let mut g = c.benchmark_group("seg2d");
    g.sample_size(10);
    g.bench_function("clahe_16bit_1024", |b| {
        b.iter(|| clahe(&img, 16, &Clahe::default()).unwrap())
    });
    g.bench_function("nlm_16bit_1024_h2000", |b| {
        b.iter(|| {
            nlm(
                &img,
                16,
                &Nlm {
                    h: 2000.0,
                    ..Default::default()
                },
            )
            .unwrap()
        })
    });
    // A real camera image (../shared, beside the repository; skipped where it is absent): one
    // polarizer channel of the IMX250MZR mosaic, 1224 x 1024, 8-bit, as compare_nlm.sh uses.
    let cam = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../shared/data/polar/camera_IMX250MZR.png"
    );
    if let Ok(png) = binpick_image::image::read_png(cam) {
        let m = &png.image;
        let data = (0..m.height / 2)
            .flat_map(|y| (0..m.width / 2).map(move |x| (x, y)))
            .map(|(x, y)| m.data[2 * y * m.width + 2 * x])
            .collect();
        let ch = Image::new(m.width / 2, m.height / 2, data).unwrap();
        g.bench_function("nlm_8bit_camera_1224x1024_h10", |b| {
            b.iter(|| {
                nlm(
                    &ch,
                    8,
                    &Nlm {
                        h: 10.0,
                        ..Default::default()
                    },
                )
                .unwrap()
            })
        });
    }
    g.finish();
}

fn depth(c: &mut Criterion) {
    use binpick_seg2d::segment::{DepthSegmenter, Frame, Points, Segmenter};
    let mut g = c.benchmark_group("seg2d");
    g.sample_size(10);
    for (w, h) in [(640usize, 480usize), (1920, 1080)] {
        // 40 spheres on a floor (binpick_benches::bin_scene), as seg2d sees a cloud.
        let scan = binpick_benches::bin_scene(w, h, 1);
        let xyz: Vec<[f32; 3]> = scan
            .cloud()
            .points
            .iter()
            .map(|p| [p.x, p.y, p.z])
            .collect();
        let intensity = Image::filled(w, h, 0.0);
        let seg = DepthSegmenter::default();
        let frame = Frame {
            intensity: &intensity,
            polar: None,
            rgb: None,
            cloud: Some(Points {
                width: w,
                height: h,
                xyz: &xyz,
                floor_removed: false,
            }),
        };
        let n = seg.segment(&frame).unwrap().len();
        eprintln!("{w} x {h}: {n} instances");
        g.bench_function(format!("depth_segmenter_{w}x{h}"), |b| {
            b.iter(|| seg.segment(&frame).unwrap())
        });
    }
    g.finish();
}
