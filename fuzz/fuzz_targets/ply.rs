//! PLY reader, as a cloud and as a mesh: a mesh that reads has only faces within its vertices.
#![no_main]
use std::path::Path;

use binpick::cloud::io::{MeshOptions, parse_cloud, parse_mesh};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let p = Path::new("fuzz.ply");
    let _ = parse_cloud(data, p);
    if let Ok(m) = parse_mesh(data, p, &MeshOptions::default()) {
        let n = m.vertices.len();
        assert!(m.faces.iter().flatten().all(|&i| (i as usize) < n));
    }
});
