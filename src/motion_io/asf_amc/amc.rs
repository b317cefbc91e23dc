//! The AMC motion file: per frame the root's channels and each bone's dof values, evaluated
//! through the ASF skeleton into joint positions and rotations.

use super::{AmcFrame, Asf, content_lines, number, parse_err};
use crate::motion_io::ImportError;
use crate::motion_io::source::{SourceClip, SourceSkeleton, axis_rotation};
use glam::{Quat, Vec3};
use std::collections::HashMap;
use std::path::Path;

impl Asf {
    /// Reads an AMC motion for this skeleton and evaluates it.
    pub fn read_amc(&self, file: &Path, text: &str, fps: f32) -> Result<SourceClip, ImportError> {
        let (frames, degrees) = self.amc_values(file, text)?;
        let (skeleton, positions, rotations) = self.evaluate(&frames, degrees);
        Ok(SourceClip {
            skeleton,
            fps,
            positions,
            rotations,
            format: "ASF/AMC",
        })
    }

    /// An AMC's values per frame (root channels, then each bone's dofs; empty = rest), and
    /// whether its angles are in degrees.
    fn amc_values(&self, file: &Path, text: &str) -> Result<(Vec<AmcFrame>, bool), ImportError> {
        let index: HashMap<&str, usize> = self
            .bones
            .iter()
            .enumerate()
            .map(|(i, b)| (b.name.as_str(), i))
            .collect();
        let mut degrees = self.degrees;
        let mut frames: Vec<AmcFrame> = Vec::new();
        let mut expect_frame = 1usize;
        let max_frames = crate::motion_io::MAX_JOINT_FRAMES / (self.bones.len() + 1);
        let mut lines = content_lines(text).peekable();
        while let Some((ln, line)) = lines.next() {
            if let Some(rest) = line.strip_prefix(':') {
                if rest.eq_ignore_ascii_case("RADIANS") {
                    degrees = false;
                } else if rest.eq_ignore_ascii_case("DEGREES") {
                    degrees = true;
                }
                continue;
            }
            let toks: Vec<&str> = line.split_whitespace().collect();
            if toks.len() == 1 && toks[0].bytes().all(|c| c.is_ascii_digit()) {
                let n: usize = toks[0].parse().unwrap_or(0);
                if n != expect_frame {
                    return Err(parse_err(
                        file,
                        ln,
                        format!("frame {n} follows frame {}", expect_frame - 1),
                    ));
                }
                expect_frame += 1;
                if frames.len() == max_frames {
                    return Err(parse_err(
                        file,
                        ln,
                        format!(
                            "more than {max_frames} frames of {} bones (at most {} joint-frames, the limit on a motion's size)",
                            self.bones.len() + 1,
                            crate::motion_io::MAX_JOINT_FRAMES
                        ),
                    ));
                }
                frames.push((Vec::new(), vec![Vec::new(); self.bones.len()]));
                continue;
            }
            let Some(frame) = frames.last_mut() else {
                return Err(parse_err(
                    file,
                    ln,
                    format!("'{}' before the first frame number", toks[0]),
                ));
            };
            let vals = &toks[1..];
            let dofs = match toks[0] {
                "root" => Some(self.root_order.len()),
                bone => index.get(bone).map(|&b| self.bones[b].dofs.len()),
            };
            // a file cut mid-line ends in a broken last line: that frame is dropped, not the file
            if lines.peek().is_none() && dofs.is_some_and(|n| vals.len() < n) {
                frames.pop();
                break;
            }
            if toks[0] == "root" {
                let v = parse_values(file, ln, vals, self.root_order.len(), "root")?;
                frame.0 = v;
            } else {
                let b = *index.get(toks[0]).ok_or_else(|| {
                    parse_err(
                        file,
                        ln,
                        format!(
                            "bone '{}' is not in skeleton {}",
                            toks[0],
                            self.file.display()
                        ),
                    )
                })?;
                frame.1[b] = parse_values(file, ln, vals, self.bones[b].dofs.len(), toks[0])?;
            }
        }
        if frames.is_empty() {
            return Err(ImportError::Invalid {
                file: file.to_owned(),
                msg: "no frames (not an AMC motion?)".into(),
            });
        }
        if frames.last().is_some_and(|f| f.0.is_empty()) {
            // a file cut inside its last frame: drop that frame, keep the rest
            frames.pop();
        }
        if let Some(k) = frames.iter().position(|f| f.0.is_empty()) {
            return Err(ImportError::Invalid {
                file: file.to_owned(),
                msg: format!("frame {} has no root line", k + 1),
            });
        }
        Ok((frames, degrees))
    }

    /// The source skeleton's joint positions and rotations, frame after frame.
    fn evaluate(
        &self,
        frames: &[AmcFrame],
        degrees: bool,
    ) -> (SourceSkeleton, Vec<Vec3>, Vec<Quat>) {
        let (skeleton, leaves) = self.skeleton();
        let nj = skeleton.len();
        let mut positions = Vec::with_capacity(nj * frames.len());
        let mut rotations = Vec::with_capacity(nj * frames.len());
        let mut bone_rot = vec![Quat::IDENTITY; self.bones.len()];
        let mut bone_end = vec![Vec3::ZERO; self.bones.len()];
        for (root_vals, bone_vals) in frames {
            let mut t = self.root_position;
            let mut m = Quat::IDENTITY;
            for (&(is_t, axis), &v) in self.root_order.iter().zip(root_vals) {
                if is_t {
                    t[(axis as u8 - b'X') as usize] += v;
                } else {
                    let a = if degrees { v.to_radians() } else { v };
                    m = axis_rotation(axis, a).expect("validated axis") * m;
                }
            }
            let root_rot = (self.root_axis * m * self.root_axis.inverse()).normalize();
            positions.push(t);
            rotations.push(root_rot);
            for (i, b) in self.bones.iter().enumerate() {
                let mut m = Quat::IDENTITY;
                for (&axis, &v) in b.dofs.iter().zip(&bone_vals[i]) {
                    let a = if degrees { v.to_radians() } else { v };
                    m = axis_rotation(axis, a).expect("validated axis") * m;
                }
                let (start, parent_rot) = match b.parent {
                    None => (t, root_rot),
                    Some(p) => (bone_end[p], bone_rot[p]),
                };
                bone_rot[i] = (parent_rot * b.axis * m * b.axis.inverse()).normalize();
                bone_end[i] = start + b.length * (bone_rot[i] * b.direction);
                positions.push(start);
                rotations.push(bone_rot[i]);
            }
            for &l in &leaves {
                positions.push(bone_end[l]);
                rotations.push(bone_rot[l]);
            }
        }
        (skeleton, positions, rotations)
    }
}

fn parse_values(
    file: &Path,
    line: usize,
    toks: &[&str],
    n: usize,
    what: &str,
) -> Result<Vec<f32>, ImportError> {
    if toks.len() != n {
        return Err(parse_err(
            file,
            line,
            format!(
                "{what}: expected {n} values for its dofs, found {}",
                toks.len()
            ),
        ));
    }
    toks.iter().map(|t| number(file, line, t, what)).collect()
}
