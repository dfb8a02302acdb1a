//! The CSV formats of `estimator run`, parsed and written without doing IO: the caller feeds
//! lines and writes strings.
//!
//! **Input** (`../shared/data/broad/README.md`): a header line naming the columns, any order,
//! extra columns ignored:
//!
//! | column | unit | |
//! |---|---|---|
//! | `t_s` | s | required, strictly increasing |
//! | `gyr_x_rad_s`, `gyr_y_rad_s`, `gyr_z_rad_s` | rad/s | required |
//! | `acc_x_m_s2`, `acc_y_m_s2`, `acc_z_m_s2` | m/s², specific force | required |
//! | `mag_x_uT`, `mag_y_uT`, `mag_z_uT` | µT | optional (all three or none); all three cells empty = no sample on that row |
//! | `gps_speed_m_s`, `gps_course_rad` | m/s, rad from north clockwise | optional GPS (VTG): both empty or both `NaN` = no new solution on that row |
//! | `gps_alt_m` | m above MSL (GGA) | optional; empty or `NaN` = no altitude in that solution |
//!
//! A GPS solution on a row is fed to the filter before that row's IMU sample. Any other empty
//! or non-finite cell, a wrong number of cells, or a time that does not advance is a
//! [`CsvError`] naming the line.
//!
//! **Output**: `t_s,qw,qx,qy,qz`, the attitude body → NED, scalar first, one row per input row.

use nalgebra::{UnitQuaternion, Vector3};

use crate::filter::{GpsSample, ImuSample};

/// Header of the output file.
pub const QUAT_HEADER: &str = "t_s,qw,qx,qy,qz";

/// What is wrong with an input line.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CsvErrorKind {
    /// The file has no header line.
    #[error("empty file: no header line")]
    Empty,
    /// A required column is not in the header.
    #[error("missing column {0:?}")]
    MissingColumn(&'static str),
    /// A column name appears twice.
    #[error("duplicate column {0:?}")]
    DuplicateColumn(String),
    /// Only some of a group's columns (mag, GPS) are in the header.
    #[error("incomplete column group: {0}")]
    IncompleteGroup(&'static str),
    /// The row has another number of cells than the header.
    #[error("{found} cells where the header has {expected}")]
    FieldCount {
        /// Cells in the header.
        expected: usize,
        /// Cells in this row.
        found: usize,
    },
    /// A cell is not a number.
    #[error("column {column:?}: {text:?} is not a number")]
    BadNumber {
        /// The column's name.
        column: &'static str,
        /// The cell as written.
        text: String,
    },
    /// A cell that must hold a finite number is empty, NaN or infinite.
    #[error("column {column:?}: {text:?} is not a finite number")]
    NotFinite {
        /// The column's name.
        column: &'static str,
        /// The cell as written.
        text: String,
    },
    /// Only some cells of a group (mag, GPS speed/course) are filled on this row.
    #[error("{0}: some cells filled, others empty or NaN")]
    PartialGroup(&'static str),
    /// The time is not later than the previous row's.
    #[error("time {t_s} s is not after the previous row's {prev_t_s} s")]
    NonMonotonicTime {
        /// This row's time, s.
        t_s: f64,
        /// The previous row's time, s.
        prev_t_s: f64,
    },
}

/// A bad input line: its 1-based line number in the file and what is wrong.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("line {line}: {kind}")]
pub struct CsvError {
    /// Line number, 1-based (the header is line 1).
    pub line: usize,
    /// What is wrong.
    pub kind: CsvErrorKind,
}

const GYR: [&str; 3] = ["gyr_x_rad_s", "gyr_y_rad_s", "gyr_z_rad_s"];
const ACC: [&str; 3] = ["acc_x_m_s2", "acc_y_m_s2", "acc_z_m_s2"];
const MAG: [&str; 3] = ["mag_x_uT", "mag_y_uT", "mag_z_uT"];
const GPS: [&str; 3] = ["gps_speed_m_s", "gps_course_rad", "gps_alt_m"];

/// One parsed input row.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InputRow {
    /// The row's time as written, s.
    pub t_s: f64,
    /// The IMU sample (`t_us` counted from the first row).
    pub imu: ImuSample,
    /// A new GPS solution on this row, if any.
    pub gps: Option<GpsSample>,
}

/// Parses the rows of one input file after its header.
#[derive(Debug, Clone)]
pub struct InputParser {
    n_cols: usize,
    t: usize,
    gyr: [usize; 3],
    acc: [usize; 3],
    mag: Option<[usize; 3]>,
    gps: Option<(usize, usize, Option<usize>)>,
    first_t_s: Option<f64>,
    prev: Option<(f64, u64)>,
}

impl InputParser {
    /// A parser for the columns named in `header` (line 1).
    ///
    /// # Errors
    /// A missing required column, a duplicate, or a mag/GPS group with some columns missing.
    pub fn from_header(header: &str) -> Result<Self, CsvError> {
        let err = |kind| CsvError { line: 1, kind };
        let names: Vec<&str> = header.trim().split(',').map(str::trim).collect();
        if names.len() == 1 && names[0].is_empty() {
            return Err(err(CsvErrorKind::Empty));
        }
        for (i, n) in names.iter().enumerate() {
            if names[..i].iter().any(|m| m.eq_ignore_ascii_case(n)) {
                return Err(err(CsvErrorKind::DuplicateColumn((*n).to_owned())));
            }
        }
        let find = |want: &str| names.iter().position(|n| n.eq_ignore_ascii_case(want));
        let need = |want: &'static str| find(want).ok_or(err(CsvErrorKind::MissingColumn(want)));
        let group =
            |cols: &[&'static str], what: &'static str| -> Result<Option<Vec<usize>>, CsvError> {
                let found: Vec<Option<usize>> = cols.iter().map(|c| find(c)).collect();
                match found.iter().filter(|f| f.is_some()).count() {
                    0 => Ok(None),
                    n if n == cols.len() => Ok(Some(found.into_iter().flatten().collect())),
                    _ => Err(err(CsvErrorKind::IncompleteGroup(what))),
                }
            };
        let t = need("t_s")?;
        let gyr = [need(GYR[0])?, need(GYR[1])?, need(GYR[2])?];
        let acc = [need(ACC[0])?, need(ACC[1])?, need(ACC[2])?];
        let mag = group(&MAG, "mag_x_uT, mag_y_uT, mag_z_uT")?.map(|v| [v[0], v[1], v[2]]);
        let gps =
            group(&GPS[..2], "gps_speed_m_s, gps_course_rad")?.map(|v| (v[0], v[1], find(GPS[2])));
        if gps.is_none() && find(GPS[2]).is_some() {
            return Err(err(CsvErrorKind::IncompleteGroup(
                "gps_alt_m without gps_speed_m_s, gps_course_rad",
            )));
        }
        Ok(Self {
            n_cols: names.len(),
            t,
            gyr,
            acc,
            mag,
            gps,
            first_t_s: None,
            prev: None,
        })
    }

    /// Whether the file has magnetometer columns.
    pub fn has_mag(&self) -> bool {
        self.mag.is_some()
    }

    /// Whether the file has GPS columns.
    pub fn has_gps(&self) -> bool {
        self.gps.is_some()
    }

    /// Parses line `line` (1-based, counting the header). Blank lines are the caller's to skip.
    ///
    /// # Errors
    /// See [`CsvErrorKind`].
    pub fn parse(&mut self, line: usize, text: &str) -> Result<InputRow, CsvError> {
        let err = |kind| CsvError { line, kind };
        let cells: Vec<&str> = text.trim_end_matches(['\r', '\n']).split(',').collect();
        if cells.len() != self.n_cols {
            return Err(err(CsvErrorKind::FieldCount {
                expected: self.n_cols,
                found: cells.len(),
            }));
        }
        // `Ok(None)` for an empty or NaN cell, `Err` for junk.
        let optional = |i: usize, column: &'static str| -> Result<Option<f64>, CsvError> {
            let s = cells[i].trim();
            if s.is_empty() {
                return Ok(None);
            }
            let v: f64 = s.parse().map_err(|_| {
                err(CsvErrorKind::BadNumber {
                    column,
                    text: s.to_owned(),
                })
            })?;
            if v.is_nan() {
                Ok(None)
            } else if v.is_infinite() {
                Err(err(CsvErrorKind::NotFinite {
                    column,
                    text: s.to_owned(),
                }))
            } else {
                Ok(Some(v))
            }
        };
        let required = |i: usize, column: &'static str| -> Result<f64, CsvError> {
            optional(i, column)?.ok_or_else(|| {
                err(CsvErrorKind::NotFinite {
                    column,
                    text: cells[i].trim().to_owned(),
                })
            })
        };
        let vec3 = |idx: [usize; 3], names: [&'static str; 3]| -> Result<Vector3<f64>, CsvError> {
            Ok(Vector3::new(
                required(idx[0], names[0])?,
                required(idx[1], names[1])?,
                required(idx[2], names[2])?,
            ))
        };
        let t_s = required(self.t, "t_s")?;
        let gyro = vec3(self.gyr, GYR)?;
        let accel = vec3(self.acc, ACC)?;
        let mag = match self.mag {
            None => None,
            Some(idx) => {
                if idx.iter().all(|&i| cells[i].trim().is_empty()) {
                    None
                } else {
                    Some(vec3(idx, MAG)?)
                }
            }
        };
        let first = *self.first_t_s.get_or_insert(t_s);
        let t_us_f = ((t_s - first) * 1e6).round();
        if let Some((prev_t_s, prev_us)) = self.prev {
            if t_s.partial_cmp(&prev_t_s) != Some(std::cmp::Ordering::Greater)
                || t_us_f <= prev_us as f64
            {
                return Err(err(CsvErrorKind::NonMonotonicTime { t_s, prev_t_s }));
            }
        }
        if t_us_f.is_nan() || t_us_f < 0.0 {
            return Err(err(CsvErrorKind::NonMonotonicTime {
                t_s,
                prev_t_s: first,
            }));
        }
        let t_us = t_us_f as u64;
        let gps = match self.gps {
            None => None,
            Some((sp, co, alt)) => {
                let speed = optional(sp, GPS[0])?;
                let course = optional(co, GPS[1])?;
                let alt = match alt {
                    Some(a) => optional(a, GPS[2])?,
                    None => None,
                };
                match (speed, course) {
                    (Some(speed), Some(course)) => Some(GpsSample {
                        t_us,
                        speed_over_ground_m_s: speed,
                        course_rad: course,
                        alt_msl_m: alt.unwrap_or(f64::NAN),
                    }),
                    (None, None) if alt.is_none() => None,
                    _ => return Err(err(CsvErrorKind::PartialGroup("GPS"))),
                }
            }
        };
        self.prev = Some((t_s, t_us));
        Ok(InputRow {
            t_s,
            imu: ImuSample {
                t_us,
                gyro_rad_s: gyro,
                accel_m_s2: accel,
                mag_ut: mag,
            },
            gps,
        })
    }
}

/// Appends one output row `t_s,qw,qx,qy,qz` (with a newline) to `out`.
pub fn write_quat_row(out: &mut String, t_s: f64, q: &UnitQuaternion<f64>) {
    use std::fmt::Write;
    // Writing into a String cannot fail.
    let _ = writeln!(out, "{t_s},{:.9},{:.9},{:.9},{:.9}", q.w, q.i, q.j, q.k);
}

#[cfg(test)]
mod tests {
    use super::*;

    const HEADER: &str = "t_s,gyr_x_rad_s,gyr_y_rad_s,gyr_z_rad_s,acc_x_m_s2,acc_y_m_s2,acc_z_m_s2,mag_x_uT,mag_y_uT,mag_z_uT";

    #[test]
    fn parses_broad_rows() {
        let mut p = InputParser::from_header(HEADER).unwrap();
        assert!(p.has_mag() && !p.has_gps());
        let r = p.parse(2, "0.5,0.1,0.2,0.3,0,0,9.81,1,2,3").unwrap();
        assert_eq!(r.imu.t_us, 0);
        assert_eq!(r.imu.mag_ut, Some(Vector3::new(1.0, 2.0, 3.0)));
        let r = p.parse(3, "0.5035,0.1,0.2,0.3,0,0,9.81,,,\r\n").unwrap();
        assert_eq!(r.imu.t_us, 3500);
        assert_eq!(r.imu.mag_ut, None);
    }

    #[test]
    fn rejects_bad_rows_with_line_and_reason() {
        let mut p = InputParser::from_header(HEADER).unwrap();
        p.parse(2, "1,0,0,0,0,0,9.81,1,2,3").unwrap();
        let e = p.parse(3, "1,0,0,0,0,0,9.81,1,2,3").unwrap_err();
        assert_eq!(e.line, 3);
        assert!(matches!(e.kind, CsvErrorKind::NonMonotonicTime { .. }));
        let e = p.parse(4, "2,0,0,nan,0,0,9.81,1,2,3").unwrap_err();
        assert!(
            matches!(
                e.kind,
                CsvErrorKind::NotFinite {
                    column: "gyr_z_rad_s",
                    ..
                }
            ),
            "{e}"
        );
        let e = p.parse(5, "2,0,0,x,0,0,9.81,1,2,3").unwrap_err();
        assert!(matches!(e.kind, CsvErrorKind::BadNumber { .. }));
        let e = p.parse(6, "2,0,0,0,0,0,9.81,1,2").unwrap_err();
        assert!(matches!(
            e.kind,
            CsvErrorKind::FieldCount {
                expected: 10,
                found: 9
            }
        ));
        let e = p.parse(7, "2,0,0,0,0,0,9.81,1,,3").unwrap_err();
        assert!(e.to_string().starts_with("line 7: "), "{e}");
        assert!(InputParser::from_header("t_s,gyr_x_rad_s").is_err());
        let e = InputParser::from_header(&format!("{HEADER},mag_x_uT")).unwrap_err();
        assert!(matches!(e.kind, CsvErrorKind::DuplicateColumn(_)));
    }

    #[test]
    fn gps_columns_are_optional_per_row() {
        let h = "t_s,gyr_x_rad_s,gyr_y_rad_s,gyr_z_rad_s,acc_x_m_s2,acc_y_m_s2,acc_z_m_s2,gps_speed_m_s,gps_course_rad,gps_alt_m";
        let mut p = InputParser::from_header(h).unwrap();
        assert!(p.has_gps() && !p.has_mag());
        assert_eq!(p.parse(2, "0,0,0,0,0,0,-9.8,,,").unwrap().gps, None);
        assert_eq!(
            p.parse(3, "0.1,0,0,0,0,0,-9.8,NaN,NaN,NaN").unwrap().gps,
            None
        );
        let g = p
            .parse(4, "0.2,0,0,0,0,0,-9.8,20,1.5,100")
            .unwrap()
            .gps
            .unwrap();
        assert_eq!(g.t_us, 200_000);
        assert_eq!(
            (g.speed_over_ground_m_s, g.course_rad, g.alt_msl_m),
            (20.0, 1.5, 100.0)
        );
        let g = p
            .parse(5, "0.3,0,0,0,0,0,-9.8,20,1.5,")
            .unwrap()
            .gps
            .unwrap();
        assert!(g.alt_msl_m.is_nan());
        assert!(p.parse(6, "0.4,0,0,0,0,0,-9.8,20,,").is_err());
    }

    #[test]
    fn writes_quaternion_rows() {
        let mut s = String::new();
        write_quat_row(&mut s, 0.25, &UnitQuaternion::identity());
        assert_eq!(s, "0.25,1.000000000,0.000000000,0.000000000,0.000000000\n");
    }
}
