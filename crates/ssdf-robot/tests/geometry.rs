//! Link signed distances and self-collision against independent references: parry's GJK point
//! query and dense surface sampling (mesh hulls), direct sphere formulas (built-in Fetch), a
//! brute-force sphere–sphere self-collision check; and URDF error handling.

mod common;

use parry3d_f64::query::PointQuery;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use ssdf_robot::fetch::{FETCH_ARM_WITH_TORSO, FETCH_TUCK};
use ssdf_robot::{Geometry, Isometry3, Point3, RobotModel, UrdfOptions};

fn mesh_fetch() -> Option<RobotModel> {
    let urdf = common::shared_fetch_urdf("mesh fetch")?;
    let opts = UrdfOptions { package_root: Some(urdf.parent().unwrap().to_path_buf()) };
    Some(RobotModel::from_urdf_file(&urdf, &opts).unwrap().with_group(&FETCH_ARM_WITH_TORSO).unwrap())
}

#[test]
fn mesh_hull_distance_matches_parry_and_dense_sampling() {
    let Some(m) = mesh_fetch() else { return };
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let mut checked_out = 0;
    let mut checked_in = 0;
    for link in m.links() {
        for shape in &link.shapes {
            let Geometry::ConvexMesh(hull) = &shape.geometry else { continue };
            let poly = parry3d_f64::shape::ConvexPolyhedron::from_convex_hull(&hull.vertices).unwrap();
            let (lo, hi) = hull.aabb();
            // Dense surface samples for the inside reference.
            let mut surface = Vec::new();
            for t in &hull.triangles {
                let [a, b, c] = t.map(|i| hull.vertices[i as usize]);
                let n = 24;
                for i in 0..=n {
                    for j in 0..=(n - i) {
                        surface.push(a + (b - a) * (i as f64 / n as f64) + (c - a) * (j as f64 / n as f64));
                    }
                }
            }
            for _ in 0..300 {
                let p = Point3::new(
                    rng.gen_range(lo.x - 0.1..hi.x + 0.1),
                    rng.gen_range(lo.y - 0.1..hi.y + 0.1),
                    rng.gen_range(lo.z - 0.1..hi.z + 0.1),
                );
                let d = hull.signed_distance(&p);
                let reference = poly.distance_to_point(&Isometry3::identity(), &p, true);
                if reference > 1e-9 {
                    assert!((d - reference).abs() < 1e-6, "{}: p={p} ours={d} parry={reference}", link.name);
                    checked_out += 1;
                } else {
                    assert!(d <= 1e-9, "{}: inside point {p} got {d}", link.name);
                    let brute = surface.iter().map(|s| (p - s).norm()).fold(f64::INFINITY, f64::min);
                    // Sampling can only over-estimate the true depth, by at most the grid step.
                    assert!(-d <= brute + 1e-9 && brute + d < 0.01, "{}: p={p} ours={d} brute={brute}", link.name);
                    checked_in += 1;
                }
            }
        }
    }
    assert!(checked_out > 1000 && checked_in > 100, "out {checked_out} in {checked_in}");
}

#[test]
fn builtin_sphere_distances_match_direct_formula_and_batch() {
    let m = RobotModel::fetch();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut q = vec![0.0; 8];
    let mut poses = m.new_poses();
    for _ in 0..20 {
        m.sample_configuration(&mut rng, &mut q);
        m.fk(&q, &mut poses).unwrap();
        let points: Vec<Point3<f64>> = (0..200)
            .map(|_| Point3::new(rng.gen_range(-0.5..1.2), rng.gen_range(-1.0..1.0), rng.gen_range(0.0..1.6)))
            .collect();
        let links = m.distance_links().to_vec();
        let mut batch = vec![0.0; points.len() * links.len()];
        m.signed_distances(&poses, &points, &links, &mut batch).unwrap();
        for (i, p) in points.iter().enumerate() {
            for (k, &l) in links.iter().enumerate() {
                let direct =
                    m.link_spheres_in_world(&poses, l).map(|(c, r)| (p - c).norm() - r).fold(f64::INFINITY, f64::min);
                assert!((batch[i * links.len() + k] - direct).abs() < 1e-12);
            }
        }
    }
}

#[test]
fn self_collision_matches_brute_force_sphere_check() {
    let m = RobotModel::fetch();
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let mut q = vec![0.0; 8];
    let mut poses = m.new_poses();
    let (mut hits, mut total) = (0, 0);
    for _ in 0..3000 {
        m.sample_configuration(&mut rng, &mut q);
        m.fk(&q, &mut poses).unwrap();
        // Pair by pair (the base's pairs go through its clearance field, the others through
        // the bounding spheres): the direct sphere-sphere test.
        let mut brute = false;
        for &(a, b) in m.self_collision_pairs() {
            let direct = m
                .link_spheres_in_world(&poses, a)
                .any(|(ca, ra)| m.link_spheres_in_world(&poses, b).any(|(cb, rb)| (ca - cb).norm() <= ra + rb));
            assert_eq!(m.links_intersect(&poses, a, b), direct, "q={q:?} pair {a} {b}");
            brute |= direct;
        }
        assert_eq!(m.self_collision(&poses), brute, "q={q:?}");
        assert_eq!(m.self_collision_brute_force(&poses), brute, "q={q:?}");
        hits += brute as usize;
        total += 1;
    }
    // Both outcomes must have been exercised.
    assert!(hits > 50 && hits < total - 50, "{hits} of {total}");
    m.fk(&FETCH_TUCK, &mut poses).unwrap();
    assert!(!m.self_collision(&poses), "tuck must be self-collision free");
}

#[test]
fn mesh_fetch_self_collision_is_sane() {
    let Some(m) = mesh_fetch() else { return };
    let mut poses = m.new_poses();
    m.fk(&FETCH_TUCK, &mut poses).unwrap();
    // The torso mesh is concave (it cradles the tucked arm); its convex hull swallows the tuck.
    // That is the only reason the tuck "collides" with hulls.
    let report = m.self_collision_report(&poses);
    assert!(report.colliding_pairs.iter().all(|(a, _)| a == "torso_lift_link"), "{:?}", report.colliding_pairs);
    assert!(m.self_collision_pairs().len() > 20);
    // Against the sphere model on the pairs both check (torso_lift_link excluded for the reason
    // above): the two geometries must agree on the clear majority of random configurations.
    let builtin = RobotModel::fetch();
    let pairs: Vec<(usize, usize, usize, usize)> = builtin
        .self_collision_pairs()
        .iter()
        .filter_map(|&(a, b)| {
            let (na, nb) = (&builtin.links()[a].name, &builtin.links()[b].name);
            if na == "torso_lift_link" || nb == "torso_lift_link" {
                return None;
            }
            Some((a, b, m.link_index(na).ok()?, m.link_index(nb).ok()?))
        })
        .collect();
    let mut pb = builtin.new_poses();
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let mut q = vec![0.0; 8];
    let (mut agree, mut both) = (0, 0);
    for _ in 0..2000 {
        builtin.sample_configuration(&mut rng, &mut q);
        builtin.fk(&q, &mut pb).unwrap();
        m.fk(&q, &mut poses).unwrap();
        let s = pairs.iter().any(|&(a, b, _, _)| builtin.links_intersect(&pb, a, b));
        let h = pairs.iter().any(|&(_, _, a, b)| m.links_intersect(&poses, a, b));
        agree += (s == h) as usize;
        both += (s && h) as usize;
    }
    assert!(agree > 1800 && both > 100, "agree {agree} / 2000, both colliding {both}");
    // The broad phase (the base's clearance field of its hulls' bounding spheres included)
    // against every hull pair.
    let mut hits = 0;
    for _ in 0..2000 {
        m.sample_configuration(&mut rng, &mut q);
        m.fk(&q, &mut poses).unwrap();
        let brute = m.self_collision_brute_force(&poses);
        assert_eq!(m.self_collision(&poses), brute, "q={q:?}");
        hits += brute as usize;
    }
    assert!(hits > 50 && hits < 1950, "{hits} of 2000 in self-collision");
}

fn write(dir: &std::path::Path, name: &str, text: &str) -> std::path::PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

const TWO_LINK: &str = r#"<robot name="two">
  <link name="a"><collision><geometry><box size="0.1 0.2 0.3"/></geometry></collision></link>
  <link name="b"><collision><origin xyz="0 0 0.5" rpy="0 1.5707963 0"/><geometry><cylinder radius="0.05" length="0.4"/></geometry></collision>
    <collision><geometry><capsule radius="0.02" length="0.1"/></geometry></collision></link>
  <link name="c"><collision><geometry><mesh filename="package://pkg/meshes/tet.stl" scale="2 2 2"/></geometry></collision></link>
  <joint name="j1" type="revolute"><parent link="a"/><child link="b"/><origin xyz="0 0 0.2"/><axis xyz="0 1 0"/><limit lower="-1" upper="1" velocity="1" effort="1"/></joint>
  <joint name="j2" type="prismatic"><parent link="b"/><child link="c"/><origin xyz="0 0 1"/><axis xyz="0 0 1"/><limit lower="0" upper="0.5" velocity="1" effort="1"/></joint>
</robot>"#;

const TET_STL: &str = "solid tet
facet normal 0 0 0
outer loop
vertex 0 0 0
vertex 0.1 0 0
vertex 0 0.1 0
endloop
endfacet
facet normal 0 0 0
outer loop
vertex 0 0 0
vertex 0 0 0.1
vertex 0.1 0 0
endloop
endfacet
endsolid tet
";

#[test]
fn generic_urdf_primitives_meshes_and_errors() {
    let dir = std::env::temp_dir().join(format!("ssdf-robot-test-{}", std::process::id()));
    std::fs::create_dir_all(dir.join("meshes")).unwrap();
    write(&dir.join("meshes"), "tet.stl", TET_STL);
    let urdf = write(&dir, "two.urdf", TWO_LINK);
    let m = RobotModel::from_urdf_file(&urdf, &UrdfOptions::default()).unwrap();
    assert_eq!(m.group_joint_names(), vec!["j1", "j2"]);
    assert_eq!(m.distance_links().len(), 3);
    let mut poses = m.new_poses();
    m.fk(&[0.0, 0.25], &mut poses).unwrap();
    // Box link a: analytic distance from (0.5, 0, 0) to a box of half extents (0.05, 0.1, 0.15).
    let d = m.signed_distance(&poses, 0, &Point3::new(0.5, 0.0, 0.0));
    assert!((d - 0.45).abs() < 1e-12);
    // Link b: cylinder along x (rotated), centre at z = 0.7; point above the centre.
    let d = m.signed_distance(&poses, 1, &Point3::new(0.0, 0.0, 0.9));
    assert!((d - 0.15).abs() < 1e-6, "{d}");
    // Link c: tetrahedron scaled ×2 at z = 0.2 + 1 + 0.25; vertex (0.2, 0, 0) → point 0.1 beyond it.
    let d = m.signed_distance(&poses, 2, &Point3::new(0.3, 0.0, 1.45));
    assert!((d - 0.1).abs() < 1e-9, "{d}");

    // Errors: each names the input and the problem.
    let e = RobotModel::from_urdf_str(&TWO_LINK[..200], "trunc.urdf", &dir, &UrdfOptions::default()).unwrap_err();
    assert!(e.to_string().contains("trunc.urdf"), "{e}");
    let missing = TWO_LINK.replace("tet.stl", "nope.stl");
    let e = RobotModel::from_urdf_str(&missing, "m.urdf", &dir, &UrdfOptions::default()).unwrap_err().to_string();
    assert!(e.contains("nope.stl") && e.contains("not found"), "{e}");
    let e = m.clone().with_group(&["j1", "jX"]).unwrap_err().to_string();
    assert!(e.contains("unknown joint 'jX'"), "{e}");
    let cyc = TWO_LINK.replace(r#"<parent link="a"/><child link="b"/>"#, r#"<parent link="c"/><child link="b"/>"#);
    let e = RobotModel::from_urdf_str(&cyc, "cyc.urdf", &dir, &UrdfOptions::default()).unwrap_err().to_string();
    assert!(e.contains("cyc.urdf") && (e.contains("cycle") || e.contains("root")), "{e}");
    let bad = TWO_LINK.replace("radius=\"0.05\"", "radius=\"-0.05\"");
    let e = RobotModel::from_urdf_str(&bad, "bad.urdf", &dir, &UrdfOptions::default()).unwrap_err().to_string();
    assert!(e.contains("link 'b'") && e.contains("radius"), "{e}");
    let nan = TWO_LINK.replace("lower=\"-1\"", "lower=\"abc\"");
    assert!(RobotModel::from_urdf_str(&nan, "nan.urdf", &dir, &UrdfOptions::default()).is_err());
    let unknown = TWO_LINK.replace(r#"<child link="c"/>"#, r#"<child link="zz"/>"#);
    let e = RobotModel::from_urdf_str(&unknown, "u.urdf", &dir, &UrdfOptions::default()).unwrap_err().to_string();
    assert!(e.contains("'zz'"), "{e}");
    std::fs::remove_dir_all(&dir).ok();
}
