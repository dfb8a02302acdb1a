//! Log download: the gateway's tlogs ([`crate::tlog`]) served over MAVLink's log messages,
//! as QGroundControl's Analyze → Log Download page, MAVProxy's `log` module and MAVSDK's
//! LogFiles plugin fetch an autopilot's logs.
//!
//! - **LOG_REQUEST_LIST** (start, end): the `*.tlog` files of the tlog directory are listed
//!   again, oldest first, and one LOG_ENTRY per id in the range goes to the asker. Ids count
//!   from 0 (as PX4's, and as MAVSDK and QGroundControl expect of a non-ArduPilot vehicle:
//!   MAVSDK takes an id ≥ `num_logs` for "no logs"). With no logs, one LOG_ENTRY with
//!   `num_logs` 0 says so. The size is the file's size as listed: the file being written
//!   grows, and a download of it ends where the listing saw it end.
//! - **LOG_REQUEST_DATA** (id, ofs, count): LOG_DATA packets of 90 bytes from `ofs` up to
//!   `ofs + count` or the end of the file (`count` 0xFFFFFFFF: to the end). A range that
//!   reaches the end of the file ends with a short packet; one that ends on a 90-byte
//!   boundary gets a packet of `count` 0 there, and so does a request at or past the end
//!   (MAVProxy's sign that the file is complete). Requests for the same log queue up (MAVProxy
//!   asks for up to 20 missing ranges at once, [`MAX_RANGES`] are kept); one for another log,
//!   or from another client, replaces the transfer.
//! - **Pacing.** LOG_DATA leaves at [`FAST_PACKETS_S`] (about 180 kB/s) to a network client and
//!   at [`RADIO_PACKETS_S`] (about 2.7 kB/s of a 57600-baud modem's 5.7) to a radio, so the
//!   client's queue and the radio's bulk queue are not flooded and telemetry keeps flowing.
//! - **Not while armed.** A download is refused ([`LOGS_ARMED`], to the asker, at most every
//!   [`TEXT_REPEAT_US`]) and one in progress stops when the vehicle arms
//!   ([`LOGS_STOPPED_ARMED`]): the link is the pilot's then.
//! - **LOG_REQUEST_END** stops the transfer. **LOG_ERASE** is refused ([`LOGS_NOT_ERASED`]): the
//!   tlog writer deletes old files itself (`[tlog] files_kept`).
//!
//! A file that has gone (deleted by the tlog's rotation since the listing) or cannot be read
//! ends the transfer with a text naming the log and the reason. Reading is plain file IO of
//! at most [`FAST_BURST`] × 90 bytes per poll, from the page cache in practice.

use std::collections::{BTreeSet, VecDeque};
use std::fs::File;
use std::io::{Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};
use std::time::UNIX_EPOCH;

use mavlink::dialects::development::{self as dialect, MavMessage};

use super::{Dest, EndpointId, Outgoing};

/// Bytes of log data in one LOG_DATA.
pub const LOG_DATA_LEN: usize = 90;
/// Ranges of one log waiting to be sent; further requests are dropped until some are done
/// (the client asks again for what it lacks).
pub const MAX_RANGES: usize = 32;
/// LOG_DATA per second to a network client.
pub const FAST_PACKETS_S: u32 = 2000;
/// LOG_DATA at most in one poll to a network client.
pub const FAST_BURST: u32 = 40;
/// LOG_DATA per second to a radio ([`crate::router::ClientPolicy::shaped`]).
pub const RADIO_PACKETS_S: u32 = 25;
/// LOG_DATA at most in one poll to a radio.
pub const RADIO_BURST: u32 = 2;
/// A refusal is told to the same client again at most this often, µs (MAVSDK asks again
/// every half second).
pub const TEXT_REPEAT_US: u64 = 5_000_000;
/// Told when a download is asked for, or is going on, while armed (≤ 50 bytes).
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

/// A download in progress.
#[derive(Debug)]
struct Transfer {
    to: EndpointId,
    id: u16,
    file: File,
    size: u32,
    /// Byte ranges `[ofs, end)` still to send, the first one under way.
    ranges: VecDeque<(u32, u32)>,
    /// A count-0 LOG_DATA at the end of the file is owed (the range ended on a boundary).
    eof_owed: Option<u32>,
    /// Packets that may leave now (token bucket), and when it was last filled, µs.
    tokens: u32,
    filled_us: u64,
}

/// The log server of one vehicle.
#[derive(Debug, Default)]
pub struct Logs {
    dir: Option<PathBuf>,
    listed: Option<Vec<LogFile>>,
    transfer: Option<Transfer>,
    radios: BTreeSet<EndpointId>,
    /// When each client was last told a refusal, µs.
    told: Vec<(EndpointId, &'static str, u64)>,
}

impl Logs {
    /// Serves the tlogs of `dir` (`None`: no logs, every list is empty).
    pub fn new(dir: Option<PathBuf>) -> Self {
        Logs {
            dir,
            ..Logs::default()
        }
    }

    /// `id` is a radio: its downloads go at [`RADIO_PACKETS_S`].
    pub fn set_radio(&mut self, id: EndpointId) {
        self.radios.insert(id);
    }

    /// A client went away: its transfer ends.
    pub fn endpoint_removed(&mut self, id: EndpointId) {
        self.radios.remove(&id);
        self.told.retain(|t| t.0 != id);
        if self.transfer.as_ref().is_some_and(|t| t.to == id) {
            self.transfer = None;
        }
    }

    /// Whether a download is going on.
    pub fn transferring(&self) -> bool {
        self.transfer.is_some()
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
                let files = self.relist();
                let count = u16::try_from(files.len()).unwrap_or(u16::MAX);
                if count == 0 {
                    out.push(Outgoing {
                        dest: reply,
                        msg: MavMessage::LOG_ENTRY(dialect::LOG_ENTRY_DATA::default()),
                    });
                }
                let last = count.saturating_sub(1);
                for id in (r.start..=r.end.min(last)).take_while(|_| count > 0) {
                    let f = &files[usize::from(id)];
                    out.push(Outgoing {
                        dest: reply,
                        msg: MavMessage::LOG_ENTRY(dialect::LOG_ENTRY_DATA {
                            time_utc: f.time_utc,
                            size: f.size,
                            id,
                            num_logs: count,
                            last_log_num: last,
                        }),
                    });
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
                if self.transfer.as_ref().is_some_and(|t| t.to == from) {
                    self.transfer = None;
                }
            }
            MavMessage::LOG_ERASE(_) => self.tell(from, LOGS_NOT_ERASED, now_us, out),
            _ => return false,
        }
        true
    }

    /// Lists the directory again; the ids may now name other files, so a transfer ends.
    fn relist(&mut self) -> &[LogFile] {
        self.transfer = None;
        let files = self.dir.as_deref().map(list_dir).unwrap_or_default();
        self.listed.insert(files)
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
        if let Some(t) = self
            .transfer
            .as_mut()
            .filter(|t| t.to == from && t.id == id)
        {
            if t.ranges.len() < MAX_RANGES {
                t.ranges.push_back((ofs, end_of(t.size)));
            }
            return;
        }
        if self.listed.is_none() {
            self.relist();
        }
        let listed = self.listed.as_deref().unwrap_or_default();
        let Some(entry) = listed.get(usize::from(id)) else {
            let text = format!("Log {id} does not exist: {} logs", listed.len());
            self.transfer = None;
            push_text(out, from, dialect::MavSeverity::MAV_SEVERITY_WARNING, &text);
            return;
        };
        let (path, size) = (entry.path.clone(), entry.size);
        match File::open(&path) {
            Ok(file) => {
                let radio = self.radios.contains(&from);
                self.transfer = Some(Transfer {
                    to: from,
                    id,
                    file,
                    size,
                    ranges: VecDeque::from([(ofs, end_of(size))]),
                    eof_owed: None,
                    tokens: burst(radio),
                    filled_us: now_us,
                });
            }
            Err(e) => {
                tracing::warn!(log = %path.display(), "log download: cannot open: {e}");
                self.transfer = None;
                let text = format!("Log {id} unreadable: {}", e.kind());
                push_text(out, from, dialect::MavSeverity::MAV_SEVERITY_WARNING, &text);
            }
        }
    }

    /// Sends the LOG_DATA that are due (and stops a transfer when the vehicle has armed).
    pub fn poll(&mut self, now_us: u64, armed: bool, out: &mut Vec<Outgoing>) {
        let Some(t) = self.transfer.as_mut() else {
            return;
        };
        if armed {
            let to = t.to;
            self.transfer = None;
            push_text(
                out,
                to,
                dialect::MavSeverity::MAV_SEVERITY_WARNING,
                LOGS_STOPPED_ARMED,
            );
            return;
        }
        t.refill(now_us, self.radios.contains(&t.to));
        if let Err(e) = t.send(out) {
            let (to, id) = (t.to, t.id);
            tracing::warn!(log = id, "log download: read failed: {e}");
            self.transfer = None;
            let text = format!("Log {id} unreadable: {}", e.kind());
            push_text(out, to, dialect::MavSeverity::MAV_SEVERITY_WARNING, &text);
        }
    }

    /// When [`Logs::poll`] next has something to send, µs (`u64::MAX`: nothing).
    pub fn next_deadline_us(&self) -> u64 {
        match &self.transfer {
            Some(t) if !t.ranges.is_empty() || t.eof_owed.is_some() => {
                if t.tokens > 0 {
                    0
                } else {
                    t.filled_us + 1_000_000 / u64::from(rate(self.radios.contains(&t.to)))
                }
            }
            _ => u64::MAX,
        }
    }

    fn tell(&mut self, to: EndpointId, text: &'static str, now_us: u64, out: &mut Vec<Outgoing>) {
        let recent = self.told.iter_mut().find(|t| t.0 == to && t.1 == text);
        match recent {
            Some(t) if now_us < t.2.saturating_add(TEXT_REPEAT_US) => return,
            Some(t) => t.2 = now_us,
            None => self.told.push((to, text, now_us)),
        }
        push_text(out, to, dialect::MavSeverity::MAV_SEVERITY_WARNING, text);
    }
}

fn burst(radio: bool) -> u32 {
    if radio { RADIO_BURST } else { FAST_BURST }
}

fn rate(radio: bool) -> u32 {
    if radio {
        RADIO_PACKETS_S
    } else {
        FAST_PACKETS_S
    }
}

fn push_text(out: &mut Vec<Outgoing>, to: EndpointId, severity: dialect::MavSeverity, text: &str) {
    out.push(Outgoing {
        dest: Dest::Only(to),
        msg: super::telemetry::statustext(severity, text),
    });
}

impl Transfer {
    /// Adds the packets earned since the last fill, at most a burst.
    fn refill(&mut self, now_us: u64, radio: bool) {
        let rate = u64::from(rate(radio));
        let earned = now_us.saturating_sub(self.filled_us) * rate / 1_000_000;
        if earned == 0 {
            return;
        }
        let tokens = u64::from(self.tokens) + earned;
        if tokens >= u64::from(burst(radio)) {
            self.tokens = burst(radio);
            self.filled_us = now_us;
        } else {
            self.tokens = tokens as u32;
            // Keep the fraction of a packet earned beyond the last whole one.
            self.filled_us += earned * 1_000_000 / rate;
        }
    }

    /// Sends up to `tokens` LOG_DATA of the ranges under way.
    fn send(&mut self, out: &mut Vec<Outgoing>) -> std::io::Result<()> {
        while self.tokens > 0 {
            if let Some(at) = self.eof_owed.take() {
                self.push(at, &[], out);
                continue;
            }
            let Some(&(ofs, end)) = self.ranges.front() else {
                break;
            };
            if ofs >= end {
                // At or past the end of the file: say so; an empty range inside it: nothing.
                self.ranges.pop_front();
                if ofs >= self.size {
                    self.push(ofs, &[], out);
                }
                continue;
            }
            let len = ((end - ofs) as usize).min(LOG_DATA_LEN);
            let mut data = [0u8; LOG_DATA_LEN];
            self.file.seek(SeekFrom::Start(u64::from(ofs)))?;
            let got = read_up_to(&mut self.file, &mut data[..len])?;
            if got == 0 {
                // The file is shorter than listed (truncated since): its end is here.
                self.ranges.pop_front();
                self.push(ofs, &[], out);
                continue;
            }
            self.push(ofs, &data[..got], out);
            let next = ofs + got as u32;
            if next >= end {
                self.ranges.pop_front();
                if next >= self.size && got == LOG_DATA_LEN {
                    self.eof_owed = Some(next);
                }
            } else if let Some(r) = self.ranges.front_mut() {
                r.0 = next;
            }
        }
        Ok(())
    }

    fn push(&mut self, ofs: u32, bytes: &[u8], out: &mut Vec<Outgoing>) {
        let mut data = [0u8; LOG_DATA_LEN];
        data[..bytes.len()].copy_from_slice(bytes);
        out.push(Outgoing {
            dest: Dest::Only(self.to),
            msg: MavMessage::LOG_DATA(dialect::LOG_DATA_DATA {
                ofs,
                id: self.id,
                count: bytes.len() as u8,
                data,
            }),
        });
        self.tokens -= 1;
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
            &[("b.tlog", 300), ("a.tlog", 100), ("notes.txt", 5)],
        );
        std::fs::create_dir_all(d.join("sub.tlog")).unwrap();
        let mut logs = Logs::new(Some(d.clone()));
        let mut out = Vec::new();
        assert!(logs.handle(GCS, &list(0, 0xffff), false, 0, &mut out));
        let e = entries(&out);
        assert_eq!(e.len(), 2);
        // Same second: by name. Sizes, ids 0.., the count and the last id.
        assert_eq!((e[0].id, e[0].size, e[1].id, e[1].size), (0, 100, 1, 300));
        assert!(e.iter().all(|e| e.num_logs == 2 && e.last_log_num == 1));
        assert!(e[0].time_utc > 1_700_000_000, "{}", e[0].time_utc);
        assert!(out.iter().all(|o| o.dest == Dest::Only(GCS)));
        // A sub-range.
        out.clear();
        logs.handle(GCS, &list(1, 1), false, 0, &mut out);
        assert_eq!(entries(&out).iter().map(|e| e.id).collect::<Vec<_>>(), [1]);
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
    fn a_file_ending_on_a_packet_boundary_ends_with_a_count_0_packet() {
        let d = dir("boundary", &[("a.tlog", 270)]);
        let mut logs = Logs::new(Some(d.clone()));
        let mut out = Vec::new();
        logs.handle(GCS, &data(0, 0, u32::MAX), false, 0, &mut out);
        let (out, _) = drain(&mut logs, 0, 10_000, 10);
        let p = packets(&out);
        assert_eq!(
            p.iter().map(|p| (p.ofs, p.count)).collect::<Vec<_>>(),
            [(0, 90), (90, 90), (180, 90), (270, 0)]
        );
        // A range that stops before the end owes nothing; a request at or past it gets a
        // count-0 packet at its own offset.
        let mut out = Vec::new();
        logs.handle(GCS, &data(0, 90, 90), false, 0, &mut out);
        logs.handle(GCS, &data(0, 400, 90), false, 0, &mut out);
        let (out, _) = drain(&mut logs, 1_000_000, 10_000, 10);
        let p = packets(&out);
        assert_eq!(
            p.iter().map(|p| (p.ofs, p.count)).collect::<Vec<_>>(),
            [(90, 90), (400, 0)]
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
        // Another log, even from another client, is a new transfer.
        let mut out = Vec::new();
        logs.handle(GCS, &data(0, 0, 900), false, 0, &mut out);
        logs.handle(OTHER, &data(1, 0, 90), false, 0, &mut out);
        let (out, _) = drain(&mut logs, 1_000_000, 10_000, 10);
        let p = packets(&out);
        assert_eq!(p.len(), 1);
        assert_eq!((p[0].id, out[0].dest), (1, Dest::Only(OTHER)));
        std::fs::remove_dir_all(d).unwrap();
    }

    #[test]
    fn downloads_are_paced_more_slowly_to_a_radio() {
        let d = dir("pace", &[("a.tlog", 90 * 400)]);
        for radio in [false, true] {
            let mut logs = Logs::new(Some(d.clone()));
            if radio {
                logs.set_radio(GCS);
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
            let first = sent[0];
            if radio {
                assert_eq!(first, RADIO_BURST as usize);
                // 25/s for 2 s after the first burst.
                assert!((50..=52).contains(&total), "{total}");
                assert!(sent.iter().all(|&n| n <= RADIO_BURST as usize));
            } else {
                assert_eq!(first, FAST_BURST as usize);
                // Every packet of the file (and the count-0 one) within 2 s, never more
                // than a burst per poll.
                assert_eq!(total, 401);
                assert!(sent.iter().all(|&n| n <= FAST_BURST as usize));
            }
        }
        std::fs::remove_dir_all(d).unwrap();
    }

    #[test]
    fn the_deadline_says_when_the_next_packet_is_due() {
        let d = dir("deadline", &[("a.tlog", 90 * 100)]);
        let mut logs = Logs::new(Some(d.clone()));
        logs.set_radio(GCS);
        let mut out = Vec::new();
        assert_eq!(logs.next_deadline_us(), u64::MAX);
        logs.handle(GCS, &data(0, 0, u32::MAX), false, 1_000, &mut out);
        assert_eq!(logs.next_deadline_us(), 0);
        logs.poll(1_000, false, &mut out);
        assert_eq!(logs.next_deadline_us(), 1_000 + 40_000);
        // Polled early, nothing; at the deadline, one.
        let mut out = Vec::new();
        logs.poll(30_000, false, &mut out);
        assert!(packets(&out).is_empty());
        logs.poll(41_000, false, &mut out);
        assert_eq!(packets(&out).len(), 1);
        std::fs::remove_dir_all(d).unwrap();
    }

    #[test]
    fn no_download_while_armed_and_arming_stops_one() {
        let d = dir("armed", &[("a.tlog", 90 * 100)]);
        let mut logs = Logs::new(Some(d.clone()));
        let mut out = Vec::new();
        logs.handle(GCS, &data(0, 0, u32::MAX), true, 0, &mut out);
        assert_eq!(texts(&out), [LOGS_ARMED]);
        assert!(!logs.transferring());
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
        assert!(!logs.transferring());
        assert_eq!(logs.next_deadline_us(), u64::MAX);
        std::fs::remove_dir_all(d).unwrap();
    }

    #[test]
    fn bad_requests_are_told_and_end_nothing_else() {
        let d = dir("bad", &[("a.tlog", 500), ("b.tlog", 500)]);
        let mut logs = Logs::new(Some(d.clone()));
        let mut out = Vec::new();
        logs.handle(GCS, &data(7, 0, u32::MAX), false, 0, &mut out);
        assert_eq!(texts(&out), ["Log 7 does not exist: 2 logs"]);
        assert!(packets(&out).is_empty());
        // A file deleted since the listing (the tlog's rotation).
        std::fs::remove_file(d.join("a.tlog")).unwrap();
        let mut out = Vec::new();
        logs.handle(GCS, &data(0, 0, u32::MAX), false, 0, &mut out);
        assert_eq!(texts(&out), ["Log 0 unreadable: entity not found"]);
        assert!(!logs.transferring());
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
            assert!(logs.transferring());
            match stop {
                0 => {
                    // Another client's LOG_REQUEST_END is not this one's.
                    logs.handle(OTHER, &end, false, 0, &mut out);
                    assert!(logs.transferring());
                    logs.handle(GCS, &end, false, 0, &mut out);
                }
                1 => {
                    logs.handle(GCS, &list(0, 0xffff), false, 0, &mut out);
                }
                _ => logs.endpoint_removed(GCS),
            }
            assert!(!logs.transferring(), "case {stop}");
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
