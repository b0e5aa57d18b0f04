//! Link collision geometry and exact point signed distances.
//!
//! Primitives follow URDF conventions (box = full size given, stored as half extents; cylinder and
//! capsule along the shape's local z axis). Meshes are replaced by their convex hull, as physics
//! engines (PyBullet, the paper's ground truth, §V-A) do.

use std::sync::Arc;

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use parry3d_f64::shape::SharedShape;

use crate::RobotError;

/// One piece of collision geometry of a link, in the link frame.
#[derive(Clone, Debug)]
pub struct CollisionShape {
    /// Pose of the shape's own frame in the link frame (the URDF `<collision><origin>`).
    pub link_from_shape: Isometry3<f64>,
    /// The geometry, in the shape frame.
    pub geometry: Geometry,
    /// The same geometry as a parry shape (for shape–shape intersection tests).
    pub(crate) parry: SharedShape,
    /// Pose of the parry shape in the link frame (parry cylinders run along y, ours along z).
    pub(crate) link_from_parry: Isometry3<f64>,
    /// Centre and radius of a sphere bounding the shape, in the link frame.
    pub(crate) bounding_centre_in_link: Point3<f64>,
    pub(crate) bounding_radius_m: f64,
}

/// The kinds of collision geometry.
#[derive(Clone, Debug)]
pub enum Geometry {
    /// A sphere centred at the shape origin.
    Sphere {
        /// Radius (m).
        radius_m: f64,
    },
    /// An axis-aligned box centred at the shape origin.
    Box {
        /// Half of the full size along x, y, z (m).
        half_extents_m: Vector3<f64>,
    },
    /// A cylinder along the shape's z axis, centred at the origin.
    Cylinder {
        /// Radius (m).
        radius_m: f64,
        /// Half of the length along z (m).
        half_length_m: f64,
    },
    /// A capsule (swept sphere) along the shape's z axis, centred at the origin.
    Capsule {
        /// Radius (m).
        radius_m: f64,
        /// Half of the length of the core segment along z (m).
        half_length_m: f64,
    },
    /// The convex hull of a mesh (already scaled), in the shape frame.
    ConvexMesh(Arc<ConvexHull>),
}

impl Geometry {
    /// Short name of the kind: `sphere`, `box`, `cylinder`, `capsule`, `convex_mesh`.
    pub fn kind_name(&self) -> &'static str {
        match self {
            Geometry::Sphere { .. } => "sphere",
            Geometry::Box { .. } => "box",
            Geometry::Cylinder { .. } => "cylinder",
            Geometry::Capsule { .. } => "capsule",
            Geometry::ConvexMesh(_) => "convex_mesh",
        }
    }

    /// Exact signed distance (m) from a point given in the shape frame: positive outside,
    /// negative inside (minus the distance to the surface).
    pub fn signed_distance(&self, p: &Point3<f64>) -> f64 {
        match self {
            Geometry::Sphere { radius_m } => p.coords.norm() - radius_m,
            Geometry::Box { half_extents_m } => {
                let q = p.coords.abs() - half_extents_m;
                let outside = q.sup(&Vector3::zeros()).norm();
                let inside = q.max().min(0.0);
                outside + inside
            }
            Geometry::Cylinder { radius_m, half_length_m } => {
                let dr = (p.x * p.x + p.y * p.y).sqrt() - radius_m;
                let dz = p.z.abs() - half_length_m;
                let outside = (dr.max(0.0).powi(2) + dz.max(0.0).powi(2)).sqrt();
                outside + dr.max(dz).min(0.0)
            }
            Geometry::Capsule { radius_m, half_length_m } => {
                let z = p.z.clamp(-half_length_m, *half_length_m);
                (p.coords - Vector3::new(0.0, 0.0, z)).norm() - radius_m
            }
            Geometry::ConvexMesh(hull) => hull.signed_distance(p),
        }
    }

    /// Builds the parry shape and its pose relative to our shape frame.
    fn to_parry(&self) -> (SharedShape, Isometry3<f64>) {
        match self {
            Geometry::Sphere { radius_m } => (SharedShape::ball(*radius_m), Isometry3::identity()),
            Geometry::Box { half_extents_m } => {
                (SharedShape::cuboid(half_extents_m.x, half_extents_m.y, half_extents_m.z), Isometry3::identity())
            }
            Geometry::Cylinder { radius_m, half_length_m } => (
                SharedShape::cylinder(*half_length_m, *radius_m),
                // parry's cylinder runs along y; rotating +90° about x maps y onto z.
                Isometry3::from_parts(
                    Translation3::identity(),
                    UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::FRAC_PI_2),
                ),
            ),
            Geometry::Capsule { radius_m, half_length_m } => {
                (SharedShape::capsule_z(*half_length_m, *radius_m), Isometry3::identity())
            }
            Geometry::ConvexMesh(hull) => (hull.parry.clone(), Isometry3::identity()),
        }
    }

    /// A sphere (centre in the shape frame, radius) that contains the shape.
    fn bounding_sphere(&self) -> (Point3<f64>, f64) {
        match self {
            Geometry::Sphere { radius_m } => (Point3::origin(), *radius_m),
            Geometry::Box { half_extents_m } => (Point3::origin(), half_extents_m.norm()),
            Geometry::Cylinder { radius_m, half_length_m } => {
                (Point3::origin(), (radius_m * radius_m + half_length_m * half_length_m).sqrt())
            }
            Geometry::Capsule { radius_m, half_length_m } => (Point3::origin(), radius_m + half_length_m),
            Geometry::ConvexMesh(hull) => {
                let (lo, hi) = hull.aabb();
                let c = nalgebra::center(&lo, &hi);
                let r = hull.vertices.iter().map(|v| (v - c).norm()).fold(0.0, f64::max);
                (c, r)
            }
        }
    }
}

impl CollisionShape {
    /// Builds a collision shape, validating its numbers. `context` names the shape in errors.
    pub fn new(link_from_shape: Isometry3<f64>, geometry: Geometry, context: &str) -> Result<Self, RobotError> {
        let bad = |message: String| RobotError::BadNumber { context: context.to_string(), message };
        let positive = |name: &str, v: f64| -> Result<(), RobotError> {
            if !v.is_finite() || v <= 0.0 {
                return Err(bad(format!("{name} must be a positive finite number, got {v}")));
            }
            Ok(())
        };
        match &geometry {
            Geometry::Sphere { radius_m } => positive("sphere radius", *radius_m)?,
            Geometry::Box { half_extents_m } => {
                for v in half_extents_m.iter() {
                    positive("box size", 2.0 * v)?;
                }
            }
            Geometry::Cylinder { radius_m, half_length_m } => {
                positive("cylinder radius", *radius_m)?;
                positive("cylinder length", 2.0 * half_length_m)?;
            }
            Geometry::Capsule { radius_m, half_length_m } => {
                positive("capsule radius", *radius_m)?;
                if !half_length_m.is_finite() || *half_length_m < 0.0 {
                    return Err(bad(format!("capsule length must be >= 0, got {}", 2.0 * half_length_m)));
                }
            }
            Geometry::ConvexMesh(_) => {}
        }
        let t = link_from_shape.translation.vector;
        if !t.iter().all(|v| v.is_finite()) || !link_from_shape.rotation.coords.iter().all(|v| v.is_finite()) {
            return Err(bad("origin is not finite".into()));
        }
        let (parry, shape_from_parry) = geometry.to_parry();
        let (c, r) = geometry.bounding_sphere();
        Ok(Self {
            link_from_shape,
            parry,
            link_from_parry: link_from_shape * shape_from_parry,
            bounding_centre_in_link: link_from_shape * c,
            bounding_radius_m: r,
            geometry,
        })
    }

    /// Signed distance (m) from a point given in the link frame.
    #[inline]
    pub fn signed_distance_in_link(&self, point_in_link: &Point3<f64>) -> f64 {
        let p = self.link_from_shape.inverse_transform_point(point_in_link);
        self.geometry.signed_distance(&p)
    }

    /// The parry shape for intersection tests and its pose in the link frame.
    pub fn parry_shape(&self) -> (&SharedShape, &Isometry3<f64>) {
        (&self.parry, &self.link_from_parry)
    }

    /// Centre (link frame) and radius (m) of a sphere bounding this shape.
    pub fn bounding_sphere_in_link(&self) -> (Point3<f64>, f64) {
        (self.bounding_centre_in_link, self.bounding_radius_m)
    }
}

/// A convex polyhedron: the convex hull of a mesh, with its outward facet planes.
#[derive(Debug)]
pub struct ConvexHull {
    /// Hull vertices (shape frame, m).
    pub vertices: Vec<Point3<f64>>,
    /// Hull triangles (indices into `vertices`, counter-clockwise seen from outside).
    pub triangles: Vec<[u32; 3]>,
    /// Outward unit normal and offset of each triangle's plane: `n·p − offset` is the signed
    /// distance of `p` to that plane.
    planes: Vec<(Vector3<f64>, f64)>,
    /// Bounding sphere (centre, radius) of each triangle, for pruning.
    tri_spheres: Vec<(Point3<f64>, f64)>,
    parry: SharedShape,
}

impl ConvexHull {
    /// Convex hull of a point set (at least 4 points not all in one plane).
    pub fn from_points(points: &[Point3<f64>], context: &str) -> Result<Self, RobotError> {
        let err = |message: String| RobotError::Mesh { path: context.to_string(), message };
        if let Some(p) = points.iter().find(|p| !p.coords.iter().all(|v| v.is_finite())) {
            return Err(err(format!("vertex {p} is not finite")));
        }
        let (vertices, triangles) = parry3d_f64::transformation::try_convex_hull(points)
            .map_err(|e| err(format!("convex hull failed: {e}")))?;
        if triangles.len() < 4 {
            return Err(err("mesh is degenerate (flat or too few points): no 3-D convex hull".into()));
        }
        let centroid = vertices.iter().fold(Vector3::zeros(), |a, v| a + v.coords) / vertices.len() as f64;
        let mut planes = Vec::with_capacity(triangles.len());
        let mut kept = Vec::with_capacity(triangles.len());
        for t in &triangles {
            let [a, b, c] = t.map(|i| vertices[i as usize]);
            let n = (b - a).cross(&(c - a));
            let norm = n.norm();
            if norm < 1e-14 {
                continue; // sliver triangle: its plane is ill-defined and the others cover it.
            }
            let mut n = n / norm;
            let mut tri = *t;
            if n.dot(&(a.coords - centroid)) < 0.0 {
                n = -n;
                tri.swap(1, 2);
            }
            planes.push((n, n.dot(&a.coords)));
            kept.push(tri);
        }
        // Enclosed volume (divergence theorem over the outward triangles): zero for a flat mesh.
        let volume: f64 = kept
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(|i| vertices[i as usize].coords - centroid);
                a.dot(&b.cross(&c)) / 6.0
            })
            .sum();
        let (lo, hi) = vertices
            .iter()
            .fold((Vector3::repeat(f64::INFINITY), Vector3::repeat(f64::NEG_INFINITY)), |(lo, hi), v| {
                (lo.inf(&v.coords), hi.sup(&v.coords))
            });
        let extent = (hi - lo).max();
        if volume.is_nan() || volume <= 1e-9 * extent.powi(3) {
            return Err(err("mesh is degenerate (flat): its convex hull has no volume".into()));
        }
        let parry = SharedShape::convex_hull(&vertices)
            .ok_or_else(|| err("parry could not build the convex polyhedron".into()))?;
        let tri_spheres = kept
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(|i| vertices[i as usize]);
                let centre = Point3::from((a.coords + b.coords + c.coords) / 3.0);
                let r = (a - centre).norm().max((b - centre).norm()).max((c - centre).norm());
                (centre, r)
            })
            .collect();
        Ok(Self { vertices, triangles: kept, planes, tri_spheres, parry })
    }

    /// Axis-aligned bounds (min, max) of the hull.
    pub fn aabb(&self) -> (Point3<f64>, Point3<f64>) {
        let mut lo = Point3::from(Vector3::repeat(f64::INFINITY));
        let mut hi = Point3::from(Vector3::repeat(f64::NEG_INFINITY));
        for v in &self.vertices {
            lo = lo.inf(v);
            hi = hi.sup(v);
        }
        (lo, hi)
    }

    /// Exact signed distance from `p` (shape frame) to the hull's surface, negative inside.
    ///
    /// Inside, the distance to the boundary of a convex polyhedron is the smallest distance to a
    /// facet plane. Outside, the closest boundary point lies on a facet whose plane has `p` on
    /// its outer side, so only those facets are searched.
    pub fn signed_distance(&self, p: &Point3<f64>) -> f64 {
        let mut max_plane = f64::NEG_INFINITY;
        let mut arg = 0;
        for (i, (n, o)) in self.planes.iter().enumerate() {
            let h = n.dot(&p.coords) - o;
            if h > max_plane {
                max_plane = h;
                arg = i;
            }
        }
        if max_plane <= 0.0 {
            return max_plane;
        }
        let tri = |i: usize| {
            let [a, b, c] = self.triangles[i].map(|v| self.vertices[v as usize]);
            (p - closest_point_on_triangle(p, &a, &b, &c)).norm()
        };
        // Start from the most-facing triangle, then prune by plane distance and by each
        // triangle's bounding sphere (both are lower bounds of the distance to it).
        let mut best = tri(arg);
        for (i, ((n, o), (c, r))) in self.planes.iter().zip(&self.tri_spheres).enumerate() {
            let h = n.dot(&p.coords) - o;
            if h <= 0.0 || h >= best || (p - c).norm() - r >= best {
                continue;
            }
            best = best.min(tri(i));
        }
        best
    }
}

/// Closest point to `p` on triangle `abc` (Ericson, *Real-Time Collision Detection*, §5.1.5).
pub(crate) fn closest_point_on_triangle(
    p: &Point3<f64>,
    a: &Point3<f64>,
    b: &Point3<f64>,
    c: &Point3<f64>,
) -> Point3<f64> {
    let ab = b - a;
    let ac = c - a;
    let ap = p - a;
    let d1 = ab.dot(&ap);
    let d2 = ac.dot(&ap);
    if d1 <= 0.0 && d2 <= 0.0 {
        return *a;
    }
    let bp = p - b;
    let d3 = ab.dot(&bp);
    let d4 = ac.dot(&bp);
    if d3 >= 0.0 && d4 <= d3 {
        return *b;
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        let v = d1 / (d1 - d3);
        return a + ab * v;
    }
    let cp = p - c;
    let d5 = ab.dot(&cp);
    let d6 = ac.dot(&cp);
    if d6 >= 0.0 && d5 <= d6 {
        return *c;
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        let w = d2 / (d2 - d6);
        return a + ac * w;
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        let w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
        return b + (c - b) * w;
    }
    let denom = 1.0 / (va + vb + vc);
    let v = vb * denom;
    let w = vc * denom;
    a + ab * v + ac * w
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol
    }

    #[test]
    fn sphere_box_cylinder_capsule_closed_forms() {
        let s = Geometry::Sphere { radius_m: 0.5 };
        assert!(close(s.signed_distance(&Point3::new(1.0, 0.0, 0.0)), 0.5, 1e-15));
        assert!(close(s.signed_distance(&Point3::origin()), -0.5, 1e-15));

        let b = Geometry::Box { half_extents_m: Vector3::new(1.0, 2.0, 3.0) };
        // Face region, edge region, corner region, inside.
        assert!(close(b.signed_distance(&Point3::new(1.5, 0.0, 0.0)), 0.5, 1e-15));
        assert!(close(b.signed_distance(&Point3::new(2.0, 3.0, 0.0)), 2f64.sqrt(), 1e-15));
        assert!(close(b.signed_distance(&Point3::new(2.0, 3.0, 4.0)), 3f64.sqrt(), 1e-15));
        assert!(close(b.signed_distance(&Point3::new(0.5, 0.0, 0.0)), -0.5, 1e-15));
        assert!(close(b.signed_distance(&Point3::new(0.0, 1.9, 0.0)), -0.1, 1e-12));

        let c = Geometry::Cylinder { radius_m: 1.0, half_length_m: 2.0 };
        assert!(close(c.signed_distance(&Point3::new(3.0, 0.0, 0.0)), 2.0, 1e-15));
        assert!(close(c.signed_distance(&Point3::new(0.0, 0.0, 2.5)), 0.5, 1e-15));
        assert!(close(c.signed_distance(&Point3::new(0.0, 2.0, 3.0)), 2f64.sqrt(), 1e-15));
        assert!(close(c.signed_distance(&Point3::new(0.0, 0.5, 0.0)), -0.5, 1e-15));
        assert!(close(c.signed_distance(&Point3::new(0.0, 0.0, 1.8)), -0.2, 1e-12));

        let k = Geometry::Capsule { radius_m: 0.5, half_length_m: 1.0 };
        assert!(close(k.signed_distance(&Point3::new(0.0, 0.0, 2.0)), 0.5, 1e-15));
        assert!(close(k.signed_distance(&Point3::new(1.0, 0.0, 0.3)), 0.5, 1e-15));
        assert!(close(k.signed_distance(&Point3::new(0.0, 0.0, 0.0)), -0.5, 1e-15));
    }

    /// A box written as an 8-vertex mesh must have the box's exact signed distance everywhere.
    #[test]
    fn hull_of_box_matches_analytic_box() {
        let h = Vector3::new(0.3, 0.2, 0.1);
        let mut pts = Vec::new();
        for sx in [-1.0, 1.0] {
            for sy in [-1.0, 1.0] {
                for sz in [-1.0, 1.0] {
                    pts.push(Point3::new(sx * h.x, sy * h.y, sz * h.z));
                }
            }
        }
        // Interior points must not change the hull.
        pts.push(Point3::new(0.01, 0.02, -0.03));
        let hull = ConvexHull::from_points(&pts, "box").unwrap();
        let b = Geometry::Box { half_extents_m: h };
        let mut state = 12345u64;
        let mut rnd = || {
            state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((state >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
        };
        for _ in 0..20_000 {
            let p = Point3::new(rnd() * 0.6, rnd() * 0.5, rnd() * 0.4);
            let d_hull = hull.signed_distance(&p);
            let d_box = b.signed_distance(&p);
            assert!(close(d_hull, d_box, 1e-12), "p={p} hull={d_hull} box={d_box}");
        }
    }

    /// Brute force: the distance from an outside point to a convex body equals the minimum over a
    /// dense sampling of its surface (up to the sampling step), and is never larger than it.
    #[test]
    fn hull_distance_matches_dense_surface_sampling() {
        // An irregular convex body: an octahedron stretched and sheared.
        let pts = [
            Point3::new(0.2, 0.0, 0.0),
            Point3::new(-0.15, 0.01, 0.0),
            Point3::new(0.0, 0.12, 0.02),
            Point3::new(0.01, -0.1, 0.0),
            Point3::new(0.0, 0.0, 0.09),
            Point3::new(0.03, 0.02, -0.11),
        ];
        let hull = ConvexHull::from_points(&pts, "octa").unwrap();
        // Dense barycentric samples of every hull triangle.
        let n = 200;
        let mut samples = Vec::new();
        for t in &hull.triangles {
            let [a, b, c] = t.map(|i| hull.vertices[i as usize]);
            for i in 0..=n {
                for j in 0..=(n - i) {
                    let u = i as f64 / n as f64;
                    let v = j as f64 / n as f64;
                    samples.push(a + (b - a) * u + (c - a) * v);
                }
            }
        }
        let probes = [
            Point3::new(0.5, 0.1, 0.3),
            Point3::new(-0.3, -0.2, 0.1),
            Point3::new(0.0, 0.3, -0.2),
            Point3::new(0.1, 0.1, 0.1),
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(0.05, -0.02, 0.01),
        ];
        for p in probes {
            let brute = samples.iter().map(|s| (p - s).norm()).fold(f64::INFINITY, f64::min);
            let d = hull.signed_distance(&p);
            let inside_brute = hull.planes.iter().all(|(n, o)| n.dot(&p.coords) - o <= 0.0);
            if inside_brute {
                assert!(d <= 0.0);
                assert!((d.abs() - brute).abs() < 2e-3, "p={p} d={d} brute={brute}");
            } else {
                // The brute force over-estimates by at most the sampling step (edge / n).
                assert!(d <= brute + 1e-12 && brute - d < 1.5e-3, "p={p} d={d} brute={brute}");
            }
        }
    }

    #[test]
    fn closest_point_on_triangle_regions() {
        let a = Point3::new(0.0, 0.0, 0.0);
        let b = Point3::new(1.0, 0.0, 0.0);
        let c = Point3::new(0.0, 1.0, 0.0);
        let f = |p: Point3<f64>| closest_point_on_triangle(&p, &a, &b, &c);
        assert_eq!(f(Point3::new(-1.0, -1.0, 1.0)), a);
        assert_eq!(f(Point3::new(2.0, -0.5, 0.0)), b);
        assert_eq!(f(Point3::new(-0.5, 2.0, 0.0)), c);
        assert!((f(Point3::new(0.5, -1.0, 0.0)) - Point3::new(0.5, 0.0, 0.0)).norm() < 1e-15);
        assert!((f(Point3::new(1.0, 1.0, 0.0)) - Point3::new(0.5, 0.5, 0.0)).norm() < 1e-15);
        assert!((f(Point3::new(0.2, 0.2, 3.0)) - Point3::new(0.2, 0.2, 0.0)).norm() < 1e-15);
    }

    #[test]
    fn bad_numbers_are_rejected() {
        let e =
            CollisionShape::new(Isometry3::identity(), Geometry::Sphere { radius_m: -1.0 }, "link 'a'").unwrap_err();
        assert!(e.to_string().contains("link 'a'"));
        assert!(CollisionShape::new(Isometry3::identity(), Geometry::Sphere { radius_m: f64::NAN }, "x").is_err());
        let flat = [
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(1.0, 0.0, 0.0),
            Point3::new(0.0, 1.0, 0.0),
            Point3::new(1.0, 1.0, 0.0),
        ];
        assert!(ConvexHull::from_points(&flat, "flat").is_err());
    }
}
