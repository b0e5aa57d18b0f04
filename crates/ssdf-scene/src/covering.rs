//! Sphere coverings of obstacles: the paper's "point-cloud-like set of noisy spheres of
//! different radii that covers the collision geometries of all objects" (§V-B).
//!
//! Each face of a primitive gets a grid of cells; each cell gets one sphere whose centre lies at
//! a depth δ below the cell centre, with δ ≤ half the object's thickness so that thin objects are
//! covered by one layer of spheres on their mid-plane. A sphere of radius r at depth δ covers the
//! surface disk of radius ρ = √(r² − δ²), and cells are sized so that ρ reaches every cell corner:
//! the radius is the object's half-thickness + 2 cm, clamped to [`CoveringSettings`]' range (so
//! spheres stick out at most ~2–3 cm beyond the true surface);
//! the union covers the whole surface by construction. Coverage is then measured by sampling the
//! surface ([`Covering::worst_uncovered_m`]). Sparse coverings matter: Boole's bound in the CCIK
//! step grows with the number of spheres.

use std::f64::consts::{PI, SQRT_2};

use nalgebra::{Point3, Vector3};
use rand::SeedableRng;
use serde::{Deserialize, Serialize};

use crate::primitives::{Obstacle, Primitive};

/// Covering settings.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(default)]
pub struct CoveringSettings {
    /// Largest sphere radius (m).
    pub max_radius_m: f64,
    /// Smallest sphere radius (m).
    pub min_radius_m: f64,
    /// Surface samples used to measure coverage.
    pub check_samples: usize,
    /// Largest distance a sphere may stick out beyond the face it was placed under (m); `None` =
    /// half the radius. Smaller values give tighter coverings with more spheres (centres deeper,
    /// each covering a smaller disk); a thin object limits the depth to its half-thickness, and
    /// near edges and corners spheres still reach further sideways.
    #[serde(default)]
    pub max_overshoot_m: Option<f64>,
}

impl Default for CoveringSettings {
    fn default() -> Self {
        Self { max_radius_m: 0.04, min_radius_m: 0.01, check_samples: 4000, max_overshoot_m: None }
    }
}

/// Spheres covering one obstacle, in the base frame.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Covering {
    /// Sphere centres (m, base frame).
    pub centres: Vec<[f64; 3]>,
    /// Sphere radii (m).
    pub radii_m: Vec<f64>,
    /// Largest distance of a sampled true-surface point outside the union (m; ≤ 0 = covered).
    pub worst_uncovered_m: f64,
}

/// Centre depth below the surface for sphere radius r (at most `limit`, the half-thickness).
fn depth_for(r: f64, limit: f64, s: &CoveringSettings) -> f64 {
    let d = match s.max_overshoot_m {
        Some(o) => (r - o).max(0.5 * r),
        None => 0.5 * r,
    };
    d.min(limit).min(0.999 * r)
}

fn grid(len: f64, max_cell: f64) -> (usize, f64) {
    let n = ((len / max_cell).ceil() as usize).max(1);
    (n, len / n as f64)
}

/// Local-frame spheres covering a primitive.
fn cover_local(shape: &Primitive, s: &CoveringSettings) -> Vec<(Point3<f64>, f64)> {
    let mut out = Vec::new();
    match *shape {
        Primitive::Box { size_m } => {
            let h = Vector3::from(size_m) * 0.5;
            let thin = h.min();
            let r = (thin + 0.02).clamp(s.min_radius_m, s.max_radius_m);
            for axis in 0..3 {
                let (u, v) = ((axis + 1) % 3, (axis + 2) % 3);
                let depth = depth_for(r, h[axis], s);
                let rho = (r * r - depth * depth).sqrt();
                let (nu, du) = grid(size_m[u], SQRT_2 * rho);
                let (nv, dv) = grid(size_m[v], SQRT_2 * rho);
                let sides: &[f64] = if depth >= h[axis] { &[1.0] } else { &[1.0, -1.0] };
                for &sign in sides {
                    for i in 0..nu {
                        for j in 0..nv {
                            let mut c = Vector3::zeros();
                            c[axis] = sign * (h[axis] - depth);
                            c[u] = -h[u] + (i as f64 + 0.5) * du;
                            c[v] = -h[v] + (j as f64 + 0.5) * dv;
                            out.push((Point3::from(c), r));
                        }
                    }
                }
            }
        }
        Primitive::Cylinder { radius_m: big_r, height_m } => {
            let hh = 0.5 * height_m;
            let r = (big_r.min(hh) + 0.02).clamp(s.min_radius_m, s.max_radius_m);
            // Side.
            let depth = depth_for(r, big_r, s);
            let rho = (r * r - depth * depth).sqrt();
            let (nz, dz) = grid(height_m, SQRT_2 * rho);
            let inner = big_r - depth;
            let budget = r * r - (0.5 * dz).powi(2);
            let n_theta = if inner < 1e-12 {
                1
            } else {
                let c = (big_r * big_r + inner * inner - budget) / (2.0 * big_r * inner);
                if c <= -1.0 {
                    1
                } else {
                    let alpha = c.clamp(-1.0, 1.0).acos().max(1e-3);
                    ((PI / alpha).ceil() as usize).max(3)
                }
            };
            for i in 0..n_theta {
                let th = (i as f64 + 0.5) * 2.0 * PI / n_theta as f64;
                for j in 0..nz {
                    let z = -hh + (j as f64 + 0.5) * dz;
                    out.push((Point3::new(inner * th.cos(), inner * th.sin(), z), r));
                }
            }
            // Caps.
            let depth = depth_for(r, hh, s);
            let rho = (r * r - depth * depth).sqrt();
            let (n, d) = grid(2.0 * big_r, SQRT_2 * rho);
            let sides: &[f64] = if depth >= hh { &[1.0] } else { &[1.0, -1.0] };
            for &sign in sides {
                for i in 0..n {
                    for j in 0..n {
                        let (x, y) = (-big_r + (i as f64 + 0.5) * d, -big_r + (j as f64 + 0.5) * d);
                        // Keep cells that touch the disk.
                        let (cx, cy) = (x.abs() - 0.5 * d, y.abs() - 0.5 * d);
                        if cx.max(0.0).powi(2) + cy.max(0.0).powi(2) < big_r * big_r {
                            out.push((Point3::new(x, y, sign * (hh - depth)), r));
                        }
                    }
                }
            }
        }
        Primitive::Sphere { radius_m: big_r } => {
            let r = (big_r + 0.02).clamp(s.min_radius_m, s.max_radius_m);
            if r >= big_r {
                out.push((Point3::origin(), big_r.max(r.min(big_r))));
                return out;
            }
            let depth = depth_for(r, big_r, s);
            let rho = (r * r - depth * depth).sqrt();
            // Fibonacci lattice, dense enough that neighbours are within ~ρ of every surface point.
            let n = ((4.0 * big_r * big_r) / (0.6 * rho * rho)).ceil() as usize + 8;
            let golden = PI * (3.0 - 5f64.sqrt());
            for i in 0..n {
                let z = 1.0 - 2.0 * (i as f64 + 0.5) / n as f64;
                let rad = (1.0 - z * z).sqrt();
                let th = golden * i as f64;
                let dir = Vector3::new(rad * th.cos(), rad * th.sin(), z);
                out.push((Point3::from(dir * (big_r - depth)), r));
            }
        }
    }
    out
}

/// Covers an obstacle with spheres and measures the coverage with `seed`-driven surface samples.
pub fn cover(obstacle: &Obstacle, settings: &CoveringSettings, seed: u64) -> Covering {
    let local = cover_local(&obstacle.shape, settings);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut worst = f64::NEG_INFINITY;
    for _ in 0..settings.check_samples {
        let p = obstacle.shape.sample_surface(&mut rng);
        let d = local.iter().map(|(c, r)| (p - c).norm() - r).fold(f64::INFINITY, f64::min);
        worst = worst.max(d);
    }
    let iso = obstacle.pose.isometry();
    Covering {
        centres: local.iter().map(|(c, _)| (iso * c).coords.into()).collect(),
        radii_m: local.iter().map(|(_, r)| *r).collect(),
        worst_uncovered_m: worst,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::primitives::Pose;

    #[test]
    fn tighter_coverings_still_cover_and_stick_out_less() {
        let tight = CoveringSettings { max_overshoot_m: Some(0.005), ..Default::default() };
        let shape = Primitive::Box { size_m: [0.25, 0.25, 0.25] };
        let o = Obstacle { name: "cube".into(), shape, pose: Pose::at([0.0; 3]) };
        let c = cover(&o, &tight, 1);
        assert!(c.worst_uncovered_m <= 1e-9);
        // Away from edges, spheres reach at most 5 mm beyond the surface: the interior cells of
        // each face (at least a third of all spheres here) are bounded that tightly.
        let tight_ones = c
            .centres
            .iter()
            .zip(&c.radii_m)
            .filter(|(cc, r)| shape.signed_distance_local(&Point3::from(**cc)) + **r <= 0.005 + 1e-12)
            .count();
        assert!(3 * tight_ones >= c.centres.len(), "{tight_ones} of {}", c.centres.len());
        assert!(c.centres.len() > cover(&o, &CoveringSettings::default(), 1).centres.len());
    }

    #[test]
    fn tabletop_objects_are_covered_and_sparse() {
        let s = CoveringSettings::default();
        for (shape, max_n) in [
            (Primitive::Cylinder { radius_m: 0.03, height_m: 0.12 }, 40),
            (Primitive::Box { size_m: [0.25, 0.25, 0.25] }, 250),
            (Primitive::Cylinder { radius_m: 0.05, height_m: 0.35 }, 120),
            (Primitive::Box { size_m: [0.2, 0.02, 0.4] }, 120),
            (Primitive::Box { size_m: [0.2, 0.05, 0.35] }, 160),
            (Primitive::Sphere { radius_m: 0.1 }, 200),
        ] {
            let o = Obstacle {
                name: "o".into(),
                shape,
                pose: Pose { position: [0.8, 0.1, 0.9], orientation_xyzw: [0.0, 0.0, 0.2588, 0.9659] },
            };
            let c = cover(&o, &s, 3);
            // Independent check with fresh samples in the world frame.
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(99);
            let iso = o.pose.isometry();
            for _ in 0..20_000 {
                let p = iso * shape.sample_surface(&mut rng);
                let d = c
                    .centres
                    .iter()
                    .zip(&c.radii_m)
                    .map(|(cc, r)| (p - Point3::from(*cc)).norm() - r)
                    .fold(f64::INFINITY, f64::min);
                assert!(d <= 1e-9, "{shape:?}: surface point {p} is {d} m outside");
            }
            assert!(c.worst_uncovered_m <= 1e-9);
            println!("{shape:?}: {} spheres, radius {:.3} m", c.centres.len(), c.radii_m[0]);
            assert!(c.centres.len() <= max_n, "{shape:?}: {} spheres", c.centres.len());
            assert!(c.radii_m.iter().all(|&r| (0.01..=0.04).contains(&r)));
        }
    }
}
