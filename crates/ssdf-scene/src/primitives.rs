//! Obstacle primitives with poses (MoveIt conventions) and their exact signed distances.

use nalgebra::{Isometry3, Point3, Quaternion, Translation3, UnitQuaternion, Vector3};
use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::error::{field_err, SceneError};

/// Largest |coordinate| of an obstacle's position (m).
pub const MAX_POSITION_M: f64 = 1e6;
/// Largest size (full side, radius or height) of a primitive (m): a scene this large is not a
/// robot's workspace.
pub const MAX_PRIMITIVE_SIZE_M: f64 = 1000.0;

/// A pose: position (m) and orientation quaternion [x, y, z, w] (MoveIt order).
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq)]
pub struct Pose {
    /// Position (m).
    pub position: [f64; 3],
    /// Orientation quaternion [x, y, z, w] (normalised on use).
    pub orientation_xyzw: [f64; 4],
}

impl Pose {
    /// The identity pose at a position.
    pub fn at(position: [f64; 3]) -> Self {
        Self { position, orientation_xyzw: [0.0, 0.0, 0.0, 1.0] }
    }

    /// As an isometry (`world_from_object`).
    pub fn isometry(&self) -> Isometry3<f64> {
        let [x, y, z, w] = self.orientation_xyzw;
        Isometry3::from_parts(
            Translation3::new(self.position[0], self.position[1], self.position[2]),
            UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z)),
        )
    }

    /// From an isometry.
    pub fn from_isometry(iso: &Isometry3<f64>) -> Self {
        let t = iso.translation.vector;
        let q = iso.rotation.coords; // i, j, k, w
        Self { position: [t.x, t.y, t.z], orientation_xyzw: [q[0], q[1], q[2], q[3]] }
    }

    /// Checks finiteness and a non-zero quaternion.
    pub fn validate(&self, context: &str) -> Result<(), SceneError> {
        if !self.position.iter().all(|v| v.is_finite() && v.abs() <= MAX_POSITION_M) {
            return Err(field_err(
                context,
                "position",
                format!("{:?} must be finite and within ±{MAX_POSITION_M:e} m", self.position),
            ));
        }
        let n: f64 = self.orientation_xyzw.iter().map(|v| v * v).sum::<f64>().sqrt();
        if !n.is_finite() || n < 1e-9 {
            return Err(field_err(
                context,
                "orientation",
                format!("{:?} is not a valid quaternion", self.orientation_xyzw),
            ));
        }
        Ok(())
    }
}

/// A primitive shape in its own frame (MoveIt conventions: box full size, cylinder along z
/// with [height, radius]).
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum Primitive {
    /// Box with full side lengths (m).
    Box {
        /// [x, y, z] full size (m).
        size_m: [f64; 3],
    },
    /// Cylinder along z, centred.
    Cylinder {
        /// Radius (m).
        radius_m: f64,
        /// Full height (m).
        height_m: f64,
    },
    /// Sphere.
    Sphere {
        /// Radius (m).
        radius_m: f64,
    },
}

impl Primitive {
    /// Checks that every dimension is positive and finite.
    pub fn validate(&self, context: &str) -> Result<(), SceneError> {
        let pos = |name: &str, v: f64| {
            if v.is_finite() && v > 0.0 && v <= MAX_PRIMITIVE_SIZE_M {
                Ok(())
            } else {
                Err(field_err(context, name, format!("must be a length in (0, {MAX_PRIMITIVE_SIZE_M}] m, got {v}")))
            }
        };
        match *self {
            Primitive::Box { size_m } => {
                for (a, v) in ["x", "y", "z"].iter().zip(size_m) {
                    pos(&format!("size_m.{a}"), v)?;
                }
                Ok(())
            }
            Primitive::Cylinder { radius_m, height_m } => {
                pos("radius_m", radius_m)?;
                pos("height_m", height_m)
            }
            Primitive::Sphere { radius_m } => pos("radius_m", radius_m),
        }
    }

    /// Exact signed distance from a point in the primitive's frame (negative inside).
    pub fn signed_distance_local(&self, p: &Point3<f64>) -> f64 {
        match *self {
            Primitive::Box { size_m } => {
                let h = Vector3::from(size_m) * 0.5;
                let q = p.coords.abs() - h;
                q.sup(&Vector3::zeros()).norm() + q.max().min(0.0)
            }
            Primitive::Cylinder { radius_m, height_m } => {
                let dr = (p.x * p.x + p.y * p.y).sqrt() - radius_m;
                let dz = p.z.abs() - 0.5 * height_m;
                (dr.max(0.0).powi(2) + dz.max(0.0).powi(2)).sqrt() + dr.max(dz).min(0.0)
            }
            Primitive::Sphere { radius_m } => p.coords.norm() - radius_m,
        }
    }

    /// Radius of a sphere about the frame origin that contains the primitive.
    pub fn bounding_radius(&self) -> f64 {
        match *self {
            Primitive::Box { size_m } => 0.5 * Vector3::from(size_m).norm(),
            Primitive::Cylinder { radius_m, height_m } => (radius_m * radius_m + 0.25 * height_m * height_m).sqrt(),
            Primitive::Sphere { radius_m } => radius_m,
        }
    }

    /// Surface area (m²).
    pub fn area(&self) -> f64 {
        match *self {
            Primitive::Box { size_m: [a, b, c] } => 2.0 * (a * b + b * c + a * c),
            Primitive::Cylinder { radius_m: r, height_m: h } => 2.0 * std::f64::consts::PI * r * (r + h),
            Primitive::Sphere { radius_m: r } => 4.0 * std::f64::consts::PI * r * r,
        }
    }

    /// A point uniformly distributed on the surface (primitive frame).
    pub fn sample_surface<R: Rng + ?Sized>(&self, rng: &mut R) -> Point3<f64> {
        match *self {
            Primitive::Box { size_m: [a, b, c] } => {
                let areas = [b * c, b * c, a * c, a * c, a * b, a * b];
                let total: f64 = areas.iter().sum();
                let mut t = rng.gen_range(0.0..total);
                let mut face = 0;
                while face < 5 && t >= areas[face] {
                    t -= areas[face];
                    face += 1;
                }
                let (u, v) = (rng.gen_range(-0.5..0.5), rng.gen_range(-0.5..0.5));
                let s = if face % 2 == 0 { 0.5 } else { -0.5 };
                match face / 2 {
                    0 => Point3::new(s * a, u * b, v * c),
                    1 => Point3::new(u * a, s * b, v * c),
                    _ => Point3::new(u * a, v * b, s * c),
                }
            }
            Primitive::Cylinder { radius_m: r, height_m: h } => {
                let side = 2.0 * std::f64::consts::PI * r * h;
                let cap = std::f64::consts::PI * r * r;
                let t = rng.gen_range(0.0..side + 2.0 * cap);
                let ang = rng.gen_range(0.0..std::f64::consts::TAU);
                if t < side {
                    Point3::new(r * ang.cos(), r * ang.sin(), rng.gen_range(-0.5..0.5) * h)
                } else {
                    let rho = r * rng.gen_range(0.0f64..1.0).sqrt();
                    let z = if t < side + cap { 0.5 * h } else { -0.5 * h };
                    Point3::new(rho * ang.cos(), rho * ang.sin(), z)
                }
            }
            Primitive::Sphere { radius_m: r } => {
                let v: [f64; 3] = rand_distr::UnitSphere.sample(rng);
                Point3::from(Vector3::from(v) * r)
            }
        }
    }
}

use rand_distr::Distribution;

/// A named obstacle: a primitive at a pose (base frame).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Obstacle {
    /// Name (MoveIt collision object id).
    pub name: String,
    /// Shape.
    pub shape: Primitive,
    /// Pose in the base frame.
    pub pose: Pose,
}

impl Obstacle {
    /// Signed distance from a world (base-frame) point.
    pub fn signed_distance(&self, point_in_world: &Point3<f64>) -> f64 {
        let p = self.pose.isometry().inverse_transform_point(point_in_world);
        self.shape.signed_distance_local(&p)
    }

    /// Checks shape and pose.
    pub fn validate(&self, context: &str) -> Result<(), SceneError> {
        let ctx = format!("{context}: obstacle '{}'", self.name);
        self.shape.validate(&ctx)?;
        self.pose.validate(&ctx)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn surface_samples_lie_on_the_surface() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        for p in [
            Primitive::Box { size_m: [0.2, 0.02, 0.4] },
            Primitive::Cylinder { radius_m: 0.03, height_m: 0.12 },
            Primitive::Sphere { radius_m: 0.1 },
        ] {
            for _ in 0..2000 {
                let s = p.sample_surface(&mut rng);
                assert!(p.signed_distance_local(&s).abs() < 1e-12, "{p:?} {s}");
            }
        }
    }

    #[test]
    fn rotated_obstacle_distance() {
        // A box rotated 90° about z: its long x side now runs along y.
        let o = Obstacle {
            name: "b".into(),
            shape: Primitive::Box { size_m: [1.0, 0.2, 0.2] },
            pose: Pose { position: [1.0, 0.0, 0.0], orientation_xyzw: [0.0, 0.0, (0.5f64).sqrt(), (0.5f64).sqrt()] },
        };
        assert!((o.signed_distance(&Point3::new(1.0, 0.7, 0.0)) - 0.2).abs() < 1e-12);
        assert!((o.signed_distance(&Point3::new(1.3, 0.0, 0.0)) - 0.2).abs() < 1e-12);
        assert!(o.validate("t").is_ok());
        let bad = Obstacle { shape: Primitive::Cylinder { radius_m: -0.1, height_m: 1.0 }, ..o };
        assert!(bad.validate("t").unwrap_err().to_string().contains("radius_m"));
    }
}
