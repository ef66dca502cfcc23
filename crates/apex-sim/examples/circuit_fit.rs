//! Development aid: how the smoothing cut-off shapes a surveyed circuit.
//! `cargo run --release -p apex-sim --example circuit_fit -- FILE.csv [cutoff_m ...]`
use apex_sim::circuit::{Circuit, CircuitSettings};

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let file = &args[0];
    let text = std::fs::read_to_string(file).unwrap();
    let cutoffs: Vec<f64> = if args.len() > 1 {
        args[1..].iter().map(|a| a.parse().unwrap()).collect()
    } else {
        vec![20.0, 30.0, 40.0, 60.0]
    };
    for c in cutoffs {
        let mut st = CircuitSettings::builtin();
        st.smoothing.cutoff_wavelength_m = c;
        st.smoothing.max_offset_m = 50.0;
        let t0 = std::time::Instant::now();
        let circ = Circuit::from_csv_with(file, &text, st).unwrap();
        let el = t0.elapsed();
        let f = circ.fit_report();
        let k: Vec<f64> = circ.table().iter().map(|p| p.curvature_per_m).collect();
        // roughness: rms of the second difference of curvature over 5 m
        let step = (5.0 / circ.spacing_m()).round() as usize;
        let n = k.len();
        let mut rough = 0.0;
        for i in 0..n {
            let d = k[(i + step) % n] - 2.0 * k[i] + k[(i + n - step) % n];
            rough += d * d;
        }
        let rough = (rough / n as f64).sqrt();
        let kmax = k.iter().fold(0.0_f64, |a, b| a.max(b.abs()));
        println!(
            "cutoff {c:5.1} m: L {:.1} m, max off {:.3} m, rms {:.3} m, min R {:.1} m, curvature roughness {:.2e}, corners {}, {:?}",
            circ.length_m(), f.max_offset_m, f.rms_offset_m, 1.0 / kmax, rough, circ.corners().len(), el
        );
        if args.len() == 2 {
            for c in circ.corners() {
                println!(
                    "  {:2} {:7.1}–{:7.1} {:?} Rmin {:6.1} turn {:6.1}",
                    c.number, c.from_m, c.to_m, c.direction, c.min_radius_m, c.heading_change_deg
                );
            }
            let mut s = 0.0;
            while s < circ.length_m() {
                let p = circ.point_at(s);
                println!(
                    "k {:7.1} {:9.5} {:6.2} {:6.2}",
                    s, p.curvature_per_m, p.width_left_m, p.width_right_m
                );
                s += 5.0;
            }
        }
    }
}
