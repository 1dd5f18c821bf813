//! Parity with polanalyser 3.0.0 on two 64x64 crops of real IMX250MZR mosaics (copied into
//! fixtures/polar/ with polanalyser's MIT licence): quarter-resolution products to 1e-4, bilinear
//! ones in the interior (>= 2 px from the border) as OpenCV rounds them.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use binpick_image::image::{Image, read_npy};
use binpick_image::polar::{Demosaic, Layout, Products, demosaic, products};

fn dir(crop: &str) -> String {
    format!(
        "{}/../../fixtures/polar/oracle_{crop}_crop/",
        env!("CARGO_MANIFEST_DIR")
    )
}

fn oracle(crop: &str, name: &str) -> (usize, usize, Vec<f64>) {
    read_npy(format!("{}{name}.npy", dir(crop))).unwrap()
}

fn raw(crop: &str) -> Image {
    let (h, w, v) = oracle(crop, "raw");
    Image::new(w, h, v.into_iter().map(|x| x as f32).collect()).unwrap()
}

fn run(crop: &str, m: Demosaic) -> (binpick_image::polar::Channels, Products) {
    let ch = demosaic(&raw(crop), &Layout::default(), m).unwrap();
    let p = products(&ch).unwrap();
    (ch, p)
}

fn circular(a: f64, b: f64) -> f64 {
    let d = (a - b).rem_euclid(std::f64::consts::PI);
    d.min(std::f64::consts::PI - d)
}

#[test]
fn quarter_products_match_polanalyser_to_1e_4() {
    for crop in ["camera", "fruits"] {
        let (ch, p) = run(crop, Demosaic::Quarter);
        let planes: Vec<(&str, &Image, f64)> = vec![
            ("quarter_i0", &ch.i0, 1.0),
            ("quarter_i45", &ch.i45, 1.0),
            ("quarter_i90", &ch.i90, 1.0),
            ("quarter_i135", &ch.i135, 1.0),
            ("quarter_s0", &p.s0, 1.0),
            ("quarter_s1", &p.s1, 1.0),
            ("quarter_s2", &p.s2, 1.0),
            // polanalyser's intensity is s0; the contract's is s0 / 2.
            ("quarter_intensity", &p.intensity, 2.0),
            ("quarter_dolp", &p.dolp, 1.0),
        ];
        for (name, img, scale) in planes {
            let (h, w, want) = oracle(crop, name);
            assert_eq!((img.height, img.width), (h, w), "{crop} {name}");
            for (k, (&got, &want)) in img.data.iter().zip(&want).enumerate() {
                let got = got as f64 * scale;
                let want = if want.is_finite() { want } else { 0.0 };
                assert!(
                    (got - want).abs() <= 1e-4 * want.abs().max(1.0),
                    "{crop} {name}[{k}]: {got} vs {want}"
                );
            }
        }
        let (_, _, want) = oracle(crop, "quarter_aolp");
        for (k, (&got, &want)) in p.aolp.data.iter().zip(&want).enumerate() {
            assert!((0.0..std::f32::consts::PI).contains(&got));
            assert!(
                circular(got as f64, want) < 1e-4,
                "{crop} aolp[{k}]: {got} vs {want}"
            );
        }
    }
}

#[test]
fn bilinear_matches_polanalyser_in_the_interior() {
    for crop in ["camera", "fruits"] {
        let (ch, p) = run(crop, Demosaic::Bilinear);
        let (exact, pe) = run(crop, Demosaic::BilinearExact);
        let (h, w, _) = oracle(crop, "bilinear_s0");
        let interior: Vec<usize> = (0..w * h)
            .filter(|&k| {
                let (y, x) = (k / w, k % w);
                y >= 2 && x >= 2 && y + 2 < h && x + 2 < w
            })
            .collect();
        let planes: Vec<(&str, &Image, &Image)> = vec![
            ("bilinear_i0", &ch.i0, &exact.i0),
            ("bilinear_i45", &ch.i45, &exact.i45),
            ("bilinear_i90", &ch.i90, &exact.i90),
            ("bilinear_i135", &ch.i135, &exact.i135),
            ("bilinear_s0", &p.s0, &pe.s0),
            ("bilinear_s1", &p.s1, &pe.s1),
            ("bilinear_s2", &p.s2, &pe.s2),
            ("bilinear_dolp", &p.dolp, &pe.dolp),
        ];
        for (name, img, ex) in planes {
            let (hh, ww, want) = oracle(crop, name);
            assert_eq!((img.height, img.width), (hh, ww));
            for &k in &interior {
                let (got, want) = (img.data[k] as f64, want[k]);
                assert!(
                    (got - want).abs() <= 1e-4 * want.abs().max(1.0),
                    "{crop} {name}[{k}]: {got} vs {want}"
                );
                if name.contains("_i") {
                    // Unrounded: within half a grey level of OpenCV's.
                    assert!(
                        (ex.data[k] as f64 - want).abs() <= 0.5,
                        "{crop} exact {name}[{k}]"
                    );
                }
            }
        }
        let (_, _, aolp) = oracle(crop, "bilinear_aolp");
        for &k in &interior {
            assert!(
                circular(p.aolp.data[k] as f64, aolp[k]) < 1e-4,
                "{crop} aolp[{k}]"
            );
        }
        // Border pixels exist and are finite (replicated super-pixels, not compared).
        assert!(
            p.dolp
                .data
                .iter()
                .chain(&p.aolp.data)
                .all(|v| v.is_finite())
        );
    }
}
