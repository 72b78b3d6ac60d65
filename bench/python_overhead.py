"""Python's overhead per step (issue 23): `sim.step()` in a Python loop against the same
steps in Rust's own loop (`lamina.run_many`, one thread: the stepper's loop without outputs)
and against `lamina run`'s loop (`Scene.run_to_folder`: the CLI's loop, outputs included).

Run from the repository root after `pip install .`:

    python bench/python_overhead.py [--repeats 5] [--scene scenes/dismech_shell_cantilever.toml]

Prints each variant's median wall time over the repeats (variants interleaved, one after
the other in each repeat, so the machine's load hits all alike) and the ratios.
"""

import argparse
import os
import platform
import statistics
import sys
import tempfile
import time

import lamina


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--scene", default="scenes/dismech_shell_cantilever.toml")
    p.add_argument("--repeats", type=int, default=5)
    a = p.parse_args()
    if not os.path.exists(a.scene):
        sys.exit(f"{a.scene}: not found")
    try:
        scene = lamina.Scene.from_toml(a.scene)
    except lamina.SceneError as e:
        sys.exit(f"the scene cannot be read (its mesh may be missing): {e}")
    steps = scene.build().end[0]
    times = {"rust loop (run_many, 1 thread)": [], "python loop (sim.step)": [], "cli loop (run_to_folder)": []}
    out = tempfile.mkdtemp(prefix="lamina-overhead-")
    for _ in range(a.repeats):
        t = time.perf_counter()
        lamina.run_many([scene], threads=1)
        times["rust loop (run_many, 1 thread)"].append(time.perf_counter() - t)
        t = time.perf_counter()
        sim = scene.build()
        while sim.step_index < steps:
            sim.step()
        times["python loop (sim.step)"].append(time.perf_counter() - t)
        t = time.perf_counter()
        scene.run_to_folder(out)
        times["cli loop (run_to_folder)"].append(time.perf_counter() - t)
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next(l.split(":", 1)[1].strip() for l in f if l.startswith("model name"))
    except (OSError, StopIteration):
        pass
    print(f"{a.scene}: {steps} steps, {sim.n_nodes} nodes, {a.repeats} repeats, {cpu}")
    med = {k: statistics.median(v) for k, v in times.items()}
    base = med["rust loop (run_many, 1 thread)"]
    for k, m in med.items():
        print(f"  {k:34s} median {m:8.3f} s  ({1e3 * m / steps:7.2f} ms/step)  ratio {m / base:5.3f}")


if __name__ == "__main__":
    main()
