"""Our safety step beside cbfpy's safety filter on the same problem, timed in one run.

    pip install cbfpy          # brings JAX; not a dependency of the sandbox
    python tools/peer_cbfpy.py [--ticks 20000] [--boundaries 1 4 16 64]

The problem is `python -m sandbox bench safety`'s: a 1-kg point mass (the proxy) among
spheres of 3-6 cm, relative degree 2 (position barrier, force input), an operator who
alternately reaches into a sphere and back out (`sandbox.bench.safety_trace`), the filter
acting in about half the ticks. Our classical CBF (`method: cbf`, the C kernel when built)
runs the trace; every tick's proxy state z = (p, v) and nominal input u_no are kept, and
cbfpy's `CBF.safety_filter(z, u_no)` (JIT-compiled, x64, single-threaded, its default
relaxed QP) is timed on the same states. cbfpy's barrier is the continuous-time one
(h = |p - c| - r, alpha(h) = alpha1 h, alpha_2(h) = alpha2 h with our gains), ours the
discrete exponential one (docs/safety.md), so the inputs differ slightly; the script reports how much
(the median of |u_cbfpy - u_ours|) beside the times.

Prints a markdown table: per boundary count, median, p99, p99.9 and max of each [us].
Run it from a checkout; it imports the `sandbox` beside this folder.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

# cbfpy's recommended CPU settings, before JAX is imported.
os.environ.setdefault("JAX_ENABLE_X64", "1")
os.environ.setdefault("JAX_PLATFORMS", "cpu")
os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402


def ours(trace, ticks: int):
    """Our step over the trace: its times [s], and the (z, u_no, u_safe) of every tick."""
    from sandbox.safety import SafetyConfig, SafetyLayer

    layer = SafetyLayer(
        SafetyConfig(method="cbf"), trace.boundaries, trace.references[0], dt=trace.dt
    )
    clock = time.perf_counter
    times, z, u_no, u_safe = [], [], [], []
    for k in range(ticks):
        p_r = trace.references[k]
        z.append(np.concatenate([layer.position, layer.velocity]))
        t0 = clock()
        out = layer.step(p_r)
        times.append(clock() - t0)
        u_no.append(out.u_nominal)
        u_safe.append(out.u_safe)
    return np.array(times), np.array(z), np.array(u_no), np.array(u_safe), layer.config


def peer(trace, config, z, u_no):
    """cbfpy's filter on the same states: its times [s] and inputs."""
    import jax
    import jax.numpy as jnp
    from cbfpy import CBF, CBFConfig

    centers = jnp.array([b.center for b in trace.boundaries])
    radii = jnp.array([b.radius for b in trace.boundaries])
    mass, alpha1, alpha2 = config.proxy_mass, config.alpha1, config.alpha2

    class PointMassAmongSpheres(CBFConfig):
        def __init__(self) -> None:
            super().__init__(n=6, m=3)

        def f(self, z, *args, **kwargs):
            return jnp.concatenate([z[3:], jnp.zeros(3)])

        def g(self, z, *args, **kwargs):
            return jnp.vstack([jnp.zeros((3, 3)), jnp.eye(3) / mass])

        def h_2(self, z, *args, **kwargs):
            return jnp.linalg.norm(z[:3] - centers, axis=1) - radii

        def alpha(self, h, *args, **kwargs):
            return alpha1 * h

        def alpha_2(self, h_2, *args, **kwargs):
            return alpha2 * h_2

    cbf = CBF.from_config(PointMassAmongSpheres())
    solve = jax.jit(cbf.safety_filter)
    solve(jnp.asarray(z[0]), jnp.asarray(u_no[0])).block_until_ready()  # compile
    clock = time.perf_counter
    times, u = [], []
    for zk, uk in zip(z, u_no, strict=True):
        zj, uj = jnp.asarray(zk), jnp.asarray(uk)
        t0 = clock()
        out = solve(zj, uj).block_until_ready()
        times.append(clock() - t0)
        u.append(np.asarray(out))
    return np.array(times), np.array(u)


def stats(times_s: np.ndarray) -> str:
    us = times_s * 1e6
    return " | ".join(f"{np.percentile(us, q):.1f}" for q in (50, 99, 99.9)) + f" | {us.max():.1f}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ticks", type=int, default=20_000)
    parser.add_argument("--boundaries", type=int, nargs="+", default=[1, 4, 16, 64])
    args = parser.parse_args()
    from sandbox.bench import safety_trace
    from sandbox.safety.layer import KERNEL_AVAILABLE

    kernel = "C kernel" if KERNEL_AVAILABLE else "Python kernel"
    print(f"{args.ticks} ticks per row; ours: classical CBF, {kernel}; times in us")
    print()
    print(
        "| boundaries | filter active | ours median | p99 | p99.9 | max | cbfpy median "
        "| p99 | p99.9 | max | median abs(u_cbfpy - u_ours) [N] |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for n in args.boundaries:
        trace = safety_trace(n, steps=args.ticks)
        t_ours, z, u_no, u_safe, config = ours(trace, args.ticks)
        t_peer, u_peer = peer(trace, config, z, u_no)
        active = np.mean(np.linalg.norm(u_safe - u_no, axis=1) > 1e-9)
        gap = float(np.median(np.linalg.norm(u_peer - u_safe, axis=1)))
        print(f"| {n} | {active:.0%} | {stats(t_ours)} | {stats(t_peer)} | {gap:.3g} |", flush=True)


if __name__ == "__main__":
    main()
