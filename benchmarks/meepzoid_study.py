"""The figures of docs/meepzoids.md (not run by the tests).

    .venv/bin/python benchmarks/meepzoid_study.py      # writes docs/images/meepzoids/*.png

    .venv/bin/python benchmarks/meepzoid_study.py order convergence   # some of them

Figures: order, convergence, varying, boundary (PNGs); redistance prints a table only and is
slow (redistance's value and gradient over 4e5 points take minutes). Prints the figures'
numbers too (they are quoted in docs/meepzoids.md)."""
from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import matplotlib  # noqa: E402
matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from vdsl.runtime import meepzoid as mz  # noqa: E402

OUT = ROOT / "docs" / "images" / "meepzoids"


def box(n):
    return mz.Box.from_bounds((-1,) * 3, (1,) * 3, 2 / n)


def compatible(b):
    P = b.positions()
    Y = P + 0.2 * np.stack([np.sin(2 * P[..., 1]), np.cos(1.5 * P[..., 2]), np.sin(P[..., 0] + P[..., 1])], -1)
    M = np.zeros(P.shape + (3,))
    M[...] = np.eye(3)
    M[..., 0, 1] += 0.4 * np.cos(2 * P[..., 1])
    M[..., 1, 2] += -0.3 * np.sin(1.5 * P[..., 2])
    c = 0.2 * np.cos(P[..., 0] + P[..., 1])
    M[..., 2, 0] += c
    M[..., 2, 1] += c
    Y += b.centre - Y.reshape(-1, 3).mean(0)
    return Y, M


def wave(b, A, k):
    P = b.positions()
    return A * np.stack([np.sin(k * P[..., 1]), np.cos(k * P[..., 2]), np.sin(k * P[..., 0])], -1)


def order_figure():
    ns = [12, 16, 24, 32, 48]
    rows = {"least squares": [], "iterate N=1": [], "const ω, least squares": [], "const ω, iterate N=1": []}
    for n in ns:
        b = box(n)
        Y, M = compatible(b)
        rows["least squares"].append(np.abs(mz.least_squares(b, jacobian=M) - Y).max())
        rows["iterate N=1"].append(np.abs(mz.iterate(b, jacobian=M, N=1, iterations=40000, tolerance=1e-13).X - Y).max())
        w = np.broadcast_to([0.3, -0.2, 0.5], b.shape + (3,)).copy()
        ex = mz.rigid(b, [0.3, -0.2, 0.5])
        rows["const ω, least squares"].append(np.abs(mz.least_squares(b, w) - ex).max())
        rows["const ω, iterate N=1"].append(np.abs(mz.iterate(b, w, N=1, iterations=40000, tolerance=1e-13).X - ex).max())
    fig, ax = plt.subplots(figsize=(6, 4), dpi=100)
    h = [2 / n for n in ns]
    for k, v in rows.items():
        ax.loglog(h, v, "o-", label=k)
        print("order", k, ["%.2e" % x for x in v])
    ax.loglog(h, [0.5 * x * x for x in h], "k--", label="h²")
    ax.set_xlabel("voxel h (box [-1, 1]³)")
    ax.set_ylabel("max |X - exact|")
    ax.legend(fontsize=8)
    ax.grid(True, which="both", alpha=0.3)
    ax.set_title("Refinement: a known compatible map, and constant ω")
    fig.tight_layout()
    fig.savefig(OUT / "order.png")
    plt.close(fig)


def convergence_figure():
    fig, ax = plt.subplots(figsize=(7, 4.5), dpi=100)
    cases = [(32, 1, 1, "multicolor"), (48, 1, 1, "multicolor"), (64, 1, 1, "multicolor"),
             (32, 1, 1, "lexicographic"), (32, 1, 1, "jacobi"), (32, 2, 1, "multicolor"),
             (32, 2, 2, "multicolor"), (32, 3, 1, "multicolor"), (32, 4, 1, "multicolor")]
    for n, N, J, meth in cases:
        b = box(n)
        w = wave(b, 0.3, 2.0)
        t = time.perf_counter()
        r = mz.iterate(b, w, N=N, J=J, iterations=1500, tolerance=1e-12, method=meth)
        dt = time.perf_counter() - t
        res = r.residuals
        res = np.where(np.isfinite(res), res, np.nan)
        tail = res[-200:] if len(res) > 400 else res[len(res) // 2:]
        tail = tail[np.isfinite(tail) & (tail > 0)]
        rho = float(np.exp(np.mean(np.diff(np.log(tail))))) if len(tail) > 2 else float("nan")
        print(f"conv n={n} N={N} J={J} {meth}: sweeps {r.sweeps}, last {res[-1]:.2e}, rate {rho:.5f}, "
              f"{1e3 * dt / r.sweeps:.2f} ms/sweep")
        ax.semilogy(np.arange(1, len(res) + 1), res, label=f"{n}³ N={N} J={J} {meth} (ρ≈{rho:.4f})")
    ax.set_xlabel("sweep")
    ax.set_ylabel("relative residual ||ΔX|| / ||x - c||")
    ax.set_ylim(1e-13, 1e3)
    ax.legend(fontsize=7)
    ax.grid(True, which="both", alpha=0.3)
    ax.set_title("The seed's iteration (eq. 11.20), ω = 0.3 (sin 2y, cos 2z, sin 2x)")
    fig.tight_layout()
    fig.savefig(OUT / "convergence.png")
    plt.close(fig)


def varying_figure():
    n = 32
    b = box(n)
    inner = (slice(3, -3),) * 3
    fig, axs = plt.subplots(1, 2, figsize=(10, 4), dpi=100)
    for solver in ("least squares", "iterate N=1"):
        for which, (xs, make, xlabel) in enumerate([
                ([0.05, 0.1, 0.2, 0.4, 0.8, 1.6], lambda A: wave(b, A, 2.0), "amplitude A (k = 2)"),
                ([0.5, 1, 2, 4, 8], lambda k: wave(b, 0.3, k), "frequency k (A = 0.3)")]):
            o, s = [], []
            for v in xs:
                w = make(v)
                X = (mz.least_squares(b, w) if solver == "least squares"
                     else mz.iterate(b, w, N=1, iterations=6000, tolerance=1e-9).X)
                o.append(float(np.mean(mz.orthogonality_error(b, X)[inner])))
                s.append(float(np.mean(mz.sdf_gradient_error(b, X)[inner])))
            print("varying", solver, xlabel, ["%.3e" % x for x in o], ["%.3e" % x for x in s])
            axs[which].loglog(xs, o, "o-", label=f"{solver}: mean |∇X∇Xᵀ − I|")
            axs[which].loglog(xs, s, "s--", label=f"{solver}: mean ||∇(f∘X)| − 1|")
            axs[which].set_xlabel(xlabel)
    for a in axs:
        a.grid(True, which="both", alpha=0.3)
        a.legend(fontsize=7)
    axs[0].set_title("ω = A (sin ky, cos kz, sin kx), 32³, interior")
    fig.tight_layout()
    fig.savefig(OUT / "varying.png")
    plt.close(fig)


def boundary_figure():
    """The boundary rule's effect: error against distance (in nodes) from the nearest face."""
    n = 32
    b = box(n)
    idx = np.arange(n)
    layer = np.minimum(idx, n - 1 - idx)
    L = np.minimum(np.minimum(layer[:, None, None], layer[None, :, None]), layer[None, None, :])
    def per_layer(e):
        m = np.linalg.norm(e, axis=-1)
        return [float(m[L == k].max()) for k in range(n // 2)]
    fig, axs = plt.subplots(1, 2, figsize=(10, 4), dpi=100)
    w = np.broadcast_to([0.3, -0.2, 0.5], b.shape + (3,)).copy()
    ex = mz.rigid(b, [0.3, -0.2, 0.5])
    for N, J, par in [(1, 1, False), (1, 1, True), (2, 1, False), (3, 1, False)]:
        r = mz.iterate(b, w, N=N, J=J, iterations=4000, tolerance=1e-12, parity=par)
        v = per_layer(r.X - ex)
        print("boundary const", N, J, par, ["%.1e" % x for x in v[:6]], "%.1e" % v[-1])
        axs[0].semilogy(v, "o-", ms=3, label=f"iterate N={N} J={J}" + (" + parity fit" if par else ""))
    v = per_layer(mz.least_squares(b, w) - ex)
    axs[0].semilogy(np.maximum(v, 1e-16), "k.-", label="least squares")
    Y, M = compatible(b)
    for name, X in [("least squares", mz.least_squares(b, jacobian=M)),
                    ("iterate N=1", mz.iterate(b, jacobian=M, N=1, iterations=20000, tolerance=1e-13).X)]:
        v = per_layer(X - Y)
        print("boundary compatible", name, ["%.1e" % x for x in v[:6]], "%.1e" % v[-1])
        axs[1].semilogy(v, "o-", ms=3, label=name)
    axs[0].set_title("constant ω, 32³: max |X − rigid| per layer")
    axs[1].set_title("known compatible map, 32³: max |X − Y| per layer")
    for a in axs:
        a.set_xlabel("nodes from the nearest face")
        a.grid(True, which="both", alpha=0.3)
        a.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(OUT / "boundary.png")
    plt.close(fig)


REDIST = """
param A = {A}
scalar n1 = fractal(perlin(seed = 11), octaves = 3, frequency = 1.6)
scalar n2 = fractal(perlin(seed = 12), octaves = 3, frequency = 1.6)
scalar n3 = fractal(perlin(seed = 13), octaves = 3, frequency = 1.6)
vector W = A * (n1, n2, n3)
vector X = meepzoid(omega = W, grid = dense(voxel = 0.04), bounds = aabb((-1.3, -1.3, -1.3), (1.3, 1.3, 1.3)))
sdf ball = sphere(radius = 0.8)
scalar meep = ball(X)
vector P = x + (X - x) + 0.05 * A * (n2, n3, n1)
scalar ppt = ball(P)
sdf redist = redistance(ppt)
"""


def redistance_figure():
    """SDF quality and cost: f(meepzoid) vs a PPT f(P) and redistance(f(P)), where P is the
    meepzoid plus a small noise displacement (so not distance preserving)."""
    import vdsl
    from vdsl.scene import meepzoids
    rng = np.random.default_rng(0)
    pts = rng.uniform(-1.1, 1.1, size=(400000, 3))
    rows = []
    for A in (0.3, 1.0):
        meepzoids._cache.clear()
        prog = vdsl.loads(REDIST.format(A=A))
        t = time.perf_counter()
        prog.field("meep", "c")(pts[:10])            # solve + compile
        setup = time.perf_counter() - t
        for name in ("meep", "ppt", "redist"):
            f = prog.field(name, "c")
            f(pts[:10]), f.grad(pts[:10])
            t = time.perf_counter()
            v = f(pts).ravel()
            g = f.grad(pts)
            dt = time.perf_counter() - t
            band = np.abs(v) < 0.1
            e = np.abs(np.linalg.norm(g[band], axis=1) - 1.0)
            rows.append((A, name, float(np.mean(e)), float(np.percentile(e, 99)), dt, setup if name == "meep" else 0.0))
            print(f"redistance A={A} {name}: mean ||grad|-1| {rows[-1][2]:.4f}, p99 {rows[-1][3]:.4f}, "
                  f"value+grad of 4e5 points {dt:.3f} s" + (f", solve+compile {setup:.2f} s" if name == "meep" else ""))
    return rows


if __name__ == "__main__":
    OUT.mkdir(parents=True, exist_ok=True)
    for f in sys.argv[1:] or ["order", "convergence", "varying", "boundary", "redistance"]:
        globals()[f + "_figure"]()
