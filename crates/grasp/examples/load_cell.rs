//! Loads a cell and prints its expanded grasps: `cargo run -p binpick-grasp --example load_cell -- CELL.toml`.
fn main() {
    let path = std::env::args()
        .nth(1)
        .unwrap_or_else(|| "fixtures/cells/example.toml".into());
    match binpick_grasp::Cell::load(&path) {
        Ok(c) => {
            for (m, g) in &c.grasps {
                for g in g {
                    println!(
                        "{m}: {} at {:?}",
                        g.name,
                        g.tool.translation.vector.as_slice()
                    );
                }
            }
        }
        Err(e) => {
            eprintln!("{e}");
            std::process::exit(1);
        }
    }
}
