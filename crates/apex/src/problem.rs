//! `apex problem show NAME`: the decision variables, objectives and constraints.

use anyhow::anyhow;
use apex_problems::{CornerOptions, CornerProblem};
use clap::Subcommand;

use crate::cli_error::{CliResult, InputContext, RuntimeContext};

#[derive(Subcommand)]
pub enum ProblemAction {
    /// Show a problem's variables (name, unit, baseline, bounds, kind).
    Show {
        /// `corner` or a benchmark name.
        name: String,
        /// Corner: vehicle parameters to free (dotted paths, comma-separated).
        #[arg(long, value_delimiter = ',')]
        free: Vec<String>,
        /// Print JSON instead of a table.
        #[arg(long)]
        json: bool,
    },
    /// List the problems.
    List,
}

pub fn run(action: ProblemAction) -> CliResult {
    match action {
        ProblemAction::List => {
            for n in apex_problems::names() {
                println!("{n}");
            }
            Ok(())
        }
        ProblemAction::Show { name, free, json } => {
            if name.eq_ignore_ascii_case(apex_problems::corner::NAME) {
                let p = CornerProblem::new(CornerOptions {
                    vehicle_parameters: free,
                    ..CornerOptions::default()
                })
                .map_err(|e| anyhow!(e))
                .input_err()?;
                let table = p.variable_table();
                if json {
                    let out = serde_json::json!({
                        "name": "corner",
                        "objectives": ["w1 = tAC / tAC_base", "w2 = vC_base / vC"],
                        "baseline": { "section_time_s": p.baseline_time_and_speed().0, "exit_speed_kmh": p.baseline_time_and_speed().1 },
                        "variables": table,
                    });
                    println!("{}", serde_json::to_string_pretty(&out).runtime_err()?);
                } else {
                    println!(
                        "corner: minimise w1 = tAC / {:.3} s and w2 = {:.2} km/h / vC",
                        p.baseline_time_and_speed().0,
                        p.baseline_time_and_speed().1
                    );
                    println!("constraints: c1 bounds; c2 |n| ≤ 1.5 m at B and C, path on the road; c3 no lock; c5 no spin\n");
                    println!(
                        "{:>2}  {:<40} {:>5} {:>10} {:>10} {:>10}  kind",
                        "#", "name", "unit", "baseline", "lower", "upper"
                    );
                    for (i, v) in table.iter().enumerate() {
                        println!(
                            "{:>2}  {:<40} {:>5} {:>10.4} {:>10.4} {:>10.4}  {}",
                            i + 1,
                            v.name,
                            v.unit,
                            v.baseline,
                            v.lower,
                            v.upper,
                            v.kind
                        );
                    }
                }
                return Ok(());
            }
            let p = apex_problems::build(&name, &serde_json::Value::Null).input_err()?;
            let spec = p.spec();
            if json {
                println!("{}", serde_json::to_string_pretty(spec).runtime_err()?);
            } else {
                println!(
                    "{}: objectives {}",
                    p.name(),
                    spec.objective_names.join(", ")
                );
                for (i, v) in spec.variables.iter().enumerate() {
                    let (lo, hi) = v.range();
                    println!("{:>2}  {:<10} [{lo}, {hi}]", i + 1, v.name());
                }
            }
            Ok(())
        }
    }
}
