//! Frames, rotations and kinematics: the one convention every other module uses.
//!
//! - Earth frame **NED** (x north, y east, z down); body frame **FRD** (x forward, y right,
//!   z down).
//! - Euler angles **ZYX**: yaw ψ about z, then pitch θ about the new y, then roll φ about the
//!   new x (thesis §2.2).
//! - Quaternions are **Hamilton, scalar first** (`[w, x, y, z]`), and the attitude quaternion
//!   `q` **rotates body vectors into NED**: `v_ned = q * v_body` (nalgebra's
//!   `UnitQuaternion` is Hamilton, so `q * v` is exactly this). The DCM `C = R(q)` is the
//!   same rotation as a matrix, `v_ned = C v_body` (thesis eqs. 2.10–2.11 give `Cᵀ`, the
//!   NED→body matrix; see `estimator/README.md`).
//! - Accelerometers measure **specific force** `f = a − g` in body axes, with `g = [0, 0, +g]`
//!   in NED: a level vehicle at rest reads `f = [0, 0, −g]`.

use nalgebra::{Matrix3, Matrix4, Quaternion, UnitQuaternion, Vector3, Vector4};

/// Standard gravity, m/s².
pub const GRAVITY_M_S2: f64 = 9.80665;

/// ZYX Euler angles in radians.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Euler {
    /// Roll φ, rad, about body x.
    pub roll_rad: f64,
    /// Pitch θ, rad, about body y.
    pub pitch_rad: f64,
    /// Yaw ψ, rad, about NED z (heading from north, clockwise seen from above).
    pub yaw_rad: f64,
}

impl Euler {
    /// Euler angles from radians.
    pub fn new(roll_rad: f64, pitch_rad: f64, yaw_rad: f64) -> Self {
        Self {
            roll_rad,
            pitch_rad,
            yaw_rad,
        }
    }

    /// Euler angles from degrees.
    pub fn from_degrees(roll_deg: f64, pitch_deg: f64, yaw_deg: f64) -> Self {
        Self::new(
            roll_deg.to_radians(),
            pitch_deg.to_radians(),
            yaw_deg.to_radians(),
        )
    }

    /// The attitude quaternion (body → NED), thesis eqs. 2.6–2.9.
    pub fn to_quaternion(self) -> UnitQuaternion<f64> {
        let (sr, cr) = (0.5 * self.roll_rad).sin_cos();
        let (sp, cp) = (0.5 * self.pitch_rad).sin_cos();
        let (sy, cy) = (0.5 * self.yaw_rad).sin_cos();
        UnitQuaternion::new_unchecked(Quaternion::new(
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ))
    }

    /// The DCM rotating body vectors into NED (the transpose of thesis eq. 2.10).
    pub fn to_dcm(self) -> Matrix3<f64> {
        let (sr, cr) = self.roll_rad.sin_cos();
        let (sp, cp) = self.pitch_rad.sin_cos();
        let (sy, cy) = self.yaw_rad.sin_cos();
        Matrix3::new(
            cp * cy,
            sr * sp * cy - cr * sy,
            cr * sp * cy + sr * sy,
            cp * sy,
            sr * sp * sy + cr * cy,
            cr * sp * sy - sr * cy,
            -sp,
            sr * cp,
            cr * cp,
        )
    }

    /// Each angle in degrees, `[roll, pitch, yaw]`.
    pub fn to_degrees(self) -> [f64; 3] {
        [
            self.roll_rad.to_degrees(),
            self.pitch_rad.to_degrees(),
            self.yaw_rad.to_degrees(),
        ]
    }
}

/// ZYX Euler angles of an attitude quaternion (body → NED). Yaw in (−π, π]; at pitch ±90°
/// roll and yaw are not separable and roll is reported as 0.
pub fn quaternion_to_euler(q: &UnitQuaternion<f64>) -> Euler {
    let (w, x, y, z) = (q.w, q.i, q.j, q.k);
    let sin_pitch = (2.0 * (w * y - x * z)).clamp(-1.0, 1.0);
    let pitch_rad = sin_pitch.asin();
    if sin_pitch.abs() > 1.0 - 1e-12 {
        // Gimbal lock: put everything into yaw.
        let yaw_rad = -2.0 * x.atan2(w) * sin_pitch.signum();
        return Euler::new(0.0, pitch_rad, wrap_pi(yaw_rad));
    }
    let roll_rad = (2.0 * (w * x + y * z)).atan2(1.0 - 2.0 * (x * x + y * y));
    let yaw_rad = (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z));
    Euler::new(roll_rad, pitch_rad, yaw_rad)
}

/// The DCM (body → NED) of a quaternion, thesis eq. 2.11 transposed.
pub fn quaternion_to_dcm(q: &UnitQuaternion<f64>) -> Matrix3<f64> {
    q.to_rotation_matrix().into_inner()
}

/// Euler-angle rates from body rates `[p, q, r]` (rad/s), thesis eq. 2.17. Singular at
/// pitch ±90°.
pub fn euler_rates(e: Euler, body_rate_rad_s: &Vector3<f64>) -> Vector3<f64> {
    let (sr, cr) = e.roll_rad.sin_cos();
    let (sp, cp) = e.pitch_rad.sin_cos();
    let tp = sp / cp;
    let (p, q, r) = (body_rate_rad_s.x, body_rate_rad_s.y, body_rate_rad_s.z);
    Vector3::new(
        p + (q * sr + r * cr) * tp,
        q * cr - r * sr,
        (q * sr + r * cr) / cp,
    )
}

/// The 4×4 matrix Ω(p, q, r) of quaternion kinematics `ė = ½ Ω e` (thesis eq. 2.18), for a
/// scalar-first quaternion `e = [w, x, y, z]` rotating body → NED.
pub fn omega_matrix(body_rate_rad_s: &Vector3<f64>) -> Matrix4<f64> {
    let (p, q, r) = (body_rate_rad_s.x, body_rate_rad_s.y, body_rate_rad_s.z);
    Matrix4::new(
        0.0, -p, -q, -r, //
        p, 0.0, r, -q, //
        q, -r, 0.0, p, //
        r, q, -p, 0.0,
    )
}

/// The scalar-first vector `[w, x, y, z]` of a quaternion. (nalgebra stores `[x, y, z, w]`
/// in `coords`: never use `coords` where the thesis's `e` vector is meant.)
pub fn quat_to_wxyz(q: &Quaternion<f64>) -> Vector4<f64> {
    Vector4::new(q.w, q.i, q.j, q.k)
}

/// The quaternion of a scalar-first vector `[w, x, y, z]`.
pub fn quat_from_wxyz(e: &Vector4<f64>) -> Quaternion<f64> {
    Quaternion::new(e[0], e[1], e[2], e[3])
}

/// Skew-symmetric matrix with `skew(a) b = a × b`.
pub fn skew(a: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -a.z, a.y, a.z, 0.0, -a.x, -a.y, a.x, 0.0)
}

/// Wraps an angle into (−π, π].
pub fn wrap_pi(angle_rad: f64) -> f64 {
    let two_pi = std::f64::consts::TAU;
    let mut a = angle_rad % two_pi;
    if a <= -std::f64::consts::PI {
        a += two_pi;
    } else if a > std::f64::consts::PI {
        a -= two_pi;
    }
    a
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() < tol
    }

    #[test]
    fn euler_quaternion_dcm_agree() {
        for &(r, p, y) in &[
            (10.0, 20.0, 30.0),
            (-170.0, 80.0, -120.0),
            (45.0, -60.0, 179.0),
            (0.0, 0.0, 0.0),
        ] {
            let e = Euler::from_degrees(r, p, y);
            let q = e.to_quaternion();
            assert!(close(q.norm(), 1.0, 1e-12));
            let c = e.to_dcm();
            assert!((quaternion_to_dcm(&q) - c).norm() < 1e-12);
            let back = quaternion_to_euler(&q);
            assert!(close(back.roll_rad, e.roll_rad, 1e-9), "{back:?} vs {e:?}");
            assert!(close(back.pitch_rad, e.pitch_rad, 1e-9));
            assert!(close(wrap_pi(back.yaw_rad - e.yaw_rad), 0.0, 1e-9));
            // nalgebra's own ZYX composition is the same rotation.
            let na = UnitQuaternion::from_euler_angles(e.roll_rad, e.pitch_rad, e.yaw_rad);
            assert!(q.angle_to(&na) < 1e-12);
        }
    }

    #[test]
    fn body_forward_at_yaw_90_points_east() {
        let q = Euler::from_degrees(0.0, 0.0, 90.0).to_quaternion();
        let v = q * Vector3::x();
        assert!((v - Vector3::y()).norm() < 1e-12);
        // Nose up 30°: body x has a negative down component.
        let q = Euler::from_degrees(0.0, 30.0, 0.0).to_quaternion();
        assert!((q * Vector3::x()).z < -0.49);
    }

    #[test]
    fn level_at_rest_reads_minus_g() {
        let q = Euler::from_degrees(0.0, 0.0, 57.0).to_quaternion();
        let g_ned = Vector3::new(0.0, 0.0, GRAVITY_M_S2);
        let f_body = q.inverse() * (Vector3::zeros() - g_ned);
        assert!((f_body - Vector3::new(0.0, 0.0, -GRAVITY_M_S2)).norm() < 1e-12);
    }

    #[test]
    fn quaternion_kinematics_match_integration() {
        let w = Vector3::new(0.3, -0.2, 0.5);
        let dt = 1e-4;
        let q0 = Euler::from_degrees(5.0, 10.0, 20.0).to_quaternion();
        let mut e = quat_to_wxyz(&q0);
        for _ in 0..10_000 {
            e += 0.5 * omega_matrix(&w) * e * dt;
        }
        let q1 = UnitQuaternion::from_quaternion(quat_from_wxyz(&e));
        let exact = q0 * UnitQuaternion::from_scaled_axis(w * 1.0);
        assert!(q1.angle_to(&exact) < 1e-4);
    }

    #[test]
    fn euler_rates_match_finite_difference() {
        let e = Euler::from_degrees(20.0, -15.0, 40.0);
        let w = Vector3::new(0.1, 0.2, -0.3);
        let dt = 1e-6;
        let q1 = e.to_quaternion() * UnitQuaternion::from_scaled_axis(w * dt);
        let e1 = quaternion_to_euler(&q1);
        let num = Vector3::new(
            (e1.roll_rad - e.roll_rad) / dt,
            (e1.pitch_rad - e.pitch_rad) / dt,
            (e1.yaw_rad - e.yaw_rad) / dt,
        );
        assert!((num - euler_rates(e, &w)).norm() < 1e-4);
    }
}
