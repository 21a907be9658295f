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
