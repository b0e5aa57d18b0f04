//! Collision checking of the robot against noise-free obstacles, a set of (possibly inflated)
//! spheres, and itself; state and straight-line motion validity.
//!
//! Broad phase: every robot link's and shape's bounding sphere is tested against the obstacles'
//! bounding spheres, and the obstacle spheres sit in a dense uniform grid (10 cm cells), so a state check against
//! ~1000 spheres touches only the few spheres near each robot shape. Before the grid, a clearance
//! field (a lower bound, per 5 cm cell, of the distance from any point of the cell to the nearest
//! sphere's surface, capped at 15 cm) clears a whole link or shape whose bounding sphere the
//! bound exceeds with one lookup: most of a free state's shapes never reach the grid.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use parry3d_f64::shape::SharedShape;
use ssdf_robot::{ClearanceField, Geometry, LinkPoses, RobotModel};

use crate::primitives::{Obstacle, Primitive};

/// Joint-space resolution of motion checks: a straight segment is checked at states at most this
/// far apart (Euclidean norm in joint space, rad / m). VAMP uses 32 checks per unit of distance;
/// 1/32 ≈ 0.031.
pub const MOTION_RESOLUTION: f64 = 1.0 / 32.0;

/// Interpolation steps for the segment `a → b` so no step exceeds `spacing` (joint-space norm).
pub fn segment_steps(a: &[f64], b: &[f64], spacing: f64) -> usize {
    let d = a.iter().zip(b).map(|(x, y)| (x - y).powi(2)).sum::<f64>().sqrt();
    ((d / spacing).ceil() as usize).max(1)
}

/// Densifies a path so consecutive states are at most `spacing` apart (joint-space norm),
/// keeping every original waypoint. With `spacing = MOTION_RESOLUTION` these are exactly the
/// states the motion checker and the Monte-Carlo risk test.
pub fn densify(path: &[Vec<f64>], spacing: f64) -> Vec<Vec<f64>> {
    let Some(first) = path.first() else { return Vec::new() };
    let mut out = vec![first.clone()];
    for w in path.windows(2) {
        let n = segment_steps(&w[0], &w[1], spacing);
        for i in 1..n {
            let t = i as f64 / n as f64;
            out.push(w[0].iter().zip(&w[1]).map(|(a, b)| a + t * (b - a)).collect());
        }
        // The path's own vertices exactly (no rounding of a + 1·(b − a)).
        out.push(w[1].clone());
    }
    out
}

const CELL_M: f64 = 0.1;

/// Largest clearance the sphere field records (m): a bounding sphere up to this radius can be
/// cleared by one lookup.
const FIELD_CAP_M: f64 = 0.15;

/// What a state collides with.
#[derive(Clone, Debug, PartialEq)]
pub enum Contact {
    /// A robot link and a noise-free obstacle (index).
    Obstacle {
        /// Link index.
        link: usize,
        /// Obstacle index.
        obstacle: usize,
    },
    /// A robot link and a sphere (index).
    Sphere {
        /// Link index.
        link: usize,
        /// Sphere index.
        sphere: usize,
    },
    /// Two robot links.
    SelfCollision {
        /// First link.
        a: usize,
        /// Second link.
        b: usize,
    },
}

struct ObstacleEntry {
    obstacle: Obstacle,
    world_from_obstacle: Isometry3<f64>,
    parry: SharedShape,
    world_from_parry: Isometry3<f64>,
    bound_r: f64,
}

/// A static world to check robot states against.
pub struct CollisionWorld {
    obstacles: Vec<ObstacleEntry>,
    sphere_centres: Vec<Point3<f64>>,
    sphere_radii: Vec<f64>,
    grid: DenseGrid,
    field: ClearanceField,
    /// Whether self-collision is checked.
    pub check_self: bool,
}

/// A primitive as a parry shape and its pose in the primitive's frame (parry cylinders run
/// along y, MoveIt's along z).
fn parry_shape(shape: &Primitive) -> (SharedShape, Isometry3<f64>) {
    match *shape {
        Primitive::Box { size_m } => {
            (SharedShape::cuboid(0.5 * size_m[0], 0.5 * size_m[1], 0.5 * size_m[2]), Isometry3::identity())
        }
        Primitive::Cylinder { radius_m, height_m } => (
            SharedShape::cylinder(0.5 * height_m, radius_m),
            Isometry3::from_parts(
                Translation3::identity(),
                UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::FRAC_PI_2),
            ),
        ),
        Primitive::Sphere { radius_m } => (SharedShape::ball(radius_m), Isometry3::identity()),
    }
}

/// Most cells the sphere grid may hold: a scene that spans more space gets coarser cells, so
/// its memory stays bounded (a sensed outlier 100 m away once asked for 18.9 GB).
const GRID_MAX_CELLS: usize = 1 << 21;

/// A sphere whose radius exceeds this many cells is kept in a list that every query returns,
/// instead of in every cell it overlaps.
const GRID_BIG_CELLS: f64 = 4.0;

/// A uniform grid of sphere indices over the spheres' bounding box: 10 cm cells, coarser where
/// the box would need more than [`GRID_MAX_CELLS`]; spheres larger than [`GRID_BIG_CELLS`] cells
/// and spheres with non-finite values in a list of their own (checked on every query).
struct DenseGrid {
    lo: [f64; 3],
    inv_cell: f64,
    dims: [usize; 3],
    cells: Vec<Vec<u32>>,
    big: Vec<u32>,
}

impl DenseGrid {
    fn new(centres: &[Point3<f64>], radii: &[f64]) -> Self {
        let mut g = Self { lo: [0.0; 3], inv_cell: 1.0 / CELL_M, dims: [0; 3], cells: Vec::new(), big: Vec::new() };
        let finite = |i: usize| centres[i].iter().all(|v| v.is_finite()) && radii[i].is_finite();
        let mut lo = [f64::INFINITY; 3];
        let mut hi = [f64::NEG_INFINITY; 3];
        for (i, (c, &r)) in centres.iter().zip(radii).enumerate() {
            if finite(i) {
                for a in 0..3 {
                    lo[a] = lo[a].min(c[a] - r);
                    hi[a] = hi[a].max(c[a] + r);
                }
            }
        }
        if lo.iter().chain(&hi).any(|v| !v.is_finite()) {
            g.big = (0..centres.len() as u32).collect();
            return g;
        }
        let extent = [0, 1, 2].map(|a| (hi[a] - lo[a]).max(CELL_M));
        let volume: f64 = extent.iter().product();
        let cell_m = CELL_M.max((volume / GRID_MAX_CELLS as f64).cbrt() * 1.01);
        let dims = [0, 1, 2].map(|a| ((extent[a] / cell_m).ceil() as usize).clamp(1, GRID_MAX_CELLS));
        if dims.iter().product::<usize>() > GRID_MAX_CELLS {
            g.big = (0..centres.len() as u32).collect();
            return g;
        }
        g.lo = lo;
        g.inv_cell = 1.0 / cell_m;
        g.dims = dims;
        g.cells = vec![Vec::new(); dims[0] * dims[1] * dims[2]];
        for (i, (c, &r)) in centres.iter().zip(radii).enumerate() {
            if !finite(i) || r > GRID_BIG_CELLS * cell_m {
                g.big.push(i as u32);
                continue;
            }
            if let Some((a, b)) = g.range(c, r) {
                for x in a[0]..=b[0] {
                    for y in a[1]..=b[1] {
                        for z in a[2]..=b[2] {
                            let k = g.index(x, y, z);
                            g.cells[k].push(i as u32);
                        }
                    }
                }
            }
        }
        g
    }

    fn index(&self, x: usize, y: usize, z: usize) -> usize {
        (x * self.dims[1] + y) * self.dims[2] + z
    }

    /// The cells the cube of half-size `r` around `c` overlaps, clamped to the grid; `None` when
    /// the cube misses the grid (or the grid is empty).
    fn range(&self, c: &Point3<f64>, r: f64) -> Option<([usize; 3], [usize; 3])> {
        if self.cells.is_empty() {
            return None;
        }
        let mut a = [0; 3];
        let mut b = [0; 3];
        for k in 0..3 {
            let lo = (c[k] - r - self.lo[k]) * self.inv_cell;
            let hi = (c[k] + r - self.lo[k]) * self.inv_cell;
            // NaN compares false: such a query sees no cell (only the big list).
            if !(hi >= 0.0 && lo < self.dims[k] as f64) {
                return None;
            }
            a[k] = lo.max(0.0) as usize;
            b[k] = (hi as usize).min(self.dims[k] - 1);
        }
        Some((a, b))
    }

    /// Sphere indices in the cells a query cube overlaps, then the big list (indices may repeat).
    fn query<'a>(&'a self, c: &Point3<f64>, r: f64) -> impl Iterator<Item = u32> + 'a {
        let (a, b) = self.range(c, r).unwrap_or(([1; 3], [0; 3]));
        (a[0]..=b[0])
            .flat_map(move |x| {
                (a[1]..=b[1])
                    .flat_map(move |y| (a[2]..=b[2]).flat_map(move |z| self.cells[self.index(x, y, z)].iter().copied()))
            })
            .chain(self.big.iter().copied())
    }
}

impl ObstacleEntry {
    /// Signed distance from a world point to the obstacle, with the pose cached here (the
    /// obstacle's own `signed_distance` rebuilds its isometry each call).
    fn signed_distance(&self, point_in_world: &Point3<f64>) -> f64 {
        self.obstacle.shape.signed_distance_local(&self.world_from_obstacle.inverse_transform_point(point_in_world))
    }
}

impl CollisionWorld {
    /// Builds a world from noise-free obstacles and spheres (centre, radius); each sphere radius
    /// is multiplied by `1 + inflation` (the paper's 0 / 20 / 40 / 60 % baselines).
    pub fn new(noise_free: &[Obstacle], spheres: &[([f64; 3], f64)], inflation: f64) -> Self {
        let obstacles = noise_free
            .iter()
            .map(|o| {
                let w = o.pose.isometry();
                let (parry, local) = parry_shape(&o.shape);
                ObstacleEntry {
                    bound_r: o.shape.bounding_radius(),
                    world_from_parry: w * local,
                    world_from_obstacle: w,
                    obstacle: o.clone(),
                    parry,
                }
            })
            .collect();
        let sphere_centres: Vec<Point3<f64>> = spheres.iter().map(|(c, _)| Point3::from(*c)).collect();
        let sphere_radii: Vec<f64> = spheres.iter().map(|(_, r)| r * (1.0 + inflation)).collect();
        let grid = DenseGrid::new(&sphere_centres, &sphere_radii);
        let field = ClearanceField::new(&sphere_centres, &sphere_radii, FIELD_CAP_M);
        Self { obstacles, sphere_centres, sphere_radii, grid, field, check_self: true }
    }

    /// Number of spheres.
    pub fn sphere_count(&self) -> usize {
        self.sphere_centres.len()
    }

    /// The first contact found at `poses`, or `None` if the state is collision-free.
    pub fn first_contact(&self, robot: &RobotModel, poses: &LinkPoses) -> Option<Contact> {
        // Up to 16 obstacles without a heap allocation (a state check runs ~10⁵ times a plan).
        let mut near_small = [false; 16];
        let mut near_heap = Vec::new();
        let near: &mut [bool] = if self.obstacles.len() <= 16 {
            &mut near_small[..self.obstacles.len()]
        } else {
            near_heap.resize(self.obstacles.len(), false);
            &mut near_heap
        };
        for (l, link) in robot.links().iter().enumerate() {
            let w = poses.world_from_link(l);
            // Obstacles that the link's enclosing sphere reaches (one distance per link and
            // obstacle; its shapes are tested only against those).
            let (lc, lr) = poses.link_bound_in_world(l);
            for (flag, o) in near.iter_mut().zip(&self.obstacles) {
                // The obstacle's bounding sphere first (one squared distance), then its distance.
                let reach = lr + o.bound_r;
                *flag = (lc - Point3::from(o.world_from_obstacle.translation.vector)).norm_squared() <= reach * reach
                    && o.signed_distance(&lc) <= lr;
            }
            // No sphere within the link's bounding sphere: its shapes skip the spheres.
            let link_clear = self.field.clears(&lc, lr);
            for (shape, &bc) in link.shapes.iter().zip(poses.shape_centres_in_world(l)) {
                let br = shape.bounding_sphere_in_link().1;
                for (oi, o) in self.obstacles.iter().enumerate() {
                    if !near[oi] {
                        continue;
                    }
                    let reach = br + o.bound_r;
                    if (bc - Point3::from(o.world_from_obstacle.translation.vector)).norm_squared() > reach * reach {
                        continue;
                    }
                    let hit = match shape.geometry {
                        Geometry::Sphere { radius_m } => o.signed_distance(&bc) <= radius_m,
                        _ => {
                            let (ps, lp) = shape.parry_shape();
                            parry3d_f64::query::intersection_test(
                                &(w * lp),
                                ps.as_ref(),
                                &o.world_from_parry,
                                o.parry.as_ref(),
                            )
                            .unwrap_or(true)
                        }
                    };
                    if hit {
                        return Some(Contact::Obstacle { link: l, obstacle: oi });
                    }
                }
                if link_clear || self.sphere_centres.is_empty() || self.field.clears(&bc, br) {
                    continue;
                }
                // A sphere is filed in every cell its own box (c ± r) touches, so any sphere within
                // br + r of bc shares a cell with the cube bc ± br.
                for i in self.grid.query(&bc, br) {
                    let (c, r) = (&self.sphere_centres[i as usize], self.sphere_radii[i as usize]);
                    let reach = br + r;
                    if (bc - c).norm_squared() > reach * reach {
                        continue;
                    }
                    let hit = match shape.geometry {
                        Geometry::Sphere { .. } => true,
                        _ => shape.signed_distance_in_link(&w.inverse_transform_point(c)) <= r,
                    };
                    if hit {
                        return Some(Contact::Sphere { link: l, sphere: i as usize });
                    }
                }
            }
        }
        if self.check_self {
            for &(a, b) in robot.self_collision_pairs() {
                if robot.links_intersect(poses, a, b) {
                    return Some(Contact::SelfCollision { a, b });
                }
            }
        }
        None
    }

    /// True if the state at `poses` is collision-free.
    pub fn state_valid(&self, robot: &RobotModel, poses: &LinkPoses) -> bool {
        self.first_contact(robot, poses).is_none()
    }

    /// The same answer as [`CollisionWorld::state_valid`] without any broad phase: every robot
    /// shape against every obstacle and every sphere (the reference for tests).
    pub fn state_valid_brute_force(&self, robot: &RobotModel, poses: &LinkPoses) -> bool {
        for (l, link) in robot.links().iter().enumerate() {
            let w = poses.world_from_link(l);
            for shape in &link.shapes {
                let (ps, lp) = shape.parry_shape();
                for o in &self.obstacles {
                    if parry3d_f64::query::intersection_test(
                        &(w * lp),
                        ps.as_ref(),
                        &o.world_from_parry,
                        o.parry.as_ref(),
                    )
                    .unwrap_or(true)
                    {
                        return false;
                    }
                }
                for (c, &r) in self.sphere_centres.iter().zip(&self.sphere_radii) {
                    if let Geometry::Sphere { radius_m } = shape.geometry {
                        // Closed form for sphere pairs (no bounding test involved).
                        let centre = w * shape.link_from_shape * Point3::origin();
                        if (centre - c).norm() <= radius_m + r {
                            return false;
                        }
                        continue;
                    }
                    let ball = SharedShape::ball(r);
                    let at = Isometry3::from_parts(Translation3::from(c.coords), UnitQuaternion::identity());
                    if parry3d_f64::query::intersection_test(&(w * lp), ps.as_ref(), &at, ball.as_ref()).unwrap_or(true)
                    {
                        return false;
                    }
                }
            }
        }
        !(self.check_self && robot.self_collision_brute_force(poses))
    }

    /// Checks a configuration: within limits and collision-free.
    pub fn config_valid(&self, robot: &RobotModel, q: &[f64], poses: &mut LinkPoses) -> bool {
        if !robot.within_limits(q) {
            return false;
        }
        robot.fk_unchecked(q, poses);
        self.state_valid(robot, poses)
    }

    /// Checks the straight joint-space segment a → b at [`MOTION_RESOLUTION`] (end points
    /// included).
    pub fn motion_valid(&self, robot: &RobotModel, a: &[f64], b: &[f64], poses: &mut LinkPoses) -> bool {
        let n = segment_steps(a, b, MOTION_RESOLUTION);
        let mut q = vec![0.0; a.len()];
        // Check the far end first, then bisect-order interior states (fails fast on collisions).
        let mut order: Vec<usize> = (0..=n).collect();
        order.sort_by_key(|&i| std::cmp::Reverse(i.trailing_zeros().min(31)));
        for i in order {
            let t = i as f64 / n as f64;
            for ((o, x), y) in q.iter_mut().zip(a).zip(b) {
                *o = x + t * (y - x);
            }
            if !self.config_valid(robot, &q, poses) {
                return false;
            }
        }
        true
    }

    /// Smallest signed distance between the robot's geometry and the given obstacles (m), over
    /// all links (for reporting clearance to the true geometry).
    pub fn clearance(robot: &RobotModel, poses: &LinkPoses, obstacles: &[Obstacle]) -> f64 {
        let mut best = f64::INFINITY;
        for (l, link) in robot.links().iter().enumerate() {
            let w = poses.world_from_link(l);
            for shape in &link.shapes {
                for o in obstacles {
                    let d = match shape.geometry {
                        Geometry::Sphere { radius_m } => {
                            o.signed_distance(&(w * shape.link_from_shape * Point3::origin())) - radius_m
                        }
                        _ => {
                            let (ps, lp) = shape.parry_shape();
                            let op = o.pose.isometry();
                            let (parry, local) = parry_shape(&o.shape);
                            parry3d_f64::query::distance(&(w * lp), ps.as_ref(), &(op * local), parry.as_ref())
                                .unwrap_or(0.0)
                        }
                    };
                    best = best.min(d);
                }
            }
        }
        best
    }
}
