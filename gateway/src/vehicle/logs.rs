//! Log download: the gateway's tlogs ([`crate::tlog`]) served over MAVLink's log messages,
//! as QGroundControl's Analyze → Log Download page, MAVProxy's `log` module and MAVSDK's
//! LogFiles plugin fetch an autopilot's logs.
//!
//! - **LOG_REQUEST_LIST** (start, end): the `*.tlog` files of the tlog directory are listed
//!   again for the asker, oldest first, and one LOG_ENTRY per id in the range goes to it, at
//!   the pace of a download (below; a list is sent while armed too). Ids
//!   count from 0 (as PX4's, and as MAVSDK and QGroundControl expect of a non-ArduPilot
//!   vehicle: MAVSDK takes an id ≥ `num_logs` for "no logs"). With no logs, one LOG_ENTRY with
//!   `num_logs` 0 says so. The size is the file's size as listed: the file being written
//!   grows, and a download of it ends where the listing saw it end. Each client has its own
//!   listing, so one client's refresh never renumbers another's download.
//! - **LOG_REQUEST_DATA** (id, ofs, count): LOG_DATA packets of 90 bytes from `ofs` up to
//!   `ofs + count` or the end of the file (`count` 0xFFFFFFFF: to the end). A range that
//!   reaches the end of the file ends with a short packet, unless the file ends on a 90-byte
//!   boundary; a request at or past the end gets one packet of `count` 0 (MAVProxy asks that
//!   once it has every byte, and stops at it). Requests for the log under way queue up
//!   (MAVProxy asks for up to 20 missing ranges at once; [`MAX_RANGES`] are kept); one that
//!   lies within a range already waiting is dropped (MAVSDK and QGroundControl ask again for
//!   the same gap with every packet that arrives after it). A request for another log replaces
//!   the asker's transfer. Every client may have one transfer.
//! - **Pacing.** LOG_DATA leave at [`FAST_PACKETS_S`] (about 180 kB/s) to a network client.
//!   To a serial link (a radio or a plain line) they take [`LINK_SHARE_PERCENT`] of its bytes
//!   per second ([`Pace::for_link`]: 18 packets/s, 2.2 kB/s of a 57600-baud radio's
//!   5.76), so the radio's bulk queue is not flooded and telemetry keeps flowing.
//! - **Not while armed.** A download is refused ([`LOGS_ARMED`], to the asker, at most every
//!   [`TEXT_REPEAT_US`]) and one in progress stops when the vehicle arms
//!   ([`LOGS_STOPPED_ARMED`]): the link is the pilot's then.
//! - **LOG_REQUEST_END** stops the asker's transfer. **LOG_ERASE** is refused
//!   ([`LOGS_NOT_ERASED`]): the tlog writer deletes old files itself (`[tlog] files_kept`).
//!
//! A transfer with nothing left to send ends (its file is closed). A file that has gone
//! (deleted by the tlog's rotation since the listing) or cannot be read ends the transfer
//! with a text naming the log and the reason. Reading is plain file IO of at most
//! [`FAST_BURST`] × 90 bytes per client and poll, from the page cache in practice.

use std::collections::{BTreeMap, VecDeque};
use std::fs::File;
use std::io::{Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};
use std::time::UNIX_EPOCH;

use mavlink::dialects::development::{self as dialect, MavMessage};

use super::{Dest, EndpointId, Outgoing};

/// Bytes of log data in one LOG_DATA.
pub const LOG_DATA_LEN: usize = 90;
/// The longest LOG_DATA frame, bytes: MAVLink 2 header 10, payload 97, CRC 2, signature 13.
pub const LOG_DATA_FRAME_LEN: u32 = 122;
/// Ranges of one log waiting to be sent; further requests are dropped until some are done
/// (the client asks again for what it lacks).
pub const MAX_RANGES: usize = 32;
/// LOG_DATA per second to a network client.
pub const FAST_PACKETS_S: u32 = 2000;
/// LOG_DATA at most in one poll to a network client.
pub const FAST_BURST: u32 = 40;
/// The share of a serial link's bytes per second that a download takes, %.
pub const LINK_SHARE_PERCENT: u32 = 40;
/// A refusal is told to the same client again at most this often, µs (MAVSDK asks again
/// every half second).
pub const TEXT_REPEAT_US: u64 = 5_000_000;
/// Told when a download is asked for while armed (≤ 50 bytes).
pub const LOGS_ARMED: &str = "Log download refused: armed (disarm first)";
/// Told when the vehicle arms during a download, which then stops.
pub const LOGS_STOPPED_ARMED: &str = "Log download stopped: armed";
/// Told for LOG_ERASE.
pub const LOGS_NOT_ERASED: &str = "Logs not erased: the gateway rotates its tlogs";

/// One listed log.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LogFile {
    /// The file.
    pub path: PathBuf,
    /// Its size when listed, bytes.
    pub size: u32,
    /// Its last modification, s since the Unix epoch (0 unknown).
    pub time_utc: u32,
}

/// The `*.tlog` regular files of `dir`, oldest first (by modification time, then name). A
/// missing or unreadable directory has none.
pub fn list_dir(dir: &Path) -> Vec<LogFile> {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Vec::new();
    };
    let mut files: Vec<LogFile> = entries
        .filter_map(Result::ok)
        .filter(|e| e.path().extension().is_some_and(|x| x == "tlog"))
        .filter_map(|e| {
            // Not followed: a symbolic link is not listed.
            let meta = e.metadata().ok().filter(std::fs::Metadata::is_file)?;
            let time_utc = meta
                .modified()
                .ok()
                .and_then(|t| t.duration_since(UNIX_EPOCH).ok())
                .map_or(0, |d| u32::try_from(d.as_secs()).unwrap_or(u32::MAX));
            Some(LogFile {
                path: e.path(),
                size: u32::try_from(meta.len()).unwrap_or(u32::MAX),
                time_utc,
            })
        })
        .collect();
    files.sort_by(|a, b| (a.time_utc, &a.path).cmp(&(b.time_utc, &b.path)));
    files.truncate(usize::from(u16::MAX));
    files
}

/// How fast one client's download goes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Pace {
    /// LOG_DATA per second.
    pub packets_s: u32,
    /// LOG_DATA at most at once.
    pub burst: u32,
}

impl Pace {
    /// The pace for a link of `bytes_s` (`None`: a network client, [`FAST_PACKETS_S`]).
    pub fn for_link(bytes_s: Option<u32>) -> Self {
        match bytes_s {
            None => Pace {
                packets_s: FAST_PACKETS_S,
                burst: FAST_BURST,
            },
            Some(b) => {
                let packets_s = (u64::from(b) * u64::from(LINK_SHARE_PERCENT)
                    / 100
                    / u64::from(LOG_DATA_FRAME_LEN))
                .clamp(1, u64::from(FAST_PACKETS_S)) as u32;
                Pace {
                    packets_s,
                    // About 40 ms worth, at least 2.
                    burst: (packets_s / 25).clamp(2, FAST_BURST),
                }
            }
        }
    }

    /// When a transfer out of packets, last filled at `filled_us`, has half a burst (at least
    /// one packet) again, µs: the poll then sends several at once rather than waking for
    /// every packet.
    fn next_us(&self, filled_us: u64) -> u64 {
        let packets = u64::from((self.burst / 2).max(1));
        filled_us + (packets * 1_000_000).div_ceil(u64::from(self.packets_s))
    }
}

/// One client's download.
#[derive(Debug)]
struct Transfer {
    id: u16,
    file: File,
    size: u32,
    /// Byte ranges still to send, the first one under way: (where it started, the next
    /// byte to send, its end).
    ranges: VecDeque<(u32, u32, u32)>,
}

/// One client's token bucket, kept from one transfer to the next (a client that asks for
/// range after range, or log after log, gets no fresh burst for each).
#[derive(Debug, Clone, Copy)]
struct Bucket {
    pace: Pace,
    /// Packets that may leave now, and when the bucket was last filled, µs.
    tokens: u32,
    filled_us: u64,
}

/// The log server of one vehicle.
#[derive(Debug, Default)]
pub struct Logs {
    dir: Option<PathBuf>,
    /// Each client's last listing (its ids).
    listed: BTreeMap<EndpointId, Vec<LogFile>>,
    transfers: BTreeMap<EndpointId, Transfer>,
    /// LOG_ENTRY still to send to each client: the next id and the last.
    entries: BTreeMap<EndpointId, (u16, u16)>,
    buckets: BTreeMap<EndpointId, Bucket>,
    /// The bytes per second of the clients on slow links.
    links: BTreeMap<EndpointId, u32>,
    /// When each client was last told each text, µs (at most [`MAX_TOLD`]).
    told: Vec<(EndpointId, String, u64)>,
}

/// Texts remembered for [`TEXT_REPEAT_US`]; beyond that the oldest is forgotten.
const MAX_TOLD: usize = 64;

impl Logs {
    /// Serves the tlogs of `dir` (`None`: no logs, every list is empty).
    pub fn new(dir: Option<PathBuf>) -> Self {
        Logs {
            dir,
            ..Logs::default()
        }
    }

    /// Serves the tlogs of `dir` from now on (listings made before are kept).
    pub fn set_dir(&mut self, dir: Option<PathBuf>) {
        self.dir = dir;
    }

    /// `id` is on a link of `bytes_s` (a serial port): its downloads take
    /// [`LINK_SHARE_PERCENT`] of it.
    pub fn set_link_rate(&mut self, id: EndpointId, bytes_s: u32) {
        self.links.insert(id, bytes_s);
        self.buckets.remove(&id);
    }

    /// A client went away: its listing and transfer go.
    pub fn endpoint_removed(&mut self, id: EndpointId) {
        self.links.remove(&id);
        self.listed.remove(&id);
        self.transfers.remove(&id);
        self.entries.remove(&id);
        self.buckets.remove(&id);
        self.told.retain(|t| t.0 != id);
    }

    /// Whether a download to `id` is going on.
    pub fn transferring(&self, id: EndpointId) -> bool {
        self.transfers.contains_key(&id)
    }

    /// Handles a log message from `from` (false: not a log message).
    pub fn handle(
        &mut self,
        from: EndpointId,
        msg: &MavMessage,
        armed: bool,
        now_us: u64,
        out: &mut Vec<Outgoing>,
    ) -> bool {
        let reply = Dest::Only(from);
        match msg {
            MavMessage::LOG_REQUEST_LIST(r) => {
                let count = self.relist(from).len();
                if count == 0 {
                    out.push(Outgoing {
                        dest: reply,
                        msg: MavMessage::LOG_ENTRY(dialect::LOG_ENTRY_DATA::default()),
                    });
                } else {
                    // Sent at the download's pace (a long list would flood a radio).
                    let last = u16::try_from(count - 1).unwrap_or(u16::MAX);
                    if r.start <= r.end.min(last) {
                        self.entries.insert(from, (r.start, r.end.min(last)));
                        self.bucket(from, now_us);
                    }
                }
            }
            MavMessage::LOG_REQUEST_DATA(r) => {
                if armed {
                    self.tell(from, LOGS_ARMED, now_us, out);
                } else {
                    self.request(from, r.id, r.ofs, r.count, now_us, out);
                }
            }
            MavMessage::LOG_REQUEST_END(_) => {
                self.transfers.remove(&from);
                self.entries.remove(&from);
            }
            MavMessage::LOG_ERASE(_) => {
                self.tell(from, LOGS_NOT_ERASED, now_us, out);
            }
            _ => return false,
        }
        true
    }

    /// Lists the directory again for `id`; its ids may now name other files, so its
    /// transfer ends.
    fn relist(&mut self, id: EndpointId) -> &[LogFile] {
        self.transfers.remove(&id);
        self.entries.remove(&id);
        let files = self.dir.as_deref().map(list_dir).unwrap_or_default();
        self.listed.insert(id, files);
        self.listed.get(&id).map(Vec::as_slice).unwrap_or_default()
    }

    fn request(
        &mut self,
        from: EndpointId,
        id: u16,
        ofs: u32,
        count: u32,
        now_us: u64,
        out: &mut Vec<Outgoing>,
    ) {
        let end_of = |size: u32| ofs.saturating_add(count).min(size);
        if let Some(t) = self.transfers.get_mut(&from).filter(|t| t.id == id) {
            t.queue(ofs, end_of(t.size));
            return;
        }
        if !self.listed.contains_key(&from) {
            self.relist(from);
        }
        self.transfers.remove(&from);
        let listed = self
            .listed
            .get(&from)
            .map(Vec::as_slice)
            .unwrap_or_default();
        let Some(entry) = listed.get(usize::from(id)) else {
            let text = format!("Log {id} does not exist: {} logs", listed.len());
            self.tell(from, &text, now_us, out);
            return;
        };
        let (path, size) = (entry.path.clone(), entry.size);
        match File::open(&path) {
            Ok(file) => {
                self.bucket(from, now_us);
                let mut t = Transfer {
                    id,
                    file,
                    size,
                    ranges: VecDeque::new(),
                };
                t.queue(ofs, end_of(size));
                self.transfers.insert(from, t);
            }
            Err(e) => {
                tracing::warn!(log = %path.display(), "log download: cannot open: {e}");
                let text = format!("Log {id} unreadable: {}", e.kind());
                self.tell(from, &text, now_us, out);
            }
        }
    }

    /// `id`'s token bucket, a full one if it has none yet.
    fn bucket(&mut self, id: EndpointId, now_us: u64) {
        let pace = Pace::for_link(self.links.get(&id).copied());
        self.buckets.entry(id).or_insert(Bucket {
            pace,
            tokens: pace.burst,
            filled_us: now_us,
        });
    }

    /// Sends the LOG_ENTRY and LOG_DATA that are due (and stops every transfer when the
    /// vehicle has armed; listings go on).
    pub fn poll(&mut self, now_us: u64, armed: bool, out: &mut Vec<Outgoing>) {
        let (buckets, listed) = (&mut self.buckets, &self.listed);
        self.entries.retain(|&to, (next, last)| {
            let (Some(bucket), Some(files)) = (buckets.get_mut(&to), listed.get(&to)) else {
                return false;
            };
            bucket.refill(now_us);
            let count = u16::try_from(files.len()).unwrap_or(u16::MAX);
            while bucket.tokens > 0 {
                let Some(f) = files.get(usize::from(*next)) else {
                    return false;
                };
                out.push(Outgoing {
                    dest: Dest::Only(to),
                    msg: MavMessage::LOG_ENTRY(dialect::LOG_ENTRY_DATA {
                        time_utc: f.time_utc,
                        size: f.size,
                        id: *next,
                        num_logs: count,
                        last_log_num: count - 1,
                    }),
                });
                bucket.tokens -= 1;
                if *next >= *last {
                    return false;
                }
                *next += 1;
            }
            true
        });
        if armed {
            for (to, t) in std::mem::take(&mut self.transfers) {
                if !t.ranges.is_empty() {
                    push_text(out, to, LOGS_STOPPED_ARMED);
                }
            }
            return;
        }
        let buckets = &mut self.buckets;
        let mut failed = Vec::new();
        self.transfers.retain(|&to, t| {
            let Some(bucket) = buckets.get_mut(&to) else {
                return false;
            };
            bucket.refill(now_us);
            match t.send(to, &mut bucket.tokens, out) {
                // Nothing left: the transfer ends and its file is closed.
                Ok(()) => !t.ranges.is_empty(),
                Err(e) => {
                    failed.push((to, t.id, e));
                    false
                }
            }
        });
        // Told as a refusal is (a client that asks again and again hears it every
        // TEXT_REPEAT_US, not once a request).
        for (to, id, e) in failed {
            let text = format!("Log {id} unreadable: {}", e.kind());
            if self.tell(to, &text, now_us, out) {
                tracing::warn!(log = id, "log download: read failed: {e}");
            }
        }
    }

    /// When [`Logs::poll`] next has something to send, µs (`u64::MAX`: nothing).
    pub fn next_deadline_us(&self) -> u64 {
        self.transfers
            .keys()
            .chain(self.entries.keys())
            .filter_map(|id| self.buckets.get(id))
            .map(|b| {
                if b.tokens > 0 {
                    0
                } else {
                    b.pace.next_us(b.filled_us)
                }
            })
            .min()
            .unwrap_or(u64::MAX)
    }

    /// Tells `to` a refusal or an error, unless it was told the same within
    /// [`TEXT_REPEAT_US`] (MAVSDK asks again every half second, without end).
    /// Returns whether it was told.
    fn tell(&mut self, to: EndpointId, text: &str, now_us: u64, out: &mut Vec<Outgoing>) -> bool {
        let recent = self.told.iter_mut().find(|t| t.0 == to && t.1 == text);
        match recent {
            Some(t) if now_us < t.2.saturating_add(TEXT_REPEAT_US) => return false,
            Some(t) => t.2 = now_us,
            None => {
                if self.told.len() >= MAX_TOLD {
                    self.told.remove(0);
                }
                self.told.push((to, text.to_owned(), now_us));
            }
        }
        push_text(out, to, text);
        true
    }
}

fn push_text(out: &mut Vec<Outgoing>, to: EndpointId, text: &str) {
    out.push(Outgoing {
        dest: Dest::Only(to),
        msg: super::telemetry::statustext(dialect::MavSeverity::MAV_SEVERITY_WARNING, text),
    });
}

impl Bucket {
    /// Adds the packets earned since the last fill, at most a burst.
    fn refill(&mut self, now_us: u64) {
        let rate = u64::from(self.pace.packets_s);
        let earned = now_us.saturating_sub(self.filled_us).saturating_mul(rate) / 1_000_000;
        if earned == 0 {
            return;
        }
        let tokens = u64::from(self.tokens) + earned;
        if tokens >= u64::from(self.pace.burst) {
            self.tokens = self.pace.burst;
            self.filled_us = now_us;
        } else {
            self.tokens = tokens as u32;
            // Keep the fraction of a packet earned beyond the last whole one.
            self.filled_us += earned * 1_000_000 / rate;
        }
    }
}

impl Transfer {
    /// Queues `[ofs, end)`, unless a waiting range holds it already: a request that starts
    /// inside one keeps only its part beyond it. A request at or past the end of the file
    /// is answered with one count-0 packet.
    fn queue(&mut self, mut ofs: u32, end: u32) {
        if self.ranges.len() >= MAX_RANGES {
            return;
        }
        if ofs >= self.size {
            if !self.ranges.iter().any(|r| r.0 >= self.size) {
                self.ranges.push_back((ofs, ofs, ofs));
            }
            return;
        }
        // A range under way holds what it has sent too: those packets may still be on their
        // way, and a client that lost one asks again after its timeout. What is not held
        // yet is queued in the pieces between the ranges waiting.
        while ofs < end && self.ranges.len() < MAX_RANGES {
            if let Some(&(_, _, stop)) = self.ranges.iter().find(|r| r.0 <= ofs && ofs < r.2) {
                ofs = stop;
                continue;
            }
            let cut = self
                .ranges
                .iter()
                .map(|r| r.0)
                .filter(|&start| ofs < start && start < end)
                .min()
                .unwrap_or(end);
            self.ranges.push_back((ofs, ofs, cut));
            ofs = cut;
        }
    }

    /// Sends up to `tokens` LOG_DATA of the ranges under way (and takes them).
    fn send(
        &mut self,
        to: EndpointId,
        tokens: &mut u32,
        out: &mut Vec<Outgoing>,
    ) -> std::io::Result<()> {
        while *tokens > 0 {
            let Some(&(_, ofs, end)) = self.ranges.front() else {
                break;
            };
            if ofs >= end {
                // At or past the end of the file: say so; an empty range inside it: nothing.
                self.ranges.pop_front();
                if ofs >= self.size {
                    self.push(to, ofs, &[], tokens, out);
                }
                continue;
            }
            // One read for every packet this poll may send from the range.
            let mut block = [0u8; FAST_BURST as usize * LOG_DATA_LEN];
            let want = ((end - ofs) as usize)
                .min(*tokens as usize * LOG_DATA_LEN)
                .min(block.len());
            self.file.seek(SeekFrom::Start(u64::from(ofs)))?;
            let got = read_up_to(&mut self.file, &mut block[..want])?;
            if got == 0 {
                // The file is shorter than listed (truncated since): its end is here.
                self.ranges.pop_front();
                self.push(to, ofs, &[], tokens, out);
                continue;
            }
            for (k, piece) in block[..got].chunks(LOG_DATA_LEN).enumerate() {
                self.push(to, ofs + (k * LOG_DATA_LEN) as u32, piece, tokens, out);
            }
            let next = ofs + got as u32;
            if next >= end {
                self.ranges.pop_front();
            } else if let Some(r) = self.ranges.front_mut() {
                r.1 = next;
            }
        }
        Ok(())
    }

    fn push(
        &self,
        to: EndpointId,
        ofs: u32,
        bytes: &[u8],
        tokens: &mut u32,
        out: &mut Vec<Outgoing>,
    ) {
        let mut data = [0u8; LOG_DATA_LEN];
        data[..bytes.len()].copy_from_slice(bytes);
        out.push(Outgoing {
            dest: Dest::Only(to),
            msg: MavMessage::LOG_DATA(dialect::LOG_DATA_DATA {
                ofs,
                id: self.id,
                count: bytes.len() as u8,
                data,
            }),
        });
        *tokens -= 1;
    }
}

/// Reads until `buf` is full or the file ends.
fn read_up_to(file: &mut File, buf: &mut [u8]) -> std::io::Result<usize> {
    let mut got = 0;
    while got < buf.len() {
        match file.read(&mut buf[got..]) {
            Ok(0) => break,
            Ok(n) => got += n,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(got)
}

#[cfg(test)]
mod tests {
    use super::*;

    const GCS: EndpointId = EndpointId(1);
    const OTHER: EndpointId = EndpointId(2);

    fn dir(name: &str, files: &[(&str, usize)]) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("gv-logs-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        for (i, &(file, len)) in files.iter().enumerate() {
            let bytes: Vec<u8> = (0..len).map(|k| (k * 7 + i * 13) as u8).collect();
            std::fs::write(dir.join(file), bytes).unwrap();
        }
        dir
    }

    fn list(start: u16, end: u16) -> MavMessage {
        MavMessage::LOG_REQUEST_LIST(dialect::LOG_REQUEST_LIST_DATA {
            start,
            end,
            target_system: 1,
            target_component: 1,
        })
    }

    fn data(id: u16, ofs: u32, count: u32) -> MavMessage {
        MavMessage::LOG_REQUEST_DATA(dialect::LOG_REQUEST_DATA_DATA {
            ofs,
            count,
            id,
            target_system: 1,
            target_component: 1,
        })
    }

    fn entries(out: &[Outgoing]) -> Vec<dialect::LOG_ENTRY_DATA> {
        out.iter()
            .filter_map(|o| match &o.msg {
                MavMessage::LOG_ENTRY(e) => Some(e.clone()),
                _ => None,
            })
            .collect()
    }

    fn packets(out: &[Outgoing]) -> Vec<dialect::LOG_DATA_DATA> {
        out.iter()
            .filter_map(|o| match &o.msg {
                MavMessage::LOG_DATA(d) => Some(d.clone()),
                _ => None,
            })
            .collect()
    }

    fn texts(out: &[Outgoing]) -> Vec<String> {
        out.iter()
            .filter_map(|o| match &o.msg {
                MavMessage::STATUSTEXT(t) => Some(t.text.to_str().unwrap_or("?").to_owned()),
                _ => None,
            })
            .collect()
    }

    /// Polls every `step_us` from `t_us` until the transfer has nothing left (at most `max`
    /// polls); returns the packets and the time reached.
    fn drain(logs: &mut Logs, mut t_us: u64, step_us: u64, max: usize) -> (Vec<Outgoing>, u64) {
        let mut out = Vec::new();
        for _ in 0..max {
            logs.poll(t_us, false, &mut out);
            if logs.next_deadline_us() == u64::MAX {
                break;
            }
            t_us += step_us;
        }
        (out, t_us)
    }

    /// The file's bytes as the packets carry them, checking that the offsets follow on.
    fn joined(packets: &[dialect::LOG_DATA_DATA]) -> Vec<u8> {
        let mut bytes = Vec::new();
        for p in packets {
            assert_eq!(p.ofs as usize, bytes.len(), "packets out of order");
            bytes.extend_from_slice(&p.data[..usize::from(p.count)]);
        }
        bytes
    }

    #[test]
    fn the_tlogs_are_listed_from_id_0_and_other_files_are_not() {
        let d = dir(
            "list",
            &[
                ("c.tlog", 300),
                ("b.tlog", 200),
                ("a.tlog", 100),
                ("notes.txt", 5),
            ],
        );
        std::fs::create_dir_all(d.join("sub.tlog")).unwrap();
        // c is the oldest; a and b were written in the same second.
        let at = |name: &str, s: u64| {
            let f = File::options().append(true).open(d.join(name)).unwrap();
            f.set_modified(UNIX_EPOCH + std::time::Duration::from_secs(s))
                .unwrap();
        };
        at("c.tlog", 1_800_000_000);
        at("b.tlog", 1_800_000_100);
        at("a.tlog", 1_800_000_100);
        let mut logs = Logs::new(Some(d.clone()));
        let mut out = Vec::new();
        assert!(logs.handle(GCS, &list(0, 0xffff), false, 0, &mut out));
        assert!(out.is_empty(), "sent by the poll");
        logs.poll(0, false, &mut out);
        let e = entries(&out);
        // Oldest first, then by name. Sizes, ids 0.., the count and the last id.
        let got: Vec<_> = e.iter().map(|e| (e.id, e.size, e.time_utc)).collect();
        assert_eq!(
            got,
            [
                (0, 300, 1_800_000_000),
                (1, 100, 1_800_000_100),
                (2, 200, 1_800_000_100)
            ]
        );
        assert!(e.iter().all(|e| e.num_logs == 3 && e.last_log_num == 2));
        assert!(out.iter().all(|o| o.dest == Dest::Only(GCS)));
        // A sub-range.
        out.clear();
        logs.handle(GCS, &list(1, 2), false, 0, &mut out);
        logs.poll(0, false, &mut out);
        assert_eq!(
            entries(&out).iter().map(|e| e.id).collect::<Vec<_>>(),
            [1, 2]
        );
        std::fs::remove_dir_all(d).unwrap();
    }

    #[test]
    fn a_long_list_goes_at_the_links_pace_and_on_while_armed() {
        let names: Vec<String> = (0..100).map(|k| format!("{k:03}.tlog")).collect();
        let files: Vec<(&str, usize)> = names.iter().map(|n| (n.as_str(), 10)).collect();
        let d = dir("longlist", &files);
        let mut logs = Logs::new(Some(d.clone()));
        logs.set_link_rate(GCS, 5760);
        let mut out = Vec::new();
        logs.handle(GCS, &list(0, 0xffff), false, 0, &mut out);
        let mut per_poll = Vec::new();
        let mut t = 0;
        while t <= 2_000_000 {
            let mut out = Vec::new();
            logs.poll(t, true, &mut out);
            per_poll.push(entries(&out).len());
            t += 20_000;
        }
        // 2 at once, then 18 a second.
        assert_eq!(per_poll[0], 2);
        assert!(per_poll.iter().all(|&n| n <= 2));
        let total: usize = per_poll.iter().sum();
        assert!((38..=39).contains(&total), "{total}");
        assert!(logs.next_deadline_us() < u64::MAX);
        // A new request for a short range replaces the rest of the list.
        let mut out = Vec::new();
        logs.handle(GCS, &list(99, 99), false, t, &mut out);
        let (out, _) = drain(&mut logs, t + 1_000_000, 100_000, 10);
        let ids: Vec<u16> = entries(&out).iter().map(|e| e.id).collect();
        assert_eq!(ids, [99]);
        assert_eq!(logs.next_deadline_us(), u64::MAX);
        std::fs::remove_dir_all(d).unwrap();
    }

    #[test]
    fn no_logs_is_one_entry_with_num_logs_0() {
        for logs in [Logs::new(None), Logs::new(Some(dir("none", &[])))] {
            let mut logs = logs;
            let mut out = Vec::new();
            logs.handle(GCS, &list(0, 0xffff), false, 0, &mut out);
            assert_eq!(entries(&out), [dialect::LOG_ENTRY_DATA::default()]);
        }
    }

    #[test]
    fn a_whole_file_arrives_in_order_and_ends_with_a_short_packet() {
        let d = dir("whole", &[("a.tlog", 1000)]);
        let mut logs = Logs::new(Some(d.clone()));
        let mut out = Vec::new();
        logs.handle(GCS, &list(0, 0xffff), false, 0, &mut out);
        out.clear();
        logs.handle(GCS, &data(0, 0, u32::MAX), false, 0, &mut out);
        assert_eq!(logs.next_deadline_us(), 0);
        let (out, _) = drain(&mut logs, 0, 10_000, 100);
        let p = packets(&out);
        assert_eq!(joined(&p), std::fs::read(d.join("a.tlog")).unwrap());
        assert_eq!(
            p.len(),
            12,
            "11 full packets and one of 10 bytes, no count-0 one"
        );
        assert_eq!(p.last().unwrap().count, 10);
        assert!(out.iter().all(|o| o.dest == Dest::Only(GCS)));
        std::fs::remove_dir_all(d).unwrap();
    }

    #[test]
    fn a_file_ending_on_a_packet_boundary_is_complete_when_asked_past_its_end() {
        let d = dir("boundary", &[("a.tlog", 270)]);
        let mut logs = Logs::new(Some(d.clone()));
        let mut out = Vec::new();
        logs.handle(GCS, &data(0, 0, u32::MAX), false, 0, &mut out);
        let (out, _) = drain(&mut logs, 0, 10_000, 10);
        let p = packets(&out);
        // No count-0 packet of its own accord: MAVProxy would take it for the end even
        // with packets lost before it.
        assert_eq!(
            p.iter().map(|p| (p.ofs, p.count)).collect::<Vec<_>>(),
            [(0, 90), (90, 90), (180, 90)]
        );
        assert!(!logs.transferring(GCS), "done: the file is closed");
        // MAVProxy, with every byte, asks from the end: one count-0 packet there. A range
        // inside the file is sent as asked.
        let mut out = Vec::new();
        logs.handle(GCS, &data(0, 90, 90), false, 0, &mut out);
        logs.handle(GCS, &data(0, 270, u32::MAX), false, 0, &mut out);
        logs.handle(GCS, &data(0, 400, 90), false, 0, &mut out);
        let (out, _) = drain(&mut logs, 1_000_000, 10_000, 10);
        let p = packets(&out);
        assert_eq!(
            p.iter().map(|p| (p.ofs, p.count)).collect::<Vec<_>>(),
            [(90, 90), (270, 0)]
        );
        std::fs::remove_dir_all(d).unwrap();
    }

    #[test]
    fn a_gap_asked_for_again_while_it_is_being_sent_is_sent_once() {
        let d = dir("again", &[("a.tlog", 90 * 100)]);
        let mut logs = Logs::new(Some(d.clone()));
        logs.set_link_rate(GCS, 5760);
        let mut out = Vec::new();
        // MAVSDK and QGroundControl ask for the first missing range again with every packet
        // that arrives after it.
        logs.handle(GCS, &data(0, 900, 900), false, 0, &mut out);
        let mut t = 0;
        let mut sent = Vec::new();
        for _ in 0..20 {
            let mut out = Vec::new();
            logs.poll(t, false, &mut out);
            for p in packets(&out) {
                sent.push(p.ofs);
                logs.handle(
                    GCS,
                    &data(0, p.ofs + 90, 1800 - p.ofs - 90),
                    false,
                    t,
                    &mut out,
                );
            }
            t += 100_000;
        }
        assert_eq!(sent, (10..20).map(|k| k * 90).collect::<Vec<_>>());
        // A part already sent is sent again (the client lost it), the rest not twice.
        let mut out = Vec::new();
        logs.handle(GCS, &data(0, 900, 90), false, t, &mut out);
        logs.handle(GCS, &data(0, 900, 270), false, t, &mut out);
        let (out, _) = drain(&mut logs, t, 100_000, 20);
        let p = packets(&out);
        assert_eq!(
            p.iter().map(|p| p.ofs).collect::<Vec<_>>(),
            [900, 990, 1080]
        );
        std::fs::remove_dir_all(d).unwrap();
    }

    #[test]
    fn ranges_of_one_log_queue_up_and_another_log_replaces_them() {
        let d = dir("ranges", &[("a.tlog", 900), ("b.tlog", 900)]);
        let mut logs = Logs::new(Some(d.clone()));
        let mut out = Vec::new();
        // MAVProxy asks for the gaps it found at once.
        logs.handle(GCS, &data(0, 180, 180), false, 0, &mut out);
        logs.handle(GCS, &data(0, 540, 90), false, 0, &mut out);
        let (out, _) = drain(&mut logs, 0, 10_000, 10);
        let p = packets(&out);
        assert_eq!(p.iter().map(|p| p.ofs).collect::<Vec<_>>(), [180, 270, 540]);
        let a = std::fs::read(d.join("a.tlog")).unwrap();
        assert_eq!(&p[2].data[..], &a[540..630]);
        // Another log is a new transfer; another client has its own.
        let mut out = Vec::new();
        logs.handle(GCS, &data(0, 0, 900), false, 0, &mut out);
        logs.handle(GCS, &data(1, 0, 180), false, 0, &mut out);
        logs.handle(OTHER, &data(0, 0, 90), false, 0, &mut out);
        let (out, _) = drain(&mut logs, 1_000_000, 10_000, 10);
        let to = |ep| {
            out.iter()
                .filter(|o| o.dest == Dest::Only(ep))
                .filter_map(|o| match &o.msg {
                    MavMessage::LOG_DATA(d) => Some((d.id, d.ofs)),
                    _ => None,
                })
                .collect::<Vec<_>>()
        };
        assert_eq!(to(GCS), [(1, 0), (1, 90)]);
        assert_eq!(to(OTHER), [(0, 0)]);
        std::fs::remove_dir_all(d).unwrap();
    }

    #[test]
    fn requests_overlapping_waiting_ranges_queue_only_what_is_not_held() {
        let d = dir("overlap", &[("a.tlog", 90 * 100)]);
        let mut logs = Logs::new(Some(d.clone()));
        logs.set_link_rate(GCS, 5760);
        let mut out = Vec::new();
        logs.handle(GCS, &data(0, 900, 900), false, 0, &mut out);
        logs.handle(GCS, &data(0, 2700, 180), false, 0, &mut out);
        // Starts before the first, spans both: only the pieces around them.
        logs.handle(GCS, &data(0, 810, 2250), false, 0, &mut out);
        let (out, t) = drain(&mut logs, 0, 100_000, 100);
        let mut ofs: Vec<u32> = packets(&out).iter().map(|p| p.ofs).collect();
        ofs.sort_unstable();
        let want: Vec<u32> = (9..34).map(|k| k * 90).collect();
        assert_eq!(ofs, want, "each packet once");
        // Once a range is done, a request for its bytes is a new one (the client lost them).
        let mut out = Vec::new();
        logs.handle(GCS, &data(0, 900, 90), false, t, &mut out);
        let (out, _) = drain(&mut logs, t, 100_000, 10);
        assert_eq!(
            packets(&out).iter().map(|p| p.ofs).collect::<Vec<_>>(),
            [900]
        );
        std::fs::remove_dir_all(d).unwrap();
    }

    #[test]
    fn at_most_max_ranges_wait() {
        let d = dir("max", &[("a.tlog", 90 * 100)]);
        let mut logs = Logs::new(Some(d.clone()));
        let mut out = Vec::new();
        for k in 0..50 {
            logs.handle(GCS, &data(0, k * 180, 90), false, 0, &mut out);
        }
        let (out, _) = drain(&mut logs, 0, 10_000, 100);
        assert_eq!(packets(&out).len(), MAX_RANGES);
        std::fs::remove_dir_all(d).unwrap();
    }

    #[test]
    fn hostile_requests_neither_panic_nor_send_what_was_not_asked() {
        let d = dir("hostile", &[("a.tlog", 500)]);
        let mut logs = Logs::new(Some(d.clone()));
        let mut out = Vec::new();
        // Past the end, near u32::MAX: one count-0 packet at its offset.
        logs.handle(GCS, &data(0, u32::MAX - 3, u32::MAX), false, 0, &mut out);
        // Nothing at all: count 0 inside the file; a list whose start is past its end or
        // past the last log.
        logs.handle(OTHER, &data(0, 90, 0), false, 0, &mut out);
        logs.handle(OTHER, &list(5, 2), false, 0, &mut out);
        logs.handle(OTHER, &list(3, 0xffff), false, 0, &mut out);
        // The largest id does not exist.
        logs.handle(OTHER, &data(u16::MAX, 0, 90), false, 0, &mut out);
        let (more, _) = drain(&mut logs, 0, 10_000, 10);
        out.extend(more);
        let p = packets(&out);
        assert_eq!(
            p.iter().map(|p| (p.ofs, p.count)).collect::<Vec<_>>(),
            [(u32::MAX - 3, 0)]
        );
        assert!(entries(&out).is_empty());
        assert_eq!(texts(&out), ["Log 65535 does not exist: 1 logs"]);
        std::fs::remove_dir_all(d).unwrap();
    }

    #[test]
    fn a_client_gets_no_fresh_burst_per_request_and_errors_are_told_once_a_while() {
        let d = dir("burst", &[("a.tlog", 90 * 100), ("b.tlog", 90 * 100)]);
        let mut logs = Logs::new(Some(d.clone()));
        let mut out = Vec::new();
        // Alternating logs, one packet each, in the same instant: one burst in all.
        for k in 0..100 {
            logs.handle(GCS, &data(k % 2, 0, 90), false, 0, &mut out);
            logs.poll(0, false, &mut out);
        }
        assert_eq!(packets(&out).len(), FAST_BURST as usize);
        // A log that has gone, asked for again and again: told once per TEXT_REPEAT_US.
        std::fs::remove_file(d.join("b.tlog")).unwrap();
        let end = MavMessage::LOG_REQUEST_END(dialect::LOG_REQUEST_END_DATA {
            target_system: 1,
            target_component: 1,
        });
        let mut out = Vec::new();
        logs.handle(GCS, &end, false, 0, &mut out);
        for k in 0..20 {
            logs.handle(GCS, &data(1, 0, 90), false, k * 500_000, &mut out);
            logs.handle(GCS, &data(7, 0, 90), false, k * 500_000, &mut out);
        }
        assert_eq!(
            texts(&out),
            [
                "Log 1 unreadable: entity not found",
                "Log 7 does not exist: 2 logs",
                "Log 1 unreadable: entity not found",
                "Log 7 does not exist: 2 logs",
            ]
        );
        std::fs::remove_dir_all(d).unwrap();
    }

    #[test]
    fn downloads_take_a_share_of_a_serial_links_bytes() {
        assert_eq!(
            Pace::for_link(None),
            Pace {
                packets_s: FAST_PACKETS_S,
                burst: FAST_BURST
            }
        );
        // 57600 baud: 5760 B/s, 40 % of it in frames of 122 B.
        assert_eq!(
            Pace::for_link(Some(5760)),
            Pace {
                packets_s: 18,
                burst: 2
            }
        );
        assert_eq!(Pace::for_link(Some(11_520)).packets_s, 37);
        assert_eq!(Pace::for_link(Some(100)).packets_s, 1);
        assert_eq!(Pace::for_link(Some(u32::MAX)).packets_s, FAST_PACKETS_S);

        let d = dir("pace", &[("a.tlog", 90 * 400 + 1)]);
        for link in [None, Some(5760)] {
            let pace = Pace::for_link(link);
            let mut logs = Logs::new(Some(d.clone()));
            if let Some(b) = link {
                logs.set_link_rate(GCS, b);
            }
            let mut out = Vec::new();
            logs.handle(GCS, &data(0, 0, u32::MAX), false, 0, &mut out);
            // Polls every 20 ms (a head frame) for 2 s.
            let mut sent = Vec::new();
            let mut t = 0;
            while t <= 2_000_000 {
                let mut out = Vec::new();
                logs.poll(t, false, &mut out);
                sent.push(packets(&out).len());
                t += 20_000;
            }
            let total: usize = sent.iter().sum();
            assert_eq!(sent[0], pace.burst as usize);
            assert!(sent.iter().all(|&n| n <= pace.burst as usize));
            if link.is_some() {
                // The burst, then 18 per second.
                assert!((38..=39).contains(&total), "{total}");
            } else {
                // Every packet of the file within 2 s.
                assert_eq!(total, 401);
            }
        }
        std::fs::remove_dir_all(d).unwrap();
    }

    #[test]
    fn the_deadline_wakes_the_poll_for_half_a_burst() {
        let d = dir("deadline", &[("a.tlog", 90 * 1000)]);
        for (link, wait_us) in [(Some(5760), 55_556), (None, 20 * 1_000_000 / 2000)] {
            let mut logs = Logs::new(Some(d.clone()));
            if let Some(b) = link {
                logs.set_link_rate(GCS, b);
            }
            let mut out = Vec::new();
            assert_eq!(logs.next_deadline_us(), u64::MAX);
            logs.handle(GCS, &data(0, 0, u32::MAX), false, 1_000, &mut out);
            assert_eq!(logs.next_deadline_us(), 0);
            logs.poll(1_000, false, &mut out);
            assert_eq!(logs.next_deadline_us(), 1_000 + wait_us, "{link:?}");
            // Polled earlier (a head frame), what has been earned; by the deadline, half a
            // burst (at least one) in all.
            let pace = Pace::for_link(link);
            let mut out = Vec::new();
            logs.poll(1_000 + wait_us / 2, false, &mut out);
            let early = packets(&out).len();
            assert_eq!(
                early as u64,
                wait_us / 2 * u64::from(pace.packets_s) / 1_000_000
            );
            logs.poll(1_000 + wait_us, false, &mut out);
            let half = (pace.burst / 2).max(1) as usize;
            assert_eq!(packets(&out).len(), half, "{link:?}");
        }
        std::fs::remove_dir_all(d).unwrap();
    }

    #[test]
    fn no_download_while_armed_and_arming_stops_one() {
        let d = dir("armed", &[("a.tlog", 90 * 100)]);
        let mut logs = Logs::new(Some(d.clone()));
        let mut out = Vec::new();
        logs.handle(GCS, &data(0, 0, u32::MAX), true, 0, &mut out);
        assert_eq!(texts(&out), [LOGS_ARMED]);
        assert!(!logs.transferring(GCS));
        // MAVSDK asks again every half second: told once per TEXT_REPEAT_US.
        let mut out = Vec::new();
        logs.handle(GCS, &data(0, 0, u32::MAX), true, 500_000, &mut out);
        assert!(out.is_empty());
        logs.handle(GCS, &data(0, 0, u32::MAX), true, TEXT_REPEAT_US, &mut out);
        assert_eq!(texts(&out), [LOGS_ARMED]);
        // Disarmed it starts; arming stops it at the next poll.
        let t = 2 * TEXT_REPEAT_US;
        let mut out = Vec::new();
        logs.handle(GCS, &data(0, 0, u32::MAX), false, t, &mut out);
        logs.poll(t, false, &mut out);
        assert_eq!(packets(&out).len(), FAST_BURST as usize);
        let mut out = Vec::new();
        logs.poll(t + 20_000, true, &mut out);
        assert!(packets(&out).is_empty());
        assert_eq!(texts(&out), [LOGS_STOPPED_ARMED]);
        assert!(!logs.transferring(GCS));
        assert_eq!(logs.next_deadline_us(), u64::MAX);
        // A download that has finished is not "stopped" by arming.
        let t = t + 1_000_000;
        let mut out = Vec::new();
        logs.handle(GCS, &data(0, 0, 180), false, t, &mut out);
        logs.poll(t, false, &mut out);
        assert_eq!(packets(&out).len(), 2);
        let mut out = Vec::new();
        logs.poll(t + 20_000, true, &mut out);
        assert!(out.is_empty(), "{:?}", texts(&out));
        std::fs::remove_dir_all(d).unwrap();
    }

    #[test]
    fn bad_requests_are_told_and_end_only_the_askers_transfer() {
        let d = dir("bad", &[("a.tlog", 500), ("b.tlog", 90 * 100)]);
        let mut logs = Logs::new(Some(d.clone()));
        let mut out = Vec::new();
        logs.handle(OTHER, &data(1, 0, u32::MAX), false, 0, &mut out);
        logs.handle(GCS, &data(1, 0, u32::MAX), false, 0, &mut out);
        logs.handle(GCS, &data(7, 0, u32::MAX), false, 0, &mut out);
        assert_eq!(texts(&out), ["Log 7 does not exist: 2 logs"]);
        assert!(packets(&out).is_empty());
        assert!(!logs.transferring(GCS));
        // A file deleted since the listing (the tlog's rotation).
        std::fs::remove_file(d.join("a.tlog")).unwrap();
        let mut out = Vec::new();
        logs.handle(GCS, &data(0, 0, u32::MAX), false, 0, &mut out);
        assert_eq!(texts(&out), ["Log 0 unreadable: entity not found"]);
        assert!(!logs.transferring(GCS));
        // Nor does a client's new listing end another's download.
        logs.handle(GCS, &list(0, 0xffff), false, 0, &mut out);
        assert!(logs.transferring(OTHER));
        // LOG_ERASE is refused and deletes nothing.
        let mut out = Vec::new();
        let erase = MavMessage::LOG_ERASE(dialect::LOG_ERASE_DATA {
            target_system: 1,
            target_component: 1,
        });
        assert!(logs.handle(GCS, &erase, false, 0, &mut out));
        assert_eq!(texts(&out), [LOGS_NOT_ERASED]);
        assert!(d.join("b.tlog").exists());
        // Other messages are not the log server's.
        assert!(!logs.handle(
            GCS,
            &MavMessage::HEARTBEAT(Default::default()),
            false,
            0,
            &mut out
        ));
        std::fs::remove_dir_all(d).unwrap();
    }

    #[test]
    fn a_transfer_ends_with_log_request_end_a_new_list_or_its_client() {
        let d = dir("end", &[("a.tlog", 90 * 100)]);
        let end = MavMessage::LOG_REQUEST_END(dialect::LOG_REQUEST_END_DATA {
            target_system: 1,
            target_component: 1,
        });
        for stop in 0..3 {
            let mut logs = Logs::new(Some(d.clone()));
            let mut out = Vec::new();
            logs.handle(GCS, &data(0, 0, u32::MAX), false, 0, &mut out);
            assert!(logs.transferring(GCS));
            match stop {
                0 => {
                    // Another client's LOG_REQUEST_END is not this one's.
                    logs.handle(OTHER, &end, false, 0, &mut out);
                    assert!(logs.transferring(GCS));
                    logs.handle(GCS, &end, false, 0, &mut out);
                }
                1 => {
                    logs.handle(GCS, &list(0, 0xffff), false, 0, &mut out);
                }
                _ => logs.endpoint_removed(GCS),
            }
            assert!(!logs.transferring(GCS), "case {stop}");
            let mut out = Vec::new();
            logs.poll(20_000, false, &mut out);
            assert!(packets(&out).is_empty());
        }
        std::fs::remove_dir_all(d).unwrap();
    }

    #[test]
    fn a_file_grown_since_the_listing_is_served_as_listed() {
        let d = dir("grow", &[("a.tlog", 200)]);
        let mut logs = Logs::new(Some(d.clone()));
        let mut out = Vec::new();
        logs.handle(GCS, &list(0, 0xffff), false, 0, &mut out);
        let mut f = std::fs::OpenOptions::new()
            .append(true)
            .open(d.join("a.tlog"))
            .unwrap();
        std::io::Write::write_all(&mut f, &[1u8; 500]).unwrap();
        logs.handle(GCS, &data(0, 0, u32::MAX), false, 0, &mut out);
        let (out, _) = drain(&mut logs, 0, 10_000, 10);
        let p = packets(&out);
        assert_eq!(joined(&p).len(), 200);
        std::fs::remove_dir_all(d).unwrap();
    }
}
