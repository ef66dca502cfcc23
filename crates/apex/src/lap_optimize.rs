//! `apex lap optimize`: every section of a lap optimised in turn and chained
//! into one lap (`apex_problems::lap`), then the whole lap run once with the
//! chosen solutions. Writes `lap.json`, the re-simulated lap's time series and
//! the figures.

use std::path::Path;
use std::time::Instant;

use anyhow::anyhow;
use apex_opt::{Settings, Termination};
use apex_problems::lap::{
    lap_sections, optimise_locally, resimulate, LapReport, LapSearch, LapSettings,
};
use apex_problems::section::LapBasis;
use apex_sim::lap::drive_lap;
use serde_json::json;

use crate::circuit::{load, section_template, CircuitArgs};
use crate::cli_error::{CliResult, InputContext, RuntimeContext};
use crate::output::{create_dir, write};
use apex_figures as figures;

/// `--sections auto` or a CSV file of `# from_m,to_m` rows.
fn sections_setting(arg: &str) -> CliResult<LapSettings> {
    if arg == "auto" {
        return Ok(LapSettings::default());
    }
    let text = std::fs::read_to_string(arg)
        .map_err(|e| anyhow!("reading --sections {arg}: {e}"))
        .input_err()?;
    let mut windows = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let v: Vec<f64> = line
            .split(',')
            .map(|x| x.trim().parse::<f64>())
            .collect::<Result<_, _>>()
            .ok()
            .filter(|v: &Vec<f64>| v.len() == 2 && v.iter().all(|x| x.is_finite()))
            .ok_or_else(|| anyhow!("{arg}: row {}: expected from_m,to_m", i + 1))
            .input_err()?;
        windows.push([v[0], v[1]]);
    }
    Ok(LapSettings {
        sections: Some(windows),
        ..LapSettings::default()
    })
}

/// `--population`, `--evaluations-per-section`, `--seed`.
pub struct Budget {
    pub population: usize,
    pub evaluations_per_section: u64,
    pub seed: u64,
}

pub fn run(
    args: &CircuitArgs,
    sections_arg: &str,
    budget: Budget,
    knot_spacing_m: f64,
    out: &Path,
) -> CliResult {
    if !(4..=10_000).contains(&budget.population) {
        return Err(anyhow!(
            "--population {}: must be a whole number in [4, 10000]",
            budget.population
        ))
        .input_err();
    }
    if !(budget.population as u64..=10_000_000).contains(&budget.evaluations_per_section) {
        return Err(anyhow!(
            "--evaluations-per-section {}: must lie in [population, 10 000 000]",
            budget.evaluations_per_section
        ))
        .input_err();
    }
    let search = LapSearch {
        settings: Settings::gamultiobj(budget.population),
        termination: Termination::Evaluations(budget.evaluations_per_section),
        seed: budget.seed,
    };
    let started = Instant::now();
    // The envelope is read from the cache (or measured) once, with the checks of `apex lap`.
    let loaded = load(args)?;
    let mut template = section_template(args)?;
    template.knot_spacing_m = knot_spacing_m;
    template.envelope = Some(loaded.envelope.clone());
    template.validate().map_err(|e| anyhow!(e)).input_err()?;
    let basis = LapBasis::new(&template)
        .map_err(|e| anyhow!(e))
        .input_err()?;
    let sections = lap_sections(&basis, &sections_setting(sections_arg)?)
        .map_err(|e| anyhow!("--sections: {e}"))
        .input_err()?;
    let baseline = drive_lap(
        &basis.plan,
        &basis.vehicle,
        &basis.envelope,
        &basis.driver,
        &loaded.config,
    )
    .runtime_err()?;
    let base_t = baseline.result.summary.section_time_s;
    let qss_t = basis.plan.qss_lap_time_s();
    println!(
        "{}: {} sections, baseline lap {}, QSS {qss_t:.3} s; {} × ≥ {} evaluations",
        basis.circuit.name(),
        sections.len(),
        base_t.map_or("did not finish".into(), |t| format!("{t:.3} s")),
        sections.len(),
        budget.evaluations_per_section
    );
    let (state, evaluations) = optimise_locally(&template, &basis, sections, search, |c, k, n| {
        println!(
            "  section {:>2}/{n} {:7.1}–{:7.1} m: {:.3} s (baseline {:.3}, QSS {:.3}), exit {:.1} km/h (baseline {:.1})",
            k + 1,
            c.from_m,
            c.to_m,
            c.time_s,
            c.baseline_time_s,
            c.qss_time_s,
            c.exit_speed_kmh,
            c.baseline_exit_speed_kmh
        );
    })
    .map_err(|e| anyhow!(e))
    .runtime_err()?;
    let resim = resimulate(&template, &basis, &state, Some(0.01))
        .map_err(|e| anyhow!(e))
        .runtime_err()?;
    let report = LapReport::new(&basis, &state, base_t, &resim, evaluations, budget.seed);
    let wall_s = started.elapsed().as_secs_f64();
    let mut lap = serde_json::to_value(&report).runtime_err()?;
    lap["population"] = json!(budget.population);
    lap["evaluations_per_section"] = json!(budget.evaluations_per_section);
    lap["knot_spacing_m"] = json!(knot_spacing_m);
    lap["wall_time_s"] = json!(wall_s);
    let lap_t = report.lap_time_s;
    let resim_t = report.resimulated_lap_time_s;
    let feasible = report.feasible;
    create_dir(out)?;
    write(
        out,
        "lap.json",
        &(serde_json::to_string_pretty(&lap).runtime_err()? + "\n"),
    )?;
    write(
        out,
        "lap_state.json",
        &serde_json::to_string(&state).runtime_err()?,
    )?;
    write(
        out,
        "timeseries.csv",
        &apex_sim::timeseries_csv(&resim.trace),
    )?;
    let gains: Vec<(f64, f64, f64)> = state
        .done
        .iter()
        .map(|c| (c.from_m, c.to_m, c.baseline_time_s - c.time_s))
        .collect();
    write(
        out,
        "gain_map.svg",
        &figures::gain_map(&basis.plan.track, &gains).runtime_err()?,
    )?;
    let base_trace = baseline.result.trace;
    let runs = [
        figures::Run {
            label: "baseline",
            trace: &base_trace,
            baseline_style: true,
        },
        figures::Run {
            label: "optimised",
            trace: &resim.trace,
            baseline_style: false,
        },
    ];
    write(
        out,
        "speed.svg",
        &figures::speed_profile(&runs, &[("QSS bound", &basis.plan.bound)]).runtime_err()?,
    )?;
    write(
        out,
        "lap_map.svg",
        &figures::lap_map(&basis.plan.track, "optimised lap", &resim.trace).runtime_err()?,
    )?;
    let fronts: Vec<figures::SectionFront> = state
        .done
        .iter()
        .enumerate()
        .map(|(i, c)| {
            let (bt, bv) = (c.baseline_time_s, c.baseline_exit_speed_kmh);
            figures::SectionFront {
                label: format!("S{}", i + 1),
                points: c.front.iter().map(|f| (f[0], f[1])).collect(),
                chosen: (c.time_s / bt, bv / c.exit_speed_kmh.max(1.0)),
            }
        })
        .collect();
    write(
        out,
        "section_fronts.svg",
        &figures::section_fronts(&fronts).runtime_err()?,
    )?;
    println!(
        "lap {lap_t:.3} s (re-simulated {}), baseline {}, QSS {qss_t:.3} s: {}{:+.2} % against QSS; {evaluations} evaluations in {wall_s:.0} s",
        resim_t.map_or("did not finish".into(), |t| format!("{t:.3} s")),
        base_t.map_or("—".into(), |t| format!("{t:.3} s")),
        base_t.map_or(String::new(), |b| format!(
            "{:.0} % of the gap closed, ",
            100.0 * (b - lap_t) / (b - qss_t)
        )),
        100.0 * (lap_t / qss_t - 1.0)
    );
    println!("feasible: {}", if feasible { "yes" } else { "NO" });
    println!("wrote {}", out.display());
    Ok(())
}
