//! `apex problem show NAME`: the decision variables, objectives and constraints.

use anyhow::anyhow;
use apex_problems::corner::VariableInfo;
use apex_problems::{CornerOptions, CornerProblem, SectionOptions, SectionProblem};
use clap::Subcommand;

use crate::cli_error::{CliResult, InputContext, RuntimeContext};

#[derive(Subcommand)]
pub enum ProblemAction {
    /// Show a problem's variables (name, unit, baseline, bounds, kind).
    Show {
        /// `corner`, `section` or a benchmark name.
        name: String,
        /// Corner and section: vehicle parameters to free (dotted paths, comma-separated).
        #[arg(long, value_delimiter = ',')]
        free: Vec<String>,
        /// Section: its options as JSON, as a job gives them, e.g.
        /// `{"track": "Norisring", "from_m": 300, "to_m": 900}`.
        #[arg(long)]
        options: Option<String>,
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
        ProblemAction::Show {
            name,
            free,
            options,
            json,
        } => {
            if name.eq_ignore_ascii_case(apex_problems::section::NAME) {
                return show_section(options.as_deref(), free, json);
            }
            if options.is_some() {
                return Err(anyhow!(
                    "--options: only the section problem takes options here"
                ))
                .input_err();
            }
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
                    print!("{}", variable_rows(&table));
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

/// The variable table as `apex problem show` prints it.
fn variable_rows(table: &[VariableInfo]) -> String {
    let mut out = format!(
        "{:>2}  {:<40} {:>5} {:>10} {:>10} {:>10}  kind\n",
        "#", "name", "unit", "baseline", "lower", "upper"
    );
    for (i, v) in table.iter().enumerate() {
        out.push_str(&format!(
            "{:>2}  {:<40} {:>5} {:>10.4} {:>10.4} {:>10.4}  {}\n",
            i + 1,
            v.name,
            v.unit,
            v.baseline,
            v.lower,
            v.upper,
            v.kind
        ));
    }
    out
}

/// `apex problem show section --options JSON`: the variables of that section
/// (its knots depend on its length), with the lap driver's run as baseline.
fn show_section(options: Option<&str>, free: Vec<String>, json: bool) -> CliResult {
    let text = options
        .ok_or_else(|| {
            anyhow!(
                "--options is required for the section problem, e.g. \
                 --options '{{\"track\": \"Norisring\", \"from_m\": 300, \"to_m\": 900}}'"
            )
        })
        .input_err()?;
    let mut o: SectionOptions = serde_json::from_str(text)
        .map_err(|e| anyhow!("--options: {e}"))
        .input_err()?;
    if !free.is_empty() {
        o.vehicle_parameters = free;
    }
    let p = SectionProblem::new(o)
        .map_err(|e| anyhow!("--options: {e}"))
        .input_err()?;
    let (time_s, exit_kmh) = p.baseline_time_and_speed();
    let table = p.variable_table();
    let o = p.options();
    if json {
        let out = serde_json::json!({
            "name": "section",
            "from_m": o.from_m,
            "to_m": o.to_m,
            "objectives": ["w1 = tAC / tAC_base", "w2 = vC_base / vC"],
            "baseline": { "section_time_s": time_s, "exit_speed_kmh": exit_kmh },
            "variables": table,
        });
        println!("{}", serde_json::to_string_pretty(&out).runtime_err()?);
    } else {
        println!(
            "section {:.1}–{:.1} m: minimise w1 = tAC / {time_s:.3} s and w2 = {exit_kmh:.2} km/h / vC",
            o.from_m, o.to_m
        );
        let run_out = if o.run_out_m > 0.0 {
            format!(
                "; the lap driver can drive on {:.0} m past C from the run's end",
                o.run_out_m
            )
        } else {
            String::new()
        };
        println!("constraints: c1 bounds; c2 on the road the whole way; c3 no lock; c5 no spin; C reached{run_out}\n");
        print!("{}", variable_rows(&table));
    }
    Ok(())
}
