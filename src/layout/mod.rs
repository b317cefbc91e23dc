//! The analytic half of the Spatial Layout Module: classical MDS of the UWB distance matrix, the
//! canonical frame, reflection tracking over time and the mirrored candidate, and (`body_fit`) the
//! turn of a layout into the root's frame that the body allows. Pure functions on fixed-size
//! arrays; nothing allocates per frame.

pub mod body_fit;

use crate::body::sensors::{NUM_PAIRS, NUM_SENSORS, PAIRS, ROOT_SENSOR};
use glam::{Quat, Vec3};
use nalgebra::{Matrix6, SymmetricEigen};

/// Six points, in sensor order.
pub type Layout = [Vec3; NUM_SENSORS];

const HEAD: usize = 4;
const LEFT_WRIST: usize = 0;

/// A reflection is declared when the summed per-point motion between consecutive canonical
/// layouts exceeds this (metres); the reference's threshold.
pub const REFLECTION_THRESHOLD: f32 = 0.8;

/// Classical MDS: double-centre the squared distances, `B = −½ H D∘D H`, take the top three
/// eigenpairs of the symmetric B (negative eigenvalues, which noise produces, clamped to 0) and
/// return `U·√Λ` as six points. The reference uses an SVD, which can pick a negative-eigenvalue
/// direction under noise; the eigendecomposition does not.
pub fn mds(d: &[[f32; NUM_SENSORS]; NUM_SENSORS]) -> Layout {
    let d2 = Matrix6::<f64>::from_fn(|i, j| (d[i][j] as f64).powi(2));
    let h = Matrix6::<f64>::identity() - Matrix6::<f64>::from_element(1.0 / NUM_SENSORS as f64);
    let b = -0.5 * h * d2 * h;
    let eig = SymmetricEigen::new(b);
    let mut order = [0usize, 1, 2, 3, 4, 5];
    order.sort_by(|&a, &c| eig.eigenvalues[c].total_cmp(&eig.eigenvalues[a]));
    let mut out = [Vec3::ZERO; NUM_SENSORS];
    for (axis, &k) in order[..3].iter().enumerate() {
        let s = eig.eigenvalues[k].max(0.0).sqrt();
        for (p, pt) in out.iter_mut().enumerate() {
            pt[axis] = (eig.eigenvectors[(p, k)] * s) as f32;
        }
    }
    out
}

/// Pairwise distances of a layout, in pair order.
pub fn layout_distances(x: &Layout) -> [f32; NUM_PAIRS] {
    std::array::from_fn(|k| {
        let (i, j) = PAIRS[k];
        x[i].distance(x[j])
    })
}

/// Canonical frame: pelvis at the origin, head on +y, left wrist in the XY plane with x > 0.
/// What remains ambiguous is the sign of z (a reflection). Degenerate layouts (head at the
/// pelvis, wrist on the vertical axis) skip the rotation they cannot define instead of
/// producing NaN.
pub fn canonicalize(x: &Layout) -> Layout {
    let mut p = x.map(|v| v - x[ROOT_SENSOR]);
    let head = p[HEAD];
    if head.length() > 1e-6 {
        let up = Quat::from_rotation_arc(head.normalize(), Vec3::Y);
        p = p.map(|v| up * v);
    }
    let w = p[LEFT_WRIST];
    if w.x * w.x + w.z * w.z > 1e-12 {
        let turn = Quat::from_rotation_y(w.z.atan2(w.x));
        p = p.map(|v| turn * v);
    }
    p
}

pub fn mirror_z(x: &Layout) -> Layout {
    x.map(|v| Vec3::new(v.x, v.y, -v.z))
}

/// Summed Euclidean motion of the six points between two layouts.
pub fn layout_motion(a: &Layout, b: &Layout) -> f32 {
    a.iter().zip(b).map(|(p, q)| p.distance(*q)).sum()
}

/// The layouts handed on per frame: the reflection-resolved canonical layout and the mirrored
/// candidate (the z-flip of the *unresolved* canonical layout, as the reference code does).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LayoutPair {
    pub resolved: Layout,
    pub mirrored: Layout,
}

/// Tracks reflections over a stream of canonical layouts: a jump larger than
/// [`REFLECTION_THRESHOLD`] toggles the parity, and odd parity negates z.
#[derive(Clone, Debug, Default)]
pub struct ReflectionTracker {
    prev: Option<Layout>,
    parity: bool,
}

impl ReflectionTracker {
    pub fn push(&mut self, canonical: &Layout) -> LayoutPair {
        if let Some(prev) = &self.prev
            && layout_motion(canonical, prev) > REFLECTION_THRESHOLD
        {
            self.parity = !self.parity;
        }
        self.prev = Some(*canonical);
        LayoutPair {
            resolved: if self.parity {
                mirror_z(canonical)
            } else {
                *canonical
            },
            mirrored: mirror_z(canonical),
        }
    }
}

/// Resolves reflections over a whole sequence of canonical layouts.
pub fn resolve_reflections(canonical: &[Layout]) -> Vec<LayoutPair> {
    let mut t = ReflectionTracker::default();
    canonical.iter().map(|c| t.push(c)).collect()
}

/// Where a frame's distances came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum FillSource {
    /// Every pair was measured.
    Measured,
    /// Some pairs were missing and were taken from the last frame that had them.
    PreviousFrame,
    /// Some pairs were missing and were taken from the poser's predicted sensor layout.
    PredictedLayout,
    /// Pairs are missing and nothing could fill them: no layout this frame.
    Unfilled,
}

/// Turns a stream of (possibly incomplete) distance measurements into layouts.
#[derive(Clone, Debug, Default)]
pub struct LayoutTracker {
    last: [Option<f32>; NUM_PAIRS],
    reflections: ReflectionTracker,
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LayoutFrame {
    /// `None` when the distances could not be completed.
    pub layouts: Option<LayoutPair>,
    /// The distances MDS used (measured where valid).
    pub distances: [f32; NUM_PAIRS],
    pub fill: FillSource,
}

impl LayoutTracker {
    /// One frame: missing pairs are filled from `predicted` (distances of the poser's latest
    /// sensor positions) when given, else from the last measurement of that pair.
    pub fn push(
        &mut self,
        dist: &[f32; NUM_PAIRS],
        valid: &[bool; NUM_PAIRS],
        predicted: Option<&[f32; NUM_PAIRS]>,
    ) -> LayoutFrame {
        let mut filled = [0.0; NUM_PAIRS];
        let mut fill = FillSource::Measured;
        for k in 0..NUM_PAIRS {
            if valid[k] {
                filled[k] = dist[k];
                self.last[k] = Some(dist[k]);
            } else if let Some(p) = predicted {
                filled[k] = p[k];
                fill = FillSource::PredictedLayout;
            } else if let Some(l) = self.last[k] {
                filled[k] = l;
                if fill == FillSource::Measured {
                    fill = FillSource::PreviousFrame;
                }
            } else {
                fill = FillSource::Unfilled;
            }
        }
        if fill == FillSource::Unfilled {
            return LayoutFrame {
                layouts: None,
                distances: filled,
                fill,
            };
        }
        let mut m = [[0.0; NUM_SENSORS]; NUM_SENSORS];
        for (k, &(i, j)) in PAIRS.iter().enumerate() {
            m[i][j] = filled[k];
            m[j][i] = filled[k];
        }
        let canonical = canonicalize(&mds(&m));
        LayoutFrame {
            layouts: Some(self.reflections.push(&canonical)),
            distances: filled,
            fill,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn notes_points() -> Layout {
        [
            Vec3::new(0.25, 0.95, 0.20),
            Vec3::new(-0.30, 0.90, 0.15),
            Vec3::new(0.10, 0.45, 0.05),
            Vec3::new(-0.10, 0.45, 0.02),
            Vec3::new(0.0, 1.55, 0.03),
            Vec3::new(0.0, 0.95, 0.0),
        ]
    }

    fn matrix(d: &[f32; NUM_PAIRS]) -> [[f32; NUM_SENSORS]; NUM_SENSORS] {
        let mut m = [[0.0; NUM_SENSORS]; NUM_SENSORS];
        for (k, &(i, j)) in PAIRS.iter().enumerate() {
            m[i][j] = d[k];
            m[j][i] = d[k];
        }
        m
    }

    #[test]
    fn worked_example_of_the_notes() {
        let d = layout_distances(&notes_points());
        let want = [
            0.554527, 0.543139, 0.636318, 0.671863, 0.320156, 0.610328, 0.509313, 0.725879,
            0.339116, 0.202237, 1.104717, 0.512348, 1.104581, 0.510294, 0.600750,
        ];
        for (a, b) in d.iter().zip(want) {
            assert!((a - b).abs() < 2e-6);
        }
        let x = mds(&matrix(&d));
        for (a, b) in layout_distances(&x).iter().zip(d) {
            assert!((a - b).abs() < 1e-5, "recovered distances equal the input");
        }
        let table = [
            [0.320000, 0.009988, 0.0],
            [-0.139300, -0.042447, 0.306258],
            [0.124883, -0.496879, -0.003901],
            [-0.050070, -0.498377, 0.097534],
            [0.0, 0.600750, 0.0],
            [0.0, 0.0, 0.0],
        ];
        let direct = canonicalize(&notes_points());
        let from_mds = canonicalize(&x);
        let sign = if from_mds[1].z * direct[1].z < 0.0 {
            -1.0
        } else {
            1.0
        };
        for p in 0..6 {
            let t = Vec3::from_array(table[p]);
            assert!(
                (direct[p] - t).length() < 2e-5,
                "point {p}: {:?}",
                direct[p]
            );
            let m = Vec3::new(from_mds[p].x, from_mds[p].y, sign * from_mds[p].z);
            assert!((m - t).length() < 2e-5, "mds point {p}: {m:?}");
        }
    }

    #[test]
    fn a_mirrored_point_set_has_the_same_distances() {
        let p = notes_points();
        let mirrored = p.map(|v| Vec3::new(-v.x, v.y, v.z));
        let (a, b) = (layout_distances(&p), layout_distances(&mirrored));
        for (x, y) in a.iter().zip(b) {
            assert!((x - y).abs() < 1e-6);
        }
    }

    #[test]
    fn reflections_of_the_notes_resolve() {
        let n = canonicalize(&notes_points());
        let f = mirror_z(&n);
        let seq = [n, f, f, n];
        let deltas: Vec<f32> = seq
            .windows(2)
            .map(|w| layout_motion(&w[1], &w[0]))
            .collect();
        assert!((deltas[0] - 0.815387).abs() < 1e-4, "{deltas:?}");
        for out in resolve_reflections(&seq) {
            assert!(layout_motion(&out.resolved, &n) < 1e-6);
        }
        assert_eq!(
            resolve_reflections(&seq)[1].mirrored,
            n,
            "mirror of the unresolved layout"
        );
    }

    #[test]
    fn degenerate_layouts_stay_finite() {
        let zero = [Vec3::ZERO; NUM_SENSORS];
        assert!(canonicalize(&zero).iter().all(|v| v.is_finite()));
        let mut p = notes_points();
        p[4] = Vec3::new(0.0, 0.35, 0.0); // head straight above the pelvis (already on +y)
        p[0] = Vec3::new(0.0, 0.3, 0.0); // left wrist on the vertical axis
        assert!(canonicalize(&p).iter().all(|v| v.is_finite()));
        p[4] = Vec3::new(0.0, 1.0 - 0.6, 0.0); // head below the pelvis: a half turn
        assert!(canonicalize(&p).iter().all(|v| v.is_finite()));
    }

    #[test]
    fn missing_pairs_are_filled_and_say_how() {
        let d = layout_distances(&notes_points());
        let mut t = LayoutTracker::default();
        let all = [true; NUM_PAIRS];
        let mut some = all;
        some[3] = false;
        let first = t.push(&d, &some, None);
        assert_eq!(first.fill, FillSource::Unfilled);
        assert!(first.layouts.is_none());
        assert_eq!(t.push(&d, &all, None).fill, FillSource::Measured);
        let mut d2 = d;
        d2[3] = 99.0;
        let prev = t.push(&d2, &some, None);
        assert_eq!(prev.fill, FillSource::PreviousFrame);
        assert_eq!(prev.distances[3], d[3]);
        let pred = [0.5; NUM_PAIRS];
        let p = t.push(&d2, &some, Some(&pred));
        assert_eq!(p.fill, FillSource::PredictedLayout);
        assert_eq!(p.distances[3], 0.5);
    }
}
