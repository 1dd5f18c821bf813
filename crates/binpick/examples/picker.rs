//! A robot program's loop around the library: build the pipeline once from the cell, then for
//! every frame the camera delivers, pick and send the grasp to the robot (printed here).
//!
//! ```sh
//! cargo run --release -p binpick --example picker -- fixtures/synth/fandisk/cell.toml \
//!     fixtures/synth/fandisk/frames/000000
//! ```

use binpick::cell::Cell;
use binpick::pipeline::{Frame, Pipeline};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let cell_path = args.next().ok_or("usage: picker CELL.toml FRAME_DIR...")?;
    let cell = Cell::load(&cell_path)?;
    // Reads the meshes and computes their features once, not per frame.
    let pipeline = Pipeline::from_cell(&cell)?;
    for dir in args {
        let frame = Frame::load(&dir)?;
        let pick = pipeline.pick(&frame)?;
        match &pick.picked {
            Some(chosen) => {
                let (g, id) = (&chosen.grasp, chosen.instance_id);
                // The tool pose is in the camera frame; a real cell maps it into the robot's
                // base frame with its hand-eye calibration before moving.
                let p = &g.pose;
                println!(
                    "{dir}: pick instance {id} with {} at [{:.3}, {:.3}, {:.3}] (approach [{:.2}, {:.2}, {:.2}]), cost {:.3}, {:.0} ms",
                    g.name,
                    p[0][3],
                    p[1][3],
                    p[2][3],
                    p[0][2],
                    p[1][2],
                    p[2][2],
                    g.cost,
                    pick.compute_ms
                );
            }
            None => println!(
                "{dir}: {} - e.g. shake the bin or ask for a refill",
                pick.status
            ),
        }
    }
    Ok(())
}
