//! The one error type of `phasornet`: a configuration, a weights file, the graph, a shipped
//! checkpoint's label, or saving the weights used. Each message names the field, file or node.

use std::path::PathBuf;

use crate::mismatch::WeightsMismatch;

#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A configuration field out of range, an unknown variant or a malformed configuration text.
    #[error("{0}")]
    Config(String),
    /// A weights file that cannot be read as safetensors.
    #[error("cannot read weights {}: {message}", path.display())]
    WeightsRead { path: PathBuf, message: String },
    /// A weights file whose tensors do not fit the network: [`WeightsMismatch`]'s report.
    #[error(transparent)]
    WeightsMismatch(WeightsMismatch),
    /// The graph builder refused a node. Transparent, as in `phasor_graph::SaveError`: the
    /// builder's message is this error's message, so a report of the source chain (anyhow's
    /// `{:#}`) does not print it twice.
    #[error(transparent)]
    Graph(#[from] phasor_graph::GraphError),
    /// A checkpoint whose label cannot be read (`name` is its path without the extension for
    /// a file, its name for a shipped one).
    #[error("label {name}.json: {message}")]
    Shipped { name: String, message: String },
    /// The weights used could not be saved.
    #[error("cannot write {}: {message}", path.display())]
    Save { path: PathBuf, message: String },
}
