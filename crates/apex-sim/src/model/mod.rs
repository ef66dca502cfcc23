//! The equations of motion: 26 generalised coordinates plus auxiliary states,
//! assembled from subsystems as Chrono::Vehicle lays a vehicle out.
//!
//! See `docs/model.md` for the derivation at reviewer level.
//! Conventions: ISO 8855 (x forward, y left, z up, yaw positive to the left);
//! wheels are indexed FL, FR, RL, RR. The horizontal motion is written in the
//! yaw frame (x along the car's heading, projected on the road); roll and
//! pitch of the sprung mass are small and their kinematics are linearised
//! about level, yaw is exact. Suspension and tyre deflections are measured
//! from static equilibrium, so a car at rest starts exactly in balance.
//!
//! Each subsystem is a module with its parameters (built once from the vehicle
//! file by its `new`), the states it owns ([`ix`] lists them; a test checks
//! that every state has exactly one owner) and one or two pure functions:
//! state and inputs in, forces and the derivatives of its own states out
//! (Chrono's `Synchronize`/`Advance` split: the subsystems only compute rates,
//! the integrator in [`crate::sim`] advances the whole state). All state is
//! passed explicitly; nothing is cached between calls.
//!
//! | module | what it holds | states it owns |
//! |---|---|---|
//! | [`body`] | masses, CG and wheel positions; planar motion, heave/roll/pitch | x … r, distance |
//! | [`suspension`] | springs, dampers, bars, bump stops, link geometry; unsprung masses | bounce, bounce rate |
//! | [`tyres`] | the tyre model, its vertical spring, slips, force relaxation | lagged Fx, Fy |
//! | [`steering`] | ratio and column compliance | road-wheel angle |
//! | [`powertrain`] | engine, clutch, gearbox, drive shafts, differential | engine torque, angle, speed, shaft twist |
//! | [`brakes`] | brake torque, caliper pressure under ABS/EBD | brake pressures |
//! | [`wheels`] | wheel spin under drive, brake and tyre torques | wheel angle, spin speed |

pub mod body;
pub mod brakes;
pub mod powertrain;
pub mod start;
pub mod steering;
pub mod suspension;
pub mod tyres;
pub mod wheels;

pub use body::{ground_speed, Body};
pub use brakes::Brakes;
pub use powertrain::{engine_rpm, interp, Powertrain};
pub use start::initial_state;
pub use steering::Steering;
pub use suspension::Suspension;
pub use tyres::Tyres;
pub use wheels::Wheels;

use crate::params::VehicleParams;
use crate::track::Environment;

/// Standard gravity [m/s²].
pub const G: f64 = 9.806_65;

/// Number of states of the integrator (26 coordinates, their velocities where
/// they are second order, and the auxiliary brake-pressure and path states).
pub const N_STATES: usize = 46;

/// Index of each state in the state vector.
pub mod ix {
    pub const X: usize = 0;
    pub const Y: usize = 1;
    /// Heave of the sprung CG from static equilibrium [m].
    pub const Z: usize = 2;
    pub const ROLL: usize = 3;
    pub const PITCH: usize = 4;
    pub const YAW: usize = 5;
    /// Longitudinal velocity of the CG in the yaw frame [m/s].
    pub const U: usize = 6;
    /// Lateral velocity of the CG in the yaw frame [m/s].
    pub const V: usize = 7;
    pub const W: usize = 8;
    pub const ROLL_RATE: usize = 9;
    pub const PITCH_RATE: usize = 10;
    pub const YAW_RATE: usize = 11;
    pub const WHEEL_ANGLE: usize = 12;
    pub const WHEEL_SPEED: usize = 16;
    /// Bounce of each unsprung mass from static equilibrium [m].
    pub const BOUNCE: usize = 20;
    pub const BOUNCE_RATE: usize = 24;
    /// Lagged longitudinal tyre force in the wheel frame [N].
    pub const FX: usize = 28;
    /// Lagged lateral tyre force in the wheel frame [N].
    pub const FY: usize = 32;
    /// Road-wheel steer angle after the column compliance [rad].
    pub const STEER: usize = 36;
    /// Engine torque after its lag [N m].
    pub const ENGINE_TORQUE: usize = 37;
    pub const ENGINE_ANGLE: usize = 38;
    pub const ENGINE_SPEED: usize = 39;
    /// Twist of the drive shafts [rad] (wheel side).
    pub const SHAFT_TWIST: usize = 40;
    /// Normalised brake pressure of each wheel, [0, 1] (auxiliary).
    pub const BRAKE_PRESSURE: usize = 41;
    /// Distance travelled by the CG [m] (auxiliary).
    pub const PATH: usize = 45;
}

pub type StateVector = [f64; N_STATES];

/// ABS modulator state of one wheel.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AbsMode {
    #[default]
    Apply,
    Hold,
    Release,
}

/// Discrete states held between controller samples (ECU and driver outputs).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Held {
    /// Gear engaged in the box now (0 during a shift).
    pub gear: i8,
    /// Clutch pedal as applied (driver or shift controller), [0, 1].
    pub clutch: f64,
    /// Throttle added by the shift controller (blip) or forced lift: `Some(x)` overrides.
    pub throttle_override: Option<f64>,
    pub abs: [AbsMode; 4],
    /// EBD holds the rear pressure.
    pub ebd_hold_rear: bool,
    /// Wheel locked (stick phase of the brake friction).
    pub locked: [bool; 4],
}

/// Everything the equations need at one instant besides the state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Inputs {
    pub steering_wheel_rad: f64,
    pub brake: f64,
    pub throttle: f64,
    pub handbrake: f64,
}

/// Quantities computed on the way, for recording and the controllers.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Outputs {
    pub ax_ms2: f64,
    pub ay_ms2: f64,
    pub fz_n: [f64; 4],
    pub slip_ratio: [f64; 4],
    pub slip_angle_rad: [f64; 4],
    pub engine_rpm: f64,
    pub drive_torque_nm: f64,
    pub brake_torque_nm: [f64; 4],
    pub road_wheel_angle_rad: f64,
    pub speed_ms: f64,
}

/// The surroundings of the car as the equations need them: one value for the
/// road's friction, the air and the wind (built once per run from the track's
/// [`Environment`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Surroundings {
    /// Road friction scale μ relative to the tyre data's reference surface [-].
    pub road_friction: f64,
    /// Air density [kg/m³].
    pub air_density_kgm3: f64,
    /// The wind's world components (x, y) [m/s].
    pub wind_world_ms: (f64, f64),
}

impl Surroundings {
    pub fn of(environment: &Environment) -> Surroundings {
        let direction = environment.wind_direction_deg.to_radians();
        Surroundings {
            road_friction: environment.road_friction,
            air_density_kgm3: environment.air_density_kgm3(),
            wind_world_ms: (
                environment.wind_speed_ms * direction.cos(),
                environment.wind_speed_ms * direction.sin(),
            ),
        }
    }
}

/// What the driver and the ECU sense at a controller sample (see [`Vehicle::sensors`]).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Sensors {
    pub speed_ms: f64,
    pub ax_ms2: f64,
    pub ay_ms2: f64,
    pub engine_rpm: f64,
    pub slip_ratio: [f64; 4],
}

/// The vehicle: its file and the subsystems built from it.
#[derive(Debug, Clone)]
pub struct Vehicle {
    pub params: VehicleParams,
    pub body: Body,
    pub suspension: Suspension,
    pub tyres: Tyres,
    pub steering: Steering,
    pub powertrain: Powertrain,
    pub brakes: Brakes,
    pub wheels: Wheels,
    /// Static load of each wheel [N].
    pub static_wheel_load_n: [f64; 4],
}

impl Vehicle {
    pub fn new(params: VehicleParams) -> Self {
        let static_wheel_load_n = Body::static_wheel_load_n(&params);
        let tyres = Tyres::new(&params, &static_wheel_load_n);
        let body = Body::new(&params, tyres.unloaded_radius_m);
        Vehicle {
            suspension: Suspension::new(&params, &body, &static_wheel_load_n),
            steering: Steering::new(&params),
            powertrain: Powertrain::new(&params),
            brakes: Brakes::new(&params),
            wheels: Wheels::new(&params),
            body,
            tyres,
            static_wheel_load_n,
            params,
        }
    }

    /// The forward gear with the most full-load force at the wheels at road
    /// speed `speed_ms` whose engine speed stays at or below `max_rpm` (the
    /// top gear if none does): the gear a driver picks for acceleration.
    /// Engine speed from the rolling radius at static load, clutch closed.
    pub fn gear_for_speed(&self, speed_ms: f64, max_rpm: f64) -> i8 {
        let pt = &self.params.powertrain;
        let wheel_rpm =
            speed_ms.max(0.0) / self.tyres.rolling_radius(0, 0.0) * 30.0 / std::f64::consts::PI;
        let mut best: Option<(i8, f64)> = None;
        for (i, &ratio) in pt.overall_ratios.iter().enumerate() {
            let rpm = wheel_rpm * ratio;
            if rpm > max_rpm {
                continue;
            }
            // the full-load torque alone (`engine_map` interpolates the drag map too)
            let force = powertrain::interp(&pt.full_load_torque, rpm.max(pt.idle_rpm)) * ratio;
            if best.is_none_or(|(_, f)| force > f) {
                best = Some((i as i8 + 1, force));
            }
        }
        best.map_or(pt.overall_ratios.len() as i8, |(g, _)| g)
    }

    /// The gear a driver asks for now, engaged in `gear` at `engine_rpm`:
    /// one up once the engine passes `max_rpm`; otherwise down to the gear of
    /// [`Vehicle::gear_for_speed`] (with `max_rpm − hysteresis_rpm`) only if
    /// the engine would turn at most that fast in it. Engine speeds in other
    /// gears are scaled from the present one, so wheel slip and tyre
    /// deflection are counted; the hysteresis keeps the choice from hunting.
    pub fn gear_choice(
        &self,
        gear: i8,
        speed_ms: f64,
        engine_rpm: f64,
        max_rpm: f64,
        hysteresis_rpm: f64,
    ) -> i8 {
        let n = self.params.powertrain.overall_ratios.len() as i8;
        let ratio_now = self.powertrain.ratio(gear);
        if gear < 1 || ratio_now <= 0.0 {
            return self.gear_for_speed(speed_ms, max_rpm - hysteresis_rpm);
        }
        let rpm_in = |k: i8| engine_rpm * self.powertrain.ratio(k) / ratio_now;
        if engine_rpm > max_rpm {
            return (gear + 1).min(n);
        }
        let g = self.gear_for_speed(speed_ms, max_rpm - hysteresis_rpm);
        if g > gear || (g < gear && rpm_in(g) <= max_rpm - hysteresis_rpm) {
            g
        } else {
            gear
        }
    }

    /// What the driver and the ECU sense at a controller sample. Each is a
    /// function of the state alone (the tyre forces are lagged states, the
    /// engine speed and the wheel speeds are states), so they are read before
    /// the new inputs are chosen, without the tyres' steady state: the same
    /// numbers [`Vehicle::derivatives`] puts in its [`Outputs`].
    pub fn sensors(&self, s: &StateVector, surroundings: &Surroundings) -> Sensors {
        let angles = body::BodyAngles::of(s);
        let forces = self.tyres.yaw_frame_forces(s, &angles.steer);
        let acceleration = self
            .body
            .acceleration(s, &forces, &angles.yaw, surroundings);
        Sensors {
            speed_ms: ground_speed(s),
            ax_ms2: acceleration.ax_ms2,
            ay_ms2: acceleration.ay_ms2,
            engine_rpm: engine_rpm(s),
            slip_ratio: self.tyres.slip_ratios(&self.body, s, &angles.steer),
        }
    }

    /// The right-hand side `ds/dt = f(t, s)`: each subsystem's forces and the
    /// rates of the states it owns, in the order they feed each other (the
    /// tyres' lagged forces and the suspension's deflections are states, so
    /// nothing here is implicit).
    pub fn derivatives(
        &self,
        s: &StateVector,
        inputs: &Inputs,
        held: &Held,
        surroundings: &Surroundings,
        ds: &mut StateVector,
        out: Option<&mut Outputs>,
    ) {
        let angles = body::BodyAngles::of(s);
        let loaded_radius_m: [f64; 4] =
            std::array::from_fn(|i| self.tyres.loaded_radius(i, s[ix::BOUNCE + i]));

        // Tyres: loads, slips, steady-state forces, relaxation of the lagged forces.
        let suspension_n = self.suspension.forces(&self.body, s, &angles);
        let contact = self
            .tyres
            .contact(&self.body, s, &angles, surroundings.road_friction);
        let (tyre_rates, aligning_moment_nm) = self.tyres.relaxation(s, &contact);
        tyre_rates.write(ds);

        // Body: the whole car's planar motion under the lagged tyre forces and the drag.
        let forces = self.tyres.yaw_frame_forces(s, &angles.steer);
        let acceleration = self
            .body
            .acceleration(s, &forces, &angles.yaw, surroundings);
        self.body
            .planar_rates(s, &angles, &forces, &aligning_moment_nm, &acceleration)
            .write(ds);

        // Suspension links and the sprung and unsprung masses.
        let links =
            self.suspension
                .link_forces(&self.body, &loaded_radius_m, &forces, &acceleration);
        self.body
            .sprung_rates(s, &angles, &suspension_n, &links.jacking_n, &acceleration)
            .write(ds);
        self.suspension
            .unsprung_rates(&self.body, s, &contact.load_n, &suspension_n, &links)
            .write(ds);

        // Steering column, powertrain, brakes, wheel spin.
        ds[ix::STEER] =
            self.steering
                .road_wheel_rate(s, inputs.steering_wheel_rad, &aligning_moment_nm);
        let (powertrain_rates, drive) = self.powertrain.rates(s, inputs.throttle, held);
        powertrain_rates.write(ds);
        let brake_torque_nm = self.brakes.torques(s, inputs);
        let torques = wheels::WheelTorques {
            shaft_nm: drive.shaft_torque_nm,
            brake_nm: &brake_torque_nm,
            tyre_load_n: &contact.load_n,
            loaded_radius_m: &loaded_radius_m,
        };
        self.wheels.rates(s, &torques, held).write(ds);
        brakes::write_pressure_rates(&self.brakes.pressure_rates(s, inputs, held), ds);

        if let Some(o) = out {
            *o = Outputs {
                ax_ms2: acceleration.ax_ms2,
                ay_ms2: acceleration.ay_ms2,
                fz_n: contact.load_n,
                slip_ratio: contact.slip_ratio,
                slip_angle_rad: contact.slip_angle_rad,
                engine_rpm: drive.engine_rpm,
                drive_torque_nm: drive.shaft_torque_nm,
                brake_torque_nm,
                road_wheel_angle_rad: s[ix::STEER],
                speed_ms: ground_speed(s),
            };
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::driver::{Driver, StartState};

    /// The controllers read the sensors before they choose the step's inputs;
    /// the recorder reads the outputs of the step's first RK stage. Both must
    /// be the same numbers, to the bit, in any state and whatever the inputs.
    #[test]
    fn sensors_are_the_outputs_of_the_equations() {
        let sc = crate::Scenario::baseline();
        let vehicle = &sc.vehicle;
        let start: StartState = sc.driver.start.clone();
        let first = crate::driver::PlanDriver::new(&sc.driver).inputs(0.0);
        let (s0, held) = initial_state(vehicle, (3.0, -2.0, 0.4), &start, &first);
        for k in 0..50 {
            let f = k as f64;
            let mut s = s0;
            s[ix::YAW] += 0.9 * f; // whole turns too
            s[ix::V] = 0.3 * (f * 0.7).sin();
            s[ix::YAW_RATE] = 0.5 * (f * 1.3).cos();
            s[ix::STEER] = 0.08 * (f * 0.9).sin();
            s[ix::ROLL] = 0.02 * (f * 0.5).sin();
            s[ix::PITCH] = 0.01 * (f * 0.4).cos();
            for i in 0..4 {
                s[ix::FX + i] = 800.0 * (f + i as f64).sin();
                s[ix::FY + i] = -1500.0 * (0.6 * f + i as f64).cos();
                s[ix::WHEEL_SPEED + i] *= 1.0 + 0.05 * (f * 0.3 + i as f64).sin();
            }
            s[ix::ENGINE_SPEED] *= 1.0 + 0.1 * (f * 0.2).sin();
            let inputs = Inputs {
                steering_wheel_rad: 0.4 * (f * 0.1).sin(),
                brake: if k % 3 == 0 { 0.7 } else { 0.0 },
                throttle: if k % 3 == 1 { 1.0 } else { 0.2 },
                handbrake: 0.0,
            };
            let surroundings = Surroundings {
                road_friction: 0.9,
                air_density_kgm3: 1.2,
                wind_world_ms: (3.0, -4.0),
            };
            let mut ds = [0.0; N_STATES];
            let mut out = Outputs::default();
            vehicle.derivatives(&s, &inputs, &held, &surroundings, &mut ds, Some(&mut out));
            let sensed = vehicle.sensors(&s, &surroundings);
            assert_eq!(sensed.speed_ms.to_bits(), out.speed_ms.to_bits());
            assert_eq!(sensed.ax_ms2.to_bits(), out.ax_ms2.to_bits(), "ax at {k}");
            assert_eq!(sensed.ay_ms2.to_bits(), out.ay_ms2.to_bits(), "ay at {k}");
            assert_eq!(sensed.engine_rpm.to_bits(), out.engine_rpm.to_bits());
            assert_eq!(
                sensed.slip_ratio.map(f64::to_bits),
                out.slip_ratio.map(f64::to_bits)
            );
        }
    }

    /// Each subsystem writes the rates of the states it owns and no other:
    /// the owners' ranges cover the state vector exactly once.
    #[test]
    fn every_state_has_exactly_one_owner() {
        let owners = [
            ("body", body::STATES),
            ("body", body::DISTANCE_STATE),
            ("suspension", suspension::STATES),
            ("tyres", tyres::STATES),
            ("steering", steering::STATES),
            ("powertrain", powertrain::STATES),
            ("brakes", brakes::STATES),
            ("wheels", wheels::STATES),
        ];
        let mut owner: [Option<&str>; N_STATES] = [None; N_STATES];
        for (name, range) in owners {
            for k in range {
                assert!(owner[k].is_none(), "state {k}: {name} and {:?}", owner[k]);
                owner[k] = Some(name);
            }
        }
        assert!(owner.iter().all(Option::is_some), "unowned: {owner:?}");
    }

    /// The derivatives fill every state's rate: written over a vector of NaN,
    /// none is left.
    #[test]
    fn the_derivatives_write_every_rate() {
        let sc = crate::Scenario::baseline();
        let start: StartState = sc.driver.start.clone();
        let first = crate::driver::PlanDriver::new(&sc.driver).inputs(0.0);
        let (s, held) = initial_state(&sc.vehicle, (0.0, 0.0, 0.0), &start, &first);
        let inputs = Inputs {
            steering_wheel_rad: 0.1,
            brake: 0.3,
            throttle: 0.5,
            handbrake: 0.2,
        };
        let surroundings = Surroundings::of(sc.track.environment());
        let mut ds = [f64::NAN; N_STATES];
        sc.vehicle
            .derivatives(&s, &inputs, &held, &surroundings, &mut ds, None);
        assert!(ds.iter().all(|x| x.is_finite()), "{ds:?}");
    }
}
