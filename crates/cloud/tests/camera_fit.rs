//! The pinhole of an organized cloud, recovered from its points.
#![allow(clippy::unwrap_used)]

use binpick_cloud::camera::{CameraIntrinsics, cloud_from_depth};
use binpick_cloud::{OrganizedCloud, PointCloud};

const CAM: CameraIntrinsics = CameraIntrinsics {
    fx: 572.4,
    fy: 573.6,
    cx: 325.3,
    cy: 242.0,
    width: 640,
    height: 480,
};

/// A tilted plane with a bump, in millimetres, with holes.
fn depth() -> Vec<u16> {
    (0..640 * 480)
        .map(|i| {
            let (x, y) = ((i % 640) as f64, (i / 640) as f64);
            if (x as usize * 7 + y as usize * 13).is_multiple_of(11) {
                0
            } else {
                (700.0 + 0.2 * x + 0.1 * y + 30.0 * (x / 50.0).sin()) as u16
            }
        })
        .collect()
}

#[test]
fn the_intrinsics_of_a_back_projected_depth_image_are_recovered() {
    let cloud = cloud_from_depth(&depth(), 0.001, &CAM).unwrap();
    let fit = CameraIntrinsics::fit_organized(&cloud, 0.5).unwrap();
    assert!(
        (fit.fx - CAM.fx).abs() < 0.05 && (fit.fy - CAM.fy).abs() < 0.05,
        "{fit:?}"
    );
    assert!(
        (fit.cx - CAM.cx).abs() < 0.05 && (fit.cy - CAM.cy).abs() < 0.05,
        "{fit:?}"
    );
    assert_eq!((fit.width, fit.height), (640, 480));
}

#[test]
fn a_cloud_that_is_no_cameras_projection_has_no_intrinsics() {
    let cloud = cloud_from_depth(&depth(), 0.001, &CAM).unwrap();
    // The same points in another order: organized in shape, not in geometry.
    let mut pts = cloud.cloud().points.clone();
    pts.reverse();
    pts[..1000].rotate_left(17);
    let shuffled = OrganizedCloud::new(640, 480, PointCloud::from_points(pts)).unwrap();
    assert!(CameraIntrinsics::fit_organized(&shuffled, 0.5).is_none());
    // Too few finite points.
    let empty = cloud_from_depth(&vec![0u16; 640 * 480], 0.001, &CAM).unwrap();
    assert!(CameraIntrinsics::fit_organized(&empty, 0.5).is_none());
}
