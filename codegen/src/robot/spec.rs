//! The reduced robot spec (`specs/robot/<name>.toml`): a kinematic tree of rigid bodies with
//! hinge joints under one floating base, lumped inertials, named points and distance loops.
//!
//! Written by the MJCF importer ([`super::mjcf`]) and read by the dynamics generator. Every
//! frame convention is MuJoCo's, so kept bodies have exactly MuJoCo's body frames:
//! - a body's frame is `pos`, `quat` (w, x, y, z) in its parent's frame at joint angle `ref`;
//! - a hinge rotates the body by `q - ref` about `axis` (body frame) through `joint_pos`;
//! - the root has a free joint: q = [x y z qw qx qy qz], v = [world linear velocity of the
//!   root origin, root angular velocity in the root frame].
//!
//! Angles are radians here (MJCF's degrees are converted on import).

use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotSpec {
    pub name: String,
    /// MJCF the spec was imported from (workspace-relative) and its sha256.
    pub source: String,
    pub source_sha256: String,
    pub gravity: [f64; 3],
    /// Root first, then every body after its parent (depth-first, MJCF order).
    pub body: Vec<Body>,
    #[serde(default)]
    pub point: Vec<Point>,
    #[serde(default)]
    pub distance: Vec<DistanceLoop>,
    /// Motors, in the model's actuator order.
    #[serde(default)]
    pub actuator: Vec<Actuator>,
    /// The import's keyframe in reduced coordinates (the full model's qpos of the kept joints).
    #[serde(default)]
    pub keyframe: Option<Keyframe>,
}

/// A named configuration, `nq` values (root position, root quaternion, hinges).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Keyframe {
    pub name: String,
    pub q: Vec<f64>,
}

/// A motor driving a kept hinge: output torque = gear * ctrl, ctrl within `ctrl_range`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Actuator {
    pub name: String,
    pub joint: String,
    pub gear: f64,
    pub ctrl_range: [f64; 2],
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Body {
    pub name: String,
    /// Empty for the root (floating base).
    pub parent: String,
    pub pos: [f64; 3],
    pub quat: [f64; 4],
    pub mass: f64,
    /// Centre of mass in the body frame.
    pub com: [f64; 3],
    /// About the centre of mass, body-frame axes: [ixx, iyy, izz, ixy, ixz, iyz].
    pub inertia: [f64; 6],
    /// Full-model bodies whose inertials were lumped into this one, and how.
    #[serde(default)]
    pub merged: Vec<String>,
    /// The hinge between parent and body; none for the root.
    pub joint: Option<Joint>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Joint {
    pub name: String,
    pub axis: [f64; 3],
    pub joint_pos: [f64; 3],
    #[serde(rename = "ref")]
    pub reference: f64,
    pub range: [f64; 2],
    pub damping: f64,
    pub armature: f64,
    pub stiffness: f64,
    pub springref: f64,
    /// Provenance of values that are not the MJCF joint's own (e.g. reflected damping).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub notes: Vec<String>,
}

/// A named point fixed in a body (contact points).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Point {
    pub name: String,
    pub body: String,
    pub pos: [f64; 3],
}

/// `|p_b - p_a| = length`: a massless rod between two bodies (a loop closure).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DistanceLoop {
    pub name: String,
    pub body_a: String,
    pub pos_a: [f64; 3],
    pub body_b: String,
    pub pos_b: [f64; 3],
    pub length: f64,
}

/// Structural problems of a spec, found before anything is generated.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RobotSpecError {
    #[error("{file}: {message}")]
    Parse { file: String, message: String },
    #[error("{file}: {message}")]
    Invalid { file: String, message: String },
}

impl RobotSpec {
    pub fn parse(text: &str, file: &str) -> Result<Self, RobotSpecError> {
        let spec: RobotSpec = toml::from_str(text).map_err(|e| RobotSpecError::Parse {
            file: file.to_string(),
            message: e.to_string(),
        })?;
        spec.validate().map_err(|message| RobotSpecError::Invalid {
            file: file.to_string(),
            message,
        })?;
        Ok(spec)
    }

    /// Tree order, unique names, resolvable references, physical inertials, finite numbers.
    pub fn validate(&self) -> Result<(), String> {
        let Some(root) = self.body.first() else {
            return Err("no bodies".into());
        };
        if !root.parent.is_empty() || root.joint.is_some() {
            return Err(format!(
                "the first body ({}) must be the floating root: parent \"\" and no joint",
                root.name
            ));
        }
        for (k, b) in self.body.iter().enumerate() {
            if self.body[..k].iter().any(|o| o.name == b.name) {
                return Err(format!("body `{}` is defined twice", b.name));
            }
            if k > 0 {
                if !self.body[..k].iter().any(|o| o.name == b.parent) {
                    return Err(format!(
                        "body `{}`: parent `{}` is not defined before it",
                        b.name, b.parent
                    ));
                }
                let Some(j) = &b.joint else {
                    return Err(format!(
                        "body `{}` has no joint (fixed bodies must be merged into their parent)",
                        b.name
                    ));
                };
                let n = norm(&j.axis);
                if (n - 1.0).abs() > 1e-9 {
                    return Err(format!(
                        "joint `{}`: axis is not a unit vector ({n})",
                        j.name
                    ));
                }
                if j.range[0]
                    .partial_cmp(&j.range[1])
                    .is_none_or(|o| o.is_gt())
                    || j.damping < 0.0
                    || j.armature < 0.0
                    || j.stiffness < 0.0
                {
                    return Err(format!(
                        "joint `{}`: needs range lo <= hi and damping, armature, stiffness >= 0",
                        j.name
                    ));
                }
            }
            let nq = norm(&b.quat);
            if (nq - 1.0).abs() > 1e-9 {
                return Err(format!(
                    "body `{}`: quat is not a unit quaternion ({nq})",
                    b.name
                ));
            }
            if b.mass.is_nan() || b.mass <= 0.0 {
                return Err(format!("body `{}`: mass must be positive", b.name));
            }
            let [ixx, iyy, izz, ..] = b.inertia;
            if !(ixx > 0.0 && iyy > 0.0 && izz > 0.0)
                || ixx + iyy < izz * (1.0 - 1e-9)
                || iyy + izz < ixx * (1.0 - 1e-9)
                || izz + ixx < iyy * (1.0 - 1e-9)
            {
                return Err(format!(
                    "body `{}`: inertia violates positivity or the triangle inequality",
                    b.name
                ));
            }
            let all = b
                .pos
                .iter()
                .chain(&b.quat)
                .chain(&b.com)
                .chain(&b.inertia)
                .chain(std::iter::once(&b.mass));
            if all.clone().any(|x| !x.is_finite()) {
                return Err(format!("body `{}`: non-finite number", b.name));
            }
        }
        let has = |n: &str| self.body.iter().any(|b| b.name == n);
        for p in &self.point {
            if !has(&p.body) {
                return Err(format!("point `{}`: unknown body `{}`", p.name, p.body));
            }
        }
        for d in &self.distance {
            if !has(&d.body_a) || !has(&d.body_b) {
                return Err(format!("distance `{}`: unknown body", d.name));
            }
            if d.length.is_nan() || d.length <= 0.0 {
                return Err(format!("distance `{}`: length must be positive", d.name));
            }
        }
        for a in &self.actuator {
            if !self
                .body
                .iter()
                .any(|b| b.joint.as_ref().is_some_and(|j| j.name == a.joint))
            {
                return Err(format!("actuator `{}`: no hinge `{}`", a.name, a.joint));
            }
            if !(a.gear.is_finite() && a.gear != 0.0)
                || a.ctrl_range[0]
                    .partial_cmp(&a.ctrl_range[1])
                    .is_none_or(|o| o.is_gt())
            {
                return Err(format!(
                    "actuator `{}`: needs a finite nonzero gear and lo <= hi",
                    a.name
                ));
            }
        }
        if let Some(k) = &self.keyframe
            && (k.q.len() != self.nq() || k.q.iter().any(|x| !x.is_finite()))
        {
            return Err(format!(
                "keyframe `{}`: needs {} finite values, found {}",
                k.name,
                self.nq(),
                k.q.len()
            ));
        }
        if self.gravity.iter().any(|g| !g.is_finite()) {
            return Err("gravity must be finite".into());
        }
        Ok(())
    }

    /// Index of a body by name.
    pub fn body_index(&self, name: &str) -> Option<usize> {
        self.body.iter().position(|b| b.name == name)
    }

    /// Number of configuration coordinates (7 for the free root + one per hinge).
    pub fn nq(&self) -> usize {
        7 + self.body.len() - 1
    }

    /// Velocity index of the hinge called `joint`.
    pub fn dof_of_joint(&self, joint: &str) -> Option<usize> {
        self.body
            .iter()
            .skip(1)
            .position(|b| b.joint.as_ref().is_some_and(|j| j.name == joint))
            .map(|k| 6 + k)
    }

    /// Number of velocity coordinates (6 + one per hinge).
    pub fn nv(&self) -> usize {
        6 + self.body.len() - 1
    }
}

fn norm(v: &[f64]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}
