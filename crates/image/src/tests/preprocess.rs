//! Unit tests of the NLM kernel's private parts (`preprocess::Kernel`, `exp2`).
#![allow(clippy::unwrap_used)]
use super::*;

/// A deterministic test image: a gradient, an edge and xorshift noise of `amp` levels.
fn noisy(w: usize, h: usize, max: f32, amp: u64) -> Image {
    let mut s = 0x9E37_79B9_7F4A_7C15u64;
    let data = (0..w * h)
        .map(|i| {
            let (x, y) = ((i % w) as f32, (i / w) as f32);
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            let base = if x > 0.6 * w as f32 { 0.7 } else { 0.2 } * max + y / h as f32 * 0.1 * max;
            (base + (s % (2 * amp + 1)) as f32 - amp as f32)
                .clamp(0.0, max)
                .round()
        })
        .collect();
    Image::new(w, h, data).unwrap()
}

/// NLM by its definition, in f64, pixel by pixel: exp of each patch's mean squared
/// difference, weights under 0.001 dropped, reflect-101 borders.
fn brute_force(img: &Image, p: &Nlm, max: f32) -> Vec<f32> {
    let (w, h) = (img.width, img.height);
    let (tr, sr) = (p.template as i64 / 2, p.search as i64 / 2);
    let at = |x: i64, y: i64| img.data[reflect101(y, h) * w + reflect101(x, w)] as f64;
    let mut out = Vec::with_capacity(w * h);
    for y in 0..h as i64 {
        for x in 0..w as i64 {
            let (mut num, mut den) = (0.0, 0.0);
            for dy in -sr..=sr {
                for dx in -sr..=sr {
                    let mut d2 = 0.0;
                    for ty in -tr..=tr {
                        for tx in -tr..=tr {
                            let e = at(x + tx, y + ty) - at(x + dx + tx, y + dy + ty);
                            d2 += e * e;
                        }
                    }
                    let wgt = (-d2 / (p.template * p.template) as f64 / (p.h * p.h)).exp();
                    if wgt >= 0.001 {
                        num += wgt * at(x + dx, y + dy);
                        den += wgt;
                    }
                }
            }
            out.push(round_sat((num / den) as f32, max));
        }
    }
    out
}

#[test]
fn nlm_equals_its_definition_at_8_and_16_bits_across_tiles() {
    // Wider than a column tile and taller than a row tile, with a width that is no
    // multiple of 8, so that every tile edge and the scalar tail are crossed.
    for (depth, max, amp, nlm_p) in [
        (
            8u8,
            255.0,
            20,
            Nlm {
                h: 10.0,
                template: 7,
                search: 21,
            },
        ),
        (
            8,
            255.0,
            6,
            Nlm {
                h: 3.0,
                template: 5,
                search: 11,
            },
        ),
        (
            16,
            65535.0,
            5000,
            Nlm {
                h: 2500.0,
                template: 7,
                search: 21,
            },
        ),
        (
            16,
            65535.0,
            3000,
            Nlm {
                h: 2000.0,
                template: 11,
                search: 5,
            },
        ),
    ] {
        let img = noisy(TILE_COLS + 37, TILE_ROWS + 9, max, amp);
        let ours = nlm(&img, depth, &nlm_p).unwrap();
        let truth = brute_force(&img, &nlm_p, max);
        let off = ours.data.iter().zip(&truth).filter(|(a, b)| a != b).count();
        let worst = ours
            .data
            .iter()
            .zip(&truth)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f32::max);
        eprintln!(
            "{depth} bits {nlm_p:?}: {off} of {} pixels differ, by at most {worst}",
            truth.len()
        );
        // f32 sums against f64 ones: a value near a rounding tie may fall the other way,
        // never further. At 16 bits a sum of 441 weighted values near 45 000 carries
        // about 0.05 levels of f32 error, so about 1 % of pixels round the other way.
        let share = if depth == 8 { 0.001 } else { 0.02 };
        assert!(worst <= 1.0, "{depth} bits {nlm_p:?}: off by {worst}");
        assert!(
            off as f64 <= share * truth.len() as f64,
            "{depth} bits {nlm_p:?}: {off} pixels differ"
        );
    }
}

#[test]
fn nlm_avx2_and_portable_paths_give_the_same_bits() {
    let img = noisy(70, 23, 255.0, 15);
    let p = Nlm {
        h: 8.0,
        template: 7,
        search: 9,
    };
    let pad = p.template / 2 + p.search / 2;
    let (w, h) = (img.width, img.height);
    let ew = w + 2 * pad;
    let ext = reflect_padded(&img, pad);
    let k = Kernel {
        ext: &ext,
        ew,
        t: p.template,
        sr: p.search / 2,
        scale: -0.01,
        cutoff: 500.0,
    };
    let portable = k.tile_impl::<false>(0, h, 0, w);
    // Every pixel weighs itself (about 1).
    assert!(portable.1.iter().all(|&d| d > 0.99));
    assert_eq!(k.tile(0, h, 0, w), portable);
}

#[test]
fn nlm_is_the_same_on_one_thread_and_two() {
    let img = noisy(150, 70, 255.0, 20);
    let run = |n| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build()
            .unwrap()
            .install(|| {
                nlm(
                    &img,
                    8,
                    &Nlm {
                        h: 10.0,
                        ..Default::default()
                    },
                )
                .unwrap()
            })
    };
    assert_eq!(run(1).data, run(2).data);
}

#[test]
fn exp2_is_within_3e_6_of_the_true_power() {
    for i in 0..=20_000 {
        let x = -(i as f64) * 11.0 / 20_000.0;
        let ours = exp2(x as f32) as f64;
        assert!((ours / x.exp2() - 1.0).abs() < 3e-6, "2^{x}: {ours}");
    }
}
