//! The cross-runtime Rust tests, one binary with a module per subject: a test binary links tract,
//! onnxruntime and the kernels, so one link serves them all.

mod attention;
mod blocks;
mod builder;
mod custom_ops;
mod phasornet;
mod runtimes;
