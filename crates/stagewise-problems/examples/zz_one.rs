use stagewise::{Method, Problem, Solver};
use stagewise_problems::lqr::Lqr;
fn main() {
    let a: Vec<String> = std::env::args().collect();
    let nx: usize = a[1].parse().unwrap();
    let nu: usize = a[2].parse().unwrap();
    let what = a[3].clone();
    let reps: usize = a[4].parse().unwrap();
    let t = 100;
    let p = Problem::new(Lqr::new(nx, nu), vec![1.0; nx], t).unwrap();
    let mut o = Method::Ilqr.options();
    o.threads = Some(1);
    let mut s = Solver::new(&p, o, &vec![0.0; t * nu]).unwrap();
    s.compute_derivatives().unwrap();
    s.backward_pass().unwrap();
    for _ in 0..reps {
        match what.as_str() {
            "d" => {
                s.compute_derivatives().unwrap();
            }
            "b" => {
                s.backward_pass().unwrap();
            }
            _ => {
                s.try_step(1.0);
            }
        }
    }
}
