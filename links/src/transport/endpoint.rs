//! Typed endpoint configuration: parsed from strings, printed back by `Display`, loadable
//! from TOML as either that string or a table with a `kind` key.

use std::fmt;
use std::net::{AddrParseError, SocketAddr};
use std::path::PathBuf;
use std::str::FromStr;
use std::time::Duration;

use serde::{Deserialize, Serialize};

/// Default serial baud rate (the u-blox LEA-6T and the head's UART run at 115200).
pub const DEFAULT_BAUD: u32 = 115_200;

/// Where the bytes go. See the [module documentation](super) for the string forms.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum EndpointConfig {
    /// A serial device: `serial:PATH[:BAUD]`.
    Serial(SerialConfig),
    /// A UDP peer to send to and receive from: `udp:IP:PORT`.
    Udp(UdpConfig),
    /// A bound UDP socket replying to the last peer heard: `udp-listen:IP:PORT`.
    UdpListen(UdpListenConfig),
    /// A TCP server to connect to (reconnecting): `tcp:IP:PORT`.
    Tcp(TcpConfig),
    /// A TCP listener accepting the head: `tcp-listen:IP:PORT`.
    TcpListen(TcpListenConfig),
    /// An SPI master device (Linux): `spi:PATH[?hz=N&mode=M&size=S&rate=R&idle=B]`.
    Spi(SpiConfig),
}

/// A serial device.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SerialConfig {
    /// Device path, e.g. `/dev/ttyUSB0` or a `/dev/serial/by-id/...` link.
    pub path: PathBuf,
    /// Baud rate, any value the driver accepts (default 115200).
    #[serde(default = "default_baud")]
    pub baud: u32,
}

fn default_baud() -> u32 {
    DEFAULT_BAUD
}

/// A UDP client endpoint.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct UdpConfig {
    /// The peer to send to; only its datagrams are received.
    pub peer: SocketAddr,
}

/// A UDP listening endpoint.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct UdpListenConfig {
    /// The local address to bind (port 0 picks a free port, reported in `Listening`).
    pub bind: SocketAddr,
}

/// A TCP client endpoint.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TcpConfig {
    /// The server to connect to.
    pub peer: SocketAddr,
}

/// A TCP server endpoint.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TcpListenConfig {
    /// The local address to bind (port 0 picks a free port, reported in `Listening`).
    pub bind: SocketAddr,
}

/// SPI clock polarity and phase (the usual modes 0 to 3).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(try_from = "u8", into = "u8")]
pub enum SpiMode {
    /// CPOL 0, CPHA 0.
    #[default]
    Mode0,
    /// CPOL 0, CPHA 1.
    Mode1,
    /// CPOL 1, CPHA 0.
    Mode2,
    /// CPOL 1, CPHA 1.
    Mode3,
}

impl From<SpiMode> for u8 {
    fn from(mode: SpiMode) -> u8 {
        match mode {
            SpiMode::Mode0 => 0,
            SpiMode::Mode1 => 1,
            SpiMode::Mode2 => 2,
            SpiMode::Mode3 => 3,
        }
    }
}

impl TryFrom<u8> for SpiMode {
    type Error = EndpointError;
    fn try_from(v: u8) -> Result<Self, EndpointError> {
        Ok(match v {
            0 => SpiMode::Mode0,
            1 => SpiMode::Mode1,
            2 => SpiMode::Mode2,
            3 => SpiMode::Mode3,
            _ => {
                return Err(EndpointError::OutOfRange {
                    key: "mode",
                    value: u64::from(v),
                    min: 0,
                    max: 3,
                });
            }
        })
    }
}

/// An SPI master device doing fixed-size full-duplex transfers at a fixed rate.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SpiConfig {
    /// Device path, e.g. `/dev/spidev0.0`.
    pub path: PathBuf,
    /// Clock speed, Hz (default 100 000; see [`SpiConfig::DEFAULT_CLOCK_HZ`]).
    #[serde(default = "SpiConfig::default_clock_hz")]
    pub clock_hz: u32,
    /// Clock polarity and phase (default mode 0).
    #[serde(default)]
    pub mode: SpiMode,
    /// Bytes per transfer, each way (default the uplink frame size; 1 to 4096).
    #[serde(default = "SpiConfig::default_transfer_bytes")]
    pub transfer_bytes: usize,
    /// Transfers per second (default 50, the head's cycle; 1 to 1000).
    #[serde(default = "SpiConfig::default_rate_hz")]
    pub rate_hz: u32,
    /// Byte that pads a transfer when there is not enough outgoing data (default 0x00).
    #[serde(default)]
    pub idle_byte: u8,
}

impl SpiConfig {
    /// Default clock: 100 kHz. The prototype's 50 kHz moves only 125 bytes per 20 ms cycle,
    /// less than one uplink frame (`links/FRAMES.md`, "Byte budget").
    pub const DEFAULT_CLOCK_HZ: u32 = 100_000;
    /// Default transfer size: one uplink frame ([`crate::frame::UPLINK_FRAME_LEN`], 135
    /// bytes), as `links/FRAMES.md` specifies.
    pub const DEFAULT_TRANSFER_BYTES: usize = crate::frame::UPLINK_FRAME_LEN;
    /// Default pacing: 50 transfers per second.
    pub const DEFAULT_RATE_HZ: u32 = 50;
    /// Fastest clock accepted, Hz.
    pub const MAX_CLOCK_HZ: u32 = 100_000_000;
    /// Largest transfer accepted (the spidev driver's default buffer size).
    pub const MAX_TRANSFER_BYTES: usize = 4096;

    fn default_clock_hz() -> u32 {
        Self::DEFAULT_CLOCK_HZ
    }
    fn default_transfer_bytes() -> usize {
        Self::DEFAULT_TRANSFER_BYTES
    }
    fn default_rate_hz() -> u32 {
        Self::DEFAULT_RATE_HZ
    }

    /// A config for `path` with every other field at its default.
    pub fn new(path: impl Into<PathBuf>) -> Self {
        Self {
            path: path.into(),
            clock_hz: Self::DEFAULT_CLOCK_HZ,
            mode: SpiMode::Mode0,
            transfer_bytes: Self::DEFAULT_TRANSFER_BYTES,
            rate_hz: Self::DEFAULT_RATE_HZ,
            idle_byte: 0,
        }
    }

    /// Time between transfers.
    pub fn period(&self) -> Duration {
        Duration::from_secs(1) / self.rate_hz.max(1)
    }

    /// Time one transfer occupies the bus (8 clocks per byte, no inter-byte gaps).
    pub fn transfer_time(&self) -> Duration {
        let bits = self.transfer_bytes as u64 * 8;
        Duration::from_nanos(bits.saturating_mul(1_000_000_000) / u64::from(self.clock_hz.max(1)))
    }

    /// Whether a transfer fits in one period at the configured clock.
    pub fn fits_period(&self) -> bool {
        self.transfer_time() <= self.period()
    }

    fn validate(&self) -> Result<(), EndpointError> {
        if self.path.as_os_str().is_empty() {
            return Err(EndpointError::EmptyPath);
        }
        range(
            "hz",
            u64::from(self.clock_hz),
            1,
            u64::from(Self::MAX_CLOCK_HZ),
        )?;
        range(
            "size",
            self.transfer_bytes as u64,
            1,
            Self::MAX_TRANSFER_BYTES as u64,
        )?;
        range("rate", self.rate_hz as u64, 1, 1000)?;
        Ok(())
    }
}

/// Why an endpoint string or table was rejected.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum EndpointError {
    /// No `kind:` prefix.
    #[error(
        "endpoint {input:?} has no kind prefix; expected serial:, udp:, udp-listen:, tcp:, tcp-listen: or spi:"
    )]
    MissingKind {
        /// The whole input.
        input: String,
    },
    /// A prefix that is not one of the known kinds.
    #[error(
        "unknown endpoint kind {kind:?} in {input:?}; expected serial, udp, udp-listen, tcp, tcp-listen or spi"
    )]
    UnknownKind {
        /// The prefix found.
        kind: String,
        /// The whole input.
        input: String,
    },
    /// The address part is not `IP:PORT` (IPv6 as `[addr]:port`; host names are not resolved).
    #[error("bad socket address {input:?} (expected IP:PORT, e.g. 127.0.0.1:14600): {source}")]
    BadAddress {
        /// The address text.
        input: String,
        /// The parser's complaint.
        source: AddrParseError,
    },
    /// A device path is empty.
    #[error("empty device path")]
    EmptyPath,
    /// A numeric option is not a number.
    #[error("option {key} = {value:?} is not a number")]
    BadNumber {
        /// The option name.
        key: &'static str,
        /// The text found.
        value: String,
    },
    /// A numeric option is out of range.
    #[error("option {key} = {value} is out of range {min}..={max}")]
    OutOfRange {
        /// The option name.
        key: &'static str,
        /// The value found.
        value: u64,
        /// Smallest accepted value.
        min: u64,
        /// Largest accepted value.
        max: u64,
    },
    /// An option the endpoint kind does not have.
    #[error("unknown option {key:?}; SPI takes hz, mode, size, rate and idle")]
    UnknownOption {
        /// The option name found.
        key: String,
    },
    /// An option without `=value`.
    #[error("option {key:?} has no value (expected key=value)")]
    MissingValue {
        /// The option text.
        key: String,
    },
}

fn range(key: &'static str, value: u64, min: u64, max: u64) -> Result<(), EndpointError> {
    if (min..=max).contains(&value) {
        Ok(())
    } else {
        Err(EndpointError::OutOfRange {
            key,
            value,
            min,
            max,
        })
    }
}

fn parse_number(key: &'static str, value: &str) -> Result<u64, EndpointError> {
    let bad = || EndpointError::BadNumber {
        key,
        value: value.to_owned(),
    };
    match value
        .strip_prefix("0x")
        .or_else(|| value.strip_prefix("0X"))
    {
        Some(hex) => u64::from_str_radix(hex, 16).map_err(|_| bad()),
        None => value.parse().map_err(|_| bad()),
    }
}

fn parse_addr(text: &str) -> Result<SocketAddr, EndpointError> {
    text.parse().map_err(|source| EndpointError::BadAddress {
        input: text.to_owned(),
        source,
    })
}

fn parse_serial(rest: &str) -> Result<SerialConfig, EndpointError> {
    // Paths may contain ':' (/dev/serial/by-path/pci-0000:00:14.0-...), so only a trailing
    // all-digit segment is a baud rate.
    let (path, baud) = match rest.rsplit_once(':') {
        Some((path, baud)) if !baud.is_empty() && baud.bytes().all(|b| b.is_ascii_digit()) => {
            let baud = parse_number("baud", baud)?;
            range("baud", baud, 1, u64::from(u32::MAX))?;
            (path, baud as u32)
        }
        _ => (rest, DEFAULT_BAUD),
    };
    if path.is_empty() {
        return Err(EndpointError::EmptyPath);
    }
    Ok(SerialConfig {
        path: PathBuf::from(path),
        baud,
    })
}

fn parse_spi(rest: &str) -> Result<SpiConfig, EndpointError> {
    let (path, query) = rest.split_once('?').unwrap_or((rest, ""));
    let mut cfg = SpiConfig::new(path);
    for pair in query.split('&').filter(|p| !p.is_empty()) {
        let (key, value) = pair
            .split_once('=')
            .ok_or_else(|| EndpointError::MissingValue {
                key: pair.to_owned(),
            })?;
        match key {
            "hz" => {
                let v = parse_number("hz", value)?;
                range("hz", v, 1, u64::from(SpiConfig::MAX_CLOCK_HZ))?;
                cfg.clock_hz = v as u32;
            }
            "mode" => {
                let v = parse_number("mode", value)?;
                range("mode", v, 0, 3)?;
                cfg.mode = SpiMode::try_from(v as u8)?;
            }
            "size" => {
                let v = parse_number("size", value)?;
                range("size", v, 1, SpiConfig::MAX_TRANSFER_BYTES as u64)?;
                cfg.transfer_bytes = v as usize;
            }
            "rate" => {
                let v = parse_number("rate", value)?;
                range("rate", v, 1, 1000)?;
                cfg.rate_hz = v as u32;
            }
            "idle" => {
                let v = parse_number("idle", value)?;
                range("idle", v, 0, 255)?;
                cfg.idle_byte = v as u8;
            }
            other => {
                return Err(EndpointError::UnknownOption {
                    key: other.to_owned(),
                });
            }
        }
    }
    cfg.validate()?;
    Ok(cfg)
}

impl FromStr for EndpointConfig {
    type Err = EndpointError;

    fn from_str(input: &str) -> Result<Self, EndpointError> {
        let input = input.trim();
        let (kind, rest) = input
            .split_once(':')
            .ok_or_else(|| EndpointError::MissingKind {
                input: input.to_owned(),
            })?;
        Ok(match kind {
            "serial" => EndpointConfig::Serial(parse_serial(rest)?),
            "udp" => EndpointConfig::Udp(UdpConfig {
                peer: parse_addr(rest)?,
            }),
            "udp-listen" => EndpointConfig::UdpListen(UdpListenConfig {
                bind: parse_addr(rest)?,
            }),
            "tcp" => EndpointConfig::Tcp(TcpConfig {
                peer: parse_addr(rest)?,
            }),
            "tcp-listen" => EndpointConfig::TcpListen(TcpListenConfig {
                bind: parse_addr(rest)?,
            }),
            "spi" => EndpointConfig::Spi(parse_spi(rest)?),
            other => {
                return Err(EndpointError::UnknownKind {
                    kind: other.to_owned(),
                    input: input.to_owned(),
                });
            }
        })
    }
}

impl fmt::Display for EndpointConfig {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            EndpointConfig::Serial(c) => write!(f, "serial:{}:{}", c.path.display(), c.baud),
            EndpointConfig::Udp(c) => write!(f, "udp:{}", c.peer),
            EndpointConfig::UdpListen(c) => write!(f, "udp-listen:{}", c.bind),
            EndpointConfig::Tcp(c) => write!(f, "tcp:{}", c.peer),
            EndpointConfig::TcpListen(c) => write!(f, "tcp-listen:{}", c.bind),
            EndpointConfig::Spi(c) => write!(
                f,
                "spi:{}?hz={}&mode={}&size={}&rate={}&idle=0x{:02x}",
                c.path.display(),
                c.clock_hz,
                u8::from(c.mode),
                c.transfer_bytes,
                c.rate_hz,
                c.idle_byte
            ),
        }
    }
}

impl EndpointConfig {
    /// Checks the ranges a table form could have got wrong (strings are checked on parsing).
    ///
    /// # Errors
    ///
    /// [`EndpointError::EmptyPath`] or [`EndpointError::OutOfRange`] naming the field.
    pub fn validate(&self) -> Result<(), EndpointError> {
        match self {
            EndpointConfig::Serial(c) => {
                if c.path.as_os_str().is_empty() {
                    return Err(EndpointError::EmptyPath);
                }
                range("baud", u64::from(c.baud), 1, u64::from(u32::MAX))
            }
            EndpointConfig::Spi(c) => c.validate(),
            _ => Ok(()),
        }
    }
}

/// The table form in a config file: `{ kind = "serial", path = "/dev/ttyUSB0", baud = 115200 }`.
#[derive(Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
enum EndpointTable {
    Serial(SerialConfig),
    Udp(UdpConfig),
    UdpListen(UdpListenConfig),
    Tcp(TcpConfig),
    TcpListen(TcpListenConfig),
    Spi(SpiConfig),
}

impl Serialize for EndpointConfig {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

impl<'de> Deserialize<'de> for EndpointConfig {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct Visitor;
        impl<'de> serde::de::Visitor<'de> for Visitor {
            type Value = EndpointConfig;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str(
                    "an endpoint string such as \"serial:/dev/ttyUSB0:115200\" or a table with a kind key",
                )
            }
            fn visit_str<E: serde::de::Error>(self, v: &str) -> Result<EndpointConfig, E> {
                v.parse().map_err(E::custom)
            }
            fn visit_map<A: serde::de::MapAccess<'de>>(
                self,
                map: A,
            ) -> Result<EndpointConfig, A::Error> {
                let table =
                    EndpointTable::deserialize(serde::de::value::MapAccessDeserializer::new(map))?;
                let cfg = match table {
                    EndpointTable::Serial(c) => EndpointConfig::Serial(c),
                    EndpointTable::Udp(c) => EndpointConfig::Udp(c),
                    EndpointTable::UdpListen(c) => EndpointConfig::UdpListen(c),
                    EndpointTable::Tcp(c) => EndpointConfig::Tcp(c),
                    EndpointTable::TcpListen(c) => EndpointConfig::TcpListen(c),
                    EndpointTable::Spi(c) => EndpointConfig::Spi(c),
                };
                cfg.validate().map_err(serde::de::Error::custom)?;
                Ok(cfg)
            }
        }
        d.deserialize_any(Visitor)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn parse(s: &str) -> EndpointConfig {
        s.parse().unwrap_or_else(|e| panic!("{s}: {e}"))
    }

    #[test]
    fn parses_the_documented_forms() {
        assert_eq!(
            parse("serial:/dev/ttyUSB0:115200"),
            EndpointConfig::Serial(SerialConfig {
                path: "/dev/ttyUSB0".into(),
                baud: 115_200
            })
        );
        assert_eq!(
            parse("serial:/dev/ttyAMA0"),
            EndpointConfig::Serial(SerialConfig {
                path: "/dev/ttyAMA0".into(),
                baud: DEFAULT_BAUD
            })
        );
        assert_eq!(
            parse("udp-listen:0.0.0.0:14600"),
            EndpointConfig::UdpListen(UdpListenConfig {
                bind: "0.0.0.0:14600".parse().unwrap()
            })
        );
        assert_eq!(
            parse("udp:127.0.0.1:14600"),
            EndpointConfig::Udp(UdpConfig {
                peer: "127.0.0.1:14600".parse().unwrap()
            })
        );
        assert_eq!(
            parse("tcp:[::1]:5000"),
            EndpointConfig::Tcp(TcpConfig {
                peer: "[::1]:5000".parse().unwrap()
            })
        );
        assert_eq!(
            parse("tcp-listen:0.0.0.0:5760"),
            EndpointConfig::TcpListen(TcpListenConfig {
                bind: "0.0.0.0:5760".parse().unwrap()
            })
        );
        let spi = parse("spi:/dev/spidev0.0?hz=50000&mode=0&size=128");
        assert_eq!(
            spi,
            EndpointConfig::Spi(SpiConfig {
                clock_hz: 50_000,
                transfer_bytes: 128,
                ..SpiConfig::new("/dev/spidev0.0")
            })
        );
        assert_eq!(
            parse("spi:/dev/spidev1.1"),
            EndpointConfig::Spi(SpiConfig::new("/dev/spidev1.1"))
        );
        assert_eq!(
            parse("spi:/dev/spidev1.1?mode=3&idle=0xff&rate=100&hz=1000000"),
            EndpointConfig::Spi(SpiConfig {
                mode: SpiMode::Mode3,
                idle_byte: 0xff,
                rate_hz: 100,
                clock_hz: 1_000_000,
                ..SpiConfig::new("/dev/spidev1.1")
            })
        );
    }

    #[test]
    fn serial_path_with_colons_keeps_them() {
        let p = "/dev/serial/by-path/pci-0000:00:14.0-usb-0:2:1.0-port0";
        assert_eq!(
            parse(&format!("serial:{p}")),
            EndpointConfig::Serial(SerialConfig {
                path: p.into(),
                baud: DEFAULT_BAUD
            })
        );
        assert_eq!(
            parse(&format!("serial:{p}:57600")),
            EndpointConfig::Serial(SerialConfig {
                path: p.into(),
                baud: 57_600
            })
        );
    }

    #[test]
    fn rejects_bad_strings_with_the_right_error() {
        let err = |s: &str| s.parse::<EndpointConfig>().unwrap_err();
        assert!(matches!(
            err("/dev/ttyUSB0"),
            EndpointError::MissingKind { .. }
        ));
        assert!(
            matches!(err("usb:/dev/x"), EndpointError::UnknownKind { kind, .. } if kind == "usb")
        );
        assert!(matches!(
            err("udp:localhost:14550"),
            EndpointError::BadAddress { .. }
        ));
        assert!(matches!(
            err("tcp:127.0.0.1"),
            EndpointError::BadAddress { .. }
        ));
        assert!(matches!(err("serial::115200"), EndpointError::EmptyPath));
        assert!(matches!(
            err("serial:/dev/x:0"),
            EndpointError::OutOfRange { key: "baud", .. }
        ));
        assert!(matches!(
            err("serial:/dev/x:99999999999"),
            EndpointError::OutOfRange { key: "baud", .. }
        ));
        assert!(matches!(
            err("spi:/dev/s?mode=4"),
            EndpointError::OutOfRange { key: "mode", .. }
        ));
        assert!(matches!(
            err("spi:/dev/s?size=0"),
            EndpointError::OutOfRange { key: "size", .. }
        ));
        assert!(matches!(
            err("spi:/dev/s?hz=fast"),
            EndpointError::BadNumber { key: "hz", .. }
        ));
        assert!(matches!(
            err("spi:/dev/s?speed=1"),
            EndpointError::UnknownOption { .. }
        ));
        assert!(matches!(
            err("spi:/dev/s?hz"),
            EndpointError::MissingValue { .. }
        ));
        assert!(matches!(err("spi:?hz=1"), EndpointError::EmptyPath));
        assert!(matches!(
            err("spi:/dev/s?idle=256"),
            EndpointError::OutOfRange { key: "idle", .. }
        ));
    }

    #[test]
    fn spi_timing_helpers() {
        let c = SpiConfig::new("/dev/spidev0.0");
        assert_eq!(c.period(), Duration::from_millis(20));
        // 135 bytes * 8 bits / 100 kHz = 10.8 ms.
        assert_eq!(c.transfer_bytes, 135);
        assert_eq!(c.transfer_time(), Duration::from_micros(10_800));
        assert!(c.fits_period());
        let prototype = SpiConfig {
            clock_hz: 50_000,
            ..c.clone()
        };
        assert!(!prototype.fits_period(), "135 bytes need 21.6 ms at 50 kHz");
        let small = SpiConfig {
            transfer_bytes: 125,
            ..prototype
        };
        assert!(
            small.fits_period(),
            "125 bytes take exactly 20 ms at 50 kHz"
        );
    }

    #[derive(Deserialize)]
    struct Doc {
        head: EndpointConfig,
        other: Vec<EndpointConfig>,
    }

    #[test]
    fn toml_accepts_strings_and_tables() {
        let doc: Doc = toml::from_str(
            r#"
            head = "serial:/dev/ttyUSB0:115200"
            other = [
                { kind = "serial", path = "/dev/ttyACM0" },
                { kind = "udp-listen", bind = "0.0.0.0:14600" },
                { kind = "spi", path = "/dev/spidev0.0", mode = 1, transfer_bytes = 100 },
            ]
            "#,
        )
        .unwrap();
        assert_eq!(doc.head, parse("serial:/dev/ttyUSB0:115200"));
        assert_eq!(doc.other[0], parse("serial:/dev/ttyACM0:115200"));
        assert_eq!(doc.other[1], parse("udp-listen:0.0.0.0:14600"));
        assert_eq!(doc.other[2], parse("spi:/dev/spidev0.0?mode=1&size=100"));
    }

    #[test]
    fn toml_errors_name_the_problem() {
        let e = toml::from_str::<Doc>(
            r#"head = "serial:/dev/x:0"
other = []"#,
        )
        .err()
        .unwrap()
        .to_string();
        assert!(e.contains("baud"), "{e}");
        let e = toml::from_str::<Doc>(
            r#"head = { kind = "spi", path = "/dev/s", mode = 7 }
other = []"#,
        )
        .err()
        .unwrap()
        .to_string();
        assert!(e.contains("mode"), "{e}");
        let e = toml::from_str::<Doc>(
            r#"head = { kind = "serial", path = "/dev/s", speed = 9600 }
other = []"#,
        )
        .err()
        .unwrap()
        .to_string();
        assert!(e.contains("speed"), "{e}");
    }

    fn arb_addr() -> impl Strategy<Value = SocketAddr> {
        prop_oneof![
            (any::<[u8; 4]>(), any::<u16>()).prop_map(|(ip, port)| SocketAddr::from((ip, port))),
            (any::<[u16; 8]>(), any::<u16>()).prop_map(|(ip, port)| SocketAddr::from((ip, port))),
        ]
    }

    fn arb_path() -> impl Strategy<Value = PathBuf> {
        "/dev/[a-zA-Z0-9_.:/-]{1,30}[a-z]".prop_map(PathBuf::from)
    }

    fn arb_endpoint() -> impl Strategy<Value = EndpointConfig> {
        prop_oneof![
            (arb_path(), 1..=u32::MAX)
                .prop_map(|(path, baud)| EndpointConfig::Serial(SerialConfig { path, baud })),
            arb_addr().prop_map(|peer| EndpointConfig::Udp(UdpConfig { peer })),
            arb_addr().prop_map(|bind| EndpointConfig::UdpListen(UdpListenConfig { bind })),
            arb_addr().prop_map(|peer| EndpointConfig::Tcp(TcpConfig { peer })),
            arb_addr().prop_map(|bind| EndpointConfig::TcpListen(TcpListenConfig { bind })),
            (
                arb_path(),
                1..=SpiConfig::MAX_CLOCK_HZ,
                0u8..4,
                1..=4096usize,
                1..=1000u32,
                any::<u8>()
            )
                .prop_map(
                    |(path, clock_hz, mode, transfer_bytes, rate_hz, idle_byte)| {
                        EndpointConfig::Spi(SpiConfig {
                            path,
                            clock_hz,
                            mode: SpiMode::try_from(mode).unwrap(),
                            transfer_bytes,
                            rate_hz,
                            idle_byte,
                        })
                    }
                ),
        ]
    }

    proptest! {
        #[test]
        fn display_parses_back(ep in arb_endpoint()) {
            let text = ep.to_string();
            let back: EndpointConfig = text.parse().map_err(|e| TestCaseError::fail(format!("{text}: {e}")))?;
            prop_assert_eq!(back, ep);
        }

        #[test]
        fn parsing_arbitrary_text_never_panics(s in "\\PC{0,60}") {
            let _ = s.parse::<EndpointConfig>();
        }
    }
}
