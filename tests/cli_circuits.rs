//! End-to-end: real circuits from the command line (`apex track show`,
//! `apex lap`, `apex lap qss`, `apex simulate --track FILE.csv --section`),
//! and bad circuit files refused with exit 2, nothing written.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn apex(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_apex"))
        .args(args)
        .output()
        .expect("runs apex")
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

fn circuit(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../data/tracks/racetrack-database")
        .join(name)
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn track_show_lists_the_corners_and_draws_the_circuit() {
    let dir = tempfile::tempdir().unwrap();
    let o = apex(&[
        "track",
        "show",
        s(&circuit("BrandsHatch.csv")),
        "--out",
        s(dir.path()),
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let out = text(&o.stdout);
    assert!(out.contains("BrandsHatch: 3904.5 m, clockwise"), "{out}");
    assert!(out.contains("width 7.5–12.1 m"), "{out}");
    // 13 corner rows: number, from, to, direction, radius, turn.
    let rows = out
        .lines()
        .filter(|l| {
            let f: Vec<&str> = l.split_whitespace().collect();
            f.len() == 6 && f[0].parse::<usize>().is_ok() && (f[3] == "left" || f[3] == "right")
        })
        .count();
    assert_eq!(rows, 13, "{out}");
    let svg = std::fs::read_to_string(dir.path().join("track.svg")).unwrap();
    assert!(svg.starts_with("<svg") && svg.contains("T13") && svg.contains("3750 m"));

    let o = apex(&[
        "track",
        "show",
        s(&circuit("Norisring.csv")),
        "--json",
        "--out",
        s(dir.path()),
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["corners"].as_array().unwrap().len(), 5);
    assert!(v["fit"]["max_offset_m"].as_f64().unwrap() < 1.0);
}

#[test]
fn a_lap_and_its_qss_bound_and_a_section_across_the_start_line() {
    let dir = tempfile::tempdir().unwrap();
    let cache = dir.path().join("cache");
    let track = circuit("Norisring.csv");

    let qss = dir.path().join("qss");
    let o = apex(&[
        "lap",
        "qss",
        "--track",
        s(&track),
        "--out",
        s(&qss),
        "--cache",
        s(&cache),
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let out = text(&o.stdout);
    assert!(
        out.contains("QSS lap of Norisring on the Norisring_raceline"),
        "{out}"
    );
    let csv = std::fs::read_to_string(qss.join("qss.csv")).unwrap();
    assert!(csv.starts_with("s_m,distance_m,v_ms,v_kmh,ax_ms2,ay_ms2,t_s\n"));
    assert!(csv.lines().count() > 4000);

    let lap = dir.path().join("lap");
    let o = apex(&[
        "lap",
        "--track",
        s(&track),
        "--out",
        s(&lap),
        "--cache",
        s(&cache),
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    // The second run reads the envelope the first one measured.
    assert!(std::fs::read_dir(&cache).unwrap().count() == 1);
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(lap.join("summary.json")).unwrap()).unwrap();
    let lap_time = summary["lap_time_s"].as_f64().unwrap();
    let bound = summary["qss_lap_time_s"].as_f64().unwrap();
    assert!(
        lap_time > 0.995 * bound && lap_time < 1.06 * bound,
        "{lap_time} vs {bound}"
    );
    assert_eq!(summary["feasible"], true, "{summary}");
    assert_eq!(summary["max_track_deviation_m"], 0.0);
    assert!(summary["envelope"]["source"]
        .as_str()
        .unwrap()
        .starts_with("cached"));
    let sectors: Vec<f64> = summary["sector_times_s"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    assert!(sectors.len() >= 5);
    assert!((sectors.iter().sum::<f64>() - lap_time).abs() < 1e-9);
    for key in [
        "min_speed_kmh",
        "max_speed_kmh",
        "wall_time_ms",
        "violations",
    ] {
        assert!(summary.get(key).is_some(), "{key}");
    }
    for f in [
        "timeseries.csv",
        "lap_map.svg",
        "speed.svg",
        "time_histories.svg",
        "gg_diagram.svg",
    ] {
        assert!(lap.join(f).is_file(), "{f}");
    }

    let section = dir.path().join("section");
    let o = apex(&[
        "simulate",
        "--track",
        s(&track),
        "--section",
        "2200:150",
        "--out",
        s(&section),
        "--cache",
        s(&cache),
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(section.join("summary.json")).unwrap())
            .unwrap();
    assert_eq!(summary["feasible"], true, "{summary}");
    let t = summary["section_time_s"].as_f64().unwrap();
    let q = summary["qss_section_time_s"].as_f64().unwrap();
    assert!(t > 0.99 * q && t < 1.1 * q, "{t} vs {q}");
}

/// Writes a copy of BrandsHatch.csv with `edit` applied to its lines.
fn broken(dir: &Path, name: &str, edit: impl Fn(Vec<String>) -> Vec<String>) -> PathBuf {
    let lines: Vec<String> = std::fs::read_to_string(circuit("BrandsHatch.csv"))
        .unwrap()
        .lines()
        .map(String::from)
        .collect();
    let p = dir.join(name);
    std::fs::write(&p, edit(lines).join("\n")).unwrap();
    p
}

#[test]
fn bad_circuit_files_and_sections_exit_2_and_write_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let cases: Vec<(PathBuf, &str)> = vec![
        (
            broken(dir.path(), "few.csv", |l| l[..12].to_vec()),
            "too few points",
        ),
        (
            broken(dir.path(), "nan.csv", |mut l| {
                l[40] = "NaN,1.0,5.0,5.0".into();
                l
            }),
            "row 41",
        ),
        (
            broken(dir.path(), "negative.csv", |mut l| {
                let f: Vec<&str> = l[100].split(',').collect();
                l[100] = format!("{},{},-2.0,{}", f[0], f[1], f[3]);
                l
            }),
            "row 101",
        ),
        (
            broken(dir.path(), "open.csv", |l| {
                let n = l.len();
                l[..n * 2 / 3].to_vec()
            }),
            "open",
        ),
        (
            broken(dir.path(), "crossed.csv", |mut l| {
                l.swap(200, 400);
                l
            }),
            "row",
        ),
    ];
    for (file, expect) in &cases {
        let out = dir.path().join("out");
        let o = apex(&["track", "show", s(file), "--out", s(&out)]);
        let err = text(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{}: {err}", file.display());
        assert!(
            err.contains(s(file)) && err.contains(expect),
            "{}: {err}",
            file.display()
        );
        assert!(!out.exists(), "nothing written for {}", file.display());
        let o = apex(&["lap", "--track", s(file), "--out", s(&out)]);
        assert_eq!(o.status.code(), Some(2), "{}", text(&o.stderr));
        assert!(!out.exists());
    }
    // A section outside the lap.
    let out = dir.path().join("out");
    for section in ["5000:5100", "-10:100", "abc:100", "100"] {
        let o = apex(&[
            "simulate",
            "--track",
            s(&circuit("BrandsHatch.csv")),
            "--section",
            section,
            "--out",
            s(&out),
            "--cache",
            s(&dir.path().join("cache")),
        ]);
        let err = text(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{section}: {err}");
        assert!(
            err.contains("--section") || err.contains("from_m"),
            "{section}: {err}"
        );
        assert!(!out.exists());
    }
}

#[test]
fn an_unstable_step_is_refused_with_the_step_the_car_needs() {
    let dir = tempfile::tempdir().unwrap();
    let vehicle = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/vehicles/focus_st170.toml"),
    )
    .unwrap();
    let stiff = vehicle.replace(
        "vertical_stiffness_n_per_m = 230000.0",
        "vertical_stiffness_n_per_m = 23000000.0",
    );
    assert_ne!(stiff, vehicle);
    let file = dir.path().join("stiff.toml");
    std::fs::write(&file, stiff).unwrap();
    let out = dir.path().join("out");
    let o = apex(&["simulate", "--vehicle", s(&file), "--out", s(&out)]);
    let err = text(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("unstable") && err.contains("try --dt"),
        "{err}"
    );
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["section_time_s"], serde_json::Value::Null);
    assert_eq!(summary["feasible"], false);
    assert!(summary["violations"]
        .as_array()
        .unwrap()
        .iter()
        .any(|v| v["kind"] == "diverged"));
}

#[test]
fn problem_show_section_prints_the_variables_of_that_section() {
    let o = apex(&[
        "problem",
        "show",
        "section",
        "--json",
        "--options",
        r#"{"track": "Norisring", "from_m": 300, "to_m": 900, "knot_spacing_m": 60}"#,
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let names: Vec<&str> = v["variables"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x["name"].as_str().unwrap())
        .collect();
    // Knots about every 60 m along the line through a 600 m window, then the
    // envelope shares and the upshift speed.
    let knots = names.iter().filter(|n| n.starts_with("offset_at_")).count();
    assert!((8..=11).contains(&knots), "{names:?}");
    assert!(
        names.ends_with(&["lateral_use", "traction_use", "braking_use", "upshift_rpm"]),
        "{names:?}"
    );
    assert!(v["baseline"]["section_time_s"].as_f64().unwrap() > 5.0);
    for x in v["variables"].as_array().unwrap() {
        let (lo, b, hi) = (
            x["lower"].as_f64().unwrap(),
            x["baseline"].as_f64().unwrap(),
            x["upper"].as_f64().unwrap(),
        );
        assert!(lo <= b && b <= hi, "{x}");
    }
    // A longer window has more knots; bad options exit 2 naming the field.
    let longer = apex(&[
        "problem",
        "show",
        "section",
        "--options",
        r#"{"track": "Norisring", "from_m": 300, "to_m": 1500, "knot_spacing_m": 60}"#,
    ]);
    assert!(longer.status.success());
    assert!(text(&longer.stdout).matches("offset_at_").count() > knots + 5);
    for (options, field) in [
        (None, "--options"),
        (
            Some(r#"{"track": "Norisring", "from_m": 300, "to_m": 90000}"#),
            "to_m",
        ),
        (Some(r#"{"track": "Norisring", "knots": 3}"#), "knots"),
    ] {
        let mut args = vec!["problem", "show", "section"];
        if let Some(o) = options {
            args.extend(["--options", o]);
        }
        let o = apex(&args);
        assert_eq!(o.status.code(), Some(2), "{field}");
        assert!(
            text(&o.stderr).contains(field),
            "{field}: {}",
            text(&o.stderr)
        );
    }
}
