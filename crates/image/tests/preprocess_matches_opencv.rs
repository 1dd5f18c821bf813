//! NLM and CLAHE against OpenCV 5.1's outputs on a seeded synthetic image
//! (fixtures/preprocess/, made by make_oracle.py there), at 8 and 16 bits.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use binpick_image::image::{Image, read_png};
use binpick_image::preprocess::{Clahe, Nlm, clahe, denoise_and_equalize, nlm};

fn fx(name: &str) -> Image {
    read_png(format!(
        "{}/../../fixtures/preprocess/{name}",
        env!("CARGO_MANIFEST_DIR")
    ))
    .unwrap()
    .image
}

/// (largest difference, fraction of pixels that differ at all).
fn diff(a: &Image, b: &Image) -> (f32, f64) {
    assert_eq!((a.width, a.height), (b.width, b.height));
    let d: Vec<f32> = a
        .data
        .iter()
        .zip(&b.data)
        .map(|(x, y)| (x - y).abs())
        .collect();
    let max = d.iter().copied().fold(0.0, f32::max);
    (
        max,
        d.iter().filter(|&&v| v > 0.0).count() as f64 / d.len() as f64,
    )
}

#[test]
fn clahe_is_within_one_grey_level_of_opencv() {
    for (input, out, depth, clip, tiles) in [
        ("input8.png", "clahe8_default.png", 8, 40.0, (8, 8)),
        ("input8.png", "clahe8_clip2_tiles4x3.png", 8, 2.0, (4, 3)),
        ("input16.png", "clahe16_clip3_tiles8x8.png", 16, 3.0, (8, 8)),
    ] {
        let ours = clahe(
            &fx(input),
            depth,
            &Clahe {
                clip_limit: clip,
                tiles,
            },
        )
        .unwrap();
        let (max, frac) = diff(&ours, &fx(out));
        eprintln!(
            "{out}: max diff {max}, {:.3} % of pixels differ",
            frac * 100.0
        );
        assert!(max <= 1.0, "{out}: max diff {max}");
    }
}

#[test]
fn nlm_is_close_to_opencv_and_denoises_as_much() {
    let (noisy, clean) = (fx("input8.png"), fx("clean8.png"));
    let psnr = |a: &Image| {
        let mse = a
            .data
            .iter()
            .zip(&clean.data)
            .map(|(x, y)| ((x - y) as f64).powi(2))
            .sum::<f64>()
            / a.data.len() as f64;
        10.0 * (255.0f64 * 255.0 / mse).log10()
    };
    for (out, h) in [("nlm8_h10.png", 10.0), ("nlm8_h3.png", 3.0)] {
        let ours = nlm(
            &noisy,
            8,
            &Nlm {
                h,
                template: 7,
                search: 21,
            },
        )
        .unwrap();
        let cv = fx(out);
        let (max, frac) = diff(&ours, &cv);
        let mean: f64 = ours
            .data
            .iter()
            .zip(&cv.data)
            .map(|(a, b)| (a - b).abs() as f64)
            .sum::<f64>()
            / cv.data.len() as f64;
        eprintln!(
            "{out}: PSNR ours {:.2} dB, OpenCV {:.2} dB, noisy {:.2}; max diff {max}, mean {mean:.3}, {:.2} % differ",
            psnr(&ours),
            psnr(&cv),
            psnr(&noisy),
            frac * 100.0
        );
        assert!((psnr(&ours) - psnr(&cv)).abs() < 0.25, "{out}");
        assert!(
            max <= 1.0 && frac < 0.02,
            "{out}: max {max}, {frac} of pixels differ"
        );
    }
    // The chain runs and keeps the size.
    let both = denoise_and_equalize(
        &noisy,
        8,
        &Nlm {
            h: 10.0,
            ..Default::default()
        },
        &Clahe::default(),
    )
    .unwrap();
    assert_eq!((both.width, both.height), (noisy.width, noisy.height));
}

#[test]
fn bad_preprocessing_input_is_refused() {
    let img = fx("input8.png");
    assert!(
        clahe(&img, 12, &Clahe::default())
            .unwrap_err()
            .to_string()
            .contains("bit depth 12")
    );
    assert!(
        clahe(
            &img,
            8,
            &Clahe {
                tiles: (0, 8),
                ..Default::default()
            }
        )
        .is_err()
    );
    assert!(
        clahe(
            &img,
            8,
            &Clahe {
                clip_limit: -1.0,
                ..Default::default()
            }
        )
        .is_err()
    );
    assert!(
        nlm(
            &img,
            8,
            &Nlm {
                template: 6,
                ..Default::default()
            }
        )
        .is_err()
    );
    assert!(
        nlm(
            &img,
            8,
            &Nlm {
                h: 0.0,
                ..Default::default()
            }
        )
        .is_err()
    );
    let big = Image::new(2, 1, vec![3.0, 300.0]).unwrap();
    let e = clahe(
        &big,
        8,
        &Clahe {
            tiles: (1, 1),
            ..Default::default()
        },
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("300") && e.contains("0..=255"), "{e}");
    assert!(clahe(&Image::new(0, 0, vec![]).unwrap(), 8, &Clahe::default()).is_err());
    // A flat image stays flat; a 1x1 image works.
    let flat = Image::filled(40, 30, 77.0);
    let c = clahe(&flat, 8, &Clahe::default()).unwrap();
    assert!(c.data.iter().all(|&v| v == c.data[0]));
    assert_eq!(
        nlm(&Image::filled(1, 1, 5.0), 8, &Nlm::default())
            .unwrap()
            .data,
        vec![5.0]
    );
}
