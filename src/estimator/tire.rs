//! Pacejka Magic Formula 5.2, lateral force in pure slip (paper Eq. 2–16), and its inverse with
//! respect to the friction coefficient (Eq. 28–31).
//!
//! Signs follow the paper: `p_dy1 < 0` and `p_ky1 < 0`, so with the slip angle of Eq. 18
//! (`α = v_y/v_x` of the wheel, negative for a wheel pointing left of its motion) the force is
//! positive to the left, as in ISO 8855. Everything here is per tire; [`axle_force`] gives the
//! single-track reading, two tires at half the axle load.
//!
//! With the default `λ_Cy = 2` (`C_y = 2.58`) the printed curve peaks near 2.7–2.8° of slip at
//! μ = 0.4 and then falls steeply, changing sign near 8°. That is the paper's model and stays the
//! default; the inverse below is written to stay defined past the peak.

use std::array::from_fn;

use serde::{Deserialize, Serialize};

use super::vehicle::{SlipMap, TireSlips, WheelCambers};

/// Coefficients of the lateral MF 5.2 model. The defaults are Table 4 of the paper, with its
/// `F_0` read as the nominal load `F_z0`, its `p_Dx3` as `p_Dy3` (it only multiplies `γ²`,
/// zero here) and `ζ_1` = 1.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct TireParams {
    pub fz0: f64,
    pub p_cy1: f64,
    pub p_dy1: f64,
    pub p_dy2: f64,
    pub p_dy3: f64,
    pub p_ey1: f64,
    pub p_ey2: f64,
    pub p_ey3: f64,
    pub p_ey4: f64,
    pub p_ky1: f64,
    pub p_ky2: f64,
    pub p_ky3: f64,
    pub p_hy1: f64,
    pub p_hy2: f64,
    pub p_hy3: f64,
    pub p_vy1: f64,
    pub p_vy2: f64,
    pub p_vy3: f64,
    pub p_vy4: f64,
    pub lambda_cy: f64,
    pub lambda_ey: f64,
    pub lambda_fz0: f64,
    pub lambda_ky: f64,
    pub lambda_hy: f64,
    pub lambda_vy: f64,
    pub lambda_gamma_y: f64,
    pub zeta_0: f64,
    pub zeta_1: f64,
    pub zeta_2: f64,
    pub zeta_3: f64,
    pub zeta_4: f64,
    /// Inclination (camber) angle γ in rad; the paper takes it as zero.
    pub inclination: f64,
    /// Longitudinal slip stiffness `K_x = F_z (p_Kx1 + p_Kx2 df_z) exp(p_Kx3 df_z)` (MF 5.2
    /// Eq. 4.E15): how much wheel slip a drive or brake force takes.
    pub p_kx1: f64,
    pub p_kx2: f64,
    pub p_kx3: f64,
    /// The combined-slip weight `G_yκ` of the lateral force (MF 5.2 Eq. 4.E58–4.E67): how
    /// much side force a tire keeps while it also slips longitudinally.
    pub r_by1: f64,
    pub r_by2: f64,
    pub r_by3: f64,
    pub r_cy1: f64,
    pub r_ey1: f64,
    pub r_ey2: f64,
    pub r_hy1: f64,
    pub r_hy2: f64,
    /// Longitudinal force in pure slip (MF 5.2 Eq. 4.E9–4.E18: shape `p_Cx1`, peak
    /// `p_Dx1 + p_Dx2 df_z`, curvature `p_Ex1 + p_Ex2 df_z + p_Ex3 df_z²`), for the
    /// longitudinal path ([`super::longitudinal`]).
    pub p_cx1: f64,
    pub p_dx1: f64,
    pub p_dx2: f64,
    pub p_ex1: f64,
    pub p_ex2: f64,
    pub p_ex3: f64,
    /// The combined-slip weight `G_xα` of the longitudinal force (Eq. 4.E50–4.E57): how much
    /// braking or traction a tire keeps at a slip angle.
    pub r_bx1: f64,
    pub r_bx2: f64,
    pub r_cx1: f64,
    pub r_ex1: f64,
    pub r_ex2: f64,
    pub r_hx1: f64,
}

impl Default for TireParams {
    fn default() -> Self {
        TireParams {
            fz0: 4100.0,
            p_cy1: 1.29,
            p_dy1: -0.9,
            p_dy2: 0.18,
            p_dy3: -4.5,
            p_ey1: -1.07,
            p_ey2: 0.68,
            p_ey3: -0.63,
            p_ey4: -12.35,
            p_ky1: -12.95,
            p_ky2: 1.72,
            p_ky3: 0.22,
            p_hy1: 0.0035,
            p_hy2: -0.003,
            p_hy3: 0.045,
            p_vy1: 0.045,
            p_vy2: -0.03,
            p_vy3: -0.174,
            p_vy4: -0.45,
            lambda_cy: 2.0,
            lambda_ey: 1.0,
            lambda_fz0: 1.0,
            lambda_ky: 1.0,
            lambda_hy: 0.0,
            lambda_vy: 0.0,
            lambda_gamma_y: 1.0,
            zeta_0: 1.0,
            zeta_1: 1.0,
            zeta_2: 1.0,
            zeta_3: 1.0,
            zeta_4: 1.0,
            inclination: 0.0,
            // Not in the paper: from the same tire property file as Table 4.
            p_kx1: 19.4,
            p_kx2: -0.13,
            p_kx3: 0.171,
            r_by1: 6.38,
            r_by2: 7.95,
            r_by3: -0.06,
            r_cy1: 1.10,
            r_ey1: 0.23,
            r_ey2: 0.41,
            r_hy1: 0.0007,
            r_hy2: 0.024,
            p_cx1: 1.62,
            p_dx1: 1.035,
            p_dx2: -0.0487,
            p_ex1: 0.5,
            p_ex2: -0.122,
            p_ex3: -0.063,
            r_bx1: 9.0,
            r_bx2: -8.75,
            r_cx1: 1.125,
            r_ex1: 0.078,
            r_ex2: -0.16,
            r_hx1: 0.0045181,
        }
    }
}

/// Everything of Eq. 4–16 that depends on the load but not on μ or on the slip angle.
/// Computing it once per step keeps the inner loops of the inverse cheap.
#[derive(Debug, Clone, Copy)]
pub struct LoadTerms {
    pub fz: f64,
    /// `C_y` (Eq. 6).
    c: f64,
    /// `μ_y⁰` (Eq. 31): `μ_y / μ`.
    mu_y0: f64,
    /// `D_y⁰` (Eq. 30): `F_z ζ_2`.
    d0: f64,
    /// `K_y` (Eq. 10–11), independent of μ: this is why the linear range carries no friction
    /// information.
    ky: f64,
    /// `S_Hy` (Eq. 13).
    shy: f64,
    /// `S_Vy / μ` (Eq. 14).
    svy_per_mu: f64,
    /// `E_y` for positive and for negative `α_y` (Eq. 9), before the `E_y ≤ 1` clamp.
    ey_pos: f64,
    ey_neg: f64,
    /// Longitudinal slip stiffness `K_x`, N per unit slip.
    kx: f64,
    /// The combined-slip weight's coefficients at this load.
    combined: CombinedLateral,
}

/// MF 5.2's weight `G_yκ` of the lateral force under longitudinal slip, at one load.
#[derive(Debug, Clone, Copy)]
pub struct CombinedLateral {
    r_by1: f64,
    r_by2: f64,
    r_by3: f64,
    c: f64,
    e: f64,
    shift: f64,
}

impl CombinedLateral {
    /// `G_yκ(κ, α)`: 1 without longitudinal slip, falling towards 0 as the tire slides
    /// lengthwise. Even in κ to first order: at the few thousandths of slip that cruising
    /// takes it is 1 to within 1e-4, which is why a friction ellipse (a sliding tire's limit)
    /// overstates what traction costs in side force.
    pub fn weight(&self, kappa: f64, alpha: f64) -> f64 {
        // cos(atan x) = 1/√(1 + x²): the same value without two transcendental calls.
        let x = self.r_by2 * (alpha - self.r_by3);
        let b = self.r_by1 / (1.0 + x * x).sqrt();
        let shape = |x: f64| {
            let bx = b * x;
            cos_near_zero(self.c * atan_near_zero(bx - self.e * (bx - atan_near_zero(bx))))
        };
        let g = shape(kappa + self.shift) / shape(self.shift);
        if g.is_finite() { g.max(0.0) } else { 1.0 }
    }
}

/// `atan y`. The weight's arguments are a few hundredths where the tire only cruises (its
/// slip a few thousandths), and there the first terms of the series give the same value as
/// libm's `atan` (to the last bit or so) in a fraction of its time: the weight had cost as
/// many `atan` as the force itself.
fn atan_near_zero(y: f64) -> f64 {
    // |y| ≤ 2⁻⁵: the first term left out, y¹³/13, is below 2⁻⁶⁰ of y.
    if y.abs() > 0.031_25 {
        return y.atan();
    }
    let y2 = y * y;
    let series =
        ((((-1.0 / 11.0 * y2 + 1.0 / 9.0) * y2 - 1.0 / 7.0) * y2 + 0.2) * y2 - 1.0 / 3.0) * y2;
    y + y * series
}

/// `cos z`, by its series near zero like [`atan_near_zero`].
fn cos_near_zero(z: f64) -> f64 {
    // |z| ≤ 2⁻⁴: the first term left out, z¹⁰/10!, is below 2⁻⁶¹.
    if z.abs() > 0.0625 {
        return z.cos();
    }
    let z2 = z * z;
    let series = (((1.0 / 40_320.0 * z2 - 1.0 / 720.0) * z2 + 1.0 / 24.0) * z2 - 0.5) * z2;
    1.0 + series
}

/// The MF force and its partial derivatives at one operating point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ForcePoint {
    pub fy: f64,
    /// `∂F_y/∂α`, N/rad.
    pub dfy_dalpha: f64,
    /// `∂F_y/∂μ`, N per unit μ.
    pub dfy_dmu: f64,
    /// `∂²F_y/∂μ²`: the curvature that lets the inverse take Halley's steps.
    pub d2fy_dmu2: f64,
}

impl ForcePoint {
    /// The point `d` further along μ at the same slip, by the Taylor expansion in μ; `∂F/∂α`
    /// is kept (its change is first order in `d`, and `d` is tiny where this is used).
    fn moved_in_mu(self, d: f64) -> ForcePoint {
        ForcePoint {
            fy: self.fy + d * (self.dfy_dmu + 0.5 * d * self.d2fy_dmu2),
            dfy_dmu: self.dfy_dmu + d * self.d2fy_dmu2,
            ..self
        }
    }
}

impl TireParams {
    /// The tire of a car whose tire coefficients nobody has: Table 4's curve shape (the MF
    /// 5.2 coefficients of a passenger-car tire), rated at the car's own nominal wheel load
    /// (`λ_Fz0`), with a peak friction ratio of 0.97 at that load (`p_Dy1`: the middle of the
    /// 0.95–1.01 that the simulator's three tires have at theirs). Its cornering stiffness is
    /// Table 4's: calibration ([`super::calibration`]) replaces it per axle. What the linear
    /// range cannot show is the tire's own peak friction ratio: a real tire whose peak is x %
    /// above or below 0.97 at its nominal load reads μ x % off.
    pub fn generic(nominal_wheel_load: f64) -> Self {
        let table4 = TireParams::default();
        TireParams {
            lambda_fz0: nominal_wheel_load / table4.fz0,
            p_dy1: -0.97,
            ..table4
        }
    }

    /// The load-dependent terms of the model for one tire at load `fz` (N, clamped to be
    /// non-negative).
    pub fn load_terms(&self, fz: f64) -> LoadTerms {
        self.load_terms_at(fz, 0.0)
    }

    /// The same at a wheel camber `camber` (rad) on top of the tire's own `inclination`.
    pub fn load_terms_at(&self, fz: f64, camber: f64) -> LoadTerms {
        let fz = fz.max(0.0);
        let fz0 = self.fz0 * self.lambda_fz0;
        let dfz = (fz - fz0) / fz0;
        let gamma_y = (self.inclination + camber) * self.lambda_gamma_y;
        let shy = (self.p_hy1 + self.p_hy2 * dfz) * self.lambda_hy
            + self.p_hy3 * gamma_y * self.zeta_0
            + self.zeta_4
            - 1.0;
        let svy_per_mu = fz
            * ((self.p_vy1 + self.p_vy2 * dfz) * self.lambda_vy
                + (self.p_vy3 + self.p_vy4 * dfz) * gamma_y)
            * self.zeta_4;
        let ey_base = (self.p_ey1 + self.p_ey2 * dfz) * self.lambda_ey;
        let ey_sign_term = self.p_ey3 + self.p_ey4 * gamma_y;
        // sin(2 atan x) = 2x / (1 + x²): the same value without two transcendental calls.
        let x = fz / (self.p_ky2 * self.fz0 * self.lambda_fz0);
        let ky0 =
            self.p_ky1 * self.fz0 * (2.0 * x / (1.0 + x * x)) * self.lambda_fz0 * self.lambda_ky;
        LoadTerms {
            fz,
            c: self.p_cy1 * self.lambda_cy,
            mu_y0: (self.p_dy1 + self.p_dy2 * dfz) * (1.0 - self.p_dy3 * gamma_y * gamma_y),
            d0: fz * self.zeta_2,
            ky: ky0 * (1.0 - self.p_ky3 * gamma_y.abs()) * self.zeta_3,
            shy,
            svy_per_mu,
            ey_pos: ey_base * (1.0 - ey_sign_term),
            ey_neg: ey_base * (1.0 + ey_sign_term),
            kx: self.slip_stiffness(fz),
            combined: CombinedLateral {
                r_by1: self.r_by1,
                r_by2: self.r_by2,
                r_by3: self.r_by3,
                c: self.r_cy1,
                e: (self.r_ey1 + self.r_ey2 * dfz).min(1.0),
                shift: self.r_hy1 + self.r_hy2 * dfz,
            },
        }
    }

    /// Longitudinal slip stiffness `K_x` (N per unit slip) of one tire at load `fz` (N,
    /// clamped to be non-negative): what [`LoadTerms::slip_stiffness`] holds, without the
    /// lateral terms.
    pub fn slip_stiffness(&self, fz: f64) -> f64 {
        let fz = fz.max(0.0);
        let fz0 = self.fz0 * self.lambda_fz0;
        let dfz = (fz - fz0) / fz0;
        fz * (self.p_kx1 + self.p_kx2 * dfz) * (self.p_kx3 * dfz).exp()
    }

    /// Lateral force (N) of one tire at slip angle `alpha` (rad), friction `mu` and load `fz`.
    pub fn force(&self, alpha: f64, mu: f64, fz: f64) -> f64 {
        self.load_terms(fz).force(alpha, mu).fy
    }
}

impl LoadTerms {
    /// Cornering stiffness `K_y` (N/rad, negative with the paper's signs).
    pub fn cornering_stiffness(&self) -> f64 {
        self.ky
    }

    /// `μ_y / μ` (Eq. 31): the peak lateral friction per unit road friction, with its load
    /// and camber terms (negative with the paper's signs).
    pub fn friction_ratio(&self) -> f64 {
        self.mu_y0
    }

    /// Longitudinal slip stiffness `K_x` (N per unit slip).
    pub fn slip_stiffness(&self) -> f64 {
        self.kx
    }

    /// The combined-slip weight of the lateral force at this load.
    pub fn combined_lateral(&self) -> CombinedLateral {
        self.combined
    }

    /// `E_y` at `α_y` (Eq. 9), clamped to 1.
    fn curvature(&self, alpha_y: f64) -> f64 {
        if alpha_y >= 0.0 {
            self.ey_pos
        } else {
            self.ey_neg
        }
        .min(1.0)
    }

    /// `sin[C arctan{Bα − E(Bα − arctan Bα)}]` and its first and second derivatives with
    /// respect to `Bα`, of each of `tires` at its `b_alpha` and `alpha_y`. Each stage is
    /// taken for all the tires in a row: their libm calls (two `atan` and a `sincos` a tire,
    /// each waiting on the one before) are independent of each other's and overlap.
    #[inline(always)]
    fn shapes<const N: usize>(
        tires: [&LoadTerms; N],
        b_alpha: [f64; N],
        alpha_y: [f64; N],
    ) -> [(f64, f64, f64); N] {
        let e: [f64; N] = from_fn(|i| tires[i].curvature(alpha_y[i]));
        let atan_ba = b_alpha.map(f64::atan);
        let inner: [f64; N] = from_fn(|i| b_alpha[i] - e[i] * (b_alpha[i] - atan_ba[i]));
        let atan_inner = inner.map(f64::atan);
        let sin_cos = from_fn::<_, N, _>(|i| tires[i].c * atan_inner[i]).map(f64::sin_cos);
        from_fn(|i| {
            let (c, b_alpha, e, inner) = (tires[i].c, b_alpha[i], e[i], inner[i]);
            let ba2 = 1.0 / (1.0 + b_alpha * b_alpha);
            let d_inner = 1.0 - e + e * ba2;
            let d2_inner = -2.0 * e * b_alpha * ba2 * ba2;
            let in2 = 1.0 / (1.0 + inner * inner);
            let d_phase = c * d_inner * in2;
            let d2_phase = c * (d2_inner - 2.0 * inner * d_inner * d_inner * in2) * in2;
            let (sin, cos) = sin_cos[i];
            (sin, cos * d_phase, cos * d2_phase - sin * d_phase * d_phase)
        })
    }

    /// Eq. 3 with its partial derivatives. A friction of zero (or a zero load) gives zero force.
    pub fn force(&self, alpha: f64, mu: f64) -> ForcePoint {
        let [point] = Self::forces([self], [alpha], [mu]);
        point
    }

    /// [`LoadTerms::force`] of each of `tires` at its slip angle and friction: the tires'
    /// evaluations overlap (see [`LoadTerms::shapes`]).
    #[inline(always)]
    fn forces<const N: usize>(
        tires: [&LoadTerms; N],
        alpha: [f64; N],
        mu: [f64; N],
    ) -> [ForcePoint; N] {
        let dy: [f64; N] = from_fn(|i| tires[i].mu_y0 * mu[i] * tires[i].d0);
        let alpha_y: [f64; N] = from_fn(|i| alpha[i] + tires[i].shy);
        let by: [f64; N] = from_fn(|i| tires[i].ky / (tires[i].c * dy[i]));
        let shapes = Self::shapes(tires, from_fn(|i| by[i] * alpha_y[i]), alpha_y);
        from_fn(|i| {
            let (t, dy, by, mu) = (tires[i], dy[i], by[i], mu[i]);
            if dy == 0.0 || !dy.is_finite() {
                return ForcePoint {
                    fy: t.svy_per_mu * mu,
                    dfy_dalpha: 0.0,
                    dfy_dmu: t.svy_per_mu,
                    d2fy_dmu2: 0.0,
                };
            }
            let u = by * alpha_y[i];
            let (s, ds_du, d2s_du2) = shapes[i];
            // F = μ·(μ_y0 D0)·g(B0 α/μ) + μ·S_Vy/μ, with B = B0/μ, so ∂u/∂μ = −u/μ: then
            // ∂(g − u g')/∂μ = u² g''/μ.
            let peak_per_mu = t.mu_y0 * t.d0;
            ForcePoint {
                fy: dy * s + t.svy_per_mu * mu,
                dfy_dalpha: dy * ds_du * by,
                dfy_dmu: peak_per_mu * (s - u * ds_du) + t.svy_per_mu,
                d2fy_dmu2: peak_per_mu * u * u * d2s_du2 / mu,
            }
        })
    }

    /// The paper's inverse tire model (Eq. 29): one evaluation, with the previous estimate
    /// `mu_prev` inside `B_y` and `S_Vy`. Returns `None` where its denominator vanishes.
    pub fn itm_eq29(&self, alpha: f64, fy: f64, mu_prev: f64) -> Option<f64> {
        let dy_prev = self.mu_y0 * mu_prev * self.d0;
        if dy_prev == 0.0 {
            return None;
        }
        let alpha_y = alpha + self.shy;
        let by = self.ky / (self.c * dy_prev);
        let [(s, _, _)] = Self::shapes([self], [by * alpha_y], [alpha_y]);
        let denom = s * self.d0 * self.mu_y0;
        let mu = (fy - self.svy_per_mu * mu_prev) / denom;
        (denom.abs() > f64::EPSILON * self.d0.max(1.0) && mu.is_finite()).then_some(mu)
    }
}

/// One axle of the single-track model: two tires side by side. The single-track reading is
/// "axle force = 2 × tire force at half the axle load"; with `transfer` ≠ 0 the two tires
/// carry `F_z/2 ± transfer`, the lateral load transfer of a turn, which lowers the axle's
/// peak force because the tire's friction falls with load (`p_Dy2`).
#[derive(Debug, Clone, Copy)]
pub struct AxleTerms {
    inner: LoadTerms,
    outer: LoadTerms,
    /// Longitudinal (drive or brake) force on each tire, N.
    fx_per_tire: f64,
    /// Each tire's slip angle from the axle's.
    slips: TireSlips,
}

impl AxleTerms {
    pub fn new(tire: &TireParams, axle_load: f64, transfer: f64) -> Self {
        Self::cambered(tire, axle_load, transfer, WheelCambers::default())
    }

    /// The axle with its wheels at the inclinations `cambers` (from body roll and static
    /// camber, see [`VehicleParams::wheel_cambers`](super::vehicle::VehicleParams::wheel_cambers)).
    pub fn cambered(
        tire: &TireParams,
        axle_load: f64,
        transfer: f64,
        cambers: WheelCambers,
    ) -> Self {
        let half = 0.5 * axle_load;
        let transfer = transfer.abs().min(half.max(0.0));
        AxleTerms {
            inner: tire.load_terms_at(half - transfer, cambers.inner),
            outer: tire.load_terms_at(half + transfer, cambers.outer),
            fx_per_tire: 0.0,
            slips: TireSlips::default(),
        }
    }

    /// The same axle with each tire at its own slip angle (see
    /// [`VehicleParams::tire_slips`](super::vehicle::VehicleParams::tire_slips)): everything
    /// here still takes the axle's slip angle, and its derivatives are with respect to it.
    pub fn with_tire_slips(mut self, slips: TireSlips) -> Self {
        let sane = |m: &SlipMap| m.gain.is_finite() && m.offset.is_finite();
        if sane(&slips.inner) && sane(&slips.outer) {
            self.slips = slips;
        }
        self
    }

    /// The inner and the outer tire's slip angle at the axle's `alpha`.
    fn tire_alphas(&self, alpha: f64) -> [f64; 2] {
        [self.slips.inner.apply(alpha), self.slips.outer.apply(alpha)]
    }

    /// The same axle with a longitudinal force `fx` (N, whole axle) on it, shared by its two
    /// tires. Each then slips lengthwise by `κ = F_x / K_x` (its slip stiffness: the linear
    /// part of the longitudinal curve, right for traction and braking well below the limit)
    /// and keeps `G_yκ(κ, α)` of its side force (MF 5.2 combined slip).
    pub fn with_longitudinal(mut self, fx: f64) -> Self {
        self.fx_per_tire = if fx.is_finite() { 0.5 * fx } else { 0.0 };
        self
    }

    /// `G_yκ` of one tire at slip `alpha`: 1 without a longitudinal force. It does not depend
    /// on μ, so the inverse computes it once per sample, not per iteration.
    fn combined_weight(&self, t: &LoadTerms, alpha: f64) -> f64 {
        if self.fx_per_tire == 0.0 || t.kx <= 0.0 {
            return 1.0;
        }
        // Past a slip of 0.2 the linear law means nothing; the tire slides there anyway.
        let kappa = (self.fx_per_tire / t.kx).clamp(-0.2, 0.2);
        t.combined.weight(kappa, alpha)
    }

    /// The weights of the inner and the outer tire at the axle's slip `alpha`.
    fn combined_weights(&self, alpha: f64) -> (f64, f64) {
        let [inner, outer] = self.tire_alphas(alpha);
        (
            self.combined_weight(&self.inner, inner),
            self.combined_weight(&self.outer, outer),
        )
    }

    /// The axle's point from its tires' `a` (inner) and `b` (outer), weighted by `G_yκ`;
    /// the slopes in slip are the axle's (each tire's slip moves by its map's gain). κ does
    /// not depend on μ here, and ∂G/∂α is of order κ²: each tire's derivatives scale by its G.
    fn weighted(&self, (g_inner, g_outer): (f64, f64), a: ForcePoint, b: ForcePoint) -> ForcePoint {
        let (k_inner, k_outer) = (self.slips.inner.gain, self.slips.outer.gain);
        ForcePoint {
            fy: g_inner * a.fy + g_outer * b.fy,
            dfy_dalpha: g_inner * k_inner * a.dfy_dalpha + g_outer * k_outer * b.dfy_dalpha,
            dfy_dmu: g_inner * a.dfy_dmu + g_outer * b.dfy_dmu,
            d2fy_dmu2: g_inner * a.d2fy_dmu2 + g_outer * b.d2fy_dmu2,
        }
    }

    /// The same axle with its cornering stiffness scaled by `scale` (MF 5.2's `λ_Kyα` per
    /// axle): how a calibrated stiffness enters the model while the shape stays the tire's.
    pub fn with_stiffness_scale(mut self, scale: f64) -> Self {
        self.inner.ky *= scale;
        self.outer.ky *= scale;
        self
    }

    /// Cornering stiffness of the axle, N/rad (negative with the paper's signs).
    pub fn cornering_stiffness(&self) -> f64 {
        self.inner.cornering_stiffness() * self.slips.inner.gain
            + self.outer.cornering_stiffness() * self.slips.outer.gain
    }

    /// How far a force is from the linear range at slip `alpha`: `1 − F/(K_y α)`, which is 0
    /// where the tire is linear (and μ unobservable) and grows towards 1 as it saturates. It
    /// needs no estimate of μ, so a wrong estimate cannot make a linear sample look
    /// informative. A force of the wrong sign for its slip gives 0 (the sample is inconsistent).
    pub fn nonlinearity(&self, alpha: f64, fy: f64) -> f64 {
        let [inner, outer] = self.tire_alphas(alpha);
        let linear =
            self.inner.cornering_stiffness() * inner + self.outer.cornering_stiffness() * outer;
        if linear.abs() <= f64::EPSILON || !fy.is_finite() || fy * linear < 0.0 {
            return 0.0;
        }
        (1.0 - fy / linear).clamp(0.0, 1.0)
    }

    /// The axle's force and its derivatives.
    pub fn force(&self, alpha: f64, mu: f64) -> ForcePoint {
        self.at_slip(alpha).force(mu)
    }

    /// Solves `F_y(α, μ) = fy` for μ in `[lo, hi]`: the inverse tire model (Eq. 28–31) taken to
    /// its fixed point in one step.
    ///
    /// The paper applies Eq. 29 once per time step with the previous estimate inside `B_y`,
    /// a fixed-point iteration across time steps ([`LoadTerms::itm_eq29`]). It contracts by
    /// `u g'(u)/g(u)` per step: 1 in the linear range (no progress at all) and more than 1 in
    /// magnitude on the steep fall past the peak of the default curve (it diverges there). A
    /// bracketed Newton (Halley) iteration on the same equation converges in about three
    /// evaluations from the last estimate wherever the force depends on μ. When no μ in the bracket reproduces the force, the nearest end
    /// is returned with `bracketed = false`.
    pub fn solve_mu(&self, alpha: f64, fy: f64, mu_start: f64, lo: f64, hi: f64) -> MuSolution {
        self.solve_mu_within(alpha, fy, mu_start, lo, hi, MU_TOLERANCE)
    }

    /// [`AxleTerms::solve_mu`] to `tolerance` in μ: a looser one saves an evaluation or two
    /// where the result only sizes an error (the cost of a slip bias, `AxleFriction::step`).
    pub fn solve_mu_within(
        &self,
        alpha: f64,
        fy: f64,
        mu_start: f64,
        lo: f64,
        hi: f64,
        tolerance: f64,
    ) -> MuSolution {
        let start = start_within(mu_start, lo, hi);
        let axle = self.at_slip(alpha);
        let force = |mu: f64| axle.force(mu);
        // Fast path: the force grows in magnitude with μ at a fixed slip, so the local slope
        // tells which side the root is on. From the last estimate two or three evaluations
        // are the usual cost.
        let (mu, point) = Self::newton(&force, fy, start, lo, hi, tolerance, |p| p.dfy_dmu > 0.0);
        axle.finish_solve(fy, start, lo, hi, tolerance, mu, point)
    }

    /// [`AxleTerms::solve_mu_within`] of two axles at once (each with its own slip angle,
    /// force and start, the same tolerance): their Newton iterations go in step, and the
    /// evaluations they both need are made together, where the four tires' libm calls
    /// overlap. Each gives what it would alone.
    pub fn solve_mu_pair(
        axles: [&AxleTerms; 2],
        alpha: [f64; 2],
        fy: [f64; 2],
        mu_start: [f64; 2],
        lo: f64,
        hi: f64,
        tolerance: f64,
    ) -> [MuSolution; 2] {
        let start = mu_start.map(|mu| start_within(mu, lo, hi));
        let at = [axles[0].at_slip(alpha[0]), axles[1].at_slip(alpha[1])];
        let mut lanes: [Newton; 2] = from_fn(|i| Newton::new(fy[i], start[i], lo, hi, tolerance));
        let mut wanted = start.map(Some);
        loop {
            let points = match wanted {
                [Some(front), Some(rear)] => {
                    let [front, rear] = AxleAtSlip::forces_of_two(&at, [front, rear]);
                    [Some(front), Some(rear)]
                }
                [Some(front), None] => [Some(at[0].force(front)), None],
                [None, Some(rear)] => [None, Some(at[1].force(rear))],
                [None, None] => break,
            };
            for i in 0..2 {
                if let Some(point) = points[i] {
                    wanted[i] = lanes[i].feed(point, |p| p.dfy_dmu > 0.0);
                }
            }
        }
        from_fn(|i| {
            let (mu, point) = (lanes[i].mu, lanes[i].point);
            at[i].finish_solve(fy[i], start[i], lo, hi, tolerance, mu, point)
        })
    }

    /// Newton's method on `F(α, μ) = fy` (Halley's where the curvature allows), kept inside a
    /// bracket `[lo, hi]` that every evaluation narrows, falling back to bisection when a step
    /// would leave it. The MF's curvature in μ costs a few products on top of the force and
    /// its slope, no transcendental call; its evaluations (two `atan` and a `sincos` a tire)
    /// are what the inverse costs, and from a start a few hundredths off this takes three.
    /// `increasing(point)` says whether the force grows with μ there; `force(μ)` is the
    /// axle's force at the sample's slip.
    fn newton(
        force: &impl Fn(f64) -> ForcePoint,
        fy: f64,
        start: f64,
        lo: f64,
        hi: f64,
        tolerance: f64,
        increasing: impl Fn(&ForcePoint) -> bool,
    ) -> (f64, ForcePoint) {
        let mut newton = Newton::new(fy, start, lo, hi, tolerance);
        let mut mu = start;
        while let Some(next) = newton.feed(force(mu), &increasing) {
            mu = next;
        }
        (newton.mu, newton.point)
    }
}

/// The tolerance in μ of [`AxleTerms::solve_mu`]: four orders below the noise of one
/// sample's μ.
pub const MU_TOLERANCE: f64 = 1e-7;

/// A start for the inverse in `[lo, hi]`: `mu` clamped, or the middle if it is not finite.
fn start_within(mu: f64, lo: f64, hi: f64) -> f64 {
    if mu.is_finite() {
        mu.clamp(lo, hi)
    } else {
        0.5 * (lo + hi)
    }
}

/// The iteration of [`AxleTerms::newton`], one evaluation at a time: fed the force at the μ it
/// asked for, it says where it wants the next one, or that it is done (with `mu` and `point`
/// its answer). So two solves can go in step and share their evaluations.
struct Newton {
    fy: f64,
    tolerance: f64,
    /// The bracket `[a, b]` that every evaluation narrows.
    a: f64,
    b: f64,
    /// Where the force was asked for last, and (once fed) the point there.
    mu: f64,
    point: ForcePoint,
    /// The size of the last Newton step (infinite after a bisection).
    last_step: f64,
    steps: usize,
    /// The step to `mu` met the tolerance: its evaluation is the last.
    last: bool,
}

impl Newton {
    /// At most this many steps.
    const MAX_STEPS: usize = 80;

    /// An iteration for `F(μ) = fy` in `[lo, hi]` whose first evaluation is at `start`.
    fn new(fy: f64, start: f64, lo: f64, hi: f64, tolerance: f64) -> Self {
        Newton {
            fy,
            tolerance,
            a: lo,
            b: hi,
            mu: start,
            point: ForcePoint {
                fy: f64::NAN,
                dfy_dalpha: f64::NAN,
                dfy_dmu: f64::NAN,
                d2fy_dmu2: f64::NAN,
            },
            last_step: f64::INFINITY,
            steps: 0,
            last: false,
        }
    }

    /// Takes the point at the μ last asked for; returns the next μ to evaluate, or None when
    /// done. `increasing(point)` says whether the force grows with μ there.
    fn feed(&mut self, point: ForcePoint, increasing: impl Fn(&ForcePoint) -> bool) -> Option<f64> {
        self.point = point;
        if self.last || self.steps == Self::MAX_STEPS {
            return None;
        }
        self.steps += 1;
        let (mu, tolerance) = (self.mu, self.tolerance);
        let r = point.fy - self.fy;
        let dr = point.dfy_dmu;
        if !(r.is_finite() && dr.is_finite()) {
            return None;
        }
        if (r > 0.0) == increasing(&point) {
            self.b = mu;
        } else {
            self.a = mu;
        }
        let (a, b) = (self.a, self.b);
        // Halley's step where the curvature is known and moderate (it converges
        // cubically: one evaluation fewer from a typical start), else Newton's.
        let newton_step = r / dr;
        let halley = 1.0 - 0.5 * newton_step * point.d2fy_dmu2 / dr;
        let newton = if halley.is_finite() && halley > 0.5 {
            mu - newton_step / halley
        } else {
            mu - newton_step
        };
        let is_newton = dr != 0.0 && newton > a && newton < b;
        let next = if is_newton { newton } else { 0.5 * (a + b) };
        let step = (next - mu).abs();
        // Two Newton (or Halley) steps in a row bound the convergence: the error left
        // after this one is at most about step³ / last_step² (quadratic; Halley's cubic
        // is faster). Once that is five orders below the tolerance, the evaluation at
        // `next` is the last one needed: this saves the evaluation that would only
        // confirm a step far below the tolerance.
        let last_step = self.last_step;
        let settled = is_newton
            && last_step.is_finite()
            && step < 0.25 * last_step
            && step * step * step < 1e-5 * tolerance * last_step * last_step;
        let done = step < tolerance || b - a < tolerance || settled;
        self.mu = next;
        if is_newton && (settled || step < tolerance) {
            // A step this far below the tolerance: the curve's Taylor expansion about
            // `mu` gives the point at `next` to about step³, an evaluation saved.
            self.point = point.moved_in_mu(next - mu);
            return None;
        }
        self.last = done;
        self.last_step = if is_newton { step } else { f64::INFINITY };
        Some(next)
    }
}

/// An axle at one slip angle, evaluated again and again at varying μ (the inverse, the MHE's
/// window): its combined-slip weights depend on the slip angle only, so they are computed once.
#[derive(Debug, Clone, Copy)]
pub struct AxleAtSlip {
    terms: AxleTerms,
    /// The inner and the outer tire's slip angle.
    alphas: [f64; 2],
    weights: (f64, f64),
}

impl AxleAtSlip {
    /// The axle's force and its derivatives at friction `mu`.
    pub fn force(&self, mu: f64) -> ForcePoint {
        let t = &self.terms;
        let [a, b] = LoadTerms::forces([&t.inner, &t.outer], self.alphas, [mu; 2]);
        t.weighted(self.weights, a, b)
    }

    /// [`AxleAtSlip::force`] of two axles, each at its `mu`, their four tires side by side.
    fn forces_of_two(axles: &[AxleAtSlip; 2], mu: [f64; 2]) -> [ForcePoint; 2] {
        let [f, r] = axles;
        let [fi, fo, ri, ro] = LoadTerms::forces(
            [
                &f.terms.inner,
                &f.terms.outer,
                &r.terms.inner,
                &r.terms.outer,
            ],
            [f.alphas[0], f.alphas[1], r.alphas[0], r.alphas[1]],
            [mu[0], mu[0], mu[1], mu[1]],
        );
        [
            f.terms.weighted(f.weights, fi, fo),
            r.terms.weighted(r.weights, ri, ro),
        ]
    }

    /// The inverse's answer from its fast path's `mu` and `point`: accepted where the
    /// residual is what the tolerance allows, else the slow path past the peak.
    #[allow(clippy::too_many_arguments)]
    fn finish_solve(
        &self,
        fy: f64,
        start: f64,
        lo: f64,
        hi: f64,
        tolerance: f64,
        mu: f64,
        point: ForcePoint,
    ) -> MuSolution {
        let allowed = (1e-6 * fy.abs().max(1.0)).max(0.5 * tolerance * point.dfy_dmu.abs());
        if (point.fy - fy).abs() <= allowed {
            return MuSolution {
                mu,
                point,
                bracketed: true,
            };
        }
        let force = |mu: f64| self.force(mu);
        // Far past the peak the force is not monotone in μ: evaluate both ends, to tell an
        // unreachable force, and take the orientation from them.
        let (f_lo, f_hi) = (force(lo).fy, force(hi).fy);
        let (ra, rb) = (f_lo - fy, f_hi - fy);
        if !(ra.is_finite() && rb.is_finite()) || ra.signum() == rb.signum() {
            let mu = if ra.abs() < rb.abs() { lo } else { hi };
            return MuSolution {
                mu,
                point: force(mu),
                bracketed: false,
            };
        }
        let increasing = rb > ra;
        let (mu, point) =
            AxleTerms::newton(&force, fy, start, lo, hi, tolerance.min(1e-10), |_| {
                increasing
            });
        MuSolution {
            mu,
            point,
            bracketed: true,
        }
    }
}

impl AxleTerms {
    /// The axle held at slip angle `alpha`.
    pub fn at_slip(&self, alpha: f64) -> AxleAtSlip {
        AxleAtSlip {
            terms: *self,
            alphas: self.tire_alphas(alpha),
            weights: self.combined_weights(alpha),
        }
    }
}

/// Result of [`AxleTerms::solve_mu`].
#[derive(Debug, Clone, Copy)]
pub struct MuSolution {
    pub mu: f64,
    /// The forward model at the solution: its `dfy_dmu` is the information the sample carries.
    pub point: ForcePoint,
    /// False when no μ in the bracket reproduces the force.
    pub bracketed: bool,
}

impl MuSolution {
    /// The μ that reproduces the same force at a slip angle moved by `d_alpha`, to first
    /// order (`dμ/dα = −(∂F/∂α)/(∂F/∂μ)` along the solution): a start for
    /// [`AxleTerms::solve_mu`] at the nearby slip that saves it a Newton step. Falls back to
    /// this μ where the slope says nothing.
    pub fn start_at_slip_moved_by(&self, d_alpha: f64) -> f64 {
        let moved = self.mu - self.point.dfy_dalpha / self.point.dfy_dmu * d_alpha;
        if moved.is_finite() { moved } else { self.mu }
    }
}

/// Axle force with both tires at half the axle load (no lateral load transfer).
pub fn axle_force(tire: &TireParams, alpha: f64, mu: f64, axle_fz: f64) -> ForcePoint {
    AxleTerms::new(tire, axle_fz, 0.0).force(alpha, mu)
}

#[cfg(test)]
mod tests {
    use super::*;

    const DEG: f64 = std::f64::consts::PI / 180.0;

    #[test]
    fn force_is_odd_free_at_zero_slip_and_opposes_slip() {
        let t = TireParams::default();
        assert!(t.force(0.0, 0.4, 3000.0).abs() < 1e-9);
        assert!(t.force(-2.0 * DEG, 0.4, 3000.0) > 0.0);
        assert!(t.force(2.0 * DEG, 0.4, 3000.0) < 0.0);
    }

    #[test]
    fn peak_of_default_curve_is_where_the_equations_put_it() {
        // Worked by hand from Eq. 3–16 at μ = 0.4, F_z = 3623 N: C = 2.58, |D| = 0.921 μ F_z,
        // B = 12.54; the peak is where C·atan(x) = π/2. E_y depends on sgn(α) (p_Ey3), so the
        // peak is at 2.70° for α > 0 (E = −1.87) and 3.04° for α < 0 (E = −0.43); the module
        // doc's "2.7–2.8°" is the positive side.
        let t = TireParams::default();
        let fz = 3623.0;
        let peak = |sign: f64| {
            (1..4000)
                .map(|i| sign * (i as f64) * 0.001 * DEG)
                .map(|a| (a, t.force(a, 0.4, fz).abs()))
                .fold((0.0, 0.0), |best, x| if x.1 > best.1 { x } else { best })
        };
        let (pos_alpha, pos_force) = peak(1.0);
        let (neg_alpha, neg_force) = peak(-1.0);
        assert!((pos_alpha / DEG - 2.70).abs() < 0.02, "{}", pos_alpha / DEG);
        assert!((neg_alpha / DEG + 3.04).abs() < 0.02, "{}", neg_alpha / DEG);
        for f in [pos_force, neg_force] {
            let ratio = f / (0.4 * fz);
            assert!((ratio - 0.921).abs() < 0.002, "{ratio}");
        }
        // Past the peak it falls steeply and changes sign near 8°.
        assert!(t.force(8.5 * DEG, 0.4, fz) > 0.0);
    }

    #[test]
    fn derivatives_match_finite_differences() {
        let t = TireParams::default().load_terms(2800.0);
        for &(a, mu) in &[(-0.01, 0.4), (-0.05, 0.8), (0.03, 0.3), (-0.12, 0.5)] {
            let p = t.force(a, mu);
            let h = 1e-6;
            let da = (t.force(a + h, mu).fy - t.force(a - h, mu).fy) / (2.0 * h);
            let dm = (t.force(a, mu + h).fy - t.force(a, mu - h).fy) / (2.0 * h);
            let dmm = (t.force(a, mu + h).dfy_dmu - t.force(a, mu - h).dfy_dmu) / (2.0 * h);
            assert!(
                (p.dfy_dalpha - da).abs() < 1e-4 * da.abs().max(1.0),
                "{p:?} {da}"
            );
            assert!(
                (p.d2fy_dmu2 - dmm).abs() < 1e-4 * dmm.abs().max(1.0),
                "{p:?} {dmm}"
            );
            assert!(
                (p.dfy_dmu - dm).abs() < 1e-4 * dm.abs().max(1.0),
                "{p:?} {dm}"
            );
        }
    }

    #[test]
    fn solve_mu_inverts_the_forward_model_where_force_depends_on_mu() {
        let t = TireParams::default();
        for (fz, transfer) in [(4000.0, 0.0), (6000.0, 0.0), (9000.0, 0.0), (6000.0, 800.0)] {
            let lt = AxleTerms::new(&t, fz, transfer);
            for mu in [0.2, 0.4, 0.7, 1.0] {
                for deg in [-9.0, -6.0, -4.0, -2.5, -1.5, 1.5, 3.0, 5.0] {
                    let p = lt.force(deg * DEG, mu);
                    if p.dfy_dmu.abs() < 0.2 * fz {
                        continue; // too little information for an accurate inverse
                    }
                    let s = lt.solve_mu(deg * DEG, p.fy, 0.5, 0.05, 1.5);
                    assert!(s.bracketed, "fz {fz} mu {mu} deg {deg}: {s:?}");
                    assert!(
                        (s.mu - mu).abs() < 1e-6,
                        "fz {fz} mu {mu} deg {deg}: {}",
                        s.mu
                    );
                }
            }
        }
    }

    #[test]
    fn series_near_zero_agree_with_libm() {
        // Over their ranges, across the switch to libm, and at its edge cases.
        for i in -20_000..=20_000 {
            let y = f64::from(i) * 0.1 / 20_000.0;
            let ulps = |x: f64, reference: f64| {
                (x - reference).abs() / (f64::EPSILON * reference.abs().max(f64::MIN_POSITIVE))
            };
            assert!(ulps(atan_near_zero(y), y.atan()) <= 1.0, "atan {y}");
            assert!(ulps(cos_near_zero(y), y.cos()) <= 1.0, "cos {y}");
        }
        assert!(atan_near_zero(f64::NAN).is_nan() && cos_near_zero(f64::NAN).is_nan());
        assert_eq!(atan_near_zero(f64::INFINITY), std::f64::consts::FRAC_PI_2);
    }

    #[test]
    fn eq29_has_the_same_fixed_point() {
        let lt = TireParams::default().load_terms(3000.0);
        let (alpha, mu) = (-3.0 * DEG, 0.4);
        let fy = lt.force(alpha, mu).fy;
        let back = lt.itm_eq29(alpha, fy, mu).unwrap();
        assert!((back - mu).abs() < 1e-12);
        // And it moves towards it from a nearby start, near the peak where it contracts.
        let next = lt.itm_eq29(alpha, fy, 0.45).unwrap();
        assert!((next - mu).abs() < 0.05);
    }

    #[test]
    fn eq29_reports_a_vanishing_denominator() {
        let lt = TireParams::default().load_terms(3000.0);
        assert!(lt.itm_eq29(0.0, 10.0, 0.4).is_none());
    }

    #[test]
    fn load_transfer_lowers_the_axle_peak() {
        let t = TireParams::default();
        let alpha = -2.8 * DEG;
        let even = AxleTerms::new(&t, 6000.0, 0.0).force(alpha, 0.4).fy;
        let shifted = AxleTerms::new(&t, 6000.0, 800.0).force(alpha, 0.4).fy;
        assert!(shifted < even && shifted > 0.97 * even, "{shifted} {even}");
        assert_eq!(even, 2.0 * t.force(alpha, 0.4, 3000.0));
    }

    #[test]
    fn drive_force_takes_its_share_and_derivatives_stay_exact() {
        let t = TireParams::default();
        let free = AxleTerms::new(&t, 7000.0, 300.0);
        let (a, mu) = (-3.0 * DEG, 0.4);
        // Cruising traction (600 N: drag at 110 km/h) costs nothing measurable in side force;
        // hard traction (3 kN, 0.25 g) costs about 1 %.
        let cruising = free.with_longitudinal(600.0).force(a, mu).fy;
        assert!(
            (cruising / free.force(a, mu).fy - 1.0).abs() < 1e-3,
            "{cruising}"
        );
        let driven = free.with_longitudinal(3000.0);
        let share = driven.force(a, mu).fy / free.force(a, mu).fy;
        assert!(share < 0.995 && share > 0.97, "{share}");
        let h = 1e-6;
        let p = driven.force(a, mu);
        let dm = (driven.force(a, mu + h).fy - driven.force(a, mu - h).fy) / (2.0 * h);
        assert!(
            (p.dfy_dmu - dm).abs() < 1e-4 * dm.abs(),
            "{} {dm}",
            p.dfy_dmu
        );
        let back = driven.solve_mu(a, p.fy, 0.6, 0.05, 1.2);
        assert!((back.mu - mu).abs() < 1e-6);
    }

    #[test]
    fn each_tire_at_its_own_slip_sums_to_the_axle_and_the_slopes_are_the_axles() {
        let t = TireParams::default();
        let (load, transfer) = (7000.0, 1200.0);
        let slips = TireSlips {
            inner: SlipMap {
                gain: 1.03,
                offset: 0.002,
            },
            outer: SlipMap {
                gain: 0.97,
                offset: -0.002,
            },
        };
        let axle = AxleTerms::new(&t, load, transfer)
            .with_longitudinal(1500.0)
            .with_tire_slips(slips);
        let (a, mu) = (-3.5 * DEG, 0.6);
        let (inner, outer) = (slips.inner.apply(a), slips.outer.apply(a));
        // Each tire alone: an axle of both tires at that tire's load and slip is two of it.
        let tire_alone = |fz: f64, alpha: f64| {
            0.5 * AxleTerms::new(&t, 2.0 * fz, 0.0)
                .with_longitudinal(1500.0)
                .force(alpha, mu)
                .fy
        };
        let sum =
            tire_alone(0.5 * load - transfer, inner) + tire_alone(0.5 * load + transfer, outer);
        let p = axle.force(a, mu);
        assert!((p.fy - sum).abs() < 1e-9 * sum.abs(), "{} {sum}", p.fy);
        let h = 1e-7;
        let slope = (axle.force(a + h, mu).fy - axle.force(a - h, mu).fy) / (2.0 * h);
        // Within what the model leaves out by design: G_yκ's own slope in α (4.5e-5 here).
        assert!(
            (p.dfy_dalpha - slope).abs() < 1e-4 * slope.abs(),
            "{} {slope}",
            p.dfy_dalpha
        );
        let back = axle.solve_mu(a, p.fy, 0.3, 0.05, 1.2);
        assert!((back.mu - mu).abs() < 1e-6, "{}", back.mu);
    }

    #[test]
    fn unreachable_force_is_clamped_not_nan() {
        let lt = AxleTerms::new(&TireParams::default(), 6000.0, 500.0);
        let s = lt.solve_mu(-3.0 * DEG, 1e6, 0.5, 0.05, 1.5);
        assert!(!s.bracketed);
        assert!((s.mu - 1.5).abs() < 1e-6, "{}", s.mu);
    }
}
