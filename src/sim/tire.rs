//! The truth simulator's tire: Pacejka MF 5.2 with what the estimator's pure-slip lateral
//! model leaves out, so that the estimator is tested against more than its own equations:
//!
//! - **camber** (the inclination `γ` that body roll and static camber give each wheel), through
//!   every camber term of the lateral model (`S_Hy`, `S_Vy`, `D_y`, `K_y`, `E_y`);
//! - the **longitudinal force** in pure slip (Pacejka 2006, Eq. 4.E9–4.E18);
//! - **combined slip**: the weighting functions `G_xα` and `G_yκ` and the κ-induced side
//!   force `S_Vyκ` (Eq. 4.E50–4.E67).
//!
//! The lateral pure-slip force is the estimator's own MF 5.2 code
//! ([`TireParams`]), evaluated at the wheel's inclination: one implementation of the same
//! equations, so that what differs between truth and estimator is the physics the estimator
//! omits, not a second transcription. Road friction scales both peak factors (`λ_μx = λ_μy = μ`).
//!
//! Signs: the lateral model's (force positive to the left for a negative slip angle, ISO 8855);
//! longitudinal slip `κ = (ω R − u)/|u|`, positive when driving; inclination positive with the
//! top of the wheel to the right (rotation about the forward axis).

use crate::estimator::tire::{LoadTerms, TireParams};

/// MF 5.2 longitudinal (pure slip) and combined-slip coefficients beyond those the estimator
/// has too (the slip stiffness `p_Kx*` and the lateral weight `r_By*`… live in
/// [`TireParams`]). The defaults are those of the tire property file the paper's lateral
/// coefficients (Table 4) come from.
#[derive(Debug, Clone, PartialEq)]
pub struct CombinedSlipParams {
    pub p_cx1: f64,
    pub p_dx1: f64,
    pub p_dx2: f64,
    pub p_dx3: f64,
    pub p_ex1: f64,
    pub p_ex2: f64,
    pub p_ex3: f64,
    pub p_ex4: f64,
    pub p_hx1: f64,
    pub p_hx2: f64,
    pub p_vx1: f64,
    pub p_vx2: f64,
    pub lambda_hx: f64,
    pub lambda_vx: f64,
    pub r_bx1: f64,
    pub r_bx2: f64,
    pub r_cx1: f64,
    pub r_ex1: f64,
    pub r_ex2: f64,
    pub r_hx1: f64,
    pub r_vy1: f64,
    pub r_vy2: f64,
    pub r_vy3: f64,
    pub r_vy4: f64,
    pub r_vy5: f64,
    pub r_vy6: f64,
}

impl Default for CombinedSlipParams {
    fn default() -> Self {
        CombinedSlipParams {
            p_cx1: 1.62,
            p_dx1: 1.035,
            p_dx2: -0.0487,
            p_dx3: -2.27,
            p_ex1: 0.5,
            p_ex2: -0.122,
            p_ex3: -0.063,
            p_ex4: 0.0,
            p_hx1: -0.0005,
            p_hx2: 8.42e-5,
            p_vx1: 0.0,
            p_vx2: 0.0,
            lambda_hx: 0.0,
            lambda_vx: 0.0,
            r_bx1: 9.0,
            r_bx2: -8.75,
            r_cx1: 1.125,
            r_ex1: 0.078,
            r_ex2: -0.16,
            r_hx1: 0.0045181,
            r_vy1: 0.0,
            r_vy2: 0.0,
            r_vy3: 0.0,
            r_vy4: 0.0,
            r_vy5: 1.95,
            r_vy6: -50.0,
        }
    }
}

/// One tire of the truth model.
#[derive(Debug, Clone, PartialEq)]
pub struct TruthTire {
    /// Lateral pure-slip coefficients, the slip stiffness and the lateral combined-slip
    /// weight (the estimator's model; the wheel's inclination is added to its `inclination`,
    /// which the cars leave at 0).
    pub lateral: TireParams,
    pub combined: CombinedSlipParams,
    /// Rolling radius, m.
    pub radius: f64,
    /// Spin inertia of the wheel with its share of the driveline, kg·m².
    pub inertia: f64,
}

impl Default for TruthTire {
    fn default() -> Self {
        TruthTire {
            lateral: TireParams::default(),
            combined: CombinedSlipParams::default(),
            radius: 0.298,
            inertia: 1.2,
        }
    }
}

/// The slip and load state of one tire.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TireState {
    /// Slip angle, rad.
    pub alpha: f64,
    /// Longitudinal slip ratio.
    pub kappa: f64,
    /// Inclination (camber), rad.
    pub gamma: f64,
    /// Road friction under the tire.
    pub mu: f64,
    /// Vertical load, N.
    pub fz: f64,
}

/// Forces in the wheel frame, N.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TireForces {
    pub fx: f64,
    pub fy: f64,
}

/// `cos[C atan{B x − E (B x − atan B x)}]`, the shape of the combined-slip weights.
fn weight_shape(b: f64, c: f64, e: f64, x: f64) -> f64 {
    let bx = b * x;
    (c * (bx - e * (bx - bx.atan())).atan()).cos()
}

impl TruthTire {
    /// The lateral model's load- and camber-dependent terms at this tire's state: computed once
    /// per evaluation and shared by the longitudinal and the lateral force.
    fn terms(&self, s: &TireState) -> LoadTerms {
        self.lateral.load_terms_at(s.fz, s.gamma)
    }

    /// Longitudinal force in pure slip (Eq. 4.E9–4.E18).
    pub fn fx_pure(&self, s: &TireState) -> f64 {
        self.fx_pure_at(s, &self.terms(s))
    }

    fn fx_pure_at(&self, s: &TireState, terms: &LoadTerms) -> f64 {
        let p = &self.combined;
        let fz0 = self.lateral.fz0 * self.lateral.lambda_fz0;
        if s.fz <= 0.0 || s.mu <= 0.0 {
            return 0.0;
        }
        let dfz = (s.fz - fz0) / fz0;
        let kappa_x = s.kappa + (p.p_hx1 + p.p_hx2 * dfz) * p.lambda_hx;
        let c = p.p_cx1;
        let mu_x = (p.p_dx1 + p.p_dx2 * dfz) * (1.0 - p.p_dx3 * s.gamma * s.gamma) * s.mu;
        let d = mu_x * s.fz;
        let e = ((p.p_ex1 + p.p_ex2 * dfz + p.p_ex3 * dfz * dfz)
            * (1.0 - p.p_ex4 * kappa_x.signum()))
        .min(1.0);
        let b = terms.slip_stiffness() / (c * d);
        let bk = b * kappa_x;
        let svx = s.fz * (p.p_vx1 + p.p_vx2 * dfz) * p.lambda_vx * s.mu;
        d * (c * (bk - e * (bk - bk.atan())).atan()).sin() + svx
    }

    /// Lateral force in pure slip at the wheel's inclination (Eq. 4.E19–4.E30).
    pub fn fy_pure(&self, s: &TireState) -> f64 {
        self.terms(s).force(s.alpha, s.mu).fy
    }

    /// Both forces in combined slip (Eq. 4.E50–4.E67).
    pub fn forces(&self, s: &TireState) -> TireForces {
        if s.fz <= 0.0 || s.mu <= 0.0 {
            return TireForces::default();
        }
        let p = &self.combined;
        let terms = self.terms(s);
        let fz0 = self.lateral.fz0 * self.lateral.lambda_fz0;
        let dfz = (s.fz - fz0) / fz0;

        let shx_alpha = p.r_hx1;
        let b_xa = p.r_bx1 * (p.r_bx2 * s.kappa).atan().cos();
        let e_xa = (p.r_ex1 + p.r_ex2 * dfz).min(1.0);
        let g_xa = weight_shape(b_xa, p.r_cx1, e_xa, s.alpha + shx_alpha)
            / weight_shape(b_xa, p.r_cx1, e_xa, shx_alpha);

        let g_yk = terms.combined_lateral().weight(s.kappa, s.alpha);
        let dvy_kappa = terms.friction_ratio()
            * s.mu
            * s.fz
            * (p.r_vy1 + p.r_vy2 * dfz + p.r_vy3 * s.gamma)
            * (p.r_vy4 * s.alpha).atan().cos();
        let svy_kappa = dvy_kappa * (p.r_vy5 * (p.r_vy6 * s.kappa).atan()).sin();

        TireForces {
            fx: g_xa * self.fx_pure_at(s, &terms),
            fy: g_yk * terms.force(s.alpha, s.mu).fy + svy_kappa,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DEG: f64 = std::f64::consts::PI / 180.0;

    fn state(alpha_deg: f64, kappa: f64, gamma_deg: f64, mu: f64) -> TireState {
        TireState {
            alpha: alpha_deg * DEG,
            kappa,
            gamma: gamma_deg * DEG,
            mu,
            fz: 3600.0,
        }
    }

    #[test]
    fn without_camber_and_longitudinal_slip_it_is_the_estimators_model() {
        let t = TruthTire::default();
        for deg in [-6.0, -2.5, -1.0, 1.0, 3.0] {
            let s = state(deg, 0.0, 0.0, 0.4);
            let own = t.lateral.force(s.alpha, s.mu, s.fz);
            // G_yκ is 1 at κ = 0 by construction; only the tiny S_Hyκ/S_Vyκ remain.
            assert!(
                (t.forces(&s).fy - own).abs() < 1e-9 * own.abs().max(1.0),
                "{deg}"
            );
        }
    }

    #[test]
    fn longitudinal_force_peaks_near_the_road_friction_and_is_odd_in_slip() {
        let t = TruthTire::default();
        let peak = (1..400)
            .map(|i| t.fx_pure(&state(0.0, i as f64 * 0.001, 0.0, 0.5)))
            .fold(0.0, f64::max);
        let ratio = peak / (0.5 * 3600.0);
        assert!((ratio - 1.04).abs() < 0.03, "{ratio}");
        let (drive, brake) = (
            t.fx_pure(&state(0.0, 0.05, 0.0, 0.8)),
            t.fx_pure(&state(0.0, -0.05, 0.0, 0.8)),
        );
        assert!(drive > 0.0 && brake < 0.0);
        assert!((drive + brake).abs() < 0.02 * drive, "{drive} {brake}");
    }

    #[test]
    fn combined_slip_shares_the_grip() {
        let t = TruthTire::default();
        let lateral_only = t.forces(&state(-3.0, 0.0, 0.0, 0.8)).fy;
        // κ = 0.1 is near the longitudinal peak: the side force drops by a sixth.
        let with_drive = t.forces(&state(-3.0, 0.1, 0.0, 0.8));
        assert!(
            with_drive.fy < 0.9 * lateral_only,
            "{with_drive:?} {lateral_only}"
        );
        let long_only = t.forces(&state(0.0, 0.1, 0.0, 0.8)).fx;
        assert!(with_drive.fx < long_only && with_drive.fx > 0.0);
    }

    #[test]
    fn camber_leaning_out_of_the_turn_lowers_the_lateral_force_and_mirrors() {
        // A left turn (negative slip, positive force) with both wheels leaning right (γ > 0),
        // as body roll leans them: less force. Its mirror image gives the mirrored force.
        let t = TruthTire::default();
        for mu in [0.4, 0.8] {
            let upright = t.forces(&state(-2.5, 0.0, 0.0, mu)).fy;
            let leaning = t.forces(&state(-2.5, 0.0, 2.0, mu)).fy;
            let mirror = t.forces(&state(2.5, 0.0, -2.0, mu)).fy;
            assert!(leaning < upright, "mu {mu}: {leaning} vs {upright}");
            // p_Ey3 makes the tire itself asymmetric; the mirror is close, not exact.
            assert!(
                (leaning + mirror).abs() < 0.1 * leaning,
                "{leaning} {mirror}"
            );
        }
    }
}
