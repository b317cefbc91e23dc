//! What the 3D viewport shows for one frame: ground grid and axes, ground-truth and predicted
//! skeletons (predicted joints coloured by their error), the six sensors with their orientation
//! axes and acceleration arrows, the UWB pairs coloured by |d̂ − d|, and with an SMPL model
//! file the skinned bodies (the predicted one coloured per vertex by its error).

use super::render::{Geometry, Vertex};
use crate::body::fk::Pose;
use crate::body::sensors::{NUM_SENSORS, PAIRS};
use crate::body::skeleton::{NUM_JOINTS, PARENTS};
use crate::signals::SensorFrame;
use glam::{Quat, Vec3};

pub const GT_COLOR: [f32; 4] = [0.30, 0.78, 0.42, 1.0];
pub const PRED_COLOR: [f32; 4] = [0.98, 0.58, 0.16, 1.0];
/// Run B (the previous run) when both runs are shown.
pub const RUN_B_COLOR: [f32; 4] = [0.35, 0.60, 1.0, 1.0];
pub const SENSOR_COLOR: [f32; 4] = [0.35, 0.6, 1.0, 1.0];
/// Joint errors at or above this are drawn fully red (the legend's scale).
pub const ERROR_SCALE_CM: f32 = 20.0;

/// Green → yellow → red for 0 → 1.
pub fn heat(t: f32) -> [f32; 4] {
    let t = t.clamp(0.0, 1.0);
    if t < 0.5 {
        [2.0 * t, 0.85, 0.2, 1.0]
    } else {
        [1.0, 0.85 * (2.0 - 2.0 * t), 0.2, 1.0]
    }
}

/// The colour of a position error of `metres` on the legend's scale.
pub fn error_color(metres: f32) -> [f32; 4] {
    heat(metres * 100.0 / ERROR_SCALE_CM)
}

fn shade(c: [f32; 4], n: Vec3) -> [f32; 4] {
    let light = Vec3::new(0.4, 0.8, 0.45).normalize();
    let k = 0.55 + 0.45 * n.dot(light).max(0.0);
    [c[0] * k, c[1] * k, c[2] * k, c[3]]
}

impl Geometry {
    pub fn line(&mut self, a: Vec3, b: Vec3, color: [f32; 4]) {
        self.lines.push(Vertex {
            pos: a.to_array(),
            color,
        });
        self.lines.push(Vertex {
            pos: b.to_array(),
            color,
        });
    }

    fn tri(&mut self, a: Vec3, b: Vec3, c: Vec3, color: [f32; 4]) {
        let n = (b - a).cross(c - a).normalize_or_zero();
        let color = shade(color, n);
        for p in [a, b, c] {
            self.triangles.push(Vertex {
                pos: p.to_array(),
                color,
            });
        }
    }

    /// A hexagonal prism from a to b.
    pub fn bone(&mut self, a: Vec3, b: Vec3, radius: f32, color: [f32; 4]) {
        let axis = b - a;
        if axis.length() < 1e-5 {
            return;
        }
        let (u, v) = axis.normalize().any_orthonormal_pair();
        let ring: Vec<Vec3> = (0..6)
            .map(|k| {
                let t = k as f32 * std::f32::consts::TAU / 6.0;
                (u * t.cos() + v * t.sin()) * radius
            })
            .collect();
        for k in 0..6 {
            let (r0, r1) = (ring[k], ring[(k + 1) % 6]);
            self.tri(a + r0, a + r1, b + r1, color);
            self.tri(a + r0, b + r1, b + r0, color);
        }
    }

    /// An octahedron at p.
    pub fn joint(&mut self, p: Vec3, r: f32, color: [f32; 4]) {
        let ax = [Vec3::X * r, Vec3::Y * r, Vec3::Z * r];
        for sx in [-1.0f32, 1.0] {
            for sy in [-1.0f32, 1.0] {
                for sz in [-1.0f32, 1.0] {
                    let (a, b, c) = (p + ax[0] * sx, p + ax[1] * sy, p + ax[2] * sz);
                    // keep the winding outward
                    if sx * sy * sz > 0.0 {
                        self.tri(a, b, c, color)
                    } else {
                        self.tri(a, c, b, color)
                    }
                }
            }
        }
    }

    /// A triangle mesh, smooth-shaded from its vertex normals, one colour per vertex.
    pub fn mesh(
        &mut self,
        vertices: &[Vec3],
        faces: &[[u32; 3]],
        colors: impl Fn(usize) -> [f32; 4],
        offset: Vec3,
    ) {
        let mut normals = vec![Vec3::ZERO; vertices.len()];
        for f in faces {
            let [a, b, c] = f.map(|i| vertices[i as usize]);
            // area-weighted: the unnormalised cross product
            let n = (b - a).cross(c - a);
            for &i in f {
                normals[i as usize] += n;
            }
        }
        self.triangles.reserve(faces.len() * 3);
        for f in faces {
            for &i in f {
                let i = i as usize;
                self.triangles.push(Vertex {
                    pos: (vertices[i] + offset).to_array(),
                    color: shade(colors(i), normals[i].normalize_or_zero()),
                });
            }
        }
    }

    pub fn grid(&mut self, centre: Vec3, half: i32, step: f32) {
        let c = Vec3::new(
            (centre.x / step).round() * step,
            0.0,
            (centre.z / step).round() * step,
        );
        let ext = half as f32 * step;
        let col = [0.32, 0.34, 0.38, 1.0];
        for k in -half..=half {
            let o = k as f32 * step;
            self.line(c + Vec3::new(o, 0.0, -ext), c + Vec3::new(o, 0.0, ext), col);
            self.line(c + Vec3::new(-ext, 0.0, o), c + Vec3::new(ext, 0.0, o), col);
        }
        self.line(Vec3::ZERO, Vec3::X * 0.5, [0.9, 0.2, 0.2, 1.0]);
        self.line(Vec3::ZERO, Vec3::Y * 0.5, [0.2, 0.9, 0.2, 1.0]);
        self.line(Vec3::ZERO, Vec3::Z * 0.5, [0.25, 0.4, 1.0, 1.0]);
    }

    /// A skeleton; `joint_colors` overrides the joints' colour (e.g. by error).
    pub fn skeleton(
        &mut self,
        pose: &Pose,
        offset: Vec3,
        color: [f32; 4],
        joint_colors: Option<&[[f32; 4]; NUM_JOINTS]>,
    ) {
        for j in 1..NUM_JOINTS {
            let p = PARENTS[j].unwrap();
            self.bone(
                pose.joints[p] + offset,
                pose.joints[j] + offset,
                0.018,
                color,
            );
        }
        for j in 0..NUM_JOINTS {
            self.joint(
                pose.joints[j] + offset,
                0.032,
                joint_colors.map_or(color, |c| c[j]),
            );
        }
    }

    /// Sensors as small markers with their measured orientation axes and acceleration.
    pub fn sensors(
        &mut self,
        sites: &[Vec3; NUM_SENSORS],
        frame: &SensorFrame,
        offset: Vec3,
        show_accel: bool,
    ) {
        for s in 0..NUM_SENSORS {
            let p = sites[s] + offset;
            self.joint(
                p,
                0.025,
                if frame.imu_valid[s] {
                    SENSOR_COLOR
                } else {
                    [0.5, 0.5, 0.5, 1.0]
                },
            );
            if !frame.imu_valid[s] {
                continue;
            }
            let q: Quat = frame.ori[s];
            self.line(p, p + q * Vec3::X * 0.1, [0.95, 0.25, 0.25, 1.0]);
            self.line(p, p + q * Vec3::Y * 0.1, [0.25, 0.95, 0.25, 1.0]);
            self.line(p, p + q * Vec3::Z * 0.1, [0.3, 0.45, 1.0, 1.0]);
            if show_accel {
                // 1 m/s² draws as 2 cm
                self.line(p, p + frame.acc[s] * 0.02, [1.0, 0.95, 0.3, 1.0]);
            }
        }
    }

    /// UWB pairs between sensor sites: green at 0, red at `threshold_m` and above.
    pub fn uwb_pairs(
        &mut self,
        sites: &[Vec3; NUM_SENSORS],
        violation_m: &[Option<f32>; crate::body::sensors::NUM_PAIRS],
        threshold_m: f32,
        offset: Vec3,
    ) {
        for (k, &(i, j)) in PAIRS.iter().enumerate() {
            let Some(v) = violation_m[k] else { continue };
            self.line(
                sites[i] + offset,
                sites[j] + offset,
                heat(v / threshold_m.max(1e-4)),
            );
        }
    }
}
