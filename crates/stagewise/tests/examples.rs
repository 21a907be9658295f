//! Runs the programs in `examples/` as part of the test suite.

#[path = "../examples/unicycle.rs"]
#[allow(dead_code)]
mod unicycle;

#[test]
fn unicycle_example_runs() {
    unicycle::main().expect("the unicycle example succeeds");
}
