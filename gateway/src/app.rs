//! The running gateway: head, vehicle and router wired together.
//!
//! [`run`] takes the configuration, the endpoints already bound by the caller (so tests
//! bind port 0 and read the addresses back) and a shutdown token. It opens the head
//! ([`crate::head::open`]: its transport, or the embedded simulated head) and spawns one task
//! per MAVLink endpoint, then runs one loop that owns the head link's logic
//! ([`crate::head::link::HeadLink`]), the [`Vehicle`] and the [`Router`]:
//!
//! - each event of the head's transport is handled in the loop: a frame is decoded and
//!   filtered, answered at once with a downlink carrying the vehicle's latest request, and its
//!   [`crate::state::VehicleState`] handed to the vehicle, which is polled at once, so
//!   ATTITUDE leaves right after each frame, without a task hop;
//! - the vehicle is also polled at its own deadline ([`Vehicle::next_poll_us`]) for
//!   heartbeats and the slower streams, and the head link at its keep-alive deadline while the
//!   head is quiet (one timer for both, which does not fire between frames while they arrive);
//! - each frame from a client is routed ([`Router::route`]) and, when it is for the vehicle,
//!   handled by it; whatever the vehicle sends goes out through the router as MAVLink 2 (UDP
//!   datagrams straight from the router's batch, [`links::transport::LinkSender`]);
//! - head events become STATUSTEXT (through the vehicle).
//!
//! Every packet the router handles is also recorded in the tlog ([`crate::tlog`]) when
//! `[tlog] enabled`.
//!
//! The loop ends when the shutdown token is cancelled; every task stops on the same token.

use std::time::{Duration, Instant};

use links::transport::CancellationToken;
use tokio::sync::mpsc;

use crate::config::Config;
use crate::head::{self, HeadError};
use crate::router::endpoints::{self, BoundEndpoint, EndpointOptions};
use crate::router::{Router, RouterEvent, Signer};
use crate::state::GpsFixType;
use crate::tlog;
use crate::vehicle::{Origin, Outgoing, Vehicle, VehicleError, VehicleEvent};

/// Why the gateway could not start.
#[derive(Debug, thiserror::Error)]
pub enum AppError {
    /// The vehicle could not be created (e.g. a corrupt parameter file).
    #[error("vehicle: {0}")]
    Vehicle(#[from] VehicleError),
    /// The head could not be started.
    #[error("head: {0}")]
    Head(#[from] HeadError),
    /// The signing key or timestamp file could not be read.
    #[error("signing: {0}")]
    Signing(#[from] crate::router::signing::SigningError),
}

/// What the main loop did, returned by [`run`] when it ends (and logged at shutdown).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LoopStats {
    /// Head frames handed to the vehicle.
    pub head_states: u64,
    /// Times the loop's own timer woke it (vehicle deadlines, housekeeping, the head's
    /// keep-alive). While the head's frames arrive almost everything rides on them, so this
    /// stays a small fraction of `head_states`.
    pub timer_wakes: u64,
    /// Turns of the loop, for any reason.
    pub turns: u64,
}

/// Capacity of the channel from the endpoint tasks to the router loop, events.
const ROUTER_EVENTS: usize = 1024;
/// How often the main loop forgets stale routes and logs statistics, µs.
const HOUSEKEEPING_US: u64 = 1_000_000;

/// Runs the gateway until `shutdown` is cancelled; returns what the main loop did.
///
/// # Errors
/// [`AppError`] if the vehicle or the head cannot be started; once running, nothing ends
/// the gateway but `shutdown` (lost links are reopened by their supervisors).
pub async fn run(
    config: Config,
    endpoints: Vec<BoundEndpoint>,
    shutdown: CancellationToken,
) -> Result<LoopStats, AppError> {
    let clock = Instant::now();
    let now_us = move || clock.elapsed().as_micros() as u64;

    let mut vehicle = Vehicle::with_selector(config.vehicle.clone(), config.selector.clone())?;
    // Log download serves the tlogs this gateway writes (and earlier sessions wrote).
    vehicle.set_log_directory(config.tlog.enabled.then(|| config.tlog.directory.clone()));
    // Read before anything starts, so a bad key file stops start-up cleanly.
    let signer = match config.mavlink.signing.files() {
        Some(files) => {
            let signer = Signer::load(files.clone())?;
            tracing::info!(
                key_file = %files.key.as_deref().unwrap_or(std::path::Path::new("?")).display(),
                key_present = signer.has_key(),
                "MAVLink signing"
            );
            Some(signer)
        }
        None => None,
    };
    for w in config
        .mavlink
        .signing_warnings(signer.as_ref().is_some_and(Signer::has_key))
    {
        tracing::warn!("{w}");
    }
    let head::HeadSide {
        link: mut head_link,
        mut head,
        sim_truth,
        mut sim_events,
    } = head::open(&config.head, &config.attitude, shutdown.clone())?;

    let (event_tx, mut router_events) = mpsc::channel(ROUTER_EVENTS);
    let mut router = Router::new(
        config.vehicle.system_id,
        config.vehicle.component_id,
        config.mavlink.route_timeout().as_micros() as u64,
        config.mavlink.heartbeat_timeout().as_micros() as u64,
    );
    router.set_max_batch(config.mavlink.batch_bytes);
    if let Some(signer) = signer {
        router.set_signer(signer);
    }
    let options = EndpointOptions {
        queue_len: config.mavlink.queue_len,
        peer_timeout: config.mavlink.peer_timeout(),
        own_ids: (config.vehicle.system_id, config.vehicle.component_id),
        signer: router.shared_signer(),
    };
    let tasks = endpoints::spawn_all(endpoints, &options, event_tx, &shutdown);
    let tlog = start_tlog(&config.tlog, &mut router);
    tracing::info!(
        endpoints = tasks.len(),
        system_id = config.vehicle.system_id,
        component_id = config.vehicle.component_id,
        "gateway running"
    );

    let mut out: Vec<Outgoing> = Vec::new();
    let mut request = head_request(&vehicle);
    // The stored calibration, before the first frame.
    if let Some(update) = vehicle.take_sensor_update() {
        head.apply_sensor_update(update);
    }
    // Once a second: forget stale routes, log statistics. Checked on every turn of the loop
    // (head frames come 50 times a second), so it needs no timer of its own while they do;
    // its deadline below is only the fallback without frames.
    let mut next_housekeeping_us = now_us() + HOUSEKEEPING_US;
    let stats_every = config.logging.stats_interval_s;
    let mut stats_at = stats_every;
    let mut head_alive = true;
    let mut stats = LoopStats::default();
    // One shutdown watch for the whole loop, not one registered and dropped per frame; one
    // timer, re-armed only when its deadline moves.
    let cancelled = shutdown.clone().cancelled_owned();
    tokio::pin!(cancelled);
    let mut armed = tokio::time::Instant::from_std(clock);
    let timer = tokio::time::sleep_until(armed);
    tokio::pin!(timer);
    loop {
        let wake_us = vehicle
            .next_poll_us()
            .min(next_housekeeping_us + crate::vehicle::CLOCK_SLACK_US)
            .max(now_us());
        let mut deadline = tokio::time::Instant::from_std(clock + Duration::from_micros(wake_us));
        if head_alive {
            deadline = deadline.min(head.next_housekeeping());
        }
        if deadline < armed {
            timer.as_mut().reset(deadline);
        } else if deadline > armed {
            // A new timer, not `reset`: tokio extends a timer lazily, leaving it in its wheel
            // at the old deadline, which would wake the loop between frames for nothing
            // (the head's housekeeping deadline moves with every frame).
            timer.set(tokio::time::sleep_until(deadline));
        }
        armed = deadline;
        tokio::select! {
            biased;
            () = &mut cancelled => break,
            // The head link runs here, in this loop: a frame is decoded, filtered, answered
            // with its downlink and handed to the vehicle without a task hop.
            event = head_link.rx.recv(), if head_alive => match event {
                Some(event) => head.on_event(event, &request),
                None => {
                    tracing::warn!("head link transport ended");
                    head_alive = false;
                }
            },
            event = router_events.recv() => {
                let Some(event) = event else { break };
                match event {
                    RouterEvent::Added { id, name, tx, stats, policy } => {
                        tracing::debug!(client = %name, ?id, "client added");
                        router.add_with(id, name, tx, stats, policy);
                        vehicle.endpoint_added(id, now_us());
                        if let Some(bytes_s) = policy.link_bytes_s {
                            vehicle.set_endpoint_link_rate(id, bytes_s);
                        }
                        if policy.mavlink1 {
                            vehicle.set_endpoint_mavlink1(id, now_us());
                        }
                    }
                    RouterEvent::Removed { id } => {
                        vehicle.endpoint_removed(id);
                        if let Some((name, stats)) = router.remove(id) {
                            tracing::info!(client = %name, "client gone: {stats}");
                        }
                    }
                    RouterEvent::Undecoded { id, frame } => {
                        let t = now_us();
                        if router.route_undecoded(id, &frame, t).to_vehicle {
                            vehicle.handle_undecoded(id, &frame.header, frame.msg_id, &mut out);
                        }
                    }
                    RouterEvent::Frame { id, frame } => {
                        let t = now_us();
                        let routed = router.route(id, &frame, t);
                        if routed.to_vehicle {
                            vehicle.handle_message(
                                Origin { endpoint: id, signed: routed.signed },
                                &frame.header,
                                &frame.msg,
                                t,
                                &mut out,
                            );
                        }
                    }
                }
            }
            event = endpoints::recv_some(&mut sim_events) => match event {
                Some(event) => {
                    tracing::info!(?event, "head event");
                    vehicle.on_head_event(&vehicle_event(&event), &mut out);
                }
                None => sim_events = None,
            },
            () = &mut timer => {
                stats.timer_wakes += 1;
                if head_alive && tokio::time::Instant::now() >= head.next_housekeeping() {
                    head.housekeeping(&request);
                }
                let t = now_us();
                if t >= vehicle.next_poll_us() {
                    vehicle.poll(t, &mut out);
                }
            }
        }
        stats.turns += 1;
        for event in head.take_events() {
            tracing::info!(?event, "head event");
            vehicle.on_head_event(&vehicle_event(&event), &mut out);
        }
        if let Some(mut state) = head.take_state() {
            if let Some(truth) = &sim_truth {
                let truth = *truth.borrow();
                // Only this frame's own truth: never pair an estimate with another cycle.
                state.sim_truth = (truth.cycle == state.cycle).then_some(truth);
            }
            if let (true, GpsFixType::Fix3d | GpsFixType::Dgps, Some(unix_us)) = (
                state.gps.new_this_frame,
                state.gps.fix,
                state.gps.unix_time_us,
            ) {
                router.observe_gps_time(unix_us);
            }
            let t = now_us();
            vehicle.update_state_at(&state, t);
            vehicle.poll(t, &mut out);
            stats.head_states += 1;
        }
        let t = now_us();
        if t >= next_housekeeping_us {
            next_housekeeping_us = t + HOUSEKEEPING_US;
            router.expire(t);
            if stats_every > 0 {
                stats_at = stats_at.saturating_sub(1);
                if stats_at == 0 {
                    stats_at = stats_every;
                    log_stats(&router);
                }
            }
        }
        if let Some(update) = vehicle.take_sensor_update() {
            head.apply_sensor_update(update);
        }
        for o in out.drain(..) {
            router.send(o.dest, &o.msg);
        }
        // What this iteration produced leaves now, one datagram/write per client.
        router.flush();
        // The next downlink carries what the vehicle asks for now.
        request = head_request(&vehicle);
    }
    tracing::info!(
        head_states = stats.head_states,
        timer_wakes = stats.timer_wakes,
        turns = stats.turns,
        "shutting down"
    );
    let c = vehicle.cycle_stats();
    tracing::info!(
        periods = c.count(),
        mean_us = c.mean_us(),
        std_us = c.std_us(),
        max_jitter_us = c.max_jitter_us(),
        missed_cycles = c.missed_cycles(),
        switches = c.switches(),
        "head cycle period as received"
    );
    log_stats(&router);
    router.persist_signing();
    // Endpoint tasks blocked on a full event channel see it closed and end.
    drop(router_events);
    let _ = tokio::time::timeout(Duration::from_secs(2), futures::future::join_all(tasks)).await;
    // The router holds the tlog tap: dropping it lets the writer flush and end.
    drop(router);
    if let Some(handle) = tlog {
        finish_tlog(handle).await;
    }
    Ok(stats)
}

/// What the vehicle asks of the head now, for the next downlink.
fn head_request(vehicle: &Vehicle) -> head::HeadRequest {
    let r = vehicle.head_request();
    head::HeadRequest {
        mode: r.mode,
        actuator_us: r.actuator_us,
        command: r.command,
    }
}

/// Starts the tlog writer and gives its tap to the router (if `[tlog] enabled`). A writer
/// that cannot start is logged; the gateway runs on without a tlog.
fn start_tlog(config: &tlog::TlogConfig, router: &mut Router) -> Option<tlog::TlogHandle> {
    if !config.enabled {
        return None;
    }
    match tlog::start(config) {
        Ok((tap, handle)) => {
            router.set_tlog(tap);
            Some(handle)
        }
        Err(e) => {
            tracing::error!("tlog: cannot start the writer thread: {e}; no telemetry log");
            None
        }
    }
}

/// Waits (at most 2 s) for the tlog writer to flush, and logs what it wrote.
async fn finish_tlog(handle: tlog::TlogHandle) {
    let join = tokio::task::spawn_blocking(move || handle.finish());
    match tokio::time::timeout(Duration::from_secs(2), join).await {
        Ok(Ok(summary)) => tracing::info!(
            packets = summary.packets,
            bytes = summary.bytes,
            files = summary.files.len(),
            dropped = summary.dropped,
            stopped_by_error = summary.error.is_some(),
            "tlog closed"
        ),
        _ => tracing::warn!("tlog: the writer did not finish within 2 s"),
    }
}

/// The vehicle's view of a head event (STATUSTEXT material).
fn vehicle_event(event: &head::HeadEvent) -> VehicleEvent {
    use head::HeadEvent as H;
    use mavlink::dialects::development::MavSeverity;
    let notice = |severity, text: String| VehicleEvent::Notice { severity, text };
    match event {
        H::LinkUp { describe } => VehicleEvent::HeadLinkUp {
            describe: describe.clone(),
        },
        H::LinkLost { reason } => VehicleEvent::HeadLinkLost {
            reason: reason.clone(),
        },
        H::VersionMismatch {
            head_version,
            gateway_version,
        } => notice(
            MavSeverity::MAV_SEVERITY_CRITICAL,
            format!("head protocol v{head_version}, gateway v{gateway_version}"),
        ),
        H::FrameErrors {
            new_errors,
            total_errors,
            ..
        } => notice(
            MavSeverity::MAV_SEVERITY_WARNING,
            format!("head: {new_errors} bad frames ({total_errors} total)"),
        ),
        H::TimeSourceChanged { source } => notice(
            MavSeverity::MAV_SEVERITY_NOTICE,
            format!("head timing: {source:?}"),
        ),
        H::CommandAck { command, result } => notice(
            MavSeverity::MAV_SEVERITY_INFO,
            format!("head: {command:?} {result:?}"),
        ),
        H::SelectorChanged { auto_active } => notice(
            MavSeverity::MAV_SEVERITY_NOTICE,
            format!("selector: {}", if *auto_active { "AUTO" } else { "MANUAL" }),
        ),
        H::Sim { message } => notice(MavSeverity::MAV_SEVERITY_INFO, message.clone()),
    }
}

fn log_stats(router: &Router) {
    for (_, name, stats) in router.clients() {
        tracing::info!(client = %name, "{stats}");
    }
    let c = router.counters();
    tracing::info!(
        unroutable = c.unroutable,
        routes_expired = c.routes_expired,
        "router"
    );
}
