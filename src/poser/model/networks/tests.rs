//! The networks against plain candle ops and the reference's sizes.

use super::*;

#[test]
fn the_inference_linear_matches_candle_and_follows_weight_updates() -> Result<()> {
    let dev = Device::Cpu;
    let vm = candle_nn::VarMap::new();
    let lin = linear(19, 70, VarBuilder::from_varmap(&vm, DType::F32, &dev))?;
    let x = Tensor::randn(0f32, 1.0, (13, 2, 19), &dev)?;
    let close =
        |a: &Tensor, b: &Tensor| -> Result<f32> { (a - b)?.abs()?.max_all()?.to_scalar::<f32>() };
    assert!(close(&lin.apply(&x, false)?, &lin.forward(&x)?)? < 1e-5);
    // an optimiser step changes the weights in place: the packed copy must follow
    for var in vm.all_vars() {
        var.set(&(var.as_tensor() * 2.0)?)?;
    }
    crate::poser::model::kernels::weights_changed();
    assert!(close(&lin.apply(&x, false)?, &lin.forward(&x)?)? < 1e-5);
    Ok(())
}

#[test]
fn paper_preset_has_the_reference_parameter_count() {
    // the reference's, plus the input columns of x_imu's fitted limb rows (24) in the
    // condition embedding (512) and the Rotation Estimator's first layer (512)
    let limbs = COND_DIM - crate::poser::model::config::COND_DIM_BEFORE_LIMBS;
    let paper = parameter_count(&PoserConfig::paper()).unwrap();
    assert_eq!(paper, 11_436_207 + limbs * (512 + 512));
    let imu_only = PoserConfig::paper().with_ablation(Ablation::ImuOnly);
    assert_eq!(parameter_count(&imu_only).unwrap(), 5_040_791 + limbs * 512);
}

#[test]
fn ablations_change_only_the_layout_part_of_the_condition() -> Result<()> {
    let dev = Device::Cpu;
    let (t, b) = (4, 2);
    let x_imu = Tensor::randn(0f32, 1.0, (t, b, IMU_DIM), &dev)?;
    let layout = Tensor::randn(0f32, 1.0, (t, b, LAYOUT_DIM), &dev)?;
    let betas = Tensor::zeros((t, b, BETA_DIM), DType::F32, &dev)?;
    let part = |ablation| -> Result<Tensor> {
        let cfg = PoserConfig::tiny().with_ablation(ablation);
        assert_eq!(cfg.ablation, ablation);
        let vm = candle_nn::VarMap::new();
        let net = PoserNet::new(VarBuilder::from_varmap(&vm, DType::F32, &dev), &cfg)?;
        assert_eq!(net.estimator.is_some(), ablation == Ablation::Full);
        let c = net.condition(&x_imu, &layout, &betas, false)?;
        let imu = c.narrow(D::Minus1, 0, IMU_DIM)?;
        assert_eq!((imu - &x_imu)?.abs()?.max_all()?.to_scalar::<f32>()?, 0.0);
        c.narrow(D::Minus1, IMU_DIM, LAYOUT_DIM)
    };
    let diff =
        |a: &Tensor, b: &Tensor| -> Result<f32> { (a - b)?.abs()?.max_all()?.to_scalar::<f32>() };
    assert_eq!(diff(&part(Ablation::NoRotationEstimator)?, &layout)?, 0.0);
    for no_layout in [Ablation::NoSpl, Ablation::ImuOnly] {
        let max = part(no_layout)?.abs()?.max_all()?.to_scalar::<f32>()?;
        assert_eq!(max, 0.0, "{no_layout:?}");
    }
    assert!(diff(&part(Ablation::Full)?, &layout)? > 0.0);
    Ok(())
}

#[test]
fn timestep_table_matches_notes() {
    let pe = sinusoidal_table(21, 512);
    let want1 = [0.841471, 0.540302, 0.821856, 0.569695, 0.801962, 0.597375];
    let want20 = [0.912945, 0.408082, 0.429263, 0.903180, -0.235871, 0.971784];
    for i in 0..6 {
        assert!((pe[512 + i] - want1[i]).abs() < 1e-6);
        assert!((pe[20 * 512 + i] - want20[i]).abs() < 1e-6);
    }
}

#[test]
fn a_step_from_the_window_prefix_is_the_plain_step() -> Result<()> {
    let skip = PoserConfig {
        joint_rotations: JointRotations::RootRelative,
        sensor_skip: true,
        ..PoserConfig::tiny()
    };
    for cfg in [PoserConfig::tiny(), skip] {
        a_step_from_the_window_prefix_is_the_plain_step_of(cfg)?;
    }
    Ok(())
}

#[test]
fn the_sensor_skip_adds_the_measured_orientations_to_their_bones_rows() -> Result<()> {
    let dev = Device::Cpu;
    let cfg = PoserConfig {
        joint_rotations: JointRotations::RootRelative,
        sensor_skip: true,
        ..PoserConfig::tiny()
    };
    let vm = candle_nn::VarMap::new();
    let net = PoserNet::new(VarBuilder::from_varmap(&vm, DType::F32, &dev), &cfg)?;
    let plain = PoserNet::new(
        VarBuilder::from_varmap(&vm, DType::F32, &dev),
        &PoserConfig {
            sensor_skip: false,
            ..cfg.clone()
        },
    )?;
    let x = Tensor::randn(0f32, 1.0, (3, 1, MOTION_DIM), &dev)?;
    let c = Tensor::randn(0f32, 1.0, (3, 1, COND_DIM), &dev)?;
    let h = Tensor::zeros((cfg.history, 1, MOTION_DIM), DType::F32, &dev)?;
    let steps = Tensor::new(&[2u32], &dev)?;
    let with = net.denoiser.forward(&x, &c, &h, &steps, false)?;
    let without = plain.denoiser.forward(&x, &c, &h, &steps, false)?;
    let added = (with - without)?.flatten_to(1)?.to_vec2::<f32>()?;
    let cond = c.flatten_to(1)?.to_vec2::<f32>()?;
    // the left elbow (joint 18) carries the left wrist sensor (0): its 6D row is the first
    // two columns of the row-major orientation at x_imu[18..27]
    let m = &cond[1][18..27];
    let want = [m[0], m[3], m[6], m[1], m[4], m[7]];
    for (k, w) in want.iter().enumerate() {
        assert!((added[1][6 * 18 + k] - w).abs() < 1e-5);
    }
    // the hips (1, 2) and the upper arms (16, 17) get x_imu's fitted limb rows (zero unless
    // the model fits limbs); the spine and the translation are the network's alone
    for (k, j) in [1, 2, 16, 17].into_iter().enumerate() {
        for i in 0..6 {
            assert!((added[1][6 * j + i] - cond[1][108 + 6 * k + i]).abs() < 1e-5);
        }
    }
    assert!(added[1][18..24].iter().all(|v| v.abs() < 1e-6));
    assert!(added[1][144..].iter().all(|v| v.abs() < 1e-6));
    // the skip needs root-relative rows, and the limb skip is part of it
    let local = JointRotations::Local;
    let without_skip = (false, true);
    for (rotations, (sensor_skip, limb_fit_skip)) in
        [(local, (true, false)), (cfg.joint_rotations, without_skip)]
    {
        let bad = PoserConfig {
            joint_rotations: rotations,
            sensor_skip,
            limb_fit_skip,
            ..cfg.clone()
        };
        assert!(PoserNet::new(VarBuilder::from_varmap(&vm, DType::F32, &dev), &bad).is_err());
    }
    Ok(())
}

fn a_step_from_the_window_prefix_is_the_plain_step_of(cfg: PoserConfig) -> Result<()> {
    let dev = Device::Cpu;
    let vm = candle_nn::VarMap::new();
    let net = PoserNet::new(VarBuilder::from_varmap(&vm, DType::F32, &dev), &cfg)?;
    let d = &net.denoiser;
    for b in [1usize, 2] {
        let x = Tensor::randn(0f32, 1.0, (9, b, MOTION_DIM), &dev)?;
        let c = Tensor::randn(0f32, 1.0, (9, b, COND_DIM), &dev)?;
        let h = Tensor::randn(0f32, 1.0, (cfg.history, b, MOTION_DIM), &dev)?;
        let prefix = d.window_prefix(&c, &h)?;
        for step in [0u32, 4, 9] {
            let steps = Tensor::new(vec![step; b], &dev)?;
            let plain = d.forward(&x, &c, &h, &steps, false)?;
            let cached = d.forward_with_prefix(&prefix, &x, &steps)?;
            // the same sums, split and reassociated: f32 rounding of values of order one
            let diff = (plain - cached)?.abs()?.max_all()?.to_scalar::<f32>()?;
            assert!(diff < 1e-5, "batch {b}, step {step}: differs by {diff}");
        }
    }
    Ok(())
}

#[test]
fn denoiser_is_causal_over_frames() -> Result<()> {
    let cfg = PoserConfig::tiny();
    let vm = candle_nn::VarMap::new();
    let net = PoserNet::new(VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu), &cfg)?;
    let dev = Device::Cpu;
    let x = Tensor::randn(0f32, 1.0, (8, 2, MOTION_DIM), &dev)?;
    let c = Tensor::randn(0f32, 1.0, (8, 2, COND_DIM), &dev)?;
    let h = Tensor::zeros((cfg.history, 2, MOTION_DIM), DType::F32, &dev)?;
    let t = Tensor::new(&[3u32, 7], &dev)?;
    let a = net.denoiser.forward(&x, &c, &h, &t, false)?;
    // change the last frame only: earlier outputs stay
    let x2 = Tensor::cat(
        &[
            x.narrow(0, 0, 7)?,
            Tensor::ones((1, 2, MOTION_DIM), DType::F32, &dev)?,
        ],
        0,
    )?;
    let b = net.denoiser.forward(&x2, &c, &h, &t, false)?;
    let d_early = (a.narrow(0, 0, 7)? - b.narrow(0, 0, 7)?)?
        .abs()?
        .max_all()?
        .to_scalar::<f32>()?;
    let d_last = (a.narrow(0, 7, 1)? - b.narrow(0, 7, 1)?)?
        .abs()?
        .max_all()?
        .to_scalar::<f32>()?;
    assert!(d_early < 1e-6 && d_last > 1e-4);
    Ok(())
}
