//! Inference of the link-frame model ([`crate::link_frame`]): exact forward kinematics, the
//! points in each link's frame, one network pass per link, and ∂μ/∂q by the chain rule
//! through the robot's Jacobian.
//!
//! For a world point x and link k with pose world_from_link_k(q) = (R_k, p_k):
//! y = R_kᵀ (x − p_k), ∂μ/∂x = R_k ∇_y μ, and ∂μ/∂q = −(R_k ∇_y μ)ᵀ J_v(x), J_v(x) the linear
//! rows of the geometric Jacobian of a point of link k at x (the point x moves by −J_v q̇
//! relative to the link).
//!
//! Beyond the training region (|y − c| > reach) the model answers μ = |y − c| − R, the
//! distance to the link's enclosing sphere — never above the true distance (conservative) —
//! and the trained σ. The planner's calls ([`crate::DistanceModel`]) answer so also for the
//! pairs farther than [`LinkFrameSdf::planner_skip_m`] from the enclosing sphere, whose risk
//! is negligible either way; [`LinkFrameSdf::eval_rows`] (the accuracy protocol) runs the
//! network on every pair of the region.

use std::sync::Arc;

use nalgebra::{Matrix6xX, Point3, Vector3};
use rayon::prelude::*;
use ssdf_robot::RobotModel;

use crate::infer::DistanceEval;
use crate::link_frame::{std_of, Encoding, LinkCache, LinkNet};
use crate::ModelError;

/// The trained link-frame networks with their link regions; a robot attached for the
/// kinematics ([`LinkFrameSdf::attach`]).
#[derive(Clone, Debug)]
pub struct LinkFrameSdf {
    /// One network per distance link, in output order.
    pub nets: Vec<LinkNet>,
    /// Their encodings (centre c and scale S per link).
    pub encodings: Vec<Encoding>,
    /// Radius of the training region around c (m).
    pub reach_m: f32,
    /// σ given to pairs answered without the network (m): the trained sensing σ.
    pub far_sigma_m: f32,
    robot: Option<Arc<RobotModel>>,
    /// Robot link index of each output.
    link_index: Vec<usize>,
}

/// One link's μ, σ and ∂μ/∂y (link frame) for many link-frame points.
pub(crate) struct LinkOut {
    pub mean: Vec<f32>,
    pub std: Vec<f32>,
    pub grad_y: Vec<[f32; 3]>,
}

impl LinkFrameSdf {
    /// A model from its parts (no robot attached).
    pub fn new(nets: Vec<LinkNet>, encodings: Vec<Encoding>, reach_m: f32, far_sigma_m: f32) -> Self {
        Self { nets, encodings, reach_m, far_sigma_m, robot: None, link_index: Vec::new() }
    }

    /// Attaches the robot whose kinematics put the points into the link frames; `links` are
    /// its link indices in output order.
    pub fn attach(&mut self, robot: &RobotModel, links: Vec<usize>) {
        self.robot = Some(Arc::new(robot.clone()));
        self.link_index = links;
    }

    fn robot(&self) -> Result<&RobotModel, ModelError> {
        self.robot.as_deref().ok_or_else(|| ModelError::Settings {
            field: "robot",
            message: "a link-frame model needs its robot's kinematics: load it with `NeuralSdf::for_robot`".into(),
        })
    }

    /// μ, σ and (with `grad`) ∂μ/∂y of link `k` at link-frame points `ys`. Points farther
    /// than `skip_m` from the link's enclosing sphere, or beyond the training region, get the
    /// enclosing-sphere distance (a lower bound) and the trained σ without the network.
    pub(crate) fn eval_link(
        &self,
        k: usize,
        ys: &[[f32; 3]],
        grad: bool,
        skip_m: f32,
        cache: &mut LinkCache,
    ) -> LinkOut {
        let e = &self.encodings[k];
        let net = &self.nets[k];
        let (c, r, reach) = (e.centre_in_link, e.radius_m, self.reach_m);
        let d = e.dim();
        let rows = ys.len();
        let mut radial = Vec::with_capacity(rows);
        let mut net_rows = Vec::with_capacity(rows);
        let mut warps = Vec::with_capacity(rows);
        for (i, y) in ys.iter().enumerate() {
            let u = [y[0] - c[0], y[1] - c[1], y[2] - c[2]];
            let t = (u[0] * u[0] + u[1] * u[1] + u[2] * u[2]).sqrt();
            radial.push((u, t));
            if t <= reach && t - r <= skip_m {
                net_rows.push(i);
                warps.push(e.warp(*y));
            }
        }
        cache.input.resize(net_rows.len() * d, 0.0);
        for (j, (w, _)) in warps.iter().enumerate() {
            e.features(*w, &mut cache.input[j * d..(j + 1) * d]);
        }
        if !net_rows.is_empty() {
            net.forward(net_rows.len(), cache);
        }
        let mut mean: Vec<f32> = radial.iter().map(|&(_, t)| t - r).collect();
        let mut std = vec![self.far_sigma_m; rows];
        for (j, &i) in net_rows.iter().enumerate() {
            let o = &cache.out[2 * j..2 * j + 2];
            mean[i] += e.scale_m * o[0];
            std[i] = std_of(o[1]);
        }
        let mut grad_y = Vec::new();
        if grad {
            grad_y.extend(radial.iter().map(|&(u, t)| if t > 0.0 { [u[0] / t, u[1] / t, u[2] / t] } else { [0.0; 3] }));
            if !net_rows.is_empty() {
                let mut g = Vec::new();
                net.mean_input_gradient(cache, &mut g);
                for (j, (&i, &(w, jac))) in net_rows.iter().zip(&warps).enumerate() {
                    // S · ∂o_μ/∂w · ∂w/∂y (∂w/∂y carries the 1/S).
                    let gw = e.features_vjp(w, &g[j * d..(j + 1) * d]);
                    for (b, o) in grad_y[i].iter_mut().enumerate() {
                        *o += e.scale_m * (0..3).map(|a| gw[a] * jac[a][b]).sum::<f32>();
                    }
                }
            }
        }
        LinkOut { mean, std, grad_y }
    }

    /// μ and σ (m) of link `k` (output order) at points given in that link's own frame:
    /// the networks without the kinematics.
    pub fn eval_link_frame_points(&self, k: usize, points_in_link: &[[f64; 3]]) -> Vec<(f64, f64)> {
        let ys: Vec<[f32; 3]> = points_in_link.iter().map(|p| p.map(|v| v as f32)).collect();
        let o = self.eval_link(k, &ys, false, f32::INFINITY, &mut LinkCache::default());
        o.mean.iter().zip(&o.std).map(|(&m, &s)| (m as f64, s as f64)).collect()
    }

    /// Rows of (q, x): `qs` is `[rows, n]`. Consecutive rows with the same q share one FK.
    /// Every pair within the training region goes through its link's network.
    pub fn eval_rows(
        &self,
        qs: &[f64],
        points: &[[f64; 3]],
        with_jacobian: bool,
        out: &mut DistanceEval,
    ) -> Result<(), ModelError> {
        self.eval_rows_skip(qs, points, with_jacobian, f32::INFINITY, out)
    }

    /// The distance beyond which the planner's calls skip a pair's network
    /// ([`Self::eval_rows_skip`]): 0.3 m from the link's enclosing sphere, or 15 σ where the
    /// trained σ is larger — a per-pair tail below Q(15) ≈ 4e-51 before the sphere's radius.
    pub fn planner_skip_m(&self) -> f32 {
        (0.3f32).max(15.0 * self.far_sigma_m)
    }

    /// [`Self::eval_rows`], except that pairs farther than `skip_m` from their link's enclosing
    /// sphere get that distance — never above the true distance, so every risk computed from
    /// it is an upper bound — and the trained σ, without the network.
    pub fn eval_rows_skip(
        &self,
        qs: &[f64],
        points: &[[f64; 3]],
        with_jacobian: bool,
        skip_m: f32,
        out: &mut DistanceEval,
    ) -> Result<(), ModelError> {
        let robot = self.robot()?;
        let n = robot.dof();
        let kk = self.nets.len();
        let rows = points.len();
        if qs.len() != rows * n {
            return Err(ModelError::Settings {
                field: "q",
                message: format!("expected {} values, got {}", rows * n, qs.len()),
            });
        }
        if let Some(v) = qs.iter().chain(points.iter().flatten()).find(|v| !v.is_finite()) {
            return Err(ModelError::Settings { field: "input", message: format!("non-finite value {v}") });
        }
        // Link-frame points per link, and the segments of rows sharing a configuration.
        let mut ys = vec![Vec::with_capacity(rows); kk];
        let mut segments: Vec<(usize, usize)> = Vec::new();
        let mut poses = robot.new_poses();
        for r in 0..rows {
            let q = &qs[r * n..(r + 1) * n];
            if r == 0 || q != &qs[(r - 1) * n..r * n] {
                robot.fk(q, &mut poses)?;
                segments.push((r, r));
            }
            segments.last_mut().expect("a segment").1 = r + 1;
            let x = Point3::from(points[r]);
            for (k, &l) in self.link_index.iter().enumerate() {
                let y = poses.world_from_link(l).inverse_transform_point(&x);
                ys[k].push([y.x as f32, y.y as f32, y.z as f32]);
            }
        }
        let outs: Vec<LinkOut> = (0..kk)
            .into_par_iter()
            .map_init(LinkCache::default, |cache, k| self.eval_link(k, &ys[k], with_jacobian, skip_m, cache))
            .collect();
        out.rows = rows;
        out.n_links = kk;
        out.dof = n;
        out.mean.resize(rows * kk, 0.0);
        out.std.resize(rows * kk, 0.0);
        for (k, o) in outs.iter().enumerate() {
            for r in 0..rows {
                out.mean[r * kk + k] = o.mean[r] as f64;
                out.std[r * kk + k] = o.std[r] as f64;
            }
        }
        out.dmean_dq.clear();
        if with_jacobian {
            out.dmean_dq.resize(rows * kk * n, 0.0);
            let mut jac = Matrix6xX::zeros(n);
            for &(a, b) in &segments {
                robot.fk(&qs[a * n..(a + 1) * n], &mut poses)?;
                for (r, p) in points.iter().enumerate().take(b).skip(a) {
                    let x = Point3::from(*p);
                    for (k, &l) in self.link_index.iter().enumerate() {
                        let gx = self.world_gradient(&poses, l, outs[k].grad_y[r]);
                        let dq = &mut out.dmean_dq[(r * kk + k) * n..(r * kk + k + 1) * n];
                        chain_q(robot, &poses, l, &x, &gx, &mut jac, dq);
                    }
                }
            }
        }
        crate::infer::check_outputs(out)
    }

    /// ∂μ/∂x in the world of a link-frame gradient.
    fn world_gradient(&self, poses: &ssdf_robot::LinkPoses, link: usize, gy: [f32; 3]) -> Vector3<f64> {
        poses.world_from_link(link).rotation * Vector3::new(gy[0] as f64, gy[1] as f64, gy[2] as f64)
    }

    /// μ, σ of every (point, link) at configuration `q`, then ∂μ/∂q and ∂μ/∂x of the pairs
    /// `select` picks: one forward pass per link over all points, then a forward and reverse
    /// pass per link over the chosen points only.
    pub fn eval_select(
        &self,
        q: &[f64],
        points: &[[f64; 3]],
        select: &mut dyn FnMut(&DistanceEval) -> Vec<(usize, usize)>,
        out: &mut DistanceEval,
        grads: &mut crate::PairGradients,
    ) -> Result<(), ModelError> {
        let robot = self.robot()?;
        let n = robot.dof();
        let kk = self.nets.len();
        if q.len() != n {
            return Err(ModelError::Settings {
                field: "q",
                message: format!("the model has {n} joints, got {} values", q.len()),
            });
        }
        let qs: Vec<f64> = q.iter().copied().cycle().take(n * points.len()).collect();
        let skip = self.planner_skip_m();
        self.eval_rows_skip(&qs, points, false, skip, out)?;
        let pairs = select(out);
        crate::infer::check_pairs(&pairs, points.len(), kk)?;
        let mut poses = robot.new_poses();
        robot.fk(q, &mut poses)?;
        // Per link, the chosen points in its frame.
        let mut by_link: Vec<Vec<usize>> = vec![Vec::new(); kk];
        for (i, &(_, k)) in pairs.iter().enumerate() {
            by_link[k].push(i);
        }
        let outs: Vec<Vec<[f32; 3]>> = by_link
            .par_iter()
            .enumerate()
            .map_init(LinkCache::default, |cache, (k, idx)| {
                if idx.is_empty() {
                    return Vec::new();
                }
                let l = self.link_index[k];
                let ys: Vec<[f32; 3]> = idx
                    .iter()
                    .map(|&i| {
                        let y = poses.world_from_link(l).inverse_transform_point(&Point3::from(points[pairs[i].0]));
                        [y.x as f32, y.y as f32, y.z as f32]
                    })
                    .collect();
                self.eval_link(k, &ys, true, skip, cache).grad_y
            })
            .collect();
        grads.dof = n;
        grads.dmean_dq.clear();
        grads.dmean_dq.resize(pairs.len() * n, 0.0);
        grads.dmean_dx.clear();
        grads.dmean_dx.resize(pairs.len() * 3, 0.0);
        let mut jac = Matrix6xX::zeros(n);
        for (k, idx) in by_link.iter().enumerate() {
            let l = self.link_index[k];
            for (j, &i) in idx.iter().enumerate() {
                let x = Point3::from(points[pairs[i].0]);
                let gx = self.world_gradient(&poses, l, outs[k][j]);
                chain_q(robot, &poses, l, &x, &gx, &mut jac, &mut grads.dmean_dq[i * n..(i + 1) * n]);
                grads.dmean_dx[i * 3..i * 3 + 3].copy_from_slice(gx.as_slice());
            }
        }
        if let Some(v) = grads.dmean_dq.iter().chain(&grads.dmean_dx).find(|v| !v.is_finite()) {
            return Err(ModelError::Format {
                path: "model".into(),
                message: format!("the network's gradient holds a non-finite value ({v}): its weights are unusable"),
            });
        }
        Ok(())
    }
}

/// ∂μ/∂q = −(∂μ/∂x)ᵀ J_v(x) for link `link` at world point `x` (see the module docs).
fn chain_q(
    robot: &RobotModel,
    poses: &ssdf_robot::LinkPoses,
    link: usize,
    x: &Point3<f64>,
    gx: &Vector3<f64>,
    jac: &mut Matrix6xX<f64>,
    out: &mut [f64],
) {
    robot.jacobian(poses, link, x, jac);
    for (i, o) in out.iter_mut().enumerate() {
        let c = jac.column(i);
        *o = -(gx.x * c[0] + gx.y * c[1] + gx.z * c[2]);
    }
}
