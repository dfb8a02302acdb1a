//! The mission protocol for mission, fence and rally items (`mission_type`).
//!
//! Upload: the client sends MISSION_COUNT, the vehicle asks for each item in turn with
//! MISSION_REQUEST_INT (asking again after `item_timeout` up to `retries` times, then giving
//! up with MISSION_ACK OPERATION_CANCELLED), and answers the last with MISSION_ACK. While the
//! uploader has answered nothing, the requests alternate with the legacy MISSION_REQUEST, so
//! an old script that waits for that (DroneKit, early pymavlink examples) uploads after one
//! timeout; an uploader that answered a legacy request in floats is asked that way from the
//! start next time, and MAVSDK's MISSION_ACK UNSUPPORTED to a legacy request (its "ask with
//! MISSION_REQUEST_INT") switches back instead of cancelling. Download:
//! MISSION_REQUEST_LIST → MISSION_COUNT (at once, also for an empty list), then one
//! MISSION_ITEM_INT per MISSION_REQUEST_INT (or legacy MISSION_REQUEST, as the spec asks).
//! Clear: MISSION_CLEAR_ALL → MISSION_ACK. Partial write (MAVProxy's `wp changealt`,
//! `wp move`, `wp update`, `wp sethome`): MISSION_WRITE_PARTIAL_LIST `start..=end`, then the
//! same requests for those items only, which replace the stored ones when the last arrives
//! (`start` may be the list's length, to append). The items are stored, not flown (flying
//! them is the aircraft controller's job), and persisted to a text file.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use mavlink::MavHeader;
use mavlink::dialects::development::{
    self as dialect, MavCmd, MavFrame, MavMessage, MavMissionResult, MavMissionType,
};
use num_traits::FromPrimitive;

use super::fence::Fence;
use super::{Dest, EndpointId, Outgoing, VehicleConfig};

/// The most items one list may hold.
pub const MAX_ITEMS: u16 = 1000;

/// Which list.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum MissionKind {
    /// Waypoints and commands.
    Mission,
    /// Geofence.
    Fence,
    /// Rally points.
    Rally,
}

impl MissionKind {
    /// Every kind, in list order.
    pub const ALL: [MissionKind; 3] =
        [MissionKind::Mission, MissionKind::Fence, MissionKind::Rally];

    /// From MAVLink's `mission_type` (`None` for ALL).
    pub fn from_mav(t: MavMissionType) -> Option<Self> {
        match t {
            MavMissionType::MAV_MISSION_TYPE_MISSION => Some(MissionKind::Mission),
            MavMissionType::MAV_MISSION_TYPE_FENCE => Some(MissionKind::Fence),
            MavMissionType::MAV_MISSION_TYPE_RALLY => Some(MissionKind::Rally),
            MavMissionType::MAV_MISSION_TYPE_ALL => None,
        }
    }

    /// As MAVLink's `mission_type`.
    pub fn to_mav(self) -> MavMissionType {
        match self {
            MissionKind::Mission => MavMissionType::MAV_MISSION_TYPE_MISSION,
            MissionKind::Fence => MavMissionType::MAV_MISSION_TYPE_FENCE,
            MissionKind::Rally => MavMissionType::MAV_MISSION_TYPE_RALLY,
        }
    }

    fn index(self) -> usize {
        self as usize
    }

    /// Whether an item with `command` belongs in this list: fence lists take the fence
    /// commands, rally lists rally points, missions anything.
    pub fn accepts(self, command: MavCmd) -> bool {
        match self {
            MissionKind::Mission => true,
            MissionKind::Fence => matches!(
                command,
                MavCmd::MAV_CMD_NAV_FENCE_RETURN_POINT
                    | MavCmd::MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
                    | MavCmd::MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION
                    | MavCmd::MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION
                    | MavCmd::MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION
            ),
            MissionKind::Rally => command == MavCmd::MAV_CMD_NAV_RALLY_POINT,
        }
    }

    fn word(self) -> &'static str {
        match self {
            MissionKind::Mission => "mission",
            MissionKind::Fence => "fence",
            MissionKind::Rally => "rally",
        }
    }
}

/// One stored item, as MISSION_ITEM_INT carries it (its `seq` is its place in the list).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MissionItem {
    /// Coordinate frame.
    pub frame: MavFrame,
    /// The command.
    pub command: MavCmd,
    /// 1 for the current item (as uploaded).
    pub current: u8,
    /// Continue to the next item when done.
    pub autocontinue: u8,
    /// Parameters 1–4.
    pub params: [f32; 4],
    /// x: latitude ×1e7 (global frames) or metres ×1e4 (local frames).
    pub x: i32,
    /// y: longitude ×1e7 or metres ×1e4.
    pub y: i32,
    /// z: altitude, m.
    pub z: f32,
}

impl MissionItem {
    fn from_int(m: &dialect::MISSION_ITEM_INT_DATA) -> Self {
        MissionItem {
            frame: m.frame,
            command: m.command,
            current: u8::from(m.current != 0),
            autocontinue: u8::from(m.autocontinue != 0),
            params: [m.param1, m.param2, m.param3, m.param4],
            x: m.x,
            y: m.y,
            z: m.z,
        }
    }

    fn from_float(m: &dialect::MISSION_ITEM_DATA) -> Self {
        let scale = xy_scale(m.frame);
        let to_int = |v: f32| {
            (f64::from(v) * scale)
                .round()
                .clamp(f64::from(i32::MIN), f64::from(i32::MAX)) as i32
        };
        MissionItem {
            frame: m.frame,
            command: m.command,
            current: u8::from(m.current != 0),
            autocontinue: u8::from(m.autocontinue != 0),
            params: [m.param1, m.param2, m.param3, m.param4],
            x: to_int(m.x),
            y: to_int(m.y),
            z: m.z,
        }
    }

    fn to_int(self, seq: u16, kind: MissionKind, to: (u8, u8)) -> MavMessage {
        MavMessage::MISSION_ITEM_INT(dialect::MISSION_ITEM_INT_DATA {
            param1: self.params[0],
            param2: self.params[1],
            param3: self.params[2],
            param4: self.params[3],
            x: self.x,
            y: self.y,
            z: self.z,
            seq,
            command: self.command,
            target_system: to.0,
            target_component: to.1,
            frame: self.frame,
            current: self.current,
            autocontinue: self.autocontinue,
            mission_type: kind.to_mav(),
        })
    }

    /// The item as the legacy MISSION_ITEM (float x/y, for a client that asked with
    /// MISSION_REQUEST): what ArduPilot answers such a request with.
    fn to_float(self, seq: u16, kind: MissionKind, to: (u8, u8)) -> MavMessage {
        let scale = xy_scale(self.frame);
        MavMessage::MISSION_ITEM(dialect::MISSION_ITEM_DATA {
            param1: self.params[0],
            param2: self.params[1],
            param3: self.params[2],
            param4: self.params[3],
            x: (f64::from(self.x) / scale) as f32,
            y: (f64::from(self.y) / scale) as f32,
            z: self.z,
            seq,
            command: self.command,
            target_system: to.0,
            target_component: to.1,
            frame: self.frame,
            current: self.current,
            autocontinue: self.autocontinue,
            mission_type: kind.to_mav(),
        })
    }
}

/// MISSION_ITEM's float x/y → MISSION_ITEM_INT's integers: degrees ×1e7 in global
/// frames, metres ×1e4 in local ones, unscaled for MAV_FRAME_MISSION.
#[allow(deprecated)]
fn xy_scale(frame: MavFrame) -> f64 {
    match frame {
        MavFrame::MAV_FRAME_GLOBAL
        | MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT
        | MavFrame::MAV_FRAME_GLOBAL_INT
        | MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
        | MavFrame::MAV_FRAME_GLOBAL_TERRAIN_ALT
        | MavFrame::MAV_FRAME_GLOBAL_TERRAIN_ALT_INT => 1e7,
        MavFrame::MAV_FRAME_MISSION => 1.0,
        _ => 1e4,
    }
}

/// Errors of the mission store.
#[derive(Debug, thiserror::Error)]
pub enum MissionError {
    /// The mission file exists but could not be read.
    #[error("cannot read mission file {path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// A line of the mission file is malformed.
    #[error("mission file {path}, line {line}: expected {expected}, found {found:?}")]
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
    /// The mission file could not be written.
    #[error("cannot write mission file {path}: {source}")]
    Write {
        /// The file (or its temporary sibling).
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
}

/// An upload in progress.
#[derive(Debug)]
struct Upload {
    kind: MissionKind,
    endpoint: EndpointId,
    partner: (u8, u8),
    /// The first item's sequence number (0 for a whole list).
    start: u16,
    /// A partial write (MISSION_WRITE_PARTIAL_LIST): the items replace `start..start+count`.
    partial: bool,
    /// How many items the upload brings.
    count: u16,
    items: Vec<MissionItem>,
    deadline_us: u64,
    retries_left: u8,
    /// Items are asked for with the legacy MISSION_REQUEST instead of MISSION_REQUEST_INT.
    legacy: bool,
    /// The uploader has answered a request (sent an item) in this upload.
    answered: bool,
}

impl Upload {
    /// The sequence number of the item it waits for.
    fn next_seq(&self) -> u16 {
        self.start.saturating_add(self.items.len() as u16)
    }

    /// The request for the item it waits for, in the upload's form.
    fn request(&self) -> Outgoing {
        Outgoing {
            dest: Dest::Only(self.endpoint),
            msg: request(self.partner, self.next_seq(), self.kind, self.legacy),
        }
    }

    /// MISSION_ACK OPERATION_CANCELLED to its uploader.
    fn cancelled(&self) -> Outgoing {
        Outgoing {
            dest: Dest::Only(self.endpoint),
            msg: ack(
                self.partner,
                self.kind.to_mav(),
                MavMissionResult::MAV_MISSION_OPERATION_CANCELLED,
            ),
        }
    }
}

/// The three lists, the current item and any upload in progress.
#[derive(Debug)]
pub struct Missions {
    lists: [Vec<MissionItem>; 3],
    current: u16,
    upload: Option<Upload>,
    path: Option<PathBuf>,
    item_timeout_us: u64,
    retries: u8,
    /// Uploaders (endpoint, system, component) that answered only the legacy
    /// MISSION_REQUEST: their next uploads are asked for in that form from the start.
    legacy_uploaders: Vec<(EndpointId, (u8, u8))>,
    /// The fence list's zones, checked.
    fence: Fence,
    /// Counts the changes of the fence list.
    fence_generation: u64,
    /// The fence list may not change (the vehicle is in Auto: the fence is what hands the
    /// aircraft back to the pilot, and the client flying it must not lift it).
    fence_locked: bool,
}

/// The text that refuses a fence change in Auto.
pub const FENCE_LOCKED_TEXT: &str = "Fence not changed in Auto: set in Manual";

/// The most uploaders remembered as legacy (the oldest is forgotten).
const MAX_LEGACY_UPLOADERS: usize = 16;

const FILE_HEADER: &str =
    "# sensorhead-gateway missions: KIND FRAME COMMAND CURRENT AUTOCONTINUE P1 P2 P3 P4 X Y Z";

impl Missions {
    /// The store, restored from `path` if that file exists.
    ///
    /// # Errors
    /// [`MissionError::Read`] / [`MissionError::Parse`] (naming the line) for an unreadable
    /// or malformed file.
    pub fn load(
        path: Option<PathBuf>,
        item_timeout_us: u64,
        retries: u8,
    ) -> Result<Self, MissionError> {
        let mut m = Missions {
            lists: [Vec::new(), Vec::new(), Vec::new()],
            current: 0,
            upload: None,
            path,
            item_timeout_us: item_timeout_us.max(1),
            retries,
            legacy_uploaders: Vec::new(),
            fence: Fence::default(),
            fence_generation: 0,
            fence_locked: false,
        };
        if let Some(path) = m.path.clone() {
            match std::fs::read_to_string(&path) {
                Ok(text) => {
                    let (lists, fence_lines) = parse_file(&path, &text)?;
                    // Held to what an upload accepts: the fence must be one the vehicle can
                    // check.
                    m.fence =
                        Fence::from_items(&lists[MissionKind::Fence.index()]).map_err(|e| {
                            MissionError::Parse {
                                path: path.clone(),
                                line: fence_lines[e.seq].0,
                                expected: format!("a fence that can be checked ({e})"),
                                found: fence_lines[e.seq].1.clone(),
                            }
                        })?;
                    m.lists = lists;
                    m.current = current_of(&m.lists[MissionKind::Mission.index()]);
                }
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
                Err(source) => return Err(MissionError::Read { path, source }),
            }
        }
        Ok(m)
    }

    /// The fence list's zones.
    pub fn fence(&self) -> &Fence {
        &self.fence
    }

    /// Changes with every change of the fence's zones (an upload, a clear).
    pub fn fence_generation(&self) -> u64 {
        self.fence_generation
    }

    /// Locks the fence list (in Auto) or unlocks it: uploads, partial writes and clears of it
    /// are refused (MISSION_ACK DENIED and [`FENCE_LOCKED_TEXT`]) while locked, also one
    /// that began before.
    pub fn set_fence_locked(&mut self, locked: bool) {
        self.fence_locked = locked;
    }

    /// MISSION_ACK DENIED and the reason, to a client changing the fence while it is locked.
    fn refuse_locked_fence(
        from: EndpointId,
        partner: (u8, u8),
        mission_type: MavMissionType,
        out: &mut Vec<Outgoing>,
    ) {
        tracing::info!(endpoint = ?from, "{FENCE_LOCKED_TEXT}");
        out.push(Outgoing {
            dest: Dest::Only(from),
            msg: super::telemetry::statustext(
                dialect::MavSeverity::MAV_SEVERITY_WARNING,
                FENCE_LOCKED_TEXT,
            ),
        });
        out.push(Outgoing {
            dest: Dest::Only(from),
            msg: ack(partner, mission_type, MavMissionResult::MAV_MISSION_DENIED),
        });
    }

    /// The items of one list.
    pub fn items(&self, kind: MissionKind) -> &[MissionItem] {
        &self.lists[kind.index()]
    }

    /// The current mission item.
    pub fn current(&self) -> u16 {
        self.current
    }

    /// Make `seq` the current mission item; `false` (and no change) if there is no such item.
    pub fn set_current(&mut self, seq: u16) -> bool {
        let ok = usize::from(seq) < self.lists[MissionKind::Mission.index()].len();
        if ok {
            self.current = seq;
        }
        ok
    }

    /// MISSION_CURRENT as of now.
    pub fn mission_current(&self) -> MavMessage {
        let len = self.lists[MissionKind::Mission.index()].len();
        MavMessage::MISSION_CURRENT(dialect::MISSION_CURRENT_DATA {
            seq: self.current,
            total: len.min(usize::from(u16::MAX)) as u16,
            mission_state: if len == 0 {
                dialect::MissionState::MISSION_STATE_NO_MISSION
            } else {
                dialect::MissionState::MISSION_STATE_NOT_STARTED
            },
            mission_mode: 0,
            mission_id: 0,
            fence_id: 0,
            rally_points_id: 0,
        })
    }

    /// When the upload in progress (if any) next needs attention, µs (`u64::MAX` if none).
    pub fn next_deadline_us(&self) -> u64 {
        self.upload.as_ref().map_or(u64::MAX, |u| u.deadline_us)
    }

    /// An endpoint went away: an upload from it is dropped.
    pub fn endpoint_removed(&mut self, id: EndpointId) {
        if self.upload.as_ref().is_some_and(|u| u.endpoint == id) {
            self.upload = None;
        }
    }

    fn save(&self) -> Result<(), MissionError> {
        let Some(path) = &self.path else {
            return Ok(());
        };
        let mut text = String::from(FILE_HEADER);
        text.push('\n');
        for kind in MissionKind::ALL {
            for it in &self.lists[kind.index()] {
                let _ = writeln!(
                    text,
                    "{} {} {} {} {} {} {} {} {} {} {} {}",
                    kind.word(),
                    it.frame as u32,
                    it.command as u32,
                    it.current,
                    it.autocontinue,
                    it.params[0],
                    it.params[1],
                    it.params[2],
                    it.params[3],
                    it.x,
                    it.y,
                    it.z
                );
            }
        }
        super::params::write_atomically(path, &text)
            .map_err(|(path, source)| MissionError::Write { path, source })
    }

    /// Empties the `kind` list (an empty fence is always one that can be checked).
    fn clear(&mut self, kind: MissionKind, out: &mut Vec<Outgoing>) {
        let _ = self.commit(kind, Vec::new(), out);
    }

    /// Stores `items` as the `kind` list; a fence list only if the vehicle can check it
    /// (else nothing changes).
    fn commit(
        &mut self,
        kind: MissionKind,
        items: Vec<MissionItem>,
        out: &mut Vec<Outgoing>,
    ) -> Result<(), super::fence::FenceError> {
        if kind == MissionKind::Fence {
            let fence = Fence::from_items(&items)?;
            if fence != self.fence {
                self.fence = fence;
                self.fence_generation += 1;
            }
        }
        if kind == MissionKind::Mission {
            self.current = current_of(&items);
        }
        self.lists[kind.index()] = items;
        if let Err(e) = self.save() {
            tracing::error!("{e}");
            out.push(Outgoing {
                dest: Dest::All,
                msg: super::telemetry::statustext(
                    dialect::MavSeverity::MAV_SEVERITY_ERROR,
                    "Mission file write failed",
                ),
            });
        }
        Ok(())
    }

    /// Ask again for the item an upload waits for, or give up after the last retry.
    pub fn poll(&mut self, now_us: u64, out: &mut Vec<Outgoing>) {
        let Some(up) = &mut self.upload else {
            return;
        };
        if now_us < up.deadline_us {
            return;
        }
        if up.retries_left == 0 {
            out.push(up.cancelled());
            out.push(Outgoing {
                dest: Dest::Only(up.endpoint),
                msg: super::telemetry::statustext(
                    dialect::MavSeverity::MAV_SEVERITY_WARNING,
                    "Mission upload timed out",
                ),
            });
            self.upload = None;
            return;
        }
        up.retries_left -= 1;
        up.deadline_us = now_us + self.item_timeout_us;
        // An uploader that has answered nothing yet may be waiting for the other form (an
        // old script that knows only MISSION_REQUEST): alternate until one is answered.
        if !up.answered {
            up.legacy = !up.legacy;
        }
        out.push(up.request());
    }

    /// Handle a mission-protocol message (anything else is ignored).
    pub fn handle(
        &mut self,
        from: EndpointId,
        header: &MavHeader,
        msg: &MavMessage,
        now_us: u64,
        out: &mut Vec<Outgoing>,
        _config: &VehicleConfig,
    ) {
        let partner = (header.system_id.min(255) as u8, header.component_id);
        let reply = Dest::Only(from);
        match msg {
            MavMessage::MISSION_COUNT(c) => {
                let Some(kind) = self.upload_kind(from, partner, c.mission_type, out) else {
                    return;
                };
                if c.count > MAX_ITEMS {
                    self.upload = None;
                    out.push(Outgoing {
                        dest: reply,
                        msg: ack(
                            partner,
                            c.mission_type,
                            MavMissionResult::MAV_MISSION_NO_SPACE,
                        ),
                    });
                    return;
                }
                if c.count == 0 {
                    self.upload = None;
                    self.clear(kind, out);
                    out.push(Outgoing {
                        dest: reply,
                        msg: ack(
                            partner,
                            c.mission_type,
                            MavMissionResult::MAV_MISSION_ACCEPTED,
                        ),
                    });
                    return;
                }
                self.start_upload(kind, from, partner, (0, c.count), false, now_us, out);
            }
            MavMessage::MISSION_WRITE_PARTIAL_LIST(p) => {
                self.write_partial(from, partner, p, now_us, out);
            }
            MavMessage::MISSION_ITEM_INT(m) => {
                self.upload_item(
                    from,
                    partner,
                    m.seq,
                    m.mission_type,
                    MissionItem::from_int(m),
                    false,
                    now_us,
                    out,
                );
            }
            MavMessage::MISSION_ITEM(m) => {
                let mut item = MissionItem::from_float(m);
                if m.mission_type == MavMissionType::MAV_MISSION_TYPE_FENCE
                    && !(m.x.is_finite() && m.y.is_finite())
                {
                    // A fence vertex needs a place: off the globe (refused), not (0, 0).
                    item.x = i32::MAX;
                    item.y = i32::MAX;
                }
                self.upload_item(
                    from,
                    partner,
                    m.seq,
                    m.mission_type,
                    item,
                    true,
                    now_us,
                    out,
                );
            }
            MavMessage::MISSION_REQUEST_LIST(r) => {
                let msg = match MissionKind::from_mav(r.mission_type) {
                    Some(kind) => MavMessage::MISSION_COUNT(dialect::MISSION_COUNT_DATA {
                        count: self.lists[kind.index()].len() as u16,
                        target_system: partner.0,
                        target_component: partner.1,
                        mission_type: r.mission_type,
                        opaque_id: 0,
                    }),
                    None => ack(
                        partner,
                        r.mission_type,
                        MavMissionResult::MAV_MISSION_UNSUPPORTED,
                    ),
                };
                out.push(Outgoing { dest: reply, msg });
            }
            MavMessage::MISSION_REQUEST_INT(r) => {
                out.push(Outgoing {
                    dest: reply,
                    msg: self.download_item(partner, r.seq, r.mission_type, false),
                });
            }
            MavMessage::MISSION_REQUEST(r) => {
                // Answered in kind, with MISSION_ITEM, as ArduPilot does (the spec also allows
                // MISSION_ITEM_INT, but a script that asked in floats waits for floats).
                out.push(Outgoing {
                    dest: reply,
                    msg: self.download_item(partner, r.seq, r.mission_type, true),
                });
            }
            MavMessage::MISSION_CLEAR_ALL(c) => {
                let kinds: &[MissionKind] = match MissionKind::from_mav(c.mission_type) {
                    Some(MissionKind::Mission) => &[MissionKind::Mission],
                    Some(MissionKind::Fence) => &[MissionKind::Fence],
                    Some(MissionKind::Rally) => &[MissionKind::Rally],
                    None => &MissionKind::ALL,
                };
                if self.fence_locked && kinds.contains(&MissionKind::Fence) {
                    // Refused whole (a clear of everything too): nothing is touched, an
                    // upload under way goes on.
                    Self::refuse_locked_fence(from, partner, c.mission_type, out);
                    return;
                }
                if let Some(up) = self.upload.take_if(|u| kinds.contains(&u.kind)) {
                    // The uploader hears that its upload ended, rather than waiting out
                    // its own timeout.
                    if up.endpoint != from || up.partner != partner {
                        out.push(up.cancelled());
                    }
                }
                for &kind in kinds {
                    self.clear(kind, out);
                }
                out.push(Outgoing {
                    dest: reply,
                    msg: ack(
                        partner,
                        c.mission_type,
                        MavMissionResult::MAV_MISSION_ACCEPTED,
                    ),
                });
            }
            MavMessage::MISSION_SET_CURRENT(s) => {
                if !self.set_current(s.seq) {
                    let len = self.lists[MissionKind::Mission.index()].len();
                    out.push(Outgoing {
                        dest: reply,
                        msg: super::telemetry::statustext(
                            dialect::MavSeverity::MAV_SEVERITY_WARNING,
                            &format!("Mission item {} does not exist ({len} items)", s.seq),
                        ),
                    });
                }
                // The spec: MISSION_CURRENT follows whether or not the item changed.
                out.push(Outgoing {
                    dest: Dest::All,
                    msg: self.mission_current(),
                });
            }
            MavMessage::MISSION_ACK(a) => {
                // A client's ACK ends its download; during our upload a non-accepted ACK
                // from the uploader cancels it, except UNSUPPORTED for a legacy request:
                // MAVSDK's answer to MISSION_REQUEST, meaning "ask with MISSION_REQUEST_INT".
                let Some(up) = &mut self.upload else {
                    return;
                };
                if up.endpoint != from
                    || up.partner != partner
                    || MissionKind::from_mav(a.mission_type) != Some(up.kind)
                    || a.mavtype == MavMissionResult::MAV_MISSION_ACCEPTED
                {
                    return;
                }
                if up.legacy && a.mavtype == MavMissionResult::MAV_MISSION_UNSUPPORTED {
                    up.legacy = false;
                    up.deadline_us = now_us + self.item_timeout_us;
                    out.push(up.request());
                    self.learn_form(from, partner, false);
                } else {
                    self.upload = None;
                }
            }
            _ => {}
        }
    }

    /// A MISSION_ITEM or MISSION_ITEM_INT whose payload the dialect cannot decode (a command
    /// number it does not know) arrived from `from`. During that client's upload, the item cannot be
    /// stored, so the upload ends with MISSION_ACK UNSUPPORTED at once, as ArduPilot answers
    /// an unknown command, instead of asking for the item again until the uploader gives up.
    pub fn undecodable_item(
        &mut self,
        from: EndpointId,
        header: &MavHeader,
        out: &mut Vec<Outgoing>,
    ) {
        let partner = (header.system_id.min(255) as u8, header.component_id);
        let Some(up) = &self.upload else {
            return;
        };
        if up.endpoint == from && up.partner == partner {
            self.refuse_upload(out);
        }
    }

    /// Remembers which request form `partner` over `from` answers.
    fn learn_form(&mut self, from: EndpointId, partner: (u8, u8), legacy: bool) {
        let key = (from, partner);
        self.legacy_uploaders.retain(|&k| k != key);
        if legacy {
            if self.legacy_uploaders.len() >= MAX_LEGACY_UPLOADERS {
                self.legacy_uploaders.remove(0);
            }
            self.legacy_uploaders.push(key);
        }
    }

    /// Ends the upload in progress with MISSION_ACK UNSUPPORTED to its uploader.
    fn refuse_upload(&mut self, out: &mut Vec<Outgoing>) {
        let Some(up) = self.upload.take() else {
            return;
        };
        out.push(Outgoing {
            dest: Dest::Only(up.endpoint),
            msg: ack(
                up.partner,
                up.kind.to_mav(),
                MavMissionResult::MAV_MISSION_UNSUPPORTED,
            ),
        });
    }

    #[allow(clippy::too_many_arguments)]
    fn upload_item(
        &mut self,
        from: EndpointId,
        partner: (u8, u8),
        seq: u16,
        mission_type: MavMissionType,
        item: MissionItem,
        float: bool,
        now_us: u64,
        out: &mut Vec<Outgoing>,
    ) {
        let Some(up) = &mut self.upload else {
            return;
        };
        if up.endpoint != from
            || up.partner != partner
            || MissionKind::from_mav(mission_type) != Some(up.kind)
        {
            return;
        }
        let expected = up.next_seq();
        if seq == expected && !up.kind.accepts(item.command) {
            // A fence list holds fence commands, a rally list rally points: refuse the
            // upload (the spec's MAV_MISSION_UNSUPPORTED) rather than store nonsense.
            self.refuse_upload(out);
            return;
        }
        // An item in the INT form: the uploader speaks it (a late answer to a request that
        // timed out just as the form flipped to legacy, say), so it is asked that way.
        up.legacy &= float;
        if !up.answered {
            // The form this uploader answers, for its next uploads: legacy if it waited for
            // MISSION_REQUEST and answered in floats (a current client that answers a legacy
            // request after a lost MISSION_REQUEST_INT sends MISSION_ITEM_INT).
            up.answered = true;
            let legacy = up.legacy;
            self.learn_form(from, partner, legacy);
        }
        let Some(up) = &mut self.upload else {
            return;
        };
        if seq == expected {
            up.items.push(item);
            up.retries_left = self.retries;
            up.deadline_us = now_us + self.item_timeout_us;
        } else if !up.items.is_empty() && seq.wrapping_add(1) == expected {
            // The item just received, again (our request for the next crossed it, or the
            // uploader resends): the request for the next one is already out; asking again
            // would have it send the next one twice too, and so on to the end.
            return;
        }
        // Out of order (one ahead, or an older one): ask again for the one we need.
        if up.items.len() < usize::from(up.count) {
            out.push(up.request());
            return;
        }
        let Some(up) = self.upload.take() else {
            return;
        };
        let items = if up.partial {
            let old = &self.lists[up.kind.index()];
            let start = usize::from(up.start).min(old.len());
            let end = (start + up.items.len()).min(old.len());
            let mut items = Vec::with_capacity(old.len().max(start + up.items.len()));
            items.extend_from_slice(&old[..start]);
            items.extend(up.items);
            items.extend_from_slice(&old[end..]);
            items
        } else {
            up.items
        };
        if up.kind == MissionKind::Fence && self.fence_locked {
            // Begun in Manual, ended in Auto: the fence stays as it was.
            Self::refuse_locked_fence(from, partner, up.kind.to_mav(), out);
            return;
        }
        let current = self.current;
        if let Err(e) = self.commit(up.kind, items, out) {
            // A fence the vehicle cannot check is refused whole; the old one stays.
            tracing::warn!(endpoint = ?from, "fence upload refused: {e}");
            // (Cut to one STATUSTEXT: the item and the start of the reason.)
            let text = format!("Fence refused, item {}: {}", e.seq, e.problem);
            out.push(Outgoing {
                dest: Dest::Only(from),
                msg: super::telemetry::statustext(dialect::MavSeverity::MAV_SEVERITY_ERROR, &text),
            });
            out.push(Outgoing {
                dest: Dest::Only(from),
                msg: ack(partner, up.kind.to_mav(), e.problem.result()),
            });
            return;
        }
        // A partial write edits items; it does not move the mission on (the list does not
        // shrink, so the item is still there).
        if up.partial && up.kind == MissionKind::Mission {
            self.set_current(current);
        }
        out.push(Outgoing {
            dest: Dest::Only(from),
            msg: ack(
                partner,
                up.kind.to_mav(),
                MavMissionResult::MAV_MISSION_ACCEPTED,
            ),
        });
    }

    /// The list an upload (whole or partial) from `from` may write, or `None` after
    /// answering it: UNSUPPORTED for MAV_MISSION_TYPE_ALL, DENIED while another client's
    /// upload is in progress, and for the fence while it is locked.
    fn upload_kind(
        &self,
        from: EndpointId,
        partner: (u8, u8),
        mission_type: MavMissionType,
        out: &mut Vec<Outgoing>,
    ) -> Option<MissionKind> {
        let Some(kind) = MissionKind::from_mav(mission_type) else {
            out.push(Outgoing {
                dest: Dest::Only(from),
                msg: ack(
                    partner,
                    mission_type,
                    MavMissionResult::MAV_MISSION_UNSUPPORTED,
                ),
            });
            return None;
        };
        let busy = self
            .upload
            .as_ref()
            .is_some_and(|up| up.endpoint != from || up.partner != partner);
        if busy {
            out.push(Outgoing {
                dest: Dest::Only(from),
                msg: ack(partner, mission_type, MavMissionResult::MAV_MISSION_DENIED),
            });
            return None;
        }
        if kind == MissionKind::Fence && self.fence_locked {
            Self::refuse_locked_fence(from, partner, mission_type, out);
            return None;
        }
        Some(kind)
    }

    /// MISSION_WRITE_PARTIAL_LIST: items `start..=end` replace the stored ones. `start` may
    /// be at most the list's length (appending); an `end` one past the last item, as
    /// MAVProxy's `wp changealt` and `wp move` send for the last item, is read as the last
    /// item; anything else out of the list is refused with MAV_MISSION_ERROR and a text.
    fn write_partial(
        &mut self,
        from: EndpointId,
        partner: (u8, u8),
        p: &dialect::MISSION_WRITE_PARTIAL_LIST_DATA,
        now_us: u64,
        out: &mut Vec<Outgoing>,
    ) {
        let reply = Dest::Only(from);
        let Some(kind) = self.upload_kind(from, partner, p.mission_type, out) else {
            return;
        };
        let len = self.lists[kind.index()].len() as i32;
        let (start, mut end) = (i32::from(p.start_index), i32::from(p.end_index));
        if start < len && end == len {
            end = len - 1;
        }
        let fits = start >= 0
            && start <= len
            && end >= start
            && (end < len || start == len)
            && end < i32::from(MAX_ITEMS);
        if !fits {
            // (An upload of the same client's already running goes on.)
            out.push(Outgoing {
                dest: reply,
                msg: ack(partner, p.mission_type, MavMissionResult::MAV_MISSION_ERROR),
            });
            out.push(Outgoing {
                dest: reply,
                msg: super::telemetry::statustext(
                    dialect::MavSeverity::MAV_SEVERITY_WARNING,
                    &format!(
                        "{} update {}-{} rejected: {len} items",
                        kind.word(),
                        p.start_index,
                        p.end_index
                    ),
                ),
            });
            return;
        }
        // `fits` bounds both by MAX_ITEMS.
        let (start, count) = (start as u16, (end - start + 1) as u16);
        self.start_upload(kind, from, partner, (start, count), true, now_us, out);
    }

    /// Starts the upload of `count` items from `start` (`partial`: a partial write) by
    /// `partner` over `from`, and asks for the first, in the form it is known to answer.
    #[allow(clippy::too_many_arguments)]
    fn start_upload(
        &mut self,
        kind: MissionKind,
        from: EndpointId,
        partner: (u8, u8),
        (start, count): (u16, u16),
        partial: bool,
        now_us: u64,
        out: &mut Vec<Outgoing>,
    ) {
        let up = Upload {
            kind,
            endpoint: from,
            partner,
            start,
            partial,
            count,
            items: Vec::with_capacity(usize::from(count)),
            deadline_us: now_us + self.item_timeout_us,
            retries_left: self.retries,
            legacy: self.legacy_uploaders.contains(&(from, partner)),
            answered: false,
        };
        out.push(up.request());
        self.upload = Some(up);
    }

    /// Item `seq` for a download, as MISSION_ITEM_INT (or MISSION_ITEM if `legacy`), or the
    /// MISSION_ACK that says why not.
    fn download_item(
        &self,
        partner: (u8, u8),
        seq: u16,
        mission_type: MavMissionType,
        legacy: bool,
    ) -> MavMessage {
        let Some(kind) = MissionKind::from_mav(mission_type) else {
            return ack(
                partner,
                mission_type,
                MavMissionResult::MAV_MISSION_UNSUPPORTED,
            );
        };
        match self.lists[kind.index()].get(usize::from(seq)) {
            Some(item) if legacy => item.to_float(seq, kind, partner),
            Some(item) => item.to_int(seq, kind, partner),
            None => ack(
                partner,
                mission_type,
                MavMissionResult::MAV_MISSION_INVALID_SEQUENCE,
            ),
        }
    }
}

/// MISSION_REQUEST_INT for item `seq`, or the legacy MISSION_REQUEST if `legacy`.
fn request(to: (u8, u8), seq: u16, kind: MissionKind, legacy: bool) -> MavMessage {
    if legacy {
        MavMessage::MISSION_REQUEST(dialect::MISSION_REQUEST_DATA {
            seq,
            target_system: to.0,
            target_component: to.1,
            mission_type: kind.to_mav(),
        })
    } else {
        MavMessage::MISSION_REQUEST_INT(dialect::MISSION_REQUEST_INT_DATA {
            seq,
            target_system: to.0,
            target_component: to.1,
            mission_type: kind.to_mav(),
        })
    }
}

fn ack(to: (u8, u8), mission_type: MavMissionType, result: MavMissionResult) -> MavMessage {
    MavMessage::MISSION_ACK(dialect::MISSION_ACK_DATA {
        target_system: to.0,
        target_component: to.1,
        mavtype: result,
        mission_type,
        opaque_id: 0,
    })
}

/// The current item of a mission as uploaded: the first one flagged current, else 0.
fn current_of(items: &[MissionItem]) -> u16 {
    items
        .iter()
        .position(|i| i.current != 0)
        .unwrap_or(0)
        .min(usize::from(u16::MAX)) as u16
}

/// The three lists of a mission file, and each fence item's line (number and text).
type ParsedFile = ([Vec<MissionItem>; 3], Vec<(usize, String)>);

fn parse_file(path: &Path, text: &str) -> Result<ParsedFile, MissionError> {
    let mut lists = [Vec::new(), Vec::new(), Vec::new()];
    let mut fence_lines = Vec::new();
    for (n, raw) in text.lines().enumerate() {
        let line = raw.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        let err = |expected: &str| MissionError::Parse {
            path: path.to_path_buf(),
            line: n + 1,
            expected: expected.to_string(),
            found: raw.to_string(),
        };
        let w: Vec<&str> = line.split_whitespace().collect();
        if w.len() != 12 {
            return Err(err(
                "12 fields: KIND FRAME COMMAND CURRENT AUTOCONTINUE P1 P2 P3 P4 X Y Z",
            ));
        }
        let kind = match w[0] {
            "mission" => MissionKind::Mission,
            "fence" => MissionKind::Fence,
            "rally" => MissionKind::Rally,
            _ => return Err(err("KIND = mission, fence or rally")),
        };
        let frame = w[1]
            .parse::<u32>()
            .ok()
            .and_then(MavFrame::from_u32)
            .ok_or_else(|| err("FRAME = a MAV_FRAME number"))?;
        let command = w[2]
            .parse::<u32>()
            .ok()
            .and_then(MavCmd::from_u32)
            .ok_or_else(|| err("COMMAND = a MAV_CMD number"))?;
        // Any non-zero flag is 1, as an upload stores it (a file an earlier version saved
        // with the raw value still reads).
        let flag = |s: &str, expected: &str| {
            s.parse::<u8>()
                .map(|f| u8::from(f != 0))
                .map_err(|_| err(expected))
        };
        let current = flag(w[3], "CURRENT = 0 or 1")?;
        let autocontinue = flag(w[4], "AUTOCONTINUE = 0 or 1")?;
        if !kind.accepts(command) {
            // As an upload is refused: a fence list holds fence commands, a rally list rally
            // points.
            return Err(err(match kind {
                MissionKind::Fence => "COMMAND = a fence command (5000-5004) in a fence line",
                _ => "COMMAND = MAV_CMD_NAV_RALLY_POINT (5100) in a rally line",
            }));
        }
        let mut params = [0f32; 4];
        for (p, s) in params.iter_mut().zip(&w[5..9]) {
            *p = s.parse().map_err(|_| err("P1..P4 = numbers"))?;
        }
        let x = w[9].parse::<i32>().map_err(|_| err("X = an integer"))?;
        let y = w[10].parse::<i32>().map_err(|_| err("Y = an integer"))?;
        let z = w[11].parse::<f32>().map_err(|_| err("Z = a number"))?;
        let list: &mut Vec<MissionItem> = &mut lists[kind.index()];
        if list.len() >= usize::from(MAX_ITEMS) {
            return Err(err("at most 1000 items per kind"));
        }
        list.push(MissionItem {
            frame,
            command,
            current,
            autocontinue,
            params,
            x,
            y,
            z,
        });
        if kind == MissionKind::Fence {
            fence_lines.push((n + 1, raw.to_string()));
        }
    }
    Ok((lists, fence_lines))
}
