//! The chaining rule of a lap (`apex_problems::lap`): a section's choice must
//! leave the car where the next section can be driven.

use apex_opt::{Individual, Problem, Variable};
use apex_problems::lap::{lap_sections, LapSettings, LapState, CHAINING_RULE, MAX_TRIED};
use apex_problems::section::{LapBasis, SectionOptions, SectionProblem};
use apex_sim::circuit::SectionSpec;
use apex_sim::lap::SectionSetup;

/// Norisring's first section (its run-out `run_out_m`), the lap's sections,
/// and the decision vector of the baseline with the last knot moved to the
/// lower end of its range: the road's edge at C.
fn edge_exit(run_out_m: f64) -> (LapBasis, Vec<SectionSpec>, SectionProblem, Vec<f64>) {
    let template = SectionOptions {
        track: Some("Norisring".into()),
        run_out_m,
        ..SectionOptions::default()
    };
    let basis = LapBasis::new(&template).unwrap();
    let sections = lap_sections(&basis, &LapSettings::default()).unwrap();
    let options = SectionOptions {
        from_m: sections[0].from_m,
        to_m: sections[0].to_m,
        ..template
    };
    let problem = SectionProblem::with_basis(options, basis.clone()).unwrap();
    let variables = &problem.spec().variables;
    let last_knot = variables
        .iter()
        .rposition(|v| v.name().starts_with("offset"))
        .expect("knot offsets");
    let mut x = problem.baseline_x().to_vec();
    let Variable::Real { lower, .. } = &variables[last_knot] else {
        panic!("an offset is real")
    };
    x[last_knot] = *lower;
    (basis, sections, problem, x)
}

/// Norisring's first section with its last knot at the edge of its range
/// (the road's edge at C, as the search finds when it is scored to C only)
/// is feasible, but the lap driver cannot drive the next section from where
/// it leaves the car. Offered a front of that point alone, the lap takes the
/// section's baseline instead, and the next section's baseline is feasible.
#[test]
fn a_section_end_the_next_section_cannot_be_driven_from_is_passed_over() {
    // Scored to C alone, as the search would see it without the run-out.
    let (basis, sections, problem, x) = edge_exit(0.0);
    let next =
        SectionSetup::new(&basis.plan, &sections[1], problem.options().knot_spacing_m).unwrap();
    let run = problem.run(&x, None).unwrap();
    let evaluation = problem.score(&run, &[]);
    assert!(evaluation.is_feasible(), "{evaluation:?}");
    let end = run.end.expect("reaches C");
    assert!(
        !problem.baseline_is_feasible_on(&next, &end).unwrap(),
        "the case needs an end the next section's baseline leaves the road from"
    );

    let front = vec![Individual {
        id: 0,
        generation: 0,
        island: 0,
        x: x.clone(),
        evaluation,
        rank: 0,
        crowding: f64::INFINITY,
    }];
    let mut lap = LapState::new(sections);
    lap.record(&problem, &front).unwrap();
    let chosen = &lap.done[0];
    assert_eq!(chosen.x, problem.baseline_x(), "the baseline is taken");
    assert!(problem.baseline_is_feasible_on(&next, &chosen.end).unwrap());
    // The front recorded is the one offered, whatever was chosen.
    assert_eq!(chosen.front.len(), 1);
    assert!(
        CHAINING_RULE.contains(&format!("the best {MAX_TRIED} tried")),
        "the rule as reported names how many points are tried"
    );
}

/// The same exit under the default run-out (40 m past C driven by the lap
/// driver from the run's end) is infeasible, and says why; the baseline stays
/// feasible.
#[test]
fn the_run_out_past_c_makes_an_undrivable_exit_infeasible() {
    assert_eq!(SectionOptions::default().run_out_m, 40.0);
    let (_, _, problem, x) = edge_exit(40.0);
    let evaluation = problem.evaluate(&x);
    assert!(!evaluation.is_feasible(), "{evaluation:?}");
    let why = evaluation.failure.clone().unwrap_or_default();
    assert!(why.contains("run-out past C"), "{why}");
    assert!(evaluation.violation > 0.0 && evaluation.violation.is_finite());
    assert!(problem.baseline_evaluation().is_feasible());
    assert!(problem.evaluate(problem.baseline_x()).is_feasible());
}

/// A run-out out of its range, or as long as a small circuit's lap, is
/// refused with the option's name.
#[test]
fn a_run_out_out_of_range_is_refused_by_name() {
    let with_run_out = |run_out_m: f64| SectionOptions {
        track: Some("Norisring".into()),
        from_m: 0.0,
        to_m: 300.0,
        run_out_m,
        ..SectionOptions::default()
    };
    for bad in [-1.0, 200.5, f64::NAN] {
        let e = with_run_out(bad).validate().unwrap_err();
        assert!(e.contains("run_out_m"), "{e}");
    }
    for edge in [0.0, 200.0] {
        assert_eq!(
            with_run_out(edge).validate(),
            Ok(()),
            "{edge} m is in range"
        );
    }
    // A 150-m oval (two 25-m straights, radius 16 m), 5 m either side.
    let (straight, radius) = (25.0, 16.0);
    let lap = 2.0 * straight + std::f64::consts::TAU * radius;
    let n = 75;
    let mut csv = String::from("# x_m,y_m,w_tr_right_m,w_tr_left_m\n");
    for i in 0..n {
        let s = i as f64 * lap / n as f64;
        let half = straight + std::f64::consts::PI * radius;
        let (x, y) = if s < straight {
            (s, 0.0)
        } else if s < half {
            let a = (s - straight) / radius;
            (straight + radius * a.sin(), radius - radius * a.cos())
        } else if s < half + straight {
            (straight - (s - half), 2.0 * radius)
        } else {
            let a = (s - half - straight) / radius;
            (-radius * a.sin(), radius + radius * a.cos())
        };
        csv.push_str(&format!("{x},{y},5.0,5.0\n"));
    }
    let o = SectionOptions {
        track_csv: Some(csv),
        track_name: Some("oval.csv".into()),
        line: "centre".into(),
        from_m: 0.0,
        to_m: 60.0,
        run_out_m: 150.0,
        ..SectionOptions::default()
    };
    let e = SectionProblem::new(o).expect_err("refused");
    assert!(e.contains("run_out_m"), "{e}");
}
