//! The file and randomness plumbing every crate shares, with no ONNX in it: bounded reads of the
//! files a user names ([`read_input`]), all-or-nothing atomic writes ([`write_atomic_all`]), and
//! the project's one seeded stream ([`XorShift`]).

pub mod atomic;
pub mod input;
pub mod seeded;

pub use atomic::{remove_stale_temporaries, write_atomic, write_atomic_all};
pub use input::{read_input, read_input_head, read_input_text};
pub use seeded::XorShift;

/// The longest image side any tool reads, writes or accepts as an argument or a calibration's
/// recorded size: far beyond any camera's, so that a forged header or a typo cannot make a reader
/// allocate without bound.
pub const MAX_SIDE: usize = 16384;
