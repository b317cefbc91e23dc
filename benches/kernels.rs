//! Criterion benchmarks of the per-frame kernels: `cargo bench --bench kernels`. The drivers,
//! samplers and training are timed end to end by `ultrapose bench`.

use candle_core::{DType, Device, Tensor};
use criterion::{Criterion, criterion_group, criterion_main};
use std::hint::black_box;
use ultrapose::body::{SensorSites, Skeleton, forward_kinematics};
use ultrapose::layout::{canonicalize, mds};
use ultrapose::poser::model::config::{COND_DIM, MOTION_DIM};
use ultrapose::poser::model::{DEFAULT_MODEL, LoadedModel};
use ultrapose::poser::sampling::guidance::{Guidance, WHOLE_TRUST};
use ultrapose::record::Recording;
use ultrapose::signals::NoiseModel;

fn kernels(c: &mut Criterion) {
    let skel = Skeleton::smpl_male();
    let sites = SensorSites::from_offsets(skel);
    let (rec, _) = ultrapose::record::read_recording(std::path::Path::new("recordings/demo.mcap"))
        .expect("the bundled demo recording");
    let motion = rec.ground_truth.clone().expect("demo has ground truth");
    let frame = rec.frames[100];
    let distances = frame.distance_matrix();
    c.bench_function("MDS + canonical frame", |b| {
        b.iter(|| canonicalize(&mds(black_box(&distances))))
    });
    c.bench_function("forward kinematics (24 joints)", |b| {
        b.iter(|| forward_kinematics(skel, black_box(&motion.local_rot[100]), motion.root[100]))
    });
    c.bench_function("sensor synthesis (1 s)", |b| {
        let short = motion.slice(0..60);
        b.iter(|| Recording::synthesized(black_box(&short), &NoiseModel::clean(), 0, &[]))
    });

    let model = LoadedModel::load(std::path::Path::new(DEFAULT_MODEL)).expect("the shipped model");
    let cfg = &model.info.config;
    let dev = Device::Cpu;
    let w = cfg.window;
    let x = Tensor::randn(0f32, 1.0, (w, 1, MOTION_DIM), &dev).unwrap();
    let cond = Tensor::randn(0f32, 1.0, (w, 1, COND_DIM), &dev).unwrap();
    let hist = Tensor::zeros((cfg.history, 1, MOTION_DIM), DType::F32, &dev).unwrap();
    let steps = Tensor::new(&[10u32], &dev).unwrap();
    let mut g = c.benchmark_group("window of 170 frames");
    g.sample_size(20);
    g.bench_function("denoiser step", |b| {
        b.iter(|| {
            model
                .net
                .denoiser
                .forward(&x, &cond, &hist, &steps, false)
                .unwrap()
        })
    });
    let guide = Guidance::new(
        skel,
        &sites,
        &rec.frames[..w],
        Some(&WHOLE_TRUST),
        &model.info.sampling,
        w,
        model.info.config.joint_rotations,
    )
    .expect("demo has UWB");
    let xv = x.flatten_all().unwrap().to_vec1::<f32>().unwrap();
    let mut out = vec![0.0f32; xv.len()];
    g.bench_function("guidance gradient (FK + reverse pass)", |b| {
        b.iter(|| guide.gradient(&xv, &mut out))
    });
    g.finish();
}

criterion_group!(benches, kernels);
criterion_main!(benches);
