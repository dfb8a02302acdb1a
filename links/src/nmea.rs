//! The GPS's NMEA 0183 link: parse, aggregate, encode. No IO.
//!
//! The head's u-blox LEA-6T prints GGA and VTG at 5 Hz on a 115200 baud UART; some users wire a
//! GPS straight to the Linux computer, and the simulated head must parse its simulated
//! receiver's sentences as the DSP does. Three pieces, all pure:
//!
//! - [`NmeaParser`]: push bytes in (any chunking), pull `Result<Sentence, NmeaError>` out. It
//!   frames lines on `$` … `\r\n`, checks the checksum and the talker (GP, GN, GL, GA, GB/BD),
//!   and hands GGA, VTG, RMC and GSA to the [`nmea`] crate for field parsing; the result is
//!   converted to this module's types with units in their names. Bad sentences are skipped and
//!   counted by reason in [`NmeaStats`]; other valid sentences (GSV, GLL, TXT, proprietary
//!   `$P…`) are counted as ignored and not yielded. No heap allocation per sentence.
//! - [`GpsAggregator`]: combines the sentences of one navigation epoch (GGA + VTG, RMC when
//!   present) into one [`GpsSolution`].
//! - [`encode`]: formats GGA, VTG, RMC and GSA sentences like a u-blox receiver does, with
//!   correct checksums, into a fixed [`SentenceBuf`].
//!
//! Checksums are required (`*hh`): u-blox receivers always send them, and a sentence without
//! one cannot be told from a truncated one.

use std::fmt::{self, Write as _};

use chrono::{Datelike, Timelike};

/// Longest sentence accepted, from `$` to the checksum, excluding `\r\n` (the [`nmea`]
/// crate's limit; NMEA itself says 80 plus `$`, but real receivers overrun it).
pub const MAX_SENTENCE_LEN: usize = nmea::SENTENCE_MAX_LEN;

const KNOT_M_S: f64 = 1852.0 / 3600.0;

/// Which constellation(s) a sentence's solution comes from (its two-letter talker id).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Talker {
    /// `GP`: GPS only (the LEA-6T's default).
    Gps,
    /// `GL`: GLONASS only.
    Glonass,
    /// `GA`: Galileo only.
    Galileo,
    /// `GB` or `BD`: BeiDou only (encoded as `GB`).
    Beidou,
    /// `GN`: several constellations combined.
    Combined,
}

impl Talker {
    /// The two-letter id used when encoding.
    pub fn as_str(self) -> &'static str {
        match self {
            Talker::Gps => "GP",
            Talker::Glonass => "GL",
            Talker::Galileo => "GA",
            Talker::Beidou => "GB",
            Talker::Combined => "GN",
        }
    }

    fn from_id(id: [u8; 2]) -> Option<Self> {
        Some(match &id {
            b"GP" => Talker::Gps,
            b"GL" => Talker::Glonass,
            b"GA" => Talker::Galileo,
            b"GB" | b"BD" => Talker::Beidou,
            b"GN" => Talker::Combined,
            _ => return None,
        })
    }
}

/// The sentence types this module parses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum SentenceKind {
    /// Fix data: time, position, altitude, quality, satellites, HDOP.
    Gga,
    /// Course and speed over ground.
    Vtg,
    /// Recommended minimum: time, date, validity, position, speed, course.
    Rmc,
    /// DOP and active satellites.
    Gsa,
}

impl SentenceKind {
    /// The three-letter sentence id.
    pub fn as_str(self) -> &'static str {
        match self {
            SentenceKind::Gga => "GGA",
            SentenceKind::Vtg => "VTG",
            SentenceKind::Rmc => "RMC",
            SentenceKind::Gsa => "GSA",
        }
    }

    fn from_id(id: &[u8]) -> Option<Self> {
        Some(match id {
            b"GGA" => SentenceKind::Gga,
            b"VTG" => SentenceKind::Vtg,
            b"RMC" => SentenceKind::Rmc,
            b"GSA" => SentenceKind::Gsa,
            _ => return None,
        })
    }
}

impl fmt::Display for SentenceKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// UTC time of day, milliseconds since midnight (up to 86 400 999 to allow a leap second).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct UtcTime {
    ms_of_day: u32,
}

impl UtcTime {
    /// Milliseconds in a day with a leap second.
    const MAX_MS: u32 = 86_401_000;

    /// From milliseconds since midnight; `None` beyond a day plus a leap second.
    pub fn from_ms_of_day(ms_of_day: u32) -> Option<Self> {
        (ms_of_day < Self::MAX_MS).then_some(Self { ms_of_day })
    }

    /// From hours, minutes, seconds and milliseconds; `None` when out of range.
    pub fn from_hms_ms(hour: u8, minute: u8, second: u8, ms: u16) -> Option<Self> {
        if hour > 23 || minute > 59 || second > 60 || ms > 999 {
            return None;
        }
        let ms_of_day = ((u32::from(hour) * 60 + u32::from(minute)) * 60 + u32::from(second))
            * 1000
            + u32::from(ms);
        Self::from_ms_of_day(ms_of_day)
    }

    /// Milliseconds since midnight.
    pub fn ms_of_day(self) -> u32 {
        self.ms_of_day
    }

    /// Hours, minutes, seconds (60 during a leap second) and milliseconds.
    pub fn hms_ms(self) -> (u8, u8, u8, u16) {
        let ms = (self.ms_of_day % 1000) as u16;
        let mut s = self.ms_of_day / 1000;
        if s >= 86_400 {
            return (23, 59, (60 + s - 86_400) as u8, ms);
        }
        let h = s / 3600;
        s %= 3600;
        (h as u8, (s / 60) as u8, (s % 60) as u8, ms)
    }

    fn from_naive(t: chrono::NaiveTime) -> Self {
        // chrono represents a leap second as nanosecond >= 1e9.
        let ms = t.num_seconds_from_midnight() * 1000 + t.nanosecond() / 1_000_000;
        Self {
            ms_of_day: ms.min(Self::MAX_MS - 1),
        }
    }
}

impl fmt::Display for UtcTime {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let (h, m, s, ms) = self.hms_ms();
        write!(f, "{h:02}:{m:02}:{s:02}.{ms:03}Z")
    }
}

/// A UTC calendar date (from RMC).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct UtcDate {
    /// Full year, e.g. 2013.
    pub year: u16,
    /// Month 1–12.
    pub month: u8,
    /// Day of month 1–31.
    pub day: u8,
}

/// GGA fix quality (field 6).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum FixQuality {
    /// 0: no fix.
    #[default]
    Invalid,
    /// 1: autonomous GPS fix.
    Gps,
    /// 2: differential GPS (SBAS on a u-blox).
    DGps,
    /// 3: PPS fix.
    Pps,
    /// 4: RTK with fixed integers.
    RtkFixed,
    /// 5: RTK float.
    RtkFloat,
    /// 6: estimated (dead reckoning).
    Estimated,
    /// 7: manual input.
    Manual,
    /// 8: simulator.
    Simulation,
}

impl FixQuality {
    /// The NMEA digit (0–8), for frames and encoding.
    pub fn as_u8(self) -> u8 {
        match self {
            FixQuality::Invalid => 0,
            FixQuality::Gps => 1,
            FixQuality::DGps => 2,
            FixQuality::Pps => 3,
            FixQuality::RtkFixed => 4,
            FixQuality::RtkFloat => 5,
            FixQuality::Estimated => 6,
            FixQuality::Manual => 7,
            FixQuality::Simulation => 8,
        }
    }

    /// From the NMEA digit; `None` above 8.
    pub fn from_u8(v: u8) -> Option<Self> {
        Some(match v {
            0 => FixQuality::Invalid,
            1 => FixQuality::Gps,
            2 => FixQuality::DGps,
            3 => FixQuality::Pps,
            4 => FixQuality::RtkFixed,
            5 => FixQuality::RtkFloat,
            6 => FixQuality::Estimated,
            7 => FixQuality::Manual,
            8 => FixQuality::Simulation,
            _ => return None,
        })
    }

    /// Whether the position is a real measured fix (1–5).
    pub fn is_fix(self) -> bool {
        matches!(self.as_u8(), 1..=5)
    }

    fn from_nmea(t: nmea::sentences::FixType) -> Self {
        use nmea::sentences::FixType as F;
        match t {
            F::Invalid => FixQuality::Invalid,
            F::Gps => FixQuality::Gps,
            F::DGps => FixQuality::DGps,
            F::Pps => FixQuality::Pps,
            F::Rtk => FixQuality::RtkFixed,
            F::FloatRtk => FixQuality::RtkFloat,
            F::Estimated => FixQuality::Estimated,
            F::Manual => FixQuality::Manual,
            F::Simulation => FixQuality::Simulation,
        }
    }
}

/// GSA navigation mode (field 2).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum FixDimension {
    /// 1: no fix.
    NoFix,
    /// 2: 2D fix.
    Fix2D,
    /// 3: 3D fix.
    Fix3D,
}

/// GGA: fix data.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gga {
    /// Talker.
    pub talker: Talker,
    /// UTC time of the fix.
    pub utc_time: Option<UtcTime>,
    /// Latitude, degrees, north positive.
    pub lat_deg: Option<f64>,
    /// Longitude, degrees, east positive.
    pub lon_deg: Option<f64>,
    /// Fix quality.
    pub fix_quality: FixQuality,
    /// Satellites used.
    pub satellites: Option<u8>,
    /// Horizontal dilution of precision.
    pub hdop: Option<f32>,
    /// Altitude above mean sea level, m.
    pub alt_msl_m: Option<f32>,
    /// Geoid height above the WGS84 ellipsoid, m.
    pub geoid_separation_m: Option<f32>,
}

/// VTG: course and speed over ground.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Vtg {
    /// Talker.
    pub talker: Talker,
    /// Course over ground, degrees from true north, 0–360.
    pub course_true_deg: Option<f32>,
    /// Speed over ground, m/s.
    pub speed_over_ground_m_s: Option<f32>,
}

/// RMC: recommended minimum data.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rmc {
    /// Talker.
    pub talker: Talker,
    /// UTC time of the fix.
    pub utc_time: Option<UtcTime>,
    /// UTC date of the fix.
    pub utc_date: Option<UtcDate>,
    /// Status `A` (or `D`): the data are valid.
    pub valid: bool,
    /// Latitude, degrees, north positive.
    pub lat_deg: Option<f64>,
    /// Longitude, degrees, east positive.
    pub lon_deg: Option<f64>,
    /// Speed over ground, m/s.
    pub speed_over_ground_m_s: Option<f32>,
    /// Course over ground, degrees from true north.
    pub course_true_deg: Option<f32>,
    /// Magnetic variation, degrees, east positive.
    pub magnetic_variation_deg: Option<f32>,
}

/// Largest number of satellite ids kept from one GSA (the classic sentence has 12 slots).
pub const GSA_MAX_PRNS: usize = 12;

/// GSA: DOP and active satellites.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gsa {
    /// Talker.
    pub talker: Talker,
    /// Mode `A`: the receiver switches 2D/3D automatically (`M`: forced).
    pub automatic: bool,
    /// Fix dimension.
    pub fix: FixDimension,
    /// Satellite ids used, the first `prn_count` entries.
    pub prns: [u16; GSA_MAX_PRNS],
    /// How many entries of `prns` are used.
    pub prn_count: u8,
    /// Position dilution of precision.
    pub pdop: Option<f32>,
    /// Horizontal dilution of precision.
    pub hdop: Option<f32>,
    /// Vertical dilution of precision.
    pub vdop: Option<f32>,
}

impl Gsa {
    /// The satellite ids used.
    pub fn prns(&self) -> &[u16] {
        &self.prns[..usize::from(self.prn_count).min(GSA_MAX_PRNS)]
    }
}

/// One parsed sentence.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Sentence {
    /// Fix data.
    Gga(Gga),
    /// Course and speed.
    Vtg(Vtg),
    /// Recommended minimum.
    Rmc(Rmc),
    /// DOP and satellites.
    Gsa(Gsa),
}

impl Sentence {
    /// The sentence type.
    pub fn kind(&self) -> SentenceKind {
        match self {
            Sentence::Gga(_) => SentenceKind::Gga,
            Sentence::Vtg(_) => SentenceKind::Vtg,
            Sentence::Rmc(_) => SentenceKind::Rmc,
            Sentence::Gsa(_) => SentenceKind::Gsa,
        }
    }

    /// The talker.
    pub fn talker(&self) -> Talker {
        match self {
            Sentence::Gga(s) => s.talker,
            Sentence::Vtg(s) => s.talker,
            Sentence::Rmc(s) => s.talker,
            Sentence::Gsa(s) => s.talker,
        }
    }

    /// The UTC time the sentence carries (GGA and RMC only).
    pub fn utc_time(&self) -> Option<UtcTime> {
        match self {
            Sentence::Gga(s) => s.utc_time,
            Sentence::Rmc(s) => s.utc_time,
            Sentence::Vtg(_) | Sentence::Gsa(_) => None,
        }
    }
}

/// Why a sentence was rejected. Every variant but [`NmeaError::Ignored`] is a bad sentence.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum NmeaError {
    /// A new `$` arrived before the line ended: the sentence was cut short.
    #[error("truncated sentence ({len} bytes before the next '$')")]
    Truncated {
        /// Bytes received of the cut sentence.
        len: usize,
    },
    /// The line is longer than [`MAX_SENTENCE_LEN`].
    #[error("sentence longer than {max} bytes")]
    TooLong {
        /// The limit.
        max: usize,
    },
    /// A control or non-ASCII byte inside a sentence.
    #[error("byte 0x{byte:02x} not allowed inside a sentence")]
    BadByte {
        /// The offending byte.
        byte: u8,
    },
    /// No `*hh` at the end of the line.
    #[error("no checksum ('*hh') at the end of the sentence")]
    MissingChecksum,
    /// `*` not followed by exactly two hex digits.
    #[error("checksum field is not two hex digits")]
    BadChecksumField,
    /// The checksum does not match the sentence.
    #[error("checksum mismatch: computed 0x{computed:02X}, sentence says 0x{found:02X}")]
    ChecksumMismatch {
        /// XOR of the bytes between `$` and `*`.
        computed: u8,
        /// The value after `*`.
        found: u8,
    },
    /// The address field is not five letters or digits followed by a comma.
    #[error("bad address field (expected $ttsss,)")]
    BadHeader,
    /// A talker other than GP, GN, GL, GA, GB, BD.
    #[error("unknown talker {:?}", std::str::from_utf8(talker).unwrap_or("??"))]
    UnknownTalker {
        /// The two talker bytes.
        talker: [u8; 2],
    },
    /// A GGA/VTG/RMC/GSA whose fields do not parse.
    #[error("malformed {kind} sentence: {reason}")]
    Malformed {
        /// The sentence type.
        kind: SentenceKind,
        /// What the field parser said.
        reason: &'static str,
    },
    /// A valid sentence of a type this module does not use (GSV, GLL, TXT, proprietary, ...).
    /// Counted but not yielded by [`NmeaParser`].
    #[error("sentence type not used here")]
    Ignored,
}

/// Counters of an [`NmeaParser`], by outcome.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct NmeaStats {
    /// Sentences parsed and yielded.
    pub sentences_ok: u64,
    /// Valid sentences of other types, skipped.
    pub ignored: u64,
    /// Bytes outside any sentence (between lines), skipped.
    pub garbage_bytes: u64,
    /// [`NmeaError::Truncated`].
    pub truncated: u64,
    /// [`NmeaError::TooLong`].
    pub too_long: u64,
    /// [`NmeaError::BadByte`].
    pub bad_byte: u64,
    /// [`NmeaError::MissingChecksum`] and [`NmeaError::BadChecksumField`].
    pub missing_checksum: u64,
    /// [`NmeaError::ChecksumMismatch`].
    pub checksum_mismatch: u64,
    /// [`NmeaError::BadHeader`] and [`NmeaError::UnknownTalker`].
    pub bad_header: u64,
    /// [`NmeaError::Malformed`].
    pub malformed: u64,
}

impl NmeaStats {
    /// All bad sentences, whatever the reason.
    pub fn bad_sentences(&self) -> u64 {
        self.truncated
            + self.too_long
            + self.bad_byte
            + self.missing_checksum
            + self.checksum_mismatch
            + self.bad_header
            + self.malformed
    }

    fn count(&mut self, result: &Result<Sentence, NmeaError>) {
        let counter = match result {
            Ok(_) => &mut self.sentences_ok,
            Err(NmeaError::Ignored) => &mut self.ignored,
            Err(NmeaError::Truncated { .. }) => &mut self.truncated,
            Err(NmeaError::TooLong { .. }) => &mut self.too_long,
            Err(NmeaError::BadByte { .. }) => &mut self.bad_byte,
            Err(NmeaError::MissingChecksum | NmeaError::BadChecksumField) => {
                &mut self.missing_checksum
            }
            Err(NmeaError::ChecksumMismatch { .. }) => &mut self.checksum_mismatch,
            Err(NmeaError::BadHeader | NmeaError::UnknownTalker { .. }) => &mut self.bad_header,
            Err(NmeaError::Malformed { .. }) => &mut self.malformed,
        };
        *counter += 1;
    }
}

/// XOR checksum of the bytes between `$` and `*`.
pub fn checksum(body: &[u8]) -> u8 {
    body.iter().fold(0, |c, b| c ^ b)
}

fn hex_val(b: u8) -> Option<u8> {
    match b {
        b'0'..=b'9' => Some(b - b'0'),
        b'A'..=b'F' => Some(b - b'A' + 10),
        b'a'..=b'f' => Some(b - b'a' + 10),
        _ => None,
    }
}

/// Parses one sentence, `$` through the checksum, with or without the trailing `\r\n`.
///
/// # Errors
///
/// The [`NmeaError`] naming what is wrong (every variant but `Truncated`, which only a byte
/// stream can show); [`NmeaError::Ignored`] for a valid sentence of another type.
pub fn parse_sentence(line: &[u8]) -> Result<Sentence, NmeaError> {
    let line = line.strip_suffix(b"\n").unwrap_or(line);
    let line = line.strip_suffix(b"\r").unwrap_or(line);
    if line.len() > MAX_SENTENCE_LEN {
        return Err(NmeaError::TooLong {
            max: MAX_SENTENCE_LEN,
        });
    }
    if let Some(&byte) = line.iter().find(|b| !(0x20..=0x7e).contains(*b)) {
        return Err(NmeaError::BadByte { byte });
    }
    let Some(body) = line.strip_prefix(b"$") else {
        return Err(NmeaError::BadHeader);
    };
    let star = body
        .iter()
        .rposition(|&b| b == b'*')
        .ok_or(NmeaError::MissingChecksum)?;
    let (payload, tail) = (&body[..star], &body[star + 1..]);
    let found = match tail {
        [hi, lo] => match (hex_val(*hi), hex_val(*lo)) {
            (Some(hi), Some(lo)) => (hi << 4) | lo,
            _ => return Err(NmeaError::BadChecksumField),
        },
        [] => return Err(NmeaError::MissingChecksum),
        _ => return Err(NmeaError::BadChecksumField),
    };
    let computed = checksum(payload);
    if computed != found {
        return Err(NmeaError::ChecksumMismatch { computed, found });
    }
    if payload.first() == Some(&b'P') {
        // Proprietary ($PUBX, $PGRM…): valid, but not ours.
        return Err(NmeaError::Ignored);
    }
    if payload.len() < 6
        || payload[5] != b','
        || !payload[..5].iter().all(|b| b.is_ascii_alphanumeric())
    {
        return Err(NmeaError::BadHeader);
    }
    let talker_id = [payload[0], payload[1]];
    let talker =
        Talker::from_id(talker_id).ok_or(NmeaError::UnknownTalker { talker: talker_id })?;
    let Some(kind) = SentenceKind::from_id(&payload[2..5]) else {
        return Err(NmeaError::Ignored);
    };
    // Printable ASCII was checked above, so this cannot fail.
    let text = std::str::from_utf8(line).map_err(|_| NmeaError::BadByte { byte: 0x80 })?;
    let malformed = |reason: &'static str| NmeaError::Malformed { kind, reason };
    let parsed = nmea::parse_str(text).map_err(|e| malformed(nmea_reason(&e)))?;
    convert(talker, kind, parsed).ok_or_else(|| malformed("unexpected sentence type"))
}

fn nmea_reason(e: &nmea::Error<'_>) -> &'static str {
    match e {
        nmea::Error::ParsingError(_) => "a field does not parse",
        nmea::Error::ParameterLength { .. } => "a field is too long",
        nmea::Error::SentenceLength(_) => "too long",
        nmea::Error::UnknownGnssType(_) | nmea::Error::SystemIdMismatch { .. } => {
            "bad GNSS system id"
        }
        nmea::Error::ChecksumMismatch { .. } => "checksum",
        _ => "rejected by the field parser",
    }
}

fn opt_u8(v: Option<u32>) -> Option<u8> {
    v.map(|n| n.min(u32::from(u8::MAX)) as u8)
}

fn knots_to_m_s(knots: Option<f32>) -> Option<f32> {
    knots.map(|k| (f64::from(k) * KNOT_M_S) as f32)
}

fn convert(talker: Talker, kind: SentenceKind, parsed: nmea::ParseResult) -> Option<Sentence> {
    use nmea::ParseResult as P;
    Some(match (kind, parsed) {
        (SentenceKind::Gga, P::GGA(g)) => Sentence::Gga(Gga {
            talker,
            utc_time: g.fix_time.map(UtcTime::from_naive),
            lat_deg: g.latitude,
            lon_deg: g.longitude,
            fix_quality: g
                .fix_type
                .map(FixQuality::from_nmea)
                .unwrap_or(FixQuality::Invalid),
            satellites: opt_u8(g.fix_satellites),
            hdop: g.hdop,
            alt_msl_m: g.altitude,
            geoid_separation_m: g.geoid_separation,
        }),
        (SentenceKind::Vtg, P::VTG(v)) => Sentence::Vtg(Vtg {
            talker,
            course_true_deg: v.true_course,
            speed_over_ground_m_s: knots_to_m_s(v.speed_over_ground),
        }),
        (SentenceKind::Rmc, P::RMC(r)) => Sentence::Rmc(Rmc {
            talker,
            utc_time: r.fix_time.map(UtcTime::from_naive),
            utc_date: r.fix_date.map(|d| UtcDate {
                year: d.year().clamp(0, i32::from(u16::MAX)) as u16,
                month: d.month() as u8,
                day: d.day() as u8,
            }),
            valid: !matches!(
                r.status_of_fix,
                nmea::sentences::rmc::RmcStatusOfFix::Invalid
            ),
            lat_deg: r.lat,
            lon_deg: r.lon,
            speed_over_ground_m_s: knots_to_m_s(r.speed_over_ground),
            course_true_deg: r.true_course,
            magnetic_variation_deg: r.magnetic_variation,
        }),
        (SentenceKind::Gsa, P::GSA(g)) => {
            let mut prns = [0u16; GSA_MAX_PRNS];
            let mut prn_count = 0u8;
            for (slot, prn) in prns.iter_mut().zip(g.fix_sats_prn.iter()) {
                *slot = (*prn).min(u32::from(u16::MAX)) as u16;
                prn_count += 1;
            }
            Sentence::Gsa(Gsa {
                talker,
                automatic: matches!(g.mode1, nmea::sentences::gsa::GsaMode1::Automatic),
                fix: match g.mode2 {
                    nmea::sentences::gsa::GsaMode2::NoFix => FixDimension::NoFix,
                    nmea::sentences::gsa::GsaMode2::Fix2D => FixDimension::Fix2D,
                    nmea::sentences::gsa::GsaMode2::Fix3D => FixDimension::Fix3D,
                },
                prns,
                prn_count,
                pdop: g.pdop,
                hdop: g.hdop,
                vdop: g.vdop,
            })
        }
        _ => return None,
    })
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum LineState {
    /// Between sentences: waiting for `$`.
    Idle,
    /// Inside a sentence.
    InSentence,
    /// After an error inside a line: skipping to its end.
    Discarding,
}

/// Push parser: bytes in, sentences out, in any chunking.
///
/// ```
/// use links::nmea::{NmeaParser, Sentence};
/// let mut p = NmeaParser::new();
/// let bytes = b"$GPVTG,77.52,T,,M,0.004,N,0.008,K,A*06\r\n";
/// let got: Vec<_> = p.feed(bytes).collect();
/// assert!(matches!(got[..], [Ok(Sentence::Vtg(_))]));
/// ```
#[derive(Debug, Clone)]
pub struct NmeaParser {
    line: [u8; MAX_SENTENCE_LEN],
    len: usize,
    state: LineState,
    stats: NmeaStats,
}

impl Default for NmeaParser {
    fn default() -> Self {
        Self::new()
    }
}

impl NmeaParser {
    /// A parser waiting for the first `$`.
    pub fn new() -> Self {
        Self {
            line: [0; MAX_SENTENCE_LEN],
            len: 0,
            state: LineState::Idle,
            stats: NmeaStats::default(),
        }
    }

    /// Counters so far.
    pub fn stats(&self) -> NmeaStats {
        self.stats
    }

    /// Forgets a partly received sentence (call it when the link was lost, so that the two
    /// halves of different sentences are not joined). Counters are kept.
    pub fn reset(&mut self) {
        self.len = 0;
        self.state = LineState::Idle;
    }

    /// Pushes one byte; returns a sentence or an error when this byte ends one. Ignored
    /// sentence types are counted and give `None`.
    pub fn push_byte(&mut self, byte: u8) -> Option<Result<Sentence, NmeaError>> {
        let result = self.step(byte)?;
        self.stats.count(&result);
        match result {
            Err(NmeaError::Ignored) => None,
            other => Some(other),
        }
    }

    fn start(&mut self) {
        self.line[0] = b'$';
        self.len = 1;
        self.state = LineState::InSentence;
    }

    fn step(&mut self, byte: u8) -> Option<Result<Sentence, NmeaError>> {
        match self.state {
            LineState::Idle | LineState::Discarding => {
                match byte {
                    b'$' => self.start(),
                    b'\r' | b'\n' => self.state = LineState::Idle,
                    _ => self.stats.garbage_bytes += 1,
                }
                None
            }
            LineState::InSentence => match byte {
                b'$' => {
                    let len = self.len;
                    self.start();
                    Some(Err(NmeaError::Truncated { len }))
                }
                b'\r' | b'\n' => {
                    self.state = LineState::Idle;
                    Some(parse_sentence(&self.line[..self.len]))
                }
                0x20..=0x7e => {
                    if self.len == MAX_SENTENCE_LEN {
                        self.state = LineState::Discarding;
                        return Some(Err(NmeaError::TooLong {
                            max: MAX_SENTENCE_LEN,
                        }));
                    }
                    self.line[self.len] = byte;
                    self.len += 1;
                    None
                }
                _ => {
                    self.state = LineState::Discarding;
                    Some(Err(NmeaError::BadByte { byte }))
                }
            },
        }
    }

    /// Pushes `bytes` and iterates over the sentences (and errors) they complete. Bytes not
    /// consumed because the iterator was dropped early are pushed on drop, so nothing is lost.
    pub fn feed<'a>(&'a mut self, bytes: &'a [u8]) -> Feed<'a> {
        Feed {
            parser: self,
            bytes,
        }
    }
}

/// Iterator returned by [`NmeaParser::feed`].
#[derive(Debug)]
pub struct Feed<'a> {
    parser: &'a mut NmeaParser,
    bytes: &'a [u8],
}

impl Iterator for Feed<'_> {
    type Item = Result<Sentence, NmeaError>;

    fn next(&mut self) -> Option<Self::Item> {
        while let Some((&byte, rest)) = self.bytes.split_first() {
            self.bytes = rest;
            if let Some(result) = self.parser.push_byte(byte) {
                return Some(result);
            }
        }
        None
    }
}

impl Drop for Feed<'_> {
    fn drop(&mut self) {
        for &byte in self.bytes {
            let _ = self.parser.push_byte(byte);
        }
    }
}

/// One navigation epoch's solution, as the head puts it into its uplink frame.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct GpsSolution {
    /// Counts solutions produced by the aggregator (1 for the first), so that a consumer
    /// sampling at its own rate can tell a new epoch from a repeated one.
    pub epoch: u32,
    /// UTC time of the epoch (from GGA or RMC).
    pub utc_time: Option<UtcTime>,
    /// UTC date (from the latest RMC, if the receiver sends RMC).
    pub utc_date: Option<UtcDate>,
    /// Latitude, degrees, north positive.
    pub lat_deg: Option<f64>,
    /// Longitude, degrees, east positive.
    pub lon_deg: Option<f64>,
    /// Altitude above mean sea level, m (GGA).
    pub alt_msl_m: Option<f32>,
    /// Geoid height above the ellipsoid, m (GGA).
    pub geoid_separation_m: Option<f32>,
    /// Fix quality (GGA; from RMC validity when there is no GGA).
    pub fix_quality: FixQuality,
    /// Satellites used (GGA).
    pub satellites: Option<u8>,
    /// Horizontal dilution of precision (GGA, else GSA).
    pub hdop: Option<f32>,
    /// Speed over ground, m/s (VTG, else RMC).
    pub speed_over_ground_m_s: Option<f32>,
    /// Course over ground, degrees from true north (VTG, else RMC).
    pub course_deg: Option<f32>,
    /// Fix dimension from the latest GSA.
    pub fix_dimension: Option<FixDimension>,
    /// PDOP from the latest GSA.
    pub pdop: Option<f32>,
    /// VDOP from the latest GSA.
    pub vdop: Option<f32>,
}

impl GpsSolution {
    /// Course over ground, radians from true north (the estimator's unit).
    pub fn course_rad(&self) -> Option<f32> {
        self.course_deg.map(f32::to_radians)
    }

    /// Whether the solution has a measured position fix.
    pub fn has_fix(&self) -> bool {
        self.fix_quality.is_fix() && self.lat_deg.is_some() && self.lon_deg.is_some()
    }

    /// The uplink frame's GPS block ([`crate::frame::GpsSolution`]), as the head fills it:
    /// latitude and longitude in 1e-7 °, altitude in mm, speed in cm/s, course in 0.01 °
    /// (all rounded and saturated to their field), `gga_valid` when there is a position fix,
    /// `vtg_valid` when both speed and course are known. Missing values are zero.
    pub fn to_frame(&self, new_this_cycle: bool) -> crate::frame::GpsSolution {
        fn round_sat<T: TryFrom<i64> + Default>(v: f64, lo: i64, hi: i64) -> T {
            if v.is_finite() {
                T::try_from((v.round() as i64).clamp(lo, hi)).unwrap_or_default()
            } else {
                T::default()
            }
        }
        let e7 = |deg: Option<f64>| -> i32 {
            round_sat(
                deg.unwrap_or(0.0) * 1e7,
                i64::from(i32::MIN),
                i64::from(i32::MAX),
            )
        };
        let vtg_valid = self.speed_over_ground_m_s.is_some() && self.course_deg.is_some();
        crate::frame::GpsSolution {
            utc_ms: self.utc_time.map(UtcTime::ms_of_day),
            lat_e7: e7(self.lat_deg),
            lon_e7: e7(self.lon_deg),
            alt_msl_mm: round_sat(
                f64::from(self.alt_msl_m.unwrap_or(0.0)) * 1000.0,
                i64::from(i32::MIN),
                i64::from(i32::MAX),
            ),
            fix_quality: self.fix_quality.as_u8(),
            new_this_cycle,
            gga_valid: self.has_fix(),
            vtg_valid,
            satellites: self.satellites.unwrap_or(0),
            hdop_x100: self
                .hdop
                .map(|h| round_sat(f64::from(h) * 100.0, 0, i64::from(u16::MAX))),
            sog_cm_s: round_sat(
                f64::from(self.speed_over_ground_m_s.unwrap_or(0.0)) * 100.0,
                0,
                i64::from(u16::MAX),
            ),
            // Round first, then wrap: 359.999° is 0.00°, not 360.00°.
            course_cdeg: {
                let cdeg = f64::from(self.course_deg.unwrap_or(0.0)) * 100.0;
                let cdeg = if cdeg.is_finite() {
                    cdeg.round() as i64
                } else {
                    0
                };
                cdeg.rem_euclid(36_000) as u16
            },
        }
    }
}

#[derive(Debug, Clone, Copy, Default)]
struct Epoch {
    time: Option<UtcTime>,
    first: Option<SentenceKind>,
    gga: Option<Gga>,
    vtg: Option<Vtg>,
    rmc: Option<Rmc>,
    emitted: bool,
}

impl Epoch {
    fn has(&self, kind: SentenceKind) -> bool {
        match kind {
            SentenceKind::Gga => self.gga.is_some(),
            SentenceKind::Vtg => self.vtg.is_some(),
            SentenceKind::Rmc => self.rmc.is_some(),
            SentenceKind::Gsa => false,
        }
    }

    fn is_empty(&self) -> bool {
        self.first.is_none()
    }

    fn complete(&self) -> bool {
        self.gga.is_some() && (self.vtg.is_some() || self.rmc.is_some())
    }
}

/// Combines the sentences of one navigation epoch into a [`GpsSolution`].
///
/// VTG carries no time, so epochs are told apart by three rules, in order:
/// 1. a GGA or RMC with a different UTC time starts a new epoch;
/// 2. a second sentence of a type the open epoch already has starts a new epoch;
/// 3. once an epoch has completed, the type that opened it opens the next one too (this keeps
///    a lost sentence from shifting VTGs into the wrong epoch from then on).
///
/// A solution is produced as soon as the epoch has a GGA and a velocity (VTG or RMC); an
/// epoch that never completes is produced, with what it has, when the next one starts. GSA
/// carries no time either: its DOPs and fix dimension are "latest seen", as is the RMC date.
#[derive(Debug, Clone, Default)]
pub struct GpsAggregator {
    open: Epoch,
    opener: Option<SentenceKind>,
    gsa: Option<Gsa>,
    date: Option<UtcDate>,
    epochs: u32,
    latest: Option<GpsSolution>,
    sampled_epoch: u32,
}

impl GpsAggregator {
    /// An empty aggregator.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds one sentence; returns a solution when it completes an epoch (or, for a sentence
    /// that starts a new epoch, the previous one if it never completed).
    pub fn push(&mut self, sentence: &Sentence) -> Option<GpsSolution> {
        let kind = sentence.kind();
        match sentence {
            Sentence::Gsa(g) => {
                self.gsa = Some(*g);
                return None;
            }
            Sentence::Rmc(r) if r.utc_date.is_some() => self.date = r.utc_date,
            _ => {}
        }
        let time = sentence.utc_time();
        let mut out = None;
        if !self.open.is_empty() {
            let new_time = matches!((self.open.time, time), (Some(a), Some(b)) if a != b);
            let repeated = self.open.has(kind);
            let opener = self.opener == Some(kind) && self.open.first != Some(kind);
            if new_time || repeated || opener {
                let old = std::mem::take(&mut self.open);
                if !old.emitted {
                    out = Some(self.finish(&old));
                }
            }
        }
        let ep = &mut self.open;
        ep.first.get_or_insert(kind);
        if ep.time.is_none() {
            ep.time = time;
        }
        match sentence {
            Sentence::Gga(g) => ep.gga = Some(*g),
            Sentence::Vtg(v) => ep.vtg = Some(*v),
            Sentence::Rmc(r) => ep.rmc = Some(*r),
            Sentence::Gsa(_) => {}
        }
        if !ep.emitted && ep.complete() {
            ep.emitted = true;
            self.opener = ep.first;
            let done = self.open;
            // At most one solution per push: an incomplete predecessor cannot coexist with a
            // one-sentence epoch that is already complete (completion needs two sentences).
            out = Some(self.finish(&done));
        }
        out
    }

    /// Produces the pending epoch now even if incomplete (e.g. at the end of a log).
    pub fn flush(&mut self) -> Option<GpsSolution> {
        let old = std::mem::take(&mut self.open);
        (!old.is_empty() && !old.emitted).then(|| self.finish(&old))
    }

    fn finish(&mut self, ep: &Epoch) -> GpsSolution {
        self.epochs = self.epochs.wrapping_add(1);
        let gga = ep.gga.as_ref();
        let rmc = ep.rmc.as_ref();
        let fix_quality = match (gga, rmc) {
            (Some(g), _) => g.fix_quality,
            (None, Some(r)) if r.valid => FixQuality::Gps,
            _ => FixQuality::Invalid,
        };
        let solution = GpsSolution {
            epoch: self.epochs,
            utc_time: ep.time,
            utc_date: self.date,
            lat_deg: gga.and_then(|g| g.lat_deg).or(rmc.and_then(|r| r.lat_deg)),
            lon_deg: gga.and_then(|g| g.lon_deg).or(rmc.and_then(|r| r.lon_deg)),
            alt_msl_m: gga.and_then(|g| g.alt_msl_m),
            geoid_separation_m: gga.and_then(|g| g.geoid_separation_m),
            fix_quality,
            satellites: gga.and_then(|g| g.satellites),
            hdop: gga
                .and_then(|g| g.hdop)
                .or(self.gsa.as_ref().and_then(|g| g.hdop)),
            speed_over_ground_m_s: ep
                .vtg
                .and_then(|v| v.speed_over_ground_m_s)
                .or(rmc.and_then(|r| r.speed_over_ground_m_s)),
            course_deg: ep
                .vtg
                .and_then(|v| v.course_true_deg)
                .or(rmc.and_then(|r| r.course_true_deg)),
            fix_dimension: self.gsa.map(|g| g.fix),
            pdop: self.gsa.and_then(|g| g.pdop),
            vdop: self.gsa.and_then(|g| g.vdop),
        };
        self.latest = Some(solution);
        solution
    }

    /// The latest solution produced, if any.
    pub fn latest(&self) -> Option<&GpsSolution> {
        self.latest.as_ref()
    }

    /// For a consumer running at its own rate (the head's 50 Hz cycle): the latest solution
    /// and whether it is new since the previous call (the frame's "new this cycle" flag).
    pub fn sample_for_cycle(&mut self) -> Option<(GpsSolution, bool)> {
        let latest = self.latest?;
        let new = latest.epoch != self.sampled_epoch;
        self.sampled_epoch = latest.epoch;
        Some((latest, new))
    }
}

/// Parser and aggregator together: bytes in, [`GpsSolution`]s out.
#[derive(Debug, Clone, Default)]
pub struct GpsReader {
    /// The sentence parser (its [`NmeaParser::stats`] count the bad sentences).
    pub parser: NmeaParser,
    /// The epoch aggregator.
    pub aggregator: GpsAggregator,
}

impl GpsReader {
    /// A fresh reader.
    pub fn new() -> Self {
        Self::default()
    }

    /// Pushes bytes and calls `on_solution` for each solution they complete. Bad sentences
    /// are skipped (and counted by the parser).
    pub fn push(&mut self, bytes: &[u8], mut on_solution: impl FnMut(GpsSolution)) {
        for sentence in self.parser.feed(bytes).flatten() {
            if let Some(solution) = self.aggregator.push(&sentence) {
                on_solution(solution);
            }
        }
    }

    /// Forgets a partly received sentence (after a link loss).
    pub fn reset(&mut self) {
        self.parser.reset();
    }
}

/// One encoded sentence, `$` through `\r\n`, in a fixed buffer.
#[derive(Clone, Copy)]
pub struct SentenceBuf {
    bytes: [u8; MAX_SENTENCE_LEN + 2],
    len: usize,
}

impl SentenceBuf {
    fn new() -> Self {
        Self {
            bytes: [0; MAX_SENTENCE_LEN + 2],
            len: 0,
        }
    }

    /// The sentence bytes including `\r\n`.
    pub fn as_bytes(&self) -> &[u8] {
        &self.bytes[..self.len]
    }

    /// The sentence as text including `\r\n`.
    pub fn as_str(&self) -> &str {
        // Only ASCII is ever written.
        std::str::from_utf8(self.as_bytes()).unwrap_or_default()
    }
}

impl fmt::Debug for SentenceBuf {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "SentenceBuf({:?})", self.as_str())
    }
}

impl fmt::Write for SentenceBuf {
    fn write_str(&mut self, s: &str) -> fmt::Result {
        // Leave room for "*hh\r\n" within the sentence limit.
        let end = self.len + s.len();
        if end + 3 > MAX_SENTENCE_LEN || !s.is_ascii() {
            return Err(fmt::Error);
        }
        self.bytes[self.len..end].copy_from_slice(s.as_bytes());
        self.len = end;
        Ok(())
    }
}

/// Why a sentence could not be encoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum EncodeError {
    /// A value is NaN, infinite or outside what the field can hold.
    #[error("{field} is out of range for an NMEA sentence")]
    OutOfRange {
        /// The field's name.
        field: &'static str,
    },
    /// The sentence would exceed [`MAX_SENTENCE_LEN`].
    #[error("sentence longer than {MAX_SENTENCE_LEN} bytes")]
    TooLong,
}

impl From<fmt::Error> for EncodeError {
    fn from(_: fmt::Error) -> Self {
        EncodeError::TooLong
    }
}

fn check(ok: bool, field: &'static str) -> Result<(), EncodeError> {
    if ok {
        Ok(())
    } else {
        Err(EncodeError::OutOfRange { field })
    }
}

fn write_time(out: &mut SentenceBuf, t: Option<UtcTime>) -> Result<(), EncodeError> {
    if let Some(t) = t {
        let (h, m, s, ms) = t.hms_ms();
        // Centiseconds, truncated: a receiver never prints a time that has not happened.
        write!(out, "{h:02}{m:02}{s:02}.{:02}", ms / 10)?;
    }
    Ok(())
}

/// Writes `deg` as `ddmm.mmmmm,H` (`dddmm.mmmmm` for longitude), or `,` when absent.
fn write_angle(
    out: &mut SentenceBuf,
    deg: Option<f64>,
    lat: bool,
    field: &'static str,
) -> Result<(), EncodeError> {
    let Some(deg) = deg else {
        out.write_str(",")?;
        return Ok(());
    };
    let limit = if lat { 90.0 } else { 180.0 };
    check(deg.is_finite() && deg.abs() <= limit, field)?;
    // Integer arithmetic on 1e-5 minute units so rounding can never print "60.00000".
    let units = (deg.abs() * 60.0 * 100_000.0).round() as u64;
    let whole_deg = units / 6_000_000;
    let minutes = (units % 6_000_000) / 100_000;
    let frac = units % 100_000;
    let hemisphere = match (lat, deg < 0.0) {
        (true, false) => 'N',
        (true, true) => 'S',
        (false, false) => 'E',
        (false, true) => 'W',
    };
    if lat {
        write!(out, "{whole_deg:02}{minutes:02}.{frac:05},{hemisphere}")?;
    } else {
        write!(out, "{whole_deg:03}{minutes:02}.{frac:05},{hemisphere}")?;
    }
    Ok(())
}

fn write_f32(
    out: &mut SentenceBuf,
    v: Option<f32>,
    decimals: usize,
    range: std::ops::RangeInclusive<f32>,
    field: &'static str,
) -> Result<(), EncodeError> {
    if let Some(v) = v {
        check(v.is_finite() && range.contains(&v), field)?;
        write!(out, "{v:.decimals$}")?;
    }
    Ok(())
}

fn finish(mut out: SentenceBuf) -> Result<SentenceBuf, EncodeError> {
    let sum = checksum(&out.bytes[1..out.len]);
    let tail = [
        b'*',
        b"0123456789ABCDEF"[usize::from(sum >> 4)],
        b"0123456789ABCDEF"[usize::from(sum & 0xf)],
        b'\r',
        b'\n',
    ];
    if out.len + 3 > MAX_SENTENCE_LEN {
        return Err(EncodeError::TooLong);
    }
    out.bytes[out.len..out.len + 5].copy_from_slice(&tail);
    out.len += 5;
    Ok(out)
}

/// Formats a sentence the way a u-blox receiver does (`$GPGGA,092725.00,4717.11399,N,...`),
/// with its checksum and `\r\n`. Speeds are printed in knots (and km/h in VTG), latitude and
/// longitude to 1e-5 minute (about 2 cm), altitude to 0.1 m, time to 0.01 s (truncated).
///
/// # Errors
///
/// [`EncodeError::OutOfRange`] naming the field for NaN, infinite or out-of-range values
/// (latitude beyond ±90°, course outside 0–360°, negative speed, more than 99 satellites, ...).
pub fn encode(sentence: &Sentence) -> Result<SentenceBuf, EncodeError> {
    let mut out = SentenceBuf::new();
    write!(out, "${}{},", sentence.talker().as_str(), sentence.kind())?;
    match sentence {
        Sentence::Gga(g) => {
            write_time(&mut out, g.utc_time)?;
            out.write_str(",")?;
            write_angle(&mut out, g.lat_deg, true, "lat_deg")?;
            out.write_str(",")?;
            write_angle(&mut out, g.lon_deg, false, "lon_deg")?;
            write!(out, ",{},", g.fix_quality.as_u8())?;
            if let Some(n) = g.satellites {
                check(n <= 99, "satellites")?;
                write!(out, "{n:02}")?;
            }
            out.write_str(",")?;
            write_f32(&mut out, g.hdop, 2, 0.0..=99.99, "hdop")?;
            out.write_str(",")?;
            write_f32(&mut out, g.alt_msl_m, 1, -9999.9..=99_999.9, "alt_msl_m")?;
            out.write_str(",M,")?;
            write_f32(
                &mut out,
                g.geoid_separation_m,
                1,
                -999.9..=999.9,
                "geoid_separation_m",
            )?;
            out.write_str(",M,,")?;
        }
        Sentence::Vtg(v) => {
            write_f32(
                &mut out,
                v.course_true_deg,
                2,
                0.0..=360.0,
                "course_true_deg",
            )?;
            out.write_str(",T,,M,")?;
            write_speed(&mut out, v.speed_over_ground_m_s, true)?;
            let mode = if v.speed_over_ground_m_s.is_some() {
                'A'
            } else {
                'N'
            };
            write!(out, ",{mode}")?;
        }
        Sentence::Rmc(r) => {
            write_time(&mut out, r.utc_time)?;
            write!(out, ",{},", if r.valid { 'A' } else { 'V' })?;
            write_angle(&mut out, r.lat_deg, true, "lat_deg")?;
            out.write_str(",")?;
            write_angle(&mut out, r.lon_deg, false, "lon_deg")?;
            out.write_str(",")?;
            write_speed(&mut out, r.speed_over_ground_m_s, false)?;
            out.write_str(",")?;
            write_f32(
                &mut out,
                r.course_true_deg,
                2,
                0.0..=360.0,
                "course_true_deg",
            )?;
            out.write_str(",")?;
            if let Some(d) = r.utc_date {
                check(
                    (1..=12).contains(&d.month) && (1..=31).contains(&d.day),
                    "utc_date",
                )?;
                write!(out, "{:02}{:02}{:02}", d.day, d.month, d.year % 100)?;
            }
            out.write_str(",")?;
            match r.magnetic_variation_deg {
                Some(v) => {
                    write_f32(
                        &mut out,
                        Some(v.abs()),
                        1,
                        0.0..=180.0,
                        "magnetic_variation_deg",
                    )?;
                    write!(out, ",{}", if v < 0.0 { 'W' } else { 'E' })?;
                }
                None => out.write_str(",")?,
            }
            write!(out, ",{}", if r.valid { 'A' } else { 'N' })?;
        }
        Sentence::Gsa(g) => {
            let fix = match g.fix {
                FixDimension::NoFix => 1,
                FixDimension::Fix2D => 2,
                FixDimension::Fix3D => 3,
            };
            write!(out, "{},{fix},", if g.automatic { 'A' } else { 'M' })?;
            for i in 0..GSA_MAX_PRNS {
                if let Some(prn) = g.prns().get(i) {
                    write!(out, "{prn:02}")?;
                }
                out.write_str(",")?;
            }
            write_f32(&mut out, g.pdop, 2, 0.0..=99.99, "pdop")?;
            out.write_str(",")?;
            write_f32(&mut out, g.hdop, 2, 0.0..=99.99, "hdop")?;
            out.write_str(",")?;
            write_f32(&mut out, g.vdop, 2, 0.0..=99.99, "vdop")?;
        }
    }
    finish(out)
}

/// Speed in knots (and, for VTG, `,N,` then km/h `,K`), three decimals.
fn write_speed(out: &mut SentenceBuf, m_s: Option<f32>, vtg: bool) -> Result<(), EncodeError> {
    let field = "speed_over_ground_m_s";
    match m_s {
        Some(v) => {
            check(v.is_finite() && (0.0..=10_000.0).contains(&v), field)?;
            let knots = f64::from(v) / KNOT_M_S;
            write!(out, "{knots:.3}")?;
            if vtg {
                write!(out, ",N,{:.3},K", f64::from(v) * 3.6)?;
            }
        }
        None if vtg => out.write_str(",N,,K")?,
        None => {}
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// A u-blox 6 epoch as it comes out of the UART (the LEA-6T defaults plus GN examples).
    const UBLOX: &[&str] = &[
        "$GPRMC,083559.00,A,4717.11437,N,00833.91522,E,0.004,77.52,091202,,,A*57",
        "$GPVTG,77.52,T,,M,0.004,N,0.008,K,A*06",
        "$GPGGA,092725.00,4717.11399,N,00833.91590,E,1,08,1.01,499.6,M,48.0,M,,*5B",
        "$GPGSA,A,3,23,29,07,08,09,18,26,28,,,,,1.94,1.18,1.54*0D",
        "$GPGSV,3,1,10,23,38,230,44,29,71,156,47,07,29,116,41,08,09,081,36*7F",
        "$GPGLL,4717.11364,N,00833.91565,E,092321.00,A,A*60",
    ];

    fn line(s: &str) -> Vec<u8> {
        let mut v = s.as_bytes().to_vec();
        v.extend_from_slice(b"\r\n");
        v
    }

    fn with_checksum(body: &str) -> String {
        format!("${body}*{:02X}", checksum(body.as_bytes()))
    }

    #[test]
    fn parses_ublox_gga() {
        let Sentence::Gga(g) = parse_sentence(UBLOX[2].as_bytes()).unwrap() else {
            panic!()
        };
        assert_eq!(g.talker, Talker::Gps);
        assert_eq!(g.utc_time, UtcTime::from_hms_ms(9, 27, 25, 0));
        assert!((g.lat_deg.unwrap() - (47.0 + 17.11399 / 60.0)).abs() < 1e-9);
        assert!((g.lon_deg.unwrap() - (8.0 + 33.91590 / 60.0)).abs() < 1e-9);
        assert_eq!(g.fix_quality, FixQuality::Gps);
        assert_eq!(g.satellites, Some(8));
        assert_eq!(g.hdop, Some(1.01));
        assert_eq!(g.alt_msl_m, Some(499.6));
        assert_eq!(g.geoid_separation_m, Some(48.0));
    }

    #[test]
    fn parses_ublox_vtg_rmc_gsa() {
        let Sentence::Vtg(v) = parse_sentence(UBLOX[1].as_bytes()).unwrap() else {
            panic!()
        };
        assert_eq!(v.course_true_deg, Some(77.52));
        let sog = v.speed_over_ground_m_s.unwrap();
        assert!((sog - 0.004 * 0.514_444).abs() < 1e-6, "{sog}");

        let Sentence::Rmc(r) = parse_sentence(UBLOX[0].as_bytes()).unwrap() else {
            panic!()
        };
        assert!(r.valid);
        assert_eq!(
            r.utc_date,
            Some(UtcDate {
                year: 2002,
                month: 12,
                day: 9
            })
        );
        assert_eq!(r.utc_time, UtcTime::from_hms_ms(8, 35, 59, 0));
        assert_eq!(r.course_true_deg, Some(77.52));

        let Sentence::Gsa(g) = parse_sentence(UBLOX[3].as_bytes()).unwrap() else {
            panic!()
        };
        assert!(g.automatic);
        assert_eq!(g.fix, FixDimension::Fix3D);
        assert_eq!(g.prns(), &[23, 29, 7, 8, 9, 18, 26, 28]);
        assert_eq!(
            (g.pdop, g.hdop, g.vdop),
            (Some(1.94), Some(1.18), Some(1.54))
        );
    }

    #[test]
    fn gn_and_gl_talkers() {
        let gga = with_checksum(
            "GNGGA,120000.20,3853.12345,S,00910.54321,W,2,14,0.72,112.3,M,51.2,M,,0000",
        );
        let Sentence::Gga(g) = parse_sentence(gga.as_bytes()).unwrap() else {
            panic!()
        };
        assert_eq!(g.talker, Talker::Combined);
        assert!(g.lat_deg.unwrap() < -38.0 && g.lon_deg.unwrap() < -9.0);
        assert_eq!(g.fix_quality, FixQuality::DGps);
        assert_eq!(g.utc_time, UtcTime::from_hms_ms(12, 0, 0, 200));
        let vtg = with_checksum("GLVTG,,T,,M,,N,,K,N");
        let Sentence::Vtg(v) = parse_sentence(vtg.as_bytes()).unwrap() else {
            panic!()
        };
        assert_eq!(v.talker, Talker::Glonass);
        assert_eq!((v.course_true_deg, v.speed_over_ground_m_s), (None, None));
    }

    #[test]
    fn no_fix_gga_from_a_cold_ublox() {
        let s = with_checksum("GPGGA,,,,,,0,00,99.99,,,,,,");
        let Sentence::Gga(g) = parse_sentence(s.as_bytes()).unwrap() else {
            panic!()
        };
        assert_eq!(g.fix_quality, FixQuality::Invalid);
        assert_eq!((g.lat_deg, g.utc_time, g.alt_msl_m), (None, None, None));
        assert_eq!(g.hdop, Some(99.99));
    }

    #[test]
    fn bad_sentences_give_the_right_error() {
        let bad_sum = UBLOX[2].replace("*5B", "*5C");
        assert_eq!(
            parse_sentence(bad_sum.as_bytes()),
            Err(NmeaError::ChecksumMismatch {
                computed: 0x5B,
                found: 0x5C
            })
        );
        let no_sum = &UBLOX[2][..UBLOX[2].len() - 3];
        assert_eq!(
            parse_sentence(no_sum.as_bytes()),
            Err(NmeaError::MissingChecksum)
        );
        assert_eq!(
            parse_sentence(b"$GPVTG,77.52,T,,M,0.004,N,0.008,K,A*0G"),
            Err(NmeaError::BadChecksumField)
        );
        assert_eq!(
            parse_sentence(with_checksum("XXGGA,1,2").as_bytes()),
            Err(NmeaError::UnknownTalker { talker: *b"XX" })
        );
        assert_eq!(
            parse_sentence(with_checksum("GPGGA").as_bytes()),
            Err(NmeaError::BadHeader)
        );
        assert!(matches!(
            parse_sentence(with_checksum("GPGGA,garbage,x,y").as_bytes()),
            Err(NmeaError::Malformed {
                kind: SentenceKind::Gga,
                ..
            })
        ));
        assert_eq!(parse_sentence(UBLOX[4].as_bytes()), Err(NmeaError::Ignored));
        assert_eq!(
            parse_sentence(with_checksum("PUBX,00,081350.00").as_bytes()),
            Err(NmeaError::Ignored)
        );
        assert_eq!(
            parse_sentence(b"$GPGGA,\x01*00"),
            Err(NmeaError::BadByte { byte: 1 })
        );
        assert_eq!(
            parse_sentence(&[b'A'; 200]),
            Err(NmeaError::TooLong {
                max: MAX_SENTENCE_LEN
            })
        );
    }

    #[test]
    fn stream_with_garbage_truncation_and_bad_checksums() {
        let mut bytes = b"\x00\xffjunk".to_vec();
        bytes.extend(line(UBLOX[1]));
        bytes.extend_from_slice(b"$GPGGA,0927"); // cut by the next '$'
        bytes.extend(line(UBLOX[2]));
        bytes.extend(line(&UBLOX[2].replace("*5B", "*00")));
        bytes.extend(line(UBLOX[4])); // GSV: ignored
        bytes.extend_from_slice(b"$GPVTG,1\x80,2\r\n"); // non-ASCII inside
        bytes.extend_from_slice(&[b'$'; 1]);
        bytes.extend_from_slice(&[b'7'; 150]); // overlong
        bytes.extend_from_slice(b"\r\n");
        bytes.extend(line(UBLOX[0]));
        for chunk in [1, 2, 3, 7, 64, bytes.len()] {
            let mut p = NmeaParser::new();
            let mut kinds = Vec::new();
            for part in bytes.chunks(chunk) {
                for r in p.feed(part) {
                    kinds.push(r.map(|s| s.kind()));
                }
            }
            assert_eq!(
                kinds,
                [
                    Ok(SentenceKind::Vtg),
                    Err(NmeaError::Truncated { len: 11 }),
                    Ok(SentenceKind::Gga),
                    Err(NmeaError::ChecksumMismatch {
                        computed: 0x5B,
                        found: 0
                    }),
                    Err(NmeaError::BadByte { byte: 0x80 }),
                    Err(NmeaError::TooLong {
                        max: MAX_SENTENCE_LEN
                    }),
                    Ok(SentenceKind::Rmc),
                ],
                "chunk size {chunk}"
            );
            let s = p.stats();
            assert_eq!(s.sentences_ok, 3);
            assert_eq!(s.ignored, 1);
            assert_eq!(s.bad_sentences(), 4);
            assert_eq!(
                (s.truncated, s.checksum_mismatch, s.bad_byte, s.too_long),
                (1, 1, 1, 1)
            );
            // "\0\xffjunk" before the first '$', and the bytes after the bad byte and the
            // overlong part, up to their line ends.
            assert!(s.garbage_bytes >= 6, "{s:?}");
        }
    }

    #[test]
    fn dropping_feed_early_loses_nothing() {
        let mut bytes = line(UBLOX[1]);
        bytes.extend(line(UBLOX[2]));
        let mut p = NmeaParser::new();
        assert!(p.feed(&bytes).next().unwrap().is_ok());
        assert_eq!(p.stats().sentences_ok, 2);
    }

    fn sentences(lines: &[String]) -> Vec<Sentence> {
        lines
            .iter()
            .map(|l| parse_sentence(l.as_bytes()).unwrap())
            .collect()
    }

    fn gga_at(t: &str) -> String {
        with_checksum(&format!(
            "GPGGA,{t},4717.11399,N,00833.91590,E,1,08,1.01,499.6,M,48.0,M,,"
        ))
    }

    fn vtg(speed_kn: f32) -> String {
        with_checksum(&format!("GPVTG,90.00,T,,M,{speed_kn:.3},N,,K,A"))
    }

    #[test]
    fn aggregates_vtg_then_gga_as_on_the_head() {
        let input = sentences(&[
            vtg(1.0),
            gga_at("000000.00"),
            vtg(2.0),
            gga_at("000000.20"),
            vtg(3.0),
            gga_at("000000.40"),
        ]);
        let mut agg = GpsAggregator::new();
        let out: Vec<GpsSolution> = input.iter().filter_map(|s| agg.push(s)).collect();
        assert_eq!(out.len(), 3);
        for (i, sol) in out.iter().enumerate() {
            assert_eq!(sol.epoch, i as u32 + 1);
            assert_eq!(sol.utc_time, UtcTime::from_ms_of_day(200 * i as u32));
            let kn = sol.speed_over_ground_m_s.unwrap() / 0.514_444;
            assert!((kn - (i as f32 + 1.0)).abs() < 1e-3);
            assert_eq!(sol.course_deg, Some(90.0));
            assert!((sol.course_rad().unwrap() - std::f32::consts::FRAC_PI_2).abs() < 1e-6);
            assert!(sol.has_fix());
            assert_eq!(sol.alt_msl_m, Some(499.6));
            assert_eq!(sol.satellites, Some(8));
        }
    }

    #[test]
    fn aggregates_ublox_default_order_with_gsa_and_date() {
        let rmc = |t: &str, kn: f32| {
            with_checksum(&format!(
                "GNRMC,{t},A,4717.11437,N,00833.91522,E,{kn:.3},77.52,091202,,,A"
            ))
        };
        let gsa = with_checksum("GNGSA,A,3,23,29,07,08,09,18,26,28,,,,,1.94,1.18,1.54");
        let input = sentences(&[
            rmc("101010.00", 5.0),
            vtg(5.0),
            gga_at("101010.00"),
            gsa.clone(),
            rmc("101010.20", 6.0),
            vtg(6.0),
            gga_at("101010.20"),
            gsa,
        ]);
        let mut agg = GpsAggregator::new();
        let out: Vec<GpsSolution> = input.iter().filter_map(|s| agg.push(s)).collect();
        assert_eq!(out.len(), 2);
        assert_eq!(
            out[0].utc_date,
            Some(UtcDate {
                year: 2002,
                month: 12,
                day: 9
            })
        );
        assert_eq!(
            out[0].pdop, None,
            "first GSA comes after the first epoch's GGA"
        );
        assert_eq!(out[1].pdop, Some(1.94));
        assert_eq!(out[1].fix_dimension, Some(FixDimension::Fix3D));
    }

    #[test]
    fn a_lost_vtg_does_not_shift_later_epochs() {
        let input = sentences(&[
            vtg(1.0),
            gga_at("000000.00"),
            // VTG of epoch 2 lost.
            gga_at("000000.20"),
            vtg(3.0),
            gga_at("000000.40"),
            vtg(4.0),
            gga_at("000000.60"),
        ]);
        let mut agg = GpsAggregator::new();
        let out: Vec<GpsSolution> = input.iter().filter_map(|s| agg.push(s)).collect();
        let summary: Vec<(u32, Option<i32>)> = out
            .iter()
            .map(|s| {
                (
                    s.utc_time.unwrap().ms_of_day(),
                    s.speed_over_ground_m_s
                        .map(|v| (v / 0.514_444).round() as i32),
                )
            })
            .collect();
        assert_eq!(
            summary,
            [(0, Some(1)), (200, None), (400, Some(3)), (600, Some(4))]
        );
    }

    #[test]
    fn sample_for_cycle_flags_new_epochs_once() {
        let mut agg = GpsAggregator::new();
        assert!(agg.sample_for_cycle().is_none());
        for s in sentences(&[vtg(1.0), gga_at("000000.00")]) {
            agg.push(&s);
        }
        assert!(agg.sample_for_cycle().unwrap().1);
        assert!(!agg.sample_for_cycle().unwrap().1);
        assert!(!agg.sample_for_cycle().unwrap().1);
        for s in sentences(&[vtg(1.0), gga_at("000000.20")]) {
            agg.push(&s);
        }
        let (sol, new) = agg.sample_for_cycle().unwrap();
        assert!(new);
        assert_eq!(sol.epoch, 2);
    }

    #[test]
    fn solution_fills_the_frame_gps_block() {
        let input = sentences(&[vtg(10.0), gga_at("092725.00")]);
        let mut agg = GpsAggregator::new();
        let sol = input.iter().filter_map(|s| agg.push(s)).next().unwrap();
        let f = sol.to_frame(true);
        assert_eq!(f.utc_ms, Some(((9 * 60 + 27) * 60 + 25) * 1000));
        assert_eq!(f.lat_e7, 472_852_332); // 47° 17.11399'
        assert_eq!(f.lon_e7, 85_652_650); // 8° 33.91590'
        assert_eq!(f.alt_msl_mm, 499_600);
        assert_eq!(
            (f.fix_quality, f.satellites, f.hdop_x100),
            (1, 8, Some(101))
        );
        assert_eq!(f.sog_cm_s, 514); // 10 kn
        assert_eq!(f.course_cdeg, 9000);
        assert!(f.new_this_cycle && f.gga_valid && f.vtg_valid);
        let empty = GpsSolution::default().to_frame(false);
        assert!(!empty.gga_valid && !empty.vtg_valid && !empty.new_this_cycle);
        assert_eq!(
            (empty.lat_e7, empty.utc_ms, empty.hdop_x100),
            (0, None, None)
        );
        let wild = GpsSolution {
            speed_over_ground_m_s: Some(1e9),
            course_deg: Some(359.999),
            alt_msl_m: Some(f32::NAN),
            ..GpsSolution::default()
        }
        .to_frame(false);
        assert_eq!(
            (wild.sog_cm_s, wild.course_cdeg, wild.alt_msl_mm),
            (u16::MAX, 0, 0)
        );
    }

    #[test]
    fn reader_end_to_end() {
        let mut bytes = Vec::new();
        for l in [vtg(2.0), gga_at("235959.80"), vtg(2.0), gga_at("000000.00")] {
            bytes.extend(line(&l));
        }
        let mut r = GpsReader::new();
        let mut got = Vec::new();
        for chunk in bytes.chunks(5) {
            r.push(chunk, |s| got.push(s));
        }
        assert_eq!(got.len(), 2);
        assert_eq!(got[0].utc_time.unwrap().to_string(), "23:59:59.800Z");
    }

    #[test]
    fn encodes_like_a_ublox() {
        // Parse a real sentence and print it back byte for byte.
        for s in [UBLOX[1], UBLOX[2], UBLOX[3]] {
            let parsed = parse_sentence(s.as_bytes()).unwrap();
            let enc = encode(&parsed).unwrap();
            let expect = match parsed {
                // Our VTG always includes km/h, computed from the knots.
                Sentence::Vtg(_) => "$GPVTG,77.52,T,,M,0.004,N,0.007,K,A".to_owned(),
                _ => s[..s.len() - 3].to_owned(),
            };
            let got = enc.as_str();
            assert_eq!(&got[..got.len() - 5], expect);
            assert!(got.ends_with("\r\n"));
            assert!(parse_sentence(enc.as_bytes()).is_ok(), "{got}");
        }
        let rmc = parse_sentence(UBLOX[0].as_bytes()).unwrap();
        let enc = encode(&rmc).unwrap();
        assert_eq!(parse_sentence(enc.as_bytes()).unwrap(), rmc);
    }

    #[test]
    fn encoder_rejects_out_of_range() {
        let base = Gga {
            talker: Talker::Gps,
            utc_time: None,
            lat_deg: Some(91.0),
            lon_deg: Some(0.0),
            fix_quality: FixQuality::Gps,
            satellites: Some(5),
            hdop: None,
            alt_msl_m: None,
            geoid_separation_m: None,
        };
        assert_eq!(
            encode(&Sentence::Gga(base)).unwrap_err(),
            EncodeError::OutOfRange { field: "lat_deg" }
        );
        let nan_alt = Gga {
            lat_deg: Some(1.0),
            alt_msl_m: Some(f32::NAN),
            ..base
        };
        assert_eq!(
            encode(&Sentence::Gga(nan_alt)).unwrap_err(),
            EncodeError::OutOfRange { field: "alt_msl_m" }
        );
        let v = Vtg {
            talker: Talker::Gps,
            course_true_deg: Some(10.0),
            speed_over_ground_m_s: Some(-1.0),
        };
        assert_eq!(
            encode(&Sentence::Vtg(v)).unwrap_err(),
            EncodeError::OutOfRange {
                field: "speed_over_ground_m_s"
            }
        );
    }

    #[test]
    fn minute_rounding_carries_into_degrees() {
        let g = Gga {
            talker: Talker::Gps,
            utc_time: UtcTime::from_hms_ms(1, 2, 3, 456),
            lat_deg: Some(10.999_999_999),
            lon_deg: Some(-0.000_000_01),
            fix_quality: FixQuality::Gps,
            satellites: Some(7),
            hdop: Some(0.9),
            alt_msl_m: Some(-12.34),
            geoid_separation_m: Some(50.0),
        };
        let enc = encode(&Sentence::Gga(g)).unwrap();
        assert!(
            enc.as_str().starts_with(
                "$GPGGA,010203.45,1100.00000,N,00000.00000,W,1,07,0.90,-12.3,M,50.0,M,,*"
            ),
            "{}",
            enc.as_str()
        );
    }

    fn arb_time() -> impl Strategy<Value = Option<UtcTime>> {
        proptest::option::of((0u32..86_400_000).prop_map(|ms| UtcTime::from_ms_of_day(ms).unwrap()))
    }

    fn arb_talker() -> impl Strategy<Value = Talker> {
        prop_oneof![
            Just(Talker::Gps),
            Just(Talker::Glonass),
            Just(Talker::Galileo),
            Just(Talker::Beidou),
            Just(Talker::Combined)
        ]
    }

    fn arb_gga() -> impl Strategy<Value = Gga> {
        (
            arb_talker(),
            arb_time(),
            proptest::option::of((-90.0f64..=90.0, -180.0f64..=180.0)),
            0u8..=8,
            proptest::option::of(0u8..=99),
            proptest::option::of(0.0f32..99.0),
            proptest::option::of(-400.0f32..20_000.0),
            proptest::option::of(-100.0f32..100.0),
        )
            .prop_map(
                |(talker, utc_time, pos, q, satellites, hdop, alt, geoid)| Gga {
                    talker,
                    utc_time,
                    lat_deg: pos.map(|p| p.0),
                    lon_deg: pos.map(|p| p.1),
                    fix_quality: FixQuality::from_u8(q).unwrap(),
                    satellites,
                    hdop,
                    alt_msl_m: alt,
                    geoid_separation_m: geoid,
                },
            )
    }

    fn close(a: Option<f32>, b: Option<f32>, tol: f32) -> bool {
        match (a, b) {
            (Some(a), Some(b)) => (a - b).abs() <= tol,
            (None, None) => true,
            _ => false,
        }
    }

    proptest! {
        #[test]
        fn gga_encode_parse_round_trip(g in arb_gga()) {
            let enc = encode(&Sentence::Gga(g)).unwrap();
            let back = parse_sentence(enc.as_bytes());
            let Ok(Sentence::Gga(b)) = back else {
                return Err(TestCaseError::fail(format!("{:?} -> {back:?}", enc)));
            };
            prop_assert_eq!(b.talker, g.talker);
            prop_assert_eq!(b.fix_quality, g.fix_quality);
            prop_assert_eq!(b.satellites, g.satellites);
            match (g.utc_time, b.utc_time) {
                (Some(a), Some(b)) => prop_assert!(a.ms_of_day() - b.ms_of_day() < 10),
                (a, b) => prop_assert_eq!(a, b),
            }
            match (g.lat_deg, b.lat_deg, g.lon_deg, b.lon_deg) {
                (Some(la), Some(lb), Some(oa), Some(ob)) => {
                    // 0.5e-5 minute of rounding, plus f64 slack.
                    prop_assert!((la - lb).abs() < 1e-7 && (oa - ob).abs() < 1e-7);
                }
                (None, None, None, None) => {}
                other => return Err(TestCaseError::fail(format!("{other:?}"))),
            }
            prop_assert!(close(g.hdop, b.hdop, 0.0051));
            prop_assert!(close(g.alt_msl_m, b.alt_msl_m, 0.051));
            prop_assert!(close(g.geoid_separation_m, b.geoid_separation_m, 0.051));
        }

        #[test]
        fn vtg_encode_parse_round_trip(
            talker in arb_talker(),
            course in proptest::option::of(0.0f32..360.0),
            speed in proptest::option::of(0.0f32..500.0),
        ) {
            let v = Vtg { talker, course_true_deg: course, speed_over_ground_m_s: speed };
            let enc = encode(&Sentence::Vtg(v)).unwrap();
            let Ok(Sentence::Vtg(b)) = parse_sentence(enc.as_bytes()) else {
                return Err(TestCaseError::fail(format!("{enc:?}")));
            };
            prop_assert!(close(v.course_true_deg, b.course_true_deg, 0.0051));
            // 0.0005 kn of rounding = 0.26 mm/s.
            prop_assert!(close(v.speed_over_ground_m_s, b.speed_over_ground_m_s, 3e-4 + speed.unwrap_or(0.0) * 1e-6));
        }

        #[test]
        fn parser_never_panics_and_counts_every_line(bytes in proptest::collection::vec(any::<u8>(), 0..600)) {
            let mut p = NmeaParser::new();
            let n = p.feed(&bytes).count() as u64;
            let s = p.stats();
            prop_assert_eq!(n, s.sentences_ok + s.bad_sentences());
        }
    }
}
