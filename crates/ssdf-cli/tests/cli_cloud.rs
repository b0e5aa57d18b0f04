//! End-to-end test of `ssdf scene from-cloud`: a generated problem's objects sampled as a
//! binary PLY point cloud, turned back into a problem, checked against an independent
//! computation of which points must be dropped and covered, then planned and risk-checked;
//! and clean errors for bad clouds and colliding goals.

use std::path::Path;

mod common;
use common::{fails_with, ok, ssdf};

type V3 = [f64; 3];

/// Rotates v by the unit quaternion q = [x, y, z, w].
fn rotate(q: [f64; 4], v: V3) -> V3 {
    let n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
    let (x, y, z, w) = (q[0] / n, q[1] / n, q[2] / n, q[3] / n);
    let cross = |a: V3, b: V3| [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
    let t = cross([x, y, z], v).map(|c| 2.0 * c);
    let c = cross([x, y, z], t);
    [v[0] + w * t[0] + c[0], v[1] + w * t[1] + c[1], v[2] + w * t[2] + c[2]]
}

struct Shape {
    kind: String,
    dims: Vec<f64>,
    position: V3,
    q: [f64; 4],
}

fn shapes(list: &serde_json::Value) -> Vec<Shape> {
    let v3 = |v: &serde_json::Value| -> V3 { [0, 1, 2].map(|i| v[i].as_f64().unwrap()) };
    list.as_array()
        .unwrap()
        .iter()
        .map(|o| {
            let s = &o["shape"];
            let kind = s["type"].as_str().unwrap().to_string();
            let dims = match kind.as_str() {
                "box" => v3(&s["size_m"]).to_vec(),
                "cylinder" => vec![s["radius_m"].as_f64().unwrap(), s["height_m"].as_f64().unwrap()],
                _ => vec![s["radius_m"].as_f64().unwrap()],
            };
            let q = &o["pose"]["orientation_xyzw"];
            Shape { kind, dims, position: v3(&o["pose"]["position"]), q: [0, 1, 2, 3].map(|i| q[i].as_f64().unwrap()) }
        })
        .collect()
}

/// Signed distance of a base-frame point to a shape (box: full sizes; cylinder along z).
fn sdf(s: &Shape, p: V3) -> f64 {
    let d = [p[0] - s.position[0], p[1] - s.position[1], p[2] - s.position[2]];
    let l = rotate([-s.q[0], -s.q[1], -s.q[2], s.q[3]], d);
    match s.kind.as_str() {
        "box" => {
            let e = [0, 1, 2].map(|i| l[i].abs() - 0.5 * s.dims[i]);
            let out = e.iter().map(|v| v.max(0.0).powi(2)).sum::<f64>().sqrt();
            out + e[0].max(e[1]).max(e[2]).min(0.0)
        }
        "cylinder" => {
            let e = [(l[0] * l[0] + l[1] * l[1]).sqrt() - s.dims[0], l[2].abs() - 0.5 * s.dims[1]];
            (e[0].max(0.0).powi(2) + e[1].max(0.0).powi(2)).sqrt() + e[0].max(e[1]).min(0.0)
        }
        _ => (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt() - s.dims[0],
    }
}

/// Surface points of a box or cylinder (a small LCG for reproducible draws).
fn sample(s: &Shape, n: usize, seed: &mut u64) -> Vec<V3> {
    let mut u = || {
        *seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (*seed >> 11) as f64 / (1u64 << 53) as f64
    };
    (0..n)
        .map(|_| {
            let l = match s.kind.as_str() {
                "box" => {
                    let h = [0.5 * s.dims[0], 0.5 * s.dims[1], 0.5 * s.dims[2]];
                    let mut v = [0, 1, 2].map(|i| (2.0 * u() - 1.0) * h[i]);
                    let a = (u() * 3.0) as usize % 3;
                    v[a] = if u() < 0.5 { -h[a] } else { h[a] };
                    v
                }
                _ => {
                    let t = u() * std::f64::consts::TAU;
                    [s.dims[0] * t.cos(), s.dims[0] * t.sin(), (u() - 0.5) * s.dims[1]]
                }
            };
            let w = rotate(s.q, l);
            [w[0] + s.position[0], w[1] + s.position[1], w[2] + s.position[2]]
        })
        .collect()
}

/// Binary little-endian PLY with an extra property before x.
fn write_ply(path: &Path, pts: &[V3]) {
    let mut b = format!(
        "ply\nformat binary_little_endian 1.0\ncomment test cloud\nelement vertex {}\nproperty uchar intensity\n\
         property float x\nproperty float y\nproperty float z\nend_header\n",
        pts.len()
    )
    .into_bytes();
    for p in pts {
        b.push(200);
        for c in p {
            b.extend((*c as f32).to_le_bytes());
        }
    }
    std::fs::write(path, b).unwrap();
}

fn csv(v: &serde_json::Value) -> String {
    v.as_array().unwrap().iter().map(|x| x.as_f64().unwrap().to_string()).collect::<Vec<_>>().join(",")
}

#[test]
fn a_point_cloud_becomes_a_problem_that_plans() {
    let dir = std::env::temp_dir().join(format!("ssdf-cli-cloud-{}", std::process::id()));
    std::fs::remove_dir_all(&dir).ok();
    std::fs::create_dir_all(&dir).unwrap();
    let s = |p: &Path| p.to_str().unwrap().to_string();
    let gen = dir.join("gen.json");
    ok(&ssdf(&["scene", "generate", "--seed", "3", "--out", &s(&gen)]));
    let p: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&gen).unwrap()).unwrap();
    let objects = shapes(&p["true_geometry"]);
    let fixed = shapes(&p["noise_free"]);

    // The cloud: the objects' and the table's surfaces, two missing returns.
    let mut seed = 7u64;
    let mut cloud: Vec<V3> = Vec::new();
    for o in &objects {
        cloud.extend(sample(o, 2500, &mut seed));
    }
    for o in &fixed {
        cloud.extend(sample(o, 1500, &mut seed));
    }
    cloud.push([f64::NAN; 3]);
    cloud.push([0.5, f64::NAN, 1.0]);
    // The robot's own returns: the hand's link origins at the start, within the self filter's
    // 3 cm of the hand (checked with `ssdf robot distance`); the filter must drop them.
    let fk: serde_json::Value =
        serde_json::from_str(&ok(&ssdf(&["robot", "fk", "--q", &csv(&p["start"]), "--json"]))).unwrap();
    let own: Vec<V3> = ["wrist_flex_link", "wrist_roll_link", "gripper_link"]
        .iter()
        .map(|l| [0, 1, 2].map(|i| fk["links"][l]["translation"][i].as_f64().unwrap()))
        .collect();
    let own_file = dir.join("own.json");
    std::fs::write(&own_file, serde_json::to_string(&own).unwrap()).unwrap();
    let d: serde_json::Value = serde_json::from_str(&ok(&ssdf(&[
        "robot",
        "distance",
        "--q",
        &csv(&p["start"]),
        "--points",
        &s(&own_file),
        "--json",
    ])))
    .unwrap();
    for row in d["distances"].as_array().unwrap() {
        let m = row.as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).fold(f64::INFINITY, f64::min);
        assert!(m <= 0.025, "a hand link origin should lie within 2.5 cm of the hand: {m}");
    }
    cloud.extend(&own);
    let ply = dir.join("scan.ply");
    write_ply(&ply, &cloud);
    // The noise-free objects as a MoveIt PlanningScene (JSON is YAML).
    let objs: Vec<serde_json::Value> = p["noise_free"]
        .as_array()
        .unwrap()
        .iter()
        .map(|o| {
            let sh = &o["shape"];
            let dims = match sh["type"].as_str().unwrap() {
                "box" => sh["size_m"].clone(),
                "cylinder" => serde_json::json!([sh["height_m"], sh["radius_m"]]),
                _ => serde_json::json!([sh["radius_m"]]),
            };
            serde_json::json!({"id": o["name"], "primitives": [{"type": sh["type"], "dimensions": dims}],
                "primitive_poses": [{"position": o["pose"]["position"], "orientation": o["pose"]["orientation_xyzw"]}]})
        })
        .collect();
    let yaml = dir.join("table.yaml");
    std::fs::write(&yaml, serde_json::json!({"world": {"collision_objects": objs}}).to_string()).unwrap();

    let (start, goal) = (csv(&p["start"]), csv(&p["goal"]));
    let out = dir.join("cloud.json");
    let base = [
        "scene",
        "from-cloud",
        "--cloud",
        &s(&ply),
        "--noise-free",
        &s(&yaml),
        "--start",
        &start,
        "--goal",
        &goal,
        "--json",
        "--out",
    ];
    let mut args = base.to_vec();
    let out_s = s(&out);
    args.push(&out_s);
    let summary: serde_json::Value = serde_json::from_str(&ok(&ssdf(&args))).unwrap();

    // Independently: the points within 2 cm of a noise-free obstacle are dropped (as f32, as
    // written), every other one lies inside some sensed sphere.
    assert_eq!(summary["near_robot"].as_u64().unwrap() as usize, own.len());
    let finite: Vec<V3> = cloud
        .iter()
        .filter(|p| p.iter().all(|c| c.is_finite()) && !own.contains(p))
        .map(|p| p.map(|c| c as f32 as f64))
        .collect();
    let (near, kept): (Vec<V3>, Vec<V3>) = finite.iter().partition(|q| fixed.iter().any(|o| sdf(o, **q) <= 0.02));
    assert_eq!(summary["invalid_points"], 2);
    assert_eq!(summary["points_in"].as_u64().unwrap() as usize, finite.len() + own.len());
    assert_eq!(summary["near_noise_free"].as_u64().unwrap() as usize, near.len());
    assert_eq!(summary["points_kept"].as_u64().unwrap() as usize, kept.len());
    assert!(near.len() >= fixed.len() * 1500, "every table point is dropped");
    let prob: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    let spheres: Vec<(V3, f64)> = prob["sensed_spheres"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| ([0, 1, 2].map(|i| s["centre"][i].as_f64().unwrap()), s["radius_m"].as_f64().unwrap()))
        .collect();
    assert_eq!(spheres.len(), summary["spheres"].as_u64().unwrap() as usize);
    for q in &kept {
        assert!(
            spheres
                .iter()
                .any(|(c, r)| ((q[0] - c[0]).powi(2) + (q[1] - c[1]).powi(2) + (q[2] - c[2]).powi(2)).sqrt()
                    <= *r + 1e-9),
            "point {q:?} is not covered"
        );
    }
    // Spheres of about the paper's size, none grown from the table.
    for (c, r) in &spheres {
        assert!((0.01..=0.04 * 3f64.sqrt() + 0.01 + 1e-9).contains(r), "radius {r}");
        assert!(objects.iter().any(|o| sdf(o, *c) <= *r), "sphere at {c:?} touches no object");
    }
    assert_eq!(prob["sensing"]["sigma_m"], 0.02);
    assert_eq!(prob["noise_free"].as_array().unwrap().len(), fixed.len());
    assert_eq!(prob["start"], p["start"]);
    assert_eq!(prob["goal"], p["goal"]);
    assert_eq!(prob["goal_pose"]["link"], "wrist_roll_link");

    // It is a problem like any other: valid, planned with exact geometry within its bound.
    let check: serde_json::Value = serde_json::from_str(&ok(&ssdf(&["scene", "check", &out_s, "--json"]))).unwrap();
    assert_eq!(check["start_valid"], true);
    assert_eq!(check["goal_valid"], true);
    let path = dir.join("path.json");
    ok(&ssdf(&["plan", "--problem", &out_s, "--model", "oracle", "--out", &s(&path)]));
    let plan: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    assert_eq!(plan["status"], "solved");
    let risk: serde_json::Value = serde_json::from_str(&ok(&ssdf(&[
        "risk",
        "--problem",
        &out_s,
        "--path",
        &s(&path),
        "--samples",
        "4000",
        "--json",
    ])))
    .unwrap();
    assert!(risk["ci95"][0].as_f64().unwrap() <= plan["risk_bound"].as_f64().unwrap(), "{risk} vs {plan}");

    // `sample-cloud` writes such a cloud itself (every surface at 1 / spacing² points per m²),
    // and `--noise-free` takes a problem file's noise-free obstacles as well.
    let synth = dir.join("synth.ply");
    ok(&ssdf(&["scene", "sample-cloud", &s(&gen), "--out", &s(&synth), "--spacing", "0.02", "--seed", "1"]));
    let area = |o: &Shape| match o.kind.as_str() {
        "box" => 2.0 * (o.dims[0] * o.dims[1] + o.dims[1] * o.dims[2] + o.dims[0] * o.dims[2]),
        "cylinder" => 2.0 * std::f64::consts::PI * o.dims[0] * (o.dims[0] + o.dims[1]),
        _ => 4.0 * std::f64::consts::PI * o.dims[0] * o.dims[0],
    };
    let expected: usize =
        objects.iter().chain(&fixed).map(|o| ((area(o) * (1.0 / (0.02 * 0.02))).round() as usize).max(1)).sum();
    // `from-cloud` on the synthetic cloud with the problem file's noise-free obstacles.
    let from_synth = |extra: &[&str], out: &Path| -> String {
        let (cloud_s, gen_s, out_s) = (s(&synth), s(&gen), s(out));
        let mut args = vec!["scene", "from-cloud", "--cloud", &cloud_s, "--noise-free", &gen_s, "--out", &out_s];
        args.extend_from_slice(extra);
        ok(&ssdf(&args))
    };
    let mine = dir.join("mine.json");
    let v: serde_json::Value =
        serde_json::from_str(&from_synth(&["--start", &start, "--goal", &goal, "--json"], &mine)).unwrap();
    assert_eq!(v["points_in"].as_u64().unwrap() as usize, expected);
    assert!(v["spheres"].as_u64().unwrap() > 100);
    fails_with(&ssdf(&["scene", "sample-cloud", &s(&gen), "--out", &s(&synth), "--spacing", "0"]), "--spacing");
    // A goal pose instead of a goal configuration: IK's solution reaches it (checked by FK).
    let gp = &p["goal_pose"]["pose"];
    let pose: Vec<f64> = [&gp["position"], &gp["orientation_xyzw"]]
        .iter()
        .flat_map(|v| v.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()))
        .collect();
    let pose_s = pose.iter().map(|v| v.to_string()).collect::<Vec<_>>().join(",");
    let by_ik = dir.join("ik.json");
    from_synth(&["--goal-pose", &pose_s], &by_ik);
    let q: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&by_ik).unwrap()).unwrap();
    let fk: serde_json::Value =
        serde_json::from_str(&ok(&ssdf(&["robot", "fk", "--q", &csv(&q["goal"]), "--json"]))).unwrap();
    let t = &fk["links"]["wrist_roll_link"]["translation"];
    let err = (0..3).map(|i| (t[i].as_f64().unwrap() - pose[i]).powi(2)).sum::<f64>().sqrt();
    assert!(err < 2e-4, "IK goal misses the pose by {err} m");
    assert_eq!(q["start"], serde_json::json!([0.1, 1.32, 1.4, -0.2, 1.72, 0.0, 1.66, 0.0]), "tuck by default");

    // Errors: nothing written.
    let bad = dir.join("bad.json");
    let bad_s = s(&bad);
    let run = |extra: &[&str], cloud_file: &str| {
        let mut a = vec!["scene", "from-cloud", "--cloud", cloud_file, "--out", &bad_s];
        a.extend_from_slice(extra);
        ssdf(&a)
    };
    let bytes = std::fs::read(&ply).unwrap();
    let cut = dir.join("cut.ply");
    std::fs::write(&cut, &bytes[..bytes.len() - 5]).unwrap();
    fails_with(&run(&["--goal", &goal], &s(&cut)), "truncated");
    let las = dir.join("scan.las");
    std::fs::write(&las, b"x").unwrap();
    fails_with(&run(&["--goal", &goal], &s(&las)), "extension 'las'");
    fails_with(&run(&["--goal", &goal, "--crop", "5,5,5,6,6,6"], &s(&ply)), "outside --crop");
    fails_with(&run(&["--goal-pose", "0.7,0,0.9"], &s(&ply)), "expected 7 comma-separated values");
    fails_with(&run(&[], &s(&ply)), "give the goal");
    fails_with(&run(&["--start", &start, "--goal", &goal, "--self-filter", "0"], &s(&ply)), "--start is in collision");
    fails_with(&run(&["--goal", "9,0,0,0,0,0,0,0"], &s(&ply)), "--goal");
    // A blob of points where the goal's wrist is: the goal is in collision.
    let fk: serde_json::Value = serde_json::from_str(&ok(&ssdf(&["robot", "fk", "--q", &goal, "--json"]))).unwrap();
    let w = [0, 1, 2].map(|i| fk["links"]["wrist_roll_link"]["translation"][i].as_f64().unwrap());
    let mut blob = cloud.clone();
    blob.extend((0..50).map(|i| [w[0] + 0.001 * (i % 5) as f64, w[1], w[2] + 0.001 * (i / 5) as f64]));
    let blob_ply = dir.join("blob.ply");
    write_ply(&blob_ply, &blob);
    fails_with(&run(&["--goal", &goal, "--noise-free", &s(&yaml)], &s(&blob_ply)), "--goal is in collision");
    assert!(!bad.exists(), "no problem file for refused input");
    std::fs::remove_dir_all(&dir).ok();
}
