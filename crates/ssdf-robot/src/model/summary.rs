//! The serialisable description of a robot (`ssdf robot info --json`).

use super::*;

impl RobotModel {
    /// A serialisable description (for `ssdf robot info --json`).
    pub fn summary(&self) -> RobotSummary {
        RobotSummary {
            name: self.name.clone(),
            root_link: self.links[self.root].name.clone(),
            dof: self.dof(),
            planning_group: self.group_joint_names().iter().map(|s| s.to_string()).collect(),
            tip_link: self.tip_link.map(|l| self.links[l].name.clone()),
            joints: self
                .joints
                .iter()
                .enumerate()
                .map(|(ji, j)| JointSummary {
                    name: j.name.clone(),
                    kind: j.kind,
                    parent: self.links[j.parent].name.clone(),
                    child: self.links[j.child].name.clone(),
                    limits: j.limits,
                    planning_bounds: j.planning_bounds(),
                    velocity_limit: j.velocity_limit,
                    in_group: self.group_index[ji].is_some(),
                    held_value: (self.group_index[ji].is_none() && j.kind != JointKind::Fixed)
                        .then_some(self.held_values[ji]),
                })
                .collect(),
            distance_links: self.distance_links.iter().map(|&l| self.links[l].name.clone()).collect(),
            links: self
                .links
                .iter()
                .map(|l| LinkSummary {
                    name: l.name.clone(),
                    shapes: l.shapes.iter().map(|s| s.geometry.kind_name().to_string()).collect(),
                    hull_vertices: l
                        .shapes
                        .iter()
                        .map(|s| match &s.geometry {
                            Geometry::ConvexMesh(h) => h.vertices.len(),
                            _ => 0,
                        })
                        .sum(),
                })
                .collect(),
            self_collision_pairs: self
                .self_collision_pairs
                .iter()
                .map(|&(a, b)| (self.links[a].name.clone(), self.links[b].name.clone()))
                .collect(),
        }
    }
}

/// Serialisable description of a robot model.
#[derive(Clone, Debug, Serialize)]
pub struct RobotSummary {
    /// Robot name.
    pub name: String,
    /// Root (base) link.
    pub root_link: String,
    /// Degrees of freedom of the planning group.
    pub dof: usize,
    /// Group joint names in order.
    pub planning_group: Vec<String>,
    /// IK tip link.
    pub tip_link: Option<String>,
    /// Every joint.
    pub joints: Vec<JointSummary>,
    /// The distance links.
    pub distance_links: Vec<String>,
    /// Every link with its shapes.
    pub links: Vec<LinkSummary>,
    /// Checked self-collision pairs.
    pub self_collision_pairs: Vec<(String, String)>,
}

/// One joint in a [`RobotSummary`].
#[derive(Clone, Debug, Serialize)]
pub struct JointSummary {
    /// Name.
    pub name: String,
    /// Kind.
    #[serde(rename = "type")]
    pub kind: JointKind,
    /// Parent link.
    pub parent: String,
    /// Child link.
    pub child: String,
    /// Limits, if any.
    pub limits: Option<JointLimits>,
    /// Bounds used for sampling/planning.
    pub planning_bounds: (f64, f64),
    /// Velocity limit.
    pub velocity_limit: Option<f64>,
    /// Whether the joint is in the planning group.
    pub in_group: bool,
    /// The held value of a joint outside the group.
    pub held_value: Option<f64>,
}

/// One link in a [`RobotSummary`].
#[derive(Clone, Debug, Serialize)]
pub struct LinkSummary {
    /// Name.
    pub name: String,
    /// Kinds of its shapes.
    pub shapes: Vec<String>,
    /// Total convex-hull vertices over its mesh shapes.
    pub hull_vertices: usize,
}
