//! MAVLink routing between the endpoints' clients and the vehicle, with mavlink-router's
//! semantics.
//!
//! Every endpoint runs as its own supervised task ([`endpoints`]) and reports
//! [`RouterEvent`]s over one bounded channel: a client appeared (with its bounded send
//! queue), a client left, a frame arrived. A UDP client, a TCP client or a serial port is one
//! client; a UDP server has one client per peer address and a TCP server one per connection.
//!
//! The [`Router`] (owned by the app's loop, next to the vehicle) then applies the rules:
//! - the sender's (system, component) is learnt as living behind that client, and forgotten
//!   after [`crate::config::MavlinkConfig::route_timeout_s`] without a message;
//! - a message with a target system goes only to clients where that target was seen
//!   (exact component if known, else any component of the system); target 0 and untargeted
//!   messages go to every client;
//! - a message is never sent back to the client it came from;
//! - messages for the vehicle's own system (or 0) and component (or 0), and broadcasts, are
//!   also handed to the vehicle ([`Routed::to_vehicle`]).
//!
//! Forwarded frames keep the bytes they arrived with (sender's sequence and signature
//! intact); the vehicle's own messages are encoded as MAVLink 2 (and as MAVLink 1 too when a
//! client reads only that, [`ClientPolicy::mavlink1`]), serialised once and copied to each
//! client with that client's own sequence number. Frames for a client are
//! collected in a batch and leave together at [`Router::flush`] (the app calls it once per
//! loop iteration): one datagram or write of up to [`MAX_BATCH`] bytes by default instead of one per
//! message. Each client's queue is bounded (in batches) and filled with `try_send`: a slow or
//! stuck client loses its own messages (counted per frame in [`ClientStats`]), never slowing
//! the others or the head link.
//!
//! Signing ([`signing`]) is checked first, per client policy ([`ClientPolicy`]): SETUP_SIGNING
//! is taken only from a secure client and never routed; a frame the policy refuses (unsigned
//! command where signing is required, bad signature, replay, stale stream) is counted and
//! goes nowhere, not even into the routing table. The vehicle's frames are signed per client
//! (link id = the client's id) for clients whose policy signs; a radio ([`ClientPolicy::shaped`])
//! numbers and signs them itself as they leave its shaper ([`radio`]).
//!
//! # Layout
//! - [`parser`]: the incremental v1/v2 frame parser (no IO) and the v2 encoder.
//! - [`endpoints`]: the endpoint tasks (UDP client/server, TCP client/server, serial).
//! - [`signing`]: MAVLink 2 signing (key, timestamps, verification, which messages need it).
//! - [`radio`]: the radio-modem shaper of serial endpoints (byte budget, priorities,
//!   telemetry thinning, RADIO_STATUS back-pressure).

pub mod dedup;
pub mod endpoints;
pub mod parser;
pub mod radio;
pub mod signing;

use std::collections::{BTreeMap, HashMap};
use std::fmt;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use bytes::{Bytes, BytesMut};
use mavlink::dialects::development::{LOG_DATA_DATA, MavMessage};
use mavlink::{MavHeader, Message as _, MessageData as _};

pub use parser::{
    MavParser, Parsed, ParserCounters, RawFrame, UndecodedFrame, command_ack_v1, command_ack_v2,
    encode_v2,
};

/// COMMAND_ACK's message id.
const MSG_ID_COMMAND_ACK: u32 = 77;

/// A client's system whose HEARTBEAT has not been seen for this long is forgotten, µs (the
/// vehicle forgets silent ground stations after the same minute).
const FORGET_HEARTBEAT_US: u64 = 60_000_000;

use crate::vehicle::{Dest, EndpointId};
use links::transport::LinkSender;
pub use signing::{Rejection, SharedSigner, Signer, SigningMode};

/// How the router treats one client: its endpoint's signing mode and whether it may install
/// a signing key with SETUP_SIGNING.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ClientPolicy {
    /// Signing of the vehicle's messages and checking of incoming ones.
    pub signing: SigningMode,
    /// SETUP_SIGNING is accepted from this client (a wired, trusted link).
    pub secure: bool,
    /// The endpoint task sets the sequence numbers and signatures of the vehicle's frames
    /// itself, as they leave (a radio that thins frames); the router queues them raw.
    pub shaped: bool,
    /// The bytes per second of a slow link (a serial port: its radio budget, or baud / 10 for
    /// a plain line); `None` for a network client. Bulk senders pace themselves by it (the
    /// vehicle's log download).
    pub link_bytes_s: Option<u32>,
    /// The client reads only MAVLink 1 (`mavlink_version = 1`): the vehicle's frames go to it
    /// as MAVLink 1, unsigned, and what MAVLink 1 cannot carry is left out and counted (the
    /// vehicle's messages with ids above 255, forwarded MAVLink 2 frames).
    pub mavlink1: bool,
}

/// What the endpoint tasks tell the router.
#[derive(Debug)]
pub enum RouterEvent {
    /// A client appeared.
    Added {
        /// Its id, unique for the gateway's lifetime.
        id: EndpointId,
        /// Its description for logs (`tcp-server 127.0.0.1:5760 client 127.0.0.1:40112`).
        name: String,
        /// Its sender: a bounded queue, or a datagram socket written at once.
        tx: LinkSender,
        /// Its counters.
        stats: Arc<ClientStats>,
        /// Its endpoint's signing policy.
        policy: ClientPolicy,
    },
    /// A client left (TCP closed, UDP peer silent for too long).
    Removed {
        /// Its id.
        id: EndpointId,
    },
    /// A frame with a good CRC that the dialect cannot decode arrived (a command number or
    /// an enum value it does not know).
    Undecoded {
        /// The client.
        id: EndpointId,
        /// The frame.
        frame: UndecodedFrame,
    },
    /// A good frame arrived from a client.
    Frame {
        /// The client.
        id: EndpointId,
        /// The frame (boxed: a decoded message is large).
        frame: Box<RawFrame>,
    },
}

/// Counters of one client (all monotonic), shared by its tasks and the router.
#[derive(Debug, Default)]
pub struct ClientStats {
    rx_frames: AtomicU64,
    rx_garbage_bytes: AtomicU64,
    rx_bad_crc: AtomicU64,
    rx_unknown_id: AtomicU64,
    rx_bad_other: AtomicU64,
    tx_frames: AtomicU64,
    tx_dropped: AtomicU64,
    rx_rejected: AtomicU64,
    rx_own_ids: AtomicU64,
    rx_repeated: AtomicU64,
    tx_not_v1: AtomicU64,
    tx_v2_left_out: AtomicU64,
}

/// A copy of [`ClientStats`] at one instant.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ClientStatsSnapshot {
    /// Good frames received.
    pub rx_frames: u64,
    /// Received bytes that were not part of any frame.
    pub rx_garbage_bytes: u64,
    /// Received frames with a wrong CRC.
    pub rx_bad_crc: u64,
    /// Received frames with a message id the dialect does not know.
    pub rx_unknown_id: u64,
    /// Received v2 frames rejected for incompatibility flags this parser does not support.
    pub rx_bad_other: u64,
    /// Frames queued for sending.
    pub tx_frames: u64,
    /// Frames dropped because the client's queue was full.
    pub tx_dropped: u64,
    /// Frames refused by signing (unsigned commands, bad signatures, replays, insecure
    /// SETUP_SIGNING).
    pub rx_rejected: u64,
    /// Frames that claimed to come from the vehicle itself (its own system and component
    /// ids): a routing loop sending its frames back, or another vehicle with the same ids.
    pub rx_own_ids: u64,
    /// Frames whose very bytes had arrived already from another client within
    /// [`dedup::DEDUP_WINDOW_US`]: a routing loop, or one sender on two links.
    pub rx_repeated: u64,
    /// The vehicle's messages not sent to a MAVLink 1 client ([`ClientPolicy::mavlink1`])
    /// because they have no MAVLink 1 form (an id above 255).
    pub tx_not_v1: u64,
    /// Forwarded MAVLink 2 frames not sent to a MAVLink 1 client.
    pub tx_v2_left_out: u64,
}

impl ClientStats {
    /// Stores the parser's counters (called by the reading task after each read).
    pub fn set_parser(&self, c: &ParserCounters) {
        self.rx_frames
            .store(c.frames + c.undecoded, Ordering::Relaxed);
        self.rx_garbage_bytes
            .store(c.garbage_bytes, Ordering::Relaxed);
        self.rx_bad_crc.store(c.bad_crc, Ordering::Relaxed);
        self.rx_unknown_id.store(c.unknown_id, Ordering::Relaxed);
        self.rx_bad_other.store(c.bad_flags, Ordering::Relaxed);
    }

    /// Reads all counters.
    pub fn snapshot(&self) -> ClientStatsSnapshot {
        ClientStatsSnapshot {
            rx_frames: self.rx_frames.load(Ordering::Relaxed),
            rx_garbage_bytes: self.rx_garbage_bytes.load(Ordering::Relaxed),
            rx_bad_crc: self.rx_bad_crc.load(Ordering::Relaxed),
            rx_unknown_id: self.rx_unknown_id.load(Ordering::Relaxed),
            rx_bad_other: self.rx_bad_other.load(Ordering::Relaxed),
            tx_frames: self.tx_frames.load(Ordering::Relaxed),
            tx_dropped: self.tx_dropped.load(Ordering::Relaxed),
            rx_rejected: self.rx_rejected.load(Ordering::Relaxed),
            rx_own_ids: self.rx_own_ids.load(Ordering::Relaxed),
            rx_repeated: self.rx_repeated.load(Ordering::Relaxed),
            tx_not_v1: self.tx_not_v1.load(Ordering::Relaxed),
            tx_v2_left_out: self.tx_v2_left_out.load(Ordering::Relaxed),
        }
    }
}

impl fmt::Display for ClientStatsSnapshot {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "rx {} frames, {} garbage bytes, {} bad CRC, {} unknown id, {} bad other, {} refused by signing, {} with the vehicle's own ids, {} repeated; tx {} frames, {} dropped",
            self.rx_frames,
            self.rx_garbage_bytes,
            self.rx_bad_crc,
            self.rx_unknown_id,
            self.rx_bad_other,
            self.rx_rejected,
            self.rx_own_ids,
            self.rx_repeated,
            self.tx_frames,
            self.tx_dropped
        )?;
        if self.tx_not_v1 > 0 {
            write!(
                f,
                ", {} of the vehicle's messages with no MAVLink 1 form",
                self.tx_not_v1
            )?;
        }
        if self.tx_v2_left_out > 0 {
            write!(
                f,
                ", {} forwarded MAVLink 2 frames left out (MAVLink 1 client)",
                self.tx_v2_left_out
            )?;
        }
        Ok(())
    }
}

/// A client's heartbeat as last seen.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ClientHeartbeat {
    /// Sender system.
    pub system_id: u8,
    /// Sender component.
    pub component_id: u8,
    /// `MAV_TYPE` as a number.
    pub mav_type: u8,
    /// When, µs on the router's clock.
    pub last_us: u64,
    /// Currently considered alive.
    pub alive: bool,
}

struct Client {
    name: String,
    tx: LinkSender,
    stats: Arc<ClientStats>,
    heartbeats: BTreeMap<(u8, u8), ClientHeartbeat>,
    /// Sequence number of the vehicle's next message on this client (per link, as
    /// ArduPilot does, so a client that gets a subset of the streams sees no false loss).
    sequence: u8,
    /// Frames waiting for [`Router::flush`], back to back.
    batch: BytesMut,
    /// How many frames `batch` holds.
    batch_frames: u64,
    /// Largest batch, bytes (0: every frame alone).
    max_batch: usize,
    policy: ClientPolicy,
    /// Link id in the signatures of the vehicle's frames to this client.
    link_id: u8,
    /// Signing rejections already logged, and when.
    rejections_logged: u64,
    rejection_logged_at: Option<std::time::Instant>,
}

impl Client {
    fn new(name: String, tx: LinkSender, stats: Arc<ClientStats>, max_batch: usize) -> Self {
        Self {
            name,
            tx,
            stats,
            heartbeats: BTreeMap::new(),
            sequence: 0,
            batch: BytesMut::new(),
            batch_frames: 0,
            max_batch,
            policy: ClientPolicy::default(),
            link_id: 0,
            rejections_logged: 0,
            rejection_logged_at: None,
        }
    }

    /// Makes room for `len` more bytes in the batch, sending it first if it would outgrow
    /// the largest batch.
    fn reserve(&mut self, len: usize) {
        if !self.batch.is_empty() && self.batch.len() + len > self.max_batch {
            self.flush();
        }
        if self.batch.capacity() - self.batch.len() < len {
            self.batch.reserve(self.max_batch.max(len));
        }
    }

    /// Appends a frame to forward unchanged; `false` if it is left out (a MAVLink 2 frame to
    /// a MAVLink 1 client, counted).
    fn push_forward(&mut self, bytes: &[u8]) -> bool {
        if self.policy.mavlink1 && bytes.first() == Some(&parser::STX_V2) {
            self.stats.tx_v2_left_out.fetch_add(1, Ordering::Relaxed);
            return false;
        }
        self.push_bytes(bytes);
        true
    }

    /// Appends whole frames' bytes as they are.
    fn push_bytes(&mut self, bytes: &[u8]) {
        self.reserve(bytes.len());
        self.batch.extend_from_slice(bytes);
        self.batch_frames += 1;
    }

    /// Appends one of the vehicle's own frames (`own`: unsigned, in MAVLink 2 and, if it
    /// exists there, in MAVLink 1) in this client's version with its sequence number, signed
    /// if the client's policy says so and `signer` has a key (MAVLink 2 only).
    fn push_own(&mut self, own: Own<'_>, signer: Option<&mut Signer>, now: u64) {
        let (raw, signer) = if self.policy.mavlink1 {
            let Some(v1) = own.v1 else {
                self.stats.tx_not_v1.fetch_add(1, Ordering::Relaxed);
                return;
            };
            (v1, None)
        } else {
            (own.v2, signer)
        };
        let extra_crc = own.extra_crc;
        if self.policy.shaped {
            self.push_bytes(raw);
            return;
        }
        let signer = signer.filter(|s| s.has_key() && self.policy.signing != SigningMode::Off);
        let extra = if signer.is_some() {
            signing::SIGNATURE_LEN
        } else {
            0
        };
        self.reserve(raw.len() + extra);
        let at = self.batch.len();
        self.batch.extend_from_slice(raw);
        set_sequence(&mut self.batch[at..], self.sequence, extra_crc);
        if let Some(s) = signer {
            s.sign_in_place(&mut self.batch, at, extra_crc, self.link_id, now);
        }
        self.sequence = self.sequence.wrapping_add(1);
        self.batch_frames += 1;
    }

    /// Counts a signing rejection; logs it at most every 10 s per client.
    fn rejected(&mut self, why: Rejection, msg_id: u32, system: u8, component: u8) {
        let n = self.stats.rx_rejected.fetch_add(1, Ordering::Relaxed) + 1;
        if self
            .rejection_logged_at
            .is_none_or(|t| t.elapsed() >= std::time::Duration::from_secs(10))
        {
            tracing::warn!(
                client = %self.name,
                msg_id,
                system,
                component,
                since_last_report = n - self.rejections_logged,
                "refused: {why}"
            );
            self.rejections_logged = n;
            self.rejection_logged_at = Some(std::time::Instant::now());
        }
    }

    /// A frame from this client dropped for `why`: counted in `counter`, and reported the
    /// first time (the count is in the client's statistics, logged when it goes).
    fn dropped(&self, counter: &AtomicU64, msg_id: u32, sender: (u8, u8), why: &str) {
        if counter.fetch_add(1, Ordering::Relaxed) == 0 {
            tracing::warn!(
                client = %self.name,
                msg_id,
                system = sender.0,
                component = sender.1,
                "{why}"
            );
        }
    }

    /// Sends the batch as one datagram or one write (directly on a UDP socket, else as one
    /// queue entry); counted per frame.
    fn flush(&mut self) {
        if self.batch.is_empty() {
            return;
        }
        let frames = std::mem::take(&mut self.batch_frames);
        match self.tx.try_send_buf(&mut self.batch) {
            Ok(()) => self.stats.tx_frames.fetch_add(frames, Ordering::Relaxed),
            Err(_) => self.stats.tx_dropped.fetch_add(frames, Ordering::Relaxed),
        };
    }
}

/// Default largest batch of frames sent as one datagram or write, bytes: below the 1500-byte
/// Ethernet MTU with IP and UDP headers (ground stations and routers all parse several
/// frames per datagram). A single larger frame is never split. See [`Router::set_max_batch`].
pub const MAX_BATCH: usize = 1400;

/// One of the vehicle's messages, serialised for the clients: unsigned MAVLink 2, and
/// MAVLink 1 if the message exists there and a client needs it.
#[derive(Clone, Copy)]
struct Own<'a> {
    v2: &'a [u8],
    v1: Option<&'a [u8]>,
    extra_crc: u8,
}

/// Rewrites the sequence number of the MAVLink 2 or MAVLink 1 frame `frame` and its CRC.
pub(crate) fn set_sequence(frame: &mut [u8], sequence: u8, extra_crc: u8) {
    let (sequence_at, header_len) = match frame.first() {
        Some(&parser::STX_V2) => (4, 10),
        Some(&parser::STX_V1) => (2, 6),
        _ => return,
    };
    if frame.len() < header_len + 2 {
        return;
    }
    frame[sequence_at] = sequence;
    let crc_at = header_len + usize::from(frame[1]);
    if frame.len() < crc_at + 2 {
        return;
    }
    let crc = mavlink::calculate_crc(&frame[1..crc_at], extra_crc);
    frame[crc_at..crc_at + 2].copy_from_slice(&crc.to_le_bytes());
}

/// What [`Router::route`] decided for one frame.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Routed {
    /// The vehicle should handle the message.
    pub to_vehicle: bool,
    /// The clients it was queued for.
    pub forwarded_to: Vec<EndpointId>,
    /// Refused by signing (then neither handled nor forwarded).
    pub rejected: Option<Rejection>,
    /// The frame carried a signature that the signing key verified (only on endpoints that
    /// check signatures): the vehicle may trust its sender ids.
    pub signed: bool,
}

/// Router-wide counters.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RouterCounters {
    /// Targeted messages whose target lives behind no client (and is not the vehicle).
    pub unroutable: u64,
    /// Routes forgotten because they went stale.
    pub routes_expired: u64,
}

/// The routing table and the clients' send queues.
pub struct Router {
    own_system: u8,
    own_component: u8,
    route_timeout_us: u64,
    heartbeat_timeout_us: u64,
    clients: BTreeMap<EndpointId, Client>,
    routes: HashMap<(u8, u8), (EndpointId, u64)>,
    counters: RouterCounters,
    /// Scratch buffer: each of the vehicle's messages is serialised once, then copied into
    /// the batches of the clients it goes to.
    scratch: Box<mavlink::MAVLinkV2MessageRaw>,
    /// The same in MAVLink 1, for the clients that read only that.
    scratch_v1: Box<mavlink::MAVLinkV1MessageRaw>,
    max_batch: usize,
    signer: SharedSigner,
    /// tlog hook (issue 6 §5): see [`Router::set_tlog`].
    tlog: Option<crate::tlog::TlogTap>,
    /// The frames of the last moments, to drop what a loop brings back.
    recent: dedup::RecentFrames,
}

impl Router {
    /// A router for a vehicle with ids `own_system`/`own_component`.
    pub fn new(
        own_system: u8,
        own_component: u8,
        route_timeout_us: u64,
        heartbeat_timeout_us: u64,
    ) -> Self {
        Self {
            own_system,
            own_component,
            route_timeout_us,
            heartbeat_timeout_us,
            clients: BTreeMap::new(),
            routes: HashMap::new(),
            counters: RouterCounters::default(),
            scratch: Box::new(mavlink::MAVLinkV2MessageRaw::new()),
            scratch_v1: Box::new(mavlink::MAVLinkV1MessageRaw::new()),
            max_batch: MAX_BATCH,
            signer: SharedSigner::default(),
            tlog: None,
            recent: dedup::RecentFrames::new(),
        }
    }

    /// tlog hook (issue 6 §5): from now on every packet the router handles (each frame from a
    /// client once, each of the vehicle's messages once) is also given to `tap`, which never
    /// blocks.
    pub fn set_tlog(&mut self, tap: crate::tlog::TlogTap) {
        self.tlog = Some(tap);
    }

    /// tlog hook (issue 6 §5): the one place packets are handed to the tlog.
    fn tlog_record(&self, bytes: &[u8]) {
        if let Some(tap) = &self.tlog {
            tap.record(bytes);
        }
    }

    /// tlog hook (issue 6 §5): one of the vehicle's own messages (serialised once, before any
    /// client's sequence number), recorded with the tlog's own rising sequence number so the
    /// log reads like one link (`mavlogdump.py --show-loss`).
    fn tlog_record_own(&self, raw: &[u8], extra_crc: u8) {
        if let Some(tap) = &self.tlog {
            let mut packet = raw.to_vec();
            set_sequence(&mut packet, tap.next_sequence(), extra_crc);
            tap.record(&packet);
        }
    }

    /// Uses `signer` (key and timestamps) for the clients whose policy signs or requires
    /// signing.
    pub fn set_signer(&mut self, signer: Signer) {
        *signing::lock(&self.signer) = Some(signer);
    }

    /// The signer, shared with the endpoint tasks that finalise frames themselves.
    pub fn shared_signer(&self) -> SharedSigner {
        self.signer.clone()
    }

    /// Writes the signing timestamp file now (at shutdown; also done every 10 s by
    /// [`Router::expire`] and when the last holder drops the signer).
    pub fn persist_signing(&self) {
        if let Some(s) = signing::lock(&self.signer).as_mut() {
            if let Err(e) = s.persist() {
                tracing::warn!(error = %e, "signing timestamp not saved");
            }
        }
    }

    /// A signing key is present.
    pub fn has_signing_key(&self) -> bool {
        signing::lock(&self.signer)
            .as_ref()
            .is_some_and(Signer::has_key)
    }

    /// Sets the largest batch, bytes, for every client (default [`MAX_BATCH`]; 0 sends every
    /// frame as its own datagram or write).
    pub fn set_max_batch(&mut self, bytes: usize) {
        self.max_batch = bytes;
        for c in self.clients.values_mut() {
            c.max_batch = bytes;
        }
    }

    /// Registers a client with the default policy (no signing, not secure).
    pub fn add(
        &mut self,
        id: EndpointId,
        name: String,
        tx: impl Into<LinkSender>,
        stats: Arc<ClientStats>,
    ) {
        self.add_with(id, name, tx, stats, ClientPolicy::default());
    }

    /// Registers a client with its endpoint's policy.
    pub fn add_with(
        &mut self,
        id: EndpointId,
        name: String,
        tx: impl Into<LinkSender>,
        stats: Arc<ClientStats>,
        policy: ClientPolicy,
    ) {
        let mut c = Client::new(name, tx.into(), stats, self.max_batch);
        c.policy = policy;
        // Link ids distinguish our signed streams per client (wrapping after 255 clients).
        c.link_id = (id.0 & 0xFF) as u8;
        self.clients.insert(id, c);
    }

    /// Forgets a client and its routes; returns its name and final counters.
    pub fn remove(&mut self, id: EndpointId) -> Option<(String, ClientStatsSnapshot)> {
        self.routes.retain(|_, (e, _)| *e != id);
        if let Some(c) = self.clients.get_mut(&id) {
            c.flush();
        }
        self.clients
            .remove(&id)
            .map(|c| (c.name, c.stats.snapshot()))
    }

    /// The clients, with names and counters.
    pub fn clients(&self) -> impl Iterator<Item = (EndpointId, &str, ClientStatsSnapshot)> {
        self.clients
            .iter()
            .map(|(id, c)| (*id, c.name.as_str(), c.stats.snapshot()))
    }

    /// A client's name.
    pub fn name(&self, id: EndpointId) -> &str {
        self.clients.get(&id).map_or("?", |c| c.name.as_str())
    }

    /// Heartbeats seen on a client in the last minute.
    pub fn heartbeats(&self, id: EndpointId) -> Vec<ClientHeartbeat> {
        self.clients
            .get(&id)
            .map(|c| c.heartbeats.values().copied().collect())
            .unwrap_or_default()
    }

    /// Router-wide counters.
    pub fn counters(&self) -> RouterCounters {
        self.counters
    }

    /// Which client a (system, component) was last heard on.
    pub fn route_of(&self, system: u8, component: u8) -> Option<EndpointId> {
        self.routes.get(&(system, component)).map(|(e, _)| *e)
    }

    /// Learns the sender's route, forwards the frame to where it should go and says whether
    /// the vehicle should handle it.
    ///
    /// Signing comes first: SETUP_SIGNING is taken (from a secure client) and never routed;
    /// a frame the client's policy refuses is counted and goes nowhere.
    pub fn route(&mut self, from: EndpointId, frame: &RawFrame, now_us: u64) -> Routed {
        // Frames from 32-bit system ids cannot occur (the parser rejects that flag).
        let sender = (frame.header.system_id as u8, frame.header.component_id);
        if self.is_own_ids(from, sender, frame.msg.message_id()) {
            return Routed::default();
        }
        if let MavMessage::SETUP_SIGNING(setup) = &frame.msg {
            // Once a key is in force, a client that requires signing changes it only with a
            // frame signed with it (an unsigned one is refused like any command there).
            if let Err(why) = self.admit(from, &frame.bytes, frame.msg.message_id(), sender) {
                return Routed {
                    rejected: Some(why),
                    ..Routed::default()
                };
            }
            return self.setup_signing(from, sender, setup);
        }
        let signed = match self.admit(from, &frame.bytes, frame.msg.message_id(), sender) {
            Ok(signed) => signed,
            Err(why) => {
                return Routed {
                    rejected: Some(why),
                    ..Routed::default()
                };
            }
        };
        // After signing, so that a signed replay is reported as one.
        if self.is_repeat(from, sender, &frame.bytes, frame.msg.message_id(), now_us) {
            return Routed::default();
        }
        if let MavMessage::HEARTBEAT(hb) = &frame.msg {
            self.note_heartbeat(from, sender, hb.mavtype as u8, now_us);
        }
        let target = frame
            .target_system()
            .map(|s| (s, frame.target_component().unwrap_or(0)));
        Routed {
            signed,
            ..self.deliver(from, sender, target, &frame.bytes, now_us)
        }
    }

    /// Routes a frame the dialect cannot decode by its header and target bytes, as any other
    /// frame; a command among them that is for the vehicle is answered with COMMAND_ACK
    /// UNSUPPORTED (every command gets an ACK). The vehicle cannot act on the others.
    pub fn route_undecoded(
        &mut self,
        from: EndpointId,
        frame: &UndecodedFrame,
        now_us: u64,
    ) -> Routed {
        let sender = (frame.header.system_id as u8, frame.header.component_id);
        if self.is_own_ids(from, sender, frame.msg_id) {
            return Routed::default();
        }
        if let Err(why) = self.admit(from, &frame.bytes, frame.msg_id, sender) {
            return Routed {
                rejected: Some(why),
                ..Routed::default()
            };
        }
        if self.is_repeat(from, sender, &frame.bytes, frame.msg_id, now_us) {
            return Routed::default();
        }
        let routed = self.deliver(from, sender, frame.target, &frame.bytes, now_us);
        if let (true, Some(command)) = (routed.to_vehicle, frame.command) {
            let unsupported = mavlink::dialects::development::MavResult::MAV_RESULT_UNSUPPORTED;
            let ack = command_ack_v2(
                self.own_header(),
                command,
                unsupported as u8,
                sender.0,
                sender.1,
            );
            let ack_v1 = command_ack_v1(self.own_header(), command, unsupported as u8);
            let extra_crc = MavMessage::extra_crc(MSG_ID_COMMAND_ACK);
            self.tlog_record_own(&ack, extra_crc); // tlog hook (issue 6 §5)
            let now = signing::timestamp_of(std::time::SystemTime::now());
            let mut signer = signing::lock(&self.signer);
            if let Some(c) = self.clients.get_mut(&from) {
                let own = Own {
                    v2: &ack,
                    v1: Some(&ack_v1),
                    extra_crc,
                };
                c.push_own(own, signer.as_mut(), now);
            }
        }
        routed
    }

    /// The frame's sender is the vehicle itself: only its own frames coming back through a
    /// loop (two routers, or a UDP endpoint pointed at ourselves) or another vehicle with the
    /// same ids can send it, and either would corrupt the routes and duplicate the vehicle's
    /// telemetry at every ground station. Counted and dropped, as ArduPilot drops a loopback
    /// of its own messages (`MAVLink_routing.cpp`).
    fn is_own_ids(&mut self, from: EndpointId, sender: (u8, u8), msg_id: u32) -> bool {
        let own = (self.own_system, self.own_component);
        if sender != own {
            return false;
        }
        if let Some(c) = self.clients.get(&from) {
            c.dropped(
                &c.stats.rx_own_ids,
                msg_id,
                own,
                "frames with the vehicle's own system and component ids arrive from this client: \
                 a routing loop sending our frames back, or another vehicle with the same ids; \
                 dropped (neither learnt as a route, nor forwarded, nor handled)",
            );
        }
        true
    }

    /// The frame's very bytes arrived already from another client within the dedup window
    /// ([`dedup`]): a loop brought it back, or its sender is on two links. Counted and dropped.
    fn is_repeat(
        &mut self,
        from: EndpointId,
        sender: (u8, u8),
        bytes: &[u8],
        msg_id: u32,
        now_us: u64,
    ) -> bool {
        if !self.recent.is_repeat(bytes, from.0, now_us) {
            return false;
        }
        if let Some(c) = self.clients.get(&from) {
            c.dropped(
                &c.stats.rx_repeated,
                msg_id,
                sender,
                "a frame arrives here that had arrived already: a routing loop (two routers \
                 pointed at each other) or one sender on two links; repeats are dropped",
            );
        }
        true
    }

    /// Applies client `from`'s signing policy to an incoming frame: whether it carried a
    /// signature that verified, or why it is refused.
    fn admit(
        &mut self,
        from: EndpointId,
        bytes: &[u8],
        msg_id: u32,
        sender: (u8, u8),
    ) -> Result<bool, Rejection> {
        let Some(client) = self.clients.get_mut(&from) else {
            return Ok(false);
        };
        let mut guard = signing::lock(&self.signer);
        let Some(signer) = guard.as_mut().filter(|s| s.has_key()) else {
            return Ok(false);
        };
        let verdict = match client.policy.signing {
            SigningMode::Off => Ok(false),
            _ if signing::is_signed(bytes) => signer.verify(bytes).map(|()| true),
            SigningMode::Require if signing::needs_signature(msg_id) => Err(Rejection::Unsigned),
            _ => Ok(false),
        };
        if let Err(why) = verdict {
            client.rejected(why, msg_id, sender.0, sender.1);
        }
        verdict
    }

    /// SETUP_SIGNING: installs the key if it comes from a secure client and is for us;
    /// never forwarded, never handed to the vehicle.
    fn setup_signing(
        &mut self,
        from: EndpointId,
        sender: (u8, u8),
        setup: &mavlink::dialects::development::SETUP_SIGNING_DATA,
    ) -> Routed {
        let for_us = (setup.target_system == 0 || setup.target_system == self.own_system)
            && (setup.target_component == 0 || setup.target_component == self.own_component);
        let Some(client) = self.clients.get_mut(&from) else {
            return Routed::default();
        };
        if !client.policy.secure {
            client.rejected(
                Rejection::InsecureSetup,
                signing::MSG_ID_SETUP_SIGNING,
                sender.0,
                sender.1,
            );
            return Routed {
                rejected: Some(Rejection::InsecureSetup),
                ..Routed::default()
            };
        }
        if for_us {
            let mut guard = signing::lock(&self.signer);
            let signer = guard.get_or_insert_with(|| {
                Signer::new(
                    None,
                    signing::SignerFiles {
                        key: None,
                        timestamp: None,
                    },
                    0,
                    signing::timestamp_of(std::time::SystemTime::now()),
                )
            });
            match signer.install_key(
                signing::SigningKey::new(setup.secret_key),
                setup.initial_timestamp,
            ) {
                Ok(()) => {
                    tracing::info!(client = %client.name, "signing key installed (SETUP_SIGNING)")
                }
                Err(e) => tracing::warn!(
                    client = %client.name,
                    error = %e,
                    "signing key installed (SETUP_SIGNING) but not saved"
                ),
            }
        }
        Routed::default()
    }

    /// The vehicle's header; the sequence number is set per client.
    fn own_header(&self) -> MavHeader {
        MavHeader {
            system_id: u32::from(self.own_system),
            component_id: self.own_component,
            sequence: 0,
        }
    }

    fn deliver(
        &mut self,
        from: EndpointId,
        sender: (u8, u8),
        target: Option<(u8, u8)>,
        bytes: &Bytes,
        now_us: u64,
    ) -> Routed {
        self.tlog_record(bytes); // tlog hook (issue 6 §5)
        self.routes.insert(sender, (from, now_us));
        let mut routed = Routed::default();
        let targets: Vec<EndpointId> = match target.map(|t| t.0) {
            None | Some(0) => {
                routed.to_vehicle = true;
                self.clients
                    .keys()
                    .copied()
                    .filter(|&e| e != from)
                    .collect()
            }
            Some(sys) => {
                let comp = target.map_or(0, |t| t.1);
                routed.to_vehicle =
                    sys == self.own_system && (comp == 0 || comp == self.own_component);
                let exact: Vec<EndpointId> = if comp == 0 {
                    Vec::new()
                } else {
                    self.routes
                        .get(&(sys, comp))
                        .map(|(e, _)| *e)
                        .into_iter()
                        .collect()
                };
                let mut t = if exact.is_empty() {
                    let mut any: Vec<EndpointId> = self
                        .routes
                        .iter()
                        .filter(|((s, _), _)| *s == sys)
                        .map(|(_, (e, _))| *e)
                        .collect();
                    any.sort();
                    any.dedup();
                    // A component of our own system behind a client is only a candidate when
                    // the message is not the vehicle's alone.
                    if routed.to_vehicle && comp != 0 {
                        any.clear();
                    }
                    any
                } else {
                    exact
                };
                t.retain(|&e| e != from);
                if t.is_empty() && !routed.to_vehicle {
                    self.counters.unroutable += 1;
                }
                t
            }
        };
        for e in targets {
            if let Some(c) = self.clients.get_mut(&e) {
                if c.push_forward(bytes) {
                    routed.forwarded_to.push(e);
                }
            }
        }
        routed
    }

    fn note_heartbeat(&mut self, from: EndpointId, sender: (u8, u8), mav_type: u8, now_us: u64) {
        let Some(client) = self.clients.get_mut(&from) else {
            return;
        };
        let entry = client.heartbeats.entry(sender).or_insert(ClientHeartbeat {
            system_id: sender.0,
            component_id: sender.1,
            mav_type,
            last_us: now_us,
            alive: false,
        });
        if !entry.alive {
            tracing::info!(
                client = %client.name,
                system = sender.0,
                component = sender.1,
                mav_type,
                "heartbeat from a client's system"
            );
        }
        entry.alive = true;
        entry.last_us = now_us;
        entry.mav_type = mav_type;
    }

    /// Encodes one of the vehicle's messages as MAVLink 2 (once; and once as MAVLink 1 if a
    /// MAVLink 1 client of `dest` needs it) and adds it to the batch of each client of
    /// `dest`, with that client's sequence number. Nothing leaves before [`Router::flush`].
    pub fn send(&mut self, dest: Dest, msg: &MavMessage) {
        let header = self.own_header();
        self.scratch.serialize_message(header, msg);
        let raw = self.scratch.raw_bytes();
        let extra_crc = MavMessage::extra_crc(msg.message_id());
        // A log download is a copy of the tlog itself: recording it would only double the
        // file being downloaded.
        if msg.message_id() != LOG_DATA_DATA::ID {
            self.tlog_record_own(raw, extra_crc); // tlog hook (issue 6 §5)
        }
        let wants_v1 = match dest {
            Dest::All => self.clients.values().any(|c| c.policy.mavlink1),
            Dest::Only(e) => self.clients.get(&e).is_some_and(|c| c.policy.mavlink1),
        };
        let v1 = if wants_v1 && crate::vehicle::streams::in_mavlink1(msg.message_id()) {
            self.scratch_v1.serialize_message(header, msg);
            Some(self.scratch_v1.raw_bytes())
        } else {
            None
        };
        let own = Own {
            v2: raw,
            v1,
            extra_crc,
        };
        let mut signer = signing::lock(&self.signer);
        let now = if signer.as_ref().is_some_and(Signer::has_key) {
            signing::timestamp_of(std::time::SystemTime::now())
        } else {
            0
        };
        match dest {
            Dest::All => {
                for c in self.clients.values_mut() {
                    c.push_own(own, signer.as_mut(), now);
                }
            }
            Dest::Only(e) => {
                if let Some(c) = self.clients.get_mut(&e) {
                    c.push_own(own, signer.as_mut(), now);
                }
            }
        }
    }

    /// Sends every client's batch: what one loop iteration produced for a client leaves as
    /// one datagram (or one write) of up to the largest batch. A full queue drops the whole
    /// batch, counted per frame in [`ClientStats`].
    pub fn flush(&mut self) {
        for c in self.clients.values_mut() {
            c.flush();
        }
    }

    /// The head's GPS time (µs since the Unix epoch, from a 3-D fix): the signing timestamp
    /// moves up to it if it is ahead ([`Signer::adopt_gps_time`]); logged when that moves it
    /// by more than a second (the computer's clock is behind).
    pub fn observe_gps_time(&mut self, unix_us: u64) {
        if let Some(s) = signing::lock(&self.signer).as_mut().filter(|s| s.has_key()) {
            let ahead = s.adopt_gps_time(unix_us);
            if ahead > 100_000 {
                tracing::info!(
                    ahead_s = ahead as f64 * 1e-5,
                    "signing timestamp moved up to the GPS time (this computer's clock is behind)"
                );
            }
        }
    }

    /// Forgets stale routes and signing streams, reports lost heartbeats and saves the
    /// signing timestamp now and then.
    pub fn expire(&mut self, now_us: u64) {
        if let Some(s) = signing::lock(&self.signer).as_mut() {
            s.forget_stale_streams();
            if let Err(e) = s.persist_if_due() {
                tracing::warn!(error = %e, "signing timestamp not saved");
            }
        }
        let timeout = self.route_timeout_us;
        let before = self.routes.len();
        self.routes
            .retain(|_, (_, seen)| now_us.saturating_sub(*seen) <= timeout);
        self.counters.routes_expired += (before - self.routes.len()) as u64;
        for c in self.clients.values_mut() {
            // A system silent for a minute is forgotten (random sender ids must not grow the
            // map for ever); it is reported again if it comes back.
            c.heartbeats
                .retain(|_, hb| now_us.saturating_sub(hb.last_us) < FORGET_HEARTBEAT_US);
            for hb in c.heartbeats.values_mut() {
                if hb.alive && now_us.saturating_sub(hb.last_us) > self.heartbeat_timeout_us {
                    hb.alive = false;
                    tracing::info!(
                        client = %c.name,
                        system = hb.system_id,
                        component = hb.component_id,
                        "client heartbeat lost"
                    );
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::development::{
        COMMAND_LONG_DATA, HEARTBEAT_DATA, MavCmd, MavResult, PARAM_REQUEST_LIST_DATA,
    };
    use tokio::sync::mpsc;

    fn frame(sys: u8, comp: u8, msg: MavMessage) -> RawFrame {
        let bytes = encode_v2(
            MavHeader {
                system_id: u32::from(sys),
                component_id: comp,
                sequence: 0,
            },
            &msg,
        );
        let mut p = MavParser::new();
        p.push(&bytes);
        p.next_frame().unwrap()
    }

    fn hb() -> MavMessage {
        MavMessage::HEARTBEAT(HEARTBEAT_DATA::default())
    }

    fn cmd(sys: u8, comp: u8) -> MavMessage {
        MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            target_system: sys,
            target_component: comp,
            command: MavCmd::MAV_CMD_REQUEST_MESSAGE,
            ..Default::default()
        })
    }

    struct Fixture {
        router: Router,
        rx: Vec<mpsc::Receiver<Bytes>>,
        stats: Vec<Arc<ClientStats>>,
    }

    fn fixture(n: u32, queue: usize) -> Fixture {
        let mut router = Router::new(1, 1, 1_000_000, 3_500_000);
        let mut rx = Vec::new();
        let mut stats = Vec::new();
        for i in 0..n {
            let (t, r) = mpsc::channel(queue);
            let s = Arc::new(ClientStats::default());
            router.add(EndpointId(i), format!("c{i}"), t, s.clone());
            rx.push(r);
            stats.push(s);
        }
        Fixture { router, rx, stats }
    }

    /// Frames waiting in a client's queue (after a flush).
    fn pending(r: &mut mpsc::Receiver<Bytes>) -> usize {
        let mut p = MavParser::new();
        let mut n = 0;
        while let Ok(b) = r.try_recv() {
            p.push(&b);
            while p.next_frame().is_some() {
                n += 1;
            }
        }
        n
    }

    #[test]
    fn broadcast_reaches_everyone_but_its_origin_and_the_vehicle() {
        let mut f = fixture(3, 8);
        let r = f.router.route(EndpointId(0), &frame(255, 190, hb()), 0);
        f.router.flush();
        assert!(r.to_vehicle);
        assert_eq!(r.forwarded_to, [EndpointId(1), EndpointId(2)]);
        assert_eq!(pending(&mut f.rx[0]), 0);
        assert_eq!(pending(&mut f.rx[1]), 1);
    }

    #[test]
    fn frames_with_the_vehicles_own_ids_are_dropped_and_counted() {
        let mut f = fixture(3, 8);
        // Client 1 sends our own frames back (a loop), twice.
        for t in [0, 10] {
            let r = f.router.route(EndpointId(1), &frame(1, 1, hb()), t);
            assert_eq!(r, Routed::default());
        }
        f.router.flush();
        assert_eq!(f.router.route_of(1, 1), None);
        assert_eq!(pending(&mut f.rx[0]), 0);
        assert_eq!(pending(&mut f.rx[2]), 0);
        assert_eq!(f.stats[1].snapshot().rx_own_ids, 2);
        assert!(
            f.stats[1]
                .snapshot()
                .to_string()
                .contains("2 with the vehicle's own ids")
        );
        // A command for the vehicle still goes to the vehicle alone.
        let r = f
            .router
            .route(EndpointId(0), &frame(255, 190, cmd(1, 1)), 20);
        assert!(r.to_vehicle);
        assert!(r.forwarded_to.is_empty());
        // Another component of our system (a companion) is routed as any sender.
        let r = f.router.route(EndpointId(1), &frame(1, 191, hb()), 30);
        assert!(r.to_vehicle);
        assert_eq!(r.forwarded_to, [EndpointId(0), EndpointId(2)]);
        assert_eq!(f.router.route_of(1, 191), Some(EndpointId(1)));
    }

    #[test]
    fn a_frame_a_loop_brings_back_is_dropped_once_and_counted() {
        let mut f = fixture(3, 8);
        let text = MavMessage::STATUSTEXT(mavlink::dialects::development::STATUSTEXT_DATA {
            text: mavlink::types::CharArray::new(*b"loop probe\0\0\0\0\0\0\0\0\0\0\0\0\0\0\0\0\0\0\0\0\0\0\0\0\0\0\0\0\0\0\0\0\0\0\0\0\0\0\0\0"),
            ..Default::default()
        });
        let probe = frame(255, 190, text);
        let r = f.router.route(EndpointId(0), &probe, 1_000);
        assert_eq!(r.forwarded_to, [EndpointId(1), EndpointId(2)]);
        // Client 2 is a second router that sends it back a millisecond later, and again.
        for t in [2_000, 3_000] {
            let r = f.router.route(EndpointId(2), &probe, t);
            assert_eq!(r, Routed::default());
        }
        assert_eq!(f.stats[2].snapshot().rx_repeated, 2);
        assert!(f.stats[2].snapshot().to_string().contains("2 repeated"));
        // The route of its sender stays where it was.
        assert_eq!(f.router.route_of(255, 190), Some(EndpointId(0)));
        // Its sender sending the very same bytes again (a sequence number left at 0) is
        // routed as usual.
        let r = f.router.route(EndpointId(0), &probe, 4_000);
        assert_eq!(r.forwarded_to, [EndpointId(1), EndpointId(2)]);
        // The same bytes long after the window are a frame like any other.
        let later = 1_000 + dedup::DEDUP_WINDOW_US + 1;
        let r = f.router.route(EndpointId(0), &probe, later);
        assert_eq!(r.forwarded_to, [EndpointId(1), EndpointId(2)]);
    }

    #[test]
    fn targeted_goes_only_where_the_target_lives() {
        let mut f = fixture(3, 8);
        f.router.route(EndpointId(1), &frame(42, 1, hb()), 0);
        f.router.route(EndpointId(2), &frame(43, 1, hb()), 0);
        for r in &mut f.rx {
            pending(r);
        }
        let r = f
            .router
            .route(EndpointId(0), &frame(255, 190, cmd(42, 1)), 10);
        assert!(!r.to_vehicle);
        assert_eq!(r.forwarded_to, [EndpointId(1)]);
        // Component not heard yet: any client with that system.
        let r = f
            .router
            .route(EndpointId(0), &frame(255, 190, cmd(43, 100)), 10);
        assert_eq!(r.forwarded_to, [EndpointId(2)]);
        // Unknown system: nowhere, counted.
        let r = f
            .router
            .route(EndpointId(0), &frame(255, 190, cmd(99, 1)), 10);
        assert!(r.forwarded_to.is_empty());
        assert_eq!(f.router.counters().unroutable, 1);
    }

    #[test]
    fn messages_for_the_vehicle_stay_with_the_vehicle() {
        let mut f = fixture(2, 8);
        f.router.route(EndpointId(1), &frame(255, 190, hb()), 0);
        for (sys, comp, vehicle) in [(1, 1, true), (1, 0, true), (0, 0, true), (1, 2, false)] {
            let msg = MavMessage::PARAM_REQUEST_LIST(PARAM_REQUEST_LIST_DATA {
                target_system: sys,
                target_component: comp,
            });
            let r = f.router.route(EndpointId(0), &frame(254, 190, msg), 0);
            assert_eq!(r.to_vehicle, vehicle, "{sys}/{comp}");
            if sys == 1 {
                assert!(r.forwarded_to.is_empty(), "{sys}/{comp}");
            } else {
                assert_eq!(r.forwarded_to, [EndpointId(1)]);
            }
        }
    }

    #[test]
    fn stale_routes_are_forgotten() {
        let mut f = fixture(2, 8);
        f.router.route(EndpointId(1), &frame(42, 1, hb()), 0);
        assert_eq!(f.router.route_of(42, 1), Some(EndpointId(1)));
        f.router.expire(500_000);
        assert_eq!(f.router.route_of(42, 1), Some(EndpointId(1)));
        f.router.expire(1_500_001);
        assert_eq!(f.router.route_of(42, 1), None);
        assert_eq!(f.router.counters().routes_expired, 1);
        let r = f
            .router
            .route(EndpointId(0), &frame(255, 190, cmd(42, 1)), 1_600_000);
        assert!(r.forwarded_to.is_empty());
    }

    #[test]
    fn removed_client_takes_its_routes() {
        let mut f = fixture(2, 8);
        f.router.route(EndpointId(1), &frame(42, 1, hb()), 0);
        f.router.remove(EndpointId(1)).unwrap();
        assert_eq!(f.router.route_of(42, 1), None);
    }

    #[test]
    fn a_full_queue_drops_only_its_own_messages() {
        let mut f = fixture(2, 2);
        for _ in 0..10 {
            f.router.send(Dest::All, &hb());
            f.router.flush();
            pending(&mut f.rx[1]);
        }
        let stuck = f.stats[0].snapshot();
        let ok = f.stats[1].snapshot();
        assert_eq!((stuck.tx_frames, stuck.tx_dropped), (2, 8));
        assert_eq!((ok.tx_frames, ok.tx_dropped), (10, 0));
    }

    #[test]
    fn vehicle_messages_are_v2_from_its_ids_with_rising_sequence() {
        let mut f = fixture(1, 8);
        f.router.send(Dest::Only(EndpointId(0)), &hb());
        f.router.send(Dest::Only(EndpointId(0)), &hb());
        f.router.flush();
        let mut p = MavParser::new();
        // Both in one batch.
        p.push(&f.rx[0].try_recv().unwrap());
        assert!(f.rx[0].try_recv().is_err());
        let a = p.next_frame().unwrap();
        let b = p.next_frame().unwrap();
        assert_eq!(p.counters().rejected(), 0);
        assert_eq!(a.version, mavlink::MavlinkVersion::V2);
        assert_eq!((a.header.system_id, a.header.component_id), (1, 1));
        assert_eq!(b.header.sequence, a.header.sequence.wrapping_add(1));
    }

    /// Every frame in what client `rx` was sent since the last call.
    fn received(rx: &mut mpsc::Receiver<Bytes>) -> Vec<RawFrame> {
        let mut p = MavParser::new();
        let mut out = Vec::new();
        while let Ok(b) = rx.try_recv() {
            p.push(&b);
            while let Some(f) = p.next_frame() {
                out.push(f);
            }
        }
        assert_eq!(p.counters().rejected(), 0);
        out
    }

    /// A MAVLink 1 client (`mavlink_version = 1`) beside a MAVLink 2 one: the vehicle's frames
    /// reach it as MAVLink 1 with its own contiguous sequence, unsigned even on a signing
    /// endpoint with a key; what MAVLink 1 cannot carry (an id above 255, a forwarded MAVLink
    /// 2 frame) is left out and counted; its own MAVLink 1 frames are forwarded as they are.
    #[test]
    fn a_mavlink1_client_gets_the_vehicle_in_mavlink1_and_nothing_it_cannot_read() {
        use mavlink::MavlinkVersion::{V1, V2};
        use mavlink::dialects::development::{ATTITUDE_DATA, CURRENT_MODE_DATA};
        let mut f = fixture(1, 64);
        let (t, r) = mpsc::channel(64);
        let s = Arc::new(ClientStats::default());
        let v1 = ClientPolicy {
            signing: SigningMode::Require,
            mavlink1: true,
            ..ClientPolicy::default()
        };
        f.router
            .add_with(EndpointId(1), "v1".into(), t, s.clone(), v1);
        f.rx.push(r);
        f.stats.push(s);
        f.router.set_signer(Signer::new(
            Some(signing::SigningKey::new([7; 32])),
            signing::SignerFiles {
                key: None,
                timestamp: None,
            },
            0,
            signing::timestamp_of(std::time::SystemTime::now()),
        ));
        let attitude = MavMessage::ATTITUDE(ATTITUDE_DATA {
            roll: 0.25,
            ..Default::default()
        });
        let current_mode = MavMessage::CURRENT_MODE(CURRENT_MODE_DATA::default());
        for m in [&hb(), &attitude, &current_mode, &attitude] {
            f.router.send(Dest::All, m);
        }
        f.router.flush();
        let v2_frames = received(&mut f.rx[0]);
        assert_eq!(v2_frames.len(), 4);
        assert!(v2_frames.iter().all(|x| x.version == V2));
        let v1_frames = received(&mut f.rx[1]);
        let ids: Vec<u32> = v1_frames.iter().map(|x| x.msg.message_id()).collect();
        assert_eq!(ids, [0, 30, 30], "CURRENT_MODE (436) has no MAVLink 1 form");
        for (i, x) in v1_frames.iter().enumerate() {
            assert_eq!(x.version, V1);
            assert_eq!(x.bytes[0], 0xFE);
            assert_eq!(x.header.sequence, i as u8, "contiguous: no false loss");
            assert_eq!((x.header.system_id, x.header.component_id), (1, 1));
        }
        assert_eq!(v1_frames[1].msg, attitude);
        assert_eq!(f.stats[1].snapshot().tx_not_v1, 1);
        // A ground station's MAVLink 2 heartbeat reaches the other client but not this one;
        // the MAVLink 1 client's own frame is forwarded unchanged.
        let r = f.router.route(EndpointId(0), &frame(255, 190, hb()), 0);
        assert!(r.forwarded_to.is_empty(), "left out, not queued");
        let mut p = MavParser::new();
        p.push(&parser::encode_v1(
            MavHeader {
                system_id: 254,
                component_id: 190,
                sequence: 9,
            },
            &hb(),
        ));
        let from_v1 = p.next_frame().unwrap();
        f.router.route(EndpointId(1), &from_v1, 0);
        f.router.flush();
        assert!(received(&mut f.rx[1]).is_empty());
        let snap = f.stats[1].snapshot();
        assert_eq!((snap.tx_not_v1, snap.tx_v2_left_out), (1, 1));
        let forwarded = received(&mut f.rx[0]);
        assert_eq!(forwarded.len(), 1);
        assert_eq!(forwarded[0].bytes, from_v1.bytes);
        let shown = snap.to_string();
        assert!(
            shown.contains("1 of the vehicle's messages with no MAVLink 1 form")
                && shown.contains("1 forwarded MAVLink 2 frames left out"),
            "{shown}"
        );
    }

    /// A COMMAND_LONG with command number 31337 (no dialect knows it) from `sender` to
    /// (`target_system`, 1), in MAVLink `version`, as the parser hands it out.
    fn unknown_command(
        sender: (u8, u8),
        target_system: u8,
        version: mavlink::MavlinkVersion,
    ) -> UndecodedFrame {
        let known = MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            target_system,
            target_component: 1,
            command: MavCmd::MAV_CMD_REQUEST_MESSAGE,
            ..Default::default()
        });
        let header = MavHeader {
            system_id: u32::from(sender.0),
            component_id: sender.1,
            sequence: 0,
        };
        let (mut raw, payload_at) = match version {
            mavlink::MavlinkVersion::V2 => (encode_v2(header, &known).to_vec(), 10),
            mavlink::MavlinkVersion::V1 => (parser::encode_v1(header, &known).to_vec(), 6),
        };
        let len = usize::from(raw[1]);
        raw[payload_at + 28..payload_at + 30].copy_from_slice(&31337u16.to_le_bytes());
        let crc = mavlink::calculate_crc(&raw[1..payload_at + len], MavMessage::extra_crc(76));
        raw[payload_at + len..payload_at + len + 2].copy_from_slice(&crc.to_le_bytes());
        let mut p = MavParser::new();
        p.push(&raw);
        let Some(Parsed::Undecoded(u)) = p.next() else {
            panic!("not handed out as undecoded")
        };
        u
    }

    /// Every command gets an ACK, also one whose number the dialect does not know: the router
    /// answers it UNSUPPORTED, in the asker's MAVLink version, when it is for the vehicle.
    #[test]
    fn commands_the_dialect_cannot_decode_are_answered_unsupported_in_the_askers_version() {
        use mavlink::MavlinkVersion::{V1, V2};
        let mut f = fixture(1, 64);
        let (t, r) = mpsc::channel(64);
        let v1 = ClientPolicy {
            mavlink1: true,
            ..ClientPolicy::default()
        };
        f.router.add_with(
            EndpointId(1),
            "v1".into(),
            t,
            Arc::new(ClientStats::default()),
            v1,
        );
        f.rx.push(r);
        for (client, version) in [(0, V2), (1, V1)] {
            let routed = f.router.route_undecoded(
                EndpointId(client),
                &unknown_command((255, 190), 1, version),
                0,
            );
            assert!(routed.to_vehicle);
            f.router.flush();
            // The ACK does not decode either (its `command` is the unknown number): read the
            // parser's undecoded frame, whose CRC checked out.
            let mut p = MavParser::new();
            p.push(&f.rx[client as usize].try_recv().unwrap());
            let Some(Parsed::Undecoded(ack)) = p.next() else {
                panic!("{version:?}: no ACK")
            };
            assert!(p.next().is_none() && f.rx[client as usize].try_recv().is_err());
            // MAVLink 1's COMMAND_ACK has no target fields (MAVLink 2 extensions).
            let (stx, payload_at, target) = if version == V2 {
                (0xFD, 10, (255, 190))
            } else {
                (0xFE, 6, (0, 0))
            };
            assert_eq!((ack.msg_id, ack.target), (77, Some(target)), "{version:?}");
            assert_eq!(ack.bytes[0], stx, "{version:?}");
            let payload = &ack.bytes[payload_at..];
            assert_eq!(u16::from_le_bytes([payload[0], payload[1]]), 31337);
            assert_eq!(payload[2], MavResult::MAV_RESULT_UNSUPPORTED as u8);
        }
        // Another system's command is routed, not answered.
        f.router.route(EndpointId(1), &frame(42, 1, hb()), 0);
        f.router.flush();
        assert_eq!(received(&mut f.rx[0]).len(), 1, "system 42's heartbeat");
        let routed =
            f.router
                .route_undecoded(EndpointId(0), &unknown_command((255, 190), 42, V2), 0);
        f.router.flush();
        assert!(!routed.to_vehicle);
        assert!(received(&mut f.rx[0]).is_empty());
        assert!(
            routed.forwarded_to.is_empty(),
            "a MAVLink 2 frame to a MAVLink 1 client"
        );
    }

    #[test]
    fn heartbeat_tracked_and_lost() {
        let mut f = fixture(1, 8);
        f.router.route(EndpointId(0), &frame(255, 190, hb()), 0);
        assert!(f.router.heartbeats(EndpointId(0))[0].alive);
        f.router.expire(4_000_000);
        assert!(!f.router.heartbeats(EndpointId(0))[0].alive);
    }

    #[test]
    fn systems_silent_for_a_minute_are_forgotten() {
        let mut f = fixture(1, 8);
        // A client whose frames carry ever new sender ids (a flood of random frames).
        for sys in 0..=255u8 {
            for comp in [1, 190] {
                f.router.route(EndpointId(0), &frame(sys, comp, hb()), 0);
            }
        }
        // All but the vehicle's own ids (1/1), which are dropped.
        assert_eq!(f.router.heartbeats(EndpointId(0)).len(), 511);
        // One of them keeps sending; the rest stay silent.
        for s in 1..=70u64 {
            f.router
                .route(EndpointId(0), &frame(255, 190, hb()), s * 1_000_000);
            f.router.expire(s * 1_000_000);
            if s < 60 {
                assert_eq!(f.router.heartbeats(EndpointId(0)).len(), 511, "{s} s");
            }
        }
        let left = f.router.heartbeats(EndpointId(0));
        assert_eq!(left.len(), 1);
        assert_eq!((left[0].system_id, left[0].component_id), (255, 190));
        assert!(left[0].alive);
    }

    #[test]
    fn one_poll_leaves_as_one_batch_per_client_within_the_limit() {
        let mut f = fixture(2, 64);
        let text = MavMessage::STATUSTEXT(mavlink::dialects::development::STATUSTEXT_DATA {
            severity: mavlink::dialects::development::MavSeverity::MAV_SEVERITY_INFO,
            text: mavlink::types::CharArray::new([b'x'; 50]),
            ..Default::default()
        });
        // 3 small messages: one datagram each.
        for _ in 0..3 {
            f.router.send(Dest::All, &hb());
        }
        f.router.flush();
        for rx in &mut f.rx {
            let b = rx.try_recv().unwrap();
            assert_eq!(b.len(), 3 * encode_v2(MavHeader::default(), &hb()).len());
            assert!(rx.try_recv().is_err());
        }
        // 100 larger ones: several batches, none above the limit, every frame intact.
        for _ in 0..100 {
            f.router.send(Dest::Only(EndpointId(1)), &text);
        }
        f.router.flush();
        let mut p = MavParser::new();
        let mut batches = 0;
        while let Ok(b) = f.rx[1].try_recv() {
            assert!(b.len() <= MAX_BATCH, "{}", b.len());
            p.push(&b);
            batches += 1;
        }
        let frames: Vec<RawFrame> = std::iter::from_fn(|| p.next_frame()).collect();
        assert_eq!(frames.len(), 100);
        assert!(
            batches >= 100 * frames[0].bytes.len() / MAX_BATCH,
            "{batches}"
        );
        assert_eq!(p.counters().rejected(), 0);
        assert_eq!(f.stats[1].snapshot().tx_frames, 103);
        assert!(f.rx[0].try_recv().is_err());
    }

    #[test]
    fn batching_off_sends_every_frame_alone() {
        let mut f = fixture(1, 64);
        f.router.set_max_batch(0);
        for _ in 0..3 {
            f.router.send(Dest::All, &hb());
        }
        f.router.flush();
        let mut n = 0;
        while f.rx[0].try_recv().is_ok() {
            n += 1;
        }
        assert_eq!(n, 3);
    }

    #[test]
    fn sequence_numbers_are_per_client() {
        let mut f = fixture(2, 64);
        for i in 0..5 {
            let dest = if i % 2 == 0 {
                Dest::All
            } else {
                Dest::Only(EndpointId(1))
            };
            f.router.send(dest, &hb());
        }
        f.router.flush();
        for (i, expect) in [(0, vec![0u8, 1, 2]), (1, vec![0, 1, 2, 3, 4])] {
            let mut p = MavParser::new();
            p.push(&f.rx[i].try_recv().unwrap());
            let seqs: Vec<u8> = std::iter::from_fn(|| p.next_frame())
                .map(|f| f.header.sequence)
                .collect();
            // Every CRC still checks out after the sequence was patched in.
            assert_eq!(p.counters().rejected(), 0);
            assert_eq!(seqs, expect, "client {i}");
        }
    }

    #[test]
    fn forwarded_frames_keep_their_bytes_inside_a_batch() {
        let mut f = fixture(2, 64);
        let a = frame(42, 1, hb());
        let b = frame(42, 1, cmd(0, 0));
        f.router.route(EndpointId(0), &a, 0);
        f.router.route(EndpointId(0), &b, 0);
        f.router.send(Dest::All, &hb());
        f.router.flush();
        let got = f.rx[1].try_recv().unwrap();
        assert_eq!(&got[..a.bytes.len()], &a.bytes[..]);
        assert_eq!(
            &got[a.bytes.len()..a.bytes.len() + b.bytes.len()],
            &b.bytes[..]
        );
    }

    mod signed {
        use super::*;
        use crate::router::signing::{SignerFiles, SigningKey, timestamp_of};
        use mavlink::dialects::development::{RADIO_STATUS_DATA, SETUP_SIGNING_DATA};

        const KEY: [u8; 32] = [42; 32];

        fn no_files() -> SignerFiles {
            SignerFiles {
                key: None,
                timestamp: None,
            }
        }

        fn now() -> u64 {
            timestamp_of(std::time::SystemTime::now())
        }

        /// Client 0 requires signing, 1 signs, 2 is off; the router has the key.
        fn fixture3() -> Fixture {
            let mut f = fixture(0, 64);
            for (i, mode) in [SigningMode::Require, SigningMode::Sign, SigningMode::Off]
                .into_iter()
                .enumerate()
            {
                let (t, r) = mpsc::channel(64);
                let s = Arc::new(ClientStats::default());
                let policy = ClientPolicy {
                    signing: mode,
                    secure: i == 2,
                    shaped: false,
                    link_bytes_s: None,
                    mavlink1: false,
                };
                f.router
                    .add_with(EndpointId(i as u32), format!("c{i}"), t, s.clone(), policy);
                f.rx.push(r);
                f.stats.push(s);
            }
            f.router.set_signer(Signer::new(
                Some(SigningKey::new(KEY)),
                no_files(),
                0,
                now(),
            ));
            f
        }

        /// `msg` from 255/190 signed by a peer holding KEY.
        fn signed_frame(peer: &mut Signer, msg: MavMessage) -> RawFrame {
            let raw = encode_v2(
                MavHeader {
                    system_id: 255,
                    component_id: 190,
                    sequence: 0,
                },
                &msg,
            );
            let mut buf = BytesMut::from(&raw[..]);
            peer.sign_in_place(
                &mut buf,
                0,
                MavMessage::extra_crc(msg.message_id()),
                1,
                now(),
            );
            let mut p = MavParser::new();
            p.push(&buf);
            p.next_frame().unwrap()
        }

        #[test]
        fn unsigned_commands_are_refused_where_signing_is_required() {
            let mut f = fixture3();
            let r = f
                .router
                .route(EndpointId(0), &frame(255, 190, cmd(1, 1)), 0);
            assert_eq!(r.rejected, Some(Rejection::Unsigned));
            assert!(!r.to_vehicle && r.forwarded_to.is_empty());
            assert_eq!(f.stats[0].snapshot().rx_rejected, 1);
            // No route learnt from a refused frame.
            assert_eq!(f.router.route_of(255, 190), None);
            // Heartbeats and the radio's own RADIO_STATUS pass unsigned.
            let r = f.router.route(EndpointId(0), &frame(255, 190, hb()), 0);
            assert!(r.rejected.is_none() && r.to_vehicle);
            let radio = MavMessage::RADIO_STATUS(RADIO_STATUS_DATA {
                txbuf: 80,
                ..Default::default()
            });
            let r = f.router.route(EndpointId(0), &frame(51, 68, radio), 0);
            assert!(r.rejected.is_none());
            assert_eq!(r.forwarded_to, [EndpointId(1), EndpointId(2)]);
            // An unsigned command is fine where signing is only used, or off.
            for c in [1, 2] {
                let r = f
                    .router
                    .route(EndpointId(c), &frame(249 + c as u8, 190, cmd(1, 1)), 0);
                assert!(r.rejected.is_none() && r.to_vehicle, "client {c}");
            }
        }

        #[test]
        fn signed_commands_pass_once_and_replays_are_refused() {
            let mut f = fixture3();
            let mut peer = Signer::new(Some(SigningKey::new(KEY)), no_files(), 0, now());
            let good = signed_frame(&mut peer, cmd(1, 1));
            let r = f.router.route(EndpointId(0), &good, 0);
            assert!(r.rejected.is_none() && r.to_vehicle && r.signed, "{r:?}");
            let again = f.router.route(EndpointId(0), &good, 1);
            assert_eq!(again.rejected, Some(Rejection::Replayed));
            // The vehicle is told which frames were signed: a heartbeat signed on a sign-only
            // client is; the same unsigned, or signed where signatures are not looked at
            // (off), is not.
            let signed_hb = signed_frame(&mut peer, hb());
            assert!(f.router.route(EndpointId(1), &signed_hb, 0).signed);
            let r = f.router.route(EndpointId(1), &frame(255, 190, hb()), 0);
            assert!(r.to_vehicle && !r.signed, "{r:?}");
            let r = f
                .router
                .route(EndpointId(2), &signed_frame(&mut peer, hb()), 0);
            assert!(r.to_vehicle && !r.signed, "{r:?}");
            // A different key is a bad signature, also on a sign-only client.
            let mut stranger = Signer::new(Some(SigningKey::new([1; 32])), no_files(), 0, now());
            let bad = signed_frame(&mut stranger, cmd(1, 1));
            let r = f.router.route(EndpointId(1), &bad, 0);
            assert_eq!(r.rejected, Some(Rejection::BadSignature));
            // An off client does not look at signatures at all.
            let r = f.router.route(EndpointId(2), &bad, 0);
            assert!(r.rejected.is_none() && !r.signed);
        }

        #[test]
        fn vehicle_messages_are_signed_for_signing_clients_only() {
            let mut f = fixture3();
            f.router.send(Dest::All, &hb());
            f.router.send(Dest::All, &hb());
            f.router.flush();
            let mut peer = Signer::new(Some(SigningKey::new(KEY)), no_files(), 0, now());
            for (i, signed) in [(0, true), (1, true), (2, false)] {
                let mut p = MavParser::new();
                p.push(&f.rx[i].try_recv().unwrap());
                let frames: Vec<RawFrame> = std::iter::from_fn(|| p.next_frame()).collect();
                assert_eq!(frames.len(), 2, "client {i}");
                for fr in &frames {
                    assert_eq!(signing::is_signed(&fr.bytes), signed, "client {i}");
                    if signed {
                        assert_eq!(peer.verify(&fr.bytes), Ok(()), "client {i}");
                        assert_eq!(fr.bytes[fr.bytes.len() - 13], i as u8, "link id");
                    }
                }
            }
        }

        #[test]
        fn shaped_clients_get_the_vehicles_frames_raw() {
            let mut f = fixture(0, 64);
            let (t, r) = mpsc::channel(64);
            let policy = ClientPolicy {
                signing: SigningMode::Require,
                secure: false,
                shaped: true,
                link_bytes_s: Some(5760),
                mavlink1: false,
            };
            f.router.add_with(
                EndpointId(0),
                "radio".into(),
                t,
                Arc::new(ClientStats::default()),
                policy,
            );
            f.rx.push(r);
            f.router.set_signer(Signer::new(
                Some(SigningKey::new(KEY)),
                no_files(),
                0,
                now(),
            ));
            // A MAVLink 1 radio beside it.
            let (t, r) = mpsc::channel(64);
            let v1_stats = Arc::new(ClientStats::default());
            let v1 = ClientPolicy {
                mavlink1: true,
                ..policy
            };
            f.router
                .add_with(EndpointId(1), "radio v1".into(), t, v1_stats.clone(), v1);
            f.rx.push(r);
            f.router.send(Dest::All, &hb());
            f.router.send(Dest::All, &hb());
            f.router.flush();
            let got = f.rx[0].try_recv().unwrap();
            let one = encode_v2(f.router.own_header(), &hb());
            assert_eq!(&got[..], [one.clone(), one].concat().as_slice());
            // Raw (the radio sequences them), unsigned, MAVLink 1.
            let got = f.rx[1].try_recv().unwrap();
            let one = parser::encode_v1(f.router.own_header(), &hb());
            assert_eq!(&got[..], [one.clone(), one].concat().as_slice());
            let current_mode = MavMessage::CURRENT_MODE(Default::default());
            f.router.send(Dest::Only(EndpointId(1)), &current_mode);
            f.router.flush();
            assert!(f.rx[1].try_recv().is_err());
            assert_eq!(v1_stats.snapshot().tx_not_v1, 1);
        }

        #[test]
        fn setup_signing_only_over_a_secure_client_and_never_forwarded() {
            let mut f = fixture(0, 64);
            for (i, secure) in [(0u32, false), (1, true)] {
                let (t, r) = mpsc::channel(64);
                let s = Arc::new(ClientStats::default());
                let policy = ClientPolicy {
                    signing: SigningMode::Require,
                    secure,
                    shaped: false,
                    link_bytes_s: None,
                    mavlink1: false,
                };
                f.router
                    .add_with(EndpointId(i), format!("c{i}"), t, s.clone(), policy);
                f.rx.push(r);
                f.stats.push(s);
            }
            let setup = MavMessage::SETUP_SIGNING(SETUP_SIGNING_DATA {
                initial_timestamp: now(),
                target_system: 1,
                target_component: 1,
                secret_key: KEY,
            });
            let r = f
                .router
                .route(EndpointId(0), &frame(255, 190, setup.clone()), 0);
            assert_eq!(r.rejected, Some(Rejection::InsecureSetup));
            assert!(!f.router.has_signing_key());
            // Before a key, nothing is required.
            let r = f
                .router
                .route(EndpointId(0), &frame(255, 190, cmd(1, 1)), 0);
            assert!(r.rejected.is_none());
            let r = f.router.route(EndpointId(1), &frame(255, 190, setup), 0);
            assert!(r.rejected.is_none() && !r.to_vehicle && r.forwarded_to.is_empty());
            assert!(f.router.has_signing_key());
            f.router.flush();
            assert!(f.rx[0].try_recv().is_err(), "SETUP_SIGNING forwarded");
            // Now the key is in force.
            let r = f
                .router
                .route(EndpointId(0), &frame(255, 190, cmd(1, 1)), 0);
            assert_eq!(r.rejected, Some(Rejection::Unsigned));
            // On the secure client, which requires signing, an unsigned SETUP_SIGNING no
            // longer replaces it; one signed with it does.
            let other_key = [7u8; 32];
            let replace = MavMessage::SETUP_SIGNING(SETUP_SIGNING_DATA {
                initial_timestamp: now(),
                target_system: 1,
                target_component: 1,
                secret_key: other_key,
            });
            let r = f
                .router
                .route(EndpointId(1), &frame(255, 190, replace.clone()), 0);
            assert_eq!(r.rejected, Some(Rejection::Unsigned));
            let mut old = Signer::new(Some(SigningKey::new(KEY)), no_files(), 0, now());
            let r = f
                .router
                .route(EndpointId(1), &signed_frame(&mut old, cmd(1, 1)), 0);
            assert!(
                r.rejected.is_none() && r.signed,
                "the old key is still in force: {r:?}"
            );
            let r = f
                .router
                .route(EndpointId(1), &signed_frame(&mut old, replace), 0);
            assert!(r.rejected.is_none() && !r.to_vehicle, "{r:?}");
            let mut new = Signer::new(Some(SigningKey::new(other_key)), no_files(), 0, now());
            let r = f
                .router
                .route(EndpointId(1), &signed_frame(&mut new, cmd(1, 1)), 0);
            assert!(
                r.rejected.is_none() && r.signed,
                "the new key is in force: {r:?}"
            );
        }
    }
}
