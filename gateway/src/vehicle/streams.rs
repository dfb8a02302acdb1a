//! Telemetry streams: which messages, at what rate, to which endpoint.
//!
//! Every stream has a default rate ([`StreamRates`], from the config and the `SR_*`
//! parameters) and, per endpoint, an optional override set by `SET_MESSAGE_INTERVAL` or
//! `REQUEST_DATA_STREAM` (ArduPilot's per-link rates: one client asking for 4 Hz does not
//! slow another). Due times lie on a grid of multiples of the interval, so endpoints at the
//! same rate fall due together and share one [`super::Dest::All`] message.
//!
//! Streams of head data ([`StreamId::follows_head`]) are sent from the poll right after a
//! head frame, when due, so ATTITUDE leaves with the frame it reports instead of waiting for
//! a clock tick; the others (SYS_STATUS, BATTERY_STATUS, SYSTEM_TIME, HOME_POSITION,
//! EXTENDED_SYS_STATE, MISSION_CURRENT) and the heartbeat run on the clock and keep going
//! without the head.

use serde::Deserialize;

/// The streamed messages.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum StreamId {
    /// ATTITUDE (30).
    Attitude,
    /// ATTITUDE_QUATERNION (31).
    AttitudeQuaternion,
    /// GPS_RAW_INT (24).
    GpsRawInt,
    /// GLOBAL_POSITION_INT (33).
    GlobalPositionInt,
    /// RC_CHANNELS (65).
    RcChannels,
    /// SERVO_OUTPUT_RAW (36).
    ServoOutputRaw,
    /// ACTUATOR_OUTPUT_STATUS (375).
    ActuatorOutputStatus,
    /// SCALED_IMU (26).
    ScaledImu,
    /// RAW_IMU (27).
    RawImu,
    /// HIGHRES_IMU (105): the IMU, barometer and airspeed sensor in SI units (MAVSDK's
    /// `telemetry.imu()`).
    HighresImu,
    /// SCALED_PRESSURE (29): barometer and differential pressure.
    ScaledPressure,
    /// VIBRATION (241): the accelerometer's vibration levels and clip count.
    Vibration,
    /// ESTIMATOR_STATUS (230): what the estimates are good for, and the attitude filter's
    /// innovation test ratios.
    EstimatorStatus,
    /// VFR_HUD (74).
    VfrHud,
    /// SYS_STATUS (1).
    SysStatus,
    /// BATTERY_STATUS (147): the processing battery (id 0) and the actuation battery (id 1).
    BatteryStatus,
    /// SYSTEM_TIME (2).
    SystemTime,
    /// HOME_POSITION (242), once home is known.
    HomePosition,
    /// EXTENDED_SYS_STATE (245).
    ExtendedSysState,
    /// MISSION_CURRENT (42).
    MissionCurrent,
    /// SIM_STATE (108): the simulated aircraft's true state, only with the embedded
    /// simulated head (off by default).
    SimState,
}

impl StreamId {
    /// Every stream, in the order of [`StreamId::index`].
    pub const ALL: [StreamId; 21] = [
        StreamId::Attitude,
        StreamId::AttitudeQuaternion,
        StreamId::GpsRawInt,
        StreamId::GlobalPositionInt,
        StreamId::RcChannels,
        StreamId::ServoOutputRaw,
        StreamId::ActuatorOutputStatus,
        StreamId::ScaledImu,
        StreamId::RawImu,
        StreamId::HighresImu,
        StreamId::ScaledPressure,
        StreamId::Vibration,
        StreamId::EstimatorStatus,
        StreamId::VfrHud,
        StreamId::SysStatus,
        StreamId::BatteryStatus,
        StreamId::SystemTime,
        StreamId::HomePosition,
        StreamId::ExtendedSysState,
        StreamId::MissionCurrent,
        StreamId::SimState,
    ];

    /// How many streams there are.
    pub const COUNT: usize = Self::ALL.len();

    /// Position in [`StreamId::ALL`].
    pub fn index(self) -> usize {
        self as usize
    }

    /// Whether this stream reports head data: it is sent when a head frame arrives (and is
    /// due), so its message leaves right after the frame; the others run on the clock.
    pub fn follows_head(self) -> bool {
        !matches!(
            self,
            StreamId::SysStatus
                | StreamId::BatteryStatus
                | StreamId::SystemTime
                | StreamId::HomePosition
                | StreamId::ExtendedSysState
                | StreamId::MissionCurrent
        )
    }

    /// The MAVLink message id this stream sends.
    pub fn message_id(self) -> u32 {
        match self {
            StreamId::Attitude => 30,
            StreamId::AttitudeQuaternion => 31,
            StreamId::GpsRawInt => 24,
            StreamId::GlobalPositionInt => 33,
            StreamId::RcChannels => 65,
            StreamId::ServoOutputRaw => 36,
            StreamId::ActuatorOutputStatus => 375,
            StreamId::ScaledImu => 26,
            StreamId::RawImu => 27,
            StreamId::HighresImu => 105,
            StreamId::ScaledPressure => 29,
            StreamId::Vibration => 241,
            StreamId::EstimatorStatus => 230,
            StreamId::VfrHud => 74,
            StreamId::SysStatus => 1,
            StreamId::BatteryStatus => 147,
            StreamId::SystemTime => 2,
            StreamId::HomePosition => 242,
            StreamId::ExtendedSysState => 245,
            StreamId::MissionCurrent => 42,
            StreamId::SimState => 108,
        }
    }

    /// The stream sending message `id`, if any.
    pub fn from_message_id(id: u32) -> Option<StreamId> {
        Self::ALL.into_iter().find(|s| s.message_id() == id)
    }

    /// The key of this stream's rate in [`StreamRates`] (and the config's `[vehicle.streams]`).
    pub fn config_key(self) -> &'static str {
        match self {
            StreamId::Attitude => "attitude",
            StreamId::AttitudeQuaternion => "attitude_quaternion",
            StreamId::GpsRawInt => "gps_raw_int",
            StreamId::GlobalPositionInt => "global_position_int",
            StreamId::RcChannels => "rc_channels",
            StreamId::ServoOutputRaw => "servo_output_raw",
            StreamId::ActuatorOutputStatus => "actuator_output_status",
            StreamId::ScaledImu => "scaled_imu",
            StreamId::RawImu => "raw_imu",
            StreamId::HighresImu => "highres_imu",
            StreamId::ScaledPressure => "scaled_pressure",
            StreamId::Vibration => "vibration",
            StreamId::EstimatorStatus => "estimator_status",
            StreamId::VfrHud => "vfr_hud",
            StreamId::SysStatus => "sys_status",
            StreamId::BatteryStatus => "battery_status",
            StreamId::SystemTime => "system_time",
            StreamId::HomePosition => "home_position",
            StreamId::ExtendedSysState => "extended_sys_state",
            StreamId::MissionCurrent => "mission_current",
            StreamId::SimState => "sim_state",
        }
    }

    /// The parameter holding this stream's default rate, Hz (≤ 16 characters).
    pub fn param_name(self) -> &'static str {
        match self {
            StreamId::Attitude => "SR_ATT_HZ",
            StreamId::AttitudeQuaternion => "SR_ATT_Q_HZ",
            StreamId::GpsRawInt => "SR_GPS_RAW_HZ",
            StreamId::GlobalPositionInt => "SR_GLOB_POS_HZ",
            StreamId::RcChannels => "SR_RC_HZ",
            StreamId::ServoOutputRaw => "SR_SERVO_HZ",
            StreamId::ActuatorOutputStatus => "SR_ACT_OUT_HZ",
            StreamId::ScaledImu => "SR_SCALED_IMU_HZ",
            StreamId::RawImu => "SR_RAW_IMU_HZ",
            StreamId::HighresImu => "SR_HR_IMU_HZ",
            StreamId::ScaledPressure => "SR_PRESSURE_HZ",
            StreamId::Vibration => "SR_VIBE_HZ",
            StreamId::EstimatorStatus => "SR_EST_STAT_HZ",
            StreamId::VfrHud => "SR_VFR_HUD_HZ",
            StreamId::SysStatus => "SR_SYS_STATUS_HZ",
            StreamId::BatteryStatus => "SR_BATTERY_HZ",
            StreamId::SystemTime => "SR_SYS_TIME_HZ",
            StreamId::HomePosition => "SR_HOME_HZ",
            StreamId::ExtendedSysState => "SR_EXT_STATE_HZ",
            StreamId::MissionCurrent => "SR_MIS_CUR_HZ",
            StreamId::SimState => "SR_SIM_STATE_HZ",
        }
    }

    /// The streams of ArduPilot's `REQUEST_DATA_STREAM` group `stream_id`
    /// (`MAV_DATA_STREAM_*`; 0 = all). Unknown groups have no streams.
    ///
    /// As ArduPilot's `STREAM_*_msgs` tables group them (RAW_SENSORS: RAW_IMU,
    /// SCALED_PRESSURE; EXTENDED_STATUS: SYS_STATUS, MISSION_CURRENT, GPS_RAW_INT;
    /// RC_CHANNELS: SERVO_OUTPUT_RAW, RC_CHANNELS; POSITION: GLOBAL_POSITION_INT; EXTRA1:
    /// ATTITUDE; EXTRA2: VFR_HUD; EXTRA3: SYSTEM_TIME, BATTERY_STATUS, VIBRATION); the
    /// messages ArduPilot does not stream join their nearest group (SCALED_IMU and HIGHRES_IMU with RAW_IMU,
    /// EXTENDED_SYS_STATE and ESTIMATOR_STATUS with SYS_STATUS, ACTUATOR_OUTPUT_STATUS with SERVO_OUTPUT_RAW,
    /// ATTITUDE_QUATERNION with ATTITUDE, HOME_POSITION in EXTRA3); SIM_STATE is in EXTRA1 as
    /// ArduPlane's SITL has it.
    pub fn group(stream_id: u8) -> &'static [StreamId] {
        match stream_id {
            0 => &StreamId::ALL,
            // RAW_SENSORS
            1 => &[
                StreamId::RawImu,
                StreamId::ScaledImu,
                StreamId::HighresImu,
                StreamId::ScaledPressure,
            ],
            // EXTENDED_STATUS
            2 => &[
                StreamId::SysStatus,
                StreamId::MissionCurrent,
                StreamId::GpsRawInt,
                StreamId::ExtendedSysState,
                StreamId::EstimatorStatus,
            ],
            // RC_CHANNELS
            3 => &[
                StreamId::ServoOutputRaw,
                StreamId::RcChannels,
                StreamId::ActuatorOutputStatus,
            ],
            // POSITION
            6 => &[StreamId::GlobalPositionInt],
            // EXTRA1
            10 => &[
                StreamId::Attitude,
                StreamId::AttitudeQuaternion,
                StreamId::SimState,
            ],
            // EXTRA2
            11 => &[StreamId::VfrHud],
            // EXTRA3
            12 => &[
                StreamId::SystemTime,
                StreamId::BatteryStatus,
                StreamId::Vibration,
                StreamId::HomePosition,
            ],
            _ => &[],
        }
    }
}

/// Default rate of every stream, Hz (0 = off). Deserialised from the `[vehicle.streams]`
/// table of the config; missing keys keep their defaults.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct StreamRates {
    /// ATTITUDE.
    pub attitude: f32,
    /// ATTITUDE_QUATERNION.
    pub attitude_quaternion: f32,
    /// GPS_RAW_INT.
    pub gps_raw_int: f32,
    /// GLOBAL_POSITION_INT.
    pub global_position_int: f32,
    /// RC_CHANNELS.
    pub rc_channels: f32,
    /// SERVO_OUTPUT_RAW.
    pub servo_output_raw: f32,
    /// ACTUATOR_OUTPUT_STATUS.
    pub actuator_output_status: f32,
    /// SCALED_IMU.
    pub scaled_imu: f32,
    /// RAW_IMU.
    pub raw_imu: f32,
    /// HIGHRES_IMU.
    pub highres_imu: f32,
    /// SCALED_PRESSURE.
    pub scaled_pressure: f32,
    /// VIBRATION.
    pub vibration: f32,
    /// ESTIMATOR_STATUS.
    pub estimator_status: f32,
    /// VFR_HUD.
    pub vfr_hud: f32,
    /// SYS_STATUS.
    pub sys_status: f32,
    /// BATTERY_STATUS (both batteries at this rate).
    pub battery_status: f32,
    /// SYSTEM_TIME.
    pub system_time: f32,
    /// HOME_POSITION (sent only once home is known).
    pub home_position: f32,
    /// EXTENDED_SYS_STATE.
    pub extended_sys_state: f32,
    /// MISSION_CURRENT.
    pub mission_current: f32,
    /// SIM_STATE (simulated head only).
    pub sim_state: f32,
}

impl Default for StreamRates {
    fn default() -> Self {
        StreamRates {
            attitude: 50.0,
            attitude_quaternion: 10.0,
            gps_raw_int: 5.0,
            global_position_int: 5.0,
            rc_channels: 5.0,
            servo_output_raw: 5.0,
            actuator_output_status: 5.0,
            scaled_imu: 10.0,
            raw_imu: 10.0,
            highres_imu: 5.0,
            scaled_pressure: 5.0,
            vibration: 2.0,
            estimator_status: 1.0,
            vfr_hud: 10.0,
            sys_status: 1.0,
            battery_status: 1.0,
            system_time: 1.0,
            home_position: 0.5,
            extended_sys_state: 1.0,
            mission_current: 1.0,
            sim_state: 0.0,
        }
    }
}

impl StreamRates {
    /// The rate of one stream, Hz.
    pub fn get(&self, id: StreamId) -> f32 {
        match id {
            StreamId::Attitude => self.attitude,
            StreamId::AttitudeQuaternion => self.attitude_quaternion,
            StreamId::GpsRawInt => self.gps_raw_int,
            StreamId::GlobalPositionInt => self.global_position_int,
            StreamId::RcChannels => self.rc_channels,
            StreamId::ServoOutputRaw => self.servo_output_raw,
            StreamId::ActuatorOutputStatus => self.actuator_output_status,
            StreamId::ScaledImu => self.scaled_imu,
            StreamId::RawImu => self.raw_imu,
            StreamId::HighresImu => self.highres_imu,
            StreamId::ScaledPressure => self.scaled_pressure,
            StreamId::Vibration => self.vibration,
            StreamId::EstimatorStatus => self.estimator_status,
            StreamId::VfrHud => self.vfr_hud,
            StreamId::SysStatus => self.sys_status,
            StreamId::BatteryStatus => self.battery_status,
            StreamId::SystemTime => self.system_time,
            StreamId::HomePosition => self.home_position,
            StreamId::ExtendedSysState => self.extended_sys_state,
            StreamId::MissionCurrent => self.mission_current,
            StreamId::SimState => self.sim_state,
        }
    }

    /// Set the rate of one stream, Hz.
    pub fn set(&mut self, id: StreamId, hz: f32) {
        let slot = match id {
            StreamId::Attitude => &mut self.attitude,
            StreamId::AttitudeQuaternion => &mut self.attitude_quaternion,
            StreamId::GpsRawInt => &mut self.gps_raw_int,
            StreamId::GlobalPositionInt => &mut self.global_position_int,
            StreamId::RcChannels => &mut self.rc_channels,
            StreamId::ServoOutputRaw => &mut self.servo_output_raw,
            StreamId::ActuatorOutputStatus => &mut self.actuator_output_status,
            StreamId::ScaledImu => &mut self.scaled_imu,
            StreamId::RawImu => &mut self.raw_imu,
            StreamId::HighresImu => &mut self.highres_imu,
            StreamId::ScaledPressure => &mut self.scaled_pressure,
            StreamId::Vibration => &mut self.vibration,
            StreamId::EstimatorStatus => &mut self.estimator_status,
            StreamId::VfrHud => &mut self.vfr_hud,
            StreamId::SysStatus => &mut self.sys_status,
            StreamId::BatteryStatus => &mut self.battery_status,
            StreamId::SystemTime => &mut self.system_time,
            StreamId::HomePosition => &mut self.home_position,
            StreamId::ExtendedSysState => &mut self.extended_sys_state,
            StreamId::MissionCurrent => &mut self.mission_current,
            StreamId::SimState => &mut self.sim_state,
        };
        *slot = hz;
    }
}

/// The highest rate a stream may run at, Hz (the head's frame rate).
pub const MAX_RATE_HZ: f32 = 50.0;

/// Interval for a rate in Hz, µs; `None` for a rate that is off (≤ 0 or not finite).
pub fn interval_us(hz: f32) -> Option<u64> {
    if hz.is_finite() && hz > 0.0 {
        let hz = hz.min(MAX_RATE_HZ);
        Some((1e6 / f64::from(hz)).round() as u64)
    } else {
        None
    }
}

/// One endpoint's override for one stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum RateOverride {
    /// Use the default rate.
    #[default]
    Default,
    /// Off for this endpoint.
    Disabled,
    /// This interval, µs.
    IntervalUs(u64),
}

/// One endpoint's schedule: per stream its override and next due time.
#[derive(Debug, Clone)]
pub struct EndpointSchedule {
    overrides: [RateOverride; StreamId::COUNT],
    next_due_us: [u64; StreamId::COUNT],
    next_heartbeat_us: u64,
    /// The endpoint reads only MAVLink 1 ([`EndpointSchedule::set_mavlink1`]).
    mavlink1: bool,
}

/// Whether message `msg_id` exists in MAVLink 1, whose message ids are one byte.
pub const fn in_mavlink1(msg_id: u32) -> bool {
    msg_id <= 255
}

/// The heartbeat interval, µs (1 Hz, fixed).
pub const HEARTBEAT_INTERVAL_US: u64 = 1_000_000;

/// The first grid point strictly after `now_us` for `interval_us`.
fn next_on_grid(now_us: u64, interval_us: u64) -> u64 {
    (now_us / interval_us + 1) * interval_us
}

impl EndpointSchedule {
    /// A new endpoint at `now_us`: heartbeat at once, streams from their first grid point at
    /// or after `now_us` on.
    pub fn new(now_us: u64, defaults: &StreamRates) -> Self {
        let mut schedule = EndpointSchedule {
            overrides: [RateOverride::Default; StreamId::COUNT],
            next_due_us: [u64::MAX; StreamId::COUNT],
            next_heartbeat_us: now_us,
            mavlink1: false,
        };
        for id in StreamId::ALL {
            schedule.rephase(id, defaults, now_us);
        }
        schedule
    }

    /// The endpoint reads only MAVLink 1: the streams whose messages have no MAVLink 1 form
    /// (ids above 255) are off for it whatever is asked.
    pub fn set_mavlink1(&mut self, defaults: &StreamRates, now_us: u64) {
        self.mavlink1 = true;
        for id in StreamId::ALL {
            self.rephase(id, defaults, now_us);
        }
    }

    /// Whether the endpoint reads only MAVLink 1.
    pub fn is_mavlink1(&self) -> bool {
        self.mavlink1
    }

    /// This endpoint's override for `id`.
    pub fn override_for(&self, id: StreamId) -> RateOverride {
        self.overrides[id.index()]
    }

    /// Set this endpoint's override for `id`; the stream restarts on its grid after `now_us`.
    pub fn set_override(
        &mut self,
        id: StreamId,
        rate: RateOverride,
        defaults: &StreamRates,
        now_us: u64,
    ) {
        self.overrides[id.index()] = rate;
        self.rephase(id, defaults, now_us);
    }

    /// Put `id` back on the grid of its current interval, from the first point at or after
    /// `now_us` (after a rate change).
    pub fn rephase(&mut self, id: StreamId, defaults: &StreamRates, now_us: u64) {
        self.next_due_us[id.index()] = match self.interval_for(id, defaults) {
            Some(interval) => now_us.div_ceil(interval) * interval,
            None => u64::MAX,
        };
    }

    /// The effective interval of `id` for this endpoint, µs (`None` = off).
    pub fn interval_for(&self, id: StreamId, defaults: &StreamRates) -> Option<u64> {
        if self.mavlink1 && !in_mavlink1(id.message_id()) {
            return None;
        }
        match self.overrides[id.index()] {
            RateOverride::Default => interval_us(defaults.get(id)),
            RateOverride::Disabled => None,
            RateOverride::IntervalUs(us) => Some(us.max(MIN_INTERVAL_US)),
        }
    }

    /// Whether `id` is due at `now_us`; if so, advance it to its next grid point.
    ///
    /// Head-driven streams ([`StreamId::follows_head`]) are checked when a frame arrives,
    /// and frames jitter around the grid: such a stream counts as due up to
    /// [`HEAD_SLACK_US`] (at most half its interval) early, and its next due time is
    /// counted from there, so it neither skips a frame that came a little early nor goes
    /// out twice for two frames either side of a grid point.
    pub fn take_due(&mut self, id: StreamId, defaults: &StreamRates, now_us: u64) -> bool {
        let i = id.index();
        let Some(interval) = self.interval_for(id, defaults) else {
            self.next_due_us[i] = u64::MAX;
            return false;
        };
        let t = now_us + slack_us(id, interval);
        if t < self.next_due_us[i] {
            return false;
        }
        self.next_due_us[i] = next_on_grid(t, interval);
        true
    }

    /// Whether `id` is due at `now_us` (without advancing it; same rule as
    /// [`EndpointSchedule::take_due`]).
    pub fn is_due(&self, id: StreamId, defaults: &StreamRates, now_us: u64) -> bool {
        match self.interval_for(id, defaults) {
            Some(interval) => now_us + slack_us(id, interval) >= self.next_due_us[id.index()],
            None => false,
        }
    }

    /// Whether the heartbeat is due at `now_us` (without advancing it).
    pub fn heartbeat_due(&self, now_us: u64) -> bool {
        now_us >= self.next_heartbeat_us
    }

    /// Whether the heartbeat is due; if so, schedule the next one.
    pub fn take_heartbeat(&mut self, now_us: u64) -> bool {
        if now_us >= self.next_heartbeat_us {
            self.next_heartbeat_us = next_on_grid(now_us, HEARTBEAT_INTERVAL_US);
            true
        } else {
            false
        }
    }

    /// The earliest time anything clock-driven of this endpoint falls due, µs (head-driven
    /// streams wait for the next frame instead).
    pub fn next_due(&self) -> u64 {
        StreamId::ALL
            .iter()
            .filter(|id| !id.follows_head())
            .map(|id| self.next_due_us[id.index()])
            .fold(self.next_heartbeat_us, u64::min)
    }
}

/// How early a head-driven stream may go out: half a head frame (50 Hz).
pub const HEAD_SLACK_US: u64 = 10_000;

fn slack_us(id: StreamId, interval_us: u64) -> u64 {
    if id.follows_head() {
        HEAD_SLACK_US.min(interval_us / 2)
    } else {
        0
    }
}

/// The shortest interval a stream may run at, µs ([`MAX_RATE_HZ`]).
pub const MIN_INTERVAL_US: u64 = 20_000;
