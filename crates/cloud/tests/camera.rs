//! Depth images back-projected to organized clouds, and BOP's camera.json convention.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use binpick_cloud::camera::{BopCamera, CameraIntrinsics, cloud_from_depth};

fn cam() -> CameraIntrinsics {
    CameraIntrinsics {
        fx: 500.0,
        fy: 480.0,
        cx: 4.2,
        cy: 2.9,
        width: 8,
        height: 6,
    }
}

#[test]
fn depth_back_projects_onto_pixel_rays_and_zero_is_no_point() {
    let c = cam();
    let depth: Vec<u16> = (0..48)
        .map(|i| if i % 7 == 0 { 0 } else { 1000 + i })
        .collect();
    let org = cloud_from_depth(&depth, 0.001, &c).unwrap();
    assert_eq!((org.width(), org.height()), (8, 6));
    for (i, p) in org.cloud().points.iter().enumerate() {
        if depth[i] == 0 {
            assert!(p.x.is_nan() && p.y.is_nan() && p.z.is_nan());
            continue;
        }
        let z = depth[i] as f64 * 0.001;
        assert!((p.z as f64 - z).abs() < 1e-6);
        // Projects back to the centre of its own pixel.
        let (u, v) = c.project(&p.coords.cast::<f64>()).unwrap();
        assert!((u - (i % 8) as f64 - 0.5).abs() < 1e-3, "{u}");
        assert!((v - (i / 8) as f64 - 0.5).abs() < 1e-3, "{v}");
    }
}

#[test]
fn depth_with_bad_sizes_or_scales_is_an_error() {
    let c = cam();
    let e = cloud_from_depth(&[1; 47], 0.001, &c)
        .unwrap_err()
        .to_string();
    assert!(e.contains("47") && e.contains("8 x 6"), "{e}");
    for s in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        let e = cloud_from_depth(&[1; 48], s, &c).unwrap_err().to_string();
        assert!(e.contains("depth_scale"), "{e}");
    }
    let bad = CameraIntrinsics { fx: 0.0, ..c };
    assert!(cloud_from_depth(&[1; 48], 0.001, &bad).is_err());
}

#[test]
fn bop_camera_is_half_a_pixel_from_ours_and_round_trips() {
    let c = cam();
    let b = BopCamera::from_intrinsics(&c, 0.0001);
    assert!((b.cx - 3.7).abs() < 1e-12 && (b.depth_scale - 0.1).abs() < 1e-12);
    let (back, scale) = b.intrinsics(8, 6).unwrap();
    assert!((back.cx - c.cx).abs() < 1e-12 && (back.cy - c.cy).abs() < 1e-12);
    assert_eq!(
        (back.fx, back.fy, back.width, back.height),
        (c.fx, c.fy, 8, 6)
    );
    assert!((scale - 0.0001).abs() < 1e-15);
    let e = b.intrinsics(9, 6).unwrap_err().to_string();
    assert!(
        e.contains("width") && e.contains('8') && e.contains('9'),
        "{e}"
    );
}
