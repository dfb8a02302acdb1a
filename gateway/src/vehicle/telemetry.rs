//! From [`VehicleState`] to MAVLink messages. Building a message allocates nothing.

use mavlink::dialects::development::{self as dialect, MavMessage, MavSysStatusSensor as Sensor};

use crate::state::{GpsFixType, VehicleState};
use links::frame::SensorBits;

use super::streams::StreamId;

/// Standard gravity, m/s² (SCALED_IMU reports acceleration in milli-g).
const G_M_S2: f64 = 9.80665;

/// Home: the first good (3-D) GPS fix.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Home {
    /// Latitude, degrees.
    pub lat_deg: f64,
    /// Longitude, degrees.
    pub lon_deg: f64,
    /// Altitude above mean sea level, m.
    pub alt_msl_m: f64,
    /// UTC time of the fix, µs since the Unix epoch, when known.
    pub unix_time_us: Option<u64>,
}

/// Whether a latitude, longitude (degrees) and altitude are a place: on the globe and
/// finite (a NaN, or a receiver's glitch, is not).
pub fn on_globe(lat_deg: f64, lon_deg: f64, alt_m: f64) -> bool {
    lat_deg.abs() <= 90.0 && lon_deg.abs() <= 180.0 && alt_m.is_finite()
}

impl Home {
    /// The STATUSTEXT that tells a new home.
    pub fn announcement(&self) -> String {
        format!(
            "Home set: {:.6} {:.6} {:.1} m",
            self.lat_deg, self.lon_deg, self.alt_msl_m
        )
    }

    /// Home at the position of `state`'s GPS solution.
    pub fn from_state(state: &VehicleState) -> Self {
        Home {
            lat_deg: state.gps.lat_deg,
            lon_deg: state.gps.lon_deg,
            alt_msl_m: state.gps.alt_msl_m,
            unix_time_us: state.gps.unix_time_us,
        }
    }
}

/// What a message builder may look at.
#[derive(Debug, Clone, Copy)]
pub struct Context<'a> {
    /// The latest snapshot (`None` before the first head frame).
    pub state: Option<&'a VehicleState>,
    /// Home, once known.
    pub home: Option<&'a Home>,
    /// Armed flag.
    pub armed: bool,
    /// The head link is up.
    pub head_link_up: bool,
    /// Now, µs since start.
    pub now_us: u64,
    /// Processing battery voltage counted as empty, V.
    pub batt_v_empty: f32,
    /// `ARMING_CHECK`: which pre-arm checks run.
    pub arming_check: u32,
    /// … and as full, V.
    pub batt_v_full: f32,
    /// Throttle output channel, 1-based.
    pub throttle_channel: usize,
    /// Throttle channel's output range, µs (min, max).
    pub throttle_range_us: (f32, f32),
    /// Current mission item.
    pub mission_current: u16,
    /// Mission items stored.
    pub mission_count: u16,
    /// The selector and the head's timing, for SYS_STATUS.
    pub control: ControlStatus,
    /// The actuation battery has read a voltage since the start (BATTERY_STATUS id 1).
    pub act_battery_seen: bool,
    /// The geofence, for SYS_STATUS.
    pub fence: FenceBits,
}

/// SYS_STATUS's geofence bits.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FenceBits {
    /// There is a fence (zones, a ceiling or a radius).
    pub present: bool,
    /// ... and it is enabled.
    pub enabled: bool,
    /// It is not breached.
    pub healthy: bool,
}

/// What SYS_STATUS reports of the selector and the head's timing, in its autopilot-specific
/// error counters: `errors_count1` = the selector's closed gates (bit 0 head heartbeat, 1 RC
/// switch, 2 RC signal, 3 controller heartbeat, 4 attitude, 5 actuator commands, 6 head not in
/// Auto, 7 geofence; 0 = all open),
/// `errors_count2` = time-source switches, `errors_count3` = missed head cycles, `errors_count4`
/// = the current time source (0 TIMEPULSE2, 1 TIMER).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ControlStatus {
    /// Closed gates, [`crate::selector::GateSet::bits`].
    pub closed_gates: u8,
    /// Time-source switches seen.
    pub time_switches: u64,
    /// Head cycles missing from the counter sequence.
    pub missed_cycles: u64,
    /// The head's cycle is timed by the internal TIMER.
    pub timer: bool,
}

impl Context<'_> {
    fn time_boot_ms(&self) -> u32 {
        (self.now_us / 1000) as u32
    }
}

/// Every sensor the head has, as SYS_STATUS bits.
pub fn head_sensors() -> Sensor {
    Sensor::MAV_SYS_STATUS_SENSOR_3D_GYRO
        | Sensor::MAV_SYS_STATUS_SENSOR_3D_ACCEL
        | Sensor::MAV_SYS_STATUS_SENSOR_3D_MAG
        | Sensor::MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
        | Sensor::MAV_SYS_STATUS_SENSOR_DIFFERENTIAL_PRESSURE
        | Sensor::MAV_SYS_STATUS_SENSOR_GPS
        | Sensor::MAV_SYS_STATUS_SENSOR_RC_RECEIVER
        | Sensor::MAV_SYS_STATUS_AHRS
        | Sensor::MAV_SYS_STATUS_SENSOR_BATTERY
}

/// Whether the head reports sensor `bit` healthy and with fresh data this cycle.
fn fresh(state: &VehicleState, bit: u8) -> bool {
    state.sensors_ok.has(bit) && !state.sensors_stale.has(bit)
}

/// The GPS is healthy with a 3-D fix. (It is stale between its 5 Hz solutions: healthy is
/// "working with a fix".)
fn gps_working_with_a_fix(state: &VehicleState) -> bool {
    state.sensors_ok.has(SensorBits::GPS)
        && matches!(state.gps.fix, GpsFixType::Fix3d | GpsFixType::Dgps)
}

/// The healthy subset of [`head_sensors`] for `state`.
pub fn healthy_sensors(state: &VehicleState) -> Sensor {
    let mut h = Sensor::empty();
    let pairs = [
        (SensorBits::GYRO, Sensor::MAV_SYS_STATUS_SENSOR_3D_GYRO),
        (SensorBits::ACCEL, Sensor::MAV_SYS_STATUS_SENSOR_3D_ACCEL),
        (SensorBits::MAG, Sensor::MAV_SYS_STATUS_SENSOR_3D_MAG),
        (
            SensorBits::BARO,
            Sensor::MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE,
        ),
        (
            SensorBits::DIFF_PRESSURE,
            Sensor::MAV_SYS_STATUS_SENSOR_DIFFERENTIAL_PRESSURE,
        ),
        (SensorBits::RC, Sensor::MAV_SYS_STATUS_SENSOR_RC_RECEIVER),
        (SensorBits::ADC, Sensor::MAV_SYS_STATUS_SENSOR_BATTERY),
    ];
    for (bit, flag) in pairs {
        if fresh(state, bit) {
            h |= flag;
        }
    }
    if gps_working_with_a_fix(state) {
        h |= Sensor::MAV_SYS_STATUS_SENSOR_GPS;
    }
    if state.attitude.healthy {
        h |= Sensor::MAV_SYS_STATUS_AHRS;
    }
    // A magnetometer the attitude filter refuses is no heading reference, however well the
    // sensor itself works.
    if state.attitude.compass_rejected {
        h.remove(Sensor::MAV_SYS_STATUS_SENSOR_3D_MAG);
    }
    h
}

/// The pre-arm text for a working magnetometer that the attitude filter refuses.
pub const PREARM_COMPASS_REJECTED: &str = "PreArm: compass rejected by the attitude filter";

/// Battery charge from its voltage, %, linear between empty and full; -1 if unknown.
pub fn battery_remaining(voltage_v: f64, empty_v: f32, full_v: f32) -> i8 {
    let (empty, full) = (f64::from(empty_v), f64::from(full_v));
    if full.partial_cmp(&empty) != Some(std::cmp::Ordering::Greater)
        || voltage_v.partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater)
    {
        return -1;
    }
    (((voltage_v - empty) / (full - empty)).clamp(0.0, 1.0) * 100.0).round() as i8
}

/// The head's two batteries, by their BATTERY_STATUS `id`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BatteryId {
    /// The processing battery (the DSP and this computer), id 0: SYS_STATUS's battery, with
    /// the remaining charge from `BATT_V_EMPTY` / `BATT_V_FULL`.
    Processing = 0,
    /// The actuation battery (the servos and the motor), id 1: voltage and current only.
    Actuation = 1,
}

/// A battery voltage as MAVLink carries it, mV (UINT16_MAX: unknown, for a reading that is
/// not a number).
fn battery_mv(voltage_v: f64) -> u16 {
    if voltage_v.is_finite() {
        (voltage_v * 1000.0).round().clamp(0.0, 65534.0) as u16
    } else {
        u16::MAX
    }
}

/// A battery current as MAVLink carries it, cA (−1: unknown).
fn battery_ca(current_a: f64) -> i16 {
    if current_a.is_finite() {
        (current_a * 100.0).round().clamp(0.0, f64::from(i16::MAX)) as i16
    } else {
        -1
    }
}

/// BATTERY_STATUS of one of the head's batteries (`None` before the first head frame, and for
/// the actuation battery until its monitor has read a voltage: no battery there).
///
/// QGroundControl shows batteries from BATTERY_STATUS only (not from SYS_STATUS). The head
/// measures each battery's voltage and current, not its cells, so the voltage is cell 0 (the
/// spec's rule for a battery without cell voltages) and the rest is "unknown": no
/// temperature, consumed charge or energy, or time remaining. The charge state is
/// undefined, except for an actuation battery that has been seen and now reads 0 V or
/// nothing: UNHEALTHY (flat, unplugged or a failed monitor: the servos may be unpowered).
/// The stream runs on the clock: with the head link down, both batteries read unknown (the
/// last figures are stale), as SYS_STATUS's battery does.
pub fn battery_status(ctx: &Context<'_>, which: BatteryId) -> Option<MavMessage> {
    let s = ctx.state?;
    let mut charge_state = dialect::MavBatteryChargeState::MAV_BATTERY_CHARGE_STATE_UNDEFINED;
    let (mut b, function, mut remaining) = match which {
        BatteryId::Processing => (
            s.proc_battery,
            dialect::MavBatteryFunction::MAV_BATTERY_FUNCTION_AVIONICS,
            battery_remaining(s.proc_battery.voltage_v, ctx.batt_v_empty, ctx.batt_v_full),
        ),
        BatteryId::Actuation => {
            // NaN reads as nothing too.
            let reads = s.act_battery.voltage_v > 0.0;
            if !reads && !ctx.act_battery_seen {
                return None;
            }
            if !reads && ctx.head_link_up {
                charge_state = dialect::MavBatteryChargeState::MAV_BATTERY_CHARGE_STATE_UNHEALTHY;
            }
            (
                s.act_battery,
                dialect::MavBatteryFunction::MAV_BATTERY_FUNCTION_PROPULSION,
                -1,
            )
        }
    };
    if !ctx.head_link_up {
        b = crate::state::Battery {
            voltage_v: f64::NAN,
            current_a: f64::NAN,
        };
        remaining = -1;
    }
    let mut voltages = [u16::MAX; 10];
    voltages[0] = battery_mv(b.voltage_v);
    let current_battery = battery_ca(b.current_a);
    Some(MavMessage::BATTERY_STATUS(dialect::BATTERY_STATUS_DATA {
        current_consumed: -1,
        energy_consumed: -1,
        temperature: i16::MAX,
        voltages,
        current_battery,
        id: which as u8,
        battery_function: function,
        mavtype: dialect::MavBatteryType::MAV_BATTERY_TYPE_UNKNOWN,
        battery_remaining: remaining,
        time_remaining: 0,
        charge_state,
        voltages_ext: [0; 4],
        mode: dialect::MavBatteryMode::MAV_BATTERY_MODE_UNKNOWN,
        fault_bitmask: dialect::MavBatteryFault::empty(),
    }))
}

/// The head link's loss rate, c% (frames rejected or missing over frames expected).
pub fn drop_rate_comm(state: &VehicleState) -> u16 {
    let link = &state.link;
    let bad = link.frame_errors.saturating_add(link.frames_lost);
    let total = link.frames_ok.saturating_add(bad);
    bad.saturating_mul(10_000)
        .checked_div(total)
        .map_or(0, |r| r.min(10_000) as u16)
}

fn sys_status(ctx: &Context<'_>) -> MavMessage {
    let mut present = head_sensors() | Sensor::MAV_SYS_STATUS_PREARM_CHECK;
    // Subsystems the vehicle does not have read healthy (MAVProxy prints "fence breach"
    // while the geofence health bit is clear); present ones only when they are.
    // With the head link down the last snapshot is stale: its sensors count as unhealthy.
    let mut health = match ctx.state {
        Some(s) if ctx.head_link_up => Sensor::all().difference(present) | healthy_sensors(s),
        _ => Sensor::all().difference(present),
    };
    // The geofence, once there is one: present, enabled as `FENCE_ENABLE` says, unhealthy
    // while breached (whatever the head link: the fence's state is the gateway's own).
    let fence = Sensor::MAV_SYS_STATUS_GEOFENCE;
    let mut enabled = present;
    if ctx.fence.present {
        present |= fence;
        if ctx.fence.enabled {
            enabled |= fence;
        }
        health.set(fence, ctx.fence.healthy);
    }
    // Armed, the pre-arm checks are behind us and read as passed, as ArduPilot reports them
    // (MAVSDK's `is_armable` stays true in flight); a sensor failing then shows in its own bit.
    if ctx.armed
        || prearm_failure(
            ctx.state,
            ctx.head_link_up,
            ctx.batt_v_empty,
            ctx.arming_check,
        )
        .is_none()
    {
        health |= Sensor::MAV_SYS_STATUS_PREARM_CHECK;
    }
    let health = health.difference(Sensor::MAV_SYS_STATUS_EXTENSION_USED);
    let (drop_rate_comm, errors_comm) = match ctx.state {
        Some(s) => (
            drop_rate_comm(s),
            s.link.frame_errors.min(u64::from(u16::MAX)) as u16,
        ),
        None => (0, 0),
    };
    // With the head link down the last reading is stale: the battery is unknown.
    let (voltage_battery, current_battery, battery_remaining) = match ctx.state {
        Some(s) if ctx.head_link_up => (
            battery_mv(s.proc_battery.voltage_v),
            battery_ca(s.proc_battery.current_a),
            battery_remaining(s.proc_battery.voltage_v, ctx.batt_v_empty, ctx.batt_v_full),
        ),
        _ => (u16::MAX, -1, -1),
    };
    MavMessage::SYS_STATUS(dialect::SYS_STATUS_DATA {
        onboard_control_sensors_present: present,
        onboard_control_sensors_enabled: enabled,
        onboard_control_sensors_health: health,
        load: 0,
        voltage_battery,
        current_battery,
        drop_rate_comm,
        errors_comm,
        errors_count1: u16::from(ctx.control.closed_gates),
        errors_count2: ctx.control.time_switches.min(u64::from(u16::MAX)) as u16,
        errors_count3: ctx.control.missed_cycles.min(u64::from(u16::MAX)) as u16,
        errors_count4: u16::from(ctx.control.timer),
        battery_remaining,
        onboard_control_sensors_present_extended: dialect::MavSysStatusSensorExtended::empty(),
        onboard_control_sensors_enabled_extended: dialect::MavSysStatusSensorExtended::empty(),
        onboard_control_sensors_health_extended: dialect::MavSysStatusSensorExtended::empty(),
    })
}

/// Heading, centidegrees 0–35999, from a yaw in radians.
fn cdeg_0_360(rad: f64) -> u16 {
    let deg = rad.to_degrees().rem_euclid(360.0);
    ((deg * 100.0).round() as u32 % 36_000) as u16
}

fn sat_i16(x: f64) -> i16 {
    x.round().clamp(f64::from(i16::MIN), f64::from(i16::MAX)) as i16
}

fn deg_e7(deg: f64) -> i32 {
    (deg * 1e7)
        .round()
        .clamp(f64::from(i32::MIN), f64::from(i32::MAX)) as i32
}

fn m_to_mm(m: f64) -> i32 {
    (m * 1000.0)
        .round()
        .clamp(f64::from(i32::MIN), f64::from(i32::MAX)) as i32
}

fn fix_type(fix: GpsFixType) -> dialect::GpsFixType {
    match fix {
        GpsFixType::NoGps => dialect::GpsFixType::GPS_FIX_TYPE_NO_GPS,
        GpsFixType::NoFix => dialect::GpsFixType::GPS_FIX_TYPE_NO_FIX,
        GpsFixType::Fix2d => dialect::GpsFixType::GPS_FIX_TYPE_2D_FIX,
        GpsFixType::Fix3d => dialect::GpsFixType::GPS_FIX_TYPE_3D_FIX,
        GpsFixType::Dgps => dialect::GpsFixType::GPS_FIX_TYPE_DGPS,
    }
}

/// `ARMING_CHECK` bits, ArduPilot's numbering (what MAVProxy's `arm check NAME` sets). The
/// head link is always checked.
pub mod arming_check {
    /// Every check (the default); with it set the other bits do not matter.
    pub const ALL: u32 = 1;
    /// The barometer.
    pub const BARO: u32 = 1 << 1;
    /// The magnetometer.
    pub const COMPASS: u32 = 1 << 2;
    /// A 3-D GPS fix.
    pub const GPS: u32 = 1 << 3;
    /// Gyro, accelerometer and the attitude filter converged.
    pub const INS: u32 = 1 << 4;
    /// The safety pilot's receiver has a signal.
    pub const RC: u32 = 1 << 6;
    /// The battery monitor works and reads at least `BATT_V_EMPTY`.
    pub const BATTERY: u32 = 1 << 8;
    /// The airspeed sensor.
    pub const AIRSPEED: u32 = 1 << 9;
}

/// Why the vehicle may not arm, as the STATUSTEXT says it (`None`: every pre-arm check
/// passes). As ArduPilot's pre-arm checks: a fresh snapshot from a connected head, every
/// sensor the head has healthy (the GPS with a 3-D fix, the attitude filter converged, the
/// safety pilot's receiver with a signal) and the processing battery at or above
/// `BATT_V_EMPTY`; `checks` (`ARMING_CHECK`, see [`arming_check`]) leaves some out.
/// SYS_STATUS reports the result in its `MAV_SYS_STATUS_PREARM_CHECK` bit (QGroundControl's
/// "Ready To Fly", MAVSDK's `is_armable`).
pub fn prearm_failure(
    state: Option<&VehicleState>,
    head_link_up: bool,
    batt_v_empty: f32,
    checks: u32,
) -> Option<&'static str> {
    use arming_check as C;
    let Some(s) = state else {
        return Some("PreArm: no data from the sensor head");
    };
    if !head_link_up {
        return Some("PreArm: sensor head link down");
    }
    let runs = |bit: u32| checks & C::ALL != 0 || checks & bit != 0;
    let mut missing = head_sensors().difference(healthy_sensors(s));
    // A working magnetometer that the filter refuses keeps an aircraft on the ground, but does
    // not stop one in the air from arming (after a restart, say): the heading goes on without
    // it either way, and a stopped motor is worse.
    let compass_rejected_only = s.attitude.compass_rejected && fresh(s, SensorBits::MAG);
    if compass_rejected_only && in_air(s) {
        missing.remove(Sensor::MAV_SYS_STATUS_SENSOR_3D_MAG);
    }
    const CHECKS: [(Sensor, u32, &str); 9] = [
        (
            Sensor::MAV_SYS_STATUS_SENSOR_3D_GYRO,
            C::INS,
            "PreArm: gyro unhealthy",
        ),
        (
            Sensor::MAV_SYS_STATUS_SENSOR_3D_ACCEL,
            C::INS,
            "PreArm: accelerometer unhealthy",
        ),
        (
            Sensor::MAV_SYS_STATUS_AHRS,
            C::INS,
            "PreArm: attitude not converged",
        ),
        (
            Sensor::MAV_SYS_STATUS_SENSOR_RC_RECEIVER,
            C::RC,
            "PreArm: no RC receiver signal",
        ),
        (
            Sensor::MAV_SYS_STATUS_SENSOR_GPS,
            C::GPS,
            "PreArm: GPS has no 3-D fix",
        ),
        (
            Sensor::MAV_SYS_STATUS_SENSOR_3D_MAG,
            C::COMPASS,
            "PreArm: magnetometer unhealthy",
        ),
        (
            Sensor::MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE,
            C::BARO,
            "PreArm: barometer unhealthy",
        ),
        (
            Sensor::MAV_SYS_STATUS_SENSOR_DIFFERENTIAL_PRESSURE,
            C::AIRSPEED,
            "PreArm: airspeed sensor unhealthy",
        ),
        (
            Sensor::MAV_SYS_STATUS_SENSOR_BATTERY,
            C::BATTERY,
            "PreArm: battery monitor unhealthy",
        ),
    ];
    if let Some((sensor, _, why)) = CHECKS
        .iter()
        .find(|(sensor, bit, _)| runs(*bit) && missing.contains(*sensor))
    {
        return Some(
            if *sensor == Sensor::MAV_SYS_STATUS_SENSOR_3D_MAG && compass_rejected_only {
                PREARM_COMPASS_REJECTED
            } else {
                why
            },
        );
    }
    let volts = s.proc_battery.voltage_v;
    (runs(C::BATTERY) && (volts.is_nan() || volts < f64::from(batt_v_empty)))
        .then_some("PreArm: battery below BATT_V_EMPTY")
}

/// Whether the aircraft is flying: moving faster than a fixed-wing can taxi, over the ground
/// (with a 3-D fix) or through the air (with a working airspeed sensor).
pub fn in_air(state: &VehicleState) -> bool {
    let gps_moving = matches!(state.gps.fix, GpsFixType::Fix3d | GpsFixType::Dgps)
        && state.gps.speed_over_ground_m_s > IN_AIR_GROUNDSPEED_M_S;
    let air_moving = state.sensors_ok.has(SensorBits::DIFF_PRESSURE)
        && state.air.airspeed_m_s > IN_AIR_AIRSPEED_M_S;
    gps_moving || air_moving
}

/// Ground speed above which the aircraft counts as in the air, m/s.
pub const IN_AIR_GROUNDSPEED_M_S: f64 = 6.0;
/// Airspeed above which the aircraft counts as in the air, m/s.
pub const IN_AIR_AIRSPEED_M_S: f64 = 8.0;

/// HIGHRES_IMU for `s`: the sensors as the head read them (the gyro without the filter's
/// bias estimate), in SI units; the magnetometer in gauss (1 µT = 0.01 G), pressures in hPa,
/// the barometric altitude in m. `fields_updated` has the bits of the sensors the head reports
/// healthy and fresh this cycle (a magnetometer sample that overflowed, or a gyro whose range
/// the frame does not give, none); fields without a reading are 0.
pub fn highres_imu(s: &VehicleState, now_us: u64) -> MavMessage {
    use dialect::HighresImuUpdatedFlags as U;
    let i = &s.imu;
    let mut fields = U::empty();
    if fresh(s, SensorBits::ACCEL) {
        fields |=
            U::HIGHRES_IMU_UPDATED_XACC | U::HIGHRES_IMU_UPDATED_YACC | U::HIGHRES_IMU_UPDATED_ZACC;
    }
    if fresh(s, SensorBits::GYRO) && i.gyro_read {
        fields |= U::HIGHRES_IMU_UPDATED_XGYRO
            | U::HIGHRES_IMU_UPDATED_YGYRO
            | U::HIGHRES_IMU_UPDATED_ZGYRO;
    }
    if fresh(s, SensorBits::MAG) && i.mag_ut.is_some() {
        fields |=
            U::HIGHRES_IMU_UPDATED_XMAG | U::HIGHRES_IMU_UPDATED_YMAG | U::HIGHRES_IMU_UPDATED_ZMAG;
    }
    if fresh(s, SensorBits::BARO) {
        fields |= U::HIGHRES_IMU_UPDATED_ABS_PRESSURE
            | U::HIGHRES_IMU_UPDATED_PRESSURE_ALT
            | U::HIGHRES_IMU_UPDATED_TEMPERATURE;
    }
    if fresh(s, SensorBits::DIFF_PRESSURE) {
        fields |= U::HIGHRES_IMU_UPDATED_DIFF_PRESSURE;
    }
    let a = i.accel_m_s2.map(|x| x as f32);
    let w = i.gyro_rad_s.map(|x| x as f32);
    let m = i
        .mag_ut
        .map_or(nalgebra::Vector3::zeros(), |m| (m * 0.01).map(|x| x as f32));
    MavMessage::HIGHRES_IMU(dialect::HIGHRES_IMU_DATA {
        time_usec: now_us,
        xacc: a.x,
        yacc: a.y,
        zacc: a.z,
        xgyro: w.x,
        ygyro: w.y,
        zgyro: w.z,
        xmag: m.x,
        ymag: m.y,
        zmag: m.z,
        abs_pressure: (s.air.static_pressure_pa / 100.0) as f32,
        diff_pressure: (s.air.diff_pressure_pa / 100.0) as f32,
        pressure_alt: s.air.baro_altitude_m as f32,
        temperature: s.air.temperature_c as f32,
        fields_updated: fields,
        id: 0,
    })
}

/// ESTIMATOR_STATUS for `s`: what the estimates are good for, and the attitude filter's
/// recent test ratios (0 for a measurement it did not test, or with the head's estimate).
///
/// The attitude is the filter's; position and velocity are the GPS receiver's own (the
/// gateway does not estimate them), so their flags follow the fix, and the altitude's the
/// barometer or the fix; like SYS_STATUS's GPS health, "with a fix" holds between the
/// receiver's 5 Hz solutions. Without a fix the filter runs on its bounded-speed (or
/// airspeed) reference: `ESTIMATOR_CONST_POS_MODE`. `ESTIMATOR_GPS_GLITCH` is a GPS velocity the filter re-seated
/// on instead of reading it as tilt (`vel_ratio` above 1), `ESTIMATOR_ACCEL_ERROR` an
/// accelerometer the head reports unhealthy or stale. The accuracies are 0: the receiver
/// does not report them (GPS_RAW_INT's `h_acc` is 0 too).
pub fn estimator_status(s: &VehicleState, now_us: u64) -> MavMessage {
    use dialect::EstimatorStatusFlags as F;
    let att = &s.attitude;
    let mut flags = F::empty();
    if att.healthy {
        flags |= F::ESTIMATOR_ATTITUDE;
    }
    let fix = gps_working_with_a_fix(s);
    if fix {
        flags |= F::ESTIMATOR_VELOCITY_HORIZ
            | F::ESTIMATOR_VELOCITY_VERT
            | F::ESTIMATOR_POS_HORIZ_REL
            | F::ESTIMATOR_POS_HORIZ_ABS
            | F::ESTIMATOR_PRED_POS_HORIZ_REL
            | F::ESTIMATOR_PRED_POS_HORIZ_ABS;
    } else {
        flags |= F::ESTIMATOR_CONST_POS_MODE;
    }
    if fix || fresh(s, SensorBits::BARO) {
        flags |= F::ESTIMATOR_POS_VERT_ABS;
    }
    let vel_ratio = att.gps_velocity_test_ratio.unwrap_or(0.0);
    if vel_ratio > 1.0 {
        flags |= F::ESTIMATOR_GPS_GLITCH;
    }
    if !fresh(s, SensorBits::ACCEL) {
        flags |= F::ESTIMATOR_ACCEL_ERROR;
    }
    MavMessage::ESTIMATOR_STATUS(dialect::ESTIMATOR_STATUS_DATA {
        time_usec: now_us,
        vel_ratio: vel_ratio as f32,
        pos_horiz_ratio: 0.0,
        pos_vert_ratio: 0.0,
        mag_ratio: att.mag_test_ratio.unwrap_or(0.0) as f32,
        hagl_ratio: 0.0,
        tas_ratio: 0.0,
        pos_horiz_accuracy: 0.0,
        pos_vert_accuracy: 0.0,
        flags,
    })
}

/// The message of stream `id` (`None` if there is nothing to report yet).
pub fn build(id: StreamId, ctx: &Context<'_>) -> Option<MavMessage> {
    let time_boot_ms = ctx.time_boot_ms();
    match id {
        StreamId::SysStatus => return Some(sys_status(ctx)),
        StreamId::BatteryStatus => return battery_status(ctx, BatteryId::Processing),
        StreamId::SystemTime => {
            return Some(MavMessage::SYSTEM_TIME(dialect::SYSTEM_TIME_DATA {
                time_unix_usec: ctx.state.and_then(|s| s.gps.unix_time_us).unwrap_or(0),
                time_boot_ms,
            }));
        }
        StreamId::HomePosition => {
            let home = ctx.home?;
            return Some(MavMessage::HOME_POSITION(dialect::HOME_POSITION_DATA {
                latitude: deg_e7(home.lat_deg),
                longitude: deg_e7(home.lon_deg),
                altitude: m_to_mm(home.alt_msl_m),
                x: 0.0,
                y: 0.0,
                z: 0.0,
                q: [1.0, 0.0, 0.0, 0.0],
                approach_x: 0.0,
                approach_y: 0.0,
                approach_z: 0.0,
                time_usec: home.unix_time_us.unwrap_or(0),
            }));
        }
        StreamId::MissionCurrent => {
            return Some(MavMessage::MISSION_CURRENT(dialect::MISSION_CURRENT_DATA {
                seq: ctx.mission_current,
                total: ctx.mission_count,
                mission_state: if ctx.mission_count == 0 {
                    dialect::MissionState::MISSION_STATE_NO_MISSION
                } else {
                    dialect::MissionState::MISSION_STATE_NOT_STARTED
                },
                mission_mode: 0,
                mission_id: 0,
                fence_id: 0,
                rally_points_id: 0,
            }));
        }
        StreamId::ExtendedSysState => {
            let landed_state = match ctx.state {
                None => dialect::MavLandedState::MAV_LANDED_STATE_UNDEFINED,
                Some(s) if in_air(s) => dialect::MavLandedState::MAV_LANDED_STATE_IN_AIR,
                Some(_) => dialect::MavLandedState::MAV_LANDED_STATE_ON_GROUND,
            };
            return Some(MavMessage::EXTENDED_SYS_STATE(
                dialect::EXTENDED_SYS_STATE_DATA {
                    vtol_state: dialect::MavVtolState::MAV_VTOL_STATE_UNDEFINED,
                    landed_state,
                },
            ));
        }
        _ => {}
    }
    let s = ctx.state?;
    let att = &s.attitude;
    let rate = att.rate_body_rad_s;
    Some(match id {
        StreamId::Attitude => MavMessage::ATTITUDE(dialect::ATTITUDE_DATA {
            time_boot_ms,
            roll: att.euler.roll_rad as f32,
            pitch: att.euler.pitch_rad as f32,
            yaw: att.euler.yaw_rad as f32,
            rollspeed: rate.x as f32,
            pitchspeed: rate.y as f32,
            yawspeed: rate.z as f32,
        }),
        StreamId::AttitudeQuaternion => {
            let q = att.quaternion.quaternion();
            MavMessage::ATTITUDE_QUATERNION(dialect::ATTITUDE_QUATERNION_DATA {
                time_boot_ms,
                q1: q.w as f32,
                q2: q.i as f32,
                q3: q.j as f32,
                q4: q.k as f32,
                rollspeed: rate.x as f32,
                pitchspeed: rate.y as f32,
                yawspeed: rate.z as f32,
                repr_offset_q: [0.0; 4],
            })
        }
        StreamId::GpsRawInt => {
            let g = &s.gps;
            let has_fix = !matches!(g.fix, GpsFixType::NoGps | GpsFixType::NoFix);
            MavMessage::GPS_RAW_INT(dialect::GPS_RAW_INT_DATA {
                time_usec: g.unix_time_us.unwrap_or(ctx.now_us),
                fix_type: fix_type(g.fix),
                lat: if has_fix { deg_e7(g.lat_deg) } else { 0 },
                lon: if has_fix { deg_e7(g.lon_deg) } else { 0 },
                alt: if has_fix { m_to_mm(g.alt_msl_m) } else { 0 },
                eph: g
                    .hdop
                    .map_or(u16::MAX, |h| (h * 100.0).round().clamp(0.0, 65534.0) as u16),
                epv: u16::MAX,
                vel: if has_fix {
                    (g.speed_over_ground_m_s * 100.0)
                        .round()
                        .clamp(0.0, 65534.0) as u16
                } else {
                    u16::MAX
                },
                cog: if has_fix {
                    cdeg_0_360(g.course_rad)
                } else {
                    u16::MAX
                },
                satellites_visible: if g.fix == GpsFixType::NoGps {
                    u8::MAX
                } else {
                    g.satellites
                },
                alt_ellipsoid: 0,
                h_acc: 0,
                v_acc: 0,
                vel_acc: 0,
                hdg_acc: 0,
                yaw: 0,
            })
        }
        StreamId::GlobalPositionInt => {
            let g = &s.gps;
            let has_fix = !matches!(g.fix, GpsFixType::NoGps | GpsFixType::NoFix);
            let relative_m = ctx.home.map_or(0.0, |h| g.alt_msl_m - h.alt_msl_m);
            MavMessage::GLOBAL_POSITION_INT(dialect::GLOBAL_POSITION_INT_DATA {
                time_boot_ms,
                lat: if has_fix { deg_e7(g.lat_deg) } else { 0 },
                lon: if has_fix { deg_e7(g.lon_deg) } else { 0 },
                alt: if has_fix { m_to_mm(g.alt_msl_m) } else { 0 },
                relative_alt: if has_fix { m_to_mm(relative_m) } else { 0 },
                vx: sat_i16(g.vel_ned_m_s.x * 100.0),
                vy: sat_i16(g.vel_ned_m_s.y * 100.0),
                vz: sat_i16(g.vel_ned_m_s.z * 100.0),
                hdg: if att.healthy {
                    cdeg_0_360(att.euler.yaw_rad)
                } else {
                    u16::MAX
                },
            })
        }
        StreamId::RcChannels => {
            let any = s.rc_in_us.iter().any(Option::is_some);
            let ch = |i: usize| {
                if any {
                    s.rc_in_us[i].unwrap_or(0)
                } else {
                    u16::MAX
                }
            };
            let u = u16::MAX;
            MavMessage::RC_CHANNELS(dialect::RC_CHANNELS_DATA {
                time_boot_ms,
                chancount: if any { s.rc_in_us.len() as u8 } else { 0 },
                chan1_raw: ch(0),
                chan2_raw: ch(1),
                chan3_raw: ch(2),
                chan4_raw: ch(3),
                chan5_raw: u,
                chan6_raw: u,
                chan7_raw: u,
                chan8_raw: u,
                chan9_raw: u,
                chan10_raw: u,
                chan11_raw: u,
                chan12_raw: u,
                chan13_raw: u,
                chan14_raw: u,
                chan15_raw: u,
                chan16_raw: u,
                chan17_raw: u,
                chan18_raw: u,
                // No receiver signal strength on the head: the share of channels with
                // pulses (100 all, 0 none) when the receiver is silent on some.
                rssi: rc_rssi(&s.rc_in_us),
            })
        }
        StreamId::ServoOutputRaw => {
            let o = s.servo_out_us;
            MavMessage::SERVO_OUTPUT_RAW(dialect::SERVO_OUTPUT_RAW_DATA {
                time_usec: ctx.now_us as u32,
                port: 0,
                servo1_raw: o[0],
                servo2_raw: o[1],
                servo3_raw: o[2],
                servo4_raw: o[3],
                servo5_raw: o[4],
                servo6_raw: o[5],
                servo7_raw: o[6],
                servo8_raw: o[7],
                servo9_raw: 0,
                servo10_raw: 0,
                servo11_raw: 0,
                servo12_raw: 0,
                servo13_raw: 0,
                servo14_raw: 0,
                servo15_raw: 0,
                servo16_raw: 0,
            })
        }
        StreamId::ActuatorOutputStatus => {
            let mut actuator = [0.0f32; 32];
            for (a, &us) in actuator.iter_mut().zip(s.servo_out_us.iter()) {
                *a = f32::from(us);
            }
            MavMessage::ACTUATOR_OUTPUT_STATUS(dialect::ACTUATOR_OUTPUT_STATUS_DATA {
                time_usec: ctx.now_us,
                active: s.servo_out_us.len() as u32,
                actuator,
            })
        }
        StreamId::ScaledImu => {
            let a = s.imu.accel_m_s2 / G_M_S2 * 1000.0;
            let w = s.imu.gyro_rad_s * 1000.0;
            // 1 µT = 10 mgauss.
            let m = s.imu.mag_ut.map(|m| m * 10.0);
            MavMessage::SCALED_IMU(dialect::SCALED_IMU_DATA {
                time_boot_ms,
                xacc: sat_i16(a.x),
                yacc: sat_i16(a.y),
                zacc: sat_i16(a.z),
                xgyro: sat_i16(w.x),
                ygyro: sat_i16(w.y),
                zgyro: sat_i16(w.z),
                xmag: m.map_or(0, |m| sat_i16(m.x)),
                ymag: m.map_or(0, |m| sat_i16(m.y)),
                zmag: m.map_or(0, |m| sat_i16(m.z)),
                temperature: 0,
            })
        }
        StreamId::RawImu => {
            let i = &s.imu;
            MavMessage::RAW_IMU(dialect::RAW_IMU_DATA {
                time_usec: ctx.now_us,
                xacc: i.accel_counts[0],
                yacc: i.accel_counts[1],
                zacc: i.accel_counts[2],
                xgyro: i.gyro_counts[0],
                ygyro: i.gyro_counts[1],
                zgyro: i.gyro_counts[2],
                xmag: i.mag_counts[0],
                ymag: i.mag_counts[1],
                zmag: i.mag_counts[2],
                id: 0,
                temperature: 0,
            })
        }
        StreamId::HighresImu => highres_imu(s, ctx.now_us),
        StreamId::ScaledPressure => MavMessage::SCALED_PRESSURE(dialect::SCALED_PRESSURE_DATA {
            time_boot_ms,
            press_abs: (s.air.static_pressure_pa / 100.0) as f32,
            press_diff: (s.air.diff_pressure_pa / 100.0) as f32,
            temperature: sat_i16(s.air.temperature_c * 100.0),
            temperature_press_diff: 0,
        }),
        StreamId::Vibration => {
            let v = &s.vibration;
            let level = v.level_m_s2.map(|x| x as f32);
            MavMessage::VIBRATION(dialect::VIBRATION_DATA {
                time_usec: ctx.now_us,
                vibration_x: level.x,
                vibration_y: level.y,
                vibration_z: level.z,
                // The head has one accelerometer.
                clipping_0: v.accel_clip_count,
                clipping_1: 0,
                clipping_2: 0,
            })
        }
        StreamId::EstimatorStatus => estimator_status(s, ctx.now_us),
        StreamId::VfrHud => {
            let thr = ctx
                .throttle_channel
                .checked_sub(1)
                .and_then(|i| s.servo_out_us.get(i))
                .map_or(0, |&us| {
                    let (lo, hi) = ctx.throttle_range_us;
                    if hi > lo {
                        (((f32::from(us) - lo) / (hi - lo)).clamp(0.0, 1.0) * 100.0).round() as u16
                    } else {
                        0
                    }
                });
            MavMessage::VFR_HUD(dialect::VFR_HUD_DATA {
                airspeed: s.air.airspeed_m_s as f32,
                groundspeed: s.gps.speed_over_ground_m_s as f32,
                heading: (cdeg_0_360(att.euler.yaw_rad) / 100) as i16,
                throttle: thr,
                alt: s.air.baro_altitude_m as f32,
                climb: (-s.gps.vel_ned_m_s.z) as f32,
            })
        }
        StreamId::SimState => {
            let t = s.sim_truth.as_ref()?;
            let q = t.attitude.quaternion();
            let vel = t.vel_ned_m_s;
            let f = t.specific_force_body_m_s2;
            let w = t.rate_body_rad_s;
            MavMessage::SIM_STATE(dialect::SIM_STATE_DATA {
                q1: q.w as f32,
                q2: q.i as f32,
                q3: q.j as f32,
                q4: q.k as f32,
                roll: t.euler.roll_rad as f32,
                pitch: t.euler.pitch_rad as f32,
                yaw: t.euler.yaw_rad as f32,
                xacc: f.x as f32,
                yacc: f.y as f32,
                zacc: f.z as f32,
                xgyro: w.x as f32,
                ygyro: w.y as f32,
                zgyro: w.z as f32,
                lat: t.lat_deg as f32,
                lon: t.lon_deg as f32,
                alt: t.alt_msl_m as f32,
                std_dev_horz: 0.0,
                std_dev_vert: 0.0,
                vn: vel.x as f32,
                ve: vel.y as f32,
                vd: vel.z as f32,
                lat_int: deg_e7(t.lat_deg),
                lon_int: deg_e7(t.lon_deg),
            })
        }
        StreamId::SysStatus
        | StreamId::BatteryStatus
        | StreamId::SystemTime
        | StreamId::HomePosition
        | StreamId::MissionCurrent
        // These run on the clock and were answered by the first match.
        | StreamId::ExtendedSysState => return None,
    })
}

/// RC_CHANNELS rssi: the share of the RC inputs with pulses, % (the head's receiver reports
/// no signal strength). One scale throughout, 100 with every channel there: MAVSDK keeps the
/// last value other than 255 ("unknown"), so a 255 for a healthy receiver would leave it
/// showing the figure of the last dropout.
pub fn rc_rssi(rc_in_us: &[Option<u16>]) -> u8 {
    let n = rc_in_us.iter().filter(|c| c.is_some()).count();
    (n * 100).checked_div(rc_in_us.len()).unwrap_or(0) as u8
}

/// A STATUSTEXT's text field, bytes.
pub const STATUSTEXT_LEN: usize = 50;
/// The most chunks one long text is sent in (the rest is cut).
pub const STATUSTEXT_MAX_CHUNKS: usize = 4;

/// The longest prefix of `text` of at most `max` bytes that ends on a character boundary.
fn prefix(text: &str, max: usize) -> &str {
    let mut end = text.len().min(max);
    while !text.is_char_boundary(end) {
        end -= 1;
    }
    &text[..end]
}

/// A STATUSTEXT, cut to its 50 bytes on a character boundary.
pub fn statustext(severity: dialect::MavSeverity, text: &str) -> MavMessage {
    MavMessage::STATUSTEXT(dialect::STATUSTEXT_DATA {
        severity,
        text: prefix(text, STATUSTEXT_LEN).into(),
        id: 0,
        chunk_seq: 0,
    })
}

/// A text as STATUSTEXT messages: one with `id` 0 if it fits, else MAVLink 2 chunks that
/// share the non-zero `id`, `chunk_seq` 0, 1, …: 50 bytes each, the last one shorter (an empty
/// one follows a text that fills its last chunk exactly), which is how QGroundControl and
/// MAVProxy tell the end and reassemble them. At most [`STATUSTEXT_MAX_CHUNKS`] chunks (the
/// rest is cut). A chunked text is sent as ASCII (`µ` as `u`, `°` as `deg`, anything else
/// non-ASCII as `?`), so that no character is split between two chunks. A reader that ignores
/// the chunk fields sees the text's start first.
pub fn statustext_chunks(severity: dialect::MavSeverity, text: &str, id: u16) -> Vec<MavMessage> {
    if text.len() <= STATUSTEXT_LEN || id == 0 {
        return vec![statustext(severity, text)];
    }
    let mut ascii = String::with_capacity(text.len());
    for c in text.chars() {
        match c {
            c if c.is_ascii() => ascii.push(c),
            'µ' => ascii.push('u'),
            '°' => ascii.push_str("deg"),
            '–' | '—' | '−' => ascii.push('-'),
            _ => ascii.push('?'),
        }
    }
    // The last chunk holds at most 49 bytes, so that it always reads as the last.
    let room = STATUSTEXT_LEN * STATUSTEXT_MAX_CHUNKS - 1;
    let bytes = &ascii.as_bytes()[..ascii.len().min(room)];
    let mut chunks: Vec<MavMessage> = bytes
        .chunks(STATUSTEXT_LEN)
        .enumerate()
        .map(|(seq, part)| {
            let mut field = [0u8; STATUSTEXT_LEN];
            field[..part.len()].copy_from_slice(part);
            MavMessage::STATUSTEXT(dialect::STATUSTEXT_DATA {
                severity,
                text: field.into(),
                id,
                chunk_seq: seq as u8,
            })
        })
        .collect();
    if bytes.len() % STATUSTEXT_LEN == 0 {
        chunks.push(MavMessage::STATUSTEXT(dialect::STATUSTEXT_DATA {
            severity,
            text: [0u8; STATUSTEXT_LEN].into(),
            id,
            chunk_seq: chunks.len() as u8,
        }));
    }
    chunks
}
