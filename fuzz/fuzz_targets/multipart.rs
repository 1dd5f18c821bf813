//! The service's frame upload: the multipart body, then the frame built from its parts
//! (PNG and JPEG images, PCD clouds, depth back-projection with a small camera).
#![no_main]
use binpick::cloud::camera::CameraIntrinsics;
use binpick_serve::{multipart, upload};
use libfuzzer_sys::fuzz_target;

const CAMERA: CameraIntrinsics = CameraIntrinsics {
    fx: 10.0,
    fy: 10.0,
    cx: 4.0,
    cy: 3.0,
    width: 8,
    height: 6,
};

fuzz_target!(|data: &[u8]| {
    if let Ok(parts) = multipart::parse(data, "B") {
        if let Ok(f) = upload::frame_from_parts(&parts, Some(&CAMERA)) {
            assert_eq!(
                (f.intensity.width, f.intensity.height),
                (f.cloud.width(), f.cloud.height())
            );
        }
    }
});
