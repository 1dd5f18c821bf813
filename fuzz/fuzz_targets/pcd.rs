//! PCD reader: any bytes give a cloud or an error; a cloud has width x height points.
#![no_main]
use std::path::Path;

use binpick::cloud::io::parse_cloud;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(c) = parse_cloud(data, Path::new("fuzz.pcd")) {
        assert_eq!(c.cloud.len(), c.width * c.height);
    }
});
