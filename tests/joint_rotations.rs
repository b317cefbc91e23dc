//! Both frames of x₀'s joint rotations (`PoserConfig::joint_rotations`) through both drivers:
//! the guidance's kinematic chain must be the one the decoder reads, or fitting the measured
//! orientations would pose other bones than the sensors'.

use std::path::Path;
use ultrapose::body::forward_kinematics;
use ultrapose::body::sensors::{ROOT_SENSOR, SENSOR_JOINTS};
use ultrapose::eval::predict;
use ultrapose::poser::drive::frame_driver::Driver;
use ultrapose::poser::drive::offline::Poser;
use ultrapose::poser::model::LoadedModel;
use ultrapose::poser::model::config::{JointRotations, PoserConfig};
use ultrapose::record::read_recording;
use ultrapose::settings::SampleSettings;
use ultrapose::signals::normalize::root_relative;

/// Mean angle (degrees) between the posed sensor bones and their measured orientations, both
/// relative to the root, over the demo's first frames.
fn sensor_bone_error(rotations: JointRotations, settings: &SampleSettings, driver: Driver) -> f32 {
    let cfg = PoserConfig {
        joint_rotations: rotations,
        ..PoserConfig::tiny()
    };
    let poser = Poser::new(LoadedModel::init("frames", cfg, SampleSettings::default()).unwrap());
    let (demo, _) = read_recording(Path::new("recordings/demo.mcap")).unwrap();
    let frames = &demo.frames[..40];
    let m = predict(&poser, frames, settings, driver).unwrap().motion;
    let mut sum = 0.0;
    for (f, frame) in frames.iter().enumerate() {
        let pose = forward_kinematics(&poser.skeleton, &m.local_rot[f], m.root[f]);
        let measured = root_relative(frame);
        for s in 0..ROOT_SENSOR {
            let posed = glam::Mat3::from_quat(
                pose.global_rot[0].conjugate() * pose.global_rot[SENSOR_JOINTS[s]],
            );
            let r = posed.transpose() * measured.ori[s];
            let cos = ((r.x_axis.x + r.y_axis.y + r.z_axis.z - 1.0) / 2.0).clamp(-1.0, 1.0);
            sum += cos.acos().to_degrees();
        }
    }
    sum / (frames.len() * ROOT_SENSOR) as f32
}

#[test]
fn the_guidance_fits_the_measured_bones_in_either_frame_on_both_drivers() {
    let unguided = SampleSettings {
        lambda: 0.0,
        refine_steps: 0,
        orientation_weight: 0.0,
        ..SampleSettings::default()
    };
    let guided = SampleSettings {
        noise_aware: false,
        ..SampleSettings::default()
    };
    // (local rows online are left out: from an untrained network's random pose, one frame's
    // refinement through the coupled chain gains too little to test reliably)
    let cases = [
        (JointRotations::Local, Driver::Offline),
        (JointRotations::RootRelative, Driver::Offline),
        (
            JointRotations::RootRelative,
            Driver::Online { lookahead: 0 },
        ),
    ];
    for (rotations, driver) in cases {
        let before = sensor_bone_error(rotations, &unguided, driver);
        let after = sensor_bone_error(rotations, &guided, driver);
        // an untrained network poses the bones anywhere; the orientation term pulls them to
        // the measurements: a wrong chain would pull other bones
        assert!(
            before > 30.0,
            "{rotations:?} {driver:?}: unguided {before}°"
        );
        assert!(
            after < 0.75 * before,
            "{rotations:?} {driver:?}: guided {after}° against unguided {before}°"
        );
        // root-relative rows are the sensor bones' own, so 200 refinement steps fit them
        // from anywhere (local rows couple each bone to its parents); how close depends on the
        // random network, which candle cannot seed on the CPU, so the bound leaves room for the
        // worst initialisations seen, on both drivers (online each row's correction is also
        // smoothed causally)
        if rotations == JointRotations::RootRelative {
            assert!(after < 20.0, "{driver:?}: guided {after}°");
        }
    }
}
