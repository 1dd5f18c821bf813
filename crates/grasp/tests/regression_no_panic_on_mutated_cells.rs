//! The cell reader never panics: seeded mutations of the example cell and of a `binpick synth`
//! cell (deleted lines, values swapped for NaN, infinities, negatives, huge numbers, strings,
//! empty arrays, zero vectors, truncations) either load or give a typed error. A bounded
//! stand-in for a fuzz target; set BINPICK_TEST_SEED to replay.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use binpick_grasp::Cell;

struct Rng(binpick_cloud::rng::SplitMix64);
impl Rng {
    fn next(&mut self) -> u64 {
        self.0.next_u64()
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
}

const VALUES: &[&str] = &[
    "nan",
    "inf",
    "-inf",
    "-1.0",
    "0.0",
    "1e308",
    "-1e308",
    "\"x\"",
    "[]",
    "[0.0, 0.0, 0.0]",
    "[1.0]",
    "{}",
    "true",
    "0",
    "18446744073709551615",
    "[[1.0, 0.0], [0.0, 1.0]]",
];

fn mutate(rng: &mut Rng, src: &str) -> String {
    let mut lines: Vec<String> = src.lines().map(String::from).collect();
    for _ in 0..1 + rng.below(3) {
        let i = rng.below(lines.len());
        match rng.below(4) {
            0 => {
                lines.remove(i);
            }
            1 => {
                // Replace the value of a `key = value` line.
                if let Some(eq) = lines[i].find('=') {
                    let v = VALUES[rng.below(VALUES.len())];
                    lines[i] = format!("{} {v}", &lines[i][..=eq]);
                }
            }
            2 => {
                let j = rng.below(lines.len());
                lines.swap(i, j);
            }
            _ => {
                let cut = rng.below(lines[i].len() + 1);
                lines[i].truncate(cut);
            }
        }
        if lines.is_empty() {
            break;
        }
    }
    lines.join("\n")
}

#[test]
fn cell_reader_never_panics_on_mutated_cells() {
    let seed = std::env::var("BINPICK_TEST_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(7u64);
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fixtures");
    let mut rng = Rng(binpick_cloud::rng::SplitMix64(seed));
    let (mut ok, mut err) = (0, 0);
    for f in ["cells/example.toml", "synth/fandisk/cell.toml"] {
        let src = std::fs::read_to_string(root.join(f)).unwrap();
        assert!(Cell::from_toml(&src, f).is_ok(), "{f} itself loads");
        for k in 0..400 {
            let text = mutate(&mut rng, &src);
            let r = std::panic::catch_unwind(|| Cell::from_toml(&text, f).map(|_| ()));
            match r {
                Ok(Ok(())) => ok += 1,
                Ok(Err(e)) => {
                    assert!(!e.to_string().is_empty());
                    err += 1
                }
                Err(_) => panic!("{f}: mutation {k} (seed {seed}) panicked:\n{text}"),
            }
        }
    }
    assert!(
        err > 100,
        "most mutations should be refused ({ok} loaded, {err} refused)"
    );
}
