//! A clearance field: a conservative, constant-time "is this ball clear of every sphere?" test
//! (the broad phase of the collision checks: the scene's sensed spheres in `ssdf-scene`, the
//! robot's own links that never move in [`crate::RobotModel::links_intersect`]).

use nalgebra::Point3;

/// Cell edge of a clearance field (m), unless the spheres span so much space that the field
/// would exceed [`FIELD_MAX_CELLS`] (then the cells grow).
pub const FIELD_CELL_M: f64 = 0.05;
/// Most cells a clearance field may hold (4 bytes each).
pub const FIELD_MAX_CELLS: usize = 1 << 21;

/// Per cell of a uniform grid, a lower bound of the distance from any point in the cell to the
/// surface of the nearest of a set of spheres, capped at `cap_m`; a query point outside the
/// grid is at least the cap from every sphere.
#[derive(Clone, Debug)]
pub struct ClearanceField {
    lo: [f64; 3],
    cell_m: f64,
    dims: [usize; 3],
    cap_m: f64,
    /// Lower bounds (m), rounded down.
    lb: Vec<f32>,
}

impl ClearanceField {
    /// The field of the spheres (`centres[i]`, `radii[i]`, m) up to a clearance of `cap_m`.
    /// An empty sphere set, non-finite input or a grid beyond [`FIELD_MAX_CELLS`] even at
    /// coarser cells gives a field that clears nothing (every query falls back to the caller's
    /// exact test).
    pub fn new(centres: &[Point3<f64>], radii: &[f64], cap_m: f64) -> Self {
        let empty = Self { lo: [0.0; 3], cell_m: 1.0, dims: [0; 3], cap_m: 0.0, lb: Vec::new() };
        if centres.is_empty() || !(cap_m > 0.0 && cap_m.is_finite()) || radii.iter().any(|r| !r.is_finite()) {
            return empty;
        }
        let reach = |r: f64| r + cap_m;
        let mut lo = [f64::INFINITY; 3];
        let mut hi = [f64::NEG_INFINITY; 3];
        for (c, &r) in centres.iter().zip(radii) {
            for a in 0..3 {
                lo[a] = lo[a].min(c[a] - reach(r));
                hi[a] = hi[a].max(c[a] + reach(r));
            }
        }
        if lo.iter().chain(&hi).any(|v| !v.is_finite()) {
            return empty;
        }
        let volume: f64 = (0..3).map(|a| hi[a] - lo[a]).product();
        let cell_m = FIELD_CELL_M.max((volume / FIELD_MAX_CELLS as f64).cbrt() * 1.01);
        let dims = [0, 1, 2].map(|a| (((hi[a] - lo[a]) / cell_m).ceil() as usize).max(1));
        let n = dims[0] * dims[1] * dims[2];
        if n > FIELD_MAX_CELLS {
            return empty;
        }
        let mut lb = vec![cap_m as f32; n];
        let half = 0.5 * cell_m;
        for (c, &r) in centres.iter().zip(radii) {
            let mut a = [0usize; 3];
            let mut b = [0usize; 3];
            for k in 0..3 {
                a[k] = (((c[k] - reach(r) - lo[k]) / cell_m).floor().max(0.0)) as usize;
                b[k] = ((((c[k] + reach(r) - lo[k]) / cell_m).floor()) as usize).min(dims[k] - 1);
            }
            for x in a[0]..=b[0] {
                let gx = (lo[0] + (x as f64 + 0.5) * cell_m - c[0]).abs() - half;
                for y in a[1]..=b[1] {
                    let gy = (lo[1] + (y as f64 + 0.5) * cell_m - c[1]).abs() - half;
                    for z in a[2]..=b[2] {
                        let gz = (lo[2] + (z as f64 + 0.5) * cell_m - c[2]).abs() - half;
                        // Distance from the cell (a box) to the centre, less the radius.
                        let d = (gx.max(0.0).powi(2) + gy.max(0.0).powi(2) + gz.max(0.0).powi(2)).sqrt() - r;
                        let i = (x * dims[1] + y) * dims[2] + z;
                        // Rounded down, so the f32 stays a lower bound.
                        let d32 = (d - 1e-6) as f32;
                        if d32 < lb[i] {
                            lb[i] = d32;
                        }
                    }
                }
            }
        }
        Self { lo, cell_m, dims, cap_m, lb }
    }

    /// True if every sphere's surface is farther than `radius_m` from `centre`: a ball of that
    /// radius there touches none of them. Conservative: `false` only means the spheres must be
    /// tested.
    #[inline]
    pub fn clears(&self, centre: &Point3<f64>, radius_m: f64) -> bool {
        if radius_m >= self.cap_m || self.lb.is_empty() {
            return false;
        }
        let mut idx = [0usize; 3];
        for k in 0..3 {
            let v = (centre[k] - self.lo[k]) / self.cell_m;
            if v.is_nan() {
                return false;
            }
            // Outside the field: farther than the cap from every sphere's surface.
            if !(v >= 0.0 && v < self.dims[k] as f64) {
                return true;
            }
            idx[k] = v as usize;
        }
        f64::from(self.lb[(idx[0] * self.dims[1] + idx[1]) * self.dims[2] + idx[2]]) > radius_m
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// Brute force: a ball the field clears touches no sphere, and most balls well away from
    /// every sphere are cleared (the field is useful, not only safe).
    #[test]
    fn cleared_balls_touch_no_sphere() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let centres: Vec<Point3<f64>> = (0..300)
            .map(|_| Point3::new(rng.gen_range(0.3..1.2), rng.gen_range(-0.6..0.6), rng.gen_range(0.6..1.1)))
            .collect();
        let radii: Vec<f64> = (0..300).map(|_| rng.gen_range(0.01..0.05)).collect();
        let field = ClearanceField::new(&centres, &radii, 0.15);
        let (mut cleared, mut far) = (0, 0);
        for _ in 0..200_000 {
            let p = Point3::new(rng.gen_range(-0.2..1.7), rng.gen_range(-1.1..1.1), rng.gen_range(0.1..1.6));
            let r = rng.gen_range(0.0..0.2);
            let gap = centres.iter().zip(&radii).map(|(c, rc)| (p - c).norm() - rc).fold(f64::INFINITY, f64::min);
            if field.clears(&p, r) {
                assert!(gap > r, "cleared a ball of {r} at {p:?} that is {gap} from a sphere");
                cleared += 1;
            }
            // Clear by more than a cell's diagonal and under the cap: the field must see it.
            if gap > r + 0.09 && r < 0.15 - 0.09 {
                far += 1;
            }
        }
        assert!(cleared as f64 >= 0.9 * far as f64, "cleared {cleared}, clearly free {far}");
        // Nothing to clear against: an empty field clears nothing.
        assert!(!ClearanceField::new(&[], &[], 0.15).clears(&Point3::origin(), 0.01));
        // NaN input.
        assert!(!field.clears(&Point3::new(f64::NAN, 0.0, 0.0), 0.01));
    }
}
