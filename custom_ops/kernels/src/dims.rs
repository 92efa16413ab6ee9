//! The dimension arithmetic of the shape rules, over any dim type.

/// Integer dimension arithmetic shared by concrete sizes, builder dims and tract's TDim, so each
/// shape rule is written once.
pub trait DimLike: Clone + PartialEq + std::fmt::Debug + std::fmt::Display {
    fn add_i(&self, c: i64) -> Self;
    fn mul_i(&self, c: i64) -> Self;
    fn div_floor_i(&self, d: i64) -> Self;
    /// True when the two dims are known to differ. Symbolic dims that may still be equal at run
    /// time are not (the concrete check then happens in the kernel).
    fn known_different(&self, other: &Self) -> bool {
        self != other
    }
    /// The dim's value where it is known.
    fn as_known(&self) -> Option<i64>;
}

impl DimLike for i64 {
    fn add_i(&self, c: i64) -> i64 {
        self + c
    }
    fn mul_i(&self, c: i64) -> i64 {
        self * c
    }
    fn div_floor_i(&self, d: i64) -> i64 {
        self.div_euclid(d)
    }
    fn as_known(&self) -> Option<i64> {
        Some(*self)
    }
}

/// `[a, b, c]`, for error messages.
pub fn format_dims<D: std::fmt::Display>(dims: &[D]) -> String {
    let parts: Vec<String> = dims.iter().map(|d| d.to_string()).collect();
    format!("[{}]", parts.join(", "))
}
