//! Parameters: a fixed table of REAL32 values, persisted to a text file.
//!
//! Every value is a `f32` sent as `MAV_PARAM_TYPE_REAL32`, so QGroundControl, MAVSDK,
//! pymavlink and MAVProxy all read the same number. The table's order is fixed at start-up,
//! which gives every parameter a stable `param_index` and the list no gaps.
//!
//! The file holds one `NAME VALUE` pair per line (`#` starts a comment); it is written to a
//! temporary file next to it and renamed over it, so a crash never leaves half a file.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use super::streams::{StreamId, StreamRates};

/// The longest parameter name MAVLink carries.
pub const MAX_NAME_LEN: usize = 16;

/// One parameter's definition and value.
#[derive(Debug, Clone, PartialEq)]
pub struct Param {
    /// Name, at most [`MAX_NAME_LEN`] ASCII characters.
    pub name: &'static str,
    /// Current value.
    pub value: f32,
    /// Value when nothing is stored.
    pub default: f32,
    /// Smallest accepted value.
    pub min: f32,
    /// Largest accepted value.
    pub max: f32,
}

/// Errors of the parameter store.
#[derive(Debug, thiserror::Error)]
pub enum ParamsError {
    /// The parameter file exists but could not be read.
    #[error("cannot read parameter file {path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// A line of the parameter file is not `NAME VALUE`.
    #[error("parameter file {path}, line {line}: expected {expected}, found {found:?}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What the line should have held.
        expected: String,
        /// What it held.
        found: String,
    },
    /// The parameter file could not be written.
    #[error("cannot write parameter file {path}: {source}")]
    Write {
        /// The file (or its temporary sibling).
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
}

/// Why a PARAM_SET was not applied.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ParamSetError {
    /// No parameter of that name.
    #[error("no parameter named {0:?}")]
    Unknown(String),
    /// The value is outside the parameter's range (or not a number).
    #[error("{name} = {value} is outside [{min}, {max}]")]
    OutOfRange {
        /// The parameter.
        name: &'static str,
        /// The value asked for.
        value: f32,
        /// Smallest accepted value.
        min: f32,
        /// Largest accepted value.
        max: f32,
    },
}

const ACT_MIN: [&str; 8] = [
    "ACT1_MIN", "ACT2_MIN", "ACT3_MIN", "ACT4_MIN", "ACT5_MIN", "ACT6_MIN", "ACT7_MIN", "ACT8_MIN",
];
const ACT_MAX: [&str; 8] = [
    "ACT1_MAX", "ACT2_MAX", "ACT3_MAX", "ACT4_MAX", "ACT5_MAX", "ACT6_MAX", "ACT7_MAX", "ACT8_MAX",
];
const ACT_TRIM: [&str; 8] = [
    "ACT1_TRIM",
    "ACT2_TRIM",
    "ACT3_TRIM",
    "ACT4_TRIM",
    "ACT5_TRIM",
    "ACT6_TRIM",
    "ACT7_TRIM",
    "ACT8_TRIM",
];

/// Selector gate (a): head cycles the DSP heartbeat counter may stand still before the gateway
/// falls back to Manual (overrides `[selector] head_heartbeat_cycles` when set).
pub const SEL_HB_CYCLES: &str = "SEL_HB_CYCLES";
/// Selector gate (c): seconds without the controlling client's heartbeat before Auto is
/// dropped or refused (overrides `[selector] controller_timeout_ms` when set).
pub const SEL_GCS_TMO_S: &str = "SEL_GCS_TMO_S";
/// The output channel (1–8) that drives the throttle, for VFR_HUD.throttle.
pub const THR_CHAN: &str = "THR_CHAN";
/// NLCF attitude gain k, rad/s (eq. 4.15).
pub const ATT_NLCF_KP: &str = "ATT_NLCF_KP";
/// NLCF bias gain Γ, 1/s.
pub const ATT_NLCF_KI: &str = "ATT_NLCF_KI";
/// NLCF weight of the magnetometer axes.
pub const ATT_NLCF_MAG_W: &str = "ATT_NLCF_MAG_W";
/// mEKF: GPS acceleration compensation only above this speed, m/s.
pub const ATT_GPS_MIN_V: &str = "ATT_GPS_MIN_V";
/// mEKF: a GPS solution older than this no longer compensates, s.
pub const ATT_GPS_TMO_S: &str = "ATT_GPS_TMO_S";
/// mEKF: compensate the vertical acceleration from the GPS altitude (0/1).
pub const ATT_GPS_VERT: &str = "ATT_GPS_VERT";
/// Battery voltage counted as empty, V.
pub const BATT_V_EMPTY: &str = "BATT_V_EMPTY";
/// Which pre-arm checks run, ArduPilot's bitmask (MAVProxy's `arm check` / `arm uncheck`
/// set it): 1 = all, 0 = none, else the bits of [`super::telemetry::arming_check`].
pub const ARMING_CHECK: &str = "ARMING_CHECK";
/// Battery voltage counted as full, V.
pub const BATT_V_FULL: &str = "BATT_V_FULL";

/// The gyro's zero-rate offsets, rad/s, ArduPilot's names: what the pre-flight gyro
/// calibration measured (or a client set), taken off the rate the attitude filter integrates.
pub const INS_GYROFFS: [&str; 3] = ["INS_GYROFFS_X", "INS_GYROFFS_Y", "INS_GYROFFS_Z"];
/// The airspeed sensor's zero offset, Pa, ArduPilot's name: what the pre-flight airspeed
/// calibration measured, taken off the differential pressure.
pub const ARSPD_OFFSET: &str = "ARSPD_OFFSET";

/// The board's mounting trim, roll (X) and pitch (Y), rad, ArduPilot's names: what the level
/// calibration measured, the reported attitude turned by it.
pub const AHRS_TRIM: [&str; 2] = ["AHRS_TRIM_X", "AHRS_TRIM_Y"];

/// The geofence is checked (0/1, [`super::fence`]); MAVProxy's `fence enable` /
/// `fence disable` and MAV_CMD_DO_FENCE_ENABLE set it.
pub const FENCE_ENABLE: &str = "FENCE_ENABLE";
/// What a breach does: 1 = Auto falls back to Manual (the safety pilot flies), 0 = it is only
/// reported.
pub const FENCE_ACTION: &str = "FENCE_ACTION";
/// The ceiling above home, m (0 = none).
pub const FENCE_ALT_MAX: &str = "FENCE_ALT_MAX";
/// The largest distance from home, m (0 = none).
pub const FENCE_RADIUS: &str = "FENCE_RADIUS";

/// The names of output `channel`'s (1-based) `ACTn_MIN` and `ACTn_MAX`; out-of-range
/// channels give channel 1's.
pub fn actuator_range_names(channel: usize) -> (&'static str, &'static str) {
    let i = channel.clamp(1, 8) - 1;
    (ACT_MIN[i], ACT_MAX[i])
}

/// The parameter table with stream rates taken from `rates` and the selector's bounds from
/// `selector` as defaults (so that a ground station reads the bounds in force).
pub fn table(rates: &StreamRates, selector: &crate::selector::SelectorConfig) -> Vec<Param> {
    fn p(name: &'static str, default: f32, min: f32, max: f32) -> Param {
        Param {
            name,
            value: default,
            default,
            min,
            max,
        }
    }
    let mut t = Vec::with_capacity(StreamId::COUNT + 48);
    for id in StreamId::ALL {
        t.push(p(
            id.param_name(),
            rates.get(id),
            0.0,
            super::streams::MAX_RATE_HZ,
        ));
    }
    // The defaults are `[selector]`'s (5 cycles and 3 s unless configured), within the
    // ranges `[selector]` allows.
    t.push(p(
        SEL_HB_CYCLES,
        selector.head_heartbeat_cycles as f32,
        1.0,
        250.0,
    ));
    t.push(p(
        SEL_GCS_TMO_S,
        selector.controller_timeout_ms as f32 / 1000.0,
        0.1,
        60.0,
    ));
    for i in 0..8 {
        t.push(p(ACT_MIN[i], 1000.0, 800.0, 2200.0));
        t.push(p(ACT_MAX[i], 2000.0, 800.0, 2200.0));
        t.push(p(ACT_TRIM[i], 1500.0, 800.0, 2200.0));
    }
    t.push(p(THR_CHAN, 3.0, 1.0, 4.0));
    // Slew-rate limit of every commanded output, µs/s (0 = none): full travel in 0.25 s.
    t.push(p(super::control::ACT_SLEW, 4000.0, 0.0, 100_000.0));
    let f = estimator::filters::FilterSettings::thesis();
    t.push(p(ATT_NLCF_KP, f.nlcf.k_p_rad_s as f32, 0.0, 50.0));
    t.push(p(ATT_NLCF_KI, f.nlcf.k_i_per_s as f32, 0.0, 10.0));
    t.push(p(ATT_NLCF_MAG_W, f.nlcf.mag_weight as f32, 0.0, 10.0));
    t.push(p(
        ATT_GPS_MIN_V,
        f.mekf7s.gps_min_speed_m_s as f32,
        0.0,
        50.0,
    ));
    t.push(p(ATT_GPS_TMO_S, f.mekf7s.gps_timeout_s as f32, 0.0, 10.0));
    t.push(p(
        ATT_GPS_VERT,
        if f.mekf7s.gps_vertical { 1.0 } else { 0.0 },
        0.0,
        1.0,
    ));
    // A 3-cell LiPo on the processing battery.
    t.push(p(BATT_V_EMPTY, 9.9, 0.0, 60.0));
    t.push(p(BATT_V_FULL, 12.6, 0.0, 60.0));
    // Up to MAVProxy's full mask, 25 bits with bit 0 clear (a REAL32 holds every integer to
    // 2^24 and the even ones to 2^25).
    t.push(p(ARMING_CHECK, 1.0, 0.0, 33_554_430.0));
    let gyro_max = super::calibration::GYRO_OFFSET_MAX_RAD_S as f32;
    for name in INS_GYROFFS {
        t.push(p(name, 0.0, -gyro_max, gyro_max));
    }
    // What the calibration accepts: more is no sensor's offset, and a wrong offset moves the
    // airspeed that tells the vehicle it is flying.
    let aspd_max = super::calibration::AIRSPEED_OFFSET_MAX_PA as f32;
    t.push(p(ARSPD_OFFSET, 0.0, -aspd_max, aspd_max));
    let trim_max = super::calibration::LEVEL_TRIM_MAX_RAD as f32;
    for name in AHRS_TRIM {
        t.push(p(name, 0.0, -trim_max, trim_max));
    }
    // A fence that is uploaded is enforced: nothing is checked until there is one (or a
    // ceiling or radius is set).
    t.push(p(FENCE_ENABLE, 1.0, 0.0, 1.0));
    t.push(p(FENCE_ACTION, 1.0, 0.0, 1.0));
    t.push(p(FENCE_ALT_MAX, 0.0, 0.0, 10_000.0));
    t.push(p(FENCE_RADIUS, 0.0, 0.0, 100_000.0));
    t
}

/// The sensor offsets and trim the `INS_GYROFFS_*`, `ARSPD_OFFSET` and `AHRS_TRIM_*`
/// parameters hold.
pub fn sensor_offsets(p: &Params) -> crate::adapter::SensorOffsets {
    let value = |name| f64::from(p.value(name).unwrap_or(0.0));
    crate::adapter::SensorOffsets {
        gyro_rad_s: nalgebra::Vector3::from(INS_GYROFFS.map(value)),
        diff_pressure_pa: value(ARSPD_OFFSET),
        trim_roll_rad: value(AHRS_TRIM[0]),
        trim_pitch_rad: value(AHRS_TRIM[1]),
    }
}

/// Whether `name` is one of the calibration's parameters.
pub fn is_calibration(name: &str) -> bool {
    INS_GYROFFS.contains(&name) || name == ARSPD_OFFSET || AHRS_TRIM.contains(&name)
}

/// The parameter store.
#[derive(Debug)]
pub struct Params {
    table: Vec<Param>,
    path: Option<PathBuf>,
}

impl Params {
    /// A store over `table`, with values restored from `path` if that file exists.
    ///
    /// Names in the file that the table does not know are skipped (a parameter removed in a
    /// later version must not stop start-up); values outside a parameter's range are errors.
    ///
    /// # Errors
    /// [`ParamsError::Read`] if the file exists but cannot be read, [`ParamsError::Parse`]
    /// naming the line if a line is not `NAME VALUE` or the value is out of range.
    pub fn load(table: Vec<Param>, path: Option<PathBuf>) -> Result<Self, ParamsError> {
        let mut params = Params { table, path };
        if let Some(path) = params.path.clone() {
            match std::fs::read_to_string(&path) {
                Ok(text) => params.apply_file(&path, &text)?,
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
                Err(source) => return Err(ParamsError::Read { path, source }),
            }
        }
        Ok(params)
    }

    fn apply_file(&mut self, path: &Path, text: &str) -> Result<(), ParamsError> {
        for (n, raw) in text.lines().enumerate() {
            let line = raw.split('#').next().unwrap_or("").trim();
            if line.is_empty() {
                continue;
            }
            let parse_err = |expected: String| ParamsError::Parse {
                path: path.to_path_buf(),
                line: n + 1,
                expected,
                found: raw.to_string(),
            };
            let mut words = line.split_whitespace();
            let (Some(name), Some(value), None) = (words.next(), words.next(), words.next()) else {
                return Err(parse_err(
                    "`NAME VALUE` (a parameter name and a number)".into(),
                ));
            };
            let value: f32 = value
                .parse()
                .map_err(|_| parse_err(format!("a number after {name}")))?;
            let Some(index) = self.index_of(name) else {
                tracing::warn!(file = %path.display(), line = n + 1, name, "unknown parameter in file, skipped");
                continue;
            };
            let param = &mut self.table[index];
            if !(value >= param.min && value <= param.max) {
                return Err(parse_err(format!(
                    "{name} within [{}, {}]",
                    param.min, param.max
                )));
            }
            param.value = value;
        }
        Ok(())
    }

    /// How many parameters there are.
    pub fn count(&self) -> usize {
        self.table.len()
    }

    /// The parameter at `index`.
    pub fn get(&self, index: usize) -> Option<&Param> {
        self.table.get(index)
    }

    /// Every parameter, in index order.
    pub fn iter(&self) -> impl Iterator<Item = &Param> {
        self.table.iter()
    }

    /// The index of the parameter called `name`.
    pub fn index_of(&self, name: &str) -> Option<usize> {
        self.table.iter().position(|p| p.name == name)
    }

    /// The value of the parameter called `name`.
    pub fn value(&self, name: &str) -> Option<f32> {
        self.index_of(name).map(|i| self.table[i].value)
    }

    /// Set a parameter; returns its index. The file is not written: call [`Params::save`].
    ///
    /// # Errors
    /// [`ParamSetError`] if there is no such parameter or the value is out of its range.
    pub fn set(&mut self, name: &str, value: f32) -> Result<usize, ParamSetError> {
        let index = self
            .index_of(name)
            .ok_or_else(|| ParamSetError::Unknown(name.to_string()))?;
        let param = &mut self.table[index];
        if !(value >= param.min && value <= param.max) {
            return Err(ParamSetError::OutOfRange {
                name: param.name,
                value,
                min: param.min,
                max: param.max,
            });
        }
        param.value = value;
        Ok(index)
    }

    /// Write the parameters set away from their defaults to the file (temporary file +
    /// rename), so that a default changed in the configuration later still takes effect for
    /// a parameter nobody set. No file configured: Ok.
    ///
    /// # Errors
    /// [`ParamsError::Write`] if the temporary file cannot be written or renamed.
    pub fn save(&self) -> Result<(), ParamsError> {
        let Some(path) = &self.path else {
            return Ok(());
        };
        let mut text = String::from(
            "# sensorhead-gateway parameters set away from their defaults: NAME VALUE per line\n",
        );
        for p in self.table.iter().filter(|p| p.value != p.default) {
            let _ = writeln!(text, "{} {}", p.name, p.value);
        }
        write_atomically(path, &text).map_err(|(path, source)| ParamsError::Write { path, source })
    }
}

/// The filter settings these parameters describe: the thesis's values
/// ([`estimator::filters::FilterSettings::thesis`]) with every `ATT_*` parameter that differs
/// from its default applied (an unchanged parameter leaves the exact f64 value alone). The
/// head side builds its filter from these at start, so a change takes effect on restart.
pub fn filter_settings(params: &Params) -> estimator::filters::FilterSettings {
    let mut f = estimator::filters::FilterSettings::thesis();
    let changed = |name: &str| {
        params
            .index_of(name)
            .and_then(|i| params.get(i))
            .filter(|p| p.value != p.default)
            .map(|p| f64::from(p.value))
    };
    if let Some(v) = changed(ATT_NLCF_KP) {
        f.nlcf.k_p_rad_s = v;
    }
    if let Some(v) = changed(ATT_NLCF_KI) {
        f.nlcf.k_i_per_s = v;
    }
    if let Some(v) = changed(ATT_NLCF_MAG_W) {
        f.nlcf.mag_weight = v;
    }
    for m in [&mut f.mekf4s, &mut f.mekf7s] {
        if let Some(v) = changed(ATT_GPS_MIN_V) {
            m.gps_min_speed_m_s = v;
        }
        if let Some(v) = changed(ATT_GPS_TMO_S) {
            m.gps_timeout_s = v;
        }
        if let Some(v) = changed(ATT_GPS_VERT) {
            m.gps_vertical = v >= 0.5;
        }
    }
    f
}

/// Write `text` to `path` through a temporary sibling and a rename.
pub(crate) fn write_atomically(path: &Path, text: &str) -> Result<(), (PathBuf, std::io::Error)> {
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = PathBuf::from(tmp);
    std::fs::write(&tmp, text).map_err(|e| (tmp.clone(), e))?;
    std::fs::rename(&tmp, path).map_err(|e| (path.to_path_buf(), e))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_fit_mavlink_and_are_unique() {
        let t = table(&StreamRates::default(), &Default::default());
        for (i, p) in t.iter().enumerate() {
            assert!(p.name.len() <= MAX_NAME_LEN, "{} too long", p.name);
            assert!(p.name.is_ascii());
            assert!(t[..i].iter().all(|q| q.name != p.name), "{} twice", p.name);
            assert!(p.default >= p.min && p.default <= p.max, "{}", p.name);
        }
    }

    #[test]
    fn corrupt_file_names_file_and_line() {
        let dir = std::env::temp_dir().join(format!("gv-params-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("bad.params");
        std::fs::write(&path, "# ok\nSR_ATT_HZ 20\nSR_RC_HZ fast\n").unwrap();
        let err = Params::load(
            table(&StreamRates::default(), &Default::default()),
            Some(path.clone()),
        )
        .unwrap_err();
        let text = err.to_string();
        assert!(text.contains("bad.params"), "{text}");
        assert!(text.contains("line 3"), "{text}");
        assert!(text.contains("a number after SR_RC_HZ"), "{text}");

        std::fs::write(&path, "SR_ATT_HZ 20 30\n").unwrap();
        let err = Params::load(
            table(&StreamRates::default(), &Default::default()),
            Some(path.clone()),
        )
        .unwrap_err();
        assert!(err.to_string().contains("line 1"));

        std::fs::write(&path, "SR_ATT_HZ 900\n").unwrap();
        let err = Params::load(
            table(&StreamRates::default(), &Default::default()),
            Some(path.clone()),
        )
        .unwrap_err();
        assert!(err.to_string().contains("within [0, 50]"), "{err}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn filter_settings_follow_changed_parameters_only() {
        let mut p =
            Params::load(table(&StreamRates::default(), &Default::default()), None).unwrap();
        assert_eq!(
            filter_settings(&p),
            estimator::filters::FilterSettings::thesis()
        );
        p.set(ATT_NLCF_KP, 2.5).unwrap();
        p.set(ATT_GPS_VERT, 0.0).unwrap();
        let f = filter_settings(&p);
        assert_eq!(f.nlcf.k_p_rad_s, 2.5);
        assert!(!f.mekf7s.gps_vertical && !f.mekf4s.gps_vertical);
        assert_eq!(
            f.mekf7s.gps_min_speed_m_s,
            estimator::filters::FilterSettings::thesis()
                .mekf7s
                .gps_min_speed_m_s
        );
    }

    #[test]
    fn set_rejects_out_of_range_and_unknown() {
        let mut p =
            Params::load(table(&StreamRates::default(), &Default::default()), None).unwrap();
        assert!(matches!(p.set("NOPE", 1.0), Err(ParamSetError::Unknown(_))));
        assert!(matches!(
            p.set("ACT1_MIN", f32::NAN),
            Err(ParamSetError::OutOfRange { .. })
        ));
        let i = p.set("ACT1_MIN", 1100.0).unwrap();
        assert_eq!(p.get(i).unwrap().value, 1100.0);
    }
}
