//! Pre-flight accelerometer calibration: an ellipsoid fit of offset and scale from static
//! poses, a level trim, and a simulated calibration procedure with the simulator's own sensor
//! model.
//!
//! The thesis measured its ADXL345's bias (Table 4.4: −28.95, −20.10, 13.69 mg) and scale /
//! cross-axis matrix (the printed `S_a`) on the bench (§4.2); every autopilot asks the user
//! for the same before the first flight (ArduPilot's and PX4's accelerometer calibration: the
//! vehicle held still on each side, then a level trim). In straight, coordinated flight an
//! uncalibrated accelerometer bias cannot be told from a tilt (`estimator/ROBUST.md`), so it
//! has to be removed on the ground. This module does that from the readings alone:
//!
//! 1. [`fit_ellipsoid`]: at rest an accelerometer reads only gravity, `|f| = g`. With the
//!    sensor model `raw = A f + b` (eq. 4.1 without noise), the calibrated reading
//!    `M (raw − o)` has norm `g` for every orientation exactly when `o = b` and
//!    `Mᵀ M = A⁻ᵀ A⁻¹`. The fit finds `o` and a *symmetric* `M` (9 parameters,
//!    [`FitModel::Symmetric`]; or offset and diagonal, 6 parameters, [`FitModel::Diagonal`])
//!    by Levenberg–Marquardt on the residuals `|M (m_i − o)| − g` of the mean reading `m_i`
//!    of each static pose. Poses that moved are rejected ([`StaticLimits`]), and the fit
//!    reports its residual and the condition number of its Jacobian; orientations that do not
//!    determine every parameter (too few, all on one side, or only the six faces for the
//!    cross-axis terms) are an error, not a poor calibration.
//! 2. [`level_trim`]: norms do not see a rotation of the sensor axes (the polar decomposition
//!    `A⁻¹ = U P` leaves `U` unobservable), nor the mounting of the head in the airframe.
//!    With the head at rest in its reference attitude (the aircraft on its wheels, or level
//!    on a table), the smallest rotation that turns the fitted reading onto the reference
//!    gravity direction is added: the roll/pitch trim (a rotation about the vertical cannot
//!    be seen by gravity and is left alone).
//! 3. [`simulate_procedure`]: the same steps with the simulator's accelerometer model
//!    ([`crate::sensors::TriaxialModel`], the flight's [`SensorProfile`], quantisation and
//!    noise included) on its own random stream, so its noise is independent of any flight's;
//!    it reports the calibration and the error that really remains
//!    ([`CalibrationResidual`]).
//!
//! The result, [`AccelCalibration`] (`calibrated = matrix · (raw − offset_m_s2)`), is plain
//! serde data, stored as TOML ([`AccelCalibration::to_toml_string`] /
//! [`AccelCalibration::from_toml_str`]). Deterministic, no IO.

use nalgebra::{DMatrix, DVector, Matrix3, Rotation3, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::filter::ImuSample;
use crate::math::{Euler, GRAVITY_M_S2};
use crate::sensors::{SensorError, SensorProfile, TriaxialModel};

/// Random stream of the accelerometer during the simulated calibration (distinct from the
/// flight's sensor streams of [`crate::sensors::SensorStream`], so calibration and flight
/// noise are independent for the same seed).
pub const CALIBRATION_STREAM: u64 = 0x0043_414c;
/// Random stream of the simulated user's placement errors.
const PLACEMENT_STREAM: u64 = CALIBRATION_STREAM + 1;

/// Errors of the calibration.
#[derive(Debug, thiserror::Error)]
pub enum CalibrationError {
    /// A sample is NaN or infinite.
    #[error("{what} sample {sample} is not finite")]
    NonFinite {
        /// Which input (`pose 3`, `level`).
        what: String,
        /// Index of the sample within it.
        sample: usize,
    },
    /// Fewer usable static poses than the model has parameters (or than six).
    #[error(
        "{usable} usable static pose(s), at least {required} needed ({rejected} rejected as not static)"
    )]
    TooFewOrientations {
        /// Poses that passed the static checks.
        usable: usize,
        /// Poses the model needs.
        required: usize,
        /// Poses rejected.
        rejected: usize,
    },
    /// The orientations do not determine every parameter: the fit's Jacobian is too badly
    /// conditioned.
    #[error(
        "the orientations do not span enough: condition number {condition:.3e} > {max_condition:.3e} \
         (hold the head in more, and more different, orientations; the six faces alone do not \
         determine the cross-axis terms)"
    )]
    InsufficientSpan {
        /// Condition number of the fit's Jacobian.
        condition: f64,
        /// The limit.
        max_condition: f64,
    },
    /// The fit did not converge.
    #[error("the ellipsoid fit did not converge in {iterations} iterations")]
    NoConvergence {
        /// Iterations run.
        iterations: usize,
    },
    /// The fit converged to something that is not a calibration (singular or mirrored
    /// matrix, or a residual far beyond what a static accelerometer gives).
    #[error("the fit is not a usable calibration: {0}")]
    BadFit(String),
    /// The level pose is not static.
    #[error("the level pose is not static: {0}")]
    LevelNotStatic(String),
    /// An option is out of range.
    #[error("calibration option: {0}")]
    Options(String),
    /// A stored calibration did not parse.
    #[error("accelerometer calibration {origin}: {source}")]
    Toml {
        /// Where the text came from.
        origin: String,
        /// The parser's error.
        #[source]
        source: toml::de::Error,
    },
    /// A stored calibration parsed but is unusable.
    #[error("accelerometer calibration {origin}: {reason}")]
    Invalid {
        /// Where the text came from.
        origin: String,
        /// What is wrong.
        reason: String,
    },
    /// The sensor profile of a simulated procedure is invalid.
    #[error(transparent)]
    Sensor(#[from] SensorError),
    /// A recorded pose file ([`parse_pose_csv`]) is malformed.
    #[error("line {line}: {reason}")]
    Csv {
        /// 1-based line.
        line: usize,
        /// What is wrong.
        reason: String,
    },
}

/// An accelerometer calibration: `calibrated = matrix · (raw − offset_m_s2)`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AccelCalibration {
    /// Offset subtracted from the raw reading, m/s² (the sensor's bias).
    pub offset_m_s2: [f64; 3],
    /// Matrix applied after the offset, rows (the inverse of scale × misalignment, up to a
    /// rotation about the vertical).
    pub matrix: [[f64; 3]; 3],
}

impl Default for AccelCalibration {
    fn default() -> Self {
        Self::IDENTITY
    }
}

impl AccelCalibration {
    /// No correction.
    pub const IDENTITY: Self = Self {
        offset_m_s2: [0.0; 3],
        matrix: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
    };

    /// A calibration from an offset and a matrix.
    pub fn new(offset_m_s2: Vector3<f64>, matrix: &Matrix3<f64>) -> Self {
        Self {
            offset_m_s2: offset_m_s2.into(),
            matrix: [0, 1, 2].map(|r| [0, 1, 2].map(|c| matrix[(r, c)])),
        }
    }

    /// The offset as a vector, m/s².
    pub fn offset(&self) -> Vector3<f64> {
        Vector3::from(self.offset_m_s2)
    }

    /// The matrix.
    pub fn matrix3(&self) -> Matrix3<f64> {
        let m = &self.matrix;
        Matrix3::new(
            m[0][0], m[0][1], m[0][2], m[1][0], m[1][1], m[1][2], m[2][0], m[2][1], m[2][2],
        )
    }

    /// The calibrated reading of a raw one, m/s².
    pub fn apply(&self, raw_m_s2: &Vector3<f64>) -> Vector3<f64> {
        self.matrix3() * (raw_m_s2 - self.offset())
    }

    /// `sample` with its accelerometer reading calibrated (everything else unchanged).
    pub fn apply_imu(&self, sample: &ImuSample) -> ImuSample {
        ImuSample {
            accel_m_s2: self.apply(&sample.accel_m_s2),
            ..*sample
        }
    }

    /// Parses and validates a stored calibration (the keys `offset_m_s2` and `matrix`).
    ///
    /// # Errors
    /// [`CalibrationError::Toml`] for bad syntax or unknown/missing keys,
    /// [`CalibrationError::Invalid`] for a non-finite value or a singular or mirrored matrix.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, CalibrationError> {
        let c: Self = toml::from_str(text).map_err(|source| CalibrationError::Toml {
            origin: origin.to_owned(),
            source,
        })?;
        c.validate().map_err(|reason| CalibrationError::Invalid {
            origin: origin.to_owned(),
            reason,
        })?;
        Ok(c)
    }

    /// The calibration as TOML, with a comment saying what the numbers mean.
    pub fn to_toml_string(&self) -> String {
        // Plain arrays of numbers always serialise.
        let body = toml::to_string(self).unwrap_or_default();
        format!(
            "# Accelerometer calibration: calibrated = matrix · (raw − offset_m_s2), m/s²,\n\
             # matrix in rows (estimator::calibration::AccelCalibration).\n{body}"
        )
    }

    /// Checks that every number is finite and the matrix is a proper, invertible map.
    ///
    /// # Errors
    /// A description of the first problem.
    pub fn validate(&self) -> Result<(), String> {
        if !self.offset_m_s2.iter().all(|x| x.is_finite()) {
            return Err("offset_m_s2 must be finite".into());
        }
        if !self.matrix.iter().flatten().all(|x| x.is_finite()) {
            return Err("matrix must be finite".into());
        }
        let det = self.matrix3().determinant();
        if !(0.5..=2.0).contains(&det) {
            return Err(format!(
                "matrix determinant {det:.4} is not within 0.5..=2 (singular, mirrored or not a \
                 scale correction)"
            ));
        }
        Ok(())
    }
}

/// When a pose counts as static. A pose whose samples fail any test is rejected (listed in
/// [`EllipsoidFit::rejected`]), not fatal.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StaticLimits {
    /// Fewest samples in a pose.
    pub min_samples: usize,
    /// Largest standard deviation of any axis within a pose, m/s². The default, 0.05 m/s²
    /// (5 mg), is above what a still ADXL345 shows (noise 0.5 mg; a reading on a code
    /// boundary toggles between two codes, ≤ 1.95 mg) and below a hand's tremor.
    pub max_std_m_s2: f64,
    /// Largest change of any axis's mean between the pose's first and second half, m/s²: a
    /// slow rotation during the pose.
    pub max_drift_m_s2: f64,
    /// Largest difference of the mean reading's norm from `g`, m/s²: a gross check (a pose
    /// under sustained acceleration or saturated).
    pub max_norm_error_m_s2: f64,
}

impl Default for StaticLimits {
    fn default() -> Self {
        Self {
            min_samples: 50,
            max_std_m_s2: 0.05,
            max_drift_m_s2: 0.02,
            max_norm_error_m_s2: 0.2 * GRAVITY_M_S2,
        }
    }
}

/// Which matrix the ellipsoid fit estimates.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FitModel {
    /// Offset and a symmetric matrix: 9 parameters, at least 9 poses (scale and cross-axis).
    #[default]
    Symmetric,
    /// Offset and a diagonal matrix: 6 parameters, at least 6 poses (scale only; the six
    /// faces suffice).
    Diagonal,
}

impl FitModel {
    /// Number of parameters.
    pub fn parameters(self) -> usize {
        match self {
            FitModel::Symmetric => 9,
            FitModel::Diagonal => 6,
        }
    }
}

/// Options of [`fit_ellipsoid`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FitOptions {
    /// The model.
    pub model: FitModel,
    /// When a pose is static.
    pub limits: StaticLimits,
    /// Local gravity, m/s² (the norm every static reading should have).
    pub gravity_m_s2: f64,
    /// Largest accepted condition number of the fit's Jacobian (dimensionless parameters:
    /// offset in units of g, matrix entries). The default procedure's twelve poses
    /// give ≈ 3 (symmetric model) and the six faces ≈ 1 (diagonal model); twelve poses all
    /// within 40° of level give ≈ 1000 (offset and scale along z cannot be told apart), a
    /// degenerate set infinity. With 100, a pose's error moves no parameter by more than ≈ 100
    /// times what the best-determined direction would.
    pub max_condition: f64,
    /// Iteration limit of Levenberg–Marquardt.
    pub max_iterations: usize,
}

impl Default for FitOptions {
    fn default() -> Self {
        Self {
            model: FitModel::Symmetric,
            limits: StaticLimits::default(),
            gravity_m_s2: GRAVITY_M_S2,
            max_condition: 100.0,
            max_iterations: 100,
        }
    }
}

/// Why a pose was rejected.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub enum RejectReason {
    /// Fewer samples than [`StaticLimits::min_samples`].
    TooShort {
        /// Samples in the pose.
        samples: usize,
    },
    /// An axis varied more than [`StaticLimits::max_std_m_s2`].
    Moving {
        /// The largest per-axis standard deviation, m/s².
        std_m_s2: f64,
    },
    /// The mean changed between the two halves by more than [`StaticLimits::max_drift_m_s2`].
    Drifting {
        /// The largest per-axis change, m/s².
        drift_m_s2: f64,
    },
    /// The mean's norm is too far from `g`.
    NotGravity {
        /// The norm, m/s².
        norm_m_s2: f64,
    },
}

/// A rejected pose.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Rejection {
    /// Index of the pose in the input.
    pub pose: usize,
    /// Why.
    pub reason: RejectReason,
}

/// The outcome of [`fit_ellipsoid`].
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EllipsoidFit {
    /// Offset and (symmetric or diagonal) matrix.
    pub calibration: AccelCalibration,
    /// The model fitted.
    pub model: FitModel,
    /// Indices of the poses used.
    pub used: Vec<usize>,
    /// Poses rejected as not static.
    pub rejected: Vec<Rejection>,
    /// RMS of `|M (m_i − o)| − g` over the poses used, m/s².
    pub residual_rms_m_s2: f64,
    /// Largest `||M (m_i − o)| − g|`, m/s².
    pub residual_max_m_s2: f64,
    /// Condition number of the Jacobian at the solution (dimensionless parameters: offset in
    /// units of g, matrix entries).
    pub condition: f64,
    /// Levenberg–Marquardt iterations.
    pub iterations: usize,
}

/// Mean and checks of one static pose.
fn pose_mean(
    samples: &[Vector3<f64>],
    limits: &StaticLimits,
    gravity_m_s2: f64,
    what: &dyn Fn() -> String,
) -> Result<Result<Vector3<f64>, RejectReason>, CalibrationError> {
    if let Some(k) = samples
        .iter()
        .position(|s| !(s.x.is_finite() && s.y.is_finite() && s.z.is_finite()))
    {
        return Err(CalibrationError::NonFinite {
            what: what(),
            sample: k,
        });
    }
    let n = samples.len();
    if n < limits.min_samples.max(2) {
        return Ok(Err(RejectReason::TooShort { samples: n }));
    }
    let mean_of = |s: &[Vector3<f64>]| s.iter().sum::<Vector3<f64>>() / s.len() as f64;
    let mean = mean_of(samples);
    let var = samples
        .iter()
        .map(|s| (s - mean).component_mul(&(s - mean)))
        .sum::<Vector3<f64>>()
        / (n - 1) as f64;
    let std = var.map(f64::sqrt).max();
    if std > limits.max_std_m_s2 {
        return Ok(Err(RejectReason::Moving { std_m_s2: std }));
    }
    let (a, b) = samples.split_at(n / 2);
    let drift = (mean_of(a) - mean_of(b)).abs().max();
    if drift > limits.max_drift_m_s2 {
        return Ok(Err(RejectReason::Drifting { drift_m_s2: drift }));
    }
    if (mean.norm() - gravity_m_s2).abs() > limits.max_norm_error_m_s2 {
        return Ok(Err(RejectReason::NotGravity {
            norm_m_s2: mean.norm(),
        }));
    }
    Ok(Ok(mean))
}

/// The symmetric (or diagonal) matrix of a parameter vector `[o/g (3), Mxx, Myy, Mzz, Mxy,
/// Mxz, Myz]`.
fn params_matrix(p: &DVector<f64>) -> Matrix3<f64> {
    let off = |i: usize| if p.len() > i { p[i] } else { 0.0 };
    Matrix3::new(
        p[3],
        off(6),
        off(7),
        off(6),
        p[4],
        off(8),
        off(7),
        off(8),
        p[5],
    )
}

/// Dimensionless residuals `|M (m − o)| / g − 1` and their Jacobian.
fn residuals(means: &[Vector3<f64>], p: &DVector<f64>, g: f64) -> (DVector<f64>, DMatrix<f64>) {
    let n = p.len();
    let o = Vector3::new(p[0], p[1], p[2]) * g;
    let m = params_matrix(p);
    let mut r = DVector::zeros(means.len());
    let mut j = DMatrix::zeros(means.len(), n);
    for (i, mi) in means.iter().enumerate() {
        let y = mi - o;
        let z = m * y;
        let norm = z.norm().max(f64::MIN_POSITIVE);
        let u = z / norm;
        r[i] = norm / g - 1.0;
        // ∂/∂(o/g) = −M u (M symmetric); ∂/∂M_jk = (u_j y_k + u_k y_j) / g.
        let d_o = -(m * u);
        for k in 0..3 {
            j[(i, k)] = d_o[k];
            j[(i, 3 + k)] = u[k] * y[k] / g;
        }
        if n == 9 {
            j[(i, 6)] = (u.x * y.y + u.y * y.x) / g;
            j[(i, 7)] = (u.x * y.z + u.z * y.x) / g;
            j[(i, 8)] = (u.y * y.z + u.z * y.y) / g;
        }
    }
    (r, j)
}

fn condition_number(j: &DMatrix<f64>) -> f64 {
    let sv = j.clone().svd(false, false).singular_values;
    let max = sv.max();
    let min = sv.min();
    if min > 0.0 && max.is_finite() {
        max / min
    } else {
        f64::INFINITY
    }
}

/// Fits offset and matrix to static poses (each a slice of raw readings, m/s², taken with
/// the sensor still in one orientation). See the module documentation for the model.
///
/// # Errors
/// [`CalibrationError::NonFinite`] for a NaN or infinite sample,
/// [`CalibrationError::TooFewOrientations`] when fewer static poses remain than
/// [`FitModel::parameters`] (and than 6), [`CalibrationError::InsufficientSpan`] when their
/// orientations do not determine every parameter, [`CalibrationError::NoConvergence`],
/// [`CalibrationError::BadFit`] for a result that is no calibration, and
/// [`CalibrationError::Options`] for unusable options.
pub fn fit_ellipsoid(
    poses: &[&[Vector3<f64>]],
    options: &FitOptions,
) -> Result<EllipsoidFit, CalibrationError> {
    let g = options.gravity_m_s2;
    if !(g.is_finite() && g > 0.0) {
        return Err(CalibrationError::Options(format!(
            "gravity {g} m/s² must be finite and > 0"
        )));
    }
    if options.max_condition.is_nan() || options.max_condition < 1.0 {
        return Err(CalibrationError::Options(
            "max_condition must be ≥ 1".into(),
        ));
    }
    let mut used = Vec::with_capacity(poses.len());
    let mut means = Vec::with_capacity(poses.len());
    let mut rejected = Vec::new();
    for (k, pose) in poses.iter().enumerate() {
        match pose_mean(pose, &options.limits, g, &|| format!("pose {k}"))? {
            Ok(mean) => {
                used.push(k);
                means.push(mean);
            }
            Err(reason) => rejected.push(Rejection { pose: k, reason }),
        }
    }
    let np = options.model.parameters();
    let required = np.max(6);
    if means.len() < required {
        return Err(CalibrationError::TooFewOrientations {
            usable: means.len(),
            required,
            rejected: rejected.len(),
        });
    }

    // Levenberg–Marquardt from the nominal sensor (no offset, unit matrix): real offsets are
    // a few percent of g and scale errors a few percent, well inside its basin.
    let mut p = DVector::zeros(np);
    p[3] = 1.0;
    p[4] = 1.0;
    p[5] = 1.0;
    let (mut r, mut j) = residuals(&means, &p, g);
    let mut cost = r.norm_squared();
    let mut lambda = 1e-3;
    let mut iterations = 0;
    let mut converged = false;
    while iterations < options.max_iterations {
        iterations += 1;
        let jtj = j.transpose() * &j;
        let jtr = j.transpose() * &r;
        let mut a = jtj.clone();
        for d in 0..np {
            a[(d, d)] += lambda * (jtj[(d, d)] + 1e-12);
        }
        let Some(step) = a.cholesky().map(|c| c.solve(&(-&jtr))) else {
            lambda *= 10.0;
            continue;
        };
        let trial = &p + &step;
        let (tr, tj) = residuals(&means, &trial, g);
        let trial_cost = tr.norm_squared();
        if trial_cost <= cost {
            p = trial;
            r = tr;
            j = tj;
            let done = step.amax() < 1e-12 || cost - trial_cost <= 1e-16 * cost.max(1e-300);
            cost = trial_cost;
            lambda = (lambda * 0.3).max(1e-12);
            if done {
                converged = true;
                break;
            }
        } else {
            lambda *= 10.0;
            if lambda > 1e12 {
                // No step reduces the cost: a minimum to machine precision.
                converged = true;
                break;
            }
        }
    }
    if !converged {
        return Err(CalibrationError::NoConvergence { iterations });
    }
    let condition = condition_number(&j);
    if condition > options.max_condition {
        return Err(CalibrationError::InsufficientSpan {
            condition,
            max_condition: options.max_condition,
        });
    }
    let matrix = params_matrix(&p);
    let offset = Vector3::new(p[0], p[1], p[2]) * g;
    let calibration = AccelCalibration::new(offset, &matrix);
    calibration.validate().map_err(CalibrationError::BadFit)?;
    let residual_rms_m_s2 = (cost / means.len() as f64).sqrt() * g;
    let residual_max_m_s2 = r.amax() * g;
    Ok(EllipsoidFit {
        calibration,
        model: options.model,
        used,
        rejected,
        residual_rms_m_s2,
        residual_max_m_s2,
        condition,
        iterations,
    })
}

/// The attitude the head rests in for the level trim (roll and pitch; yaw is irrelevant).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LevelReference {
    /// Roll of the reference attitude, rad (0: wings level).
    pub roll_rad: f64,
    /// Pitch of the reference attitude, rad (0 on a level table; an aircraft on its wheels
    /// may sit a few degrees nose up).
    pub pitch_rad: f64,
}

/// The outcome of [`level_trim`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LevelTrim {
    /// The input calibration with the trim rotation applied after its matrix.
    pub calibration: AccelCalibration,
    /// Roll the input calibration read in the reference attitude, minus the reference's, rad
    /// (what the trim removes).
    pub roll_rad: f64,
    /// Pitch likewise, rad.
    pub pitch_rad: f64,
    /// Samples averaged.
    pub samples: usize,
}

/// Adds a level trim to `calibration`: with the head at rest in `reference` (`samples` raw
/// readings, m/s²), the smallest rotation that turns the mean calibrated reading onto the
/// reference's specific force `Cᵀ [0, 0, −g]`. The rotation's axis is perpendicular to that
/// direction, so it corrects roll and pitch and leaves the sensor's yaw about the vertical as
/// it was (gravity cannot see it).
///
/// # Errors
/// [`CalibrationError::NonFinite`] for a bad sample, [`CalibrationError::LevelNotStatic`] if
/// the samples fail `limits`.
pub fn level_trim(
    calibration: &AccelCalibration,
    samples: &[Vector3<f64>],
    reference: LevelReference,
    limits: &StaticLimits,
) -> Result<LevelTrim, CalibrationError> {
    let calibrated: Vec<Vector3<f64>> = samples.iter().map(|s| calibration.apply(s)).collect();
    if let Some(k) = samples
        .iter()
        .position(|s| !(s.x.is_finite() && s.y.is_finite() && s.z.is_finite()))
    {
        return Err(CalibrationError::NonFinite {
            what: "level".into(),
            sample: k,
        });
    }
    let mean = pose_mean(&calibrated, limits, GRAVITY_M_S2, &|| "level".into())?
        .map_err(|r| CalibrationError::LevelNotStatic(format!("{r:?}")))?;
    let reference_euler = Euler::new(reference.roll_rad, reference.pitch_rad, 0.0);
    // Down in body axes in the reference attitude; the specific force points the other way.
    let target = -(reference_euler.to_dcm().transpose() * Vector3::z());
    let measured = mean.normalize();
    let rotation = Rotation3::rotation_between(&measured, &target).unwrap_or_else(|| {
        // Exactly opposite: cannot happen for a valid calibration within its norm limit.
        Rotation3::identity()
    });
    let tilt = |f: &Vector3<f64>| {
        (
            (-f.y).atan2(-f.z),
            f.x.atan2((f.y * f.y + f.z * f.z).sqrt()),
        )
    };
    let (roll_m, pitch_m) = tilt(&mean);
    let matrix = rotation.matrix() * calibration.matrix3();
    Ok(LevelTrim {
        calibration: AccelCalibration::new(calibration.offset(), &matrix),
        roll_rad: crate::math::wrap_pi(roll_m - reference.roll_rad),
        pitch_rad: pitch_m - reference.pitch_rad,
        samples: samples.len(),
    })
}

/// Both steps: [`fit_ellipsoid`] on `poses`, then [`level_trim`] on `level`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CalibrationReport {
    /// The final calibration (fit and trim).
    pub calibration: AccelCalibration,
    /// The ellipsoid fit.
    pub fit: EllipsoidFit,
    /// The level trim.
    pub trim: LevelTrim,
}

/// Fits the poses, then trims with the level samples.
///
/// # Errors
/// Those of [`fit_ellipsoid`] and [`level_trim`].
pub fn calibrate(
    poses: &[&[Vector3<f64>]],
    level: &[Vector3<f64>],
    reference: LevelReference,
    options: &FitOptions,
) -> Result<CalibrationReport, CalibrationError> {
    let fit = fit_ellipsoid(poses, options)?;
    let trim = level_trim(&fit.calibration, level, reference, &options.limits)?;
    Ok(CalibrationReport {
        calibration: trim.calibration,
        fit,
        trim,
    })
}

/// Static poses recorded from a real head, as [`parse_pose_csv`] reads them.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct PoseRecording {
    /// Pose labels, in order of first appearance (not `level`).
    pub labels: Vec<String>,
    /// Raw readings of each pose, m/s², in the order of `labels`.
    pub poses: Vec<Vec<Vector3<f64>>>,
    /// Raw readings of the pose labelled `level` (for [`level_trim`]).
    pub level: Vec<Vector3<f64>>,
}

impl PoseRecording {
    /// The poses as slices, for [`fit_ellipsoid`] / [`calibrate`].
    pub fn pose_slices(&self) -> Vec<&[Vector3<f64>]> {
        self.poses.iter().map(Vec::as_slice).collect()
    }
}

/// Parses a recording of static poses: CSV text with a header naming (in any order, other
/// columns ignored) `pose`, `acc_x_m_s2`, `acc_y_m_s2`, `acc_z_m_s2` (the accelerometer's raw
/// reading, specific force, as in the `estimator run` input). `pose` labels the orientation a
/// row was taken in (any text; rows of one pose need not be contiguous); the label `level`
/// marks the level-trim samples. Blank lines are skipped.
///
/// # Errors
/// [`CalibrationError::Csv`] naming the line: a missing column, a wrong number of cells, a
/// cell that is not a number, an empty label.
pub fn parse_pose_csv(text: &str) -> Result<PoseRecording, CalibrationError> {
    let mut lines = text.lines().enumerate();
    let header =
        lines
            .by_ref()
            .find(|(_, l)| !l.trim().is_empty())
            .ok_or(CalibrationError::Csv {
                line: 1,
                reason: "empty file: no header line".into(),
            })?;
    let names: Vec<&str> = header.1.split(',').map(str::trim).collect();
    let column = |name: &str| {
        names
            .iter()
            .position(|n| *n == name)
            .ok_or_else(|| CalibrationError::Csv {
                line: header.0 + 1,
                reason: format!("no `{name}` column"),
            })
    };
    let pose_col = column("pose")?;
    let acc = [
        column("acc_x_m_s2")?,
        column("acc_y_m_s2")?,
        column("acc_z_m_s2")?,
    ];
    let mut rec = PoseRecording::default();
    for (i, line) in lines {
        if line.trim().is_empty() {
            continue;
        }
        let bad = |reason: String| CalibrationError::Csv {
            line: i + 1,
            reason,
        };
        let cells: Vec<&str> = line.split(',').map(str::trim).collect();
        if cells.len() != names.len() {
            return Err(bad(format!(
                "{} cells, the header has {}",
                cells.len(),
                names.len()
            )));
        }
        let mut v = Vector3::zeros();
        for (k, &c) in acc.iter().enumerate() {
            v[k] = cells[c]
                .parse::<f64>()
                .map_err(|_| bad(format!("`{}` = {:?} is not a number", names[c], cells[c])))?;
        }
        let label = cells[pose_col];
        if label.is_empty() {
            return Err(bad("empty pose label".into()));
        }
        if label == "level" {
            rec.level.push(v);
        } else if let Some(k) = rec.labels.iter().position(|l| l == label) {
            rec.poses[k].push(v);
        } else {
            rec.labels.push(label.to_owned());
            rec.poses.push(vec![v]);
        }
    }
    Ok(rec)
}

/// A simulated calibration procedure: the head resting still in each orientation for a few
/// seconds, then in the level reference for the trim.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CalibrationProcedure {
    /// Nominal attitude of each pose, `[roll, pitch]` in degrees (yaw does not matter).
    pub poses_deg: Vec<[f64; 2]>,
    /// Standard deviation of the user's placement error on roll and pitch of each pose, deg
    /// (the fit does not need the nominal attitudes; this only keeps the poses from being
    /// idealised).
    pub placement_sigma_deg: f64,
    /// Time in each pose, s.
    pub pose_s: f64,
    /// Time the head is handled between poses, s (the accelerometer's coloured bias keeps
    /// evolving; the samples are not used).
    pub handling_s: f64,
    /// Time resting in the level reference, s.
    pub level_s: f64,
    /// The level reference (the attitude the trim assumes).
    pub level: LevelReference,
    /// Standard deviation of the head's actual roll and pitch about `level` during the trim,
    /// deg. 0 by default: the simulated head rests exactly in the reference attitude (the
    /// flights' truth is the airframe's axes, which the user's level pose defines). A real
    /// table or airframe that is off by δ leaves a tilt error of δ in every flight, which no
    /// calibration can see.
    pub level_sigma_deg: f64,
    /// Sample rate, Hz (50: the head's loop).
    pub rate_hz: f64,
    /// The fit.
    pub fit: FitOptions,
}

impl Default for CalibrationProcedure {
    /// Twelve poses: the six faces (level, inverted, either side down, nose up, nose down)
    /// and six 45° poses that excite every cross-axis product (rolled ±45°, pitched ±45°,
    /// and on either side with the nose ±45°), 4 s each with 5 s of handling between them,
    /// placement error 3°; then 10 s level.
    fn default() -> Self {
        Self {
            poses_deg: vec![
                [0.0, 0.0],
                [180.0, 0.0],
                [90.0, 0.0],
                [-90.0, 0.0],
                [0.0, 89.0],
                [0.0, -89.0],
                [45.0, 0.0],
                [-45.0, 0.0],
                [0.0, 45.0],
                [0.0, -45.0],
                [90.0, 45.0],
                [90.0, -45.0],
            ],
            placement_sigma_deg: 3.0,
            pose_s: 4.0,
            handling_s: 5.0,
            level_s: 10.0,
            level: LevelReference::default(),
            level_sigma_deg: 0.0,
            rate_hz: 50.0,
            fit: FitOptions::default(),
        }
    }
}

/// What a calibration leaves of the accelerometer's deterministic error (its constant bias,
/// scale and misalignment; the coloured bias and the noise are not calibratable and come on
/// top). For a true specific force `f`, the calibrated reading is `M (A f + b − o)`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct CalibrationResidual {
    /// `M (b − o)`: the calibrated reading of a zero input, mg.
    pub bias_mg: [f64; 3],
    /// Largest element of `M A − I`, percent.
    pub matrix_error_pct: f64,
    /// Calibrated minus true specific force at rest level, mg.
    pub level_error_mg: [f64; 3],
    /// Angle between the calibrated and the true specific force at rest level, deg.
    pub level_tilt_deg: f64,
    /// The largest such angle over attitudes with |roll| ≤ 60°, |pitch| ≤ 30° (the flight
    /// envelope of the flights), deg.
    pub envelope_tilt_deg: f64,
}

impl CalibrationResidual {
    /// The residual of `calibration` for a sensor with matrix `A` (scale × misalignment) and
    /// constant bias `b` (m/s²).
    pub fn of(calibration: &AccelCalibration, a: &Matrix3<f64>, b: &Vector3<f64>) -> Self {
        let mg = 1e-3 * GRAVITY_M_S2;
        let m = calibration.matrix3();
        let o = calibration.offset();
        let out = |f: &Vector3<f64>| m * (a * f + b - o);
        let angle = |f: &Vector3<f64>| {
            let c = out(f);
            c.cross(f).norm().atan2(c.dot(f)).to_degrees()
        };
        let level = Vector3::new(0.0, 0.0, -GRAVITY_M_S2);
        let bias = m * (b - o) / mg;
        let level_error = (out(&level) - level) / mg;
        let matrix_error_pct = (m * a - Matrix3::identity()).amax() * 100.0;
        let mut envelope: f64 = 0.0;
        for roll in (-60..=60).step_by(10) {
            for pitch in (-30..=30).step_by(10) {
                let e = Euler::from_degrees(f64::from(roll), f64::from(pitch), 0.0);
                let f = e.to_dcm().transpose() * level;
                envelope = envelope.max(angle(&f));
            }
        }
        Self {
            bias_mg: bias.into(),
            matrix_error_pct,
            level_error_mg: level_error.into(),
            level_tilt_deg: angle(&level),
            envelope_tilt_deg: envelope,
        }
    }

    /// The residual of a profile's accelerometer with `calibration` applied.
    pub fn of_profile(calibration: &AccelCalibration, profile: &SensorProfile) -> Self {
        Self::of(
            calibration,
            &profile.accel.scale_misalignment(),
            &Vector3::from(profile.accel.bias),
        )
    }
}

/// The outcome of [`simulate_procedure`].
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SimulatedCalibration {
    /// The calibration and its fit and trim reports.
    pub report: CalibrationReport,
    /// What remains of the profile's deterministic accelerometer error after it.
    pub residual: CalibrationResidual,
    /// The same without any calibration (the raw sensor), for comparison.
    pub uncalibrated: CalibrationResidual,
}

impl SimulatedCalibration {
    /// The calibration.
    pub fn calibration(&self) -> AccelCalibration {
        self.report.calibration
    }
}

/// Runs `procedure` with the accelerometer of `profile` (its scale, misalignment, constant and
/// coloured bias, noise and converter), seeded with `seed` on [`CALIBRATION_STREAM`] (so
/// independent of a flight with the same seed), and calibrates from the readings alone.
///
/// # Errors
/// [`CalibrationError::Sensor`] for an invalid profile, [`CalibrationError::Options`] for an
/// unusable procedure, and those of [`calibrate`] (for instance too few poses).
pub fn simulate_procedure(
    profile: &SensorProfile,
    seed: u64,
    procedure: &CalibrationProcedure,
) -> Result<SimulatedCalibration, CalibrationError> {
    profile.validate("<profile>")?;
    let p = procedure;
    let positive = |x: f64| x.is_finite() && x > 0.0;
    let non_negative = |x: f64| x.is_finite() && x >= 0.0;
    let valid = positive(p.rate_hz)
        && positive(p.pose_s)
        && positive(p.level_s)
        && non_negative(p.handling_s)
        && non_negative(p.placement_sigma_deg)
        && non_negative(p.level_sigma_deg)
        && p.poses_deg.iter().flatten().all(|x| x.is_finite())
        && p.level.roll_rad.is_finite()
        && p.level.pitch_rad.is_finite();
    if !valid {
        return Err(CalibrationError::Options(
            "rate, pose and level times must be > 0, handling time and placement error ≥ 0, \
             attitudes finite"
                .into(),
        ));
    }
    let dt = 1.0 / p.rate_hz;
    let per_pose = (p.pose_s * p.rate_hz).round() as usize;
    let level_n = (p.level_s * p.rate_hz).round() as usize;
    if per_pose.max(level_n) > 10_000_000 {
        return Err(CalibrationError::Options("procedure too long".into()));
    }
    let mut sensor = TriaxialModel::new(profile.accel.clone(), seed, CALIBRATION_STREAM);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(PLACEMENT_STREAM);
    let gravity_ned = Vector3::new(0.0, 0.0, -GRAVITY_M_S2);
    let mut read_pose = |euler: Euler, n: usize, first_dt: f64| -> Vec<Vector3<f64>> {
        let f = euler.to_dcm().transpose() * gravity_ned;
        (0..n)
            .map(|k| sensor.measure(&f, if k == 0 { first_dt } else { dt }).value)
            .collect()
    };
    let mut poses = Vec::with_capacity(p.poses_deg.len());
    for (k, [roll, pitch]) in p.poses_deg.iter().enumerate() {
        let mut jitter = || crate::sensors::normal(&mut rng) * p.placement_sigma_deg;
        let (dr, dp) = (jitter(), jitter());
        let euler = Euler::from_degrees(roll + dr, pitch + dp, 0.0);
        let handling = if k == 0 { dt } else { p.handling_s + dt };
        poses.push(read_pose(euler, per_pose, handling));
    }
    let level_off_rad =
        [0, 1].map(|_| (crate::sensors::normal(&mut rng) * p.level_sigma_deg).to_radians());
    let level_euler = Euler::new(
        p.level.roll_rad + level_off_rad[0],
        p.level.pitch_rad + level_off_rad[1],
        0.0,
    );
    let level = read_pose(level_euler, level_n, p.handling_s + dt);
    let pose_refs: Vec<&[Vector3<f64>]> = poses.iter().map(Vec::as_slice).collect();
    let report = calibrate(&pose_refs, &level, p.level, &p.fit)?;
    Ok(SimulatedCalibration {
        residual: CalibrationResidual::of_profile(&report.calibration, profile),
        uncalibrated: CalibrationResidual::of_profile(&AccelCalibration::IDENTITY, profile),
        report,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn identity_applies_nothing_and_round_trips_through_toml() {
        let v = Vector3::new(1.0, -2.0, 3.0);
        assert_eq!(AccelCalibration::IDENTITY.apply(&v), v);
        let c = AccelCalibration::new(
            Vector3::new(0.1, -0.2, 0.3),
            &Matrix3::new(1.01, 0.002, 0.0, 0.002, 0.99, 0.001, 0.0, 0.001, 1.0),
        );
        let text = c.to_toml_string();
        assert!(
            text.contains("offset_m_s2") && text.starts_with('#'),
            "{text}"
        );
        assert_eq!(AccelCalibration::from_toml_str(&text, "x").unwrap(), c);
        let expect = c.matrix3() * (v - c.offset());
        assert!((c.apply(&v) - expect).norm() < 1e-15);
    }
}
