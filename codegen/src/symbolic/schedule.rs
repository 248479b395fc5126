//! Which nodes a set of outputs needs, in what order, and which get a named temporary.
//!
//! Hash-consing already shares every common subexpression; this pass decides how the sharing is
//! spelled in straight-line code. A node gets a `let` temporary when it is
//! - used more than once (by reachable operations or as an output),
//! - a transcendental call (`sin`, `cos`, `sqrt`, `tanh`, `exp`), for readability, or
//! - its inlined expression would exceed [`MAX_INLINE_OPS`] operations (keeps lines short and
//!   expression nesting, hence recursion in emission, bounded).
//!
//! Everything else is inlined into its single user. Leaves (constants, variables) are never
//! temporaries.

use super::{ExprId, Graph, Node, Op1};

/// Largest number of operations inlined into one expression before a temporary is forced.
pub const MAX_INLINE_OPS: usize = 16;

/// Nodes reachable from `outputs` (leaves included), in ascending id = topological order.
pub fn reachable(g: &Graph, outputs: &[ExprId]) -> Vec<ExprId> {
    let mut seen = vec![false; g.len()];
    let mut stack: Vec<ExprId> = outputs.to_vec();
    while let Some(id) = stack.pop() {
        if !std::mem::replace(&mut seen[id.index()], true) {
            stack.extend(g.node(id).children());
        }
    }
    seen.iter()
        .enumerate()
        .filter(|&(_, &s)| s)
        .map(|(i, _)| ExprId(i as u32))
        .collect()
}

/// Distinct nodes needed by `outputs` (the DAG, i.e. after common-subexpression elimination).
pub fn dag_size(g: &Graph, outputs: &[ExprId]) -> usize {
    reachable(g, outputs).len()
}

/// Nodes the outputs would have as separate expression trees (no sharing at all, each output
/// counted on its own), saturating at `u128::MAX`.
pub fn tree_size(g: &Graph, outputs: &[ExprId]) -> u128 {
    let order = reachable(g, outputs);
    let mut size = vec![0u128; g.len()];
    for &id in &order {
        size[id.index()] = g
            .node(id)
            .children()
            .fold(1u128, |s, c| s.saturating_add(size[c.index()]));
    }
    outputs
        .iter()
        .fold(0u128, |s, o| s.saturating_add(size[o.index()]))
}

/// The evaluation plan for a set of outputs.
#[derive(Debug, Clone)]
pub struct Schedule {
    /// Reachable nodes, leaves included, in topological order.
    pub order: Vec<ExprId>,
    /// Nodes bound to temporaries, in topological order (the order of the `let`s).
    pub temps: Vec<ExprId>,
    is_temp: Vec<bool>,
}

impl Schedule {
    pub fn is_temp(&self, id: ExprId) -> bool {
        self.is_temp[id.index()]
    }

    /// Arithmetic operations and calls executed by the straight-line code (non-leaf nodes).
    pub fn num_ops(&self, g: &Graph) -> usize {
        self.order
            .iter()
            .filter(|&&id| !g.node(id).is_leaf())
            .count()
    }
}

fn is_call(n: Node) -> bool {
    matches!(
        n,
        Node::Unary(Op1::Sin | Op1::Cos | Op1::Sqrt | Op1::Tanh | Op1::Exp, _)
    )
}

/// Plans straight-line code for `outputs` (see the module docs for the temporary rule).
pub fn schedule(g: &Graph, outputs: &[ExprId]) -> Schedule {
    let order = reachable(g, outputs);
    let mut uses = vec![0u32; g.len()];
    for &o in outputs {
        uses[o.index()] += 1;
    }
    for &id in &order {
        for c in g.node(id).children() {
            uses[c.index()] += 1;
        }
    }
    let mut is_temp = vec![false; g.len()];
    // Operations the node's expression has when its non-temporary operands are inlined.
    let mut inline_ops = vec![0usize; g.len()];
    let mut temps = Vec::new();
    for &id in &order {
        let n = g.node(id);
        if n.is_leaf() {
            continue;
        }
        let ops = 1 + n
            .children()
            .map(|c| {
                if is_temp[c.index()] {
                    0
                } else {
                    inline_ops[c.index()]
                }
            })
            .sum::<usize>();
        inline_ops[id.index()] = ops;
        if uses[id.index()] > 1 || is_call(n) || ops > MAX_INLINE_OPS {
            is_temp[id.index()] = true;
            temps.push(id);
        }
    }
    Schedule {
        order,
        temps,
        is_temp,
    }
}
