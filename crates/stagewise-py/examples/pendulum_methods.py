"""The pendulum swing-up solved by every method; the cost against the iterations plotted with
matplotlib if it is installed (into pendulum_methods.png), skipped otherwise.

    python crates/stagewise-py/examples/pendulum_methods.py
"""

import stagewise


def main(plot=True):
    p = stagewise.problem("pendulum")
    results = {m: stagewise.solve(p, m) for m in stagewise.METHODS}
    print(f"{'method':<8} {'status':<12} {'iterations':>10} {'cost':>20}")
    for m, r in results.items():
        print(f"{m:<8} {r.status:<12} {r.iterations:>10} {r.cost:>20.12f}")
    if plot:
        try:
            import matplotlib

            matplotlib.use("Agg")
            import matplotlib.pyplot as plt
        except ImportError:
            print("matplotlib is not installed: no plot")
            return results
        best = min(r.cost for r in results.values())
        for m, r in results.items():
            gaps = [max(rec["cost"] - best, 1e-16) for rec in r.trace]
            plt.semilogy(gaps, label=m)
        plt.xlabel("iteration")
        plt.ylabel("J - J*")
        plt.legend()
        plt.savefig("pendulum_methods.png", dpi=100)
        print("wrote pendulum_methods.png")
    return results


if __name__ == "__main__":
    main()
