//! The two binaries as a user runs them, as one test binary.

mod confidence;
mod export;
mod phasor;
