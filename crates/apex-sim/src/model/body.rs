//! The body: the whole car's planar motion in the yaw frame (position, yaw,
//! the CG's velocities `u`, `v`, yaw rate `r`) and the sprung mass's heave,
//! roll and pitch about static equilibrium.
//!
//! Planar (whole car, mass m, yaw inertia Jz, Newton–Euler in the rotating
//! yaw frame): `m (u̇ − r v) = ΣFx + Fdrag,x`, `m (v̇ + r u) = ΣFy + Fdrag,y`,
//! `Jz ṙ = Σ (xᵢ Fyᵢ − yᵢ Fxᵢ) + Σ Mzᵢ`. Sprung mass (small angles): the
//! suspension and link forces at the corners, the d'Alembert moments
//! `m_s a_y (h_s − h_roll axis)` and `−m_s a_x (h_s − h_pitch centre)` and the
//! gravity moments of the tilted body. Sums over wheels are grouped by axle,
//! left + right, so the mirror image of a run is bit-for-bit its mirror.

use nalgebra::{UnitComplex, Vector2};

use super::{ix, StateVector, Surroundings, G};
use crate::lanes;
use crate::params::VehicleParams;

/// States the body owns: position, attitude and their rates, and (auxiliary)
/// the distance travelled.
pub const STATES: std::ops::Range<usize> = ix::X..ix::YAW_RATE + 1;
pub const DISTANCE_STATE: std::ops::Range<usize> = ix::PATH..ix::PATH + 1;

/// Masses, inertias and where the CG and the wheels are.
#[derive(Debug, Clone)]
pub struct Body {
    /// The whole car with driver [kg].
    pub mass_kg: f64,
    /// The car without its four unsprung corners [kg].
    pub sprung_mass_kg: f64,
    /// Unsprung mass of each corner [kg].
    pub unsprung_mass_kg: [f64; 4],
    /// CG to the front axle, along x [m].
    pub cg_to_front_axle_m: f64,
    /// CG to the rear axle, along x [m] (positive).
    pub cg_to_rear_axle_m: f64,
    /// Distance between the axles [m].
    pub wheelbase_m: f64,
    /// Each wheel's contact point from the CG along x [m] (front positive).
    pub wheel_x_m: [f64; 4],
    /// Each wheel's contact point from the CG along y [m] (left positive).
    pub wheel_y_m: [f64; 4],
    /// Height of the sprung CG above the road [m].
    pub sprung_cg_height_m: f64,
    /// Height of the roll axis (the line through both roll centres) under the sprung CG [m].
    pub roll_axis_height_m: f64,
    /// Height of the side-view pitch centre [m].
    pub pitch_centre_height_m: f64,
    pub roll_inertia_kgm2: f64,
    pub pitch_inertia_kgm2: f64,
    pub yaw_inertia_kgm2: f64,
    /// Drag coefficient × frontal area [m²].
    pub drag_area_m2: f64,
}

impl Body {
    /// `unloaded_tyre_radius_m` places the unsprung masses' centres for the
    /// sprung CG height: `h_s = (m h − Σm_u R0) / m_s`.
    pub fn new(p: &VehicleParams, unloaded_tyre_radius_m: f64) -> Body {
        let mass_kg = p.mass.total_kg;
        let unsprung_mass_kg = [
            p.mass.unsprung_front_kg,
            p.mass.unsprung_front_kg,
            p.mass.unsprung_rear_kg,
            p.mass.unsprung_rear_kg,
        ];
        let sprung_mass_kg = mass_kg - unsprung_mass_kg.iter().sum::<f64>();
        let l = p.geometry.wheelbase_m;
        let a = l * (1.0 - p.mass.front_axle_share);
        let b = l * p.mass.front_axle_share;
        let (tf, tr) = (p.geometry.track_front_m, p.geometry.track_rear_m);
        let sprung_cg_height_m = (mass_kg * p.mass.cg_height_m
            - unsprung_mass_kg.iter().sum::<f64>() * unloaded_tyre_radius_m)
            / sprung_mass_kg;
        let (rc_front, rc_rear) = (
            p.geometry.roll_centre_front_m,
            p.geometry.roll_centre_rear_m,
        );
        Body {
            mass_kg,
            sprung_mass_kg,
            unsprung_mass_kg,
            cg_to_front_axle_m: a,
            cg_to_rear_axle_m: b,
            wheelbase_m: l,
            wheel_x_m: [a, a, -b, -b],
            wheel_y_m: [0.5 * tf, -0.5 * tf, 0.5 * tr, -0.5 * tr],
            sprung_cg_height_m,
            roll_axis_height_m: rc_front + (rc_rear - rc_front) * a / l,
            pitch_centre_height_m: p.geometry.pitch_centre_m,
            roll_inertia_kgm2: p.mass.roll_inertia_kgm2,
            pitch_inertia_kgm2: p.mass.pitch_inertia_kgm2,
            yaw_inertia_kgm2: p.mass.yaw_inertia_kgm2,
            drag_area_m2: p.aero.drag_area_m2,
        }
    }

    /// ISO slip angle of the rear axle's velocity, `atan((v − r b)/u)` [rad].
    /// (A reported statistic; `max(1.0)` is a numerical guard against u → 0, not physics.)
    #[inline]
    pub fn rear_axle_slip_rad(&self, s: &StateVector) -> f64 {
        ((s[ix::V] - s[ix::YAW_RATE] * self.cg_to_rear_axle_m) / s[ix::U].abs().max(1.0)).atan()
    }

    /// Static load of each wheel [N] from the axle shares.
    pub fn static_wheel_load_n(p: &VehicleParams) -> [f64; 4] {
        let m = p.mass.total_kg;
        let wf = m * G * p.mass.front_axle_share / 2.0;
        let wr = m * G * (1.0 - p.mass.front_axle_share) / 2.0;
        [wf, wf, wr, wr]
    }

    /// Velocity of the contact point of wheel `i` in the wheel's own frame
    /// [m/s]: the CG's velocity in the yaw frame plus `ω × r` (the yaw rate
    /// about the vertical times the wheel's position from the CG), turned by
    /// the wheel's steer angle into the wheel frame.
    #[inline]
    pub fn contact_velocity(
        &self,
        i: usize,
        velocity_cg: &Vector2<f64>,
        yaw_rate: f64,
        steer: &UnitComplex<f64>,
    ) -> Vector2<f64> {
        let spin = Vector2::new(-yaw_rate * self.wheel_y_m[i], yaw_rate * self.wheel_x_m[i]);
        wheel_rotation(i, steer).inverse_transform_vector(&(velocity_cg + spin))
    }

    /// Acceleration of the whole car in the yaw frame `(a_x, a_y)` [m/s²]
    /// from the tyre forces in that frame and the aerodynamic drag on the air
    /// speed relative to the car (`yaw` turns the yaw frame into the world).
    #[inline]
    pub fn acceleration(
        &self,
        s: &StateVector,
        forces: &YawFrameForces,
        yaw: &UnitComplex<f64>,
        surroundings: &Surroundings,
    ) -> Acceleration {
        let (wind_x, wind_y) = surroundings.wind_world_ms;
        let wind = yaw.inverse_transform_vector(&Vector2::new(wind_x, wind_y));
        let air = Vector2::new(s[ix::U], s[ix::V]) - wind;
        let air_speed = (air.x * air.x + air.y * air.y).sqrt();
        let q_drag = 0.5 * surroundings.air_density_kgm3 * self.drag_area_m2 * air_speed;
        let drag_x = -q_drag * air.x;
        let drag_y = -q_drag * air.y;
        let (fx, fy) = (&forces.fx_n, &forces.fy_n);
        let sum_fx = (fx[0] + fx[1]) + (fx[2] + fx[3]) + drag_x;
        let sum_fy = (fy[0] + fy[1]) + (fy[2] + fy[3]) + drag_y;
        Acceleration {
            ax_ms2: sum_fx / self.mass_kg,
            ay_ms2: sum_fy / self.mass_kg,
        }
    }

    /// The planar rates: world velocity, yaw rate, `u̇ = a_x + r v`,
    /// `v̇ = a_y − r u` and `ṙ` from the tyres' yaw moment and aligning moments.
    #[inline]
    pub fn planar_rates(
        &self,
        s: &StateVector,
        angles: &BodyAngles,
        forces: &YawFrameForces,
        aligning_moment_nm: &[f64; 4],
        acceleration: &Acceleration,
    ) -> PlanarRates {
        let (u, v, r) = (s[ix::U], s[ix::V], s[ix::YAW_RATE]);
        let (x, y) = (&self.wheel_x_m, &self.wheel_y_m);
        let (fx, fy) = (&forces.fx_n, &forces.fy_n);
        let mz = aligning_moment_nm;
        let yaw_moment = (x[0] * fy[0] - y[0] * fx[0] + x[1] * fy[1] - y[1] * fx[1])
            + (x[2] * fy[2] - y[2] * fx[2] + x[3] * fy[3] - y[3] * fx[3])
            + (mz[0] + mz[1])
            + (mz[2] + mz[3]);
        let velocity_world = angles.yaw.transform_vector(&Vector2::new(u, v));
        PlanarRates {
            x: velocity_world.x,
            y: velocity_world.y,
            yaw: r,
            u: acceleration.ax_ms2 + r * v,
            v: acceleration.ay_ms2 - r * u,
            yaw_rate: yaw_moment / self.yaw_inertia_kgm2,
            distance: ground_speed(s),
        }
    }

    /// Heave, roll and pitch of the sprung mass under the vertical forces the
    /// suspension puts on it at each corner (springs, dampers, bars, bump
    /// stops: `suspension_n`; link jacking: `jacking_n`).
    #[inline]
    pub fn sprung_rates(
        &self,
        s: &StateVector,
        angles: &BodyAngles,
        suspension_n: &[f64; 4],
        jacking_n: &[f64; 4],
        acceleration: &Acceleration,
    ) -> SprungRates {
        let (sin_roll, cos_roll) = angles.roll;
        let (sin_pitch, cos_pitch) = angles.pitch;
        let (ax, ay) = (acceleration.ax_ms2, acceleration.ay_ms2);
        let (x, y) = (&self.wheel_x_m, &self.wheel_y_m);
        let (f, jack) = (suspension_n, jacking_n);
        let d_roll = self.sprung_cg_height_m - self.roll_axis_height_m;
        let d_pitch = self.sprung_cg_height_m - self.pitch_centre_height_m;
        let ms = self.sprung_mass_kg;
        let heave_force =
            (f[0] + jack[0] + f[1] + jack[1]) + (f[2] + jack[2] + f[3] + jack[3]) - ms * G;
        let roll_moment = ms * ay * d_roll * cos_roll
            + ms * G * d_roll * sin_roll
            + (y[0] * f[0] + y[1] * f[1])
            + (y[2] * f[2] + y[3] * f[3]);
        let pitch_moment = -ms * ax * d_pitch * cos_pitch + ms * G * d_pitch * sin_pitch
            - (x[0] * f[0] + x[1] * f[1])
            - (x[2] * f[2] + x[3] * f[3]);
        SprungRates {
            heave: s[ix::W],
            roll: s[ix::ROLL_RATE],
            pitch: s[ix::PITCH_RATE],
            heave_rate: heave_force / ms,
            roll_rate: roll_moment / self.roll_inertia_kgm2,
            pitch_rate: pitch_moment / self.pitch_inertia_kgm2,
        }
    }
}

/// The angles of the state the equations turn by, their sines and cosines
/// computed together (see [`crate::lanes`]). The horizontal motion is planar,
/// so yaw and steer are planar rotations: `yaw` turns the yaw frame into the
/// world, `steer` a front wheel's frame into the yaw frame. Roll and pitch are
/// small and enter the linearised body kinematics as `(sin, cos)`.
pub struct BodyAngles {
    pub yaw: UnitComplex<f64>,
    pub steer: UnitComplex<f64>,
    pub roll: (f64, f64),
    pub pitch: (f64, f64),
}

impl BodyAngles {
    #[inline]
    pub fn of(s: &StateVector) -> BodyAngles {
        let (sin, cos) = lanes::sin_cos4([s[ix::YAW], s[ix::STEER], s[ix::ROLL], s[ix::PITCH]]);
        BodyAngles {
            yaw: UnitComplex::from_cos_sin_unchecked(cos[0], sin[0]),
            steer: UnitComplex::from_cos_sin_unchecked(cos[1], sin[1]),
            roll: (sin[2], cos[2]),
            pitch: (sin[3], cos[3]),
        }
    }
}

/// The rotation from wheel `i`'s frame into the yaw frame: the front wheels
/// (0, 1) steer, the rear do not.
#[inline]
pub fn wheel_rotation(i: usize, steer: &UnitComplex<f64>) -> UnitComplex<f64> {
    if i < 2 {
        *steer
    } else {
        UnitComplex::identity()
    }
}

/// Tyre forces turned into the yaw frame, per wheel [N].
#[derive(Debug, Clone, Copy)]
pub struct YawFrameForces {
    pub fx_n: [f64; 4],
    pub fy_n: [f64; 4],
}

/// The whole car's acceleration in the yaw frame [m/s²].
#[derive(Debug, Clone, Copy)]
pub struct Acceleration {
    pub ax_ms2: f64,
    pub ay_ms2: f64,
}

/// Rates of the planar states and of the distance travelled.
#[derive(Debug, Clone, Copy)]
pub struct PlanarRates {
    pub x: f64,
    pub y: f64,
    pub yaw: f64,
    pub u: f64,
    pub v: f64,
    pub yaw_rate: f64,
    pub distance: f64,
}

impl PlanarRates {
    #[inline]
    pub fn write(&self, ds: &mut StateVector) {
        ds[ix::X] = self.x;
        ds[ix::Y] = self.y;
        ds[ix::YAW] = self.yaw;
        ds[ix::U] = self.u;
        ds[ix::V] = self.v;
        ds[ix::YAW_RATE] = self.yaw_rate;
        ds[ix::PATH] = self.distance;
    }
}

/// Rates of heave, roll and pitch and of their velocities.
#[derive(Debug, Clone, Copy)]
pub struct SprungRates {
    pub heave: f64,
    pub roll: f64,
    pub pitch: f64,
    pub heave_rate: f64,
    pub roll_rate: f64,
    pub pitch_rate: f64,
}

impl SprungRates {
    #[inline]
    pub fn write(&self, ds: &mut StateVector) {
        ds[ix::Z] = self.heave;
        ds[ix::ROLL] = self.roll;
        ds[ix::PITCH] = self.pitch;
        ds[ix::W] = self.heave_rate;
        ds[ix::ROLL_RATE] = self.roll_rate;
        ds[ix::PITCH_RATE] = self.pitch_rate;
    }
}

/// Speed of the centre of gravity over the ground [m/s].
#[inline]
pub fn ground_speed(s: &StateVector) -> f64 {
    (s[ix::U] * s[ix::U] + s[ix::V] * s[ix::V]).sqrt()
}
