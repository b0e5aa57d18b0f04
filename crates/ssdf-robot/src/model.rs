//! The kinematic tree, forward kinematics, Jacobians, signed distances and self-collision.

use std::collections::HashMap;

use nalgebra::{Isometry3, Matrix6xX, Point3, Translation3, Unit, UnitQuaternion, Vector3};
use rand::Rng;
use rayon::prelude::*;
use serde::Serialize;

use crate::clearance::ClearanceField;
use crate::geometry::{CollisionShape, Geometry};
use crate::RobotError;

/// Kind of a joint (URDF joint types; floating/planar/spherical joints are rejected at load).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum JointKind {
    /// Rotation about `axis`, with limits.
    Revolute,
    /// Rotation about `axis` without limits (sampled in [−π, π]).
    Continuous,
    /// Translation along `axis`, with limits.
    Prismatic,
    /// No motion.
    Fixed,
}

/// Largest |value| of a continuous joint (rad) a configuration may hold: any angle is reachable
/// within ±π, and a path between far-apart values (10³ rad) would need millions of checked
/// states.
pub const MAX_CONTINUOUS_RAD: f64 = 100.0;

/// Position limits of a joint (rad or m).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct JointLimits {
    /// Lower limit.
    pub lower: f64,
    /// Upper limit.
    pub upper: f64,
}

/// A joint of the kinematic tree.
#[derive(Clone, Debug)]
pub struct Joint {
    /// Joint name (unique).
    pub name: String,
    /// Joint kind.
    pub kind: JointKind,
    /// Index of the parent link.
    pub parent: usize,
    /// Index of the child link.
    pub child: usize,
    /// Pose of the joint frame in the parent link frame (URDF `<origin>`).
    pub parent_from_joint: Isometry3<f64>,
    /// Unit axis in the joint frame.
    pub axis: Unit<Vector3<f64>>,
    /// Position limits; `None` for continuous and fixed joints.
    pub limits: Option<JointLimits>,
    /// Velocity limit (rad/s or m/s), if given.
    pub velocity_limit: Option<f64>,
}

impl Joint {
    /// Bounds used for sampling and planning: the limits, [−π, π] for continuous joints, and
    /// [0, 0] for fixed joints.
    pub fn planning_bounds(&self) -> (f64, f64) {
        match (self.kind, self.limits) {
            (_, Some(l)) => (l.lower, l.upper),
            (JointKind::Continuous, None) => (-std::f64::consts::PI, std::f64::consts::PI),
            _ => (0.0, 0.0),
        }
    }

    /// Motion of the child frame relative to the joint frame for joint value `value`.
    #[inline]
    fn motion(&self, value: f64) -> Isometry3<f64> {
        match self.kind {
            JointKind::Revolute | JointKind::Continuous => {
                Isometry3::from_parts(Translation3::identity(), UnitQuaternion::from_axis_angle(&self.axis, value))
            }
            JointKind::Prismatic => {
                Isometry3::from_parts(Translation3::from(self.axis.into_inner() * value), UnitQuaternion::identity())
            }
            JointKind::Fixed => Isometry3::identity(),
        }
    }
}

/// A link: a frame and its collision geometry (the union of its shapes).
#[derive(Clone, Debug)]
pub struct Link {
    /// Link name (unique).
    pub name: String,
    /// Index of the joint whose child this link is (`None` for the root).
    pub parent_joint: Option<usize>,
    /// Collision shapes in the link frame; the link's geometry is their union.
    pub shapes: Vec<CollisionShape>,
}

/// Reusable buffer of link poses filled by [`RobotModel::fk`].
#[derive(Clone, Debug)]
pub struct LinkPoses {
    world_from_link: Vec<Isometry3<f64>>,
    joint_origin_in_world: Vec<Point3<f64>>,
    joint_axis_in_world: Vec<Vector3<f64>>,
    /// Per link, its shapes' bounding-sphere centres in the world (filled by FK).
    shape_centres_in_world: Vec<Vec<Point3<f64>>>,
    /// Per link, a sphere (world centre, radius m) enclosing all its shapes' bounding spheres.
    link_bounds_in_world: Vec<(Point3<f64>, f64)>,
}

impl LinkPoses {
    /// Pose of link `link` (index) in the world (= robot root) frame.
    #[inline]
    pub fn world_from_link(&self, link: usize) -> &Isometry3<f64> {
        &self.world_from_link[link]
    }

    /// All link poses, indexed like [`RobotModel::links`].
    pub fn all(&self) -> &[Isometry3<f64>] {
        &self.world_from_link
    }

    /// The bounding-sphere centres of link `link`'s shapes in the world (same order as
    /// [`Link::shapes`]; their radii are the shapes' `bounding_radius_m`).
    #[inline]
    pub fn shape_centres_in_world(&self, link: usize) -> &[Point3<f64>] {
        &self.shape_centres_in_world[link]
    }

    /// A sphere (world centre, radius in m) enclosing every shape of link `link` (radius 0 for
    /// a link without shapes).
    #[inline]
    pub fn link_bound_in_world(&self, link: usize) -> (Point3<f64>, f64) {
        self.link_bounds_in_world[link]
    }
}

/// Result of a full self-collision query.
#[derive(Clone, Debug, Default, Serialize)]
pub struct SelfCollisionReport {
    /// Colliding link pairs (names).
    pub colliding_pairs: Vec<(String, String)>,
}

/// The robot: kinematic tree, planning group, geometry. Immutable and `Sync`.
#[derive(Clone, Debug)]
pub struct RobotModel {
    pub(crate) name: String,
    pub(crate) links: Vec<Link>,
    /// Joints in topological order (a joint comes after the joint of its parent link).
    pub(crate) joints: Vec<Joint>,
    pub(crate) root: usize,
    pub(crate) group: Vec<usize>,
    /// For each joint, its index in the group.
    pub(crate) group_index: Vec<Option<usize>>,
    /// Value of every joint outside the group.
    pub(crate) held_values: Vec<f64>,
    pub(crate) distance_links: Vec<usize>,
    pub(crate) self_collision_pairs: Vec<(usize, usize)>,
    /// For each link, the group indices of the joints that move it.
    pub(crate) link_group_ancestors: Vec<Vec<usize>>,
    pub(crate) tip_link: Option<usize>,
    /// The tool's approach direction in the tip link's frame (unit): +x for the built-in Fetch's
    /// `wrist_roll_link` (towards the fingers), +z otherwise (the ROS tool-frame convention:
    /// Panda `fer_hand_tcp`, UR `tool0`).
    pub(crate) approach_axis_in_tip: [f64; 3],
    /// For each link, a sphere (centre in the link frame, radius in m) enclosing its shapes'
    /// bounding spheres: the centroid of their centres (radius 0 without shapes).
    pub(crate) link_bounds_in_link: Vec<(Point3<f64>, f64)>,
    /// For each link that no group joint moves (and that has shapes): the clearance field of its
    /// shapes' bounding spheres where it stands, and its bounding centre there (a pose buffer
    /// whose centre differs, e.g. one never passed through FK, takes the exact path).
    pub(crate) static_fields: Vec<Option<(ClearanceField, Point3<f64>)>>,
}

/// `axis` normalised, or `None` when it is not a finite vector of length above 1e-9 (the one
/// check of every approach axis: the robot's, a problem's, a planner setting's, a CLI flag's).
pub fn unit_axis(axis: [f64; 3]) -> Option<[f64; 3]> {
    let n = axis.iter().map(|v| v * v).sum::<f64>().sqrt();
    (n.is_finite() && n > 1e-9).then(|| axis.map(|v| v / n))
}

/// Cap of the static links' clearance fields (m): a moving link's bounding sphere up to this
/// radius is cleared of a static link by one lookup.
const STATIC_FIELD_CAP_M: f64 = 0.2;

/// The enclosing sphere of a link's shapes, in the link frame: the centroid of the shapes'
/// bounding centres and the farthest reach from it (plus 1e-12 m, so the world-frame sphere,
/// rounded differently, still encloses every shape).
fn link_bound_in_link(link: &Link) -> (Point3<f64>, f64) {
    if link.shapes.is_empty() {
        return (Point3::origin(), 0.0);
    }
    let sum = link.shapes.iter().fold(Vector3::zeros(), |s, sh| s + sh.bounding_centre_in_link.coords);
    let centre = Point3::from(sum / link.shapes.len() as f64);
    let radius = link
        .shapes
        .iter()
        .map(|sh| (sh.bounding_centre_in_link - centre).norm() + sh.bounding_radius_m)
        .fold(0.0, f64::max);
    (centre, radius + 1e-12)
}

/// Link and joint specification used to assemble a model.
pub(crate) struct JointSpec {
    pub name: String,
    pub kind: JointKind,
    pub parent: String,
    pub child: String,
    pub parent_from_joint: Isometry3<f64>,
    pub axis: Vector3<f64>,
    pub limits: Option<JointLimits>,
    pub velocity_limit: Option<f64>,
}

fn names<'a>(it: impl Iterator<Item = &'a str>) -> String {
    it.collect::<Vec<_>>().join(", ")
}

impl RobotModel {
    /// Assembles and validates a tree. The group defaults to all non-fixed joints in depth-first
    /// tree order; distance links default to every link with geometry; self-collision pairs to
    /// none (the caller decides).
    pub(crate) fn assemble(
        name: String,
        source_name: &str,
        links: Vec<(String, Vec<CollisionShape>)>,
        joint_specs: Vec<JointSpec>,
    ) -> Result<Self, RobotError> {
        let tree_err = |message: String| RobotError::Tree { source_name: source_name.to_string(), message };
        if links.is_empty() {
            return Err(tree_err("the robot has no links".into()));
        }
        let mut link_index = HashMap::new();
        for (i, (n, _)) in links.iter().enumerate() {
            if link_index.insert(n.clone(), i).is_some() {
                return Err(tree_err(format!("link '{n}' is defined twice")));
            }
        }
        let mut joint_names = HashMap::new();
        let mut parent_of: Vec<Option<usize>> = vec![None; links.len()];
        let mut children: Vec<Vec<usize>> = vec![Vec::new(); links.len()];
        for (ji, j) in joint_specs.iter().enumerate() {
            if joint_names.insert(j.name.clone(), ji).is_some() {
                return Err(tree_err(format!("joint '{}' is defined twice", j.name)));
            }
            let p = *link_index
                .get(&j.parent)
                .ok_or_else(|| tree_err(format!("joint '{}' names unknown parent link '{}'", j.name, j.parent)))?;
            let c = *link_index
                .get(&j.child)
                .ok_or_else(|| tree_err(format!("joint '{}' names unknown child link '{}'", j.name, j.child)))?;
            if p == c {
                return Err(tree_err(format!("joint '{}' connects link '{}' to itself", j.name, j.parent)));
            }
            if let Some(other) = parent_of[c] {
                return Err(tree_err(format!(
                    "link '{}' is the child of two joints ('{}' and '{}'): not a tree",
                    j.child, joint_specs[other].name, j.name
                )));
            }
            parent_of[c] = Some(ji);
            children[p].push(ji);
        }
        let roots: Vec<usize> = (0..links.len()).filter(|&l| parent_of[l].is_none()).collect();
        if roots.is_empty() {
            return Err(tree_err("every link has a parent: the joints form a cycle".into()));
        }
        if roots.len() > 1 {
            // Either a forest or a cycle detached from the root.
            return Err(tree_err(format!(
                "more than one root link ({}): links must form one connected tree",
                names(roots.iter().map(|&l| links[l].0.as_str()))
            )));
        }
        let root = roots[0];
        // Depth-first order from the root, children in file order.
        let mut order = Vec::with_capacity(joint_specs.len());
        let mut stack: Vec<usize> = children[root].iter().rev().copied().collect();
        let mut seen = vec![false; links.len()];
        seen[root] = true;
        while let Some(ji) = stack.pop() {
            let c = link_index[&joint_specs[ji].child];
            if seen[c] {
                return Err(tree_err(format!("cycle through link '{}'", joint_specs[ji].child)));
            }
            seen[c] = true;
            order.push(ji);
            stack.extend(children[c].iter().rev().copied());
        }
        if order.len() != joint_specs.len() {
            let lost = (0..links.len()).find(|&l| !seen[l]).unwrap_or(root);
            return Err(tree_err(format!(
                "link '{}' is not connected to the root '{}' (a cycle?)",
                links[lost].0, links[root].0
            )));
        }
        let mut new_index = vec![0usize; joint_specs.len()];
        for (new, &old) in order.iter().enumerate() {
            new_index[old] = new;
        }
        let mut specs: Vec<Option<JointSpec>> = joint_specs.into_iter().map(Some).collect();
        let mut joints = Vec::with_capacity(order.len());
        for &old in &order {
            let s = specs[old].take().expect("each joint taken once");
            let ctx = format!("joint '{}'", s.name);
            let axis_norm = s.axis.norm();
            if s.kind != JointKind::Fixed && (!axis_norm.is_finite() || axis_norm < 1e-12) {
                return Err(RobotError::BadNumber {
                    context: ctx,
                    message: format!("axis {:?} is zero or not finite", s.axis.as_slice()),
                });
            }
            let axis = if s.kind == JointKind::Fixed && !(axis_norm > 1e-12 && axis_norm.is_finite()) {
                Vector3::x_axis()
            } else {
                Unit::new_normalize(s.axis)
            };
            if let Some(l) = s.limits {
                if !l.lower.is_finite() || !l.upper.is_finite() || l.lower > l.upper {
                    return Err(RobotError::BadNumber {
                        context: ctx,
                        message: format!("limits [{}, {}] are not finite or lower > upper", l.lower, l.upper),
                    });
                }
            }
            let t = s.parent_from_joint.translation.vector;
            if !t.iter().chain(s.parent_from_joint.rotation.coords.iter()).all(|v| v.is_finite()) {
                return Err(RobotError::BadNumber { context: ctx, message: "origin is not finite".into() });
            }
            joints.push(Joint {
                name: s.name,
                kind: s.kind,
                parent: link_index[&s.parent],
                child: link_index[&s.child],
                parent_from_joint: s.parent_from_joint,
                axis,
                limits: s.limits,
                velocity_limit: s.velocity_limit,
            });
        }
        let links: Vec<Link> = links
            .into_iter()
            .enumerate()
            .map(|(i, (name, shapes))| Link { name, parent_joint: parent_of[i].map(|old| new_index[old]), shapes })
            .collect();
        let held_values = joints
            .iter()
            .map(|j| {
                let (lo, hi) = j.planning_bounds();
                0.0f64.clamp(lo, hi)
            })
            .collect();
        let distance_links = (0..links.len()).filter(|&l| !links[l].shapes.is_empty()).collect();
        let link_bounds_in_link = links.iter().map(link_bound_in_link).collect();
        let mut model = Self {
            name,
            links,
            joints,
            root,
            group: Vec::new(),
            group_index: Vec::new(),
            held_values,
            distance_links,
            self_collision_pairs: Vec::new(),
            link_group_ancestors: Vec::new(),
            tip_link: None,
            approach_axis_in_tip: [0.0, 0.0, 1.0],
            link_bounds_in_link,
            static_fields: Vec::new(),
        };
        let default_group: Vec<usize> =
            (0..model.joints.len()).filter(|&j| model.joints[j].kind != JointKind::Fixed).collect();
        model.set_group_indices(default_group)?;
        Ok(model)
    }

    fn set_group_indices(&mut self, group: Vec<usize>) -> Result<(), RobotError> {
        if group.is_empty() {
            return Err(RobotError::Group("the planning group has no joints".into()));
        }
        let mut group_index = vec![None; self.joints.len()];
        for (gi, &j) in group.iter().enumerate() {
            if self.joints[j].kind == JointKind::Fixed {
                return Err(RobotError::Group(format!(
                    "joint '{}' is fixed and cannot be in a group",
                    self.joints[j].name
                )));
            }
            if group_index[j].replace(gi).is_some() {
                return Err(RobotError::Group(format!("joint '{}' is listed twice", self.joints[j].name)));
            }
        }
        let mut ancestors = vec![Vec::new(); self.links.len()];
        for (l, anc) in ancestors.iter_mut().enumerate() {
            let mut cur = self.links[l].parent_joint;
            while let Some(j) = cur {
                if let Some(gi) = group_index[j] {
                    anc.push(gi);
                }
                cur = self.links[self.joints[j].parent].parent_joint;
            }
            anc.sort_unstable();
        }
        self.group = group;
        self.group_index = group_index;
        self.link_group_ancestors = ancestors;
        self.refresh_static_fields();
        Ok(())
    }

    /// Rebuilds [`RobotModel::static_fields`] (after the group or a held value changed).
    fn refresh_static_fields(&mut self) {
        self.static_fields = vec![None; self.links.len()];
        let mut poses = self.new_poses();
        // Any configuration: the static links' poses do not depend on it.
        self.fk_unchecked(&vec![0.0; self.group.len()], &mut poses);
        let fields = (0..self.links.len())
            .map(|l| {
                if !self.link_group_ancestors[l].is_empty() || self.links[l].shapes.is_empty() {
                    return None;
                }
                let radii: Vec<f64> = self.links[l].shapes.iter().map(|s| s.bounding_radius_m).collect();
                let field = ClearanceField::new(&poses.shape_centres_in_world[l], &radii, STATIC_FIELD_CAP_M);
                Some((field, poses.link_bounds_in_world[l].0))
            })
            .collect();
        self.static_fields = fields;
    }

    /// Chooses the planning group by joint names (in the given order). All other joints are
    /// held at their held values ([`RobotModel::set_held_value`], default 0 clamped to limits).
    pub fn with_group<S: AsRef<str>>(mut self, joint_names: &[S]) -> Result<Self, RobotError> {
        let idx = joint_names.iter().map(|n| self.joint_index(n.as_ref())).collect::<Result<Vec<_>, _>>()?;
        self.set_group_indices(idx)?;
        Ok(self)
    }

    /// Sets the value at which a joint outside the group is held.
    pub fn set_held_value(&mut self, joint: &str, value: f64) -> Result<(), RobotError> {
        let j = self.joint_index(joint)?;
        if !value.is_finite() {
            return Err(RobotError::NonFinite { index: j, joint: joint.to_string(), value });
        }
        if let Some(l) = self.joints[j].limits {
            if value < l.lower || value > l.upper {
                return Err(RobotError::OutOfLimits {
                    joint: joint.to_string(),
                    value,
                    lower: l.lower,
                    upper: l.upper,
                });
            }
        }
        self.held_values[j] = value;
        self.refresh_static_fields();
        Ok(())
    }

    /// Chooses the distance links (the links whose distances the SDF models) by name.
    pub fn with_distance_links<S: AsRef<str>>(mut self, link_names: &[S]) -> Result<Self, RobotError> {
        self.distance_links = link_names.iter().map(|n| self.link_index(n.as_ref())).collect::<Result<Vec<_>, _>>()?;
        Ok(self)
    }

    /// Sets the link pairs checked for self-collision, by name.
    pub fn with_self_collision_pairs<S: AsRef<str>>(mut self, pairs: &[(S, S)]) -> Result<Self, RobotError> {
        self.self_collision_pairs = pairs
            .iter()
            .map(|(a, b)| Ok((self.link_index(a.as_ref())?, self.link_index(b.as_ref())?)))
            .collect::<Result<Vec<_>, RobotError>>()?;
        Ok(self)
    }

    /// Sets the tip link used by IK (e.g. `wrist_roll_link` for Fetch).
    pub fn with_tip_link(mut self, link: &str) -> Result<Self, RobotError> {
        self.tip_link = Some(self.link_index(link)?);
        Ok(self)
    }

    /// Sets the tool's approach direction in the tip link's frame (normalised; a zero or
    /// non-finite vector is an error).
    pub fn with_approach_axis(mut self, axis_in_tip: [f64; 3]) -> Result<Self, RobotError> {
        self.approach_axis_in_tip = unit_axis(axis_in_tip).ok_or_else(|| RobotError::BadNumber {
            context: "approach axis".into(),
            message: format!("{axis_in_tip:?} must be a non-zero finite vector"),
        })?;
        Ok(self)
    }

    /// The tool's approach direction in the tip link's frame (unit): +x for the built-in Fetch,
    /// +z for a URDF robot unless set ([`Self::with_approach_axis`]).
    pub fn approach_axis_in_tip(&self) -> [f64; 3] {
        self.approach_axis_in_tip
    }

    /// Robot name.
    pub fn name(&self) -> &str {
        &self.name
    }
    /// All links.
    pub fn links(&self) -> &[Link] {
        &self.links
    }
    /// All joints, in topological order.
    pub fn joints(&self) -> &[Joint] {
        &self.joints
    }
    /// Index of the root link.
    pub fn root_link(&self) -> usize {
        self.root
    }
    /// Joint indices of the planning group, in group order.
    pub fn group(&self) -> &[usize] {
        &self.group
    }
    /// Number of degrees of freedom (joints in the group).
    pub fn dof(&self) -> usize {
        self.group.len()
    }
    /// Names of the group's joints.
    pub fn group_joint_names(&self) -> Vec<&str> {
        self.group.iter().map(|&j| self.joints[j].name.as_str()).collect()
    }
    /// True if a planning-group joint moves link `link` (a group joint is among its
    /// ancestors).
    pub fn moved_by_group(&self, link: usize) -> bool {
        self.link_group_ancestors.get(link).is_some_and(|a| !a.is_empty())
    }

    /// Distance links (indices into [`RobotModel::links`]), in output order.
    pub fn distance_links(&self) -> &[usize] {
        &self.distance_links
    }
    /// Self-collision pairs (link indices).
    pub fn self_collision_pairs(&self) -> &[(usize, usize)] {
        &self.self_collision_pairs
    }
    /// The IK tip link, if set.
    pub fn tip_link(&self) -> Option<usize> {
        self.tip_link
    }
    /// Value at which joint `joint` (index) is held when it is not in the group.
    pub fn held_value(&self, joint: usize) -> f64 {
        self.held_values[joint]
    }

    /// Index of a link by name.
    pub fn link_index(&self, name: &str) -> Result<usize, RobotError> {
        self.links.iter().position(|l| l.name == name).ok_or_else(|| RobotError::UnknownLink {
            name: name.to_string(),
            known: names(self.links.iter().map(|l| l.name.as_str())),
        })
    }

    /// Index of a joint by name.
    pub fn joint_index(&self, name: &str) -> Result<usize, RobotError> {
        self.joints.iter().position(|j| j.name == name).ok_or_else(|| RobotError::UnknownJoint {
            name: name.to_string(),
            known: names(self.joints.iter().map(|j| j.name.as_str())),
        })
    }

    /// Planning bounds (lower, upper) of each group joint, in group order.
    pub fn group_bounds(&self) -> Vec<(f64, f64)> {
        self.group.iter().map(|&j| self.joints[j].planning_bounds()).collect()
    }

    /// A fresh pose buffer for this model.
    pub fn new_poses(&self) -> LinkPoses {
        LinkPoses {
            world_from_link: vec![Isometry3::identity(); self.links.len()],
            joint_origin_in_world: vec![Point3::origin(); self.joints.len()],
            joint_axis_in_world: vec![Vector3::zeros(); self.joints.len()],
            shape_centres_in_world: self.links.iter().map(|l| vec![Point3::origin(); l.shapes.len()]).collect(),
            link_bounds_in_world: vec![(Point3::origin(), 0.0); self.links.len()],
        }
    }

    /// Checks a configuration's length and finiteness (not its limits).
    pub fn check_dof(&self, q: &[f64]) -> Result<(), RobotError> {
        if q.len() != self.group.len() {
            return Err(RobotError::WrongDof {
                got: q.len(),
                expected: self.group.len(),
                joints: self.group_joint_names().join(", "),
            });
        }
        if let Some((i, &v)) = q.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(RobotError::NonFinite { index: i, joint: self.joints[self.group[i]].name.clone(), value: v });
        }
        Ok(())
    }

    /// Checks length, finiteness and joint limits (tolerance 1e-9); a continuous joint (no
    /// limits) must lie within ±[`MAX_CONTINUOUS_RAD`].
    pub fn check_configuration(&self, q: &[f64]) -> Result<(), RobotError> {
        self.check_dof(q)?;
        for (i, &v) in q.iter().enumerate() {
            let j = &self.joints[self.group[i]];
            let (lower, upper) = j.limits.map_or((-MAX_CONTINUOUS_RAD, MAX_CONTINUOUS_RAD), |l| (l.lower, l.upper));
            // NaN fails both comparisons' negation: refused too.
            if !(v >= lower - 1e-9 && v <= upper + 1e-9) {
                return Err(RobotError::OutOfLimits { joint: j.name.clone(), value: v, lower, upper });
            }
        }
        Ok(())
    }

    /// True if every value lies within its joint's limits (continuous joints always do).
    pub fn within_limits(&self, q: &[f64]) -> bool {
        self.check_configuration(q).is_ok()
    }

    /// Draws a configuration uniformly within the planning bounds from the given RNG.
    pub fn sample_configuration<R: Rng + ?Sized>(&self, rng: &mut R, q: &mut [f64]) {
        for (v, &j) in q.iter_mut().zip(&self.group) {
            let (lo, hi) = self.joints[j].planning_bounds();
            *v = if hi > lo { rng.gen_range(lo..=hi) } else { lo };
        }
    }

    /// Forward kinematics: fills `poses` with `world_from_link` for every link (world = root
    /// frame). `q` holds the group's values in group order. No allocation.
    pub fn fk(&self, q: &[f64], poses: &mut LinkPoses) -> Result<(), RobotError> {
        self.check_dof(q)?;
        self.fk_unchecked(q, poses);
        Ok(())
    }

    /// [`RobotModel::fk`] without validating `q` (the caller guarantees `q.len() == dof()` and
    /// finite values, e.g. inside a planner).
    #[inline]
    pub fn fk_unchecked(&self, q: &[f64], poses: &mut LinkPoses) {
        debug_assert_eq!(q.len(), self.group.len());
        if poses.world_from_link.len() != self.links.len()
            || poses.joint_axis_in_world.len() != self.joints.len()
            || poses.shape_centres_in_world.iter().zip(&self.links).any(|(c, l)| c.len() != l.shapes.len())
        {
            *poses = self.new_poses();
        }
        poses.world_from_link[self.root] = Isometry3::identity();
        for (ji, j) in self.joints.iter().enumerate() {
            let value = match self.group_index[ji] {
                Some(gi) => q[gi],
                None => self.held_values[ji],
            };
            let world_from_joint = poses.world_from_link[j.parent] * j.parent_from_joint;
            poses.joint_origin_in_world[ji] = Point3::from(world_from_joint.translation.vector);
            poses.joint_axis_in_world[ji] = world_from_joint.rotation * j.axis.into_inner();
            poses.world_from_link[j.child] = world_from_joint * j.motion(value);
        }
        for (l, link) in self.links.iter().enumerate() {
            let w = &poses.world_from_link[l];
            // One rotation matrix per link, then a matrix-vector product per shape (cheaper
            // than a quaternion rotation each).
            let rotation = w.rotation.to_rotation_matrix();
            let translation = w.translation.vector;
            for (c, shape) in poses.shape_centres_in_world[l].iter_mut().zip(&link.shapes) {
                *c = Point3::from(rotation * shape.bounding_centre_in_link.coords + translation);
            }
            let (centre, radius) = self.link_bounds_in_link[l];
            poses.link_bounds_in_world[l] = (Point3::from(rotation * centre.coords + translation), radius);
        }
    }

    /// Geometric Jacobian (6 × dof) of a point fixed to `link`, given in world coordinates, at
    /// the configuration last passed to [`RobotModel::fk`] for `poses`. Rows 0–2: linear
    /// velocity of the point; rows 3–5: angular velocity of the link (world frame).
    /// `out` is resized if needed.
    pub fn jacobian(&self, poses: &LinkPoses, link: usize, point_in_world: &Point3<f64>, out: &mut Matrix6xX<f64>) {
        if out.ncols() != self.group.len() {
            *out = Matrix6xX::zeros(self.group.len());
        } else {
            out.fill(0.0);
        }
        for &gi in &self.link_group_ancestors[link] {
            let ji = self.group[gi];
            let a = poses.joint_axis_in_world[ji];
            let mut col = out.column_mut(gi);
            match self.joints[ji].kind {
                JointKind::Revolute | JointKind::Continuous => {
                    let lin = a.cross(&(point_in_world - poses.joint_origin_in_world[ji]));
                    col.fixed_rows_mut::<3>(0).copy_from(&lin);
                    col.fixed_rows_mut::<3>(3).copy_from(&a);
                }
                JointKind::Prismatic => col.fixed_rows_mut::<3>(0).copy_from(&a),
                JointKind::Fixed => {}
            }
        }
    }
}

mod distances;
mod summary;
pub use summary::{JointSummary, LinkSummary, RobotSummary};
