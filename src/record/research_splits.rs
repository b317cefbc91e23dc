//! The reference's splits of each research dataset: which files under a dataset's folder form
//! its train, validation and test split, in the order the reference reads them, and the name each
//! take gets so that a whole split can be imported into one folder.

use super::research::ResearchFormat;
use crate::motion_io::ImportError;
use crate::settings::Named;
use std::path::{Path, PathBuf};

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Split {
    Train,
    Validation,
    Test,
}

impl crate::settings::Named for Split {
    const NAMES: &'static [(Self, &'static str, &'static str)] = &[
        (Split::Train, "train", "the reference's training files"),
        (Split::Validation, "validation", "its validation files"),
        (Split::Test, "test", "its test files"),
    ];
}

/// DIP-IMU subjects `s_01` … `s_10`.
const DIP_TRAIN: std::ops::RangeInclusive<u32> = 1..=7;
const DIP_VALIDATION: std::ops::RangeInclusive<u32> = 8..=8;
const DIP_TEST: std::ops::RangeInclusive<u32> = 9..=10;
/// UIP-DB subjects (1 and 8 are in neither split of the reference).
const UIP_TRAIN: [u32; 5] = [4, 5, 6, 7, 9];
const UIP_TEST: [u32; 3] = [0, 2, 3];
/// The TotalCapture take the reference leaves out.
const TC_SKIPPED: &str = "s5_acting3";

/// The files of `split` under `root`, sorted as the reference reads them.
pub fn split_files(
    format: ResearchFormat,
    root: &Path,
    split: Split,
) -> Result<Vec<PathBuf>, ImportError> {
    if !root.is_dir() {
        return Err(not_laid_out(
            root,
            "not a folder (with --split, point at the dataset's folder)".into(),
        ));
    }
    let files = match format {
        ResearchFormat::DipImu => {
            let subjects = match split {
                Split::Train => DIP_TRAIN,
                Split::Validation => DIP_VALIDATION,
                Split::Test => DIP_TEST,
            };
            let mut files = Vec::new();
            for s in subjects {
                let dir = root.join(format!("s_{s:02}"));
                if !dir.is_dir() {
                    return Err(not_laid_out(
                        root,
                        format!("no folder s_{s:02} (point at DIP_IMU/, which holds s_01 … s_10)"),
                    ));
                }
                files.extend(with_extension(&dir, "pkl")?);
            }
            files
        }
        ResearchFormat::TotalCapture => {
            if split != Split::Test {
                return Err(not_laid_out(
                    root,
                    "TotalCapture is a test set only in the UDP protocol (use --split test)".into(),
                ));
            }
            with_extension(root, "pkl")?
                .into_iter()
                .filter(|p| !stem(p).eq_ignore_ascii_case(TC_SKIPPED))
                .collect()
        }
        ResearchFormat::UipDb => {
            let subjects: &[u32] = match split {
                Split::Train => &UIP_TRAIN,
                Split::Test => &UIP_TEST,
                Split::Validation => {
                    return Err(not_laid_out(root, "UIP-DB has no validation split: the reference selects models on its test split (use --split test)".into()));
                }
            };
            let mut files = Vec::new();
            for dir in subfolders(root)? {
                if trailing_number(&dir).is_some_and(|n| subjects.contains(&n)) {
                    for take in subfolders(&dir)? {
                        files.extend(
                            with_extension(&take, "pkl")?
                                .into_iter()
                                .filter(|p| stem(p).starts_with("processed")),
                        );
                    }
                }
            }
            if files.is_empty() {
                return Err(not_laid_out(
                    root,
                    format!("no <subject>/<motion>/processed_*.pkl for subjects {subjects:?}"),
                ));
            }
            files
        }
        ResearchFormat::ProcessedPt => {
            let n = split.word();
            let single = root.join(format!("{n}.pt"));
            let persons = [1, 2].map(|p| root.join(format!("{n}/person{p}/{n}.pt")));
            if single.is_file() {
                vec![single]
            } else if persons.iter().all(|p| p.is_file()) {
                // GIP-DB: the two people of each take, person 1 then person 2, as the
                // reference's merge concatenates them
                persons.to_vec()
            } else {
                return Err(not_laid_out(
                    root,
                    format!(
                        "neither {n}.pt (UIP-DB, DIP, TotalCapture) nor {n}/person1/{n}.pt and {n}/person2/{n}.pt (GIP-DB)"
                    ),
                ));
            }
        }
    };
    if files.is_empty() {
        return Err(not_laid_out(
            root,
            format!("no files of the {} split", split.word()),
        ));
    }
    Ok(files)
}

/// The name of take `take` (the importer's name for it: a `.pkl`'s stem, a processed split's
/// stored name or index) of `file` in a split under `root`: the folders between them joined by
/// `_` in front, so takes of different subjects (DIP `s_09/01.pkl`, GIP-DB
/// `test/person1/test.pt`) do not collide in one output folder.
pub fn take_name(root: &Path, file: &Path, take: &str) -> String {
    let folders = file
        .parent()
        .and_then(|p| p.strip_prefix(root).ok())
        .map(|rel| {
            rel.components()
                .map(|c| c.as_os_str().to_string_lossy().replace(' ', "_"))
                .collect::<Vec<_>>()
        })
        .unwrap_or_default();
    folders
        .into_iter()
        .chain(std::iter::once(take.to_owned()))
        .collect::<Vec<_>>()
        .join("_")
}

fn stem(p: &Path) -> String {
    p.file_stem()
        .map_or(String::new(), |s| s.to_string_lossy().into_owned())
}

fn trailing_number(p: &Path) -> Option<u32> {
    let name = p.file_name()?.to_str()?;
    let digits = name
        .rfind(|c: char| !c.is_ascii_digit())
        .map_or(0, |i| i + 1);
    name[digits..].parse().ok()
}

/// A dataset folder not laid out as its format's splits are.
fn not_laid_out(root: &Path, msg: String) -> ImportError {
    ImportError::Invalid {
        file: root.to_owned(),
        msg,
    }
}

fn entries(dir: &Path) -> Result<Vec<PathBuf>, ImportError> {
    let mut out: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|source| ImportError::Io {
            file: dir.to_owned(),
            source,
        })?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .collect();
    out.sort();
    Ok(out)
}

fn subfolders(dir: &Path) -> Result<Vec<PathBuf>, ImportError> {
    Ok(entries(dir)?.into_iter().filter(|p| p.is_dir()).collect())
}

fn with_extension(dir: &Path, ext: &str) -> Result<Vec<PathBuf>, ImportError> {
    Ok(entries(dir)?
        .into_iter()
        .filter(|p| p.is_file() && p.extension().is_some_and(|e| e.eq_ignore_ascii_case(ext)))
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn touch(root: &Path, rel: &str) {
        let p = root.join(rel);
        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
        std::fs::write(p, b"").unwrap();
    }

    fn rel(root: &Path, files: Vec<PathBuf>) -> Vec<String> {
        files.iter().map(|f| take_name(root, f, &stem(f))).collect()
    }

    #[test]
    fn dip_imu_splits_by_subject() {
        let d = tempfile::tempdir().unwrap();
        for s in 1..=10 {
            touch(d.path(), &format!("s_{s:02}/01.pkl"));
        }
        touch(d.path(), "s_10/05.pkl");
        touch(d.path(), "s_10/notes.txt");
        let test = split_files(ResearchFormat::DipImu, d.path(), Split::Test).unwrap();
        assert_eq!(rel(d.path(), test), ["s_09_01", "s_10_01", "s_10_05"]);
        let val = split_files(ResearchFormat::DipImu, d.path(), Split::Validation).unwrap();
        assert_eq!(rel(d.path(), val), ["s_08_01"]);
        assert_eq!(
            split_files(ResearchFormat::DipImu, d.path(), Split::Train)
                .unwrap()
                .len(),
            7
        );
        std::fs::remove_dir_all(d.path().join("s_09")).unwrap();
        let e = split_files(ResearchFormat::DipImu, d.path(), Split::Test)
            .unwrap_err()
            .to_string();
        assert!(e.contains("s_09"), "{e}");
    }

    #[test]
    fn totalcapture_is_a_test_set_without_s5_acting3() {
        let d = tempfile::tempdir().unwrap();
        for t in ["s1_acting1", "s5_acting3", "s5_walking2"] {
            touch(d.path(), &format!("{t}.pkl"));
        }
        let test = split_files(ResearchFormat::TotalCapture, d.path(), Split::Test).unwrap();
        assert_eq!(rel(d.path(), test), ["s1_acting1", "s5_walking2"]);
        let e = split_files(ResearchFormat::TotalCapture, d.path(), Split::Train)
            .unwrap_err()
            .to_string();
        assert!(e.contains("test set only"), "{e}");
    }

    #[test]
    fn uip_db_splits_by_subject_number() {
        let d = tempfile::tempdir().unwrap();
        for s in [0, 1, 2, 4, 9] {
            touch(d.path(), &format!("subject{s}/walk/processed_walk.pkl"));
        }
        touch(d.path(), "subject2/walk/raw_walk.pkl");
        let test = split_files(ResearchFormat::UipDb, d.path(), Split::Test).unwrap();
        assert_eq!(
            rel(d.path(), test),
            [
                "subject0_walk_processed_walk",
                "subject2_walk_processed_walk"
            ]
        );
        let train = split_files(ResearchFormat::UipDb, d.path(), Split::Train).unwrap();
        assert_eq!(train.len(), 2);
        assert!(split_files(ResearchFormat::UipDb, d.path(), Split::Validation).is_err());
    }

    #[test]
    fn processed_splits_are_one_file_or_gip_db_two_people() {
        let d = tempfile::tempdir().unwrap();
        touch(d.path(), "test.pt");
        let f = split_files(ResearchFormat::ProcessedPt, d.path(), Split::Test).unwrap();
        assert_eq!(rel(d.path(), f), ["test"]);
        let g = tempfile::tempdir().unwrap();
        touch(g.path(), "test/person1/test.pt");
        touch(g.path(), "test/person2/test.pt");
        let f = split_files(ResearchFormat::ProcessedPt, g.path(), Split::Test).unwrap();
        assert_eq!(rel(g.path(), f), ["test_person1_test", "test_person2_test"]);
        let e = split_files(ResearchFormat::ProcessedPt, g.path(), Split::Train)
            .unwrap_err()
            .to_string();
        assert!(e.contains("train/person1/train.pt"), "{e}");
    }
}
