//! Descriptions of a generated robot model that generated code exposes as constants (so tests
//! and tools can relate it to the full model without parsing the spec again).

/// Inertial of a reduced-model body, in its (MuJoCo) body frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BodyInertial {
    pub name: &'static str,
    pub mass: f64,
    /// Centre of mass, body frame.
    pub com: [f64; 3],
    /// About the centre of mass, body axes: [ixx, iyy, izz, ixy, ixz, iyz].
    pub inertia: [f64; 6],
    /// Full-model bodies lumped into this one (with how, for people).
    pub merged: &'static [&'static str],
}

/// A point fixed in a body.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PointDef {
    pub name: &'static str,
    pub body: &'static str,
    pub pos: [f64; 3],
}

/// Loop closure `|p_b - p_a| - length = 0` between points of two bodies.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DistanceLoop {
    pub name: &'static str,
    pub body_a: &'static str,
    pub pos_a: [f64; 3],
    pub body_b: &'static str,
    pub pos_b: [f64; 3],
    pub length: f64,
}

/// A hinge of the reduced model: limits and passive parameters, radians.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointDef {
    pub name: &'static str,
    pub range: [f64; 2],
    pub damping: f64,
    pub armature: f64,
    pub stiffness: f64,
    pub springref: f64,
}

/// A motor: output torque `gear * ctrl` on velocity coordinate `dof`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ActuatorDef {
    pub name: &'static str,
    pub joint: &'static str,
    pub dof: usize,
    pub gear: f64,
    /// Output-side torque range, N m (ctrl range times gear).
    pub torque_range: [f64; 2],
}
