//! COCO RLE, areas, boxes and mask IoU against pycocotools on masks made by
//! fixtures/coco/make_rle_oracle.py (a disc, a box, noise, empty, border-touching, full).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use binpick_image::mask::{Mask, Rle, iou};
use proptest::prelude::*;

fn oracle() -> serde_json::Value {
    let p = format!(
        "{}/../../fixtures/coco/rle_oracle.json",
        env!("CARGO_MANIFEST_DIR")
    );
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

fn masks(o: &serde_json::Value) -> Vec<Mask> {
    let (h, w) = (
        o["height"].as_u64().unwrap() as usize,
        o["width"].as_u64().unwrap() as usize,
    );
    o["masks"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| Mask {
            width: w,
            height: h,
            bits: m
                .as_str()
                .unwrap()
                .bytes()
                .filter(|b| *b != b'\n')
                .map(|b| b == b'1')
                .collect(),
        })
        .collect()
}

#[test]
fn rle_strings_areas_and_boxes_equal_pycocotools() {
    let o = oracle();
    let ms = masks(&o);
    for (k, m) in ms.iter().enumerate() {
        let rle = m.to_rle();
        assert_eq!(
            rle.to_string_form(),
            o["counts"][k].as_str().unwrap(),
            "mask {k}"
        );
        assert_eq!(m.area(), o["area"][k].as_u64().unwrap());
        assert_eq!(rle.area(), m.area());
        let b: Vec<f64> = serde_json::from_value(o["bbox"][k].clone()).unwrap();
        assert_eq!(m.bbox().to_vec(), b, "mask {k}");
        let back =
            Rle::from_string_form(o["counts"][k].as_str().unwrap(), m.height, m.width).unwrap();
        assert_eq!(back, rle);
        assert_eq!(&back.to_mask().unwrap(), m);
    }
}

#[test]
fn iou_equals_pycocotools_with_and_without_crowd() {
    let o = oracle();
    let ms = masks(&o);
    for (key, crowd) in [("iou", false), ("iou_crowd", true)] {
        for (i, a) in ms.iter().enumerate() {
            for (j, b) in ms.iter().enumerate() {
                let want = o[key][i][j].as_f64().unwrap();
                let got = iou(a, b, crowd).unwrap();
                assert!(
                    (got - want).abs() < 1e-12,
                    "{key}[{i}][{j}]: {got} vs {want}"
                );
            }
        }
    }
}

#[test]
fn bad_rle_is_refused() {
    assert!(
        Rle::from_string_form("m;9j04", 37, 53).is_err(),
        "runs do not cover the mask"
    );
    assert!(Rle::from_string_form("\u{7f}", 2, 2).is_err());
    assert!(
        Rle::from_string_form("0h", 2, 2).is_err(),
        "ends inside a run"
    );
    assert!(
        Rle {
            height: 2,
            width: 2,
            counts: vec![1, 1]
        }
        .to_mask()
        .is_err()
    );
    assert!(iou(&Mask::empty(2, 2), &Mask::empty(3, 2), false).is_err());
}

proptest! {
    #[test]
    fn rle_round_trips(w in 1usize..20, h in 1usize..20, seed in any::<u64>(), density in 0.0..1.0f64) {
        let mut s = seed | 1;
        let bits = (0..w * h).map(|_| { s ^= s << 13; s ^= s >> 7; s ^= s << 17; ((s >> 11) as f64 / (1u64 << 53) as f64) < density }).collect();
        let m = Mask { width: w, height: h, bits };
        let r = m.to_rle();
        prop_assert_eq!(r.counts.iter().map(|&c| c as usize).sum::<usize>(), w * h);
        prop_assert_eq!(&Rle::from_string_form(&r.to_string_form(), h, w).unwrap(), &r);
        prop_assert_eq!(&r.to_mask().unwrap(), &m);
        let want = if m.area() > 0 { 1.0 } else { 0.0 };
        prop_assert!((iou(&m, &m, false).unwrap() - want).abs() < 1e-12);
    }
}
