//! One file per command (or family of commands), each an `Args` struct with a `run()`. A new
//! command gets a file here and a variant in `main.rs`'s `Cmd`, in its stage's place.

pub mod dataset;
pub mod eval;
pub mod eval_seg;
pub mod features;
pub mod filter;
pub mod grasp;
pub mod info;
pub mod net;
pub mod normals;
pub mod pick;
pub mod polar;
pub mod preprocess;
pub mod register;
pub mod sample_mesh;
pub mod segment;
pub mod serve;
pub mod synth;
pub mod train;
pub mod weights;
