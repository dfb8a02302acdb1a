//! `gateway check`: the configuration read as start-up reads it, nothing opened.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn temp_dir(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("gateway-check-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn check(config: Option<&Path>) -> Output {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_gateway"));
    if let Some(path) = config {
        cmd.arg("--config").arg(path);
    }
    cmd.arg("check").env("RUST_LOG", "warn").output().unwrap()
}

fn text(out: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    )
}

#[test]
fn the_shipped_configurations_check_and_nothing_is_opened() {
    let out = check(None);
    assert!(out.status.success(), "{}", text(&out));
    let stdout = String::from_utf8_lossy(&out.stdout);
    for line in [
        "head: the embedded simulated head",
        "endpoint: udp-client 127.0.0.1:14550",
        "endpoint: tcp-server 127.0.0.1:5760",
        "signing: no key: nothing is signed or checked",
        "configuration OK",
    ] {
        assert!(stdout.contains(line), "{line}: {stdout}");
    }
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    for name in ["sim.toml", "serial-head.toml", "spi-head.toml"] {
        let out = check(Some(&root.join("configs").join(name)));
        assert!(out.status.success(), "{name}: {}", text(&out));
    }
    // A TCP port already taken: start-up would fail to bind it, the check does not bind.
    let dir = temp_dir("taken");
    let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let config = dir.join("g.toml");
    std::fs::write(
        &config,
        format!(
            "[[mavlink.endpoints]]\nkind = \"tcp-server\"\nbind = \"{}\"\n",
            taken.local_addr().unwrap()
        ),
    )
    .unwrap();
    assert!(check(Some(&config)).status.success());
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn what_would_stop_start_up_stops_the_check_naming_it() {
    let dir = temp_dir("bad");
    let config = dir.join("g.toml");
    let write = |text: &str| std::fs::write(&config, text).unwrap();
    let fails_with = |what: &str| {
        let out = check(Some(&config));
        assert!(!out.status.success(), "{what}: {}", text(&out));
        let all = text(&out);
        assert!(all.contains(what), "{what}: {all}");
        assert!(!all.contains("configuration OK"), "{all}");
    };
    write("[vehicle]\nsystem_idd = 3\n");
    fails_with("system_idd");
    // The parameter and mission files start-up reads.
    let params = dir.join("params.txt");
    std::fs::write(&params, "ACT1_MIN 1100\nACT2_MIN 99999\n").unwrap();
    write(&format!(
        "[vehicle]\nparams_path = \"{}\"\n",
        params.display()
    ));
    fails_with("params.txt");
    let missions = dir.join("missions.txt");
    std::fs::write(&missions, "fence 3 16 0 1 0 0 0 0 1 2 3\n").unwrap();
    write(&format!(
        "[vehicle]\nmissions_path = \"{}\"\n",
        missions.display()
    ));
    fails_with("a fence command");
    // A signing key file that holds no key.
    let key = dir.join("signing.key");
    std::fs::write(&key, "not a key\n").unwrap();
    write(&format!(
        "[mavlink.signing]\nkey_file = \"{}\"\n",
        key.display()
    ));
    fails_with("signing.key");
    // A scenario file with a bad value.
    let scenario = dir.join("scenario.toml");
    std::fs::write(&scenario, "flight = \"bogus\"\n").unwrap();
    write(&format!(
        "[head.sim]\nscenario_file = \"{}\"\n",
        scenario.display()
    ));
    fails_with("bogus");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn devices_not_present_are_noted_and_a_key_is_reported() {
    let dir = temp_dir("devices");
    let config = dir.join("g.toml");
    let key = dir.join("signing.key");
    std::fs::write(&key, "ab".repeat(32)).unwrap();
    std::fs::write(
        &config,
        format!(
            "[head]\nlink = \"serial:/dev/no-such-head:115200\"\n\
             [mavlink.signing]\nkey_file = \"{}\"\n\
             [[mavlink.endpoints]]\nkind = \"serial\"\npath = \"/dev/no-such-radio\"\nbaud = 57600\n\
             [[mavlink.endpoints]]\nkind = \"udp-server\"\nbind = \"127.0.0.1:14600\"\n\
             mavlink_version = 1\n",
            key.display()
        ),
    )
    .unwrap();
    let out = check(Some(&config));
    assert!(out.status.success(), "{}", text(&out));
    let stdout = String::from_utf8_lossy(&out.stdout);
    for line in [
        "calibration: none stored",
        "geofence: none",
        "head: serial:/dev/no-such-head:115200",
        "note: /dev/no-such-head is not present now; the gateway waits for it",
        "note: /dev/no-such-radio is not present now; the gateway waits for it",
        "endpoint: serial /dev/no-such-radio at 57600 baud (signing Require)",
        "endpoint: udp-server 127.0.0.1:14600 (signing Off, MAVLink 1)",
        &format!("signing: key from {}", key.display()),
        "configuration OK",
    ] {
        assert!(stdout.contains(line), "{line}: {stdout}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn the_stored_fence_and_its_limits_are_shown() {
    let dir = temp_dir("fence");
    let params = dir.join("params.txt");
    std::fs::write(&params, "FENCE_ALT_MAX 120\nFENCE_ACTION 0\n").unwrap();
    let missions = dir.join("missions.txt");
    std::fs::write(
        &missions,
        "fence 0 5003 0 1 50 0 0 0 387369000 -91427000 0\n\
         fence 0 5004 0 1 20 0 0 0 387369000 -91427000 0\n",
    )
    .unwrap();
    let config = dir.join("g.toml");
    std::fs::write(
        &config,
        format!(
            "[vehicle]\nparams_path = \"{}\"\nmissions_path = \"{}\"\n",
            params.display(),
            missions.display()
        ),
    )
    .unwrap();
    let out = check(Some(&config));
    assert!(out.status.success(), "{}", text(&out));
    let stdout = String::from_utf8_lossy(&out.stdout);
    let line = "geofence: 1 inclusion and 1 exclusion zones, ceiling 120 m above home; \
                enabled, breaches only reported (FENCE_ACTION = 0)";
    assert!(stdout.contains(line), "{stdout}");
    // A fence that cannot be checked stops the check, naming the line.
    std::fs::write(
        &missions,
        "fence 0 5003 0 1 0 0 0 0 387369000 -91427000 0\n",
    )
    .unwrap();
    let out = check(Some(&config));
    assert!(!out.status.success());
    let err = text(&out);
    assert!(
        err.contains("line 1") && err.contains("fence item 0: bad radius 0 (param1)"),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn the_stored_calibration_is_shown() {
    let dir = temp_dir("calibration");
    let params = dir.join("params.txt");
    std::fs::write(
        &params,
        "INS_GYROFFS_X 0.05\nARSPD_OFFSET 25\nAHRS_TRIM_Y 0.0349\n",
    )
    .unwrap();
    let config = dir.join("g.toml");
    std::fs::write(
        &config,
        format!("[vehicle]\nparams_path = \"{}\"\n", params.display()),
    )
    .unwrap();
    let out = check(Some(&config));
    assert!(out.status.success(), "{}", text(&out));
    let stdout = String::from_utf8_lossy(&out.stdout);
    let line = "calibration: gyro offsets 2.86 0.00 0.00 deg/s, airspeed offset 25.0 Pa, \
                level trim roll 0.00 pitch 2.00 deg";
    assert!(stdout.contains(line), "{stdout}");
    std::fs::remove_dir_all(&dir).unwrap();
}
