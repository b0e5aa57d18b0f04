//! Criterion benchmarks of the robot-model kernels: FK of the 8-DOF arm, one Jacobian, and
//! 1000-point × 11-link signed distances for the built-in (sphere) Fetch and the mesh Fetch
//! (the latter needs `../shared`; it is skipped with a message when absent).
//!
//! Run: `cargo bench -p ssdf-robot --bench robot`

#![allow(missing_docs)]

/// Prints a skip reason straight to stderr (bypassing the test harness's output capture, so it
/// shows in CI logs).
macro_rules! skip_note {
    ($($t:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stderr(), $($t)*);
    }};
}

use std::hint::black_box;
use std::path::PathBuf;
use std::time::Duration;

use criterion::{criterion_group, criterion_main, Criterion};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use ssdf_robot::fetch::{FETCH_ARM_WITH_TORSO, FETCH_DISTANCE_LINKS, FETCH_TUCK};
use ssdf_robot::{Matrix6xX, Point3, RobotModel, UrdfOptions};

fn mesh_fetch() -> Option<RobotModel> {
    let urdf = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/robots/fetch/fetch.urdf");
    if !urdf.is_file() {
        skip_note!("SKIP mesh-Fetch benchmarks: {} not found (needs ../shared)", urdf.display());
        return None;
    }
    let m =
        RobotModel::from_urdf_file(&urdf, &UrdfOptions { package_root: Some(urdf.parent()?.to_path_buf()) }).ok()?;
    m.with_group(&FETCH_ARM_WITH_TORSO).ok()?.with_distance_links(&FETCH_DISTANCE_LINKS).ok()
}

fn bench(c: &mut Criterion) {
    let fetch = RobotModel::fetch();
    let mut poses = fetch.new_poses();
    let seed = 42;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let q = FETCH_TUCK;
    c.bench_function("fk_fetch_8dof", |b| b.iter(|| fetch.fk_unchecked(black_box(&q), &mut poses)));
    fetch.fk_unchecked(&q, &mut poses);
    let tip = fetch.tip_link().unwrap();
    let p = Point3::from(poses.world_from_link(tip).translation.vector);
    let mut jac = Matrix6xX::zeros(8);
    c.bench_function("jacobian_fetch_wrist_roll", |b| b.iter(|| fetch.jacobian(&poses, tip, black_box(&p), &mut jac)));

    let points: Vec<Point3<f64>> = (0..1000)
        .map(|_| Point3::new(rng.gen_range(-0.5..1.5), rng.gen_range(-1.0..1.0), rng.gen_range(0.0..1.8)))
        .collect();
    let links = fetch.distance_links().to_vec();
    let mut out = vec![0.0; points.len() * links.len()];
    c.bench_function("distance_1000x11_builtin_spheres", |b| {
        b.iter(|| fetch.signed_distances(&poses, black_box(&points), &links, &mut out).unwrap())
    });
    if let Some(mesh) = mesh_fetch() {
        let mut mp = mesh.new_poses();
        mesh.fk_unchecked(&q, &mut mp);
        let links = mesh.distance_links().to_vec();
        c.bench_function("distance_1000x11_mesh_hulls", |b| {
            b.iter(|| mesh.signed_distances(&mp, black_box(&points), &links, &mut out).unwrap())
        });
    }
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(30).measurement_time(Duration::from_secs(2)).warm_up_time(Duration::from_millis(500));
    targets = bench
}
criterion_main!(benches);
