//! Decoder throughput on one core: frames/s and MB/s for a stream of uplink frames (the
//! gateway's hot path), with a baseline of copying the same bytes through a CRC alone, run in
//! the same process so the ratio is meaningful on a shared machine.

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use links::Decoder;
use links::frame::{CRC_LEN, Frame, MAX_FRAME_LEN, UPLINK_FRAME_LEN, Uplink};
use std::hint::black_box;

const FRAMES: usize = 1000;

fn stream() -> Vec<u8> {
    let mut out = Vec::with_capacity(FRAMES * UPLINK_FRAME_LEN);
    let mut buf = [0u8; MAX_FRAME_LEN];
    for i in 0..FRAMES {
        let mut up = Uplink {
            seq: i as u8,
            ..Uplink::default()
        };
        up.timing.cycle = i as u32;
        up.imu.accel_counts = [i as i16, -(i as i16), 256];
        let n = Frame::Uplink(up).encode(&mut buf).unwrap();
        out.extend_from_slice(&buf[..n]);
    }
    out
}

fn bench(c: &mut Criterion) {
    let bytes = stream();
    let mut group = c.benchmark_group("uplink");
    group.throughput(Throughput::Elements(FRAMES as u64));

    group.bench_function("decode_frames", |b| {
        let mut decoder = Decoder::new();
        b.iter(|| {
            let mut n = 0u32;
            for chunk in bytes.chunks(4096) {
                decoder.decode(black_box(chunk), |r| {
                    if let Ok(Frame::Uplink(u)) = r {
                        n = n.wrapping_add(u.timing.cycle);
                    }
                });
            }
            black_box(n)
        });
    });

    group.bench_function("baseline_crc_only", |b| {
        let crc = crc::Crc::<u16, crc::Table<16>>::new(&crc::CRC_16_IBM_3740);
        b.iter(|| {
            let mut acc = 0u16;
            for frame in bytes.chunks(UPLINK_FRAME_LEN) {
                acc ^= crc.checksum(black_box(&frame[2..frame.len() - CRC_LEN]));
            }
            black_box(acc)
        });
    });

    group.throughput(Throughput::Bytes(bytes.len() as u64));
    group.bench_function("decode_bytes", |b| {
        let mut decoder = Decoder::new();
        b.iter(|| {
            let mut n = 0usize;
            decoder.decode(black_box(&bytes), |r| n += usize::from(r.is_ok()));
            black_box(n)
        });
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
