//! How the exports keep orientation and acceleration, and their rows read as samples in
//! ultrapose's frames.

use super::table::{Row, Table};
use super::{SensorFileError, TrackSample, enu_to_y_up};
use glam::{EulerRot, Mat3, Quat, Vec3};
use std::path::Path;

/// Where a format keeps orientation: a quaternion (w, x, y, z), Euler angles in degrees or a
/// rotation matrix.
pub enum OrientationColumns {
    Quat([usize; 4]),
    Euler([usize; 3]),
    Matrix([usize; 9]),
}

impl OrientationColumns {
    /// Sensor → ENU global.
    pub fn read(&self, row: &Row) -> Result<Quat, SensorFileError> {
        Ok(match self {
            OrientationColumns::Quat(c) => {
                let [w, x, y, z] = row.f32s(*c)?;
                let q = Quat::from_xyzw(x, y, z, w);
                if (q.length() - 1.0).abs() > 0.05 {
                    return Err(SensorFileError::new(
                        row.file,
                        format!(
                            "line {}: quaternion of length {:.3}, not a rotation",
                            row.line,
                            q.length()
                        ),
                    ));
                }
                q.normalize()
            }
            OrientationColumns::Euler(c) => {
                let [roll, pitch, yaw] = row.f32s(*c)?.map(f32::to_radians);
                Quat::from_euler(EulerRot::ZYX, yaw, pitch, roll)
            }
            OrientationColumns::Matrix(c) => {
                // stored column by column: Mat[1][1], Mat[2][1], Mat[3][1], Mat[1][2], …
                let m = Mat3::from_cols_array(&row.f32s(*c)?);
                if (m.determinant() - 1.0).abs() > 0.05 {
                    return Err(SensorFileError::new(
                        row.file,
                        format!(
                            "line {}: orientation matrix of determinant {:.3}, not a rotation",
                            row.line,
                            m.determinant()
                        ),
                    ));
                }
                Quat::from_mat3(&m).normalize()
            }
        })
    }
}

/// Where a format keeps acceleration, and in which frame.
pub enum AccelerationColumns {
    /// Global frame, gravity removed.
    Free([usize; 3]),
    /// Sensor frame, including gravity.
    Sensor([usize; 3]),
}

impl AccelerationColumns {
    /// In the ENU global frame, gravity removed, given the sample's orientation.
    pub fn read(&self, row: &Row, ori_enu: Quat) -> Result<Vec3, SensorFileError> {
        Ok(match self {
            AccelerationColumns::Free(c) => Vec3::from(row.f32s(*c)?),
            AccelerationColumns::Sensor(c) => {
                // an accelerometer at rest reads +g upwards
                ori_enu * Vec3::from(row.f32s(*c)?) - Vec3::Z * crate::signals::GRAVITY
            }
        })
    }

    pub fn source(&self) -> &'static str {
        match self {
            AccelerationColumns::Free(_) => "free acceleration (global frame, gravity removed)",
            AccelerationColumns::Sensor(_) => {
                "acceleration in the sensor frame with gravity (rotated to the world, gravity removed on import)"
            }
        }
    }
}

/// The rows as samples in ultrapose's frames.
pub fn samples(
    file: &Path,
    table: &Table,
    tick: impl Fn(&Row) -> Result<u64, SensorFileError>,
    packet: usize,
    ori: &OrientationColumns,
    acc: &AccelerationColumns,
) -> Result<Vec<TrackSample>, SensorFileError> {
    let m = Quat::from_mat3(&enu_to_y_up());
    table
        .each_row()
        .map(|(line, fields)| {
            let row = Row {
                file,
                line,
                fields: &fields,
                columns: &table.columns,
            };
            let q = ori.read(&row)?;
            let a = acc.read(&row, q)?;
            Ok(TrackSample {
                tick: tick(&row)?,
                packet: row.u64(packet)?,
                ori: (m * q).normalize(),
                acc: m * a,
            })
        })
        .collect()
}
