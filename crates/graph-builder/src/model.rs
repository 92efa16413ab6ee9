//! The built graph as a `ModelProto`, and as the bytes of a `.onnx` file.

use pb::type_proto;
use phasor_onnx_proto as pb;

use crate::graph::{Graph, GraphError, Result, Value};

impl Graph {
    fn value_info(&self, v: Value) -> pb::ValueInfoProto {
        let d = self.data(v);
        let dims = d
            .shape
            .iter()
            .map(|dim| pb::tensor_shape_proto::Dimension {
                value: Some(match dim.as_const() {
                    Some(c) => pb::tensor_shape_proto::dimension::Value::DimValue(c),
                    None => pb::tensor_shape_proto::dimension::Value::DimParam(dim.to_string()),
                }),
                denotation: None,
            })
            .collect();
        pb::ValueInfoProto {
            name: Some(d.name.clone()),
            r#type: Some(pb::TypeProto {
                value: Some(type_proto::Value::TensorType(type_proto::Tensor {
                    elem_type: Some(d.dtype.onnx() as i32),
                    shape: Some(pb::TensorShapeProto { dim: dims }),
                })),
                denotation: None,
            }),
            ..Default::default()
        }
    }

    pub fn to_model(&self) -> Result<pb::ModelProto> {
        if self.outputs.is_empty() {
            return Err(GraphError {
                node: self.name.clone(),
                op: "graph".into(),
                message: "the graph has no outputs".into(),
            });
        }
        let name = |v: &Option<Value>| v.map(|v| self.data(v).name.clone()).unwrap_or_default();
        let nodes = self
            .nodes
            .iter()
            .map(|n| pb::NodeProto {
                // trailing absent optional inputs are left out, not written as ""
                input: {
                    let used = n
                        .inputs
                        .iter()
                        .rposition(|i| i.is_some())
                        .map_or(0, |p| p + 1);
                    n.inputs[..used].iter().map(name).collect()
                },
                output: n
                    .outputs
                    .iter()
                    .map(|v| self.data(*v).name.clone())
                    .collect(),
                name: Some(n.name.clone()),
                op_type: Some(n.op_type.clone()),
                attribute: n.attrs.clone(),
                domain: if n.domain.is_empty() {
                    None
                } else {
                    Some(n.domain.clone())
                },
                ..Default::default()
            })
            .collect();
        let initializer = self
            .initializers
            .iter()
            .map(|v| {
                let d = self.data(*v);
                d.constant
                    .as_ref()
                    .expect("initializer holds a constant")
                    .to_proto(&d.name)
            })
            .collect();
        let graph = pb::GraphProto {
            node: nodes,
            name: Some(self.name.clone()),
            initializer,
            input: self.inputs.iter().map(|v| self.value_info(*v)).collect(),
            output: self.outputs.iter().map(|v| self.value_info(*v)).collect(),
            ..Default::default()
        };
        Ok(pb::ModelProto {
            ir_version: Some(pb::IR_VERSION),
            producer_name: Some(self.producer_name.clone()),
            producer_version: Some(self.producer_version.clone()),
            doc_string: if self.doc_string.is_empty() {
                None
            } else {
                Some(self.doc_string.clone())
            },
            graph: Some(graph),
            opset_import: self
                .opsets
                .iter()
                .map(|(d, v)| pb::OperatorSetIdProto {
                    domain: Some(d.clone()),
                    version: Some(*v),
                })
                .collect(),
            metadata_props: self
                .metadata
                .iter()
                .map(|(k, v)| pb::StringStringEntryProto::new(k, v))
                .collect(),
            ..Default::default()
        })
    }

    /// The model's protobuf encoding: the bytes of a `.onnx` file.
    pub fn to_bytes(&self) -> Result<Vec<u8>> {
        Ok(pb::prost::Message::encode_to_vec(&self.to_model()?))
    }
}
