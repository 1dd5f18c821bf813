//! OBJ reader (tobj): a mesh that reads has only faces within its vertices.
#![no_main]
use std::path::Path;

use binpick::cloud::io::{MeshOptions, parse_mesh};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(m) = parse_mesh(data, Path::new("fuzz.obj"), &MeshOptions::default()) {
        let n = m.vertices.len();
        assert!(m.faces.iter().flatten().all(|&i| (i as usize) < n));
    }
});
