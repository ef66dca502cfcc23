//! Test drivers and tracks shared by the validation tests.
#![allow(dead_code)]

use apex_sim::driver::{Driver, DriverInputs, Observation};
use apex_sim::track::{Segment, TrackParams};
use apex_sim::{Scenario, Track};

/// A long straight, wide enough to be an open plane.
pub fn open_straight(base: &Scenario, length_m: f64) -> Track {
    let mut p: TrackParams = base.track.params().expect("a segment track").clone();
    p.segments = vec![Segment::Straight { length_m }];
    p.curbs.clear();
    p.width_m = 49.0;
    p.point_b_m = 0.5 * length_m;
    p.point_c_m = length_m - 1.0;
    p.time_cap_s = 60.0;
    Track::new("open straight", p).unwrap()
}

/// The same on dry asphalt (road friction 1: the tyre data's reference surface),
/// where press figures are measured.
pub fn dry_straight(base: &Scenario, length_m: f64) -> Track {
    let mut p = open_straight(base, length_m)
        .params()
        .expect("a segment track")
        .clone();
    p.environment.road_friction = 1.0;
    Track::new("dry straight", p).unwrap()
}

/// A press-test standing start: revs held near `launch_rpm` by slipping the
/// clutch until it is fully engaged, throttle modulated to hold the front wheels
/// near peak slip (as a test driver does), upshift at `shift_rpm`.
pub struct LaunchDriver {
    pub launch_rpm: f64,
    pub shift_rpm: f64,
    gear: i8,
    throttle: f64,
    clutch: f64,
}

impl LaunchDriver {
    pub fn new(launch_rpm: f64, shift_rpm: f64) -> Self {
        LaunchDriver {
            launch_rpm,
            shift_rpm,
            gear: 1,
            throttle: 1.0,
            clutch: 1.0,
        }
    }
}

/// Slip ratio a test driver aims for: near the tyre's longitudinal peak.
const TARGET_SLIP: f64 = 0.12;

impl Driver for LaunchDriver {
    fn sample(&mut self, obs: &Observation) {
        if obs.gear == self.gear
            && obs.engine_rpm > self.shift_rpm
            && self.gear < 6
            && obs.drive_slip < 0.3
        {
            self.gear += 1;
        }
        let step = if obs.drive_slip > TARGET_SLIP {
            -0.08
        } else {
            0.04
        };
        self.throttle = (self.throttle + step).clamp(0.3, 1.0);
        if self.clutch > 0.0 {
            // Let the clutch out while the engine is above the launch speed.
            self.clutch =
                (self.clutch - 0.02 * (obs.engine_rpm - self.launch_rpm) / 1000.0).clamp(0.0, 1.0);
            if obs.speed_ms > 8.0 {
                self.clutch = 0.0;
            }
        }
    }
    fn inputs(&self, _t: f64) -> DriverInputs {
        DriverInputs {
            throttle: self.throttle,
            clutch: self.clutch,
            gear: self.gear,
            ..Default::default()
        }
    }
}

/// Holds a speed with a PI throttle/brake controller and follows a steering
/// function of time.
pub struct SpeedHoldDriver<F: Fn(f64) -> f64> {
    pub target_ms: f64,
    pub steering_rad: F,
    pub gear: i8,
    integral: f64,
    throttle: f64,
}

impl<F: Fn(f64) -> f64> SpeedHoldDriver<F> {
    pub fn new(target_ms: f64, gear: i8, steering_rad: F) -> Self {
        SpeedHoldDriver {
            target_ms,
            steering_rad,
            gear,
            integral: 0.0,
            throttle: 0.2,
        }
    }
}

impl<F: Fn(f64) -> f64> Driver for SpeedHoldDriver<F> {
    fn sample(&mut self, obs: &Observation) {
        let err = self.target_ms - obs.speed_ms;
        self.integral = (self.integral + err * 0.005).clamp(-20.0, 20.0);
        self.throttle = (0.25 + 0.4 * err + 0.3 * self.integral).clamp(0.0, 1.0);
    }
    fn inputs(&self, t: f64) -> DriverInputs {
        DriverInputs {
            steering_wheel_rad: (self.steering_rad)(t),
            throttle: self.throttle,
            gear: self.gear,
            ..Default::default()
        }
    }
}
