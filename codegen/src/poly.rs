//! Coefficient expressions: polynomials in the runtime parameters of an MPC.
//!
//! Every QP value (an entry of P, q, A or b) is a sum of monomials `c * p1 * p2 ...` over
//! parameters. Canonical form (sorted monomials, no zero coefficients) makes the emitted code
//! deterministic and lets constants be folded at generation time.

use proc_macro2::{Literal, TokenStream};
use quote::quote;
use std::collections::BTreeMap;

/// Which weight of `cassie_support::Weights`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum WeightParam {
    TargetPosition,
    TargetVelocity,
    CopTracking,
    CopSlack,
    AvoidanceSlack,
    StepLength(u8),
    CrossStepSlack,
}

/// One scalar runtime parameter, by its place in `cassie_support::MpcInput`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Param {
    X0(u8),
    FirstInterval(u8),
    Foot(u8),
    ComRef(u16, u8),
    StepRef(u16, u8),
    ObsNormal(u8, u16, u8),
    ObsOffset(u8, u16),
    Weight(WeightParam),
    UOff(u8),
    CrossMinWidth,
}

impl Param {
    /// Rust expression reading this parameter from the input `i`.
    pub fn tokens(self) -> TokenStream {
        let u = |x: usize| Literal::usize_unsuffixed(x);
        match self {
            Param::X0(j) => {
                let j = u(j.into());
                quote!(i.x0[#j])
            }
            Param::FirstInterval(j) => {
                let j = u(j.into());
                quote!(i.first_interval[#j])
            }
            Param::Foot(a) => {
                let a = u(a.into());
                quote!(i.foot[#a])
            }
            Param::ComRef(k, j) => {
                let (k, j) = (u(k.into()), u(j.into()));
                quote!(i.com_ref[#k][#j])
            }
            Param::StepRef(s, a) => {
                let (s, a) = (u(s.into()), u(a.into()));
                quote!(i.step_ref[#s][#a])
            }
            Param::ObsNormal(m, k, a) => {
                let (m, k, a) = (u(m.into()), u(k.into()), u(a.into()));
                quote!(i.obstacles[#m][#k].normal[#a])
            }
            Param::ObsOffset(m, k) => {
                let (m, k) = (u(m.into()), u(k.into()));
                quote!(i.obstacles[#m][#k].offset)
            }
            Param::Weight(w) => match w {
                WeightParam::TargetPosition => quote!(i.weights.target_position),
                WeightParam::TargetVelocity => quote!(i.weights.target_velocity),
                WeightParam::CopTracking => quote!(i.weights.cop_tracking),
                WeightParam::CopSlack => quote!(i.weights.cop_slack),
                WeightParam::AvoidanceSlack => quote!(i.weights.avoidance_slack),
                WeightParam::StepLength(a) => {
                    let a = u(a.into());
                    quote!(i.weights.step_length[#a])
                }
                WeightParam::CrossStepSlack => quote!(i.weights.cross_step_slack),
            },
            Param::UOff(a) => {
                let a = u(a.into());
                quote!(i.u_off[#a])
            }
            Param::CrossMinWidth => quote!(i.cross_min_width),
        }
    }
}

/// A polynomial in parameters, in canonical form.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Poly {
    terms: BTreeMap<Vec<Param>, f64>,
}

impl Poly {
    pub fn zero() -> Self {
        Self::default()
    }

    pub fn constant(c: f64) -> Self {
        let mut p = Self::zero();
        p.add_term(Vec::new(), c);
        p
    }

    pub fn param(x: Param) -> Self {
        let mut p = Self::zero();
        p.add_term(vec![x], 1.0);
        p
    }

    fn add_term(&mut self, mut monomial: Vec<Param>, c: f64) {
        if c == 0.0 {
            return;
        }
        monomial.sort();
        let e = self.terms.entry(monomial).or_insert(0.0);
        *e += c;
        if *e == 0.0 {
            self.terms.retain(|_, v| *v != 0.0);
        }
    }

    pub fn add(&mut self, other: &Poly) {
        for (m, c) in &other.terms {
            self.add_term(m.clone(), *c);
        }
    }

    pub fn scaled(&self, s: f64) -> Poly {
        let mut p = Poly::zero();
        for (m, c) in &self.terms {
            p.add_term(m.clone(), c * s);
        }
        p
    }

    pub fn mul(&self, other: &Poly) -> Poly {
        let mut p = Poly::zero();
        for (ma, ca) in &self.terms {
            for (mb, cb) in &other.terms {
                let mut m = ma.clone();
                m.extend_from_slice(mb);
                p.add_term(m, ca * cb);
            }
        }
        p
    }

    pub fn is_constant(&self) -> bool {
        self.terms.keys().all(|m| m.is_empty())
    }

    /// Value of a constant polynomial (0 when empty).
    pub fn constant_value(&self) -> f64 {
        self.terms.get(&Vec::new()).copied().unwrap_or(0.0)
    }

    /// Evaluates with a parameter lookup (used by tests and the reference interpreter).
    pub fn eval(&self, value: &impl Fn(Param) -> f64) -> f64 {
        self.terms
            .iter()
            .map(|(m, c)| c * m.iter().map(|&p| value(p)).product::<f64>())
            .sum()
    }

    /// Rust expression for this polynomial, e.g. `2.0 * i.weights.cop_slack - i.foot[0]`.
    pub fn tokens(&self) -> TokenStream {
        if self.terms.is_empty() {
            return quote!(0.0);
        }
        let mut out = TokenStream::new();
        for (n, (m, c)) in self.terms.iter().enumerate() {
            let neg = *c < 0.0;
            let mag = c.abs();
            if n == 0 {
                if neg {
                    out.extend(quote!(-));
                }
            } else if neg {
                out.extend(quote!(-));
            } else {
                out.extend(quote!(+));
            }
            let factors: Vec<TokenStream> = m.iter().map(|p| p.tokens()).collect();
            let lit = Literal::f64_unsuffixed(mag);
            match factors.split_first() {
                None => out.extend(quote!(#lit)),
                Some((first, rest)) if mag == 1.0 => out.extend(quote!(#first #(* #rest)*)),
                Some(_) => out.extend(quote!(#lit #(* #factors)*)),
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn canonical_and_folded() {
        let a = Poly::param(Param::Foot(0));
        let mut s = a.scaled(2.0);
        s.add(&a.scaled(-2.0));
        assert_eq!(s, Poly::zero());
        let w = Poly::param(Param::Weight(WeightParam::CopSlack));
        let p = w.mul(&Poly::constant(3.0)).mul(&a);
        let v = p.eval(&|x| match x {
            Param::Foot(0) => 0.5,
            Param::Weight(WeightParam::CopSlack) => 4.0,
            _ => f64::NAN,
        });
        assert_eq!(v, 6.0);
        assert!(!p.is_constant());
        assert_eq!(Poly::constant(1.5).constant_value(), 1.5);
    }

    #[test]
    fn tokens_render_signs_and_unit_coefficients() {
        let mut p = Poly::param(Param::Foot(1)).scaled(-1.0);
        p.add(&Poly::constant(0.25));
        p.add(&Poly::param(Param::UOff(1)));
        let s = p.tokens().to_string().replace(' ', "");
        assert_eq!(s, "0.25-i.foot[1]+i.u_off[1]");
    }
}
