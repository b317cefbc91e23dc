//! The sampling settings, from one source: each setting is declared once, in
//! [`sample_settings!`] below, with its doc, type and default; the struct, its defaults, its
//! table of names and help ([`SETTINGS`], from which the CLI builds its flags), setting one by
//! name from text ([`SampleSettings::set`]) and the range check ([`SampleSettings::validate`])
//! all come from that one list. Recordings and model files store the struct through serde, so a
//! new setting needs only its line here and its widget in the app's model panel.

use serde::{Deserialize, Serialize};

/// The reverse chain's sampler.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Sampler {
    Ddpm,
    Ddim,
}

impl Named for Sampler {
    const NAMES: &'static [(Self, &'static str, &'static str)] = &[
        (
            Sampler::Ddpm,
            "ddpm",
            "every step of the schedule's stochastic chain",
        ),
        (Sampler::Ddim, "ddim", "a few deterministic steps"),
    ];
}

impl std::fmt::Display for Sampler {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.word())
    }
}

/// Which driver posed a recording, as recordings name it.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DriverKind {
    #[default]
    Offline,
    Online,
}

impl Named for DriverKind {
    const NAMES: &'static [(Self, &'static str, &'static str)] = &[
        (
            DriverKind::Offline,
            "offline",
            "windows smoothed over both sides",
        ),
        (
            DriverKind::Online,
            "online",
            "one pose per frame, no lookahead",
        ),
    ];
}

impl std::fmt::Display for DriverKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.word())
    }
}

/// A closed set of values named by words: a command's choices, a file's words. The library's
/// enums name their values here (no command-line crate in the core types); the command line
/// builds its choices, with their help, from [`Named::NAMES`].
pub trait Named: Sized + Copy + PartialEq + 'static {
    /// Each value with its word and a line of help.
    const NAMES: &'static [(Self, &'static str, &'static str)];

    /// The value's word.
    fn word(self) -> &'static str {
        Self::NAMES
            .iter()
            .find(|(v, _, _)| *v == self)
            .map_or("", |(_, w, _)| w)
    }

    /// The value a word names.
    fn from_word(word: &str) -> Option<Self> {
        Self::NAMES
            .iter()
            .find(|(_, w, _)| *w == word)
            .map(|(v, _, _)| *v)
    }
}

/// A setting given a value it cannot take, or a name no setting has.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SettingError {
    #[error("sampling setting `{setting}`: `{value}` {why}")]
    Value {
        setting: &'static str,
        value: String,
        why: String,
    },
    #[error("no sampling setting is named `{0}`")]
    Unknown(String),
}

/// A type a setting can have: read from text (the CLI's flags) and range-checked.
pub trait SettingValue: Sized {
    /// The words it takes, for the help and the CLI's completion; none for a number.
    fn choices() -> Vec<&'static str> {
        Vec::new()
    }
    fn parse(text: &str) -> Result<Self, &'static str>;
    /// Whether the value is in range; the reason where not.
    fn check(&self) -> Result<(), &'static str> {
        Ok(())
    }
}

impl SettingValue for f32 {
    fn parse(text: &str) -> Result<Self, &'static str> {
        text.trim().parse().map_err(|_| "is not a number")
    }
    /// Every real-valued setting is a weight or a width: finite and not negative.
    fn check(&self) -> Result<(), &'static str> {
        match self.is_finite() && *self >= 0.0 {
            true => Ok(()),
            false => Err("must be a finite number ≥ 0"),
        }
    }
}

macro_rules! whole_number_setting {
    ($($t:ty),+) => {$(
        impl SettingValue for $t {
                    fn parse(text: &str) -> Result<Self, &'static str> {
                text.trim()
                    .parse()
                    .map_err(|_| "is not a whole number ≥ 0")
            }
        }
    )+};
}

whole_number_setting!(usize, u64);

impl Named for bool {
    const NAMES: &'static [(Self, &'static str, &'static str)] =
        &[(true, "true", "on"), (false, "false", "off")];
}

/// A setting of words (a sampler, on or off) takes the words its type names.
impl<T: Named> SettingValue for T {
    fn choices() -> Vec<&'static str> {
        T::NAMES.iter().map(|(_, w, _)| *w).collect()
    }
    fn parse(text: &str) -> Result<Self, &'static str> {
        T::from_word(text.trim()).ok_or("is not one of the words it takes")
    }
}

/// One setting as the CLI and help texts see it.
#[derive(Clone, Copy, Debug)]
pub struct Setting {
    /// The field's name (the CLI flag is it with `-` for `_`).
    pub name: &'static str,
    /// Its doc comment.
    pub help: &'static str,
    /// The words it takes; none for a number.
    pub choices: fn() -> Vec<&'static str>,
}

impl Setting {
    /// Its doc as one line of prose, without the closing full stop: a flag's help, a widget's
    /// hover text.
    pub fn text(&self) -> String {
        let text = self.help.split_whitespace().collect::<Vec<_>>().join(" ");
        text.trim_end_matches('.').to_owned()
    }

    /// The setting named `name`.
    pub fn named(name: &str) -> Option<&'static Setting> {
        SETTINGS.iter().find(|s| s.name == name)
    }
}

macro_rules! sample_settings {
    ($($(#[doc = $doc:literal])+ $name:ident: $ty:ty = $default:expr;)+) => {
        /// How to sample: the settings a user can change at run time (the app's model panel).
        /// A file that lacks one takes its default; one it names that does not exist is an error.
        #[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
        #[serde(default, deny_unknown_fields)]
        pub struct SampleSettings {
            $($(#[doc = $doc])+ pub $name: $ty,)+
            /// σ (frames) of the smoothing of the refinement's total correction: not a setting
            /// of its own but [`CORRECTION_SIGMA`], widened for noisy orientations by
            /// [`SampleSettings::for_orientation_noise`].
            #[serde(skip)]
            pub correction_sigma: f32,
        }

        impl Default for SampleSettings {
            fn default() -> Self {
                SampleSettings {
                    $($name: $default,)+
                    correction_sigma: CORRECTION_SIGMA,
                }
            }
        }

        /// Every sampling setting, in declaration order.
        pub const SETTINGS: &[Setting] = &[$(Setting {
            name: stringify!($name),
            help: concat!($($doc, "\n"),+),
            choices: <$ty as SettingValue>::choices,
        }),+];

        impl SampleSettings {
            /// Sets the setting `name` from text, range-checked.
            pub fn set(&mut self, name: &str, value: &str) -> Result<(), SettingError> {
                match name {
                    $(stringify!($name) => {
                        let v = <$ty as SettingValue>::parse(value)
                            .and_then(|v| v.check().map(|()| v))
                            .map_err(|why| SettingError::Value {
                                setting: stringify!($name),
                                value: value.to_owned(),
                                why: why.to_owned(),
                            })?;
                        self.$name = v;
                    })+
                    _ => return Err(SettingError::Unknown(name.to_owned())),
                }
                Ok(())
            }

            /// Every setting in range (a file's values, or ones set in code).
            pub fn validate(&self) -> Result<(), SettingError> {
                $(SettingValue::check(&self.$name).map_err(|why| SettingError::Value {
                    setting: stringify!($name),
                    value: format!("{:?}", self.$name),
                    why: why.to_owned(),
                })?;)+
                if self.steps == 0 {
                    return Err(SettingError::Value {
                        setting: "steps",
                        value: "0".into(),
                        why: "must be at least 1".into(),
                    });
                }
                Ok(())
            }
        }
    };
}

sample_settings! {
    /// The sampler of the reverse chain.
    sampler: Sampler = Sampler::Ddim;
    /// Number of sampling steps (DDPM uses every step of the schedule when equal to T).
    steps: usize = 10;
    /// Guidance weight λ (0 turns UWB guidance off); chosen on the validation split with the
    /// noise-aware term (docs/results.md, "Guidance weight λ"), where the reference's
    /// 500 diverges.
    lambda: f32 = 20.0;
    /// Guidance acts on schedule steps up to this one (the reference: 20).
    guided_max_step: usize = 20;
    /// Seed of the sampler's noise.
    seed: u64 = 0;
    /// Temporal smoothing of the guidance gradient, frames (σ of a Gaussian; 0: none).
    guidance_sigma: f32 = 6.0;
    /// Steps of guided refinement of the final sample (heavy-ball descent on the guidance loss).
    refine_steps: usize = 200;
    /// Weight of the IMU-orientation term of the guidance (0: UWB distances only, as the paper).
    orientation_weight: f32 = 10.0;
    /// Noise-aware guidance: each pair weighed by its expected noise, held samples not counted
    /// again, measured distances far longer than the pose taken as outliers, the orientation
    /// term weighed down by the orientations' per-frame noise and each pair by its ranging noise
    /// that reads short (both read off the session).
    noise_aware: bool = true;
    /// Weight of the guidance's hinge prior (0: none): knees and elbows only bend, about one
    /// axis of the limb above them, so the measured shanks and forearms fix the thighs' and
    /// upper arms' twist.
    hinge_weight: f32 = 10.0;
    /// Heading-drift correction: each knee and wrist sensor's heading drift, seen by its hinge
    /// against the posed limb, taken off its orientation from a session's 30th second on.
    heading_drift: bool = true;
    /// Orientation filter (the online driver): each sensor's orientation filtered at constant
    /// angular velocity for the per-frame noise read off the stream, so noisy orientations do
    /// not shake the pose; clean ones pass almost untouched.
    orientation_filter: bool = true;
}

/// σ (frames) of the smoothing of the refinement's total correction. Fitting each frame's
/// measurements exactly would add jitter that the sampled motion does not have.
pub const CORRECTION_SIGMA: f32 = 4.0;

/// The pose error (rad per axis) the orientation term is there to fix: the noise-aware term
/// trusts orientations of per-frame noise σ by σ_T² / (σ_T² + σ²) of w_R, all of it for clean
/// sensors.
pub const ORIENTATION_TRUST_SIGMA: f32 = 0.1;

impl SampleSettings {
    /// These settings for orientations whose per-frame noise is `sigma` (rad per axis, as
    /// `signals::estimate` reads it off the window): noise-aware, the orientation term counts
    /// in inverse proportion to its expected error, the network's plus the sensors', and the
    /// refinement's correction is smoothed over 1/√trust as many frames, so it fits the
    /// orientations' noise less (docs/method.md, "Noise-aware guidance").
    pub fn for_orientation_noise(&self, sigma: Option<f32>) -> Self {
        let trust = self.orientation_trust(sigma);
        SampleSettings {
            orientation_weight: self.orientation_weight * trust,
            correction_sigma: CORRECTION_SIGMA / trust.sqrt(),
            ..self.clone()
        }
    }

    /// What share of the orientation term orientations of per-frame noise `sigma` get:
    /// σ_T² / (σ_T² + σ²) when noise-aware, else all.
    pub fn orientation_trust(&self, sigma: Option<f32>) -> f32 {
        match (self.noise_aware, sigma) {
            (true, Some(s)) => {
                let t2 = ORIENTATION_TRUST_SIGMA * ORIENTATION_TRUST_SIGMA;
                t2 / (t2 + s * s)
            }
            _ => 1.0,
        }
    }

    /// The same sampler with the network on its own: no guidance, no refinement, no
    /// orientation term.
    pub fn network_alone(&self) -> Self {
        SampleSettings {
            lambda: 0.0,
            refine_steps: 0,
            orientation_weight: 0.0,
            hinge_weight: 0.0,
            ..self.clone()
        }
    }

    /// One line for status panels and event logs.
    pub fn summary(&self) -> String {
        format!(
            "{} {} steps, λ {}, guided steps ≤ {}, refine {}, orientation weight {}, hinge weight {}, σ {}, seed {}{}",
            self.sampler,
            self.steps,
            self.lambda,
            self.guided_max_step,
            self.refine_steps,
            self.orientation_weight,
            self.hinge_weight,
            self.guidance_sigma,
            self.seed,
            if self.noise_aware {
                ", noise-aware"
            } else {
                ""
            }
        )
    }
}

/// A value given as text (a tracker's site, an allowed source, an outage, a sensor file's site)
/// that does not read as what it names.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("'{text}': expected {expected}")]
pub struct BadValue {
    pub text: String,
    pub expected: &'static str,
}

impl BadValue {
    pub fn new(text: &str, expected: &'static str) -> Self {
        BadValue {
            text: text.to_owned(),
            expected,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn noisy_orientations_weigh_less_only_in_the_noise_aware_term() {
        let s = SampleSettings::default();
        let w = |s: &SampleSettings, sigma| s.for_orientation_noise(sigma).orientation_weight;
        let widths = |s: &SampleSettings, sigma| s.for_orientation_noise(sigma).correction_sigma;
        // uip's per-frame noise σ with the term's σ_T: σ_T² / (σ_T² + σ²) of w_R, and the
        // refinement's correction smoothed over the square root of its inverse as many frames
        assert!((w(&s, Some(0.15)) - 10.0 * 0.01 / 0.0325).abs() < 1e-4);
        assert!((widths(&s, Some(0.15)) - CORRECTION_SIGMA * 3.25f32.sqrt()).abs() < 1e-4);
        assert!((w(&s, Some(0.001)) - 10.0).abs() < 1e-2);
        assert!((widths(&s, Some(0.001)) - CORRECTION_SIGMA).abs() < 1e-3);
        assert_eq!(w(&s, None), 10.0);
        assert_eq!(widths(&s, None), CORRECTION_SIGMA);
        let plain = SampleSettings {
            noise_aware: false,
            ..s
        };
        assert_eq!(w(&plain, Some(0.15)), 10.0);
        assert_eq!(widths(&plain, Some(0.15)), CORRECTION_SIGMA);
    }

    #[test]
    fn every_setting_is_set_by_name_and_range_checked() {
        let mut s = SampleSettings::default();
        s.set("lambda", "5").unwrap();
        s.set("sampler", "ddpm").unwrap();
        s.set("heading_drift", "false").unwrap();
        assert_eq!(
            (s.lambda, s.sampler, s.heading_drift),
            (5.0, Sampler::Ddpm, false)
        );
        let err = s.set("lambda", "-1").unwrap_err().to_string();
        assert!(err.contains("`lambda`") && err.contains("≥ 0"), "{err}");
        assert!(s.set("sampler", "euler").is_err());
        assert_eq!(
            s.set("lamda", "1"),
            Err(SettingError::Unknown("lamda".into()))
        );
        let names: Vec<_> = SETTINGS.iter().map(|s| s.name).collect();
        let json = serde_json::to_value(SampleSettings::default()).unwrap();
        let fields: Vec<_> = json.as_object().unwrap().keys().cloned().collect();
        let mut sorted = names.iter().map(|n| n.to_string()).collect::<Vec<_>>();
        sorted.sort();
        assert_eq!(
            sorted, fields,
            "the table and the serialised struct name the same settings"
        );
        assert!(SETTINGS.iter().all(|s| !s.help.trim().is_empty()));
    }

    #[test]
    fn a_file_names_only_settings_that_exist() {
        let partial: SampleSettings = serde_json::from_str(r#"{"lambda": 3.0}"#).unwrap();
        assert_eq!(partial.lambda, 3.0);
        assert_eq!(partial.refine_steps, SampleSettings::default().refine_steps);
        let err = serde_json::from_str::<SampleSettings>(r#"{"lambada": 3.0}"#).unwrap_err();
        assert!(err.to_string().contains("lambada"), "{err}");
        let err = serde_json::from_str::<SampleSettings>(r#"{"sampler": "euler"}"#).unwrap_err();
        assert!(err.to_string().contains("euler"), "{err}");
        let bad = SampleSettings {
            steps: 0,
            ..Default::default()
        };
        assert!(bad.validate().is_err());
        assert!(SampleSettings::default().validate().is_ok());
    }
}
