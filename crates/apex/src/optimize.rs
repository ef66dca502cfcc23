//! `apex optimize`: a local NSGA-II run (no server), with a progress bar on a
//! terminal, the front and history as CSV/JSON, and figures.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};

use anyhow::{anyhow, Context};
use apex_opt::{indicators, Individual, Nsga2, Problem, Settings, Termination};
use apex_problems::CornerProblem;
use clap::{Args, ValueEnum};
use indicatif::{ProgressBar, ProgressStyle};
use serde_json::json;

use crate::cli_error::{CliResult, InputContext, RuntimeContext};
use crate::output::{write, FrontRow};
use apex_figures as figures;

#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum Preset {
    /// The paper's MATLAB gamultiobj options: tournament, crossover fraction 0.8,
    /// Pareto fraction 0.35, two islands with forward migration of 0.35.
    Gamultiobj,
    /// Plain Deb NSGA-II: SBX + polynomial mutation, (μ+λ) survival.
    Deb,
}

#[derive(Args)]
pub struct OptimizeArgs {
    /// Problem: `corner` (the paper's) or a benchmark (zdt1…zdt6, dtlz1, dtlz2, bnh, tnk, osy).
    #[arg(long)]
    pub problem: String,
    /// Population size.
    #[arg(long, default_value_t = 100)]
    pub population: usize,
    /// Generations after the initial one (default 50 when no --evaluations).
    #[arg(long, conflicts_with = "evaluations")]
    pub generations: Option<u32>,
    /// Evaluation budget (whole generations: may be exceeded by less than one).
    #[arg(long)]
    pub evaluations: Option<u64>,
    /// Random seed: the same seed gives the same front.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Algorithm settings preset.
    #[arg(long, value_enum, default_value_t = Preset::Gamultiobj)]
    pub preset: Preset,
    /// Problem options as JSON (corner: see docs/corner-problem.md).
    #[arg(long)]
    pub options: Option<String>,
    /// Corner: vehicle parameters to free as decision variables (dotted paths,
    /// comma-separated), e.g. `brakes.front_bias,suspension.anti_roll_rear_n_per_m`.
    #[arg(long, value_delimiter = ',')]
    pub free: Vec<String>,
    /// Output folder.
    #[arg(long, default_value = "out/optimize")]
    pub out: PathBuf,
    /// Print a one-line JSON summary on stdout.
    #[arg(long)]
    pub json: bool,
}

/// Objective column names: w1, w2 for the corner, f1, f2, … otherwise.
fn objective_names(problem: &dyn Problem) -> Vec<String> {
    problem.spec().objective_names.clone()
}

pub fn run(args: OptimizeArgs) -> CliResult {
    let mut options: serde_json::Value = match &args.options {
        Some(text) => serde_json::from_str(text)
            .with_context(|| "--options is not valid JSON")
            .input_err()?,
        None => serde_json::Value::Null,
    };
    let is_corner = args
        .problem
        .eq_ignore_ascii_case(apex_problems::corner::NAME);
    if !args.free.is_empty() {
        if !is_corner {
            return Err(anyhow!("--free applies to the corner problem only")).input_err();
        }
        if options.is_null() {
            options = json!({});
        }
        options["vehicle_parameters"] = json!(args.free);
    }
    let problem = apex_problems::build(&args.problem, &options).input_err()?;
    let corner: Option<CornerProblem> = if is_corner {
        let opts = if options.is_null() {
            Default::default()
        } else {
            serde_json::from_value(options.clone()).input_err()?
        };
        Some(
            CornerProblem::new(opts)
                .map_err(|e| anyhow!(e))
                .input_err()?,
        )
    } else {
        None
    };
    let settings = match args.preset {
        Preset::Gamultiobj => Settings::gamultiobj(args.population),
        Preset::Deb => Settings::deb(args.population),
    };
    let termination = match (args.generations, args.evaluations) {
        (_, Some(0)) | (Some(0), _) => {
            return Err(anyhow!("the budget must be at least one generation")).input_err()
        }
        (_, Some(e)) => Termination::Evaluations(e),
        (g, None) => Termination::Generations(g.unwrap_or(50)),
    };
    // The corner search starts from the paper's baseline among the random sample.
    let optimiser = match &corner {
        Some(c) => Nsga2::with_initial(
            problem.spec().clone(),
            settings,
            args.seed,
            vec![c.baseline_x().to_vec()],
        ),
        None => Nsga2::new(problem.spec().clone(), settings, args.seed),
    }
    .input_err()?;

    let total_generations = match termination {
        Termination::Generations(g) => u64::from(g) + 1,
        Termination::Evaluations(e) => e.div_ceil(args.population as u64),
    };
    let bar = if std::io::stderr().is_terminal() {
        let b = ProgressBar::new(total_generations);
        b.set_style(
            ProgressStyle::with_template(
                "{bar:30} gen {pos}/{len}  {msg}  elapsed {elapsed_precise}  eta {eta_precise}",
            )
            .map_err(|e| anyhow!(e))
            .runtime_err()?,
        );
        Some(b)
    } else {
        None
    };
    let mut history = Vec::new();
    let result = apex_opt::continue_run(problem.as_ref(), optimiser, termination, |p| {
        if let Some(b) = &bar {
            b.set_position(u64::from(p.generation) + 1);
            let hv = p
                .hypervolume
                .or(p.normalised_hypervolume)
                .map_or("-".into(), |h| format!("{h:.4}"));
            b.set_message(format!(
                "evals {}  hv {hv}  feasible {:.0}%",
                p.evaluations,
                100.0 * p.feasible_share
            ));
        }
        history.push((
            p.generation,
            p.evaluations,
            p.hypervolume,
            p.normalised_hypervolume,
            p.feasible_share,
        ));
    })
    .input_err()?;
    if let Some(b) = &bar {
        b.finish_and_clear();
    }

    crate::output::create_dir(&args.out)?;
    let front: Vec<&Individual> = result.front.iter().filter(|i| i.is_feasible()).collect();
    let front_points: Vec<Vec<f64>> = front.iter().map(|i| i.objectives().to_vec()).collect();
    let reference = problem.reference_point();
    let hypervolume = reference
        .as_ref()
        .map(|r| indicators::hypervolume(&front_points, r));
    let true_front = problem.true_front(1000);
    let igd = true_front
        .as_ref()
        .filter(|_| !front_points.is_empty())
        .map(|t| indicators::igd(&front_points, t));

    write(
        &args.out,
        "front.csv",
        &front_csv(problem.as_ref(), &result.front),
    )?;
    let front_json = json!({
        "problem": problem.name(),
        "objectives": objective_names(problem.as_ref()),
        "metrics": problem.spec().metric_names,
        "variables": problem.spec().variables.iter().map(|v| v.name()).collect::<Vec<_>>(),
        "front": result.front.iter().map(|i| json!({
            "id": i.id,
            "objectives": i.objectives(),
            "metrics": i.evaluation.metrics,
            "violation": i.evaluation.violation,
            "feasible": i.is_feasible(),
            "x": i.x,
        })).collect::<Vec<_>>(),
    });
    write(
        &args.out,
        "front.json",
        &(serde_json::to_string_pretty(&front_json).runtime_err()? + "\n"),
    )?;
    let mut h =
        String::from("generation,evaluations,hypervolume,normalised_hypervolume,feasible_share\n");
    for (g, e, hv, nhv, fs) in &history {
        let opt = |v: &Option<f64>| v.map_or(String::new(), |x| format!("{x:.6}"));
        h.push_str(&format!("{g},{e},{},{},{fs:.4}\n", opt(hv), opt(nhv)));
    }
    write(&args.out, "history.csv", &h)?;

    let mut summary = json!({
        "problem": problem.name(),
        "preset": format!("{:?}", args.preset).to_lowercase(),
        "seed": args.seed,
        "population": args.population,
        "generations": result.generations,
        "evaluations": result.evaluations,
        "front_size": front.len(),
        "hypervolume": hypervolume,
        "igd": igd,
        "wall_time_s": result.elapsed.as_secs_f64(),
    });

    if let Some(c) = &corner {
        let o1 = corner_outputs(c, &front, &args.out)?;
        summary["o1"] = o1;
        summary["best_w1"] = json!(front
            .iter()
            .map(|i| i.objectives()[0])
            .fold(f64::INFINITY, f64::min));
        summary["best_w2"] = json!(front
            .iter()
            .map(|i| i.objectives()[1])
            .fold(f64::INFINITY, f64::min));
    } else if problem.spec().n_objectives() >= 2 {
        // Two objectives: the front itself; more: its f1–f2 projection.
        let mut series = Vec::new();
        if let Some(t) = &true_front {
            let mut t: Vec<(f64, f64)> = t.iter().map(|p| (p[0], p[1])).collect();
            t.sort_by(|a, b| a.0.total_cmp(&b.0));
            series.push(
                apex_plot::Series::markers("true front", t)
                    .with_style(apex_plot::Style::baseline()),
            );
        }
        series.push(apex_plot::Series::markers(
            "front",
            front_points.iter().map(|p| (p[0], p[1])).collect(),
        ));
        let title = if problem.spec().n_objectives() == 2 {
            format!("Pareto front: {}", problem.name())
        } else {
            format!("Pareto front: {} (f1–f2 projection)", problem.name())
        };
        let svg = apex_plot::scatter(&title, "f1", "f2", &series).runtime_err()?;
        write(&args.out, "front.svg", &svg)?;
    }
    write(
        &args.out,
        "summary.json",
        &(serde_json::to_string_pretty(&summary).runtime_err()? + "\n"),
    )?;
    if args.json {
        println!("{}", serde_json::to_string(&summary).runtime_err()?);
    } else {
        println!(
            "{}: {} evaluations in {:.1} s, {} points on the front{}{}",
            problem.name(),
            result.evaluations,
            result.elapsed.as_secs_f64(),
            front.len(),
            hypervolume.map_or(String::new(), |h| format!(", hypervolume {h:.4}")),
            igd.map_or(String::new(), |v| format!(", IGD {v:.4}")),
        );
        if let Some(o1) = summary.get("o1").filter(|v| !v.is_null()) {
            println!(
                "O1 (knee): w1 {:.3}, w2 {:.3} — {:.2} s, {:.1} km/h (baseline {:.2} s, {:.1} km/h)",
                o1["w1"].as_f64().unwrap_or(f64::NAN),
                o1["w2"].as_f64().unwrap_or(f64::NAN),
                o1["section_time_s"].as_f64().unwrap_or(f64::NAN),
                o1["exit_speed_kmh"].as_f64().unwrap_or(f64::NAN),
                corner
                    .as_ref()
                    .map_or(f64::NAN, |c| c.baseline_time_and_speed().0),
                corner
                    .as_ref()
                    .map_or(f64::NAN, |c| c.baseline_time_and_speed().1),
            );
        }
        println!("wrote {}", args.out.display());
    }
    Ok(())
}

/// The front as CSV ([`crate::output::front_csv`], as `apex job front --csv`).
fn front_csv(problem: &dyn Problem, front: &[Individual]) -> String {
    let spec = problem.spec();
    let variable_names: Vec<String> = spec
        .variables
        .iter()
        .map(|v| v.name().to_string())
        .collect();
    let rows: Vec<FrontRow<'_>> = front
        .iter()
        .map(|i| FrontRow {
            objectives: i.objectives(),
            metrics: &i.evaluation.metrics,
            violation: i.evaluation.violation,
            x: &i.x,
        })
        .collect();
    crate::output::front_csv(
        &spec.objective_names,
        &spec.metric_names,
        &variable_names,
        &rows,
    )
}

/// The compromise O1: the front point closest to the utopia point once each
/// objective is normalised to [0, 1] over the front.
pub fn knee<'a>(front: &[&'a Individual]) -> Option<&'a Individual> {
    let m = front.first()?.objectives().len();
    let lo: Vec<f64> = (0..m)
        .map(|k| {
            front
                .iter()
                .map(|i| i.objectives()[k])
                .fold(f64::INFINITY, f64::min)
        })
        .collect();
    let hi: Vec<f64> = (0..m)
        .map(|k| {
            front
                .iter()
                .map(|i| i.objectives()[k])
                .fold(f64::NEG_INFINITY, f64::max)
        })
        .collect();
    let dist = |i: &Individual| -> f64 {
        (0..m)
            .map(|k| {
                let span = hi[k] - lo[k];
                if span > 0.0 {
                    ((i.objectives()[k] - lo[k]) / span).powi(2)
                } else {
                    0.0
                }
            })
            .sum()
    };
    front
        .iter()
        .copied()
        .min_by(|a, b| dist(a).total_cmp(&dist(b)).then(a.id.cmp(&b.id)))
}

/// Corner extras: O1, the normalised front (Fig. 8) and baseline against O1 (Fig. 9–11).
fn corner_outputs(
    c: &CornerProblem,
    front: &[&Individual],
    out: &Path,
) -> CliResult<serde_json::Value> {
    let mut series = vec![apex_plot::Series::markers(
        "Pareto front",
        front
            .iter()
            .map(|i| (i.objectives()[0], i.objectives()[1]))
            .collect(),
    )];
    series.push(
        apex_plot::Series::markers("baseline", vec![(1.0, 1.0)])
            .with_style(apex_plot::Style::baseline().with_marker(apex_plot::MarkerShape::Square, 9))
            .with_annotations(vec![("baseline".into(), (1.0, 1.0))]),
    );
    let o1 = knee(front);
    if let Some(o) = o1 {
        series.push(
            apex_plot::Series::markers("O1", vec![(o.objectives()[0], o.objectives()[1])])
                .with_style(
                    apex_plot::Style::solid(5).with_marker(apex_plot::MarkerShape::Diamond, 10),
                )
                .with_annotations(vec![("O1".into(), (o.objectives()[0], o.objectives()[1]))]),
        );
    }
    let svg = apex_plot::scatter(
        "Pareto front, normalised (baseline = 1, 1)",
        "w1 = tAC / tAC,base [-]",
        "w2 = vC,base / vC [-]",
        &series,
    )
    .runtime_err()?;
    write(out, "front.svg", &svg)?;
    let Some(o) = o1 else {
        return Ok(serde_json::Value::Null);
    };
    let base = c
        .simulate(c.baseline_x(), Some(0.01))
        .map_err(|e| anyhow!(e))
        .runtime_err()?;
    let best = c
        .simulate(&o.x, Some(0.01))
        .map_err(|e| anyhow!(e))
        .runtime_err()?;
    let runs = [
        figures::Run {
            label: "baseline",
            trace: &base.trace,
            baseline_style: true,
        },
        figures::Run {
            label: "O1",
            trace: &best.trace,
            baseline_style: false,
        },
    ];
    for (name, svg) in figures::all(&c.scenario().track, &runs).runtime_err()? {
        write(out, &format!("o1_{name}"), &svg)?;
    }
    write(
        out,
        "o1_timeseries.csv",
        &apex_sim::timeseries_csv(&best.trace),
    )?;
    let names: Vec<&str> = c.spec().variables.iter().map(|v| v.name()).collect();
    let o1 = json!({
        "id": o.id,
        "w1": o.objectives()[0],
        "w2": o.objectives()[1],
        "section_time_s": best.summary.section_time_s,
        "exit_speed_kmh": best.summary.exit_speed_kmh,
        "decision": names.iter().zip(&o.x).map(|(n, v)| (n.to_string(), json!(v))).collect::<serde_json::Map<_, _>>(),
        "decision_vector": o.x,
        "summary": best.summary,
        "baseline_summary": base.summary,
    });
    write(
        out,
        "o1.json",
        &(serde_json::to_string_pretty(&o1).runtime_err()? + "\n"),
    )?;
    Ok(o1)
}
