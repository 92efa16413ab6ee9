//! Stereo evaluation as the benchmarks do it: their metrics ([`metrics`]), their disparity files
//! ([`formats`]), their folder layouts ([`datasets`]), and synthetic pairs with exact ground
//! truth ([`synth`]).

pub mod confidence;
pub mod datasets;
pub mod fill;
pub mod formats;
pub mod metrics;
pub mod synth;

pub use formats::{read_disparity, write_disparity, Disparity, FormatError};
pub use metrics::{evaluate, Metrics};
