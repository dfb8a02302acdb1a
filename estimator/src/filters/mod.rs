//! The thesis's four attitude filters (§4.3) behind [`AttitudeFilter`], their settings, and a
//! registry that builds one by name.
//!
//! | name | filter | state | bias | GPS acceleration compensation |
//! |---|---|---|---|---|
//! | `nlcf` | [`Nlcf`], Mahony/Pflimlin complementary filter on SO(3) (eqs. 4.14–4.15) | attitude, gyro bias | yes | no |
//! | `ekf7s` | [`Ekf7s`], Jang & Liccardo's EKF (eqs. 4.16–4.19) | quaternion, gyro bias | yes | no |
//! | `mekf4s` | [`Mekf4s`], Ma et al.'s modified EKF (eqs. 4.20–4.31) | quaternion | no | yes |
//! | `mekf7s` | [`Mekf7s`], the thesis's own (eqs. 4.32–4.37) | quaternion, gyro bias | yes | yes |
//! | `mekf7s-tuned` | [`Mekf7s`] with the process noise tuned in Fig. 5.14 | quaternion, gyro bias | yes | yes |
//! | `robust` | [`crate::robust::RobustFilter`], not the thesis's: error-state KF (`estimator/ROBUST.md`) | quaternion, gyro bias and scale, accel bias, NE velocity | yes | GPS velocity |
//!
//! `robust` takes [`FilterSettings::robust`]: the `thesis` preset gives it
//! [`crate::robust::RobustConfig::thesis_head`] (the thesis's sensors), `broad` its defaults.
//!
//! Every filter takes its step from the samples' `t_us` (any rate; the thesis ran at 50 Hz),
//! initialises itself from the first accelerometer (and magnetometer) sample, skips the heading
//! correction when a sample has no magnetometer, and allocates nothing in a step. Where the
//! thesis's equations are wrong or do not fit the project's conventions, the code follows the
//! derivation recorded in `estimator/README.md`.

mod common;
mod ekf7s;
mod mekf;
mod nlcf;
mod settings;

pub use ekf7s::Ekf7s;
pub use mekf::{Mekf, Mekf4s, Mekf7s};
pub use nlcf::Nlcf;
pub use settings::{Ekf7sSettings, FilterSettings, MekfSettings, NlcfSettings, ProcessNoise};

use crate::filter::AttitudeFilter;

/// Every filter name [`by_name`] accepts, in the order of the thesis's Table 4.5.
/// `robust` (this project's own filter) comes last.
pub const NAMES: &[&str] = &[
    "nlcf",
    "ekf7s",
    "mekf4s",
    "mekf7s",
    "mekf7s-tuned",
    "robust",
];

/// A filter name [`by_name`] does not know.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown filter {name:?}; known filters: {}", NAMES.join(", "))]
pub struct UnknownFilter {
    /// The name as given.
    pub name: String,
}

/// One line saying what the filter named `name` is, for `estimator list`.
pub fn describe(name: &str) -> Option<&'static str> {
    Some(match canonical(name)? {
        "nlcf" => "NLCF: nonlinear complementary filter on SO(3) with gyro bias (eqs. 4.14-4.15)",
        "ekf7s" => {
            "EKF-7s: quaternion + gyro bias EKF, gravity projection and magnetic heading (4.16-4.19)"
        }
        "mekf4s" => {
            "mEKF-4s: quaternion EKF, GPS-compensated roll/pitch, tilt-compensated heading (4.20-4.31)"
        }
        "mekf7s" => "mEKF-7s: mEKF-4s + gyro bias, VTG velocities, GGA vertical speed (4.32-4.37)",
        "mekf7s-tuned" => {
            "mEKF-7s with the process noise tuned by innovation whiteness (Fig. 5.14)"
        }
        "robust" => {
            "robust: error-state KF, velocity-aided gravity, gated magnetometer (ROBUST.md)"
        }
        _ => return None,
    })
}

/// The canonical spelling of a filter name: case, `-` and `_` do not matter, so the thesis's
/// `mEKF-7s` and `EKF-7s` are accepted.
pub fn canonical(name: &str) -> Option<&'static str> {
    let squash = |s: &str| -> String {
        s.chars()
            .filter(|c| *c != '-' && *c != '_')
            .flat_map(char::to_lowercase)
            .collect()
    };
    let want = squash(name);
    NAMES.iter().copied().find(|n| squash(n) == want)
}

/// Why [`by_name`] could not build a filter.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BuildError {
    /// No filter has that name.
    #[error(transparent)]
    Unknown(#[from] UnknownFilter),
    /// The robust filter's settings are invalid.
    #[error(transparent)]
    Robust(#[from] crate::robust::RobustConfigError),
}

/// Builds the filter called `name` (see [`NAMES`]) with `settings`.
///
/// # Errors
/// [`BuildError::Unknown`] when no filter has that name, [`BuildError::Robust`] when
/// `settings.robust` does not validate.
pub fn by_name(
    name: &str,
    settings: &FilterSettings,
) -> Result<Box<dyn AttitudeFilter>, BuildError> {
    Ok(match canonical(name) {
        Some("nlcf") => Box::new(Nlcf::new(settings.nlcf.clone())),
        Some("ekf7s") => Box::new(Ekf7s::new(settings.ekf7s.clone())),
        Some("mekf4s") => Box::new(Mekf4s::new(settings.mekf4s.clone())),
        Some("mekf7s") => Box::new(Mekf7s::new(settings.mekf7s.clone())),
        Some("mekf7s-tuned") => Box::new(Mekf7s::with_name(
            MekfSettings {
                process: settings.mekf_tuned_process.clone(),
                ..settings.mekf7s.clone()
            },
            "mekf7s-tuned",
        )),
        Some("robust") => Box::new(crate::robust::RobustFilter::new(settings.robust)?),
        _ => {
            return Err(UnknownFilter {
                name: name.to_owned(),
            }
            .into());
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_name_builds_and_reports_itself() {
        let s = FilterSettings::default();
        for name in NAMES {
            let f = by_name(name, &s).unwrap();
            assert_eq!(f.name(), *name);
            assert!(describe(name).is_some());
        }
        assert_eq!(canonical("mEKF-7s"), Some("mekf7s"));
        assert_eq!(canonical("EKF_7S"), Some("ekf7s"));
        let err = by_name("ukf", &s).err().unwrap();
        assert!(err.to_string().contains("mekf7s"), "{err}");
        let bad = FilterSettings {
            robust: crate::robust::RobustConfig {
                align_s: -1.0,
                ..s.robust
            },
            ..s.clone()
        };
        assert!(matches!(
            by_name("robust", &bad),
            Err(BuildError::Robust(_))
        ));
        // The other filters do not look at the robust filter's settings.
        assert!(by_name("nlcf", &bad).is_ok());
    }
}
