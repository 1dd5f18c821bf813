//! Polarization on analytic inputs (light of known DoLP and AoLP through ideal polarizers), bad
//! input, and the files (PNG 8/16-bit, .npy).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use binpick_image::image::{Image, read_npy, read_png, write_gray_png, write_npy, write_rgb_png};
use binpick_image::polar::{Channels, Demosaic, Layout, demosaic, products};
use proptest::prelude::*;

/// Malus: an ideal polarizer at `theta` passes `s0/2 (1 + p cos 2(theta - phi))`.
fn through(s0: f64, p: f64, phi: f64, theta_deg: f64) -> f32 {
    (s0 / 2.0 * (1.0 + p * (2.0 * (theta_deg.to_radians() - phi)).cos())) as f32
}

fn tmp(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("binpick-image-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d.join(name)
}

proptest! {
    #[test]
    fn known_light_is_recovered(s0 in 1.0..60000.0f64, p in 0.0..1.0f64, phi in 0.0..std::f64::consts::PI) {
        let one = |t: f64| Image::new(1, 1, vec![through(s0, p, phi, t)]).unwrap();
        let ch = Channels { i0: one(0.0), i45: one(45.0), i90: one(90.0), i135: one(135.0) };
        let r = products(&ch).unwrap();
        prop_assert!(((r.s0.data[0] as f64) - s0).abs() <= 1e-5 * s0);
        prop_assert!(((r.intensity.data[0] as f64) - s0 / 2.0).abs() <= 1e-5 * s0);
        prop_assert!(((r.dolp.data[0] as f64) - p).abs() < 1e-4);
        let a = r.aolp.data[0] as f64;
        prop_assert!((0.0..std::f64::consts::PI).contains(&a));
        if p > 0.01 {
            let d = (a - phi).rem_euclid(std::f64::consts::PI);
            prop_assert!(d.min(std::f64::consts::PI - d) < 1e-3, "{} vs {}", a, phi);
        }
    }

    #[test]
    fn quarter_picks_the_layouts_pixels_and_bilinear_keeps_samples(
        w in 1usize..12, h in 1usize..12, seed in any::<u64>(), perm in 0usize..24) {
        let (w, h) = (2 * w, 2 * h);
        let mut s = seed | 1;
        let data: Vec<f32> = (0..w * h).map(|_| { s ^= s << 13; s ^= s >> 7; s ^= s << 17; (s % 4096) as f32 }).collect();
        let raw = Image::new(w, h, data).unwrap();
        let mut angles = vec![0u16, 45, 90, 135];
        // The perm-th permutation of the four angles.
        let mut k = perm;
        let mut order = Vec::new();
        for n in (1..=4).rev() { order.push(angles.remove(k % n)); k /= n; }
        let layout = Layout::parse(&order.iter().map(|a| a.to_string()).collect::<Vec<_>>().join(",")).unwrap();
        let q = demosaic(&raw, &layout, Demosaic::Quarter).unwrap();
        let b = demosaic(&raw, &layout, Demosaic::BilinearExact).unwrap();
        for (idx, angle) in order.iter().enumerate() {
            let (oy, ox) = (idx / 2, idx % 2);
            let (qc, bc) = match angle { 0 => (&q.i0, &b.i0), 45 => (&q.i45, &b.i45), 90 => (&q.i90, &b.i90), _ => (&q.i135, &b.i135) };
            prop_assert_eq!((qc.width, qc.height), (w / 2, h / 2));
            for y in 0..h / 2 {
                for x in 0..w / 2 {
                    let v = raw.at(2 * x + ox, 2 * y + oy);
                    prop_assert_eq!(qc.at(x, y), v);
                    prop_assert_eq!(bc.at(2 * x + ox, 2 * y + oy), v);
                }
            }
            // Interpolated values lie within the range of the samples.
            let (lo, hi) = qc.data.iter().fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), &v| (a.min(v), b.max(v)));
            prop_assert!(bc.data.iter().all(|&v| v >= lo && v <= hi));
        }
    }
}

#[test]
fn dark_pixels_have_dolp_0_and_never_nan() {
    let raw = Image::filled(8, 6, 0.0);
    for m in [
        Demosaic::Quarter,
        Demosaic::Bilinear,
        Demosaic::BilinearExact,
    ] {
        let p = products(&demosaic(&raw, &Layout::default(), m).unwrap()).unwrap();
        assert!(p.dolp.data.iter().all(|&v| v == 0.0));
        assert!(p.aolp.data.iter().all(|&v| v == 0.0));
    }
}

#[test]
fn odd_or_empty_mosaics_and_mismatched_channels_are_refused() {
    for (w, h) in [(3, 4), (4, 5), (0, 0), (1, 1)] {
        let raw = Image::filled(w, h, 1.0);
        let e = demosaic(&raw, &Layout::default(), Demosaic::Quarter)
            .unwrap_err()
            .to_string();
        assert!(e.contains("must be even and non-zero"), "{e}");
    }
    let a = Image::filled(4, 4, 1.0);
    let b = Image::filled(4, 3, 1.0);
    let e = products(&Channels {
        i0: a.clone(),
        i45: a.clone(),
        i90: b,
        i135: a,
    })
    .unwrap_err()
    .to_string();
    assert!(e.contains("i90 is 4 x 3 but i0 is 4 x 4"), "{e}");
    for bad in ["90,45,135", "0,0,90,135", "0,45,90,180", "a,b,c,d"] {
        assert!(Layout::parse(bad).is_err(), "{bad}");
    }
    assert_eq!(Layout::parse(" 90, 45,135,0").unwrap(), Layout::default());
    assert!(Image::new(3, 3, vec![0.0; 8]).is_err());
}

#[test]
fn png_round_trips_at_8_and_16_bits_and_refuses_colour() {
    let img = Image::new(3, 2, vec![0.0, 1.0, 254.0, 255.0, 17.0, 128.0]).unwrap();
    let p8 = tmp("a8.png");
    write_gray_png(&p8, &img, 8).unwrap();
    let back = read_png(&p8).unwrap();
    assert_eq!((back.bit_depth, back.image.clone()), (8, img.clone()));
    let big = Image::new(2, 2, vec![0.0, 1.0, 40000.0, 65535.0]).unwrap();
    let p16 = tmp("a16.png");
    write_gray_png(&p16, &big, 16).unwrap();
    let back = read_png(&p16).unwrap();
    assert_eq!((back.bit_depth, back.image), (16, big));
    assert!(write_gray_png(tmp("x.png"), &img, 12).is_err());
    let rgb = tmp("rgb.png");
    write_rgb_png(&rgb, 2, 1, &[1, 2, 3, 4, 5, 6]).unwrap();
    let e = read_png(&rgb).unwrap_err().to_string();
    assert!(e.contains("must be single-channel grayscale"), "{e}");
    // Truncated and non-PNG files.
    let bytes = std::fs::read(&p8).unwrap();
    let cut = tmp("cut.png");
    std::fs::write(&cut, &bytes[..bytes.len() - 12]).unwrap();
    assert!(read_png(&cut).is_err());
    let txt = tmp("t.png");
    std::fs::write(&txt, b"hello").unwrap();
    assert!(
        read_png(&txt)
            .unwrap_err()
            .to_string()
            .contains("not a readable PNG")
    );
}

#[test]
fn npy_round_trips_and_reports_bad_files() {
    let img = Image::new(3, 2, vec![0.5, -1.0, 2.25, 1e-7, 3.0, f32::MAX]).unwrap();
    let p = tmp("a.npy");
    write_npy(&p, &img).unwrap();
    let (h, w, v) = read_npy(&p).unwrap();
    assert_eq!((h, w), (2, 3));
    assert_eq!(v, img.data.iter().map(|&x| x as f64).collect::<Vec<_>>());
    let bytes = std::fs::read(&p).unwrap();
    // numpy requires the header (magic .. newline) to be a multiple of 64 bytes.
    let hlen = u16::from_le_bytes([bytes[8], bytes[9]]) as usize;
    assert_eq!((10 + hlen) % 64, 0);
    assert_eq!(bytes[10 + hlen - 1], b'\n');
    let cut = tmp("cut.npy");
    std::fs::write(&cut, &bytes[..bytes.len() - 3]).unwrap();
    assert!(
        read_npy(&cut)
            .unwrap_err()
            .to_string()
            .contains("truncated")
    );
    std::fs::write(&cut, b"not numpy").unwrap();
    assert!(read_npy(&cut).is_err());
}
