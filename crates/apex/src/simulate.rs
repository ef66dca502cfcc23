//! `apex simulate`: one manoeuvre, its summary, time series and figures.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{anyhow, Context};
use apex_sim::{defaults, Scenario, SimConfig, SimResult};
use clap::Args;
use serde_json::json;

use crate::cli_error::{CliResult, InputContext, RuntimeContext};
use crate::output::write;
use apex_figures as figures;

#[derive(Args)]
pub struct SimulateArgs {
    /// Vehicle file (TOML); default: the built-in Focus ST170.
    #[arg(long)]
    pub vehicle: Option<PathBuf>,
    /// Track file: a segment track (TOML; default: the built-in right-hand
    /// opening corner) or a surveyed circuit (`.csv`, with `--section`).
    #[arg(long)]
    pub track: Option<PathBuf>,
    /// Driver file (TOML); default: the paper's baseline driver (a segment
    /// track) or the closed-loop driver (a circuit).
    #[arg(long)]
    pub driver: Option<PathBuf>,
    /// On a circuit: the section FROM:TO in metres along the lap (it may wrap
    /// past the start line), driven by the closed-loop driver.
    #[arg(long, allow_hyphen_values = true)]
    pub section: Option<String>,
    /// On a circuit: the reference line (`centre`, `raceline` or a file).
    #[arg(long)]
    pub line: Option<String>,
    /// On a circuit: import and section rules with the environment (TOML).
    #[arg(long)]
    pub circuit_settings: Option<PathBuf>,
    /// On a circuit: road friction scale μ in place of the settings'.
    #[arg(long)]
    pub road_friction: Option<f64>,
    /// On a circuit: where measured envelopes are kept.
    #[arg(long)]
    pub cache: Option<PathBuf>,
    /// Decision vector replacing the driver's plan and start offset: a JSON
    /// array of 20 numbers (order: `apex_sim::DECISION_NAMES`, see docs/), or a
    /// path to a file holding one.
    #[arg(long)]
    pub decision: Option<String>,
    /// Integrator step [s].
    #[arg(long, default_value_t = apex_sim::sim::DEFAULT_DT_S, allow_negative_numbers = true)]
    pub dt: f64,
    /// Output folder (created if missing).
    #[arg(long)]
    pub out: PathBuf,
}

/// Reads a data file, or the built-in text when no path is given.
pub fn read_or_default(
    path: &Option<PathBuf>,
    builtin: &'static str,
    name: &str,
) -> CliResult<(String, String)> {
    match path {
        Some(p) => {
            let text = std::fs::read_to_string(p)
                .with_context(|| format!("reading {}", p.display()))
                .input_err()?;
            Ok((p.display().to_string(), text))
        }
        None => Ok((format!("built-in {name}"), builtin.to_string())),
    }
}

/// Loads the scenario from the three optional files.
pub fn load_scenario(
    vehicle: &Option<PathBuf>,
    track: &Option<PathBuf>,
    driver: &Option<PathBuf>,
) -> CliResult<Scenario> {
    let v = read_or_default(vehicle, defaults::VEHICLE_TOML, "vehicle.toml")?;
    let t = read_or_default(track, defaults::TRACK_TOML, "track.toml")?;
    let d = read_or_default(driver, defaults::DRIVER_TOML, "driver.toml")?;
    Scenario::from_named_toml((&v.0, &v.1), (&t.0, &t.1), (&d.0, &d.1)).input_err()
}

/// Parses `--decision`: inline JSON array or a file holding one.
fn parse_decision(arg: &str) -> CliResult<Vec<f64>> {
    let trimmed = arg.trim_start();
    let (source, text) = if trimmed.starts_with('[') {
        ("--decision".to_string(), arg.to_string())
    } else {
        let text = std::fs::read_to_string(arg)
            .with_context(|| format!("reading decision file {arg}"))
            .input_err()?;
        (arg.to_string(), text)
    };
    serde_json::from_str::<Vec<f64>>(&text)
        .map_err(|e| {
            anyhow!(
                "{source}: expected a JSON array of {} numbers: {e}",
                apex_sim::DECISION_NAMES.len()
            )
        })
        .input_err()
}

pub fn run(args: SimulateArgs) -> CliResult {
    let is_circuit = args
        .track
        .as_ref()
        .and_then(|t| t.extension())
        .is_some_and(|e| e.eq_ignore_ascii_case("csv"));
    if is_circuit {
        let Some(section) = &args.section else {
            return Err(anyhow!(
                "--track {}: a circuit needs --section FROM:TO (or use `apex lap` for a whole lap)",
                args.track
                    .as_ref()
                    .map_or(String::new(), |t| t.display().to_string())
            ))
            .input_err();
        };
        if args.decision.is_some() {
            return Err(anyhow!(
                "--decision: a circuit section is driven by the closed-loop driver, not by a decision vector"
            ))
            .input_err();
        }
        let circuit_args = crate::circuit::CircuitArgs {
            track: args.track.clone(),
            line: args.line.clone(),
            vehicle: args.vehicle.clone(),
            driver: args.driver.clone(),
            circuit_settings: args.circuit_settings.clone(),
            road_friction: args.road_friction,
            cache: args.cache.clone(),
            no_cache: false,
            dt: args.dt,
        };
        return crate::circuit::simulate_section(&circuit_args, section, &args.out);
    }
    for (flag, given) in [
        ("--section", args.section.is_some()),
        ("--line", args.line.is_some()),
        ("--circuit-settings", args.circuit_settings.is_some()),
        ("--road-friction", args.road_friction.is_some()),
    ] {
        if given {
            return Err(anyhow!(
                "{flag} applies to a circuit (--track FILE.csv), not to a segment track"
            ))
            .input_err();
        }
    }
    let scenario = load_scenario(&args.vehicle, &args.track, &args.driver)?;
    let config = SimConfig {
        dt_s: args.dt,
        record_interval_s: Some(0.01_f64.max(args.dt)),
        enforce_track: true,
    };
    if !(args.dt.is_finite() && args.dt > 0.0 && args.dt <= apex_sim::sim::MAX_DT_S) {
        return Err(anyhow!(
            "--dt {} is invalid: it must be positive and at most {} s",
            args.dt,
            apex_sim::sim::MAX_DT_S
        ))
        .input_err();
    }
    let started = Instant::now();
    let result = match &args.decision {
        Some(d) => {
            let d = parse_decision(d)?;
            scenario.run_decision(&d, &config).input_err()?
        }
        None => scenario.run(&config).input_err()?,
    };
    let wall_ms = started.elapsed().as_secs_f64() * 1e3;
    write_outputs(&args.out, &scenario, &result, wall_ms)?;
    print_summary(&result, wall_ms, &args.out);
    refuse_diverged(
        &result.summary,
        &scenario.vehicle,
        scenario.track.environment(),
        args.dt,
    )
}

/// A run that went numerically wrong is no result, whatever it wrote: exit 1,
/// with the step the car's stiffest mode allows when the step is the cause.
pub fn refuse_diverged(
    summary: &apex_sim::Summary,
    vehicle: &apex_sim::Vehicle,
    environment: &apex_sim::track::Environment,
    dt_s: f64,
) -> CliResult {
    let Some(v) = summary
        .violations
        .iter()
        .find(|v| v.kind == apex_sim::ViolationKind::Diverged)
    else {
        return Ok(());
    };
    let speed = (summary.start_speed_kmh / 3.6).max(5.0);
    let advice = apex_sim::stability::step_advice(vehicle, environment, speed, dt_s);
    let hint = if advice.stable {
        String::new()
    } else {
        format!(
            "; this car's stiffest mode (λ = {:.0} ± {:.0}i 1/s: {}) needs dt ≤ {:.2} ms, try --dt {:.4}",
            advice.stiffest.re,
            advice.stiffest.im.abs(),
            advice.stiffest.states.join(", "),
            advice.max_stable_dt_s * 1e3,
            0.9 * advice.max_stable_dt_s
        )
    };
    Err(anyhow!("the simulation is not valid: {}{hint}", v.detail)).runtime_err()
}

/// `summary.json`, `timeseries.csv` and the figures.
pub fn write_outputs(
    dir: &Path,
    scenario: &Scenario,
    result: &SimResult,
    wall_ms: f64,
) -> CliResult {
    crate::output::create_dir(dir)?;
    let mut summary = serde_json::to_value(&result.summary).runtime_err()?;
    summary["wall_time_ms"] = json!(wall_ms);
    summary["vehicle"] = json!(scenario.vehicle.params.name);
    summary["track"] = json!(scenario.track.name());
    write(
        dir,
        "summary.json",
        &(serde_json::to_string_pretty(&summary).runtime_err()? + "\n"),
    )?;
    write(
        dir,
        "timeseries.csv",
        &apex_sim::timeseries_csv(&result.trace),
    )?;
    let runs = [figures::Run {
        label: "simulation",
        trace: &result.trace,
        baseline_style: false,
    }];
    for (name, svg) in figures::all(&scenario.track, &runs).runtime_err()? {
        write(dir, name, &svg)?;
    }
    Ok(())
}

fn print_summary(r: &SimResult, wall_ms: f64, out: &Path) {
    let s = &r.summary;
    match (s.section_time_s, s.exit_speed_kmh, &s.stopped) {
        (Some(t), Some(v), _) => {
            println!("section time  {t:8.3} s      exit speed   {v:6.1} km/h")
        }
        (_, _, Some(p)) => println!(
            "did not reach C: stopped at s = {:.1} m after {:.2} s ({:.1} km/h)",
            p.s_m, p.time_s, p.speed_kmh
        ),
        _ => println!("did not reach C"),
    }
    println!(
        "start speed   {:8.1} km/h   min speed    {:6.1} km/h",
        s.start_speed_kmh, s.min_speed_kmh
    );
    println!(
        "path length   {:8.1} m      peak decel   {:6.2} m/s²",
        s.path_length_m, s.peak_decel_ms2
    );
    println!(
        "peak lat acc  {:8.2} m/s²   peak yaw     {:6.1} °/s",
        s.peak_lateral_acc_ms2, s.peak_yaw_rate_degs
    );
    println!(
        "rear slip     {:8.1} °      max offset   {:6.2} m",
        s.peak_rear_slip_deg, s.max_track_deviation_m
    );
    if s.feasible {
        println!("feasible: yes ({} steps, {wall_ms:.1} ms)", s.steps);
    } else {
        println!("feasible: NO ({} steps, {wall_ms:.1} ms)", s.steps);
        for v in &s.violations {
            println!("  - {:?}: {}", v.kind, v.detail);
        }
    }
    println!(
        "wrote {}/summary.json, timeseries.csv, track_map.svg, time_histories.svg, gg_diagram.svg",
        out.display()
    );
}
