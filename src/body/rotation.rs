//! Rotation conversions: 6D (first two matrix columns, Zhou et al.), axis-angle, quaternion, matrix.

use glam::{Mat3, Quat, Vec3};

/// 6D encoding of a rotation matrix: column 0 then column 1, `[R00, R10, R20, R01, R11, R21]`.
pub fn mat3_to_6d(m: Mat3) -> [f32; 6] {
    let (a, b) = (m.x_axis, m.y_axis);
    [a.x, a.y, a.z, b.x, b.y, b.z]
}

/// Gram–Schmidt decoding of a 6D vector into a rotation matrix (columns c0, c1, c0×c1).
/// Degenerate input (a zero or parallel pair) decodes to the identity instead of NaN.
pub fn rot6d_to_mat3(r: &[f32]) -> Mat3 {
    let a = Vec3::new(r[0], r[1], r[2]);
    let b = Vec3::new(r[3], r[4], r[5]);
    let c0 = a.normalize_or_zero();
    let c1 = (b - c0.dot(b) * c0).normalize_or_zero();
    if c0 == Vec3::ZERO || c1 == Vec3::ZERO {
        return Mat3::IDENTITY;
    }
    Mat3::from_cols(c0, c1, c0.cross(c1))
}

pub fn quat_to_6d(q: Quat) -> [f32; 6] {
    mat3_to_6d(Mat3::from_quat(q))
}

pub fn rot6d_to_quat(r: &[f32]) -> Quat {
    Quat::from_mat3(&rot6d_to_mat3(r)).normalize()
}

/// Axis-angle (rotation vector, radians) to quaternion.
pub fn axis_angle_to_quat(v: Vec3) -> Quat {
    Quat::from_scaled_axis(v)
}

/// Quaternion to axis-angle with the angle in [0, π].
pub fn quat_to_axis_angle(q: Quat) -> Vec3 {
    let q = if q.w < 0.0 { -q } else { q };
    q.to_scaled_axis()
}

/// Angle of the relative rotation between `a` and `b`, in radians, in [0, π]. Computed as
/// `2·atan2(|v|, |w|)` of the relative quaternion, which stays accurate for tiny angles where
/// `acos` of a dot product near 1 does not.
pub fn angle_between(a: Quat, b: Quat) -> f32 {
    let r = a.inverse() * b;
    2.0 * glam::Vec3::new(r.x, r.y, r.z).length().atan2(r.w.abs())
}

/// Rotation about the world y axis by `angle` radians.
pub fn yaw(angle: f32) -> Quat {
    Quat::from_rotation_y(angle)
}

/// Average of rotations that lie close together (Markley's eigenvector method).
pub fn mean_rotation(quats: impl IntoIterator<Item = Quat>) -> Quat {
    weighted_mean_rotation(quats.into_iter().map(|q| (q, 1.0)))
}

/// [`mean_rotation`] with a weight per rotation (Markley's weighted form).
pub fn weighted_mean_rotation(quats: impl IntoIterator<Item = (Quat, f32)>) -> Quat {
    let mut m = nalgebra::Matrix4::<f64>::zeros();
    for (q, w) in quats {
        let v = nalgebra::Vector4::new(q.x as f64, q.y as f64, q.z as f64, q.w as f64);
        m += v * v.transpose() * w as f64;
    }
    // nothing (or no weight) to average
    if m.iter().all(|v| *v == 0.0) {
        return Quat::IDENTITY;
    }
    let eig = nalgebra::SymmetricEigen::new(m);
    let (imax, _) = eig
        .eigenvalues
        .iter()
        .enumerate()
        .fold(
            (0, f64::MIN),
            |acc, (i, &v)| if v > acc.1 { (i, v) } else { acc },
        );
    let v = eig.eigenvectors.column(imax);
    Quat::from_xyzw(v[0] as f32, v[1] as f32, v[2] as f32, v[3] as f32).normalize()
}

/// Reflection of a rotation through the YZ plane (x → −x), as used when mirroring a body.
pub fn mirror_x(q: Quat) -> Quat {
    Quat::from_xyzw(q.x, -q.y, -q.z, q.w)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn notes_rotation() -> Mat3 {
        // 0.7 rad about (1,2,3)/√14 (reference notes §12.7), as rows
        Mat3::from_cols_array_2d(&[
            [0.781639, 0.550117, -0.293958],
            [-0.482929, 0.832030, 0.272956],
            [0.394740, -0.071392, 0.916015],
        ])
    }

    #[test]
    fn six_d_matches_notes() {
        let axis = Vec3::new(1.0, 2.0, 3.0).normalize();
        let m = Mat3::from_axis_angle(axis, 0.7);
        assert!(m.abs_diff_eq(notes_rotation(), 2e-6));
        let want = [0.781639, 0.550117, -0.293958, -0.482929, 0.832030, 0.272956];
        for (a, b) in mat3_to_6d(m).iter().zip(want) {
            assert!((a - b).abs() < 2e-6, "{a} vs {b}");
        }
        assert!(rot6d_to_mat3(&mat3_to_6d(m)).abs_diff_eq(m, 1e-6));
    }

    #[test]
    fn gram_schmidt_matches_notes() {
        let m = rot6d_to_mat3(&[2.0, 0.0, 0.0, 0.0, 0.0, 3.0]);
        // rows [[1,0,0],[0,0,−1],[0,1,0]]
        let want = Mat3::from_cols_array_2d(&[[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]]);
        assert!(m.abs_diff_eq(want, 1e-7));
        assert_eq!(rot6d_to_mat3(&[0.0; 6]), Mat3::IDENTITY);
    }

    #[test]
    fn conversions_round_trip() {
        for (i, v) in [
            Vec3::new(0.3, -1.2, 0.5),
            Vec3::new(0.0, 0.0, 3.1),
            Vec3::ZERO,
            Vec3::new(-2.0, 0.1, 0.1),
        ]
        .into_iter()
        .enumerate()
        {
            let q = axis_angle_to_quat(v);
            assert!((quat_to_axis_angle(q) - v).length() < 1e-5, "case {i}");
            let back = rot6d_to_quat(&quat_to_6d(q));
            assert!(angle_between(q, back) < 1e-3, "case {i}");
        }
    }

    #[test]
    fn mean_of_symmetric_spread_is_the_centre() {
        let c = axis_angle_to_quat(Vec3::new(0.2, 0.4, -0.1));
        let d = Quat::from_rotation_x(0.1);
        // q and −q are the same rotation: the sign of an input must not matter
        let m = mean_rotation([c * d, -(c * d.inverse()), -c]);
        assert!(angle_between(m, c) < 1e-3);
    }

    #[test]
    fn weights_pull_the_mean_toward_the_heavier_rotations() {
        let (a, b) = (Quat::from_rotation_y(0.0), Quat::from_rotation_y(0.4));
        let m = weighted_mean_rotation([(a, 3.0), (-b, 1.0)]);
        // Markley's mean of two rotations weighed 3 : 1 lies about a quarter of the way (0.099)
        assert!(
            (angle_between(m, a) - 0.1).abs() < 2e-3,
            "{}",
            angle_between(m, a)
        );
        assert_eq!(weighted_mean_rotation([(b, 0.0)]), Quat::IDENTITY);
    }

    #[test]
    fn mirror_matches_reflected_matrix() {
        let q = axis_angle_to_quat(Vec3::new(0.3, -0.7, 0.4));
        let s = Mat3::from_diagonal(Vec3::new(-1.0, 1.0, 1.0));
        let want = s * Mat3::from_quat(q) * s;
        assert!(Mat3::from_quat(mirror_x(q)).abs_diff_eq(want, 1e-6));
    }
}
