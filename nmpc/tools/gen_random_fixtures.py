#!/usr/bin/env python3
"""Random feasible open-loop problems of the `ocp_solve` family, with IPOPT's optimum.

The family of issue 17: the kinematic bicycle (Euler or RK4, wheelbase 0.8–2 m) with the shipped
problems' input box `0 ≤ v ≤ v_max`, `|δ| ≤ δ_max` and rate limits (`|δ̇|` always, `|v̇|` half of
the time); N = 1…30, dt = 0.05…0.2 s, every weight log-uniform within a decade of 1
(0.1…10); references up to 10 m away with any heading — a goal pose, a straight line or an arc
(headings drawn from ±2π, so the wrapped error matters), the start heading anywhere too;
`u_prev` inside the box, so holding it is feasible and every problem has a solution; sometimes a
control horizon Hc < N.

Each problem is written in the `ocp_solve` problem-file format plus an `ipopt` object (cost, x,
u) as `gen_fixtures.py` does: direct multiple shooting in CasADi, exact Hessian, IPOPT (MUMPS)
at tolerance 1e-12, started from the guess the crate's tools use (the reference states with
x_0 = x0, every input u_prev). The cost is nonconvex (the heading wraps), so IPOPT is also
started from four more guesses (rollouts turning left and right, standing still, the plain
reference) and a problem is kept only when every one of those starts that IPOPT solves reaches
the optimum from the tools' guess to 1e-8 relative: the problems whose optimum is unique as far
as five starts can tell (with a nonconvex cost — the heading wraps, the car can stop — a local
solver may otherwise legitimately end elsewhere).

    python3 -m venv /work/scratch/nmpc/.venv-casadi
    /work/scratch/nmpc/.venv-casadi/bin/pip install casadi numpy
    .venv-casadi/bin/python nmpc/tools/gen_random_fixtures.py --count 120 --seed 17 --round 12 \\
        > nmpc/tests/fixtures/ipopt_random.json

`--no-ipopt` writes the problems only (for sweeps of the crate's solvers). Deterministic for a
given seed.

`--problems FILE` solves given problems instead of drawing new ones (a JSON list of problem
files, or a fixture object with a `problems` list; any `ipopt` entry is replaced) under the same
five-start rule. `tests/fixtures/ipopt_hard.json` is the seven problems of this family on which
the crate's SQP had not converged, drawn by `tests/random_problems.rs`'s strategy (each carries
its seed and index as `origin`):

    .venv-casadi/bin/python nmpc/tools/gen_random_fixtures.py --problems hard_cases.json \
        --round 12 > nmpc/tests/fixtures/ipopt_hard.json
"""
import argparse
import json
import math
import sys

import numpy as np

try:
    import casadi as ca
except ImportError:  # --no-ipopt needs only numpy
    ca = None


def loguni(rng, lo, hi):
    return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))


def make_problem(rng):
    """One random feasible problem (the family in the module docs)."""
    N = int(rng.integers(1, 31))
    dt = float(rng.uniform(0.05, 0.2))
    L = float(rng.uniform(0.8, 2.0))
    integ = "rk4" if rng.random() < 1 / 3 else "euler"
    vmax = float(rng.uniform(0.4, 1.2))
    dmax = float(rng.uniform(0.25, 0.6))
    rate = [None if rng.random() < 0.5 else float(rng.uniform(0.5, 2.0)), float(rng.uniform(0.15, 0.6))]
    x0 = [float(rng.uniform(-5, 5)), float(rng.uniform(-5, 5)), float(rng.uniform(-math.pi, math.pi))]
    # The reference starts up to 10 m away in any direction, with any heading.
    d, bearing = float(rng.uniform(0, 10)), float(rng.uniform(-math.pi, math.pi))
    px, py = x0[0] + d * math.cos(bearing), x0[1] + d * math.sin(bearing)
    psi = float(rng.uniform(-2 * math.pi, 2 * math.pi))
    kind = rng.integers(0, 3)
    t = dt * np.arange(N + 1)
    vref = float(rng.uniform(0, vmax))
    if kind == 0:  # a goal pose
        vref = 0.0
        R = np.tile([px, py, psi], (N + 1, 1))
    elif kind == 1:  # a straight line
        R = np.stack([px + vref * t * math.cos(psi), py + vref * t * math.sin(psi), np.full(N + 1, psi)], 1)
    else:  # an arc
        kappa = float(rng.uniform(-1.0, 1.0)) / L
        h = psi + vref * kappa * t
        if abs(kappa) < 1e-9:
            R = np.stack([px + vref * t * math.cos(psi), py + vref * t * math.sin(psi), h], 1)
        else:
            R = np.stack([px + (np.sin(h) - math.sin(psi)) / kappa, py - (np.cos(h) - math.cos(psi)) / kappa, h], 1)
    u_prev = [float(rng.uniform(0, vmax)), float(rng.uniform(-dmax, dmax))]
    choice = rng.integers(0, 3)
    u_ref = [[0.0, 0.0], [vref, 0.0], [float(rng.uniform(0, vmax)), float(rng.uniform(-dmax, dmax))]][choice]
    w = lambda n: [loguni(rng, 0.1, 10.0) for _ in range(n)]
    p = {"model": {"kind": "kinematic_bicycle", "wheelbase": L, "integrator": integ},
         "dt": dt, "horizon": N}
    if N >= 3 and rng.random() < 0.25:
        p["control_horizon"] = int(rng.integers(1, N))
    p.update({"x0": x0, "u_prev": u_prev, "reference": R.tolist(), "u_ref": u_ref,
              "weights": {"state": w(3), "input": w(2), "rate": w(2), "terminal": w(3)},
              "bounds": {"u_min": [0.0, -dmax], "u_max": [vmax, dmax], "rate_max": rate}})
    return p


def step(L, integ, x, u, dt):
    f = lambda s: ca.vertcat(u[0] * ca.cos(s[2]), u[0] * ca.sin(s[2]), u[0] / L * ca.tan(u[1]))
    if integ == "euler":
        return x + dt * f(x)
    k1 = f(x)
    k2 = f(x + dt / 2 * k1)
    k3 = f(x + dt / 2 * k2)
    k4 = f(x + dt * k3)
    return x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def wrap(e):
    return ca.atan2(ca.sin(e), ca.cos(e))


class Nlp:
    """The problem's NLP in CasADi (as gen_fixtures.py builds it, kinematic bicycle only)."""

    def __init__(self, p):
        L, integ = p["model"]["wheelbase"], p["model"]["integrator"]
        N, dt = p["horizon"], p["dt"]
        hc = p.get("control_horizon") or N
        self.N, self.hc, self.p = N, hc, p
        W, B = p["weights"], p["bounds"]
        R = np.array(p["reference"])
        uref = np.array(p["u_ref"], float)
        X = [ca.SX.sym(f"x{k}", 3) for k in range(N + 1)]
        U = [ca.SX.sym(f"u{j}", 2) for j in range(hc)]
        inf = ca.inf
        self.lbw = [-inf] * (3 * (N + 1)) + [v for _ in range(hc) for v in B["u_min"]]
        self.ubw = [inf] * (3 * (N + 1)) + [v for _ in range(hc) for v in B["u_max"]]
        g, self.lbg, self.ubg = [X[0] - np.array(p["x0"])], [0] * 3, [0] * 3
        for k in range(N):
            g.append(X[k + 1] - step(L, integ, X[k], U[min(k, hc - 1)], dt))
            self.lbg += [0] * 3
            self.ubg += [0] * 3
        J = 0
        for k in range(N + 1):
            e = X[k] - R[k]
            e = ca.vertcat(e[0], e[1], wrap(e[2]))
            q = W["state"] if k < N else W["terminal"]
            J += sum(q[i] * e[i] ** 2 for i in range(3))
        for j in range(hc):
            up = np.array(p["u_prev"]) if j == 0 else U[j - 1]
            ur = uref if uref.ndim == 1 else uref[j]
            for i in range(2):
                J += W["input"][i] * (U[j][i] - ur[i]) ** 2 + W["rate"][i] * (U[j][i] - up[i]) ** 2
                r = B["rate_max"][i]
                if r is not None:
                    g.append(U[j][i] - up[i])
                    self.lbg.append(-r * dt)
                    self.ubg.append(r * dt)
        nlp = {"x": ca.vertcat(*X, *U), "f": J, "g": ca.vertcat(*g)}
        opts = {"ipopt.print_level": 0, "print_time": 0, "ipopt.sb": "yes", "ipopt.tol": 1e-12,
                "ipopt.max_iter": 3000, "ipopt.bound_relax_factor": 0.0}
        self.solver = ca.nlpsol("S", "ipopt", nlp, opts)

    def guess_reference(self):
        p = self.p
        xs = [p["x0"]] + p["reference"][1:]
        return [v for x in xs for v in x] + list(p["u_prev"]) * self.hc

    def guess_rollout(self, v, delta):
        p = self.p
        L, dt = p["model"]["wheelbase"], p["dt"]
        x = list(p["x0"])
        xs = [x]
        for _ in range(self.N):
            x = [x[0] + dt * v * math.cos(x[2]), x[1] + dt * v * math.sin(x[2]), x[2] + dt * v / L * math.tan(delta)]
            xs.append(x)
        return [c for x in xs for c in x] + [v, delta] * self.hc

    def solve(self, w0):
        sol = self.solver(x0=w0, lbx=self.lbw, ubx=self.ubw, lbg=self.lbg, ubg=self.ubg)
        st = self.solver.stats()
        N, hc = self.N, self.hc
        z = np.array(sol["x"]).ravel()
        xs = z[:(N + 1) * 3].reshape(N + 1, 3)
        us = z[(N + 1) * 3:].reshape(hc, 2)
        ufull = np.vstack([us, np.repeat(us[-1:], N - hc, 0)]) if hc < N else us
        return {"status": st["return_status"], "success": bool(st["success"]),
                "iterations": int(st["iter_count"]), "cost": float(sol["f"]),
                "x": xs.tolist(), "u": ufull.tolist()}


def ipopt_optimum(p):
    """IPOPT from the tools' guess, or None when another start finds a lower optimum."""
    nlp = Nlp(p)
    main = nlp.solve(nlp.guess_reference())
    if not main["success"]:
        return None, "IPOPT " + main["status"]
    B = p["bounds"]
    vm, dm = B["u_max"][0], B["u_max"][1]
    x0 = p["x0"]
    # The plain reference (every state r_k, also x_0) is not a feasible start; IPOPT copes.
    plain = [v for x in p["reference"] for v in x] + list(p["u_prev"]) * nlp.hc
    plain[:3] = x0
    for w0 in (nlp.guess_rollout(0.5 * vm, dm), nlp.guess_rollout(0.5 * vm, -dm),
               nlp.guess_rollout(0.0, 0.0), plain):
        other = nlp.solve(w0)
        if other["success"] and abs(other["cost"] - main["cost"]) > 1e-8 * max(abs(main["cost"]), 1.0):
            return None, f"tools' start reaches {main['cost']:.9g}, another start {other['cost']:.9g}"
    return main, None


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--count", type=int, default=120)
    ap.add_argument("--seed", type=int, default=17)
    ap.add_argument("--no-ipopt", action="store_true", help="problems only, no IPOPT solutions")
    ap.add_argument("--round", type=int, default=None,
                    help="significant digits of IPOPT's x and u in the output (the cost is kept exact)")
    ap.add_argument("--problems", default=None,
                    help="solve the problems of this JSON file (a list of problem files, or an "
                         "object with a 'problems' list) instead of drawing --count new ones")
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    if args.problems:
        with open(args.problems) as f:
            given = json.load(f)
        if isinstance(given, dict):
            given = given["problems"]
        # Every given problem once, without its old solution.
        candidates = iter([{k: v for k, v in p.items() if k != "ipopt"} for p in given])
    else:
        # New problems until --count are kept.
        candidates = iter(lambda: make_problem(rng), None)
    problems, drawn, skipped = [], 0, 0
    while args.problems or len(problems) < args.count:
        p = next(candidates, None)
        if p is None:
            break
        drawn += 1
        if not args.no_ipopt:
            sol, why = ipopt_optimum(p)
            if sol is None:
                skipped += 1
                print(f"problem {drawn - 1} skipped: {why}", file=sys.stderr)
                continue
            if args.round:
                r = lambda v: float(f"{v:.{args.round}g}")
                sol["x"] = [[r(v) for v in row] for row in sol["x"]]
                sol["u"] = [[r(v) for v in row] for row in sol["u"]]
            p["ipopt"] = sol
        problems.append(p)
    out = {"generator": "nmpc/tools/gen_random_fixtures.py", "seed": args.seed, "drawn": drawn,
           "skipped": skipped, "problems": problems}
    if args.problems:
        del out["seed"]
        out["source"] = args.problems
    if ca is not None:
        out["casadi"] = ca.__version__
    json.dump(out, sys.stdout, indent=None, separators=(",", ":"))
    print()


if __name__ == "__main__":
    main()
