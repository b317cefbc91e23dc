use super::*;
use crate::live::slimevr::packets::{Builder, kind, tracker};

const MS: u64 = 1_000_000;

fn addr(port: u16) -> SocketAddr {
    SocketAddr::from(([192, 168, 1, 30], port))
}

fn hello(mac_last: u8) -> Vec<u8> {
    tracker::handshake(&Handshake {
        board: 9,
        imu: 16,
        mcu: 2,
        protocol: 22,
        firmware: "0.6.0".into(),
        mac: [0x24, 0x6F, 0x28, 0, 0, mac_last],
    })
}

/// A server with one tracker shaken hands from `port`, its sensor 0 at body position `position`.
fn connected(map: Vec<TrackerAssignment>, port: u16, position: u8) -> SlimeServer {
    let mut s = SlimeServer::new(map);
    let t = s.take(&hello(port as u8), addr(port), 0);
    assert_eq!(t.replies, [reply::handshake_reply()]);
    let t = s.take(&tracker::sensor_info(1, 0, 16, position), addr(port), MS);
    assert_eq!(t.replies, [reply::sensor_info_ack(0, 1)]);
    s
}

fn data(number: i64, q: Quat, a: Vec3) -> Vec<u8> {
    tracker::bundle(
        number,
        &[tracker::rotation(0, 0, q), tracker::acceleration(0, 0, a)],
    )
}

#[test]
fn a_trackers_rotation_becomes_a_packet_of_its_site_in_the_y_up_world() {
    // body position 9: left lower leg
    let mut s = connected(vec![], 7000, 9);
    let t = s.take(
        &data(2, Quat::IDENTITY, Vec3::new(0.0, 0.0, 0.5)),
        addr(7000),
        5 * MS,
    );
    let [p] = &t.packets[..] else { panic!("{t:?}") };
    assert_eq!((p.device, p.sequence, p.capture_ns), (3, 1, 5 * MS));
    let Payload::Imu { flags, samples } = &p.payload else {
        panic!()
    };
    assert_eq!(*flags & acc_flags::SENSOR_FRAME, acc_flags::SENSOR_FRAME);
    assert_eq!(samples[0].sensor, 2);
    // the firmware's up (z) is ultrapose's up (y); the acceleration stays in the sensor frame
    assert!((samples[0].orientation * Vec3::Z - Vec3::Y).length() < 1e-6);
    assert_eq!(samples[0].acceleration, Vec3::new(0.0, 0.0, 0.5));
    assert_eq!(s.trackers()[0].site, Some(2));
    assert_eq!(s.trackers()[0].id, "24:6F:28:00:00:58");
}

#[test]
fn the_map_assigns_trackers_and_unassigned_ones_are_counted_not_posed() {
    let map = vec!["24:6F:28:00:00:58=head".parse().unwrap()];
    let mut s = connected(map, 7000, 9);
    let t = s.take(&data(2, Quat::IDENTITY, Vec3::ZERO), addr(7000), 5 * MS);
    assert_eq!(
        t.packets[0].device, 5,
        "the map wins over the body position"
    );
    // a tracker without a position or a map entry
    let t = s.take(&hello(1), addr(7001), 0);
    assert_eq!(t.replies.len(), 1);
    s.take(&tracker::sensor_info(1, 0, 16, 0), addr(7001), MS);
    let t = s.take(&data(2, Quat::IDENTITY, Vec3::ZERO), addr(7001), 5 * MS);
    assert!(t.packets.is_empty());
    assert_eq!(s.counts.unassigned, 1);
    assert_eq!(s.trackers().last().unwrap().site, None);
}

#[test]
fn datagrams_before_the_handshake_late_ones_and_unknown_types_are_counted() {
    let mut s = SlimeServer::new(vec![]);
    assert!(
        s.take(&data(1, Quat::IDENTITY, Vec3::ZERO), addr(7000), 0)
            .packets
            .is_empty()
    );
    assert_eq!(s.counts.before_handshake, 1);
    let mut s = connected(vec![], 7000, 13);
    assert_eq!(
        s.take(&data(5, Quat::IDENTITY, Vec3::ZERO), addr(7000), MS)
            .packets
            .len(),
        1
    );
    // numbered at or below the last: dropped, as the SlimeVR server drops it
    assert!(
        s.take(&data(4, Quat::IDENTITY, Vec3::ZERO), addr(7000), MS)
            .packets
            .is_empty()
    );
    assert_eq!(s.counts.stale, 1);
    for k in 0..20 {
        s.take(&Builder::new(110 + k, 6 + k as i64).done(), addr(7000), MS);
    }
    assert_eq!(s.counts.unknown.len(), MAX_UNKNOWN_KINDS + 1);
    assert_eq!(s.counts.unknown.values().sum::<u64>(), 20);
    s.take(&[1, 2, 3], addr(7000), MS);
    assert_eq!(s.counts.malformed, 1);
}

#[test]
fn heartbeats_keep_trackers_and_silence_loses_them_until_they_come_back() {
    let mut s = connected(vec![], 7000, 13);
    assert!(s.keepalive(100 * MS).is_empty());
    assert_eq!(
        s.keepalive(KEEPALIVE_NS),
        [(addr(7000), reply::heartbeat())]
    );
    assert!(
        s.take_events()
            .iter()
            .all(|e| matches!(e, TrackerEvent::Connected { .. }))
    );
    s.keepalive(DEVICE_TIMEOUT_NS + 10 * MS);
    let lost = s.take_events();
    assert!(matches!(&lost[..], [TrackerEvent::Lost { since_ns, .. }] if *since_ns == MS));
    assert!(!s.trackers()[0].connected);
    // its handshake again (a restarted tracker): it keeps its sensor and site
    s.take(&hello(0x58), addr(7000), 3 * DEVICE_TIMEOUT_NS);
    assert!(matches!(
        &s.take_events()[..],
        [TrackerEvent::Reconnected { .. }]
    ));
    let t = s.take(
        &data(1, Quat::IDENTITY, Vec3::ZERO),
        addr(7000),
        3 * DEVICE_TIMEOUT_NS,
    );
    assert_eq!(t.packets[0].device, 1);
    assert!(s.trackers()[0].connected);
}

#[test]
fn the_reset_actions_ask_for_a_heading_reset_and_flags_are_answered() {
    let mut s = connected(vec![], 7000, 13);
    s.take_events();
    s.take(&tracker::user_action(2, action::RESET_YAW), addr(7000), MS);
    s.take(
        &tracker::user_action(3, action::PAUSE_TRACKING),
        addr(7000),
        MS,
    );
    assert!(matches!(
        &s.take_events()[..],
        [TrackerEvent::ResetHeading { .. }]
    ));
    let t = s.take(&tracker::feature_flags(4), addr(7000), MS);
    assert_eq!(t.replies, [reply::feature_flags()]);
    s.take(&tracker::battery(5, 3.9, 0.8), addr(7000), MS);
    s.take(&tracker::signal_strength(6, -60), addr(7000), MS);
    let t = &s.trackers()[0];
    assert_eq!((t.battery_percent, t.rssi_dbm), (Some(80), Some(-60)));
}

#[test]
fn older_firmware_has_its_acceleration_turned_back_and_owotrack_its_sensor_made() {
    let mut s = SlimeServer::new(vec!["192.168.1.30=rw".parse().unwrap()]);
    let old = tracker::handshake(&Handshake {
        protocol: 17,
        firmware: "0.4.0".into(),
        ..Default::default()
    });
    s.take(&old, addr(7000), 0);
    s.take(&tracker::sensor_info(1, 0, 3, 0), addr(7000), 0);
    let t = s.take(&data(2, Quat::IDENTITY, Vec3::X), addr(7000), MS);
    let Payload::Imu { samples, .. } = &t.packets[0].payload else {
        panic!()
    };
    assert!((samples[0].acceleration - Vec3::NEG_Y).length() < 1e-6);
    // owoTrack: no firmware string, no sensor info; its sensor 0 exists from the handshake
    let mut s = SlimeServer::new(vec!["192.168.1.30=head".parse().unwrap()]);
    s.take(&tracker::handshake(&Handshake::default()), addr(7000), 0);
    let rot = Builder::new(kind::ROTATION, 1).quat(Quat::IDENTITY).done();
    assert_eq!(s.take(&rot, addr(7000), MS).packets.len(), 1);
}

#[test]
fn devices_beyond_the_limit_are_refused() {
    let mut s = SlimeServer::new(vec![]);
    for p in 0..MAX_DEVICES as u16 + 3 {
        s.take(&hello(p as u8), addr(8000 + p), 0);
    }
    assert_eq!(s.counts.too_many_devices, 3);
}

#[test]
fn map_entries_name_a_mac_or_an_ip_a_sensor_and_a_site() {
    let a: TrackerAssignment = "24:6f:28:01:02:03/1=lk".parse().unwrap();
    assert_eq!(
        a,
        TrackerAssignment {
            key: TrackerKey::Mac([0x24, 0x6F, 0x28, 1, 2, 3]),
            sensor: 1,
            site: 2
        }
    );
    let a: TrackerAssignment = "10.0.0.7=root".parse().unwrap();
    assert_eq!(a.key, TrackerKey::Ip("10.0.0.7".parse().unwrap()));
    for bad in [
        "24:6F:28=lk",
        "24:6F:28:01:02:03=knee",
        "lk",
        "10.0.0.7/x=lk",
    ] {
        let e = bad.parse::<TrackerAssignment>().unwrap_err().to_string();
        assert!(e.contains(bad), "{e}");
    }
}

#[test]
fn a_tracker_assigned_while_running_poses_its_new_site() {
    let mut s = connected(vec![], 7000, 9);
    let key = s.trackers()[0].key;
    s.assign(TrackerAssignment {
        key,
        sensor: 0,
        site: 3,
    });
    let t = s.take(&data(2, Quat::IDENTITY, Vec3::ZERO), addr(7000), MS);
    assert_eq!(t.packets[0].device, 4, "the right knee's tracker now");
    // and it stays there when the tracker restarts
    s.take(&hello(0x58), addr(7000), 2 * MS);
    s.take(&tracker::sensor_info(1, 0, 16, 9), addr(7000), 3 * MS);
    assert_eq!(s.trackers()[0].site, Some(3));
}
