//! Symbolic tensor dimensions.
//!
//! A [`Dim`] is an integer polynomial over atoms, where an atom is a named symbol (`N`, `H`, `W`)
//! or the floor-division of another polynomial by a positive constant. Symbols stand for
//! non-negative integers. The form is canonical enough that the dimensions a conv network produces
//! compare structurally: `floor((32*k - 1)/2) + 1` simplifies to `16*k`, and so on.

use std::collections::BTreeMap;
use std::fmt;

#[derive(Clone, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
enum Atom {
    Sym(String),
    FloorDiv(Box<Dim>, i64),
}

/// A product of atoms, sorted; the empty product is the constant term.
type Monomial = Vec<Atom>;

/// One factor of a term, as [`Dim::terms`] exposes it.
pub enum DimAtom<'a> {
    Sym(&'a str),
    FloorDiv(&'a Dim, i64),
}

#[derive(Clone, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Default)]
pub struct Dim {
    terms: BTreeMap<Monomial, i64>,
}

impl Dim {
    pub fn constant(c: i64) -> Dim {
        let mut terms = BTreeMap::new();
        if c != 0 {
            terms.insert(Vec::new(), c);
        }
        Dim { terms }
    }

    pub fn sym(name: &str) -> Dim {
        Self::atom(Atom::Sym(name.to_string()))
    }

    fn atom(a: Atom) -> Dim {
        let mut terms = BTreeMap::new();
        terms.insert(vec![a], 1);
        Dim { terms }
    }

    pub fn as_const(&self) -> Option<i64> {
        match self.terms.len() {
            0 => Some(0),
            1 => self.terms.get(&Vec::new()).copied(),
            _ => None,
        }
    }

    /// The terms `coefficient * product(atoms)`; the constant term has no atoms.
    pub fn terms(&self) -> impl Iterator<Item = (Vec<DimAtom<'_>>, i64)> + '_ {
        self.terms.iter().map(|(m, c)| {
            let atoms = m
                .iter()
                .map(|a| match a {
                    Atom::Sym(s) => DimAtom::Sym(s.as_str()),
                    Atom::FloorDiv(inner, d) => DimAtom::FloorDiv(inner, *d),
                })
                .collect();
            (atoms, *c)
        })
    }

    pub fn is_const(&self) -> bool {
        self.as_const().is_some()
    }

    /// The names of the symbols this dimension depends on.
    pub fn symbols(&self) -> Vec<String> {
        let mut out = Vec::new();
        fn walk(d: &Dim, out: &mut Vec<String>) {
            for m in d.terms.keys() {
                for a in m {
                    match a {
                        Atom::Sym(s) => {
                            if !out.contains(s) {
                                out.push(s.clone())
                            }
                        }
                        Atom::FloorDiv(inner, _) => walk(inner, out),
                    }
                }
            }
        }
        walk(self, &mut out);
        out
    }

    fn add_term(&mut self, m: Monomial, c: i64) {
        if c == 0 {
            return;
        }
        let e = self.terms.entry(m.clone()).or_insert(0);
        *e += c;
        if *e == 0 {
            self.terms.remove(&m);
        }
    }

    pub fn scale(&self, k: i64) -> Dim {
        let mut out = Dim::default();
        for (m, c) in &self.terms {
            out.add_term(m.clone(), c * k);
        }
        out
    }

    /// `floor(self / d)` for a positive constant `d`.
    pub fn div_floor(&self, d: i64) -> Dim {
        assert!(d > 0, "division of a dimension by {d}");
        if d == 1 {
            return self.clone();
        }
        let mut exact = Dim::default();
        let mut rest = Dim::default();
        for (m, c) in &self.terms {
            let q = c.div_euclid(d);
            let r = c.rem_euclid(d);
            exact.add_term(m.clone(), q);
            rest.add_term(m.clone(), r);
        }
        // a constant remainder lies in [0, d): its floor division is 0
        if rest.is_const() {
            return exact;
        }
        // floor(floor(x/a)/b) = floor(x/(a*b))
        if rest.terms.len() == 1 {
            let (m, c) = rest.terms.iter().next().unwrap();
            if *c == 1 && m.len() == 1 {
                if let Atom::FloorDiv(inner, a) = &m[0] {
                    return &exact + &inner.div_floor(a * d);
                }
            }
        }
        &exact + &Self::atom(Atom::FloorDiv(Box::new(rest), d))
    }

    /// `ceil(self / d)` for a positive constant `d`.
    pub fn div_ceil(&self, d: i64) -> Dim {
        (self + &Dim::constant(d - 1)).div_floor(d)
    }

    /// `self / d` when the division is exact for every value of the symbols.
    pub fn div_exact(&self, d: i64) -> Option<Dim> {
        if d == 0 {
            return None;
        }
        let mut out = Dim::default();
        for (m, c) in &self.terms {
            if c % d != 0 {
                return None;
            }
            out.add_term(m.clone(), c / d);
        }
        Some(out)
    }

    /// `self / other` when `other` divides `self` as polynomials (constant and monomial divisors).
    pub fn div_exact_dim(&self, other: &Dim) -> Option<Dim> {
        if let Some(c) = other.as_const() {
            return self.div_exact(c);
        }
        if other.terms.len() != 1 {
            return if self == other {
                Some(Dim::constant(1))
            } else {
                None
            };
        }
        let (om, oc) = other.terms.iter().next().unwrap();
        let mut out = Dim::default();
        for (m, c) in &self.terms {
            if c % oc != 0 {
                return None;
            }
            let mut rest = m.clone();
            for a in om {
                let pos = rest.iter().position(|x| x == a)?;
                rest.remove(pos);
            }
            out.add_term(rest, c / oc);
        }
        Some(out)
    }

    pub fn eval(&self, values: &dyn Fn(&str) -> Option<i64>) -> Option<i64> {
        let mut total = 0i64;
        for (m, c) in &self.terms {
            let mut p = *c;
            for a in m {
                p *= match a {
                    Atom::Sym(s) => values(s)?,
                    Atom::FloorDiv(inner, d) => inner.eval(values)?.div_euclid(*d),
                };
            }
            total += p;
        }
        Some(total)
    }
}

impl From<i64> for Dim {
    fn from(c: i64) -> Dim {
        Dim::constant(c)
    }
}

impl From<usize> for Dim {
    fn from(c: usize) -> Dim {
        Dim::constant(c as i64)
    }
}

impl From<i32> for Dim {
    fn from(c: i32) -> Dim {
        Dim::constant(c as i64)
    }
}

impl std::ops::Add for &Dim {
    type Output = Dim;
    fn add(self, o: &Dim) -> Dim {
        let mut out = self.clone();
        for (m, c) in &o.terms {
            out.add_term(m.clone(), *c);
        }
        out
    }
}

impl std::ops::Sub for &Dim {
    type Output = Dim;
    fn sub(self, o: &Dim) -> Dim {
        self + &o.scale(-1)
    }
}

impl std::ops::Mul for &Dim {
    type Output = Dim;
    fn mul(self, o: &Dim) -> Dim {
        let mut out = Dim::default();
        for (m1, c1) in &self.terms {
            for (m2, c2) in &o.terms {
                let mut m: Monomial = m1.iter().chain(m2.iter()).cloned().collect();
                m.sort();
                out.add_term(m, c1 * c2);
            }
        }
        out
    }
}

macro_rules! owned_ops {
    ($($tr:ident $f:ident),*) => {$(
        impl std::ops::$tr<Dim> for Dim {
            type Output = Dim;
            fn $f(self, o: Dim) -> Dim { std::ops::$tr::$f(&self, &o) }
        }
        impl std::ops::$tr<i64> for Dim {
            type Output = Dim;
            fn $f(self, o: i64) -> Dim { std::ops::$tr::$f(&self, &Dim::constant(o)) }
        }
        impl std::ops::$tr<i64> for &Dim {
            type Output = Dim;
            fn $f(self, o: i64) -> Dim { std::ops::$tr::$f(self, &Dim::constant(o)) }
        }
    )*};
}
owned_ops!(Add add, Sub sub, Mul mul);

impl fmt::Display for Atom {
    fn fmt(&self, f: &mut fmt::Formatter) -> fmt::Result {
        match self {
            Atom::Sym(s) => write!(f, "{s}"),
            Atom::FloorDiv(inner, d) => write!(f, "floor(({inner})/{d})"),
        }
    }
}

impl fmt::Display for Dim {
    fn fmt(&self, f: &mut fmt::Formatter) -> fmt::Result {
        if self.terms.is_empty() {
            return write!(f, "0");
        }
        // constant last reads naturally: "H + 31"
        let mut first = true;
        let ordered = self
            .terms
            .iter()
            .filter(|(m, _)| !m.is_empty())
            .chain(self.terms.iter().filter(|(m, _)| m.is_empty()));
        for (m, c) in ordered {
            let (sign, mag) = if *c < 0 { ("-", -c) } else { ("+", *c) };
            if first {
                if sign == "-" {
                    write!(f, "-")?;
                }
            } else {
                write!(f, " {sign} ")?;
            }
            first = false;
            if m.is_empty() {
                write!(f, "{mag}")?;
            } else {
                if mag != 1 {
                    write!(f, "{mag}*")?;
                }
                let parts: Vec<String> = m.iter().map(|a| a.to_string()).collect();
                write!(f, "{}", parts.join("*"))?;
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn padding_then_strided_conv_simplifies() {
        let h = Dim::sym("H");
        let padded = (&h + 31).div_floor(32) * 32;
        // conv k=3 s=2 p=1: floor((X + 2 - 3)/2) + 1
        let down = (&padded - 1).div_floor(2) + 1;
        assert_eq!(down, (&h + 31).div_floor(32) * 16);
        assert_eq!(down.div_exact(16).unwrap() * 16, down);
        assert_eq!(down.to_string(), "16*floor((H + 31)/32)");
    }

    #[test]
    fn nested_floor_division_folds() {
        let h = Dim::sym("H");
        assert_eq!(h.div_floor(2).div_floor(4), h.div_floor(8));
        assert_eq!((&h * 4 + 6).div_floor(2), &h * 2 + 3);
        assert_eq!((&h + 7).div_floor(2), (&h + 1).div_floor(2) + 3);
        assert_ne!((&h + 7).div_floor(2), h.div_floor(2) + 3);
    }

    #[test]
    fn products_divide_by_monomials() {
        let (c, h, w) = (Dim::constant(48), Dim::sym("H"), Dim::sym("W"));
        let total = &(&c * &h) * &w;
        let hw = total.div_exact_dim(&Dim::constant(48)).unwrap();
        assert_eq!(hw, &h * &w);
        assert_eq!(total.div_exact_dim(&(&h * &w)).unwrap(), c);
        assert!(h.div_exact_dim(&w).is_none());
    }

    #[test]
    fn eval_matches_integer_arithmetic() {
        let h = Dim::sym("H");
        let d = ((&h + 5).div_floor(2) * 2 - 4).div_floor(3);
        for hv in 0..200i64 {
            let expect = (((hv + 5).div_euclid(2)) * 2 - 4).div_euclid(3);
            assert_eq!(d.eval(&|_| Some(hv)), Some(expect), "H={hv}");
        }
    }
}
