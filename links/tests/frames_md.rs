//! `links/FRAMES.md` is the specification a DSP programmer works from, so it must say exactly
//! what the codec does. These tests read the document's tables and golden frames and hold the
//! codec to them.

use std::collections::HashMap;

use links::frame::*;

fn doc() -> String {
    std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/FRAMES.md"))
        .expect("FRAMES.md is readable")
}

/// The rows `| offset | type | field | ...` of the table under the given heading.
fn table_rows(doc: &str, heading_prefix: &str) -> Vec<(usize, String, String)> {
    let start = doc
        .find(heading_prefix)
        .unwrap_or_else(|| panic!("FRAMES.md has no heading {heading_prefix:?}"));
    let section = &doc[start..];
    let section = &section[..section[3..].find("\n## ").map_or(section.len(), |i| i + 3)];
    let mut rows = Vec::new();
    for line in section.lines() {
        let cells: Vec<&str> = line.split('|').map(str::trim).collect();
        if cells.len() < 5 {
            continue;
        }
        let Ok(offset) = cells[1].parse::<usize>() else {
            continue;
        };
        rows.push((
            offset,
            cells[2].to_string(),
            cells[3].trim_matches('`').to_string(),
        ));
    }
    rows
}

fn type_size(ty: &str) -> usize {
    match ty {
        "u8" | "i8" => 1,
        "u16" | "i16" => 2,
        "u32" | "i32" => 4,
        other => panic!("FRAMES.md uses an unknown type {other:?}"),
    }
}

fn read_field(bytes: &[u8], offset: usize, ty: &str) -> i64 {
    let b = &bytes[offset..offset + type_size(ty)];
    match ty {
        "u8" => i64::from(b[0]),
        "i8" => i64::from(b[0] as i8),
        "u16" => i64::from(u16::from_le_bytes([b[0], b[1]])),
        "i16" => i64::from(i16::from_le_bytes([b[0], b[1]])),
        "u32" => i64::from(u32::from_le_bytes([b[0], b[1], b[2], b[3]])),
        "i32" => i64::from(i32::from_le_bytes([b[0], b[1], b[2], b[3]])),
        _ => unreachable!(),
    }
}

/// The golden uplink of FRAMES.md, and what each documented field must read in it.
fn golden_uplink() -> (Uplink, HashMap<&'static str, i64>) {
    let up = Uplink {
        seq: 7,
        timing: Timing {
            cycle: 1000,
            gps_tow_ms: Some(345_600_020),
            gps_week: Some(2345),
            source: TimeSource::TimePulse,
            source_switched: false,
            heartbeat: 232,
        },
        imu: ImuCounts {
            accel_counts: [12, -5, -256],
            gyro_counts: [3, -2, 1],
            mag_counts: [100, -50, 300],
            ranges: Ranges {
                accel_range: 0,
                accel_full_res: true,
                mag_gain: 3,
                gyro_fs_sel: 3,
            },
        },
        air: AirData {
            baro_pressure_pa: 91_234,
            baro_temp_c_x10: 253,
            diff_pressure_counts: 8200,
        },
        adc: AdcCounts {
            ir_horizon_counts: [1000, 1100],
            proc_battery_counts: [3000, 200],
            act_battery_counts: [3100, 900],
        },
        gps: GpsSolution {
            utc_ms: Some(43_200_000),
            lat_e7: -198_695_400,
            lon_e7: -439_706_200,
            alt_msl_mm: 858_000,
            fix_quality: 1,
            new_this_cycle: true,
            gga_valid: true,
            vtg_valid: true,
            satellites: 9,
            hdop_x100: Some(110),
            sog_cm_s: 2300,
            course_cdeg: 9000,
        },
        attitude: HeadAttitude {
            q_x32767: [32767, 0, 0, 0],
            gyro_bias_e4_rad_s: [10, -20, 5],
            status: HeadFilterStatus {
                initialised: true,
                healthy: true,
                accel_used: true,
                mag_used: false,
                gps_compensation: false,
                filter_id: 4,
            },
        },
        rc_in_us: [1500, 1500, 1100, 1900],
        servo_out_us: [1500, 1520, 1100, 1500, 1000, 1000, 1500, 1500],
        selector: SelectorState {
            heartbeat_ok: true,
            rc_switch_manual: false,
            auto_active: true,
            auto_requested: false,
            rc_present: true,
            downlink_fresh: true,
            downlink_version_mismatch: false,
        },
        health: Health {
            sensor_ok: SensorBits(0xFF),
            sensor_stale: SensorBits(0),
            i2c_errors: [0, 1, 0, 2, 0],
        },
        ack: CommandAck {
            seq: 3,
            cmd_id: 1,
            result: AckResult::Done,
        },
        last_downlink_seq: 6,
        downlink_errors: 0,
    };
    let fields = HashMap::from([
        ("cycle", 1000),
        ("gps_tow_ms", 345_600_020),
        ("gps_week", 2345),
        ("timing_flags", 0b010),
        ("heartbeat", 232),
        ("accel_x_counts", 12),
        ("accel_y_counts", -5),
        ("accel_z_counts", -256),
        ("gyro_x_counts", 3),
        ("gyro_y_counts", -2),
        ("gyro_z_counts", 1),
        ("mag_x_counts", 100),
        ("mag_y_counts", -50),
        ("mag_z_counts", 300),
        ("ranges", 0b1101_1100),
        ("baro_pressure_pa", 91_234),
        ("baro_temp_c_x10", 253),
        ("diff_pressure_counts", 8200),
        ("adc_ir_horizon_1_counts", 1000),
        ("adc_ir_horizon_2_counts", 1100),
        ("adc_proc_voltage_counts", 3000),
        ("adc_proc_current_counts", 200),
        ("adc_act_voltage_counts", 3100),
        ("adc_act_current_counts", 900),
        ("gps_utc_ms", 43_200_000),
        ("gps_lat_e7", -198_695_400),
        ("gps_lon_e7", -439_706_200),
        ("gps_alt_msl_mm", 858_000),
        ("gps_flags", 0b0111_0001),
        ("gps_satellites", 9),
        ("gps_hdop_x100", 110),
        ("gps_sog_cm_s", 2300),
        ("gps_course_cdeg", 9000),
        ("att_qw", 32767),
        ("att_qx", 0),
        ("att_qy", 0),
        ("att_qz", 0),
        ("att_gyro_bias_x", 10),
        ("att_gyro_bias_y", -20),
        ("att_gyro_bias_z", 5),
        ("filter_status", 0b1000_0111),
        ("rc_in_1_us", 1500),
        ("rc_in_2_us", 1500),
        ("rc_in_3_us", 1100),
        ("rc_in_4_us", 1900),
        ("servo_out_1_us", 1500),
        ("servo_out_2_us", 1520),
        ("servo_out_3_us", 1100),
        ("servo_out_4_us", 1500),
        ("servo_out_5_us", 1000),
        ("servo_out_6_us", 1000),
        ("servo_out_7_us", 1500),
        ("servo_out_8_us", 1500),
        ("selector", 0b0011_0101),
        ("sensor_ok", 0xFF),
        ("sensor_stale", 0),
        ("i2c_errors_accel", 0),
        ("i2c_errors_gyro", 1),
        ("i2c_errors_mag", 0),
        ("i2c_errors_baro", 2),
        ("i2c_errors_diff_pressure", 0),
        ("ack_seq", 3),
        ("ack_cmd", 1),
        ("ack_result", 0),
        ("last_downlink_seq", 6),
        ("downlink_errors", 0),
    ]);
    (up, fields)
}

fn golden_downlink() -> (Downlink, HashMap<&'static str, i64>) {
    let down = Downlink {
        seq: 42,
        gateway_heartbeat: 17,
        requested_mode: RequestedMode::Auto,
        actuator_us: [
            Some(1600),
            None,
            None,
            None,
            Some(1200),
            Some(1500),
            Some(1500),
            Some(1500),
        ],
        cmd_seq: 4,
        command: HeadCommand::GyroCalibrate { cycles: 250 },
    };
    let fields = HashMap::from([
        ("gateway_heartbeat", 17),
        ("requested_mode", 1),
        ("actuator_valid", 0b1111_0001),
        ("actuator_1_us", 1600),
        ("actuator_2_us", 0),
        ("actuator_3_us", 0),
        ("actuator_4_us", 0),
        ("actuator_5_us", 1200),
        ("actuator_6_us", 1500),
        ("actuator_7_us", 1500),
        ("actuator_8_us", 1500),
        ("cmd_seq", 4),
        ("cmd_id", 1),
        ("cmd_arg0", 250),
        ("cmd_arg1", 0),
    ]);
    (down, fields)
}

fn encode(frame: Frame) -> Vec<u8> {
    let mut buf = [0u8; MAX_FRAME_LEN];
    let n = frame.encode(&mut buf).unwrap();
    buf[..n].to_vec()
}

fn hex(bytes: &[u8]) -> String {
    bytes
        .chunks(26)
        .map(|c| {
            c.iter()
                .map(|b| format!("{b:02x}"))
                .collect::<Vec<_>>()
                .join(" ")
        })
        .collect::<Vec<_>>()
        .join("\n")
}

/// The code blocks after "## Golden frames", in order.
fn golden_blocks(doc: &str) -> Vec<Vec<u8>> {
    let section = &doc[doc.find("## Golden frames").expect("golden section")..];
    section
        .split("```")
        .skip(1)
        .step_by(2)
        .map(|block| {
            block
                .split_whitespace()
                .map(|h| u8::from_str_radix(h, 16).unwrap_or_else(|_| panic!("bad hex {h:?}")))
                .collect()
        })
        .collect()
}

fn check_table(heading: &str, frame: &[u8], fields: &HashMap<&'static str, i64>) {
    let rows = table_rows(&doc(), heading);
    assert!(!rows.is_empty(), "no rows under {heading}");
    let mut next = HEADER_LEN;
    let mut seen = 0;
    for (offset, ty, name) in &rows {
        assert_eq!(
            *offset, next,
            "{heading}: {name} should start at byte {next}"
        );
        next = offset + type_size(ty);
        if name == "crc" {
            continue;
        }
        let want = *fields
            .get(name.as_str())
            .unwrap_or_else(|| panic!("{heading}: documented field {name} is not in the test"));
        assert_eq!(
            read_field(frame, *offset, ty),
            want,
            "{heading}: field {name} at byte {offset}"
        );
        seen += 1;
    }
    assert_eq!(
        next,
        frame.len(),
        "{heading}: the table must end with the CRC"
    );
    assert_eq!(seen, fields.len(), "{heading}: every field is documented");
}

#[test]
fn uplink_table_matches_the_codec() {
    let (up, fields) = golden_uplink();
    check_table("## Uplink", &encode(Frame::Uplink(up)), &fields);
}

#[test]
fn downlink_table_matches_the_codec() {
    let (down, fields) = golden_downlink();
    check_table("## Downlink", &encode(Frame::Downlink(down)), &fields);
}

#[test]
fn golden_frames_in_the_document_are_byte_exact() {
    let blocks = golden_blocks(&doc());
    let (up, _) = golden_uplink();
    let (down, _) = golden_downlink();
    for (i, frame) in [Frame::Uplink(up), Frame::Downlink(down)]
        .into_iter()
        .enumerate()
    {
        let bytes = encode(frame);
        assert_eq!(
            blocks.get(i),
            Some(&bytes),
            "FRAMES.md golden frame {i} should read:\n{}",
            hex(&bytes)
        );
        let mut decoder = links::Decoder::new();
        let mut out = Vec::new();
        decoder.decode(&bytes, |r| out.push(r));
        assert_eq!(out, vec![Ok(frame)], "golden frame {i} decodes to itself");
    }
}

#[test]
fn header_table_states_the_constants() {
    let d = doc();
    assert!(d.contains(&format!(
        "`len` = {UPLINK_PAYLOAD_LEN}, frame = {UPLINK_FRAME_LEN} bytes"
    )));
    assert!(d.contains(&format!(
        "`len` = {DOWNLINK_PAYLOAD_LEN}, frame = {DOWNLINK_FRAME_LEN} bytes"
    )));
    assert!(d.contains(&format!("at most {MAX_PAYLOAD_LEN} in every version")));
    assert!(d.contains("`0xA5`") && d.contains("`0x5A`"));
}
