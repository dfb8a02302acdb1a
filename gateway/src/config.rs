//! The gateway's configuration: one TOML file, typed and validated at start-up.
//!
//! Every table and every struct denies unknown keys, so a misspelt key stops start-up with
//! the file, the key's path (`mavlink.endpoints[1].bind`), its line and column, and what was
//! expected ([`ConfigError::Invalid`]). [`Config::default`] is exactly `configs/sim.toml`
//! (a test checks it): the embedded simulated head, UDP to 127.0.0.1:14550 and a TCP server
//! on 127.0.0.1:5760.
//!
//! ```toml
//! [head]            # where the sensor head is (crate::head::HeadConfig)
//! [attitude]        # which attitude estimate is reported (crate::head::AttitudeConfig)
//! [vehicle]         # the MAVLink vehicle (crate::vehicle::VehicleConfig)
//! [selector]        # the software gate in front of the head's selector (crate::selector::SelectorConfig)
//! [mavlink]         # routing tunables
//! [[mavlink.endpoints]]
//! kind = "udp-client"          # or udp-server, tcp-server, tcp-client, serial
//! address = "127.0.0.1:14550"
//! [logging]
//! level = "info"
//! [tlog]            # telemetry logs (crate::tlog::TlogConfig)
//! directory = "tlogs"
//! ```

use std::fmt;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::time::Duration;

use serde::Deserialize;

use crate::head::{AttitudeConfig, HeadConfig, SimHeadConfig};
use crate::router::{ClientPolicy, SigningMode};
use crate::tlog::TlogConfig;
use crate::vehicle::VehicleConfig;

/// Why a configuration could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("cannot read config {path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// The operating system's error.
        #[source]
        source: std::io::Error,
    },
    /// The file is not valid TOML, or a key or value is wrong.
    #[error("{path}:{line}:{column}: key `{key}`: {message}")]
    Invalid {
        /// The file (or `<string>` for text given directly).
        path: PathBuf,
        /// The dotted path of the offending key (`.` for the whole document).
        key: String,
        /// 1-based line of the offending text (0 if unknown).
        line: usize,
        /// 1-based column of the offending text (0 if unknown).
        column: usize,
        /// What was wrong and what was expected.
        message: String,
    },
}

/// The whole configuration file.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    /// Where the sensor head is.
    pub head: HeadConfig,
    /// Which attitude estimate is reported, and with which filter.
    pub attitude: AttitudeConfig,
    /// The MAVLink vehicle: ids, stream rates, parameter and mission files.
    pub vehicle: VehicleConfig,
    /// The software gate in front of the head's selector (gates, timeouts, failsafe).
    pub selector: crate::selector::SelectorConfig,
    /// MAVLink endpoints and routing.
    pub mavlink: MavlinkConfig,
    /// Logging.
    pub logging: LoggingConfig,
    /// Telemetry logs (tlog files of every packet routed).
    pub tlog: TlogConfig,
}

impl Config {
    /// Loads and validates `path`.
    ///
    /// # Errors
    /// [`ConfigError::Read`] if the file cannot be read, [`ConfigError::Invalid`] naming the
    /// key, line and column of the first wrong key or value.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: path.to_owned(),
            source,
        })?;
        Self::parse(&text, path)
    }

    /// Parses and validates `text`; `path` only names the source in errors.
    ///
    /// # Errors
    /// [`ConfigError::Invalid`] naming the key, line and column of the first wrong key or
    /// value.
    pub fn parse(text: &str, path: &Path) -> Result<Self, ConfigError> {
        let invalid = |key: String, span: Option<std::ops::Range<usize>>, message: String| {
            let (line, column) = span.map_or((0, 0), |s| line_column(text, s.start));
            ConfigError::Invalid {
                path: path.to_owned(),
                key,
                line,
                column,
                message,
            }
        };
        let de = toml::Deserializer::parse(text)
            .map_err(|e| invalid(".".into(), e.span(), e.message().trim().to_owned()))?;
        let config: Config = serde_path_to_error::deserialize(de).map_err(|e| {
            let mut key = e.path().to_string();
            let inner = e.into_inner();
            let message = inner.message().trim().to_owned();
            let mut span = inner.span();
            // Tagged enums (endpoint kinds) are buffered by serde, so toml can only point at
            // their table; find the unknown key itself inside it.
            if let Some(field) = unknown_field(&message) {
                let from = span.as_ref().map_or(0, |s| s.start);
                if let Some(at) = find_key(text, from, field) {
                    span = Some(at..at + field.len());
                    if !key.ends_with(field) {
                        key = format!("{key}.{field}");
                    }
                }
            }
            invalid(key, span, message)
        })?;
        config
            .validate()
            .map_err(|(key, message)| invalid(key, None, message))?;
        Ok(config)
    }

    /// Checks what serde cannot: cross-field rules.
    fn validate(&self) -> Result<(), (String, String)> {
        if estimator::filters::canonical(&self.attitude.filter).is_none() {
            return Err((
                "attitude.filter".into(),
                format!(
                    "unknown filter `{}`, expected one of {}",
                    self.attitude.filter,
                    estimator::filters::NAMES.join(", ")
                ),
            ));
        }
        if let Some(Err(reason)) = self.attitude.accel_calibration.map(|c| c.validate()) {
            return Err(("attitude.accel_calibration".into(), reason));
        }
        if let Err(crate::selector::SelectorConfigError::OutOfRange {
            key,
            value,
            expected,
        }) = self.selector.validate()
        {
            return Err((
                format!("selector.{key}"),
                format!("{value}: expected {expected}"),
            ));
        }
        if !(1..=MAX_QUEUE_LEN).contains(&self.mavlink.queue_len) {
            return Err((
                "mavlink.queue_len".into(),
                format!(
                    "expected 1 to {MAX_QUEUE_LEN} messages, got {}",
                    self.mavlink.queue_len
                ),
            ));
        }
        if let Some(d) = self.attitude.declination_deg {
            if !(-180.0..=180.0).contains(&d) {
                return Err((
                    "attitude.declination_deg".into(),
                    format!("expected -180 to 180 degrees, got {d}"),
                ));
            }
        }
        if let Some(d) = self.attitude.dip_deg {
            if !(-90.0..=90.0).contains(&d) {
                return Err((
                    "attitude.dip_deg".into(),
                    format!("expected -90 to 90 degrees, got {d}"),
                ));
            }
        }
        if !(1..=MAX_MISSION_ITEM_TIMEOUT_MS).contains(&self.vehicle.mission_item_timeout_ms) {
            return Err((
                "vehicle.mission_item_timeout_ms".into(),
                format!(
                    "expected 1 to {MAX_MISSION_ITEM_TIMEOUT_MS} ms, got {}",
                    self.vehicle.mission_item_timeout_ms
                ),
            ));
        }
        for (i, e) in self.mavlink.endpoints.iter().enumerate() {
            if e.mavlink_version() == WireVersion::V1
                && e.signing_setting().0 == Some(SigningMode::Sign)
            {
                return Err((
                    format!("mavlink.endpoints[{i}].signing"),
                    "\"sign\" with mavlink_version = 1: MAVLink 1 frames cannot be signed \
                     (\"require\" still refuses unsigned commands here; or \"off\")"
                        .into(),
                ));
            }
            if let MavEndpointConfig::Serial(c) = e {
                if c.path.as_os_str().is_empty() {
                    return Err((
                        format!("mavlink.endpoints[{i}].path"),
                        "expected a device, e.g. /dev/ttyUSB1".into(),
                    ));
                }
                if c.baud == 0 {
                    return Err((
                        format!("mavlink.endpoints[{i}].baud"),
                        "expected a baud rate above 0, e.g. 57600".into(),
                    ));
                }
                if c.radio && c.radio_queue_bytes < 280 {
                    return Err((
                        format!("mavlink.endpoints[{i}].radio_queue_bytes"),
                        format!(
                            "expected at least 280 bytes (one frame), got {}",
                            c.radio_queue_bytes
                        ),
                    ));
                }
            }
        }
        if self.mavlink.batch_bytes > MAX_BATCH_BYTES {
            return Err((
                "mavlink.batch_bytes".into(),
                format!(
                    "expected at most {MAX_BATCH_BYTES} bytes (one UDP datagram), got {}",
                    self.mavlink.batch_bytes
                ),
            ));
        }
        for (name, value) in [
            ("mavlink.route_timeout_s", self.mavlink.route_timeout_s),
            ("mavlink.peer_timeout_s", self.mavlink.peer_timeout_s),
            (
                "mavlink.heartbeat_timeout_s",
                self.mavlink.heartbeat_timeout_s,
            ),
        ] {
            if !(value.is_finite() && value > 0.0 && value <= MAX_TIMEOUT_S) {
                return Err((
                    name.into(),
                    format!("expected seconds > 0 and at most {MAX_TIMEOUT_S}, got {value}"),
                ));
            }
        }
        self.tlog.validate()?;
        Ok(())
    }
}

/// `head` switched to the simulated head scripted by the scenario file at `path`.
///
/// # Errors
/// [`ConfigError::Invalid`] if the scenario cannot be used.
pub fn head_with_scenario(head: &HeadConfig, path: &Path) -> Result<HeadConfig, ConfigError> {
    if let HeadConfig::Link(endpoint) = head {
        tracing::info!(%endpoint, "--scenario: the simulated head replaces the configured head");
    }
    // Checked now, so that a bad scenario stops start-up with its own message.
    crate::head::Scenario::from_file(path).map_err(|e| ConfigError::Invalid {
        path: path.to_owned(),
        key: "--scenario".into(),
        line: 0,
        column: 0,
        message: e.to_string(),
    })?;
    Ok(HeadConfig::Sim(SimHeadConfig {
        scenario_file: Some(path.to_owned()),
        ..SimHeadConfig::default()
    }))
}

/// The key named by serde's "unknown field `x`" message, or by a wrong `mavlink_version`'s.
fn unknown_field(message: &str) -> Option<&str> {
    if message.starts_with(WIRE_VERSION_ERROR) {
        return Some("mavlink_version");
    }
    let rest = message.strip_prefix("unknown field `")?;
    rest.split('`').next()
}

/// Byte offset of a line at or after `from` that assigns `key`.
fn find_key(text: &str, from: usize, key: &str) -> Option<usize> {
    let mut offset = 0;
    for line in text.split_inclusive('\n') {
        let start = offset;
        offset += line.len();
        if offset <= from {
            continue;
        }
        let trimmed = line.trim_start();
        if let Some(rest) = trimmed.strip_prefix(key) {
            if rest.trim_start().starts_with('=') {
                return Some(start + (line.len() - trimmed.len()));
            }
        }
    }
    None
}

/// 1-based line and column (in characters) of byte `offset` in `text`.
fn line_column(text: &str, offset: usize) -> (usize, usize) {
    let before = &text[..offset.min(text.len())];
    let line = before.matches('\n').count() + 1;
    let column = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    (line, column)
}

/// Largest UDP payload over IPv4, the limit of [`MavlinkConfig::batch_bytes`].
const MAX_BATCH_BYTES: usize = 65_507;
/// The longest queue an endpoint may have, messages (far beyond any use; tokio's channels
/// refuse sizes near `usize::MAX`).
const MAX_QUEUE_LEN: usize = 1 << 20;
/// The longest route, peer or heartbeat timeout, s (a day).
const MAX_TIMEOUT_S: f64 = 86_400.0;
/// The longest a mission transfer waits for an item, ms (a minute).
const MAX_MISSION_ITEM_TIMEOUT_MS: u32 = 60_000;

/// MAVLink endpoints and the router's tunables.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MavlinkConfig {
    /// The endpoints, each run by its own supervised task.
    pub endpoints: Vec<MavEndpointConfig>,
    /// Send queue per client, batches (one datagram or write each, see
    /// [`MavlinkConfig::batch_bytes`]); a client that does not keep up loses the excess.
    pub queue_len: usize,
    /// A learnt (system, component) route is forgotten after this long without a message, s.
    pub route_timeout_s: f64,
    /// A UDP server peer that sent nothing for this long is dropped, s.
    pub peer_timeout_s: f64,
    /// A client's heartbeat is reported lost after this long, s.
    pub heartbeat_timeout_s: f64,
    /// The frames one loop iteration produces for a client leave together, as one datagram
    /// or write of at most this many bytes; 0 sends every frame on its own.
    pub batch_bytes: usize,
    /// MAVLink 2 signing: where the key and the timestamps live.
    pub signing: SigningFilesConfig,
}

/// `[mavlink.signing]`: the signing key and timestamp files.
#[derive(Debug, Clone, Default, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SigningFilesConfig {
    /// The 32-byte key: 32 raw bytes or 64 hexadecimal digits. Absent file: no key until a
    /// SETUP_SIGNING over a secure endpoint writes one. No key: nothing is signed or checked.
    pub key_file: Option<PathBuf>,
    /// The last signing timestamp used (a decimal number, rewritten every 10 s and at exit);
    /// default: the key file's name with `.timestamp` appended.
    pub timestamp_file: Option<PathBuf>,
}

impl SigningFilesConfig {
    /// The signer's files, `None` if signing is not configured.
    pub fn files(&self) -> Option<crate::router::signing::SignerFiles> {
        let key = self.key_file.clone()?;
        let timestamp = self.timestamp_file.clone().unwrap_or_else(|| {
            let mut name = key.clone().into_os_string();
            name.push(".timestamp");
            PathBuf::from(name)
        });
        Some(crate::router::signing::SignerFiles {
            key: Some(key),
            timestamp: Some(timestamp),
        })
    }
}

impl MavlinkConfig {
    /// [`MavlinkConfig::route_timeout_s`] as a duration.
    pub fn route_timeout(&self) -> Duration {
        Duration::from_secs_f64(self.route_timeout_s)
    }
    /// [`MavlinkConfig::peer_timeout_s`] as a duration.
    pub fn peer_timeout(&self) -> Duration {
        Duration::from_secs_f64(self.peer_timeout_s)
    }
    /// [`MavlinkConfig::heartbeat_timeout_s`] as a duration.
    pub fn heartbeat_timeout(&self) -> Duration {
        Duration::from_secs_f64(self.heartbeat_timeout_s)
    }
}

impl Default for MavlinkConfig {
    fn default() -> Self {
        Self {
            endpoints: vec![
                MavEndpointConfig::UdpClient(UdpClientConfig {
                    address: SocketAddr::from(([127, 0, 0, 1], 14550)),
                    signing: None,
                    secure: false,
                    mavlink_version: WireVersion::V2,
                }),
                MavEndpointConfig::TcpServer(TcpServerConfig {
                    bind: SocketAddr::from(([127, 0, 0, 1], 5760)),
                    signing: None,
                    secure: false,
                    mavlink_version: WireVersion::V2,
                }),
            ],
            queue_len: 256,
            route_timeout_s: 30.0,
            peer_timeout_s: 30.0,
            heartbeat_timeout_s: 3.5,
            batch_bytes: crate::router::MAX_BATCH,
            signing: SigningFilesConfig::default(),
        }
    }
}

/// One MAVLink endpoint.
#[derive(Debug, Clone, PartialEq, Eq, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum MavEndpointConfig {
    /// Send to (and receive from) one peer, e.g. a ground station on 127.0.0.1:14550.
    UdpClient(UdpClientConfig),
    /// Listen on a port; every peer that sends a datagram becomes a client.
    UdpServer(UdpServerConfig),
    /// Accept TCP connections; each is a client.
    TcpServer(TcpServerConfig),
    /// Connect to a TCP server (reconnecting with backoff).
    TcpClient(TcpClientConfig),
    /// A serial port, e.g. a radio modem.
    Serial(SerialEndpointConfig),
}

impl MavlinkConfig {
    /// What the signing settings promise but will not do, one readable line each, for the
    /// log at start-up: `key_present` is whether the gateway starts with a key.
    pub fn signing_warnings(&self, key_present: bool) -> Vec<String> {
        let mut out = Vec::new();
        if self.signing.key_file.is_none() && self.signing.timestamp_file.is_some() {
            out.push(
                "mavlink.signing.timestamp_file is ignored without mavlink.signing.key_file"
                    .to_owned(),
            );
        }
        if key_present {
            return out;
        }
        let installable = self.endpoints.iter().any(|e| e.policy().secure);
        for (i, e) in self.endpoints.iter().enumerate() {
            let (explicit, _) = e.signing_setting();
            if let Some(mode @ (SigningMode::Require | SigningMode::Sign)) = explicit {
                let word = if mode == SigningMode::Require {
                    "require"
                } else {
                    "sign"
                };
                out.push(if installable {
                    format!(
                        "mavlink.endpoints[{i}] ({e}): signing = \"{word}\" does nothing until \
                         a key is installed (no key yet; SETUP_SIGNING over a secure endpoint)"
                    )
                } else {
                    format!(
                        "mavlink.endpoints[{i}] ({e}): signing = \"{word}\" does nothing: no key \
                         (set mavlink.signing.key_file) and no secure endpoint to install one"
                    )
                });
            }
        }
        out
    }
}

impl MavEndpointConfig {
    /// The `signing` setting as written (`None`: the endpoint kind's default) and `secure`.
    fn signing_setting(&self) -> (Option<SigningMode>, bool) {
        match self {
            Self::UdpClient(c) => (c.signing, c.secure),
            Self::UdpServer(c) => (c.signing, c.secure),
            Self::TcpServer(c) => (c.signing, c.secure),
            Self::TcpClient(c) => (c.signing, c.secure),
            Self::Serial(c) => (c.signing, c.secure),
        }
    }

    /// The MAVLink version of the vehicle's frames on this endpoint.
    pub fn mavlink_version(&self) -> WireVersion {
        match self {
            Self::UdpClient(c) => c.mavlink_version,
            Self::UdpServer(c) => c.mavlink_version,
            Self::TcpServer(c) => c.mavlink_version,
            Self::TcpClient(c) => c.mavlink_version,
            Self::Serial(c) => c.mavlink_version,
        }
    }

    /// The router's policy for this endpoint's clients; a serial endpoint requires signing
    /// unless told otherwise, the others sign nothing unless told otherwise.
    pub fn policy(&self) -> ClientPolicy {
        let (mode, secure) = self.signing_setting();
        let (default, shaped, link_bytes_s) = match self {
            Self::Serial(c) => {
                // A plain line carries its baud rate as a radio's default budget does.
                let bytes_s = c
                    .radio_settings()
                    .unwrap_or_else(|| crate::router::radio::RadioSettings::from_baud(c.baud))
                    .budget_bytes_s;
                (SigningMode::Require, c.radio, Some(bytes_s))
            }
            _ => (SigningMode::Off, false, None),
        };
        ClientPolicy {
            signing: mode.unwrap_or(default),
            secure,
            shaped,
            link_bytes_s,
            mavlink1: self.mavlink_version() == WireVersion::V1,
        }
    }
}

impl fmt::Display for MavEndpointConfig {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::UdpClient(c) => write!(f, "udp-client {}", c.address),
            Self::UdpServer(c) => write!(f, "udp-server {}", c.bind),
            Self::TcpServer(c) => write!(f, "tcp-server {}", c.bind),
            Self::TcpClient(c) => write!(f, "tcp-client {}", c.address),
            Self::Serial(c) => write!(f, "serial {} at {} baud", c.path.display(), c.baud),
        }
    }
}

/// The MAVLink version an endpoint sends the vehicle's frames in (`mavlink_version = 1` or
/// `2`). Both are accepted from every endpoint.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(try_from = "i64")]
pub enum WireVersion {
    /// MAVLink 1: for a device that reads nothing else. Messages with an id above 255
    /// (PROTOCOL_VERSION, CURRENT_MODE, AVAILABLE_MODES, ACTUATOR_OUTPUT_STATUS) and the
    /// extension fields of the others do not exist in MAVLink 1, and v1 frames cannot be
    /// signed.
    V1,
    /// MAVLink 2 (the default).
    #[default]
    V2,
}

/// How a wrong `mavlink_version` is told (and found again to point at its line).
const WIRE_VERSION_ERROR: &str = "expected MAVLink version 1 or 2";

impl TryFrom<i64> for WireVersion {
    type Error = String;
    fn try_from(v: i64) -> Result<Self, String> {
        match v {
            1 => Ok(Self::V1),
            2 => Ok(Self::V2),
            _ => Err(format!("{WIRE_VERSION_ERROR}, got {v}")),
        }
    }
}

/// A UDP client endpoint.
#[derive(Debug, Clone, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct UdpClientConfig {
    /// The peer, `IP:PORT`.
    pub address: SocketAddr,
    /// Signing on this endpoint: `off` (default here), `sign` or `require`.
    #[serde(default)]
    pub signing: Option<SigningMode>,
    /// SETUP_SIGNING (installing a signing key) is accepted here: a trusted link.
    #[serde(default)]
    pub secure: bool,
    /// The MAVLink version of the vehicle's frames here: 2 (the default) or 1 for a device
    /// that reads only MAVLink 1 (an old OSD or antenna tracker).
    #[serde(default)]
    pub mavlink_version: WireVersion,
}

/// A UDP server endpoint.
#[derive(Debug, Clone, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct UdpServerConfig {
    /// Local address to bind, `IP:PORT`.
    pub bind: SocketAddr,
    /// Signing on this endpoint: `off` (default here), `sign` or `require`.
    #[serde(default)]
    pub signing: Option<SigningMode>,
    /// SETUP_SIGNING (installing a signing key) is accepted here: a trusted link.
    #[serde(default)]
    pub secure: bool,
    /// The MAVLink version of the vehicle's frames here: 2 (the default) or 1 for a device
    /// that reads only MAVLink 1 (an old OSD or antenna tracker).
    #[serde(default)]
    pub mavlink_version: WireVersion,
}

/// A TCP server endpoint.
#[derive(Debug, Clone, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TcpServerConfig {
    /// Local address to listen on, `IP:PORT`.
    pub bind: SocketAddr,
    /// Signing on this endpoint: `off` (default here), `sign` or `require`.
    #[serde(default)]
    pub signing: Option<SigningMode>,
    /// SETUP_SIGNING (installing a signing key) is accepted here: a trusted link.
    #[serde(default)]
    pub secure: bool,
    /// The MAVLink version of the vehicle's frames here: 2 (the default) or 1 for a device
    /// that reads only MAVLink 1 (an old OSD or antenna tracker).
    #[serde(default)]
    pub mavlink_version: WireVersion,
}

/// A TCP client endpoint.
#[derive(Debug, Clone, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TcpClientConfig {
    /// The server, `IP:PORT`.
    pub address: SocketAddr,
    /// Signing on this endpoint: `off` (default here), `sign` or `require`.
    #[serde(default)]
    pub signing: Option<SigningMode>,
    /// SETUP_SIGNING (installing a signing key) is accepted here: a trusted link.
    #[serde(default)]
    pub secure: bool,
    /// The MAVLink version of the vehicle's frames here: 2 (the default) or 1 for a device
    /// that reads only MAVLink 1 (an old OSD or antenna tracker).
    #[serde(default)]
    pub mavlink_version: WireVersion,
}

/// A serial endpoint.
#[derive(Debug, Clone, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SerialEndpointConfig {
    /// The device, e.g. `/dev/ttyUSB1`.
    pub path: PathBuf,
    /// Baud rate.
    #[serde(default = "default_radio_baud")]
    pub baud: u32,
    /// Treat the port as a radio modem: a byte budget, priorities, telemetry thinning and
    /// RADIO_STATUS back-pressure ([`crate::router::radio`]). Off: frames are written as
    /// fast as the router produces them.
    #[serde(default = "yes")]
    pub radio: bool,
    /// The radio's byte budget, bytes/s; 0 = `baud / 10` (10 bits per byte on the wire).
    #[serde(default)]
    pub radio_budget_bytes_s: u32,
    /// Honour RADIO_STATUS `txbuf` from the radio (SiK) as back-pressure.
    #[serde(default = "yes")]
    pub radio_status: bool,
    /// Bound of the radio's urgent and bulk queues, bytes each (a full parameter list is
    /// about 4 kB).
    #[serde(default = "default_radio_queue_bytes")]
    pub radio_queue_bytes: usize,
    /// Signing on this endpoint: `off`, `sign` or `require` (the default here: a radio
    /// requires signed commands as soon as the gateway has a key).
    #[serde(default)]
    pub signing: Option<SigningMode>,
    /// SETUP_SIGNING (installing a signing key) is accepted here: a trusted link.
    #[serde(default)]
    pub secure: bool,
    /// The MAVLink version of the vehicle's frames here: 2 (the default) or 1 for a device
    /// that reads only MAVLink 1 (an old OSD or antenna tracker).
    #[serde(default)]
    pub mavlink_version: WireVersion,
}

impl SerialEndpointConfig {
    /// The radio shaper's settings, `None` if [`SerialEndpointConfig::radio`] is off.
    pub fn radio_settings(&self) -> Option<crate::router::radio::RadioSettings> {
        self.radio.then(|| {
            let mut s = crate::router::radio::RadioSettings::from_baud(self.baud);
            if self.radio_budget_bytes_s > 0 {
                s.budget_bytes_s = self.radio_budget_bytes_s;
            }
            s.honour_radio_status = self.radio_status;
            s.queue_bytes = self.radio_queue_bytes;
            s
        })
    }
}

fn default_radio_baud() -> u32 {
    57_600
}

fn yes() -> bool {
    true
}

fn default_radio_queue_bytes() -> usize {
    16_384
}

/// Logging.
#[derive(Debug, Clone, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LoggingConfig {
    /// Default filter when `RUST_LOG` is not set (`tracing_subscriber::EnvFilter` syntax).
    pub level: String,
    /// Per-endpoint counters are logged at info this often, s (0 = only at shutdown).
    pub stats_interval_s: u64,
}

impl Default for LoggingConfig {
    fn default() -> Self {
        Self {
            level: "info".into(),
            stats_interval_s: 0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<Config, ConfigError> {
        Config::parse(text, Path::new("test.toml"))
    }

    fn shipped(name: &str) -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../configs")
            .join(name)
    }

    #[test]
    fn selector_and_mode_numbering_keys_are_checked() {
        let c = Config::parse(
            "[vehicle]\nmode_numbering = \"px4\"\n[selector]\nrc_switch_channel = 4\n",
            Path::new("t.toml"),
        )
        .unwrap();
        assert_eq!(
            c.vehicle.mode_numbering,
            crate::vehicle::modes::ModeNumbering::Px4
        );
        assert_eq!(c.selector.rc_switch_channel, 4);
        let e = Config::parse("[selector]\nrc_switch_chanel = 4\n", Path::new("t.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("selector.rc_switch_chanel"), "{e}");
        let e = Config::parse(
            "[selector]\ncontroller_timeout_ms = 1\n",
            Path::new("t.toml"),
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("selector.controller_timeout_ms"), "{e}");
        let e = Config::parse("[vehicle]\nmode_numbering = \"apm\"\n", Path::new("t.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("vehicle.mode_numbering"), "{e}");
    }

    #[test]
    fn values_out_of_range_name_their_key() {
        for (text, key) in [
            (
                "[mavlink]\nqueue_len = 4611686018427387904\n",
                "mavlink.queue_len",
            ),
            ("[mavlink]\nqueue_len = 0\n", "mavlink.queue_len"),
            (
                "[mavlink]\nroute_timeout_s = 1e20\n",
                "mavlink.route_timeout_s",
            ),
            (
                "[mavlink]\npeer_timeout_s = -1.0\n",
                "mavlink.peer_timeout_s",
            ),
            (
                "[mavlink]\nheartbeat_timeout_s = nan\n",
                "mavlink.heartbeat_timeout_s",
            ),
            (
                "[attitude]\ndeclination_deg = inf\n",
                "attitude.declination_deg",
            ),
            (
                "[attitude]\ndeclination_deg = 400.0\n",
                "attitude.declination_deg",
            ),
            (
                "[vehicle]\nmission_item_timeout_ms = 0\n",
                "vehicle.mission_item_timeout_ms",
            ),
            (
                "[[mavlink.endpoints]]\nkind = \"serial\"\npath = \"/dev/ttyUSB1\"\nbaud = 0\n",
                "mavlink.endpoints[0].baud",
            ),
            (
                "[[mavlink.endpoints]]\nkind = \"serial\"\npath = \"\"\n",
                "mavlink.endpoints[0].path",
            ),
        ] {
            let err = parse(text).unwrap_err();
            let ConfigError::Invalid { key: k, .. } = &err else {
                panic!("{text}: {err}")
            };
            assert_eq!(k, key, "{text}: {err}");
        }
        // The bounds themselves are fine.
        parse("[mavlink]\nqueue_len = 1048576\nroute_timeout_s = 86400.0\n").unwrap();
        parse("[attitude]\ndeclination_deg = -180.0\n").unwrap();
    }

    #[test]
    fn signing_that_would_do_nothing_is_warned_about() {
        let udp = "[[mavlink.endpoints]]\nkind = \"udp-server\"\nbind = \"127.0.0.1:1\"\nsigning = \"require\"\n";
        let c = parse(udp).unwrap();
        let w = c.mavlink.signing_warnings(false);
        assert_eq!(w.len(), 1, "{w:?}");
        assert!(
            w[0].starts_with(
                "mavlink.endpoints[0] (udp-server 127.0.0.1:1): signing = \"require\""
            ) && w[0].contains("no secure endpoint"),
            "{w:?}"
        );
        assert!(c.mavlink.signing_warnings(true).is_empty());
        // With a secure endpoint a key may come later: said so.
        let secure = format!(
            "{udp}[[mavlink.endpoints]]\nkind = \"tcp-server\"\nbind = \"127.0.0.1:2\"\nsecure = true\n"
        );
        let w = parse(&secure).unwrap().mavlink.signing_warnings(false);
        assert!(
            w.len() == 1 && w[0].contains("until a key is installed"),
            "{w:?}"
        );
        // A serial endpoint's default (require) is no promise of the user's: no warning.
        let serial = "[[mavlink.endpoints]]\nkind = \"serial\"\npath = \"/dev/ttyUSB1\"\n";
        assert!(
            parse(serial)
                .unwrap()
                .mavlink
                .signing_warnings(false)
                .is_empty()
        );
        let ts = "[mavlink.signing]\ntimestamp_file = \"/tmp/ts\"\n";
        let w = parse(ts).unwrap().mavlink.signing_warnings(false);
        assert!(w.len() == 1 && w[0].contains("ignored"), "{w:?}");
    }

    #[test]
    fn sim_toml_is_the_built_in_default() {
        let loaded = Config::load(&shipped("sim.toml")).unwrap();
        assert_eq!(format!("{loaded:?}"), format!("{:?}", Config::default()));
    }

    #[test]
    fn every_shipped_config_loads() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs");
        let mut n = 0;
        for entry in std::fs::read_dir(dir).unwrap() {
            let path = entry.unwrap().path();
            if path.extension().is_some_and(|e| e == "toml") {
                Config::load(&path).unwrap_or_else(|e| panic!("{e}"));
                n += 1;
            }
        }
        assert!(n >= 3, "only {n} configs");
    }

    #[test]
    fn accel_calibration_is_read_and_checked() {
        let text = "[attitude]\nfilter = \"robust\"\n[attitude.accel_calibration]\noffset_m_s2 = [0.28, 0.2, -0.13]\nmatrix = [[1.02, 0.0, 0.0], [0.0, 0.99, 0.0], [0.0, 0.0, 1.01]]\n";
        let c = parse(text).unwrap();
        let cal = c.attitude.accel_calibration.expect("calibration");
        assert_eq!(cal.offset_m_s2, [0.28, 0.2, -0.13]);
        // What `estimator calibrate --output` writes is accepted as the table's body.
        let stored = estimator::calibration::AccelCalibration::IDENTITY.to_toml_string();
        let c = parse(&format!("[attitude.accel_calibration]\n{stored}")).unwrap();
        assert!(c.attitude.accel_calibration.is_some());
        let singular = text.replace("1.01]]", "0.0]]");
        let err = parse(&singular).unwrap_err();
        assert!(
            err.to_string().contains("attitude.accel_calibration")
                && err.to_string().contains("determinant"),
            "{err}"
        );
    }

    #[test]
    fn empty_file_is_the_default() {
        let c = parse("").unwrap();
        assert_eq!(format!("{c:?}"), format!("{:?}", Config::default()));
    }

    #[test]
    fn unknown_key_names_path_line_and_expectation() {
        let text = "[mavlink]\nqueue_len = 8\n\n[[mavlink.endpoints]]\nkind = \"udp-server\"\nbindd = \"0.0.0.0:1\"\n";
        let err = parse(text).unwrap_err();
        let ConfigError::Invalid {
            key, line, message, ..
        } = &err
        else {
            panic!("{err}")
        };
        assert!(key.starts_with("mavlink.endpoints"), "{key}");
        assert_eq!(*line, 6, "{err}");
        assert!(
            message.contains("bindd") && message.contains("bind"),
            "{err}"
        );
        assert!(err.to_string().starts_with("test.toml:6:"), "{err}");
    }

    #[test]
    fn wrong_value_type_is_reported() {
        let err = parse("[mavlink]\nqueue_len = \"many\"\n").unwrap_err();
        let text = err.to_string();
        assert!(text.contains("mavlink.queue_len"), "{text}");
        assert!(text.contains(":2:"), "{text}");
    }

    #[test]
    fn unknown_endpoint_kind_is_reported() {
        let err = parse("[[mavlink.endpoints]]\nkind = \"carrier-pigeon\"\n").unwrap_err();
        let text = err.to_string();
        assert!(
            text.contains("carrier-pigeon") && text.contains("udp-client"),
            "{text}"
        );
    }

    #[test]
    fn bad_address_is_reported() {
        let err = parse("[[mavlink.endpoints]]\nkind = \"tcp-server\"\nbind = \"localhost\"\n")
            .unwrap_err();
        assert!(err.to_string().contains("mavlink.endpoints"), "{err}");
    }

    #[test]
    fn unknown_filter_is_reported() {
        let err = parse("[attitude]\nfilter = \"kalman9000\"\n").unwrap_err();
        let text = err.to_string();
        assert!(
            text.contains("attitude.filter") && text.contains("kalman9000"),
            "{text}"
        );
    }

    #[test]
    fn zero_queue_rejected() {
        let err = parse("[mavlink]\nqueue_len = 0\n").unwrap_err();
        assert!(err.to_string().contains("queue_len"), "{err}");
    }

    #[test]
    fn endpoints_print_back() {
        let c = parse(
            "[[mavlink.endpoints]]\nkind = \"serial\"\npath = \"/dev/ttyUSB1\"\n\n[[mavlink.endpoints]]\nkind = \"udp-server\"\nbind = \"0.0.0.0:14555\"\n",
        )
        .unwrap();
        let shown: Vec<String> = c.mavlink.endpoints.iter().map(|e| e.to_string()).collect();
        assert_eq!(
            shown,
            [
                "serial /dev/ttyUSB1 at 57600 baud",
                "udp-server 0.0.0.0:14555"
            ]
        );
    }

    #[test]
    fn tlog_keys_parse_and_are_checked() {
        let c =
            parse("[tlog]\ndirectory = \"/var/log/gw\"\nmax_file_bytes = 100000\nfiles_kept = 3\n")
                .unwrap();
        assert_eq!(c.tlog.directory, PathBuf::from("/var/log/gw"));
        assert_eq!((c.tlog.max_file_bytes, c.tlog.files_kept), (100_000, 3));
        assert!(c.tlog.enabled);
        let err = parse("[tlog]\nmax_file_bytes = 10\n").unwrap_err();
        assert!(err.to_string().contains("tlog.max_file_bytes"), "{err}");
        let err = parse("[tlog]\nfiles = 3\n").unwrap_err();
        assert!(err.to_string().contains("files_kept"), "{err}");
    }

    #[test]
    fn serial_endpoints_are_radios_with_a_budget_from_their_baud() {
        let c = parse(
            "[[mavlink.endpoints]]\nkind = \"serial\"\npath = \"/dev/ttyUSB1\"\n\n\
             [[mavlink.endpoints]]\nkind = \"serial\"\npath = \"/dev/ttyUSB2\"\nbaud = 115200\n\
             radio_budget_bytes_s = 1200\nradio_status = false\n\n\
             [[mavlink.endpoints]]\nkind = \"serial\"\npath = \"/dev/ttyUSB3\"\nradio = false\n",
        )
        .unwrap();
        let radio = |i: usize| match &c.mavlink.endpoints[i] {
            MavEndpointConfig::Serial(s) => s.radio_settings(),
            _ => unreachable!(),
        };
        let a = radio(0).unwrap();
        assert_eq!((a.budget_bytes_s, a.honour_radio_status), (5760, true));
        let b = radio(1).unwrap();
        assert_eq!((b.budget_bytes_s, b.honour_radio_status), (1200, false));
        assert!(radio(2).is_none());
        let err = parse(
            "[[mavlink.endpoints]]\nkind = \"serial\"\npath = \"/dev/x\"\nradio_queue_bytes = 10\n",
        )
        .unwrap_err();
        assert!(err.to_string().contains("radio_queue_bytes"), "{err}");
    }

    #[test]
    fn mavlink_version_per_endpoint_is_checked() {
        let c = parse(
            "[[mavlink.endpoints]]\nkind = \"serial\"\npath = \"/dev/ttyUSB1\"\nmavlink_version = 1\n\n\
             [[mavlink.endpoints]]\nkind = \"udp-server\"\nbind = \"0.0.0.0:14555\"\n\
             mavlink_version = 2\n\n\
             [[mavlink.endpoints]]\nkind = \"tcp-server\"\nbind = \"0.0.0.0:5760\"\n",
        )
        .unwrap();
        let p: Vec<ClientPolicy> = c.mavlink.endpoints.iter().map(|e| e.policy()).collect();
        assert_eq!(
            p.iter().map(|p| p.mavlink1).collect::<Vec<_>>(),
            [true, false, false]
        );
        // A MAVLink 1 radio still requires signed commands by default.
        assert_eq!(p[0].signing, SigningMode::Require);
        let err = parse(
            "[[mavlink.endpoints]]\nkind = \"udp-client\"\naddress = \"127.0.0.1:14550\"\n\
             mavlink_version = 3\n",
        )
        .unwrap_err()
        .to_string();
        assert!(
            err.starts_with("test.toml:4:1: key `mavlink.endpoints[0].mavlink_version`")
                && err.contains("expected MAVLink version 1 or 2, got 3"),
            "{err}"
        );
        let err = parse(
            "[[mavlink.endpoints]]\nkind = \"tcp-client\"\naddress = \"127.0.0.1:5760\"\n\
             mavlink_version = 1\nsigning = \"sign\"\n",
        )
        .unwrap_err()
        .to_string();
        assert!(
            err.contains("mavlink.endpoints[0].signing") && err.contains("cannot be signed"),
            "{err}"
        );
        parse(
            "[[mavlink.endpoints]]\nkind = \"tcp-client\"\naddress = \"127.0.0.1:5760\"\n\
             mavlink_version = 1\nsigning = \"require\"\n",
        )
        .unwrap();
    }

    #[test]
    fn signing_policy_per_endpoint_and_key_files() {
        let c = parse(
            "[mavlink.signing]\nkey_file = \"/etc/gw/signing.key\"\n\n\
             [[mavlink.endpoints]]\nkind = \"serial\"\npath = \"/dev/ttyUSB1\"\n\n\
             [[mavlink.endpoints]]\nkind = \"udp-server\"\nbind = \"0.0.0.0:1\"\n\n\
             [[mavlink.endpoints]]\nkind = \"tcp-server\"\nbind = \"127.0.0.1:2\"\nsigning = \"sign\"\nsecure = true\n",
        )
        .unwrap();
        let p: Vec<ClientPolicy> = c.mavlink.endpoints.iter().map(|e| e.policy()).collect();
        assert_eq!(p[0].signing, SigningMode::Require);
        assert_eq!(p[1].signing, SigningMode::Off);
        assert_eq!(
            p[2],
            ClientPolicy {
                signing: SigningMode::Sign,
                secure: true,
                shaped: false,
                link_bytes_s: None,
                mavlink1: false,
            }
        );
        assert!(p[0].shaped, "a radio finalises its own frames");
        assert_eq!(p[0].link_bytes_s, Some(5760), "57600 baud: 5760 B/s");
        assert!(!p[0].secure && !p[1].secure);
        let files = c.mavlink.signing.files().unwrap();
        assert_eq!(
            files.timestamp.as_deref(),
            Some(Path::new("/etc/gw/signing.key.timestamp"))
        );
        assert!(Config::default().mavlink.signing.files().is_none());
        let err =
            parse("[[mavlink.endpoints]]\nkind = \"serial\"\npath = \"/x\"\nsigning = \"maybe\"\n")
                .unwrap_err();
        assert!(err.to_string().contains("require"), "{err}");
    }

    #[test]
    fn line_column_counts_from_one() {
        assert_eq!(line_column("ab\ncd", 4), (2, 2));
        assert_eq!(line_column("ab", 0), (1, 1));
    }
}
