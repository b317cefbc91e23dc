//! Acclaim ASF (skeleton) and AMC (motion) reader, as CMU and HDM05 distribute them.
//!
//! A bone's global rotation is `G_parent · C · M · C⁻¹` with `C` from its `axis` line and `M`
//! from the AMC values, each composed about fixed axes in the listed order (X then Y then Z →
//! Rz·Ry·Rx). The bone ends at `start + length · G · direction`. Files are read as Latin-1.

mod amc;
mod asf;

use super::ImportError;
use super::source::{SourceSkeleton, axis_rotation};
use glam::{Quat, Vec3};
use std::path::{Path, PathBuf};

#[derive(Clone, Debug)]
struct Bone {
    name: String,
    direction: Vec3,
    length: f32,
    /// `C` of the bone.
    axis: Quat,
    dofs: Vec<char>,
    /// Parent bone; `None` = attached to the root.
    parent: Option<usize>,
}

#[derive(Clone, Debug)]
pub struct Asf {
    pub file: PathBuf,
    degrees: bool,
    /// Root channels in AMC order: (is_translation, axis).
    root_order: Vec<(bool, char)>,
    root_axis: Quat,
    root_position: Vec3,
    /// Bones with every parent before its children.
    bones: Vec<Bone>,
}

/// One AMC frame's values: the root channels, then each bone's dofs (empty = rest).
type AmcFrame = (Vec<f32>, Vec<Vec<f32>>);

/// Latin-1 decoding: every byte is one char, so no file is rejected for its comments.
pub fn latin1(bytes: &[u8]) -> String {
    bytes.iter().map(|&b| b as char).collect()
}

/// Rotation about fixed axes applied in `order` (first letter first).
fn euler(values: [f32; 3], order: &str, degrees: bool) -> Option<Quat> {
    let mut q = Quat::IDENTITY;
    for c in order.chars() {
        let i = match c.to_ascii_uppercase() {
            'X' => 0,
            'Y' => 1,
            'Z' => 2,
            _ => return None,
        };
        let a = if degrees {
            values[i].to_radians()
        } else {
            values[i]
        };
        q = axis_rotation(c, a)? * q;
    }
    Some(q)
}

fn parse_err(file: &Path, line: usize, msg: String) -> ImportError {
    ImportError::Parse {
        file: file.to_owned(),
        line,
        msg,
    }
}

/// One finite number of `what` on `line`.
fn number(file: &Path, line: usize, t: &str, what: &str) -> Result<f32, ImportError> {
    let v: f32 = t
        .parse()
        .map_err(|_| parse_err(file, line, format!("{what}: '{t}' is not a number")))?;
    if !v.is_finite() {
        let msg = format!("{what}: '{t}' is not a finite number");
        return Err(parse_err(file, line, msg));
    }
    Ok(v)
}

/// The lines that say something: (line number, trimmed text), blank lines and `#` comments left
/// out.
fn content_lines(text: &str) -> impl Iterator<Item = (usize, &str)> {
    text.lines()
        .enumerate()
        .map(|(i, raw)| (i + 1, raw.trim()))
        .filter(|(_, line)| !line.is_empty() && !line.starts_with('#'))
}

fn floats<const N: usize>(
    file: &Path,
    line: usize,
    toks: &[&str],
    what: &str,
) -> Result<[f32; N], ImportError> {
    if toks.len() < N {
        return Err(parse_err(
            file,
            line,
            format!("{what}: expected {N} numbers, found {}", toks.len()),
        ));
    }
    let mut out = [0.0; N];
    for (o, t) in out.iter_mut().zip(toks) {
        *o = number(
            file,
            line,
            t.trim_matches(|c| c == '(' || c == ')' || c == ','),
            what,
        )?;
    }
    Ok(out)
}

impl Asf {
    /// The source skeleton: "root", then one joint per bone at the bone's start, then one end
    /// joint (`<bone>_end`) per leaf bone.
    fn skeleton(&self) -> (SourceSkeleton, Vec<usize>) {
        let nb = self.bones.len();
        let mut names = vec!["root".to_owned()];
        let mut parents = vec![None];
        for b in &self.bones {
            names.push(b.name.clone());
            parents.push(Some(b.parent.map_or(0, |p| p + 1)));
        }
        let mut leaves = Vec::new();
        for (i, b) in self.bones.iter().enumerate() {
            if !self.bones.iter().any(|c| c.parent == Some(i)) {
                names.push(format!("{}_end", b.name));
                parents.push(Some(i + 1));
                leaves.push(i);
            }
        }
        debug_assert_eq!(names.len(), 1 + nb + leaves.len());
        (SourceSkeleton { names, parents }, leaves)
    }
}

/// Finds the skeleton of an AMC file: an `.asf` in the AMC's folder or the folder above whose
/// name starts the AMC's name (`02.asf` for `02_01.amc`, `HDM_bd.asf` for `HDM_bd_squat….amc`).
pub fn find_asf(amc: &Path) -> Option<PathBuf> {
    let stem = amc.file_name()?.to_string_lossy().to_ascii_lowercase();
    let dir = amc.parent()?;
    let mut best: Option<(usize, PathBuf)> = None;
    for d in [Some(dir), dir.parent()].into_iter().flatten() {
        let Ok(entries) = std::fs::read_dir(if d.as_os_str().is_empty() {
            Path::new(".")
        } else {
            d
        }) else {
            continue;
        };
        for e in entries.flatten() {
            let p = e.path();
            let name = p
                .file_name()
                .map(|n| n.to_string_lossy().to_ascii_lowercase())
                .unwrap_or_default();
            if let Some(subject) = name.strip_suffix(".asf") {
                let fits = stem.starts_with(subject)
                    && stem[subject.len()..]
                        .starts_with(|c: char| c == '_' || c == '.' || c == '-');
                if fits && best.as_ref().is_none_or(|(n, _)| subject.len() > *n) {
                    best = Some((subject.len(), p));
                }
            }
        }
        if best.is_some() {
            break;
        }
    }
    best.map(|(_, p)| p)
}

#[cfg(test)]
mod tests {
    use super::*;

    const ASF: &str = ":version 1.10\n:name test\n:units\n  mass 1.0\n  length 1\n  angle deg\n:root\n   order TX TY TZ RX RY RZ\n   axis XYZ\n   position 0 0 0\n   orientation 0 0 0\n:bonedata\n  begin\n     id 1\n     name femur\n     direction 0 -1 0\n     length 2\n     axis 0 0 0  XYZ\n    dof rx ry rz\n  end\n  begin\n     id 2\n     name tibia\n     direction 0 -1 0\n     length 1\n     axis 0 90 0  XYZ\n    dof rx\n  end\n:hierarchy\n  begin\n    root femur\n    femur tibia\n  end\n";

    #[test]
    fn bone_axes_change_the_meaning_of_dofs() {
        let asf = Asf::parse(Path::new("t.asf"), ASF).unwrap();
        let amc = ":FULLY-SPECIFIED\n:DEGREES\n1\nroot 0 3 0 0 0 0\nfemur 0 0 0\ntibia 0\n2\nroot 0 3 0 0 0 0\nfemur 0 0 0\ntibia 90\n";
        let clip = asf.read_amc(Path::new("t.amc"), amc, 120.0).unwrap();
        assert_eq!(clip.skeleton.names, ["root", "femur", "tibia", "tibia_end"]);
        assert_eq!(clip.num_frames(), 2);
        assert!((clip.position(0, 2) - Vec3::new(0.0, 1.0, 0.0)).length() < 1e-5);
        assert!((clip.position(0, 3) - Vec3::new(0.0, 0.0, 0.0)).length() < 1e-5);
        // tibia's rx turns about its own x axis, world −z after C = Ry(90°), which swings the
        // shin from −y to −x
        let end = clip.position(1, 3);
        assert!((end - Vec3::new(-1.0, 1.0, 0.0)).length() < 1e-5, "{end:?}");
    }

    #[test]
    fn bad_amc_lines_name_file_and_line() {
        let asf = Asf::parse(Path::new("t.asf"), ASF).unwrap();
        let e = asf
            .read_amc(Path::new("x.amc"), "1\nroot 0 0 0 0 0 0\nknee 3\n", 120.0)
            .unwrap_err();
        assert_eq!(
            e.to_string(),
            "x.amc:3: bone 'knee' is not in skeleton t.asf"
        );
        let e = asf
            .read_amc(Path::new("x.amc"), "1\nroot 0 0 0 0 nan 0\n", 120.0)
            .unwrap_err();
        assert!(e.to_string().contains("not a finite number"), "{e}");
    }

    #[test]
    fn an_amc_cut_mid_line_keeps_its_complete_frames() {
        let asf = Asf::parse(Path::new("t.asf"), ASF).unwrap();
        let amc = "1\nroot 0 3 0 0 0 0\nfemur 0 0 0\ntibia 0\n2\nroot 0 3 0 0 0 0\nfemur 0 0";
        let clip = asf.read_amc(Path::new("t.amc"), amc, 120.0).unwrap();
        assert_eq!(clip.num_frames(), 1);
        // inside the file the same line is an error
        let e = asf
            .read_amc(Path::new("x.amc"), &format!("{amc}\ntibia 0\n"), 120.0)
            .unwrap_err();
        assert!(e.to_string().contains("femur: expected 3 values"), "{e}");
    }
}
