//! Reference interpreter: evaluates outputs with the same `f64` operations the emitted code
//! performs, so the two agree bitwise (tests rely on this).

use super::{ExprId, Graph, Node, Op1, Op2, reachable};

/// Values of `outputs` with variable `k` set to `vars[k]` (creation order, see
/// [`Graph::var_index`]). Panics if `vars` has fewer entries than a reachable variable needs.
pub fn eval(g: &Graph, outputs: &[ExprId], vars: &[f64]) -> Vec<f64> {
    let mut val = vec![f64::NAN; g.len()];
    for id in reachable(g, outputs) {
        let v = |x: ExprId| val[x.index()];
        val[id.index()] = match g.node(id) {
            Node::Const(bits) => f64::from_bits(bits),
            Node::Var(k) => vars[k as usize],
            Node::Unary(op, a) => {
                let a = v(a);
                match op {
                    Op1::Neg => -a,
                    Op1::Sin => a.sin(),
                    Op1::Cos => a.cos(),
                    Op1::Sqrt => a.sqrt(),
                    Op1::Tanh => a.tanh(),
                    Op1::Exp => a.exp(),
                }
            }
            Node::Binary(op, a, b) => {
                let (a, b) = (v(a), v(b));
                match op {
                    Op2::Add => a + b,
                    Op2::Sub => a - b,
                    Op2::Mul => a * b,
                    Op2::Div => a / b,
                }
            }
            Node::Powi(a, n) => v(a).powi(n),
        };
    }
    outputs.iter().map(|o| val[o.index()]).collect()
}
