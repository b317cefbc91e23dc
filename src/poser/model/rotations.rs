//! Rotation math on tensors (differentiable), for the Rotation Estimator and the guidance FK.

use candle_core::{D, Result, Tensor};

fn normalize(v: &Tensor) -> Result<Tensor> {
    let n = v
        .sqr()?
        .sum_keepdim(D::Minus1)?
        .sqrt()?
        .clamp(1e-8, f32::MAX)?;
    v.broadcast_div(&n)
}

fn dot(a: &Tensor, b: &Tensor) -> Result<Tensor> {
    (a * b)?.sum_keepdim(D::Minus1)
}

fn cross(a: &Tensor, b: &Tensor) -> Result<Tensor> {
    let c = |t: &Tensor, i: usize| t.narrow(D::Minus1, i, 1);
    let (a0, a1, a2) = (c(a, 0)?, c(a, 1)?, c(a, 2)?);
    let (b0, b1, b2) = (c(b, 0)?, c(b, 1)?, c(b, 2)?);
    Tensor::cat(
        &[
            ((&a1 * &b2)? - (&a2 * &b1)?)?,
            ((&a2 * &b0)? - (&a0 * &b2)?)?,
            ((&a0 * &b1)? - (&a1 * &b0)?)?,
        ],
        D::Minus1,
    )
}

/// Gram–Schmidt decoding of 6D rotations (`…, 6` → `…, 3, 3`, columns c0, c1, c0×c1), the tensor
/// twin of `body::rotation::rot6d_to_mat3`.
pub fn rot6d_to_matrix(r: &Tensor) -> Result<Tensor> {
    let a = r.narrow(D::Minus1, 0, 3)?;
    let b = r.narrow(D::Minus1, 3, 3)?;
    let c0 = normalize(&a)?;
    let c1 = normalize(&(&b - c0.broadcast_mul(&dot(&c0, &b)?)?)?)?;
    let c2 = cross(&c0, &c1)?;
    Tensor::stack(&[c0, c1, c2], D::Minus1)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::body::rotation::{mat3_to_6d, rot6d_to_mat3};
    use candle_core::Device;
    use glam::{Mat3, Vec3};

    #[test]
    fn matches_the_scalar_decoder() -> Result<()> {
        let raw = [0.3f32, -1.2, 0.4, 0.9, 0.1, -0.7];
        let want = rot6d_to_mat3(&raw);
        let m = rot6d_to_matrix(&Tensor::new(&raw, &Device::Cpu)?)?.to_vec2::<f32>()?;
        for r in 0..3 {
            for c in 0..3 {
                assert!((m[r][c] - want.col(c)[r]).abs() < 1e-6);
            }
        }
        let rot = Mat3::from_axis_angle(Vec3::new(1.0, 2.0, 3.0).normalize(), 0.7);
        let m = rot6d_to_matrix(&Tensor::new(&mat3_to_6d(rot), &Device::Cpu)?)?.to_vec2::<f32>()?;
        assert!((m[0][1] - rot.col(1)[0]).abs() < 1e-6);
        Ok(())
    }
}
