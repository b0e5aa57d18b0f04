//! The whole robot behind the distance model: the planner's bound covers every link that can
//! touch a sensed sphere, as the Monte-Carlo risk (`ssdf risk`) counts them.
//!
//! A distance model (the paper's network, or [`crate::OracleDistance`]) gives μ, σ and ∂μ/∂q
//! for the robot's *distance links* (Fetch: the 11 of §V). The robot has more collision
//! geometry than that — Fetch's base, torso and head — and a sensed sphere near it makes a
//! state risky whatever the arm does (a MotionBenchMaker `box` wall 1–2 cm from the base: Monte-
//! Carlo risk 0.18 at the start configuration alone). [`WholeRobotModel`] appends one column per
//! *shape* of every such *residual link* (a link with collision geometry that is not a distance
//! link), evaluated from the robot's exact geometry with the sensing σ: μ = the shape's exact
//! signed distance to the sensed centre, σ = the sensing σ, ∂μ/∂q = −n̂ᵀJ_link(x) (the
//! rigid-body chain rule, n̂ the shape's unit normal at the point). Each shape is convex, so the
//! event "the displaced centre comes within r of it" lies in the half-space beyond its tangent
//! plane and has probability at most Q((d − r)/σ): every residual pair's tail is an upper bound.
//! One column per link would not be: a link is a union of shapes, and near a concave junction of
//! two of them the union's probability exceeds the tail of the distance to the nearer one (Fetch
//! base, a sphere 5 mm away between two of its spheres: Q = 0.40, Monte-Carlo 0.45). The planner
//! adds the residual pairs up with the model's, in the same accounting.

use std::borrow::Cow;

use nalgebra::{Matrix6xX, Point3};
use ssdf_model::{DistanceEval, DistanceModel, ModelError, PairGradients};
use ssdf_robot::{LinkPoses, RobotModel};

/// The links with collision geometry that are not distance links, in link order.
pub fn residual_links(robot: &RobotModel) -> Vec<usize> {
    (0..robot.links().len())
        .filter(|l| !robot.links()[*l].shapes.is_empty() && !robot.distance_links().contains(l))
        .collect()
}

/// One column of a planner's (point, column) pairs: a whole link, or one shape of it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Column {
    /// The robot link.
    pub link: usize,
    /// One of its shapes (index into the link's shapes), or `None` for the whole link.
    pub shape: Option<usize>,
}

impl Column {
    /// The signed distance (m) from `point_in_world` to the column's geometry.
    pub fn distance(&self, robot: &RobotModel, poses: &LinkPoses, point_in_world: &Point3<f64>) -> f64 {
        match self.shape {
            None => robot.signed_distance(poses, self.link, point_in_world),
            Some(s) => {
                let p = poses.world_from_link(self.link).inverse_transform_point(point_in_world);
                robot.links()[self.link].shapes[s].signed_distance_in_link(&p)
            }
        }
    }
}

/// The columns [`WholeRobotModel`] adds after the distance links': every shape of every
/// residual link ([`residual_links`]), in link order.
pub fn residual_columns(robot: &RobotModel) -> Vec<Column> {
    residual_links(robot)
        .into_iter()
        .flat_map(|l| (0..robot.links()[l].shapes.len()).map(move |s| Column { link: l, shape: Some(s) }))
        .collect()
}

/// The columns of `model`, from its output names: `LINK` is that whole link, `LINK[i]` its
/// shape i (the names [`WholeRobotModel`] gives its exact columns). A name that is not one of
/// `robot`'s links is an error.
pub fn model_columns(robot: &RobotModel, model: &dyn DistanceModel) -> Result<Vec<Column>, ModelError> {
    model
        .link_names()
        .iter()
        .map(|name| {
            let (link, shape) = match name.strip_suffix(']').and_then(|n| n.rsplit_once('[')) {
                Some((link, i)) => (link, i.parse::<usize>().ok()),
                None => (name.as_str(), None),
            };
            let l = robot
                .link_index(link)
                .map_err(|e| ModelError::Settings { field: "link_names", message: e.to_string() })?;
            if shape.is_some_and(|s| s >= robot.links()[l].shapes.len()) {
                return Err(ModelError::Settings { field: "link_names", message: format!("{name}: no such shape") });
            }
            Ok(Column { link: l, shape })
        })
        .collect()
}

/// The column name of `c` ([`model_columns`] reads it back).
fn column_name(robot: &RobotModel, c: &Column) -> String {
    match c.shape {
        Some(s) => format!("{}[{s}]", robot.links()[c.link].name),
        None => robot.links()[c.link].name.clone(),
    }
}

/// A distance model for the robot's distance links followed by the shapes of its residual links
/// ([`residual_columns`]) from the exact geometry with a known σ. Column j < K is the inner
/// model's column j (K = `robot.distance_links().len()`); column K + e is residual shape e.
pub struct WholeRobotModel<'a> {
    /// The model of the first K columns; `None` = every column exact ([`Self::exact_shapes`]).
    inner: Option<&'a dyn DistanceModel>,
    robot: Cow<'a, RobotModel>,
    residual: Vec<Column>,
    sigma_m: f64,
    names: Vec<String>,
}

impl WholeRobotModel<'static> {
    /// [`WholeRobotModel::exact_shapes`] owning its robot.
    pub fn exact_shapes_owned(robot: RobotModel, sigma_m: f64) -> Self {
        Self::exact(Cow::Owned(robot), sigma_m)
    }
}

impl<'a> WholeRobotModel<'a> {
    /// Wraps `inner` (whose columns are `robot.distance_links()`, in order) with the residual
    /// links at sensing noise `sigma_m` (m). `None` where the robot has no residual link: the
    /// inner model already covers the whole robot.
    pub fn wrap(robot: &'a RobotModel, inner: &'a dyn DistanceModel, sigma_m: f64) -> Option<Self> {
        // The links `inner` already covers (its columns name them): the others are residual.
        let covered: Vec<usize> = model_columns(robot, inner).ok()?.iter().map(|c| c.link).collect();
        let residual: Vec<Column> = residual_columns(robot)
            .into_iter()
            .chain(
                robot
                    .distance_links()
                    .iter()
                    .flat_map(|&l| (0..robot.links()[l].shapes.len()).map(move |s| Column { link: l, shape: Some(s) })),
            )
            .filter(|c| !covered.contains(&c.link))
            .collect();
        if residual.is_empty() {
            return None;
        }
        let mut names = inner.link_names().to_vec();
        names.extend(residual.iter().map(|c| column_name(robot, c)));
        Some(Self { inner: Some(inner), robot: Cow::Borrowed(robot), residual, sigma_m: sigma_m.max(1e-6), names })
    }

    /// Every shape of every link with collision geometry from the exact geometry at sensing
    /// noise `sigma_m` (m), one column each: the exact robot as a distance model whose every
    /// pair's tail is a true upper bound (`ssdf plan --model oracle`, `--certify exact`). A
    /// link's own distance is not ([`crate::whole_robot`]: concave junctions).
    pub fn exact_shapes(robot: &'a RobotModel, sigma_m: f64) -> Self {
        Self::exact(Cow::Borrowed(robot), sigma_m)
    }

    fn exact(robot: Cow<'a, RobotModel>, sigma_m: f64) -> Self {
        let residual: Vec<Column> = (0..robot.links().len())
            .flat_map(|l| (0..robot.links()[l].shapes.len()).map(move |s| Column { link: l, shape: Some(s) }))
            .collect();
        let names = residual.iter().map(|c| column_name(&robot, c)).collect();
        Self { inner: None, robot, residual, sigma_m: sigma_m.max(1e-6), names }
    }

    /// The columns: the inner model's, then the exact ones.
    pub fn columns(&self) -> Vec<Column> {
        model_columns(&self.robot, self).expect("the wrapper's own names")
    }

    fn k_inner(&self) -> usize {
        self.inner.map_or(0, |m| m.link_names().len())
    }

    /// Exact distances of every point to every residual link (rows × residual).
    fn residual_distances(&self, q: &[f64], points: &[[f64; 3]]) -> Vec<f64> {
        let mut poses = self.robot.new_poses();
        self.robot.fk_unchecked(q, &mut poses);
        let mut out = Vec::with_capacity(points.len() * self.residual.len());
        for p in points {
            let p = Point3::from(*p);
            out.extend(self.residual.iter().map(|c| c.distance(&self.robot, &poses, &p)));
        }
        out
    }

    /// ∂d/∂q and ∂d/∂x of residual column `c` at `point` (zeros where the normal is degenerate).
    fn residual_gradient(
        &self,
        poses: &LinkPoses,
        c: &Column,
        point: &[f64; 3],
        jac: &mut Matrix6xX<f64>,
    ) -> (Vec<f64>, [f64; 3]) {
        let p = Point3::from(*point);
        let dx = spatial_gradient(&self.robot, poses, c, &p);
        let dq = crate::hierarchical::rigid_gradient(&self.robot, poses, c.link, &p, Some(&dx), jac)
            .unwrap_or_else(|| vec![0.0; self.robot.dof()]);
        (dq, dx)
    }

    /// `inner` (rows × K) and the residual distances (rows × R) as one evaluation (rows × (K + R));
    /// ∂μ/∂q of the residual columns only where `with_jacobian`.
    fn merge(&self, q: &[f64], points: &[[f64; 3]], inner: &DistanceEval, with_jacobian: bool, out: &mut DistanceEval) {
        let (k, r_n, n) = (self.k_inner(), self.residual.len(), self.robot.dof());
        let kk = k + r_n;
        let rows = points.len();
        let res = self.residual_distances(q, points);
        out.rows = rows;
        out.n_links = kk;
        out.dof = n;
        out.mean.clear();
        out.std.clear();
        out.mean.reserve(rows * kk);
        out.std.reserve(rows * kk);
        for r in 0..rows {
            out.mean.extend_from_slice(&inner.mean[r * k..(r + 1) * k]);
            out.mean.extend_from_slice(&res[r * r_n..(r + 1) * r_n]);
            out.std.extend_from_slice(&inner.std[r * k..(r + 1) * k]);
            out.std.extend(std::iter::repeat_n(self.sigma_m, r_n));
        }
        out.dmean_dq.clear();
        if with_jacobian {
            let mut poses = self.robot.new_poses();
            self.robot.fk_unchecked(q, &mut poses);
            let mut jac = Matrix6xX::zeros(n);
            out.dmean_dq.reserve(rows * kk * n);
            for (r, p) in points.iter().enumerate() {
                out.dmean_dq.extend_from_slice(&inner.dmean_dq[r * k * n..(r + 1) * k * n]);
                for c in &self.residual {
                    let (dq, _) = self.residual_gradient(&poses, c, p, &mut jac);
                    out.dmean_dq.extend_from_slice(&dq);
                }
            }
        }
    }

    /// Gradients of `pairs` (merged column indices), the inner model's from `inner_grads` in the
    /// order of its own pairs (the pairs with a column < K, in `pairs`' order).
    fn merge_pair_gradients(
        &self,
        q: &[f64],
        points: &[[f64; 3]],
        pairs: &[(usize, usize)],
        inner_grads: &PairGradients,
        grads: &mut PairGradients,
    ) {
        let (k, n) = (self.k_inner(), self.robot.dof());
        let with_dx = !inner_grads.dmean_dx.is_empty();
        let mut poses = self.robot.new_poses();
        self.robot.fk_unchecked(q, &mut poses);
        let mut jac = Matrix6xX::zeros(n);
        grads.dof = n;
        grads.dmean_dq.clear();
        grads.dmean_dx.clear();
        let mut next_inner = 0;
        for &(row, j) in pairs {
            if j < k {
                grads.dmean_dq.extend_from_slice(inner_grads.dq(next_inner));
                if with_dx {
                    grads.dmean_dx.extend_from_slice(&inner_grads.dmean_dx[3 * next_inner..3 * next_inner + 3]);
                }
                next_inner += 1;
            } else {
                let (dq, dx) = self.residual_gradient(&poses, &self.residual[j - k], &points[row], &mut jac);
                grads.dmean_dq.extend_from_slice(&dq);
                if with_dx {
                    grads.dmean_dx.extend_from_slice(&dx);
                }
            }
        }
    }

    fn check(&self, q: &[f64], points: &[[f64; 3]]) -> Result<(), ModelError> {
        self.robot.check_dof(q)?;
        if let Some(v) = q.iter().chain(points.iter().flatten()).find(|v| !v.is_finite()) {
            return Err(ModelError::Settings { field: "input", message: format!("non-finite value {v}") });
        }
        Ok(())
    }

    fn check_pairs(&self, pairs: &[(usize, usize)], points: usize) -> Result<(), ModelError> {
        ssdf_model::infer::check_pairs(pairs, points, self.names.len())
    }
}

/// ∇ₓ of column `c`'s signed distance at `point_in_world` (central differences, ±1 µm).
pub(crate) fn spatial_gradient(
    robot: &RobotModel,
    poses: &LinkPoses,
    c: &Column,
    point_in_world: &Point3<f64>,
) -> [f64; 3] {
    let h = 1e-6;
    std::array::from_fn(|axis| {
        let (mut a, mut b) = (*point_in_world, *point_in_world);
        a[axis] += h;
        b[axis] -= h;
        (c.distance(robot, poses, &a) - c.distance(robot, poses, &b)) / (2.0 * h)
    })
}

impl DistanceModel for WholeRobotModel<'_> {
    fn link_names(&self) -> &[String] {
        &self.names
    }

    fn dof(&self) -> usize {
        self.robot.dof()
    }

    fn eval_points(&self, q: &[f64], points: &[[f64; 3]], out: &mut DistanceEval) -> Result<(), ModelError> {
        self.check(q, points)?;
        let mut inner = DistanceEval::default();
        if let Some(m) = self.inner {
            m.eval_points(q, points, &mut inner)?;
        }
        self.merge(q, points, &inner, true, out);
        Ok(())
    }

    fn eval_points_no_jacobian(
        &self,
        q: &[f64],
        points: &[[f64; 3]],
        out: &mut DistanceEval,
    ) -> Result<(), ModelError> {
        self.check(q, points)?;
        let mut inner = DistanceEval::default();
        if let Some(m) = self.inner {
            m.eval_points_no_jacobian(q, points, &mut inner)?;
        }
        self.merge(q, points, &inner, false, out);
        Ok(())
    }

    fn eval_pair_jacobians(
        &self,
        q: &[f64],
        points: &[[f64; 3]],
        pairs: &[(usize, usize)],
        out: &mut DistanceEval,
        grads: &mut PairGradients,
    ) -> Result<(), ModelError> {
        self.check(q, points)?;
        self.check_pairs(pairs, points.len())?;
        let k = self.k_inner();
        let inner_pairs: Vec<(usize, usize)> = pairs.iter().copied().filter(|&(_, j)| j < k).collect();
        let mut inner = DistanceEval::default();
        let mut inner_grads = PairGradients::default();
        if let Some(m) = self.inner {
            m.eval_pair_jacobians(q, points, &inner_pairs, &mut inner, &mut inner_grads)?;
        }
        self.merge(q, points, &inner, false, out);
        self.merge_pair_gradients(q, points, pairs, &inner_grads, grads);
        Ok(())
    }

    fn eval_points_select_pairs(
        &self,
        q: &[f64],
        points: &[[f64; 3]],
        select: &mut dyn FnMut(&DistanceEval) -> Vec<(usize, usize)>,
        out: &mut DistanceEval,
        grads: &mut PairGradients,
    ) -> Result<(), ModelError> {
        self.check(q, points)?;
        let k = self.k_inner();
        let mut chosen: Vec<(usize, usize)> = Vec::new();
        let mut merged = DistanceEval::default();
        let mut inner_select = |inner: &DistanceEval| -> Vec<(usize, usize)> {
            self.merge(q, points, inner, false, &mut merged);
            chosen = select(&merged);
            chosen.iter().copied().filter(|&(_, j)| j < k).collect()
        };
        let mut inner = DistanceEval::default();
        let mut inner_grads = PairGradients::default();
        match self.inner {
            Some(m) => m.eval_points_select_pairs(q, points, &mut inner_select, &mut inner, &mut inner_grads)?,
            None => {
                inner_select(&DistanceEval::default());
            }
        }
        self.check_pairs(&chosen, points.len())?;
        self.merge_pair_gradients(q, points, &chosen, &inner_grads, grads);
        *out = merged;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::OracleDistance;
    use rand::{Rng, SeedableRng};

    #[test]
    fn fetch_residual_links_are_the_unmodelled_collision_links() {
        let robot = RobotModel::fetch();
        let names: Vec<&str> = residual_links(&robot).iter().map(|&l| robot.links()[l].name.as_str()).collect();
        assert!(names.contains(&"base_link"), "{names:?}");
        assert!(names.iter().all(|n| !ssdf_robot::fetch::FETCH_DISTANCE_LINKS.contains(n)), "{names:?}");
        // Every link with geometry is a distance link or a residual link.
        let shaped = robot.links().iter().filter(|l| !l.shapes.is_empty()).count();
        assert_eq!(shaped, names.len() + robot.distance_links().len());
        // One residual column per shape: the 111 spheres less the distance links' own.
        let in_distance_links: usize = robot.distance_links().iter().map(|&l| robot.links()[l].shapes.len()).sum();
        assert_eq!(residual_columns(&robot).len(), 111 - in_distance_links);
    }

    /// The wrapper over the oracle equals an oracle over all links, column by column, for every
    /// entry point (independent reference: each residual column is the robot's own exact
    /// distance; the gradients by finite differences of it).
    #[test]
    fn residual_columns_are_exact_distances_with_finite_difference_gradients() {
        let robot = RobotModel::fetch();
        let oracle = OracleDistance::new(robot.clone(), 0.02);
        let whole = WholeRobotModel::wrap(&robot, &oracle, 0.02).expect("Fetch has residual links");
        let cols = whole.columns();
        let k = robot.distance_links().len();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let mut q = vec![0.0; robot.dof()];
        robot.sample_configuration(&mut rng, &mut q);
        let pts: Vec<[f64; 3]> =
            (0..30).map(|_| [rng.gen_range(-0.5..1.0), rng.gen_range(-0.6..0.6), rng.gen_range(0.0..1.6)]).collect();
        let mut poses = robot.new_poses();
        robot.fk(&q, &mut poses).unwrap();
        let mut e = DistanceEval::default();
        whole.eval_points(&q, &pts, &mut e).unwrap();
        assert_eq!(e.n_links, cols.len());
        for (r, p) in pts.iter().enumerate() {
            for (j, c) in cols.iter().enumerate() {
                // Reference: the link's distance, or its shape's alone (the residual columns).
                let p_link = poses.world_from_link(c.link).inverse_transform_point(&Point3::from(*p));
                let d = match c.shape {
                    None => robot.signed_distance(&poses, c.link, &Point3::from(*p)),
                    Some(s) => robot.links()[c.link].shapes[s].signed_distance_in_link(&p_link),
                };
                assert!((e.mean(r, j) - d).abs() < 1e-12, "row {r} link {j}");
                assert_eq!(e.std(r, j), 0.02);
                if j >= k {
                    for i in 0..robot.dof() {
                        let h = 1e-6;
                        let mut qp = q.clone();
                        qp[i] += h;
                        let mut qm = q.clone();
                        qm[i] -= h;
                        let mut pp = robot.new_poses();
                        robot.fk(&qp, &mut pp).unwrap();
                        let dp = c.distance(&robot, &pp, &Point3::from(*p));
                        robot.fk(&qm, &mut pp).unwrap();
                        let dm = c.distance(&robot, &pp, &Point3::from(*p));
                        let fd = (dp - dm) / (2.0 * h);
                        assert!((e.dmean_dq(r, j)[i] - fd).abs() < 1e-4, "row {r} link {j} joint {i}");
                    }
                }
            }
        }
        // The pair entry points agree with eval_points.
        let pairs: Vec<(usize, usize)> = (0..pts.len()).map(|r| (r, (7 * r) % cols.len())).collect();
        let (mut e2, mut g) = (DistanceEval::default(), PairGradients::default());
        whole.eval_pair_jacobians(&q, &pts, &pairs, &mut e2, &mut g).unwrap();
        let (mut e3, mut g3) = (DistanceEval::default(), PairGradients::default());
        whole.eval_points_select_pairs(&q, &pts, &mut |_| pairs.clone(), &mut e3, &mut g3).unwrap();
        for (p, &(r, j)) in pairs.iter().enumerate() {
            assert!((e2.mean(r, j) - e.mean(r, j)).abs() < 1e-12);
            assert!((e3.mean(r, j) - e.mean(r, j)).abs() < 1e-12);
            for i in 0..robot.dof() {
                assert!((g.dq(p)[i] - e.dmean_dq(r, j)[i]).abs() < 1e-9, "pair {p}");
                assert!((g3.dq(p)[i] - e.dmean_dq(r, j)[i]).abs() < 1e-9, "pair {p}");
            }
        }
        let bad = [(0usize, cols.len())];
        assert!(whole.eval_pair_jacobians(&q, &pts, &bad, &mut e2, &mut g).is_err());
    }
}
