//! Flight modes and the two numberings clients use for them.
//!
//! The vehicle has two modes: **Manual** (the safety pilot flies: outputs 1–4 from the RC
//! receiver) and **Auto** (outputs 1–4 from the gateway's actuator commands, while the
//! selector's gates allow it). Clients disagree on how to number them:
//!
//! | client | MANUAL | AUTO |
//! |---|---|---|
//! | pymavlink / MAVProxy (ArduPlane numbers) | `custom_mode` 0 | `custom_mode` 10 |
//! | MAVSDK / PX4 (main mode in bits 16–23, sub mode in 24–31) | main 1 | main 4 (AUTO), sub 4 (MISSION) |
//!
//! Requests are accepted in either shape ([`parse_custom_mode`], [`parse_do_set_mode`],
//! [`parse_standard_mode`]); what the vehicle reports follows `[vehicle] mode_numbering`
//! ([`ModeNumbering`], ArduPlane by default so that pymavlink's `flightmode` reads MANUAL /
//! AUTO).

use serde::Deserialize;

/// The vehicle's flight mode.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum FlightMode {
    /// The safety pilot flies (outputs 1–4 from the RC receiver).
    #[default]
    Manual,
    /// Outputs 1–4 from the gateway's actuator commands.
    Auto,
}

impl FlightMode {
    /// The name clients show (AVAILABLE_MODES `mode_name`, STATUSTEXT).
    pub fn name(self) -> &'static str {
        match self {
            FlightMode::Manual => "MANUAL",
            FlightMode::Auto => "AUTO",
        }
    }
}

/// How the vehicle numbers its modes in HEARTBEAT, CURRENT_MODE and AVAILABLE_MODES
/// (`[vehicle] mode_numbering`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ModeNumbering {
    /// ArduPlane's numbers: MANUAL 0, AUTO 10 (pymavlink, MAVProxy).
    #[default]
    Ardupilot,
    /// PX4's layout: main mode in bits 16–23 (MANUAL 1, AUTO 4), sub mode in bits 24–31
    /// (AUTO's MISSION 4) (MAVSDK).
    Px4,
}

/// ArduPlane's MANUAL.
pub const ARDUPLANE_MANUAL: u32 = 0;
/// ArduPlane's AUTO.
pub const ARDUPLANE_AUTO: u32 = 10;
/// PX4's main mode MANUAL.
pub const PX4_MAIN_MANUAL: u8 = 1;
/// PX4's main mode AUTO.
pub const PX4_MAIN_AUTO: u8 = 4;
/// PX4's main mode OFFBOARD (accepted as Auto: the gateway's Auto is flown by an offboard
/// controller's actuator commands).
pub const PX4_MAIN_OFFBOARD: u8 = 6;
/// PX4's AUTO sub mode MISSION.
pub const PX4_SUB_AUTO_MISSION: u8 = 4;

/// The `custom_mode` of `mode` in `numbering`.
pub fn custom_mode(mode: FlightMode, numbering: ModeNumbering) -> u32 {
    match (numbering, mode) {
        (ModeNumbering::Ardupilot, FlightMode::Manual) => ARDUPLANE_MANUAL,
        (ModeNumbering::Ardupilot, FlightMode::Auto) => ARDUPLANE_AUTO,
        (ModeNumbering::Px4, FlightMode::Manual) => px4_custom_mode(PX4_MAIN_MANUAL, 0),
        (ModeNumbering::Px4, FlightMode::Auto) => {
            px4_custom_mode(PX4_MAIN_AUTO, PX4_SUB_AUTO_MISSION)
        }
    }
}

/// PX4's `custom_mode` for a main and sub mode.
pub fn px4_custom_mode(main: u8, sub: u8) -> u32 {
    (u32::from(main) << 16) | (u32::from(sub) << 24)
}

/// A mode request the vehicle cannot follow.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ModeError {
    /// An ArduPlane mode number other than MANUAL 0 / AUTO 10.
    #[error("Mode {0} unsupported: MANUAL 0, AUTO 10")]
    UnsupportedArdupilot(u32),
    /// A PX4 main / sub mode other than MANUAL, AUTO(.MISSION) or OFFBOARD.
    #[error("PX4 mode {main}.{sub} unsupported: MANUAL, AUTO")]
    UnsupportedPx4 {
        /// Main mode (bits 16–23).
        main: u8,
        /// Sub mode (bits 24–31).
        sub: u8,
    },
    /// DO_SET_MODE without MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and without a base-mode flag
    /// that names a mode.
    #[error("Base mode {0:#x} names no mode")]
    BaseMode(u8),
    /// A standard mode (DO_SET_STANDARD_MODE) other than MISSION.
    #[error("Standard mode {0} unsupported: MISSION 6")]
    UnsupportedStandard(u32),
    /// A parameter that is not a whole number in range.
    #[error("Mode parameter {0} is not a mode number")]
    NotANumber(f32),
}

fn px4_mode(main: u8, sub: u8) -> Result<FlightMode, ModeError> {
    match (main, sub) {
        (PX4_MAIN_MANUAL, _) => Ok(FlightMode::Manual),
        (PX4_MAIN_AUTO, 0 | PX4_SUB_AUTO_MISSION) | (PX4_MAIN_OFFBOARD, _) => Ok(FlightMode::Auto),
        _ => Err(ModeError::UnsupportedPx4 { main, sub }),
    }
}

/// A SET_MODE / HEARTBEAT-style `custom_mode` in either shape: a value with bits 16–31 set is
/// PX4's layout, anything else an ArduPlane number.
///
/// # Errors
/// [`ModeError`] for a mode the vehicle does not have.
pub fn parse_custom_mode(custom_mode: u32) -> Result<FlightMode, ModeError> {
    if custom_mode >> 16 != 0 {
        let main = ((custom_mode >> 16) & 0xff) as u8;
        let sub = (custom_mode >> 24) as u8;
        return px4_mode(main, sub);
    }
    match custom_mode {
        ARDUPLANE_MANUAL => Ok(FlightMode::Manual),
        ARDUPLANE_AUTO => Ok(FlightMode::Auto),
        other => Err(ModeError::UnsupportedArdupilot(other)),
    }
}

fn whole_u8(x: f32) -> Result<u8, ModeError> {
    if (0.0..=255.0).contains(&x) && x.fract() == 0.0 {
        Ok(x as u8)
    } else {
        Err(ModeError::NotANumber(x))
    }
}

/// MAV_CMD_DO_SET_MODE: `p1` base mode, `p2` custom (main) mode, `p3` custom sub mode.
///
/// With MAV_MODE_FLAG_CUSTOM_MODE_ENABLED in `p1`: `p2` = 0 or 10 are ArduPlane's MANUAL and
/// AUTO; `p2` = 1 is PX4's MANUAL (ArduPlane's CIRCLE does not exist here, and Manual is always
/// safe to take); `p2` = 4 is PX4's AUTO when a sub mode is given (`p3` ≠ 0, as MAVSDK sends) or
/// when the vehicle numbers its modes PX4's way, and ArduPlane's ACRO (refused) otherwise;
/// `p2` = 6 is PX4's OFFBOARD. A `p2` of 65536 or more is a whole PX4 `custom_mode`. Without
/// the custom flag the base-mode flags decide: AUTO_ENABLED asks for Auto, MANUAL_INPUT_ENABLED
/// for Manual.
///
/// # Errors
/// [`ModeError`] for a mode the vehicle does not have or a parameter that is no mode number.
pub fn parse_do_set_mode(
    p1: f32,
    p2: f32,
    p3: f32,
    numbering: ModeNumbering,
) -> Result<FlightMode, ModeError> {
    const CUSTOM: u8 = 1;
    const AUTO_ENABLED: u8 = 4;
    const MANUAL_INPUT: u8 = 64;
    let base = whole_u8(p1)?;
    if base & CUSTOM == 0 {
        return if base & AUTO_ENABLED != 0 {
            Ok(FlightMode::Auto)
        } else if base & MANUAL_INPUT != 0 {
            Ok(FlightMode::Manual)
        } else {
            Err(ModeError::BaseMode(base))
        };
    }
    if (65536.0..=u32::MAX as f32).contains(&p2) && p2.fract() == 0.0 {
        return parse_custom_mode(p2 as u32);
    }
    let main = whole_u8(p2)?;
    let sub = if p3 == 0.0 { 0 } else { whole_u8(p3)? };
    match main {
        0 => Ok(FlightMode::Manual),
        10 if sub == 0 => Ok(FlightMode::Auto),
        PX4_MAIN_MANUAL => Ok(FlightMode::Manual),
        PX4_MAIN_AUTO if sub != 0 || numbering == ModeNumbering::Px4 => px4_mode(main, sub),
        PX4_MAIN_OFFBOARD => Ok(FlightMode::Auto),
        other if sub != 0 => Err(ModeError::UnsupportedPx4 { main: other, sub }),
        other => Err(ModeError::UnsupportedArdupilot(u32::from(other))),
    }
}

/// MAV_STANDARD_MODE_MISSION, the standard mode of Auto.
pub const STANDARD_MODE_MISSION: u32 = 6;

/// MAV_CMD_DO_SET_STANDARD_MODE's `p1`: MISSION (6) is Auto. Manual has no standard mode
/// (MAV_STANDARD_MODE_NON_STANDARD 0 names none), so it cannot be asked for this way.
///
/// # Errors
/// [`ModeError::UnsupportedStandard`] for any other standard mode.
pub fn parse_standard_mode(p1: f32) -> Result<FlightMode, ModeError> {
    let m = whole_u8(p1)?;
    if u32::from(m) == STANDARD_MODE_MISSION {
        Ok(FlightMode::Auto)
    } else {
        Err(ModeError::UnsupportedStandard(u32::from(m)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn both_numberings_round_trip() {
        for n in [ModeNumbering::Ardupilot, ModeNumbering::Px4] {
            for m in [FlightMode::Manual, FlightMode::Auto] {
                assert_eq!(parse_custom_mode(custom_mode(m, n)), Ok(m), "{n:?} {m:?}");
            }
        }
        assert_eq!(custom_mode(FlightMode::Auto, ModeNumbering::Ardupilot), 10);
        assert_eq!(
            custom_mode(FlightMode::Auto, ModeNumbering::Px4),
            0x0404_0000
        );
        assert_eq!(
            custom_mode(FlightMode::Manual, ModeNumbering::Px4),
            0x0001_0000
        );
    }

    #[test]
    fn clients_requests_are_understood() {
        let a = ModeNumbering::Ardupilot;
        // pymavlink set_mode('AUTO') / ('MANUAL').
        assert_eq!(parse_do_set_mode(1.0, 10.0, 0.0, a), Ok(FlightMode::Auto));
        assert_eq!(parse_do_set_mode(1.0, 0.0, 0.0, a), Ok(FlightMode::Manual));
        // MAVSDK start_mission (AUTO.MISSION) and manual.
        assert_eq!(parse_do_set_mode(129.0, 4.0, 4.0, a), Ok(FlightMode::Auto));
        assert_eq!(
            parse_do_set_mode(129.0, 1.0, 0.0, a),
            Ok(FlightMode::Manual)
        );
        // MAVSDK hold (AUTO.LOITER) is not our Auto.
        assert!(parse_do_set_mode(129.0, 4.0, 3.0, a).is_err());
        // ArduPlane ACRO is refused, PX4 AUTO without sub mode only in PX4 numbering.
        assert_eq!(
            parse_do_set_mode(1.0, 4.0, 0.0, a),
            Err(ModeError::UnsupportedArdupilot(4))
        );
        assert_eq!(
            parse_do_set_mode(1.0, 4.0, 0.0, ModeNumbering::Px4),
            Ok(FlightMode::Auto)
        );
        // Whole PX4 custom_mode in p2.
        assert_eq!(
            parse_do_set_mode(1.0, 65536.0, 0.0, a),
            Ok(FlightMode::Manual)
        );
        // Base-mode flags only.
        assert_eq!(parse_do_set_mode(4.0, 0.0, 0.0, a), Ok(FlightMode::Auto));
        assert_eq!(parse_do_set_mode(64.0, 0.0, 0.0, a), Ok(FlightMode::Manual));
        assert!(parse_do_set_mode(0.0, 0.0, 0.0, a).is_err());
        for bad in [f32::NAN, -1.0, 2.5, 1e9] {
            assert!(parse_do_set_mode(1.0, bad, 0.0, a).is_err(), "{bad}");
            assert!(parse_do_set_mode(bad, 10.0, 0.0, a).is_err(), "{bad}");
        }
        assert!(parse_custom_mode(5).is_err());
        assert!(parse_custom_mode(px4_custom_mode(2, 0)).is_err());
        assert_eq!(
            parse_custom_mode(px4_custom_mode(PX4_MAIN_OFFBOARD, 0)),
            Ok(FlightMode::Auto)
        );
    }

    #[test]
    fn standard_modes() {
        assert_eq!(parse_standard_mode(6.0), Ok(FlightMode::Auto));
        assert!(parse_standard_mode(0.0).is_err());
        assert!(parse_standard_mode(1.0).is_err());
        assert!(parse_standard_mode(f32::INFINITY).is_err());
    }

    #[test]
    fn numbering_reads_from_toml() {
        #[derive(Deserialize)]
        struct T {
            n: ModeNumbering,
        }
        assert_eq!(
            toml::from_str::<T>("n = \"px4\"").unwrap().n,
            ModeNumbering::Px4
        );
        assert_eq!(
            toml::from_str::<T>("n = \"ardupilot\"").unwrap().n,
            ModeNumbering::Ardupilot
        );
        assert!(toml::from_str::<T>("n = \"arducopter\"").is_err());
    }
}
