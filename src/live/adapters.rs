//! Adapters for streams real hardware and peer tools speak today, converting units and frames at
//! the edge into our [`Packet`]s.
//!
//! * **Xsens DOT relay** (the datagram the PIP live demo relays): 48 little-endian f32 —
//!   `t[6]` (s), `quaternion wxyz[6×4]` (sensor → Xsens global frame, ENU: x east, y north, z up),
//!   `free acceleration[6×3]` (m/s², global frame, gravity removed). Converted to ultrapose's Y-up
//!   world with (x, y, z) → (x, z, −y) applied to orientations (left-multiplied) and accelerations.
//!   Sensor order is ultrapose's unless a map is given.
//! * **ESP32 + DW3000 distance firmware**: text lines `Interval: <n>ms\t<id>\t<d> m\t<id>\t<d> m…`
//!   printed by one node on its serial port, listing its distances to the peers by id. The node's
//!   own id and the id → sensor map are given by the user (the firmware does not print them).

use super::protocol::{ImuSample, Packet, Payload, UwbSample, acc_flags};
use glam::{Mat3, Quat, Vec3};

pub const XSENS_RELAY_LEN: usize = 48 * 4;

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum AdapterError {
    #[error("Xsens relay datagram of {0} bytes (expected 192 = 48 floats)")]
    XsensLength(usize),
    #[error("Xsens relay datagram: value {0} is not finite")]
    XsensNotFinite(usize),
    #[error("DW3000 line does not start with 'Interval:'")]
    Dw3000Prefix,
    #[error("DW3000 line: field {0} ('{1}') is not a node id or a distance in metres")]
    Dw3000Field(usize, String),
    #[error("DW3000 line: node id {0} is not mapped to a sensor")]
    Dw3000Unmapped(u32),
}

/// ENU (z up) → ultrapose (y up).
fn enu_to_y_up() -> Quat {
    Quat::from_mat3(&Mat3::from_cols_array_2d(&[
        [1.0, 0.0, 0.0],
        [0.0, 0.0, -1.0],
        [0.0, 1.0, 0.0],
    ]))
}

/// One Xsens DOT relay datagram → one IMU packet. `order[k]` = ultrapose sensor of relay slot k.
pub fn xsens_relay(
    b: &[u8],
    order: &[u8; 6],
    device: u16,
    sequence: u32,
) -> Result<Packet, AdapterError> {
    if b.len() != XSENS_RELAY_LEN {
        return Err(AdapterError::XsensLength(b.len()));
    }
    let v: Vec<f32> = b
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
        .collect();
    if let Some(k) = v.iter().position(|x| !x.is_finite()) {
        return Err(AdapterError::XsensNotFinite(k));
    }
    let m = enu_to_y_up();
    let t = v[..6].iter().copied().fold(f32::MIN, f32::max).max(0.0);
    let samples = (0..6)
        .map(|k| {
            let q = Quat::from_xyzw(
                v[6 + 4 * k + 1],
                v[6 + 4 * k + 2],
                v[6 + 4 * k + 3],
                v[6 + 4 * k],
            )
            .normalize();
            let a = Vec3::new(v[30 + 3 * k], v[30 + 3 * k + 1], v[30 + 3 * k + 2]);
            ImuSample {
                sensor: order[k],
                status: 0,
                orientation: (m * q).normalize(),
                acceleration: m * a,
                gyro: None,
                battery_percent: None,
            }
        })
        .collect();
    Ok(Packet {
        device,
        epoch: 0,
        sequence,
        capture_ns: (t as f64 * 1e9) as u64,
        payload: Payload::Imu { flags: 0, samples },
    })
}

/// Parses one DW3000 firmware line from node `node` (a sensor index); `map` turns the printed peer
/// ids into sensor indices.
pub fn dw3000_line(
    line: &str,
    node: u8,
    map: &dyn Fn(u32) -> Option<u8>,
    device: u16,
    sequence: u32,
    capture_ns: u64,
) -> Result<Packet, AdapterError> {
    let rest = line
        .trim()
        .strip_prefix("Interval:")
        .ok_or(AdapterError::Dw3000Prefix)?;
    let fields: Vec<&str> = rest
        .split('\t')
        .map(str::trim)
        .filter(|f| !f.is_empty())
        .collect();
    let mut samples = Vec::new();
    // fields[0] is the interval ("100ms"); then id, distance pairs
    for (k, pair) in fields.get(1..).unwrap_or(&[]).chunks(2).enumerate() {
        let idf = 1 + 2 * k;
        let id: u32 = pair[0]
            .parse()
            .map_err(|_| AdapterError::Dw3000Field(idf, pair[0].into()))?;
        let d = pair
            .get(1)
            .ok_or_else(|| AdapterError::Dw3000Field(idf + 1, String::new()))?;
        let metres: f32 = d
            .strip_suffix('m')
            .unwrap_or(d)
            .trim()
            .parse()
            .map_err(|_| AdapterError::Dw3000Field(idf + 1, (*d).into()))?;
        if !metres.is_finite() {
            return Err(AdapterError::Dw3000Field(idf + 1, (*d).into()));
        }
        let peer = map(id).ok_or(AdapterError::Dw3000Unmapped(id))?;
        if peer == node || peer >= 6 {
            return Err(AdapterError::Dw3000Unmapped(id));
        }
        samples.push(UwbSample {
            a: node.min(peer),
            b: node.max(peer),
            quality: 0,
            valid: metres > 0.0,
            distance_m: metres,
        });
    }
    Ok(Packet {
        device,
        epoch: 0,
        sequence,
        capture_ns,
        payload: Payload::Uwb { samples },
    })
}

/// Acceleration in m/s², world frame, gravity removed, from what a block declares.
pub fn normalize_acceleration(flags: u8, orientation: Quat, a: Vec3) -> Vec3 {
    let unit = match (flags & acc_flags::UNIT_MASK) >> acc_flags::UNIT_SHIFT {
        1 => crate::signals::GRAVITY,
        2 => crate::signals::GRAVITY / 1000.0,
        _ => 1.0,
    };
    let mut a = a * unit;
    if flags & acc_flags::SENSOR_FRAME != 0 {
        a = orientation * a;
    }
    if flags & acc_flags::WITH_GRAVITY != 0 {
        // an accelerometer at rest reads +g upwards
        a -= Vec3::Y * crate::signals::GRAVITY;
    }
    a
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn xsens_relay_converts_enu_to_y_up() {
        let mut v = vec![0.0f32; 48];
        for k in 0..6 {
            v[k] = 1.5;
            v[6 + 4 * k] = 1.0; // identity quaternion
            v[30 + 3 * k + 2] = 2.0; // 2 m/s² up (ENU z)
        }
        let b: Vec<u8> = v.iter().flat_map(|x| x.to_le_bytes()).collect();
        let p = xsens_relay(&b, &[0, 1, 2, 3, 4, 5], 1, 0).unwrap();
        assert_eq!(p.capture_ns, 1_500_000_000);
        let Payload::Imu { samples, .. } = p.payload else {
            panic!()
        };
        assert!(
            (samples[0].acceleration - Vec3::new(0.0, 2.0, 0.0)).length() < 1e-6,
            "up is +y"
        );
        // the sensor's own z axis (up in ENU) points up in ours
        assert!((samples[3].orientation * Vec3::Z - Vec3::Y).length() < 1e-6);
        assert_eq!(
            xsens_relay(&b[..100], &[0, 1, 2, 3, 4, 5], 1, 0),
            Err(AdapterError::XsensLength(100))
        );
    }

    #[test]
    fn dw3000_lines_become_pairs() {
        let map = |id: u32| (id < 6).then_some(id as u8);
        let p = dw3000_line("Interval: 100ms\t1\t0.52 m\t4\t1.25 m\t", 5, &map, 2, 3, 77).unwrap();
        let Payload::Uwb { samples } = p.payload else {
            panic!()
        };
        assert_eq!(samples.len(), 2);
        assert_eq!(
            (samples[0].a, samples[0].b, samples[0].distance_m),
            (1, 5, 0.52)
        );
        assert_eq!((samples[1].a, samples[1].b), (4, 5));
        assert!(matches!(
            dw3000_line("hello", 5, &map, 2, 3, 77),
            Err(AdapterError::Dw3000Prefix)
        ));
        assert!(matches!(
            dw3000_line("Interval: 100ms\t1\tfar m", 5, &map, 2, 3, 77),
            Err(AdapterError::Dw3000Field(2, _))
        ));
        assert!(matches!(
            dw3000_line("Interval: 100ms\t9\t0.5 m", 5, &map, 2, 3, 77),
            Err(AdapterError::Dw3000Unmapped(9))
        ));
    }

    #[test]
    fn accelerations_in_g_with_gravity_in_the_sensor_frame_are_normalized() {
        let flags =
            (1 << acc_flags::UNIT_SHIFT) | acc_flags::WITH_GRAVITY | acc_flags::SENSOR_FRAME;
        // a sensor lying on its side (its x axis up) at rest reads 1 g along x
        let q = Quat::from_rotation_z(std::f32::consts::FRAC_PI_2);
        let a = normalize_acceleration(flags, q, Vec3::X);
        assert!(a.length() < 1e-5, "{a:?}");
    }
}
