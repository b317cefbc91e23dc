//! UWB-diffusion guidance: forward kinematics of the predicted x̂₀ to the six sensor sites, the
//! squared error of their pairwise distances against the measured (valid) ones, and its gradient
//! by an explicit reverse pass through the kinematic chain (6D → matrix, the chain, the sites).
//! As in the reference, distances are in cm and the loss is a mean over the 36·T_w entries of the
//! distance matrices of a full window (each pair once; invalid pairs count zero). Ours adds an
//! IMU-orientation term: the root-relative rotations G_s of the five non-root sensors' joints
//! against the measured root-relative orientations R_s:
//!
//! `L = (1 / 36T_w) Σ_n Σ_{i<j valid} (100 d̂_ij − 100 d_ij)² + (w_R / T_w) Σ_n Σ_{s valid} ‖G_s − R_s‖²_F`
//! `  + (w_H / T_w) Σ_n Σ_{hinges p→c} ‖G_c a_c − G_p h_p‖²`,
//! `g = −∂L/∂x̂₀`,
//!
//! with the root rotation, the translation and the contacts masked out of g (no term depends on
//! them). The sampler then shifts the step's mean by `λ·Σ_t·g`. The network takes the
//! orientations as input but, on motion unlike its training data, poses the sensors' bones
//! differently from what they measured; the term pulls them back.
//!
//! The last sum is a hinge prior: a knee or an elbow only bends, about one axis h_p of the limb
//! above it (`skeleton::HINGES`), so the child keeps that axis at one place a_c of its own frame
//! (`HingeAxes::axis_in_child`); a child that leaves its bend plane or twists about its bone
//! moves it. No sensor measures a thigh's or an upper arm's twist; with the prior, the measured
//! shank or forearm fixes it, bent or straight (the ground truth's limbs are retargeted that
//! way, `motion_io::twist`).
//!
//! Each frame's loss depends on that frame's x̂₀ alone, so the reverse pass runs per frame on
//! stack arrays (no autograd graph, no allocation): microseconds a frame, where the refinement
//! calls it a few hundred times per window. The tests check it against candle autograd of the
//! same loss written with tensor ops, and against finite differences.

use super::sampler::Guide;
use super::smoothing::{Padded, gaussian_weights};
use crate::body::sensors::{
    NUM_PAIRS, NUM_SENSORS, PAIRS, ROOT_SENSOR, SENSOR_JOINTS, SensorSites,
};
use crate::body::skeleton::{HINGES, HingeAxes, NUM_JOINTS, PARENTS, Skeleton};
use crate::poser::model::config::{JointRotations, MOTION_DIM};
use crate::poser::model::features::TRANSLATION;
use crate::poser::model::kernels::Isa;
use crate::settings::SampleSettings;
use crate::signals::SensorFrame;
use crate::signals::noise::UWB_PAIR_SIGMA;
use crate::signals::normalize::root_relative;
use glam::{Mat3, Vec3};

mod lanes;

/// Where a measured distance exceeds the pose's by more than this share of its pair's σ, the
/// excess counts less than squared ([`OUTLIER_SCALE`]). UWB errors lengthen ranges (the `uip`
/// noise is positive-only, NLOS and body shadowing add path, real DWM1001 ranges read 4–10 cm
/// long), so a range longer than the pose is weak evidence and a shorter one strong: a band of
/// a tenth of σ posed better than a whole σ clean and under every noise model (docs/experiments.md,
/// "The noise-aware distance term").
pub const OUTLIER_BAND: f32 = 0.1;

/// Past the band an outlier's pull fades: the loss grows as h (h + 2c u / (c + u)) for an excess
/// u, its slope 2h at the band (Huber's) and a quarter of it at u = c, with c this many of its
/// pair's σ; the loss is bounded. Body shadowing adds 5-30 cm to a pair for as long as the
/// torso is in the way, and a pull that does not fade (Huber's) bent the pose toward it, worse
/// than no guidance under `nlos`; fading past 2σ costs clean and `uip` ranges little
/// (docs/experiments.md, "Body shadowing, and a pull that fades").
pub const OUTLIER_SCALE: f32 = 2.0;

/// Every pair's distance trusted whole.
pub const WHOLE_TRUST: [f32; NUM_PAIRS] = [1.0; NUM_PAIRS];

/// Norms below this are clamped in the 6D decoding (as the tensor decoder does).
const NORM_FLOOR: f32 = 1e-8;

pub struct Guidance {
    /// T_w of the loss's mean (the model's window length).
    full_window: usize,
    /// Rest bone vector (from the parent) per joint.
    bones: [Vec3; NUM_JOINTS],
    /// x̂₀'s rows are root-relative rotations (a joint's frame is its row's), not local ones
    /// (a joint's frame is its parent's times its row's).
    root_relative: bool,
    /// Joints on the way from the root to any joint that carries a sensor, in tree order, root
    /// first.
    needed: Vec<usize>,
    /// Per sensor: (joint, weight, offset from the joint in its rest frame).
    sites: Vec<Vec<(usize, f32, Vec3)>>,
    /// Per frame: measured distances (m) and their weights (1 valid, 0 not).
    measured: Vec<[f32; NUM_PAIRS]>,
    mask: Vec<[f32; NUM_PAIRS]>,
    /// Per pair: how far (m) a measured distance may exceed the pose's before the excess counts
    /// as an outlier (infinite: never), and the excess (m) at which an outlier's pull has fallen
    /// to a quarter ([`OUTLIER_SCALE`]).
    outlier_from: [f32; NUM_PAIRS],
    outlier_scale: [f32; NUM_PAIRS],
    /// Per frame: measured root-relative orientations of the five non-root sensors and whether
    /// each counts.
    orientations: Vec<[Mat3; ROOT_SENSOR]>,
    orientation_mask: Vec<[bool; ROOT_SENSOR]>,
    /// Weights of the temporal smoothing of the gradient (empty: none).
    smoothing: Vec<f32>,
    /// w_R, the weight of the orientation term.
    orientation_weight: f32,
    /// w_H, the weight of the hinge prior, and per hinge: (limb joint, child, hinge axis in the
    /// limb's rest frame, where a joint that only bends keeps it in the child's).
    hinge_weight: f32,
    hinges: [(usize, usize, Vec3, Vec3); HINGES.len()],
    /// The targets of each block of `LANES` frames (a last, partial one too), in the lane layout.
    blocks: Vec<lanes::Block>,
    /// The unsmoothed gradient, reused across calls.
    scratch: std::sync::Mutex<Padded>,
}

/// How much each pair's distance is trusted: with `noise_aware`, in proportion to 1/σ² of the
/// noise model's per-pair table (normalised to a mean weight of 1), and only where the sample is
/// fresh (a held repeat is not new evidence); otherwise 1 for every valid pair. Each times the
/// pair's `trust` (none: no distance counts).
fn distance_weights(
    frames: &[SensorFrame],
    trust: Option<&[f32; NUM_PAIRS]>,
    noise_aware: bool,
) -> Vec<[f32; NUM_PAIRS]> {
    let Some(trust) = trust else {
        return vec![[0.0; NUM_PAIRS]; frames.len()];
    };
    let inv_var = UWB_PAIR_SIGMA.map(|s| 1.0 / (s * s));
    let mean_inv_var = inv_var.iter().sum::<f32>() / NUM_PAIRS as f32;
    frames
        .iter()
        .enumerate()
        .map(|(n, f)| {
            let counted = if noise_aware {
                f.fresh_pairs(n.checked_sub(1).map(|p| &frames[p]))
            } else {
                f.uwb_valid
            };
            std::array::from_fn(|k| match (counted[k], noise_aware) {
                (false, _) => 0.0,
                (true, true) => trust[k] * inv_var[k] / mean_inv_var,
                (true, false) => trust[k],
            })
        })
        .collect()
}

/// Gram–Schmidt decoding of one 6D rotation (columns c0, c1, c0×c1), norms clamped at
/// [`NORM_FLOOR`]; returns the matrix and what the reverse pass needs.
struct Decoded {
    m: Mat3,
    c0: Vec3,
    c1: Vec3,
    b: Vec3,
    na: f32,
    nu: f32,
}

fn decode(r: &[f32]) -> Decoded {
    let a = Vec3::new(r[0], r[1], r[2]);
    let b = Vec3::new(r[3], r[4], r[5]);
    let na = a.length().max(NORM_FLOOR);
    let c0 = a / na;
    let u = b - c0 * c0.dot(b);
    let nu = u.length().max(NORM_FLOOR);
    let c1 = u / nu;
    Decoded {
        m: Mat3::from_cols(c0, c1, c0.cross(c1)),
        c0,
        c1,
        b,
        na,
        nu,
    }
}

/// ∂L/∂(6D) from ∂L/∂M of a decoded rotation (the reverse of [`decode`]).
fn decode_backward(d: &Decoded, dm: Mat3, out: &mut [f32]) {
    // c2 = c0 × c1
    let mut dc0 = dm.x_axis + d.c1.cross(dm.z_axis);
    let dc1 = dm.y_axis + dm.z_axis.cross(d.c0);
    // c1 = u / |u| (the projection vanishes where the norm is clamped)
    let du = if d.nu > NORM_FLOOR {
        (dc1 - d.c1 * d.c1.dot(dc1)) / d.nu
    } else {
        dc1 / d.nu
    };
    // u = b − c0 (c0·b)
    let c0_du = d.c0.dot(du);
    let db = du - d.c0 * c0_du;
    dc0 -= du * d.c0.dot(d.b) + d.b * c0_du;
    // c0 = a / |a|
    let da = if d.na > NORM_FLOOR {
        (dc0 - d.c0 * d.c0.dot(dc0)) / d.na
    } else {
        dc0 / d.na
    };
    out[..3].copy_from_slice(&da.to_array());
    out[3..6].copy_from_slice(&db.to_array());
}

/// `a bᵀ`.
fn outer(a: Vec3, b: Vec3) -> Mat3 {
    Mat3::from_cols(a * b.x, a * b.y, a * b.z)
}

impl Guidance {
    /// Targets from the frames of one window; `None` when nothing in them can guide. The
    /// distances count only with `distances` (a model that was trained with UWB), each pair's
    /// weighed by its trust there ([`WHOLE_TRUST`], or the session's measured
    /// [`super::range_trust`]); the orientation weight and the gradient's smoothing come from
    /// `settings`.
    /// `full_window`: the model's window length T_w, which the loss is normalised by whatever the
    /// length of this window. The reference's windows are always full; dividing by a short
    /// window's own length would guide each of its frames harder (21× for the 8 frames that end
    /// a 178-frame clip), and the steps would diverge.
    pub fn new(
        skel: &Skeleton,
        sites: &SensorSites,
        frames: &[SensorFrame],
        distances: Option<&[f32; NUM_PAIRS]>,
        settings: &SampleSettings,
        full_window: usize,
        rotations: JointRotations,
    ) -> Option<Self> {
        let orientation_weight = settings.orientation_weight;
        let has_pairs = distances.is_some() && frames.iter().any(|f| f.valid_pairs() > 0);
        let has_orientations = orientation_weight > 0.0
            && frames
                .iter()
                .any(|f| f.imu_valid[ROOT_SENSOR] && f.imu_valid[..ROOT_SENSOR].contains(&true));
        if !has_pairs && !has_orientations {
            return None;
        }
        let site_terms: Vec<Vec<(usize, f32, Vec3)>> = sites
            .sites
            .iter()
            .map(|s| {
                s.weights
                    .iter()
                    .map(|&(j, w)| (j, w, s.rest - sites.rest_joints[j]))
                    .collect()
            })
            .collect();
        // the chains from the root to every joint a site or an orientation term reads
        let mut needed_flag = [false; NUM_JOINTS];
        let read = site_terms.iter().flatten().map(|t| t.0);
        for j in read.chain(SENSOR_JOINTS) {
            let mut k = Some(j);
            while let Some(c) = k {
                needed_flag[c] = true;
                k = PARENTS[c];
            }
        }
        let (orientations, orientation_mask) = frames
            .iter()
            .map(|f| {
                let rel = root_relative(f);
                (
                    std::array::from_fn(|s| rel.ori[s]),
                    std::array::from_fn(|s| f.imu_valid[s] && f.imu_valid[ROOT_SENSOR]),
                )
            })
            .unzip();
        // over one frame (the online driver's row) smoothing in time is the identity
        let smoothing = if settings.guidance_sigma > 0.0 && frames.len() > 1 {
            gaussian_weights(settings.guidance_sigma)
        } else {
            Vec::new()
        };
        let radius = smoothing.len() / 2;
        let mut guidance = Guidance {
            full_window: full_window.max(1),
            bones: std::array::from_fn(|j| skel.bone(j)),
            root_relative: rotations == JointRotations::RootRelative,
            needed: (0..NUM_JOINTS).filter(|&j| needed_flag[j]).collect(),
            sites: site_terms,
            measured: frames.iter().map(|f| f.dist).collect(),
            mask: distance_weights(frames, distances, settings.noise_aware),
            outlier_scale: UWB_PAIR_SIGMA.map(|s| s * OUTLIER_SCALE),
            outlier_from: if settings.noise_aware {
                UWB_PAIR_SIGMA.map(|s| s * OUTLIER_BAND)
            } else {
                [f32::INFINITY; NUM_PAIRS]
            },
            orientations,
            orientation_mask,
            smoothing,
            orientation_weight,
            hinge_weight: settings.hinge_weight,
            hinges: HINGES.map(|h| {
                let axes = HingeAxes::new(skel.rest_joints(), h);
                (h.0, h.1, axes.axis, axes.axis_in_child)
            }),
            blocks: Vec::new(),
            scratch: std::sync::Mutex::new(Padded::new(MOTION_DIM, radius)),
        };
        guidance.blocks = lanes::Block::all(&guidance);
        Some(guidance)
    }

    /// Frame `n`'s share of `L` at its x̂₀ row `x` (151); with `grad`, also writes `∂L/∂x` there
    /// (zero on the channels no term depends on).
    fn frame(&self, n: usize, x: &[f32], grad: Option<&mut [f32]>) -> f32 {
        let tw = self.full_window as f32;
        // forward: the chain from the root at the origin with identity rotation
        let mut dec: [Option<Decoded>; NUM_JOINTS] = std::array::from_fn(|_| None);
        let mut g = [Mat3::IDENTITY; NUM_JOINTS];
        let mut p = [Vec3::ZERO; NUM_JOINTS];
        for &j in &self.needed[1..] {
            let par = PARENTS[j].expect("non-root");
            let d = decode(&x[6 * j..6 * j + 6]);
            p[j] = p[par] + g[par] * self.bones[j];
            g[j] = if self.root_relative {
                d.m
            } else {
                g[par] * d.m
            };
            dec[j] = Some(d);
        }
        let site: [Vec3; NUM_SENSORS] = std::array::from_fn(|s| {
            self.sites[s]
                .iter()
                .map(|&(j, w, off)| w * (p[j] + g[j] * off))
                .sum()
        });
        // the loss and its gradient with respect to the sites and the sensor joints' rotations
        let dist_scale = 1e4 / (36.0 * tw);
        let mut loss = 0.0f32;
        let mut d_site = [Vec3::ZERO; NUM_SENSORS];
        for (k, &(i, j)) in PAIRS.iter().enumerate() {
            if self.mask[n][k] == 0.0 {
                continue;
            }
            let delta = site[i] - site[j];
            let d = (delta.length_squared() + 1e-12).sqrt();
            let e = d - self.measured[n][k];
            // UWB errors lengthen ranges (body shadowing, NLOS, the positive-only UIP noise):
            // a measurement far longer than the pose is more likely wrong than the pose
            let (h, c) = (self.outlier_from[k], self.outlier_scale[k]);
            let (l, de) = if e >= -h {
                (e * e, 2.0 * e)
            } else {
                // past the band by u: h (h + 2c u / (c + u)), slope 2h (c / (c + u))²
                let u = -e - h;
                let r = c / (c + u);
                (h * (h + 2.0 * u * r), -2.0 * h * (r * r))
            };
            loss += dist_scale * self.mask[n][k] * l;
            let gd = dist_scale * self.mask[n][k] * de / d;
            d_site[i] += gd * delta;
            d_site[j] -= gd * delta;
        }
        let mut dg = [Mat3::ZERO; NUM_JOINTS];
        let wo = self.orientation_weight / tw;
        if wo != 0.0 {
            for s in 0..ROOT_SENSOR {
                if self.orientation_mask[n][s] {
                    let diff = g[SENSOR_JOINTS[s]] - self.orientations[n][s];
                    loss += wo
                        * (diff.x_axis.length_squared()
                            + diff.y_axis.length_squared()
                            + diff.z_axis.length_squared());
                    dg[SENSOR_JOINTS[s]] += diff * (2.0 * wo);
                }
            }
        }
        let wh = self.hinge_weight / tw;
        if wh != 0.0 {
            for &(j, c, axis, axis_in_child) in &self.hinges {
                let e = g[c] * axis_in_child - g[j] * axis;
                loss += wh * e.length_squared();
                let k = 2.0 * wh;
                dg[j] += outer(e * -k, axis);
                dg[c] += outer(e * k, axis_in_child);
            }
        }
        let Some(grad) = grad else { return loss };
        // reverse: sites → joints → up the chain → each joint's 6D
        let mut dp = [Vec3::ZERO; NUM_JOINTS];
        for (s, terms) in self.sites.iter().enumerate() {
            for &(j, w, off) in terms {
                dp[j] += w * d_site[s];
                dg[j] += outer(w * d_site[s], off);
            }
        }
        grad.fill(0.0);
        for &j in self.needed[1..].iter().rev() {
            let par = PARENTS[j].expect("non-root");
            let d = dec[j].as_ref().expect("decoded on the way down");
            // p_j = p_par + G_par b_j,  G_j = G_par R_j (local rows) or R_j (root-relative)
            let dpj = dp[j];
            dp[par] += dpj;
            dg[par] += outer(dpj, self.bones[j]);
            let dm = if self.root_relative {
                dg[j]
            } else {
                dg[par] += dg[j] * d.m.transpose();
                g[par].transpose() * dg[j]
            };
            decode_backward(d, dm, &mut grad[6 * j..6 * j + 6]);
        }
        loss
    }

    /// The guidance loss `L` (cm²) of x̂₀, frame-major rows of 151.
    pub fn loss(&self, x0: &[f32]) -> f64 {
        x0.chunks_exact(MOTION_DIM)
            .enumerate()
            .map(|(n, x)| self.frame(n, x, None) as f64)
            .sum()
    }

    /// `g = −∂L/∂x̂₀`, masked (the root rotation, translation and contacts stay zero) and
    /// smoothed over time, into `out` (the layout of `x0`).
    pub fn gradient(&self, x0: &[f32], out: &mut [f32]) {
        assert_eq!(
            x0.len(),
            self.measured.len() * MOTION_DIM,
            "one x̂₀ row per frame"
        );
        // on the calling thread: a second thread's hand-offs cost more than a window's frames
        // take on one (docs/experiments.md, "The guidance in SIMD lanes")
        let frame_gradients = |raw: &mut [f32]| {
            self.frames(Isa::best(), x0, raw, None);
            raw.iter_mut().for_each(|v| *v = -*v);
        };
        if self.smoothing.is_empty() {
            frame_gradients(out);
            return;
        }
        let mut raw = self.scratch.lock().expect("guidance scratch");
        frame_gradients(raw.frames_mut(self.measured.len()));
        // per-frame gradients follow per-frame errors; a correction smoothed over time fixes the
        // slowly varying pose error without adding jitter (the masked channels stay zero)
        for row in out.chunks_exact_mut(MOTION_DIM) {
            row[..6].fill(0.0);
            row[TRANSLATION..].fill(0.0);
        }
        raw.smooth_into(&self.smoothing, out, 6..TRANSLATION);
    }
}

impl Guide for Guidance {
    fn direction(&self, x0: &[f32], out: &mut [f32]) {
        self.gradient(x0, out)
    }
}

#[cfg(test)]
mod tests;
