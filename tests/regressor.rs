//! The regressor baseline (`ultrapose train --objective regression`): the same network with
//! x_t always zero, so it poses without a chain. Whatever the sampler, its steps and its seed,
//! the unguided poses of both drivers are one deterministic answer.

use std::path::Path;
use ultrapose::eval::predict;
use ultrapose::poser::drive::frame_driver::Driver;
use ultrapose::poser::drive::offline::Poser;
use ultrapose::poser::model::LoadedModel;
use ultrapose::poser::model::config::{Objective, PoserConfig};
use ultrapose::record::read_recording;
use ultrapose::settings::{SampleSettings, Sampler};

fn poser(objective: Objective) -> Poser {
    let cfg = PoserConfig {
        objective,
        ..PoserConfig::tiny()
    };
    Poser::new(LoadedModel::init("regressor", cfg, SampleSettings::default()).unwrap())
}

/// The left hip's rotation and the root of each pose `driver` gives with `settings`.
fn poses(poser: &Poser, settings: &SampleSettings, driver: Driver) -> Vec<f32> {
    let (demo, _) = read_recording(Path::new("recordings/demo.mcap")).unwrap();
    let frames = &demo.frames[..50];
    let m = predict(poser, frames, settings, driver).unwrap().motion;
    (0..m.len())
        .flat_map(|i| {
            let (q, r) = (m.local_rot[i][1], m.root[i]);
            [q.x, q.y, q.z, q.w, r.x, r.y, r.z]
        })
        .collect()
}

#[test]
fn a_regressor_poses_the_same_whatever_the_chain_and_a_diffusion_model_does_not() {
    let unguided = |sampler, steps, seed| SampleSettings {
        sampler,
        steps,
        seed,
        lambda: 0.0,
        ..SampleSettings::default()
    };
    for objective in [Objective::Regression, Objective::Diffusion] {
        let p = poser(objective);
        for driver in [Driver::Offline, Driver::Online { lookahead: 0 }] {
            let one = poses(&p, &unguided(Sampler::Ddim, 1, 0), driver);
            let other = poses(&p, &unguided(Sampler::Ddpm, 5, 9), driver);
            let diff = one
                .iter()
                .zip(&other)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0f32, f32::max);
            assert_eq!(one.len(), other.len());
            if objective == Objective::Regression {
                assert!(diff < 1e-5, "{driver:?}: the regressor moved by {diff}");
            } else {
                assert!(
                    diff > 1e-3,
                    "{driver:?}: the chain changed nothing ({diff})"
                );
            }
        }
    }
}
