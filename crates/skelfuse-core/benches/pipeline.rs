//! Criterion benches of each pipeline stage on a 3-camera rig with K4ABT's 32 joints:
//! transform, normalise, the mirrored-view fix (one frame, and an 8-frame tile of the batch path),
//! the views into and the network's input out of an 8-frame tile (portable and AVX2), bone-length
//! update, the hand prior (its forearm pull alone and with the rigid hand) and its rigid fit, the
//! sigmoid, each hand-made fuser, the MLP for 1 and 1024 frames, and the whole
//! `Fuser::fuse` per method. `cargo bench -p skelfuse-core --bench pipeline`.

// criterion_group! generates an undocumented `benches` function.
#![allow(missing_docs)]

use criterion::{black_box, criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use nalgebra::{Rotation3, Vector3};
use skelfuse_core::hand_prior::{HandPrior, HandPriorConfig};
use skelfuse_core::lanes::{self, LANES};
use skelfuse_core::mirror::{MirrorConfig, MirrorFixer};
use skelfuse_core::mlp::Dense;
use skelfuse_core::model::ModelParts;
use skelfuse_core::normalize::{normalize_into, normalize_lanes_into, BoneLengthConfig, BoneLengthEstimator};
use skelfuse_core::rigid_fit;
use skelfuse_core::{features, transform, ConfidenceWeights, FusedFrame, Fuser, FusionModel, HandFuser, Method, RigidTransform, RobustConfig, Topology};

const K: usize = 3;
const HIDDEN: usize = 128;

fn rig() -> Vec<RigidTransform> {
    (0..K)
        .map(|i| {
            let a = i as f64 * 2.0 * std::f64::consts::PI / K as f64;
            RigidTransform {
                rotation: *Rotation3::from_axis_angle(&Vector3::y_axis(), a).matrix(),
                translation_mm: Vector3::new(2500.0 * a.sin(), 0.0, 2500.0 * (1.0 - a.cos())),
            }
        })
        .collect()
}

/// K views of one skeleton, a little noise per view so the fusers have work to do.
fn views(t: &Topology) -> (Vec<f32>, Vec<u8>) {
    views_at(t, 0)
}

/// [`views`] of frame `frame` of a sway: the skeleton drifts a few cm and the noise changes per frame.
fn views_at(t: &Topology, frame: usize) -> (Vec<f32>, Vec<u8>) {
    let j = t.num_joints();
    let sway = (frame as f32 * 0.05).sin() * 40.0;
    let mut world = vec![0.0f32; j * 3];
    for &(a, b) in t.bones() {
        let d = [((b * 7) % 5) as f32 - 2.0, -1.0 - (b % 3) as f32, ((b * 3) % 4) as f32 - 1.5];
        for i in 0..3 {
            world[3 * b + i] = world[3 * a + i] + 45.0 * d[i];
        }
    }
    let mut out = Vec::with_capacity(K * j * 3);
    for (k, tf) in rig().iter().enumerate() {
        let mut v: Vec<f32> = world.iter().enumerate().map(|(i, p)| p + sway + ((i * 31 + k * 17 + frame * 7) % 13) as f32 - 6.0).collect();
        tf.inverse().apply_in_place(&mut v);
        out.extend(v);
    }
    let conf = (0..K * j).map(|i| if i % 11 == 0 { 1 } else { 2 }).collect();
    (out, conf)
}

fn model(t: &Topology) -> FusionModel {
    let (n, m) = (features::input_width(K, t.num_joints()), features::output_width(t.num_joints()));
    let sizes = [n, HIDDEN, HIDDEN, HIDDEN, m];
    let layers = sizes
        .windows(2)
        .enumerate()
        .map(|(l, w)| Dense {
            weight: (0..w[0] * w[1]).map(|i| (((i * 7 + l) % 17) as f32 - 8.0) / (8.0 * (w[0] as f32).sqrt())).collect(),
            bias: vec![0.01; w[1]],
            inputs: w[0],
            outputs: w[1],
        })
        .collect();
    let parts = ModelParts {
        layers,
        input_mean: vec![0.0; n],
        input_std: vec![100.0; n],
        output_mean: vec![0.0; m],
        output_std: vec![100.0; m],
        reference_bone_lengths_mm: t.reference_bone_lengths_mm().to_vec(),
        topology: t.name().into(),
        joints: t.num_joints(),
        camera_ids: (0..K as u32).collect(),
        training: "{}".into(),
        output_offset: skelfuse_core::offset::OutputOffset::None,
        max_correction_mm: None,
        trained_rigs: Vec::new(),
        body_frame: None,
    };
    match FusionModel::from_parts(parts) {
        Ok(m) => m,
        Err(e) => unreachable!("bench model is valid: {e}"),
    }
}

fn methods(t: &Topology) -> Vec<Method> {
    vec![
        Method::Hand(HandFuser::Mean),
        Method::Hand(HandFuser::Confidence(ConfidenceWeights::default())),
        Method::Hand(HandFuser::Robust(RobustConfig::default())),
        Method::Mlp(Box::new(model(t))),
    ]
}

fn stages(c: &mut Criterion) {
    let t = Topology::k4abt_32();
    let j = t.num_joints();
    let (views, conf) = views(&t);
    let tf = rig()[1].to_f32();
    let mut g = c.benchmark_group("stage");
    let mut out = vec![0.0f32; K * j * 3];
    g.bench_function("transform K views", |b| {
        b.iter(|| {
            for k in 0..K {
                tf.apply_slice(black_box(&views[k * j * 3..(k + 1) * j * 3]), &mut out[k * j * 3..(k + 1) * j * 3]);
            }
        })
    });
    g.bench_function("normalise K views", |b| {
        b.iter(|| {
            for k in 0..K {
                normalize_into(&t, black_box(&views[k * j * 3..(k + 1) * j * 3]), t.reference_bone_lengths_mm(), &mut out[k * j * 3..(k + 1) * j * 3]);
            }
        })
    });
    let world: Vec<f32> = rig()
        .iter()
        .enumerate()
        .flat_map(|(k, tf)| {
            let mut v = views[k * j * 3..(k + 1) * j * 3].to_vec();
            tf.apply_in_place(&mut v);
            v
        })
        .collect();
    let centres: Vec<[f32; 3]> = rig().iter().map(|tf| tf.to_f32().translation_mm).collect();
    let mut fixer = MirrorFixer::new(&t, K, MirrorConfig::default());
    let (mut w, mut lv) = (world.clone(), conf.clone());
    g.bench_function("mirror fix K views", |b| {
        b.iter(|| {
            w.copy_from_slice(&world);
            lv.copy_from_slice(&conf);
            fixer.fix(black_box(&mut w), &mut lv, &centres);
        })
    });
    // The batch path's tiles: 8 copies of the frame as lanes (per tile; ÷ 8 for per frame).
    let mut tile = vec![[0.0f32; LANES]; K * j * 3];
    let mut tile_levels = vec![[0u8; LANES]; K * j];
    for lane in 0..LANES {
        lanes::put(&world, lane, &mut tile);
        tile_levels.iter_mut().zip(&conf).for_each(|(row, &c)| row[lane] = c);
    }
    let mut tiled = MirrorFixer::new(&t, K, MirrorConfig::default());
    let (mut wt, mut lt) = (tile.clone(), tile_levels.clone());
    g.bench_function("mirror fix K views, 8-frame tile", |b| {
        b.iter(|| {
            wt.copy_from_slice(&tile);
            lt.copy_from_slice(&tile_levels);
            tiled.fix_tile(black_box(&mut wt), &mut lt, LANES, &centres);
        })
    });
    let mut tile_out = tile.clone();
    g.bench_function("normalise K views, 8-frame tile", |b| {
        b.iter(|| normalize_lanes_into(&t, black_box(&tile), t.reference_bone_lengths_mm(), &mut tile_out))
    });
    // The tile's way in and out: 8 frames' views transformed into lanes, the network's input out.
    let eight: Vec<f32> = (0..LANES).flat_map(|_| views.iter().copied()).collect();
    let transforms: Vec<_> = rig().iter().map(RigidTransform::to_f32).collect();
    let mut into = tile.clone();
    g.bench_function("views into an 8-frame tile", |b| b.iter(|| transform::views_into_tile(&transforms, black_box(&eight), LANES, &mut into)));
    let n = features::input_width(K, j);
    let (mut inputs, mut highest) = (vec![0.0f32; LANES * n], vec![0.0f32; LANES * j]);
    g.bench_function("network input from an 8-frame tile", |b| {
        b.iter(|| features::write_tile_inputs(black_box(&tile_out), &tile_levels, LANES, j, &mut inputs, &mut highest))
    });
    #[cfg(target_arch = "x86_64")]
    if skelfuse_core::simd::SimdPath::Avx2.runs_here() {
        // SAFETY (both): the CPU reported AVX2 just above.
        g.bench_function("views into an 8-frame tile, AVX2", |b| {
            b.iter(|| unsafe { transform::views_into_tile_avx2(&transforms, black_box(&eight), LANES, &mut into) })
        });
        let mut best = Vec::new();
        g.bench_function("network input from an 8-frame tile, AVX2", |b| {
            b.iter(|| unsafe { features::write_tile_inputs_avx2(black_box(&tile_out), &tile_levels, LANES, j, &mut inputs, &mut highest, &mut best) })
        });
    }
    let mut est = BoneLengthEstimator::new(t.reference_bone_lengths_mm(), BoneLengthConfig::default());
    g.bench_function("bone lengths update", |b| b.iter(|| est.observe(&t, black_box(&views), black_box(&conf))));
    // Every frame observed (never settles), over frames whose lengths change: the running median's
    // pointer moves as it does on a real recording.
    let frames: Vec<(Vec<f32>, Vec<u8>)> = (0..64).map(|f| views_at(&t, f)).collect();
    let never_settles = BoneLengthConfig { settle_after: u64::MAX, ..BoneLengthConfig::default() };
    let mut est = BoneLengthEstimator::new(t.reference_bone_lengths_mm(), never_settles);
    let mut next = frames.iter().cycle();
    g.bench_function("bone lengths update, every frame, varying", |b| {
        b.iter(|| {
            if let Some((p, c)) = next.next() {
                est.observe(&t, black_box(p), black_box(c));
            }
        })
    });
    // The hand prior on one view normalised, every hand joint well seen (so it fits and learns).
    let mut skeleton = vec![0.0f32; j * 3];
    normalize_into(&t, &views[..j * 3], t.reference_bone_lengths_mm(), &mut skeleton);
    let forearm_only = HandPriorConfig { shape_weight: 0.0, ..HandPriorConfig::default() };
    for (name, config) in [("hand prior, forearm pull", forearm_only), ("hand prior, forearm pull + rigid hand", HandPriorConfig::default())] {
        let mut prior = HandPrior::new(&t, config);
        let mut frame = skeleton.clone();
        g.bench_function(name, |b| {
            b.iter(|| {
                frame.copy_from_slice(&skeleton);
                prior.apply(black_box(&mut frame), |_| true);
            })
        });
    }
    let shape = [Vector3::new(0.0f32, 40.0, 90.0), Vector3::new(0.0, 80.0, 190.0), Vector3::new(40.0, 20.0, 70.0)];
    let turned = shape.map(|v| Rotation3::from_euler_angles(0.2f32, -0.4, 0.9) * v + Vector3::new(3.0, -5.0, 2.0));
    g.bench_function("rigid fit of a hand's 3 joints", |b| b.iter(|| rigid_fit::best_rotation(black_box(&shape), black_box(&turned))));
    let mut fused = vec![0.0f32; j * 3];
    let mut fc = vec![0.0f32; j];
    for m in methods(&t) {
        if let Method::Hand(h) = m {
            g.bench_function(BenchmarkId::new("fuser", m.name()), |b| b.iter(|| h.fuse(K, j, black_box(&views), black_box(&conf), &mut fused, &mut fc)));
        }
    }
    g.finish();

    let mlp_model = model(&t);
    let net = mlp_model.network();
    let n = net.inputs();
    let mut g = c.benchmark_group("mlp 384-128-128-128-96");
    let x1: Vec<f32> = (0..n).map(|i| (i % 19) as f32 * 10.0).collect();
    let mut scratch = [Vec::new(), Vec::new()];
    let mut y = vec![0.0f32; 1024 * net.outputs()];
    g.throughput(Throughput::Elements(1));
    g.bench_function("1 frame", |b| b.iter(|| net.forward(black_box(&x1), &mut y, &mut scratch)));
    let x: Vec<f32> = (0..1024 * n).map(|i| (i % 23) as f32 * 10.0).collect();
    g.throughput(Throughput::Elements(1024));
    g.bench_function("1024 frames", |b| b.iter(|| net.forward_batch(black_box(&x), 1024, &mut y, &mut scratch)));
    // The hidden layers' activation alone, on one 1024 x 128 layer output (a third of the batch's).
    let bias: Vec<f32> = (0..128).map(|i| (i % 7) as f32 * 0.1).collect();
    let pre: Vec<f32> = (0..1024 * 128).map(|i| ((i % 29) as f32 - 14.0) * 0.5).collect();
    let mut act = pre.clone();
    g.bench_function("sigmoid + bias, 1024 x 128", |b| {
        b.iter(|| {
            act.copy_from_slice(&pre);
            skelfuse_core::sigmoid::sigmoid_with_bias_in_place(black_box(&mut act), &bias);
        })
    });
    g.finish();

    let mut g = c.benchmark_group("Fuser::fuse (whole pipeline, 1 frame)");
    for m in methods(&t) {
        let name = m.name();
        let mut f = match Fuser::new(t.clone(), (0..K as u32).collect(), &rig(), m, BoneLengthConfig::default()) {
            Ok(f) => f,
            Err(e) => unreachable!("bench fuser is valid: {e}"),
        };
        let mut frame = FusedFrame::new(j);
        g.bench_function(name, |b| b.iter(|| f.fuse(black_box(&views), black_box(&conf), &mut frame)));
    }
    g.finish();

    const BATCH: usize = 1024;
    let (mut bp, mut bc) = (Vec::with_capacity(BATCH * K * j * 3), Vec::with_capacity(BATCH * K * j));
    for frame in 0..BATCH {
        let (p, c) = views_at(&t, frame);
        bp.extend(p);
        bc.extend(c);
    }
    let (mut op, mut oc, mut on) = (vec![0.0f32; BATCH * j * 3], vec![0.0f32; BATCH * j], vec![0.0f32; BATCH * j * 3]);
    let mut g = c.benchmark_group("Fuser::fuse_batch (whole pipeline, 1024 frames)");
    g.throughput(Throughput::Elements(BATCH as u64));
    for m in methods(&t).into_iter().filter(|m| matches!(m.name(), "confidence" | "mlp")) {
        let name = m.name();
        let mut f = match Fuser::new(t.clone(), (0..K as u32).collect(), &rig(), m, BoneLengthConfig::default()) {
            Ok(f) => f,
            Err(e) => unreachable!("bench fuser is valid: {e}"),
        };
        g.bench_function(name, |b| b.iter(|| f.fuse_batch(BATCH, black_box(&bp), black_box(&bc), &mut op, &mut oc, &mut on)));
    }
    g.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(30).warm_up_time(std::time::Duration::from_millis(500)).measurement_time(std::time::Duration::from_secs(2));
    targets = stages
}
criterion_main!(benches);
