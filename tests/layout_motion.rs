//! The spatial layout on real motion: how MDS degrades with UWB noise, and reflection tracking.

mod common;

use ultrapose::body::{SensorSites, Skeleton};
use ultrapose::layout::{
    LayoutTracker, canonicalize, layout_motion, mds, mirror_z, resolve_reflections,
};
use ultrapose::motion_io::{ImportOptions, import};
use ultrapose::signals::noise::{NoiseKind, NoiseModel, UIP_UWB_SIGMA, positive_uwb_noise};
use ultrapose::signals::synthesize;

fn walk() -> Vec<ultrapose::signals::SensorFrame> {
    let m = import(
        &common::fixture("cmu/asfamc/02/02_01.amc.gz"),
        &ImportOptions::default(),
    )
    .unwrap()
    .motion;
    let skel = Skeleton::smpl_male();
    synthesize(&m, skel, &SensorSites::from_offsets(skel))
}

fn matrix(d: &[f32; 15]) -> [[f32; 6]; 6] {
    let mut m = [[0.0; 6]; 6];
    for (k, &(i, j)) in ultrapose::body::PAIRS.iter().enumerate() {
        m[i][j] = d[k];
        m[j][i] = d[k];
    }
    m
}

#[test]
fn layout_error_grows_smoothly_with_uwb_noise() {
    use rand::SeedableRng;
    let frames = walk();
    let mut rng = rand::rngs::StdRng::seed_from_u64(4);
    let mut errors = Vec::new();
    for scale in [0.0f32, 0.5, 1.0, 1.5, 2.0, 3.0] {
        let mut sum = 0.0;
        for f in &frames {
            let clean = canonicalize(&mds(&matrix(&f.dist)));
            let mut d = f.dist;
            for k in 0..15 {
                d[k] += positive_uwb_noise(&mut rng, scale * UIP_UWB_SIGMA[k]);
            }
            let noisy = canonicalize(&mds(&matrix(&d)));
            // the reflection is not the noise's doing: compare with the nearer mirror image
            let e =
                layout_motion(&noisy, &clean).min(layout_motion(&mirror_z(&noisy), &clean)) / 6.0;
            sum += e;
        }
        errors.push(sum / frames.len() as f32);
    }
    eprintln!(
        "mean per-sensor layout error (m) at UWB noise ×{{0, 0.5, 1, 1.5, 2, 3}} of the UIP table: {errors:.4?}"
    );
    assert!(errors[0] < 1e-4, "exact distances give the exact layout");
    assert!(
        errors.windows(2).all(|w| w[1] > w[0]),
        "grows with the noise"
    );
    // smoothly: roughly in proportion to the noise, no jumps
    let scales = [0.0f32, 0.5, 1.0, 1.5, 2.0, 3.0];
    let per_unit = errors[2];
    for (e, s) in errors.iter().zip(scales).skip(1) {
        assert!(
            (0.5..2.0).contains(&(e / s / per_unit)),
            "error {e} at noise ×{s}"
        );
    }
    assert!(
        errors[3] < 0.25,
        "at the `uip` level (×1.5) the layout stays within 25 cm per sensor"
    );
    // the `uip` noise model itself (positive noise plus 20 Hz hold) behaves alike
    let mut noisy = frames.clone();
    NoiseModel {
        kinds: vec![NoiseKind::Uip],
    }
    .apply(&mut noisy, &[], &[], 9);
    let mut t = LayoutTracker::default();
    let n = noisy
        .iter()
        .filter(|f| t.push(&f.dist, &f.uwb_valid, None).layouts.is_some())
        .count();
    assert_eq!(n, noisy.len());
}

#[test]
fn one_flipped_frame_in_a_sequence_is_corrected() {
    let frames = walk();
    let canon: Vec<_> = frames
        .iter()
        .map(|f| canonicalize(&mds(&matrix(&f.dist))))
        .collect();
    // make every frame agree with frame 0's reflection, then flip one
    let mut seq = vec![canon[0]];
    for c in &canon[1..] {
        let prev = seq.last().unwrap();
        seq.push(
            if layout_motion(c, prev) <= layout_motion(&mirror_z(c), prev) {
                *c
            } else {
                mirror_z(c)
            },
        );
    }
    let mut damaged = seq.clone();
    damaged[80] = mirror_z(&damaged[80]);
    let out = resolve_reflections(&damaged);
    for (k, (o, s)) in out.iter().zip(&seq).enumerate() {
        assert!(layout_motion(&o.resolved, s) < 1e-5, "frame {k} restored");
    }
}
