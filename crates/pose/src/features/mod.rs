//! Local shape descriptors. One file per descriptor (`fpfh.rs`).

pub mod fpfh;

pub use fpfh::{Fpfh, FpfhParams, compute_fpfh, compute_fpfh_at, pair_features};
