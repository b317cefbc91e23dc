//! The reverse pass against candle autograd and finite differences; the noise-aware terms.

use super::*;
use crate::body::Motion;
use crate::body::rotation::axis_angle_to_quat;
use crate::poser::model::features::{decode_frame, encode_frame};
use crate::poser::model::rotations::rot6d_to_matrix;
use crate::signals::synthesize;
use candle_core::{D, Device, IndexOp, Result, Tensor, Var};
use glam::Quat;
use lanes::LANES;

/// Settings with the gradient unsmoothed, so each frame's gradient is its own, and the plain
/// distance term (the reference's loss), without the hinge prior.
fn unsmoothed(orientation_weight: f32) -> SampleSettings {
    SampleSettings {
        orientation_weight,
        guidance_sigma: 0.0,
        noise_aware: false,
        hinge_weight: 0.0,
        ..Default::default()
    }
}

/// [`unsmoothed`] with the hinge prior at weight `w`.
fn hinged(orientation_weight: f32, w: f32) -> SampleSettings {
    SampleSettings {
        hinge_weight: w,
        ..unsmoothed(orientation_weight)
    }
}

fn setup(t: usize, full_window: usize, settings: &SampleSettings) -> (Guidance, Vec<f32>) {
    setup_with(t, full_window, settings, |_| {})
}

/// [`setup`] with the synthesized frames edited (masks, measurements) before the guidance reads
/// them.
fn setup_with(
    t: usize,
    full_window: usize,
    settings: &SampleSettings,
    edit: impl FnOnce(&mut [SensorFrame]),
) -> (Guidance, Vec<f32>) {
    setup_in(JointRotations::Local, t, full_window, settings, edit)
}

/// [`setup_with`] for x̂₀ rows in the frame `rotations`.
fn setup_in(
    rotations: JointRotations,
    t: usize,
    full_window: usize,
    settings: &SampleSettings,
    edit: impl FnOnce(&mut [SensorFrame]),
) -> (Guidance, Vec<f32>) {
    let skel = Skeleton::smpl_male();
    let sites = SensorSites::from_offsets(skel);
    let rots: Vec<[Quat; NUM_JOINTS]> = (0..t)
        .map(|f| {
            std::array::from_fn(|j| {
                axis_angle_to_quat(Vec3::new(0.2, 0.1 * f as f32, -0.05 * j as f32))
            })
        })
        .collect();
    let m = Motion::new(60.0, rots, vec![Vec3::new(0.0, 0.9, 0.0); t]);
    let mut frames = synthesize(&m, skel, &sites);
    edit(&mut frames);
    let g = Guidance::new(
        skel,
        &sites,
        &frames,
        Some(&WHOLE_TRUST),
        settings,
        full_window,
        rotations,
    )
    .unwrap();
    let x = (0..t)
        .flat_map(|f| encode_frame(&m.local_rot[f], m.root[f], Vec3::ZERO, [0.0; 4], rotations))
        .collect();
    (g, x)
}

/// `x` plus seeded noise of standard deviation `sd`.
fn perturbed(x: &[f32], sd: f32, seed: u64) -> Vec<f32> {
    use rand::{Rng, SeedableRng};
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    x.iter()
        .map(|v| v + sd * (rng.random::<f32>() * 2.0 - 1.0))
        .collect()
}

fn gradient(g: &Guidance, x: &[f32]) -> Vec<f32> {
    let mut out = vec![0.0; x.len()];
    g.gradient(x, &mut out);
    out
}

/// The same loss written with candle tensor ops, differentiated by candle autograd: what the
/// reverse pass replaces.
fn autograd_gradient(g: &Guidance, x: &[f32]) -> Result<(f64, Vec<f32>)> {
    let dev = Device::Cpu;
    let t = g.measured.len();
    let vec3 = |v: Vec3| Tensor::new(&v.to_array(), &dev)?.reshape((1, 3));
    let var = Var::from_tensor(&Tensor::from_slice(x, (t, MOTION_DIM), &dev)?)?;
    let rot = rot6d_to_matrix(
        &var.as_tensor()
            .narrow(1, 0, 6 * NUM_JOINTS)?
            .reshape((t, NUM_JOINTS, 6))?,
    )?;
    let apply = |m: &Tensor, v: &Tensor| m.broadcast_mul(v)?.sum(D::Minus1);
    let mut gl: Vec<Option<Tensor>> = vec![None; NUM_JOINTS];
    let mut pl: Vec<Option<Tensor>> = vec![None; NUM_JOINTS];
    gl[0] = Some(
        Tensor::eye(3, candle_core::DType::F32, &dev)?
            .broadcast_as((t, 3, 3))?
            .contiguous()?,
    );
    pl[0] = Some(Tensor::zeros((t, 3), candle_core::DType::F32, &dev)?);
    for &j in &g.needed[1..] {
        let par = PARENTS[j].unwrap();
        let gp = gl[par].clone().unwrap();
        pl[j] = Some((pl[par].as_ref().unwrap() + apply(&gp, &vec3(g.bones[j])?.unsqueeze(0)?)?)?);
        let own = rot.i((.., j))?.contiguous()?;
        gl[j] = Some(if g.root_relative {
            own
        } else {
            gp.matmul(&own)?
        });
    }
    let mut sites = Vec::new();
    for terms in &g.sites {
        let mut acc = Tensor::zeros((t, 3), candle_core::DType::F32, &dev)?;
        for &(j, w, off) in terms {
            let at = (pl[j].as_ref().unwrap()
                + apply(gl[j].as_ref().unwrap(), &vec3(off)?.unsqueeze(0)?)?)?;
            acc = (acc + (at * w as f64)?)?;
        }
        sites.push(acc);
    }
    let sites = Tensor::stack(&sites, 1)?;
    let idx = |f: fn(&(usize, usize)) -> usize| {
        Tensor::new(PAIRS.iter().map(|p| f(p) as u32).collect::<Vec<_>>(), &dev)
    };
    let d = (sites.index_select(&idx(|p| p.0)?, 1)? - sites.index_select(&idx(|p| p.1)?, 1)?)?;
    let dist = (d.sqr()?.sum(D::Minus1)? + 1e-12)?.sqrt()?;
    let measured = Tensor::from_vec(g.measured.concat(), (t, NUM_PAIRS), &dev)?;
    let mask = Tensor::from_vec(g.mask.concat(), (t, NUM_PAIRS), &dev)?;
    let err = ((dist - measured)? * 100.0)?;
    let mut l = ((err.sqr()? * mask)?.sum_all()? / (36.0 * g.full_window as f64))?;
    let ori: Vec<f32> = g
        .orientations
        .iter()
        .flat_map(|o| o.iter().flat_map(|m| m.transpose().to_cols_array()))
        .collect();
    let ori_mask: Vec<f32> = g
        .orientation_mask
        .iter()
        .flat_map(|m| m.map(|v| v as u8 as f32))
        .collect();
    let bones = Tensor::stack(
        &SENSOR_JOINTS[..ROOT_SENSOR]
            .iter()
            .map(|&j| gl[j].clone().unwrap())
            .collect::<Vec<_>>(),
        1,
    )?;
    let e = (bones - Tensor::from_vec(ori, (t, ROOT_SENSOR, 3, 3), &dev)?)?
        .sqr()?
        .broadcast_mul(&Tensor::from_vec(ori_mask, (t, ROOT_SENSOR, 1, 1), &dev)?)?;
    l = (l + (e.sum_all()? * (g.orientation_weight as f64 / g.full_window as f64))?)?;
    for &(j, c, axis, axis_in_child) in &g.hinges {
        let h = apply(gl[j].as_ref().unwrap(), &vec3(axis)?.unsqueeze(0)?)?;
        let a = apply(gl[c].as_ref().unwrap(), &vec3(axis_in_child)?.unsqueeze(0)?)?;
        let e2 = (a - h)?.sqr()?.sum_all()?;
        l = (l + (e2 * (g.hinge_weight as f64 / g.full_window as f64))?)?;
    }
    let grads = l.backward()?;
    let dx = grads
        .get(var.as_tensor())
        .unwrap()
        .flatten_all()?
        .to_vec1::<f32>()?;
    Ok((l.to_scalar::<f32>()? as f64, dx))
}

const BOTH: [JointRotations; 2] = [JointRotations::Local, JointRotations::RootRelative];

#[test]
fn a_perfect_x0_needs_no_guidance() {
    for rotations in BOTH {
        let (g, x0) = setup_in(rotations, 4, 4, &unsmoothed(10.0), |_| {});
        assert!(g.loss(&x0) < 1e-6, "{rotations:?}");
        assert!(gradient(&g, &x0).iter().all(|v| v.abs() < 1e-3));
    }
}

#[test]
fn reverse_pass_matches_candle_autograd() -> Result<()> {
    let cases = BOTH
        .into_iter()
        .flat_map(|r| [(r, 10.0, 0.0, 1), (r, 0.0, 0.0, 2), (r, 10.0, 10.0, 3)]);
    for (rotations, w, wh, seed) in cases {
        let (g, x0) = setup_in(rotations, 5, 7, &hinged(w, wh), |_| {});
        let x = perturbed(&x0, 0.1, seed);
        let (l, want) = autograd_gradient(&g, &x)?;
        assert!(
            (g.loss(&x) - l).abs() < 1e-4 * l.max(1.0),
            "loss {} vs {l}",
            g.loss(&x)
        );
        let got = gradient(&g, &x);
        let scale = want.iter().fold(0.0f32, |m, v| m.max(v.abs()));
        for (i, (a, b)) in got.iter().zip(&want).enumerate() {
            // autograd's gradient is ∂L/∂x; ours is −∂L/∂x with the root rotation masked
            let b = if i % MOTION_DIM < 6 || i % MOTION_DIM >= TRANSLATION {
                0.0
            } else {
                -b
            };
            assert!(
                (a - b).abs() < 1e-4 * scale,
                "{rotations:?} index {i}: {a} vs autograd {b}"
            );
        }
    }
    Ok(())
}

#[test]
fn gradient_matches_finite_differences() {
    for rotations in BOTH {
        gradient_matches_finite_differences_in(rotations);
    }
}

fn gradient_matches_finite_differences_in(rotations: JointRotations) {
    let (g, x0) = setup_in(rotations, 3, 3, &hinged(10.0, 10.0), |_| {});
    let noisy = perturbed(&x0, 0.05, 3);
    let grad = gradient(&g, &noisy);
    let h = 1e-3f32;
    for idx in [
        6 * 4 + 1,
        6 * 18 + 3,
        MOTION_DIM + 6 * 16 + 2,
        2 * MOTION_DIM + 6 + 5,
        2,
    ] {
        let eval = |delta: f32| {
            let mut v = noisy.clone();
            v[idx] += delta;
            g.loss(&v)
        };
        let fd = -(eval(h) - eval(-h)) / (2.0 * h as f64);
        let want = if idx % MOTION_DIM < 6 { 0.0 } else { fd };
        assert!(
            (grad[idx] as f64 - want).abs() < 2e-2 * want.abs().max(1.0),
            "{rotations:?} index {idx}: reverse pass {} vs fd {fd}",
            grad[idx]
        );
    }
}

#[test]
fn noise_aware_weights_follow_the_noise_table_and_skip_held_samples() {
    let skel = Skeleton::smpl_male();
    let sites = SensorSites::from_offsets(skel);
    let settings = SampleSettings {
        noise_aware: true,
        ..unsmoothed(0.0)
    };
    let (g, _) = setup(3, 3, &settings);
    let mut frames: Vec<SensorFrame> = g
        .measured
        .iter()
        .map(|d| SensorFrame {
            dist: *d,
            uwb_valid: [true; NUM_PAIRS],
            ..SensorFrame::empty(0.0)
        })
        .collect();
    // frame 1 holds frame 0's distances, as 20 Hz UWB in a 60 Hz stream does
    frames[1].dist = frames[0].dist;
    let g = Guidance::new(
        skel,
        &sites,
        &frames,
        Some(&WHOLE_TRUST),
        &settings,
        3,
        JointRotations::Local,
    )
    .unwrap();
    let w = &g.mask;
    assert!((w[0].iter().sum::<f32>() / NUM_PAIRS as f32 - 1.0).abs() < 1e-5);
    for k in 0..NUM_PAIRS {
        let want = (UWB_PAIR_SIGMA[0] / UWB_PAIR_SIGMA[k]).powi(2);
        assert!((w[0][k] / w[0][0] - want).abs() < 1e-4, "pair {k}");
        assert_eq!(w[1][k], 0.0, "held pair {k}");
        assert_eq!(w[2][k], w[0][k], "fresh again, pair {k}");
    }
}

/// `g` with every measured distance `by` metres longer (the lanes' targets made again).
fn lengthened(g: Guidance, by: f32) -> Guidance {
    let mut g = Guidance {
        measured: g.measured.iter().map(|m| m.map(|d| d + by)).collect(),
        ..g
    };
    g.blocks = lanes::Block::all(&g);
    g
}

#[test]
fn a_measured_distance_far_longer_than_the_pose_pulls_less_the_longer_it_is() {
    let settings = SampleSettings {
        noise_aware: true,
        ..unsmoothed(0.0)
    };
    let (aware, x0) = setup(2, 2, &settings);
    let (plain, _) = setup(2, 2, &unsmoothed(0.0));
    // per pair h (h + 2c u / (c + u)), u the excess past the band h: bounded, so from 0.5 m to
    // 1 m longer it grows by less than a fifth, where the squared error quadruples
    let at = |by: f32| lengthened(setup(2, 2, &settings).0, by).loss(&x0);
    let want = |by: f32| {
        let per_frame: f64 = (0..NUM_PAIRS)
            .map(|k| {
                let (h, c) = (aware.outlier_from[k] as f64, aware.outlier_scale[k] as f64);
                let u = by as f64 - h;
                aware.mask[0][k] as f64 * h * (h + 2.0 * c * u / (c + u))
            })
            .sum();
        2.0 * per_frame * 1e4 / (36.0 * 2.0)
    };
    for by in [0.5, 1.0] {
        assert!(
            (at(by) - want(by)).abs() < 1e-3 * want(by),
            "{} vs {}",
            at(by),
            want(by)
        );
    }
    assert!(at(1.0) < 1.2 * at(0.5));
    let a2 = lengthened(aware, 1.0);
    let p = lengthened(plain, 1.0);
    assert!(a2.loss(&x0) < 0.05 * p.loss(&x0));
    // and the reverse pass follows the fading branch
    let x = perturbed(&x0, 0.05, 9);
    let grad = gradient(&a2, &x);
    let h = 1e-3f32;
    for idx in [6 * 4 + 1, 6 * 18 + 3, MOTION_DIM + 6 * 16 + 2] {
        let eval = |delta: f32| {
            let mut v = x.clone();
            v[idx] += delta;
            a2.loss(&v)
        };
        let fd = -(eval(h) - eval(-h)) / (2.0 * h as f64);
        assert!(
            (grad[idx] as f64 - fd).abs() < 2e-2 * fd.abs().max(1.0),
            "index {idx}: reverse pass {} vs fd {fd}",
            grad[idx]
        );
    }
}

#[test]
fn the_gradient_is_smoothed_over_time_as_the_smoothing_helper_does() {
    let settings = SampleSettings {
        guidance_sigma: 3.0,
        ..unsmoothed(10.0)
    };
    let (smooth, x0) = setup(12, 12, &settings);
    let (raw, _) = setup(12, 12, &unsmoothed(10.0));
    let x = perturbed(&x0, 0.1, 4);
    let mut want = gradient(&raw, &x);
    crate::poser::sampling::smoothing::smooth_channels(&mut want, MOTION_DIM, 0..MOTION_DIM, 3.0);
    for (a, b) in gradient(&smooth, &x).iter().zip(&want) {
        assert!((a - b).abs() < 1e-5 * (1.0 + b.abs()), "{a} vs {b}");
    }
}

#[test]
fn one_cm_too_long_everywhere_gives_the_notes_gradient_scale() {
    // L = 15/36 cm² when every pair is 1 cm long in every frame
    let (g, x0) = setup(5, 5, &unsmoothed(0.0));
    let shorter = lengthened(g, -0.01);
    let l = shorter.loss(&x0);
    assert!((l - 15.0 / 36.0).abs() < 1e-3, "{l}");
}

#[test]
fn a_short_window_is_guided_per_frame_as_a_full_one() {
    let (full, x_full) = setup(6, 6, &unsmoothed(10.0));
    let (short, _) = setup(3, 6, &unsmoothed(10.0));
    let noisy = perturbed(&x_full, 0.05, 5);
    let g_full = gradient(&full, &noisy);
    let g_short = gradient(&short, &noisy[..3 * MOTION_DIM]);
    for (a, b) in g_full[..3 * MOTION_DIM].iter().zip(&g_short) {
        assert!((a - b).abs() < 1e-5, "{a} vs {b}");
    }
}

#[test]
fn the_hinge_prior_costs_a_knee_or_elbow_that_leaves_its_hinge_only() {
    let skel = Skeleton::smpl_male();
    // every knee and elbow bent by 1.1 rad about its axis, after `leave`, a turn by 0.3 rad
    // about an axis normal to the hinge axis: out of the bend plane, or about the child's bone
    let bend = |x: &mut [f32], rotations, leave: fn(&HingeAxes) -> Quat| {
        for row in x.chunks_exact_mut(MOTION_DIM) {
            let (mut local, root, contact) = decode_frame(row, Vec3::ZERO, rotations);
            for limb in HINGES {
                let axes = HingeAxes::new(skel.rest_joints(), limb);
                local[limb.1] = axes.bent(1.1) * leave(&axes);
            }
            row.copy_from_slice(&encode_frame(&local, root, Vec3::ZERO, contact, rotations));
        }
    };
    let out_of_plane: fn(&HingeAxes) -> Quat = |a| {
        let across = a.axis_in_child.cross(a.child_bone).normalize();
        Quat::from_axis_angle(across, 0.3)
    };
    let twisted: fn(&HingeAxes) -> Quat = |a| Quat::from_axis_angle(a.child_bone, 0.3);
    for rotations in BOTH {
        let (plain, mut x) = setup_in(rotations, 3, 3, &unsmoothed(0.0), |_| {});
        let (prior, _) = setup_in(rotations, 3, 3, &hinged(0.0, 10.0), |_| {});
        // the limbs above the hinges keep the setup's arbitrary pose: the prior reads the
        // child's rotation in the limb's own frame
        bend(&mut x, rotations, |_| Quat::IDENTITY);
        assert!(
            (prior.loss(&x) - plain.loss(&x)).abs() < 1e-4,
            "{rotations:?}"
        );
        for leave in [out_of_plane, twisted] {
            bend(&mut x, rotations, leave);
            // w_H / T_w · |R a − a|² = 2 (1 − cos 0.3) per hinge and frame
            let want = 10.0 / 3.0 * 2.0 * (1.0 - 0.3f64.cos()) * 4.0 * 3.0;
            let got = prior.loss(&x) - plain.loss(&x);
            assert!(
                (got - want).abs() < 1e-3 * want,
                "{rotations:?}: {got} vs {want}"
            );
        }
    }
}

#[test]
fn without_distances_the_orientations_still_guide() {
    let skel = Skeleton::smpl_male();
    let sites = SensorSites::from_offsets(skel);
    let (_, x0) = setup(2, 2, &unsmoothed(0.0));
    let mut frames = vec![SensorFrame::empty(0.0); 2];
    for f in frames.iter_mut() {
        f.imu_valid = [true; NUM_SENSORS];
    }
    let none = Guidance::new(
        skel,
        &sites,
        &frames,
        Some(&WHOLE_TRUST),
        &unsmoothed(0.0),
        2,
        JointRotations::Local,
    );
    assert!(
        none.is_none(),
        "no pair and no orientation term: nothing guides"
    );
    let g = Guidance::new(
        skel,
        &sites,
        &frames,
        None,
        &unsmoothed(10.0),
        2,
        JointRotations::Local,
    )
    .expect("orientations");
    // identity orientations measured, a bent pose predicted: the gradient unbends it
    assert!(g.loss(&x0) > 0.1);
    assert!(gradient(&g, &x0).iter().any(|v| v.abs() > 1e-3));
}

#[test]
fn frames_in_lanes_match_the_per_frame_pass_on_every_path() {
    let settings = SampleSettings {
        noise_aware: true,
        ..hinged(10.0, 10.0)
    };
    // masks that differ from lane to lane, a measurement long enough to count as an outlier, and
    // a last group of three frames (run as a whole block whose other lanes weigh nothing)
    let frames = 2 * LANES + 3;
    for rotations in BOTH {
        let (g, x) = setup_in(rotations, frames, 170, &settings, |f| {
            f[3].uwb_valid[2] = false;
            f[9].uwb_valid[7] = false;
            f[5].imu_valid[1] = false;
            f[12].imu_valid[4] = false;
            f[6].dist[4] += 0.5;
            f[17].uwb_valid[0] = false;
        });
        lanes_match_the_per_frame_pass(&g, &x, frames);
    }
}

fn lanes_match_the_per_frame_pass(g: &Guidance, x: &[f32], frames: usize) {
    assert!(g.mask[3][2] == 0.0 && g.mask[9][7] == 0.0);
    assert!(!g.orientation_mask[5][1] && !g.orientation_mask[12][4]);
    let x = perturbed(x, 0.3, 7);
    for isa in Isa::available() {
        let mut got = vec![0.0; x.len()];
        let mut loss = vec![0.0; frames];
        g.frames(isa, &x, &mut got, Some(&mut loss));
        for (n, (row, got)) in x.chunks(MOTION_DIM).zip(got.chunks(MOTION_DIM)).enumerate() {
            let mut want = vec![0.0; MOTION_DIM];
            let want_loss = g.frame(n, row, Some(&mut want));
            // the same operations in the same order: the same numbers
            assert_eq!(loss[n], want_loss, "{} frame {n}", isa.name());
            assert_eq!(got, &want[..], "{} frame {n}", isa.name());
        }
    }
}
