//! An oracle [`DistanceModel`]: the exact signed distance of the robot's own geometry to each
//! point, a fixed σ (the sensor's), and ∂μ/∂q from the kinematics. It lets the planner be tested
//! independently of any training.

use nalgebra::{Matrix6xX, Point3};
use ssdf_model::{DistanceEval, DistanceModel, ModelError};
use ssdf_robot::{Geometry, RobotModel};

/// Exact distances with a known σ.
pub struct OracleDistance {
    robot: RobotModel,
    sigma_m: f64,
    names: Vec<String>,
}

impl OracleDistance {
    /// An oracle for `robot`'s distance links with noise σ (m).
    pub fn new(robot: RobotModel, sigma_m: f64) -> Self {
        let names = robot.distance_links().iter().map(|&l| robot.links()[l].name.clone()).collect();
        Self { robot, sigma_m, names }
    }
}

impl DistanceModel for OracleDistance {
    fn link_names(&self) -> &[String] {
        &self.names
    }

    fn dof(&self) -> usize {
        self.robot.dof()
    }

    fn eval_points(&self, q: &[f64], points: &[[f64; 3]], out: &mut DistanceEval) -> Result<(), ModelError> {
        self.robot.check_dof(q)?;
        let n = self.robot.dof();
        let links = self.robot.distance_links();
        let k = links.len();
        out.rows = points.len();
        out.n_links = k;
        out.dof = n;
        out.mean.resize(points.len() * k, 0.0);
        out.std.clear();
        out.std.resize(points.len() * k, self.sigma_m);
        out.dmean_dq.resize(points.len() * k * n, 0.0);
        let mut poses = self.robot.new_poses();
        self.robot.fk_unchecked(q, &mut poses);
        let mut jac = Matrix6xX::zeros(n);
        for (r, p) in points.iter().enumerate() {
            let p = Point3::from(*p);
            for (j, &l) in links.iter().enumerate() {
                let w = poses.world_from_link(l);
                let p_link = w.inverse_transform_point(&p);
                // The shape that attains the minimum, and the gradient of its distance in the
                // world: for a sphere, the unit vector from its centre to the point.
                let mut best = (f64::INFINITY, None);
                for s in &self.robot.links()[l].shapes {
                    let d = s.signed_distance_in_link(&p_link);
                    if d < best.0 {
                        best = (d, Some(s));
                    }
                }
                out.mean[r * k + j] = best.0;
                let grad = &mut out.dmean_dq[(r * k + j) * n..(r * k + j + 1) * n];
                let Some(shape) = best.1 else {
                    grad.fill(0.0);
                    continue;
                };
                // ∂d/∂q = −∇ₓd · ∂x_link_point/∂q, where the nearest surface point moves with the
                // link: the geometric Jacobian at the point p (as fixed to the link).
                let normal = match shape.geometry {
                    Geometry::Sphere { .. } => {
                        let c = w * shape.link_from_shape * Point3::origin();
                        (p - c).normalize()
                    }
                    _ => {
                        let h = 1e-6;
                        let f = |dp: nalgebra::Vector3<f64>| self.robot.signed_distance(&poses, l, &(p + dp));
                        nalgebra::Vector3::new(
                            f(nalgebra::Vector3::x() * h) - f(-nalgebra::Vector3::x() * h),
                            f(nalgebra::Vector3::y() * h) - f(-nalgebra::Vector3::y() * h),
                            f(nalgebra::Vector3::z() * h) - f(-nalgebra::Vector3::z() * h),
                        ) / (2.0 * h)
                    }
                };
                self.robot.jacobian(&poses, l, &p, &mut jac);
                for (i, g) in grad.iter_mut().enumerate() {
                    *g = -(0..3).map(|a| normal[a] * jac[(a, i)]).sum::<f64>();
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    #[test]
    fn oracle_gradient_matches_finite_differences() {
        let robot = RobotModel::fetch();
        let oracle = OracleDistance::new(robot.clone(), 0.02);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let mut q = vec![0.0; 8];
        for _ in 0..10 {
            robot.sample_configuration(&mut rng, &mut q);
            let pts: Vec<[f64; 3]> = (0..20)
                .map(|_| [rng.gen_range(-0.3..1.0), rng.gen_range(-0.8..0.8), rng.gen_range(0.3..1.5)])
                .collect();
            let mut e = DistanceEval::default();
            oracle.eval_points(&q, &pts, &mut e).unwrap();
            for i in 0..8 {
                let h = 1e-6;
                let (mut ep, mut em) = (DistanceEval::default(), DistanceEval::default());
                let mut qp = q.clone();
                qp[i] += h;
                let mut qm = q.clone();
                qm[i] -= h;
                oracle.eval_points(&qp, &pts, &mut ep).unwrap();
                oracle.eval_points(&qm, &pts, &mut em).unwrap();
                for r in 0..pts.len() {
                    for k in 0..11 {
                        let fd = (ep.mean(r, k) - em.mean(r, k)) / (2.0 * h);
                        // Skip points where the nearest sphere switches within ±h (kinks).
                        if (ep.mean(r, k) - e.mean(r, k) - (e.mean(r, k) - em.mean(r, k))).abs() > 1e-9 {
                            continue;
                        }
                        assert!(
                            (fd - e.dmean_dq(r, k)[i]).abs() < 1e-5,
                            "q{i} row {r} link {k}: {fd} vs {}",
                            e.dmean_dq(r, k)[i]
                        );
                    }
                }
            }
        }
    }
}
