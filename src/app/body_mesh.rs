//! The body drawn as a mesh: a user's SMPL model file, skinned to the poses shown.

use crate::body::motion::Motion;
use crate::body::smpl_model::{ShapedBody, SmplModel};
use glam::Vec3;
use std::path::{Path, PathBuf};

/// A user-supplied SMPL model file with the body the recordings use (mean shape, β = 0).
pub struct BodyMesh {
    pub path: PathBuf,
    model: SmplModel,
    body: ShapedBody,
}

impl BodyMesh {
    /// Loads a model `.npz`; it must carry the faces (`f`) to be drawn.
    pub fn load(path: &Path) -> Result<Self, super::AppError> {
        let model = SmplModel::load(path)?;
        if model.faces.is_empty() {
            return Err(super::AppError::NoFaces(path.to_owned()));
        }
        let body = model.body(&[0.0; crate::body::smpl_model::NUM_BETAS]);
        Ok(BodyMesh {
            path: path.to_owned(),
            model,
            body,
        })
    }

    pub fn faces(&self) -> &[[u32; 3]] {
        &self.model.faces
    }

    /// The skinned vertices of `motion` at frame `f`, and the root joint they hang from.
    pub fn vertices(&self, motion: &Motion, f: usize) -> (Vec<Vec3>, Vec3) {
        let pose = motion.pose(&self.body.skeleton, f);
        (self.model.skin(&self.body, &pose), pose.joints[0])
    }
}
