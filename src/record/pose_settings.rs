//! What made a recording's predicted poses (the model, the driver, the sampling settings) as
//! its `PoseSettings` messages carry it: the settings as JSON, and the fields files from before
//! that carried.

use super::proto;
use super::recording::PoseSource;
use crate::settings::{DriverKind, Named, SampleSettings, Sampler, SettingError, SettingValue};

/// Pose settings a file carries that do not read.
#[derive(Debug, thiserror::Error)]
pub enum PoseSettingsError {
    #[error("pose settings: `{0}` is not a driver (offline or online)")]
    Driver(String),
    #[error("pose settings: sampler `{word}` {why}")]
    Sampler { word: String, why: &'static str },
    #[error("pose settings: {0}")]
    Json(#[from] serde_json::Error),
    #[error("pose settings: {0}")]
    Setting(#[from] SettingError),
}

/// The settings a predicted pose carries: which model, driver and sampling produced it.
pub fn pose_settings(model: &str, driver: DriverKind, s: &SampleSettings) -> proto::PoseSettings {
    proto::PoseSettings {
        model: model.to_owned(),
        driver: driver.word().to_owned(),
        settings: serde_json::to_string(s).expect("settings serialise"),
        ..Default::default()
    }
}

/// The same model and driver with other sampling settings (a settings change).
pub fn with_settings(p: &proto::PoseSettings, s: &SampleSettings) -> proto::PoseSettings {
    proto::PoseSettings {
        settings: serde_json::to_string(s).expect("settings serialise"),
        ..p.clone()
    }
}

/// What a file says made its predicted poses; an unknown driver, sampler or setting is an
/// error naming it.
pub fn pose_source(p: &proto::PoseSettings) -> Result<PoseSource, PoseSettingsError> {
    let driver = DriverKind::from_word(&p.driver)
        .ok_or_else(|| PoseSettingsError::Driver(p.driver.clone()))?;
    let settings = match p.settings.as_str() {
        "" => legacy_settings(p)?,
        json => serde_json::from_str(json)?,
    };
    settings.validate()?;
    Ok(PoseSource {
        model: p.model.clone(),
        driver,
        settings,
    })
}

/// The settings as files from before the `settings` field carried them.
fn legacy_settings(p: &proto::PoseSettings) -> Result<SampleSettings, PoseSettingsError> {
    let sampler = Sampler::parse(&p.sampler).map_err(|why| PoseSettingsError::Sampler {
        word: p.sampler.clone(),
        why,
    })?;
    Ok(SampleSettings {
        sampler,
        steps: p.steps as usize,
        lambda: p.lambda,
        guided_max_step: p.guided_max_step as usize,
        seed: p.seed,
        guidance_sigma: p.guidance_sigma,
        refine_steps: p.refine_steps as usize,
        orientation_weight: p.orientation_weight,
        noise_aware: p.noise_aware,
        hinge_weight: p.hinge_weight,
        ..SampleSettings::default()
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Why `p` does not read.
    fn why(p: &proto::PoseSettings) -> String {
        pose_source(p).unwrap_err().to_string()
    }

    #[test]
    fn pose_settings_read_back_as_written_and_name_what_is_wrong() {
        let settings = SampleSettings {
            lambda: 7.5,
            heading_drift: false,
            ..Default::default()
        };
        let written = pose_settings("m", DriverKind::Online, &settings);
        let read = pose_source(&written).unwrap();
        assert_eq!(
            (read.model.as_str(), read.driver),
            ("m", DriverKind::Online)
        );
        assert_eq!(read.settings, settings);
        let unknown = proto::PoseSettings {
            settings: r#"{"lambda": 1.0, "warp": 2}"#.into(),
            ..written.clone()
        };
        assert!(why(&unknown).contains("warp"));
        let out_of_range = proto::PoseSettings {
            settings: r#"{"lambda": -1.0}"#.into(),
            ..written.clone()
        };
        assert!(why(&out_of_range).contains("`lambda`"));
        let driver = proto::PoseSettings {
            driver: "batch".into(),
            ..written
        };
        assert!(why(&driver).contains("`batch`"));
        // a file from before the settings field: its own fields, and its sampler checked
        let legacy = proto::PoseSettings {
            model: "m".into(),
            driver: "offline".into(),
            sampler: "ddpm".into(),
            steps: 50,
            lambda: 3.0,
            ..Default::default()
        };
        let read = pose_source(&legacy).unwrap().settings;
        assert_eq!(
            (read.sampler, read.steps, read.lambda),
            (Sampler::Ddpm, 50, 3.0)
        );
        let legacy = proto::PoseSettings {
            sampler: "euler".into(),
            ..legacy
        };
        assert!(why(&legacy).contains("`euler`"));
    }
}
