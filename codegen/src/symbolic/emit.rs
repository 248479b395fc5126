//! Emission of straight-line Rust from a graph: one `pub fn` over fixed-size `f64` arrays.
//!
//! ```text
//! pub fn name(x: &[f64; NX], out: &mut [f64; NY]) {
//!     let t0 = x[0].sin();
//!     let t1 = 2.0 * x[1] + t0;
//!     out[0] = t1 * t1.cos();   // every entry of every output array is written
//!     ...
//! }
//! ```
//!
//! Output is a pure function of the graph's structure and the arguments: temporaries are numbered
//! `t0, t1, ...` in emission order (not by node id, so adding unrelated expressions to the graph
//! does not renumber them), and nothing depends on hash-map iteration. The emitted code evaluates
//! exactly what [`super::eval()`] evaluates, operation for operation, so the two agree bitwise.
//! Float literals are printed with Rust's shortest round-trip formatting; NaN and infinite
//! constants are an error.

use super::{ExprId, Graph, Node, Op1, Op2, Schedule, reachable, schedule};
use proc_macro2::{Ident, Literal, TokenStream};
use quote::{format_ident, quote};
use std::collections::HashMap;

/// One array argument: its name and, for inputs, the variable at each index, or, for outputs,
/// the expression written to each index.
#[derive(Debug, Clone, Copy)]
pub struct Arg<'a> {
    pub name: &'a str,
    pub exprs: &'a [ExprId],
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EmitError {
    #[error("`{0}` is not a valid Rust identifier")]
    BadIdent(String),
    #[error("argument name `{0}` is used twice or clashes with a temporary `t<n>`")]
    BadArgName(String),
    #[error("input `{arg}[{index}]` is not a variable")]
    InputNotVariable { arg: String, index: usize },
    #[error("variable `{var}` is bound to both `{first}` and `{second}`")]
    VariableBoundTwice {
        var: String,
        first: String,
        second: String,
    },
    #[error("output `{output}` depends on variable `{var}`, which no input binds")]
    UnboundVariable { output: String, var: String },
    #[error("output `{output}` contains the non-finite constant {value}")]
    NonFiniteConstant { output: String, value: f64 },
}

/// Operator precedence of an emitted expression, loosest first.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
enum Prec {
    Sum,
    Product,
    Prefix,
    Atom,
}

fn ident(name: &str) -> Result<Ident, EmitError> {
    syn::parse_str::<Ident>(name).map_err(|_| EmitError::BadIdent(name.to_string()))
}

/// `fn name(x: &[f64; NX], out: &mut [f64; NY])` with inputs `x` and outputs `out`.
pub fn emit_fn(
    g: &Graph,
    name: &str,
    x: &[ExprId],
    out: &[ExprId],
) -> Result<TokenStream, EmitError> {
    emit_function(
        g,
        name,
        &[Arg {
            name: "x",
            exprs: x,
        }],
        &[Arg {
            name: "out",
            exprs: out,
        }],
    )
}

/// `pub fn name(in_0: &[f64; N0], ..., out_0: &mut [f64; M0], ...)` writing every output entry.
pub fn emit_function(
    g: &Graph,
    name: &str,
    inputs: &[Arg],
    outputs: &[Arg],
) -> Result<TokenStream, EmitError> {
    let fn_name = ident(name)?;
    let mut arg_names: Vec<&str> = Vec::new();
    for a in inputs.iter().chain(outputs) {
        let is_temp_name = a.name.len() > 1
            && a.name.starts_with('t')
            && a.name[1..].bytes().all(|b| b.is_ascii_digit());
        if is_temp_name || arg_names.contains(&a.name) {
            return Err(EmitError::BadArgName(a.name.to_string()));
        }
        ident(a.name)?;
        arg_names.push(a.name);
    }

    // Variable -> (input argument, index).
    let mut binding: HashMap<ExprId, (usize, usize)> = HashMap::new();
    for (ai, a) in inputs.iter().enumerate() {
        for (k, &v) in a.exprs.iter().enumerate() {
            if g.var_index(v).is_none() {
                return Err(EmitError::InputNotVariable {
                    arg: a.name.to_string(),
                    index: k,
                });
            }
            if let Some(&(aj, j)) = binding.get(&v) {
                return Err(EmitError::VariableBoundTwice {
                    var: g.var_name(g.var_index(v).unwrap_or(0)).to_string(),
                    first: format!("{}[{j}]", inputs[aj].name),
                    second: format!("{}[{k}]", a.name),
                });
            }
            binding.insert(v, (ai, k));
        }
    }

    let all: Vec<ExprId> = outputs
        .iter()
        .flat_map(|a| a.exprs.iter().copied())
        .collect();
    let sched = schedule(g, &all);
    check_leaves(g, &sched, &binding, outputs)?;

    let mut e = Emitter {
        g,
        sched: &sched,
        binding: &binding,
        inputs: inputs.iter().map(|a| format_ident!("{}", a.name)).collect(),
        temp_names: HashMap::new(),
    };
    let mut body = Vec::new();
    for (k, &id) in sched.temps.iter().enumerate() {
        let t = format_ident!("t{k}");
        let (rhs, _) = e.node_expr(id);
        body.push(quote!(let #t = #rhs;));
        e.temp_names.insert(id, t);
    }
    for a in outputs {
        let o = format_ident!("{}", a.name);
        for (k, &id) in a.exprs.iter().enumerate() {
            let k = Literal::usize_unsuffixed(k);
            let (rhs, _) = e.expr(id);
            body.push(quote!(#o[#k] = #rhs;));
        }
    }

    let mut params = Vec::new();
    let mut used_inputs = vec![false; inputs.len()];
    for id in &sched.order {
        if let Some(&(ai, _)) = binding.get(id) {
            used_inputs[ai] = true;
        }
    }
    for a in inputs {
        let (n, len) = (
            format_ident!("{}", a.name),
            Literal::usize_unsuffixed(a.exprs.len()),
        );
        params.push(quote!(#n: &[f64; #len]));
    }
    for a in outputs {
        let (n, len) = (
            format_ident!("{}", a.name),
            Literal::usize_unsuffixed(a.exprs.len()),
        );
        params.push(quote!(#n: &mut [f64; #len]));
    }
    // Model constants may happen to be close to PI, FRAC_PI_2, ...; clippy's deny-by-default
    // `approx_constant` must not fire on generated literals.
    let unused = if used_inputs.iter().all(|&u| u) {
        quote!()
    } else {
        quote!(#[allow(unused_variables)])
    };
    Ok(quote! {
        #[allow(clippy::approx_constant)]
        #unused
        pub fn #fn_name(#(#params),*) {
            #(#body)*
        }
    })
}

/// Every reachable variable is bound and every reachable constant is finite; errors name the
/// first output (in argument order) that depends on the offending leaf.
fn check_leaves(
    g: &Graph,
    sched: &Schedule,
    binding: &HashMap<ExprId, (usize, usize)>,
    outputs: &[Arg],
) -> Result<(), EmitError> {
    let bad = sched.order.iter().copied().find(|id| match g.node(*id) {
        Node::Var(_) => !binding.contains_key(id),
        Node::Const(bits) => !f64::from_bits(bits).is_finite(),
        _ => false,
    });
    let Some(bad) = bad else { return Ok(()) };
    let output = outputs
        .iter()
        .flat_map(|a| {
            a.exprs
                .iter()
                .enumerate()
                .map(move |(k, &id)| (a.name, k, id))
        })
        .find(|&(_, _, id)| reachable(g, &[id]).contains(&bad))
        .map(|(n, k, _)| format!("{n}[{k}]"))
        .unwrap_or_default();
    Err(match g.node(bad) {
        Node::Var(k) => EmitError::UnboundVariable {
            output,
            var: g.var_name(k as usize).to_string(),
        },
        _ => EmitError::NonFiniteConstant {
            output,
            value: g.const_value(bad).unwrap_or(f64::NAN),
        },
    })
}

struct Emitter<'a> {
    g: &'a Graph,
    sched: &'a Schedule,
    binding: &'a HashMap<ExprId, (usize, usize)>,
    inputs: Vec<Ident>,
    /// Temporaries already bound by a `let`.
    temp_names: HashMap<ExprId, Ident>,
}

impl Emitter<'_> {
    /// Reference to `id`: its temporary if it has one, else its inlined expression. Recursion
    /// depth is bounded by `MAX_INLINE_OPS` (larger subexpressions are temporaries).
    fn expr(&self, id: ExprId) -> (TokenStream, Prec) {
        match self.temp_names.get(&id) {
            Some(t) => (quote!(#t), Prec::Atom),
            None => {
                debug_assert!(!self.sched.is_temp(id), "temporary used before its let");
                self.node_expr(id)
            }
        }
    }

    /// `id`'s operand at least as tight as `min`, parenthesised if needed.
    fn operand(&self, id: ExprId, min: Prec) -> TokenStream {
        let (t, p) = self.expr(id);
        if p >= min { t } else { quote!((#t)) }
    }

    /// The expression computing `id` from its operands.
    fn node_expr(&self, id: ExprId) -> (TokenStream, Prec) {
        match self.g.node(id) {
            Node::Const(bits) => {
                // Finite: checked before emission starts.
                let c = f64::from_bits(bits);
                let lit = Literal::f64_unsuffixed(c.abs());
                if c < 0.0 {
                    (quote!(-#lit), Prec::Prefix)
                } else {
                    (quote!(#lit), Prec::Atom)
                }
            }
            Node::Var(_) => {
                let (ai, k) = self.binding[&id];
                let (a, k) = (&self.inputs[ai], Literal::usize_unsuffixed(k));
                (quote!(#a[#k]), Prec::Atom)
            }
            Node::Binary(op, a, b) => {
                // Left-associative: the right operand must bind tighter than the operator, so
                // `a - (b - c)` and `a / (b * c)` keep their parentheses.
                let (prec, tight) = match op {
                    Op2::Add | Op2::Sub => (Prec::Sum, Prec::Product),
                    Op2::Mul | Op2::Div => (Prec::Product, Prec::Prefix),
                };
                // A constant term (canonically the left operand) prints last, and a negative one
                // as a subtraction: `c + x` is `x + c` and `x + (-c)` is `x - c` exactly in IEEE
                // arithmetic, so this spelling computes the same bits as the node.
                if op == Op2::Add
                    && let Some(c) = self.g.const_value(a)
                {
                    let x = self.operand(b, Prec::Sum);
                    let lit = Literal::f64_unsuffixed(c.abs());
                    let t = if c < 0.0 {
                        quote!(#x - #lit)
                    } else {
                        quote!(#x + #lit)
                    };
                    return (t, prec);
                }
                // `x + (-c) y` prints as `x - c y` (negation is exact, so same bits).
                if op == Op2::Add {
                    let negated_term = |t: ExprId| match self.g.node(t) {
                        Node::Binary(Op2::Mul, c, y) if !self.temp_names.contains_key(&t) => {
                            self.g.const_value(c).filter(|&c| c < 0.0).map(|c| (c, y))
                        }
                        _ => None,
                    };
                    let split = match (negated_term(a), negated_term(b)) {
                        (_, Some(t)) => Some((a, t)),
                        (Some(t), None) => Some((b, t)),
                        (None, None) => None,
                    };
                    if let Some((x, (c, y))) = split {
                        let x = self.operand(x, Prec::Sum);
                        let lit = Literal::f64_unsuffixed(-c);
                        let y = self.operand(y, Prec::Prefix);
                        return (quote!(#x - #lit * #y), prec);
                    }
                }
                let l = self.operand(a, prec);
                let r = self.operand(b, tight);
                let t = match op {
                    Op2::Add => quote!(#l + #r),
                    Op2::Sub => quote!(#l - #r),
                    Op2::Mul => quote!(#l * #r),
                    Op2::Div => quote!(#l / #r),
                };
                (t, prec)
            }
            Node::Unary(Op1::Neg, a) => {
                let x = self.operand(a, Prec::Prefix);
                (quote!(-#x), Prec::Prefix)
            }
            Node::Unary(op, a) => {
                let x = self.operand(a, Prec::Atom);
                let t = match op {
                    Op1::Sin => quote!(#x.sin()),
                    Op1::Cos => quote!(#x.cos()),
                    Op1::Sqrt => quote!(#x.sqrt()),
                    Op1::Tanh => quote!(#x.tanh()),
                    Op1::Exp => quote!(#x.exp()),
                    Op1::Neg => unreachable!("handled above"),
                };
                (t, Prec::Atom)
            }
            Node::Powi(a, n) => {
                let x = self.operand(a, Prec::Atom);
                let m = Literal::u32_unsuffixed(n.unsigned_abs());
                let t = if n < 0 {
                    quote!(#x.powi(-#m))
                } else {
                    quote!(#x.powi(#m))
                };
                (t, Prec::Atom)
            }
        }
    }
}
