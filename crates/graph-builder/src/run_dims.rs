//! Symbolic dims computed in the graph at run time, from the graph inputs' `Shape`s, so that
//! tract and onnxruntime evaluate the same arithmetic.

use crate::dim::{Dim, DimAtom};
use crate::graph::{Graph, Result, Value};
use crate::tensor::DType;

impl Graph {
    /// The run-time `Shape` of `v` (one node per value).
    pub fn shape_of(&mut self, v: Value) -> Result<Value> {
        if let Some(s) = self.shape_cache.get(&v) {
            return Ok(*s);
        }
        let ctx = self.begin("Shape");
        let rank = self.rank(v);
        let s = self.emit(
            &ctx,
            "",
            &[Some(v)],
            vec![],
            vec![(DType::I64, vec![Dim::from(rank)])],
        )?[0];
        let known = self.shape(v).to_vec();
        self.set_known(s, known);
        self.shape_cache.insert(v, s);
        Ok(s)
    }

    /// A 1-element int64 tensor holding `d` at run time, computed from the graph inputs' shapes.
    pub fn dim_value(&mut self, d: &Dim) -> Result<Value> {
        if let Some(c) = d.as_const() {
            return self.const_i64(&[c]);
        }
        if let Some(v) = self.dim_cache.get(d) {
            return Ok(*v);
        }
        let terms: Vec<(Vec<DimAtomOwned>, i64)> = d
            .terms()
            .map(|(atoms, c)| {
                (
                    atoms
                        .into_iter()
                        .map(|a| match a {
                            DimAtom::Sym(s) => DimAtomOwned::Sym(s.to_string()),
                            DimAtom::FloorDiv(inner, k) => DimAtomOwned::FloorDiv(inner.clone(), k),
                        })
                        .collect(),
                    c,
                )
            })
            .collect();
        let mut total: Option<Value> = None;
        for (atoms, coef) in terms {
            let mut term: Option<Value> = None;
            for a in atoms {
                let f = match a {
                    DimAtomOwned::Sym(s) => {
                        let Some(&(src, axis)) = self.dim_sources.get(&s) else {
                            let ctx = self.begin("Shape");
                            return Err(ctx.err(format!(
                                "symbol `{s}` is not a dimension of any graph input"
                            )));
                        };
                        let shape = self.shape_of(src)?;
                        let idx = self.const_i64(&[axis as i64])?;
                        self.gather(shape, idx, 0)?
                    }
                    DimAtomOwned::FloorDiv(inner, k) => {
                        let x = self.dim_value(&inner)?;
                        let kv = self.const_i64(&[k])?;
                        self.div(x, kv)?
                    }
                };
                term = Some(match term {
                    None => f,
                    Some(t) => self.mul(t, f)?,
                });
            }
            let term = match term {
                None => self.const_i64(&[coef])?,
                Some(t) if coef == 1 => t,
                Some(t) => {
                    let c = self.const_i64(&[coef])?;
                    self.mul(t, c)?
                }
            };
            total = Some(match total {
                None => term,
                Some(acc) => self.add(acc, term)?,
            });
        }
        let v = total.expect("non-constant dim has terms");
        self.set_known(v, vec![d.clone()]);
        self.dim_cache.insert(d.clone(), v);
        Ok(v)
    }

    /// A 1-D int64 tensor holding `dims`, constant when they all are.
    pub fn dims_value(&mut self, dims: &[Dim]) -> Result<Value> {
        if let Some(c) = dims
            .iter()
            .map(|d| d.as_const())
            .collect::<Option<Vec<i64>>>()
        {
            return self.const_i64(&c);
        }
        let parts = dims
            .iter()
            .map(|d| self.dim_value(d))
            .collect::<Result<Vec<_>>>()?;
        self.concat(&parts, 0)
    }
}

enum DimAtomOwned {
    Sym(String),
    FloorDiv(Dim, i64),
}
