//! Criterion benchmarks of the network: one Adam training step on a batch of 512 rows (report
//! rows/s = 512 / time), as one pass with the matrix products parallel and as the trainer's two
//! single-threaded 256-row micro-batches, μ + σ + ∂μ/∂q for 200 and 1000 points (one configuration), and the
//! forward pass alone for 1000 points as the baseline in the same run; the same calls of the
//! link-frame model (default architecture, weights after one tiny epoch: the cost does not depend
//! on them) beside them, `link_frame_*` (the planner's calls, which skip the networks of pairs
//! over 0.3 m from a link's enclosing sphere, and `link_frame_all_pairs_*` / `_only_`, every
//! pair through its network). Seeds fixed (0, 1).
//!
//! Run: `cargo bench -p ssdf-model --bench model`
#![allow(missing_docs)]

use std::hint::black_box;
use std::time::Duration;

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use ssdf_model::mlp::{encode, input_dim};
use ssdf_model::{Adam, Cache, DistanceEval, DistanceModel, NeuralSdf, StochasticSdfNet};

fn bench(c: &mut Criterion) {
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let mut net = StochasticSdfNet::new(8, 11, 0.05, &mut rng);
    let threads = rayon::current_num_threads();
    let rows = 512;
    let d = input_dim(8);
    let mut input = vec![0.0f32; rows * d];
    for r in 0..rows {
        let q: Vec<f32> = (0..8).map(|_| rng.gen_range(-2.0..2.0)).collect();
        let x = [rng.gen_range(-0.5..1.3), rng.gen_range(-1.0..1.0), rng.gen_range(0.0..1.8)];
        encode(&q, &x, &mut input[r * d..(r + 1) * d]);
    }
    let mut opt = Adam::new(&net, 1e-4);
    let mut cache = Cache::default();
    let mut grads = net.zero_grads();
    let dm = vec![0.01f32; rows * 11];
    let ds = vec![0.01f32; rows * 11];
    let mut g = c.benchmark_group("train");
    g.throughput(Throughput::Elements(rows as u64));
    g.bench_function("adam_step_batch512", |b| {
        b.iter(|| {
            net.forward(black_box(&input), rows, &mut cache, threads);
            for (w, bb) in grads.layers.iter_mut() {
                w.fill(0.0);
                bb.fill(0.0);
            }
            net.backward(&cache, &dm, &ds, &mut grads, threads);
            opt.update(&mut net, &grads);
        })
    });
    // What `Trainer::run_epoch` does: the batch split into two 256-row micro-batches, each
    // worker's forward and backward single-threaded, the gradients summed, one Adam step.
    let half = rows / 2;
    let (mut ca, mut cb) = (Cache::default(), Cache::default());
    let (mut ga, mut gb) = (net.zero_grads(), net.zero_grads());
    g.bench_function("adam_step_batch512_2x256_data_parallel", |b| {
        b.iter(|| {
            let (ia, ib) = input.split_at(half * d);
            let netr = &net;
            let (dma, dmb) = dm.split_at(half * 11);
            let (dsa, dsb) = ds.split_at(half * 11);
            rayon::join(
                || {
                    netr.forward(black_box(ia), half, &mut ca, 1);
                    ga.layers.iter_mut().for_each(|(w, bb)| {
                        w.fill(0.0);
                        bb.fill(0.0)
                    });
                    netr.backward(&ca, dma, dsa, &mut ga, 1);
                },
                || {
                    netr.forward(black_box(ib), rows - half, &mut cb, 1);
                    gb.layers.iter_mut().for_each(|(w, bb)| {
                        w.fill(0.0);
                        bb.fill(0.0)
                    });
                    netr.backward(&cb, dmb, dsb, &mut gb, 1);
                },
            );
            for ((wa, ba), (wb, bb)) in ga.layers.iter_mut().zip(&gb.layers) {
                wa.iter_mut().zip(wb).for_each(|(x, y)| *x += y);
                ba.iter_mut().zip(bb).for_each(|(x, y)| *x += y);
            }
            opt.update(&mut net, &ga);
        })
    });
    g.finish();

    // A NeuralSdf with random weights costs the same as a trained one.
    let sdf = NeuralSdf::from_paper_net(net.clone(), dummy_config());
    let lf_dir = std::env::temp_dir().join(format!("ssdf-bench-lf-{}", std::process::id()));
    let fetch = ssdf_robot::RobotModel::fetch();
    let settings = ssdf_model::LinkFrameSettings {
        rows_per_link: 2000,
        validation_rows_per_link: 100,
        epochs: 1,
        ..Default::default()
    };
    let mut t = ssdf_model::LinkFrameTrainer::new(&fetch, settings).expect("trainer");
    t.run_epoch(&|_, _| {});
    t.save(&lf_dir).expect("save");
    let lf = NeuralSdf::load(&lf_dir).expect("load").for_robot(&fetch).expect("robot");
    std::fs::remove_dir_all(&lf_dir).ok();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let q = [0.1, 1.32, 1.4, -0.2, 1.72, 0.0, 1.66, 0.0];
    for n in [200usize, 1000] {
        let pts: Vec<[f64; 3]> =
            (0..n).map(|_| [rng.gen_range(-0.5..1.3), rng.gen_range(-1.0..1.0), rng.gen_range(0.0..1.8)]).collect();
        let mut e = DistanceEval::default();
        c.bench_function(&format!("mean_std_dmean_dq_{n}_points"), |b| {
            b.iter(|| sdf.eval_points(&q, black_box(&pts), &mut e).unwrap())
        });
        // What the planner asks for: ∂μ/∂q of 3 of the 11 links per point (reverse mode).
        let pairs: Vec<(usize, usize)> = (0..n).flat_map(|r| [(r, 8), (r, 9), (r, 10)]).collect();
        let mut g = ssdf_model::PairGradients::default();
        c.bench_function(&format!("mean_std_dmean_dq_{n}_points_3_links_reverse"), |b| {
            b.iter(|| sdf.eval_pair_jacobians(&q, black_box(&pts), &pairs, &mut e, &mut g).unwrap())
        });
        c.bench_function(&format!("link_frame_mean_std_dmean_dq_{n}_points"), |b| {
            b.iter(|| lf.eval_points(&q, black_box(&pts), &mut e).unwrap())
        });
        c.bench_function(&format!("link_frame_mean_std_dmean_dq_{n}_points_3_links_reverse"), |b| {
            b.iter(|| lf.eval_pair_jacobians(&q, black_box(&pts), &pairs, &mut e, &mut g).unwrap())
        });
        if n == 1000 {
            let qs: Vec<f64> = q.iter().copied().cycle().take(8 * n).collect();
            c.bench_function("link_frame_mean_std_only_1000_points", |b| {
                b.iter(|| lf.eval_rows_opt(&qs, black_box(&pts), false, &mut e).unwrap())
            });
            // Every pair through its network (no far-pair skip): the accuracy protocol's path.
            c.bench_function("link_frame_all_pairs_mean_std_dmean_dq_1000_points", |b| {
                b.iter(|| lf.eval_rows_opt(&qs, black_box(&pts), true, &mut e).unwrap())
            });
            c.bench_function("mean_std_only_1000_points (baseline)", |b| {
                b.iter(|| sdf.eval_rows_opt(&qs, black_box(&pts), false, &mut e).unwrap())
            });
        }
    }
}

fn dummy_config() -> ssdf_model::ModelConfig {
    serde_json::from_value(serde_json::json!({
        "format": "ssdf-model", "version": 1, "robot": "fetch",
        "joint_names": ["j0","j1","j2","j3","j4","j5","j6","j7"],
        "link_names": ["l0","l1","l2","l3","l4","l5","l6","l7","l8","l9","l10"],
        "architecture": {"input_dim": 33, "encoding": "q, x, sin(q, x), cos(q, x)", "hidden": 256, "depth": 4,
                          "activation": "relu", "std_activation": "softplus + floor", "std_floor_m": 1e-4, "n_links": 11},
        "training": {}, "dataset": {"path": "-", "data_fnv64": "-", "n_rows": 0, "settings": {}},
        "epochs_done": 0, "optimizer_steps": 0, "last_epoch": null
    }))
    .expect("valid config")
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20).measurement_time(Duration::from_secs(3)).warm_up_time(Duration::from_millis(500));
    targets = bench
}
criterion_main!(benches);
