//! The presets hold the paper's numbers (Table `tab:sys_params`, the definitions of Test
//! Problems 3 and 4, the starting-point tables) and bad parameters give typed errors.

use stagewise::model::{CostRule, Scheme};
use stagewise_problems::{Builtin, Instance, ParamError};

fn build(name: &str) -> Builtin {
    Builtin::build(name, &[]).unwrap()
}

#[test]
fn continuous_presets_read_back() {
    // (name, T, Δt, substeps, Q, R, Qf, x0, xf)
    type Row = (
        &'static str,
        usize,
        f64,
        usize,
        f64,
        f64,
        f64,
        Vec<f64>,
        Vec<f64>,
    );
    let table: [Row; 4] = [
        (
            "pendulum",
            50,
            0.1,
            100,
            3.0,
            3.0,
            30.0,
            vec![0.0, 0.0],
            vec![std::f64::consts::PI, 0.0],
        ),
        (
            "cartpole",
            30,
            0.1,
            100,
            10.0,
            0.001,
            1e4,
            vec![0.0, 0.0, std::f64::consts::PI, 0.0],
            vec![0.0; 4],
        ),
        (
            "tp1",
            2500,
            0.01,
            1000,
            2.0,
            2.0,
            1e10,
            vec![1.0],
            vec![1.5],
        ),
        ("tp2", 50, 0.01, 100, 20.0, 2.0, 20.0, vec![5.0], vec![0.0]),
    ];
    for (name, t, dt, n, q, r, qf, x0, xf) in table {
        let b = build(name);
        macro_rules! check {
            ($p:expr) => {{
                let m = $p.model();
                assert_eq!($p.horizon(), t, "{name}");
                assert_eq!(m.control_dt(), dt, "{name}");
                assert_eq!(m.substeps(), n, "{name}");
                assert_eq!(m.scheme(), Scheme::Euler);
                assert_eq!(m.cost_rule(), CostRule::Substeps);
                let c = m.cost();
                for i in 0..x0.len() {
                    assert_eq!(c.q()[(i, i)], q, "{name}");
                    assert_eq!(c.qf()[(i, i)], qf, "{name}");
                }
                assert_eq!(c.r()[(0, 0)], r, "{name}");
                assert_eq!($p.x0(), &x0[..], "{name}");
                assert_eq!(c.xf(), &xf[..], "{name}");
            }};
        }
        match b.instance() {
            Instance::Pendulum(p) => {
                check!(p);
                let o = p.model().ode();
                assert_eq!((o.m, o.l, o.g), (1.0, 1.0, 9.81));
            }
            Instance::CartPole(p) => {
                check!(p);
                let o = p.model().ode();
                assert_eq!((o.mc, o.mp, o.l, o.g), (1.0, 0.1, 0.5, 9.81));
            }
            Instance::Tp1(p) => check!(p),
            Instance::Tp2(p) => check!(p),
            _ => unreachable!(),
        }
    }
}

#[test]
fn test_problem_presets_read_back() {
    for (name, n, m, stages, mu) in [
        ("tp3", 100, 50, 99, 1.0 / 200.0),
        ("tp3-t20", 100, 50, 19, 1.0 / 20.0),
    ] {
        let b = build(name);
        assert_eq!((b.nx(), b.nu(), b.horizon()), (n, m, stages));
        assert_eq!(b.params().real("mu"), mu);
        assert_eq!(b.params().real("offset"), 0.5);
        let Instance::Tp3(p) = b.instance() else {
            unreachable!()
        };
        assert!(p.x0().iter().all(|v| *v == 0.0));
        // x_2 = A·0 + B u + 0 with u = e_1: column 1 of B, B_i1 = (i-1)/150
        let mut u = vec![0.0; stages * m];
        u[0] = 1.0;
        let r = p.rollout(&u).unwrap();
        for i in 0..n {
            assert!((r.states[n + i] - i as f64 / 150.0).abs() < 1e-15);
        }
    }
    let b = build("tp4");
    assert_eq!((b.nx(), b.nu(), b.horizon()), (100, 10, 99));
    let Instance::Tp4(p) = b.instance() else {
        unreachable!()
    };
    assert_eq!(p.x0()[0], 1.0 / 200.0);
    assert_eq!(p.x0()[99], 100.0 / 200.0);
}

#[test]
fn starting_points_follow_the_tables() {
    let tp3 = build("tp3-t20");
    let m = 50;
    let s4 = tp3.start(4).unwrap();
    // paper t = 1 (our stage 0) is odd: +0.01; t = 2: -0.01
    assert_eq!((s4[0], s4[m]), (0.01, -0.01));
    let s5 = tp3.start(5).unwrap();
    assert_eq!((s5[0], s5[m]), (-0.01, 0.01));
    let tp4 = build("tp4");
    let s4 = tp4.start(4).unwrap();
    assert_eq!((s4[0], s4[10]), (0.01, 0.0));
    let s5 = tp4.start(5).unwrap();
    assert_eq!((s5[0], s5[10]), (-0.01, 0.0));
    assert!(tp4.start(2).unwrap().iter().all(|v| *v == 0.01));
    assert!(tp4.start(3).unwrap().iter().all(|v| *v == -0.01));
    for name in ["pendulum", "cartpole", "tp1", "tp2", "tp3", "tp4"] {
        let b = build(name);
        assert!(b.start(1).unwrap().iter().all(|v| *v == 0.0));
        assert_eq!(b.start(1).unwrap().len(), b.horizon() * b.nu());
        // seeded: same seed same controls, another seed others
        assert_eq!(b.random_start(3), b.random_start(3));
        assert_ne!(b.random_start(3), b.random_start(4));
    }
    assert!(matches!(
        build("pendulum").start(2),
        Err(ParamError::UnknownStart { count: 1, .. })
    ));
}

#[test]
fn bad_parameters_are_typed_errors() {
    let set = |k: &str, v: &str| vec![(k.to_string(), v.to_string())];
    assert!(matches!(
        Builtin::build("nope", &[]),
        Err(ParamError::UnknownProblem { .. })
    ));
    assert!(matches!(
        Builtin::build("pendulum", &set("n", "3")),
        Err(ParamError::UnknownKey { .. })
    ));
    assert!(matches!(
        Builtin::build("pendulum", &set("T", "abc")),
        Err(ParamError::BadValue { .. })
    ));
    assert!(matches!(
        Builtin::build("pendulum", &set("T", "0")),
        Err(ParamError::BadValue { .. })
    ));
    assert!(matches!(
        Builtin::build("pendulum", &set("dt", "0.03")),
        Err(ParamError::BadValue { .. })
    ));
    assert!(matches!(
        Builtin::build("pendulum", &set("scheme", "rk5")),
        Err(ParamError::BadValue { .. })
    ));
    assert!(matches!(
        Builtin::build("tp3", &set("T", "1")),
        Err(ParamError::BadValue { .. })
    ));
    let e = Builtin::build("pendulum", &set("dt", "0.03"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("dt") && e.contains("whole number"), "{e}");
    // fractions are accepted
    let b = Builtin::build("tp3", &set("mu", "1/20")).unwrap();
    assert_eq!(b.params().real("mu"), 0.05);
}
