"""A parameter sweep that scales out: the pendulum solved by DDP from seeded random starts,
one independent job per seed. The same job function runs on a process pool
(concurrent.futures, the default), on Ray or on Dask when they are installed, so the script
goes from a laptop to a cluster unchanged; results are identical whichever executor runs them
(each job is seeded).

    python crates/stagewise-py/examples/sweep.py [--workers 2] [--executor pool|ray|dask]
"""

import argparse

import numpy as np

import stagewise


def job(seed):
    """One solve from a seeded random start: (seed, status, iterations, cost)."""
    p = stagewise.problem("pendulum")
    u0 = np.random.default_rng(seed).normal(0.0, 2.0, size=(p.horizon, p.nu))
    r = stagewise.solve(p, "ddp", controls=u0)
    return seed, r.status, r.iterations, r.cost


def sweep(seeds, workers=2, executor="pool"):
    if executor == "ray":
        import ray

        ray.init(num_cpus=workers, ignore_reinit_error=True)
        remote = ray.remote(job)
        return ray.get([remote.remote(s) for s in seeds])
    if executor == "dask":
        from dask.distributed import Client

        with Client(n_workers=workers, threads_per_worker=1, processes=True) as c:
            return c.gather(c.map(job, seeds))
    if workers == 1:
        return [job(s) for s in seeds]
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(max_workers=workers) as pool:
        return list(pool.map(job, seeds))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--executor", default="pool", choices=["pool", "ray", "dask"])
    ap.add_argument("--seeds", type=int, default=8)
    a = ap.parse_args()
    results = sweep(range(a.seeds), a.workers, a.executor)
    costs = sorted(r[3] for r in results)
    for seed, status, it, cost in results:
        print(f"seed {seed}: {status}, {it} iterations, J = {cost:.10f}")
    print(f"best J = {costs[0]:.10f}; {sum(r[1] == 'converged' for r in results)} of {len(results)} converged")


if __name__ == "__main__":
    main()
