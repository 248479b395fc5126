//! The project's own symbolic engine: scalar expressions as a hash-consed DAG, differentiated in
//! forward and reverse mode and emitted as straight-line Rust over fixed-size arrays.
//!
//! Pieces:
//! - [`Graph`]: an append-only arena of [`Node`]s addressed by [`ExprId`]. Builders (`add`, `mul`,
//!   `sin`, ...) fold constants, apply trivial identities and put commutative operands in a
//!   canonical order before interning, so structurally equal expressions get one id (hash-consing
//!   = common-subexpression elimination by construction).
//! - [`diff`]: directional derivatives (forward mode; J-dot-qdot is a directional derivative of
//!   `J(q) qd` along `qd`) and gradients / Jacobians by adjoint accumulation (reverse mode). Both
//!   build new expressions in the same graph.
//! - [`mod@schedule`]: for a set of outputs, the reachable nodes in topological order and which of
//!   them get a `let` temporary (shared, expensive or large ones).
//! - [`emit`]: a `pub fn` as a `proc_macro2::TokenStream`, formatted by the caller with
//!   `crate::emit::format_file`.
//! - [`mod@eval`]: a reference interpreter, for tests.
//!
//! Invariants of the graph:
//! - every child id is smaller than its parent's id (children exist before a node is built), so
//!   ascending id order is a topological order and every pass is a single loop, no recursion;
//! - no two nodes are structurally equal (the intern table maps each node to its only id);
//! - constants are stored by bit pattern with `-0.0` normalised to `0.0`; non-finite constants
//!   can arise from folding (`1/0`) and are rejected at emission, never silently emitted.
//!
//! Simplifications assume finite arithmetic: `x * 0 -> 0`, `0 / x -> 0`, `x - x -> 0` and
//! `x / x -> 1` are wrong only when `x` is infinite or NaN (or `x = 0` for the last), which the
//! kinematics and dynamics this engine is for never produce. Rewrites that would change rounding
//! are limited to merging constant factors (`c1 * (c2 * x) -> (c1 c2) * x`) and nested powers.

pub mod casadi;
pub mod diff;
pub mod emit;
pub mod eval;
pub mod schedule;

#[cfg(test)]
mod tests;

pub use casadi::casadi_script;
pub use diff::{forward, gradient, jacobian, jacobian_forward};
pub use emit::{Arg, EmitError, emit_fn, emit_function};
pub use eval::eval;
pub use schedule::{Schedule, dag_size, reachable, schedule, tree_size};

use std::collections::HashMap;

/// Handle of a node in a [`Graph`]. Only meaningful for the graph that created it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct ExprId(u32);

impl ExprId {
    /// Position in the arena (also its rank in topological order).
    pub fn index(self) -> usize {
        self.0 as usize
    }
}

/// Unary operations.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Op1 {
    Neg,
    Sin,
    Cos,
    Sqrt,
    Tanh,
    Exp,
}

/// Binary operations. `Add` and `Mul` are commutative: their operands are stored in canonical
/// order (a constant first, otherwise the smaller id first).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Op2 {
    Add,
    Sub,
    Mul,
    Div,
}

/// One node of the DAG.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Node {
    /// Bit pattern of an `f64` (`-0.0` normalised to `0.0`); see [`Graph::const_value`].
    Const(u64),
    /// The `k`-th variable of the graph, in creation order (see [`Graph::var`]).
    Var(u32),
    Unary(Op1, ExprId),
    Binary(Op2, ExprId, ExprId),
    /// Integer power `x^n`, evaluated with `f64::powi`.
    Powi(ExprId, i32),
}

impl Node {
    /// Operands, in order (0, 1 or 2 of them).
    pub fn children(&self) -> impl Iterator<Item = ExprId> {
        let (a, b) = match *self {
            Node::Const(_) | Node::Var(_) => (None, None),
            Node::Unary(_, a) | Node::Powi(a, _) => (Some(a), None),
            Node::Binary(_, a, b) => (Some(a), Some(b)),
        };
        a.into_iter().chain(b)
    }

    /// Constants and variables.
    pub fn is_leaf(&self) -> bool {
        matches!(self, Node::Const(_) | Node::Var(_))
    }
}

/// Arena of hash-consed expression nodes. See the module docs for its invariants.
#[derive(Debug, Clone, Default)]
pub struct Graph {
    nodes: Vec<Node>,
    /// Intern table: only looked up, never iterated, so it cannot leak an order into output.
    interned: HashMap<Node, ExprId>,
    var_names: Vec<String>,
    var_ids: Vec<ExprId>,
    var_by_name: HashMap<String, ExprId>,
}

impl Graph {
    pub fn new() -> Self {
        Self::default()
    }

    /// Number of nodes ever built (reachable from some output or not).
    pub fn len(&self) -> usize {
        self.nodes.len()
    }

    pub fn is_empty(&self) -> bool {
        self.nodes.is_empty()
    }

    pub fn node(&self, id: ExprId) -> Node {
        self.nodes[id.index()]
    }

    /// The value of a constant node.
    pub fn const_value(&self, id: ExprId) -> Option<f64> {
        match self.node(id) {
            Node::Const(bits) => Some(f64::from_bits(bits)),
            _ => None,
        }
    }

    /// Number of variables; variable `k` reads `vars[k]` in [`eval()`].
    pub fn num_vars(&self) -> usize {
        self.var_ids.len()
    }

    /// Index of a variable node in creation order, `None` for other nodes.
    pub fn var_index(&self, id: ExprId) -> Option<usize> {
        match self.node(id) {
            Node::Var(k) => Some(k as usize),
            _ => None,
        }
    }

    /// Name of variable `k` (used in error messages).
    pub fn var_name(&self, k: usize) -> &str {
        &self.var_names[k]
    }

    fn intern(&mut self, n: Node) -> ExprId {
        if let Some(&id) = self.interned.get(&n) {
            return id;
        }
        debug_assert!(n.children().all(|c| c.index() < self.nodes.len()));
        let id = ExprId(u32::try_from(self.nodes.len()).expect("more than 2^32 nodes"));
        self.nodes.push(n);
        self.interned.insert(n, id);
        id
    }

    /// A constant. `-0.0` becomes `0.0`; NaN and infinities are kept (emission rejects them).
    pub fn constant(&mut self, c: f64) -> ExprId {
        let c = if c == 0.0 { 0.0 } else { c };
        self.intern(Node::Const(c.to_bits()))
    }

    pub fn zero(&mut self) -> ExprId {
        self.constant(0.0)
    }

    pub fn one(&mut self) -> ExprId {
        self.constant(1.0)
    }

    /// The variable called `name`; the same name always gives the same node.
    pub fn var(&mut self, name: &str) -> ExprId {
        if let Some(&id) = self.var_by_name.get(name) {
            return id;
        }
        let k = u32::try_from(self.var_ids.len()).expect("more than 2^32 variables");
        let id = self.intern(Node::Var(k));
        self.var_names.push(name.to_string());
        self.var_ids.push(id);
        self.var_by_name.insert(name.to_string(), id);
        id
    }

    /// Variables `prefix[0] .. prefix[n-1]`, e.g. the generalized coordinates `q`.
    pub fn vars(&mut self, prefix: &str, n: usize) -> Vec<ExprId> {
        (0..n)
            .map(|k| self.var(&format!("{prefix}[{k}]")))
            .collect()
    }

    /// Canonical order of commutative operands: a constant first, then by id.
    fn ordered(&self, a: ExprId, b: ExprId) -> (ExprId, ExprId) {
        let key = |x: ExprId| (self.const_value(x).is_none(), x);
        if key(a) <= key(b) { (a, b) } else { (b, a) }
    }

    fn unary_node(&self, id: ExprId, op: Op1) -> Option<ExprId> {
        match self.node(id) {
            Node::Unary(o, x) if o == op => Some(x),
            _ => None,
        }
    }

    fn neg_of(&self, id: ExprId) -> Option<ExprId> {
        self.unary_node(id, Op1::Neg)
    }

    pub fn add(&mut self, a: ExprId, b: ExprId) -> ExprId {
        match (self.const_value(a), self.const_value(b)) {
            (Some(x), Some(y)) => return self.constant(x + y),
            (Some(0.0), _) => return b,
            (_, Some(0.0)) => return a,
            _ => {}
        }
        if let Some(y) = self.neg_of(b) {
            return self.sub(a, y);
        }
        if let Some(x) = self.neg_of(a) {
            return self.sub(b, x);
        }
        if a == b {
            let two = self.constant(2.0);
            return self.mul(two, a);
        }
        let (a, b) = self.ordered(a, b);
        self.intern(Node::Binary(Op2::Add, a, b))
    }

    pub fn sub(&mut self, a: ExprId, b: ExprId) -> ExprId {
        match (self.const_value(a), self.const_value(b)) {
            (Some(x), Some(y)) => return self.constant(x - y),
            (_, Some(0.0)) => return a,
            (Some(0.0), _) => return self.neg(b),
            // `a - c` is stored as `a + (-c)` (exact in IEEE arithmetic) so that both spellings
            // share a node; emission prints it back as a subtraction.
            (_, Some(y)) => {
                let c = self.constant(-y);
                return self.add(a, c);
            }
            _ => {}
        }
        if a == b {
            return self.zero();
        }
        if let Some(y) = self.neg_of(b) {
            return self.add(a, y);
        }
        if let Some(x) = self.neg_of(a) {
            // -x - b = -(x + b)
            let s = self.add(x, b);
            return self.neg(s);
        }
        self.intern(Node::Binary(Op2::Sub, a, b))
    }

    pub fn mul(&mut self, a: ExprId, b: ExprId) -> ExprId {
        let (a, b) = self.ordered(a, b);
        if let Some(x) = self.const_value(a) {
            if let Some(y) = self.const_value(b) {
                return self.constant(x * y);
            }
            if x == 0.0 {
                return a;
            }
            if x == 1.0 {
                return b;
            }
            if x == -1.0 {
                return self.neg(b);
            }
            // c1 * (c2 * y) -> (c1 c2) * y
            if let Node::Binary(Op2::Mul, c2, y) = self.node(b)
                && let Some(c2) = self.const_value(c2)
            {
                let c = self.constant(x * c2);
                return self.mul(c, y);
            }
        }
        // Negations move outwards: (-x) y = -(x y); (-x)(-y) = x y.
        match (self.neg_of(a), self.neg_of(b)) {
            (Some(x), Some(y)) => return self.mul(x, y),
            (Some(x), None) => {
                let m = self.mul(x, b);
                return self.neg(m);
            }
            (None, Some(y)) => {
                let m = self.mul(a, y);
                return self.neg(m);
            }
            (None, None) => {}
        }
        if a == b {
            return self.powi(a, 2);
        }
        self.intern(Node::Binary(Op2::Mul, a, b))
    }

    pub fn div(&mut self, a: ExprId, b: ExprId) -> ExprId {
        match (self.const_value(a), self.const_value(b)) {
            (Some(x), Some(y)) => return self.constant(x / y),
            (Some(0.0), _) => return a,
            (_, Some(1.0)) => return a,
            (_, Some(-1.0)) => return self.neg(a),
            _ => {}
        }
        if a == b {
            return self.one();
        }
        match (self.neg_of(a), self.neg_of(b)) {
            (Some(x), Some(y)) => return self.div(x, y),
            (Some(x), None) => {
                let d = self.div(x, b);
                return self.neg(d);
            }
            (None, Some(y)) => {
                let d = self.div(a, y);
                return self.neg(d);
            }
            (None, None) => {}
        }
        self.intern(Node::Binary(Op2::Div, a, b))
    }

    pub fn neg(&mut self, a: ExprId) -> ExprId {
        if let Some(x) = self.const_value(a) {
            return self.constant(-x);
        }
        match self.node(a) {
            Node::Unary(Op1::Neg, x) => x,
            Node::Binary(Op2::Sub, x, y) => self.sub(y, x),
            Node::Binary(Op2::Mul, c, y) if self.const_value(c).is_some() => {
                let c = self.neg(c);
                self.mul(c, y)
            }
            _ => self.intern(Node::Unary(Op1::Neg, a)),
        }
    }

    pub fn sin(&mut self, a: ExprId) -> ExprId {
        if let Some(x) = self.const_value(a) {
            return self.constant(x.sin());
        }
        if let Some(x) = self.neg_of(a) {
            let s = self.sin(x);
            return self.neg(s);
        }
        self.intern(Node::Unary(Op1::Sin, a))
    }

    pub fn cos(&mut self, a: ExprId) -> ExprId {
        if let Some(x) = self.const_value(a) {
            return self.constant(x.cos());
        }
        if let Some(x) = self.neg_of(a) {
            return self.cos(x);
        }
        self.intern(Node::Unary(Op1::Cos, a))
    }

    pub fn sqrt(&mut self, a: ExprId) -> ExprId {
        if let Some(x) = self.const_value(a) {
            return self.constant(x.sqrt());
        }
        self.intern(Node::Unary(Op1::Sqrt, a))
    }

    pub fn tanh(&mut self, a: ExprId) -> ExprId {
        if let Some(x) = self.const_value(a) {
            return self.constant(x.tanh());
        }
        if let Some(x) = self.neg_of(a) {
            let t = self.tanh(x);
            return self.neg(t);
        }
        self.intern(Node::Unary(Op1::Tanh, a))
    }

    pub fn exp(&mut self, a: ExprId) -> ExprId {
        if let Some(x) = self.const_value(a) {
            return self.constant(x.exp());
        }
        self.intern(Node::Unary(Op1::Exp, a))
    }

    /// `a^n` for an integer `n` (meant for small `n`: squares in norms, `x^-1` in derivatives).
    pub fn powi(&mut self, a: ExprId, n: i32) -> ExprId {
        if n == 0 {
            return self.one();
        }
        if n == 1 {
            return a;
        }
        if let Some(x) = self.const_value(a) {
            return self.constant(x.powi(n));
        }
        match self.node(a) {
            Node::Powi(x, m) if m.checked_mul(n).is_some() => self.powi(x, m * n),
            Node::Unary(Op1::Neg, x) if n % 2 == 0 => self.powi(x, n),
            Node::Unary(Op1::Neg, x) => {
                let p = self.powi(x, n);
                self.neg(p)
            }
            _ => self.intern(Node::Powi(a, n)),
        }
    }

    /// Sum of terms, left to right (0 for none).
    pub fn sum(&mut self, terms: &[ExprId]) -> ExprId {
        let mut acc = self.zero();
        for &t in terms {
            acc = self.add(acc, t);
        }
        acc
    }

    /// Dot product `sum_k a[k] b[k]`; the slices must have equal length.
    pub fn dot(&mut self, a: &[ExprId], b: &[ExprId]) -> ExprId {
        assert_eq!(a.len(), b.len(), "dot of slices of different lengths");
        let mut acc = self.zero();
        for (&x, &y) in a.iter().zip(b) {
            let p = self.mul(x, y);
            acc = self.add(acc, p);
        }
        acc
    }
}
