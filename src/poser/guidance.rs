//! UWB-diffusion guidance: forward kinematics of the predicted x̂₀ on tensors to the six sensor
//! sites, the squared error of their pairwise distances against the measured (valid) ones, and
//! its gradient by candle autograd. As in the reference, distances are in cm and the loss is a
//! mean over the 36·T_w entries of the distance matrices of a full window (each pair once;
//! invalid pairs count zero). Ours adds an IMU-orientation term: the root-relative rotations G_s
//! of the five non-root sensors' joints against the measured root-relative orientations R_s:
//!
//! `L = (1 / 36T_w) Σ_n Σ_{i<j valid} (100 d̂_ij − 100 d_ij)² + (w_R / T_w) Σ_n Σ_{s valid} ‖G_s − R_s‖²_F`,
//! `g = −∂L/∂x̂₀`,
//!
//! with the root rotation, the translation and the contacts masked out of g (neither term
//! depends on them). The sampler then shifts the step's mean by `λ·Σ_t·g`. The network takes the
//! orientations as input but, on motion unlike its training data, poses the sensors' bones
//! differently from what they measured; the term pulls them back.

use super::config::MOTION_DIM;
use super::features::TRANSLATION;
use super::rotations::rot6d_to_matrix;
use super::sampler::{Guide, SampleSettings};
use super::smoothing::smooth_over_time;
use crate::body::sensors::{
    NUM_PAIRS, NUM_SENSORS, PAIRS, ROOT_SENSOR, SENSOR_JOINTS, SensorSites,
};
use crate::body::skeleton::{NUM_JOINTS, PARENTS, Skeleton};
use crate::signals::SensorFrame;
use crate::signals::normalize::root_relative;
use candle_core::{D, DType, Device, IndexOp, Result, Tensor, Var};
use glam::Vec3;

pub struct Guidance {
    frames: usize,
    /// T_w of the loss's mean (the model's window length).
    full_window: usize,
    /// Rest bone vectors (1, 1, 3) per joint.
    bones: Vec<Tensor>,
    /// Joints on the way from the root to any joint that carries a sensor, in tree order.
    needed: Vec<usize>,
    /// Per sensor: (joint, weight, offset (1, 1, 3) from the joint in its rest frame).
    sites: Vec<Vec<(usize, f32, Tensor)>>,
    /// FK starts from the root at the origin with identity rotation (T, 3, 3) and (T, 3):
    /// neither term depends on the root's pose.
    root_rotation: Tensor,
    root_position: Tensor,
    /// −1 on the channels the gradient may move, 0 on the root rotation, translation, contacts.
    keep: Tensor,
    measured: Tensor,
    mask: Tensor,
    /// Measured root-relative orientations of the five non-root sensors (T, 5, 3, 3) and their
    /// validity (T, 5, 1, 1).
    orientations: Tensor,
    orientation_mask: Tensor,
    pair_i: Tensor,
    pair_j: Tensor,
    /// σ (frames) of the temporal smoothing of the gradient.
    smoothing: f32,
    /// w_R, the weight of the orientation term.
    orientation_weight: f32,
}

impl Guidance {
    /// Targets from the frames of one window; `None` when nothing in them can guide. The
    /// distances count only with `use_distances` (a model that was trained with UWB); the
    /// orientation weight and the gradient's smoothing come from `settings`.
    /// `full_window`: the model's window length T_w, which the loss is normalised by whatever the
    /// length of this window. The reference's windows are always full; dividing by a short
    /// window's own length would guide each of its frames harder (21× for the 8 frames that end
    /// a 178-frame clip), and the steps would diverge.
    pub fn new(
        skel: &Skeleton,
        sites: &SensorSites,
        frames: &[SensorFrame],
        use_distances: bool,
        settings: &SampleSettings,
        full_window: usize,
        device: &Device,
    ) -> Result<Option<Self>> {
        let orientation_weight = settings.orientation_weight;
        let has_pairs = use_distances && frames.iter().any(|f| f.valid_pairs() > 0);
        let has_orientations = orientation_weight > 0.0
            && frames
                .iter()
                .any(|f| f.imu_valid[ROOT_SENSOR] && f.imu_valid[..ROOT_SENSOR].contains(&true));
        if !has_pairs && !has_orientations {
            return Ok(None);
        }
        let t = frames.len();
        let dist: Vec<f32> = frames.iter().flat_map(|f| f.dist).collect();
        let mask: Vec<f32> = frames
            .iter()
            .flat_map(|f| f.uwb_valid.map(|v| (v && use_distances) as u8 as f32))
            .collect();
        let mut needed_flag = [false; NUM_JOINTS];
        let vector = |v: Vec3| Tensor::new(&v.to_array(), device)?.reshape((1, 1, 3));
        let site_terms: Vec<Vec<(usize, f32, Tensor)>> = sites
            .sites
            .iter()
            .map(|s| {
                s.weights
                    .iter()
                    .map(|&(j, w)| {
                        let mut k = Some(j);
                        while let Some(c) = k {
                            needed_flag[c] = true;
                            k = PARENTS[c];
                        }
                        Ok((j, w, vector(s.rest - sites.rest_joints[j])?))
                    })
                    .collect::<Result<_>>()
            })
            .collect::<Result<_>>()?;
        let mut ori = Vec::with_capacity(t * ROOT_SENSOR * 9);
        let mut ori_mask = Vec::with_capacity(t * ROOT_SENSOR);
        for f in frames {
            let rel = root_relative(f);
            for s in 0..ROOT_SENSOR {
                for r in 0..3 {
                    for c in 0..3 {
                        ori.push(rel.ori[s].col(c)[r]);
                    }
                }
                ori_mask.push((f.imu_valid[s] && f.imu_valid[ROOT_SENSOR]) as u8 as f32);
            }
        }
        let idx = |f: fn(&(usize, usize)) -> usize| {
            Tensor::new(
                PAIRS.iter().map(|p| f(p) as u32).collect::<Vec<_>>(),
                device,
            )
        };
        Ok(Some(Guidance {
            frames: t,
            full_window: full_window.max(1),
            bones: (0..NUM_JOINTS)
                .map(|j| vector(skel.bone(j)))
                .collect::<Result<_>>()?,
            needed: (0..NUM_JOINTS).filter(|&j| needed_flag[j]).collect(),
            sites: site_terms,
            measured: Tensor::from_vec(dist, (t, NUM_PAIRS), device)?,
            mask: Tensor::from_vec(mask, (t, NUM_PAIRS), device)?,
            pair_i: idx(|p| p.0)?,
            pair_j: idx(|p| p.1)?,
            orientations: Tensor::from_vec(ori, (t, ROOT_SENSOR, 3, 3), device)?,
            orientation_mask: Tensor::from_vec(ori_mask, (t, ROOT_SENSOR, 1, 1), device)?,
            root_rotation: Tensor::eye(3, DType::F32, device)?
                .unsqueeze(0)?
                .broadcast_as((t, 3, 3))?
                .contiguous()?,
            root_position: Tensor::zeros((t, 3), DType::F32, device)?,
            keep: Tensor::new(
                (0..MOTION_DIM)
                    .map(|c| {
                        if c < 6 || c >= TRANSLATION {
                            0.0f32
                        } else {
                            -1.0
                        }
                    })
                    .collect::<Vec<_>>(),
                device,
            )?
            .unsqueeze(0)?,
            smoothing: settings.guidance_sigma,
            orientation_weight,
        }))
    }

    /// Root-relative FK of x̂₀ (T, 151): the sensor sites (T, 6, 3) and the global rotations of
    /// the five non-root sensor joints (T, 5, 3, 3).
    fn kinematics(&self, x: &Tensor) -> Result<(Tensor, Tensor)> {
        let t = self.frames;
        let rot = rot6d_to_matrix(
            &x.narrow(1, 0, 6 * NUM_JOINTS)?
                .reshape((t, NUM_JOINTS, 6))?,
        )?;
        let mut g: Vec<Option<Tensor>> = vec![None; NUM_JOINTS];
        let mut p: Vec<Option<Tensor>> = vec![None; NUM_JOINTS];
        g[0] = Some(self.root_rotation.clone());
        p[0] = Some(self.root_position.clone());
        let apply = |m: &Tensor, v: &Tensor| m.broadcast_mul(v)?.sum(D::Minus1);
        for &j in self.needed.iter().skip(1) {
            let par = PARENTS[j].expect("non-root");
            let gp = g[par].clone().expect("parent first");
            p[j] = Some((p[par].as_ref().unwrap() + apply(&gp, &self.bones[j])?)?);
            g[j] = Some(gp.matmul(&rot.i((.., j))?.contiguous()?)?);
        }
        let mut site_pos = Vec::with_capacity(NUM_SENSORS);
        for terms in &self.sites {
            let mut acc: Option<Tensor> = None;
            for (j, w, off) in terms {
                let term = ((p[*j].as_ref().unwrap() + apply(g[*j].as_ref().unwrap(), off)?)?
                    * *w as f64)?;
                acc = Some(match acc {
                    Some(a) => (a + term)?,
                    None => term,
                });
            }
            site_pos.push(acc.expect("every site has a joint"));
        }
        let sites = Tensor::stack(&site_pos, 1)?; // (T, 6, 3)
        let bones: Vec<Tensor> = SENSOR_JOINTS[..ROOT_SENSOR]
            .iter()
            .map(|&j| g[j].clone().expect("sensor joints are needed"))
            .collect();
        Ok((sites, Tensor::stack(&bones, 1)?))
    }

    /// Pairwise distances (T, 15) of sensor sites (T, 6, 3).
    fn pair_distances(&self, sites: &Tensor) -> Result<Tensor> {
        let d = (sites.index_select(&self.pair_i, 1)? - sites.index_select(&self.pair_j, 1)?)?;
        (d.sqr()?.sum(D::Minus1)? + 1e-12)?.sqrt()
    }

    /// The guidance loss `L` (cm²) of x̂₀ (T, [1,] 151).
    pub fn loss(&self, x0: &Tensor) -> Result<Tensor> {
        let x = x0.reshape((self.frames, MOTION_DIM))?;
        let (sites, bones) = self.kinematics(&x)?;
        let err = ((self.pair_distances(&sites)? - &self.measured)? * 100.0)?;
        let l = ((err.sqr()? * &self.mask)?.sum_all()? / (36.0 * self.full_window as f64))?;
        if self.orientation_weight == 0.0 {
            return Ok(l);
        }
        let e = (bones - &self.orientations)?
            .sqr()?
            .broadcast_mul(&self.orientation_mask)?;
        l + (e.sum_all()? * (self.orientation_weight as f64 / self.full_window as f64))?
    }

    /// `g = −∂L/∂x̂₀`, masked, in the shape of `x0`.
    pub fn gradient(&self, x0: &Tensor) -> Result<Tensor> {
        let var = Var::from_tensor(&x0.reshape((self.frames, MOTION_DIM))?.detach())?;
        let grads = self.loss(var.as_tensor())?.backward()?;
        let g = grads
            .get(var.as_tensor())
            .cloned()
            .unwrap_or(var.as_tensor().zeros_like()?);
        let g = g.broadcast_mul(&self.keep)?;
        // per-frame gradients follow per-frame errors; a correction smoothed over time fixes the
        // slowly varying pose error without adding jitter (the masked channels stay zero)
        let g = g.reshape(x0.shape())?;
        if self.smoothing > 0.0 {
            smooth_over_time(&g, self.smoothing)
        } else {
            Ok(g)
        }
    }
}

impl Guide for Guidance {
    fn direction(&self, x0: &Tensor) -> Result<Tensor> {
        self.gradient(x0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::body::Motion;
    use crate::body::rotation::axis_angle_to_quat;
    use crate::poser::features::encode_frame;
    use crate::signals::synthesize;
    use glam::{Quat, Vec3};

    /// Settings with the gradient unsmoothed, so each frame's gradient is its own.
    fn unsmoothed(orientation_weight: f32) -> SampleSettings {
        SampleSettings {
            orientation_weight,
            guidance_sigma: 0.0,
            ..Default::default()
        }
    }

    fn setup(t: usize, full_window: usize, orientation_weight: f32) -> (Guidance, Tensor) {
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
        let frames = synthesize(&m, skel, &sites);
        let dev = Device::Cpu;
        let g = Guidance::new(
            skel,
            &sites,
            &frames,
            true,
            &unsmoothed(orientation_weight),
            full_window,
            &dev,
        )
        .unwrap()
        .unwrap();
        let x: Vec<f32> = (0..t)
            .flat_map(|f| encode_frame(&m.local_rot[f], m.root[f], Vec3::ZERO, [0.0; 4]))
            .collect();
        (g, Tensor::from_vec(x, (t, 1, MOTION_DIM), &dev).unwrap())
    }

    #[test]
    fn a_perfect_x0_needs_no_guidance() -> Result<()> {
        let (g, x0) = setup(4, 4, 10.0);
        assert!(g.loss(&x0)?.to_scalar::<f32>()? < 1e-6);
        assert!(g.gradient(&x0)?.abs()?.max_all()?.to_scalar::<f32>()? < 1e-3);
        Ok(())
    }

    #[test]
    fn gradient_matches_finite_differences() -> Result<()> {
        let (g, x0) = setup(3, 3, 10.0);
        let noisy = (&x0 + Tensor::randn(0f32, 0.05, x0.shape(), &Device::Cpu)?)?;
        let grad = g.gradient(&noisy)?.flatten_all()?.to_vec1::<f32>()?;
        let base = noisy.flatten_all()?.to_vec1::<f32>()?;
        let h = 1e-3f32;
        for idx in [
            6 * 4 + 1,
            6 * 18 + 3,
            MOTION_DIM + 6 * 16 + 2,
            2 * MOTION_DIM + 6 * 1 + 5,
            2,
        ] {
            let eval = |delta: f32| -> Result<f64> {
                let mut v = base.clone();
                v[idx] += delta;
                Ok(g.loss(&Tensor::from_vec(v, noisy.shape(), &Device::Cpu)?)?
                    .to_scalar::<f32>()? as f64)
            };
            let fd = -(eval(h)? - eval(-h)?) / (2.0 * h as f64);
            let want = if idx % MOTION_DIM < 6 { 0.0 } else { fd };
            assert!(
                (grad[idx] as f64 - want).abs() < 2e-2 * want.abs().max(1.0),
                "index {idx}: autograd {} vs fd {fd}",
                grad[idx]
            );
        }
        Ok(())
    }

    #[test]
    fn one_cm_too_long_everywhere_gives_the_notes_gradient_scale() -> Result<()> {
        // L = 15/36 cm² when every pair is 1 cm long in every frame
        let (g, x0) = setup(5, 5, 0.0);
        let shorter = Guidance {
            measured: (&g.measured - 0.01)?,
            ..g
        };
        let l = shorter.loss(&x0)?.to_scalar::<f32>()?;
        assert!((l - 15.0 / 36.0).abs() < 1e-3, "{l}");
        Ok(())
    }

    #[test]
    fn a_short_window_is_guided_per_frame_as_a_full_one() -> Result<()> {
        let (full, x_full) = setup(6, 6, 10.0);
        let (short, _) = setup(3, 6, 10.0);
        let noisy = (&x_full + Tensor::randn(0f32, 0.05, x_full.shape(), &Device::Cpu)?)?;
        let g_full = full.gradient(&noisy)?.narrow(0, 0, 3)?;
        let g_short = short.gradient(&noisy.narrow(0, 0, 3)?)?;
        let diff = (g_full - g_short)?.abs()?.max_all()?.to_scalar::<f32>()?;
        assert!(diff < 1e-5, "{diff}");
        Ok(())
    }

    #[test]
    fn without_distances_the_orientations_still_guide() -> Result<()> {
        let skel = Skeleton::smpl_male();
        let sites = SensorSites::from_offsets(skel);
        let (_, x0) = setup(2, 2, 0.0);
        let mut frames = vec![SensorFrame::empty(0.0); 2];
        for f in frames.iter_mut() {
            f.imu_valid = [true; NUM_SENSORS];
        }
        let dev = Device::Cpu;
        let none = Guidance::new(skel, &sites, &frames, true, &unsmoothed(0.0), 2, &dev)?;
        assert!(
            none.is_none(),
            "no pair and no orientation term: nothing guides"
        );
        let g = Guidance::new(skel, &sites, &frames, false, &unsmoothed(10.0), 2, &dev)?
            .expect("orientations");
        // identity orientations measured, a bent pose predicted: the gradient unbends it
        assert!(g.loss(&x0)?.to_scalar::<f32>()? > 0.1);
        assert!(g.gradient(&x0)?.abs()?.max_all()?.to_scalar::<f32>()? > 1e-3);
        Ok(())
    }
}
