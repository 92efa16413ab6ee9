//! What a built graph holds: its nodes, its parameters, and the FLOPs of its products.

use crate::graph::{Graph, Value};
use crate::tensor::Tensor;

impl Graph {
    /// Floating-point operations (2 per multiply-add) of each Conv, ConvTranspose and MatMul node,
    /// and of `ai.phasornet.DynamicConv3x3` (a Conv whose weight is per sample, the same count
    /// as the standard form's MatMul), with the symbols given values: `(node name, op type,
    /// flops)`. Other ops are not counted.
    pub fn node_flops(&self, symbols: &dyn Fn(&str) -> Option<i64>) -> Vec<(String, String, f64)> {
        let dims = |v: Value| -> Option<Vec<f64>> {
            self.shape(v)
                .iter()
                .map(|d| d.eval(symbols).map(|x| x as f64))
                .collect()
        };
        self.nodes
            .iter()
            .filter_map(|n| {
                let flops = match n.op_type.as_str() {
                    "Conv" => {
                        let (w, y) = (dims(n.inputs[1]?)?, dims(n.outputs[0])?);
                        // per output element: Cin/group * k*k multiply-adds
                        2.0 * y.iter().product::<f64>() * w[1..].iter().product::<f64>()
                    }
                    "ConvTranspose" => {
                        // each input element scatters Cout/group * k*k multiply-adds
                        let (x, w) = (dims(n.inputs[0]?)?, dims(n.inputs[1]?)?);
                        2.0 * x.iter().product::<f64>() * w[1..].iter().product::<f64>()
                    }
                    "MatMul" => {
                        let (a, y) = (dims(n.inputs[0]?)?, dims(n.outputs[0])?);
                        2.0 * y.iter().product::<f64>() * a[a.len() - 1]
                    }
                    "DynamicConv3x3" if n.domain == "ai.phasornet" => {
                        // W [N, Cout, Cin, 3, 3]: Cin * 9 multiply-adds per output element
                        let (w, y) = (dims(n.inputs[1]?)?, dims(n.outputs[0])?);
                        2.0 * y.iter().product::<f64>() * w[2..].iter().product::<f64>()
                    }
                    _ => return None,
                };
                Some((n.name.clone(), n.op_type.clone(), flops))
            })
            .collect()
    }

    pub fn num_nodes(&self) -> usize {
        self.nodes.len()
    }

    /// Number of float parameters held in initializers.
    pub fn num_parameters(&self) -> usize {
        self.initializers
            .iter()
            .map(|v| self.data(*v).constant.as_ref().map_or(0, |t| t.len()))
            .sum()
    }

    /// The initializers in creation order, with their names.
    pub fn initializers(&self) -> impl Iterator<Item = (&str, &Tensor)> + '_ {
        self.initializers.iter().map(|v| {
            let d = self.data(*v);
            (
                d.name.as_str(),
                d.constant.as_ref().expect("initializer holds a constant"),
            )
        })
    }
}
