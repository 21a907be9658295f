//! The binary, run as a user runs it.

use std::process::Command;

fn stagewise(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_stagewise"))
        .args(args)
        .output()
        .expect("run stagewise");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn problems_lists_every_problem_with_defaults() {
    let (code, out, _) = stagewise(&["problems"]);
    assert_eq!(code, 0);
    for name in [
        "pendulum:",
        "cartpole:",
        "tp1:",
        "tp2:",
        "tp3:",
        "tp3-t20:",
        "tp4:",
    ] {
        assert!(out.contains(name), "missing {name}");
    }
    assert!(out.contains("Qf         = 1e10"));
    assert!(out.contains("offset     = 1/2"));
}

#[test]
fn check_derivatives_reports_every_block() {
    let (code, out, err) = stagewise(&["check-derivatives", "pendulum", "--set", "T=10"]);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("T=10"));
    for block in ["f_x", "f_u", "c_xx", "c_ux", "c_uu", "w·f_xx", "C_T,xx"] {
        assert!(out.contains(block), "missing {block}");
    }
    assert!(out.contains("ok: every block within 1e-4"));
}

#[test]
fn bad_input_is_a_clear_error_with_non_zero_exit() {
    let (code, _, err) = stagewise(&["check-derivatives", "tp3", "--set", "bogus=1"]);
    assert_eq!(code, 2);
    assert!(
        err.contains("no parameter `bogus`") && err.contains("n, m, T, mu, offset"),
        "{err}"
    );
    let (code, _, err) = stagewise(&["check-derivatives", "tp3", "--set", "n=-3"]);
    assert_eq!(code, 2);
    assert!(err.contains("bad value `-3` for parameter `n`"), "{err}");
    let (code, _, err) = stagewise(&["check-derivatives", "tp3", "--set", "n"]);
    assert_eq!(code, 2);
    assert!(err.contains("not of the form key=value"), "{err}");
    let (code, _, err) = stagewise(&["check-derivatives", "rocket"]);
    assert_eq!(code, 2);
    assert!(err.contains("unknown problem `rocket`"), "{err}");
}

#[test]
fn solve_json_has_the_documented_fields() {
    let (code, out, err) = stagewise(&["solve", "tp3-t20", "--regularization", "none", "--json"]);
    assert_eq!(code, 0, "{err}");
    let v: serde_json::Value = serde_json::from_str(out.trim()).expect("one JSON object");
    assert_eq!(v["problem"], "tp3-t20");
    assert_eq!(v["method"], "ilqr");
    assert_eq!(v["converged"], true);
    assert!(v["status"].as_str().unwrap().starts_with("converged"));
    let cost = v["cost"].as_f64().unwrap();
    assert!((cost - 58.32139).abs() < 1e-5, "{cost}");
    let trace = v["trace"].as_array().unwrap();
    assert_eq!(trace.len(), v["iterations"].as_u64().unwrap() as usize + 1);
    for key in [
        "cost",
        "alpha",
        "predicted_reduction",
        "actual_reduction",
        "regularization",
        "min_quu_eigenvalue",
        "gradient_norm",
    ] {
        assert!(trace[0].get(key).is_some(), "trace record lacks {key}");
    }
    assert_eq!(trace[0]["alpha"].as_f64().unwrap(), 1.0);
    assert_eq!(v["controls"].as_array().unwrap().len(), 19 * 50);
    assert_eq!(v["states"].as_array().unwrap().len(), 20 * 100);
}

#[test]
fn solve_table_and_errors() {
    let (code, out, err) = stagewise(&[
        "solve",
        "pendulum",
        "--method",
        "ddp",
        "--set",
        "T=20",
        "--max-iter",
        "3",
    ]);
    // not converged: the result is printed all the same, exit code 1, the status on stderr
    assert_eq!(code, 1, "{err}");
    assert!(
        out.starts_with("pendulum with ddp: max iterations"),
        "{out}"
    );
    // the summary first; the iteration table only with --verbose
    assert!(
        out.contains("  converged       no") && out.contains("  iterations      3"),
        "{out}"
    );
    assert!(!out.contains("dJ(1)pred"), "{out}");
    let (_, verbose, _) = stagewise(&[
        "solve",
        "pendulum",
        "--method",
        "ddp",
        "--set",
        "T=20",
        "--max-iter",
        "3",
        "--verbose",
    ]);
    // (the summary's lines but its time)
    for line in out.lines().filter(|l| !l.contains("time ")) {
        assert!(
            verbose.contains(line),
            "--verbose adds to the summary: {line}"
        );
    }
    assert_eq!(
        verbose.matches("dJ(1)pred").count(),
        1,
        "the table once: {verbose}"
    );
    assert!(err.contains("without converging: max iterations"), "{err}");
    let (code, _, err) = stagewise(&["solve", "pendulum", "--method", "newton"]);
    assert_eq!(code, 2);
    assert!(err.contains("unknown method `newton`"), "{err}");
    let (code, _, err) = stagewise(&["solve", "pendulum", "--regularization", "big"]);
    assert_eq!(code, 2);
    assert!(err.contains("unknown regularization `big`"), "{err}");
    let (code, _, err) = stagewise(&["solve", "pendulum", "--start", "3"]);
    assert_eq!(code, 2);
    assert!(err.contains("starts 1..=1, not 3"), "{err}");
    let (code, _, err) = stagewise(&["solve", "pendulum", "--method", "ilqr", "--step", "kkt"]);
    assert_eq!(code, 2);
    assert!(err.contains("invalid option `step`"), "{err}");
    // the KKT step computation of sqp
    let (code, out, err) = stagewise(&[
        "solve", "tp2", "--method", "sqp", "--step", "kkt", "--set", "T=10",
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("converged"), "{out}");
}

#[test]
fn reproduce_one_item_and_reject_unknown_ids() {
    let dir = std::env::temp_dir().join(format!("stagewise-cli-reproduce-{}", std::process::id()));
    let d = dir.to_str().unwrap();
    let (code, out, err) = stagewise(&[
        "reproduce",
        "--quick",
        "--out",
        d,
        "--only",
        "fig:alpha_comp_SN",
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("fig:alpha_comp_SN"), "{out}");
    // stderr is a pipe here, not a terminal: one progress line per step and per finished
    // item, then the total
    assert!(err.lines().any(|l| l.starts_with("[1/")), "{err}");
    assert!(err.contains("fig:alpha_comp_SN finished"), "{err}");
    assert!(err.contains("done in"), "{err}");
    for f in [
        "report.md",
        "report.html",
        "fig_alpha_comp_SN.svg",
        "fig_alpha_comp_SN.png",
        "fig_alpha_comp_SN.csv",
        "fig_alpha_comp_SN.json",
    ] {
        assert!(dir.join(f).is_file(), "missing {f}");
    }
    let (code, _, err) = stagewise(&["reproduce", "--out", d, "--only", "fig:nope"]);
    assert_eq!(code, 2);
    assert!(err.contains("unknown item `fig:nope`"), "{err}");
    // an --out that names a file
    let (code, _, err) = stagewise(&[
        "reproduce",
        "--out",
        "Cargo.toml",
        "--only",
        "fig:alpha_comp_SN",
    ]);
    assert_eq!(code, 2);
    assert!(err.contains("--out Cargo.toml is a file"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bench_quick_suite_runs_end_to_end() {
    // checks that every case produced a finite time and that the LQR cases converged in one
    // iteration to the Riccati solution; no time is asserted
    let (code, out, err) = stagewise(&["bench", "--suite", "quick", "--json"]);
    assert_eq!(code, 0, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).expect("JSON");
    let finite_pos = |x: &serde_json::Value| x.as_f64().is_some_and(|t| t.is_finite() && t > 0.0);
    assert!(finite_pos(&v["peak"]["gflops"]));
    // the cost of control limits, measured where they are active
    let limits = v["limits"].as_array().unwrap();
    assert_eq!(limits.len(), 2, "pendulum with iLQR and DDP");
    for l in limits {
        assert!(l["clamped"].as_u64().unwrap() > 0, "{l}");
        for key in [
            "iteration_unlimited",
            "iteration_limited",
            "backward_limited",
        ] {
            assert!(finite_pos(&l[key]), "{key}: {l}");
        }
    }
    // the peak is the largest of its measurements (one before each LQR size, one after)
    let peaks: Vec<f64> = v["peak"]["measurements"]
        .as_array()
        .unwrap()
        .iter()
        .map(|g| g.as_f64().unwrap())
        .collect();
    assert_eq!(peaks.len(), 3);
    // (JSON numbers read back to within an ulp or two)
    let largest = peaks.iter().copied().fold(0.0, f64::max);
    assert!((v["peak"]["gflops"].as_f64().unwrap() / largest - 1.0).abs() < 1e-12);
    // the peak is the better of faer's product and stagewise's kernel, each reported
    let (faer, kernel) = (
        v["peak"]["faer_gflops"].as_f64().unwrap(),
        v["peak"]["kernel_gflops"].as_f64().unwrap(),
    );
    assert!(faer > 0.0 && kernel > 0.0);
    assert!((faer.max(kernel) / largest - 1.0).abs() < 1e-12);
    assert!(["avx512", "avx2", "baseline"].contains(&v["peak"]["kernel_isa"].as_str().unwrap()));
    // the kernel also at 64 and 128 (issue 27's sizes against BLASFEO's dgemm)
    let sizes = v["peak"]["kernel_sizes"].as_array().unwrap();
    let ns: Vec<u64> = sizes.iter().map(|s| s[0].as_u64().unwrap()).collect();
    assert_eq!(ns, [64, 128]);
    assert!(sizes.iter().all(|s| finite_pos(&s[1])), "{sizes:?}");
    let phases = v["phases"].as_array().unwrap();
    assert_eq!(phases.len(), 2);
    // flops per stage by hand, classical 4n³+6mn²+4m²n+m³/3+2n²+4nm+2m² and square-root
    // n²p+p²n+p³/3+m²n+2np+2m²+2nm (p = n+m): 4x1 418 1/3 and 275 2/3, 12x4 11669 1/3 and 7445 1/3
    let flops = [
        (418.0 + 1.0 / 3.0, 275.0 + 2.0 / 3.0),
        (11669.0 + 1.0 / 3.0, 7445.0 + 1.0 / 3.0),
    ];
    // HPIPM's figures on the machine type of the instance the bench ran (issue 18's on
    // AVX-512, issue 27's on AVX2, none for the baseline) and their ratio to backward + forward
    let hpipm_here = match v["peak"]["kernel_isa"].as_str().unwrap() {
        "avx512" => [18.7e-6, 53.5e-6],
        "avx2" => [29.0e-6, 90.8e-6],
        _ => [f64::NAN; 2],
    };
    for (p, (hpipm, (fc, fs))) in phases.iter().zip(hpipm_here.into_iter().zip(flops)) {
        let bf = p["backward_forward"].as_f64().unwrap();
        let want =
            p["backward"]["median"].as_f64().unwrap() + p["forward"]["median"].as_f64().unwrap();
        assert!((bf / want - 1.0).abs() < 1e-12, "{p}");
        if hpipm.is_nan() {
            assert!(p["hpipm"].is_null() && p["hpipm_ratio"].is_null(), "{p}");
        } else {
            assert_eq!(p["hpipm"].as_f64(), Some(hpipm), "{p}");
            assert!((p["hpipm_ratio"].as_f64().unwrap() * bf / hpipm - 1.0).abs() < 1e-12);
        }
        let ratio = p["backward_gflops_square_root"].as_f64().unwrap()
            / p["backward_gflops"].as_f64().unwrap();
        assert!(
            (ratio / (fs / fc) - 1.0).abs() < 1e-12,
            "{ratio} vs {}",
            fs / fc
        );
        // the small sizes run in the fixed-size kernels, not in square-root form
        assert_eq!(p["square_root_stages"].as_u64(), Some(0));
    }
    for p in phases {
        for phase in ["derivatives", "backward", "forward", "iteration"] {
            assert!(finite_pos(&p[phase]["median"]), "{phase}: {p}");
        }
        // the whole iteration is timed as the sum of its phases in each run
        let fastest: f64 = ["derivatives", "backward", "forward"]
            .iter()
            .map(|q| p[q]["min"].as_f64().unwrap())
            .sum();
        assert!(
            p["iteration"]["min"].as_f64().unwrap() >= fastest * (1.0 - 1e-12),
            "{p}"
        );
        let croc = p["crocoddyl_backward"].as_f64().unwrap();
        let it = p["iteration"]["median"].as_f64().unwrap();
        let speedup = p["iteration_speedup_vs_crocoddyl"].as_f64().unwrap();
        assert!((speedup / (croc / it) - 1.0).abs() < 1e-12, "{p}");
        assert!(finite_pos(&p["backward_gflops"]));
        assert_eq!(p["converged_in_one_iteration"], true, "{p}");
        // the quick sizes (4x1, 12x4) run in the fixed-size kernels: the general stage is
        // timed beside them
        assert!(finite_pos(&p["general_backward"]["median"]), "{p}");
        assert!(finite_pos(&p["kernel_speedup"]), "{p}");
        assert!(finite_pos(&p["in_cache_backward_per_stage"]), "{p}");
        assert!(finite_pos(&p["in_cache_fraction_of_peak"]), "{p}");
        // the in-cache figure is the best of three solver instances
        let inst: Vec<f64> = p["in_cache_instances_per_stage"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect();
        assert_eq!(inst.len(), 3, "{p}");
        let best = inst.iter().copied().fold(f64::INFINITY, f64::min);
        let reported = p["in_cache_backward_per_stage"].as_f64().unwrap();
        assert!((reported / best - 1.0).abs() < 1e-12, "{p}");
    }
    for key in ["solves", "scaling", "threads"] {
        let cases = v[key].as_array().unwrap();
        assert!(!cases.is_empty(), "{key}");
        for c in cases {
            let t = c
                .get("per_iteration")
                .or(c.get("riccati_per_iteration"))
                .or(c.get("derivatives_n_threads"))
                .unwrap();
            assert!(finite_pos(t), "{key}: {c}");
        }
    }
    // the parallel cases time the whole iteration too and say what the default chose: the
    // 4x1 LQR's derivatives (about 1 us at T = 20) stay on one thread
    for c in v["threads"].as_array().unwrap() {
        assert!(
            finite_pos(&c["iteration_1_thread"]) && finite_pos(&c["iteration_n_threads"]),
            "{c}"
        );
        assert!(c["default_parallel"].is_boolean(), "{c}");
    }
    let lqr = v["threads"]
        .as_array()
        .unwrap()
        .iter()
        .find(|c| c["case"] == "lqr")
        .unwrap();
    assert_eq!(lqr["default_parallel"], false, "{lqr}");
    let (code, _, err) = stagewise(&["bench", "--suite", "huge"]);
    assert_eq!(code, 2);
    assert!(err.contains("unknown suite `huge`"), "{err}");
}

// Issue 13: a solve that does not converge still prints its result (here JSON) and exits 1;
// numerical trouble is a status, not an error (exit 2 with no JSON before); a full stderr
// (`2>/dev/full`) gives the exit code, not a panic (101).
#[test]
fn solve_prints_every_outcome_and_exits_by_status() {
    let (code, out, err) = stagewise(&[
        "solve",
        "pendulum",
        "--set",
        "T=20",
        "--max-iter",
        "2",
        "--json",
    ]);
    assert_eq!(code, 1, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(v["status"], "max iterations");
    assert_eq!(v["converged"], false);
    assert!(v["gradient_norm"].as_f64().unwrap() > 0.0);
    // unregularized Test Problem 4 from start 2 (an indefinite Q_uu): a status and a result
    let (code, out, err) = stagewise(&[
        "solve",
        "tp4",
        "--method",
        "ddp",
        "--start",
        "2",
        "--regularization",
        "none",
        "--max-iter",
        "30",
        "--json",
    ]);
    assert!(code == 0 || code == 1, "{code}: {err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(v["converged"], code == 0);
    let full = std::fs::OpenOptions::new().write(true).open("/dev/full");
    if let Ok(full) = full {
        for args in [
            &["solve", "pendulum", "--set", "T=5", "--max-iter", "1"][..],
            &["solve", "pendulum", "--method", "nope"][..],
        ] {
            let status = Command::new(env!("CARGO_BIN_EXE_stagewise"))
                .args(args)
                .stdout(std::process::Stdio::null())
                .stderr(full.try_clone().unwrap())
                .status()
                .unwrap();
            assert!(matches!(status.code(), Some(1 | 2)), "{args:?}: {status:?}");
        }
    }
}

// `--json --no-timings` is byte-identical across runs and thread counts, and carries the
// feedback policy: feedforward, gains and costate at the returned iterate. The terminal
// costate is checked against its definition λ_T = C_T,x = Q_f (x_T - x_f) from the printed
// final state (pendulum: Q_f = 30 I, x_f = (π, 0)).
#[test]
fn solve_json_without_timings_is_deterministic_and_has_the_policy() {
    let run = |threads: &str| {
        let (code, out, err) = stagewise(&[
            "solve",
            "pendulum",
            "--method",
            "ddp",
            "--json",
            "--no-timings",
            "--threads",
            threads,
        ]);
        assert_eq!(code, 0, "{err}");
        out
    };
    let (a, b, c) = (run("1"), run("1"), run("2"));
    assert_eq!(a, b);
    assert_eq!(a, c);
    let v: serde_json::Value = serde_json::from_str(&a).unwrap();
    assert!(v["trace"][0].get("time_forward").is_none());
    let f = |k: &str| -> Vec<f64> {
        v[k].as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect()
    };
    let (states, costate) = (f("states"), f("costate"));
    assert_eq!(f("feedforward").len(), 50);
    assert_eq!(f("feedback").len(), 50 * 2);
    assert_eq!(costate.len(), 51 * 2);
    let xt = &states[100..102];
    let lt = &costate[100..102];
    assert!(
        (lt[0] - 30.0 * (xt[0] - std::f64::consts::PI)).abs() < 1e-12,
        "{lt:?}"
    );
    assert!((lt[1] - 30.0 * xt[1]).abs() < 1e-12, "{lt:?}");
}

#[test]
fn constrained_problems_report_violation_multipliers_and_outer_iterations() {
    let (code, out, _) = stagewise(&["problems"]);
    assert_eq!(code, 0);
    assert!(out.contains("pendulum-reach:") && out.contains("unicycle-obstacles:"));
    assert!(out.contains("constraints: x_T = (3, 0, 0)"), "{out}");
    assert!(out.contains("u_max      = none"), "{out}");
    // JSON: the constrained fields, converged with both tolerances
    let json = |args: &[&str]| -> serde_json::Value {
        let mut all = vec!["solve"];
        all.extend_from_slice(args);
        all.extend_from_slice(&["--json", "--no-timings"]);
        let (code, out, err) = stagewise(&all);
        assert_eq!(code, 0, "{err}");
        serde_json::from_str(&out).unwrap()
    };
    // the default treatment (auto): the interior point for ddp with general constraints, to
    // IPOPT's optimum (tools/reference_ipopt.py) at violation 1e-8; the augmented Lagrangian
    // for ilqr; the stage QP for limits alone
    let v = json(&["unicycle-obstacles", "--method", "ddp"]);
    assert_eq!(
        (&v["treatment"], &v["converged"]),
        (&"ipm".into(), &true.into())
    );
    assert!(v["max_violation"].as_f64().unwrap() <= 1e-8);
    assert!((v["cost"].as_f64().unwrap() - 1.641774511789).abs() < 2e-8);
    let v = json(&["unicycle-obstacles", "--method", "ilqr"]);
    assert_eq!(v["treatment"], "box");
    let v = json(&["pendulum", "--set", "u_max=4", "--method", "ddp"]);
    assert_eq!(v["treatment"], "box");
    let v = json(&[
        "unicycle-obstacles",
        "--method",
        "ddp",
        "--constraints",
        "box",
    ]);
    assert_eq!(v["converged"], true);
    assert_eq!(v["treatment"], "box");
    assert!(v["max_violation"].as_f64().unwrap() <= 1e-6);
    // IPOPT's optimum, tools/reference_ipopt.py (within the violation tolerance's effect)
    assert!((v["cost"].as_f64().unwrap() - 1.641774511789).abs() < 1e-5);
    // 3 terminal equalities, 2 obstacles at stages 1..T (50 of them)
    assert_eq!(v["multipliers"]["eq"].as_array().unwrap().len(), 3);
    assert_eq!(v["multipliers"]["ineq"].as_array().unwrap().len(), 100);
    let outer = v["outer"].as_array().unwrap();
    assert_eq!(
        outer.len(),
        v["outer_iterations"].as_u64().unwrap() as usize
    );
    let inner: u64 = outer
        .iter()
        .map(|o| o["inner_iterations"].as_u64().unwrap())
        .sum();
    assert_eq!(inner, v["iterations"].as_u64().unwrap());
    // the table: the outer iterations and the multipliers
    let (code, out, _) = stagewise(&[
        "solve",
        "pendulum-reach",
        "--method",
        "ddp",
        "--constraints",
        "box",
    ]);
    assert_eq!(code, 0);
    assert!(
        out.contains("constraints     box") && out.contains("outer   penalty"),
        "{out}"
    );
    assert!(out.contains("multipliers     2 equalities"), "{out}");
    // limits by the augmented Lagrangian: never a clamped control, the limit still holds
    let (code, out, _) = stagewise(&[
        "solve",
        "pendulum",
        "--set",
        "u_max=4",
        "--constraints",
        "al",
        "--json",
        "--no-timings",
    ]);
    assert_eq!(code, 0);
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(v["treatment"], "al");
    let peak = v["controls"]
        .as_array()
        .unwrap()
        .iter()
        .map(|u| u.as_f64().unwrap().abs())
        .fold(0.0, f64::max);
    assert!(peak <= 4.0 + 1e-6 && peak > 3.99, "{peak}");
    // the constraint Jacobians (automatic) against finite differences
    let (code, out, err) = stagewise(&["check-derivatives", "unicycle-obstacles"]);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("h_z, g_z"), "{out}");
    // bad input
    let (code, _, err) = stagewise(&["solve", "pendulum", "--constraints", "soft"]);
    assert_eq!(code, 2);
    assert!(err.contains("unknown constraint treatment `soft`"), "{err}");
    let (code, _, err) = stagewise(&["solve", "pendulum", "--set", "u_max=-1"]);
    assert_eq!(code, 2);
    assert!(err.contains("u_max") && err.contains("none"), "{err}");
    let (code, _, err) = stagewise(&["solve", "unicycle-obstacles", "--violation-tol", "0"]);
    assert_eq!(code, 2);
    // named by the flag the user typed, with its domain
    assert!(
        err.contains("--violation-tol") && err.contains("greater than 0"),
        "{err}"
    );
}

// `stagewise mpc`: the documented JSON fields; the closed loop's cost is the plant's cost of
// the printed states and controls (recomputed here from the noise-free shrinking-horizon run,
// which replays the open-loop optimum: its cost is `solve`'s J* to 1e-8).
#[test]
fn mpc_json_has_the_documented_fields_and_the_table_answers_first() {
    let (code, out, err) = stagewise(&["mpc", "pendulum", "--shrinking", "--json"]);
    assert_eq!(code, 0, "{err}");
    let v: serde_json::Value = serde_json::from_str(out.trim()).expect("one JSON object");
    for key in [
        "success",
        "closed_loop_cost",
        "solve_time",
        "ticks",
        "final_error",
    ] {
        assert!(v.get(key).is_some(), "mpc --json lacks {key}");
    }
    for key in ["median", "p99", "max"] {
        let t = v["solve_time"][key].as_f64().unwrap();
        assert!(t > 0.0 && t < 60.0, "{key} = {t}");
    }
    assert_eq!(v["success"], true);
    let ticks = v["ticks"].as_array().unwrap();
    assert_eq!(ticks.len(), 50);
    for key in ["iterations", "solve_time", "cost", "status"] {
        assert!(ticks[0].get(key).is_some(), "tick lacks {key}");
    }
    let (_, solved, _) = stagewise(&["solve", "pendulum", "--method", "ddp", "--json"]);
    let s: serde_json::Value = serde_json::from_str(solved.trim()).unwrap();
    let (j, jc) = (
        s["cost"].as_f64().unwrap(),
        v["closed_loop_cost"].as_f64().unwrap(),
    );
    assert!((jc - j).abs() < 1e-8 * j, "{jc} vs {j}");
    // the table: the verdict first, then the distribution, then the ticks
    let (code, out, _) = stagewise(&[
        "mpc", "pendulum", "--rti", "--steps", "60", "--noise", "0.01",
    ]);
    assert_eq!(code, 0);
    let first = out.lines().next().unwrap();
    assert!(
        first.starts_with("pendulum MPC with ddp: success"),
        "{first}"
    );
    assert!(out.contains("median") && out.contains("p99"), "{out}");
    assert_eq!(
        out.lines().filter(|l| l.contains("max iterations")).count(),
        59
    );
    // a missed target is exit code 1; bad input exit code 2, naming the argument
    let (code, _, err) = stagewise(&["mpc", "cartpole", "--steps", "5"]);
    assert_eq!(code, 1, "{err}");
    assert!(err.contains("missed the target"), "{err}");
    for (args, what) in [
        (&["mpc", "pendulum", "--noise=-1"][..], "--noise"),
        (&["mpc", "pendulum", "--budget-ms", "0"][..], "--budget-ms"),
        (&["mpc", "pendulum", "--steps", "0"][..], "--steps"),
        (&["mpc", "pendulum", "--rti-step", "0.5"][..], "--rti"),
        (&["mpc", "pendulum", "--warm", "hot"][..], "warm start"),
        (&["mpc", "pendulum", "--method", "x"][..], "method"),
        (&["mpc", "nope"][..], "nope"),
    ] {
        let (code, _, err) = stagewise(args);
        assert_eq!(code, 2, "{args:?}: {err}");
        assert!(err.contains(what), "{args:?}: {err}");
    }
}

/// `stagewise mpc` on a problem with general constraints runs the interior-point ticks (the
/// default there): every tick converged, the plant out of the obstacles (the constraints'
/// definition in `stagewise problems`); the engine's box treatment refuses them by name.
#[test]
fn mpc_runs_the_interior_point_method_on_general_constraints() {
    let args = [
        "mpc",
        "unicycle-obstacles",
        "--method",
        "sqp",
        "--max-iter",
        "30",
        "--steps",
        "15",
        "--json",
    ];
    let (code, out, err) = stagewise(&args);
    assert_eq!(code, 0, "{err}");
    let v: serde_json::Value = serde_json::from_str(out.trim()).expect("one JSON object");
    assert_eq!(v["constraints"], "ipm");
    for t in v["ticks"].as_array().unwrap() {
        assert_eq!(t["status"], "converged", "{t}");
    }
    let states: Vec<f64> = serde_json::from_value(v["states"].clone()).unwrap();
    for x in states.chunks(3) {
        for (cx, cy) in [(1.0, 0.2), (2.0, -0.2)] {
            let d = ((x[0] - cx) * (x[0] - cx) + (x[1] - cy) * (x[1] - cy)).sqrt();
            assert!(d >= 0.4 - 1e-8, "{x:?} inside the obstacle at ({cx}, {cy})");
        }
    }
    let (code, _, err) = stagewise(&["mpc", "unicycle-obstacles", "--constraints", "box"]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("--constraints ipm"), "{err}");
    let (code, _, err) = stagewise(&["mpc", "pendulum", "--constraints", "al"]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("--constraints al"), "{err}");
}

/// Negative and non-finite numbers reach the check that names the flag and its domain
/// (before, clap told the user to pass `-5` after `--`), with exit code 2.
#[test]
fn numbers_out_of_their_domain_name_the_flag_and_the_domain() {
    for (args, flag, domain) in [
        (
            &["solve", "pendulum", "--max-iter", "-5"][..],
            "--max-iter",
            "a whole number, 0 or more",
        ),
        (
            &["solve", "pendulum", "--grad-tol", "-1e-3"][..],
            "--grad-tol",
            "greater than 0",
        ),
        (
            &["solve", "pendulum", "--violation-tol", "nan"][..],
            "--violation-tol",
            "greater than 0",
        ),
        (
            &["mpc", "pendulum", "--noise", "1e400"][..],
            "--noise",
            "finite number, 0 or more",
        ),
        (
            &["mpc", "pendulum", "--steps", "-3"][..],
            "--steps",
            "a whole number, 0 or more",
        ),
    ] {
        let (code, _, err) = stagewise(args);
        assert_eq!(code, 2, "{args:?}: {err}");
        assert!(
            err.contains(flag) && err.contains(domain),
            "{args:?}: {err}"
        );
        assert!(!err.contains("use '--"), "{args:?}: {err}");
    }
}

/// The commands the README and `docs/*.md` show in their shell blocks (`stagewise ...` or
/// `cargo run --release -- ...`), each run here as the binary and expected to end as those
/// pages say: exit code 0. Left out, by name: usage lines with placeholders (`PROBLEM`,
/// `[...]`), `reproduce` (minutes; its quick run is tested above) and the full `bench`
/// (its quick suite is tested above).
#[test]
fn every_documented_command_runs_and_succeeds() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let mut pages = vec![root.join("README.md")];
    for e in std::fs::read_dir(root.join("docs")).unwrap() {
        let p = e.unwrap().path();
        if p.extension().is_some_and(|x| x == "md") {
            pages.push(p);
        }
    }
    let mut ran = 0;
    for page in pages {
        let text = std::fs::read_to_string(&page).unwrap();
        let mut in_shell = false;
        for line in text.lines() {
            let t = line.trim();
            if let Some(lang) = t.strip_prefix("```") {
                in_shell = !in_shell && matches!(lang, "sh" | "bash" | "console");
                continue;
            }
            if !in_shell {
                continue;
            }
            let command = t.split(" #").next().unwrap().trim();
            let Some(args) = command
                .strip_prefix("cargo run --release -- ")
                .or_else(|| command.strip_prefix("stagewise "))
            else {
                continue;
            };
            let placeholder = args.contains('[') || args.split(' ').any(|w| w == "PROBLEM");
            let long = args.starts_with("reproduce") || args == "bench";
            if placeholder || long {
                continue;
            }
            let args: Vec<&str> = args.split_whitespace().collect();
            let dir = tempfile::tempdir().unwrap();
            let out = Command::new(env!("CARGO_BIN_EXE_stagewise"))
                .args(&args)
                .current_dir(dir.path())
                .output()
                .unwrap();
            assert_eq!(
                out.status.code(),
                Some(0),
                "{}: `{command}` failed: {}",
                page.display(),
                String::from_utf8_lossy(&out.stderr)
            );
            ran += 1;
        }
    }
    assert!(ran >= 6, "only {ran} documented commands found");
}
