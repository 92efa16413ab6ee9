//! phasor-eval from outside: the dataset layouts, the file formats, the metrics, the parsers' properties and the synthetic scenes, as one test binary (one link).

mod datasets;
mod formats;
mod metrics;
mod parsers_fuzz;
mod synth;
