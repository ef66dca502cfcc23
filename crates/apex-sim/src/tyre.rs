//! Tyre models: the steady-state horizontal forces of one tyre.
//!
//! A [`TyreModel`] maps the contact conditions (load, slip ratio, slip angle,
//! inclination, road friction) to steady-state forces. The transient response
//! (relaxation lengths) is applied by the vehicle model on top: the tyre force
//! states `Fx`, `Fy` follow the steady-state values with a first-order lag
//! whose rate is the rolling speed over the relaxation length,
//! `dF/dt = (v / σ) (F_ss − F)` (Pacejka, *Tire and Vehicle Dynamics*, 3rd ed., §7.2).
//!
//! Sign convention (ISO 8855): slip ratio `κ = (ω R_e − v_x) / |v_x|`
//! (positive when driving); slip angle `α = atan(v_y / |v_x|)` of the contact
//! point velocity in the wheel frame, so a positive slip angle gives a
//! *negative* lateral force.

use serde::{Deserialize, Serialize};

use wide::{f64x2, f64x4};

use crate::lanes::Lanes;
use crate::ParamError;

/// The conditions at one contact patch.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TyreInputs {
    /// Vertical load [N], ≥ 0.
    pub fz_n: f64,
    /// Longitudinal slip ratio κ [-].
    pub slip_ratio: f64,
    /// Slip angle α [rad] (ISO sign).
    pub slip_angle_rad: f64,
    /// Lean of the wheel plane from the road normal [rad], positive when the
    /// top of the wheel leans towards the wheel's own +y (left).
    pub lean_rad: f64,
    /// Road friction scale μ/μ_ref [-] (1 = the surface the tyre data was fitted on).
    pub road_friction: f64,
}

/// Steady-state forces in the wheel frame.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TyreForces {
    /// Longitudinal force [N].
    pub fx_n: f64,
    /// Lateral force [N].
    pub fy_n: f64,
    /// Aligning moment about the vertical axis through the contact centre [N m].
    pub mz_nm: f64,
    /// Pneumatic trail [m]: the aligning moment of a lagged side force `F` is `−t F`.
    pub pneumatic_trail_m: f64,
    /// Longitudinal slip stiffness over peak force, `K_x / D_x` [-]: how much faster
    /// than rolling the carcass deflects once the tyre slips (see the model's relaxation).
    pub slip_stiffness_over_peak: f64,
}

/// A tyre model: swap it by adding a variant to [`TyreParams`].
pub trait TyreModel {
    /// Steady-state forces for the given contact conditions. Must be finite for
    /// every finite input and zero when `fz_n` is zero.
    fn steady_state(&self, input: &TyreInputs) -> TyreForces;
    /// The four wheels' steady-state forces at once: what the vehicle model
    /// calls. A model with a faster form for four tyres overrides it.
    fn steady_state_wheels(&self, inputs: &[TyreInputs; 4]) -> [TyreForces; 4] {
        inputs.each_ref().map(|input| self.steady_state(input))
    }
    /// Longitudinal slip stiffness `∂Fx/∂κ` at zero slip on the reference
    /// road under a load `fz_n` [N] (per unit slip ratio).
    fn longitudinal_slip_stiffness_n(&self, fz_n: f64) -> f64;
    /// Unloaded radius [m].
    fn unloaded_radius_m(&self) -> f64;
    /// Radial stiffness [N/m].
    fn vertical_stiffness_n_per_m(&self) -> f64;
    /// Radial damping [N s/m].
    fn vertical_damping_ns_per_m(&self) -> f64;
    /// Relaxation lengths `(σ_x, σ_y)` [m].
    fn relaxation_lengths_m(&self) -> (f64, f64);
}

/// The tyre data of a vehicle file, tagged by `model`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "model", deny_unknown_fields)]
pub enum TyreParams {
    /// Pacejka Magic Formula 5.2 (PAC2002) with combined slip.
    #[serde(rename = "magic-formula-5.2")]
    MagicFormula52(MagicFormula52),
}

/// The four wheels' [`TyreForces`] by quantity.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct WheelForces {
    pub fx_n: [f64; 4],
    pub fy_n: [f64; 4],
    pub mz_nm: [f64; 4],
    pub pneumatic_trail_m: [f64; 4],
    pub slip_stiffness_over_peak: [f64; 4],
}

/// The four wheels' [`TyreInputs`] by quantity.
#[derive(Debug, Clone, Copy)]
pub(crate) struct WheelInputs {
    pub fz_n: [f64; 4],
    pub slip_ratio: [f64; 4],
    pub slip_angle_rad: [f64; 4],
    pub lean_rad: [f64; 4],
    pub road_friction: [f64; 4],
}

/// A tyre model's coefficients in SIMD lanes, made once for a vehicle.
#[derive(Debug, Clone)]
pub(crate) enum WheelCoefficients {
    MagicFormula52(LaneCoefficients),
}

/// The coefficients splatted for both four-wheel paths: two passes of two
/// lanes, and one pass of four where the CPU has AVX2.
#[derive(Debug, Clone)]
pub(crate) struct LaneCoefficients {
    pairs: Coefficients<f64x2>,
    quads: Coefficients<f64x4>,
}

impl LaneCoefficients {
    pub(crate) fn of(mf: &MagicFormula52) -> LaneCoefficients {
        LaneCoefficients {
            pairs: Coefficients::of(mf),
            quads: Coefficients::of(mf),
        }
    }
}

impl TyreParams {
    /// What [`TyreParams::steady_state_wheels_with`] reads: made once.
    pub(crate) fn wheel_coefficients(&self) -> WheelCoefficients {
        match self {
            TyreParams::MagicFormula52(mf) => {
                WheelCoefficients::MagicFormula52(LaneCoefficients::of(mf))
            }
        }
    }

    /// [`TyreModel::steady_state_wheels`] with the coefficients of
    /// [`TyreParams::wheel_coefficients`] (of this model: the same forces).
    #[inline]
    pub(crate) fn steady_state_wheels_with(
        &self,
        coefficients: &WheelCoefficients,
        inputs: &WheelInputs,
    ) -> WheelForces {
        match (self, coefficients) {
            (TyreParams::MagicFormula52(mf), WheelCoefficients::MagicFormula52(c)) => {
                mf.steady_state_wheels_with(c, inputs)
            }
        }
    }

    pub(crate) fn validate(&self, file: &str) -> Result<(), ParamError> {
        match self {
            TyreParams::MagicFormula52(mf) => mf.validate(file),
        }
    }
}

impl TyreModel for TyreParams {
    #[inline]
    fn steady_state(&self, input: &TyreInputs) -> TyreForces {
        match self {
            TyreParams::MagicFormula52(mf) => mf.steady_state(input),
        }
    }
    #[inline]
    fn steady_state_wheels(&self, inputs: &[TyreInputs; 4]) -> [TyreForces; 4] {
        match self {
            TyreParams::MagicFormula52(mf) => mf.steady_state_wheels(inputs),
        }
    }
    fn longitudinal_slip_stiffness_n(&self, fz_n: f64) -> f64 {
        match self {
            TyreParams::MagicFormula52(mf) => mf.longitudinal_slip_stiffness_n(fz_n),
        }
    }
    fn unloaded_radius_m(&self) -> f64 {
        match self {
            TyreParams::MagicFormula52(mf) => mf.unloaded_radius_m,
        }
    }
    fn vertical_stiffness_n_per_m(&self) -> f64 {
        match self {
            TyreParams::MagicFormula52(mf) => mf.vertical_stiffness_n_per_m,
        }
    }
    fn vertical_damping_ns_per_m(&self) -> f64 {
        match self {
            TyreParams::MagicFormula52(mf) => mf.vertical_damping_ns_per_m,
        }
    }
    fn relaxation_lengths_m(&self) -> (f64, f64) {
        match self {
            TyreParams::MagicFormula52(mf) => {
                (mf.relaxation_length_long_m, mf.relaxation_length_lat_m)
            }
        }
    }
}

/// Magic Formula 5.2 coefficients (names as in a PAC2002 `.tir` file) plus
/// the camber/load friction-potential extension of the paper.
///
/// Pure slip (Pacejka 2012, §4.3.2):
/// `F = D sin(C atan(B x − E (B x − atan(B x))))` with
/// `D = μ F_z`, `μ = (P_D1 + P_D2 df_z) λ_μ`, `df_z = (F_z − F_z0)/F_z0`;
/// longitudinal slip stiffness `K_x = F_z (P_KX1 + P_KX2 df_z) exp(P_KX3 df_z)`;
/// cornering stiffness `K_y = P_KY1 F_z0 sin(2 atan(F_z / (P_KY2 F_z0)))`.
/// Combined slip by the cosine weighting functions `G_xα`, `G_yκ` (§4.3.2, eq. 4.E50–4.E63).
///
/// Conicity, ply-steer and κ-induced side force are left out (shifts = 0) so that
/// the tyre is mirror-symmetric: a left-hand corner is then exactly the mirror
/// image of the right-hand one.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MagicFormula52 {
    pub unloaded_radius_m: f64,
    pub vertical_stiffness_n_per_m: f64,
    pub vertical_damping_ns_per_m: f64,
    /// Longitudinal relaxation length [m].
    pub relaxation_length_long_m: f64,
    /// Lateral relaxation length [m].
    pub relaxation_length_lat_m: f64,
    /// Nominal load F_z0 [N].
    pub fnomin_n: f64,
    /// Friction scale of the tyre on the reference surface (λ_μ) [-].
    pub lmu: f64,
    /// Slip-stiffness scale (λ_Kx) [-].
    pub lkx: f64,
    /// Cornering-stiffness scale (λ_Ky) [-].
    pub lky: f64,
    pub pcx1: f64,
    pub pdx1: f64,
    pub pdx2: f64,
    pub pex1: f64,
    pub pex2: f64,
    pub pex3: f64,
    pub pex4: f64,
    pub pkx1: f64,
    pub pkx2: f64,
    pub pkx3: f64,
    pub pcy1: f64,
    pub pdy1: f64,
    pub pdy2: f64,
    pub pey1: f64,
    pub pey2: f64,
    pub pky1: f64,
    pub pky2: f64,
    pub rbx1: f64,
    pub rbx2: f64,
    pub rcx1: f64,
    pub rex1: f64,
    pub rex2: f64,
    pub rby1: f64,
    pub rby2: f64,
    pub rcy1: f64,
    pub rey1: f64,
    pub rey2: f64,
    /// Pneumatic trail: slope factor B_t at F_z0.
    pub qbz1: f64,
    /// Pneumatic trail: shape factor C_t.
    pub qcz1: f64,
    /// Pneumatic trail: peak D_t / R0 at F_z0.
    pub qdz1: f64,
    /// Pneumatic trail: curvature E_t.
    pub qez1: f64,
    /// Camber thrust per unit load and lean [1/rad] (applied as an equivalent slip-angle shift).
    pub camber_thrust_per_rad: f64,
    /// Lean into the lateral force that gives the highest friction [rad]
    /// (the paper's camber-dependent friction potential).
    pub optimal_lean_rad: f64,
    /// Curvature of the friction potential around its optimum [1/rad²]:
    /// `μ_γ = 1 + c (γ_opt² − (γ_f − γ_opt)²)`, so an upright wheel has μ_γ = 1.
    pub camber_friction_curvature_per_rad2: f64,
    /// Slip angle over which the sign of α is smoothed in the friction
    /// potential, `−sign(α) ≈ −u/√(u² + 1)` with `u = α/this`, so that the model
    /// has no kink at α = 0 [rad], [1e-4, 0.1]. Absent: 0.01 rad.
    #[serde(default = "camber_sign_smoothing_rad")]
    pub camber_sign_smoothing_rad: f64,
    /// Floor of the friction potential factor μ_γ, so that a wheel leaning
    /// far the wrong way keeps some grip [-], [0, 1]. Absent: 0.1.
    #[serde(default = "min_camber_friction_factor")]
    pub min_camber_friction_factor: f64,
}

/// The shipped tyre's value of [`MagicFormula52::camber_sign_smoothing_rad`]
/// (a file may leave it out). Judgement.
fn camber_sign_smoothing_rad() -> f64 {
    0.01
}

/// The shipped tyre's value of [`MagicFormula52::min_camber_friction_factor`]
/// (a file may leave it out). Judgement.
fn min_camber_friction_factor() -> f64 {
    0.1
}

/// The coefficients of a [`MagicFormula52`] as its formula reads them, each
/// one number or the same number in every SIMD lane, with the products of
/// two coefficients it uses (rounded as the formula rounded them). Splatting
/// them once per vehicle rather than at every call saves a load and a shuffle
/// per coefficient and pass.
#[derive(Debug, Clone)]
pub(crate) struct Coefficients<T> {
    fnomin_n: T,
    lmu: T,
    optimal_lean_rad: T,
    optimal_lean_rad_squared: T,
    camber_friction_curvature_per_rad2: T,
    camber_sign_smoothing_rad: T,
    min_camber_friction_factor: f64,
    pcx1: T,
    pdx1: T,
    pdx2: T,
    pex1: T,
    pex2: T,
    pex3: T,
    pex4: T,
    pkx1: T,
    pkx2: T,
    pkx3: T,
    lkx: T,
    pcy1: T,
    pdy1: T,
    pdy2: T,
    pey1: T,
    pey2: T,
    /// `pky1 · F_z0`, `pky2 · F_z0`.
    pky1_fnomin: T,
    pky2_fnomin: T,
    lky: T,
    camber_thrust_per_rad: T,
    rbx1: T,
    rbx2: T,
    rex1: T,
    rex2: T,
    rby1: T,
    rby2: T,
    rey1: T,
    rey2: T,
    /// The shape factors of `cos(C atan(y))`, each with whether it is 1.
    rcx1: (bool, T),
    rcy1: (bool, T),
    qcz1: (bool, T),
    qbz1: T,
    qez1: T,
    /// `qdz1 · R0`.
    qdz1_r0: T,
}

impl<T: Lanes> Coefficients<T> {
    pub(crate) fn of(mf: &MagicFormula52) -> Coefficients<T> {
        let s = T::splat;
        let shape = |c: f64| (c == 1.0, s(c));
        Coefficients {
            fnomin_n: s(mf.fnomin_n),
            lmu: s(mf.lmu),
            optimal_lean_rad: s(mf.optimal_lean_rad),
            optimal_lean_rad_squared: s(mf.optimal_lean_rad * mf.optimal_lean_rad),
            camber_friction_curvature_per_rad2: s(mf.camber_friction_curvature_per_rad2),
            camber_sign_smoothing_rad: s(mf.camber_sign_smoothing_rad),
            min_camber_friction_factor: mf.min_camber_friction_factor,
            pcx1: s(mf.pcx1),
            pdx1: s(mf.pdx1),
            pdx2: s(mf.pdx2),
            pex1: s(mf.pex1),
            pex2: s(mf.pex2),
            pex3: s(mf.pex3),
            pex4: s(mf.pex4),
            pkx1: s(mf.pkx1),
            pkx2: s(mf.pkx2),
            pkx3: s(mf.pkx3),
            lkx: s(mf.lkx),
            pcy1: s(mf.pcy1),
            pdy1: s(mf.pdy1),
            pdy2: s(mf.pdy2),
            pey1: s(mf.pey1),
            pey2: s(mf.pey2),
            pky1_fnomin: s(mf.pky1 * mf.fnomin_n),
            pky2_fnomin: s(mf.pky2 * mf.fnomin_n),
            lky: s(mf.lky),
            camber_thrust_per_rad: s(mf.camber_thrust_per_rad),
            rbx1: s(mf.rbx1),
            rbx2: s(mf.rbx2),
            rex1: s(mf.rex1),
            rex2: s(mf.rex2),
            rby1: s(mf.rby1),
            rby2: s(mf.rby2),
            rey1: s(mf.rey1),
            rey2: s(mf.rey2),
            rcx1: shape(mf.rcx1),
            rcy1: shape(mf.rcy1),
            qcz1: shape(mf.qcz1),
            qbz1: s(mf.qbz1),
            qez1: s(mf.qez1),
            qdz1_r0: s(mf.qdz1 * mf.unloaded_radius_m),
        }
    }
}

/// `cos(C atan(y))`, with the exact algebraic form `1/sqrt(1 + y²)` when `C = 1`.
#[inline(always)]
fn cos_c_atan<T: Lanes>((c_is_one, c): (bool, T), y: T) -> T {
    if c_is_one {
        T::splat(1.0) / (y * y + 1.0).sqrt()
    } else {
        (y.atan() * c).cos()
    }
}

impl MagicFormula52 {
    fn validate(&self, file: &str) -> Result<(), ParamError> {
        let pos = |field: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(ParamError::invalid(
                    file,
                    &format!("tyre.{field}"),
                    format!("must be positive, got {v}"),
                ))
            }
        };
        pos("unloaded_radius_m", self.unloaded_radius_m)?;
        pos(
            "vertical_stiffness_n_per_m",
            self.vertical_stiffness_n_per_m,
        )?;
        pos("vertical_damping_ns_per_m", self.vertical_damping_ns_per_m)?;
        pos("relaxation_length_long_m", self.relaxation_length_long_m)?;
        pos("relaxation_length_lat_m", self.relaxation_length_lat_m)?;
        pos("fnomin_n", self.fnomin_n)?;
        pos("lmu", self.lmu)?;
        pos("lkx", self.lkx)?;
        pos("lky", self.lky)?;
        pos("pcx1", self.pcx1)?;
        pos("pdx1", self.pdx1)?;
        pos("pkx1", self.pkx1)?;
        pos("pcy1", self.pcy1)?;
        pos("pdy1", self.pdy1)?;
        pos("pky2", self.pky2)?;
        pos("rbx1", self.rbx1)?;
        pos("rcx1", self.rcx1)?;
        pos("rby1", self.rby1)?;
        pos("rcy1", self.rcy1)?;
        if !(self.pky1.is_finite() && self.pky1 < 0.0) {
            return Err(ParamError::invalid(
                file,
                "tyre.pky1",
                "must be negative (ISO sign: a positive slip angle gives a negative side force)",
            ));
        }
        let all = [
            self.pdx2,
            self.pex1,
            self.pex2,
            self.pex3,
            self.pex4,
            self.pkx2,
            self.pkx3,
            self.pdy2,
            self.pey1,
            self.pey2,
            self.rbx2,
            self.rex1,
            self.rex2,
            self.rby2,
            self.rey1,
            self.rey2,
            self.qbz1,
            self.qcz1,
            self.qdz1,
            self.qez1,
            self.camber_thrust_per_rad,
            self.optimal_lean_rad,
            self.camber_friction_curvature_per_rad2,
        ];
        if all.iter().any(|v| !v.is_finite()) {
            return Err(ParamError::invalid(
                file,
                "tyre",
                "every coefficient must be a finite number",
            ));
        }
        for (field, v, lo, hi) in [
            (
                "tyre.camber_sign_smoothing_rad",
                self.camber_sign_smoothing_rad,
                1e-4,
                0.1,
            ),
            (
                "tyre.min_camber_friction_factor",
                self.min_camber_friction_factor,
                0.0,
                1.0,
            ),
        ] {
            if !(v.is_finite() && v >= lo && v <= hi) {
                return Err(ParamError::invalid(
                    file,
                    field,
                    format!("must lie in [{lo}, {hi}], got {v}"),
                ));
            }
        }
        // The friction at 1.5 × nominal load must stay positive, or the load
        // sensitivity would flip the force at high loads.
        if self.pdx1 + 0.5 * self.pdx2 <= 0.0 || self.pdy1 + 0.5 * self.pdy2 <= 0.0 {
            return Err(ParamError::invalid(
                file,
                "tyre.pdx2",
                "load sensitivity makes friction vanish at 1.5 × FNOMIN",
            ));
        }
        Ok(())
    }

    /// Steady-state forces (Pacejka MF 5.2 with combined slip) of one tyre.
    pub fn steady_state(&self, input: &TyreInputs) -> TyreForces {
        let f = self.forces(
            &Coefficients::of(self),
            input.fz_n,
            input.slip_ratio,
            input.slip_angle_rad,
            input.lean_rad,
            input.road_friction,
        );
        TyreForces {
            fx_n: f.fx_n,
            fy_n: f.fy_n,
            mz_nm: f.mz_nm,
            pneumatic_trail_m: f.pneumatic_trail_m,
            slip_stiffness_over_peak: f.slip_stiffness_over_peak,
        }
    }

    /// The same for four tyres at once, in SIMD lanes (see [`crate::lanes`]).
    pub fn steady_state_wheels(&self, inputs: &[TyreInputs; 4]) -> [TyreForces; 4] {
        let by = |f: fn(&TyreInputs) -> f64| inputs.each_ref().map(f);
        let wheels = WheelInputs {
            fz_n: by(|i| i.fz_n),
            slip_ratio: by(|i| i.slip_ratio),
            slip_angle_rad: by(|i| i.slip_angle_rad),
            lean_rad: by(|i| i.lean_rad),
            road_friction: by(|i| i.road_friction),
        };
        let f = self.steady_state_wheels_with(&LaneCoefficients::of(self), &wheels);
        std::array::from_fn(|i| TyreForces {
            fx_n: f.fx_n[i],
            fy_n: f.fy_n[i],
            mz_nm: f.mz_nm[i],
            pneumatic_trail_m: f.pneumatic_trail_m[i],
            slip_stiffness_over_peak: f.slip_stiffness_over_peak[i],
        })
    }

    /// [`MagicFormula52::steady_state_wheels`] with the coefficients already
    /// in lanes (what the vehicle model keeps) and the inputs by quantity.
    ///
    /// Where the CPU has AVX2, one pass of four lanes compiled for it; on
    /// any other CPU, two passes of two. Each lane runs the same IEEE
    /// operations either way, so both give the same bits (a test below):
    /// a worker's results do not depend on the machine it runs on.
    pub(crate) fn steady_state_wheels_with(
        &self,
        c: &LaneCoefficients,
        inputs: &WheelInputs,
    ) -> WheelForces {
        #[cfg(target_arch = "x86_64")]
        if std::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2 (just checked).
            return unsafe { self.wheels_avx2(&c.quads, inputs) };
        }
        self.wheels_in_pairs(&c.pairs, inputs)
    }

    /// [`Self::wheels_at_once`] compiled for AVX2 and its three-operand
    /// (VEX) instructions, without FMA (which would round differently).
    /// `wide` chose its two-lane instructions when it was compiled, so an
    /// `f64x4` is still two registers here; one pass over the four wheels is
    /// nonetheless faster in this encoding than two passes of two, while on
    /// the baseline instruction set it was slower (`docs/lap.md`, "Speed").
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn wheels_avx2(&self, c: &Coefficients<f64x4>, inputs: &WheelInputs) -> WheelForces {
        self.wheels_at_once(c, inputs)
    }

    /// The four wheels in one pass of four lanes.
    #[inline(always)]
    fn wheels_at_once(&self, c: &Coefficients<f64x4>, inputs: &WheelInputs) -> WheelForces {
        let lanes = f64x4::from;
        let f = self.forces(
            c,
            lanes(inputs.fz_n),
            lanes(inputs.slip_ratio),
            lanes(inputs.slip_angle_rad),
            lanes(inputs.lean_rad),
            lanes(inputs.road_friction),
        );
        WheelForces {
            fx_n: f.fx_n.to_array(),
            fy_n: f.fy_n.to_array(),
            mz_nm: f.mz_nm.to_array(),
            pneumatic_trail_m: f.pneumatic_trail_m.to_array(),
            slip_stiffness_over_peak: f.slip_stiffness_over_peak.to_array(),
        }
    }

    /// The four wheels in two passes of two lanes (baseline x86-64 has
    /// two-lane registers): the same operations on each lane as four lanes
    /// in one pass, with half the values live at once, so fewer spilled to
    /// the stack.
    fn wheels_in_pairs(&self, c: &Coefficients<f64x2>, inputs: &WheelInputs) -> WheelForces {
        // A closure (not inlined, called twice) measured fewer instructions
        // than two inlined copies or a function of its own.
        let pair = |j: usize| {
            let lane = |v: &[f64; 4]| f64x2::from([v[j], v[j + 1]]);
            self.forces(
                c,
                lane(&inputs.fz_n),
                lane(&inputs.slip_ratio),
                lane(&inputs.slip_angle_rad),
                lane(&inputs.lean_rad),
                lane(&inputs.road_friction),
            )
        };
        let (front, rear) = (pair(0), pair(2));
        let join = |a: f64x2, b: f64x2| {
            let ([a0, a1], [b0, b1]) = (a.to_array(), b.to_array());
            [a0, a1, b0, b1]
        };
        WheelForces {
            fx_n: join(front.fx_n, rear.fx_n),
            fy_n: join(front.fy_n, rear.fy_n),
            mz_nm: join(front.mz_nm, rear.mz_nm),
            pneumatic_trail_m: join(front.pneumatic_trail_m, rear.pneumatic_trail_m),
            slip_stiffness_over_peak: join(
                front.slip_stiffness_over_peak,
                rear.slip_stiffness_over_peak,
            ),
        }
    }

    /// The camber/load friction potential factor μ_γ (see field docs).
    #[inline(always)]
    fn camber_friction<T: Lanes>(c: &Coefficients<T>, lean_rad: T, slip_angle_rad: T) -> T {
        // The lateral force points against the slip angle: lean "into the force"
        // is lean times −sign(α), smoothed so that the model has no kink at α = 0.
        let u = slip_angle_rad / c.camber_sign_smoothing_rad;
        let into_force = -lean_rad * u / (u * u + 1.0).sqrt();
        let d = into_force - c.optimal_lean_rad;
        ((c.optimal_lean_rad_squared - d * d) * c.camber_friction_curvature_per_rad2 + 1.0)
            .max_of(c.min_camber_friction_factor)
    }

    /// The Magic Formula, written once for one tyre or four (see the type's
    /// doc for the equations). A lane without load (`F_z ≤ 0`, or not finite)
    /// gets zero forces.
    #[inline(always)]
    fn forces<T: Lanes>(
        &self,
        c: &Coefficients<T>,
        fz_in: T,
        kappa: T,
        alpha: T,
        lean_rad: T,
        road_friction: T,
    ) -> Forces<T> {
        let loaded = fz_in.positive_finite();
        let fz0 = c.fnomin_n;
        // Unloaded lanes are computed at the nominal load and then zeroed.
        let fz = T::select(loaded, fz_in, fz0);
        let dfz = (fz - fz0) / fz0;
        let lambda_mu =
            road_friction.max_of(0.0) * c.lmu * Self::camber_friction(c, lean_rad, alpha);

        // --- pure longitudinal slip
        let cx = c.pcx1;
        let mux = (dfz * c.pdx2 + c.pdx1) * lambda_mu;
        // `max_of(1e-6)`: numerical guard (B = K/(C D) at zero load), not physics.
        let dx = (mux * fz).max_of(1e-6);
        let kx = fz * (dfz * c.pkx2 + c.pkx1) * (dfz * c.pkx3).exp() * c.lkx;
        let ex = ((dfz * c.pex2 + c.pex1 + dfz * c.pex3 * dfz)
            * (T::splat(1.0) - kappa.signum() * c.pex4))
            .min_of(1.0);
        let bx = kx / (dx * cx);
        let bxk = bx * kappa;
        let fx0 = dx * ((bxk - ex * (bxk - bxk.atan())).atan() * cx).sin();

        // --- pure lateral slip, with camber thrust as an equivalent slip-angle shift
        let cy = c.pcy1;
        let muy = (dfz * c.pdy2 + c.pdy1) * lambda_mu;
        // `max_of(1e-6)`: numerical guard, as for `dx`.
        let dy = (muy * fz).max_of(1e-6);
        // sin(2 atan(u)) = 2u / (1 + u²)
        let u = fz / c.pky2_fnomin;
        let ky = (u * 2.0 / (u * u + 1.0)) * c.pky1_fnomin * c.lky;
        let by = ky / (dy * cy);
        // Ky < 0, so a lean to +y (positive thrust) needs a negative shift.
        let shy = fz * c.camber_thrust_per_rad * lean_rad / ky;
        let ay_ = alpha + shy;
        let ey = (dfz * c.pey2 + c.pey1).min_of(1.0);
        let bya = by * ay_;
        let fy0 = dy * ((bya - ey * (bya - bya.atan())).atan() * cy).sin();

        // --- combined slip weighting (cos(atan(x)) = 1/sqrt(1+x²))
        let rbx2_kappa = kappa * c.rbx2;
        let bxa = c.rbx1 / (rbx2_kappa * rbx2_kappa + 1.0).sqrt();
        let exa = (dfz * c.rex2 + c.rex1).min_of(1.0);
        let bxa_a = bxa * alpha;
        let gxa = cos_c_atan(c.rcx1, bxa_a - exa * (bxa_a - bxa_a.atan()));
        let rby2_alpha = alpha * c.rby2;
        let byk = c.rby1 / (rby2_alpha * rby2_alpha + 1.0).sqrt();
        let eyk = (dfz * c.rey2 + c.rey1).min_of(1.0);
        let byk_k = byk * kappa;
        let gyk = cos_c_atan(c.rcy1, byk_k - eyk * (byk_k - byk_k.atan()));

        let fx = gxa * fx0;
        let fy = gyk * fy0;

        // --- aligning moment from the pneumatic trail: Mz = −t(α) Fy
        let dt = fz / fz0 * c.qdz1_r0;
        let bta = alpha * c.qbz1;
        let trail = dt * cos_c_atan(c.qcz1, bta - (bta - bta.atan()) * c.qez1) * alpha.cos();
        let zero = T::splat(0.0);
        Forces {
            fx_n: T::select(loaded, fx, zero),
            fy_n: T::select(loaded, fy, zero),
            mz_nm: T::select(loaded, -trail * fy, zero),
            pneumatic_trail_m: T::select(loaded, trail, zero),
            slip_stiffness_over_peak: T::select(loaded, kx / dx, zero),
        }
    }
}

/// [`TyreForces`] in lanes.
struct Forces<T> {
    fx_n: T,
    fy_n: T,
    mz_nm: T,
    pneumatic_trail_m: T,
    slip_stiffness_over_peak: T,
}

impl TyreModel for MagicFormula52 {
    fn steady_state(&self, input: &TyreInputs) -> TyreForces {
        MagicFormula52::steady_state(self, input)
    }
    fn steady_state_wheels(&self, inputs: &[TyreInputs; 4]) -> [TyreForces; 4] {
        MagicFormula52::steady_state_wheels(self, inputs)
    }
    /// `K_x = Fz (pKx1 + pKx2 dfz) exp(pKx3 dfz) λKx` (PAC2002, pure slip, no camber term).
    fn longitudinal_slip_stiffness_n(&self, fz_n: f64) -> f64 {
        let dfz = (fz_n - self.fnomin_n) / self.fnomin_n;
        fz_n * (self.pkx1 + self.pkx2 * dfz) * (self.pkx3 * dfz).exp() * self.lkx
    }
    fn unloaded_radius_m(&self) -> f64 {
        self.unloaded_radius_m
    }
    fn vertical_stiffness_n_per_m(&self) -> f64 {
        self.vertical_stiffness_n_per_m
    }
    fn vertical_damping_ns_per_m(&self) -> f64 {
        self.vertical_damping_ns_per_m
    }
    fn relaxation_lengths_m(&self) -> (f64, f64) {
        (self.relaxation_length_long_m, self.relaxation_length_lat_m)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The shipped car's tyre, read from its `[tyre]` table alone (the
    /// vehicle file's reader is in `params`, which imports this module).
    fn shipped() -> MagicFormula52 {
        let file: toml::Table = toml::from_str(crate::defaults::VEHICLE_TOML).unwrap();
        let tyre: TyreParams = file["tyre"].clone().try_into().unwrap();
        let TyreParams::MagicFormula52(mf) = tyre;
        mf
    }

    /// The four wheels' inputs to try: the model's range densely (loads from
    /// none to three times nominal, slips past the peaks both ways, leans),
    /// and the edges a diverging run can hand in (negative and non-finite
    /// loads, NaN and huge slips).
    fn wheel_inputs() -> Vec<WheelInputs> {
        let mut bits: u64 = 0x2545_F491_4F6C_DD1D;
        let mut next = move || {
            bits ^= bits << 13;
            bits ^= bits >> 7;
            bits ^= bits << 17;
            (bits >> 11) as f64 / (1u64 << 53) as f64
        };
        let odd = [
            0.0,
            -0.0,
            -500.0,
            f64::NAN,
            f64::INFINITY,
            -f64::INFINITY,
            1e300,
            -1e-300,
        ];
        let mut all = Vec::new();
        for k in 0..20_000 {
            let mut quantity =
                |lo: f64, hi: f64| -> [f64; 4] { std::array::from_fn(|_| lo + (hi - lo) * next()) };
            let mut w = WheelInputs {
                fz_n: quantity(0.0, 12_000.0),
                slip_ratio: quantity(-1.0, 1.0),
                slip_angle_rad: quantity(-0.6, 0.6),
                lean_rad: quantity(-0.1, 0.1),
                road_friction: quantity(0.5, 1.3),
            };
            if k % 10 == 0 {
                let pick = |i: usize| odd[(k / 10 + i) % odd.len()];
                w.fz_n[k % 4] = pick(0);
                w.slip_ratio[(k + 1) % 4] = pick(3);
                w.slip_angle_rad[(k + 2) % 4] = pick(5);
                w.lean_rad[(k + 3) % 4] = pick(6);
            }
            all.push(w);
        }
        all
    }

    /// The forces' bits, every NaN as one: which NaN an operation with two
    /// NaN operands returns depends on their order, which the compiler may
    /// swap, and a NaN force ends a run whatever its sign.
    fn bits(f: &WheelForces) -> [[u64; 4]; 5] {
        [
            f.fx_n,
            f.fy_n,
            f.mz_nm,
            f.pneumatic_trail_m,
            f.slip_stiffness_over_peak,
        ]
        .map(|q| q.map(|x| if x.is_nan() { u64::MAX } else { x.to_bits() }))
    }

    /// One pass of four lanes — compiled for the baseline here, and for AVX2
    /// where the CPU has it — gives the bits of two passes of two: a worker's
    /// results are the same on every x86-64 machine.
    #[test]
    fn the_four_wheel_paths_give_the_same_bits() {
        let mf = shipped();
        let c = LaneCoefficients::of(&mf);
        for w in wheel_inputs() {
            let pairs = bits(&mf.wheels_in_pairs(&c.pairs, &w));
            assert_eq!(bits(&mf.wheels_at_once(&c.quads, &w)), pairs, "{w:?}");
            assert_eq!(bits(&mf.steady_state_wheels_with(&c, &w)), pairs, "{w:?}");
            #[cfg(target_arch = "x86_64")]
            if std::is_x86_feature_detected!("avx2") {
                // SAFETY: the CPU has AVX2 (just checked).
                let avx2 = unsafe { mf.wheels_avx2(&c.quads, &w) };
                assert_eq!(bits(&avx2), pairs, "{w:?}");
            }
        }
    }
}
