"""The C batch entry point appended to ``<m>_sim.c``.

``<m>_batch`` advances many trajectories, each with its own initial state and
plant parameters, through ``n_steps`` RK4 steps of the generated
``<m>_rk4_core``. Design, and why:

* Trajectories are cut into blocks; a thread takes a whole block and runs the
  whole time loop over it (OpenMP ``schedule(dynamic, 1)``), so there is no
  barrier per step and a thread slowed by another process only delays its own
  blocks.
* Inside a block the time loop is outside and the trajectory loop inside, so
  the state-free part of the step (``<m>_rk4_time``: ``h cos(w t)``, the
  disturbance's time functions at the three stage times) is evaluated once per
  step for the block when every trajectory shares the parameters it reads
  (``time_shared``), and per trajectory otherwise.
* The plant's parameters (``p_plant``, the truth) and the controller's
  (``p_model``) are separate rows, each with its own stride (0: one row for
  all trajectories).
* Work arrays are automatic arrays of the sizes CasADi reports for the two
  functions; nothing is allocated, per step or at all.
* The entry times (the first grid time after which the state stays below
  half, one and two times the settle tolerance to the end) are tracked in the
  loop, on ``||x||`` or on ``||x1||`` and ``||x2||`` as four weights say
  (:func:`aftc_sym.simulation._metrics.settle_weights`); a NaN state is never below.
  The minimum dwell and the marginal verdicts are applied to them afterwards.
"""

from __future__ import annotations

import casadi as ca

__all__ = ["batch_source", "batch_prototypes"]


def batch_prototypes(name: str) -> str:
    """Declarations for the header of ``<m>_sim``."""
    return f"""
/* Batch simulation (aftc): see {name}_sim.c for the contract. */
int {name}_batch(casadi_int n_traj, casadi_int n_steps, casadi_real t0, casadi_real dt,
    const casadi_real* xa0, const casadi_real* p_plant, casadi_int pp_stride,
    const casadi_real* p_model, casadi_int pm_stride, int time_shared,
    const casadi_real* settle_w, casadi_int block, int n_threads,
    casadi_real* xa_final, casadi_real* settle_time);
int {name}_batch_dims(casadi_int* nxa, casadi_int* nx, casadi_int* np, casadi_int* ntt);
int {name}_batch_openmp(void);
"""


def batch_source(name: str, *, time_fn: ca.Function, core_fn: ca.Function, nx: int, work) -> str:
    """C source of ``<name>_batch`` for the given split RK4 step.

    ``nx`` is the length of the plant state at the front of ``xa`` (``2n``),
    whose norm decides the settle time; ``work`` the generated C's work sizes
    of the two functions (dicts with ``sz_arg``, ``sz_res``, ``sz_iw``, ``sz_w``).
    """
    nxa = core_fn.nnz_in(core_fn.index_in("xa"))
    n_p = core_fn.nnz_in(core_fn.index_in("p_plant"))
    ntt = core_fn.nnz_in(core_fn.index_in("tt"))
    sz_arg, sz_res, sz_iw, sz_w = (max([1] + [w[k] for w in work]) for k in ("sz_arg", "sz_res", "sz_iw", "sz_w"))
    ti = {n: time_fn.index_in(n) for n in time_fn.name_in()}
    ci = {n: core_fn.index_in(n) for n in core_fn.name_in()}
    if set(ti) != {"t", "p_plant", "p_model", "dt"} or set(ci) != {"t", "xa", "p_plant", "p_model", "dt", "tt"}:
        raise ValueError(f"unexpected inputs: {time_fn.name()}{time_fn.name_in()}, {core_fn.name()}{core_fn.name_in()}")
    if nx % 2:
        raise ValueError(f"the settle test needs a plant state (x1, x2) of even length, got {nx}")
    half = nx // 2
    ttv = "tt" if ntt else "0"
    tt_decl = f"casadi_real tt[{ntt}];\n    " if ntt else ""
    return f"""
/* ------------------------------------------------------------------------
 * Batch simulation (aftc)
 *
 * {name}_batch: n_traj trajectories of n_steps classical RK4 steps each, from
 * t0 with step dt (step k starts at t0 + k*dt). Arrays are row-major, one row
 * per trajectory:
 *   xa0[n_traj][{nxa}]   initial augmented states (x, then the controller's state)
 *   p_plant             the simulated plant's parameters: row i at
 *                       p_plant + i*pp_stride ({n_p} values); stride 0 shares
 *                       one row between all trajectories
 *   p_model             the controller's parameters, the same way (pm_stride)
 *   time_shared         if not 0, the state-free part of the step is evaluated
 *                       once per step from the first rows (the caller
 *                       guarantees that the parameters it reads agree across
 *                       trajectories); if 0, per trajectory
 *   settle_w[4]         weights of the settle test: with a = ||x1||^2 and
 *                       b = ||x2||^2 (x: the first {nx} entries of xa),
 *                       q1 = w0 a + w1 b, q2 = w2 a + w3 b; a state is below
 *                       f times the tolerance where q1 < f^2 and q2 < f^2
 *   block               trajectories per block (>= 1); a thread runs the whole
 *                       time loop over one block at a time
 *   n_threads           OpenMP threads (ignored without OpenMP)
 *   xa_final[n_traj][{nxa}]  final states (may not alias xa0)
 *   settle_time[n_traj][3]  first grid time after which the state stays below
 *                       f = 1/2, 1, 2 times the tolerance to the end; NaN if
 *                       it is not below at the end
 * Returns 0, or 1 on invalid arguments. Allocates nothing.
 * ------------------------------------------------------------------------ */
#define {name}_BATCH_NXA {nxa}
#define {name}_BATCH_NX {nx}
#define {name}_BATCH_NP {n_p}
#define {name}_BATCH_NTT {ntt}

/* (1/2)^2, 1, 2^2: the squared factors of the tolerance whose entry times are tracked */
static const casadi_real {name}_SETTLE_F2[3] = {{0.25, 1., 4.}};

CASADI_SYMBOL_EXPORT int {name}_batch_dims(casadi_int* nxa, casadi_int* nx, casadi_int* np, casadi_int* ntt) {{
  if (nxa) *nxa = {nxa};
  if (nx) *nx = {nx};
  if (np) *np = {n_p};
  if (ntt) *ntt = {ntt};
  return 0;
}}

CASADI_SYMBOL_EXPORT int {name}_batch_openmp(void) {{
#ifdef _OPENMP
  return _OPENMP;
#else
  return 0;
#endif
}}

CASADI_SYMBOL_EXPORT int {name}_batch(casadi_int n_traj, casadi_int n_steps, casadi_real t0, casadi_real dt,
    const casadi_real* xa0, const casadi_real* p_plant, casadi_int pp_stride,
    const casadi_real* p_model, casadi_int pm_stride, int time_shared,
    const casadi_real* settle_w, casadi_int block, int n_threads,
    casadi_real* xa_final, casadi_real* settle_time) {{
  casadi_int n_blocks, b;
  int status = 0;
  if (n_traj < 0 || n_steps < 0 || block < 1 || pp_stride < 0 || pm_stride < 0 || !(dt > 0)) return 1;
  if (n_traj > 0 && (!xa0 || !p_plant || !p_model || !xa_final || !settle_time || !settle_w)) return 1;
  if (n_threads < 1) n_threads = 1;
  n_blocks = (n_traj + block - 1) / block;
#ifdef _OPENMP
#pragma omp parallel for schedule(dynamic, 1) num_threads(n_threads) reduction(|:status)
#else
  (void)n_threads;
#endif
  for (b = 0; b < n_blocks; ++b) {{
    const casadi_real* arg[{sz_arg}];
    casadi_real* res[{sz_res}];
    casadi_int iw[{sz_iw}];
    casadi_real w[{sz_w}];
    {tt_decl}casadi_real xn[{nxa}], t, qa, qb, q1, q2;
    casadi_int lo = b * block, hi = lo + block < n_traj ? lo + block : n_traj, i, j, k, r;
    /* settle_time[i][r] holds the last grid index not below f_r times the tolerance (-1: none) until the end */
    for (i = lo; i < hi; ++i) {{
      const casadi_real* x0 = xa0 + i * {nxa};
      casadi_real* xi = xa_final + i * {nxa};
      qa = 0; qb = 0;
      for (j = 0; j < {half}; ++j) qa += x0[j] * x0[j];
      for (j = {half}; j < {nx}; ++j) qb += x0[j] * x0[j];
      q1 = settle_w[0] * qa + settle_w[1] * qb;
      q2 = settle_w[2] * qa + settle_w[3] * qb;
      for (j = 0; j < {nxa}; ++j) xi[j] = x0[j];
      for (r = 0; r < 3; ++r) settle_time[3 * i + r] = q1 < {name}_SETTLE_F2[r] && q2 < {name}_SETTLE_F2[r] ? -1 : 0;
    }}
    for (k = 0; k < n_steps; ++k) {{
      t = t0 + (casadi_real)k * dt;
      if (time_shared) {{
        arg[{ti['t']}] = &t; arg[{ti['p_plant']}] = p_plant; arg[{ti['p_model']}] = p_model; arg[{ti['dt']}] = &dt;
        res[0] = {ttv};
        status |= {name}_rk4_time(arg, res, iw, w, 0);
      }}
      for (i = lo; i < hi; ++i) {{
        casadi_real* xi = xa_final + i * {nxa};
        const casadi_real* ppi = p_plant + i * pp_stride;
        const casadi_real* pmi = p_model + i * pm_stride;
        if (!time_shared) {{
          arg[{ti['t']}] = &t; arg[{ti['p_plant']}] = ppi; arg[{ti['p_model']}] = pmi; arg[{ti['dt']}] = &dt;
          res[0] = {ttv};
          status |= {name}_rk4_time(arg, res, iw, w, 0);
        }}
        arg[{ci['t']}] = &t; arg[{ci['xa']}] = xi; arg[{ci['p_plant']}] = ppi; arg[{ci['p_model']}] = pmi;
        arg[{ci['dt']}] = &dt; arg[{ci['tt']}] = {ttv};
        res[0] = xn;
        status |= {name}_rk4_core(arg, res, iw, w, 0);
        qa = 0; qb = 0;
        for (j = 0; j < {half}; ++j) qa += xn[j] * xn[j];
        for (j = {half}; j < {nx}; ++j) qb += xn[j] * xn[j];
        q1 = settle_w[0] * qa + settle_w[1] * qb;
        q2 = settle_w[2] * qa + settle_w[3] * qb;
        for (j = 0; j < {nxa}; ++j) xi[j] = xn[j];
        /* not below: also where q1 or q2 is NaN */
        for (r = 0; r < 3; ++r)
          if (!(q1 < {name}_SETTLE_F2[r] && q2 < {name}_SETTLE_F2[r])) settle_time[3 * i + r] = (casadi_real)(k + 1);
      }}
    }}
    for (i = lo; i < hi; ++i) {{
      for (r = 0; r < 3; ++r) {{
        casadi_real last = settle_time[3 * i + r];
        settle_time[3 * i + r] = last < 0 ? t0 : last >= (casadi_real)n_steps ? NAN : t0 + (last + 1) * dt;
      }}
    }}
  }}
  return status ? 1 : 0;
}}
"""
