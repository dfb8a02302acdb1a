//! The airframe: Aerosonde parameters (Beard & McLain, *Small Unmanned Aircraft*, 2012,
//! Appendix E / ch. 4), its forces and moments, and the 6-DOF rigid-body equations of a flat,
//! non-rotating Earth (thesis eqs. 2.19–2.22 after Stevens & Lewis, with the signs of 2.20
//! corrected and the product of inertia `Jxz` kept in 2.21).

use nalgebra::{Matrix3, SVector, UnitQuaternion, Vector3};

use super::SimError;
use super::environment::RHO_KG_M3;
use crate::math::{self, GRAVITY_M_S2};

/// Mass, geometry and aerodynamic coefficients of a fixed-wing aircraft in the Beard &
/// McLain model. Angles in radians, coefficients per radian.
#[derive(Debug, Clone, PartialEq)]
#[allow(missing_docs)] // The coefficient names are the book's; each is documented as a group.
pub struct AircraftParams {
    /// Mass, kg.
    pub mass_kg: f64,
    /// Moments and product of inertia, kg m².
    pub jx: f64,
    pub jy: f64,
    pub jz: f64,
    pub jxz: f64,
    /// Wing area m², span m, mean chord m, propeller disc area m².
    pub s_wing_m2: f64,
    pub span_m: f64,
    pub chord_m: f64,
    pub s_prop_m2: f64,
    /// Motor constant (exit speed at full throttle, m/s), propeller torque constants.
    pub k_motor: f64,
    pub k_tp: f64,
    pub k_omega: f64,
    /// Oswald efficiency, stall blending sharpness and angle.
    pub e: f64,
    pub stall_m: f64,
    pub alpha0: f64,
    /// Longitudinal coefficients.
    pub c_l_0: f64,
    pub c_l_alpha: f64,
    pub c_l_q: f64,
    pub c_l_delta_e: f64,
    pub c_d_p: f64,
    pub c_d_q: f64,
    pub c_d_delta_e: f64,
    pub c_m_0: f64,
    pub c_m_alpha: f64,
    pub c_m_q: f64,
    pub c_m_delta_e: f64,
    /// Lateral coefficients.
    pub c_y_0: f64,
    pub c_y_beta: f64,
    pub c_y_p: f64,
    pub c_y_r: f64,
    pub c_y_delta_a: f64,
    pub c_y_delta_r: f64,
    pub c_ell_0: f64,
    pub c_ell_beta: f64,
    pub c_ell_p: f64,
    pub c_ell_r: f64,
    pub c_ell_delta_a: f64,
    pub c_ell_delta_r: f64,
    pub c_n_0: f64,
    pub c_n_beta: f64,
    pub c_n_p: f64,
    pub c_n_r: f64,
    pub c_n_delta_a: f64,
    pub c_n_delta_r: f64,
    /// Propeller efficiency coefficient.
    pub c_prop: f64,
}

impl AircraftParams {
    /// The Aerosonde UAV of Beard & McLain (2012), first-edition values. The book's air
    /// density (1.2682) is replaced by the thesis's 1.225 so that the airspeed sensor's
    /// eq. 2.26 reads the simulated airspeed exactly.
    pub fn aerosonde() -> Self {
        Self {
            mass_kg: 13.5,
            jx: 0.8244,
            jy: 1.135,
            jz: 1.759,
            jxz: 0.1204,
            s_wing_m2: 0.55,
            span_m: 2.8956,
            chord_m: 0.18994,
            s_prop_m2: 0.2027,
            k_motor: 80.0,
            k_tp: 0.0,
            k_omega: 0.0,
            e: 0.9,
            stall_m: 50.0,
            alpha0: 0.4712,
            c_l_0: 0.28,
            c_l_alpha: 3.45,
            c_l_q: 0.0,
            c_l_delta_e: -0.36,
            c_d_p: 0.0437,
            c_d_q: 0.0,
            c_d_delta_e: 0.0,
            c_m_0: -0.02338,
            c_m_alpha: -0.38,
            c_m_q: -3.6,
            c_m_delta_e: -0.5,
            c_y_0: 0.0,
            c_y_beta: -0.98,
            c_y_p: 0.0,
            c_y_r: 0.0,
            c_y_delta_a: 0.0,
            c_y_delta_r: -0.17,
            c_ell_0: 0.0,
            c_ell_beta: -0.12,
            c_ell_p: -0.26,
            c_ell_r: 0.14,
            c_ell_delta_a: 0.08,
            c_ell_delta_r: 0.105,
            c_n_0: 0.0,
            c_n_beta: 0.25,
            c_n_p: 0.022,
            c_n_r: -0.35,
            c_n_delta_a: 0.06,
            c_n_delta_r: -0.032,
            c_prop: 1.0,
        }
    }

    /// The inertia matrix (FRD body axes).
    pub fn inertia(&self) -> Matrix3<f64> {
        Matrix3::new(
            self.jx, 0.0, -self.jxz, 0.0, self.jy, 0.0, -self.jxz, 0.0, self.jz,
        )
    }
}

/// The rigid body's state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RigidBodyState {
    /// Position from the site's origin, NED, m.
    pub pos_ned_m: Vector3<f64>,
    /// Velocity relative to the ground in body axes (U, V, W), m/s.
    pub vel_body_m_s: Vector3<f64>,
    /// Attitude, body → NED.
    pub attitude: UnitQuaternion<f64>,
    /// Body rates (p, q, r), rad/s.
    pub rate_body_rad_s: Vector3<f64>,
}

/// Control-surface deflections and throttle as the airframe feels them.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Surfaces {
    /// Elevator δe, rad; positive is trailing edge down (nose-down moment).
    pub elevator_rad: f64,
    /// Aileron δa, rad; positive rolls right.
    pub aileron_rad: f64,
    /// Rudder δr, rad; positive yaws left (the book's sign).
    pub rudder_rad: f64,
    /// Throttle δt, 0..=1.
    pub throttle: f64,
}

/// Air-relative quantities.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct AirState {
    /// True airspeed, m/s.
    pub airspeed_m_s: f64,
    /// Angle of attack, rad.
    pub alpha_rad: f64,
    /// Sideslip, rad.
    pub beta_rad: f64,
}

/// The time derivative of a state and what the accelerometer would feel in it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Derivative {
    pub(crate) dx: SVector<f64, 13>,
    pub(crate) specific_force_body_m_s2: Vector3<f64>,
    pub(crate) air: AirState,
}

pub(crate) fn pack(s: &RigidBodyState) -> SVector<f64, 13> {
    let e = math::quat_to_wxyz(s.attitude.quaternion());
    let mut x = SVector::<f64, 13>::zeros();
    x.fixed_rows_mut::<3>(0).copy_from(&s.pos_ned_m);
    x.fixed_rows_mut::<3>(3).copy_from(&s.vel_body_m_s);
    x.fixed_rows_mut::<4>(6).copy_from(&e);
    x.fixed_rows_mut::<3>(10).copy_from(&s.rate_body_rad_s);
    x
}

pub(crate) fn unpack(x: &SVector<f64, 13>) -> RigidBodyState {
    let e = x.fixed_rows::<4>(6).into_owned();
    RigidBodyState {
        pos_ned_m: x.fixed_rows::<3>(0).into_owned(),
        vel_body_m_s: x.fixed_rows::<3>(3).into_owned(),
        attitude: UnitQuaternion::from_quaternion(math::quat_from_wxyz(&e)),
        rate_body_rad_s: x.fixed_rows::<3>(10).into_owned(),
    }
}

/// Aerodynamic and propulsive force (N) and moment (N m) in body axes.
pub(crate) fn forces_moments(
    p: &AircraftParams,
    s: &RigidBodyState,
    u: &Surfaces,
    wind_ned_m_s: &Vector3<f64>,
) -> (Vector3<f64>, Vector3<f64>, AirState) {
    let vr = s.vel_body_m_s - s.attitude.inverse() * wind_ned_m_s;
    let va = vr.norm();
    let air = if va > 1e-6 {
        AirState {
            airspeed_m_s: va,
            alpha_rad: vr.z.atan2(vr.x),
            beta_rad: (vr.y / va).clamp(-1.0, 1.0).asin(),
        }
    } else {
        AirState::default()
    };
    let (alpha, beta) = (air.alpha_rad, air.beta_rad);
    let (pr, qr, rr) = (
        s.rate_body_rad_s.x,
        s.rate_body_rad_s.y,
        s.rate_body_rad_s.z,
    );
    let qbar_s = 0.5 * RHO_KG_M3 * va * va * p.s_wing_m2;
    // Non-dimensional rates; zero at zero airspeed.
    let (b2v, c2v) = if va > 1e-3 {
        (p.span_m / (2.0 * va), p.chord_m / (2.0 * va))
    } else {
        (0.0, 0.0)
    };
    // Lift and drag with the book's stall blending (eqs. 4.9–4.11).
    let em = (-p.stall_m * (alpha - p.alpha0)).exp();
    let ep = (p.stall_m * (alpha + p.alpha0)).exp();
    let sigma = (1.0 + em + ep) / ((1.0 + em) * (1.0 + ep));
    let cl_lin = p.c_l_0 + p.c_l_alpha * alpha;
    let cl_alpha =
        (1.0 - sigma) * cl_lin + sigma * 2.0 * alpha.signum() * alpha.sin().powi(2) * alpha.cos();
    let ar = p.span_m * p.span_m / p.s_wing_m2;
    let cd_alpha = p.c_d_p + cl_lin * cl_lin / (std::f64::consts::PI * p.e * ar);
    let lift = qbar_s * (cl_alpha + p.c_l_q * c2v * qr + p.c_l_delta_e * u.elevator_rad);
    let drag = qbar_s * (cd_alpha + p.c_d_q * c2v * qr + p.c_d_delta_e * u.elevator_rad);
    let (sa, ca) = alpha.sin_cos();
    let fx_aero = -ca * drag + sa * lift;
    let fz_aero = -sa * drag - ca * lift;
    let fy = qbar_s
        * (p.c_y_0
            + p.c_y_beta * beta
            + p.c_y_p * b2v * pr
            + p.c_y_r * b2v * rr
            + p.c_y_delta_a * u.aileron_rad
            + p.c_y_delta_r * u.rudder_rad);
    let thrust =
        0.5 * RHO_KG_M3 * p.s_prop_m2 * p.c_prop * ((p.k_motor * u.throttle).powi(2) - va * va);
    let ell = qbar_s
        * p.span_m
        * (p.c_ell_0
            + p.c_ell_beta * beta
            + p.c_ell_p * b2v * pr
            + p.c_ell_r * b2v * rr
            + p.c_ell_delta_a * u.aileron_rad
            + p.c_ell_delta_r * u.rudder_rad)
        - p.k_tp * (p.k_omega * u.throttle).powi(2);
    let m = qbar_s
        * p.chord_m
        * (p.c_m_0 + p.c_m_alpha * alpha + p.c_m_q * c2v * qr + p.c_m_delta_e * u.elevator_rad);
    let n = qbar_s
        * p.span_m
        * (p.c_n_0
            + p.c_n_beta * beta
            + p.c_n_p * b2v * pr
            + p.c_n_r * b2v * rr
            + p.c_n_delta_a * u.aileron_rad
            + p.c_n_delta_r * u.rudder_rad);
    (
        Vector3::new(fx_aero + thrust, fy, fz_aero),
        Vector3::new(ell, m, n),
        air,
    )
}

/// The 6-DOF equations of motion (flat, non-rotating Earth):
/// `ṗ = C v`, `v̇ = f + Cᵀ g − ω × v` (2.19, with `f = F/m` the specific force),
/// `ė = ½ Ω(ω) e` (2.18), `ω̇ = J⁻¹ (M − ω × J ω)` (2.21).
pub(crate) fn derivative(
    p: &AircraftParams,
    j_inv: &Matrix3<f64>,
    x: &SVector<f64, 13>,
    u: &Surfaces,
    wind_ned_m_s: &Vector3<f64>,
) -> Derivative {
    let s = unpack(x);
    let (force, moment, air) = forces_moments(p, &s, u, wind_ned_m_s);
    let f = force / p.mass_kg;
    let g_body = s.attitude.inverse() * Vector3::new(0.0, 0.0, GRAVITY_M_S2);
    let w = s.rate_body_rad_s;
    let v = s.vel_body_m_s;
    let e = x.fixed_rows::<4>(6).into_owned();
    let mut dx = SVector::<f64, 13>::zeros();
    dx.fixed_rows_mut::<3>(0).copy_from(&(s.attitude * v));
    dx.fixed_rows_mut::<3>(3)
        .copy_from(&(f + g_body - w.cross(&v)));
    dx.fixed_rows_mut::<4>(6)
        .copy_from(&(0.5 * math::omega_matrix(&w) * e));
    let jw = p.inertia() * w;
    dx.fixed_rows_mut::<3>(10)
        .copy_from(&(j_inv * (moment - w.cross(&jw))));
    Derivative {
        dx,
        specific_force_body_m_s2: f,
        air,
    }
}

/// Trim for wings-level, straight flight at constant altitude.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Trim {
    /// Airspeed the trim is for, m/s.
    pub airspeed_m_s: f64,
    /// Angle of attack (= pitch, level flight), rad.
    pub alpha_rad: f64,
    /// Elevator, rad.
    pub elevator_rad: f64,
    /// Throttle, 0..=1.
    pub throttle: f64,
}

/// Solves for straight, level flight at `airspeed_m_s` (no wind): the α, δe and δt that
/// null U̇, Ẇ and q̇ (Newton's method with a numerical Jacobian).
///
/// # Errors
/// [`SimError::Trim`] when no trim within the controls' limits exists.
pub fn trim_level(p: &AircraftParams, airspeed_m_s: f64) -> Result<Trim, SimError> {
    let j_inv = p.inertia().try_inverse().ok_or(SimError::Trim {
        airspeed_m_s,
        reason: "singular inertia matrix",
    })?;
    let residual = |z: &Vector3<f64>| -> Vector3<f64> {
        let (alpha, de, dt) = (z.x, z.y, z.z);
        let s = RigidBodyState {
            pos_ned_m: Vector3::zeros(),
            vel_body_m_s: Vector3::new(airspeed_m_s * alpha.cos(), 0.0, airspeed_m_s * alpha.sin()),
            attitude: UnitQuaternion::from_euler_angles(0.0, alpha, 0.0),
            rate_body_rad_s: Vector3::zeros(),
        };
        let u = Surfaces {
            elevator_rad: de,
            aileron_rad: 0.0,
            rudder_rad: 0.0,
            throttle: dt,
        };
        let d = derivative(p, &j_inv, &pack(&s), &u, &Vector3::zeros());
        Vector3::new(d.dx[3], d.dx[5], d.dx[11])
    };
    let mut z = Vector3::new(0.05, 0.0, 0.5);
    for _ in 0..50 {
        let r = residual(&z);
        if r.norm() < 1e-10 {
            break;
        }
        let mut jac = Matrix3::zeros();
        for k in 0..3 {
            let mut dz = Vector3::zeros();
            dz[k] = 1e-6;
            jac.set_column(k, &((residual(&(z + dz)) - residual(&(z - dz))) / 2e-6));
        }
        let step = jac.lu().solve(&(-r)).ok_or(SimError::Trim {
            airspeed_m_s,
            reason: "singular trim Jacobian",
        })?;
        z += step;
    }
    let ok = residual(&z).norm() < 1e-6
        && z.x.abs() < 0.3
        && z.y.abs() < 25f64.to_radians()
        && (0.0..=1.0).contains(&z.z);
    if !ok {
        return Err(SimError::Trim {
            airspeed_m_s,
            reason: "no level trim within the control limits",
        });
    }
    Ok(Trim {
        airspeed_m_s,
        alpha_rad: z.x,
        elevator_rad: z.y,
        throttle: z.z,
    })
}
