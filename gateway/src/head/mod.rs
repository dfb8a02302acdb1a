//! The head side of the gateway: the sensor head (simulated or real) behind a frame link,
//! the decoder, the [`adapter`](crate::adapter) and the downlink.
//!
//! [`open`] starts the head's transport and returns it with the head link's logic
//! ([`link::HeadLink`]) for a caller that drives both in its own loop (the app does); [`spawn`]
//! starts one task that owns them instead. Every uplink frame is decoded with
//! [`links::Decoder`], turned into a [`VehicleState`] by the adapter (running the configured
//! attitude filter) and published on [`HeadHandle::state`]; every frame is answered with a
//! downlink frame carrying the latest [`HeadRequest`]. Notable events (link lost or back,
//! version mismatch, command acknowledgements, time-source switches, frame errors) go out on
//! [`HeadHandle::events`] for STATUSTEXT, and to the log once each.
//!
//! With [`HeadConfig::Sim`] the head is the embedded [`sim::SimHead`]: the estimator's flight
//! simulator and sensor models, encoded into real uplink frames by a simulated DSP and sent
//! through links' in-memory duplex pair, so the gateway reads them through exactly the code a
//! serial head goes through.

pub mod link;
pub mod scenario;
pub mod sim;

use std::path::PathBuf;

use serde::Deserialize;
use tokio::sync::{mpsc, watch};

use crate::state::{AttitudeSource, VehicleState};
use links::frame::{AckResult, HeadCommand, RequestedMode, TimeSource};
use links::transport::{CancellationToken, EndpointConfig};

pub use scenario::{Scenario, ScenarioError};

/// Where the sensor head is.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(rename_all = "lowercase", deny_unknown_fields)]
// Built once at start-up; the size difference does not matter.
#[allow(clippy::large_enum_variant)]
pub enum HeadConfig {
    /// The embedded simulated head (`[head.sim]` in a config file).
    Sim(SimHeadConfig),
    /// A real head on a transport (`head.link = "serial:/dev/ttyUSB0:115200"` or a table).
    Link(EndpointConfig),
}

impl Default for HeadConfig {
    fn default() -> Self {
        HeadConfig::Sim(SimHeadConfig::default())
    }
}

impl HeadConfig {
    /// The simulated head flying the scenario in `path` (`gateway --scenario FILE`).
    pub fn sim_with_scenario_file(path: impl Into<PathBuf>) -> Self {
        HeadConfig::Sim(SimHeadConfig {
            scenario_file: Some(path.into()),
            scenario: Scenario::default(),
        })
    }
}

/// The embedded simulated head.
#[derive(Debug, Clone, PartialEq, Default, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SimHeadConfig {
    /// A scenario file (see [`Scenario`]); when set it is read at start-up and replaces
    /// [`SimHeadConfig::scenario`].
    pub scenario_file: Option<PathBuf>,
    /// The scenario given inline.
    pub scenario: Scenario,
}

impl SimHeadConfig {
    /// The scenario to fly: the file's if one is named, else the inline one.
    ///
    /// # Errors
    /// [`ScenarioError`] if the file cannot be read or is invalid.
    pub fn resolve(&self) -> Result<Scenario, ScenarioError> {
        match &self.scenario_file {
            Some(path) => Scenario::from_file(path),
            None => {
                self.scenario.validate()?;
                Ok(self.scenario.clone())
            }
        }
    }
}

/// Which attitude the gateway reports and which filter it runs.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AttitudeConfig {
    /// The gateway's filter (default) or the head's own estimate.
    #[serde(with = "attitude_source_serde")]
    pub source: AttitudeSource,
    /// The filter's name as `estimator list` prints it (`estimator::filters::NAMES`).
    pub filter: String,
    /// Magnetic declination at the flying site, degrees, east positive (true heading =
    /// magnetic heading + declination). Unset: the simulated site's own for the embedded
    /// head, 0 for a real head (set it for your field: a wrong declination is a constant
    /// heading error of the same size).
    pub declination_deg: Option<f64>,
    /// Magnetic dip (inclination) at the flying site, degrees, positive down (about −35° at
    /// the thesis's Pampulha, +65° in central Europe). Unset: the simulated site's own for the
    /// embedded head; unknown for a real head, whose filter then learns it from the
    /// magnetometer (a model dip from another site would make it call the field disturbed).
    pub dip_deg: Option<f64>,
    /// The head's pre-flight accelerometer calibration (`[attitude.accel_calibration]` with
    /// `offset_m_s2` and `matrix`, as `estimator calibrate --output` writes it), applied to
    /// the accelerometer samples before the gateway's filter (`calibrated = matrix · (raw −
    /// offset_m_s2)`). The reported raw IMU is left as the head sent it. Unset: for the
    /// embedded simulated head, the calibration its simulated pre-flight procedure gives (what
    /// `estimator calibrate` prints); none for a real head (calibrate yours).
    pub accel_calibration: Option<estimator::calibration::AccelCalibration>,
}

/// The filter the gateway runs by default: the project's own `robust` filter
/// (`estimator/ROBUST.md`), which beats the thesis's filters on every simulated flight and VQF
/// on the real BROAD trials.
pub const DEFAULT_FILTER: &str = "robust";

impl Default for AttitudeConfig {
    fn default() -> Self {
        AttitudeConfig {
            source: AttitudeSource::Gateway,
            filter: DEFAULT_FILTER.to_owned(),
            declination_deg: None,
            dip_deg: None,
            accel_calibration: None,
        }
    }
}

mod attitude_source_serde {
    use serde::{Deserialize, Deserializer};

    use crate::state::AttitudeSource;

    pub(super) fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<AttitudeSource, D::Error> {
        let s = String::deserialize(d)?;
        match s.as_str() {
            "gateway" => Ok(AttitudeSource::Gateway),
            "head" => Ok(AttitudeSource::Head),
            other => Err(serde::de::Error::invalid_value(
                serde::de::Unexpected::Str(other),
                &"\"gateway\" or \"head\"",
            )),
        }
    }
}

/// What the MAVLink side asks the head for; sent in every downlink frame.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct HeadRequest {
    /// The mode to request (the head's selector still decides, Table 3.3).
    pub mode: RequestedMode,
    /// Pulse widths for outputs 1–8, µs; `None` leaves the output at its failsafe.
    pub actuator_us: [Option<u16>; 8],
    /// A command for the head; a new value (different from the previous one) is sent with a
    /// new command sequence number and repeated until the head acknowledges it.
    pub command: Option<HeadCommand>,
}

/// A notable event on the head side, for STATUSTEXT and the log.
#[derive(Debug, Clone, PartialEq)]
pub enum HeadEvent {
    /// The transport to the head came up (or the first frame after a loss arrived).
    LinkUp {
        /// What the transport says it is.
        describe: String,
    },
    /// No frames for a while, or the transport went down.
    LinkLost {
        /// Why.
        reason: String,
    },
    /// The head speaks another frame protocol version.
    VersionMismatch {
        /// The version in its frames.
        head_version: u8,
        /// The version this gateway speaks.
        gateway_version: u8,
    },
    /// Frames were rejected since the last report (CRC, length, kind).
    FrameErrors {
        /// Rejected frames in this report's interval.
        new_errors: u64,
        /// Rejected frames since start.
        total_errors: u64,
        /// The latest error, readable.
        last_error: String,
    },
    /// The head's cycle timing switched source (TIMEPULSE2 ↔ TIMER).
    TimeSourceChanged {
        /// The source from this cycle on.
        source: TimeSource,
    },
    /// The head acknowledged a command.
    CommandAck {
        /// The command.
        command: HeadCommand,
        /// Its result.
        result: AckResult,
    },
    /// The hardware selector's effective mode changed.
    SelectorChanged {
        /// Auto is in effect.
        auto_active: bool,
    },
    /// The simulated head itself reports something (scenario event).
    Sim {
        /// What happened.
        message: String,
    },
}

impl HeadEvent {
    /// Whether this is bad news (a STATUSTEXT of WARNING severity rather than INFO).
    pub fn is_warning(&self) -> bool {
        match self {
            HeadEvent::LinkLost { .. }
            | HeadEvent::VersionMismatch { .. }
            | HeadEvent::FrameErrors { .. } => true,
            HeadEvent::TimeSourceChanged { source } => *source == TimeSource::Timer,
            HeadEvent::CommandAck { result, .. } => {
                !matches!(result, AckResult::Done | AckResult::InProgress)
            }
            HeadEvent::LinkUp { .. }
            | HeadEvent::SelectorChanged { .. }
            | HeadEvent::Sim { .. } => false,
        }
    }
}

/// One short line, fit for a STATUSTEXT (at most 50 characters for the common cases).
impl std::fmt::Display for HeadEvent {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            HeadEvent::LinkUp { .. } => write!(f, "Head link up"),
            HeadEvent::LinkLost { .. } => write!(f, "Head link lost"),
            HeadEvent::VersionMismatch {
                head_version,
                gateway_version,
            } => write!(
                f,
                "Head protocol v{head_version}, gateway v{gateway_version}"
            ),
            HeadEvent::FrameErrors {
                new_errors,
                total_errors,
                ..
            } => write!(
                f,
                "Head link: {new_errors} bad frames ({total_errors} total)"
            ),
            HeadEvent::TimeSourceChanged { source } => match source {
                TimeSource::TimePulse => write!(f, "Head timing: GPS time pulse"),
                TimeSource::Timer => write!(f, "Head timing: time pulse lost, TIMER"),
            },
            HeadEvent::CommandAck { command, result } => {
                let (id, _, _) = command.to_wire();
                write!(f, "Head command {id}: {result:?}")
            }
            HeadEvent::SelectorChanged { auto_active } => {
                write!(
                    f,
                    "Head selector: {}",
                    if *auto_active { "AUTO" } else { "MANUAL" }
                )
            }
            HeadEvent::Sim { message } => write!(f, "Sim: {message}"),
        }
    }
}

/// Why the head side could not start.
#[derive(Debug, thiserror::Error)]
pub enum HeadError {
    /// The configured filter is not known, or its settings are invalid.
    #[error(transparent)]
    Filter(#[from] estimator::filters::BuildError),
    /// The simulated head's scenario is invalid.
    #[error(transparent)]
    Scenario(#[from] ScenarioError),
    /// The simulated aircraft could not be set up.
    #[error("simulated head: {0}")]
    Sim(#[from] estimator::flights::FlightError),
    /// The endpoint configuration is invalid.
    #[error("head endpoint: {0}")]
    Endpoint(#[from] links::transport::EndpointError),
}

/// The running head side. It takes no sensor offsets (the vehicle's calibration reaches the
/// adapter only through [`link::HeadLink::apply_sensor_update`], which the gateway's own loop
/// calls); its adapter runs with none.
#[derive(Debug)]
pub struct HeadHandle {
    /// The aircraft; updated once per uplink frame.
    pub state: watch::Receiver<VehicleState>,
    /// The latest request; Manual with no actuators by default.
    pub request: watch::Sender<HeadRequest>,
    /// Notable events for STATUSTEXT.
    pub events: mpsc::Receiver<HeadEvent>,
    /// The embedded simulator's true state, one value per cycle (`None` for a real head).
    pub sim_truth: Option<watch::Receiver<crate::state::SimTruth>>,
}

/// Capacity of [`HeadHandle::events`]; events beyond it are dropped (and logged).
pub const EVENT_CAPACITY: usize = 64;

/// Starts the head side: the simulated head (if configured), the head link task, the adapter.
///
/// # Errors
/// [`HeadError`] for an unknown filter name, an invalid scenario or endpoint. A head that
/// cannot be reached is not an error: the link task keeps trying and reports it.
pub async fn spawn(
    head: &HeadConfig,
    attitude: &AttitudeConfig,
    shutdown: CancellationToken,
) -> Result<HeadHandle, HeadError> {
    spawn_with(head, &adapter_for(attitude), shutdown).await
}

/// [`spawn`] with every adapter setting (filter tuning, battery channel gains).
///
/// # Errors
/// As [`spawn`].
pub async fn spawn_with(
    head: &HeadConfig,
    adapter: &crate::adapter::AdapterConfig,
    shutdown: CancellationToken,
) -> Result<HeadHandle, HeadError> {
    let (event_tx, event_rx) = mpsc::channel(EVENT_CAPACITY);
    let HeadSide {
        link,
        head,
        sim_truth,
        ..
    } = open_with(head, adapter, shutdown.clone(), event_tx.clone())?;
    let (state_tx, state_rx) = watch::channel(VehicleState::default());
    let (request_tx, request_rx) = watch::channel(HeadRequest::default());
    tokio::spawn(link::run(
        link,
        head,
        link::Channels {
            state: state_tx,
            request: request_rx,
            events: event_tx,
        },
        shutdown,
    ));
    Ok(HeadHandle {
        state: state_rx,
        request: request_tx,
        events: event_rx,
        sim_truth,
    })
}

/// The head side for a caller that drives the head link in its own loop (the app): the
/// transport (or the simulated head's end of the in-memory pair) and the link's logic.
#[derive(Debug)]
pub struct HeadSide {
    /// The transport to the head: feed its events to [`HeadSide::head`].
    pub link: links::transport::LinkHandle,
    /// The head link's logic ([`link::HeadLink`]).
    pub head: link::HeadLink,
    /// The embedded simulator's true state, one value per cycle (`None` for a real head).
    pub sim_truth: Option<watch::Receiver<crate::state::SimTruth>>,
    /// The embedded simulator's own events (scenario notes; `None` for a real head).
    pub sim_events: Option<mpsc::Receiver<HeadEvent>>,
}

/// Starts the head's transport (and the simulated head, if configured) and returns it with the
/// head link's logic, for the caller to drive ([`HeadSide`]).
///
/// # Errors
/// As [`spawn`].
pub fn open(
    head: &HeadConfig,
    attitude: &AttitudeConfig,
    shutdown: CancellationToken,
) -> Result<HeadSide, HeadError> {
    let (events, rx) = mpsc::channel(EVENT_CAPACITY);
    let mut side = open_with(head, &adapter_for(attitude), shutdown, events)?;
    if side.sim_truth.is_some() {
        side.sim_events = Some(rx);
    }
    Ok(side)
}

/// The adapter settings for `attitude`, the rest at their defaults.
fn adapter_for(attitude: &AttitudeConfig) -> crate::adapter::AdapterConfig {
    crate::adapter::AdapterConfig {
        attitude: attitude.clone(),
        ..Default::default()
    }
}

/// The accelerometer calibration the gateway applies: the configured one, else the embedded
/// simulated head's own pre-flight calibration, else none (a real head uncalibrated).
fn accel_calibration(
    attitude: &AttitudeConfig,
    sim: Option<&sim::SimHead>,
) -> Option<estimator::calibration::AccelCalibration> {
    let (calibration, from) = match (attitude.accel_calibration, sim) {
        (Some(c), _) => (Some(c), "the configuration's"),
        (None, Some(sim)) => (
            sim.accel_calibration(),
            "the simulated pre-flight procedure's",
        ),
        (None, None) => (None, "none"),
    };
    tracing::info!("accelerometer calibration: {from}");
    calibration
}

/// What [`open`] builds before it opens anything (`gateway check`): the simulated head and
/// the adapter with its filter and calibration.
///
/// # Errors
/// As [`open`], for everything but the transport.
pub fn check(head: &HeadConfig, attitude: &AttitudeConfig) -> Result<(), HeadError> {
    build(head, &adapter_for(attitude)).map(|_| ())
}

/// The simulated head (for [`HeadConfig::Sim`]) and the adapter, as `adapter` and the head
/// configure them.
/// The filters' settings told the site's field: the configured declination and dip, else
/// the simulated site's for the embedded head; for a real head a declination of 0 and no
/// model dip (the filters' model is the simulated site's, which would be another place's).
fn site_settings(
    adapter: &crate::adapter::AdapterConfig,
    sim: Option<&sim::SimHead>,
) -> estimator::filters::FilterSettings {
    let mut settings = adapter.filter_settings.clone();
    let declination_rad = adapter
        .attitude
        .declination_deg
        .map(f64::to_radians)
        .or_else(|| sim.map(sim::SimHead::declination_rad))
        .unwrap_or(0.0);
    settings.set_declination(declination_rad);
    match (adapter.attitude.dip_deg, sim) {
        (Some(dip_deg), _) => settings.set_dip(Some(dip_deg.to_radians())),
        (None, Some(_)) => {}
        (None, None) => settings.set_dip(None),
    }
    settings
}

fn build(
    head: &HeadConfig,
    adapter: &crate::adapter::AdapterConfig,
) -> Result<(Option<sim::SimHead>, crate::adapter::Adapter), HeadError> {
    let sim = match head {
        HeadConfig::Sim(cfg) => Some(sim::SimHead::new(&cfg.resolve()?)?),
        HeadConfig::Link(_) => None,
    };
    let mut adapter = adapter.clone();
    adapter.filter_settings = site_settings(&adapter, sim.as_ref());
    adapter.attitude.accel_calibration = accel_calibration(&adapter.attitude, sim.as_ref());
    let adapter = crate::adapter::Adapter::new(&adapter)?;
    Ok((sim, adapter))
}

/// [`open`] with every adapter setting; the simulated head's events go to `sim_events`.
fn open_with(
    head: &HeadConfig,
    adapter: &crate::adapter::AdapterConfig,
    shutdown: CancellationToken,
    sim_events: mpsc::Sender<HeadEvent>,
) -> Result<HeadSide, HeadError> {
    let gains = (adapter.proc_battery, adapter.act_battery);
    let (sim, adapter) = build(head, adapter)?;
    let mut sim_truth = None;
    let link = match head {
        HeadConfig::Sim(_) => {
            let options = links::transport::LinkOptions::default();
            let (gateway_end, head_end) =
                links::transport::memory::pair(&options, shutdown.clone());
            let Some(mut sim) = sim else {
                unreachable!("a simulated head was built above for HeadConfig::Sim");
            };
            sim.set_battery_gains(gains.0, gains.1);
            let (truth_tx, truth_rx) =
                watch::channel(crate::state::SimTruth::from_truth(0, sim.truth()));
            sim_truth = Some(truth_rx);
            tokio::spawn(sim::run(
                sim,
                head_end,
                sim::RunOptions::default(),
                shutdown,
                Some(sim_events),
                Some(truth_tx),
            ));
            gateway_end
        }
        HeadConfig::Link(endpoint) => {
            endpoint.validate()?;
            links::transport::spawn(
                endpoint.clone(),
                &links::transport::LinkOptions::default(),
                shutdown,
            )
        }
    };
    let head = link::HeadLink::new(adapter, link::LinkTaskOptions::default(), link.sender());
    Ok(HeadSide {
        link,
        head,
        sim_truth,
        sim_events: None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_simulated_head_comes_calibrated_unless_configured() {
        let sim = sim::SimHead::new(&scenario::Scenario::default()).unwrap();
        let own = sim
            .accel_calibration()
            .expect("the simulated procedure calibrates");
        // The thesis's ADXL345 has a bias of tens of mg: the calibration removes it.
        assert!(
            own.offset_m_s2.iter().map(|x| x * x).sum::<f64>().sqrt() > 0.1,
            "{own:?}"
        );
        let unset = AttitudeConfig::default();
        assert_eq!(accel_calibration(&unset, Some(&sim)), Some(own));
        assert_eq!(
            accel_calibration(&unset, None),
            None,
            "a real head: yours to calibrate"
        );
        let configured = AttitudeConfig {
            accel_calibration: Some(estimator::calibration::AccelCalibration::IDENTITY),
            ..AttitudeConfig::default()
        };
        assert_eq!(
            accel_calibration(&configured, Some(&sim)),
            Some(estimator::calibration::AccelCalibration::IDENTITY)
        );
    }

    #[test]
    fn a_real_head_is_told_no_other_sites_field() {
        let sim = sim::SimHead::new(&scenario::Scenario::default()).unwrap();
        let model = estimator::filters::FilterSettings::default().robust;
        assert!(model.mag_dip_sigma_rad > 0.0, "the model dip is in use");
        let with = |declination_deg, dip_deg| crate::adapter::AdapterConfig {
            attitude: AttitudeConfig {
                declination_deg,
                dip_deg,
                ..AttitudeConfig::default()
            },
            ..Default::default()
        };
        // The embedded head: its own site's field.
        let s = site_settings(&with(None, None), Some(&sim)).robust;
        assert_eq!(s.mag_declination_rad, sim.declination_rad());
        assert_eq!(
            (s.mag_dip_rad, s.mag_dip_sigma_rad),
            (model.mag_dip_rad, model.mag_dip_sigma_rad)
        );
        // A real head: declination 0, no model dip (learnt from the magnetometer).
        let s = site_settings(&with(None, None), None).robust;
        assert_eq!((s.mag_declination_rad, s.mag_dip_sigma_rad), (0.0, 0.0));
        // Configured: what the config says, for either.
        for head in [Some(&sim), None] {
            let s = site_settings(&with(Some(3.0), Some(65.0)), head).robust;
            assert!((s.mag_declination_rad - 3f64.to_radians()).abs() < 1e-12);
            assert!((s.mag_dip_rad - 65f64.to_radians()).abs() < 1e-12);
            assert_eq!(s.mag_dip_sigma_rad, model.mag_dip_sigma_rad);
        }
    }

    #[test]
    fn events_read_as_short_lines() {
        let e = HeadEvent::TimeSourceChanged {
            source: TimeSource::Timer,
        };
        assert!(e.is_warning());
        assert_eq!(e.to_string(), "Head timing: time pulse lost, TIMER");
        let e = HeadEvent::FrameErrors {
            new_errors: 3,
            total_errors: 12,
            last_error: "bad frame CRC".into(),
        };
        assert!(e.to_string().len() <= 50);
        assert!(!HeadEvent::SelectorChanged { auto_active: true }.is_warning());
    }

    #[test]
    fn default_attitude_is_the_gateway_filter_and_it_exists() {
        let a = AttitudeConfig::default();
        assert_eq!(a.source, AttitudeSource::Gateway);
        assert!(estimator::filters::canonical(&a.filter).is_some());
    }
}
