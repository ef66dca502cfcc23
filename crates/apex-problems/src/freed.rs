//! Vehicle parameters freed as decision variables, by dotted path into the
//! vehicle file (`brakes.front_bias`, `suspension.anti_roll_rear_n_per_m`):
//! the paper's closing idea of optimising chassis and driving together. One
//! implementation for every problem that offers it.

use apex_opt::Variable;
use apex_sim::VehicleParams;

/// Reads a number at a dotted path of a JSON value.
fn get_path<'a>(v: &'a serde_json::Value, path: &str) -> Option<&'a serde_json::Value> {
    path.split('.').try_fold(v, |node, key| node.get(key))
}

fn set_path(v: &mut serde_json::Value, path: &str, x: f64) -> bool {
    let mut node = v;
    for key in path.split('.') {
        match node.get_mut(key) {
            Some(n) => node = n,
            None => return false,
        }
    }
    match serde_json::Number::from_f64(x) {
        Some(n) => {
            *node = serde_json::Value::Number(n);
            true
        }
        None => false,
    }
}

/// The freed parameters of one vehicle file.
#[derive(Debug, Clone)]
pub struct FreedParameters {
    /// The vehicle file as JSON, to set values by path.
    vehicle_json: serde_json::Value,
    paths: Vec<String>,
}

impl FreedParameters {
    /// Frees `paths` of `params`, each within ± `fraction` of its value in the
    /// file: the variables (named `vehicle.PATH`) and their baseline values.
    /// Both ends of every range are checked to make a valid car.
    pub fn new(
        params: &VehicleParams,
        paths: &[String],
        fraction: f64,
    ) -> Result<(FreedParameters, Vec<Variable>, Vec<f64>), String> {
        let vehicle_json = serde_json::to_value(params).map_err(|e| e.to_string())?;
        let mut variables = Vec::new();
        let mut baseline = Vec::new();
        for path in paths {
            let b = get_path(&vehicle_json, path)
                .and_then(serde_json::Value::as_f64)
                .ok_or_else(|| {
                    format!("vehicle parameter `{path}` is not a number in the vehicle file")
                })?;
            if b == 0.0 {
                return Err(format!(
                    "vehicle parameter `{path}` is 0: give it a value to vary around"
                ));
            }
            let (lo, hi) = ((1.0 - fraction) * b, (1.0 + fraction) * b);
            let (lo, hi) = (lo.min(hi), lo.max(hi));
            // Check that both ends make a valid car before the optimiser tries them.
            for end in [lo, hi] {
                let mut v = vehicle_json.clone();
                set_path(&mut v, path, end);
                let p: VehicleParams = serde_json::from_value(v).map_err(|e| e.to_string())?;
                p.validate("vehicle")
                    .map_err(|e| format!("`{path}` = {end}: {e}"))?;
            }
            variables.push(Variable::real(format!("vehicle.{path}"), lo, hi));
            baseline.push(b);
        }
        Ok((
            FreedParameters {
                vehicle_json,
                paths: paths.to_vec(),
            },
            variables,
            baseline,
        ))
    }

    /// How many parameters are freed.
    pub fn len(&self) -> usize {
        self.paths.len()
    }

    pub fn is_empty(&self) -> bool {
        self.paths.is_empty()
    }

    /// The vehicle with the freed parameters set to `values` (in path order).
    pub fn vehicle(&self, values: &[f64]) -> Result<VehicleParams, String> {
        let mut v = self.vehicle_json.clone();
        for (path, &value) in self.paths.iter().zip(values) {
            if !set_path(&mut v, path, value) {
                return Err(format!("cannot set vehicle parameter `{path}` to {value}"));
            }
        }
        let params: VehicleParams = serde_json::from_value(v).map_err(|e| e.to_string())?;
        params.validate("vehicle").map_err(|e| e.to_string())?;
        Ok(params)
    }
}
