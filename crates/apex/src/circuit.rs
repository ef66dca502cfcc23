//! Real circuits on the command line: `apex track show`, `apex lap`,
//! `apex lap qss`, and the section baseline of `apex simulate --track FILE.csv
//! --section FROM:TO`. Everything is read and checked before anything is
//! written, so bad input (exit 2) leaves no files.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{anyhow, Context};
use apex_sim::circuit::{Circuit, CircuitSettings, ReferenceLine, SectionSpec};
use apex_sim::closed_loop::ClosedLoopFile;
use apex_sim::envelope::{self, Envelope};
use apex_sim::lap::{drive_lap, drive_section, DrivenRun, LapBound, LapPlan};
use apex_sim::qss::QssProfile;
use apex_sim::{defaults, SimConfig, Vehicle, VehicleParams};
use clap::{Args, Subcommand};
use serde_json::json;

use crate::cli_error::{CliResult, InputContext, RuntimeContext};
use crate::output::{create_dir, write};
use crate::simulate::read_or_default;
use apex_figures as figures;

/// The inputs every circuit command shares.
#[derive(Args, Clone)]
pub struct CircuitArgs {
    /// Circuit file in the racetrack-database format (`# x_m,y_m,w_tr_right_m,w_tr_left_m`).
    #[arg(long)]
    pub track: Option<PathBuf>,
    /// Reference line: `centre`, `raceline` (NAME_raceline.csv beside the track
    /// file), or a file (`# x_m,y_m` points or `# s_m,n_m` offsets). Default:
    /// the raceline if there is one, else the centre line.
    #[arg(long)]
    pub line: Option<String>,
    /// Vehicle file (TOML); default: the built-in Focus ST170.
    #[arg(long)]
    pub vehicle: Option<PathBuf>,
    /// Closed-loop driver file (TOML); default: data/drivers/closed_loop.toml.
    #[arg(long)]
    pub driver: Option<PathBuf>,
    /// Import and section rules with the environment (TOML); default: data/tracks/circuit.toml.
    #[arg(long)]
    pub circuit_settings: Option<PathBuf>,
    /// Road friction scale μ in place of the settings' (0.05, 3].
    #[arg(long)]
    pub road_friction: Option<f64>,
    /// Where measured envelopes are kept (default: $APEX_CACHE_DIR, else
    /// $XDG_CACHE_HOME/apex, else ~/.cache/apex).
    #[arg(long)]
    pub cache: Option<PathBuf>,
    /// Measure the car's envelope again instead of reading a cached one.
    #[arg(long)]
    pub no_cache: bool,
    /// Integrator step [s].
    #[arg(long, default_value_t = apex_sim::sim::DEFAULT_DT_S, allow_negative_numbers = true)]
    pub dt: f64,
}

#[derive(Args)]
pub struct TrackArgs {
    #[command(subcommand)]
    pub action: TrackAction,
}

#[derive(Subcommand)]
pub enum TrackAction {
    /// Length, widths and corners of a circuit file; writes track.svg.
    Show {
        /// Circuit file in the racetrack-database format.
        file: PathBuf,
        /// Import rules (TOML); default: data/tracks/circuit.toml.
        #[arg(long)]
        circuit_settings: Option<PathBuf>,
        /// Output folder for track.svg.
        #[arg(long, default_value = ".")]
        out: PathBuf,
        /// Print JSON instead of the table.
        #[arg(long)]
        json: bool,
    },
}

#[derive(Args)]
#[command(args_conflicts_with_subcommands = true)]
pub struct LapArgs {
    #[command(subcommand)]
    pub action: Option<LapAction>,
    #[command(flatten)]
    pub circuit: CircuitArgs,
    /// Output folder (created if missing).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

#[derive(Subcommand)]
pub enum LapAction {
    #[command(flatten)]
    Service(crate::client::LapServiceAction),
    /// Optimise every section of the lap in turn and chain them into one lap.
    Optimize {
        #[command(flatten)]
        circuit: CircuitArgs,
        /// The sections: `auto` (one per corner) or a CSV file of `# from_m,to_m`
        /// rows covering the lap from the start line in order.
        #[arg(long, default_value = "auto")]
        sections: String,
        /// NSGA-II population of each section.
        #[arg(long, default_value_t = 30)]
        population: usize,
        /// Evaluations of each section (whole generations).
        #[arg(long, default_value_t = 930)]
        evaluations_per_section: u64,
        /// Seed (section k is searched with seed + k).
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Distance between the line's knots [m].
        #[arg(long, default_value_t = 30.0)]
        knot_spacing: f64,
        /// Output folder (created if missing).
        #[arg(long)]
        out: PathBuf,
    },
    /// The quasi-steady-state lap time on the line: the bound to compare with.
    Qss {
        #[command(flatten)]
        circuit: CircuitArgs,
        /// Output folder for qss.csv and qss_speed.svg.
        #[arg(long, default_value = ".")]
        out: PathBuf,
    },
}

/// Everything a circuit run needs, read and checked.
pub struct Loaded {
    pub circuit: Circuit,
    pub reference: ReferenceLine,
    pub vehicle: Vehicle,
    pub driver: ClosedLoopFile,
    pub envelope: Envelope,
    /// "cached (path)" or "measured in … s".
    pub envelope_source: String,
    pub config: SimConfig,
}

fn read(path: &Path) -> CliResult<String> {
    std::fs::read_to_string(path)
        .with_context(|| format!("reading {}", path.display()))
        .input_err()
}

fn settings(path: &Option<PathBuf>) -> CliResult<CircuitSettings> {
    let (name, text) = read_or_default(path, defaults::CIRCUIT_SETTINGS_TOML, "circuit.toml")?;
    CircuitSettings::from_toml(&name, &text).input_err()
}

/// The texts a circuit run is made of, as a section problem's options take them.
pub fn section_template(args: &CircuitArgs) -> CliResult<apex_problems::SectionOptions> {
    let Some(track) = &args.track else {
        return Err(anyhow!(
            "--track FILE is required: a circuit in the racetrack-database format"
        ))
        .input_err();
    };
    let line_file = match args.line.as_deref() {
        Some("centre") | Some("center") => None,
        Some("raceline") => Some(
            raceline_beside(track)
                .ok_or_else(|| {
                    anyhow!(
                        "--line raceline: no {} beside {}",
                        raceline_name(track),
                        track.display()
                    )
                })
                .input_err()?,
        ),
        Some(file) => Some(PathBuf::from(file)),
        None => raceline_beside(track),
    };
    let text = |p: &Option<PathBuf>| p.as_ref().map(|p| read(p)).transpose();
    Ok(apex_problems::SectionOptions {
        track: None,
        track_csv: Some(read(track)?),
        track_name: track.file_stem().map(|s| s.to_string_lossy().to_string()),
        line_name: line_file
            .as_ref()
            .and_then(|p| p.file_stem())
            .map(|s| s.to_string_lossy().to_string()),
        line: if line_file.is_some() {
            "raceline"
        } else {
            "centre"
        }
        .into(),
        line_csv: text(&line_file)?,
        vehicle_toml: text(&args.vehicle)?,
        driver_toml: text(&args.driver)?,
        circuit_settings_toml: text(&args.circuit_settings)?,
        road_friction: args.road_friction,
        dt_s: args.dt,
        ..Default::default()
    })
}

/// Reads the circuit, its line, the car and the driver, and the car's envelope.
pub fn load(args: &CircuitArgs) -> CliResult<Loaded> {
    let Some(track) = &args.track else {
        return Err(anyhow!(
            "--track FILE is required: a circuit in the racetrack-database format"
        ))
        .input_err();
    };
    if !(args.dt.is_finite() && args.dt > 0.0 && args.dt <= apex_sim::sim::MAX_DT_S) {
        return Err(anyhow!(
            "--dt {} is invalid: it must be positive and at most {} s",
            args.dt,
            apex_sim::sim::MAX_DT_S
        ))
        .input_err();
    }
    let track_name = track.display().to_string();
    let mut circuit = Circuit::from_csv_with(
        &track_name,
        &read(track)?,
        settings(&args.circuit_settings)?,
    )
    .input_err()?;
    if let Some(mu) = args.road_friction {
        let mut env = circuit.environment().clone();
        env.road_friction = mu;
        circuit = circuit
            .with_environment("--road-friction", env)
            .input_err()?;
    }
    let reference = reference_line(&circuit, track, args.line.as_deref())?;
    let (vname, vtext) = read_or_default(&args.vehicle, defaults::VEHICLE_TOML, "vehicle.toml")?;
    let vehicle = Vehicle::new(VehicleParams::from_toml(&vname, &vtext).input_err()?);
    let (dname, dtext) = read_or_default(
        &args.driver,
        defaults::CLOSED_LOOP_DRIVER_TOML,
        "closed_loop.toml",
    )?;
    let driver = ClosedLoopFile::from_toml(&dname, &dtext).input_err()?;
    let (envelope, envelope_source) = envelope_for(&vehicle, &circuit, args)?;
    Ok(Loaded {
        circuit,
        reference,
        vehicle,
        driver,
        envelope,
        envelope_source,
        config: SimConfig {
            dt_s: args.dt,
            record_interval_s: Some(0.01_f64.max(args.dt)),
            enforce_track: true,
        },
    })
}

/// `--line`: centre, raceline (beside the track file) or a file.
fn reference_line(circuit: &Circuit, track: &Path, line: Option<&str>) -> CliResult<ReferenceLine> {
    let beside = raceline_beside(track);
    let path = match line {
        Some("centre") | Some("center") => return Ok(ReferenceLine::Centre),
        Some("raceline") => match beside {
            Some(p) => p,
            None => {
                return Err(anyhow!(
                    "--line raceline: no {} beside {}",
                    raceline_name(track),
                    track.display()
                ))
                .input_err()
            }
        },
        Some(file) => PathBuf::from(file),
        None => match beside {
            Some(p) => p,
            None => return Ok(ReferenceLine::Centre),
        },
    };
    let text = read(&path)?;
    let name = path.display().to_string();
    let offsets = text
        .lines()
        .find(|l| !l.trim().is_empty())
        .is_some_and(|l| l.trim_start().starts_with('#') && l.contains("s_m"));
    if offsets {
        ReferenceLine::from_offsets_csv(circuit, &name, &text).input_err()
    } else {
        ReferenceLine::from_raceline_csv(circuit, &name, &text).input_err()
    }
}

fn raceline_name(track: &Path) -> String {
    let stem = track
        .file_stem()
        .map_or(String::new(), |s| s.to_string_lossy().to_string());
    format!("{stem}_raceline.csv")
}

fn raceline_beside(track: &Path) -> Option<PathBuf> {
    let p = track.with_file_name(raceline_name(track));
    p.is_file().then_some(p)
}

fn cache_dir(args: &CircuitArgs) -> Option<PathBuf> {
    if let Some(d) = &args.cache {
        return Some(d.clone());
    }
    if let Some(d) = std::env::var_os("APEX_CACHE_DIR") {
        return Some(PathBuf::from(d));
    }
    if let Some(d) = std::env::var_os("XDG_CACHE_HOME") {
        return Some(PathBuf::from(d).join("apex"));
    }
    std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".cache").join("apex"))
}

/// The envelope from the cache, or measured (and cached). A cached file that
/// does not parse, is of another method version or car, is measured again.
fn envelope_for(
    vehicle: &Vehicle,
    circuit: &Circuit,
    args: &CircuitArgs,
) -> CliResult<(Envelope, String)> {
    let fp = envelope::fingerprint(vehicle, circuit.environment());
    let file = cache_dir(args).map(|d| d.join(format!("envelope-{fp}.json")));
    if let (Some(f), false) = (&file, args.no_cache) {
        if let Ok(text) = std::fs::read_to_string(f) {
            if let Ok(e) = serde_json::from_str::<Envelope>(&text) {
                if e.fingerprint == fp
                    && e.method_version == envelope::METHOD_VERSION
                    && e.is_usable()
                {
                    return Ok((e, format!("cached ({})", f.display())));
                }
            }
        }
    }
    let started = Instant::now();
    let e = Envelope::measure(vehicle, circuit.environment())
        .map_err(|e| anyhow!("{e}"))
        .input_err()?;
    let took = started.elapsed().as_secs_f64();
    if let Some(f) = &file {
        // A cache that cannot be written is only slower next time.
        let _ = f
            .parent()
            .map(std::fs::create_dir_all)
            .transpose()
            .map(|_| serde_json::to_string(&e).map(|t| std::fs::write(f, t)));
    }
    Ok((e, format!("measured in {took:.2} s")))
}

/// `apex track show`.
pub fn track(args: TrackArgs) -> CliResult {
    match args.action {
        TrackAction::Show {
            file,
            circuit_settings,
            out,
            json,
        } => {
            let name = file.display().to_string();
            let circuit =
                Circuit::from_csv_with(&name, &read(&file)?, settings(&circuit_settings)?)
                    .input_err()?;
            let corners = circuit.corners();
            let (w_lo, w_hi) = circuit.width_range_m();
            let svg = figures::circuit_map(&circuit, &corners, 250.0).runtime_err()?;
            create_dir(&out)?;
            write(&out, "track.svg", &svg)?;
            let fit = circuit.fit_report();
            if json {
                let v = json!({
                    "name": circuit.name(),
                    "length_m": circuit.length_m(),
                    "width_min_m": w_lo,
                    "width_max_m": w_hi,
                    "direction": if circuit.turn_rad() < 0.0 { "clockwise" } else { "anticlockwise" },
                    "fit": fit,
                    "corners": corners,
                    "sector_lines_m": circuit.sector_lines_m(),
                });
                println!("{}", serde_json::to_string_pretty(&v).runtime_err()?);
            } else {
                println!(
                    "{}: {:.1} m, {}, width {:.1}–{:.1} m",
                    circuit.name(),
                    circuit.length_m(),
                    if circuit.turn_rad() < 0.0 {
                        "clockwise"
                    } else {
                        "anticlockwise"
                    },
                    w_lo,
                    w_hi
                );
                println!(
                    "centre line: {} survey points, smoothed at {:.0} m (max {:.2} m, RMS {:.3} m from the survey)",
                    fit.points, fit.cutoff_wavelength_m, fit.max_offset_m, fit.rms_offset_m
                );
                println!(
                    "\n {:>3}  {:>8}  {:>8}  {:<5}  {:>9}  {:>8}",
                    "#", "from_m", "to_m", "dir", "min_R_m", "turn_deg"
                );
                let l = circuit.length_m();
                for c in &corners {
                    println!(
                        " {:>3}  {:>8.1}  {:>8.1}  {:<5}  {:>9.1}  {:>8.1}",
                        c.number,
                        c.from_m,
                        c.to_m.rem_euclid(l),
                        match c.direction {
                            apex_sim::track::Side::Left => "left",
                            apex_sim::track::Side::Right => "right",
                        },
                        c.min_radius_m,
                        c.heading_change_deg
                    );
                }
                println!("\nwrote {}", out.join("track.svg").display());
            }
            Ok(())
        }
    }
}

/// `apex lap` and `apex lap qss`.
pub fn lap(args: LapArgs) -> CliResult {
    match (args.action, args.out) {
        (Some(LapAction::Qss { circuit, out }), _) => qss(&circuit, &out),
        (Some(LapAction::Service(action)), _) => crate::client::lap(action),
        (
            Some(LapAction::Optimize {
                circuit,
                sections,
                population,
                evaluations_per_section,
                seed,
                knot_spacing,
                out,
            }),
            _,
        ) => crate::lap_optimize::run(
            &circuit,
            &sections,
            crate::lap_optimize::Budget {
                population,
                evaluations_per_section,
                seed,
            },
            knot_spacing,
            &out,
        ),
        (None, Some(out)) => lap_run(&args.circuit, &out),
        (None, None) => Err(anyhow!("--out DIR is required (or use `apex lap qss`)")).input_err(),
    }
}

fn plan(l: &Loaded) -> CliResult<LapPlan> {
    LapPlan::new(&l.circuit, &l.reference, &l.vehicle, &l.envelope, &l.driver).input_err()
}

fn qss(args: &CircuitArgs, out: &Path) -> CliResult {
    let l = load(args)?;
    let started = Instant::now();
    let p = LapBound::new(&l.circuit, &l.reference, &l.vehicle, &l.envelope, &l.driver);
    let took_ms = started.elapsed().as_secs_f64() * 1e3;
    create_dir(out)?;
    write(out, "qss.csv", &p.bound.csv())?;
    let svg = figures::speed_profile(&[], &[("QSS bound", &p.bound)]).runtime_err()?;
    write(out, "qss_speed.svg", &svg)?;
    let (vmin, vmax) = speed_range(&p.bound);
    println!(
        "QSS lap of {} on the {}: {:.3} s ({:.1}–{:.1} km/h), {:.1} m",
        l.circuit.name(),
        l.reference.name(),
        p.qss_lap_time_s(),
        vmin,
        vmax,
        l.circuit.length_m()
    );
    println!(
        "envelope {}; lateral limit {:.2} m/s² at 100 km/h, top speed {:.1} km/h; line and bound {took_ms:.1} ms",
        l.envelope_source,
        l.envelope.lateral_at(100.0 / 3.6),
        l.envelope.top_speed_ms * 3.6
    );
    println!("wrote {}/qss.csv, qss_speed.svg", out.display());
    Ok(())
}

fn speed_range(p: &QssProfile) -> (f64, f64) {
    p.points.iter().fold((f64::INFINITY, 0.0_f64), |(a, b), q| {
        (a.min(q.speed_ms * 3.6), b.max(q.speed_ms * 3.6))
    })
}

/// What every run's summary says beside the simulator's summary.
fn run_summary(l: &Loaded, run: &DrivenRun, wall_ms: f64) -> serde_json::Value {
    let s = &run.result.summary;
    let max_speed = run
        .result
        .trace
        .iter()
        .map(|r| r.speed_kmh)
        .fold(0.0, f64::max);
    json!({
        "track": run.track.name(),
        "line": l.reference.name(),
        "vehicle": l.vehicle.params.name,
        "driver": l.driver.name,
        "road_friction": run.track.environment().road_friction,
        "min_speed_kmh": s.min_speed_kmh,
        "max_speed_kmh": max_speed,
        "max_track_deviation_m": s.max_off_road_m,
        "min_edge_clearance_m": s.min_edge_clearance_m,
        "min_edge_clearance_at_m": s.min_edge_clearance_at_m,
        "feasible": s.feasible,
        "violations": s.violations,
        "wall_time_ms": wall_ms,
        "envelope": {
            "fingerprint": l.envelope.fingerprint,
            "source": l.envelope_source,
            "top_speed_kmh": l.envelope.top_speed_ms * 3.6,
        },
        "summary": s,
    })
}

fn write_run_files(dir: &Path, run: &DrivenRun, label: &str) -> CliResult {
    write(
        dir,
        "timeseries.csv",
        &apex_sim::timeseries_csv(&run.result.trace),
    )?;
    let runs = [figures::Run {
        label,
        trace: &run.result.trace,
        baseline_style: false,
    }];
    write(
        dir,
        "lap_map.svg",
        &figures::lap_map(&run.track, label, &run.result.trace).runtime_err()?,
    )?;
    write(
        dir,
        "speed.svg",
        &figures::speed_profile(
            &runs,
            &[("QSS bound", &run.bound), ("driver target", &run.target)],
        )
        .runtime_err()?,
    )?;
    write(
        dir,
        "time_histories.svg",
        &figures::time_histories(&runs).runtime_err()?,
    )?;
    write(
        dir,
        "gg_diagram.svg",
        &figures::gg_diagram(&runs).runtime_err()?,
    )?;
    Ok(())
}

/// A run that went numerically wrong is not a result: exit 1 after writing it.
fn refuse_diverged(l: &Loaded, run: &DrivenRun) -> CliResult {
    crate::simulate::refuse_diverged(
        &run.result.summary,
        &l.vehicle,
        run.track.environment(),
        l.config.dt_s,
    )
}

fn lap_run(args: &CircuitArgs, out: &Path) -> CliResult {
    let l = load(args)?;
    let p = plan(&l)?;
    let started = Instant::now();
    let run = drive_lap(&p, &l.vehicle, &l.envelope, &l.driver, &l.config).input_err()?;
    let wall_ms = started.elapsed().as_secs_f64() * 1e3;
    let s = &run.result.summary;
    let lap_time = s.section_time_s;
    // Sectors: from the start line to the first sector line, between lines, to the finish.
    let mut marks: Vec<f64> = vec![0.0];
    marks.extend(run.result.splits.iter().map(|x| x.time_s));
    if let Some(t) = lap_time {
        marks.push(t);
    }
    let sector_times: Vec<f64> = marks.windows(2).map(|w| w[1] - w[0]).collect();
    let mut summary = run_summary(&l, &run, wall_ms);
    summary["lap_length_m"] = json!(l.circuit.length_m());
    summary["lap_time_s"] = json!(lap_time);
    summary["qss_lap_time_s"] = json!(p.qss_lap_time_s());
    summary["target_lap_time_s"] = json!(p.target.time_s);
    summary["vs_qss_percent"] = json!(lap_time.map(|t| 100.0 * (t / p.qss_lap_time_s() - 1.0)));
    summary["sector_lines_m"] = json!(run.track.timing_lines_m());
    summary["sector_times_s"] = json!(sector_times);
    summary["start"] = json!({
        "speed_kmh": run.start.speed_kmh,
        "gear": run.start.gear,
        "lateral_offset_m": run.start.lateral_offset_m,
        "heading_offset_deg": run.start.heading_offset_deg,
    });
    create_dir(out)?;
    write(
        out,
        "summary.json",
        &(serde_json::to_string_pretty(&summary).runtime_err()? + "\n"),
    )?;
    write(out, "qss.csv", &p.bound.csv())?;
    write_run_files(out, &run, "lap")?;
    match lap_time {
        Some(t) => println!(
            "lap of {} on the {}: {t:.3} s (QSS {:.3} s, {:+.2} %)",
            l.circuit.name(),
            l.reference.name(),
            p.qss_lap_time_s(),
            100.0 * (t / p.qss_lap_time_s() - 1.0)
        ),
        None => println!(
            "the lap of {} did not finish (QSS {:.3} s)",
            l.circuit.name(),
            p.qss_lap_time_s()
        ),
    }
    print_common(&run, wall_ms);
    println!("wrote {}", out.display());
    refuse_diverged(&l, &run)
}

fn print_common(run: &DrivenRun, wall_ms: f64) {
    let s = &run.result.summary;
    println!(
        "min speed {:.1} km/h, closest to an edge {:.2} m (at s = {:.0} m), {} steps in {wall_ms:.0} ms",
        s.min_speed_kmh, s.min_edge_clearance_m, s.min_edge_clearance_at_m, s.steps
    );
    if s.feasible {
        println!("feasible: yes");
    } else {
        println!("feasible: NO");
        for v in &s.violations {
            println!("  - {:?}: {}", v.kind, v.detail);
        }
    }
}

/// `FROM:TO` in metres.
pub fn parse_section(text: &str) -> CliResult<SectionSpec> {
    let (a, b) = text
        .split_once(':')
        .ok_or_else(|| anyhow!("--section {text}: expected FROM:TO in metres, e.g. 500:900"))
        .input_err()?;
    let num = |v: &str| {
        v.trim()
            .parse::<f64>()
            .ok()
            .filter(|x| x.is_finite())
            .ok_or_else(|| anyhow!("--section {text}: `{v}` is not a number of metres"))
    };
    Ok(SectionSpec {
        from_m: num(a).input_err()?,
        to_m: num(b).input_err()?,
        point_b_m: None,
    })
}

/// `apex simulate --track FILE.csv --section FROM:TO`: the section's baseline.
pub fn simulate_section(args: &CircuitArgs, section: &str, out: &Path) -> CliResult {
    let spec = parse_section(section)?;
    let l = load(args)?;
    // The window is checked before the lap plan is made.
    let track_name = args
        .track
        .as_ref()
        .map_or(String::new(), |t| t.display().to_string());
    l.circuit.check_section(&track_name, &spec).input_err()?;
    let p = plan(&l)?;
    let started = Instant::now();
    let run = drive_section(&p, &spec, &l.vehicle, &l.envelope, &l.driver, &l.config)
        .input_err()?
        .input_err()?;
    let wall_ms = started.elapsed().as_secs_f64() * 1e3;
    let s = &run.result.summary;
    let mut summary = run_summary(&l, &run, wall_ms);
    let window = run.track.circuit().cloned();
    summary["from_m"] = json!(window.as_ref().map(|w| w.from_m));
    summary["to_m"] = json!(window.as_ref().map(|w| w.to_m.rem_euclid(w.lap_length_m)));
    summary["section_time_s"] = json!(s.section_time_s);
    summary["exit_speed_kmh"] = json!(s.exit_speed_kmh);
    summary["start_speed_kmh"] = json!(s.start_speed_kmh);
    summary["qss_section_time_s"] = json!(run.qss_time_s());
    create_dir(out)?;
    write(
        out,
        "summary.json",
        &(serde_json::to_string_pretty(&summary).runtime_err()? + "\n"),
    )?;
    write_run_files(out, &run, "baseline")?;
    let runs = [figures::Run {
        label: "baseline",
        trace: &run.result.trace,
        baseline_style: false,
    }];
    write(
        out,
        "track_map.svg",
        &figures::track_map(&run.track, &runs).runtime_err()?,
    )?;
    match (s.section_time_s, s.exit_speed_kmh) {
        (Some(t), Some(v)) => println!(
            "{}: section time {t:.3} s (QSS {:.3} s), exit speed {v:.1} km/h",
            run.track.name(),
            run.qss_time_s()
        ),
        _ => println!("{}: did not reach C", run.track.name()),
    }
    print_common(&run, wall_ms);
    println!("wrote {}", out.display());
    refuse_diverged(&l, &run)
}
