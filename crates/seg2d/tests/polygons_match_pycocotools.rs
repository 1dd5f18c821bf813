//! COCO polygons rasterized as pycocotools does (`frPyObjects`, then merged per annotation), on
//! 60 random cases: convex, concave, self-crossing, partly outside the image, multi-part. The
//! oracle and its recipe are in fixtures/coco/.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use binpick_image::mask::{Mask, Rle, polygon_mask};

#[test]
fn polygon_masks_equal_pycocotools() {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../fixtures/coco/polygon_oracle.json"
    );
    let cases: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    let cases = cases.as_array().unwrap();
    assert_eq!(cases.len(), 60);
    for (k, c) in cases.iter().enumerate() {
        let (h, w) = (
            c["h"].as_u64().unwrap() as usize,
            c["w"].as_u64().unwrap() as usize,
        );
        let mut got = Mask::empty(w, h);
        for p in c["polygons"].as_array().unwrap() {
            let xy: Vec<f64> = p
                .as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_f64().unwrap())
                .collect();
            let m = polygon_mask(&xy, h, w).unwrap();
            for (a, b) in got.bits.iter_mut().zip(&m.bits) {
                *a |= *b;
            }
        }
        let want = Rle::from_string_form(c["counts"].as_str().unwrap(), h, w)
            .unwrap()
            .to_mask()
            .unwrap();
        assert_eq!(got.area(), c["area"].as_u64().unwrap(), "case {k}: area");
        assert!(got == want, "case {k}: masks differ");
    }
    assert!(polygon_mask(&[0.0, 0.0, 1.0], 4, 4).is_err());
    assert!(polygon_mask(&[0.0, 0.0, 1.0, f64::NAN, 2.0, 2.0], 4, 4).is_err());
}

/// COCOeval on ground truth given as polygons (predictions as RLE) equals pycocotools'.
#[test]
fn evaluation_with_polygon_ground_truth_equals_pycocotools() {
    use binpick_seg2d::coco::{CocoDataset, load_results};
    use binpick_seg2d::metrics::{IouType, Params, evaluate};
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../../fixtures/coco/");
    let gt = CocoDataset::load(format!("{dir}polygon_gt.json")).unwrap();
    let res = load_results(format!("{dir}polygon_pred.json")).unwrap();
    let want: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(format!("{dir}polygon_eval_oracle.json")).unwrap(),
    )
    .unwrap();
    let got = evaluate(&gt, &res, IouType::Segm, &Params::default())
        .unwrap()
        .stats();
    for (k, (g, w)) in got.iter().zip(want["segm"].as_array().unwrap()).enumerate() {
        assert!(
            (g - w.as_f64().unwrap()).abs() < 1e-12,
            "stat {k}: {g} vs {w}"
        );
    }
}
