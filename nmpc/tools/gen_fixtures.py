#!/usr/bin/env python3
"""Generates the IPOPT reference solutions the `nmpc` crate's tests compare against.

Each problem is written in the `ocp_solve` problem-file format (see nmpc/README.md), with the
optional extensions `control_horizon` and `bounds.state` (soft state bounds), plus an `ipopt`
object holding IPOPT's optimum (cost, x, u). The NLP is built directly with CasADi, as in
../shared/peers/casadi-nmpc/casadi_nmpc.py: direct multiple shooting, exact Hessian, IPOPT with
MUMPS, tolerance 1e-12.

    python3 -m venv /work/venv-nmpc && /work/venv-nmpc/bin/pip install casadi numpy
    /work/venv-nmpc/bin/python nmpc/tools/gen_fixtures.py > nmpc/tests/fixtures/ipopt_problems.json

The generator is deterministic (seeded).
"""
import json
import math
import sys

import casadi as ca
import numpy as np

RNG = np.random.default_rng(20261213)


def traj_a(t, vmax=0.8):
    w = vmax / 25.91826256905587
    th = w * t
    x, y = 10 * np.exp(np.cos(th)), 15 * np.exp(np.sin(th))
    dx, dy = -10 * np.sin(th) * np.exp(np.cos(th)), 15 * np.cos(th) * np.exp(np.sin(th))
    return np.stack([x, y, np.unwrap(np.arctan2(dy, dx))], 1)


def traj_b(t):
    return np.stack([1 + t / 10, np.sin(0.1 * t), np.arctan(np.cos(0.1 * t))], 1)


def arc(t, v, kappa, psi0):
    psi = psi0 + v * kappa * t
    if abs(kappa) < 1e-9:
        return np.stack([v * t * np.cos(psi0), v * t * np.sin(psi0), psi], 1)
    return np.stack([(np.sin(psi) - np.sin(psi0)) / kappa, -(np.cos(psi) - np.cos(psi0)) / kappa, psi], 1)


def rhs(kind, L, x, u):
    if kind == "kinematic_bicycle":
        return ca.vertcat(u[0] * ca.cos(x[2]), u[0] * ca.sin(x[2]), u[0] / L * ca.tan(u[1]))
    return ca.vertcat(x[3] * ca.cos(x[2]), x[3] * ca.sin(x[2]), x[3] / L * ca.tan(x[4]), u[0], u[1])


def step(kind, L, integ, x, u, dt):
    f = lambda s: rhs(kind, L, s, u)
    if integ == "euler":
        return x + dt * f(x)
    k1 = f(x)
    k2 = f(x + dt / 2 * k1)
    k3 = f(x + dt / 2 * k2)
    k4 = f(x + dt * k3)
    return x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def wrap(e):
    return ca.atan2(ca.sin(e), ca.cos(e))


def solve_ipopt(p):
    kind, L, integ = p["model"]["kind"], p["model"]["wheelbase"], p["model"]["integrator"]
    N, dt, hc = p["horizon"], p["dt"], p.get("control_horizon") or p["horizon"]
    nx = 3 if kind == "kinematic_bicycle" else 5
    nu = 2
    W = p["weights"]
    B = p["bounds"]
    R = np.array(p["reference"])
    uref = np.array(p["u_ref"], float)
    X = [ca.SX.sym(f"x{k}", nx) for k in range(N + 1)]
    U = [ca.SX.sym(f"u{j}", nu) for j in range(hc)]
    w, lbw, ubw, w0 = [], [], [], []
    g, lbg, ubg = [], [], []
    J = 0
    inf = ca.inf
    for k in range(N + 1):
        w.append(X[k]); lbw += [-inf] * nx; ubw += [inf] * nx
        w0 += list(p["x0"]) if k == 0 else list(R[k])
    for j in range(hc):
        w.append(U[j])
        lbw += [(-inf if v is None else v) for v in B["u_min"]]
        ubw += [(inf if v is None else v) for v in B["u_max"]]
        w0 += list(p["u_prev"])
    g.append(X[0] - np.array(p["x0"])); lbg += [0] * nx; ubg += [0] * nx
    for k in range(N):
        uk = U[min(k, hc - 1)]
        g.append(X[k + 1] - step(kind, L, integ, X[k], uk, dt)); lbg += [0] * nx; ubg += [0] * nx
    for k in range(N + 1):
        e = X[k] - R[k]
        e = ca.vertcat(e[0], e[1], wrap(e[2]), *[e[i] for i in range(3, nx)])
        q = W["state"] if k < N else W["terminal"]
        J += sum(q[i] * e[i] ** 2 for i in range(nx))
    for j in range(hc):
        up = np.array(p["u_prev"]) if j == 0 else U[j - 1]
        ur = uref if uref.ndim == 1 else uref[j]
        for i in range(nu):
            J += W["input"][i] * (U[j][i] - ur[i]) ** 2 + W["rate"][i] * (U[j][i] - up[i]) ** 2
            r = B["rate_max"][i]
            if r is not None:
                g.append(U[j][i] - up[i]); lbg.append(-r * dt); ubg.append(r * dt)
    sb = B.get("state")
    if sb:
        for k in range(1, N + 1):
            for i in range(nx):
                for side in ("lower", "upper"):
                    b = sb[side][i]
                    if b is None:
                        continue
                    s = ca.SX.sym(f"s{k}{i}{side}")
                    w.append(s); lbw.append(0); ubw.append(inf); w0.append(0.0)
                    J += sb["l1"][i] * s + sb["l2"][i] * s ** 2
                    if side == "lower":
                        g.append(X[k][i] + s); lbg.append(b); ubg.append(inf)
                    else:
                        g.append(X[k][i] - s); lbg.append(-inf); ubg.append(b)
    nlp = {"x": ca.vertcat(*w), "f": J, "g": ca.vertcat(*g)}
    opts = {"ipopt.print_level": 0, "print_time": 0, "ipopt.sb": "yes", "ipopt.tol": 1e-12,
            "ipopt.max_iter": 3000,
            # no relaxation of the bounds (the default 1e-8 relative shifts soft-bound costs)
            "ipopt.bound_relax_factor": 0.0}
    S = ca.nlpsol("S", "ipopt", nlp, opts)
    sol = S(x0=w0, lbx=lbw, ubx=ubw, lbg=lbg, ubg=ubg)
    st = S.stats()
    z = np.array(sol["x"]).ravel()
    xs = z[:(N + 1) * nx].reshape(N + 1, nx)
    us = z[(N + 1) * nx:(N + 1) * nx + hc * nu].reshape(hc, nu)
    ufull = np.vstack([us, np.repeat(us[-1:], N - hc, 0)]) if hc < N else us
    return {"status": st["return_status"], "success": bool(st["success"]),
            "iterations": int(st["iter_count"]), "cost": float(sol["f"]),
            "x": xs.tolist(), "u": ufull.tolist()}


def rnd(a, b):
    return float(RNG.uniform(a, b))


def make_problem(i):
    kind = "actuated_bicycle" if i >= 50 else "kinematic_bicycle"
    integ = "rk4" if i % 3 == 2 else "euler"
    N = int(RNG.choice([5, 10, 10, 15, 20]))
    dt = float(RNG.choice([0.1, 0.1, 0.05]))
    L = rnd(0.8, 2.0)
    t0 = rnd(0, 200)
    tt = t0 + dt * np.arange(N + 1)
    src = i % 3
    if src == 0:
        R = traj_a(tt, rnd(0.5, 1.0))
    elif src == 1:
        R = traj_b(tt)
    else:
        R = arc(dt * np.arange(N + 1), rnd(0.3, 1.0), rnd(-0.5, 0.5), rnd(-3, 3)) + np.array([rnd(-5, 5), rnd(-5, 5), 0])
    vref = float(np.hypot(*(R[1, :2] - R[0, :2])) / dt)
    x0 = R[0] + np.array([rnd(-0.4, 0.4), rnd(-0.4, 0.4), rnd(-0.3, 0.3)])
    W = {"state": [rnd(0.5, 5), rnd(0.5, 5), rnd(0.1, 2)], "input": [rnd(0.001, 0.1), rnd(0.001, 0.1)],
         "rate": [rnd(0.05, 2), rnd(0.05, 2)], "terminal": [rnd(1, 10), rnd(1, 10), rnd(0.5, 5)]}
    p = {"model": {"kind": kind, "wheelbase": L, "integrator": integ}, "dt": dt, "horizon": N}
    if kind == "kinematic_bicycle":
        vmax = rnd(0.4, 1.2)
        dmax = rnd(0.25, 0.6)
        B = {"u_min": [0.0, -dmax], "u_max": [vmax, dmax],
             "rate_max": [None if RNG.random() < 0.5 else rnd(0.5, 2.0), rnd(0.15, 0.6)]}
        u_prev = [rnd(0, vmax), rnd(-dmax, dmax)]
        u_ref = [vref if RNG.random() < 0.5 else 0.0, 0.0]
        if i % 5 == 4:  # a lateral corridor (soft) that binds
            yc = float(R[:, 1].mean())
            B["state"] = {"lower": [None, yc - rnd(0.05, 0.3), None], "upper": [None, yc + rnd(0.05, 0.3), None],
                          "l1": [0, rnd(1, 50), 0], "l2": [0, rnd(0, 50), 0]}
    else:
        x0 = np.r_[x0, rnd(0, 1), rnd(-0.3, 0.3)]
        R = np.c_[R, np.full(N + 1, vref), np.zeros(N + 1)]
        W["state"] += [rnd(0.1, 2), rnd(0.01, 0.5)]
        W["terminal"] += [rnd(0.1, 2), rnd(0.01, 0.5)]
        B = {"u_min": [-rnd(0.5, 2), -rnd(0.2, 0.6)], "u_max": [rnd(0.5, 2), rnd(0.2, 0.6)],
             "rate_max": [None, None] if RNG.random() < 0.5 else [rnd(1, 5), rnd(1, 5)],
             "state": {"lower": [None, None, None, 0.0, -0.6], "upper": [None, None, None, rnd(0.6, 1.0), 0.6],
                       "l1": [0, 0, 0, rnd(1, 20), rnd(1, 20)], "l2": [0, 0, 0, rnd(0, 20), rnd(0, 20)]}}
        u_prev = [rnd(-0.5, 0.5), rnd(-0.2, 0.2)]
        u_ref = [0.0, 0.0]
    if RNG.random() < 0.3:
        p["control_horizon"] = int(RNG.integers(2, N + 1))
    p.update({"x0": [float(v) for v in x0], "u_prev": u_prev, "reference": R.tolist(), "u_ref": u_ref,
              "weights": W, "bounds": B})
    return p


def main():
    problems = []
    i = 0
    while len(problems) < 60:
        p = make_problem(i)
        i += 1
        p["ipopt"] = solve_ipopt(p)
        if not p["ipopt"]["success"]:
            print(f"problem {i}: IPOPT {p['ipopt']['status']}, skipped", file=sys.stderr)
            continue
        problems.append(p)
    json.dump({"generator": "nmpc/tools/gen_fixtures.py", "casadi": ca.__version__,
               "problems": problems}, sys.stdout, indent=None)
    print()


if __name__ == "__main__":
    main()
