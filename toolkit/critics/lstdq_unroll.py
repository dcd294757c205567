"""The layout of a tile's buffer (:data:`LANE_FIELDS`), and the source of :mod:`toolkit.critics.lstdq_lanes_l2m1`: the LSTD-Q tile step for ``l = 2``, ``m = 1`` (the
scalar environment and reference of Section IV: ``z = [x; p; f]``, p = 6 parameters, r = 3), unrolled into one
loop over the lanes whose body is straight-line code on named scalars.

Why generate it. :func:`toolkit.critics.lstdq_lanes.step_lanes` is about 520 short loops over the tile's lanes,
each with its alias checks and remainder; unrolled at the sizes of Section IV, the step is one loop that LLVM
vectorises whole (four lanes per AVX2 instruction, eight per AVX-512), with every value of a lane in registers
between its loads and its stores. Three rules make that loop vectorise, and the generator keeps them:

* every array it touches is one buffer (:func:`toolkit.critics.lstdq_lanes.lanes_workspace`'s ``u``, each field
  at a constant offset), so the vectoriser needs no runtime alias check (with several arrays it gave up:
  "cannot identify array bounds");
* every branch is a select of values already computed (the value first, then ``where(c, v, old)``,
  :func:`toolkit.engine.simd.where`, one LLVM ``select``), and the logical operators are ``&`` and ``|``: a
  computation inside an arm made the cost model refuse, and as conditional expressions the 370 selects were
  as many branches of Numba's IR, which took six minutes to compile inside the lanes' driver;
* the square root is :func:`toolkit.engine.simd.sqrt` (a call of the C library's ``sqrt`` keeps a loop scalar).

It does, lane by lane, the operations of :func:`toolkit.critics.lstdq_lanes.step_lanes` (the watchdog, (38),
(39), (23), (21) by the pivoted elimination of :func:`toolkit.engine.lanes.solve_lanes`, (37), the guarded
improvement (22)/(52) of :func:`toolkit.critics.guard_lanes.improve_lanes`) in their order, so the numbers are
bitwise those of the per-run step (tests/test_soa.py). The guard's counts are floats in the buffer (exact up
to 2^53).

    python -m toolkit.critics.lstdq_unroll        # rewrites toolkit/critics/lstdq_lanes_l2m1.py

tests/test_lstdq_unroll.py checks that the file is this generator's output.
"""

from __future__ import annotations

from pathlib import Path

from numba import njit

from ..engine.config import JIT
from ..engine.lanes import TILE
from .basis import dimensions
from .guard import GAIN_NOT_FINITE, GAIN_TOO_LARGE, H_NOT_PD, HFF_NOT_PD

__all__ = ["LANE_FIELDS", "field_rows", "field_offsets", "L", "M", "TARGET", "source", "main"]

LANE_FIELDS = ("K", "K0", "theta", "mom", "cmom", "gmom", "limit", "rejected", "clipped", "h_not_pd_steps",
               "first_step", "first_reason", "fell_back", "eta", "f", "g", "eta_next", "go")
"""The fields of a tile's buffer ``u``, in its order: the state, the guard's record (its counts as floats) and
the step's transitions (``eta``, ``f``, ``g``, ``eta_next``, ``go``), each (rows, TILE) at an offset a whole
number of tiles from the start."""


@njit(**JIT)
def field_rows(l, m):
    """The rows of each field of :data:`LANE_FIELDS` for ``eta`` of dimension l and ``f`` of m."""
    d, p, r = dimensions(l, m)
    return (m * l, m * l, p, p * p, p * r, p, 1, 1, 1, 1, 1, 1, 1, l, m, 1, l, 1)


def field_offsets(l: int, m: int) -> dict:
    """Each field's first row in the buffer ``u`` (times TILE: its offset), ``"size"`` the rows in all."""
    offsets, at = {}, 0
    for name, rows in zip(LANE_FIELDS, field_rows(l, m)):
        offsets[name] = at
        at += rows
    offsets["size"] = at
    return offsets


L, M = 2, 1
"""The sizes the step is unrolled for: eta = [x; p] of dimension l = n + q = 2, f of dimension m = 1."""
TARGET = Path(__file__).with_name("lstdq_lanes_l2m1.py")


def _sizes():
    d = L + M
    p = d * (d + 1) // 2
    rows = [i for i in range(d) for _ in range(i, d)]
    cols = [j for i in range(d) for j in range(i, d)]
    return d, p, L * (L + 1) // 2, rows, cols


class _Writer:
    """The loop body's lines, and the buffer's fields at their offsets (the lane count ``tile`` apart)."""

    def __init__(self, offsets, tile):
        self.lines, self.offsets, self.tile = [], offsets, tile

    def __call__(self, line):
        self.lines.append("        " + line)

    def at(self, name, i=0):
        """``u[...]``: element i of field ``name`` in lane t."""
        return f"u[{(self.offsets[name] + i) * self.tile} + t]"


def _watchdog(w):
    """:func:`toolkit.critics.guard_lanes.watchdog_lanes`."""
    for j in range(L):
        w(f"eta{j} = {w.at('eta', j)}")
        w(f"en{j} = {w.at('eta_next', j)}")
    w(f"f0 = {w.at('f')}")
    w(f"g = {w.at('g')}")
    for j in range(L):
        w(f"K{j} = {w.at('K', j)}")
    w(f"go = {w.at('go')}")
    w(f"fell_back = {w.at('fell_back')}")
    w(f"wlimit = {w.at('limit')}")
    w("scale = 0.0")
    w("big = 0.0")
    for i in range(L):
        w(f"scale = max(scale, abs(eta{i}))  # |eta(0)|, max norm")
        w(f"v = abs(en{i})")
        w("mb = max(big, v)")
        w("big = where((not np.isfinite(v)) | (big == np.inf), np.inf, mb)")
    w("live = (go != 0.0) & (fell_back < 0.0)")
    w("v = factor * max(scale, 1e-12)")
    w("limit = where(wlimit <= 0.0, v, wlimit)")
    w(f"{w.at('limit')} = where(live, limit, wlimit)")
    w("trip = live & (big > limit)  # |eta(k+1)| beyond factor |eta(0)|: learning stops, K0 applies")
    w(f"{w.at('fell_back')} = where(trip, kf, fell_back)")
    w("learn = live & (not trip)")
    for j in range(L):
        w(f"v = {w.at('K0', j)}")
        w(f"K{j} = where(trip, v, K{j})")


def _sums(w):
    """(38) the features, the monomials of eta(k+1), (39) the weighted sums where the lane learns."""
    d, p, r, rows, cols = _sizes()
    z = [f"eta{j}" for j in range(L)] + [f"f{i}" for i in range(M)]
    for a in range(p):
        w(f"phi{a} = {z[rows[a]]} * {z[cols[a]]}  # (38)")
    j = 0
    for c in range(L):
        for e in range(c, L):
            w(f"chi{j} = en{c} * en{e}")
            j += 1
    for a in range(p):
        for j in range(p):
            w(f"m{a}_{j} = {w.at('mom', a * p + j)}")
            w(f"v = m{a}_{j} * lam + phi{a} * phi{j}  # (39)")
            w(f"m{a}_{j} = where(learn, v, m{a}_{j})")
            w(f"{w.at('mom', a * p + j)} = m{a}_{j}")
        for j in range(r):
            w(f"c{a}_{j} = {w.at('cmom', a * r + j)}")
            w(f"v = c{a}_{j} * lam + phi{a} * chi{j}")
            w(f"c{a}_{j} = where(learn, v, c{a}_{j})")
            w(f"{w.at('cmom', a * r + j)} = c{a}_{j}")
        w(f"gm{a} = {w.at('gmom', a)}")
        w(f"v = gm{a} * lam + phi{a} * g")
        w(f"gm{a} = where(learn, v, gm{a})")
        w(f"{w.at('gmom', a)} = gm{a}")


def _evaluate(w):
    """(23) T(K), the Tikhonov weight, the system of (21), its solve, theta, (37) H."""
    d, p, r, rows, cols = _sizes()
    mp = [["1.0" if i == c else "0.0" for c in range(L)] for i in range(L)]  # (23) M = [I; -K]
    mp += [[f"mk{i}_{c}" for c in range(L)] for i in range(M)]
    for c in range(L):
        w(f"mk0_{c} = -K{c}")
    for i in range(p):  # (23) phi_i(M eta) = sum_(c<=e) T[i, ce] eta_c eta_e
        ri, ci = rows[i], cols[i]
        j = 0
        for c in range(L):
            w(f"T{i}_{j} = {mp[ri][c]} * {mp[ci][c]}")
            j += 1
            for e in range(c + 1, L):
                w(f"T{i}_{j} = {mp[ri][c]} * {mp[ci][e]} + {mp[ri][e]} * {mp[ci][c]}")
                j += 1
    w("mu = 0.0")
    for a in range(p):
        w(f"mu += m{a}_{a}")
    w(f"mu = reg * mu / {p} + 1e-300  # Tikhonov towards the previous estimate, times trace / p")
    for a in range(p):  # (21)/(38) sum w phi (phi - psi)' theta = sum w phi g, + mu (theta - theta_prev)
        for i in range(p):
            w(f"A{a}_{i} = m{a}_{i}" + "".join(f" - c{a}_{j} * T{i}_{j}" for j in range(r)))
        w(f"A{a}_{a} += mu")
        w(f"th{a} = {w.at('theta', a)}")
        w(f"A{a}_{p} = gm{a} + mu * th{a}")
    _solve(w, "A", p, 1, "X", "ok")  # (21) policy evaluation in closed form
    for a in range(p):
        w(f"th{a} = where((not learn) | (ok == 0), th{a}, X{a}_0)  # a singular system keeps theta")
        w(f"{w.at('theta', a)} = th{a}")
    for i in range(p):  # (37) H from theta
        ri, ci = rows[i], cols[i]
        if ri == ci:
            w(f"H{ri}_{ri} = th{i}")
        else:
            w(f"H{ri}_{ci} = 0.5 * th{i}")
            w(f"H{ci}_{ri} = 0.5 * th{i}")


def _improve(w):
    """:func:`toolkit.critics.guard_lanes.improve_lanes`: (22)/(52) ``K = H_ff^-1 H_f_eta``, kept where safe."""
    d = L + M
    _is_pd(w, "H", d, "Lh", "okH")  # Lemma 2: H > 0
    w("bad = okH == 0")
    w(f"{w.at('h_not_pd_steps')} += where(bad & learn, 1.0, 0.0)")
    w(f"reason = where(bad & require, {H_NOT_PD}, 0)")
    for i in range(M):
        for j in range(M):
            w(f"F{i}_{j} = H{L + i}_{L + j}  # (14) the f-f block")
            w(f"S{i}_{j} = H{L + i}_{L + j}")
        for j in range(L):
            w(f"S{i}_{M + j} = H{L + i}_{j}  # (14) the f-eta block")
    _is_pd(w, "F", M, "Lf", "okF")
    _solve(w, "S", M, L, "Kn", "okS")  # (52) K_new = H_ff^-1 H_f_eta
    w(f"reason = where((reason == 0) & (okF == 0), {HFF_NOT_PD}, reason)")
    w(f"reason = where((reason == 0) & (okS == 0), {HFF_NOT_PD}, reason)")
    w("norm = 0.0")
    w("stp = 0.0")
    w("old = 0.0")
    for i in range(M):
        for j in range(L):
            w(f"kn = Kn{i}_{j}")
            w("norm += kn * kn")
            w(f"dk = kn - K{i * L + j}")
            w("stp += dk * dk")
            w(f"old += K{i * L + j} * K{i * L + j}")
    w("norm = sqrt(norm)")
    w(f"r2 = where(not np.isfinite(norm), {GAIN_NOT_FINITE}, where(norm > gain_limit, {GAIN_TOO_LARGE}, 0))")
    w("reason = where(reason == 0, r2, reason)")
    w("rejected = learn & (reason != 0)")
    w(f"{w.at('rejected')} += where(rejected, 1.0, 0.0)")
    w(f"fs = {w.at('first_step')}")
    w("first = rejected & (fs < 0.0)")
    w(f"{w.at('first_step')} = where(first, kf, fs)")
    w(f"fr = {w.at('first_reason')}")
    w(f"{w.at('first_reason')} = where(first, float(reason), fr)")
    w("radius = max_gain_step * max(sqrt(old), 1.0)  # the trust region")
    w("root = sqrt(stp)")
    w("clip = root > radius")
    w("accept = learn & (reason == 0)")
    w(f"{w.at('clipped')} += where(accept & clip, 1.0, 0.0)")
    w("q = radius / root")
    w("a1 = where(clip, q, 1.0)")
    w("alpha = where(accept, a1, 0.0)  # 0: the gain stays")
    for i in range(M):
        for j in range(L):
            kj = f"K{i * L + j}"
            w(f"v = {kj} + alpha * (Kn{i}_{j} - {kj})")
            w(f"{w.at('K', i * L + j)} = where(alpha != 0.0, v, {kj})")


def _solve(w, a, p, r, x, ok):
    """:func:`toolkit.engine.lanes.solve_lanes` on the scalars ``{a}{i}_{j}`` ([A | B], p x (p + r)) into
    ``{x}{i}_{j}``; ``{ok}`` 1 where every pivot was nonzero and finite."""
    w(f"{ok} = 1")
    for c in range(p):
        w("piv = " + str(c))
        w(f"best = abs({a}{c}_{c})")
        for i in range(c + 1, p):
            w(f"v = abs({a}{i}_{c})")
            w("better = v > best")
            w("best = where(better, v, best)")
            w(f"piv = where(better, {i}, piv)")
        w(f"{ok} = where((best > 0.0) & np.isfinite(best), {ok}, 0)")
        for i in range(c + 1, p):  # swap rows c and piv where piv == i
            w(f"s = piv == {i}")
            for j in range(c, p + r):
                w(f"va = {a}{c}_{j}")
                w(f"vb = {a}{i}_{j}")
                w(f"{a}{c}_{j} = where(s, vb, va)")
                w(f"{a}{i}_{j} = where(s, va, vb)")
        w(f"best = 1.0 / {a}{c}_{c}  # the pivot's inverse")
        for i in range(c + 1, p):
            w(f"fct = {a}{i}_{c} * best")
            for j in range(c + 1, p + r):  # column c below the pivot is never read again
                w(f"v = {a}{i}_{j} - fct * {a}{c}_{j}")
                w(f"{a}{i}_{j} = where(fct != 0.0, v, {a}{i}_{j})")
    for j in range(r):
        for i in range(p - 1, -1, -1):
            w(f"best = {a}{i}_{p + j}")
            for s in range(i + 1, p):
                w(f"best -= {a}{i}_{s} * {x}{s}_{j}")
            w(f"{x}{i}_{j} = best / {a}{i}_{i}")


def _is_pd(w, a, p, lo, ok):
    """:func:`toolkit.engine.lanes.is_pd_lanes` on the scalars ``{a}{i}_{j}`` (its lower triangle read)."""
    w(f"{ok} = 1")
    for j in range(p):
        w(f"s = {a}{j}_{j} - 0.0")
        for c in range(j):
            w(f"s -= {lo}{j}_{c} * {lo}{j}_{c}")
        w(f"{ok} = where(s > 0.0, {ok}, 0)")
        w(f"{lo}{j}_{j} = sqrt(s)")
        for i in range(j + 1, p):
            w(f"s = {a}{i}_{j}")
            for c in range(j):
                w(f"s -= {lo}{i}_{c} * {lo}{j}_{c}")
            w(f"{lo}{i}_{j} = s / {lo}{j}_{j}")


def source() -> str:
    """The text of :mod:`toolkit.critics.lstdq_lanes_l2m1`."""
    offsets = field_offsets(L, M)
    w = _Writer(offsets, TILE)
    _watchdog(w)
    _sums(w)
    _evaluate(w)
    _improve(w)
    head = [
        '"""The LSTD-Q tile step for l = 2, m = 1, unrolled (generated by ``python -m toolkit.critics.lstdq_unroll``:',
        "do not edit; :mod:`toolkit.critics.lstdq_unroll` says why and how).\"\"\"",
        "",
        "import numpy as np",
        "from numba import njit",
        "",
        "from ..engine.config import INLINE, JIT",
        "from ..engine.simd import sqrt, where",
        "",
        "",
        "@njit(**INLINE)",
        "def load_transitions(eta, f, g, eta_next, go, u, T):",
        '    """The driver\'s transitions of the lanes into the buffer ``u`` (:func:`step_l2m1` reads it only)."""',
        "    for t in range(T):",
    ]
    for name, rows in (("eta", L), ("f", M), ("eta_next", L)):
        head += [f"        {w.at(name, i)} = {name}[{i}, t]" for i in range(rows)]
    head += [f"        {w.at('g')} = g[t]", f"        {w.at('go')} = float(go[t])", "", "",
             "@njit(**JIT)  # called, not inlined: inside the lanes' driver its 1 100 lines doubled Numba's compile",
             "def step_l2m1(k, u, T, lam, reg, factor, gain_limit, max_gain_step, require):",
             '    """:func:`toolkit.critics.lstdq_lanes.step_lanes` for l = 2, m = 1 in lanes 0 .. T - 1 of the buffer',
             "    ``u`` (:func:`toolkit.critics.lstdq_lanes.lanes_workspace`): ``lam`` the forgetting factor of (39),",
             "    ``reg`` the Tikhonov weight, ``factor`` the watchdog's, ``gain_limit``, ``max_gain_step`` and",
             '    ``require`` (H > 0 required) the guard\'s."""',
             "    kf = float(k)",
             "    for t in range(T):"]
    return "\n".join(head + w.lines) + "\n"


def main() -> None:
    TARGET.write_text(source())
    print(f"wrote {TARGET}")


if __name__ == "__main__":
    main()
