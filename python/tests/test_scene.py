"""lamina from Python: scenes, stepping, state arrays and errors (issue 23).

Expected values come from the command line's own run of the same scene (the same code path
written to a folder), from the seed plate's documented answer, or from finite differences.
"""

import json
import math
import pathlib

import numpy as np
import pytest

import lamina

ROOT = pathlib.Path(__file__).resolve().parents[2]
PLATE = ROOT / "scenes" / "plate_4node.toml"

# The seed plate's node 3 at t = 5 s (m), as scenes/plate_4node.toml documents it (10 digits).
NODE3 = np.array([0.005, -9.696584814e-3, -2.446406062e-3])


def test_the_seed_plate_ends_where_the_command_line_ends(tmp_path):
    sim = lamina.Scene.from_toml(PLATE).build()
    assert sim.end == (500, 5.0)
    sim.run()
    assert sim.step_index == 500 and sim.t == pytest.approx(5.0, abs=1e-12)
    # The documented answer, to its 10 digits (half a unit of the last one: 5e-13 m).
    assert np.max(np.abs(sim.q[3] - NODE3)) < 1e-12
    # The command line's run of the same scene (`lamina run`, its output folder): bit for bit.
    summary = json.loads(lamina.Scene.from_toml(PLATE).run_to_folder(tmp_path / "out"))
    assert summary["status"] == "completed"
    state = json.loads((tmp_path / "out" / "state.json").read_text())
    q_cli = np.array(state["q"]).reshape(-1, 3)
    assert np.array_equal(sim.q, q_cli)


def test_steps_one_by_one_equal_a_run_bit_for_bit():
    a = lamina.Scene.from_toml(PLATE).build()
    for _ in range(500):
        report = a.step()
    assert report["step"] == 500 and report["newton_iterations"] >= 1
    b = lamina.Scene.from_toml(PLATE).build()
    b.run(until=5.0)
    assert np.array_equal(a.q, b.q) and np.array_equal(a.v, b.v)


def test_a_scene_from_a_dict_is_the_scene_from_its_file():
    d = {
        "terms": [{"kind": "stretch"}, {"kind": "bend"}],
        "mesh": {"four_node": {}},
        "material": {"youngs_modulus": 1e7, "thickness": 1e-3},
        "mass": {"total": 0.01},
        "boundary": {"fixed_nodes": [0, 1, 2]},
        "loads": {"gravity": [0.0, 0.0, -9.81]},
        "integrator": {"kind": "implicit_euler"},
        "stepper": {
            "dt": 0.01,
            "end_time": 0.5,
            "newton": {"criterion": "seed", "tol": 9.622504486493763e-5, "line_search": False},
        },
    }
    a = lamina.Scene.from_dict(d).build()
    a.run()
    b = lamina.Scene.from_toml(PLATE, set={"stepper.end_time": 0.5}).build()
    b.run()
    assert a.step_index == 50 and np.array_equal(a.q, b.q)


def test_overrides_and_bad_keys_raise_located_scene_errors():
    sim = lamina.Scene.from_toml(PLATE, set={"stepper.dt": 0.02, "stepper.end_time": 0.1}).build()
    assert sim.end == (5, 0.1)
    with pytest.raises(lamina.SceneError, match="stepper.dtt"):
        lamina.Scene.from_toml(PLATE, set={"stepper.dtt": 0.02})
    with pytest.raises(lamina.SceneError, match=r"plate_4node\.toml"):
        lamina.Scene.from_toml(PLATE, set={"stepper.dt": -1.0})
    with pytest.raises(lamina.SceneError, match="<dict>"):
        lamina.Scene.from_dict({"mesh": {"four_node": {}}, "stepper": {"dt": "fast"}})
    with pytest.raises(lamina.SceneError, match="not a scene value"):
        lamina.Scene.from_dict({"title": object()})


def test_bad_arrays_raise_value_errors():
    sim = lamina.Scene.from_toml(PLATE).build()
    with pytest.raises(ValueError, match=r"expected \(4, 3\)"):
        sim.set_q(np.zeros((3, 3)))
    q = sim.q
    q[2, 1] = math.nan
    with pytest.raises(ValueError, match="node 2 coordinate 1"):
        sim.set_q(q)
    v = np.ones((4, 3))
    sim.set_v(v)
    assert np.array_equal(sim.v, v)


def test_a_controller_moves_the_clamp_between_steps():
    # Node 0 (fixed) is moved 1 mm along x before step 10; a fixed node stays where it is
    # put, and the free node follows (its x moves toward the clamp's new place).
    sim = lamina.Scene.from_toml(PLATE, set={"stepper.end_time": 0.2}).build()
    moved = []

    def before_step(s):
        if s.step_index == 10:
            q = s.q
            q[0, 0] += 1e-3
            s.set_q(q)
            moved.append(s.t)

    sim.run(before_step=before_step)
    assert moved == [pytest.approx(0.1)]
    assert sim.q[0, 0] == pytest.approx(1e-3, abs=1e-15)
    assert sim.q[1, 0] == 0.01


def test_the_gradient_is_the_energy_s_derivative():
    sim = lamina.Scene.from_toml(PLATE, set={"stepper.end_time": 0.1}).build()
    sim.run()
    g = sim.gradient()
    q0 = sim.q
    h = 1e-7
    for k in range(12):
        i, c = divmod(k, 3)
        qp, qm = q0.copy(), q0.copy()
        qp[i, c] += h
        qm[i, c] -= h
        sim.set_q(qp)
        ep = sim.energy()
        sim.set_q(qm)
        em = sim.energy()
        fd = (ep - em) / (2 * h)
        # Central differences: error O(h^2 E''') ~ 1e-9 of the force scale here.
        assert abs(fd - g[k]) <= 1e-6 * np.max(np.abs(g)) + 1e-12, (k, fd, g[k])
    sim.set_q(q0)
    assert sum(sim.term_energies().values()) == pytest.approx(sim.energy(), rel=1e-15)


def test_run_many_equals_serial_runs_bit_for_bit():
    scenes = [lamina.Scene.from_toml(PLATE, set={"stepper.end_time": 0.1 * (k + 1)}) for k in range(4)]
    parallel = lamina.run_many(scenes, threads=2)
    for s, q in zip(scenes, parallel):
        sim = s.build()
        sim.run()
        assert np.array_equal(sim.q, q)


def test_kinds_lists_the_registered_terms():
    kinds = dict(lamina.kinds())
    for k in ["stretch", "bend", "obstacle", "self_contact"]:
        assert k in kinds and kinds[k]


def test_the_hessian_is_the_gradient_s_jacobian():
    pytest.importorskip("scipy")
    sim = lamina.Scene.from_toml(PLATE, set={"stepper.end_time": 0.1}).build()
    sim.run()
    h, dofs = sim.hessian()
    assert list(dofs) == [9, 10, 11]  # node 3 is the only free node
    q0 = sim.q
    step = 1e-7
    fd = np.zeros((3, 3))
    for j, d in enumerate(dofs):
        qp, qm = q0.copy(), q0.copy()
        qp.flat[d] += step
        qm.flat[d] -= step
        sim.set_q(qp)
        gp = sim.gradient()[dofs]
        sim.set_q(qm)
        gm = sim.gradient()[dofs]
        fd[:, j] = (gp - gm) / (2 * step)
    sim.set_q(q0)
    dense = h.toarray()
    # Central differences of the gradient: O(step^2) error, far below 1e-6 of the stiffness.
    assert np.max(np.abs(dense - fd)) <= 1e-6 * np.max(np.abs(dense))
    assert np.array_equal(dense, dense.T)


@pytest.mark.parametrize("kind", ["implicit_euler", "bdf2", "newmark", "implicit_midpoint"])
def test_a_set_that_changes_nothing_goes_on_bit_for_bit(kind):
    # The model is rebuilt by `set`; with the scheme's history (BDF2's previous step,
    # Newmark's acceleration) carried over, 20 + 20 steps equal 40 straight steps bit for
    # bit. The seed plate's Newton criterion `seed` with `stepper.warm_start` (the default)
    # makes the first update of a step a modified-Newton one from the last step's
    # factorization, which a rebuilt model does not have: the paths then differ within the
    # tolerance (measured 5.7e-15 m under BDF2), so warm starts are off here. Losing BDF2's
    # history (its next step implicit Euler, as from a state file without it) moves node 3
    # by 8.6e-5 m at t = 0.4 s (measured).
    def straight_and_split(warm):
        over = {"integrator.kind": kind, "stepper.end_time": 0.4, "stepper.warm_start": warm}
        straight = lamina.Scene.from_toml(PLATE, set=over).build()
        straight.run()
        split = lamina.Scene.from_toml(PLATE, set=over).build()
        split.run(until=0.2)
        split.set("loads.gravity", [0.0, 0.0, -9.81])
        split.run()
        return straight, split

    straight, split = straight_and_split(False)
    assert split.step_index == 40
    assert np.array_equal(split.q, straight.q) and np.array_equal(split.v, straight.v)
    # With warm starts (the scene's setting), within the Newton tolerance.
    straight, split = straight_and_split(True)
    assert np.max(np.abs(split.q - straight.q)) < 1e-12


def test_a_set_on_a_contact_scene_keeps_the_adaptive_stiffness():
    # drop_on_ground: the plate lands on the half-space; rebuilt mid-contact with nothing
    # changed, the run equals the straight one (the barrier's adaptive stiffness and the
    # stepper's state carried over; its criterion is `relative`, whose warm start is exact).
    scene = ROOT / "scenes" / "drop_on_ground.toml"
    over = {"stepper.end_time": 0.12}
    straight = lamina.Scene.from_toml(scene, set=over).build()
    straight.run()
    split = lamina.Scene.from_toml(scene, set=over).build()
    split.run(until=0.06)
    split.set("stepper.damping", 40.0)
    split.run()
    assert np.array_equal(split.q, straight.q) and np.array_equal(split.v, straight.v)


def test_set_param_changes_a_term_s_parameter():
    scene = ROOT / "scenes" / "inflated_sphere.toml"
    p = 2 * 2727.2727272727
    a = lamina.Scene.from_toml(scene).build()
    a.set_param("pressure", "pressure", p)
    a.step()
    b = lamina.Scene.from_toml(scene, set={"terms.1.pressure": p}).build()
    b.step()
    assert np.array_equal(a.q, b.q)
    with pytest.raises(lamina.SceneError, match="the terms are membrane, pressure"):
        a.set_param("drag", "coefficient", 1.0)
    with pytest.raises(lamina.SceneError, match="DOFs"):
        a.set("mesh.icosphere.subdivisions", 2)


def test_an_error_in_a_callback_propagates_and_the_state_stays_consistent():
    sim = lamina.Scene.from_toml(PLATE).build()

    def before_step(s):
        if s.step_index == 7:
            raise RuntimeError("controller failed")

    with pytest.raises(RuntimeError, match="controller failed"):
        sim.run(before_step=before_step)
    assert sim.step_index == 7
    sim.step()  # the simulation goes on
    assert sim.step_index == 8


def test_ctrl_c_interrupts_a_run_between_steps():
    import os
    import signal

    sim = lamina.Scene.from_toml(PLATE).build()

    def before_step(s):
        if s.step_index == 10:
            os.kill(os.getpid(), signal.SIGINT)

    with pytest.raises(KeyboardInterrupt):
        sim.run(before_step=before_step)
    # Interrupted in the callback or at the check before the next step: never mid-step.
    assert sim.step_index in (10, 11)
    q = sim.q
    sim.run(until=0.5)
    assert sim.step_index == 50 and np.all(np.isfinite(q))


def test_a_state_file_restarts_the_run_bit_for_bit(tmp_path):
    # Warm starts off: with the seed criterion they make a restart differ within the
    # tolerance (see the `set` test above; `StepSettings::warm_start` documents it).
    over = {"integrator.kind": "bdf2", "stepper.end_time": 0.4, "stepper.warm_start": False}
    straight = lamina.Scene.from_toml(PLATE, set=over).build()
    straight.run()
    first = tmp_path / "first"
    lamina.Scene.from_toml(PLATE, set={**over, "stepper.end_time": 0.2}).run_to_folder(first)
    # The CLI's state.json carries BDF2's history: the continuation is the straight run.
    rest = lamina.Scene.from_state(PLATE, first / "state.json", set=over).build()
    assert rest.step_index == 20
    rest.run()
    assert np.array_equal(rest.q, straight.q)


def test_write_vtu_and_write_state(tmp_path):
    sim = lamina.Scene.from_toml(PLATE, set={"stepper.end_time": 0.1}).build()
    sim.run()
    sim.write_vtu(tmp_path / "f.vtu")
    text = (tmp_path / "f.vtu").read_text()
    assert 'NumberOfPoints="4"' in text and 'Name="displacement"' in text
    sim.write_state(tmp_path / "s.json")
    state = json.loads((tmp_path / "s.json").read_text())
    assert np.array_equal(np.array(state["q"]).reshape(-1, 3), sim.q)


def test_sims_stepped_in_threads_equal_serial_runs():
    import threading

    scenes = [lamina.Scene.from_toml(PLATE, set={"stepper.end_time": 0.5 + 0.1 * k}) for k in range(2)]
    serial = []
    for s in scenes:
        sim = s.build()
        sim.run()
        serial.append(sim.q)
    sims = [s.build() for s in scenes]
    threads = [threading.Thread(target=lambda s=s: s.run()) for s in sims]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for sim, q in zip(sims, serial):
        assert np.array_equal(sim.q, q)


def test_dof_groups_beyond_positions_are_arrays_by_name():
    # plate_midedge: 21 x 21 nodes, union-jack triangles: 1240 edges, one rotation each
    # (3 x 441 + 1240 = 2563 DOFs, the gradient's length).
    sim = lamina.Scene.from_toml(ROOT / "scenes" / "plate_midedge.toml").build()
    dofs = sim.dofs
    assert list(dofs) == ["edge_rotation"] and dofs["edge_rotation"].shape == (1240,)
    assert sim.gradient().shape == (3 * 441 + 1240,)
