//! Listing the serial ports present, for a user who does not know which `/dev/tty*` is the head.
//!
//! [`available_ports`] asks `serialport` first. Built without libudev (as this workspace is, so
//! that a fresh machine builds), `serialport` scans `/sys/class/tty` itself and still reports USB
//! vendor / product / serial number. Devices it does not classify (and everything, if `/sys` is
//! not mounted) are found by scanning `/dev` for `ttyUSB*`, `ttyACM*`, `ttyAMA*` and — only when
//! `/sys` gave nothing — `ttyS*`. Stable `/dev/serial/by-id/*` names are attached as aliases.

use std::collections::BTreeMap;
use std::fmt;
use std::path::Path;

/// What kind of port it is.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum PortKind {
    /// A USB serial adapter or USB CDC device.
    Usb {
        /// USB vendor id.
        vid: u16,
        /// USB product id.
        pid: u16,
        /// Manufacturer string, if the device has one.
        manufacturer: Option<String>,
        /// Product string, if the device has one.
        product: Option<String>,
        /// Serial number string, if the device has one.
        serial_number: Option<String>,
    },
    /// A PCI serial card.
    Pci,
    /// A Bluetooth RFCOMM port.
    Bluetooth,
    /// An on-board UART or anything not classified (e.g. found only in `/dev`).
    Unknown,
}

/// One serial port.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PortInfo {
    /// Device path to open, e.g. `/dev/ttyUSB0`.
    pub name: String,
    /// What kind of port it is.
    pub kind: PortKind,
    /// Stable alternative names (`/dev/serial/by-id/...`) that point to the same device.
    pub aliases: Vec<String>,
}

impl fmt::Display for PortInfo {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.name)?;
        match &self.kind {
            PortKind::Usb {
                vid,
                pid,
                manufacturer,
                product,
                serial_number,
            } => {
                write!(f, "  usb {vid:04x}:{pid:04x}")?;
                for s in [manufacturer, product].into_iter().flatten() {
                    write!(f, " {s}")?;
                }
                if let Some(sn) = serial_number {
                    write!(f, " (serial {sn})")?;
                }
            }
            PortKind::Pci => write!(f, "  pci")?,
            PortKind::Bluetooth => write!(f, "  bluetooth")?,
            PortKind::Unknown => write!(f, "  uart/unknown")?,
        }
        for alias in &self.aliases {
            write!(f, "\n    = {alias}")?;
        }
        Ok(())
    }
}

/// The serial ports present, sorted by name. Never fails: sources that cannot be read are
/// skipped (an empty list means none was found).
pub fn available_ports() -> Vec<PortInfo> {
    let from_serialport = if Path::new("/sys/class/tty").is_dir() || !cfg!(target_os = "linux") {
        // (serialport's sysfs scan panics when /sys/class/tty is missing, hence the check.)
        serialport::available_ports().unwrap_or_default()
    } else {
        Vec::new()
    };
    let classified = !from_serialport.is_empty();
    let mut ports: BTreeMap<String, PortInfo> = from_serialport
        .into_iter()
        .map(|p| {
            let kind = match p.port_type {
                serialport::SerialPortType::UsbPort(u) => PortKind::Usb {
                    vid: u.vid,
                    pid: u.pid,
                    manufacturer: u.manufacturer,
                    product: u.product,
                    serial_number: u.serial_number,
                },
                serialport::SerialPortType::PciPort => PortKind::Pci,
                serialport::SerialPortType::BluetoothPort => PortKind::Bluetooth,
                serialport::SerialPortType::Unknown => PortKind::Unknown,
            };
            (
                p.port_name.clone(),
                PortInfo {
                    name: p.port_name,
                    kind,
                    aliases: Vec::new(),
                },
            )
        })
        .collect();
    for name in scan_dev(Path::new("/dev"), !classified) {
        ports.entry(name.clone()).or_insert(PortInfo {
            name,
            kind: PortKind::Unknown,
            aliases: Vec::new(),
        });
    }
    for (alias, target) in scan_aliases(Path::new("/dev/serial/by-id")) {
        if let Some(p) = ports.get_mut(&target) {
            p.aliases.push(alias);
        }
    }
    ports.into_values().collect()
}

/// Device-name prefixes worth listing; `ttyS*` exist on every PC whether wired or not, so
/// they are listed only when nothing better is known.
fn is_candidate(file_name: &str, include_legacy_uarts: bool) -> bool {
    let numbered = |prefix: &str| {
        file_name
            .strip_prefix(prefix)
            .is_some_and(|n| !n.is_empty() && n.bytes().all(|b| b.is_ascii_digit()))
    };
    numbered("ttyUSB")
        || numbered("ttyACM")
        || numbered("ttyAMA")
        || (include_legacy_uarts && numbered("ttyS"))
}

/// Candidate device paths in `dir`, sorted.
fn scan_dev(dir: &Path, include_legacy_uarts: bool) -> Vec<String> {
    let Ok(entries) = dir.read_dir() else {
        return Vec::new();
    };
    let mut names: Vec<String> = entries
        .flatten()
        .filter(|e| is_candidate(&e.file_name().to_string_lossy(), include_legacy_uarts))
        .map(|e| e.path().to_string_lossy().into_owned())
        .collect();
    names.sort();
    names
}

/// `(alias path, canonical device path)` for each symlink in `dir`.
fn scan_aliases(dir: &Path) -> Vec<(String, String)> {
    let Ok(entries) = dir.read_dir() else {
        return Vec::new();
    };
    let mut out: Vec<(String, String)> = entries
        .flatten()
        .filter_map(|e| {
            let target = e.path().canonicalize().ok()?;
            Some((
                e.path().to_string_lossy().into_owned(),
                target.to_string_lossy().into_owned(),
            ))
        })
        .collect();
    out.sort();
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn candidates() {
        for yes in ["ttyUSB0", "ttyACM12", "ttyAMA0"] {
            assert!(is_candidate(yes, false), "{yes}");
        }
        for no in ["ttyUSB", "ttyUSBx", "tty0", "pts", "ttyS0", "ttyACM0.lock"] {
            assert!(!is_candidate(no, false), "{no}");
        }
        assert!(is_candidate("ttyS3", true));
    }

    #[test]
    fn scans_a_directory_and_resolves_aliases() {
        let root = std::env::temp_dir().join(format!("links-ports-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        let dev = root.join("dev");
        let by_id = root.join("by-id");
        std::fs::create_dir_all(&dev).unwrap();
        std::fs::create_dir_all(&by_id).unwrap();
        for n in ["ttyUSB1", "ttyUSB0", "ttyS0", "null", "ttyACM0"] {
            std::fs::write(dev.join(n), b"").unwrap();
        }
        std::os::unix::fs::symlink(dev.join("ttyUSB1"), by_id.join("usb-FTDI_head-if00")).unwrap();
        let names = scan_dev(&dev, false);
        let expect: Vec<String> = ["ttyACM0", "ttyUSB0", "ttyUSB1"]
            .iter()
            .map(|n| dev.join(n).to_string_lossy().into_owned())
            .collect();
        assert_eq!(names, expect);
        assert_eq!(scan_dev(&dev, true).len(), 4);
        let aliases = scan_aliases(&by_id);
        assert_eq!(aliases.len(), 1);
        assert!(aliases[0].0.ends_with("usb-FTDI_head-if00"));
        assert_eq!(
            aliases[0].1,
            dev.join("ttyUSB1")
                .canonicalize()
                .unwrap()
                .to_string_lossy()
        );
        std::fs::remove_dir_all(&root).unwrap();
    }

    #[test]
    fn listing_does_not_panic_and_is_sorted() {
        let ports = available_ports();
        let mut names: Vec<&str> = ports.iter().map(|p| p.name.as_str()).collect();
        let before = names.clone();
        names.sort();
        assert_eq!(names, before);
        for p in &ports {
            assert!(!p.to_string().is_empty());
        }
    }
}
