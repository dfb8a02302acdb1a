//! The geofence: the zones a ground station uploads as the fence list
//! (MAV_MISSION_TYPE_FENCE: inclusion and exclusion polygons and circles) and the `FENCE_*`
//! limits (a ceiling above home, a radius around it), checked against the GPS position on
//! every head frame.
//!
//! The gateway cannot fly the aircraft back; what it can do is hand it to the safety pilot.
//! With `FENCE_ENABLE` = 1 and `FENCE_ACTION` = 1 (the defaults) a breach, or a fence that
//! cannot be checked for want of a position, closes the selector's
//! [`crate::selector::Gate::Fence`]: Auto falls back to Manual and is refused until the
//! aircraft has been back inside for [`CLEAR_US`]. `FENCE_ACTION` = 0 only reports (as
//! ArduPilot's "report only"). Either way every client is told (STATUSTEXT, SYS_STATUS's
//! geofence bits, FENCE_STATUS).
//!
//! The zones follow the MAVLink definitions: a polygon is `param1` consecutive vertices
//! (at least 3) of one command; a circle's radius is `param1`, m; inclusion zones carry an
//! inclusion group in `param2`, and the aircraft must be inside **all** the zones of at least
//! one group, and outside every exclusion zone. Altitudes of the items are not used (there is
//! no floor or ceiling per zone: `FENCE_ALT_MAX` is the ceiling).
//!
//! This module is pure: [`Fence`] is the geometry (built, and checked, when an upload ends or
//! the mission file is read), [`Monitor`] the breach state; the vehicle feeds it each frame.

use mavlink::dialects::development::{
    self as dialect, FenceBreach, FenceMitigate, MavCmd, MavFrame, MavMissionResult, MavSeverity,
};
use nalgebra::Vector3;

use super::mission::MissionItem;
use super::{Dest, Outgoing, params};
use crate::state::{GpsFixType, VehicleState};
use links::frame::SensorBits;

/// The Earth's mean radius, m (the fences are small: a sphere is close enough).
pub const EARTH_RADIUS_M: f64 = 6_371_000.0;
/// A breach clears once the aircraft has been inside this long without a break, µs: GPS noise
/// on the boundary does not make it come and go.
pub const CLEAR_US: u64 = 2_000_000;
/// The fastest GPS velocity the position is carried on by, m/s (a small aircraft flies
/// far slower; more is a receiver's glitch).
pub const MAX_SPEED_M_S: f64 = 100.0;
/// A GPS solution older than this is no position, µs (the receiver sends 1–10 a second;
/// between them the position is carried on by the GPS velocity).
pub const POSITION_TIMEOUT_US: u64 = 2_000_000;

/// A point on the Earth, degrees.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LatLon {
    /// Latitude, degrees.
    pub lat_deg: f64,
    /// Longitude, degrees.
    pub lon_deg: f64,
}

impl LatLon {
    /// `other` in metres east and north of `self` (an equirectangular projection about
    /// `self`, good to well under a metre over a few kilometres).
    pub fn east_north_m(self, other: LatLon) -> (f64, f64) {
        self.east_north_with(self.lat_deg.to_radians().cos(), other)
    }

    /// [`LatLon::east_north_m`] with the cosine of `self`'s latitude given (computed once
    /// for many points).
    fn east_north_with(self, cos_lat: f64, other: LatLon) -> (f64, f64) {
        let mut dlon = other.lon_deg - self.lon_deg;
        if dlon > 180.0 {
            dlon -= 360.0;
        } else if dlon < -180.0 {
            dlon += 360.0;
        }
        let east = dlon.to_radians() * EARTH_RADIUS_M * cos_lat;
        let north = (other.lat_deg - self.lat_deg).to_radians() * EARTH_RADIUS_M;
        (east, north)
    }

    /// The great-circle distance to `other`, m (haversine).
    pub fn distance_m(self, other: LatLon) -> f64 {
        let (p1, p2) = (self.lat_deg.to_radians(), other.lat_deg.to_radians());
        let dp = p2 - p1;
        let dl = (other.lon_deg - self.lon_deg).to_radians();
        let a = (dp / 2.0).sin().powi(2) + p1.cos() * p2.cos() * (dl / 2.0).sin().powi(2);
        2.0 * EARTH_RADIUS_M * a.sqrt().min(1.0).asin()
    }

    /// The point `east_m` east and `north_m` north of `self` (the inverse of
    /// [`LatLon::east_north_m`]).
    pub fn offset_m(self, east_m: f64, north_m: f64) -> LatLon {
        let lat_deg = self.lat_deg + (north_m / EARTH_RADIUS_M).to_degrees();
        let cos = self.lat_deg.to_radians().cos().max(1e-6);
        let mut lon_deg = self.lon_deg + (east_m / (EARTH_RADIUS_M * cos)).to_degrees();
        if lon_deg > 180.0 {
            lon_deg -= 360.0;
        } else if lon_deg < -180.0 {
            lon_deg += 360.0;
        }
        LatLon { lat_deg, lon_deg }
    }
}

#[derive(Debug, Clone, PartialEq)]
enum Shape {
    Polygon(Vec<LatLon>),
    Circle { centre: LatLon, radius_m: f64 },
}

impl Shape {
    fn contains(&self, p: LatLon) -> bool {
        match self {
            Shape::Circle { centre, radius_m } => centre.distance_m(p) <= *radius_m,
            Shape::Polygon(vertices) => {
                // A ray from `p` towards the east crosses the boundary an odd number of times
                // from inside.
                let cos_lat = p.lat_deg.to_radians().cos();
                let mut inside = false;
                let mut prev = p.east_north_with(cos_lat, vertices[vertices.len() - 1]);
                for v in vertices {
                    let cur = p.east_north_with(cos_lat, *v);
                    if (cur.1 > 0.0) != (prev.1 > 0.0) {
                        let east_at_crossing =
                            cur.0 + (prev.0 - cur.0) * (0.0 - cur.1) / (prev.1 - cur.1);
                        if east_at_crossing > 0.0 {
                            inside = !inside;
                        }
                    }
                    prev = cur;
                }
                inside
            }
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
struct Zone {
    shape: Shape,
    inclusion: bool,
    group: i64,
    /// The zone's first item in the fence list.
    seq: usize,
}

/// The zones of the fence list.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Fence {
    /// Inclusion zones first, sorted by group (one pass checks the groups), then the
    /// exclusion zones.
    zones: Vec<Zone>,
}

/// What is wrong with a fence list.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Problem {
    /// A polygon's `param1` is not a whole number of at least 3.
    #[error("bad vertex count {0} (param1)")]
    VertexCount(f32),
    /// A polygon has fewer consecutive vertices than its count says.
    #[error("{found} of {count} vertices")]
    PolygonCut {
        /// The vertex count its first item gives.
        count: usize,
        /// The vertices there are.
        found: usize,
    },
    /// The vertices of one polygon differ in their inclusion group (`param2`).
    #[error("inclusion group changes")]
    GroupChanged,
    /// An inclusion group that is not a whole number from 0.
    #[error("bad inclusion group {0}")]
    Group(f32),
    /// A circle's radius is not a positive number.
    #[error("bad radius {0} (param1)")]
    Radius(f32),
    /// The polygon encloses (almost) nothing: its vertices on a line, or repeated.
    #[error("polygon has no area")]
    NoArea,
    /// Two edges of the polygon cross: inside and outside are not defined.
    #[error("polygon edges {0} and {1} cross")]
    SelfIntersecting(usize, usize),
    /// Not a global frame: the fence is in latitude and longitude.
    #[error("not a global frame ({0:?})")]
    Frame(MavFrame),
    /// Latitude outside ±90°.
    #[error("latitude {0} off the globe")]
    Latitude(f64),
    /// Longitude outside ±180°.
    #[error("longitude {0} off the globe")]
    Longitude(f64),
    /// Not a fence command.
    #[error("not a fence command ({0:?})")]
    Command(MavCmd),
}

impl Problem {
    /// The MISSION_ACK result that refuses an upload with this problem.
    pub fn result(&self) -> MavMissionResult {
        match self {
            Problem::VertexCount(_) | Problem::PolygonCut { .. } | Problem::Radius(_) => {
                MavMissionResult::MAV_MISSION_INVALID_PARAM1
            }
            Problem::GroupChanged | Problem::Group(_) => {
                MavMissionResult::MAV_MISSION_INVALID_PARAM2
            }
            Problem::Frame(_) => MavMissionResult::MAV_MISSION_UNSUPPORTED_FRAME,
            Problem::Latitude(_) => MavMissionResult::MAV_MISSION_INVALID_PARAM5_X,
            Problem::Longitude(_) => MavMissionResult::MAV_MISSION_INVALID_PARAM6_Y,
            Problem::Command(_) => MavMissionResult::MAV_MISSION_UNSUPPORTED,
            Problem::NoArea | Problem::SelfIntersecting(..) => {
                MavMissionResult::MAV_MISSION_INVALID
            }
        }
    }
}

/// A fence list that cannot be checked: which item, and why.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("fence item {seq}: {problem}")]
pub struct FenceError {
    /// The item (its place in the fence list, from 0).
    pub seq: usize,
    /// What is wrong with it.
    pub problem: Problem,
}

#[allow(deprecated)]
fn is_global(frame: MavFrame) -> bool {
    matches!(
        frame,
        MavFrame::MAV_FRAME_GLOBAL
            | MavFrame::MAV_FRAME_GLOBAL_INT
            | MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT
            | MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
            | MavFrame::MAV_FRAME_GLOBAL_TERRAIN_ALT
            | MavFrame::MAV_FRAME_GLOBAL_TERRAIN_ALT_INT
    )
}

fn point_of(seq: usize, item: &MissionItem) -> Result<LatLon, FenceError> {
    let err = |problem| FenceError { seq, problem };
    if !is_global(item.frame) {
        return Err(err(Problem::Frame(item.frame)));
    }
    let lat_deg = f64::from(item.x) * 1e-7;
    let lon_deg = f64::from(item.y) * 1e-7;
    if lat_deg.abs() > 90.0 {
        return Err(err(Problem::Latitude(lat_deg)));
    }
    if lon_deg.abs() > 180.0 {
        return Err(err(Problem::Longitude(lon_deg)));
    }
    Ok(LatLon { lat_deg, lon_deg })
}

/// Whether a polygon (its vertices in order) encloses an area and has no crossing edges
/// (MAVLink's vertices "must not be self-intersecting"); edge k joins vertex k to the next.
fn polygon_shape_problem(vertices: &[LatLon]) -> Option<Problem> {
    let origin = vertices[0];
    let p: Vec<(f64, f64)> = vertices.iter().map(|v| origin.east_north_m(*v)).collect();
    let n = p.len();
    // How far `b` is to the left of the line o→a, m (negative: to the right).
    let side = |o: (f64, f64), a: (f64, f64), b: (f64, f64)| {
        let len = (a.0 - o.0).hypot(a.1 - o.1).max(1e-9);
        ((a.0 - o.0) * (b.1 - o.1) - (a.1 - o.1) * (b.0 - o.0)) / len
    };
    // On opposite sides by more than the 1e-7° rounding of the items (about a centimetre):
    // vertices on a line are not a crossing.
    const TOLERANCE_M: f64 = 0.05;
    let opposite = |x: f64, y: f64| {
        (x > TOLERANCE_M && y < -TOLERANCE_M) || (x < -TOLERANCE_M && y > TOLERANCE_M)
    };
    for j in 0..n {
        for k in j + 1..n {
            // Neighbouring edges share a vertex; they do not cross.
            if k == j + 1 || (j == 0 && k == n - 1) {
                continue;
            }
            let (a, b) = (p[j], p[(j + 1) % n]);
            let (c, d) = (p[k], p[(k + 1) % n]);
            if opposite(side(a, b, c), side(a, b, d)) && opposite(side(c, d, a), side(c, d, b)) {
                return Some(Problem::SelfIntersecting(j, k));
            }
        }
    }
    let twice_area: f64 = (0..n)
        .map(|k| {
            let (a, b) = (p[k], p[(k + 1) % n]);
            a.0 * b.1 - b.0 * a.1
        })
        .sum();
    if twice_area.abs() < 2.0 {
        return Some(Problem::NoArea);
    }
    None
}

fn group_of(seq: usize, item: &MissionItem) -> Result<i64, FenceError> {
    let g = item.params[1];
    if !(g.is_finite() && g >= 0.0 && g.fract() == 0.0 && g < 16_777_216.0) {
        return Err(FenceError {
            seq,
            problem: Problem::Group(g),
        });
    }
    Ok(g as i64)
}

impl Fence {
    /// The zones of a fence list, checked: every polygon whole and of at least 3 vertices,
    /// every circle of a positive radius, every point in a global frame and on the globe.
    /// Return points are accepted and not used.
    ///
    /// # Errors
    /// [`FenceError`] naming the first item that is wrong.
    pub fn from_items(items: &[MissionItem]) -> Result<Fence, FenceError> {
        use MavCmd as C;
        let mut zones = Vec::new();
        let mut i = 0;
        while i < items.len() {
            let item = &items[i];
            let inclusion = matches!(
                item.command,
                C::MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
                    | C::MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION
            );
            let group = if inclusion { group_of(i, item)? } else { 0 };
            match item.command {
                C::MAV_CMD_NAV_FENCE_RETURN_POINT => i += 1,
                C::MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION | C::MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION => {
                    let radius = item.params[0];
                    if !(radius.is_finite() && radius > 0.0) {
                        return Err(FenceError {
                            seq: i,
                            problem: Problem::Radius(radius),
                        });
                    }
                    zones.push(Zone {
                        shape: Shape::Circle {
                            centre: point_of(i, item)?,
                            radius_m: f64::from(radius),
                        },
                        inclusion,
                        group,
                        seq: i,
                    });
                    i += 1;
                }
                C::MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
                | C::MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION => {
                    let count = item.params[0];
                    if !(count.is_finite() && count >= 3.0 && count.fract() == 0.0) {
                        return Err(FenceError {
                            seq: i,
                            problem: Problem::VertexCount(count),
                        });
                    }
                    let n = (count as usize).min(items.len());
                    let mut vertices = Vec::with_capacity(n);
                    for (k, v) in items[i..].iter().enumerate().take(count as usize) {
                        if v.command != item.command || v.params[0] != count {
                            break;
                        }
                        if inclusion && k > 0 && group_of(i + k, v)? != group {
                            return Err(FenceError {
                                seq: i + k,
                                problem: Problem::GroupChanged,
                            });
                        }
                        vertices.push(point_of(i + k, v)?);
                    }
                    if vertices.len() < count as usize {
                        return Err(FenceError {
                            seq: i,
                            problem: Problem::PolygonCut {
                                count: count as usize,
                                found: vertices.len(),
                            },
                        });
                    }
                    if let Some(problem) = polygon_shape_problem(&vertices) {
                        return Err(FenceError { seq: i, problem });
                    }
                    zones.push(Zone {
                        shape: Shape::Polygon(vertices),
                        inclusion,
                        group,
                        seq: i,
                    });
                    i += count as usize;
                }
                other => {
                    return Err(FenceError {
                        seq: i,
                        problem: Problem::Command(other),
                    });
                }
            }
        }
        // Inclusion zones first, by group; the sort is stable, so the list's order stays
        // within a group.
        zones.sort_by_key(|z| (!z.inclusion, z.group));
        Ok(Fence { zones })
    }

    /// No zones.
    pub fn is_empty(&self) -> bool {
        self.zones.is_empty()
    }

    /// The number of inclusion and of exclusion zones.
    pub fn counts(&self) -> (usize, usize) {
        let inclusion = self.zones.iter().filter(|z| z.inclusion).count();
        (inclusion, self.zones.len() - inclusion)
    }

    /// Whether `p` is inside the fence's zones: inside every zone of at least one inclusion
    /// group (if there are inclusion zones), and outside every exclusion zone. `Err` gives
    /// the zone that `p` breaks (its first item): an exclusion zone it is in, or else the
    /// first inclusion zone it is outside of.
    pub fn check(&self, p: LatLon) -> Result<(), usize> {
        let mut outside_of = None;
        let mut any_inclusion = false;
        let mut group_ok = false;
        let mut current: Option<(i64, bool)> = None;
        for z in self.zones.iter().filter(|z| z.inclusion) {
            any_inclusion = true;
            let inside = z.shape.contains(p);
            if !inside && outside_of.is_none() {
                outside_of = Some(z.seq);
            }
            current = match current {
                Some((g, all)) if g == z.group => Some((g, all && inside)),
                Some((_, all)) => {
                    group_ok |= all;
                    Some((z.group, inside))
                }
                None => Some((z.group, inside)),
            };
        }
        if let Some((_, all)) = current {
            group_ok |= all;
        }
        if let Some(z) = self
            .zones
            .iter()
            .filter(|z| !z.inclusion)
            .find(|z| z.shape.contains(p))
        {
            return Err(z.seq);
        }
        if any_inclusion && !group_ok {
            return Err(outside_of.unwrap_or(0));
        }
        Ok(())
    }
}

/// The `FENCE_*` parameters.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Limits {
    /// `FENCE_ENABLE` = 1: the fence is checked.
    pub enabled: bool,
    /// `FENCE_ACTION` = 0: a breach is reported, Auto goes on.
    pub report_only: bool,
    /// `FENCE_ALT_MAX`: the ceiling above home, m (0 = none).
    pub alt_max_m: f64,
    /// `FENCE_RADIUS`: the largest distance from home, m (0 = none).
    pub radius_m: f64,
}

impl Limits {
    /// The limits the parameters set.
    pub fn from_params(p: &params::Params) -> Self {
        let v = |name| f64::from(p.value(name).unwrap_or(0.0));
        Limits {
            enabled: v(params::FENCE_ENABLE).round() == 1.0,
            report_only: v(params::FENCE_ACTION).round() == 0.0,
            alt_max_m: v(params::FENCE_ALT_MAX).max(0.0),
            radius_m: v(params::FENCE_RADIUS).max(0.0),
        }
    }

    pub(super) fn needs_home(&self) -> bool {
        self.alt_max_m > 0.0 || self.radius_m > 0.0
    }

    /// There is something to check: zones, a ceiling or a radius.
    pub fn defined(&self, fence: &Fence) -> bool {
        !fence.is_empty() || self.needs_home()
    }
}

/// Which limit a breach broke.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Breach {
    /// Above `FENCE_ALT_MAX`: the altitude above home, m.
    MaxAltitude(f64),
    /// Beyond `FENCE_RADIUS`: the distance from home, m.
    Radius(f64),
    /// Outside the zones (in an exclusion zone, or outside the inclusion ones): the zone's
    /// first item.
    Zone(usize),
}

impl Breach {
    /// FENCE_STATUS's breach type.
    pub fn mav(self) -> FenceBreach {
        match self {
            Breach::MaxAltitude(_) => FenceBreach::FENCE_BREACH_MAXALT,
            Breach::Radius(_) | Breach::Zone(_) => FenceBreach::FENCE_BREACH_BOUNDARY,
        }
    }

    /// The warning that tells it (at most 50 characters).
    pub fn text(self, limits: &Limits) -> String {
        match self {
            Breach::MaxAltitude(alt) => format!(
                "Geofence breach: altitude {alt:.0} m > {:.0} m",
                limits.alt_max_m
            ),
            Breach::Radius(d) => format!(
                "Geofence breach: {d:.0} m from home > {:.0} m",
                limits.radius_m
            ),
            Breach::Zone(seq) => format!("Geofence breach: fence zone at item {seq}"),
        }
    }
}

/// The fence's state.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum Status {
    /// Not enabled, or nothing to check.
    #[default]
    Off,
    /// Inside.
    Inside,
    /// Outside, or back inside for less than [`CLEAR_US`].
    Breached(Breach),
    /// Enabled, with something to check, and no position to check it with.
    NoPosition,
}

/// A change worth telling every client.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Event {
    /// A breach began.
    Breached(Breach),
    /// Inside again for [`CLEAR_US`].
    Cleared,
    /// The fence cannot be checked: no position (no 3-D fix, GPS unhealthy or silent, or no
    /// home for a ceiling or radius).
    NoPosition,
    /// It can be checked again, and the aircraft is inside.
    PositionBack,
}

/// The aircraft's position, m above mean sea level.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Position {
    /// Where.
    pub at: LatLon,
    /// Altitude above mean sea level, m.
    pub alt_msl_m: f64,
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Fix {
    position: Position,
    vel_ned_m_s: Vector3<f64>,
    at_us: u64,
}

/// The breach state and the last GPS fix.
#[derive(Debug, Clone, Default)]
pub struct Monitor {
    fix: Option<Fix>,
    status: Status,
    breaches: u16,
    /// When the last breach began, ms on the vehicle's clock.
    breach_time_ms: u32,
    last_breach: Option<Breach>,
    inside_since_us: Option<u64>,
}

impl Monitor {
    /// A GPS solution at `now_us`: `None` without a usable 3-D fix; `new` when it is a new
    /// solution. Only a new one is taken (an old one, repeated in every head frame until the
    /// next, keeps the time it came: one repeated after the fix came and went is not new).
    pub fn on_gps(&mut self, fix: Option<(Position, Vector3<f64>)>, new: bool, now_us: u64) {
        match fix {
            None => self.fix = None,
            Some((position, vel_ned_m_s)) => {
                if new {
                    self.fix = Some(Fix {
                        position,
                        vel_ned_m_s,
                        at_us: now_us,
                    });
                }
            }
        }
    }

    /// The position at `now_us`: the last fix carried on by its velocity, `None` without a
    /// fix younger than [`POSITION_TIMEOUT_US`].
    pub fn position(&self, now_us: u64) -> Option<Position> {
        let fix = self.fix?;
        let age_us = now_us.saturating_sub(fix.at_us);
        if age_us > POSITION_TIMEOUT_US {
            return None;
        }
        let dt_s = age_us as f64 * 1e-6;
        let v = fix.vel_ned_m_s;
        Some(Position {
            at: fix.position.at.offset_m(v.y * dt_s, v.x * dt_s),
            alt_msl_m: fix.position.alt_msl_m - v.z * dt_s,
        })
    }

    /// Checks the fence at `now_us` (`home`: latitude, longitude and altitude above mean
    /// sea level, for the ceiling and the radius).
    pub fn update(
        &mut self,
        fence: &Fence,
        limits: &Limits,
        home: Option<Position>,
        now_us: u64,
    ) -> Option<Event> {
        if !limits.enabled || !limits.defined(fence) {
            self.status = Status::Off;
            self.inside_since_us = None;
            return None;
        }
        let check = match (self.position(now_us), home) {
            (None, _) => None,
            (Some(_), None) if limits.needs_home() => None,
            (Some(p), home) => Some(breach_of(fence, limits, p, home)),
        };
        match (self.status, check) {
            (Status::Breached(_), Some(Some(b))) => {
                self.status = Status::Breached(b);
                self.last_breach = Some(b);
                self.inside_since_us = None;
                None
            }
            (_, Some(Some(b))) => {
                self.status = Status::Breached(b);
                self.breaches = self.breaches.saturating_add(1);
                self.breach_time_ms = (now_us / 1000) as u32;
                self.last_breach = Some(b);
                self.inside_since_us = None;
                Some(Event::Breached(b))
            }
            (Status::Breached(_), Some(None)) => {
                let since = *self.inside_since_us.get_or_insert(now_us);
                if now_us.saturating_sub(since) >= CLEAR_US {
                    self.status = Status::Inside;
                    self.inside_since_us = None;
                    Some(Event::Cleared)
                } else {
                    None
                }
            }
            (Status::NoPosition, Some(None)) => {
                self.status = Status::Inside;
                Some(Event::PositionBack)
            }
            (_, Some(None)) => {
                self.status = Status::Inside;
                None
            }
            // Outside, and no position to say it came back: still a breach.
            (Status::Breached(_), None) => {
                self.inside_since_us = None;
                None
            }
            (Status::NoPosition, None) => None,
            (_, None) => {
                self.status = Status::NoPosition;
                Some(Event::NoPosition)
            }
        }
    }

    /// The state as of the last [`Monitor::update`].
    pub fn status(&self) -> Status {
        self.status
    }

    /// Whether the fence lets Auto go on (the selector's gate): off, inside, or only
    /// reporting.
    pub fn allows_auto(&self, limits: &Limits) -> bool {
        limits.report_only || matches!(self.status, Status::Off | Status::Inside)
    }

    /// FENCE_STATUS as of now.
    pub fn fence_status(&self, limits: &Limits) -> dialect::FENCE_STATUS_DATA {
        dialect::FENCE_STATUS_DATA {
            breach_time: self.breach_time_ms,
            breach_count: self.breaches,
            breach_status: u8::from(matches!(self.status, Status::Breached(_))),
            breach_type: self
                .last_breach
                .map_or(FenceBreach::FENCE_BREACH_NONE, Breach::mav),
            // Handing the aircraft to the pilot is none of MAVLink's mitigations.
            breach_mitigation: if limits.report_only {
                FenceMitigate::FENCE_MITIGATE_NONE
            } else {
                FenceMitigate::FENCE_MITIGATE_UNKNOWN
            },
        }
    }
}

/// The first limit `p` breaks: the ceiling, the radius, then the zones.
fn breach_of(
    fence: &Fence,
    limits: &Limits,
    p: Position,
    home: Option<Position>,
) -> Option<Breach> {
    // (Written so that a NaN is a breach, not a pass.)
    if let Some(home) = home {
        let above_home_m = p.alt_msl_m - home.alt_msl_m;
        if limits.alt_max_m > 0.0 && (above_home_m > limits.alt_max_m || above_home_m.is_nan()) {
            return Some(Breach::MaxAltitude(above_home_m));
        }
        let from_home_m = home.at.distance_m(p.at);
        if limits.radius_m > 0.0 && (from_home_m > limits.radius_m || from_home_m.is_nan()) {
            return Some(Breach::Radius(from_home_m));
        }
    }
    fence.check(p.at).err().map(Breach::Zone)
}

/// What `gateway check` says of the fence: its zones and limits, and what a breach does.
pub fn describe(fence: &Fence, limits: &Limits) -> String {
    if !limits.defined(fence) {
        return "none".to_owned();
    }
    let mut parts = Vec::new();
    let (inclusion, exclusion) = fence.counts();
    if inclusion + exclusion > 0 {
        parts.push(format!(
            "{inclusion} inclusion and {exclusion} exclusion zones"
        ));
    }
    if limits.alt_max_m > 0.0 {
        parts.push(format!("ceiling {} m above home", limits.alt_max_m));
    }
    if limits.radius_m > 0.0 {
        parts.push(format!("radius {} m from home", limits.radius_m));
    }
    let what = if !limits.enabled {
        "disabled (FENCE_ENABLE = 0)"
    } else if limits.report_only {
        "enabled, breaches only reported (FENCE_ACTION = 0)"
    } else {
        "enabled, a breach hands Auto to the pilot"
    };
    format!("{}; {what}", parts.join(", "))
}

/// The warning when the fence cannot be checked.
pub const NO_POSITION_TEXT: &str = "Geofence: no GPS position, AUTO not allowed";
/// The same when the fence only reports.
pub const NO_POSITION_REPORT_TEXT: &str = "Geofence: no GPS position";
/// The notice when the fence can be checked again (and the aircraft is inside).
pub const POSITION_BACK_TEXT: &str = "Geofence: GPS position back";
/// The notice when a breach clears.
pub const CLEARED_TEXT: &str = "Geofence breach cleared";

impl super::Vehicle {
    /// Checks the fence against the head's GPS (once per head frame, before the selector
    /// sees the frame) and sets the selector's fence gate.
    pub(super) fn fence_on_state(&mut self, state: &VehicleState, now_us: u64) {
        if !state.link.connected {
            // The link task saying the link is lost: no new position (it runs out).
            return;
        }
        let gps = &state.gps;
        let usable = matches!(gps.fix, GpsFixType::Fix3d | GpsFixType::Dgps)
            && state.sensors_ok.has(SensorBits::GPS)
            && super::telemetry::on_globe(gps.lat_deg, gps.lon_deg, gps.alt_msl_m);
        // A velocity no small aircraft flies at carries nothing on (the position is the
        // solution's, as it came).
        let velocity = if gps.vel_ned_m_s.norm() <= MAX_SPEED_M_S {
            gps.vel_ned_m_s
        } else {
            Vector3::zeros()
        };
        let fix = usable.then_some((
            Position {
                at: LatLon {
                    lat_deg: gps.lat_deg,
                    lon_deg: gps.lon_deg,
                },
                alt_msl_m: gps.alt_msl_m,
            },
            velocity,
        ));
        // The GPS reads stale between its solutions (a few a second): a solution's age is
        // what counts, and the monitor keeps it.
        self.fence.on_gps(fix, gps.new_this_frame, now_us);
        self.fence_check(now_us);
    }

    /// Checks the fence at `now_us` and tells what changed.
    pub(super) fn fence_check(&mut self, now_us: u64) {
        let limits = self.derived.fence;
        // A home that is not a place is no home (the ceiling and radius cannot be checked).
        let home = self
            .home
            .as_ref()
            .filter(|h| super::telemetry::on_globe(h.lat_deg, h.lon_deg, h.alt_msl_m))
            .map(|h| Position {
                at: LatLon {
                    lat_deg: h.lat_deg,
                    lon_deg: h.lon_deg,
                },
                alt_msl_m: h.alt_msl_m,
            });
        let event = self
            .fence
            .update(self.missions.fence(), &limits, home, now_us);
        if let Some(event) = event {
            let (severity, text) = match event {
                Event::Breached(b) => (MavSeverity::MAV_SEVERITY_CRITICAL, b.text(&limits)),
                Event::Cleared => (MavSeverity::MAV_SEVERITY_INFO, CLEARED_TEXT.to_owned()),
                Event::NoPosition => (
                    MavSeverity::MAV_SEVERITY_WARNING,
                    if limits.report_only {
                        NO_POSITION_REPORT_TEXT
                    } else {
                        NO_POSITION_TEXT
                    }
                    .to_owned(),
                ),
                Event::PositionBack => (
                    MavSeverity::MAV_SEVERITY_INFO,
                    POSITION_BACK_TEXT.to_owned(),
                ),
            };
            tracing::warn!(?event, "{text}");
            self.pending_text.push((severity, text));
            self.control.status_now = true;
        }
        let allows = self.fence.allows_auto(&limits);
        if allows != self.control.selector.fence_allows() {
            self.control.selector.set_fence(allows);
            // Evaluated at once (not at the next frame: this may be a command's doing).
            self.next_poll_us = 0;
        }
    }

    /// The fence and its limits, in words ([`describe`]).
    pub fn fence_description(&self) -> String {
        describe(self.missions.fence(), &self.derived.fence)
    }

    /// Home may not move: in Auto, with the fence enabled, set to act, and a ceiling or
    /// radius (from home) in force.
    pub(super) fn home_locked(&self) -> bool {
        let limits = &self.derived.fence;
        self.control.selector.request().is_auto()
            && limits.enabled
            && !limits.report_only
            && limits.needs_home()
    }

    /// SYS_STATUS's geofence bits.
    pub(super) fn fence_bits(&self) -> super::telemetry::FenceBits {
        let limits = &self.derived.fence;
        let present = limits.defined(self.missions.fence());
        super::telemetry::FenceBits {
            present,
            enabled: present && limits.enabled,
            healthy: !matches!(self.fence.status(), Status::Breached(_)),
        }
    }

    /// FENCE_STATUS, while the fence is enabled and has something to check (as ArduPilot
    /// sends it beside SYS_STATUS).
    pub(super) fn fence_status(&self) -> Option<dialect::MavMessage> {
        let limits = &self.derived.fence;
        (limits.enabled && limits.defined(self.missions.fence()))
            .then(|| dialect::MavMessage::FENCE_STATUS(self.fence.fence_status(limits)))
    }

    /// MAV_CMD_DO_FENCE_ENABLE: param1 0 disables the fence, 1 enables it: `FENCE_ENABLE`
    /// set as a PARAM_SET sets it (stored, told to every client in `later`, after the ACK);
    /// in Auto DENIED, as the parameter is; 2 (disable the floor only) is unsupported, as
    /// there is no floor. Gives the result and the text to tell.
    pub(super) fn fence_enable_command(
        &mut self,
        param1: f32,
        reply: Dest,
        now_us: u64,
        later: &mut Vec<Outgoing>,
    ) -> (dialect::MavResult, (MavSeverity, String, Dest)) {
        let warn = |result, why: &str| {
            (
                result,
                (MavSeverity::MAV_SEVERITY_WARNING, why.to_owned(), reply),
            )
        };
        let value = match param1 {
            0.0 => 0.0,
            1.0 => 1.0,
            2.0 => {
                return warn(
                    dialect::MavResult::MAV_RESULT_UNSUPPORTED,
                    "Geofence: there is no floor to disable",
                );
            }
            _ => {
                return warn(
                    dialect::MavResult::MAV_RESULT_DENIED,
                    "Geofence: param1 0 disables, 1 enables",
                );
            }
        };
        let said = if value == 1.0 {
            "Geofence enabled"
        } else {
            "Geofence disabled"
        };
        // (As the vehicle reads the parameter: rounded.)
        if self.derived.fence.enabled == (value == 1.0) {
            // Nothing changes: the asker hears how it stands.
            return (
                dialect::MavResult::MAV_RESULT_ACCEPTED,
                (MavSeverity::MAV_SEVERITY_INFO, said.to_owned(), reply),
            );
        }
        if self.control.selector.request().is_auto() {
            return warn(
                dialect::MavResult::MAV_RESULT_DENIED,
                &super::not_changed_in_auto(params::FENCE_ENABLE),
            );
        }
        let set = dialect::PARAM_SET_DATA {
            param_value: value,
            target_system: 0,
            target_component: 0,
            param_id: params::FENCE_ENABLE.into(),
            param_type: dialect::MavParamType::MAV_PARAM_TYPE_REAL32,
        };
        self.handle_param_set(&set, reply, None, now_us, later);
        (
            dialect::MavResult::MAV_RESULT_ACCEPTED,
            (MavSeverity::MAV_SEVERITY_INFO, said.to_owned(), Dest::All),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const ORIGIN: LatLon = LatLon {
        lat_deg: -19.87,
        lon_deg: -43.96,
    };

    fn vertex(command: MavCmd, count: f32, group: f32, p: LatLon) -> MissionItem {
        MissionItem {
            frame: MavFrame::MAV_FRAME_GLOBAL,
            command,
            current: 0,
            autocontinue: 1,
            params: [count, group, 0.0, 0.0],
            x: (p.lat_deg * 1e7).round() as i32,
            y: (p.lon_deg * 1e7).round() as i32,
            z: 0.0,
        }
    }

    /// A square of side 2·`half_m` about `centre`.
    fn square(command: MavCmd, centre: LatLon, half_m: f64, group: f32) -> Vec<MissionItem> {
        [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)]
            .iter()
            .map(|(e, n)| vertex(command, 4.0, group, centre.offset_m(e * half_m, n * half_m)))
            .collect()
    }

    fn at(east_m: f64, north_m: f64) -> LatLon {
        ORIGIN.offset_m(east_m, north_m)
    }

    #[test]
    fn geometry_round_trips_and_measures() {
        let p = at(300.0, -400.0);
        let (e, n) = ORIGIN.east_north_m(p);
        assert!(
            (e - 300.0).abs() < 0.01 && (n + 400.0).abs() < 0.01,
            "{e} {n}"
        );
        assert!((ORIGIN.distance_m(p) - 500.0).abs() < 0.5);
        // Across the antimeridian.
        let west = LatLon {
            lat_deg: 0.0,
            lon_deg: 179.9999,
        };
        let east = west.offset_m(50.0, 0.0);
        assert!(east.lon_deg < -179.0, "{east:?}");
        assert!((west.east_north_m(east).0 - 50.0).abs() < 0.01);
    }

    #[test]
    fn inclusion_polygon_and_exclusion_circle() {
        use MavCmd as C;
        let mut items = square(
            C::MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
            ORIGIN,
            500.0,
            0.0,
        );
        let mut hole = vertex(
            C::MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION,
            50.0,
            0.0,
            at(200.0, 0.0),
        );
        hole.frame = MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT;
        items.push(hole);
        items.push(vertex(C::MAV_CMD_NAV_FENCE_RETURN_POINT, 0.0, 0.0, ORIGIN));
        let f = Fence::from_items(&items).unwrap();
        assert_eq!(f.counts(), (1, 1));
        assert_eq!(f.check(ORIGIN), Ok(()));
        assert_eq!(f.check(at(499.0, -499.0)), Ok(()));
        assert_eq!(f.check(at(501.0, 0.0)), Err(0));
        assert_eq!(f.check(at(0.0, -501.0)), Err(0));
        assert_eq!(f.check(at(200.0, 49.0)), Err(4));
        assert_eq!(f.check(at(200.0, 51.0)), Ok(()));
    }

    #[test]
    fn groups_are_intersections_and_a_union_of_groups() {
        use MavCmd as C;
        let incl = C::MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION;
        // Group 0: two overlapping squares (inside both = their intersection); group 1: a
        // circle far east.
        let mut items = square(incl, at(-100.0, 0.0), 200.0, 0.0);
        items.extend(square(incl, at(100.0, 0.0), 200.0, 0.0));
        items.push(vertex(
            C::MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION,
            100.0,
            1.0,
            at(2000.0, 0.0),
        ));
        let f = Fence::from_items(&items).unwrap();
        assert_eq!(f.counts(), (3, 0));
        assert_eq!(f.check(ORIGIN), Ok(()));
        // In only one square of group 0: outside the group, and outside group 1.
        assert_eq!(f.check(at(-250.0, 0.0)), Err(4));
        assert_eq!(f.check(at(250.0, 0.0)), Err(0));
        assert_eq!(f.check(at(2050.0, 0.0)), Ok(()));
        assert_eq!(f.check(at(1000.0, 0.0)), Err(0));
    }

    #[test]
    fn bad_lists_name_the_item_and_the_result() {
        use MavCmd as C;
        let incl = C::MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION;
        let good = square(incl, ORIGIN, 100.0, 0.0);
        let with = |f: &dyn Fn(&mut Vec<MissionItem>)| {
            let mut items = good.clone();
            f(&mut items);
            Fence::from_items(&items).unwrap_err()
        };
        let e = with(&|v| v.truncate(3));
        assert_eq!(e.seq, 0);
        assert_eq!(e.problem, Problem::PolygonCut { count: 4, found: 3 });
        assert_eq!(
            e.problem.result(),
            MavMissionResult::MAV_MISSION_INVALID_PARAM1
        );
        let e = with(&|v| v[2].params[0] = 3.0);
        assert_eq!(e.problem, Problem::PolygonCut { count: 4, found: 2 });
        let e = with(&|v| v.iter_mut().for_each(|i| i.params[0] = 2.0));
        assert_eq!(e.problem, Problem::VertexCount(2.0));
        let e = with(&|v| v[3].params[1] = 1.0);
        assert_eq!((e.seq, e.problem.clone()), (3, Problem::GroupChanged));
        assert_eq!(
            e.problem.result(),
            MavMissionResult::MAV_MISSION_INVALID_PARAM2
        );
        let e = with(&|v| v[1].frame = MavFrame::MAV_FRAME_LOCAL_NED);
        assert_eq!(e.seq, 1);
        assert_eq!(
            e.problem.result(),
            MavMissionResult::MAV_MISSION_UNSUPPORTED_FRAME
        );
        let e = with(&|v| v[2].x = 910_000_000);
        assert_eq!(
            e.problem.result(),
            MavMissionResult::MAV_MISSION_INVALID_PARAM5_X
        );
        let e = with(&|v| v[2].y = 1_810_000_000);
        assert_eq!(
            e.problem.result(),
            MavMissionResult::MAV_MISSION_INVALID_PARAM6_Y
        );
        let e = with(&|v| {
            v.push(vertex(
                C::MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION,
                f32::NAN,
                0.0,
                ORIGIN,
            ))
        });
        assert_eq!(e.seq, 4);
        assert!(matches!(e.problem, Problem::Radius(r) if r.is_nan()));
        // Vertices on a line; a bow tie (the square with two corners swapped).
        let e = with(&|v| {
            for (k, i) in v.iter_mut().enumerate() {
                let p = at(100.0 * k as f64, 50.0 * k as f64);
                (i.x, i.y) = (
                    (p.lat_deg * 1e7).round() as i32,
                    (p.lon_deg * 1e7).round() as i32,
                );
            }
        });
        assert_eq!(e.problem, Problem::NoArea);
        assert_eq!(e.problem.result(), MavMissionResult::MAV_MISSION_INVALID);
        let e = with(&|v| v.swap(1, 2));
        assert_eq!(
            (e.seq, e.problem.clone()),
            (0, Problem::SelfIntersecting(0, 2))
        );
        let e = with(&|v| v.push(vertex(C::MAV_CMD_NAV_WAYPOINT, 1.0, 0.0, ORIGIN)));
        assert_eq!(
            e.problem.result(),
            MavMissionResult::MAV_MISSION_UNSUPPORTED
        );
        assert!(Fence::from_items(&[]).unwrap().is_empty());
    }

    fn limits() -> Limits {
        Limits {
            enabled: true,
            report_only: false,
            alt_max_m: 120.0,
            radius_m: 0.0,
        }
    }

    fn pos(p: LatLon, alt_msl_m: f64) -> Position {
        Position { at: p, alt_msl_m }
    }

    const HOME_ALT_M: f64 = 800.0;

    fn home() -> Option<Position> {
        Some(pos(ORIGIN, HOME_ALT_M))
    }

    #[test]
    fn a_breach_is_told_once_and_clears_after_two_seconds_inside() {
        let fence = Fence::default();
        let l = limits();
        let mut m = Monitor::default();
        let mut t = 0;
        let step = |m: &mut Monitor, alt: f64, t: &mut u64| {
            *t += 20_000;
            m.on_gps(
                Some((pos(ORIGIN, HOME_ALT_M + alt), Vector3::zeros())),
                true,
                *t,
            );
            m.update(&fence, &l, home(), *t)
        };
        assert_eq!(step(&mut m, 100.0, &mut t), None);
        assert_eq!(m.status(), Status::Inside);
        assert!(m.allows_auto(&l));
        let e = step(&mut m, 125.0, &mut t);
        assert!(
            matches!(e, Some(Event::Breached(Breach::MaxAltitude(a))) if (a - 125.0).abs() < 1e-9)
        );
        assert!(!m.allows_auto(&l));
        assert_eq!(step(&mut m, 130.0, &mut t), None, "told once");
        // Back inside: still a breach for 2 s, and a dip out again restarts the wait.
        for _ in 0..50 {
            assert_eq!(step(&mut m, 110.0, &mut t), None);
        }
        assert!(matches!(m.status(), Status::Breached(_)));
        assert_eq!(step(&mut m, 121.0, &mut t), None);
        let mut cleared_after = None;
        for i in 1..=200 {
            if step(&mut m, 110.0, &mut t) == Some(Event::Cleared) {
                cleared_after = Some(i);
                break;
            }
        }
        assert_eq!(
            cleared_after,
            Some(101),
            "2 s of 20 ms frames after the first inside"
        );
        assert!(m.allows_auto(&l));
        let s = m.fence_status(&l);
        assert_eq!((s.breach_status, s.breach_count), (0, 1));
        assert_eq!(s.breach_type, FenceBreach::FENCE_BREACH_MAXALT);
        // A new breach counts.
        assert!(matches!(
            step(&mut m, 200.0, &mut t),
            Some(Event::Breached(_))
        ));
        let s = m.fence_status(&l);
        assert_eq!((s.breach_status, s.breach_count), (1, 2));
        assert_eq!(s.breach_time, (t / 1000) as u32);
    }

    #[test]
    fn no_position_closes_the_gate_and_a_stale_fix_runs_out() {
        let fence = Fence::default();
        let mut l = limits();
        let mut m = Monitor::default();
        // Disabled, or nothing to check: off, whatever the position.
        l.enabled = false;
        assert_eq!(m.update(&fence, &l, home(), 0), None);
        assert_eq!(m.status(), Status::Off);
        l.enabled = true;
        l.alt_max_m = 0.0;
        assert_eq!(m.update(&fence, &l, home(), 0), None);
        assert!(m.allows_auto(&l));
        l.alt_max_m = 120.0;
        assert_eq!(m.update(&fence, &l, home(), 0), Some(Event::NoPosition));
        assert!(!m.allows_auto(&l));
        assert_eq!(m.update(&fence, &l, home(), 20_000), None, "told once");
        // A fix: inside. Repeated (not new) it keeps its time and runs out after 2 s.
        let fix = Some((pos(ORIGIN, HOME_ALT_M), Vector3::zeros()));
        // (Not a new solution: nothing to take, still no position.)
        m.on_gps(fix, false, 50_000);
        assert_eq!(m.update(&fence, &l, home(), 50_000), None);
        assert_eq!(m.status(), Status::NoPosition);
        m.on_gps(fix, true, 100_000);
        assert_eq!(
            m.update(&fence, &l, home(), 100_000),
            Some(Event::PositionBack)
        );
        assert_eq!(m.status(), Status::Inside);
        m.on_gps(fix, false, 2_100_000);
        assert_eq!(m.update(&fence, &l, home(), 2_100_000), None);
        m.on_gps(fix, false, 2_100_001);
        assert_eq!(
            m.update(&fence, &l, home(), 2_100_001),
            Some(Event::NoPosition)
        );
        // The fix lost and back with the old solution repeated: still no position (its age
        // is not restarted).
        m.on_gps(None, false, 2_120_000);
        m.on_gps(fix, false, 2_140_000);
        assert_eq!(m.update(&fence, &l, home(), 2_140_000), None);
        assert_eq!(m.status(), Status::NoPosition);
        // A ceiling needs home.
        m.on_gps(fix, true, 3_000_000);
        assert_eq!(m.update(&fence, &l, None, 3_000_000), None);
        assert_eq!(m.status(), Status::NoPosition);
        // Reporting only, the gate stays open.
        l.report_only = true;
        assert!(m.allows_auto(&l));
        assert_eq!(
            m.fence_status(&l).breach_mitigation,
            FenceMitigate::FENCE_MITIGATE_NONE
        );
        // A breach with the position lost stays a breach.
        l.report_only = false;
        m.on_gps(
            Some((pos(ORIGIN, HOME_ALT_M + 500.0), Vector3::zeros())),
            true,
            4_000_000,
        );
        assert!(matches!(
            m.update(&fence, &l, home(), 4_000_000),
            Some(Event::Breached(_))
        ));
        m.on_gps(None, false, 4_020_000);
        assert_eq!(m.update(&fence, &l, home(), 4_020_000), None);
        assert!(matches!(m.status(), Status::Breached(_)));
    }

    #[test]
    fn between_fixes_the_position_follows_the_velocity() {
        use MavCmd as C;
        let fence = Fence::from_items(&square(
            C::MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
            ORIGIN,
            100.0,
            0.0,
        ))
        .unwrap();
        let l = Limits {
            alt_max_m: 0.0,
            ..limits()
        };
        let mut m = Monitor::default();
        // 90 m east, flying east at 25 m/s and climbing at 2 m/s; the next fix is late.
        let v = Vector3::new(0.0, 25.0, -2.0);
        m.on_gps(Some((pos(at(90.0, 0.0), 900.0), v)), true, 0);
        assert_eq!(m.update(&fence, &l, home(), 0), None);
        let p = m.position(200_000).unwrap();
        assert!((ORIGIN.east_north_m(p.at).0 - 95.0).abs() < 0.01);
        assert!((p.alt_msl_m - 900.4).abs() < 1e-9);
        m.on_gps(Some((pos(at(90.0, 0.0), 900.0), v)), false, 500_000);
        assert!(matches!(
            m.update(&fence, &l, home(), 500_000),
            Some(Event::Breached(Breach::Zone(0)))
        ));
        // Radius from home.
        let l = Limits {
            radius_m: 50.0,
            ..l
        };
        let mut m = Monitor::default();
        m.on_gps(Some((pos(at(60.0, 0.0), 900.0), Vector3::zeros())), true, 0);
        let e = m.update(&Fence::default(), &l, home(), 0);
        assert!(matches!(e, Some(Event::Breached(Breach::Radius(d))) if (d - 60.0).abs() < 0.1));
        assert_eq!(
            Breach::Radius(60.0).text(&l),
            "Geofence breach: 60 m from home > 50 m"
        );
    }
}
