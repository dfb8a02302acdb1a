//! The codecs sitting on top of the transports, as the gateway and the simulated head use them:
//! frames over TCP, frames through SPI-sized padded transfers, NMEA over UDP. The transports
//! only move bytes; these tests show that the bytes they move decode unchanged.

use std::time::Duration;

use bytes::Bytes;
use links::frame::{Downlink, Frame, MAX_FRAME_LEN, RequestedMode, Uplink};
use links::nmea::{self, FixQuality, Gga, GpsReader, GpsSolution, Sentence, Talker, UtcTime, Vtg};
use links::transport::{
    self, CancellationToken, EndpointConfig, LinkEvent, LinkOptions, SpiTxQueue,
};
use links::{Decoder, FrameError};
use tokio::time::timeout;

const WAIT: Duration = Duration::from_secs(20);

/// A plausible epoch `i` of a flight heading east at 20 m/s.
fn epoch(i: u32) -> (Gga, Vtg) {
    let t = UtcTime::from_ms_of_day(12 * 3_600_000 + 200 * i).unwrap();
    let gga = Gga {
        talker: Talker::Gps,
        utc_time: Some(t),
        lat_deg: Some(-19.869_5),
        lon_deg: Some(-43.963_2 + f64::from(i) * 3.6e-5),
        fix_quality: FixQuality::Gps,
        satellites: Some(9),
        hdop: Some(0.95),
        alt_msl_m: Some(850.0 + i as f32 * 0.1),
        geoid_separation_m: Some(-6.2),
    };
    let vtg = Vtg {
        talker: Talker::Gps,
        course_true_deg: Some(90.0),
        speed_over_ground_m_s: Some(20.0),
    };
    (gga, vtg)
}

fn uplink(seq: u8, gps: Option<GpsSolution>, new: bool) -> Frame {
    Frame::Uplink(Uplink {
        seq,
        gps: gps.map(|g| g.to_frame(new)).unwrap_or_default(),
        ..Uplink::default()
    })
}

fn encode(frame: &Frame) -> Vec<u8> {
    let mut buf = [0u8; MAX_FRAME_LEN];
    let n = frame.encode(&mut buf).unwrap();
    buf[..n].to_vec()
}

#[tokio::test]
async fn uplink_frames_cross_tcp_in_odd_chunks() {
    let shutdown = CancellationToken::new();
    let opts = LinkOptions::default();
    let mut gateway = transport::spawn(
        "tcp-listen:127.0.0.1:0".parse().unwrap(),
        &opts,
        shutdown.clone(),
    );
    let Some(LinkEvent::Listening { local_addr }) = gateway.rx.recv().await else {
        panic!("no Listening event");
    };
    let head_ep: EndpointConfig = format!("tcp:{local_addr}").parse().unwrap();
    let mut head = transport::spawn(head_ep, &opts, shutdown.clone());
    assert!(matches!(
        head.rx.recv().await,
        Some(LinkEvent::Connected(_))
    ));

    // The simulated head: 10 cycles per GPS epoch at 50 Hz / 5 Hz.
    let mut sent = Vec::new();
    let mut stream = Vec::new();
    let mut reader = GpsReader::new();
    for cycle in 0..200u32 {
        if cycle % 10 == 0 {
            let (gga, vtg) = epoch(cycle / 10);
            for s in [Sentence::Vtg(vtg), Sentence::Gga(gga)] {
                reader.push(nmea::encode(&s).unwrap().as_bytes(), |_| {});
            }
        }
        let sample = reader.aggregator.sample_for_cycle();
        let frame = uplink(
            cycle as u8,
            sample.map(|s| s.0),
            sample.is_some_and(|s| s.1),
        );
        stream.extend(encode(&frame));
        sent.push(frame);
    }
    // Odd chunk sizes so frames straddle writes.
    let mut rest = &stream[..];
    for size in [1usize, 7, 134, 136, 500, 3].iter().cycle() {
        if rest.is_empty() {
            break;
        }
        let n = (*size).min(rest.len());
        head.tx
            .send(Bytes::copy_from_slice(&rest[..n]))
            .await
            .unwrap();
        rest = &rest[n..];
    }

    let mut decoder = Decoder::new();
    let mut got: Vec<Result<Frame, FrameError>> = Vec::new();
    while got.len() < sent.len() {
        let ev = timeout(WAIT, gateway.rx.recv()).await.unwrap().unwrap();
        match ev {
            LinkEvent::Data(bytes) => decoder.decode(&bytes, |r| got.push(r)),
            LinkEvent::Connected(_) => {}
            other => panic!("unexpected {other:?}"),
        }
    }
    let got: Vec<Frame> = got.into_iter().map(|r| r.unwrap()).collect();
    assert_eq!(got, sent);
    // The GPS block says "new" once per epoch.
    let news = got
        .iter()
        .filter(|f| matches!(f, Frame::Uplink(u) if u.gps.new_this_cycle))
        .count();
    assert_eq!(news, 20);
    shutdown.cancel();
}

#[test]
fn downlinks_in_padded_spi_transfers_decode_without_errors() {
    // What the SPI master thread does, minus the ioctl: queue frames, fill fixed-size transfers
    // padded with 0x00, and the other side decodes the concatenated transfers.
    let transfer = links::transport::SpiConfig::DEFAULT_TRANSFER_BYTES;
    let mut queue = SpiTxQueue::new(transfer);
    let mut decoder = Decoder::new();
    let mut decoded = Vec::new();
    let mut sent = Vec::new();
    for cycle in 0..100u8 {
        // Now and then the gateway sends two downlinks in one cycle, or none.
        let count = match cycle % 7 {
            0 => 0,
            3 => 2,
            _ => 1,
        };
        for k in 0..count {
            let frame = Frame::Downlink(Downlink {
                seq: cycle.wrapping_mul(2).wrapping_add(k),
                gateway_heartbeat: cycle,
                requested_mode: RequestedMode::Auto,
                actuator_us: [Some(1500 + u16::from(cycle)); 8],
                ..Downlink::default()
            });
            assert_eq!(queue.push(Bytes::from(encode(&frame))), 0);
            sent.push(frame);
        }
        let mut out = vec![0xEE; transfer];
        queue.fill(&mut out, 0x00);
        decoder.decode(&out, |r| {
            decoded.push(r.expect("padding must not look like an error"))
        });
    }
    assert_eq!(decoded, sent);
    assert!(decoder.stats().bytes_skipped > 0, "the padding was skipped");
}

#[tokio::test]
async fn nmea_over_udp_gives_one_solution_per_epoch() {
    let shutdown = CancellationToken::new();
    let opts = LinkOptions::default();
    let mut gateway = transport::spawn(
        "udp-listen:127.0.0.1:0".parse().unwrap(),
        &opts,
        shutdown.clone(),
    );
    let Some(LinkEvent::Listening { local_addr }) = gateway.rx.recv().await else {
        panic!("no Listening event");
    };
    let gps_ep: EndpointConfig = format!("udp:{local_addr}").parse().unwrap();
    let mut gps = transport::spawn(gps_ep, &opts, shutdown.clone());
    assert!(matches!(gps.rx.recv().await, Some(LinkEvent::Connected(_))));
    for i in 0..25 {
        let (gga, vtg) = epoch(i);
        // One datagram per epoch, with a corrupted GSV in between that must be skipped.
        let mut datagram = Vec::new();
        datagram.extend_from_slice(nmea::encode(&Sentence::Vtg(vtg)).unwrap().as_bytes());
        datagram.extend_from_slice(b"$GPGSV,3,1,10,23,38,230,44*00\r\n");
        datagram.extend_from_slice(nmea::encode(&Sentence::Gga(gga)).unwrap().as_bytes());
        gps.tx.send(Bytes::from(datagram)).await.unwrap();
    }
    let mut reader = GpsReader::new();
    let mut solutions = Vec::new();
    while solutions.len() < 25 {
        match timeout(WAIT, gateway.rx.recv()).await.unwrap().unwrap() {
            LinkEvent::Data(bytes) => reader.push(&bytes, |s| solutions.push(s)),
            LinkEvent::Connected(_) => {}
            other => panic!("unexpected {other:?}"),
        }
    }
    for (i, s) in solutions.iter().enumerate() {
        assert_eq!(s.epoch, i as u32 + 1);
        assert_eq!(
            s.utc_time.unwrap().ms_of_day(),
            12 * 3_600_000 + 200 * i as u32
        );
        assert!((s.speed_over_ground_m_s.unwrap() - 20.0).abs() < 1e-3);
        assert!(s.has_fix());
    }
    let stats = reader.parser.stats();
    assert_eq!((stats.sentences_ok, stats.checksum_mismatch), (50, 25));
    shutdown.cancel();
}
