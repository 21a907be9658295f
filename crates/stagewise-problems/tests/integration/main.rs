//! The integration tests of the built-in problems, one test binary (each file a module: the
//! engine's generic code for every built-in is compiled once, not once per file). The
//! allocation test stays its own binary: it counts allocations with a global allocator.

mod constrained;
mod continuous_ad;
mod dependable;
mod derivatives;
mod fuzz;
mod mpc_loop;
mod paper;
mod presets;
mod restart;
mod shooting;
mod solver;
mod square_root;
mod starts;
