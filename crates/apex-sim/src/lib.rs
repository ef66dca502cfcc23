//! # apex-sim — the driver–vehicle–road model of Apex
//!
//! A spatial model of a front-wheel-drive race car with 26 generalised
//! coordinates (Maniowski 2015, Table 1): car body 6, wheel spin 4,
//! suspension bounce 4, tyre force lags 4 + 4, steering compliance 1 and
//! powertrain 3 (engine torque lag, engine rotation, drive-shaft twist),
//! driven by an open-loop driver through a track section.
//!
//! The crate is pure and synchronous: no I/O, no clock, no threads. Data
//! files are parsed from strings the caller supplies; the built-in defaults
//! are compiled in from `data/` ([`defaults`]). The same inputs give
//! bit-identical outputs.
//!
//! Subsystems, each its own module: [`tyre`] (the [`tyre::TyreModel`] trait and
//! Magic Formula 5.2), [`track`] (geometry and projection), [`driver`]
//! (piecewise-linear plans and the [`driver::Driver`] trait), [`model`]
//! (suspension, steering, powertrain, brakes, aero: the equations of motion)
//! and [`sim`] (integration, controllers, events, summary).

// The physics indexes several per-wheel arrays in step (x[i], y[i], fz[i], …):
// an index loop reads like the equations.
#![allow(clippy::needless_range_loop)]

pub mod circuit;
pub mod closed_loop;
mod cyclic_band;
pub mod driver;
pub mod envelope;
mod lanes;
pub mod lap;
pub mod line;
pub mod model;
pub mod params;
mod periodic;
pub mod qss;
pub mod sim;
pub mod spline;
pub mod stability;
pub mod track;
pub mod tyre;

pub use driver::{
    Driver, DriverFile, DriverInputs, DriverPlan, PlanDriver, StartState, DECISION_NAMES,
};
pub use model::Vehicle;
pub use params::VehicleParams;
pub use sim::{
    simulate, timeseries_csv, SimConfig, SimResult, Split, StopPoint, Summary, TraceRow, Violation,
    ViolationKind,
};
pub use track::Track;

/// A data file that could not be used. Every variant names the file and,
/// where it applies, the field.
#[derive(Debug, thiserror::Error)]
pub enum ParamError {
    #[error("{file}: {message}")]
    Parse { file: String, message: String },
    #[error("{file}: field `{field}`: {reason}")]
    Invalid {
        file: String,
        field: String,
        reason: String,
    },
}

impl ParamError {
    pub(crate) fn parse(file: &str, e: toml::de::Error) -> Self {
        ParamError::Parse {
            file: file.to_string(),
            message: e.to_string().trim_end().to_string(),
        }
    }
    pub(crate) fn invalid(file: &str, field: &str, reason: impl Into<String>) -> Self {
        ParamError::Invalid {
            file: file.to_string(),
            field: field.to_string(),
            reason: reason.into(),
        }
    }
}

/// A run that could not start (bad options). A run that starts always ends
/// in a [`SimResult`], feasible or with its violations.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    #[error("time step dt = {dt_s} s is invalid: it must be positive and at most {max_s} s")]
    InvalidStep { dt_s: f64, max_s: f64 },
    #[error("record interval {0} s is invalid: it must be positive")]
    InvalidRecordInterval(f64),
    #[error("invalid start: {0}")]
    InvalidStart(String),
}

/// The built-in data: the paper's car, the reconstructed corner, the baseline driver.
pub mod defaults {
    /// `data/vehicles/focus_st170.toml`.
    pub const VEHICLE_TOML: &str = include_str!("../../../data/vehicles/focus_st170.toml");
    /// `data/tracks/opening_corner_rh.toml`.
    pub const TRACK_TOML: &str = include_str!("../../../data/tracks/opening_corner_rh.toml");
    /// `data/drivers/baseline.toml`.
    pub const DRIVER_TOML: &str = include_str!("../../../data/drivers/baseline.toml");
    /// `data/drivers/closed_loop.toml`: the closed-loop driver of circuits.
    pub const CLOSED_LOOP_DRIVER_TOML: &str =
        include_str!("../../../data/drivers/closed_loop.toml");
    /// `data/tracks/circuit.toml`: how surveyed circuits are imported and cut into sections.
    pub const CIRCUIT_SETTINGS_TOML: &str = include_str!("../../../data/tracks/circuit.toml");
    /// The surveyed circuits shipped in `data/tracks/racetrack-database/`
    /// (TUMFTM racetrack-database, LGPL-3.0): name, centre line with widths,
    /// racing line. Jobs name them instead of sending the files.
    pub const CIRCUITS: [(&str, &str, &str); 3] = [
        (
            "BrandsHatch",
            include_str!("../../../data/tracks/racetrack-database/BrandsHatch.csv"),
            include_str!("../../../data/tracks/racetrack-database/BrandsHatch_raceline.csv"),
        ),
        (
            "Oschersleben",
            include_str!("../../../data/tracks/racetrack-database/Oschersleben.csv"),
            include_str!("../../../data/tracks/racetrack-database/Oschersleben_raceline.csv"),
        ),
        (
            "Norisring",
            include_str!("../../../data/tracks/racetrack-database/Norisring.csv"),
            include_str!("../../../data/tracks/racetrack-database/Norisring_raceline.csv"),
        ),
    ];

    /// A shipped circuit's files by name (case-insensitive): `(centre, raceline)`.
    pub fn circuit(name: &str) -> Option<(&'static str, &'static str)> {
        CIRCUITS
            .iter()
            .find(|c| c.0.eq_ignore_ascii_case(name))
            .map(|c| (c.1, c.2))
    }

    /// File names under which `apex defaults export` writes them.
    pub const FILES: [(&str, &str); 5] = [
        ("vehicle.toml", VEHICLE_TOML),
        ("track.toml", TRACK_TOML),
        ("driver.toml", DRIVER_TOML),
        ("closed_loop.toml", CLOSED_LOOP_DRIVER_TOML),
        ("circuit.toml", CIRCUIT_SETTINGS_TOML),
    ];
}

/// A car, a track and a driver file: everything one run needs.
#[derive(Debug, Clone)]
pub struct Scenario {
    pub vehicle: Vehicle,
    pub track: Track,
    pub driver: DriverFile,
}

impl Scenario {
    /// The paper's baseline: built-in car, track and driver.
    pub fn baseline() -> Self {
        // The defaults are compiled in and covered by tests; failing here is a build defect.
        Self::from_toml(
            defaults::VEHICLE_TOML,
            defaults::TRACK_TOML,
            defaults::DRIVER_TOML,
        )
        .expect("built-in data files are valid")
    }

    /// From the three files' texts (names for messages are the default file names).
    pub fn from_toml(vehicle: &str, track: &str, driver: &str) -> Result<Self, ParamError> {
        Self::from_named_toml(
            ("vehicle.toml", vehicle),
            ("track.toml", track),
            ("driver.toml", driver),
        )
    }

    /// From `(file name, text)` pairs; the names appear in error messages.
    pub fn from_named_toml(
        vehicle: (&str, &str),
        track: (&str, &str),
        driver: (&str, &str),
    ) -> Result<Self, ParamError> {
        let v = VehicleParams::from_toml(vehicle.0, vehicle.1)?;
        let t = Track::from_toml(track.0, track.1)?;
        let d = DriverFile::from_toml(driver.0, driver.1)?;
        let n_gears = v.powertrain.overall_ratios.len() as i8;
        if d.start.gear > n_gears {
            return Err(ParamError::invalid(
                driver.0,
                "start.gear",
                format!("the car has only {n_gears} gears"),
            ));
        }
        if d.plan.corner_gear > n_gears {
            return Err(ParamError::invalid(
                driver.0,
                "plan.corner_gear",
                format!("the car has only {n_gears} gears"),
            ));
        }
        Ok(Scenario {
            vehicle: Vehicle::new(v),
            track: t,
            driver: d,
        })
    }

    /// Runs the driver file as it is.
    pub fn run(&self, config: &SimConfig) -> Result<SimResult, SimError> {
        let mut driver = PlanDriver::new(&self.driver);
        simulate(
            &self.vehicle,
            &self.track,
            &self.driver.start,
            &mut driver,
            config,
        )
    }

    /// Runs with the 20-component decision vector in place of the plan and Ay.
    pub fn run_decision(
        &self,
        decision: &[f64],
        config: &SimConfig,
    ) -> Result<SimResult, DecisionError> {
        let d = self
            .driver
            .with_decision("decision", decision)
            .map_err(DecisionError::Invalid)?;
        let n_gears = self.vehicle.params.powertrain.overall_ratios.len() as i8;
        if d.plan.corner_gear > n_gears {
            return Err(DecisionError::Invalid(ParamError::invalid(
                "decision",
                "corner_gear",
                format!("the car has only {n_gears} gears"),
            )));
        }
        let mut driver = PlanDriver::new(&d);
        simulate(&self.vehicle, &self.track, &d.start, &mut driver, config)
            .map_err(DecisionError::Sim)
    }

    /// The left-hand mirror image of this scenario.
    pub fn mirrored(&self) -> Scenario {
        Scenario {
            vehicle: self.vehicle.clone(),
            track: self.track.mirrored(),
            driver: self.driver.mirrored(),
        }
    }
}

/// A decision vector that could not be run.
#[derive(Debug, thiserror::Error)]
pub enum DecisionError {
    #[error(transparent)]
    Invalid(ParamError),
    #[error(transparent)]
    Sim(SimError),
}
