//! Readers never panic: seeded byte mutations (flips, truncations, insertions, header edits) of
//! real PCD, PLY, OBJ and STL files either parse or give a typed error. A bounded stand-in for
//! the fuzz targets issue 8 asks for; set BINPICK_TEST_SEED to replay.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;
use binpick_cloud::io::pcd::parse_pcd;
use binpick_cloud::io::{self, MeshOptions, mesh::encode_stl_binary};
use common::*;

fn mutate(rng: &mut Rng, src: &[u8]) -> Vec<u8> {
    let mut b = src.to_vec();
    match rng.next_u64() % 5 {
        0 => b.truncate((rng.next_u64() as usize) % (b.len() + 1)),
        1 => {
            for _ in 0..1 + rng.next_u64() % 8 {
                let i = (rng.next_u64() as usize) % b.len().max(1);
                if let Some(x) = b.get_mut(i) {
                    *x ^= 1 << (rng.next_u64() % 8);
                }
            }
        }
        2 => {
            let i = (rng.next_u64() as usize) % (b.len() + 1);
            let junk: Vec<u8> = (0..1 + rng.next_u64() % 16)
                .map(|_| rng.next_u64() as u8)
                .collect();
            b.splice(i..i, junk);
        }
        3 => {
            // Edit a digit in the first 400 bytes (header counts, sizes, indices).
            let n = b.len().min(400);
            let digits: Vec<usize> = (0..n).filter(|&i| b[i].is_ascii_digit()).collect();
            if !digits.is_empty() {
                let i = digits[(rng.next_u64() as usize) % digits.len()];
                b[i] = b"0123456789"[(rng.next_u64() % 10) as usize];
            }
        }
        _ => {
            let i = (rng.next_u64() as usize) % b.len().max(1);
            b.truncate(i);
            b.extend_from_slice(&src[..src.len().min(64)]);
        }
    }
    b
}

fn no_panic(what: &str, bytes: &[u8], f: impl Fn(&[u8]) + std::panic::RefUnwindSafe) {
    if let Err(e) = std::panic::catch_unwind(|| f(bytes)) {
        let msg = e
            .downcast_ref::<String>()
            .cloned()
            .or_else(|| e.downcast_ref::<&str>().map(|s| s.to_string()));
        let dump = std::env::temp_dir().join(format!("binpick-panic-{what}"));
        std::fs::write(&dump, bytes).ok();
        panic!(
            "{what}: reader panicked ({msg:?}); input saved to {}",
            dump.display()
        );
    }
}

#[test]
fn readers_never_panic_on_mutated_files() {
    let s = seed();
    let mut rng = Rng(s | 1);
    let dir = std::env::temp_dir().join(format!("binpick-mut-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let cube = unit_cube();
    let obj = b"v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 2 4\nf 2 3 4\nvn 0 0 1\n".to_vec();
    let ascii_ply =
        io::ply::encode_ply(&load("pcl/bun4.pcd"), io::PlyEncoding::Ascii, None).unwrap();
    let sources: Vec<(&str, Vec<u8>)> = vec![
        ("pcd", std::fs::read(fixture("pcl/bun0.pcd")).unwrap()),
        ("pcd", std::fs::read(fixture("pcl/milk.pcd")).unwrap()),
        ("ply", std::fs::read(fixture("pcl/cube.ply")).unwrap()),
        ("ply", ascii_ply),
        ("obj", obj),
        ("stl", encode_stl_binary(&cube)),
    ];
    for round in 0..150 {
        for (ext, src) in &sources {
            let b = mutate(&mut rng, src);
            let what = format!("seed{s}-round{round}.{ext}");
            match *ext {
                "pcd" => no_panic(&what, &b, |b| {
                    let _ = parse_pcd(b, "m.pcd".as_ref());
                }),
                _ => {
                    let p = dir.join(format!("m.{ext}"));
                    std::fs::write(&p, &b).unwrap();
                    no_panic(&what, &b, |_| {
                        let _ = io::read_mesh(&p, &MeshOptions::default());
                        if *ext == "ply" {
                            let _ = io::read_cloud(&p);
                        }
                    });
                }
            }
        }
    }
    std::fs::remove_dir_all(dir).ok();
}
