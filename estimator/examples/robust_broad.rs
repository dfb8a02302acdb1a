//! Runs the robust filter over every BROAD trial and writes `<trial>.quat.csv` (body → NED,
//! one row per IMU sample) for `broad_eval.py` to score.
//!
//! ```text
//! cargo run -p estimator --release --example robust_broad -- DATA_DIR OUT_DIR [field=value ...]
//! python3 ../shared/tools/broad_eval.py DATA_DIR OUT_DIR
//! ```
//! `field=value` overrides one [`RobustConfig`] setting (same names as the struct), for
//! sensitivity checks (the switch `mid_interval_pairing` takes 0 or 1); the defaults are what
//! ROBUST.md reports. Flags: `6d` drops the
//! magnetometer; `debug` also writes `<trial>.debug.csv` (bias, velocity, rest, mag use,
//! attitude σ `sx,sy,sz`, gyro scale errors `kx,ky,kz`); `timing` writes nothing and prints the CPU time per step instead.

use estimator::filter::{AttitudeFilter, ImuSample};
use estimator::robust::{RobustConfig, RobustFilter};
use flate2::read::GzDecoder;
use nalgebra::Vector3;
use std::fs::File;
use std::io::{BufRead, BufReader, BufWriter, Write};
use std::path::Path;
use std::process::ExitCode;

fn set_field(c: &mut RobustConfig, key: &str, value: f64) -> Result<(), String> {
    if key == "mid_interval_pairing" {
        c.mid_interval_pairing = value != 0.0;
        return Ok(());
    }
    let slot = match key {
        "gyro_noise_rad_s_rt_hz" => &mut c.gyro_noise_rad_s_rt_hz,
        "gyro_scale_uncertainty" => &mut c.gyro_scale_uncertainty,
        "gyro_scale_initial" => &mut c.gyro_scale_initial,
        "gyro_scale_walk_rt_s" => &mut c.gyro_scale_walk_rt_s,
        "gyro_cross_axis" => &mut c.gyro_cross_axis,
        "mag_dip_sigma_rad" => &mut c.mag_dip_sigma_rad,
        "mag_dip_rad" => &mut c.mag_dip_rad,
        "gyro_bias_walk_rad_s_rt_s" => &mut c.gyro_bias_walk_rad_s_rt_s,
        "gyro_bias_initial_rad_s" => &mut c.gyro_bias_initial_rad_s,
        "accel_noise_m_s2_rt_hz" => &mut c.accel_noise_m_s2_rt_hz,
        "accel_bias_initial_m_s2" => &mut c.accel_bias_initial_m_s2,
        "accel_bias_walk_m_s2_rt_s" => &mut c.accel_bias_walk_m_s2_rt_s,
        "vibration_filter_s" => &mut c.vibration_filter_s,
        "accel_range_m_s2" => &mut c.accel_range_m_s2,
        "motion_speed_m_s" => &mut c.motion_speed_m_s,
        "motion_speed_corr_s" => &mut c.motion_speed_corr_s,
        "rest_speed_m_s" => &mut c.rest_speed_m_s,
        "rest_gyro_rad_s" => &mut c.rest_gyro_rad_s,
        "rest_accel_m_s2" => &mut c.rest_accel_m_s2,
        "rest_min_s" => &mut c.rest_min_s,
        "rest_filter_s" => &mut c.rest_filter_s,
        "mag_heading_sigma_rad" => &mut c.mag_heading_sigma_rad,
        "mag_heading_corr_s" => &mut c.mag_heading_corr_s,
        "mag_gate_sigmas" => &mut c.mag_gate_sigmas,
        "mag_norm_tolerance" => &mut c.mag_norm_tolerance,
        "mag_dip_tolerance_rad" => &mut c.mag_dip_tolerance_rad,
        "mag_min_undisturbed_s" => &mut c.mag_min_undisturbed_s,
        "mag_new_reference_s" => &mut c.mag_new_reference_s,
        "mag_reference_filter_s" => &mut c.mag_reference_filter_s,
        "initial_tilt_rad" => &mut c.initial_tilt_rad,
        "initial_heading_rad" => &mut c.initial_heading_rad,
        "align_s" => &mut c.align_s,
        "max_gap_s" => &mut c.max_gap_s,
        "output_lead_s" => &mut c.output_lead_s,
        _ => {
            // Any other field (booleans as 0/1), through the serde form of the settings.
            let mut table = toml::Value::try_from(*c).map_err(|e| e.to_string())?;
            let t = table.as_table_mut().ok_or("settings are not a table")?;
            let v = match t.get(key) {
                Some(toml::Value::Boolean(_)) => toml::Value::Boolean(value != 0.0),
                Some(_) => toml::Value::Float(value),
                None => return Err(format!("unknown setting `{key}`")),
            };
            t.insert(key.to_string(), v);
            *c = table.try_into().map_err(|e| format!("{key}: {e}"))?;
            return Ok(());
        }
    };
    *slot = value;
    Ok(())
}

fn read_imu(path: &Path) -> Result<Vec<(f64, ImuSample)>, String> {
    let file = File::open(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let reader = BufReader::new(GzDecoder::new(file));
    let mut out = Vec::new();
    for (n, line) in reader.lines().enumerate() {
        let line = line.map_err(|e| format!("{}: {e}", path.display()))?;
        if n == 0 {
            continue;
        }
        let v: Vec<f64> = line
            .split(',')
            .map(|s| s.trim().parse::<f64>())
            .collect::<Result<_, _>>()
            .map_err(|e| format!("{} line {}: {e}", path.display(), n + 1))?;
        if v.len() < 10 {
            return Err(format!(
                "{} line {}: {} columns",
                path.display(),
                n + 1,
                v.len()
            ));
        }
        let t_s = v[0];
        out.push((
            t_s,
            ImuSample {
                t_us: (t_s * 1e6).round() as u64,
                gyro_rad_s: Vector3::new(v[1], v[2], v[3]),
                accel_m_s2: Vector3::new(v[4], v[5], v[6]),
                mag_ut: Some(Vector3::new(v[7], v[8], v[9])),
            },
        ));
    }
    Ok(out)
}

/// CPU time this thread has run, ns (Linux `schedstat`; not affected by other processes
/// sharing the cores, unlike wall time), or `None` elsewhere.
fn thread_cpu_ns() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    s.split_whitespace().next()?.parse().ok()
}

fn run() -> Result<(), String> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.len() < 2 {
        return Err("usage: robust_broad DATA_DIR OUT_DIR [field=value ...]".into());
    }
    let (data, out) = (Path::new(&args[0]), Path::new(&args[1]));
    let mut config = RobustConfig::default();
    let mut no_mag = false;
    let mut debug = false;
    let mut timing_only = false;
    for kv in &args[2..] {
        if kv == "6d" {
            no_mag = true;
            continue;
        }
        if kv == "debug" {
            debug = true;
            continue;
        }
        if kv == "timing" {
            timing_only = true;
            continue;
        }
        let (k, v) = kv
            .split_once('=')
            .ok_or(format!("expected field=value, got `{kv}`"))?;
        let v: f64 = v.parse().map_err(|e| format!("{kv}: {e}"))?;
        set_field(&mut config, k, v)?;
    }
    std::fs::create_dir_all(out).map_err(|e| format!("{}: {e}", out.display()))?;
    let mut trials: Vec<String> = std::fs::read_dir(data)
        .map_err(|e| format!("{}: {e}", data.display()))?
        .filter_map(|e| e.ok())
        .filter_map(|e| {
            e.file_name()
                .to_str()
                .and_then(|n| n.strip_suffix(".imu.csv.gz"))
                .map(str::to_owned)
        })
        .collect();
    trials.sort();
    if trials.is_empty() {
        return Err(format!("no <trial>.imu.csv.gz in {}", data.display()));
    }
    if timing_only {
        // Step cost on the real data: every trial three times, no output.
        let mut all = Vec::new();
        for trial in &trials {
            all.push(read_imu(&data.join(format!("{trial}.imu.csv.gz")))?);
        }
        let (mut steps, mut cpu_ns) = (0u64, 0u64);
        let mut sink = 0.0;
        for _ in 0..3 {
            for samples in &all {
                let mut filter = RobustFilter::new(config).map_err(|e| e.to_string())?;
                let start = thread_cpu_ns().ok_or("no /proc/thread-self/schedstat")?;
                for (_, s) in samples {
                    filter.update_imu(s);
                    sink += filter.attitude().w;
                }
                cpu_ns += thread_cpu_ns().ok_or("no schedstat")? - start;
                steps += samples.len() as u64;
            }
        }
        println!(
            "{steps} steps, {:.3} µs CPU per step (update_imu + attitude), checksum {sink:.3}",
            cpu_ns as f64 / steps as f64 * 1e-3
        );
        return Ok(());
    }
    for trial in &trials {
        let samples = read_imu(&data.join(format!("{trial}.imu.csv.gz")))?;
        let mut filter = RobustFilter::new(config).map_err(|e| e.to_string())?;
        let path = out.join(format!("{trial}.quat.csv"));
        let file = File::create(&path).map_err(|e| format!("{}: {e}", path.display()))?;
        let mut w = BufWriter::new(file);
        writeln!(w, "t_s,qw,qx,qy,qz").map_err(|e| e.to_string())?;
        let mut dbg = if debug {
            let p = out.join(format!("{trial}.debug.csv"));
            let f = File::create(&p).map_err(|e| format!("{}: {e}", p.display()))?;
            let mut w = BufWriter::new(f);
            writeln!(w, "t_s,bx,by,bz,vn,ve,rest,mag_used,sx,sy,sz,kx,ky,kz")
                .map_err(|e| e.to_string())?;
            Some(w)
        } else {
            None
        };
        let started = std::time::Instant::now();
        for (t_s, s) in &samples {
            let s = if no_mag {
                ImuSample { mag_ut: None, ..*s }
            } else {
                *s
            };
            filter.update_imu(&s);
            let q = filter.attitude();
            writeln!(w, "{t_s},{:.9},{:.9},{:.9},{:.9}", q.w, q.i, q.j, q.k)
                .map_err(|e| e.to_string())?;
            if let Some(d) = dbg.as_mut() {
                let b = filter.gyro_bias_rad_s();
                let v = filter.velocity_ne_m_s();
                let sg = filter.attitude_sigma_rad();
                let k = filter.gyro_scale_error();
                writeln!(
                    d,
                    "{t_s},{},{},{},{},{},{},{},{},{},{},{},{},{}",
                    b.x,
                    b.y,
                    b.z,
                    v.x,
                    v.y,
                    u8::from(filter.at_rest()),
                    u8::from(filter.status().mag_used),
                    sg.x,
                    sg.y,
                    sg.z,
                    k.x,
                    k.y,
                    k.z
                )
                .map_err(|e| e.to_string())?;
            }
        }
        let nis = filter.nis();
        eprintln!(
            "{trial:48} {:6} samples {:6.3} s  NIS heading {:.2} motion-v {:.2} rest-v {:.2} rest-b {:.2}",
            samples.len(),
            started.elapsed().as_secs_f64(),
            nis.heading.mean().unwrap_or(f64::NAN),
            nis.motion_velocity.mean().unwrap_or(f64::NAN),
            nis.rest_velocity.mean().unwrap_or(f64::NAN),
            nis.rest_bias.mean().unwrap_or(f64::NAN),
        );
    }
    Ok(())
}

fn main() -> ExitCode {
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("robust_broad: {e}");
            ExitCode::FAILURE
        }
    }
}
