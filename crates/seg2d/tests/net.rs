//! Mask R-CNN (feature `torch`): RoIAlign against a brute-force bilinear reference, the box
//! coder, NMS and pasting, weights files (round trip, another architecture, truncated and
//! foreign files), bad input, and a training smoke test (the loss falls on a tiny set).
#![cfg(feature = "torch")]
#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)]

use binpick_image::image::Image;
use binpick_image::mask::Mask;
use binpick_image::polar::products;
use binpick_seg2d::net::ops::{self, Bbox, Coder, Rng};
use binpick_seg2d::net::tch::{self, Kind, Tensor};
use binpick_seg2d::net::{Arch, Category, MaskRcnn, NetConfig, Target, make_input, train, weights};
use proptest::prelude::*;

fn one_thread() {
    tch::set_num_threads(1);
}

fn tiny(arch: Arch) -> NetConfig {
    let mut c = NetConfig::slim(
        arch,
        vec![Category {
            id: 1,
            name: "part".into(),
        }],
    );
    c.widths = vec![8, 8, 16, 16];
    c.fpn = 16;
    c.box_fc = 32;
    c.mask_convs = 1;
    c
}

/// A fresh scratch folder for one test (remove it at the end).
fn scratch(tag: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("binpick-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn fixture(name: &str) -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../fixtures")
        .join(name)
}

#[test]
fn roi_align_and_its_nhwc_inference_path_equal_brute_force_bilinear_borders_included() {
    one_thread();
    let (w, h, c) = (13usize, 9usize, 2usize);
    let mut rng = Rng(7);
    let map: Vec<f32> = (0..w * h * c)
        .map(|_| rng.unit() as f32 * 2.0 - 1.0)
        .collect();
    let feats = Tensor::from_slice(&map).view([1, c as i64, h as i64, w as i64]);
    let scale = 0.5f32; // boxes in input pixels, the map at stride 2
    let mut boxes: Vec<Bbox> = vec![
        [0.0, 0.0, 26.0, 18.0],   // the whole map
        [-6.0, -4.0, 5.0, 7.0],   // past the top-left corner
        [20.0, 10.0, 34.0, 25.0], // past the bottom-right corner
        [7.3, 3.1, 7.9, 3.4],     // smaller than a pixel
        [-30.0, 2.0, -10.0, 9.0], // entirely outside: zeros
    ];
    for _ in 0..20 {
        let x = rng.unit() as f32 * 36.0 - 5.0;
        let y = rng.unit() as f32 * 26.0 - 4.0;
        boxes.push([
            x,
            y,
            x + 0.5 + rng.unit() as f32 * 12.0,
            y + 0.5 + rng.unit() as f32 * 9.0,
        ]);
    }
    let nhwc = ops::NhwcMap::new(&feats).unwrap();
    for (out, ratio) in [(7usize, 2usize), (5, 1), (3, 3)] {
        let got = ops::to_vec(&ops::roi_align(&feats, &boxes, scale, out, ratio)).unwrap();
        for (r, b) in boxes.iter().enumerate() {
            // The inference path: the same box from the channels-last map, bins x channels.
            let mut fast = vec![f32::NAN; out * out * c];
            ops::roi_align_nhwc(&nhwc, b, scale, out, ratio, &mut fast);
            for ch in 0..c {
                let want = ops::roi_align_reference(
                    &map[ch * w * h..(ch + 1) * w * h],
                    w,
                    h,
                    b,
                    scale,
                    out,
                    ratio,
                );
                for k in 0..out * out {
                    let g = got[((r * c + ch) * out * out) + k];
                    assert!(
                        (g - want[k]).abs() < 1e-5,
                        "box {b:?} ch {ch} bin {k}: {g} vs {}",
                        want[k]
                    );
                    let f = fast[k * c + ch];
                    assert!(
                        (f - want[k]).abs() < 1e-5,
                        "nhwc: box {b:?} ch {ch} bin {k}: {f} vs {}",
                        want[k]
                    );
                }
            }
        }
        // The outside box pools zeros only.
        let o = 4 * c * out * out;
        assert!(got[o..o + c * out * out].iter().all(|v| *v == 0.0));
    }
}

#[test]
fn roi_align_per_box_maps_and_gradient() {
    one_thread();
    // [R, C, H, W] input: box r samples map r (how mask targets are cropped).
    let maps = Tensor::arange(2 * 6 * 6, (Kind::Float, tch::Device::Cpu)).view([2, 1, 6, 6]);
    let boxes = [[0.0, 0.0, 6.0, 6.0], [1.0, 1.0, 4.0, 5.0]];
    let got = ops::to_vec(&ops::roi_align(&maps, &boxes, 1.0, 4, 2)).unwrap();
    let all = ops::to_vec(&maps).unwrap();
    for (r, b) in boxes.iter().enumerate() {
        let want = ops::roi_align_reference(&all[r * 36..(r + 1) * 36], 6, 6, b, 1.0, 4, 2);
        for k in 0..16 {
            assert!((got[r * 16 + k] - want[k]).abs() < 1e-4);
        }
    }
    // Gradients flow to the features (the heads train through it).
    let f = Tensor::ones([1, 3, 8, 8], (Kind::Float, tch::Device::Cpu)).set_requires_grad(true);
    let y = ops::roi_align(&f, &[[1.0, 1.0, 7.0, 7.0]], 1.0, 7, 2).sum(Kind::Float);
    y.backward();
    let g = ops::to_vec(&f.grad()).unwrap();
    let total: f32 = g.iter().sum();
    assert!((total - 3.0 * 49.0).abs() < 1e-3, "gradient mass {total}");
}

proptest! {
    #[test]
    fn coder_decodes_what_it_encodes(
        ax in -50.0f32..50.0, ay in -50.0f32..50.0, aw in 2.0f32..80.0, ah in 2.0f32..80.0,
        tx in -50.0f32..50.0, ty in -50.0f32..50.0, tw in 2.0f32..80.0, th in 2.0f32..80.0,
    ) {
        for c in [Coder { weights: [1.0; 4] }, Coder { weights: [10.0, 10.0, 5.0, 5.0] }] {
            let a = [ax, ay, ax + aw, ay + ah];
            let t = [tx, ty, tx + tw, ty + th];
            let d = c.encode(&a, &t);
            let back = c.decode(&a, &d);
            for k in 0..4 {
                prop_assert!((back[k] - t[k]).abs() < 1e-3, "{back:?} vs {t:?}");
            }
        }
    }

    #[test]
    fn iou_is_symmetric_and_bounded(a in prop::array::uniform4(0.0f32..40.0), b in prop::array::uniform4(0.0f32..40.0)) {
        let a = [a[0].min(a[2]), a[1].min(a[3]), a[0].max(a[2]), a[1].max(a[3])];
        let b = [b[0].min(b[2]), b[1].min(b[3]), b[0].max(b[2]), b[1].max(b[3])];
        let (x, y) = (ops::iou(&a, &b), ops::iou(&b, &a));
        prop_assert!((x - y).abs() < 1e-6 && (0.0..=1.0 + 1e-6).contains(&x));
    }
}

#[test]
fn batched_nms_equals_brute_force() {
    let mut rng = Rng(3);
    for _ in 0..30 {
        let n = 60;
        let boxes: Vec<Bbox> = (0..n)
            .map(|_| {
                let (x, y) = (rng.unit() as f32 * 50.0, rng.unit() as f32 * 50.0);
                [
                    x,
                    y,
                    x + 5.0 + rng.unit() as f32 * 20.0,
                    y + 5.0 + rng.unit() as f32 * 20.0,
                ]
            })
            .collect();
        let scores: Vec<f32> = (0..n).map(|_| rng.unit() as f32).collect();
        let groups: Vec<usize> = (0..n).map(|_| rng.below(3)).collect();
        let kept = ops::batched_nms(&boxes, &scores, &groups, 0.5, usize::MAX);
        // Brute force: a box survives unless a better-scored survivor of its group overlaps it.
        let mut order: Vec<usize> = (0..n).collect();
        order.sort_by(|&a, &b| scores[b].total_cmp(&scores[a]));
        let mut want: Vec<usize> = Vec::new();
        for &i in &order {
            if !want
                .iter()
                .any(|&j| groups[j] == groups[i] && ops::iou(&boxes[i], &boxes[j]) > 0.5)
            {
                want.push(i);
            }
        }
        assert_eq!(kept, want);
        assert_eq!(
            ops::batched_nms(&boxes, &scores, &groups, 0.5, 3),
            want[..3.min(want.len())].to_vec()
        );
    }
}

#[test]
fn pasted_mask_fills_its_box() {
    // An all-ones 28 x 28 map fills exactly the pixels whose centres lie in the box.
    let probs = vec![1.0f32; 28 * 28];
    let m = ops::paste_mask(&probs, 28, &[2.0, 3.0, 10.0, 7.0], 16, 12, 0.5);
    assert_eq!(m.area(), 8 * 4);
    assert_eq!(m.bbox(), [2.0, 3.0, 8.0, 4.0]);
    // Left half on: the left half of the box.
    let half: Vec<f32> = (0..28 * 28)
        .map(|k| if k % 28 < 14 { 1.0 } else { 0.0 })
        .collect();
    let m = ops::paste_mask(&half, 28, &[0.0, 0.0, 8.0, 8.0], 8, 8, 0.5);
    assert_eq!(m.area(), 32);
    assert!(m.bits[0] && !m.bits[7]);
    // A box beyond the image pastes only inside it.
    let m = ops::paste_mask(&probs, 28, &[-4.0, -4.0, 4.0, 4.0], 8, 8, 0.5);
    assert_eq!(m.area(), 16);
    // The count the network filters empty masks by is the mask's area.
    for (p, b) in [
        (&probs, [2.0, 3.0, 10.0, 7.0]),
        (&half, [0.5, 1.5, 9.0, 11.0]),
    ] {
        let (m, n) = ops::paste_mask_counted(p, 28, &b, 16, 12, 0.5);
        assert_eq!(n, m.area());
    }
    let (m, n) =
        ops::paste_mask_counted(&vec![0.2; 28 * 28], 28, &[1.0, 1.0, 9.0, 9.0], 16, 12, 0.5);
    assert_eq!((n, m.area()), (0, 0));
}

// Regression: the shipped polarized network held subnormal weights (52k of the 442k in its
// last attention convolution), which made inference at 1024 x 1024 about 0.25 s slower. They
// are read as zero, and training flushes them after every step.
#[test]
fn subnormal_weights_are_flushed_on_load_and_in_training() {
    one_thread();
    tch::manual_seed(6);
    let dir = scratch("subnormal");
    let mut net = MaskRcnn::new(tiny(Arch::Intensity)).unwrap();
    let (name, w) = net
        .var_store()
        .variables()
        .into_iter()
        .max_by_key(|(k, _)| k.clone())
        .unwrap();
    let tiny_value = 1e-40f32;
    assert!(tiny_value.is_subnormal());
    tch::no_grad(|| {
        let _ = w.narrow(0, 0, 1).fill_(tiny_value as f64);
    });
    let planted = w.narrow(0, 0, 1).numel();
    let p = dir.join("w.safetensors");
    weights::save(&net, &p, None).unwrap();
    let (back, _) = weights::load(&p).unwrap();
    let b = &back.var_store().variables()[&name];
    assert_eq!(
        b.narrow(0, 0, 1).abs().max().double_value(&[]),
        0.0,
        "{name}"
    );
    assert!(
        b.narrow(0, 1, b.size()[0] - 1)
            .equal(&w.narrow(0, 1, w.size()[0] - 1))
    );
    assert_eq!(net.flush_subnormal(), planted);
    assert_eq!(net.flush_subnormal(), 0);
    assert!(net.var_store().variables()[&name].equal(b));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn f16_weights_halve_the_file_and_round_to_11_bits() {
    one_thread();
    tch::manual_seed(7);
    let dir = scratch("f16");
    let net = MaskRcnn::new(tiny(Arch::Polarized)).unwrap();
    let (p32, p16) = (dir.join("w32.safetensors"), dir.join("w16.safetensors"));
    weights::save(&net, &p32, None).unwrap();
    weights::save_as(
        &net,
        &p16,
        Some(&serde_json::json!({"step": 1})),
        weights::Precision::F16,
    )
    .unwrap();
    let (n32, n16) = (
        std::fs::metadata(&p32).unwrap().len(),
        std::fs::metadata(&p16).unwrap().len(),
    );
    // The tensors take half the bytes; the headers differ only in offsets' digits.
    let params = net.parameter_count() as u64;
    assert!(
        (n32 - n16).abs_diff(2 * params) < 1024,
        "{n32} {n16} {params}"
    );
    let (back, state, precision) = weights::load_with_precision(&p16).unwrap();
    assert_eq!(precision, weights::Precision::F16);
    assert_eq!(
        weights::load_with_precision(&p32).unwrap().2,
        weights::Precision::F32
    );
    assert_eq!(state.unwrap()["step"], 1);
    let b = back.var_store().variables();
    for (k, t) in net.var_store().variables() {
        let (x, y) = (ops::to_vec(&t).unwrap(), ops::to_vec(&b[&k]).unwrap());
        for (x, y) in x.iter().zip(&y) {
            // Half precision: 11 significant bits, subnormal below 6.1e-5.
            assert!((x - y).abs() <= x.abs() / 2048.0 + 3e-8, "{k}: {x} -> {y}");
        }
    }
    // Weights beyond F16's range are refused, not written as infinity.
    let big = MaskRcnn::new(tiny(Arch::Intensity)).unwrap();
    tch::no_grad(|| {
        let (_, mut w) = big.var_store().variables().into_iter().next().unwrap();
        let _ = w.fill_(1e5);
    });
    let e = weights::save_as(
        &big,
        dir.join("big.safetensors"),
        None,
        weights::Precision::F16,
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("F16") && e.contains("F32"), "{e}");
    assert!(!dir.join("big.safetensors").exists());
    // A dtype binpick does not read is named.
    let bytes = std::fs::read(&p16).unwrap();
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let header = String::from_utf8(bytes[8..8 + n].to_vec())
        .unwrap()
        .replacen("\"F16\"", "\"BF16\"", 1);
    let mut bad = (header.len() as u64).to_le_bytes().to_vec();
    bad.extend_from_slice(header.as_bytes());
    bad.extend_from_slice(&bytes[8 + n..]);
    std::fs::write(dir.join("bf16.safetensors"), &bad).unwrap();
    let e = weights::load(dir.join("bf16.safetensors"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("BF16") && e.contains("F32 or F16"), "{e}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn weights_round_trip_and_refuse_other_files() {
    one_thread();
    tch::manual_seed(5);
    let dir = scratch("net");
    let net = MaskRcnn::new(tiny(Arch::Polarized)).unwrap();
    let p = dir.join("w.safetensors");
    weights::save(&net, &p, Some(&serde_json::json!({"step": 3}))).unwrap();
    let (back, state) = weights::load(&p).unwrap();
    assert_eq!(back.config(), net.config());
    assert_eq!(state.unwrap()["step"], 3);
    let a = net.var_store().variables();
    let b = back.var_store().variables();
    assert_eq!(a.len(), b.len());
    for (k, t) in &a {
        assert!(t.equal(&b[k]), "{k} differs after the round trip");
    }
    // Another architecture is refused by name.
    let e = weights::load_expecting(&p, Arch::Intensity)
        .unwrap_err()
        .to_string();
    assert!(e.contains("polarized") && e.contains("intensity"), "{e}");
    // Truncated.
    let bytes = std::fs::read(&p).unwrap();
    for cut in [0, 5, 100, bytes.len() / 2, bytes.len() - 1] {
        std::fs::write(dir.join("cut.safetensors"), &bytes[..cut]).unwrap();
        assert!(
            weights::load(dir.join("cut.safetensors")).is_err(),
            "cut at {cut} loaded"
        );
    }
    // A safetensors file without binpick's metadata.
    let header = br#"{"x":{"dtype":"F32","shape":[1],"data_offsets":[0,4]}}"#;
    let mut foreign = (header.len() as u64).to_le_bytes().to_vec();
    foreign.extend_from_slice(header);
    foreign.extend_from_slice(&1f32.to_le_bytes());
    std::fs::write(dir.join("foreign.safetensors"), &foreign).unwrap();
    let e = weights::load(dir.join("foreign.safetensors"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("metadata"), "{e}");
    // The metadata of one architecture over the tensors of another.
    let intensity = MaskRcnn::new(tiny(Arch::Intensity)).unwrap();
    let q = dir.join("i.safetensors");
    weights::save(&intensity, &q, None).unwrap();
    let ib = std::fs::read(&q).unwrap();
    let pb = std::fs::read(&p).unwrap();
    let hl = |b: &[u8]| u64::from_le_bytes(b[..8].try_into().unwrap()) as usize;
    let ih: serde_json::Value = serde_json::from_slice(&ib[8..8 + hl(&ib)]).unwrap();
    let mut ph: serde_json::Value = serde_json::from_slice(&pb[8..8 + hl(&pb)]).unwrap();
    ph["__metadata__"] = ih["__metadata__"].clone();
    let h = ph.to_string().into_bytes();
    let mut mixed = (h.len() as u64).to_le_bytes().to_vec();
    mixed.extend_from_slice(&h);
    mixed.extend_from_slice(&pb[8 + hl(&pb)..]);
    std::fs::write(dir.join("mixed.safetensors"), &mixed).unwrap();
    let e = weights::load(dir.join("mixed.safetensors"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("does not fit"), "{e}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn bad_images_get_clear_errors() {
    one_thread();
    let img = Image::filled(64, 48, 1.0);
    // Too small, NaNs, data of the wrong length.
    assert!(
        make_input(Arch::Intensity, &Image::filled(16, 48, 1.0), None)
            .unwrap_err()
            .to_string()
            .contains("16 x 48")
    );
    let mut nan = img.clone();
    nan.data[5] = f32::NAN;
    assert!(
        make_input(Arch::Intensity, &nan, None)
            .unwrap_err()
            .to_string()
            .contains("NaN")
    );
    let short = Image {
        width: 64,
        height: 48,
        data: vec![0.0; 10],
    };
    assert!(make_input(Arch::Intensity, &short, None).is_err());
    // The polarized networks need the channels, of the same size.
    let e = make_input(Arch::Polarized, &img, None)
        .unwrap_err()
        .to_string();
    assert!(e.contains("polarization"), "{e}");
    let ch = binpick_image::polar::Channels {
        i0: Image::filled(32, 32, 1.0),
        i45: Image::filled(32, 32, 1.0),
        i90: Image::filled(32, 32, 1.0),
        i135: Image::filled(32, 32, 1.0),
    };
    let p = products(&ch).unwrap();
    let e = make_input(Arch::Concat, &img, Some(&p))
        .unwrap_err()
        .to_string();
    assert!(e.contains("32 x 32"), "{e}");
    // Padding to a multiple of 32; the channel count follows the architecture.
    let i = make_input(Arch::Intensity, &img, None).unwrap();
    assert_eq!(i.backbones.len(), 1);
    assert_eq!(i.backbones[0].size(), vec![1, 1, 64, 64]);
    // Absurd configurations are refused.
    let mut c = tiny(Arch::Intensity);
    c.widths = vec![8, 12, 16, 16];
    assert!(MaskRcnn::new(c).is_err());
}

#[test]
fn the_rgb_network_takes_three_standardized_colour_planes_and_refuses_a_grey_frame() {
    use binpick_image::image::Rgb;
    use binpick_seg2d::net::make_input_with;
    one_thread();
    let img = Image::filled(64, 48, 1.0);
    let e = make_input(Arch::Rgb, &img, None).unwrap_err().to_string();
    assert!(e.contains("colour image"), "{e}");
    let plane = |f: &dyn Fn(usize) -> f32| Image {
        width: 64,
        height: 48,
        data: (0..64 * 48).map(f).collect(),
    };
    let rgb = Rgb {
        r: plane(&|i| (i % 64) as f32),
        g: plane(&|i| 2.0 * (i / 64) as f32 + 5.0),
        b: plane(&|i| ((i * 7) % 13) as f32),
    };
    let x = make_input_with(Arch::Rgb, &img, None, Some(&rgb)).unwrap();
    assert_eq!(x.backbones.len(), 1);
    assert_eq!(x.backbones[0].size(), vec![1, 3, 64, 64]);
    // Each plane standardized on its own: mean 0 and deviation 1 over the image (not the pad).
    let t = x.backbones[0]
        .narrow(2, 0, 48)
        .narrow(3, 0, 64)
        .contiguous();
    for c in 0..3 {
        let v = ops::to_vec(&t.select(1, c).flatten(0, -1)).unwrap();
        let n = v.len() as f32;
        let mean = v.iter().sum::<f32>() / n;
        let sd = (v.iter().map(|x| (x - mean).powi(2)).sum::<f32>() / n).sqrt();
        assert!(
            mean.abs() < 1e-4 && (sd - 1.0).abs() < 1e-3,
            "plane {c}: {mean} {sd}"
        );
    }
    let small = Rgb {
        r: Image::filled(32, 32, 1.0),
        g: Image::filled(32, 32, 1.0),
        b: Image::filled(32, 32, 1.0),
    };
    let e = make_input_with(Arch::Rgb, &img, None, Some(&small))
        .unwrap_err()
        .to_string();
    assert!(e.contains("32 x 32"), "{e}");
    assert_eq!(Arch::parse("rgb").unwrap(), Arch::Rgb);
    assert!(!Arch::Rgb.needs_polar() && Arch::Rgb.needs_rgb());
}

#[test]
fn photometric_changes_are_seeded_clamped_and_mix_the_channels() {
    use binpick_image::image::Rgb;
    use binpick_seg2d::net::train::Photometric;
    let plane = |v: f32| Image::filled(8, 8, v);
    let rgb = Rgb {
        r: plane(200.0),
        g: plane(50.0),
        b: plane(0.0),
    };
    let a = Photometric::random(&mut Rng(5));
    assert_eq!(a, Photometric::random(&mut Rng(5)));
    assert!((0.6..=1.6).contains(&a.gamma), "{a:?}");
    let out = a.apply(&rgb);
    assert_eq!(out, a.apply(&rgb));
    assert!(
        out.planes()
            .iter()
            .all(|p| p.data.iter().all(|v| (0.0..=255.0).contains(v)))
    );
    // No noise, identity mixing, gamma 1: unchanged. Pure mixing moves red into blue.
    let id = Photometric {
        gamma: 1.0,
        mix: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
        noise: 0.0,
        seed: 1,
    };
    assert_eq!(id.apply(&rgb), rgb);
    let mixed = Photometric {
        mix: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.1, 0.0, 1.0]],
        ..id
    }
    .apply(&rgb);
    assert!((mixed.b.data[0] - 20.0).abs() < 1e-4);
}

#[test]
fn detections_are_well_formed_on_a_random_network() {
    one_thread();
    tch::manual_seed(1);
    let net = MaskRcnn::new(tiny(Arch::Intensity)).unwrap();
    let mut img = Image::filled(96, 64, 0.0);
    for (k, v) in img.data.iter_mut().enumerate() {
        *v = ((k * 7919) % 255) as f32;
    }
    let (dets, att) = net.detect(&net.input(&img, None).unwrap()).unwrap();
    assert!(att.is_empty());
    assert!(dets.len() <= net.config().max_detections);
    for d in &dets {
        assert!(d.bbox[0] >= 0.0 && d.bbox[2] <= 96.0 && d.bbox[1] >= 0.0 && d.bbox[3] <= 64.0);
        assert!((0.0..=1.0).contains(&d.score));
        assert_eq!((d.mask.width, d.mask.height), (96, 64));
    }
    // The same input twice gives the same output.
    let again = net.detect(&net.input(&img, None).unwrap()).unwrap().0;
    assert_eq!(dets.len(), again.len());
    for (a, b) in dets.iter().zip(&again) {
        assert_eq!(a.bbox, b.bbox);
        assert_eq!(a.mask, b.mask);
    }
}

#[test]
fn attention_weights_sum_to_one() {
    one_thread();
    tch::manual_seed(2);
    let net = MaskRcnn::new(tiny(Arch::Polarized)).unwrap();
    let set = train::load_dataset(&fixture("synth/transparent"), Arch::Polarized, Some(1)).unwrap();
    let s = &set.samples[0];
    let p = products(s.polar.as_ref().unwrap()).unwrap();
    let (_, att) = net
        .detect(&net.input(&s.intensity, Some(&p)).unwrap())
        .unwrap();
    assert_eq!(att.len(), 4);
    for (l, a) in att.iter().enumerate() {
        assert_eq!(a.size()[0], 3);
        let sum = ops::to_vec(&a.sum_dim_intlist([0i64].as_slice(), false, Kind::Float)).unwrap();
        assert!(sum.iter().all(|v| (v - 1.0).abs() < 1e-4), "level {l}");
    }
}

/// The mean loss over the set's images, each with four fixed sampling seeds, without
/// gradients: the same measurement before and after training.
fn set_loss(net: &MaskRcnn, set: &train::TrainSet) -> f32 {
    let arch = net.config().arch;
    let mut v = Vec::new();
    tch::no_grad(|| {
        for s in &set.samples {
            let (input, target) = train::prepare(arch, s, &[]).unwrap();
            for k in 0..4 {
                let l = net.losses(&input, &target, &mut Rng(100 + k)).unwrap();
                v.push(l.total().double_value(&[]) as f32);
            }
        }
    });
    v.iter().sum::<f32>() / v.len() as f32
}

// Regression (CI, stop 12): this test compared the mean *training-log* loss of the first and
// last five of 40 steps against 0.7x. On another CPU's kernels the ratio came out 0.71: over
// eight seeds it spans 0.47-0.75 here, so the bound sat inside the spread. It now measures the
// set's loss the same way before and after 80 steps; over eight seeds and two CPU kernel sets
// (`ATEN_CPU_CAPABILITY=avx2 ONEDNN_MAX_CPU_ISA=AVX2`) the ratio spans 0.15-0.39.
#[test]
fn training_smoke_loss_falls_on_a_tiny_set() {
    one_thread();
    for arch in [Arch::Intensity, Arch::Polarized] {
        tch::manual_seed(3);
        let set = train::load_dataset(&fixture("synth/transparent"), arch, Some(1)).unwrap();
        let mut cfg = tiny(arch);
        cfg.categories = set.categories.clone();
        let mut net = MaskRcnn::new(cfg).unwrap();
        let before = set_loss(&net, &set);
        let tc = train::TrainConfig {
            steps: 80,
            lr: 3e-3,
            warmup: 5,
            augment: false,
            ..Default::default()
        };
        let mut saved = 0;
        let logs = train::train(
            &mut net,
            &set,
            &tc,
            0,
            |_| {},
            |_, s| {
                saved = s;
                Ok(())
            },
            0,
        )
        .unwrap();
        assert_eq!((saved, logs.len()), (80, 80));
        assert!(logs.iter().all(|l| l.total.is_finite()));
        let after = set_loss(&net, &set);
        assert!(
            after < 0.6 * before,
            "{}: the set's loss went {before} -> {after}",
            arch.name()
        );
    }
}

#[test]
fn training_refuses_mismatched_targets_and_settings() {
    one_thread();
    let net = MaskRcnn::new(tiny(Arch::Intensity)).unwrap();
    let input = net.input(&Image::filled(64, 64, 1.0), None).unwrap();
    let t = Target {
        boxes: vec![[1.0, 1.0, 9.0, 9.0]],
        categories: vec![3],
        masks: Tensor::zeros([1, 1, 64, 64], (Kind::Float, tch::Device::Cpu)),
        ignore: vec![],
    };
    assert!(
        net.losses(&input, &t, &mut Rng(1))
            .unwrap_err()
            .to_string()
            .contains("category")
    );
    let t = Target {
        boxes: vec![[1.0, 1.0, 9.0, 9.0]],
        categories: vec![0, 0],
        masks: Tensor::zeros([1, 1, 64, 64], (Kind::Float, tch::Device::Cpu)),
        ignore: vec![],
    };
    assert!(net.losses(&input, &t, &mut Rng(1)).is_err());
    // Masks of another size, and a degenerate box.
    let t = Target {
        boxes: vec![[1.0, 1.0, 9.0, 9.0]],
        categories: vec![0],
        masks: Tensor::zeros([1, 1, 32, 64], (Kind::Float, tch::Device::Cpu)),
        ignore: vec![],
    };
    assert!(
        net.losses(&input, &t, &mut Rng(1))
            .unwrap_err()
            .to_string()
            .contains("masks")
    );
    let t = Target {
        boxes: vec![[5.0, 1.0, 5.0, 9.0]],
        categories: vec![0],
        masks: Tensor::zeros([1, 1, 64, 64], (Kind::Float, tch::Device::Cpu)),
        ignore: vec![],
    };
    assert!(
        net.losses(&input, &t, &mut Rng(1))
            .unwrap_err()
            .to_string()
            .contains("box")
    );
    // An empty training set.
    let empty = train::TrainSet {
        samples: vec![],
        categories: vec![Category {
            id: 1,
            name: "part".into(),
        }],
    };
    let mut n0 = MaskRcnn::new(tiny(Arch::Intensity)).unwrap();
    let e = train::train(
        &mut n0,
        &empty,
        &train::TrainConfig::default(),
        0,
        |_| {},
        |_, _| Ok(()),
        0,
    );
    assert!(e.unwrap_err().to_string().contains("no images"));
    // A data set of other categories.
    let set = train::load_dataset(&fixture("synth/transparent"), Arch::Intensity, Some(1)).unwrap();
    let mut n = MaskRcnn::new(tiny(Arch::Intensity)).unwrap();
    let e = train::train(
        &mut n,
        &set,
        &train::TrainConfig {
            steps: 1,
            ..Default::default()
        },
        0,
        |_| {},
        |_, _| Ok(()),
        0,
    );
    assert!(e.unwrap_err().to_string().contains("categories"));
    // Intensity-only data for a polarized network.
    let tmp = std::env::temp_dir().join(format!("binpick-nopolar-{}", std::process::id()));
    let src = fixture("synth/fandisk");
    std::fs::create_dir_all(tmp.join("frames/000000")).unwrap();
    std::fs::copy(src.join("coco.json"), tmp.join("coco.json")).unwrap();
    std::fs::copy(
        src.join("frames/000000/intensity.png"),
        tmp.join("frames/000000/intensity.png"),
    )
    .unwrap();
    let e = train::load_dataset(&tmp, Arch::Polarized, None)
        .unwrap_err()
        .to_string();
    assert!(e.contains("i0.png"), "{e}");
    std::fs::remove_dir_all(&tmp).ok();
    let _ = Mask::empty(1, 1);
}

#[test]
fn a_crop_cuts_every_plane_and_mask_alike_and_stays_inside_the_image() {
    use binpick_image::image::Rgb;
    let plane = |k: f32| Image {
        width: 64,
        height: 48,
        data: (0..64 * 48).map(|i| i as f32 + k).collect(),
    };
    let mut bits = vec![false; 64 * 48];
    for y in 30..40 {
        for x in 50..60 {
            bits[y * 64 + x] = true;
        }
    }
    let s = train::Sample {
        intensity: plane(0.0),
        polar: None,
        rgb: Some(Rgb {
            r: plane(1.0),
            g: plane(2.0),
            b: plane(3.0),
        }),
        masks: vec![Mask {
            width: 64,
            height: 48,
            bits,
        }],
        categories: vec![0],
        ignore: vec![],
    };
    for seed in 0..20 {
        let win = train::crop_window(&s, 32, 32, &mut Rng(seed));
        let [x0, y0, w, h] = win;
        assert!(
            x0 + w <= 64 && y0 + h <= 48 && (w, h) == (32, 32),
            "{win:?}"
        );
        let c = train::crop_sample(&s, win);
        // The window holds the one object (its centre within a quarter side of the middle).
        assert!(c.masks[0].area() > 0, "{win:?}");
        assert_eq!(c.masks[0].area() as usize, {
            let xs = (50..60).filter(|x| (x0..x0 + w).contains(x)).count();
            let ys = (30..40).filter(|y| (y0..y0 + h).contains(y)).count();
            xs * ys
        });
        let rgb = c.rgb.as_ref().unwrap();
        for (dy, row) in c.intensity.data.chunks(w).enumerate() {
            for (dx, &v) in row.iter().enumerate() {
                let want = ((y0 + dy) * 64 + x0 + dx) as f32;
                assert_eq!(v, want);
                assert_eq!(rgb.b.data[dy * w + dx], want + 3.0);
            }
        }
    }
    // Larger than the image: the whole image.
    assert_eq!(
        train::crop_window(&s, 100, 100, &mut Rng(1)),
        [0, 0, 64, 48]
    );
}

/// A 64 x 48 mask of the rectangle `[x0, x1) x [y0, y1)`.
fn rect_mask(x: std::ops::Range<usize>, y: std::ops::Range<usize>) -> Mask {
    let mut bits = vec![false; 64 * 48];
    for yy in y {
        for xx in x.clone() {
            bits[yy * 64 + xx] = true;
        }
    }
    Mask {
        width: 64,
        height: 48,
        bits,
    }
}

#[test]
fn a_crop_holds_its_chosen_object_whole_and_ignores_the_instances_it_cuts_by_more_than_a_quarter() {
    // Regression: windows cut large parts and trained their fragments as whole parts (the
    // LM-O can and driller were then boxed by their lower halves on photos).
    let small = rect_mask(10..20, 10..20);
    let bar = rect_mask(30..60, 20..30);
    let s = train::Sample {
        intensity: Image::filled(64, 48, 0.5),
        polar: None,
        rgb: None,
        masks: vec![small.clone(), bar.clone()],
        categories: vec![0, 1],
        ignore: vec![],
    };
    let (mut kept_bar, mut cut_bar) = (0, 0);
    for seed in 0..40 {
        let win = train::crop_window(&s, 32, 32, &mut Rng(seed));
        let c = train::crop_sample(&s, win);
        assert_eq!(c.masks.len(), c.categories.len());
        assert!(c.masks.len() + c.ignore.len() <= 2, "{win:?}");
        assert!(c.ignore.iter().all(|m| m.area() > 0));
        // Each window holds one of the two whole (both fit in 32 x 32).
        assert!(
            c.masks
                .iter()
                .zip(&c.categories)
                .any(|(m, &k)| m.area() == [small.area(), bar.area()][k]),
            "{win:?}: neither object is whole"
        );
        for (m, &k) in c.masks.iter().zip(&c.categories) {
            let full = [small.area(), bar.area()][k] as f64;
            assert!(m.area() as f64 >= train::CROP_KEEP * full, "{win:?}");
        }
        for m in &c.ignore {
            assert!((m.area() as f64) < train::CROP_KEEP * bar.area() as f64);
        }
        match c.categories.contains(&1) {
            true => kept_bar += 1,
            false => cut_bar += 1,
        }
    }
    // Windows about the small part cut the bar (it starts 10 pixels past their reach).
    assert!(kept_bar > 0 && cut_bar > 0, "{kept_bar} {cut_bar}");
    // What is ignored reaches the target as a region, not as an object.
    let win = (0..40)
        .map(|seed| train::crop_window(&s, 32, 32, &mut Rng(seed)))
        .find(|&w| !train::crop_sample(&s, w).ignore.is_empty())
        .unwrap();
    let c = train::crop_sample(&s, win);
    let (_, target) = train::prepare(Arch::Intensity, &c, &[]).unwrap();
    assert_eq!(target.boxes.len(), c.masks.len());
    assert_eq!(target.ignore.len(), 1);
}

#[test]
fn an_image_ignored_whole_gives_zero_losses_that_still_backpropagate() {
    one_thread();
    let net = MaskRcnn::new(tiny(Arch::Intensity)).unwrap();
    let input = net.input(&Image::filled(64, 64, 1.0), None).unwrap();
    let empty = |ignore: Vec<Bbox>| Target {
        boxes: vec![],
        categories: vec![],
        masks: Tensor::zeros([0, 1, 64, 64], (Kind::Float, tch::Device::Cpu)),
        ignore,
    };
    // No objects: every sampled anchor and RoI is a negative, and the losses say so.
    let l = net.losses(&input, &empty(vec![]), &mut Rng(1)).unwrap();
    assert!(l.rpn_obj.double_value(&[]) > 0.0 && l.cls.double_value(&[]) > 0.0);
    // The whole image ignored: nothing is sampled, so nothing is learnt, and no NaN.
    let l = net
        .losses(
            &input,
            &empty(vec![[-64.0, -64.0, 128.0, 128.0]]),
            &mut Rng(1),
        )
        .unwrap();
    let total = l.total();
    assert_eq!(total.double_value(&[]), 0.0);
    assert!(total.requires_grad());
    total.backward();
}
