//! The radio-modem link: a byte budget, priorities and telemetry thinning (no IO, time
//! passed in).
//!
//! A radio modem such as a SiK 433/915 MHz radio carries its serial speed at best
//! (57600 baud = 5760 bytes/s with 10 bits per byte); whatever is written faster waits in
//! its buffer, and the ground station sees heartbeats and command acknowledgements seconds
//! late. [`RadioShaper`] sits between the router and the serial port and never lets more
//! than the budget out:
//!
//! - **Priorities.** Every frame falls in one [`Class`]: *urgent* (HEARTBEAT, COMMAND_ACK,
//!   commands, STATUSTEXT, TIMESYNC, PING, RADIO_STATUS) before *bulk* (parameters, missions
//!   and everything else that answers a request) before *telemetry* (the periodic streams).
//!   Urgent and bulk wait in FIFO queues bounded in bytes; when one is full the new frame is
//!   dropped and counted.
//! - **Telemetry thinning.** Each telemetry message (per sender, message id and instance, e.g.
//!   BATTERY_STATUS's battery id: [`instance_of`]) keeps only its
//!   latest frame waiting, and is admitted at its own offered rate scaled by one factor
//!   ([`RadioShaper::scale`]) plus ArduPilot's RADIO_STATUS slowdown. Every
//!   [`ADAPT_INTERVAL_US`] the factor goes down by a fifth while the link is congested and
//!   back up by a fifth while it has room (under 85 % used): ATTITUDE at 50 Hz becomes, say, 20 Hz and SYS_STATUS at 1 Hz 0.4 Hz, instead of
//!   random losses.
//! - **The vehicle's own telemetry first.** Telemetry forwarded from other senders (a
//!   companion's streams, another vehicle) has a scale of its own
//!   ([`RadioShaper::forwarded_scale`]): under congestion it is thinned first, down to the
//!   minimum, before the vehicle's streams are; with room, the vehicle's streams recover
//!   first. A client flooding the router cannot thin the vehicle's ATTITUDE to a trickle.
//! - **Budget.** A token bucket refilled at the budget (bytes/s) with a burst of an eighth of
//!   a second (at least one largest frame): a frame leaves only when the bucket holds its
//!   length, so over any interval T the bytes written stay below `budget × T + burst`.
//! - **RADIO_STATUS** (injected by SiK radios into the serial stream, about once a second)
//!   is honoured as ArduPilot does (`GCS_MAVLINK::handle_radio_status`): the radio's free
//!   transmit buffer (`txbuf`, %) below 20 adds 60 ms to every telemetry interval, below 50
//!   adds 20 ms, above 95 removes 40 ms and above 90 removes 20 ms (0–2 s).
//!
//! Frames thinned out and frames dropped from full queues are counted per message id
//! ([`RadioStats`]). The vehicle's own frames get their sequence number (and signature) only
//! as they leave ([`RadioShaper::poll_with`]), so thinning leaves no gaps that a ground station
//! would show as link loss. The shaper never blocks, and its memory is bounded: at most
//! `queue_bytes` in each of the urgent and bulk queues and `queue_bytes` of telemetry waiting
//! (one frame per telemetry message; when a new one does not fit, the one that has waited
//! longest is dropped and counted, since telemetry is worth its freshness), and it forgets a
//! telemetry message not offered for 10 s.

use std::collections::{BTreeMap, BTreeSet, VecDeque};
use std::fmt;

use bytes::Bytes;

/// How often the telemetry scale is recomputed, µs.
pub const ADAPT_INTERVAL_US: u64 = 500_000;

/// The largest MAVLink frame, bytes (v2, 255-byte payload, signed).
const MAX_FRAME: usize = 280;

/// The RADIO_STATUS slowdown never exceeds this, µs (ArduPilot's cap).
const MAX_SLOWDOWN_US: u64 = 2_000_000;

/// The telemetry scale never drops below this (every stream keeps a trickle).
const MIN_SCALE: f64 = 0.02;

/// A telemetry message not offered for this long, with nothing waiting, is forgotten, µs: a
/// sender that went away (or a stream of random sender ids) does not leave a slot behind for
/// ever, and the scheduler's scan stays short.
const STALE_SLOT_US: u64 = 10_000_000;

/// Settings of one radio link.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RadioSettings {
    /// Bytes per second the link carries.
    pub budget_bytes_s: u32,
    /// Honour RADIO_STATUS `txbuf` as back-pressure.
    pub honour_radio_status: bool,
    /// Bound of the urgent queue, of the bulk queue and of the telemetry waiting, bytes each.
    pub queue_bytes: usize,
}

impl RadioSettings {
    /// The budget of a serial line at `baud` with 10 bits per byte (start, 8 data, stop).
    pub fn from_baud(baud: u32) -> Self {
        Self {
            budget_bytes_s: (baud / 10).max(1),
            honour_radio_status: true,
            queue_bytes: 16_384,
        }
    }
}

/// Which queue a frame goes to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Class {
    /// Heartbeats, acknowledgements, commands, texts: first.
    Urgent,
    /// Parameters, missions and other replies: after urgent.
    Bulk,
    /// Periodic streams: thinned to what the budget leaves.
    Telemetry,
}

/// Message ids of the periodic telemetry a vehicle or a companion streams.
const TELEMETRY_IDS: &[u32] = &[
    1,   // SYS_STATUS
    2,   // SYSTEM_TIME
    24,  // GPS_RAW_INT
    26,  // SCALED_IMU
    27,  // RAW_IMU
    29,  // SCALED_PRESSURE
    30,  // ATTITUDE
    31,  // ATTITUDE_QUATERNION
    32,  // LOCAL_POSITION_NED
    33,  // GLOBAL_POSITION_INT
    35,  // RC_CHANNELS_RAW
    36,  // SERVO_OUTPUT_RAW
    42,  // MISSION_CURRENT
    62,  // NAV_CONTROLLER_OUTPUT
    65,  // RC_CHANNELS
    74,  // VFR_HUD
    105, // HIGHRES_IMU
    116, // SCALED_IMU2
    125, // POWER_STATUS
    129, // SCALED_IMU3
    137, // SCALED_PRESSURE2
    147, // BATTERY_STATUS
    230, // ESTIMATOR_STATUS
    241, // VIBRATION
    242, // HOME_POSITION
    245, // EXTENDED_SYS_STATE
    251, // NAMED_VALUE_FLOAT
    252, // NAMED_VALUE_INT
    254, // DEBUG
    375, // ACTUATOR_OUTPUT_STATUS
];

/// Message ids sent before everything else.
const URGENT_IDS: &[u32] = &[
    0,   // HEARTBEAT
    4,   // PING
    11,  // SET_MODE
    75,  // COMMAND_INT
    76,  // COMMAND_LONG
    77,  // COMMAND_ACK
    109, // RADIO_STATUS
    111, // TIMESYNC
    253, // STATUSTEXT
];

/// The class of message `msg_id`.
pub fn class_of(msg_id: u32) -> Class {
    if URGENT_IDS.contains(&msg_id) {
        Class::Urgent
    } else if TELEMETRY_IDS.contains(&msg_id) {
        Class::Telemetry
    } else {
        Class::Bulk
    }
}

/// Sender system, sender component and message id of a whole MAVLink frame, and its length;
/// `None` if `bytes` does not start with a complete frame header.
pub fn frame_info(bytes: &[u8]) -> Option<(u8, u8, u32, usize)> {
    match *bytes.first()? {
        0xFD if bytes.len() >= 10 => {
            let signed = bytes[2] & 0x01 != 0;
            let len = 12 + usize::from(bytes[1]) + if signed { 13 } else { 0 };
            let id = u32::from_le_bytes([bytes[7], bytes[8], bytes[9], 0]);
            Some((bytes[5], bytes[6], id, len))
        }
        0xFE if bytes.len() >= 6 => Some((
            bytes[3],
            bytes[4],
            u32::from(bytes[5]),
            8 + usize::from(bytes[1]),
        )),
        _ => None,
    }
}

/// A telemetry slot: sender (system, component), message id and the message's instance
/// ([`instance_of`]).
type SlotKey = (u8, u8, u32, u8);

/// The instance a telemetry message reports, for messages that one sender streams several of
/// (BATTERY_STATUS's `id`, payload byte 32), else 0: each instance keeps a slot of its own, so
/// that the second battery neither replaces the first nor is thinned as its repeat. A payload
/// cut short by MAVLink 2's trailing-zero truncation reads 0, which is what it was.
pub fn instance_of(msg_id: u32, frame: &[u8]) -> u8 {
    let payload_at = match frame.first() {
        Some(0xFD) => 10,
        Some(0xFE) => 6,
        _ => return 0,
    };
    let payload_len = match frame.get(1) {
        Some(&n) => usize::from(n),
        None => return 0,
    };
    let offset = match msg_id {
        147 => 32,
        _ => return 0,
    };
    if offset < payload_len {
        frame.get(payload_at + offset).copied().unwrap_or(0)
    } else {
        0
    }
}

/// Splits a batch of whole frames (as the router queues them) into frames; trailing bytes
/// that are not a whole frame are returned as the last piece.
pub fn split_frames(batch: &Bytes) -> Vec<Bytes> {
    let mut out = Vec::new();
    let mut at = 0;
    while at < batch.len() {
        let len = frame_info(&batch[at..]).map_or(batch.len() - at, |(_, _, _, l)| l);
        let end = (at + len).min(batch.len());
        out.push(batch.slice(at..end));
        at = end;
    }
    out
}

/// Counters of one radio link.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RadioStats {
    /// Bytes written to the link.
    pub tx_bytes: u64,
    /// Frames written to the link.
    pub tx_frames: u64,
    /// Telemetry frames left out by thinning, per message id.
    pub thinned: BTreeMap<u32, u64>,
    /// Frames dropped (full queue, or replaced by a newer frame of the same telemetry
    /// message before there was room), per message id.
    pub dropped: BTreeMap<u32, u64>,
    /// The last RADIO_STATUS: free transmit buffer %, local RSSI, remote RSSI.
    pub last_radio_status: Option<(u8, u8, u8)>,
    /// The scale of the vehicle's own telemetry now (1 = every stream at its full rate).
    pub scale: f64,
    /// The scale of telemetry forwarded from other senders now.
    pub forwarded_scale: f64,
    /// The RADIO_STATUS slowdown now, µs.
    pub slowdown_us: u64,
}

impl RadioStats {
    /// All thinned frames.
    pub fn thinned_total(&self) -> u64 {
        self.thinned.values().sum()
    }

    /// All dropped frames.
    pub fn dropped_total(&self) -> u64 {
        self.dropped.values().sum()
    }
}

impl fmt::Display for RadioStats {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let list = |m: &BTreeMap<u32, u64>| {
            m.iter()
                .map(|(id, n)| format!("{}:{n}", message_name(*id)))
                .collect::<Vec<_>>()
                .join(" ")
        };
        write!(
            f,
            "radio: tx {} frames {} bytes; telemetry scale {:.2} (forwarded {:.2}), slowdown {} ms; thinned {} [{}]; dropped {} [{}]",
            self.tx_frames,
            self.tx_bytes,
            self.scale,
            self.forwarded_scale,
            self.slowdown_us / 1000,
            self.thinned_total(),
            list(&self.thinned),
            self.dropped_total(),
            list(&self.dropped)
        )?;
        if let Some((txbuf, rssi, remrssi)) = self.last_radio_status {
            write!(
                f,
                "; RADIO_STATUS txbuf {txbuf} % rssi {rssi} remrssi {remrssi}"
            )?;
        }
        Ok(())
    }
}

/// The dialect's name of message `id` (the number if unknown).
fn message_name(id: u32) -> String {
    use mavlink::Message as _;
    mavlink::dialects::development::MavMessage::default_message_from_id(id)
        .map_or_else(|| id.to_string(), |m| m.message_name().to_owned())
}

/// One telemetry message of one sender.
#[derive(Debug, Default)]
struct Slot {
    /// The latest admitted frame not yet sent.
    pending: Option<Bytes>,
    /// When the last frame was admitted, µs.
    last_admitted_us: Option<u64>,
    /// When the last frame was offered, µs.
    last_offered_us: Option<u64>,
    /// Smoothed interval between offers, µs.
    offered_interval_us: f64,
}

/// The shaper of one radio link (see the module docs).
#[derive(Debug)]
pub struct RadioShaper {
    settings: RadioSettings,
    tokens: f64,
    burst: f64,
    refilled_us: Option<u64>,
    urgent: VecDeque<(u32, Bytes)>,
    urgent_bytes: usize,
    bulk: VecDeque<(u32, Bytes)>,
    bulk_bytes: usize,
    slots: BTreeMap<SlotKey, Slot>,
    /// Bytes of the telemetry frames waiting in `slots`.
    telemetry_bytes: usize,
    /// The slots with a frame waiting, by when that frame was admitted (oldest first); a
    /// newer frame that replaces it keeps the place.
    waiting: BTreeSet<(u64, SlotKey)>,
    /// The scale of the vehicle's own telemetry (all telemetry while `own` is unknown).
    scale: f64,
    /// The scale of telemetry from other senders.
    forwarded_scale: f64,
    /// Forwarded telemetry was sent since the last adaptation.
    forwarded_sent: bool,
    slowdown_us: u64,
    adapted_us: Option<u64>,
    /// `stats.tx_bytes` and dropped frames at the last adaptation.
    sent_at_adapt: u64,
    dropped_at_adapt: u64,
    own: Option<(u8, u8)>,
    own_extra: usize,
    stats: RadioStats,
}

impl RadioShaper {
    /// A shaper for `settings`, with a full bucket.
    pub fn new(settings: RadioSettings) -> Self {
        let budget = f64::from(settings.budget_bytes_s.max(1));
        let burst = (budget / 8.0).max(MAX_FRAME as f64);
        Self {
            settings,
            tokens: burst,
            burst,
            refilled_us: None,
            urgent: VecDeque::new(),
            urgent_bytes: 0,
            bulk: VecDeque::new(),
            bulk_bytes: 0,
            slots: BTreeMap::new(),
            telemetry_bytes: 0,
            waiting: BTreeSet::new(),
            scale: 1.0,
            forwarded_scale: 1.0,
            forwarded_sent: false,
            slowdown_us: 0,
            adapted_us: None,
            sent_at_adapt: 0,
            dropped_at_adapt: 0,
            own: None,
            own_extra: 0,
            stats: RadioStats {
                scale: 1.0,
                forwarded_scale: 1.0,
                ..RadioStats::default()
            },
        }
    }

    /// The settings.
    pub fn settings(&self) -> &RadioSettings {
        &self.settings
    }

    /// The telemetry scale now: every telemetry message of the vehicle's own is admitted at
    /// this fraction of its offered rate (before the RADIO_STATUS slowdown).
    pub fn scale(&self) -> f64 {
        self.scale
    }

    /// The same for telemetry forwarded from other senders: thinned first, recovered last,
    /// and never above [`Self::scale`] after an adaptation.
    pub fn forwarded_scale(&self) -> f64 {
        self.forwarded_scale
    }

    /// Telemetry of sender `key` is the vehicle's own (or the vehicle is not known yet).
    fn is_own(&self, sys: u8, comp: u8) -> bool {
        self.own.is_none_or(|own| own == (sys, comp))
    }

    /// The RADIO_STATUS slowdown added to every telemetry interval now, µs.
    pub fn slowdown_us(&self) -> u64 {
        self.slowdown_us
    }

    /// Counters so far.
    pub fn stats(&self) -> RadioStats {
        let mut s = self.stats.clone();
        s.scale = self.scale;
        s.forwarded_scale = self.forwarded_scale;
        s.slowdown_us = self.slowdown_us;
        s
    }

    /// Bytes waiting (queues and telemetry slots).
    pub fn backlog_bytes(&self) -> usize {
        self.urgent_bytes + self.bulk_bytes + self.telemetry_bytes
    }

    /// Takes one frame the router wants sent.
    pub fn offer(&mut self, frame: Bytes, now_us: u64) {
        let Some((sys, comp, id, _)) = frame_info(&frame) else {
            // Not a frame (cannot happen with the router's batches): send it as bulk.
            self.push_queue(Class::Bulk, u32::MAX, frame);
            return;
        };
        match class_of(id) {
            Class::Telemetry => {
                let key = (sys, comp, id, instance_of(id, &frame));
                self.offer_telemetry(key, frame, now_us);
            }
            class => self.push_queue(class, id, frame),
        }
    }

    fn push_queue(&mut self, class: Class, id: u32, frame: Bytes) {
        let limit = self.settings.queue_bytes;
        let (queue, bytes) = match class {
            Class::Urgent => (&mut self.urgent, &mut self.urgent_bytes),
            _ => (&mut self.bulk, &mut self.bulk_bytes),
        };
        if *bytes + frame.len() > limit {
            *self.stats.dropped.entry(id).or_default() += 1;
            return;
        }
        *bytes += frame.len();
        queue.push_back((id, frame));
    }

    fn offer_telemetry(&mut self, key: SlotKey, frame: Bytes, now_us: u64) {
        let scale = if self.is_own(key.0, key.1) {
            self.scale
        } else {
            self.forwarded_scale
        };
        let slowdown = self.slowdown_us as f64;
        let slot = self.slots.entry(key).or_default();
        if let Some(last) = slot.last_offered_us {
            let dt = now_us.saturating_sub(last) as f64;
            slot.offered_interval_us = if slot.offered_interval_us == 0.0 {
                dt
            } else {
                0.8 * slot.offered_interval_us + 0.2 * dt
            };
        }
        slot.last_offered_us = Some(now_us);
        let nominal = slot.offered_interval_us;
        let allowed = nominal / scale + slowdown;
        let admit = match slot.last_admitted_us {
            None => true,
            // Half a nominal interval of tolerance, so that at scale 1 every frame passes
            // despite jitter, and at scale 0.5 every other one.
            Some(t) => now_us.saturating_sub(t) as f64 + nominal / 2.0 >= allowed,
        };
        if !admit {
            *self.stats.thinned.entry(key.2).or_default() += 1;
            return;
        }
        slot.last_admitted_us = Some(now_us);
        self.telemetry_bytes += frame.len();
        if let Some(old) = slot.pending.replace(frame) {
            self.telemetry_bytes -= old.len();
            *self.stats.dropped.entry(key.2).or_default() += 1;
        } else {
            self.waiting.insert((now_us, key));
        }
        // Over the bound (many senders' telemetry at once): the frames that waited longest
        // make room.
        while self.telemetry_bytes > self.settings.queue_bytes {
            let Some(((_, _, id, _), _)) = self.take_oldest_telemetry() else {
                break;
            };
            *self.stats.dropped.entry(id).or_default() += 1;
        }
    }

    /// Takes the telemetry frame that has waited longest, with its slot's key.
    fn take_oldest_telemetry(&mut self) -> Option<(SlotKey, Bytes)> {
        let (_, key) = self.waiting.pop_first()?;
        let frame = self.slots.get_mut(&key)?.pending.take()?;
        self.telemetry_bytes -= frame.len();
        Some((key, frame))
    }

    /// Handles a RADIO_STATUS from the radio (`txbuf`: free transmit buffer, %).
    pub fn radio_status(&mut self, txbuf: u8, rssi: u8, remrssi: u8) {
        self.stats.last_radio_status = Some((txbuf, rssi, remrssi));
        if !self.settings.honour_radio_status {
            return;
        }
        let s = &mut self.slowdown_us;
        if txbuf < 20 && *s < MAX_SLOWDOWN_US {
            *s += 60_000;
        } else if txbuf < 50 && *s < MAX_SLOWDOWN_US {
            *s += 20_000;
        } else if txbuf > 95 && *s > 200_000 {
            *s -= 40_000;
        } else if txbuf > 90 && *s != 0 {
            *s = s.saturating_sub(20_000);
        }
    }

    fn refill(&mut self, now_us: u64) {
        let budget = f64::from(self.settings.budget_bytes_s.max(1));
        if let Some(t) = self.refilled_us {
            let dt = now_us.saturating_sub(t) as f64 * 1e-6;
            self.tokens = (self.tokens + dt * budget).min(self.burst);
        }
        self.refilled_us = Some(now_us);
    }

    /// Recomputes the telemetry scale if [`ADAPT_INTERVAL_US`] has passed: down by a fifth
    /// when the link is congested (at least 90 % of the budget used, and telemetry frames
    /// replaced before they could leave or urgent/bulk frames waiting for more than a burst),
    /// up by a fifth when less than 85 % of the budget was used.
    fn adapt(&mut self, now_us: u64) {
        let Some(t) = self.adapted_us else {
            self.adapted_us = Some(now_us);
            return;
        };
        let dt_us = now_us.saturating_sub(t);
        if dt_us < ADAPT_INTERVAL_US {
            return;
        }
        self.adapted_us = Some(now_us);
        self.slots.retain(|_, s| {
            s.pending.is_some()
                || s.last_offered_us
                    .is_some_and(|t| now_us.saturating_sub(t) <= STALE_SLOT_US)
        });
        let dt = dt_us as f64 * 1e-6;
        let budget = f64::from(self.settings.budget_bytes_s.max(1));
        let used = (self.stats.tx_bytes - self.sent_at_adapt) as f64 / dt / budget;
        let replaced = self.stats.dropped_total() - self.dropped_at_adapt;
        self.sent_at_adapt = self.stats.tx_bytes;
        self.dropped_at_adapt = self.stats.dropped_total();
        // Frames waiting is no congestion while the link still has room: priority traffic
        // delays telemetry by design.
        let waiting = replaced > 0 || (self.urgent_bytes + self.bulk_bytes) as f64 > self.burst;
        let congested = used >= 0.9 && waiting;
        // Forwarded telemetry gives way first, if any is getting through to give way.
        let forwarded_sent = std::mem::take(&mut self.forwarded_sent);
        if congested {
            if forwarded_sent && self.forwarded_scale > MIN_SCALE {
                self.forwarded_scale = (self.forwarded_scale * 0.8).max(MIN_SCALE);
            } else {
                self.scale = (self.scale * 0.8).max(MIN_SCALE);
            }
        } else if used < 0.85 {
            if self.scale < 1.0 {
                self.scale = (self.scale * 1.2).min(1.0);
            } else {
                self.forwarded_scale = (self.forwarded_scale * 1.2).min(1.0);
            }
        }
        // Never favour forwarded telemetry over the vehicle's.
        self.forwarded_scale = self.forwarded_scale.min(self.scale);
    }

    /// The next frames to write at `now_us`, as many as the budget allows (urgent, then
    /// bulk, then the longest-waiting telemetry); empty if nothing may go yet.
    pub fn poll(&mut self, now_us: u64) -> Vec<Bytes> {
        self.poll_with(now_us, |f| f)
    }

    /// As [`RadioShaper::poll`], passing each frame through `finalise` on its way out (the
    /// endpoint sets the vehicle's sequence numbers and signatures there, so that only frames
    /// that are sent use them); the budget is charged for the finalised frame.
    pub fn poll_with(
        &mut self,
        now_us: u64,
        mut finalise: impl FnMut(Bytes) -> Bytes,
    ) -> Vec<Bytes> {
        self.refill(now_us);
        self.adapt(now_us);
        let mut out = Vec::new();
        while let Some(len) = self.head_len() {
            if self.tokens < len as f64 {
                break;
            }
            let Some(frame) = self.pop() else { break };
            let frame = finalise(frame);
            self.tokens -= frame.len() as f64;
            self.stats.tx_bytes += frame.len() as u64;
            self.stats.tx_frames += 1;
            out.push(frame);
        }
        out
    }

    /// The vehicle is `own` (system, component): its telemetry goes before forwarded
    /// telemetry, and its unsigned MAVLink 2 frames will grow by `extra` bytes when
    /// finalised (a signature: 13), which the budget counts.
    pub fn set_own_overhead(&mut self, own: (u8, u8), extra: usize) {
        self.own = Some(own);
        self.own_extra = extra;
    }

    /// What frame `f` will cost on the wire.
    fn cost(&self, f: &Bytes) -> usize {
        match (self.own, frame_info(f)) {
            (Some(own), Some((sys, comp, _, _)))
                if (sys, comp) == own && f[0] == 0xFD && f[2] & 0x01 == 0 =>
            {
                f.len() + self.own_extra
            }
            _ => f.len(),
        }
    }

    /// When [`RadioShaper::poll`] next has something to write, µs (`None`: nothing waits).
    pub fn next_send_us(&self, now_us: u64) -> Option<u64> {
        let len = self.head_len()? as f64;
        let budget = f64::from(self.settings.budget_bytes_s.max(1));
        let missing = (len - self.tokens).max(0.0);
        Some(now_us + (missing / budget * 1e6).ceil() as u64)
    }

    /// Length of the frame that goes next.
    fn head_len(&self) -> Option<usize> {
        if let Some((_, f)) = self.urgent.front() {
            return Some(self.cost(f));
        }
        if let Some((_, f)) = self.bulk.front() {
            return Some(self.cost(f));
        }
        self.oldest_slot()
            .and_then(|k| self.slots.get(&k))
            .and_then(|s| s.pending.as_ref())
            .map(|f| self.cost(f))
    }

    fn oldest_slot(&self) -> Option<SlotKey> {
        self.waiting.first().map(|(_, k)| *k)
    }

    fn pop(&mut self) -> Option<Bytes> {
        if let Some((_, f)) = self.urgent.pop_front() {
            self.urgent_bytes -= f.len();
            return Some(f);
        }
        if let Some((_, f)) = self.bulk.pop_front() {
            self.bulk_bytes -= f.len();
            return Some(f);
        }
        let ((sys, comp, _, _), frame) = self.take_oldest_telemetry()?;
        self.forwarded_sent |= !self.is_own(sys, comp);
        Some(frame)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::router::encode_v2;
    use mavlink::MavHeader;
    use mavlink::dialects::development::{
        ATTITUDE_DATA, HEARTBEAT_DATA, MavMessage, PARAM_VALUE_DATA, SYS_STATUS_DATA,
    };

    fn frame(msg: &MavMessage) -> Bytes {
        encode_v2(
            MavHeader {
                system_id: 1,
                component_id: 1,
                sequence: 0,
            },
            msg,
        )
    }

    fn attitude() -> Bytes {
        frame(&MavMessage::ATTITUDE(ATTITUDE_DATA {
            time_boot_ms: 1,
            roll: 0.1,
            pitch: 0.2,
            yaw: 0.3,
            rollspeed: 0.01,
            pitchspeed: 0.02,
            yawspeed: 0.03,
        }))
    }

    /// An ATTITUDE (all zero, so its payload is one byte) from `sys`/`comp`.
    fn attitude_from(sys: u8, comp: u8) -> Bytes {
        encode_v2(
            MavHeader {
                system_id: u32::from(sys),
                component_id: comp,
                sequence: 0,
            },
            &MavMessage::ATTITUDE(ATTITUDE_DATA::default()),
        )
    }

    fn param() -> Bytes {
        frame(&MavMessage::PARAM_VALUE(PARAM_VALUE_DATA {
            param_value: 1.5,
            param_count: 100,
            param_index: 7,
            param_id: mavlink::types::CharArray::new(*b"SOME_PARAMETER\0\0"),
            ..Default::default()
        }))
    }

    fn heartbeat() -> Bytes {
        frame(&MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()))
    }

    /// Runs `seconds` of a 50 Hz source (`each_tick` offers) and returns what was written
    /// per 20 ms tick.
    fn run(
        shaper: &mut RadioShaper,
        start_us: u64,
        seconds: u64,
        mut each_tick: impl FnMut(&mut RadioShaper, u64, u64),
    ) -> Vec<Vec<Bytes>> {
        let mut ticks = Vec::new();
        for i in 0..seconds * 50 {
            let now = start_us + i * 20_000;
            each_tick(shaper, i, now);
            ticks.push(shaper.poll(now));
        }
        ticks
    }

    fn bytes(ticks: &[Vec<Bytes>]) -> usize {
        ticks.iter().flatten().map(Bytes::len).sum()
    }

    fn battery(id: u8) -> Bytes {
        frame(&MavMessage::BATTERY_STATUS(
            mavlink::dialects::development::BATTERY_STATUS_DATA {
                id,
                voltages: [
                    12_000,
                    u16::MAX,
                    u16::MAX,
                    u16::MAX,
                    u16::MAX,
                    u16::MAX,
                    u16::MAX,
                    u16::MAX,
                    u16::MAX,
                    u16::MAX,
                ],
                ..Default::default()
            },
        ))
    }

    #[test]
    fn two_batteries_sent_together_each_keep_their_own_slot() {
        assert_eq!(instance_of(147, &battery(1)), 1);
        assert_eq!(instance_of(147, &battery(0)), 0);
        assert_eq!(instance_of(30, &attitude()), 0);
        // Truncated or not a frame: 0, never a panic.
        assert_eq!(instance_of(147, &battery(1)[..20]), 0);
        assert_eq!(instance_of(147, &[]), 0);
        let mut shaper = RadioShaper::new(RadioSettings::from_baud(57600));
        // Both batteries in one batch once a second, as the vehicle sends them.
        let ticks = run(&mut shaper, 0, 10, |s, i, now| {
            if i % 50 == 0 {
                s.offer(battery(0), now);
                s.offer(battery(1), now);
            }
        });
        let ids: Vec<u8> = ticks
            .iter()
            .flatten()
            .map(|f| instance_of(147, f))
            .collect();
        assert_eq!(ids.len(), 20, "{ids:?}");
        assert_eq!(ids.iter().filter(|&&i| i == 1).count(), 10, "{ids:?}");
        let st = shaper.stats();
        assert_eq!((st.thinned_total(), st.dropped.get(&147)), (0, None));
    }

    #[test]
    fn classes() {
        assert_eq!(class_of(0), Class::Urgent);
        assert_eq!(class_of(77), Class::Urgent);
        assert_eq!(class_of(253), Class::Urgent);
        assert_eq!(class_of(22), Class::Bulk); // PARAM_VALUE
        assert_eq!(class_of(73), Class::Bulk); // MISSION_ITEM_INT
        assert_eq!(class_of(30), Class::Telemetry);
        assert_eq!(class_of(375), Class::Telemetry);
    }

    #[test]
    fn telemetry_of_senders_gone_quiet_is_forgotten() {
        let mut shaper = RadioShaper::new(RadioSettings::from_baud(57600));
        // One frame each from 500 senders (random sender ids, say), then only the vehicle.
        let ticks = run(&mut shaper, 0, 12, |s, i, now| {
            if i < 10 {
                for k in 0..50u16 {
                    let n = i as u16 * 50 + k;
                    s.offer(attitude_from((n % 250) as u8 + 2, (n / 250) as u8), now);
                }
            }
            s.offer(attitude(), now);
        });
        assert!(bytes(&ticks) > 0);
        // Every one of the 500 was sent or replaced; their slots are gone, the vehicle's stays.
        assert_eq!(shaper.slots.len(), 1);
        assert!(shaper.slots.contains_key(&(1, 1, 30, 0)));
        assert!(shaper.stats().tx_frames >= 500, "{}", shaper.stats());
    }

    #[test]
    fn telemetry_waiting_stays_within_its_bound_and_keeps_the_freshest() {
        let settings = RadioSettings::from_baud(57600);
        let mut shaper = RadioShaper::new(settings);
        // 20 000 senders' telemetry within a second, far more than the radio carries.
        let mut sent = 0;
        for i in 0..20_000u32 {
            let now = u64::from(i) * 50;
            shaper.offer(attitude_from((i % 251) as u8, (i / 251) as u8), now);
            sent += shaper.poll(now).len();
            assert!(
                shaper.backlog_bytes() <= settings.queue_bytes,
                "{} bytes waiting after {i} offers",
                shaper.backlog_bytes()
            );
        }
        let frame_len = attitude_from(0, 0).len();
        assert!(shaper.backlog_bytes() + frame_len > settings.queue_bytes);
        let stats = shaper.stats();
        assert_eq!(stats.tx_frames as usize, sent);
        let waiting = shaper.backlog_bytes() / frame_len;
        assert_eq!(
            stats.dropped_total() as usize + stats.thinned_total() as usize + sent + waiting,
            20_000,
            "{stats}"
        );
        assert!(stats.dropped_total() > 10_000, "{stats}");
        // The newest frame waits; the first senders' frames were sent or made room.
        assert!(
            shaper.slots[&((19_999u32 % 251) as u8, (19_999u32 / 251) as u8, 30, 0)]
                .pending
                .is_some()
        );
        assert!(
            shaper
                .slots
                .get(&(0, 0, 30, 0))
                .is_none_or(|s| s.pending.is_none())
        );
    }

    #[test]
    fn frames_split_back_out_of_a_batch() {
        let mut batch = Vec::new();
        batch.extend_from_slice(&heartbeat());
        batch.extend_from_slice(&attitude());
        batch.extend_from_slice(&param());
        let parts = split_frames(&Bytes::from(batch));
        assert_eq!(parts, [heartbeat(), attitude(), param()]);
        assert_eq!(frame_info(&parts[1]).map(|i| i.2), Some(30));
    }

    #[test]
    fn everything_passes_when_it_fits() {
        let mut s = RadioShaper::new(RadioSettings::from_baud(57_600));
        let ticks = run(&mut s, 0, 10, |s, _, now| s.offer(attitude(), now));
        assert_eq!(ticks.iter().flatten().count(), 500);
        assert_eq!(s.stats().thinned_total() + s.stats().dropped_total(), 0);
        assert!((s.scale() - 1.0).abs() < 1e-9);
    }

    #[test]
    fn telemetry_is_thinned_to_the_budget_and_recovers() {
        // 2400 baud = 240 B/s; 50 Hz ATTITUDE alone offers ~2000 B/s.
        let mut s = RadioShaper::new(RadioSettings::from_baud(2_400));
        let ticks = run(&mut s, 0, 20, |s, _, now| s.offer(attitude(), now));
        let last10 = bytes(&ticks[500..]);
        assert!(last10 <= 240 * 10 + s.burst as usize, "{last10}");
        assert!(last10 >= 240 * 10 / 2, "budget left unused: {last10}");
        assert!(s.scale() < 0.2, "{}", s.scale());
        let stats = s.stats();
        assert!(
            stats.thinned.get(&30).copied().unwrap_or(0) > 500,
            "{stats}"
        );
        // Room returns: the source slows to 2 Hz, the scale climbs back to 1.
        let ticks = run(&mut s, 20_000_000, 20, |s, i, now| {
            if i % 25 == 0 {
                s.offer(attitude(), now);
            }
        });
        assert!((s.scale() - 1.0).abs() < 1e-9, "{}", s.scale());
        assert_eq!(ticks[500..].iter().flatten().count(), 20);
    }

    #[test]
    fn a_flood_of_forwarded_telemetry_gives_way_to_the_vehicles() {
        // 57600 baud = 5760 B/s. The vehicle's ATTITUDE at 50 Hz is 2000 B/s; twenty other
        // senders' ATTITUDE at 50 Hz add 13 000 B/s.
        let mut s = RadioShaper::new(RadioSettings::from_baud(57_600));
        s.set_own_overhead((1, 1), 0);
        let flood = |s: &mut RadioShaper, now| {
            s.offer(attitude(), now);
            for comp in 1..=20 {
                s.offer(attitude_from(42, comp), now);
            }
        };
        let ticks = run(&mut s, 0, 30, |s, _, now| flood(s, now));
        let last10 = &ticks[1000..];
        assert!(bytes(last10) <= 5760 * 10 + s.burst as usize);
        let own = |ticks: &[Vec<Bytes>]| {
            ticks
                .iter()
                .flatten()
                .filter(|f| frame_info(f).is_some_and(|(sys, ..)| sys == 1))
                .count()
        };
        // The vehicle's stream keeps its full rate; the forwarded ones share what is left.
        assert!(own(last10) >= 490, "{} of 500", own(last10));
        assert!((s.scale() - 1.0).abs() < 1e-9, "{}", s.scale());
        assert!(s.forwarded_scale() < 0.3, "{}", s.forwarded_scale());
        let forwarded = last10.iter().flatten().count() - own(last10);
        assert!(
            forwarded > 1000,
            "forwarded telemetry starved: {forwarded} in 10 s"
        );
        let stats = s.stats();
        assert!(stats.to_string().contains("(forwarded 0."), "{stats}");
        // The flood ends (each sender at 1 Hz): the forwarded scale recovers too.
        run(&mut s, 30_000_000, 20, |s, i, now| {
            s.offer(attitude(), now);
            if i % 50 == 0 {
                for comp in 1..=20 {
                    s.offer(attitude_from(42, comp), now);
                }
            }
        });
        assert!(
            (s.forwarded_scale() - 1.0).abs() < 1e-9,
            "{}",
            s.forwarded_scale()
        );
        // Too much of the vehicle's own: it is thinned, and forwarded telemetry no less.
        let mut s = RadioShaper::new(RadioSettings::from_baud(2_400));
        s.set_own_overhead((1, 1), 0);
        run(&mut s, 0, 20, |s, _, now| flood(s, now));
        assert!(s.scale() < 0.2, "{}", s.scale());
        assert!(s.forwarded_scale() <= s.scale());
    }

    #[test]
    fn parameters_and_heartbeats_go_before_telemetry() {
        let mut s = RadioShaper::new(RadioSettings::from_baud(9_600)); // 960 B/s
        // A full parameter list (100 × PARAM_VALUE) while ATTITUDE streams at 50 Hz.
        let mut got_params = 0;
        let mut params_done_at = None;
        let mut heartbeat_delays = Vec::new();
        let mut hb_sent_at = None;
        for i in 0..20 * 50u64 {
            let now = i * 20_000;
            s.offer(attitude(), now);
            if i == 50 {
                for _ in 0..100 {
                    s.offer(param(), now);
                }
            }
            if i % 50 == 10 {
                s.offer(heartbeat(), now);
                hb_sent_at = Some(now);
            }
            for f in s.poll(now) {
                match frame_info(&f).map(|x| x.2) {
                    Some(22) => {
                        got_params += 1;
                        if got_params == 100 {
                            params_done_at = Some(now);
                        }
                    }
                    Some(0) => heartbeat_delays.push(now - hb_sent_at.unwrap()),
                    _ => {}
                }
            }
        }
        assert_eq!(got_params, 100);
        // 100 × 37 B at 960 B/s ≈ 3.9 s; telemetry must not stretch it much.
        let took = params_done_at.unwrap() - 1_000_000;
        assert!(took < 5_000_000, "{took}");
        assert_eq!(heartbeat_delays.len(), 20);
        // A heartbeat waits at most for the bucket to hold it (plus one tick).
        assert!(
            heartbeat_delays.iter().all(|&d| d <= 100_000),
            "{heartbeat_delays:?}"
        );
        assert_eq!(
            s.stats().dropped_total(),
            s.stats().dropped.get(&30).copied().unwrap_or(0)
        );
    }

    #[test]
    fn bytes_written_never_exceed_the_budget() {
        let mut s = RadioShaper::new(RadioSettings::from_baud(57_600));
        let sys = frame(&MavMessage::SYS_STATUS(SYS_STATUS_DATA::default()));
        let ticks = run(&mut s, 0, 30, |s, i, now| {
            for _ in 0..4 {
                s.offer(attitude(), now);
            }
            s.offer(sys.clone(), now);
            if i % 10 == 0 {
                for _ in 0..20 {
                    s.offer(param(), now);
                }
            }
        });
        // Every one-second window.
        for w in ticks.windows(50) {
            let n = bytes(w);
            assert!(n as f64 <= 5760.0 + s.burst, "{n}");
        }
        let total = bytes(&ticks);
        assert!(
            total as f64 >= 5760.0 * 30.0 * 0.8,
            "budget unused: {total} {}",
            s.stats()
        );
    }

    #[test]
    fn a_full_queue_drops_and_counts_per_type() {
        let mut s = RadioShaper::new(RadioSettings {
            queue_bytes: 400,
            ..RadioSettings::from_baud(2_400)
        });
        for _ in 0..100 {
            s.offer(param(), 0);
        }
        let queued = 400 / param().len();
        assert_eq!(
            s.stats().dropped.get(&22).copied(),
            Some(100 - queued as u64)
        );
        assert!(s.backlog_bytes() <= 400);
    }

    #[test]
    fn radio_status_slows_down_and_speeds_up_like_ardupilot() {
        let mut s = RadioShaper::new(RadioSettings::from_baud(57_600));
        s.radio_status(10, 200, 190);
        assert_eq!(s.slowdown_us(), 60_000);
        s.radio_status(40, 200, 190);
        assert_eq!(s.slowdown_us(), 80_000);
        s.radio_status(92, 200, 190);
        assert_eq!(s.slowdown_us(), 60_000);
        for _ in 0..100 {
            s.radio_status(5, 0, 0);
        }
        assert!(s.slowdown_us() <= MAX_SLOWDOWN_US + 60_000);
        // With a large slowdown ATTITUDE at 50 Hz is admitted at under 1 Hz.
        let ticks = run(&mut s, 0, 10, |s, _, now| s.offer(attitude(), now));
        let n = ticks.iter().flatten().count();
        assert!(n <= 10, "{n}");
        for _ in 0..200 {
            s.radio_status(99, 0, 0);
        }
        assert_eq!(s.slowdown_us(), 0);
        assert_eq!(s.stats().last_radio_status, Some((99, 0, 0)));
        // Ignored when configured so.
        let mut off = RadioShaper::new(RadioSettings {
            honour_radio_status: false,
            ..RadioSettings::from_baud(57_600)
        });
        off.radio_status(0, 0, 0);
        assert_eq!(off.slowdown_us(), 0);
    }

    #[test]
    fn finalised_frames_are_charged_at_their_final_size() {
        let mut s = RadioShaper::new(RadioSettings::from_baud(2_400)); // 240 B/s, burst 280
        s.set_own_overhead((1, 1), 13);
        for _ in 0..20 {
            s.offer(heartbeat(), 0);
        }
        let mut grown = 0;
        let mut total = 0;
        for i in 0..=100u64 {
            for f in s.poll_with(i * 100_000, |f| {
                let mut v = f.to_vec();
                v.extend_from_slice(&[0; 13]);
                grown += 1;
                Bytes::from(v)
            }) {
                total += f.len();
            }
        }
        assert_eq!(grown, 20);
        assert_eq!(total, 20 * (heartbeat().len() + 13));
        assert_eq!(s.stats().tx_bytes, total as u64);
        // 20 × 34 B at 240 B/s after a 280 B burst: the last one leaves after ~1.7 s.
        let mut s2 = RadioShaper::new(RadioSettings::from_baud(2_400));
        s2.set_own_overhead((1, 1), 13);
        for _ in 0..20 {
            s2.offer(heartbeat(), 0);
        }
        let grow = |f: Bytes| Bytes::from([&f[..], &[0u8; 13]].concat());
        assert_eq!(s2.poll_with(0, grow).len(), 280 / (heartbeat().len() + 13));
        let mut last = 0;
        for i in 1..=40u64 {
            if !s2.poll_with(i * 100_000, grow).is_empty() {
                last = i;
            }
        }
        assert!((15..=20).contains(&last), "{last}");
    }

    #[test]
    fn next_send_time_covers_the_missing_bytes() {
        let mut s = RadioShaper::new(RadioSettings::from_baud(2_400));
        assert_eq!(s.next_send_us(0), None);
        for _ in 0..10 {
            s.offer(param(), 0);
        }
        let sent = s.poll(0);
        assert!(!sent.is_empty());
        let at = s.next_send_us(0).unwrap();
        assert!(at > 0);
        assert!(!s.poll(at).is_empty());
    }
}
