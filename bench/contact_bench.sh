#!/usr/bin/env bash
# lamina's self-contact against IPC Toolkit (ipctk), per Newton iteration, one thread each:
# broad phase, barrier gradient, Hessian, step limit on folded sheets of 20k and 80k triangles
# (docs/contact-benchmark.md). Runs lamina's example and the ipctk script interleaved
# (lamina, ipctk, lamina, ipctk, ...), RUNS times (default 3), then prints per part the median
# over the runs of each run's median (5 repeats), the spread (min-max over the runs) and the
# ratio lamina / ipctk.
#
# Needs ipctk in a Python venv outside the repository:
#   python3 -m venv /work/venv-bench && /work/venv-bench/bin/pip install ipctk numpy scipy
# Run from the repository root:
#   bench/contact_bench.sh [out_dir]      (PYTHON=/path/to/venv/bin/python, RUNS=3,
#                                          LAMINA_BENCH_SIZES=101,201 nodes per side)
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-target/contact_bench}
RUNS=${RUNS:-3}
PYTHON=${PYTHON:-/work/venv-bench/bin/python}
if ! "$PYTHON" -c "import ipctk" 2>/dev/null; then
    echo "ipctk not found for $PYTHON: python3 -m venv /work/venv-bench && /work/venv-bench/bin/pip install ipctk numpy scipy" >&2
    exit 2
fi
export RAYON_NUM_THREADS=1 OMP_NUM_THREADS=1 TBB_NUM_THREADS=1 MKL_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1
mkdir -p "$OUT"
rm -f "$OUT/results.jsonl"
cargo build --release --example contact_bench
for run in $(seq 1 "$RUNS"); do
    echo "run $run/$RUNS: lamina" >&2
    target/release/examples/contact_bench "$OUT" "$run"
    echo "run $run/$RUNS: ipctk" >&2
    "$PYTHON" bench/ipctk_bench.py "$OUT" "$run"
done
"$PYTHON" - "$OUT/results.jsonl" <<'PY'
import json, statistics, sys
rows = [json.loads(l) for l in open(sys.argv[1])]
t = {}
for r in rows:
    if r["impl"] in ("lamina", "ipctk"):
        t.setdefault((r["triangles"], r["part"], r["impl"]), []).append(r["ms"])
sizes = sorted({k[0] for k in t})
labels = {"broad": "broad phase (lamina refresh / ipctk build)", "gradient": "barrier gradient",
          "hessian": "Hessian (lamina: assemble, with energy and gradient)", "step": "step limit (ipctk: Tight Inclusion)",
          "step_additive": "step limit (ipctk: AdditiveCCD)"}
def cell(v):
    return f"{statistics.median(v):.2f} ({min(v):.2f}-{max(v):.2f})"
print("| triangles | part | lamina ms, median (min-max) | ipctk ms, median (min-max) | lamina / ipctk |")
print("|---|---|---|---|---|")
for n in sizes:
    for part in ["broad", "gradient", "hessian", "step", "step_additive"]:
        key_l = (n, "step" if part == "step_additive" else part, "lamina")
        key_i = (n, part, "ipctk")
        if key_l not in t or key_i not in t:
            continue
        l, i = t[key_l], t[key_i]
        print(f"| {n} | {labels[part]} | {cell(l)} | {cell(i)} | {statistics.median(l) / statistics.median(i):.2f} |")
    tot_l = [sum(t[(n, p, "lamina")][k] for p in ["broad", "gradient", "hessian", "step"]) for k in range(len(t[(n, "broad", "lamina")]))]
    tot_i = [sum(t[(n, p, "ipctk")][k] for p in ["broad", "gradient", "hessian", "step"]) for k in range(len(t[(n, "broad", "ipctk")]))]
    print(f"| {n} | sum of the four | {cell(tot_l)} | {cell(tot_i)} | {statistics.median(tot_l) / statistics.median(tot_i):.2f} |")
print()
for r in rows:
    if r["impl"] == "check" and r["run"] == rows[-1]["run"]:
        i, l = r["ipctk"], r["lamina"]
        print(f"{r['triangles']} triangles: energy {i['energy']:.6e} J (lamina rel. diff {i['energy_rel_diff']:+.1e}), "
              f"|grad| {i['gradient_norm']:.6e} N (|g_lamina - g_ipctk| / |g_ipctk| = {i['gradient_rel_diff']:.1e}); "
              f"within d_hat: lamina {l['active_point_triangle']} point-triangle + {l['active_edge_edge']} edge-edge "
              f"({l['active_zero_energy']} with energy 0: parallel edges) of {l['candidates']} candidates, "
              f"ipctk {i['collisions']} collisions {i['by_type']} of multiplicity {i['collision_weights']:.0f}; "
              f"step fraction lamina {l['step_fraction']:.6f}, ipctk {i['step_fraction']:.6f} "
              f"(AdditiveCCD {i['step_fraction_additive']:.6f})")
PY
