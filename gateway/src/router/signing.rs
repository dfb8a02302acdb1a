//! MAVLink 2 message signing (spec: <https://mavlink.io/en/guide/message_signing.html>).
//!
//! A signed frame has incompatibility flag 0x01 and 13 more bytes after its CRC: the link id
//! (1), a timestamp (6, little-endian, 10 µs units since 2015-01-01 00:00:00 UTC) and the
//! signature, the first 6 bytes of SHA-256(key ‖ frame from its start marker to its CRC ‖ link
//! id ‖ timestamp). The CRC is computed over the header with the flag set, so it changes too.
//!
//! [`Signer`] holds the gateway's one 32-byte key and its timestamps:
//! - **Outgoing** ([`Signer::sign_in_place`]): every signed frame gets a timestamp strictly
//!   greater than the last one used, and at least the clock's; the last one is written to the
//!   timestamp file now and then ([`Signer::persist_if_due`]) and when the signer is dropped,
//!   and the next start begins after it, so timestamps never go back even if the clock does.
//!   The GPS time moves it up too ([`Signer::adopt_gps_time`]).
//! - **Incoming** ([`Signer::verify`]): per (link id, system, component) stream the last
//!   accepted timestamp is kept; a frame whose timestamp is not newer is a replay, a new stream
//!   more than a minute behind our time is stale; both are rejected, as is a bad signature.
//!   An accepted timestamp ahead of ours moves ours up (the spec's clock adoption).
//! - **Key** from a file ([`SigningKey::from_file`]): exactly 32 raw bytes, or 64 hexadecimal
//!   digits (surrounding whitespace ignored). SETUP_SIGNING replaces it
//!   ([`Signer::install_key`], only over a secure endpoint, decided by the router) and writes
//!   it back to the file (mode 0600) as hex. The key is never printed: [`SigningKey`]'s
//!   `Debug` shows only that it exists.
//!
//! Which messages need a signature is [`needs_signature`]: everything that commands
//! (commands, modes, parameter writes, mission writes, actuators and manual control,
//! FTP, home and origin, stream rates, log downloads and erasure). RADIO_STATUS, which a radio
//! injects unsigned, and read-only traffic (heartbeats, parameter and mission reads, the log
//! list) pass unsigned.

use std::collections::HashMap;
use std::fmt;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use sha2::{Digest, Sha256};

/// Bytes a signature adds to a frame.
pub const SIGNATURE_LEN: usize = 13;

/// The signing epoch, 2015-01-01 00:00:00 UTC, in seconds since the Unix epoch.
pub const EPOCH_2015_UNIX_S: u64 = 1_420_070_400;

/// A new stream may be this far behind our timestamp, 10 µs units (one minute, as the spec).
const NEW_STREAM_SLACK: u64 = 60 * 100_000;

/// The timestamp file is rewritten at most this often.
const PERSIST_EVERY: Duration = Duration::from_secs(10);
/// The largest timestamp (48 bits).
const MAX_TIMESTAMP: u64 = 0xFFFF_FFFF_FFFF;
/// GPS times from here on are refused (2100-01-01), s since the Unix epoch.
const LATEST_GPS_UNIX_S: u64 = 4_102_444_800;

/// Incompatibility flag of a signed frame.
const IFLAG_SIGNED: u8 = 0x01;

/// Message ids that command the vehicle (see the module docs).
const COMMANDING_IDS: &[u32] = &[
    5,   // CHANGE_OPERATOR_CONTROL
    11,  // SET_MODE
    23,  // PARAM_SET
    38,  // MISSION_WRITE_PARTIAL_LIST
    39,  // MISSION_ITEM
    41,  // MISSION_SET_CURRENT
    44,  // MISSION_COUNT
    45,  // MISSION_CLEAR_ALL
    48,  // SET_GPS_GLOBAL_ORIGIN
    66,  // REQUEST_DATA_STREAM
    69,  // MANUAL_CONTROL
    70,  // RC_CHANNELS_OVERRIDE
    73,  // MISSION_ITEM_INT
    75,  // COMMAND_INT
    76,  // COMMAND_LONG
    82,  // SET_ATTITUDE_TARGET
    84,  // SET_POSITION_TARGET_LOCAL_NED
    86,  // SET_POSITION_TARGET_GLOBAL_INT
    110, // FILE_TRANSFER_PROTOCOL
    119, // LOG_REQUEST_DATA (a download takes 40 % of a radio for minutes)
    121, // LOG_ERASE
    139, // SET_ACTUATOR_CONTROL_TARGET
    243, // SET_HOME_POSITION
    256, // SETUP_SIGNING
    323, // PARAM_EXT_SET
];

/// How an endpoint treats signing (`signing = "off" | "sign" | "require"` in its config).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SigningMode {
    /// Nothing signed, nothing checked.
    #[default]
    Off,
    /// The vehicle's own messages signed; signed incoming frames checked (bad ones
    /// rejected), unsigned ones accepted.
    Sign,
    /// As `Sign`, and unsigned frames that command ([`needs_signature`]) rejected.
    Require,
}

/// The signer shared by the router and the endpoint tasks that finalise frames themselves
/// (radios); `None` until a key file is configured or SETUP_SIGNING installs a key.
pub type SharedSigner = std::sync::Arc<std::sync::Mutex<Option<Signer>>>;

/// Locks a [`SharedSigner`] (a poisoned lock is used as it is: the signer holds no invariant
/// a panic elsewhere could break).
pub fn lock(signer: &SharedSigner) -> std::sync::MutexGuard<'_, Option<Signer>> {
    signer
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// SETUP_SIGNING's message id.
pub const MSG_ID_SETUP_SIGNING: u32 = 256;

/// Whether message `msg_id` must be signed on an endpoint that requires signing.
pub fn needs_signature(msg_id: u32) -> bool {
    COMMANDING_IDS.contains(&msg_id)
}

/// Whether a whole frame is a signed MAVLink 2 frame.
pub fn is_signed(frame: &[u8]) -> bool {
    frame.len() > 2 && frame[0] == 0xFD && frame[2] & IFLAG_SIGNED != 0
}

/// The signing key: 32 secret bytes. `Debug` and `Display` never show them.
#[derive(Clone, PartialEq, Eq)]
pub struct SigningKey([u8; 32]);

impl fmt::Debug for SigningKey {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("SigningKey(<secret>)")
    }
}

impl SigningKey {
    /// A key from its bytes.
    pub fn new(bytes: [u8; 32]) -> Self {
        Self(bytes)
    }

    /// Parses a key file's contents: exactly 32 raw bytes, or 64 hexadecimal digits with
    /// optional surrounding whitespace.
    ///
    /// # Errors
    /// [`SigningError::BadKey`] describing the problem (never the contents).
    pub fn parse(data: &[u8], path: &Path) -> Result<Self, SigningError> {
        let bad = |why: String| SigningError::BadKey {
            path: path.to_owned(),
            why,
        };
        let text = std::str::from_utf8(data).ok().map(str::trim);
        if let Some(hex) = text.filter(|t| t.len() == 64) {
            let mut key = [0u8; 32];
            for (i, pair) in hex.as_bytes().chunks(2).enumerate() {
                let digit = |c: u8| (c as char).to_digit(16);
                match (digit(pair[0]), digit(pair[1])) {
                    (Some(h), Some(l)) => key[i] = (h * 16 + l) as u8,
                    _ => return Err(bad("64 characters but not all hexadecimal digits".into())),
                }
            }
            return Ok(Self(key));
        }
        if data.len() == 32 {
            let mut key = [0u8; 32];
            key.copy_from_slice(data);
            return Ok(Self(key));
        }
        Err(bad(format!(
            "expected 32 raw bytes or 64 hexadecimal digits, found {} bytes",
            data.len()
        )))
    }

    /// Reads a key file ([`SigningKey::parse`]).
    ///
    /// # Errors
    /// [`SigningError::Io`] if it cannot be read, [`SigningError::BadKey`] if it is not a key.
    pub fn from_file(path: &Path) -> Result<Self, SigningError> {
        let data = std::fs::read(path).map_err(|source| SigningError::Io {
            path: path.to_owned(),
            source,
        })?;
        Self::parse(&data, path)
    }

    fn to_hex(&self) -> String {
        self.0.iter().map(|b| format!("{b:02x}")).collect()
    }
}

/// Why signing could not be set up or a file not written.
#[derive(Debug, thiserror::Error)]
pub enum SigningError {
    /// A key or timestamp file could not be read or written.
    #[error("signing file {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating system's error.
        #[source]
        source: std::io::Error,
    },
    /// The key file does not hold a key.
    #[error("signing key file {path}: {why}")]
    BadKey {
        /// The file.
        path: PathBuf,
        /// What is wrong (never the contents).
        why: String,
    },
}

/// Why an incoming frame was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Rejection {
    /// Unsigned, but the message commands and the endpoint requires signing.
    Unsigned,
    /// The signature does not match (wrong key or altered frame).
    BadSignature,
    /// The timestamp is not newer than the last one of its stream: a replay.
    Replayed,
    /// A new stream whose timestamp is more than a minute behind ours.
    Stale,
    /// SETUP_SIGNING over an endpoint not marked secure.
    InsecureSetup,
}

impl fmt::Display for Rejection {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::Unsigned => "unsigned command on an endpoint that requires signing",
            Self::BadSignature => "bad signature",
            Self::Replayed => "replayed signed packet (timestamp not newer than its stream's)",
            Self::Stale => "stale signed packet (new stream over a minute behind)",
            Self::InsecureSetup => "SETUP_SIGNING over an endpoint not marked secure",
        })
    }
}

/// The current time as a signing timestamp: 10 µs units since 2015-01-01 00:00:00 UTC (0
/// if the clock is before that).
pub fn timestamp_of(t: SystemTime) -> u64 {
    let us = t
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_micros())
        .saturating_sub(u128::from(EPOCH_2015_UNIX_S) * 1_000_000);
    u64::try_from(us / 10).unwrap_or(u64::MAX) & 0xFFFF_FFFF_FFFF
}

/// Where the key and the timestamps live.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SignerFiles {
    /// The key file (read at start, written by SETUP_SIGNING); `None`: a key installed by
    /// SETUP_SIGNING lives in memory only.
    pub key: Option<PathBuf>,
    /// The timestamp file; `None`: timestamps start from the clock at every start.
    pub timestamp: Option<PathBuf>,
}

/// The gateway's key and signing timestamps (see the module docs).
#[derive(Debug)]
pub struct Signer {
    key: Option<SigningKey>,
    files: SignerFiles,
    /// The last timestamp used or adopted.
    timestamp: u64,
    persisted: u64,
    persisted_at: Option<Instant>,
    /// The last write of the timestamp file failed (reported once until one succeeds).
    persist_failing: bool,
    /// An implausible GPS time was refused (reported once).
    gps_time_refused: bool,
    /// Per stream (link id, system, component): its last timestamp, and ours when it came.
    streams: HashMap<(u8, u8, u8), (u64, u64)>,
}

impl Signer {
    /// A signer with `key` (or none yet) whose timestamps start after `stored` and no earlier
    /// than `now`.
    pub fn new(key: Option<SigningKey>, files: SignerFiles, stored: u64, now: u64) -> Self {
        let timestamp = stored.max(now);
        Self {
            key,
            files,
            timestamp,
            persisted: stored,
            persisted_at: None,
            persist_failing: false,
            gps_time_refused: false,
            streams: HashMap::new(),
        }
    }

    /// Loads the key (if its file exists) and the last timestamp (if its file exists). A
    /// timestamp file that does not hold a 48-bit number (cut short by a power loss, say) is
    /// reported and the timestamps start from the clock, as without one.
    ///
    /// # Errors
    /// [`SigningError`] if a file exists but cannot be read, or the key file does not hold a
    /// key.
    pub fn load(files: SignerFiles) -> Result<Self, SigningError> {
        let key = match &files.key {
            Some(p) if p.exists() => Some(SigningKey::from_file(p)?),
            _ => None,
        };
        let stored = match &files.timestamp {
            Some(p) if p.exists() => {
                let text = std::fs::read_to_string(p).map_err(|source| SigningError::Io {
                    path: p.clone(),
                    source,
                })?;
                match text.trim().parse::<u64>() {
                    Ok(t) if t <= MAX_TIMESTAMP => t,
                    _ => {
                        tracing::warn!(
                            path = %p.display(),
                            "signing timestamp file does not hold a 48-bit number of 10 µs \
                             units since 2015: timestamps start from the clock"
                        );
                        0
                    }
                }
            }
            _ => 0,
        };
        let mut s = Self::new(key, files, stored, timestamp_of(SystemTime::now()));
        // Start strictly after what an earlier run may have used.
        s.timestamp = s.timestamp.max(stored.saturating_add(1));
        Ok(s)
    }

    /// A key is present (signing is active).
    pub fn has_key(&self) -> bool {
        self.key.is_some()
    }

    /// The last timestamp used or adopted, 10 µs units since 2015.
    pub fn timestamp(&self) -> u64 {
        self.timestamp
    }

    /// Replaces the key (SETUP_SIGNING), moves the timestamp up to `initial_timestamp` if it
    /// is ahead, forgets the streams seen under the old key and writes the key file.
    ///
    /// # Errors
    /// [`SigningError::Io`] if the key file cannot be written (the key is installed anyway).
    pub fn install_key(
        &mut self,
        key: SigningKey,
        initial_timestamp: u64,
    ) -> Result<(), SigningError> {
        self.timestamp = self.timestamp.max(initial_timestamp & 0xFFFF_FFFF_FFFF);
        self.streams.clear();
        let hex = key.to_hex();
        self.key = Some(key);
        if let Some(path) = &self.files.key {
            write_private(path, format!("{hex}\n").as_bytes()).map_err(|source| {
                SigningError::Io {
                    path: path.clone(),
                    source,
                }
            })?;
        }
        Ok(())
    }

    /// The GPS's UTC (µs since the Unix epoch, from a 3-D fix): the timestamp moves up to it
    /// if it is ahead, as the spec asks (the max of the stored value, the clock and GPS time).
    /// A companion computer without a real-time clock or network time starts from the stored
    /// value after a power cut, possibly long behind; ground stations would refuse its signed
    /// frames as a new stream more than a minute behind theirs until one of their own signed
    /// frames moved ours up. Returns how far it moved, in timestamp units (10 µs).
    ///
    /// A GPS time before 2015 or after 2100 (a receiver's garbage week) is refused, reported
    /// once, and moves nothing: it would push the timestamps ahead for good.
    pub fn adopt_gps_time(&mut self, unix_us: u64) -> u64 {
        let unix_s = unix_us / 1_000_000;
        if !(EPOCH_2015_UNIX_S..LATEST_GPS_UNIX_S).contains(&unix_s) {
            if !std::mem::replace(&mut self.gps_time_refused, true) {
                tracing::warn!(unix_s, "implausible GPS time not adopted for signing");
            }
            return 0;
        }
        let ts = timestamp_of(UNIX_EPOCH + std::time::Duration::from_micros(unix_us));
        let ahead = ts.saturating_sub(self.timestamp);
        self.timestamp = self.timestamp.max(ts);
        ahead
    }

    fn next_timestamp(&mut self, now: u64) -> u64 {
        self.timestamp = (self.timestamp + 1).max(now) & 0xFFFF_FFFF_FFFF;
        self.timestamp
    }

    /// Signs the unsigned MAVLink 2 frame at the end of `buf` (starting at `start`) in
    /// place: sets the signed flag, recomputes the CRC with `extra_crc` and appends link id,
    /// timestamp and signature. Does nothing without a key or if the frame is not an
    /// unsigned v2 frame.
    pub fn sign_in_place(
        &mut self,
        buf: &mut bytes::BytesMut,
        start: usize,
        extra_crc: u8,
        link_id: u8,
        now: u64,
    ) {
        let Some(key) = self.key.clone() else { return };
        let frame = &buf[start..];
        if frame.len() < 12 || frame[0] != 0xFD || frame[2] & IFLAG_SIGNED != 0 {
            return;
        }
        let crc_at = 10 + usize::from(frame[1]);
        if frame.len() != crc_at + 2 {
            return;
        }
        let ts = self.next_timestamp(now);
        let frame = &mut buf[start..];
        frame[2] |= IFLAG_SIGNED;
        let crc = mavlink::calculate_crc(&frame[1..crc_at], extra_crc);
        frame[crc_at..crc_at + 2].copy_from_slice(&crc.to_le_bytes());
        buf.extend_from_slice(&[link_id]);
        buf.extend_from_slice(&ts.to_le_bytes()[..6]);
        let signature = signature(&key, &buf[start..]);
        buf.extend_from_slice(&signature);
    }

    /// Checks a signed frame's signature and timestamp (see the module docs); on success
    /// its stream's timestamp is recorded.
    ///
    /// # Errors
    /// The [`Rejection`]; [`Rejection::BadSignature`] also without a key.
    pub fn verify(&mut self, frame: &[u8]) -> Result<(), Rejection> {
        let Some(key) = &self.key else {
            return Err(Rejection::BadSignature);
        };
        if !is_signed(frame) || frame.len() < 12 + SIGNATURE_LEN {
            return Err(Rejection::BadSignature);
        }
        let n = frame.len();
        let link_id = frame[n - 13];
        let mut ts = [0u8; 8];
        ts[..6].copy_from_slice(&frame[n - 12..n - 6]);
        let ts = u64::from_le_bytes(ts);
        if signature(key, &frame[..n - 6]) != frame[n - 6..] {
            return Err(Rejection::BadSignature);
        }
        let stream = (link_id, frame[5], frame[6]);
        match self.streams.get(&stream) {
            Some(&(last, _)) if ts <= last => return Err(Rejection::Replayed),
            None if ts.saturating_add(NEW_STREAM_SLACK) < self.timestamp => {
                return Err(Rejection::Stale);
            }
            _ => {}
        }
        self.timestamp = self.timestamp.max(ts);
        self.streams.insert(stream, (ts, self.timestamp));
        Ok(())
    }

    /// Forgets the streams silent for a minute of our time whose last timestamp is more than
    /// a minute behind ours. That is safe: a frame of such a stream, replayed or not, is a new
    /// stream's and more than a minute behind, so [`Rejection::Stale`]. A stream still
    /// sending is kept however far its clock lags. It keeps the table to the streams of the
    /// last minute, however many link ids and senders a key holder uses.
    pub fn forget_stale_streams(&mut self) {
        let now = self.timestamp;
        let recent = |t: u64| t.saturating_add(NEW_STREAM_SLACK) >= now;
        self.streams
            .retain(|_, &mut (last, seen)| recent(last) || recent(seen));
    }

    /// Writes the timestamp file if it changed and 10 s have passed since the last write.
    ///
    /// A failure is returned once, then retried every 10 s without being returned again
    /// until a write succeeds (which is logged).
    ///
    /// # Errors
    /// [`SigningError::Io`] if the file cannot be written (the first failure of a run).
    pub fn persist_if_due(&mut self) -> Result<(), SigningError> {
        if self
            .persisted_at
            .is_some_and(|t| t.elapsed() < PERSIST_EVERY)
        {
            return Ok(());
        }
        match self.persist() {
            Ok(()) => {
                if std::mem::take(&mut self.persist_failing) {
                    tracing::info!("signing timestamp saved again");
                }
                Ok(())
            }
            Err(e) => {
                self.persisted_at = Some(Instant::now());
                if std::mem::replace(&mut self.persist_failing, true) {
                    Ok(())
                } else {
                    Err(e)
                }
            }
        }
    }

    /// Writes the timestamp file now (if there is one and the timestamp changed).
    ///
    /// # Errors
    /// [`SigningError::Io`] if the file cannot be written.
    pub fn persist(&mut self) -> Result<(), SigningError> {
        let Some(path) = &self.files.timestamp else {
            return Ok(());
        };
        if self.timestamp == self.persisted {
            return Ok(());
        }
        let tmp = path.with_extension("tmp");
        std::fs::write(&tmp, format!("{}\n", self.timestamp))
            .and_then(|()| std::fs::rename(&tmp, path))
            .map_err(|source| SigningError::Io {
                path: path.clone(),
                source,
            })?;
        self.persisted = self.timestamp;
        self.persisted_at = Some(Instant::now());
        Ok(())
    }
}

impl Drop for Signer {
    fn drop(&mut self) {
        if let Err(e) = self.persist() {
            tracing::warn!(error = %e, "signing timestamp not saved");
        }
    }
}

/// The 6-byte signature of `signed_part` (the frame up to and including its timestamp).
fn signature(key: &SigningKey, signed_part: &[u8]) -> [u8; 6] {
    let mut h = Sha256::new();
    h.update(key.0);
    h.update(signed_part);
    let digest = h.finalize();
    let mut out = [0u8; 6];
    out.copy_from_slice(&digest[..6]);
    out
}

/// Writes `data` to `path` readable by the owner only (where the platform allows).
fn write_private(path: &Path, data: &[u8]) -> std::io::Result<()> {
    let tmp = path.with_extension("tmp");
    {
        use std::io::Write as _;
        let mut options = std::fs::OpenOptions::new();
        options.write(true).create(true).truncate(true);
        #[cfg(unix)]
        {
            use std::os::unix::fs::OpenOptionsExt as _;
            options.mode(0o600);
        }
        let mut f = options.open(&tmp)?;
        f.write_all(data)?;
        f.sync_all()?;
    }
    std::fs::rename(tmp, path)
}

#[cfg(test)]
mod tests {
    use super::*;
    use bytes::BytesMut;
    use mavlink::dialects::development::{COMMAND_LONG_DATA, MavCmd, MavMessage};
    use mavlink::{MavHeader, Message as _};

    const KEY: [u8; 32] = [42; 32];

    fn signer(stored: u64, now: u64) -> Signer {
        Signer::new(
            Some(SigningKey::new(KEY)),
            SignerFiles {
                key: None,
                timestamp: None,
            },
            stored,
            now,
        )
    }

    fn command() -> MavMessage {
        MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            target_system: 1,
            target_component: 1,
            command: MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            param1: 1.0,
            ..Default::default()
        })
    }

    /// A signed frame from system `sys` with `signer`'s next timestamp.
    fn signed(signer: &mut Signer, sys: u8, link: u8, now: u64) -> Vec<u8> {
        let msg = command();
        let unsigned = crate::router::encode_v2(
            MavHeader {
                system_id: u32::from(sys),
                component_id: 190,
                sequence: 3,
            },
            &msg,
        );
        let mut buf = BytesMut::from(&unsigned[..]);
        signer.sign_in_place(
            &mut buf,
            0,
            MavMessage::extra_crc(msg.message_id()),
            link,
            now,
        );
        buf.to_vec()
    }

    #[test]
    fn gps_time_ahead_moves_the_timestamp_up_and_behind_never_back() {
        // Stored value and clock both a day behind the GPS (no real-time clock).
        let gps_unix_us = (EPOCH_2015_UNIX_S + 300_000_000) * 1_000_000;
        let gps_ts = (gps_unix_us - EPOCH_2015_UNIX_S * 1_000_000) / 10;
        let day = 86_400 * 100_000;
        let mut s = signer(gps_ts - day, gps_ts - day);
        assert_eq!(s.adopt_gps_time(gps_unix_us), day);
        assert_eq!(s.timestamp(), gps_ts);
        let frame = signed(&mut s, 1, 0, 0);
        let n = frame.len();
        let mut ts = [0u8; 8];
        ts[..6].copy_from_slice(&frame[n - 12..n - 6]);
        assert_eq!(u64::from_le_bytes(ts), gps_ts + 1);
        // A GPS time behind ours (a receiver's week rollover, say) changes nothing.
        assert_eq!(s.adopt_gps_time(gps_unix_us - 3_600_000_000), 0);
        assert_eq!(s.timestamp(), gps_ts + 1);
    }

    #[test]
    fn signed_frames_verify_here_and_in_the_mavlink_crate() {
        // A current timestamp: mavlink's verifier refuses new streams behind its clock.
        let now = timestamp_of(SystemTime::now());
        let mut a = signer(0, now);
        let frame = signed(&mut a, 255, 7, now);
        assert!(is_signed(&frame));
        assert_eq!(frame[frame.len() - 13], 7);
        // Our parser accepts it (CRC recomputed with the flag).
        let mut p = crate::router::MavParser::new();
        p.push(&frame);
        let f = p.next_frame().expect("parses");
        assert_eq!(f.msg, command());
        // mavlink's own implementation agrees on the signature.
        let mut raw = [0u8; mavlink::consts::MAX_FRAME_SIZE];
        raw[..frame.len()].copy_from_slice(&frame);
        let raw = mavlink::MAVLinkV2MessageRaw::from_bytes_unparsed(raw);
        let theirs =
            mavlink::SigningData::from_config(mavlink::SigningConfig::new(KEY, 0, false, false));
        assert!(theirs.verify_signature(&raw));
        // And ours verifies what we signed.
        let mut b = signer(0, now);
        assert_eq!(b.verify(&frame), Ok(()));
    }

    #[test]
    fn wrong_key_or_altered_frame_is_rejected() {
        let mut a = signer(0, 1_000);
        let frame = signed(&mut a, 255, 0, 1_000);
        let mut other = Signer::new(
            Some(SigningKey::new([7; 32])),
            SignerFiles {
                key: None,
                timestamp: None,
            },
            0,
            1_000,
        );
        assert_eq!(other.verify(&frame), Err(Rejection::BadSignature));
        let mut altered = frame.clone();
        altered[14] ^= 1;
        assert_eq!(signer(0, 0).verify(&altered), Err(Rejection::BadSignature));
        let mut keyless = Signer::new(None, other.files.clone(), 0, 0);
        assert_eq!(keyless.verify(&frame), Err(Rejection::BadSignature));
    }

    #[test]
    fn replays_and_stale_streams_are_rejected() {
        let mut sender = signer(0, 100_000_000);
        let first = signed(&mut sender, 255, 1, 100_000_000);
        let second = signed(&mut sender, 255, 1, 100_000_000);
        let mut rx = signer(0, 100_000_000);
        assert_eq!(rx.verify(&first), Ok(()));
        assert_eq!(rx.verify(&first), Err(Rejection::Replayed));
        assert_eq!(rx.verify(&second), Ok(()));
        assert_eq!(rx.verify(&first), Err(Rejection::Replayed));
        // Another link id is another stream.
        let other_link = signed(&mut sender, 255, 2, 100_000_000);
        assert_eq!(rx.verify(&other_link), Ok(()));
        // A new stream two minutes behind our time is stale; one 30 s behind is fine.
        let mut old = signer(0, 100_000_000 - 120 * 100_000);
        let stale = signed(&mut old, 200, 1, 0);
        assert_eq!(rx.verify(&stale), Err(Rejection::Stale));
        let mut recent = signer(0, 100_000_000 - 30 * 100_000);
        assert_eq!(rx.verify(&signed(&mut recent, 201, 1, 0)), Ok(()));
    }

    #[test]
    fn streams_a_minute_behind_are_forgotten_and_their_replays_still_refused() {
        let t0 = 100_000_000;
        let mut sender = signer(0, t0);
        let mut rx = signer(0, t0);
        // 1 000 streams (link ids × systems), then time moves on by two minutes.
        let mut old = Vec::new();
        for link in 0..4u8 {
            for sys in 0..250u8 {
                let f = signed(&mut sender, sys, link, t0);
                assert_eq!(rx.verify(&f), Ok(()));
                old.push(f);
            }
        }
        let later = t0 + 120 * 100_000;
        let fresh = signed(&mut sender, 255, 9, later);
        assert_eq!(rx.verify(&fresh), Ok(()));
        assert_eq!(rx.streams.len(), 1001);
        rx.forget_stale_streams();
        assert_eq!(
            rx.streams.len(),
            1,
            "only the stream of the last minute is kept"
        );
        // A forgotten stream's old frames are still refused, as stale now.
        assert_eq!(rx.verify(&old[0]), Err(Rejection::Stale));
        assert_eq!(rx.verify(&fresh), Err(Rejection::Replayed));
        // And it may start again with current timestamps.
        assert_eq!(rx.verify(&signed(&mut sender, 0, 0, later)), Ok(()));
        // A stream that keeps sending is kept even when its clock lags ours by minutes.
        let mut slow = signer(0, later - 30 * 100_000);
        assert_eq!(rx.verify(&signed(&mut slow, 7, 7, 0)), Ok(()));
        let much_later = later + 120 * 100_000;
        let ahead = signed(&mut sender, 8, 8, much_later);
        assert_eq!(rx.verify(&ahead), Ok(()));
        let lagging = signed(&mut slow, 7, 7, 0);
        assert_eq!(
            rx.verify(&lagging),
            Ok(()),
            "an existing stream needs only rising timestamps"
        );
        rx.forget_stale_streams();
        assert_eq!(
            rx.verify(&signed(&mut slow, 7, 7, 0)),
            Ok(()),
            "kept: it sent a moment ago"
        );
    }

    #[test]
    fn outgoing_timestamps_strictly_increase_and_follow_the_clock() {
        let mut s = signer(500, 100);
        let ts = |f: &[u8]| {
            let n = f.len();
            let mut b = [0u8; 8];
            b[..6].copy_from_slice(&f[n - 12..n - 6]);
            u64::from_le_bytes(b)
        };
        let a = ts(&signed(&mut s, 1, 0, 100));
        let b = ts(&signed(&mut s, 1, 0, 100));
        let c = ts(&signed(&mut s, 1, 0, 9_000));
        assert!(a > 500 && b == a + 1, "{a} {b}");
        assert_eq!(c, 9_000);
    }

    #[test]
    fn timestamps_persist_and_never_go_back() {
        let dir = std::env::temp_dir().join(format!("signing-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let files = SignerFiles {
            key: Some(dir.join("key")),
            timestamp: Some(dir.join("ts")),
        };
        std::fs::write(dir.join("key"), [42u8; 32]).unwrap();
        // A timestamp far in the future (a clock that went back since).
        let future = timestamp_of(SystemTime::now()) + 1_000_000_000;
        std::fs::write(dir.join("ts"), format!("{future}\n")).unwrap();
        let mut s = Signer::load(files.clone()).unwrap();
        assert!(s.has_key());
        assert!(s.timestamp() > future);
        let f = signed(&mut s, 1, 0, timestamp_of(SystemTime::now()));
        let used = s.timestamp();
        assert!(is_signed(&f));
        drop(s);
        let stored: u64 = std::fs::read_to_string(dir.join("ts"))
            .unwrap()
            .trim()
            .parse()
            .unwrap();
        assert_eq!(stored, used);
        let s2 = Signer::load(files).unwrap();
        assert!(s2.timestamp() > used);
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn a_corrupt_timestamp_file_starts_from_the_clock_and_write_failures_are_told_once() {
        let dir = std::env::temp_dir().join(format!("signing-corrupt-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let files = SignerFiles {
            key: None,
            timestamp: Some(dir.join("ts")),
        };
        let clock = timestamp_of(SystemTime::now());
        // Cut short, garbage, or beyond 48 bits: the clock, not a failed start (nor a
        // timestamp that would overflow or wrap).
        for text in ["", "12ab\n", "18446744073709551615\n", "281474976710656\n"] {
            std::fs::write(dir.join("ts"), text).unwrap();
            let s = Signer::load(files.clone()).unwrap_or_else(|e| panic!("{text:?}: {e}"));
            assert!(
                (clock..clock + 100_000_000).contains(&s.timestamp()),
                "{text:?}: {}",
                s.timestamp()
            );
        }
        // The timestamp file's directory is gone: the first failed write is returned, the
        // retries are not (until one succeeds).
        std::fs::remove_dir_all(&dir).unwrap();
        let mut s = Signer::load(files).unwrap();
        s.timestamp += 1;
        assert!(s.persist_if_due().is_err());
        s.persisted_at = None;
        s.timestamp += 1;
        assert!(s.persist_if_due().is_ok());
        std::fs::create_dir_all(&dir).unwrap();
        s.persisted_at = None;
        assert!(s.persist_if_due().is_ok());
        assert!(!s.persist_failing);
        assert!(dir.join("ts").exists());
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn an_implausible_gps_time_moves_nothing() {
        let mut s = signer(500, 100);
        let before = s.timestamp();
        // GPS week 65534: the year 3236.
        let week_65534_us = (315_964_800 + 65_534 * 604_800) * 1_000_000u64;
        assert_eq!(s.adopt_gps_time(week_65534_us), 0);
        assert_eq!(s.adopt_gps_time(1_000_000), 0); // 1970
        assert_eq!(s.timestamp(), before);
        // 2030 is fine.
        assert!(s.adopt_gps_time(1_893_456_000_000_000) > 0);
    }

    #[test]
    fn key_files_raw_or_hex_and_errors_never_show_the_key() {
        let p = Path::new("k");
        assert_eq!(
            SigningKey::parse(&[9u8; 32], p).unwrap(),
            SigningKey([9; 32])
        );
        let hex = format!("  {}\n", "2a".repeat(32));
        assert_eq!(
            SigningKey::parse(hex.as_bytes(), p).unwrap(),
            SigningKey(KEY)
        );
        let bad = SigningKey::parse(b"zz".repeat(32).as_slice(), p).unwrap_err();
        assert!(bad.to_string().contains("hexadecimal"), "{bad}");
        let short = SigningKey::parse(b"secret-password", p).unwrap_err();
        assert!(!short.to_string().contains("secret"), "{short}");
        assert!(!format!("{:?}", SigningKey(KEY)).contains("42"));
    }

    #[test]
    fn setup_signing_installs_and_writes_the_key() {
        let dir = std::env::temp_dir().join(format!("signing-setup-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let files = SignerFiles {
            key: Some(dir.join("key")),
            timestamp: None,
        };
        let mut s = Signer::load(files.clone()).unwrap();
        assert!(!s.has_key());
        s.install_key(SigningKey::new([5; 32]), 1 << 40).unwrap();
        assert!(s.has_key());
        assert!(s.timestamp() >= 1 << 40);
        let again = Signer::load(files).unwrap();
        assert_eq!(again.key, Some(SigningKey::new([5; 32])));
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt as _;
            let mode = std::fs::metadata(dir.join("key"))
                .unwrap()
                .permissions()
                .mode();
            assert_eq!(mode & 0o077, 0, "{mode:o}");
        }
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn which_messages_need_a_signature() {
        for id in [76, 75, 23, 11, 73, 44, 45, 139, 70, 119, 121] {
            assert!(needs_signature(id), "{id}");
        }
        for id in [0, 109, 20, 21, 43, 51, 30, 117, 122] {
            assert!(!needs_signature(id), "{id}");
        }
        assert_eq!(timestamp_of(UNIX_EPOCH), 0);
        assert_eq!(
            timestamp_of(UNIX_EPOCH + Duration::from_secs(EPOCH_2015_UNIX_S + 1)),
            100_000
        );
    }
}
