//! The ASF skeleton file: units, the root's channel order and axis, each bone's direction,
//! length, axis and dofs, and the hierarchy that orders them parents first.

use super::{Asf, Bone, content_lines, euler, floats, parse_err};
use crate::motion_io::ImportError;
use glam::{Quat, Vec3};
use std::collections::HashMap;
use std::path::Path;

/// What an ASF's lines have said so far.
struct Draft<'a> {
    file: &'a Path,
    degrees: bool,
    root_order: Vec<(bool, char)>,
    root_axis_order: String,
    root_orientation: [f32; 3],
    root_position: Vec3,
    bones: Vec<Bone>,
    /// The bone between `begin` and `end`.
    current: Option<Bone>,
    /// (line, names) of each `:hierarchy` line: a parent, then its children.
    hierarchy: Vec<(usize, Vec<String>)>,
}

impl Draft<'_> {
    /// A line of the `:root` section.
    fn root_line(&mut self, ln: usize, toks: &[&str]) -> Result<(), ImportError> {
        let file = self.file;
        match toks[0] {
            "order" => {
                for t in &toks[1..] {
                    let u = t.to_ascii_uppercase();
                    let mut c = u.chars();
                    let channel = match (c.next(), c.next()) {
                        (Some('T'), Some(a @ ('X' | 'Y' | 'Z'))) => (true, a),
                        (Some('R'), Some(a @ ('X' | 'Y' | 'Z'))) => (false, a),
                        _ => {
                            let msg = format!("root order: unknown channel '{t}'");
                            return Err(parse_err(file, ln, msg));
                        }
                    };
                    self.root_order.push(channel);
                }
            }
            "axis" => self.root_axis_order = toks.get(1).copied().unwrap_or("XYZ").to_owned(),
            "position" => {
                let p = floats::<3>(file, ln, &toks[1..], "root position")?;
                self.root_position = Vec3::from_array(p);
            }
            "orientation" => {
                self.root_orientation = floats::<3>(file, ln, &toks[1..], "root orientation")?
            }
            _ => {}
        }
        Ok(())
    }

    /// A line of the `:bonedata` section.
    fn bone_line(&mut self, ln: usize, toks: &[&str]) -> Result<(), ImportError> {
        let file = self.file;
        match toks[0] {
            "begin" => {
                self.current = Some(Bone {
                    name: String::new(),
                    direction: Vec3::ZERO,
                    length: 0.0,
                    axis: Quat::IDENTITY,
                    dofs: Vec::new(),
                    parent: None,
                })
            }
            "end" => {
                let b = self
                    .current
                    .take()
                    .ok_or_else(|| parse_err(file, ln, "'end' without 'begin'".into()))?;
                if b.name.is_empty() {
                    return Err(parse_err(file, ln, "bone without a name".into()));
                }
                self.bones.push(b);
            }
            key => {
                let degrees = self.degrees;
                let Some(b) = self.current.as_mut() else {
                    return Ok(());
                };
                match key {
                    "name" => b.name = toks.get(1).copied().unwrap_or("").to_owned(),
                    "direction" => {
                        let d = floats::<3>(file, ln, &toks[1..], "direction")?;
                        b.direction = Vec3::from_array(d).normalize_or_zero()
                    }
                    "length" => b.length = floats::<1>(file, ln, &toks[1..], "length")?[0],
                    "axis" => {
                        let v = floats::<3>(file, ln, &toks[1..], "axis")?;
                        let order = toks.get(4).copied().unwrap_or("XYZ");
                        b.axis = euler(v, order, degrees).ok_or_else(|| {
                            let msg = format!("axis order '{order}' is not a permutation of XYZ");
                            parse_err(file, ln, msg)
                        })?;
                    }
                    "dof" => {
                        for d in &toks[1..] {
                            b.dofs.push(match d.to_ascii_lowercase().as_str() {
                                "rx" => 'X',
                                "ry" => 'Y',
                                "rz" => 'Z',
                                // translation and length dofs: CMU and HDM05 never use them
                                other => {
                                    let msg = format!("unsupported dof '{other}'");
                                    return Err(parse_err(file, ln, msg));
                                }
                            });
                        }
                    }
                    _ => {}
                }
            }
        }
        Ok(())
    }

    /// The bones wired up by `:hierarchy`, every parent before its children.
    fn bones_parents_first(&self) -> Result<Vec<Bone>, ImportError> {
        let (file, bones) = (self.file, &self.bones);
        let invalid = |msg: String| ImportError::Invalid {
            file: file.to_owned(),
            msg,
        };
        let index: HashMap<&str, usize> = bones
            .iter()
            .enumerate()
            .map(|(i, b)| (b.name.as_str(), i))
            .collect();
        let bone = |ln: usize, name: &str| {
            index.get(name).copied().ok_or_else(|| {
                parse_err(file, ln, format!("hierarchy names unknown bone '{name}'"))
            })
        };
        // per bone: None = not in the hierarchy, Some(None) = child of the root
        let mut parent_of: Vec<Option<Option<usize>>> = vec![None; bones.len()];
        for (ln, names) in &self.hierarchy {
            let parent = match names[0].as_str() {
                "root" => None,
                name => Some(bone(*ln, name)?),
            };
            for child in &names[1..] {
                parent_of[bone(*ln, child)?] = Some(parent);
            }
        }
        let mut order: Vec<usize> = Vec::new();
        let mut placed = vec![false; bones.len()];
        while order.len() < bones.len() {
            let before = order.len();
            for b in 0..bones.len() {
                let ready = match parent_of[b] {
                    None => {
                        let msg = format!("bone '{}' is missing from :hierarchy", bones[b].name);
                        return Err(invalid(msg));
                    }
                    Some(None) => true,
                    Some(Some(p)) => placed[p],
                };
                if ready && !placed[b] {
                    placed[b] = true;
                    order.push(b);
                }
            }
            if order.len() == before {
                return Err(invalid(":hierarchy has a cycle".into()));
            }
        }
        let new_index: HashMap<usize, usize> = order
            .iter()
            .enumerate()
            .map(|(new, &old)| (old, new))
            .collect();
        Ok(order
            .iter()
            .map(|&old| Bone {
                parent: parent_of[old].flatten().map(|p| new_index[&p]),
                ..bones[old].clone()
            })
            .collect())
    }
}

impl Asf {
    pub fn parse(file: &Path, text: &str) -> Result<Asf, ImportError> {
        let mut d = Draft {
            file,
            degrees: true,
            root_order: Vec::new(),
            root_axis_order: "XYZ".to_owned(),
            root_orientation: [0.0; 3],
            root_position: Vec3::ZERO,
            bones: Vec::new(),
            current: None,
            hierarchy: Vec::new(),
        };
        let mut section = String::new();
        for (ln, line) in content_lines(text) {
            if let Some(rest) = line.strip_prefix(':') {
                // `:units` may carry values on following lines only
                section = rest
                    .split_whitespace()
                    .next()
                    .unwrap_or("")
                    .to_ascii_lowercase();
                continue;
            }
            let toks: Vec<&str> = line.split_whitespace().collect();
            match section.as_str() {
                "units" if toks[0] == "angle" => {
                    d.degrees = !toks.get(1).is_some_and(|u| u.starts_with("rad"));
                }
                "root" => d.root_line(ln, &toks)?,
                "bonedata" => d.bone_line(ln, &toks)?,
                "hierarchy" if toks[0] != "begin" && toks[0] != "end" => {
                    d.hierarchy
                        .push((ln, toks.iter().map(|s| s.to_string()).collect()));
                }
                _ => {}
            }
        }
        let invalid = |msg: String| ImportError::Invalid {
            file: file.to_owned(),
            msg,
        };
        if d.bones.is_empty() {
            return Err(invalid(
                "no bones in :bonedata (not an ASF skeleton?)".into(),
            ));
        }
        if d.bones.len() > crate::motion_io::MAX_JOINTS {
            return Err(invalid(format!(
                "{} bones (at most {}, the limit on joints)",
                d.bones.len(),
                crate::motion_io::MAX_JOINTS
            )));
        }
        let root_axis =
            euler(d.root_orientation, &d.root_axis_order, d.degrees).ok_or_else(|| {
                invalid(format!(
                    "root axis order '{}' is not a permutation of XYZ",
                    d.root_axis_order
                ))
            })?;
        let bones = d.bones_parents_first()?;
        if d.root_order.is_empty() {
            d.root_order = ['X', 'Y', 'Z']
                .iter()
                .map(|&a| (true, a))
                .chain(['X', 'Y', 'Z'].iter().map(|&a| (false, a)))
                .collect();
        }
        Ok(Asf {
            file: file.to_owned(),
            degrees: d.degrees,
            root_order: d.root_order,
            root_axis,
            root_position: d.root_position,
            bones,
        })
    }
}
