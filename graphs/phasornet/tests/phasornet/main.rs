//! The network crate from outside: its counts, its hostile inputs and its weights, as one test binary.

mod counts;
mod inputs_fuzz;
mod weights;
