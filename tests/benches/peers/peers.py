"""Small-QP peers on the project's recorded MPC and OSC QP sequences.

    .deps/venv/bin/python tests/benches/peers/peers.py DIR/STAND.json [DIR/STEP_L_0.json ...]

Normally run by the mpc_qp bench (``MPC_QP_PEERS=1 cargo bench -p cassie-tests --bench mpc_qp``)
or by the osc bench on its closed-loop OSC sequence (``OSC_PEERS=1 cargo bench -p cassie-tests
--bench osc``; its active-set row is the controller's warm-started solver),
which first exports the sequences (``cassie_tests::qp_export``, format ``cassie-qp-sequence/1``:
``min 0.5 x'Px + q'x  s.t.  l <= A x <= u``, ``P`` upper-triangular CSC) and writes its own
timings of the same run beside them (``<name>.project.json``: the generated active-set solver
warm and cold, the IPM, Clarabel and OSQP 0.6 from Rust, per-solve times and objectives). The
table's ratios divide a peer's median by the active set's median of the same run, warm
sequence and cold.

Peers (versions pinned in ``cargo xtask setup``), each over the whole sequence in solve order:

- DAQP, full: the dense QP with the equality rows as DAQP equality constraints, one
  ``daqp.Model`` updated per QP (warm: DAQP keeps the previous working set), and cold
  (``daqp.solve`` from scratch per QP). DAQP needs no positive definite ``P`` (its proximal
  iterations handle the singular one).
- DAQP, condensed: the equality rows (initial state and dynamics) are eliminated before DAQP
  sees the QP. With ``E x = e`` the equality rows, ``n_eq`` dependent variables ``D`` are
  eliminated: the LIPM states (variables named ``px``, ``vx``, ``py``, ``vy``) when there are
  exactly ``n_eq`` of them and ``E_D`` is well conditioned on the first QP -- the usual explicit
  state elimination, ``x_{k+1} = A x_k + B u_k`` unrolled from the initial-state row -- and
  otherwise the columns a column-pivoted QR of ``E`` picks (the table says which); ``F`` are
  the rest (inputs and slacks). Per QP, ``x_D = E_D^{-1}(e - E_F x_F)``, i.e.
  ``x = x0 + Z y`` with ``Z = [-E_D^{-1} E_F; I]`` and ``x0 = [E_D^{-1} e; 0]``; DAQP solves
  ``min 0.5 y'(Z'PZ)y + (Z'(P x0 + q))'y  s.t.  C Z y <= d - C x0`` (``C x <= d`` the inequality
  rows), and the solution is mapped back through ``x = x0 + Z y``: its objective and
  feasibility are checked on the original QP like every other peer's. The condensing itself
  (numpy, per QP since the dynamics change) is not in DAQP's time; its wall time is printed as
  its own row for reference.
- ProxQP (proxsuite, dense backend), warm: one ``proxqp.dense.QP``, ``update`` with the new
  data per QP, ``WARM_START_WITH_PREVIOUS_RESULT``, ``eps_abs`` 1e-8.
- PIQP, sparse: one ``SparseSolver``, ``update`` per QP (an interior-point method: no warm
  start), eps 1e-8 abs / 1e-9 rel.

Every update passes ``q``, the bounds and ``A`` (which change every MPC QP) and ``P`` only when it
changed from the previous QP (never, in the MPC sequences).
- OSQP 1.x, warm: one ``osqp.OSQP``, ``update(q, l, u, Px, Ax)`` per QP, warm starting and
  polishing on, at eps 1e-5 and 1e-6 like the Rust bench's OSQP 0.6 rows.
- Clarabel (Python wheel), with the project's settings (tolerances 1e-8, no presolve), data
  updated in place per QP, cold (Clarabel has no warm start).

How Python overhead is excluded: every time in the table is the solver's own timer, taken in its
compiled code around the phase named, never a Python clock around a Python call:
DAQP ``info['solve_time']`` / ``info['setup_time']``; ProxQP ``results.info.solve_time`` /
``setup_time`` (``compute_timings``); PIQP ``info.solve_time`` / ``update_time`` /
``setup_time`` (``compute_timings``); OSQP ``info.solve_time + polish_time`` /
``update_time`` / ``setup_time``; Clarabel ``solution.solve_time``. Two columns:
``solve`` is the solve phase alone; ``upd+solve`` adds the per-QP data update (factorisation of
new matrices where the solver does it in its update) -- for the first QP of a sequence, which
has no previous one, the setup instead. DAQP's ``Model.update`` (which refactors: a new ``A``
means a new ``A R^-1``) and Clarabel's Python ``update`` have no timer of their own: those
``upd+solve`` rows are marked ``u+s wall`` and are a ``time.perf_counter`` around the update
call plus the solver's solve timer, so they include the Python and binding overhead of the
update call (an upper bound; for DAQP, the cold rows' ``setup_time`` -- DAQP's timer, same
factorisation -- gives the compiled-only figure). The project's
rows are Rust wall clocks around one solve call (update included).

Accuracy: each peer's objective ``0.5 x'Px + q'x`` (recomputed from its ``x`` on the original
data) against the project's Clarabel (the Rust bench's row of the same run):
``|f - f_ref| / max(1, |f_ref|)``, failing above 1e-6; and the worst bound violation of ``x``
(relative to ``max(1, |b|)``). Failures are counted and the worst ones printed, never dropped.
Exit status 1 when a peer misses the 1e-6 bound on some QP or reports a failure status.
"""

import argparse
import json
import os
import sys
import time
from pathlib import Path

# One BLAS thread: the peers are single-threaded solvers, the machine is shared, and the
# condensing's small products gain nothing from threads.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402
import scipy.linalg as sla  # noqa: E402
import scipy.sparse as sp  # noqa: E402

TOL = 1e-6
DAQP_INF = 1e30
# The LIPM MPCs' state variables (eliminated by the condensing).
STATE_NAMES = ("px", "vx", "py", "vy")


class Qp:
    """One QP of a sequence (views on the shared pattern)."""

    __slots__ = ("P", "q", "A", "l", "u")

    def __init__(self, P, q, A, l, u):
        self.P, self.q, self.A, self.l, self.u = P, q, A, l, u


class Sequence:
    def __init__(self, path):
        j = json.loads(Path(path).read_text())
        if j.get("format") != "cassie-qp-sequence/1":
            raise SystemExit(f"{path}: not a cassie-qp-sequence/1 file")
        self.path = Path(path)
        self.name = j["name"]
        self.n, self.m, self.n_eq = j["n"], j["m"], j["n_eq"]
        self.var_names = j.get("var_names", [])
        pp, ap = j["P_pattern"], j["A_pattern"]
        self.p_colptr = np.array(pp["colptr"], dtype=np.int64)
        self.p_rowval = np.array(pp["rowval"], dtype=np.int64)
        self.a_colptr = np.array(ap["colptr"], dtype=np.int64)
        self.a_rowval = np.array(ap["rowval"], dtype=np.int64)
        self.qps = []
        for r in j["qps"]:
            P = sp.csc_matrix(
                (np.array(r["P"], dtype=float), self.p_rowval, self.p_colptr),
                shape=(self.n, self.n),
            )
            A = sp.csc_matrix(
                (np.array(r["A"], dtype=float), self.a_rowval, self.a_colptr),
                shape=(self.m, self.n),
            )
            l = np.array([-np.inf if v is None else v for v in r["l"]], dtype=float)
            self.qps.append(Qp(P, np.array(r["q"], dtype=float), A, l, np.array(r["u"], dtype=float)))
        first = self.qps[0]
        # Rows with l = u are equalities; the rest are one-sided (u finite, l = -inf) here. A row
        # bounded on both sides differently would need splitting for the `C x <= d` solvers.
        self.eq = np.flatnonzero(first.l == first.u)
        self.ineq = np.flatnonzero(first.l != first.u)
        for k, v in enumerate(self.qps):
            if not np.array_equal(np.flatnonzero(v.l == v.u), self.eq):
                raise SystemExit(f"{self.name}: QP {k} has other equality rows than QP 0")
            if np.isfinite(v.l[self.ineq]).any() or not np.isfinite(v.u).all():
                raise SystemExit(f"{self.name}: QP {k}: only l = u or l = -inf rows supported")
        self.digest = self.fingerprint()
        # Row splits with a fixed pattern (index maps into A.data, computed once).
        self.eq_split = row_split(self.a_colptr, self.a_rowval, self.eq, self.n)
        self.in_split = row_split(self.a_colptr, self.a_rowval, self.ineq, self.n)

    def fingerprint(self):
        """Digest of all QP data: a wrapper that writes into its inputs must not change the
        QPs the next peer (or the accuracy check) sees."""
        import hashlib

        h = hashlib.sha256()
        for v in self.qps:
            for a in (v.P.data, v.q, v.A.data, v.l, v.u):
                h.update(a.tobytes())
        return h.hexdigest()

    def p_changed(self, k):
        """QP `k`'s P differs from QP `k-1`'s: matrices are passed to an update only when they
        changed, as the Rust bench does for OSQP (in the MPC sequences A changes every QP, P
        never)."""
        return k == 0 or not np.array_equal(self.qps[k].P.data, self.qps[k - 1].P.data)

    def objective(self, k, x):
        v = self.qps[k]
        px = v.P @ x + v.P.T @ x - v.P.diagonal() * x
        return 0.5 * x @ px + v.q @ x

    def violation(self, k, x):
        v = self.qps[k]
        ax = v.A @ x
        viol = np.maximum(ax - v.u, 0.0)
        viol = np.maximum(viol, np.where(np.isfinite(v.l), v.l - ax, 0.0))
        return viol.max() / max(1.0, np.abs(v.u).max())


def row_split(colptr, rowval, rows, n):
    """CSC pattern of the rows `rows` (in that order) of a CSC matrix, plus the index of each of
    its entries in the original data array."""
    new_row = -np.ones(rowval.max() + 1 if len(rowval) else 0, dtype=np.int64)
    new_row[rows] = np.arange(len(rows))
    cp, rv, idx = [0], [], []
    for c in range(n):
        ent = [(new_row[rowval[k]], k) for k in range(colptr[c], colptr[c + 1]) if new_row[rowval[k]] >= 0]
        ent.sort()
        rv += [r for r, _ in ent]
        idx += [k for _, k in ent]
        cp.append(len(rv))
    return (np.array(cp), np.array(rv, dtype=np.int64), np.array(idx, dtype=np.int64), len(rows))


def sub(split, data, n):
    cp, rv, idx, nrows = split
    return sp.csc_matrix((data[idx], rv, cp), shape=(nrows, n))


def full_sym(P):
    d = P.toarray()
    return d + d.T - np.diag(np.diag(d))


class Run:
    """Times and solutions of one peer over a sequence."""

    def __init__(self, name, note=""):
        self.name, self.note = name, note
        self.solve_us, self.total_us, self.x, self.status_ok = [], [], [], []
        self.total_wall = False
        self.bad_status = {}

    def add(self, solve_s, total_s, x, ok, status=""):
        self.solve_us.append(solve_s * 1e6)
        self.total_us.append(total_s * 1e6 if total_s is not None else np.nan)
        self.x.append(np.asarray(x, dtype=float).copy() if x is not None else None)
        self.status_ok.append(bool(ok))
        if not ok:
            self.bad_status[str(status)] = self.bad_status.get(str(status), 0) + 1


# ---------------------------------------------------------------------------------------------
# peers


def run_daqp_full(seq, warm):
    import daqp

    name = "DAQP full, " + ("warm (Model)" if warm else "cold (daqp.solve)")
    run = Run(name)
    sense = np.zeros(seq.m, dtype=np.int32)
    sense[seq.eq] = 5  # DAQP: equality constraint
    model = daqp.Model() if warm else None
    for k, v in enumerate(seq.qps):
        H = full_sym(v.P)
        A = v.A.toarray()
        bl = np.where(np.isfinite(v.l), v.l, -DAQP_INF)
        bu = v.u.copy()
        Hk = H if seq.p_changed(k) else None
        x, flag, info, pre = daqp_step(daqp, model, k, H, v.q.copy(), A, bu, bl, sense, Hk)
        run.add(info["solve_time"], pre + info["solve_time"], x, flag >= 1, f"exitflag {flag}")
    run.total_wall = warm
    return run


def daqp_step(daqp, model, k, H, f, A, bu, bl, sense, H_update=None):
    """One DAQP solve: `model` (warm) set up on the first QP and updated after, else one-shot.
    Returns `(x, flag, info, pre)`, `pre` the setup/update time: DAQP's `setup_time` for setups
    (its timer); for `Model.update`, which DAQP does not time, a perf_counter around the call."""
    if model is None:
        x, _f, flag, info = daqp.solve(H, f, A, bu, bl, sense)
        return x, flag, info, info["setup_time"]
    if k == 0:
        model.setup(H, f, A, bu, bl, sense)
        x, _f, flag, info = model.solve()
        return x, flag, info, info["setup_time"]
    t0 = time.perf_counter()
    model.update(H=H_update, f=f, A=A, bupper=bu, blower=bl)
    pre = time.perf_counter() - t0
    x, _f, flag, info = model.solve()
    return x, flag, info, pre


class Condenser:
    """Eliminates the equality rows: x = x0 + Z y (see the module doc)."""

    def __init__(self, seq):
        E = seq.qps[0].A.toarray()[seq.eq]
        states = np.array(
            [i for i, nm in enumerate(seq.var_names) if nm.split("[")[0] in STATE_NAMES],
            dtype=np.int64,
        )
        if len(states) == len(seq.eq) and np.linalg.cond(E[:, states]) < 1e10:
            self.D, self.how = states, "the states px, vx, py, vy"
        else:
            _q, _r, piv = sla.qr(E, pivoting=True, mode="economic")
            self.D, self.how = np.sort(piv[: len(seq.eq)]), "picked by column-pivoted QR"
        self.F = np.setdiff1d(np.arange(seq.n), self.D)
        self.seq = seq

    def condense(self, k):
        seq, v = self.seq, self.seq.qps[k]
        A = v.A.toarray()
        E, e = A[seq.eq], v.u[seq.eq]
        C, d = A[seq.ineq], v.u[seq.ineq]
        ED_lu = sla.lu_factor(E[:, self.D])
        Z = np.zeros((seq.n, len(self.F)))
        Z[self.D] = -sla.lu_solve(ED_lu, E[:, self.F])
        Z[self.F, np.arange(len(self.F))] = 1.0
        x0 = np.zeros(seq.n)
        x0[self.D] = sla.lu_solve(ED_lu, e)
        P = full_sym(v.P)
        H = Z.T @ P @ Z
        H = 0.5 * (H + H.T)
        g = Z.T @ (P @ x0 + v.q)
        return H, g, C @ Z, d - C @ x0, Z, x0


def run_daqp_condensed(seq):
    """DAQP on the condensed QPs, warm (one Model) and cold; plus the condensing's wall time."""
    import daqp

    cond = Condenser(seq)
    names = list(cond.D)
    wall = Run("  condensing (numpy, wall; not in DAQP's time)")
    condensed = []
    for k in range(len(seq.qps)):
        t0 = time.perf_counter()
        condensed.append(cond.condense(k))
        tc = time.perf_counter() - t0
        wall.add(tc, tc, None, True)
    wall.total_wall = True
    runs = []
    for warm in (True, False):
        run = Run("DAQP condensed, " + ("warm (Model)" if warm else "cold (daqp.solve)"))
        run.condensed_vars = (len(cond.F), len(seq.ineq))
        run.eliminated = (len(names), cond.how)
        model = daqp.Model() if warm else None
        sense = np.zeros(len(seq.ineq), dtype=np.int32)
        for k, (H, g, G, h, Z, x0) in enumerate(condensed):
            bl = np.full(len(h), -DAQP_INF)
            # The condensed Hessian Z'PZ changes with the dynamics: always updated.
            y, flag, info, pre = daqp_step(
                daqp, model, k, H.copy(), g.copy(), G.copy(), h.copy(), bl, sense, H.copy()
            )
            x = x0 + Z @ np.asarray(y)
            run.add(info["solve_time"], pre + info["solve_time"], x, flag >= 1, f"exitflag {flag}")
        run.total_wall = warm
        runs.append(run)
    return runs + [wall]


def run_proxqp(seq):
    import proxsuite

    run = Run("ProxQP dense, warm")
    n_eq, n_in = len(seq.eq), len(seq.ineq)
    qp = proxsuite.proxqp.dense.QP(seq.n, n_eq, n_in)
    # 1e-8: at 1e-7, 31 of the 3200 STAND objectives missed the 1e-6 bound, at 1e-8 three.
    qp.settings.eps_abs = 1e-8
    qp.settings.eps_rel = 0.0
    qp.settings.verbose = False
    qp.settings.compute_timings = True
    for k, v in enumerate(seq.qps):
        A = v.A.toarray()
        H, Ae, b, C, u = full_sym(v.P), A[seq.eq], v.u[seq.eq], A[seq.ineq], v.u[seq.ineq]
        l = np.full(n_in, -1e20)
        if k == 0:
            qp.init(H, v.q, Ae, b, C, l, u)
        else:
            qp.settings.initial_guess = proxsuite.proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
            qp.update(H if seq.p_changed(k) else None, v.q, Ae, b, C, l, u)
        qp.solve()
        info = qp.results.info
        ok = info.status == proxsuite.proxqp.QPSolverOutput.PROXQP_SOLVED
        # ProxQP's timers are in microseconds.
        run.add(info.solve_time * 1e-6, (info.setup_time + info.solve_time) * 1e-6, qp.results.x, ok,
                info.status)
    return run


def run_piqp(seq):
    import piqp

    run = Run("PIQP sparse (no warm start)")
    s = piqp.SparseSolver()
    s.settings.verbose = False
    s.settings.compute_timings = True
    s.settings.eps_abs = 1e-8
    s.settings.eps_rel = 1e-9
    for k, v in enumerate(seq.qps):
        Ae = sub(seq.eq_split, v.A.data, seq.n)
        G = sub(seq.in_split, v.A.data, seq.n)
        b, h = v.u[seq.eq], v.u[seq.ineq]
        if k == 0:
            s.setup(v.P.copy(), v.q.copy(), Ae, b, G, None, h)
        else:
            P = v.P.copy() if seq.p_changed(k) else None
            s.update(P=P, c=v.q.copy(), A=Ae, b=b, G=G, h_u=h)
        status = s.solve()
        info = s.result.info
        pre = info.setup_time if k == 0 else info.update_time
        run.add(info.solve_time, pre + info.solve_time, s.result.x, status == piqp.PIQP_SOLVED, status)
    return run


def run_osqp(seq, eps):
    import osqp

    run = Run(f"OSQP {osqp.__version__} warm, eps {eps:.0e}")
    s = osqp.OSQP()
    for k, v in enumerate(seq.qps):
        if k == 0:
            # Copies: the wrapper keeps the matrices it was set up with and overwrites their
            # data on later updates (its derivative cache).
            s.setup(
                v.P.copy(), v.q.copy(), v.A.copy(), v.l.copy(), v.u.copy(), verbose=False, eps_abs=eps, eps_rel=eps,
                polishing=True, warm_starting=True, max_iter=20000,
            )
        else:
            mats = {"Ax": v.A.data.copy()}
            if seq.p_changed(k):
                mats["Px"] = v.P.data.copy()
            s.update(q=v.q.copy(), l=v.l.copy(), u=v.u.copy(), **mats)
        r = s.solve()
        info = r.info
        solve = info.solve_time + info.polish_time
        pre = info.setup_time if k == 0 else info.update_time
        ok = info.status_val == osqp.SolverStatus.OSQP_SOLVED
        run.add(solve, pre + solve, r.x, ok, info.status)
    return run


def run_clarabel(seq):
    import clarabel

    run = Run("Clarabel (Python) cold, in-place update")
    run.total_wall = True
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.presolve_enable = False
    settings.input_sparse_dropzeros = False
    settings.max_iter = 100
    settings.tol_gap_abs = settings.tol_gap_rel = settings.tol_feas = 1e-8
    order = np.concatenate([seq.eq, seq.ineq])
    split = row_split(seq.a_colptr, seq.a_rowval, order, seq.n)
    cones = [clarabel.ZeroConeT(len(seq.eq)), clarabel.NonnegativeConeT(len(seq.ineq))]
    solver = None
    for k, v in enumerate(seq.qps):
        A = sub(split, v.A.data, seq.n)
        b = v.u[order]
        t0 = time.perf_counter()
        if k == 0:
            solver = clarabel.DefaultSolver(v.P.copy(), v.q.copy(), A, b, cones, settings)
        else:
            mats = {"P": v.P.data.copy()} if seq.p_changed(k) else {}
            solver.update(q=v.q.copy(), A=A.data, b=b, **mats)
        pre = time.perf_counter() - t0
        sol = solver.solve()
        ok = str(sol.status) in ("Solved", "AlmostSolved")
        run.add(sol.solve_time, pre + sol.solve_time, np.array(sol.x), ok, sol.status)
    return run


# ---------------------------------------------------------------------------------------------
# report


def pct(xs, p):
    """Nearest-rank percentile (as the Rust bench's `percentile_nearest_rank`)."""
    xs = np.sort(np.asarray(xs, dtype=float))
    xs = xs[np.isfinite(xs)]
    if len(xs) == 0:
        return np.nan
    rank = int(np.ceil(p / 100.0 * len(xs)))
    return xs[min(max(rank, 1), len(xs)) - 1]


def load_project(seq):
    path = seq.path.with_name(seq.name + ".project.json")
    if not path.exists():
        return None
    return json.loads(path.read_text())


def report(seq, runs, project):
    rows = {r["name"]: r for r in (project or {}).get("solvers", [])}
    aswarm = rows.get("generated active set, warm sequence")
    ascold = rows.get("generated active set, cold")
    clarabel_ref = rows.get("clarabel (in-place update)")
    ref = np.array(clarabel_ref["objective"]) if clarabel_ref else None
    ref_name = "project Clarabel (Rust)"
    if ref is None:
        py = next((r for r in runs if r.name.startswith("Clarabel")), None)
        if py is not None:
            ref = np.array([seq.objective(k, x) for k, x in enumerate(py.x)])
            ref_name = "Clarabel (Python) -- the project's row is missing from this run"
    mw = pct(aswarm["us"], 50) if aswarm else np.nan
    mc = pct(ascold["us"], 50) if ascold else np.nan
    count = len(seq.qps)
    print(f"\n{seq.name}: n = {seq.n}, m = {seq.m} (n_eq = {seq.n_eq}), {count} QPs in solve order; "
          f"objective reference: {ref_name}")
    head = (f"  {'solver':<44} {'timer':<9} {'median':>8} {'p95':>8} {'p99':>8} {'max':>8} "
            f"{'/AS warm':>8} {'/AS cold':>8} {'fail':>5} {'max|df|/|f|':>11} {'viol':>8}")
    print(head + "\n  " + "-" * (len(head) - 2))

    def line(name, timer, us, fail="", df="", viol=""):
        m = pct(us, 50)
        print(f"  {name:<44} {timer:<9} {m:>8.1f} {pct(us, 95):>8.1f} {pct(us, 99):>8.1f} "
              f"{np.nanmax(us) if len(us) else np.nan:>8.1f} {m / mw:>7.2f}x {m / mc:>7.2f}x "
              f"{fail:>5} {df:>11} {viol:>8}")

    for key in ("generated active set, warm sequence", "generated active set, cold",
                "generated IPM, warm sequence", "clarabel (in-place update)"):
        if key in rows:
            r = rows[key]
            line("project: " + key, "rust wall", r["us"], str(r["failures"]))
    bad = []
    for run in runs:
        if run.x and run.x[0] is None:  # timing-only row (condensing)
            line(run.name, "wall", run.solve_us)
            continue
        f = np.array([seq.objective(k, x) if x is not None else np.nan for k, x in enumerate(run.x)])
        viol = np.array([seq.violation(k, x) if x is not None else np.nan for k, x in enumerate(run.x)])
        rel = np.abs(f - ref) / np.maximum(1.0, np.abs(ref)) if ref is not None else np.full(count, np.nan)
        rel = np.where(np.isnan(rel), np.inf, rel)
        fails = int(np.sum(~np.array(run.status_ok)))
        off = np.flatnonzero(rel > TOL)
        if fails or len(off):
            bad.append((run, fails, off, rel))
        dfs, vs = f"{np.max(rel):.2e}", f"{np.nanmax(viol):.1e}"
        line(run.name, "solve", run.solve_us, str(fails), dfs, vs)
        line("", "upd+solve" if not run.total_wall else "u+s wall", run.total_us)
        if hasattr(run, "condensed_vars"):
            nv, nc = run.condensed_vars
            ne, how = run.eliminated
            print(f"  {'':<44} condensed QP: {nv} variables, {nc} inequalities; eliminated "
                  f"{ne} variables: {how}")
    for run, fails, off, rel in bad:
        worst = off[np.argsort(-rel[off])][:5] if len(off) else []
        print(f"  ACCURACY/STATUS: {run.name}: {fails} failure statuses, {len(off)} of {count} "
              f"objectives beyond {TOL:.0e} (worst QPs {list(map(int, worst))}, "
              f"max {np.max(rel):.2e})"
              + (f"; statuses {run.bad_status}" if run.bad_status else ""))
    return not bad


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("sequences", nargs="+", help="cassie-qp-sequence/1 JSON files")
    ap.add_argument("--skip", default="", help="comma-separated peers to skip: "
                    "daqp,condensed,proxqp,piqp,osqp,clarabel")
    args = ap.parse_args()
    skip = set(filter(None, args.skip.split(",")))
    import clarabel, daqp, osqp, piqp, proxsuite  # noqa: F401 (fail early, with versions below)
    from importlib.metadata import version

    print("peers: " + ", ".join(f"{p} {version(p)}" for p in
                                ("daqp", "proxsuite", "piqp", "osqp", "clarabel", "numpy", "scipy")))
    print("times in us: solver-reported timers (see tests/benches/peers/peers.py); ratios = "
          "median / active-set median of the same bench run; `solve` = solve phase, `upd+solve` = "
          "data update (setup for QP 0) + solve")
    ok = True
    for path in args.sequences:
        seq = Sequence(path)
        runs = []
        if "condensed" not in skip:
            runs += run_daqp_condensed(seq)
        if "daqp" not in skip:
            runs += [run_daqp_full(seq, True), run_daqp_full(seq, False)]
        if "proxqp" not in skip:
            runs.append(run_proxqp(seq))
        if "piqp" not in skip:
            runs.append(run_piqp(seq))
        if "osqp" not in skip:
            runs += [run_osqp(seq, 1e-5), run_osqp(seq, 1e-6)]
        if "clarabel" not in skip:
            runs.append(run_clarabel(seq))
        if seq.fingerprint() != seq.digest:
            raise SystemExit(f"{seq.name}: a peer modified the QP data in place")
        ok &= report(seq, runs, load_project(seq))
        sys.stdout.flush()
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
