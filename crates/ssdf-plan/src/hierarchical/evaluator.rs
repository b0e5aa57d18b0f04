//! The per-waypoint evaluator of Alg. 1: culling, the model's μ, σ and ∂μ/∂q for the kept pairs,
//! each waypoint's risk, the deterministic rows, and the risk ledger that settles each waypoint.

use super::*;

/// [`StepGradient::Geometry`]: −n̂ᵀ J_link(x) with n̂ the unit gradient (central differences,
/// ±1 µm) of the column's exact signed distance (its link's, or one shape's) at
/// `point_in_world`, or `None` where it is degenerate (|∇ₓd| < 0.1, e.g. at a kink of the union
/// of shapes). `jac` is scratch.
pub(crate) fn geometry_gradient(
    robot: &RobotModel,
    poses: &LinkPoses,
    col: &Column,
    point_in_world: &Point3<f64>,
    jac: &mut Matrix6xX<f64>,
) -> Option<Vec<f64>> {
    let dx = crate::whole_robot::spatial_gradient(robot, poses, col, point_in_world);
    rigid_gradient(robot, poses, col.link, point_in_world, Some(&dx), jac)
}

/// [`StepGradient::Rigid`]: −n̂ᵀ J_link(x) with n̂ = `dmean_dx` normalised, or `None` when the
/// model gave no spatial gradient or a degenerate one (|∇ₓμ| < 0.1). `jac` is scratch.
pub(crate) fn rigid_gradient(
    robot: &RobotModel,
    poses: &LinkPoses,
    link: usize,
    point_in_world: &Point3<f64>,
    dmean_dx: Option<&[f64]>,
    jac: &mut Matrix6xX<f64>,
) -> Option<Vec<f64>> {
    let dx = dmean_dx?;
    let norm = (dx[0] * dx[0] + dx[1] * dx[1] + dx[2] * dx[2]).sqrt();
    if !(norm >= 0.1 && norm.is_finite()) {
        return None;
    }
    robot.jacobian(poses, link, point_in_world, jac);
    Some((0..robot.dof()).map(|i| -(0..3).map(|a| dx[a] * jac[(a, i)]).sum::<f64>() / norm).collect())
}

/// Pose error [Δposition; rotation vector] from `current` to `target`.
pub(super) fn pose_error(current: &Isometry3<f64>, target: &Isometry3<f64>) -> [f64; 6] {
    let dp = target.translation.vector - current.translation.vector;
    let dr = (target.rotation * current.rotation.inverse()).scaled_axis();
    [dp.x, dp.y, dp.z, dr.x, dr.y, dr.z]
}

pub(super) struct Step {
    pub(super) pairs: Vec<RiskPair>,
    pub(super) culled_mass: f64,
    pub(super) fresh_risk: f64,
    /// The kept pairs as chain events (same order as `pairs`; empty with Boole accounting).
    pub(super) events: Vec<ChainEvent>,
}

pub(super) struct Planner<'a> {
    pub(super) robot: &'a RobotModel,
    pub(super) model: &'a dyn DistanceModel,
    pub(super) spheres: &'a [([f64; 3], f64)],
    pub(super) noise_free: &'a [Obstacle],
    pub(super) s: &'a SafePlanSettings,
    /// The model's columns: the distance links, then any residual shapes.
    pub(super) cols: Vec<Column>,
    pub(super) model_time: f64,
    /// The first error the distance model returned (the run then stops: no bound is known).
    pub(super) model_error: Option<String>,
}

impl<'a> Planner<'a> {
    /// A planner's per-waypoint evaluator over `model`'s columns: the robot's distance links,
    /// then its residual links where `model` has them ([`WholeRobotModel`]).
    pub(super) fn new(
        robot: &'a RobotModel,
        model: &'a dyn DistanceModel,
        spheres: &'a [([f64; 3], f64)],
        noise_free: &'a [Obstacle],
        s: &'a SafePlanSettings,
    ) -> Self {
        // Columns by the model's output names; a model that names no links of this robot is
        // taken as the distance links, in order (the `DistanceModel` contract).
        let cols = crate::whole_robot::model_columns(robot, model)
            .unwrap_or_else(|_| robot.distance_links().iter().map(|&l| Column { link: l, shape: None }).collect());
        debug_assert_eq!(cols.len(), model.link_names().len());
        Planner { robot, model, spheres, noise_free, s, cols, model_time: 0.0, model_error: None }
    }

    /// The step of a waypoint the model could not evaluate: an infinite bound, so no waypoint
    /// settles on it; the error is kept for the outcome.
    pub(super) fn failed(&mut self, e: ssdf_model::ModelError) -> Step {
        self.model_error.get_or_insert(e.to_string());
        Step { pairs: Vec::new(), culled_mass: f64::INFINITY, fresh_risk: f64::INFINITY, events: Vec::new() }
    }

    /// The bound of one configuration alone, as the path's ledger would settle it as its first
    /// waypoint: with chain accounting Hunter's bound over its events (the same sphere seen by
    /// several links counted about once) plus the culled tail mass, with Boole accounting the
    /// Boole sum over every pair.
    pub(super) fn state_bound(&mut self, q: &[f64]) -> f64 {
        let mut poses = self.robot.new_poses();
        self.robot.fk_unchecked(q, &mut poses);
        let step = self.evaluate(q, &poses, false);
        match self.s.risk_accounting {
            RiskAccounting::Boole => step.fresh_risk,
            RiskAccounting::Chain | RiskAccounting::ChainPrevious => {
                ChainBound::new().propose(&step.events).0 + step.culled_mass
            }
        }
    }

    /// How far any point of each distance link may move in one step, as culling assumes: the
    /// trust box's first-order bound, capped at [`SafePlanSettings::step_reach_m`].
    pub(super) fn reach(&self, poses: &LinkPoses) -> Vec<f64> {
        let tr = self.s.trust_region;
        self.cols
            .iter()
            .map(|col| {
                let l = col.link;
                let w = poses.world_from_link(l);
                let (c, rho) = bounding(self.robot, l);
                let c = w * c;
                let mut reach = 0.0;
                let mut cur = self.robot.links()[l].parent_joint;
                while let Some(j) = cur {
                    let joint = &self.robot.joints()[j];
                    if self.robot.group().contains(&j) {
                        reach += tr
                            * match joint.kind {
                                JointKind::Prismatic => 1.0,
                                JointKind::Revolute | JointKind::Continuous => {
                                    let o = poses.world_from_link(joint.parent) * joint.parent_from_joint;
                                    (c - Point3::from(o.translation.vector)).norm() + rho
                                }
                                JointKind::Fixed => 0.0,
                            };
                    }
                    cur = self.robot.links()[joint.parent].parent_joint;
                }
                match self.s.step_reach_m {
                    Some(cap) => reach.min(cap),
                    None => reach,
                }
            })
            .collect()
    }

    /// The waypoint's pairs, culled mass, fresh Boole sum and chain events; the pairs' ∂μ/∂q
    /// and the culling reach of one step ([`Self::reach`]) only `with_gradients` (a CCIK step
    /// is linearised at this state; a state evaluated only for the bound needs neither).
    pub(super) fn evaluate(&mut self, q: &[f64], poses: &LinkPoses, with_gradients: bool) -> Step {
        // A state evaluated for its bound alone looks no step ahead: culling needs no reach.
        let reach = if with_gradients { self.reach(poses) } else { vec![0.0; self.cols.len()] };
        let k = self.cols.len();
        let bound = self.s.bound;
        // Each link's bounding sphere in the world: |p − c| − ρ ≤ d(p) is tried first, and the
        // exact distance is computed only where that lower bound does not cull the pair.
        let hulls: Vec<(Point3<f64>, f64)> = self
            .cols
            .iter()
            .map(|col| {
                let (c, rho) = match col.shape {
                    None => bounding(self.robot, col.link),
                    Some(s) => self.robot.links()[col.link].shapes[s].bounding_sphere_in_link(),
                };
                (poses.world_from_link(col.link) * c, rho)
            })
            .collect();
        // A culled pair adds its tail G(x) (x ≥ `cull_sigmas`); beyond cull_sigmas + 4 it adds
        // the constant G(cull_sigmas + 4) ≥ G(x) instead (≤ 1e-23 at the default 6: no tail to
        // evaluate for most of a scene's spheres).
        let far_x = self.s.cull_sigmas + 4.0;
        let far_tail = bound.value(far_x);
        let culled_tail = |x: f64| if x >= far_x { far_tail } else { bound.value(x) };
        // The residual shapes of one link ([`crate::whole_robot`]) stand side by side: the first
        // of each run carries the run's end and the link's enclosing sphere in the world, so a
        // sphere far from the whole link skips its shapes at once.
        let mut group_at: Vec<Option<(usize, Point3<f64>, f64)>> = vec![None; k];
        let mut j = 0;
        while j < k {
            let col = self.cols[j];
            let mut end = j + 1;
            while col.shape.is_some() && end < k && self.cols[end].link == col.link && self.cols[end].shape.is_some() {
                end += 1;
            }
            if col.shape.is_some() && end - j > 1 {
                let (c, rho) = bounding(self.robot, col.link);
                group_at[j] = Some((end, poses.world_from_link(col.link) * c, rho));
            }
            j = end;
        }
        // First pass (exact geometry), spheres in parallel (a fixed order of summation: per-sphere sums, then in
        // sphere order).
        let screened: Vec<(f64, Vec<bool>)> = self
            .spheres
            .par_iter()
            .map(|(c, r)| {
                let p = Point3::from(*c);
                let mut mask = vec![false; k];
                let mut mass = 0.0;
                let mut j = 0;
                while j < k {
                    if let Some((end, gc, grho)) = group_at[j] {
                        // reach is per link: the same for every shape of the run.
                        let x_lower = ((p - gc).norm() - grho - r - reach[j] - 0.05) / 0.03;
                        if x_lower >= self.s.cull_sigmas + 4.0 {
                            mass += far_tail * (end - j) as f64;
                            j = end;
                            continue;
                        }
                    }
                    let col = &self.cols[j];
                    let lower = (p - hulls[j].0).norm() - hulls[j].1;
                    let x_lower = (lower - r - reach[j] - 0.05) / 0.03;
                    if x_lower >= self.s.cull_sigmas + 4.0 {
                        mass += far_tail;
                        j += 1;
                        continue;
                    }
                    let d = col.distance(self.robot, poses, &p);
                    let x = (d - r - reach[j] - 0.05) / 0.03;
                    if x >= self.s.cull_sigmas {
                        mass += culled_tail(x);
                    } else {
                        mask[j] = true;
                    }
                    j += 1;
                }
                (mass, mask)
            })
            .collect();
        let mut culled_mass = 0.0;
        let mut keep: Vec<(usize, Vec<bool>)> = Vec::new();
        for (si, (mass, mask)) in screened.into_iter().enumerate() {
            culled_mass += mass;
            if mask.iter().any(|&m| m) {
                keep.push((si, mask));
            }
        }
        let t0 = Instant::now();
        // Second pass: screen with the network's μ and σ; then gradients (∂μ/∂q for the step, ∂μ/∂x
        // for the chain bound's normals) only for the kept pairs whose tail at the current
        // waypoint is ≥ `jacobian_tail`, in the same model call (the network keeps its forward
        // pass); the other kept pairs enter the step as constants (their fresh value at the
        // next waypoint counts in full).
        let mut e2 = DistanceEval::default();
        let mut g = PairGradients::default();
        // (sphere, mask, second-pass row)
        let mut kept: Vec<(usize, Vec<bool>, usize)> = Vec::with_capacity(keep.len());
        let mut grad_of: Vec<Option<usize>> = Vec::new();
        if !keep.is_empty() {
            let pts: Vec<[f64; 3]> = keep.iter().map(|(si, _)| self.spheres[*si].0).collect();
            let (s, spheres) = (self.s, self.spheres);
            let mut select = |e2: &DistanceEval| -> Vec<(usize, usize)> {
                let mut grad_pairs: Vec<(usize, usize)> = Vec::new();
                for (row, (si, mask)) in keep.iter().enumerate() {
                    let mut mask = mask.clone();
                    let r = spheres[*si].1;
                    for (j, m) in mask.iter_mut().enumerate() {
                        if *m {
                            let sd = s.pair_sigma.of(e2.std(row, j));
                            let margin = e2.mean(row, j) - r - s.model_margin_m;
                            let x = (margin - reach[j]) / sd;
                            if x >= s.cull_sigmas {
                                culled_mass += culled_tail(x);
                                *m = false;
                            }
                        }
                    }
                    if !mask.iter().any(|&m| m) {
                        continue;
                    }
                    let pair_tail = |j: usize| {
                        bound.value((e2.mean(row, j) - r - s.model_margin_m) / s.pair_sigma.of(e2.std(row, j)))
                    };
                    let near_sphere = mask.iter().enumerate().any(|(j, &m)| m && pair_tail(j) >= s.jacobian_tail);
                    for (j, &m) in mask.iter().enumerate() {
                        if m {
                            if near_sphere && pair_tail(j) >= s.jacobian_tail {
                                grad_of.push(Some(grad_pairs.len()));
                                grad_pairs.push((row, j));
                            } else {
                                grad_of.push(None);
                            }
                        }
                    }
                    kept.push((*si, mask, row));
                }
                if s.step_gradient == StepGradient::Geometry || !with_gradients {
                    // The network's reverse pass is not needed (`grad_of` keeps which pairs get
                    // a gradient).
                    grad_pairs.clear();
                }
                grad_pairs
            };
            if let Err(e) = self.model.eval_points_select_pairs(q, &pts, &mut select, &mut e2, &mut g) {
                return self.failed(e);
            }
        }
        self.model_time += t0.elapsed().as_secs_f64();
        let n = q.len();
        let mut jac = Matrix6xX::zeros(n);
        let mut pairs = Vec::with_capacity(grad_of.len());
        let mut it = grad_of.iter();
        for (si, mask, row) in &kept {
            let r = self.spheres[*si].1;
            for (j, &m) in mask.iter().enumerate() {
                if m {
                    let gp = it.next().expect("one entry per kept pair").filter(|_| with_gradients);
                    pairs.push(RiskPair {
                        margin_m: e2.mean(*row, j) - r - self.s.model_margin_m,
                        sigma_m: self.s.pair_sigma.of(e2.std(*row, j)),
                        grad: gp.map_or_else(
                            || vec![0.0; n],
                            |p| match self.s.step_gradient {
                                StepGradient::Rigid => rigid_gradient(
                                    self.robot,
                                    poses,
                                    self.cols[j].link,
                                    &Point3::from(self.spheres[*si].0),
                                    g.dmean_dx.get(3 * p..3 * p + 3),
                                    &mut jac,
                                )
                                .unwrap_or_else(|| g.dq(p).to_vec()),
                                StepGradient::Model => g.dq(p).to_vec(),
                                StepGradient::Geometry => geometry_gradient(
                                    self.robot,
                                    poses,
                                    &self.cols[j],
                                    &Point3::from(self.spheres[*si].0),
                                    &mut jac,
                                )
                                .unwrap_or_else(|| vec![0.0; n]),
                            },
                        ),
                    });
                }
            }
        }
        let fresh_risk = boole_sum(&pairs, bound, &vec![0.0; n]) + culled_mass;
        let events = if self.s.risk_accounting == RiskAccounting::Boole {
            Vec::new()
        } else {
            self.events(q, poses, &kept, &pairs)
        };
        Step { pairs, culled_mass, fresh_risk, events }
    }

    /// The kept pairs as chain events: margins from `pairs`; unit normals by forward
    /// differences (+`NORMAL_STEP_M` along each axis from the sphere centre: smoothed at the
    /// scale of the sensor's noise rather than at sub-millimetre kinks) of the robot's exact
    /// geometry or of the model's μ ([`SafePlanSettings::chain_normals`]; the model's take one
    /// Jacobian-free pass over 3 points per sphere, its centre μ from the waypoint's
    /// evaluation), for the spheres with a pair of tail ≥ `NORMAL_TAIL`. The other pairs get no
    /// normal, hence no parent: they are counted in full.
    pub(super) fn events(
        &mut self,
        q: &[f64],
        poses: &LinkPoses,
        kept: &[(usize, Vec<bool>, usize)],
        pairs: &[RiskPair],
    ) -> Vec<ChainEvent> {
        let t0 = Instant::now();
        let bound = self.s.bound;
        let from_model = self.s.chain_normals == ChainNormals::Model;
        let mut normal_row: Vec<Option<usize>> = Vec::with_capacity(kept.len());
        let mut pts = Vec::new();
        let mut first = 0;
        for (si, mask, _) in kept {
            let count = mask.iter().filter(|&&m| m).count();
            let wanted = pairs[first..first + count].iter().any(|p| bound.value(p.margin_m / p.sigma_m) >= NORMAL_TAIL);
            first += count;
            normal_row.push(wanted.then_some(pts.len() / 3));
            if wanted && from_model {
                let c = self.spheres[*si].0;
                for axis in 0..3 {
                    let mut p = c;
                    p[axis] += NORMAL_STEP_M;
                    pts.push(p);
                }
            }
        }
        let mut e = DistanceEval::default();
        if from_model && !pts.is_empty() {
            if let Err(err) = self.model.eval_points_no_jacobian(q, &pts, &mut e) {
                self.model_error.get_or_insert(err.to_string());
                return Vec::new();
            }
            self.model_time += t0.elapsed().as_secs_f64();
        }
        let mut events = Vec::with_capacity(pairs.len());
        let mut it = pairs.iter();
        for ((si, mask, _), row) in kept.iter().zip(normal_row) {
            for (j, &m) in mask.iter().enumerate() {
                if !m {
                    continue;
                }
                let pair = it.next().expect("one pair per kept mask entry");
                let x = pair.margin_m / pair.sigma_m;
                let normal = row.and_then(|row| {
                    let g: [f64; 3] = if from_model {
                        let centre = pair.margin_m + self.spheres[*si].1 + self.s.model_margin_m;
                        std::array::from_fn(|axis| (e.mean(row * 3 + axis, j) - centre) / NORMAL_STEP_M)
                    } else {
                        let col = &self.cols[j];
                        let c = Point3::from(self.spheres[*si].0);
                        let d0 = col.distance(self.robot, poses, &c);
                        std::array::from_fn(|axis| {
                            let mut p = c;
                            p[axis] += NORMAL_STEP_M;
                            (col.distance(self.robot, poses, &p) - d0) / NORMAL_STEP_M
                        })
                    };
                    let norm = (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt();
                    (norm > 0.1 && norm.is_finite()).then(|| [g[0] / norm, g[1] / norm, g[2] / norm])
                });
                events.push(ChainEvent { sphere: *si, link: j, x, p: bound.value(x), normal });
            }
        }
        events
    }

    /// The clearances the deterministic rows see, in their order: (shape, noise-free obstacle)
    /// and (self-collision shape pair), bounding spheres.
    pub(super) fn clearances(&self, poses: &LinkPoses) -> (Vec<f64>, Vec<f64>) {
        let mut obstacle = Vec::new();
        for (l, link) in self.robot.links().iter().enumerate() {
            let w = poses.world_from_link(l);
            for shape in &link.shapes {
                let (c, r) = shape.bounding_sphere_in_link();
                let c = w * c;
                obstacle.extend(self.noise_free.iter().map(|o| o.signed_distance(&c) - r));
            }
        }
        let mut own = Vec::new();
        for &(la, lb) in self.robot.self_collision_pairs() {
            let (wa, wb) = (poses.world_from_link(la), poses.world_from_link(lb));
            for sa in &self.robot.links()[la].shapes {
                let (ca, ra) = sa.bounding_sphere_in_link();
                for sb in &self.robot.links()[lb].shapes {
                    let (cb, rb) = sb.bounding_sphere_in_link();
                    own.push((wa * ca - wb * cb).norm() - ra - rb);
                }
            }
        }
        (obstacle, own)
    }

    /// Linearised noise-free obstacle rows aᵀΔq ≤ c for robot shapes near them. Each row keeps
    /// `obstacle_margin_m`, or less where the goal configuration itself is closer (`goal`:
    /// its [`Self::clearances`]): bounding spheres are conservative, and a grasp goal may sit
    /// closer to the table than the margin.
    pub(super) fn obstacle_rows(
        &self,
        poses: &LinkPoses,
        reach_all: f64,
        goal: &(Vec<f64>, Vec<f64>),
    ) -> Vec<(Vec<f64>, f64)> {
        let n = self.robot.dof();
        let mut rows = Vec::new();
        let mut jac = Matrix6xX::zeros(n);
        // Never more than the goal's own clearance minus the slack, but never a penetration
        // where the goal is clear: at most half of a small positive goal clearance.
        let margin = |d_goal: Option<&f64>| {
            let m = self.s.obstacle_margin_m;
            d_goal.map_or(m, |&dg| {
                let g = dg - GOAL_CLEARANCE_SLACK_M;
                m.min(if dg > 0.0 { g.max(0.5 * dg) } else { g })
            })
        };
        let mut idx = 0usize;
        for (l, link) in self.robot.links().iter().enumerate() {
            let w = poses.world_from_link(l);
            for shape in &link.shapes {
                let (c, r) = shape.bounding_sphere_in_link();
                let c = w * c;
                for o in self.noise_free {
                    let d = o.signed_distance(&c) - r;
                    let m = margin(goal.0.get(idx));
                    idx += 1;
                    if d > ROW_DISTANCE_M + reach_all {
                        continue;
                    }
                    let h = 1e-6;
                    let grad_x = Vector3::new(
                        o.signed_distance(&(c + Vector3::x() * h)) - o.signed_distance(&(c - Vector3::x() * h)),
                        o.signed_distance(&(c + Vector3::y() * h)) - o.signed_distance(&(c - Vector3::y() * h)),
                        o.signed_distance(&(c + Vector3::z() * h)) - o.signed_distance(&(c - Vector3::z() * h)),
                    ) / (2.0 * h);
                    self.robot.jacobian(poses, l, &c, &mut jac);
                    let a: Vec<f64> = (0..n).map(|i| -(0..3).map(|k| grad_x[k] * jac[(k, i)]).sum::<f64>()).collect();
                    if a.iter().all(|v| v.abs() < 1e-12) {
                        continue; // a shape that no group joint moves
                    }
                    rows.push((a, (d - m).max(0.0)));
                }
            }
        }
        // Self-collision: the robot's self-collision link pairs, shape by shape (bounding
        // spheres), d + ∇dᵀΔq ≥ margin with ∇d = nᵀ(J_a − J_b), n the unit vector b → a.
        let mut jac_b = Matrix6xX::zeros(n);
        let mut idx = 0usize;
        for &(la, lb) in self.robot.self_collision_pairs() {
            let (wa, wb) = (poses.world_from_link(la), poses.world_from_link(lb));
            for sa in &self.robot.links()[la].shapes {
                let (ca, ra) = sa.bounding_sphere_in_link();
                let ca = wa * ca;
                for sb in &self.robot.links()[lb].shapes {
                    let (cb, rb) = sb.bounding_sphere_in_link();
                    let cb = wb * cb;
                    let dist = (ca - cb).norm();
                    let d = dist - ra - rb;
                    let m = margin(goal.1.get(idx));
                    idx += 1;
                    // Far pairs cannot meet within one step; overlapping bounding spheres of a
                    // valid state are an artefact of the approximation (meshes), not a contact.
                    if d > ROW_DISTANCE_M + reach_all || d < 0.0 || dist < 1e-9 {
                        continue;
                    }
                    let nrm = (ca - cb) / dist;
                    self.robot.jacobian(poses, la, &ca, &mut jac);
                    self.robot.jacobian(poses, lb, &cb, &mut jac_b);
                    let a: Vec<f64> =
                        (0..n).map(|i| -(0..3).map(|k| nrm[k] * (jac[(k, i)] - jac_b[(k, i)])).sum::<f64>()).collect();
                    if a.iter().all(|v| v.abs() < 1e-12) {
                        continue;
                    }
                    rows.push((a, (d - m).max(0.0)));
                }
            }
        }
        rows
    }
}

pub(super) fn bounding(robot: &RobotModel, link: usize) -> (Point3<f64>, f64) {
    let shapes = &robot.links()[link].shapes;
    if shapes.is_empty() {
        return (Point3::origin(), 0.0);
    }
    let c = shapes.iter().fold(Vector3::zeros(), |a, s| a + s.bounding_sphere_in_link().0.coords) / shapes.len() as f64;
    let c = Point3::from(c);
    let r = shapes
        .iter()
        .map(|s| (s.bounding_sphere_in_link().0 - c).norm() + s.bounding_sphere_in_link().1)
        .fold(0.0, f64::max);
    (c, r)
}

/// The path's risk ledger: settles each waypoint's bound on its fresh evaluation.
pub(super) struct Ledger {
    pub(super) chain: ChainBound,
    pub(super) mode: RiskAccounting,
    pub(super) budget: f64,
}

impl Ledger {
    /// Replaces the last waypoint's provisional risk (its step's linearised bound) by its bound
    /// on a fresh evaluation (`ev`) plus that of the states between it and the previous waypoint
    /// (`between`, in path order: the states `ssdf risk` checks on that segment); false (nothing
    /// changed) when that would break the budget.
    /// With `certified`, the steps come from the certifier and the step's linearised bound (the
    /// planning model's) does not enter.
    pub(super) fn settle(
        &mut self,
        between: &[Step],
        ev: &Step,
        waypoint_risk: &mut [f64],
        spent: &mut f64,
        certified: bool,
    ) -> bool {
        let last = waypoint_risk.len() - 1;
        let mut chain = None;
        let fresh = match self.mode {
            RiskAccounting::Boole => {
                let segment: f64 = between.iter().map(|b| b.fresh_risk).sum();
                // Alg. 1 as written: the larger of the linearised and the fresh Boole sum.
                segment + if certified { ev.fresh_risk } else { ev.fresh_risk.max(waypoint_risk[last]) }
            }
            RiskAccounting::Chain | RiskAccounting::ChainPrevious => {
                let mut trial = if between.is_empty() { None } else { Some(self.chain.clone()) };
                let mut total = 0.0;
                for b in between {
                    let t = trial.as_mut().expect("cloned for the states between");
                    let (inc, pending) = t.propose(&b.events);
                    t.accept(pending);
                    total += inc + b.culled_mass;
                }
                let (inc, pending) = trial.as_ref().unwrap_or(&self.chain).propose(&ev.events);
                chain = Some((trial, pending));
                total + inc + ev.culled_mass
            }
        };
        let new_spent = *spent - waypoint_risk[last] + fresh;
        if last > 0 && (new_spent.is_nan() || new_spent > self.budget) {
            return false;
        }
        if let Some((trial, pending)) = chain {
            if let Some(t) = trial {
                self.chain = t;
            }
            self.chain.accept(pending);
        }
        *spent = new_spent;
        waypoint_risk[last] = fresh;
        true
    }
}
