//! Pieces every filter shares: initial attitude from the first accelerometer and magnetometer
//! samples, the step length from `t_us`, the thesis's measurement functions with their analytic
//! Jacobians, and the quaternion EKF core (prediction and the sequential scalar update of
//! §4.5.2).

use nalgebra::{Matrix3, Matrix4, RowSVector, SMatrix, SVector, UnitQuaternion, Vector3, Vector4};

use crate::filter::{FilterStatus, ImuSample};
use crate::math::{quat_from_wxyz, quat_to_wxyz};

/// A step longer than this (a gap in the data) is shortened to it, s.
pub(crate) const MAX_DT_S: f64 = 0.5;

/// Smallest accelerometer norm, m/s², that still defines "down" (free fall gives nothing).
pub(crate) const MIN_ACCEL_NORM_M_S2: f64 = 0.5;

/// The step from the previous sample, s, moving `last_t_us` on to `t_us`: `None` (and
/// `last_t_us` left alone) on the first sample or when time does not advance; gaps are
/// shortened to [`MAX_DT_S`].
pub(crate) fn advance_clock(last_t_us: &mut Option<u64>, t_us: u64) -> Option<f64> {
    let prev = (*last_t_us)?;
    if t_us <= prev {
        return None;
    }
    *last_t_us = Some(t_us);
    Some(((t_us - prev) as f64 * 1e-6).min(MAX_DT_S))
}

/// Whether an IMU sample can be used (gyro and accelerometer finite); if not, the status
/// says that no correction was applied.
pub(crate) fn usable_sample(sample: &ImuSample, status: &mut FilterStatus) -> bool {
    let usable = finite3(&sample.gyro_rad_s) && finite3(&sample.accel_m_s2);
    if !usable {
        status.accel_used = false;
        status.mag_used = false;
    }
    usable
}

/// `true` when every component is finite.
pub(crate) fn finite3(v: &Vector3<f64>) -> bool {
    v.iter().all(|x| x.is_finite())
}

/// The attitude (body → NED) whose down axis is `-accel` and whose north axis is the part of
/// `mag` orthogonal to down (Gram–Schmidt, thesis eq. 4.14) turned by the magnetic
/// declination (east positive). Without a usable magnetometer the body x axis's horizontal
/// projection is taken as north, i.e. yaw 0. `None` when the accelerometer does not define
/// down.
pub(crate) fn attitude_from_vectors(
    accel_m_s2: &Vector3<f64>,
    mag: Option<&Vector3<f64>>,
    declination_rad: f64,
) -> Option<UnitQuaternion<f64>> {
    let c = measured_dcm(accel_m_s2, mag, declination_rad)?;
    Some(UnitQuaternion::from_matrix(&c))
}

/// The measured DCM (body → NED) of eq. 4.14 with its missing normalisations added: rows are
/// north, east and down expressed in body axes; with a magnetometer, magnetic north is turned
/// into true north by `declination_rad` (east positive: true heading = magnetic + declination).
pub(crate) fn measured_dcm(
    accel_m_s2: &Vector3<f64>,
    mag: Option<&Vector3<f64>>,
    declination_rad: f64,
) -> Option<Matrix3<f64>> {
    let n = accel_m_s2.norm();
    if !finite3(accel_m_s2) || n <= MIN_ACCEL_NORM_M_S2 {
        return None;
    }
    let down = -accel_m_s2 / n;
    let horizontal = |v: &Vector3<f64>| {
        let h = v - down * down.dot(v);
        let hn = h.norm();
        (hn > 1e-6 * v.norm().max(1e-300)).then(|| h / hn)
    };
    let mag_north = mag
        .filter(|m| finite3(m) && m.norm() > 0.0)
        .and_then(horizontal);
    let (north, east) = match mag_north {
        Some(mn) => {
            let me = down.cross(&mn);
            let (sd, cd) = declination_rad.sin_cos();
            (mn * cd - me * sd, mn * sd + me * cd)
        }
        None => {
            let n = horizontal(&Vector3::x()).or_else(|| horizontal(&Vector3::y()))?;
            (n, down.cross(&n))
        }
    };
    Some(Matrix3::from_rows(&[
        north.transpose(),
        east.transpose(),
        down.transpose(),
    ]))
}

/// The thesis's Ξ(e) (eqs. 4.18, 4.30 without the ½): `ė = ½ Ξ(e) ω` for a scalar-first
/// quaternion rotating body → NED.
pub(crate) fn xi(e: &Vector4<f64>) -> SMatrix<f64, 4, 3> {
    SMatrix::<f64, 4, 3>::new(
        -e[1], -e[2], -e[3], //
        e[0], -e[3], e[2], //
        e[3], e[0], -e[1], //
        -e[2], e[1], e[0],
    )
}

/// The exact transition of the quaternion over `dt` at constant body rate: `e' = M e` with
/// `M = exp(½ Ω(ω) dt) = cos(|ω|dt/2) I + sin(|ω|dt/2)/|ω| Ω(ω)`.
pub(crate) fn quat_transition(w_rad_s: &Vector3<f64>, dt_s: f64) -> Matrix4<f64> {
    let wn = w_rad_s.norm();
    let half = 0.5 * wn * dt_s;
    let (c, s) = if half < 1e-6 {
        // Series: sin(x)/|ω| with x = |ω|dt/2.
        (
            1.0 - 0.5 * half * half,
            0.5 * dt_s * (1.0 - half * half / 6.0),
        )
    } else {
        (half.cos(), half.sin() / wn)
    };
    let (p, q, r) = (w_rad_s.x * s, w_rad_s.y * s, w_rad_s.z * s);
    Matrix4::new(
        c, -p, -q, -r, //
        p, c, r, -q, //
        q, -r, c, p, //
        r, q, -p, c,
    )
}

/// Roll (eq. 4.29 first line) and its gradient with respect to `e`.
pub(crate) fn roll_of(e: &Vector4<f64>) -> (f64, RowSVector<f64, 4>) {
    let n = 2.0 * (e[0] * e[1] + e[2] * e[3]);
    let d = e[0] * e[0] - e[1] * e[1] - e[2] * e[2] + e[3] * e[3];
    let dn = RowSVector::<f64, 4>::new(e[1], e[0], e[3], e[2]) * 2.0;
    let dd = RowSVector::<f64, 4>::new(e[0], -e[1], -e[2], e[3]) * 2.0;
    let den = (n * n + d * d).max(1e-300);
    (n.atan2(d), (dn * d - dd * n) / den)
}

/// Pitch (eq. 4.29 second line, sign corrected: θ = asin 2(e0e2 − e1e3)) and its gradient.
pub(crate) fn pitch_of(e: &Vector4<f64>) -> (f64, RowSVector<f64, 4>) {
    let s = (2.0 * (e[0] * e[2] - e[1] * e[3])).clamp(-1.0, 1.0);
    let ds = RowSVector::<f64, 4>::new(e[2], -e[3], e[0], -e[1]) * 2.0;
    let c = (1.0 - s * s).max(1e-12).sqrt();
    (s.asin(), ds / c)
}

/// Yaw (eqs. 4.19 and 4.29 third line) and its gradient.
pub(crate) fn yaw_of(e: &Vector4<f64>) -> (f64, RowSVector<f64, 4>) {
    let n = 2.0 * (e[1] * e[2] + e[0] * e[3]);
    let d = e[0] * e[0] + e[1] * e[1] - e[2] * e[2] - e[3] * e[3];
    let dn = RowSVector::<f64, 4>::new(e[3], e[2], e[1], e[0]) * 2.0;
    let dd = RowSVector::<f64, 4>::new(e[0], e[1], -e[2], -e[3]) * 2.0;
    let den = (n * n + d * d).max(1e-300);
    (n.atan2(d), (dn * d - dd * n) / den)
}

/// The specific force a level-free, unaccelerated body reads, `f = Cᵀ [0, 0, −g]` (eq. 4.19
/// with the sign of specific force), and its Jacobian with respect to `e`.
pub(crate) fn gravity_specific_force(
    e: &Vector4<f64>,
    g_m_s2: f64,
) -> (Vector3<f64>, SMatrix<f64, 3, 4>) {
    let (e0, e1, e2, e3) = (e[0], e[1], e[2], e[3]);
    let k = -g_m_s2;
    let h = Vector3::new(
        k * 2.0 * (e1 * e3 - e0 * e2),
        k * 2.0 * (e2 * e3 + e0 * e1),
        k * (e0 * e0 - e1 * e1 - e2 * e2 + e3 * e3),
    );
    let j = SMatrix::<f64, 3, 4>::new(
        -e2, e3, -e0, e1, //
        e1, e0, e3, e2, //
        e0, -e1, -e2, e3,
    ) * (2.0 * k);
    (h, j)
}

/// Roll and pitch from a (compensated) specific-force vector `f` (eq. 4.24 with our signs:
/// φ = atan2(−f_y, −f_z), θ = atan2(f_x, √(f_y² + f_z²))) and their Jacobian `M_φθ` (2×3)
/// with respect to `f` (the corrected form of the thesis's M_φθ).
pub(crate) fn tilt_from_specific_force(f: &Vector3<f64>) -> (f64, f64, SMatrix<f64, 2, 3>) {
    let (fx, fy, fz) = (f.x, f.y, f.z);
    let s2 = fy * fy + fz * fz;
    let s = s2.sqrt().max(1e-300);
    let n2 = (s2 + fx * fx).max(1e-300);
    let roll = (-fy).atan2(-fz);
    let pitch = fx.atan2(s);
    let s2 = s2.max(1e-300);
    let m = SMatrix::<f64, 2, 3>::new(
        0.0,
        fz / s2,
        -fy / s2,
        s / n2,
        -fx * fy / (s * n2),
        -fx * fz / (s * n2),
    );
    (roll, pitch, m)
}

/// A tilt-compensated magnetic heading and its gradients.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Heading {
    /// ψ = atan2(−H2, H1), rad.
    pub(crate) psi_rad: f64,
    /// `M_ψ M_H12` (1×3): ∂ψ/∂[Hx, Hy, Hz].
    pub(crate) d_field: RowSVector<f64, 3>,
    /// ∂ψ/∂[φ, θ] (1×2), for the variance the tilt angles add.
    pub(crate) d_tilt: RowSVector<f64, 2>,
}

/// The tilt-compensated horizontal field (eq. 4.27, first line corrected to
/// `H1 = Hx cθ + Hy sφ sθ + Hz cφ sθ`), the heading ψ = atan2(−H2, H1) (eq. 4.28 with the
/// sign of a clockwise heading), the row `M_ψ M_H12` of its gradient with respect to the field
/// (formed first, as eq. 4.39 orders the product) and its gradient with respect to φ and θ.
pub(crate) fn heading_from_field(
    m: &Vector3<f64>,
    roll_rad: f64,
    pitch_rad: f64,
) -> Option<Heading> {
    let (sr, cr) = roll_rad.sin_cos();
    let (sp, cp) = pitch_rad.sin_cos();
    let m_h12 = SMatrix::<f64, 2, 3>::new(cp, sr * sp, cr * sp, 0.0, cr, -sr);
    let h = m_h12 * m;
    let (h1, h2) = (h[0], h[1]);
    let n2 = h1 * h1 + h2 * h2;
    if n2.is_nan() || n2 <= 1e-12 * m.norm_squared() {
        return None;
    }
    let m_psi = RowSVector::<f64, 2>::new(h2 / n2, -h1 / n2);
    // ∂H1/∂φ = sθ H2, ∂H1/∂θ = −Hx sθ + (Hy sφ + Hz cφ) cθ; ∂H2/∂φ = −Hy sφ − Hz cφ, ∂H2/∂θ = 0.
    let dh1_dphi = sp * h2;
    let dh1_dtheta = -m.x * sp + (m.y * sr + m.z * cr) * cp;
    let dh2_dphi = -m.y * sr - m.z * cr;
    let d_tilt = RowSVector::<f64, 2>::new(
        m_psi[0] * dh1_dphi + m_psi[1] * dh2_dphi,
        m_psi[0] * dh1_dtheta,
    );
    Some(Heading {
        psi_rad: (-h2).atan2(h1),
        d_field: m_psi * m_h12,
        d_tilt,
    })
}

/// F's quaternion–bias block `∂e'/∂b = −dt (½ Ξ(e) − ¼ e θᵀ)`, `θ = w dt`.
fn bias_block(e: &Vector4<f64>, w: &Vector3<f64>, dt_s: f64) -> SMatrix<f64, 4, 3> {
    let theta = w * dt_s;
    (xi(e) * 0.5 - e * theta.transpose() * 0.25) * (-dt_s)
}

/// The quaternion EKF shared by EKF-7s, mEKF-4s and mEKF-7s: `N = 4` (quaternion) or `N = 7`
/// (quaternion and three gyro biases, rad/s).
#[derive(Debug, Clone, Copy)]
pub(crate) struct QuatEkf<const N: usize> {
    /// `[e0, e1, e2, e3, (b_p, b_q, b_r)]`.
    pub(crate) x: SVector<f64, N>,
    /// Error covariance.
    pub(crate) p: SMatrix<f64, N, N>,
}

/// Process noise of [`QuatEkf::predict`], already in the filter's units.
#[derive(Debug, Clone, Copy)]
pub(crate) struct ProcessNoiseSi {
    /// Per-sample gyro variance at the reference step, (rad/s)².
    pub(crate) gyro_var: Vector3<f64>,
    /// Bias random-walk increment per reference step, (rad/s)².
    pub(crate) bias_var: Vector3<f64>,
    /// Reference step the variances are given at, s.
    pub(crate) reference_dt_s: f64,
}

impl<const N: usize> QuatEkf<N> {
    const HAS_BIAS: bool = N == 7;

    /// A filter at attitude `q`, zero bias, with diagonal initial covariance.
    pub(crate) fn new(q: &UnitQuaternion<f64>, quat_var: f64, bias_var: f64) -> Self {
        let mut x = SVector::<f64, N>::zeros();
        x.fixed_rows_mut::<4>(0)
            .copy_from(&quat_to_wxyz(q.quaternion()));
        let mut p = SMatrix::<f64, N, N>::zeros();
        for i in 0..N {
            p[(i, i)] = if i < 4 { quat_var } else { bias_var };
        }
        Self { x, p }
    }

    /// The quaternion part `[w, x, y, z]`.
    pub(crate) fn e(&self) -> Vector4<f64> {
        self.x.fixed_rows::<4>(0).into_owned()
    }

    /// The attitude, body → NED.
    pub(crate) fn attitude(&self) -> UnitQuaternion<f64> {
        UnitQuaternion::from_quaternion(quat_from_wxyz(&self.e()))
    }

    /// The gyro bias, rad/s (zero without bias states).
    pub(crate) fn bias(&self) -> Vector3<f64> {
        if Self::HAS_BIAS {
            Vector3::new(self.x[4], self.x[5], self.x[6])
        } else {
            Vector3::zeros()
        }
    }

    /// The transition matrix F of one step at rate `w` (bias already removed): the
    /// quaternion block exact, the quaternion–bias block `−dt (½ Ξ(e) − ¼ e θᵀ)` with
    /// `θ = w dt`, the derivative of `e ⊗ exp(θ/2)` to second order (error O(dt θ²)).
    /// [`QuatEkf::predict`] uses its blocks without forming it; the tests check both.
    #[cfg(test)]
    pub(crate) fn transition(&self, w: &Vector3<f64>, dt_s: f64) -> SMatrix<f64, N, N> {
        let mut f = SMatrix::<f64, N, N>::identity();
        f.fixed_view_mut::<4, 4>(0, 0)
            .copy_from(&quat_transition(w, dt_s));
        if Self::HAS_BIAS {
            f.fixed_view_mut::<4, 3>(0, 4)
                .copy_from(&bias_block(&self.e(), w, dt_s));
        }
        f
    }

    /// Prediction (eqs. 4.7–4.9): propagates the quaternion with the bias-corrected gyro and
    /// the covariance with `Q = L Q_gyro Lᵀ` (eqs. 4.30, 4.34) scaled to the step.
    ///
    /// `F P Fᵀ` is formed by blocks: with `F = [[A, B], [0, I]]` (A the 4×4 quaternion
    /// transition, B the 4×3 bias coupling), `P_ee' = (A P_ee + B P_be) Aᵀ + (A P_eb + B P_bb) Bᵀ`,
    /// `P_eb' = A P_eb + B P_bb`, `P_bb' = P_bb`: 308 multiplications instead of the 686 of two
    /// dense 7×7 products (the same idea as §4.5.1's product ordering).
    pub(crate) fn predict(&mut self, gyro_rad_s: &Vector3<f64>, dt_s: f64, q: &ProcessNoiseSi) {
        let w = gyro_rad_s - self.bias();
        let e = self.e();
        let a = quat_transition(&w, dt_s);
        // Q before the state moves: L is evaluated at the prior quaternion, like F.
        let l = xi(&e) * 0.5;
        let qg = Matrix3::from_diagonal(&q.gyro_var) * (dt_s * q.reference_dt_s);
        let q_ee = l * qg * l.transpose();
        let p_ee: Matrix4<f64> = self.p.fixed_view::<4, 4>(0, 0).into_owned();
        let new_ee = if Self::HAS_BIAS {
            let b = bias_block(&e, &w, dt_s);
            let p_eb: SMatrix<f64, 4, 3> = self.p.fixed_view::<4, 3>(0, 4).into_owned();
            let p_bb: Matrix3<f64> = self.p.fixed_view::<3, 3>(4, 4).into_owned();
            let t = a * p_ee + b * p_eb.transpose();
            let u = a * p_eb + b * p_bb;
            self.p.fixed_view_mut::<4, 3>(0, 4).copy_from(&u);
            self.p
                .fixed_view_mut::<3, 4>(4, 0)
                .copy_from(&u.transpose());
            let scale = dt_s / q.reference_dt_s;
            for i in 0..3 {
                self.p[(4 + i, 4 + i)] += q.bias_var[i] * scale;
            }
            t * a.transpose() + u * b.transpose()
        } else {
            a * p_ee * a.transpose()
        };
        self.p
            .fixed_view_mut::<4, 4>(0, 0)
            .copy_from(&(new_ee + q_ee));
        let e_new = a * e;
        self.x.fixed_rows_mut::<4>(0).copy_from(&e_new);
    }

    /// The dense prediction `F P Fᵀ + Q`, kept to check the block form against.
    #[cfg(test)]
    pub(crate) fn predict_dense(
        &mut self,
        gyro_rad_s: &Vector3<f64>,
        dt_s: f64,
        q: &ProcessNoiseSi,
    ) {
        let w = gyro_rad_s - self.bias();
        let f = self.transition(&w, dt_s);
        let e = self.e();
        let l = xi(&e) * 0.5;
        let qg = Matrix3::from_diagonal(&q.gyro_var) * (dt_s * q.reference_dt_s);
        self.p = f * self.p * f.transpose();
        let mut top = self.p.fixed_view_mut::<4, 4>(0, 0);
        top += l * qg * l.transpose();
        if Self::HAS_BIAS {
            for i in 0..3 {
                self.p[(4 + i, 4 + i)] += q.bias_var[i] * dt_s / q.reference_dt_s;
            }
        }
        let e_new = quat_transition(&w, dt_s) * e;
        self.x.fixed_rows_mut::<4>(0).copy_from(&e_new);
    }

    /// One scalar measurement update (eqs. 4.40–4.42) with the innovation `z − h(x)` already
    /// formed and `h` the measurement's gradient. `false` (and nothing changed) when the
    /// innovation variance is not positive or the numbers are not finite.
    pub(crate) fn update_scalar(
        &mut self,
        innovation: f64,
        h: &RowSVector<f64, N>,
        r: f64,
    ) -> bool {
        // Every measurement here depends on the quaternion only, so `P Hᵀ` needs only P's first
        // four columns.
        let pht: SVector<f64, N> = if h.columns_range(4..).iter().all(|v| *v == 0.0) {
            self.p.fixed_columns::<4>(0) * h.fixed_columns::<4>(0).transpose()
        } else {
            self.p * h.transpose()
        };
        let s = (h * pht)[0] + r;
        if !s.is_finite() || s <= 0.0 || !innovation.is_finite() {
            return false;
        }
        let k = pht / s;
        self.x += k * innovation;
        self.p -= k * pht.transpose();
        true
    }

    /// Puts the quaternion back on the unit sphere and symmetrises P.
    pub(crate) fn normalise(&mut self) {
        let mut e = self.x.fixed_rows_mut::<4>(0);
        let n = e.norm();
        if n > 0.0 && n.is_finite() {
            e /= n;
        }
        self.p = (self.p + self.p.transpose()) * 0.5;
    }

    /// Finite state and covariance with a sane trace.
    pub(crate) fn healthy(&self) -> bool {
        self.x.iter().all(|v| v.is_finite())
            && self.p.iter().all(|v| v.is_finite())
            && self.p.trace() < 1e6
            && (0..N).all(|i| self.p[(i, i)] >= -1e-9)
    }

    /// The quaternion gradient `g` (1×4) widened to the state (zeros for the biases).
    pub(crate) fn widen(g: &RowSVector<f64, 4>) -> RowSVector<f64, N> {
        let mut h = RowSVector::<f64, N>::zeros();
        h.fixed_columns_mut::<4>(0).copy_from(g);
        h
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::{Euler, GRAVITY_M_S2, quaternion_to_euler};

    fn sample_quats() -> Vec<Vector4<f64>> {
        [
            (10.0, 20.0, 30.0),
            (-170.0, 60.0, -120.0),
            (45.0, -50.0, 179.0),
            (178.0, 3.0, 95.0),
        ]
        .iter()
        .map(|&(r, p, y)| quat_to_wxyz(Euler::from_degrees(r, p, y).to_quaternion().quaternion()))
        .collect()
    }

    fn numeric_grad4(f: impl Fn(&Vector4<f64>) -> f64, e: &Vector4<f64>) -> RowSVector<f64, 4> {
        let mut g = RowSVector::<f64, 4>::zeros();
        for i in 0..4 {
            let h = 1e-7;
            let mut a = *e;
            let mut b = *e;
            a[i] += h;
            b[i] -= h;
            g[i] = crate::math::wrap_pi(f(&a) - f(&b)) / (2.0 * h);
        }
        g
    }

    #[test]
    fn euler_measurements_match_conventions_and_numeric_jacobians() {
        for e in sample_quats() {
            let q = UnitQuaternion::from_quaternion(quat_from_wxyz(&e));
            let eu = quaternion_to_euler(&q);
            let (r, jr) = roll_of(&e);
            let (p, jp) = pitch_of(&e);
            let (y, jy) = yaw_of(&e);
            assert!((r - eu.roll_rad).abs() < 1e-9);
            assert!((p - eu.pitch_rad).abs() < 1e-9);
            assert!(crate::math::wrap_pi(y - eu.yaw_rad).abs() < 1e-9);
            assert!((jr - numeric_grad4(|x| roll_of(x).0, &e)).norm() < 1e-6);
            assert!((jp - numeric_grad4(|x| pitch_of(x).0, &e)).norm() < 1e-6);
            assert!((jy - numeric_grad4(|x| yaw_of(x).0, &e)).norm() < 1e-6);
        }
    }

    #[test]
    fn gravity_projection_matches_convention_and_jacobian() {
        for e in sample_quats() {
            let q = UnitQuaternion::from_quaternion(quat_from_wxyz(&e));
            let (h, j) = gravity_specific_force(&e, GRAVITY_M_S2);
            let want = q.inverse() * Vector3::new(0.0, 0.0, -GRAVITY_M_S2);
            assert!((h - want).norm() < 1e-9);
            for row in 0..3 {
                let num = numeric_grad4(|x| gravity_specific_force(x, GRAVITY_M_S2).0[row], &e);
                assert!((j.row(row) - num).norm() < 1e-5, "row {row}");
            }
        }
    }

    #[test]
    fn tilt_and_heading_invert_the_forward_model() {
        let field_ned = Vector3::new(20.0, -2.0, 43.0);
        for e in sample_quats() {
            let q = UnitQuaternion::from_quaternion(quat_from_wxyz(&e));
            let eu = quaternion_to_euler(&q);
            let f = q.inverse() * Vector3::new(0.0, 0.0, -GRAVITY_M_S2);
            let (r, p, m) = tilt_from_specific_force(&f);
            assert!(crate::math::wrap_pi(r - eu.roll_rad).abs() < 1e-9);
            assert!((p - eu.pitch_rad).abs() < 1e-9);
            // Numeric M_φθ.
            for col in 0..3 {
                let h = 1e-6;
                let (mut a, mut b) = (f, f);
                a[col] += h;
                b[col] -= h;
                let (ra, pa, _) = tilt_from_specific_force(&a);
                let (rb, pb, _) = tilt_from_specific_force(&b);
                assert!((crate::math::wrap_pi(ra - rb) / (2.0 * h) - m[(0, col)]).abs() < 1e-6);
                assert!(((pa - pb) / (2.0 * h) - m[(1, col)]).abs() < 1e-6);
            }
            let mb = q.inverse() * field_ned;
            let hd = heading_from_field(&mb, eu.roll_rad, eu.pitch_rad).unwrap();
            let decl = field_ned.y.atan2(field_ned.x);
            assert!(crate::math::wrap_pi(hd.psi_rad - (eu.yaw_rad - decl)).abs() < 1e-9);
            let psi =
                |m: &Vector3<f64>, r: f64, p: f64| heading_from_field(m, r, p).unwrap().psi_rad;
            let h = 1e-6;
            for col in 0..3 {
                let (mut a, mut b) = (mb, mb);
                a[col] += h;
                b[col] -= h;
                let num = crate::math::wrap_pi(
                    psi(&a, eu.roll_rad, eu.pitch_rad) - psi(&b, eu.roll_rad, eu.pitch_rad),
                ) / (2.0 * h);
                assert!((num - hd.d_field[col]).abs() < 1e-6);
            }
            let num_phi = crate::math::wrap_pi(
                psi(&mb, eu.roll_rad + h, eu.pitch_rad) - psi(&mb, eu.roll_rad - h, eu.pitch_rad),
            ) / (2.0 * h);
            let num_theta = crate::math::wrap_pi(
                psi(&mb, eu.roll_rad, eu.pitch_rad + h) - psi(&mb, eu.roll_rad, eu.pitch_rad - h),
            ) / (2.0 * h);
            assert!(
                (num_phi - hd.d_tilt[0]).abs() < 1e-6,
                "{num_phi} vs {}",
                hd.d_tilt[0]
            );
            assert!(
                (num_theta - hd.d_tilt[1]).abs() < 1e-6,
                "{num_theta} vs {}",
                hd.d_tilt[1]
            );
        }
    }

    #[test]
    fn transition_matches_numeric_jacobian_of_the_propagation() {
        let q = Euler::from_degrees(20.0, -30.0, 100.0).to_quaternion();
        let mut ekf = QuatEkf::<7>::new(&q, 1e-3, 1e-4);
        ekf.x[4] = 0.01;
        ekf.x[5] = -0.02;
        ekf.x[6] = 0.03;
        let gyro = Vector3::new(0.4, -0.3, 0.8);
        let dt = 0.01;
        let prop = |x: &SVector<f64, 7>| {
            let e = x.fixed_rows::<4>(0).into_owned();
            let b = Vector3::new(x[4], x[5], x[6]);
            let mut out = *x;
            out.fixed_rows_mut::<4>(0)
                .copy_from(&(quat_transition(&(gyro - b), dt) * e));
            out
        };
        let f = ekf.transition(&(gyro - ekf.bias()), dt);
        for col in 0..7 {
            let h = 1e-7;
            let (mut a, mut b) = (ekf.x, ekf.x);
            a[col] += h;
            b[col] -= h;
            let num = (prop(&a) - prop(&b)) / (2.0 * h);
            // The bias block is second order in θ = ω dt; its error is O(dt θ²) ≈ 1e-6 here,
            // where the first-order −dt ½ Ξ(e) alone would be off by dt θ / 4 ≈ 2.5e-5.
            assert!((f.column(col) - num).norm() < 1e-5, "column {col}");
        }
        // The exact transition is the quaternion exponential.
        let e1 = quat_transition(&gyro, dt) * quat_to_wxyz(q.quaternion());
        let want = q * UnitQuaternion::from_scaled_axis(gyro * dt);
        assert!((e1 - quat_to_wxyz(want.quaternion())).norm() < 1e-12);
    }

    #[test]
    fn block_prediction_equals_the_dense_one() {
        let q = Euler::from_degrees(20.0, -30.0, 100.0).to_quaternion();
        let noise = ProcessNoiseSi {
            gyro_var: Vector3::new(1e-4, 2e-4, 3e-4),
            bias_var: Vector3::new(1e-8, 2e-8, 3e-8),
            reference_dt_s: 0.02,
        };
        let mut a = QuatEkf::<7>::new(&q, 1e-3, 1e-4);
        // A full, correlated covariance.
        for i in 0..7 {
            for j in 0..7 {
                a.p[(i, j)] += 1e-5 * ((i * 7 + j) as f64).sin() * ((j * 7 + i) as f64).sin();
            }
        }
        a.x[5] = 0.01;
        let mut b = a;
        let gyro = Vector3::new(0.5, -0.2, 0.9);
        a.predict(&gyro, 0.01, &noise);
        b.predict_dense(&gyro, 0.01, &noise);
        assert!((a.p - b.p).norm() < 1e-15, "{}", (a.p - b.p).norm());
        assert!((a.x - b.x).norm() < 1e-15);
        let mut c = QuatEkf::<4>::new(&q, 1e-3, 0.0);
        let mut d = c;
        c.predict(&gyro, 0.01, &noise);
        d.predict_dense(&gyro, 0.01, &noise);
        assert!((c.p - d.p).norm() < 1e-15);
    }

    #[test]
    fn measured_dcm_is_a_rotation_and_recovers_the_attitude() {
        let q = Euler::from_degrees(-40.0, 25.0, 140.0).to_quaternion();
        let f = q.inverse() * Vector3::new(0.0, 0.0, -GRAVITY_M_S2);
        let field = Vector3::new(21.0, 0.0, 40.0);
        let m = q.inverse() * field;
        let est = attitude_from_vectors(&f, Some(&m), 0.0).unwrap();
        assert!(est.angle_to(&q) < 1e-9);
        // A field 20° east of north with declination +20° gives the same attitude.
        let decl = 20f64.to_radians();
        let field_d = nalgebra::Rotation3::from_axis_angle(&Vector3::z_axis(), decl) * field;
        let est = attitude_from_vectors(&f, Some(&(q.inverse() * field_d)), decl).unwrap();
        assert!(est.angle_to(&q) < 1e-9);
        let c = measured_dcm(&f, None, 0.0).unwrap();
        assert!((c * c.transpose() - Matrix3::identity()).norm() < 1e-12);
        assert!((c.determinant() - 1.0).abs() < 1e-12);
        assert!(measured_dcm(&Vector3::zeros(), None, 0.0).is_none());
    }
}
