//! A typed ONNX graph builder.
//!
//! Every value carries a dtype and a shape whose dims may be symbolic (`N`, `H`, `W`); every op
//! constructor checks its inputs and infers its outputs, so a shape or dtype mistake fails while
//! the graph is built, with an error naming the node. The finished graph becomes a
//! [`phasor_onnx_proto::ModelProto`].
//!
//! ```
//! use phasor_graph::{ConvOpts, DType, Dim, Graph, Tensor};
//! let mut g = Graph::new("example");
//! let x = g.input("x", DType::F32, &[Dim::sym("N"), 3.into(), Dim::sym("H"), Dim::sym("W")]).unwrap();
//! let w = g.initializer("conv.weight", Tensor::f32(&[8, 3, 3, 3], vec![0.1; 8 * 27])).unwrap();
//! let y = g.conv(x, w, None, &ConvOpts::same(3).stride(2)).unwrap();
//! assert_eq!(g.shape(y)[2].to_string(), "floor((H + 1)/2)");
//! g.output(y, "y").unwrap();
//! let model = g.to_model().unwrap();
//! assert_eq!(model.graph.unwrap().node.len(), 1);
//! ```

mod counts;
pub mod dim;
pub mod graph;
mod model;
pub mod ops;
mod run_dims;
pub mod tensor;

pub use dim::Dim;
pub use graph::{format_shape, Graph, GraphError, NodeCtx, Result, Value, DEFAULT_OPSET};
pub use ops::{
    attr_float, attr_int, attr_ints, attr_string, broadcast, ConvOpts, PadMode, ResizeMode,
};
pub use phasor_onnx_proto as proto;
pub use tensor::{DType, Tensor, TensorData};
