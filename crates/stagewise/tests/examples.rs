//! Runs the programs in `examples/` as part of the test suite; each returns an error unless it
//! reached its goal (status converged, final state within its `GOAL_TOLERANCE`).

#[path = "../examples/unicycle.rs"]
#[allow(dead_code)]
mod unicycle;

#[path = "../examples/quadrotor.rs"]
#[allow(dead_code)]
mod quadrotor;

#[test]
fn unicycle_example_reaches_its_goal_with_ddp_and_ilqr() {
    unicycle::main().expect("the unicycle example reaches its goal");
}

#[test]
fn quadrotor_example_reaches_its_hover_point_within_the_thrust_limits() {
    quadrotor::main().expect("the quadrotor example reaches its goal");
}

#[path = "../examples/swing_up.rs"]
#[allow(dead_code)]
mod swing_up;

#[test]
fn swing_up_example_reaches_upright_and_its_feedback_holds_it_under_noise() {
    swing_up::main().expect("the swing-up example reaches upright and stabilizes");
}
