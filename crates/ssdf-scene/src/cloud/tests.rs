//! Unit tests of `cloud.rs`.
use super::*;
use crate::primitives::Primitive;
use rand::{Rng, SeedableRng};

fn pts() -> Vec<[f64; 3]> {
    vec![[0.5, -0.25, 0.75], [1.0, 2.0, -3.0], [0.125, 0.0625, 1e-3]]
}

fn close(a: &[[f64; 3]], b: &[[f64; 3]], tol: f64) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(p, q)| (0..3).all(|i| (p[i] - q[i]).abs() <= tol))
}

#[test]
fn reads_ascii_ply_with_other_properties_and_elements() {
    let text = "ply\r\nformat ascii 1.0\r\ncomment made by hand\r\nelement vertex 3\r\n\
                property float nx\r\nproperty float x\r\nproperty float y\r\nproperty float z\r\n\
                property uchar red\r\nelement face 1\r\nproperty list uchar int vertex_indices\r\nend_header\r\n\
                9 0.5 -0.25 0.75 255\r\n9 1 2 -3 0\r\n9 0.125 0.0625 0.001 7\r\n3 0 1 2\r\n";
    let c = parse_cloud(text.as_bytes(), CloudFormat::Ply, "t.ply").unwrap();
    assert!(close(&c.points, &pts(), 1e-12), "{:?}", c.points);
}

/// A binary PLY written byte by byte: a face element *before* the vertices (with a list), x
/// as double, y and z as float, an extra ushort.
fn binary_ply(little: bool, truncate: usize) -> Vec<u8> {
    let fmt = if little { "binary_little_endian" } else { "binary_big_endian" };
    let mut b = format!(
        "ply\nformat {fmt} 1.0\nelement face 2\nproperty list uchar int vertex_indices\nelement vertex 3\n\
         property double x\nproperty float y\nproperty ushort tag\nproperty float z\nend_header\n"
    )
    .into_bytes();
    let w4 = |b: &mut Vec<u8>, v: [u8; 4], rev: bool| {
        if rev {
            b.extend(v.iter().rev())
        } else {
            b.extend(v)
        }
    };
    for face in [[0i32, 1, 2], [2, 1, 0]] {
        b.push(3);
        for i in face {
            w4(&mut b, i.to_le_bytes(), !little);
        }
    }
    for p in pts() {
        let x = p[0].to_le_bytes();
        if little {
            b.extend(x)
        } else {
            b.extend(x.iter().rev())
        }
        w4(&mut b, (p[1] as f32).to_le_bytes(), !little);
        b.extend(if little { 7u16.to_le_bytes() } else { 7u16.to_be_bytes() });
        w4(&mut b, (p[2] as f32).to_le_bytes(), !little);
    }
    b.truncate(b.len() - truncate);
    b
}

#[test]
fn reads_binary_ply_both_byte_orders() {
    for little in [true, false] {
        let c = parse_cloud(&binary_ply(little, 0), CloudFormat::Ply, "t.ply").unwrap();
        assert!(close(&c.points, &pts(), 1e-7), "{little}: {:?}", c.points);
    }
    let e = parse_cloud(&binary_ply(true, 3), CloudFormat::Ply, "cut.ply").unwrap_err().to_string();
    assert!(e.contains("cut.ply") && e.contains("truncated") && e.contains("record 2"), "{e}");
}

/// Found by `tests/fuzz_parsers.rs` (ssdf-cli): a COUNT of 2⁶⁴ − 1 wrapped the record size
/// and read out of bounds; WIDTH × HEIGHT could overflow the same way.
#[test]
fn pcd_counts_and_sizes_that_overflow_are_errors() {
    let head = |count: &str, wh: &str| {
        let mut b = format!("VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT {count}\n{wh}\nDATA binary\n")
            .into_bytes();
        b.extend_from_slice(&[0u8; 48]);
        b
    };
    for (count, wh) in [
        ("1 18446744073709551615 1", "WIDTH 4\nHEIGHT 1"),
        ("1 0 1", "WIDTH 4\nHEIGHT 1"),
        ("1 1 1", "WIDTH 18446744073709551615\nHEIGHT 3"),
    ] {
        let e = parse_cloud(&head(count, wh), CloudFormat::Pcd, "c.pcd").unwrap_err().to_string();
        assert!(e.contains("c.pcd"), "{e}");
    }
    assert_eq!(parse_cloud(&head("1 1 1", "WIDTH 4\nHEIGHT 1"), CloudFormat::Pcd, "c.pcd").unwrap().points.len(), 4);
}

#[test]
fn reads_pcd_ascii_and_binary_and_skips_missing_returns() {
    let ascii = "# .PCD v0.7\nVERSION 0.7\nFIELDS x y z rgb\nSIZE 4 4 4 4\nTYPE F F F U\nCOUNT 1 1 1 1\n\
                 WIDTH 4\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 4\nDATA ascii\n\
                 0.5 -0.25 0.75 1\nnan nan nan 0\n1 2 -3 2\n0.125 0.0625 0.001 3\n";
    let c = parse_cloud(ascii.as_bytes(), CloudFormat::Pcd, "t.pcd").unwrap();
    assert!(close(&c.points, &pts(), 1e-12));
    assert_eq!(c.invalid, 1);
    // Binary: an intensity field before x (COUNT 2), doubles for z.
    let mut b = b"VERSION 0.7\nFIELDS intensity x y z\nSIZE 4 4 4 8\nTYPE F F F F\nCOUNT 2 1 1 1\nWIDTH 3\n\
                  HEIGHT 1\nPOINTS 3\nDATA binary\n"
        .to_vec();
    for p in pts() {
        b.extend(1f32.to_le_bytes());
        b.extend(2f32.to_le_bytes());
        b.extend((p[0] as f32).to_le_bytes());
        b.extend((p[1] as f32).to_le_bytes());
        b.extend(p[2].to_le_bytes());
    }
    let c = parse_cloud(&b, CloudFormat::Pcd, "t.pcd").unwrap();
    assert!(close(&c.points, &pts(), 1e-7), "{:?}", c.points);
    b.pop();
    let e = parse_cloud(&b, CloudFormat::Pcd, "cut.pcd").unwrap_err().to_string();
    assert!(e.contains("truncated") && e.contains("cut.pcd"), "{e}");
    let comp = String::from_utf8_lossy(&b).replace("DATA binary", "DATA binary_compressed");
    let e = parse_cloud(comp.as_bytes(), CloudFormat::Pcd, "c.pcd").unwrap_err().to_string();
    assert!(e.contains("binary_compressed is not supported"), "{e}");
}

#[test]
fn reads_xyz_text_and_rejects_bad_lines() {
    let text = "x,y,z,intensity\n0.5,-0.25,0.75,1\n# a comment\n\n1 2 -3\n0.125\t0.0625\t1e-3  # tail\n";
    let c = parse_cloud(text.as_bytes(), CloudFormat::Xyz, "t.csv").unwrap();
    assert!(close(&c.points, &pts(), 1e-12));
    let e = parse_cloud(b"1 2 3\n4 five 6\n", CloudFormat::Xyz, "bad.xyz").unwrap_err().to_string();
    assert!(e.contains("bad.xyz") && e.contains("line 2"), "{e}");
    let e = parse_cloud(
        b"ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nend_header\n",
        CloudFormat::Ply,
        "noz.ply",
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("no 'z' property"), "{e}");
    let e = parse_cloud(b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nend_header\n1 2 3\n", CloudFormat::Ply, "short.ply")
        .unwrap_err()
        .to_string();
    assert!(e.contains("expected 3 'vertex' rows, the file ends after 1"), "{e}");
    let e = read_cloud(Path::new("scan.las"), CloudFormat::Auto).unwrap_err().to_string();
    assert!(e.contains("extension 'las'"), "{e}");
}

#[test]
fn spheres_cover_every_kept_point_one_per_occupied_cell() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let table = Obstacle {
        name: "table_top".into(),
        shape: Primitive::Box { size_m: [1.0, 1.0, 0.04] },
        pose: Pose::at([0.8, 0.0, 0.7]),
    };
    // Points on an object above the table, points on the table top (to be dropped), and
    // points outside the crop box; the cloud frame is the base frame shifted by +0.1 in x.
    let mut cloud = Vec::new();
    for _ in 0..3000 {
        cloud.push([rng.gen_range(0.5..0.7), rng.gen_range(-0.1..0.1), rng.gen_range(0.75..0.95)]);
    }
    for _ in 0..500 {
        cloud.push([rng.gen_range(0.4..1.1), rng.gen_range(-0.4..0.4), 0.72 + rng.gen_range(0.0..0.01)]);
    }
    for _ in 0..200 {
        cloud.push([rng.gen_range(3.0..4.0), 0.0, 1.0]);
    }
    let settings = CloudSettings {
        base_from_cloud: Pose::at([0.1, 0.0, 0.0]),
        crop_m: Some([-1.0, -1.0, 0.0, 2.0, 1.0, 2.0]),
        ..Default::default()
    };
    let (spheres, stats) = sense_cloud(&cloud, std::slice::from_ref(&table), None, &settings).unwrap();
    assert_eq!(stats.outside_crop, 200);
    assert_eq!(stats.near_noise_free, 500);
    assert_eq!(stats.points_kept, 3000);
    // Brute force: every kept point (in the base frame) lies inside some sphere, and the
    // spheres are as many as the distinct cells the points fall in.
    let kept: Vec<[f64; 3]> = cloud[..3000].iter().map(|p| [p[0] + 0.1, p[1], p[2]]).collect();
    for p in &kept {
        assert!(spheres.iter().any(|s| {
            let d = ((p[0] - s.centre[0]).powi(2) + (p[1] - s.centre[1]).powi(2) + (p[2] - s.centre[2]).powi(2)).sqrt();
            d <= s.radius_m
        }));
    }
    let mut cells: Vec<[i64; 3]> = kept.iter().map(|p| [0, 1, 2].map(|a| (p[a] / 0.04).floor() as i64)).collect();
    cells.sort();
    cells.dedup();
    assert_eq!(spheres.len(), cells.len());
    // No sphere reaches beyond its cell's diagonal plus the margin (centroid and points lie
    // in one cell).
    let cap = 0.04 * 3f64.sqrt() + 0.01 + 1e-12;
    assert!(spheres.iter().all(|s| s.radius_m <= cap && s.radius_m >= 0.01));
    assert_eq!(stats.radius_range_m[1], spheres.iter().map(|s| s.radius_m).fold(0.0, f64::max));
    // One cell by hand: the centre is the points' mean, the radius reaches the farthest.
    let four = [[0.001, 0.001, 0.001], [0.031, 0.001, 0.001], [0.001, 0.031, 0.001], [0.001, 0.001, 0.039]];
    let (one, _) = sense_cloud(&four, &[], None, &CloudSettings::default()).unwrap();
    assert_eq!(one.len(), 1);
    let mean = [0.0085, 0.0085, 0.0105];
    assert!((0..3).all(|a| (one[0].centre[a] - mean[a]).abs() < 1e-12), "{:?}", one[0].centre);
    let far = (0.0075f64.powi(2) + 0.0075f64.powi(2) + 0.0285f64.powi(2)).sqrt();
    assert!((one[0].radius_m - (far + 0.01)).abs() < 1e-12, "{}", one[0].radius_m);
    // min_points drops sparse cells.
    let sparse = CloudSettings { min_points: 1000, ..settings.clone() };
    let (s2, st2) = sense_cloud(&cloud, &[table], None, &sparse).unwrap();
    assert!(s2.is_empty() && st2.in_sparse_cells == 3000);
    let bad = CloudSettings { voxel_m: 0.0, ..settings };
    assert!(sense_cloud(&cloud, &[], None, &bad).unwrap_err().to_string().contains("voxel_m"));
}

#[test]
fn the_robots_own_returns_are_dropped() {
    let robot = RobotModel::fetch();
    let mut poses = robot.new_poses();
    robot.fk_unchecked(&ssdf_robot::fetch::FETCH_TUCK, &mut poses);
    // Points 1 cm outside every collision sphere of the robot at tuck (its own returns),
    // and one object far from it.
    let mut cloud = Vec::new();
    let mut own = 0;
    for l in 0..robot.links().len() {
        let w = poses.world_from_link(l);
        for s in &robot.links()[l].shapes {
            if let ssdf_robot::Geometry::Sphere { radius_m } = s.geometry {
                let c = w * s.link_from_shape * Point3::origin();
                let p = [c.x, c.y, c.z + radius_m + 0.01];
                // Kept only if no other part of the robot is nearer (an independent check
                // of the 3 cm rule would need the robot's distance; the sphere's own is 1 cm).
                cloud.push(p);
                own += 1;
            }
        }
    }
    for i in 0..100 {
        cloud.push([1.5 + 0.001 * i as f64, 0.0, 0.8]);
    }
    let (spheres, stats) = sense_cloud(&cloud, &[], Some((&robot, &poses)), &CloudSettings::default()).unwrap();
    assert_eq!(stats.near_robot, own);
    assert_eq!(stats.points_kept, 100);
    assert!(spheres.iter().all(|s| s.centre[0] > 1.4));
    // Off, or with a margin below 1 cm, they are kept.
    let off = CloudSettings { drop_near_robot_m: 0.0, ..Default::default() };
    let (_, st) = sense_cloud(&cloud, &[], Some((&robot, &poses)), &off).unwrap();
    assert_eq!((st.near_robot, st.points_kept), (0, own + 100));
    let tight = CloudSettings { drop_near_robot_m: 0.005, ..Default::default() };
    let (_, st) = sense_cloud(&cloud, &[], Some((&robot, &poses)), &tight).unwrap();
    assert!(st.near_robot < own, "{} of {own}", st.near_robot);
}

#[test]
fn synthetic_clouds_lie_on_the_surfaces_and_round_trip_through_ply() {
    let o = Obstacle {
        name: "box".into(),
        shape: Primitive::Box { size_m: [0.2, 0.1, 0.3] },
        pose: Pose { position: [0.5, 0.1, 0.8], orientation_xyzw: [0.0, 0.0, 0.3826834, 0.9238795] },
    };
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let pts = sample_cloud(std::slice::from_ref(&o), 10_000.0, 0.0, &mut rng);
    assert_eq!(pts.len(), (o.shape.area() * 10_000.0).round() as usize);
    assert!(pts.iter().all(|p| o.signed_distance(&Point3::from(*p)).abs() < 1e-9));
    let noisy = sample_cloud(std::slice::from_ref(&o), 10_000.0, 0.005, &mut rng);
    let rms =
        (noisy.iter().map(|p| o.signed_distance(&Point3::from(*p)).powi(2)).sum::<f64>() / noisy.len() as f64).sqrt();
    assert!(rms > 0.002 && rms < 0.008, "{rms}");
    let dir = std::env::temp_dir().join(format!("ssdf-cloud-ply-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let f = dir.join("c.ply");
    write_ply(&f, &pts).unwrap();
    let back = read_cloud(&f, CloudFormat::Auto).unwrap();
    assert!(close(&back.points, &pts, 1e-6));
    std::fs::remove_dir_all(&dir).ok();
}
