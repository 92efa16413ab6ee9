//! The wavelets: Daubechies filter banks as PyWavelets defines them, and their border mode.

use crate::{Attrs, DimLike, OpError};

/// The Daubechies scaling filters (PyWavelets' `rec_lo`), from which the other three derive.
const DB1: [f64; 2] = [
    std::f64::consts::FRAC_1_SQRT_2,
    std::f64::consts::FRAC_1_SQRT_2,
];
const DB2: [f64; 4] = [
    0.48296291314453416,
    0.8365163037378079,
    0.2241438680420134,
    -0.12940952255126037,
];
const DB3: [f64; 6] = [
    0.33267055295008263,
    0.8068915093110925,
    0.45987750211849154,
    -0.13501102001025458,
    -0.08544127388202666,
    0.03522629188570953,
];
const DB4: [f64; 8] = [
    0.2303778133088965,
    0.7148465705529157,
    0.6308807679298589,
    -0.027983769416859854,
    -0.18703481171909309,
    0.030841381835560764,
    0.0328830116668852,
    -0.010597401785069032,
];

pub const WAVELETS: [&str; 5] = ["haar", "db1", "db2", "db3", "db4"];

/// Signal extension at the borders. Only PyWavelets' "zero" is implemented.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Mode {
    Zero,
}

impl Mode {
    pub fn name(self) -> &'static str {
        "zero"
    }
}

#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub struct Wavelet {
    pub name: &'static str,
    pub mode: Mode,
}

impl Wavelet {
    pub fn new(name: &str, mode: &str, op: &'static str) -> Result<Wavelet, OpError> {
        let name = WAVELETS
            .iter()
            .find(|w| **w == name)
            .copied()
            .ok_or_else(|| {
                OpError::new(
                    op,
                    format!(
                        "unknown wavelet `{name}`; supported: {}",
                        WAVELETS.join(", ")
                    ),
                )
            })?;
        let mode = match mode {
            "zero" => Mode::Zero,
            other => {
                return Err(OpError::new(
                    op,
                    format!("unknown mode `{other}`; supported: zero"),
                ))
            }
        };
        Ok(Wavelet { name, mode })
    }

    pub fn db3() -> Wavelet {
        Wavelet {
            name: "db3",
            mode: Mode::Zero,
        }
    }

    pub(super) fn from_attrs(attrs: &dyn Attrs, op: &'static str) -> Result<Wavelet, OpError> {
        let get = |k: &str, d: &str| -> Result<String, OpError> {
            let v = attrs
                .string(k)
                .map_err(|e| OpError::new(op, format!("attribute `{k}`: {e}")))?
                .unwrap_or_else(|| d.to_string());
            if v.contains('\0') {
                return Err(OpError::new(
                    op,
                    format!("attribute `{k}` contains a NUL byte ({v:?})"),
                ));
            }
            Ok(v)
        };
        Wavelet::new(&get("wavelet", "db3")?, &get("mode", "zero")?, op)
    }

    /// PyWavelets' `rec_lo`.
    pub fn rec_lo(&self) -> &'static [f64] {
        match self.name {
            "haar" | "db1" => &DB1,
            "db2" => &DB2,
            "db3" => &DB3,
            _ => &DB4,
        }
    }

    /// The filters' length, 2 to 8 (a wavelet is never empty, hence no `is_empty`).
    #[allow(clippy::len_without_is_empty)]
    pub fn len(&self) -> usize {
        self.rec_lo().len()
    }

    /// (dec_lo, dec_hi, rec_lo, rec_hi) as float32, PyWavelets' definitions.
    pub fn filters(&self) -> [Vec<f32>; 4] {
        let db = self.rec_lo();
        let l = db.len();
        let sign = |i: usize| if i.is_multiple_of(2) { 1.0 } else { -1.0 };
        let dec_lo = (0..l).map(|i| db[l - 1 - i] as f32).collect();
        let dec_hi = (0..l).map(|i| (sign(l - 1 - i) * db[i]) as f32).collect();
        let rec_lo = db.iter().map(|&v| v as f32).collect();
        let rec_hi = (0..l).map(|i| (sign(i) * db[l - 1 - i]) as f32).collect();
        [dec_lo, dec_hi, rec_lo, rec_hi]
    }

    /// Coefficients per axis from a signal of length `n`.
    pub fn analysis_len<D: DimLike>(&self, n: &D) -> D {
        n.add_i(self.len() as i64 - 1).div_floor_i(2)
    }

    /// Signal length reconstructed from `n` coefficients per axis.
    pub fn synthesis_len<D: DimLike>(&self, n: &D) -> D {
        n.mul_i(2).add_i(2 - self.len() as i64)
    }
}
