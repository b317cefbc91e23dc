//! The datagrams of docs' byte-level examples (built from the SlimeVR server's parser and the
//! firmware's writer as their sources lay them out), read and written.

use super::*;
use std::f32::consts::FRAC_1_SQRT_2;

fn hex(s: &str) -> Vec<u8> {
    s.split_whitespace()
        .map(|b| u8::from_str_radix(b, 16).unwrap())
        .collect()
}

const QUARTER_TURN_Z: Quat = Quat::from_xyzw(0.0, 0.0, FRAC_1_SQRT_2, FRAC_1_SQRT_2);

fn firmware_handshake() -> Handshake {
    Handshake {
        board: 9,
        imu: 16,
        mcu: 2,
        protocol: 22,
        firmware: "0.6.0".into(),
        mac: [0x24, 0x6F, 0x28, 0x01, 0x02, 0x03],
    }
}

#[test]
fn a_handshake_is_written_and_read_as_the_firmware_sends_it() {
    let bytes = hex(
        "00 00 00 03  00 00 00 00 00 00 00 00  00 00 00 09  00 00 00 10  00 00 00 02
         00 00 00 00 00 00 00 00 00 00 00 00  00 00 00 16  05 30 2E 36 2E 30  24 6F 28 01 02 03
         00  07 55 6E 6B 6E 6F 77 6E  00  13 44 49 59 20 53 6C 69 6D 65 56 52 20 54 72 61 63
         6B 65 72  00 00",
    );
    assert_eq!(bytes.len(), 84);
    assert_eq!(tracker::handshake(&firmware_handshake()), bytes);
    let d = parse(&bytes).unwrap();
    assert_eq!(d.number, 0);
    assert_eq!(d.packets, [TrackerPacket::Handshake(firmware_handshake())]);
    // an old tracker's handshake stops after its MAC, or earlier: what is there is read
    let d = parse(&bytes[..52]).unwrap();
    assert_eq!(d.packets, [TrackerPacket::Handshake(firmware_handshake())]);
    let TrackerPacket::Handshake(h) = &parse(&bytes[..24]).unwrap().packets[0] else {
        panic!()
    };
    assert_eq!((h.board, h.mcu, h.protocol), (9, 2, 0));
}

#[test]
fn rotation_data_and_its_bundle_are_read_as_the_server_reads_them() {
    let rotation = hex(
        "00 00 00 11  00 00 00 00 00 00 00 2A  00  01  00 00 00 00  00 00 00 00  3F 35 04 F3
         3F 35 04 F3  00",
    );
    assert_eq!(tracker::rotation(42, 0, QUARTER_TURN_Z), rotation);
    let d = parse(&rotation).unwrap();
    assert_eq!(d.number, 42);
    assert_eq!(
        d.packets,
        [TrackerPacket::Rotation {
            sensor: 0,
            q: QUARTER_TURN_Z
        }]
    );
    let bundle = hex(
        "00 00 00 64  00 00 00 00 00 00 00 2D  00 17  00 00 00 11 00 01 00 00 00 00 00 00 00 00
         3F 35 04 F3 3F 35 04 F3 00  00 11  00 00 00 04 00 00 00 00 00 00 00 00 3F 00 00 00 00",
    );
    let inner = [
        tracker::rotation(43, 0, QUARTER_TURN_Z),
        tracker::acceleration(44, 0, Vec3::new(0.0, 0.0, 0.5)),
    ];
    assert_eq!(tracker::bundle(45, &inner), bundle);
    let d = parse(&bundle).unwrap();
    assert_eq!(d.number, 45);
    assert_eq!(
        d.packets,
        [
            TrackerPacket::Rotation {
                sensor: 0,
                q: QUARTER_TURN_Z
            },
            TrackerPacket::Acceleration {
                sensor: 0,
                a: Vec3::new(0.0, 0.0, 0.5)
            }
        ]
    );
}

#[test]
fn a_compact_bundle_carries_q15_rotations_and_accelerations() {
    let b = hex(
        "00 00 00 65  00 00 00 00 00 00 00 2C  10  17 00 00 00 00 00 5A 82 5A 82 00 00 00 00
         00 40",
    );
    let d = parse(&b).unwrap();
    let [TrackerPacket::RotationAcceleration { sensor: 0, q, a }] = d.packets[..] else {
        panic!("{:?}", d.packets)
    };
    assert!(q.normalize().angle_between(QUARTER_TURN_Z) < 1e-3);
    assert_eq!(a, Vec3::new(0.0, 0.0, 0.5));
}

#[test]
fn the_servers_datagrams_are_laid_out_as_the_firmware_reads_them() {
    let reply = server::handshake_reply();
    assert_eq!(reply.len(), 64);
    assert_eq!(
        reply[..16],
        hex("03 48 65 79 20 4F 56 52 20 3D 44 20 35 00 00 00")[..]
    );
    assert_eq!(
        server::heartbeat(),
        hex("00 00 00 01 00 00 00 00 00 00 00 00")
    );
    assert_eq!(
        server::ping(0x1234_5678),
        hex("00 00 00 0A 00 00 00 00 00 00 00 00 12 34 56 78")
    );
    assert_eq!(server::sensor_info_ack(0, 1), hex("00 00 00 0F 00 01"));
    assert_eq!(
        server::feature_flags(),
        hex("00 00 00 16 00 00 00 00 00 00 00 00 03")
    );
}

#[test]
fn every_packet_type_a_tracker_sends_is_read() {
    use TrackerPacket as P;
    let cases: Vec<(Vec<u8>, P)> = vec![
        (Builder::new(kind::HEARTBEAT, 7).done(), P::Heartbeat),
        (
            Builder::new(kind::ROTATION_2, 7)
                .quat(Quat::IDENTITY)
                .done(),
            P::Rotation {
                sensor: 1,
                q: Quat::IDENTITY,
            },
        ),
        // owoTrack's acceleration has no sensor id
        (
            Builder::new(kind::ACCELERATION, 7).vec3(Vec3::X).done(),
            P::Acceleration {
                sensor: 0,
                a: Vec3::X,
            },
        ),
        (Builder::new(kind::PING_PONG, 0).i32(99).done(), P::Pong(99)),
        (
            tracker::battery(7, 3.9, 0.8),
            P::Battery {
                level: 0.8,
                voltage: Some(3.9),
            },
        ),
        (
            Builder::new(kind::BATTERY, 7).f32(0.5).done(),
            P::Battery {
                level: 0.5,
                voltage: None,
            },
        ),
        (
            tracker::sensor_info(7, 1, 16, 9),
            P::SensorInfo {
                sensor: 1,
                status: 1,
                imu: Some(16),
                position: Some(9),
            },
        ),
        // the 3-byte sensor info of protocol 17 and before
        (
            Builder::new(kind::SENSOR_INFO, 7).u8(0).u8(1).u8(3).done(),
            P::SensorInfo {
                sensor: 0,
                status: 1,
                imu: Some(3),
                position: None,
            },
        ),
        (tracker::signal_strength(7, -52), P::SignalStrength(-52)),
        (
            tracker::user_action(7, action::RESET_YAW),
            P::UserAction(action::RESET_YAW),
        ),
        (tracker::feature_flags(7), P::FeatureFlags),
        (
            Builder::new(kind::ROTATION_DATA, 7)
                .u8(0)
                .u8(2)
                .quat(Quat::IDENTITY)
                .u8(0)
                .done(),
            P::Ignored(kind::ROTATION_DATA),
        ),
        (
            Builder::new(kind::TEMPERATURE, 7).u8(0).f32(30.0).done(),
            P::Ignored(kind::TEMPERATURE),
        ),
        (
            Builder::new(kind::SERIAL, 7).i32(2).bytes(b"hi").done(),
            P::Ignored(kind::SERIAL),
        ),
        (
            Builder::new(105, 7).bytes(&[1, 2, 3]).done(),
            P::Unknown(105),
        ),
    ];
    for (bytes, want) in cases {
        assert_eq!(
            parse(&bytes).unwrap().packets,
            std::slice::from_ref(&want),
            "{want:?}"
        );
    }
}

#[test]
fn short_truncated_and_nested_datagrams_are_errors() {
    assert_eq!(parse(&[0; 11]), Err(SlimeError::Short(11)));
    let rotation = tracker::rotation(1, 0, Quat::IDENTITY);
    assert_eq!(
        parse(&rotation[..20]),
        Err(SlimeError::Truncated {
            kind: kind::ROTATION_DATA,
            len: 8
        })
    );
    let nested = tracker::bundle(2, &[tracker::bundle(1, std::slice::from_ref(&rotation))]);
    assert_eq!(parse(&nested), Err(SlimeError::NestedBundle));
    // an entry longer than what is left is cut to it; empty entries are skipped
    let mut b = tracker::bundle(3, std::slice::from_ref(&rotation));
    b.extend_from_slice(&[0, 0, 0, 40, 0, 0, 0, 0]);
    assert_eq!(parse(&b).unwrap().packets.len(), 2);
}
