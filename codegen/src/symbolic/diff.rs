//! Differentiation over the DAG; results are new expressions in the same graph.
//!
//! Forward mode pushes one tangent through the graph in ascending id order (topological, see the
//! module invariants) and gives a directional derivative: for outputs `f(x)` and tangents `v`
//! it builds `J_f(x) v`. J-dot-qdot of a point `p(q)` is two of these: `v = forward(p, q -> qd)`
//! is the point velocity `J(q) qd`, and `forward(v, q -> qd)` (with `qd` held constant, i.e. no
//! tangent for `qd`) is `(d/dt J(q)) qd`.
//!
//! Reverse mode sweeps adjoints in descending id order from one scalar output, so every node's
//! adjoint is complete before it is propagated to its operands; a Jacobian is one sweep per
//! output row. Adjoints accumulate in a fixed order, so the built expressions are deterministic.

use super::{ExprId, Graph, Node, Op1, Op2, reachable};
use std::collections::BTreeMap;

/// Panics unless `id` is a variable of `g` (differentiation is with respect to variables only).
fn expect_var(g: &Graph, id: ExprId) {
    assert!(
        g.var_index(id).is_some(),
        "differentiation is with respect to variables only; node {id:?} is {:?}",
        g.node(id)
    );
}

/// Directional derivatives of `outputs` along `tangents` (pairs of variable and the expression of
/// its tangent; variables not listed have tangent zero). Panics if a key is not a variable.
pub fn forward(g: &mut Graph, outputs: &[ExprId], tangents: &[(ExprId, ExprId)]) -> Vec<ExprId> {
    let mut seed = BTreeMap::new();
    for &(v, t) in tangents {
        expect_var(g, v);
        seed.insert(v, t);
    }
    let zero = g.zero();
    // dot[i] is the tangent of node i; only reachable nodes are filled before they are read.
    let mut dot = vec![zero; g.len()];
    for id in reachable(g, outputs) {
        let d = |x: ExprId| dot[x.index()];
        let out = match g.node(id) {
            Node::Const(_) => zero,
            Node::Var(_) => seed.get(&id).copied().unwrap_or(zero),
            // A zero tangent stays zero without building the partial derivative.
            n if n.children().all(|c| d(c) == zero) => zero,
            Node::Binary(op, a, b) => {
                let (da, db) = (d(a), d(b));
                match op {
                    Op2::Add => g.add(da, db),
                    Op2::Sub => g.sub(da, db),
                    Op2::Mul => {
                        let l = g.mul(da, b);
                        let r = g.mul(a, db);
                        g.add(l, r)
                    }
                    // d(a/b) = (da - (a/b) db) / b, reusing the quotient node itself.
                    Op2::Div => {
                        let q = g.mul(id, db);
                        let n = g.sub(da, q);
                        g.div(n, b)
                    }
                }
            }
            Node::Unary(op, a) => {
                let p = partial1(g, id, op, a);
                g.mul(p, d(a))
            }
            Node::Powi(a, n) => {
                let p = partial_powi(g, a, n);
                g.mul(p, d(a))
            }
        };
        dot[id.index()] = out;
    }
    outputs.iter().map(|o| dot[o.index()]).collect()
}

/// `d f / d a` for the unary node `id = f(a)`.
fn partial1(g: &mut Graph, id: ExprId, op: Op1, a: ExprId) -> ExprId {
    match op {
        Op1::Neg => g.constant(-1.0),
        Op1::Sin => g.cos(a),
        Op1::Cos => {
            let s = g.sin(a);
            g.neg(s)
        }
        // d sqrt(a) = 1 / (2 sqrt(a))
        Op1::Sqrt => {
            let two = g.constant(2.0);
            let den = g.mul(two, id);
            let one = g.one();
            g.div(one, den)
        }
        // d tanh(a) = 1 - tanh(a)^2
        Op1::Tanh => {
            let one = g.one();
            let sq = g.powi(id, 2);
            g.sub(one, sq)
        }
        Op1::Exp => id,
    }
}

/// `d a^n / d a = n a^(n-1)`.
fn partial_powi(g: &mut Graph, a: ExprId, n: i32) -> ExprId {
    let c = g.constant(f64::from(n));
    let p = g.powi(a, n - 1);
    g.mul(c, p)
}

/// Gradient of the scalar `output` with respect to the variables `wrt` (reverse mode).
/// Panics if an entry of `wrt` is not a variable.
pub fn gradient(g: &mut Graph, output: ExprId, wrt: &[ExprId]) -> Vec<ExprId> {
    for &v in wrt {
        expect_var(g, v);
    }
    // adj[i]: accumulated adjoint of node i (None = zero so far).
    let mut adj: Vec<Option<ExprId>> = vec![None; g.len()];
    adj[output.index()] = Some(g.one());
    for id in reachable(g, &[output]).into_iter().rev() {
        let Some(w) = adj[id.index()] else { continue };
        match g.node(id) {
            Node::Const(_) | Node::Var(_) => {}
            Node::Binary(op, a, b) => match op {
                Op2::Add => {
                    acc(g, &mut adj, a, w);
                    acc(g, &mut adj, b, w);
                }
                Op2::Sub => {
                    acc(g, &mut adj, a, w);
                    let nw = g.neg(w);
                    acc(g, &mut adj, b, nw);
                }
                Op2::Mul => {
                    let wa = g.mul(w, b);
                    acc(g, &mut adj, a, wa);
                    let wb = g.mul(w, a);
                    acc(g, &mut adj, b, wb);
                }
                // d(a/b)/da = 1/b, d(a/b)/db = -(a/b)/b: both share w/b.
                Op2::Div => {
                    let wb = g.div(w, b);
                    acc(g, &mut adj, a, wb);
                    let m = g.mul(wb, id);
                    let nm = g.neg(m);
                    acc(g, &mut adj, b, nm);
                }
            },
            Node::Unary(op, a) => {
                let p = partial1(g, id, op, a);
                let c = g.mul(w, p);
                acc(g, &mut adj, a, c);
            }
            Node::Powi(a, n) => {
                let p = partial_powi(g, a, n);
                let c = g.mul(w, p);
                acc(g, &mut adj, a, c);
            }
        }
    }
    let zero = g.zero();
    wrt.iter()
        .map(|v| adj.get(v.index()).copied().flatten().unwrap_or(zero))
        .collect()
}

/// Adds the contribution `c` to the adjoint of `x`.
fn acc(g: &mut Graph, adj: &mut [Option<ExprId>], x: ExprId, c: ExprId) {
    adj[x.index()] = Some(match adj[x.index()] {
        None => c,
        Some(p) => g.add(p, c),
    });
}

/// Jacobian of `outputs` with respect to `wrt` by reverse mode: `J[i][j] = d outputs[i] / d wrt[j]`.
pub fn jacobian(g: &mut Graph, outputs: &[ExprId], wrt: &[ExprId]) -> Vec<Vec<ExprId>> {
    outputs.iter().map(|&f| gradient(g, f, wrt)).collect()
}

/// The same Jacobian by forward mode, one unit tangent per column (for cross-checks, and cheaper
/// when there are fewer inputs than outputs).
pub fn jacobian_forward(g: &mut Graph, outputs: &[ExprId], wrt: &[ExprId]) -> Vec<Vec<ExprId>> {
    let one = g.one();
    let cols: Vec<Vec<ExprId>> = wrt
        .iter()
        .map(|&v| forward(g, outputs, &[(v, one)]))
        .collect();
    (0..outputs.len())
        .map(|i| cols.iter().map(|c| c[i]).collect())
        .collect()
}
