//! Signed distances, link intersection and self-collision of a [`RobotModel`].

use super::*;

impl RobotModel {
    /// Signed distance (m) from a world point to link `link`'s geometry (the union of its shapes;
    /// negative inside). `+∞` for a link without geometry.
    #[inline]
    pub fn signed_distance(&self, poses: &LinkPoses, link: usize, point_in_world: &Point3<f64>) -> f64 {
        let p = poses.world_from_link[link].inverse_transform_point(point_in_world);
        self.links[link].shapes.iter().map(|s| s.signed_distance_in_link(&p)).fold(f64::INFINITY, f64::min)
    }

    /// Batched signed distances: `out[i * links.len() + k]` is the distance from
    /// `points_in_world[i]` to link `links[k]`. Parallel over points.
    pub fn signed_distances(
        &self,
        poses: &LinkPoses,
        points_in_world: &[Point3<f64>],
        links: &[usize],
        out: &mut [f64],
    ) -> Result<(), RobotError> {
        if let Some((i, p)) = points_in_world.iter().enumerate().find(|(_, p)| !p.coords.iter().all(|v| v.is_finite()))
        {
            return Err(RobotError::BadPoint { index: i, x: p.x, y: p.y, z: p.z });
        }
        if let Some(&bad) = links.iter().find(|&&l| l >= self.links.len()) {
            return Err(RobotError::UnknownLink {
                name: format!("#{bad}"),
                known: names(self.links.iter().map(|l| l.name.as_str())),
            });
        }
        assert_eq!(out.len(), points_in_world.len() * links.len(), "output buffer size");
        let k = links.len().max(1);
        const CHUNK: usize = 64;
        out.par_chunks_mut(CHUNK * k).zip(points_in_world.par_chunks(CHUNK)).for_each(|(rows, pts)| {
            for (row, p) in rows.chunks_mut(k).zip(pts) {
                for (d, &l) in row.iter_mut().zip(links) {
                    *d = self.signed_distance(poses, l, p);
                }
            }
        });
        Ok(())
    }

    /// True if the two links' geometries intersect (touching counts) at `poses`.
    ///
    /// Broad phase: the links' enclosing spheres, then each shape's bounding sphere against the
    /// other link's; a link that never moves (the base) clears the other link's shapes by its
    /// clearance field, one lookup each.
    pub fn links_intersect(&self, poses: &LinkPoses, a: usize, b: usize) -> bool {
        let (bound_a, bound_b) = (poses.link_bounds_in_world[a], poses.link_bounds_in_world[b]);
        let outer = bound_a.1 + bound_b.1;
        if (bound_a.0 - bound_b.0).norm_squared() > outer * outer {
            return false;
        }
        let field_of = |l: usize| match self.static_fields.get(l) {
            Some(Some((f, c))) if *c == poses.link_bounds_in_world[l].0 => Some(f),
            _ => None,
        };
        let (fixed, moving, field) = match (field_of(a), field_of(b)) {
            (Some(f), None) => (a, b, f),
            (None, Some(f)) => (b, a, f),
            _ => return self.shapes_intersect(poses, a, b, |_, _| true),
        };
        let bound_m = poses.link_bounds_in_world[moving];
        if field.clears(&bound_m.0, bound_m.1) {
            return false;
        }
        let shapes_m = &self.links[moving].shapes;
        let cms = &poses.shape_centres_in_world[moving];
        self.shapes_intersect(poses, moving, fixed, |i, _| !field.clears(&cms[i], shapes_m[i].bounding_radius_m))
    }

    /// The shape-level test of [`RobotModel::links_intersect`] over the shapes `i` of `a` that
    /// `keep(i, centre)` lets through.
    fn shapes_intersect(
        &self,
        poses: &LinkPoses,
        a: usize,
        b: usize,
        keep: impl Fn(usize, &Point3<f64>) -> bool,
    ) -> bool {
        let (wa, wb) = (&poses.world_from_link[a], &poses.world_from_link[b]);
        let bound_b = poses.link_bounds_in_world[b];
        let (shapes_a, shapes_b) = (&self.links[a].shapes, &self.links[b].shapes);
        let (cas, cbs) = (&poses.shape_centres_in_world[a], &poses.shape_centres_in_world[b]);
        for (i, (sa, &ca)) in shapes_a.iter().zip(cas).enumerate() {
            // Most of a's shapes are rejected against b's enclosing sphere at once.
            let outer = sa.bounding_radius_m + bound_b.1;
            if (ca - bound_b.0).norm_squared() > outer * outer || !keep(i, &ca) {
                continue;
            }
            for (sb, &cb) in shapes_b.iter().zip(cbs) {
                let reach = sa.bounding_radius_m + sb.bounding_radius_m;
                if (ca - cb).norm_squared() > reach * reach {
                    continue;
                }
                if let (Geometry::Sphere { .. }, Geometry::Sphere { .. }) = (&sa.geometry, &sb.geometry) {
                    return true; // the bounding spheres are the spheres themselves
                }
                let pa = wa * sa.link_from_parry;
                let pb = wb * sb.link_from_parry;
                if parry3d_f64::query::intersection_test(&pa, sa.parry.as_ref(), &pb, sb.parry.as_ref()).unwrap_or(true)
                {
                    return true;
                }
            }
        }
        false
    }

    /// [`RobotModel::self_collision`] without any broad phase: every shape of every pair against
    /// every shape of the other link (the reference for tests).
    pub fn self_collision_brute_force(&self, poses: &LinkPoses) -> bool {
        self.self_collision_pairs.iter().any(|&(a, b)| {
            let (wa, wb) = (&poses.world_from_link[a], &poses.world_from_link[b]);
            self.links[a].shapes.iter().any(|sa| {
                self.links[b].shapes.iter().any(|sb| {
                    let (pa, pb) = (wa * sa.link_from_parry, wb * sb.link_from_parry);
                    parry3d_f64::query::intersection_test(&pa, sa.parry.as_ref(), &pb, sb.parry.as_ref())
                        .unwrap_or(true)
                })
            })
        })
    }

    /// True if any self-collision pair intersects at `poses`.
    pub fn self_collision(&self, poses: &LinkPoses) -> bool {
        self.self_collision_pairs.iter().any(|&(a, b)| self.links_intersect(poses, a, b))
    }

    /// All colliding self-collision pairs at `poses`.
    pub fn self_collision_report(&self, poses: &LinkPoses) -> SelfCollisionReport {
        SelfCollisionReport {
            colliding_pairs: self
                .self_collision_pairs
                .iter()
                .filter(|&&(a, b)| self.links_intersect(poses, a, b))
                .map(|&(a, b)| (self.links[a].name.clone(), self.links[b].name.clone()))
                .collect(),
        }
    }

    /// Chooses self-collision pairs the way MoveIt's setup assistant does, for a URDF without
    /// an SRDF: every pair of links with geometry, except (1) links joined by a joint or by a
    /// chain of fixed joints, (2) pairs colliding at the held/default configuration (joint
    /// values 0 clamped to limits), (3) pairs colliding in ≥ 95 % of `samples` random
    /// configurations drawn from `rng` (always in contact: part of the design).
    pub fn auto_self_collision_pairs<R: Rng + ?Sized>(&mut self, rng: &mut R, samples: usize) {
        let with_geom: Vec<usize> = (0..self.links.len()).filter(|&l| !self.links[l].shapes.is_empty()).collect();
        // Rigid groups: links connected through fixed joints.
        let mut rigid = (0..self.links.len()).collect::<Vec<_>>();
        fn find(r: &mut [usize], mut x: usize) -> usize {
            while r[x] != x {
                r[x] = r[r[x]];
                x = r[x];
            }
            x
        }
        for (ji, j) in self.joints.iter().enumerate() {
            // Fixed joints and joints held outside the group never move: rigidly joined.
            if self.group_index[ji].is_none() {
                let (a, b) = (find(&mut rigid, j.parent), find(&mut rigid, j.child));
                rigid[a] = b;
            }
        }
        let mut adjacent = std::collections::HashSet::new();
        for j in &self.joints {
            let (a, b) = (find(&mut rigid, j.parent), find(&mut rigid, j.child));
            adjacent.insert((a.min(b), a.max(b)));
        }
        let mut candidates = Vec::new();
        for (i, &a) in with_geom.iter().enumerate() {
            for &b in &with_geom[i + 1..] {
                let (ra, rb) = (find(&mut rigid, a), find(&mut rigid, b));
                if ra == rb || adjacent.contains(&(ra.min(rb), ra.max(rb))) {
                    continue;
                }
                candidates.push((a, b));
            }
        }
        let mut poses = self.new_poses();
        let default_q: Vec<f64> = self
            .group
            .iter()
            .map(|&j| {
                let (lo, hi) = self.joints[j].planning_bounds();
                0.0f64.clamp(lo, hi)
            })
            .collect();
        self.fk_unchecked(&default_q, &mut poses);
        candidates.retain(|&(a, b)| !self.links_intersect(&poses, a, b));
        let mut hits = vec![0usize; candidates.len()];
        let mut q = vec![0.0; self.dof()];
        for _ in 0..samples {
            self.sample_configuration(rng, &mut q);
            self.fk_unchecked(&q, &mut poses);
            for (h, &(a, b)) in hits.iter_mut().zip(&candidates) {
                if self.links_intersect(&poses, a, b) {
                    *h += 1;
                }
            }
        }
        self.self_collision_pairs = candidates
            .into_iter()
            .zip(hits)
            .filter(|&(_, h)| samples == 0 || (h as f64) < 0.95 * samples as f64)
            .map(|(p, _)| p)
            .collect();
    }
}
