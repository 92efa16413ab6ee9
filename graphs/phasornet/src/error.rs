//! The one error type of `phasornet`: a configuration, a weights file, the graph, a shipped
//! checkpoint's label, or saving the weights used. Each message names the field, file or node.

use std::path::PathBuf;

use crate::mismatch::{mismatch, WeightProblems};

#[derive(Debug)]
pub enum Error {
    /// A configuration field out of range, an unknown variant or a malformed configuration text.
    Config(String),
    /// A weights file that cannot be read as safetensors.
    WeightsRead { path: PathBuf, message: String },
    /// A weights file whose tensors do not fit the network. Displayed with the likely cause and
    /// at most [`crate::mismatch::SHOWN`] names per list; `{:#}` lists all.
    WeightsMismatch {
        path: PathBuf,
        problems: WeightProblems,
    },
    /// The graph builder refused a node.
    Graph(phasor_graph::GraphError),
    /// A shipped checkpoint whose label cannot be read.
    Shipped { name: &'static str, message: String },
    /// The weights used could not be saved.
    Save { path: PathBuf, message: String },
}

impl std::fmt::Display for Error {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Error::Config(message) => f.write_str(message),
            Error::WeightsRead { path, message } => {
                write!(f, "cannot read weights {}: {message}", path.display())
            }
            Error::WeightsMismatch { path, problems } => {
                f.write_str(&mismatch(path, problems, f.alternate()))
            }
            Error::Graph(e) => write!(f, "{e}"),
            Error::Shipped { name, message } => write!(f, "shipped label {name}.json: {message}"),
            Error::Save { path, message } => {
                write!(f, "cannot write {}: {message}", path.display())
            }
        }
    }
}

impl std::error::Error for Error {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            Error::Graph(e) => Some(e),
            _ => None,
        }
    }
}

impl From<phasor_graph::GraphError> for Error {
    fn from(e: phasor_graph::GraphError) -> Error {
        Error::Graph(e)
    }
}
