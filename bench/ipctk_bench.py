"""IPC Toolkit's side of lamina's contact benchmark (docs/contact-benchmark.md).

Loads each folded-sheet state written by `cargo run --release --example contact_bench`
(`<dir>/fold_<triangles>.json`: rest and current vertices, faces, edges, dq, d_hat, kappa
and lamina's energy and gradient) and times, on one thread, median of IPCTK_BENCH_REPEATS
(default 5) repeats each:

- broad:    NormalCollisions().build(mesh, V, dhat)  (broad phase + distance filter)
- gradient: BarrierPotential(dhat, kappa).gradient(collisions, mesh, V)
- hessian:  BarrierPotential(dhat, kappa).hessian(collisions, mesh, V)  (no PSD projection)
- step:     compute_collision_free_stepsize(mesh, V, V + dq)  (default broad phase, Tight
            Inclusion CCD); also `step_additive` with AdditiveCCD(), the CCD lamina uses.

It checks that both compute the same thing: barrier energy, gradient (relative difference
of the vectors) and the number of active pairs against lamina's, and appends one line per
part to <dir>/results.jsonl.

Install (outside the repository):
    python3 -m venv /work/venv-bench && /work/venv-bench/bin/pip install ipctk numpy scipy
Run:  /work/venv-bench/bin/python bench/ipctk_bench.py <dir> [run_label]
(normally via bench/contact_bench.sh, which interleaves it with lamina's example).
"""

import os

for _var in ("OMP_NUM_THREADS", "TBB_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ[_var] = "1"

import glob  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import ipctk  # noqa: E402
import numpy as np  # noqa: E402


def timed(f, repeats):
    samples, value = [], None
    for _ in range(repeats):
        t = time.perf_counter()
        value = f()
        samples.append(time.perf_counter() - t)
    return value, samples


def main():
    out = sys.argv[1] if len(sys.argv) > 1 else "target/contact_bench"
    run = sys.argv[2] if len(sys.argv) > 2 else "0"
    repeats = max(1, int(os.environ.get("IPCTK_BENCH_REPEATS", "5")))
    ipctk.set_num_threads(1)
    files = sorted(glob.glob(os.path.join(out, "fold_*.json")), key=lambda p: int(p.split("_")[-1][:-5]))
    with open(os.path.join(out, "results.jsonl"), "a") as results:
        for path in files:
            with open(path) as f:
                s = json.load(f)
            rest = np.asfortranarray(np.array(s["rest"], dtype=np.float64).reshape(-1, 3))
            V = np.asfortranarray(np.array(s["vertices"], dtype=np.float64).reshape(-1, 3))
            dq = np.array(s["dq"], dtype=np.float64).reshape(-1, 3)
            V1 = np.asfortranarray(V + dq)
            faces = np.asfortranarray(np.array(s["faces"], dtype=np.int32))
            edges = np.asfortranarray(np.array(s["edges"], dtype=np.int32))
            dhat, kappa, ntri = s["d_hat"], s["kappa"], s["triangles"]
            mesh = ipctk.CollisionMesh(rest, edges, faces)
            potential = ipctk.BarrierPotential(dhat, kappa)

            def build():
                c = ipctk.NormalCollisions()
                c.build(mesh, V, dhat)
                return c

            collisions, broad = timed(build, repeats)
            grad, gradient = timed(lambda: potential.gradient(collisions, mesh, V), repeats)
            hess, hessian = timed(lambda: potential.hessian(collisions, mesh, V), repeats)
            step_value, step = timed(lambda: ipctk.compute_collision_free_stepsize(mesh, V, V1), repeats)
            additive = ipctk.AdditiveCCD()
            step_add_value, step_add = timed(
                lambda: ipctk.compute_collision_free_stepsize(mesh, V, V1, narrow_phase_ccd=additive), repeats
            )
            energy = potential(collisions, mesh, V)
            lam = s["lamina"]
            g_lam = np.array(lam["gradient"])
            g_ipc = np.asarray(grad).ravel()
            # Multiplicity: the point-triangle and edge-edge pairs merged into each collision.
            weights = sum(collisions[i].weight for i in range(len(collisions)))
            counts = {
                "vv": len(collisions.vv_collisions),
                "ev": len(collisions.ev_collisions),
                "ee": len(collisions.ee_collisions),
                "fv": len(collisions.fv_collisions),
            }
            check = {
                "energy": energy,
                "energy_rel_diff": (lam["energy"] - energy) / energy,
                "gradient_norm": float(np.linalg.norm(g_ipc)),
                "gradient_norm_rel_diff": (lam["gradient_norm"] - np.linalg.norm(g_ipc)) / np.linalg.norm(g_ipc),
                "gradient_rel_diff": float(np.linalg.norm(g_lam - g_ipc) / np.linalg.norm(g_ipc)),
                "collisions": len(collisions),
                "collision_weights": weights,
                "by_type": counts,
                "hessian_nnz": int(hess.nnz),
                "step_fraction": step_value,
                "step_fraction_additive": step_add_value,
            }
            parts = [("broad", broad), ("gradient", gradient), ("hessian", hessian), ("step", step)]
            parts.append(("step_additive", step_add))
            ms = {}
            for part, t in parts:
                ms[part] = 1e3 * float(np.median(t))
                line = {"impl": "ipctk", "run": run, "triangles": ntri, "part": part, "ms": ms[part],
                        "samples_ms": [1e3 * v for v in t]}
                results.write(json.dumps(line) + "\n")
            line = {"impl": "check", "run": run, "triangles": ntri, "lamina": {k: v for k, v in lam.items()
                    if k != "gradient"}, "ipctk": check}
            results.write(json.dumps(line) + "\n")
            print(f"ipctk {ipctk.__version__} {ntri} triangles: {len(collisions)} collisions {counts} "
                  f"(weights {weights:.0f}; lamina active {lam['active_point_triangle']} point-triangle + "
                  f"{lam['active_edge_edge']} edge-edge), energy {energy:.6e} J (lamina rel. diff "
                  f"{check['energy_rel_diff']:+.2e}), |grad| {check['gradient_norm']:.6e} N (rel. diff "
                  f"{check['gradient_norm_rel_diff']:+.2e}; |g_lamina - g_ipctk|/|g_ipctk| "
                  f"{check['gradient_rel_diff']:.2e}), step {step_value:.6f} (additive {step_add_value:.6f}; "
                  f"lamina {lam['step_fraction']:.6f}), ms {ms}", file=sys.stderr)


if __name__ == "__main__":
    main()
