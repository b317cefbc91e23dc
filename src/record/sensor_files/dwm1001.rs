//! Decawave DWM1001 two-way-ranging logs (`timestamp,…,Distance,…,anchor_id`, metres), one
//! static setup per file: the true distance and the condition are the file's name and folder
//! (`LOS/height_100.0cm_2m.csv`), as the public DWM1001 UWB dataset names them.

use super::SensorFileError;
use super::table::{Row, Table};
use std::path::{Path, PathBuf};

/// The longest range a UWB radio reports, m (line of sight, outdoors, a few hundred metres).
const MAX_RANGE_M: f64 = 1000.0;

/// One file's ranges.
#[derive(Clone, Debug, PartialEq)]
pub struct RangingLog {
    pub file: PathBuf,
    /// `LOS`, `NLOS`: the folder's name.
    pub condition: String,
    /// The true distance, m (the name's `_<d>m`).
    pub true_m: f64,
    pub distances_m: Vec<f64>,
}

/// The `<d>` of a name ending `_<d>m.csv`.
fn true_distance(file: &Path) -> Option<f64> {
    let stem = file.file_stem()?.to_str()?;
    let d = stem.rsplit('_').next()?.strip_suffix('m')?;
    d.parse().ok().filter(|v: &f64| v.is_finite() && *v > 0.0)
}

pub fn read(file: &Path) -> Result<RangingLog, SensorFileError> {
    let bytes = std::fs::read(file).map_err(|e| SensorFileError::new(file, e.to_string()))?;
    parse(file, &String::from_utf8_lossy(&bytes))
}

pub fn parse(file: &Path, text: &str) -> Result<RangingLog, SensorFileError> {
    let true_m = true_distance(file).ok_or_else(|| {
        SensorFileError::new(
            file,
            "the name does not end in _<distance>m.csv (the true distance)",
        )
    })?;
    let table = Table::parse(file, text, ',', "timestamp", "")?;
    let c = table
        .column("Distance")
        .ok_or_else(|| SensorFileError::new(file, "no Distance column"))?;
    // the logger ends a file with summary lines (`Distance Mean,1.93`): the samples are the
    // rows up to the first whose timestamp is not a number
    let samples = table
        .each_row()
        .take_while(|(_, f)| f.first().is_some_and(|t| t.parse::<f64>().is_ok()));
    let distances_m = samples
        .map(|(line, fields)| {
            let d = Row {
                file,
                line,
                fields: &fields,
                columns: &table.columns,
            }
            .f64(c)?;
            if !(0.0..=MAX_RANGE_M).contains(&d) {
                return Err(SensorFileError::new(
                    file,
                    format!(
                        "line {line}, column Distance: {d} m is not a range (0–{MAX_RANGE_M} m)"
                    ),
                ));
            }
            Ok(d)
        })
        .collect::<Result<Vec<_>, _>>()?;
    if distances_m.is_empty() {
        return Err(SensorFileError::new(
            file,
            "no ranges after the column line",
        ));
    }
    let condition = file
        .parent()
        .and_then(|p| p.file_name())
        .map_or_else(|| "?".into(), |n| n.to_string_lossy().into_owned());
    Ok(RangingLog {
        file: file.to_owned(),
        condition,
        true_m,
        distances_m,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_the_distance_and_takes_truth_from_the_name() {
        let text = "timestamp,Transmission #,Distance,anchor_id\n1.0,1,2.05,12\n1.1,2,1.99,12\n\
                    Distance Mean,2.02\n";
        let log = parse(Path::new("LOS/height_50.0cm_2m.csv"), text).unwrap();
        assert_eq!(log.true_m, 2.0);
        assert_eq!(log.condition, "LOS");
        assert_eq!(log.distances_m, [2.05, 1.99]);
        let e = parse(Path::new("LOS/x.csv"), text).unwrap_err().to_string();
        assert!(e.contains("_<distance>m.csv"), "{e}");
        let e = parse(Path::new("a_2m.csv"), "timestamp,D\n1,2\n")
            .unwrap_err()
            .to_string();
        assert_eq!(e, "a_2m.csv: no Distance column");
    }

    #[test]
    fn a_range_no_radio_reports_is_refused() {
        for d in ["-1e300", "-0.5", "1e6"] {
            let text = format!("timestamp,Distance\n1,2.0\n2,{d}\n");
            let e = parse(Path::new("LOS/a_2m.csv"), &text)
                .unwrap_err()
                .to_string();
            assert!(
                e.contains("line 3, column Distance") && e.contains("not a range"),
                "{e}"
            );
        }
    }
}
