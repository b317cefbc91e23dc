//! BVH reader: hierarchy, channels and frames, evaluated to global joint positions/rotations.
//!
//! A joint's rotation channels compose in the listed order (`Zrotation Xrotation Yrotation` →
//! Rz·Rx·Ry). Position channels, where a joint has them, replace its OFFSET.

use super::source::{SourceClip, SourceSkeleton, axis_rotation};
use super::{ImportError, MAX_JOINT_FRAMES, MAX_JOINTS};
use glam::{Quat, Vec3};
use std::path::Path;

#[derive(Clone, Copy, Debug, PartialEq)]
enum Channel {
    Pos(usize),
    Rot(char),
}

struct Joint {
    name: String,
    parent: Option<usize>,
    offset: Vec3,
    channels: Vec<Channel>,
}

/// The parsed file before evaluation: joints, frame time and the raw channel values.
pub struct Bvh {
    joints: Vec<Joint>,
    pub frame_time: f32,
    pub num_frames: usize,
    values: Vec<f32>,
}

struct Tokens<'a> {
    file: &'a Path,
    lines: std::iter::Peekable<std::str::Lines<'a>>,
    line_no: usize,
    pending: std::collections::VecDeque<&'a str>,
}

impl<'a> Tokens<'a> {
    fn new(file: &'a Path, text: &'a str) -> Self {
        Tokens {
            file,
            lines: text.lines().peekable(),
            line_no: 0,
            pending: Default::default(),
        }
    }

    fn err(&self, msg: impl Into<String>) -> ImportError {
        ImportError::Parse {
            file: self.file.to_owned(),
            line: self.line_no,
            msg: msg.into(),
        }
    }

    fn next(&mut self) -> Option<&'a str> {
        while self.pending.is_empty() {
            let line = self.lines.next()?;
            self.line_no += 1;
            self.pending.extend(line.split_whitespace());
        }
        self.pending.pop_front()
    }

    fn expect_any(&mut self, what: &str) -> Result<&'a str, ImportError> {
        self.next()
            .ok_or_else(|| self.err(format!("file ends early: expected {what}")))
    }

    fn expect(&mut self, want: &str) -> Result<(), ImportError> {
        let got = self.expect_any(want)?;
        if got.eq_ignore_ascii_case(want) {
            Ok(())
        } else {
            Err(self.err(format!("expected '{want}', found '{got}'")))
        }
    }

    fn float(&mut self, what: &str) -> Result<f32, ImportError> {
        let tok = self.expect_any(what)?;
        let v: f32 = tok
            .parse()
            .map_err(|_| self.err(format!("expected a number for {what}, found '{tok}'")))?;
        if v.is_finite() {
            Ok(v)
        } else {
            Err(self.err(format!("{what} is {tok} (not a finite number)")))
        }
    }
}

impl Tokens<'_> {
    /// `OFFSET x y z`.
    fn offset(&mut self) -> Result<Vec3, ImportError> {
        self.expect("OFFSET")?;
        Ok(Vec3::new(
            self.float("OFFSET x")?,
            self.float("OFFSET y")?,
            self.float("OFFSET z")?,
        ))
    }

    /// `CHANNELS n name…` of joint `joint`.
    fn channels(&mut self, joint: &str) -> Result<Vec<Channel>, ImportError> {
        self.expect("CHANNELS")?;
        let n = self.float("channel count")?;
        if !(0.0..=6.0).contains(&n) || n.fract() != 0.0 {
            return Err(self.err(format!(
                "joint '{joint}' declares {n} channels (0–6 allowed)"
            )));
        }
        (0..n as usize)
            .map(|_| {
                let c = self.expect_any("channel name")?;
                let axis = c.chars().next().unwrap_or(' ');
                let lower = c.to_ascii_lowercase();
                if lower.ends_with("position") {
                    match axis.to_ascii_uppercase() {
                        'X' => Ok(Channel::Pos(0)),
                        'Y' => Ok(Channel::Pos(1)),
                        'Z' => Ok(Channel::Pos(2)),
                        _ => Err(self.err(format!("unknown channel '{c}'"))),
                    }
                } else if lower.ends_with("rotation") && axis_rotation(axis, 0.0).is_some() {
                    Ok(Channel::Rot(axis.to_ascii_uppercase()))
                } else {
                    Err(self.err(format!("unknown channel '{c}'")))
                }
            })
            .collect()
    }

    /// The `HIERARCHY` section: every joint (end sites as `<parent>_end`), parents first.
    fn hierarchy(&mut self) -> Result<Vec<Joint>, ImportError> {
        self.expect("HIERARCHY")?;
        let mut joints: Vec<Joint> = Vec::new();
        let mut stack: Vec<Option<usize>> = Vec::new(); // None = end site
        let first = self.expect_any("ROOT")?;
        if !first.eq_ignore_ascii_case("ROOT") {
            return Err(self.err(format!("expected 'ROOT', found '{first}'")));
        }
        let mut pending_kind = Some("ROOT");
        loop {
            if let Some(kind) = pending_kind.take() {
                let parent = stack.last().copied().flatten();
                if kind == "End" {
                    self.expect("Site")?;
                    self.expect("{")?;
                    let offset = self.offset()?;
                    let parent = parent.ok_or_else(|| self.err("End Site outside a joint"))?;
                    joints.push(Joint {
                        name: format!("{}_end", joints[parent].name),
                        parent: Some(parent),
                        offset,
                        channels: Vec::new(),
                    });
                    stack.push(None);
                } else {
                    let name = self.expect_any("joint name")?.to_owned();
                    self.expect("{")?;
                    let offset = self.offset()?;
                    let channels = self.channels(&name)?;
                    joints.push(Joint {
                        name,
                        parent,
                        offset,
                        channels,
                    });
                    stack.push(Some(joints.len() - 1));
                }
            }
            match self.expect_any("'}', JOINT, End Site or MOTION")? {
                "}" => {
                    stack.pop().ok_or_else(|| self.err("unbalanced '}'"))?;
                    if stack.is_empty() {
                        return Ok(joints);
                    }
                }
                "JOINT" => pending_kind = Some("JOINT"),
                "End" => pending_kind = Some("End"),
                other => {
                    return Err(
                        self.err(format!("expected '}}', JOINT or End Site, found '{other}'"))
                    );
                }
            }
        }
    }
}

impl Bvh {
    pub fn parse(file: &Path, text: &str) -> Result<Bvh, ImportError> {
        // a UTF-8 byte-order mark, as it reads byte for byte (Latin-1) or decoded
        let text = ["\u{ef}\u{bb}\u{bf}", "\u{feff}"]
            .iter()
            .find_map(|bom| text.strip_prefix(bom))
            .unwrap_or(text);
        let mut t = Tokens::new(file, text);
        let joints = t.hierarchy()?;
        if joints.len() > MAX_JOINTS {
            return Err(t.err(format!(
                "{} joints (at most {MAX_JOINTS}, the limit on joints)",
                joints.len()
            )));
        }
        t.expect("MOTION")?;
        t.expect("Frames:")?;
        // a whole number, read as one (as a float a large count would round)
        let frames = t.expect_any("frame count")?;
        let num_frames = frames
            .parse::<usize>()
            .ok()
            .filter(|&n| n >= 1)
            .ok_or_else(|| t.err(format!("frame count {frames} is not a positive integer")))?;
        if num_frames.saturating_mul(joints.len()) > MAX_JOINT_FRAMES {
            return Err(t.err(format!(
                "{num_frames} frames of {} joints (at most {MAX_JOINT_FRAMES} joint-frames, the limit on a motion's size)",
                joints.len()
            )));
        }
        t.expect("Frame")?;
        t.expect("Time:")?;
        let frame_time = t.float("frame time")?;
        if !(1.0 / 1000.0..=1.0).contains(&frame_time) {
            return Err(t.err(format!(
                "frame time {frame_time} s is outside 0.001–1 s (a rate of {:.3} fps)",
                1.0 / frame_time
            )));
        }
        if !t.pending.is_empty() {
            return Err(t.err("values after the frame time, on its line"));
        }
        let per_frame: usize = joints.iter().map(|j| j.channels.len()).sum();
        if per_frame == 0 {
            return Err(t.err("the skeleton has no channels: there is no motion to read"));
        }
        // the header's frame count is not trusted with memory: a value takes at least two bytes
        let mut values =
            Vec::with_capacity(per_frame.saturating_mul(num_frames).min(text.len() / 2));
        // one frame a line: a line with too few or too many values is an error, never wrapped
        let mut read = 0;
        while let Some(line) = t.lines.next() {
            t.line_no += 1;
            let start = values.len();
            for tok in line.split_whitespace() {
                let v: f32 = tok
                    .parse()
                    .map_err(|_| t.err(format!("expected a channel value, found '{tok}'")))?;
                if !v.is_finite() {
                    return Err(t.err(format!(
                        "frame {} holds '{tok}' (not a finite number)",
                        read + 1
                    )));
                }
                values.push(v);
            }
            match values.len() - start {
                0 => continue,
                // a file cut off mid-line: truncated, said below
                n if n < per_frame && t.lines.clone().all(|l| l.trim().is_empty()) => break,
                n if n != per_frame => {
                    return Err(t.err(format!(
                        "frame {} has {n} values; the channels need {per_frame}",
                        read + 1
                    )));
                }
                _ if read == num_frames => {
                    return Err(t.err(format!("more frames than the {num_frames} the header says")));
                }
                _ => read += 1,
            }
        }
        if read != num_frames {
            return Err(ImportError::Invalid {
                file: file.to_owned(),
                msg: format!(
                    "truncated motion: header says {num_frames} frames of {per_frame} channels, \
                     found {read}"
                ),
            });
        }
        Ok(Bvh {
            joints,
            frame_time,
            num_frames,
            values,
        })
    }

    pub fn joint_names(&self) -> impl Iterator<Item = &str> {
        self.joints.iter().map(|j| j.name.as_str())
    }

    /// Evaluates every frame to global joint positions and rotations.
    pub fn evaluate(&self) -> SourceClip {
        let n = self.joints.len();
        let per_frame: usize = self.joints.iter().map(|j| j.channels.len()).sum();
        let mut positions = Vec::with_capacity(n * self.num_frames);
        let mut rotations = Vec::with_capacity(n * self.num_frames);
        for f in 0..self.num_frames {
            let row = &self.values[f * per_frame..][..per_frame];
            let mut k = 0;
            let base = positions.len();
            for j in &self.joints {
                let mut t = j.offset;
                let mut r = Quat::IDENTITY;
                for c in &j.channels {
                    let v = row[k];
                    k += 1;
                    match *c {
                        Channel::Pos(axis) => t[axis] = v,
                        Channel::Rot(axis) => {
                            r *= axis_rotation(axis, v.to_radians()).expect("validated axis")
                        }
                    }
                }
                let (p, g) = match j.parent {
                    None => (t, r),
                    Some(p) => {
                        let (pp, pg): (Vec3, Quat) = (positions[base + p], rotations[base + p]);
                        (pp + pg * t, (pg * r).normalize())
                    }
                };
                positions.push(p);
                rotations.push(g);
            }
        }
        SourceClip {
            skeleton: SourceSkeleton {
                names: self.joints.iter().map(|j| j.name.clone()).collect(),
                parents: self.joints.iter().map(|j| j.parent).collect(),
            },
            fps: 1.0 / self.frame_time,
            positions,
            rotations,
            format: "BVH",
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const TWO_BONES: &str = "HIERARCHY\nROOT hips\n{\n OFFSET 0 0 0\n CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n JOINT knee\n {\n  OFFSET 0 -1 0\n  CHANNELS 3 Zrotation Xrotation Yrotation\n  End Site\n  {\n   OFFSET 0 -1 0\n  }\n }\n}\nMOTION\nFrames: 2\nFrame Time: 0.0333333\n0 1 0 0 0 0 0 0 0\n1 1 0 90 0 0 0 0 0\n";

    #[test]
    fn evaluates_positions_and_rotations() {
        let bvh = Bvh::parse(Path::new("t.bvh"), TWO_BONES).unwrap();
        let clip = bvh.evaluate();
        assert_eq!(clip.skeleton.names, ["hips", "knee", "knee_end"]);
        assert!((clip.fps - 30.0).abs() < 1e-3);
        assert!((clip.position(0, 2) - Vec3::new(0.0, -1.0, 0.0)).length() < 1e-6);
        // frame 1: root at x=1, rotated 90° about z: the leg points along +x
        assert!((clip.position(1, 1) - Vec3::new(2.0, 1.0, 0.0)).length() < 1e-5);
        assert!((clip.position(1, 2) - Vec3::new(3.0, 1.0, 0.0)).length() < 1e-5);
    }

    #[test]
    fn truncated_and_nan_files_are_reported() {
        let cut = &TWO_BONES[..TWO_BONES.len() - 10];
        let e = Bvh::parse(Path::new("cut.bvh"), cut)
            .err()
            .unwrap()
            .to_string();
        assert!(e.starts_with("cut.bvh: truncated"), "{e}");
        let nan = TWO_BONES.replace("1 1 0 90", "1 nan 0 90");
        let e = Bvh::parse(Path::new("n.bvh"), &nan)
            .err()
            .unwrap()
            .to_string();
        assert!(
            e.contains("n.bvh:") && e.contains("not a finite number"),
            "{e}"
        );
        let bad_rate = TWO_BONES.replace("0.0333333", "0");
        let e = Bvh::parse(Path::new("r.bvh"), &bad_rate)
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains("frame time"), "{e}");
        let e = Bvh::parse(
            Path::new("h.bvh"),
            &TWO_BONES[..TWO_BONES.find("MOTION").unwrap()],
        )
        .err()
        .unwrap()
        .to_string();
        assert!(e.contains("file ends early"), "{e}");
    }

    #[test]
    fn a_byte_order_mark_is_read_and_a_frame_is_one_line() {
        for bom in ["\u{feff}", "\u{ef}\u{bb}\u{bf}"] {
            let b = Bvh::parse(Path::new("b.bvh"), &format!("{bom}{TWO_BONES}")).unwrap();
            assert_eq!(b.num_frames, 2);
        }
        // a value wrapped onto the next line is not the next frame's
        let wrapped = TWO_BONES.replace("0 1 0 0 0 0 0 0 0\n", "0 1 0 0 0 0 0 0\n0\n");
        let e = Bvh::parse(Path::new("w.bvh"), &wrapped)
            .err()
            .unwrap()
            .to_string();
        assert!(
            e.contains("frame 1 has 8 values; the channels need 9"),
            "{e}"
        );
        let more = format!("{TWO_BONES}1 1 0 90 0 0 0 0 0\n");
        let e = Bvh::parse(Path::new("m.bvh"), &more)
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains("more frames than the 2 the header says"), "{e}");
    }
}
